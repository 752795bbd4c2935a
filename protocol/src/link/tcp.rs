//! TCP links. `tcpin` listens and admits the connections its [`PeerPolicy`] allows ([`super::peers`]:
//! ground stations as they connect, up to a bound; on the firmware link, one connection that speaks like a
//! firmware, others held), accepting new ones whenever they come (PX4 SITL reconnects after a restart);
//! `tcpout` connects, retrying every [`RECONNECT_INTERVAL`] until the server answers, and again after it
//! drops. Nagle is off: lockstep traffic is one small frame each way per step.
//!
//! One task per link keeps the peer table: it takes new connections, the frames each connection's reader
//! parsed, and the batches queued for sending. Each admitted connection has a reader (its own frame parser)
//! and a writer with a queue of its own of at most [`PEER_QUEUE_BATCHES`] batches. The table writes a batch
//! to a served connection itself when nothing is queued for it and the socket takes it whole (the lockstep
//! case: one small write per step, with no task hop, copy or timer); what the socket does not take goes to
//! the queue, without waiting. A connection whose queue is full, or whose queued write stalls for
//! [`WRITE_TIMEOUT`], is dropped (reported as refused, then `Disconnected`). So a ground station that stops
//! reading never holds up the others or the loop that sends.

use std::fmt;
use std::io;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use tokio::io::AsyncReadExt;
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;
use tokio::time::Instant;

use super::peers::{Peers, Transport};
use super::{
    Batch, EVENT_QUEUE_LEN, Link, LinkError, LinkEvent, LinkOptions, Outgoing, PeerPolicy,
    Plumbing, SEND_QUEUE_FRAMES,
};
use crate::address::Address;
use crate::frame::{Frame, FrameParser};
use crate::stats::LinkStats;

/// How long `tcpout` waits between connection attempts.
pub const RECONNECT_INTERVAL: Duration = Duration::from_millis(250);

/// Most bytes of queued frames written to a connection at once.
pub const MAX_WRITE_BYTES: usize = 4096;

/// How long a write to one connection may take before that connection is dropped.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

/// Batches (each at most [`MAX_WRITE_BYTES`]) a connection's writer queues before the connection counts
/// as not reading and is dropped.
pub const PEER_QUEUE_BATCHES: usize = 64;

/// Kernel send buffer of each connection, bytes. Loopback needs little; the autotuned default (up to
/// 4 MiB) would let a ground station that stopped reading fall minutes behind before it is noticed.
pub const SEND_BUFFER_BYTES: usize = 64 << 10;

/// A connection, as the peer table knows it: its number on this link and the peer's address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Connection {
    id: u64,
    peer: SocketAddr,
}

impl fmt::Display for Connection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.peer.fmt(f)
    }
}

/// A connection just opened, on its way to the table.
struct Opened {
    stream: TcpStream,
    peer: SocketAddr,
    /// Dropped when the connection is closed (`tcpout` then connects again).
    closed: Option<oneshot::Sender<()>>,
}

/// What a connection's reader and writer tell the table.
enum FromConnection {
    Frames(Connection, Vec<Frame>),
    Closed(Connection),
    Stalled(Connection),
}

/// An admitted connection's tasks and queue; dropping it stops both tasks, which closes the connection.
struct Served {
    /// The socket's write half, shared by the table (direct writes) and the writer task (queued ones).
    socket: Arc<OwnedWriteHalf>,
    queue: mpsc::Sender<Arc<[u8]>>,
    /// Batches handed to the writer task and not yet written: while any are, the table queues behind them.
    queued: Arc<AtomicUsize>,
    reader: JoinHandle<()>,
    writer: JoinHandle<()>,
    _closed: Option<oneshot::Sender<()>>,
}

/// What became of a batch sent to one connection.
enum Sent {
    /// Written, or queued for the writer task.
    Taken,
    /// The writer's queue is full: the peer stopped reading.
    QueueFull,
    /// The writer has ended: its `Closed` or `Stalled` is on the way.
    Gone,
    /// The socket failed the write.
    Failed,
}

impl Served {
    /// Writes `bytes` at once if nothing is queued and the socket takes them; queues what it does not.
    fn send(&self, bytes: &[u8], connection: Connection) -> Sent {
        let mut rest = bytes;
        if self.queued.load(Ordering::Acquire) == 0 {
            match self.socket.try_write(rest) {
                Ok(written) if written == rest.len() => return Sent::Taken,
                Ok(written) => rest = &rest[written..],
                Err(error) if error.kind() == io::ErrorKind::WouldBlock => {}
                Err(error) => {
                    tracing::debug!(%error, %connection, "tcp write error");
                    return Sent::Failed;
                }
            }
        }
        self.queued.fetch_add(1, Ordering::AcqRel);
        match self.queue.try_send(Arc::from(rest)) {
            Ok(()) => Sent::Taken,
            Err(error) => {
                self.queued.fetch_sub(1, Ordering::AcqRel);
                match error {
                    mpsc::error::TrySendError::Full(_) => Sent::QueueFull,
                    mpsc::error::TrySendError::Closed(_) => Sent::Gone,
                }
            }
        }
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        self.reader.abort();
        self.writer.abort();
    }
}

/// Opens `tcpin` or `tcpout`.
pub(super) async fn open(address: &Address, options: &LinkOptions) -> Result<Link, LinkError> {
    let (plumbing, events) = Plumbing::new();
    let stats = plumbing.stats.clone();
    let (queue_tx, queue) = mpsc::channel(SEND_QUEUE_FRAMES);
    let (opened_tx, opened) = mpsc::channel(16);
    let local_addr = match address {
        Address::TcpIn { .. } => {
            let bind_addr = super::bind_target(address, options).await?;
            let listener = TcpListener::bind(bind_addr)
                .await
                .map_err(|e| super::bind_error(address, bind_addr.port(), e))?;
            let local_addr = listener.local_addr().ok();
            tokio::spawn(accept(listener, opened_tx));
            local_addr
        }
        _ => {
            let target = super::resolve(address).await?;
            tokio::spawn(connect(target, opened_tx));
            None
        }
    };
    tokio::spawn(keep_table(options.peers, opened, queue, plumbing));
    Ok(Link::assemble(address, events, queue_tx, stats, local_addr))
}

/// Accepts connections for as long as the link lives.
async fn accept(listener: TcpListener, opened: mpsc::Sender<Opened>) {
    loop {
        let accepted = tokio::select! {
            () = opened.closed() => return,
            accepted = listener.accept() => accepted,
        };
        match accepted {
            Ok((stream, peer)) => {
                let opened_one = Opened {
                    stream,
                    peer,
                    closed: None,
                };
                if opened.send(opened_one).await.is_err() {
                    return;
                }
            }
            Err(error) => {
                tracing::warn!(%error, "tcp accept failed");
                tokio::time::sleep(RECONNECT_INTERVAL).await;
            }
        }
    }
}

/// Connects, hands the connection to the table, waits until it is closed, and connects again.
async fn connect(target: SocketAddr, opened: mpsc::Sender<Opened>) {
    loop {
        let connected = tokio::select! {
            () = opened.closed() => return,
            connected = TcpStream::connect(target) => connected,
        };
        match connected {
            Ok(stream) => {
                let (closed, gone) = oneshot::channel();
                let opened_one = Opened {
                    stream,
                    peer: target,
                    closed: Some(closed),
                };
                if opened.send(opened_one).await.is_err() {
                    return;
                }
                // Err once the table has dropped the connection.
                let _ = gone.await;
            }
            Err(error) => tracing::trace!(%error, %target, "tcp connect failed, retrying"),
        }
        tokio::select! {
            () = opened.closed() => return,
            () = tokio::time::sleep(RECONNECT_INTERVAL) => {}
        }
    }
}

/// Keeps the peer table: admits connections, delivers the frames of served ones, sends each batch to
/// every served connection's queue, drops the ones that stopped reading, and does the table's expiries.
async fn keep_table(
    policy: PeerPolicy,
    mut opened: mpsc::Receiver<Opened>,
    mut queue: mpsc::Receiver<Outgoing>,
    plumbing: Plumbing,
) {
    let mut peers: Peers<Connection, Served> =
        Peers::new(policy, Transport::Stream, plumbing.stats.clone());
    let (from_tx, mut from_connections) = mpsc::channel(EVENT_QUEUE_LEN);
    let mut batch = Batch::new(MAX_WRITE_BYTES);
    let mut next_id = 0;
    let mut out = Vec::new();
    loop {
        let tick = peers.next_tick();
        tokio::select! {
            _ = plumbing.events.closed() => return,
            opened_one = opened.recv() => {
                let Some(opened_one) = opened_one else {
                    return;
                };
                next_id += 1;
                let connection = Connection { id: next_id, peer: opened_one.peer };
                let served = start(connection, opened_one, &from_tx, &plumbing.stats);
                peers.admit(connection, served, Instant::now(), &mut out);
            }
            from = from_connections.recv() => {
                let now = Instant::now();
                match from {
                    Some(FromConnection::Frames(connection, frames)) => {
                        for frame in frames {
                            if peers.frame_on(connection, &frame, now, &mut out) {
                                out.push(LinkEvent::Frame(Box::new(frame)));
                            }
                        }
                    }
                    Some(FromConnection::Closed(connection)) => peers.remove(connection, now, &mut out),
                    Some(FromConnection::Stalled(connection)) => {
                        tracing::warn!(%connection, "tcp peer stalled for {WRITE_TIMEOUT:?}; dropping it");
                        peers.drop_stalled(connection, now, &mut out);
                    }
                    None => return,
                }
            }
            filled = batch.fill(&mut queue, std::future::pending()) => {
                if !filled {
                    return;
                }
                let mut sent = false;
                let (mut stalled, mut failed) = (Vec::new(), Vec::new());
                for (connection, served) in peers.served() {
                    match served.send(batch.bytes(), connection) {
                        Sent::Taken => sent = true,
                        Sent::QueueFull => stalled.push(connection),
                        Sent::Gone => {}
                        Sent::Failed => failed.push(connection),
                    }
                }
                let now = Instant::now();
                for connection in stalled {
                    tracing::warn!(%connection, "tcp peer's send queue is full; dropping it");
                    peers.drop_stalled(connection, now, &mut out);
                }
                for connection in failed {
                    peers.remove(connection, now, &mut out);
                }
                batch.count(&plumbing.stats, sent);
            }
            () = super::sleep_until(tick) => {}
        }
        // Everything the connections handed over is handled: silence is judged from here.
        if from_connections.is_empty() {
            let now = Instant::now();
            peers.caught_up(now);
            peers.tick(now, &mut out);
        }
        if !plumbing.report(&mut out).await {
            return;
        }
    }
}

/// Starts a connection's reader and writer.
fn start(
    connection: Connection,
    opened: Opened,
    to_table: &mpsc::Sender<FromConnection>,
    stats: &Arc<LinkStats>,
) -> Served {
    let stream = opened.stream;
    if let Err(error) = stream.set_nodelay(true) {
        tracing::debug!(%error, %connection, "cannot disable Nagle");
    }
    if let Err(error) = socket2::SockRef::from(&stream).set_send_buffer_size(SEND_BUFFER_BYTES) {
        tracing::debug!(%error, %connection, "tcp send buffer left at the system default");
    }
    let (reader, writer) = stream.into_split();
    let socket = Arc::new(writer);
    let (queue, batches) = mpsc::channel(PEER_QUEUE_BATCHES);
    let queued = Arc::new(AtomicUsize::new(0));
    let writer = Writer {
        connection,
        socket: socket.clone(),
        queued: queued.clone(),
    };
    Served {
        socket,
        queue,
        queued,
        reader: tokio::spawn(read(
            connection,
            reader,
            FrameParser::new(stats.clone()),
            to_table.clone(),
        )),
        writer: tokio::spawn(writer.write(batches, to_table.clone())),
        _closed: opened.closed,
    }
}

/// Reads one connection until end of stream or an error, handing its frames to the table.
async fn read(
    connection: Connection,
    mut reader: OwnedReadHalf,
    mut parser: FrameParser,
    to_table: mpsc::Sender<FromConnection>,
) {
    let mut buffer = vec![0; 4096];
    loop {
        match reader.read(&mut buffer).await {
            Ok(0) => break,
            Ok(len) => {
                let mut frames = Vec::new();
                parser.push(&buffer[..len], &mut frames);
                if !frames.is_empty()
                    && to_table
                        .send(FromConnection::Frames(connection, frames))
                        .await
                        .is_err()
                {
                    return;
                }
            }
            Err(error) => {
                tracing::debug!(%error, %connection, "tcp read error");
                break;
            }
        }
    }
    let _ = to_table.send(FromConnection::Closed(connection)).await;
}

/// One connection's writer task: what the socket did not take at once.
struct Writer {
    connection: Connection,
    socket: Arc<OwnedWriteHalf>,
    queued: Arc<AtomicUsize>,
}

impl Writer {
    /// Writes the queued batches in order; tells the table when a write fails or stalls.
    async fn write(
        self,
        mut batches: mpsc::Receiver<Arc<[u8]>>,
        to_table: mpsc::Sender<FromConnection>,
    ) {
        let connection = self.connection;
        while let Some(bytes) = batches.recv().await {
            let told = match tokio::time::timeout(WRITE_TIMEOUT, self.write_all(&bytes)).await {
                Ok(Ok(())) => {
                    self.queued.fetch_sub(1, Ordering::AcqRel);
                    continue;
                }
                Ok(Err(error)) => {
                    tracing::debug!(%error, %connection, "tcp write error");
                    FromConnection::Closed(connection)
                }
                Err(_) => FromConnection::Stalled(connection),
            };
            let _ = to_table.send(told).await;
            return;
        }
    }

    async fn write_all(&self, mut bytes: &[u8]) -> io::Result<()> {
        while !bytes.is_empty() {
            self.socket.writable().await?;
            match self.socket.try_write(bytes) {
                Ok(written) => bytes = &bytes[written..],
                Err(error) if error.kind() == io::ErrorKind::WouldBlock => {}
                Err(error) => return Err(error),
            }
        }
        Ok(())
    }
}
