//! TCP links. `tcpin` listens and serves any number of clients at once, accepting new ones whenever they
//! come (PX4 SITL reconnects after a restart); `tcpout` connects, retrying every
//! [`RECONNECT_INTERVAL`] until the server answers, and again after it drops. Each connection gets its own
//! frame parser and reports [`LinkEvent::Connected`] / [`LinkEvent::Disconnected`]. Nagle is off: lockstep
//! traffic is one small frame each way per step.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;

use super::{
    Batch, EVENT_QUEUE_LEN, Link, LinkError, LinkEvent, LinkOptions, Outgoing, Plumbing,
    SEND_QUEUE_FRAMES,
};
use crate::address::Address;
use crate::frame::FrameParser;
use crate::stats::LinkStats;

/// How long `tcpout` waits between connection attempts.
pub const RECONNECT_INTERVAL: Duration = Duration::from_millis(250);

/// Most bytes of queued frames written to a connection at once.
pub const MAX_WRITE_BYTES: usize = 4096;

/// How long a write to one connection may take before that connection is dropped (a stalled peer must not
/// hold up the others).
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

/// Changes to the writer's set of connections.
enum Peer {
    Up(u64, OwnedWriteHalf),
    Down(u64),
}

/// Opens `tcpin` or `tcpout`.
pub(super) async fn open(address: &Address, options: &LinkOptions) -> Result<Link, LinkError> {
    let stats = Arc::new(LinkStats::new());
    let (events_tx, events) = mpsc::channel(EVENT_QUEUE_LEN);
    let (queue_tx, queue) = mpsc::channel(SEND_QUEUE_FRAMES);
    let (peers_tx, peers) = mpsc::unbounded_channel();
    let plumbing = Plumbing {
        events: events_tx,
        stats: stats.clone(),
    };
    let local_addr = match address {
        Address::TcpIn { .. } => {
            let bind_addr = super::bind_target(address, options).await?;
            let listener = TcpListener::bind(bind_addr)
                .await
                .map_err(|e| super::bind_error(address, bind_addr.port(), e))?;
            let local_addr = listener.local_addr().ok();
            tokio::spawn(accept(listener, peers_tx, plumbing.clone()));
            local_addr
        }
        _ => {
            let target = super::resolve(address).await?;
            tokio::spawn(connect(target, peers_tx, plumbing.clone()));
            None
        }
    };
    tokio::spawn(write(queue, peers, plumbing));
    Ok(Link::assemble(address, events, queue_tx, stats, local_addr))
}

/// Accepts clients for as long as the link lives.
async fn accept(listener: TcpListener, peers: mpsc::UnboundedSender<Peer>, plumbing: Plumbing) {
    let mut next_id = 0;
    loop {
        let accepted = tokio::select! {
            _ = plumbing.events.closed() => return,
            accepted = listener.accept() => accepted,
        };
        match accepted {
            Ok((stream, peer)) => {
                next_id += 1;
                tokio::spawn(serve(
                    stream,
                    peer,
                    next_id,
                    peers.clone(),
                    plumbing.clone(),
                ));
            }
            Err(error) => {
                tracing::warn!(%error, "tcp accept failed");
                tokio::time::sleep(RECONNECT_INTERVAL).await;
            }
        }
    }
}

/// Connects, serves the connection until it drops, and connects again.
async fn connect(target: SocketAddr, peers: mpsc::UnboundedSender<Peer>, plumbing: Plumbing) {
    let mut id = 0;
    loop {
        let connected = tokio::select! {
            _ = plumbing.events.closed() => return,
            connected = TcpStream::connect(target) => connected,
        };
        match connected {
            Ok(stream) => {
                id += 1;
                serve(stream, target, id, peers.clone(), plumbing.clone()).await;
            }
            Err(error) => tracing::trace!(%error, %target, "tcp connect failed, retrying"),
        }
        tokio::select! {
            _ = plumbing.events.closed() => return,
            _ = tokio::time::sleep(RECONNECT_INTERVAL) => {}
        }
    }
}

/// Runs one connection: hands its write half to the writer, reads until it closes.
async fn serve(
    stream: TcpStream,
    peer: SocketAddr,
    id: u64,
    peers: mpsc::UnboundedSender<Peer>,
    plumbing: Plumbing,
) {
    if let Err(error) = stream.set_nodelay(true) {
        tracing::debug!(%error, %peer, "cannot disable Nagle");
    }
    let (reader, writer) = stream.into_split();
    if peers.send(Peer::Up(id, writer)).is_err() {
        return;
    }
    let peer = peer.to_string();
    if plumbing
        .event(LinkEvent::Connected { peer: peer.clone() })
        .await
    {
        read(reader, &plumbing).await;
    }
    // The writer may already be gone when the link is dropped; nothing left to tell then.
    let _ = peers.send(Peer::Down(id));
    plumbing.event(LinkEvent::Disconnected { peer }).await;
}

/// Reads one connection until end of stream, an error, or the link being dropped.
async fn read(mut reader: OwnedReadHalf, plumbing: &Plumbing) {
    let mut parser = FrameParser::new(plumbing.stats.clone());
    let mut buffer = vec![0; 4096];
    let mut frames = Vec::new();
    loop {
        let read = tokio::select! {
            _ = plumbing.events.closed() => return,
            read = reader.read(&mut buffer) => read,
        };
        match read {
            Ok(0) => return,
            Ok(len) => {
                if !plumbing
                    .deliver(&mut parser, &buffer[..len], &mut frames)
                    .await
                {
                    return;
                }
            }
            Err(error) => {
                tracing::debug!(%error, "tcp read error");
                return;
            }
        }
    }
}

/// Writes the queued frames to every open connection, those queued together in one write.
async fn write(
    mut queue: mpsc::Receiver<Outgoing>,
    mut peers: mpsc::UnboundedReceiver<Peer>,
    plumbing: Plumbing,
) {
    let mut open: HashMap<u64, OwnedWriteHalf> = HashMap::new();
    let mut batch = Batch::new(MAX_WRITE_BYTES);
    loop {
        tokio::select! {
            _ = plumbing.events.closed() => return,
            change = peers.recv() => match change {
                Some(Peer::Up(id, writer)) => {
                    open.insert(id, writer);
                }
                Some(Peer::Down(id)) => {
                    open.remove(&id);
                }
                None => return,
            },
            filled = batch.fill(&mut queue, std::future::pending()) => {
                if !filled {
                    return;
                }
                let mut sent = false;
                let mut failed = Vec::new();
                for (id, writer) in &mut open {
                    match tokio::time::timeout(WRITE_TIMEOUT, writer.write_all(batch.bytes())).await {
                        Ok(Ok(())) => sent = true,
                        Ok(Err(error)) => {
                            tracing::debug!(%error, "tcp write error");
                            failed.push(*id);
                        }
                        Err(_) => {
                            tracing::warn!("tcp peer stalled for {WRITE_TIMEOUT:?}; dropping it");
                            failed.push(*id);
                        }
                    }
                }
                for id in failed {
                    open.remove(&id);
                }
                batch.count(&plumbing.stats, sent);
            }
        }
    }
}
