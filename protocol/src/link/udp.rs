//! UDP links. `udpin` binds and serves the senders its [`PeerPolicy`] admits ([`super::peers`]: ground
//! stations once they send a frame whose CRC checked; on the firmware link, one sender that speaks like a
//! firmware). `udpout` sends to one host from an ephemeral port of a socket connected to that host, so the
//! kernel delivers only its datagrams: a stranger writing to the port is never heard, let alone answered.
//! Each peer in the table has its own frame parser, so interleaved datagrams of several peers never corrupt
//! each other; all other senders share one that counts their faults but tracks no sequence numbers.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::sync::{Arc, Mutex};

use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tokio::time::Instant;

use super::peers::{Peers, Transport};
use super::{
    Batch, Events, Link, LinkError, LinkEvent, LinkOptions, Outgoing, PeerPolicy, Plumbing,
    SEND_QUEUE_FRAMES, SendPath,
};
use crate::address::Address;
use crate::frame::FrameParser;

/// Largest datagram read at once (well above any MAVLink frame batch a sender would put in one datagram).
const MAX_DATAGRAM: usize = 65_536;

/// Largest datagram this link sends: frames queued together share one up to an Ethernet MTU less the IP
/// and UDP headers (a frame is at most 280 bytes).
pub const MAX_DATAGRAM_BYTES: usize = 1472;

/// Where a link's datagrams go.
#[derive(Debug, Clone)]
enum Targets {
    /// `udpin`: the peers its table serves, kept up to date by the reader.
    Served(Arc<Mutex<Vec<SocketAddr>>>),
    /// `udpout`: the host the socket is connected to.
    Connected,
}

/// Opens `udpin` or `udpout`.
pub(super) async fn open(address: &Address, options: &LinkOptions) -> Result<Link, LinkError> {
    let socket = match address {
        Address::UdpIn { .. } => {
            let bind_addr = super::bind_target(address, options).await?;
            bind(bind_addr).map_err(|e| super::bind_error(address, bind_addr.port(), e))?
        }
        _ => {
            let target = super::resolve(address).await?;
            if !target.ip().is_loopback() && !options.allow_non_loopback {
                return Err(LinkError::NonLoopbackBind {
                    address: address.to_string(),
                });
            }
            let any_port = |ip: IpAddr| SocketAddr::new(ip, 0);
            let local = match target.ip() {
                ip if ip.is_loopback() => any_port(ip),
                IpAddr::V4(_) => any_port(IpAddr::V4(Ipv4Addr::UNSPECIFIED)),
                IpAddr::V6(_) => any_port(IpAddr::V6(Ipv6Addr::UNSPECIFIED)),
            };
            let socket = bind(local).map_err(|e| super::bind_error(address, 0, e))?;
            socket
                .connect(target)
                .await
                .map_err(|cause| LinkError::Socket {
                    address: address.to_string(),
                    cause,
                })?;
            socket
        }
    };
    let targets = match address {
        Address::UdpIn { .. } => Targets::Served(Arc::default()),
        _ => Targets::Connected,
    };
    let local_addr = socket.local_addr().ok();
    let socket = Arc::new(socket);
    let (plumbing, events) = Plumbing::new();
    let stats = plumbing.stats.clone();
    let (queue_tx, queue) = mpsc::channel(SEND_QUEUE_FRAMES);
    tokio::spawn(read(
        socket.clone(),
        targets.clone(),
        options.peers,
        plumbing.clone(),
    ));
    tokio::spawn(write(socket, targets, queue, plumbing));
    Ok(Link::assemble(
        address,
        Events::Queue(events),
        SendPath::Queue(queue_tx),
        stats,
        local_addr,
    ))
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

/// Receives datagrams and passes each sender's frames through the peer table: frames of served peers are
/// delivered, the table's changes reported, and `udpin`'s targets kept up to date. Whenever the socket is
/// empty the table is told it has caught up (and does what is due): a firmware's silence is judged only
/// against such moments, never from inside a backlog.
async fn read(socket: Arc<UdpSocket>, targets: Targets, policy: PeerPolicy, plumbing: Plumbing) {
    let mut peers: Peers<SocketAddr, FrameParser> =
        Peers::new(policy, Transport::Datagrams, plumbing.stats.clone());
    let mut strangers = FrameParser::datagrams(plumbing.stats.clone());
    strangers.track_sequences(false);
    let mut buffer = vec![0; MAX_DATAGRAM];
    let mut frames = Vec::new();
    let mut out = Vec::new();
    loop {
        match socket.try_recv_from(&mut buffer) {
            Ok((len, peer)) => {
                let parser = match peers.state_mut(peer) {
                    Some(parser) => parser,
                    None => &mut strangers,
                };
                parser.push(&buffer[..len], &mut frames);
                let now = Instant::now();
                for frame in frames.drain(..) {
                    let new_parser = || FrameParser::datagrams(plumbing.stats.clone());
                    if peers.frame(peer, &frame, now, new_parser, &mut out) {
                        out.push(LinkEvent::Frame(Box::new(frame)));
                    }
                }
            }
            Err(error) if error.kind() == std::io::ErrorKind::WouldBlock => {
                let now = Instant::now();
                peers.caught_up(now);
                peers.tick(now, &mut out);
                if !publish(&mut peers, &targets, &plumbing, &mut out).await {
                    return;
                }
                let tick = peers.next_tick();
                tokio::select! {
                    _ = plumbing.events.closed() => return,
                    readable = socket.readable() => {
                        if let Err(error) = readable {
                            tracing::debug!(%error, "udp socket not readable");
                        }
                    }
                    () = super::sleep_until(tick) => {}
                }
                continue;
            }
            // ICMP "port unreachable" from a peer that went away surfaces here on some systems: keep going.
            Err(error) => tracing::trace!(%error, "udp receive"),
        }
        if !publish(&mut peers, &targets, &plumbing, &mut out).await {
            return;
        }
        // A flood keeps the socket full: let the runtime's other tasks have their turn.
        tokio::task::consume_budget().await;
    }
}

/// Brings `udpin`'s targets up to date when the table changed, and reports `out`; false once the link has
/// been dropped.
async fn publish(
    peers: &mut Peers<SocketAddr, FrameParser>,
    targets: &Targets,
    plumbing: &Plumbing,
    out: &mut Vec<LinkEvent>,
) -> bool {
    let changed = out.iter().any(|e| !matches!(e, LinkEvent::Frame(_)));
    if let (true, Targets::Served(served)) = (changed, targets) {
        let mut served = served.lock().unwrap_or_else(|p| p.into_inner());
        served.clear();
        served.extend(peers.served().map(|(peer, _)| peer));
    }
    plumbing.report(out).await
}

/// Sends the queued frames to every target, those queued together in one datagram.
async fn write(
    socket: Arc<UdpSocket>,
    targets: Targets,
    mut queue: mpsc::Receiver<Outgoing>,
    plumbing: Plumbing,
) {
    let mut to: Vec<SocketAddr> = Vec::new();
    let mut batch = Batch::new(MAX_DATAGRAM_BYTES);
    while batch.fill(&mut queue, plumbing.events.closed()).await {
        let sent = match &targets {
            Targets::Connected => match socket.send(batch.bytes()).await {
                Ok(_) => true,
                Err(error) => {
                    tracing::debug!(%error, "udp send error");
                    false
                }
            },
            Targets::Served(served) => {
                to.clear();
                to.extend(served.lock().unwrap_or_else(|p| p.into_inner()).iter());
                let mut sent = false;
                for target in &to {
                    match socket.send_to(batch.bytes(), target).await {
                        Ok(_) => sent = true,
                        Err(error) => tracing::debug!(%error, %target, "udp send error"),
                    }
                }
                sent
            }
        };
        batch.count(&plumbing.stats, sent);
    }
}
