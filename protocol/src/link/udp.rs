//! UDP links. `udpin` binds and answers every peer that has sent it a datagram; `udpout` sends to one host
//! from an ephemeral port and receives its answers. Each peer gets its own frame parser, so interleaved
//! datagrams from several peers never corrupt each other.

use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::sync::{Arc, Mutex};

use tokio::net::UdpSocket;
use tokio::sync::mpsc;

use super::{
    Batch, EVENT_QUEUE_LEN, Link, LinkError, LinkEvent, LinkOptions, Outgoing, Plumbing,
    SEND_QUEUE_FRAMES,
};
use crate::address::Address;
use crate::frame::FrameParser;
use crate::stats::LinkStats;

/// Largest datagram read at once (well above any MAVLink frame batch a sender would put in one datagram).
const MAX_DATAGRAM: usize = 65_536;

/// Largest datagram this link sends: frames queued together share one up to an Ethernet MTU less the IP
/// and UDP headers (a frame is at most 280 bytes).
pub const MAX_DATAGRAM_BYTES: usize = 1472;

/// Opens `udpin` or `udpout`.
pub(super) async fn open(address: &Address, options: &LinkOptions) -> Result<Link, LinkError> {
    let (bind_addr, peers) = match address {
        Address::UdpIn { .. } => (super::bind_target(address, options).await?, Vec::new()),
        _ => {
            let target = super::resolve(address).await?;
            let any_port = |ip: IpAddr| SocketAddr::new(ip, 0);
            let local = match target.ip() {
                ip if ip.is_loopback() => any_port(ip),
                IpAddr::V4(_) => any_port(IpAddr::V4(Ipv4Addr::UNSPECIFIED)),
                IpAddr::V6(_) => any_port(IpAddr::V6(Ipv6Addr::UNSPECIFIED)),
            };
            (local, vec![target])
        }
    };
    let socket = bind(bind_addr).map_err(|e| super::bind_error(address, bind_addr.port(), e))?;
    let local_addr = socket.local_addr().ok();
    let socket = Arc::new(socket);
    let stats = Arc::new(LinkStats::new());
    let (events_tx, events) = mpsc::channel(EVENT_QUEUE_LEN);
    let (queue_tx, queue) = mpsc::channel(SEND_QUEUE_FRAMES);
    let plumbing = Plumbing {
        events: events_tx,
        stats: stats.clone(),
    };
    let peers = Arc::new(Mutex::new(peers));
    tokio::spawn(read(socket.clone(), peers.clone(), plumbing.clone()));
    tokio::spawn(write(socket, peers, queue, plumbing));
    Ok(Link::assemble(address, events, queue_tx, stats, local_addr))
}

/// Kernel receive buffer asked for, bytes (Linux caps it at `net.core.rmem_max`, 4 MiB on the reference
/// machine). At `--speed max` a ground station takes thousands of small datagrams per wall second, and the
/// default buffer (≈ 200 of them) overflows the moment the process is descheduled for a few milliseconds.
const RECEIVE_BUFFER_BYTES: usize = 4 << 20;

/// A non-blocking UDP socket bound to `addr` with a [`RECEIVE_BUFFER_BYTES`] receive buffer (best effort: a
/// smaller one is kept if the system refuses).
fn bind(addr: SocketAddr) -> std::io::Result<UdpSocket> {
    let socket = socket2::Socket::new(
        socket2::Domain::for_address(addr),
        socket2::Type::DGRAM,
        Some(socket2::Protocol::UDP),
    )?;
    if let Err(error) = socket.set_recv_buffer_size(RECEIVE_BUFFER_BYTES) {
        tracing::debug!(%error, "udp receive buffer left at the system default");
    }
    socket.bind(&addr.into())?;
    socket.set_nonblocking(true)?;
    UdpSocket::from_std(socket.into())
}

/// Receives datagrams, remembers who sent them and delivers their frames. A sender becomes a peer — reported
/// as `Connected` and answered — with its first datagram that holds a valid frame: a stray datagram of
/// garbage from some other program is counted, never taken for a (re)connecting firmware.
async fn read(socket: Arc<UdpSocket>, peers: Arc<Mutex<Vec<SocketAddr>>>, plumbing: Plumbing) {
    let mut buffer = vec![0; MAX_DATAGRAM];
    // Each sender's parser, and whether it has been reported `Connected`.
    let mut senders: HashMap<SocketAddr, (FrameParser, bool)> = HashMap::new();
    let mut frames = Vec::new();
    loop {
        let received = tokio::select! {
            _ = plumbing.events.closed() => return,
            received = socket.recv_from(&mut buffer) => received,
        };
        let (len, peer) = match received {
            Ok(received) => received,
            // ICMP "port unreachable" from a peer that went away surfaces here on some systems: keep going.
            Err(error) => {
                tracing::debug!(%error, "udp receive error");
                continue;
            }
        };
        let (parser, connected) = senders
            .entry(peer)
            .or_insert_with(|| (FrameParser::datagrams(plumbing.stats.clone()), false));
        parser.push(&buffer[..len], &mut frames);
        if frames.is_empty() {
            continue;
        }
        if !*connected {
            *connected = true;
            {
                let mut known = peers.lock().unwrap_or_else(|p| p.into_inner());
                if !known.contains(&peer) {
                    known.push(peer);
                }
            }
            let event = LinkEvent::Connected {
                peer: peer.to_string(),
            };
            if !plumbing.event(event).await {
                return;
            }
        }
        if !plumbing.forward(&mut frames).await {
            return;
        }
    }
}

/// Sends the queued frames to every known peer, those queued together in one datagram.
async fn write(
    socket: Arc<UdpSocket>,
    peers: Arc<Mutex<Vec<SocketAddr>>>,
    mut queue: mpsc::Receiver<Outgoing>,
    plumbing: Plumbing,
) {
    let mut targets = Vec::new();
    let mut batch = Batch::new(MAX_DATAGRAM_BYTES);
    while batch.fill(&mut queue, plumbing.events.closed()).await {
        targets.clear();
        targets.extend(
            peers
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .iter()
                .copied(),
        );
        let mut sent = false;
        for target in &targets {
            match socket.send_to(batch.bytes(), target).await {
                Ok(_) => sent = true,
                Err(error) => tracing::debug!(%error, %target, "udp send error"),
            }
        }
        batch.count(&plumbing.stats, sent);
    }
}
