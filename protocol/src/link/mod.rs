//! Links: one async API over UDP, TCP, serial and an in-process pair.
//!
//! [`Link::open`] starts the link's tasks on the current tokio runtime and returns at once (a `tcpout` link
//! keeps trying to connect in the background, like PX4). Received frames and peer events come out of
//! [`Link::recv`]; frames go in through a [`LinkSender`], which never blocks: it queues, or on TCP writes
//! what the socket takes at once. A TCP link's peer table lives in the [`Link`] and does its work (admits,
//! reads, expiries) as the link is received from, in the receiver's own task: its owner keeps receiving, as
//! every owner of a link does to hear it. Dropping the [`Link`] stops its tasks and closes its sockets.
//!
//! - [`peers`]: who a socket link serves — [`PeerPolicy::Many`] (ground stations: every peer, bounded,
//!   UDP ones expiring) or [`PeerPolicy::Firmware`] (one firmware, taken over only by a sender that speaks
//!   like one once the one served has fallen silent; others held or refused and reported as
//!   [`LinkEvent::Refused`]).
//! - [`udp`]: `udpin` serves the senders its policy admits; `udpout` sends to one host from a socket
//!   connected to it (only that host is heard). Frames queued together leave in one datagram of at most
//!   [`udp::MAX_DATAGRAM_BYTES`], as PX4 sends its streams.
//! - [`tcp`]: `tcpin` accepts clients its policy admits; `tcpout` retries until connected. Frames queued
//!   together leave in one write, which the sender makes itself; what a connection's socket does not take
//!   waits in that connection's own bounded queue and writer, so one that stops reading is dropped without
//!   holding up the others.
//! - On both, a frame queued with [`LinkSender::send_with_next`] waits for the next frame queued with
//!   [`LinkSender::send`] and leaves with it.
//! - [`serial`]: a serial device through `serialport`, with an optional line-rate model (baud/10 bytes/s);
//!   its one peer is the device.
//! - [`Link::pair`]: two links joined in process, frames handed over as they are (no bytes, no parser).

pub mod peers;
pub mod serial;
pub mod tcp;
pub mod udp;

pub use peers::{PeerPolicy, Refusal};

use std::net::SocketAddr;
use std::sync::Arc;

use mavlink::Message as _;
use mavlink::dialects::common::MavMessage;
use thiserror::Error;
use tokio::sync::mpsc;

use crate::address::Address;
use crate::frame::Frame;
use crate::stats::LinkStats;

/// Frames a [`LinkSender`] of a UDP or serial link queues before [`LinkSender::send`] reports
/// [`LinkError::QueueFull`] (a TCP sender writes itself; a connection whose own queue is full is dropped).
pub const SEND_QUEUE_FRAMES: usize = 1024;

/// Events a UDP, serial or in-process link buffers for [`Link::recv`] before its sender waits (serial) or
/// drops (UDP, in-process).
pub const EVENT_QUEUE_LEN: usize = 4096;

/// How a link is opened.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkOptions {
    /// Serial only: limit what is written to baud/10 bytes per second (8N1), so a pty behaves like the line.
    pub bandwidth_model: bool,
    /// Allow `udpin`/`tcpin` to bind, and `udpout` to send from, an address other than loopback (off: the
    /// bench stays on this machine).
    pub allow_non_loopback: bool,
    /// Who a UDP or TCP link serves ([`PeerPolicy::Many`] unless told otherwise).
    pub peers: PeerPolicy,
}

/// What a link reports.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkEvent {
    /// A frame arrived (already counted in the link's statistics). Boxed: a [`Frame`] is some 320 bytes,
    /// which every queue it passes through would otherwise copy four times.
    Frame(Box<Frame>),
    /// The link serves a new peer: a TCP client or server, a UDP sender's first frame whose CRC checked, a
    /// serial device (re)opened; on a [`PeerPolicy::Firmware`] link, a sender that spoke like a firmware and
    /// took over.
    Connected {
        /// The peer: socket address or device path.
        peer: String,
    },
    /// A peer the link served went away: a TCP connection closed, a UDP ground station silent for
    /// [`peers::PEER_EXPIRY`], or a serial device failed.
    Disconnected {
        /// The peer: socket address or device path.
        peer: String,
    },
    /// The link held a peer, turned it away or dropped it ([`PeerPolicy`]); counted in `peers_refused`,
    /// reported at most [`peers::REFUSALS_PER_S`] times a second.
    Refused {
        /// The peer's socket address.
        peer: String,
        /// Why.
        reason: Refusal,
    },
}

/// Why a link could not be opened or a frame not queued. Every message names the address, port or path.
#[derive(Debug, Error)]
pub enum LinkError {
    /// The port is taken by another socket.
    #[error(
        "port {port} in use ({address}): is another simulator, PX4 instance or ground station running?"
    )]
    PortInUse {
        /// The link address.
        address: String,
        /// The port that is taken.
        port: u16,
    },
    /// A listener would bind, or `udpout` send from, a non-loopback address without
    /// [`LinkOptions::allow_non_loopback`].
    #[error(
        "refusing to bind {address}: not a loopback address (use 127.0.0.1, ::1 or localhost, or allow \
         non-loopback binds explicitly)"
    )]
    NonLoopbackBind {
        /// The link address.
        address: String,
    },
    /// The host name did not resolve.
    #[error("cannot resolve the host of {address}: {cause}")]
    Resolve {
        /// The link address.
        address: String,
        /// The resolver's error (said in the message, so not a `source()` too).
        cause: std::io::Error,
    },
    /// Another socket error while binding or setting up.
    #[error("cannot open {address}: {cause}")]
    Socket {
        /// The link address.
        address: String,
        /// The socket error (said in the message, so not a `source()` too).
        cause: std::io::Error,
    },
    /// The serial device does not exist.
    #[error(
        "serial device {path} not found (is the board plugged in? on Windows use e.g. serial:COM3:921600)"
    )]
    SerialNotFound {
        /// The device path.
        path: String,
    },
    /// The serial device is locked by another program.
    #[error(
        "serial device {path} is busy: is a ground station (QGroundControl, MAVProxy) holding it?"
    )]
    SerialBusy {
        /// The device path.
        path: String,
    },
    /// No permission to open the serial device.
    #[error("no permission to open serial device {path} (on Linux, join the `dialout` group)")]
    SerialPermission {
        /// The device path.
        path: String,
    },
    /// Another error while opening or configuring the serial device.
    #[error("cannot open serial device {path}: {cause}")]
    Serial {
        /// The device path.
        path: String,
        /// The driver's error (said in the message, so not a `source()` too).
        cause: serialport::Error,
    },
    /// The send queue is full: the link cannot keep up (a serial line at its baud rate, a stalled peer).
    #[error(
        "send queue of {address} is full ({SEND_QUEUE_FRAMES} frames): the link cannot keep up"
    )]
    QueueFull {
        /// The link address.
        address: String,
    },
    /// The link has shut down.
    #[error("link {address} is closed")]
    Closed {
        /// The link address.
        address: String,
    },
}

/// An open link. Dropping it stops its tasks.
#[derive(Debug)]
pub struct Link {
    address: Address,
    events: Events,
    sender: LinkSender,
    local_addr: Option<SocketAddr>,
}

/// Where a link's events come from.
#[derive(Debug)]
pub(crate) enum Events {
    /// The queue the link's tasks or threads report to (UDP, serial, in-process).
    Queue(mpsc::Receiver<LinkEvent>),
    /// The peer table itself, driven by the link's receiving (TCP).
    Table(Box<tcp::Table>),
}

/// The sending half of a link: `Clone + Send`, queues (or on TCP writes) frames and never blocks.
#[derive(Debug, Clone)]
pub struct LinkSender {
    address: Arc<str>,
    stats: Arc<LinkStats>,
    path: SendPath,
}

#[derive(Debug, Clone)]
pub(crate) enum SendPath {
    /// Raw frame bytes for the link's writer task or thread (UDP, serial).
    Queue(mpsc::Sender<Outgoing>),
    /// Written by the sender itself, to every connection the table serves (TCP).
    Tcp(Arc<tcp::Outbox>),
    /// The other end of an in-process pair.
    Pair(Arc<PairEnd>),
}

/// Where an in-process link's frames arrive: the receiving link's counters and event queue.
#[derive(Debug)]
pub(crate) struct PairEnd {
    stats: Arc<LinkStats>,
    events: mpsc::Sender<LinkEvent>,
}

impl PairEnd {
    /// Counts `frame` as the receiving link's parser would have counted its bytes, and says whether the
    /// parser would have passed it on: `frames_in` and `bytes_in` for every frame delivered, a signed frame
    /// counted and dropped (no pair end lets signed frames through), an unknown message id or an undecodable
    /// payload counted like a wire frame's. Nothing is lost or corrupted between the ends, so there are no CRC
    /// errors, skipped bytes or sequence gaps to count (a frame the queue cannot take is `frames_unsent` at
    /// the sender).
    fn admit(&self, frame: &Frame) -> bool {
        self.stats.add_bytes_in(frame.raw.len());
        if frame.signed {
            self.stats.add_signed_frame();
            return false;
        }
        if frame.message.is_none() {
            if MavMessage::default_message_from_id(frame.msg_id).is_some() {
                self.stats.add_decode_error();
            } else {
                self.stats.add_unknown_msg_id();
            }
        }
        true
    }
}

/// A frame's bytes on their way to a link's writer.
#[derive(Debug, Clone)]
pub(crate) struct Outgoing {
    /// The frame's bytes.
    pub(crate) raw: Arc<[u8]>,
    /// Queued by [`LinkSender::send_with_next`].
    pub(crate) may_wait: bool,
}

impl LinkSender {
    /// Queues a frame's raw bytes for sending (on TCP, writes them to every served connection that takes
    /// them). Counted in `frames_out` once written; when the queue is full the frame is dropped, counted in
    /// `frames_unsent` and [`LinkError::QueueFull`] returned.
    pub fn send(&self, frame: &Frame) -> Result<(), LinkError> {
        self.queue(frame, false)
    }

    /// [`send`](Self::send) for a frame nobody waits on (telemetry passed on to a ground station): on UDP
    /// and TCP it waits for the next frame queued with `send` and leaves with it, in one datagram or write
    /// (or once a datagram's worth has gathered), so that a loop at hundreds of times real time does not
    /// send to, and wake, a ground station every cycle. Serial and in-process links send it at once.
    pub fn send_with_next(&self, frame: &Frame) -> Result<(), LinkError> {
        self.queue(frame, true)
    }

    /// [`send`](Self::send) for a frame passed on from another link: queued only while at least half the
    /// queue is free, so traffic from elsewhere never crowds out the link's own frames (a ground station
    /// flooding the firmware must not cost it its sensors). Otherwise dropped, counted in `frames_unsent`,
    /// and [`LinkError::QueueFull`] returned.
    pub fn send_spare(&self, frame: &Frame) -> Result<(), LinkError> {
        let free = match &self.path {
            SendPath::Queue(queue) => queue.capacity() * 2 >= queue.max_capacity(),
            SendPath::Pair(end) => end.events.capacity() * 2 >= end.events.max_capacity(),
            SendPath::Tcp(outbox) => outbox.spare(),
        };
        if !free {
            self.stats.add_frame_unsent();
            return Err(LinkError::QueueFull {
                address: self.address.to_string(),
            });
        }
        self.queue(frame, false)
    }

    fn queue(&self, frame: &Frame, may_wait: bool) -> Result<(), LinkError> {
        match &self.path {
            SendPath::Queue(queue) => match queue.try_send(Outgoing {
                raw: frame.raw.clone(),
                may_wait,
            }) {
                Ok(()) => Ok(()),
                Err(mpsc::error::TrySendError::Full(_)) => {
                    self.stats.add_frame_unsent();
                    Err(LinkError::QueueFull {
                        address: self.address.to_string(),
                    })
                }
                Err(mpsc::error::TrySendError::Closed(_)) => {
                    self.stats.add_frame_unsent();
                    Err(self.closed())
                }
            },
            SendPath::Tcp(outbox) => {
                let next = Outgoing {
                    raw: frame.raw.clone(),
                    may_wait,
                };
                if outbox.send(next) {
                    Ok(())
                } else {
                    self.stats.add_frame_unsent();
                    Err(self.closed())
                }
            }
            SendPath::Pair(end) => {
                if end.events.is_closed() {
                    self.stats.add_frame_unsent();
                    return Err(self.closed());
                }
                if end.events.capacity() == 0 {
                    self.stats.add_frame_unsent();
                    return Err(LinkError::QueueFull {
                        address: self.address.to_string(),
                    });
                }
                self.stats.add_frame_out(frame.raw.len());
                if end.admit(frame) {
                    // Capacity was checked above; a concurrent sender may still fill the queue first.
                    if end
                        .events
                        .try_send(LinkEvent::Frame(Box::new(frame.clone())))
                        .is_err()
                    {
                        self.stats.add_frame_unsent();
                    } else {
                        end.stats.add_frame_in();
                    }
                }
                Ok(())
            }
        }
    }

    /// The counters of the link this sender belongs to.
    pub fn stats(&self) -> Arc<LinkStats> {
        self.stats.clone()
    }

    fn closed(&self) -> LinkError {
        LinkError::Closed {
            address: self.address.to_string(),
        }
    }
}

/// The frames a writer sends in one write: the next queued frame and those already queued behind it, up to
/// a size limit. One datagram or one `write` instead of one per frame (two to four frames queue up at once
/// in a loop period: the sensor message and the telemetry due with it), as PX4 sends its streams. Frames
/// queued with [`LinkSender::send_with_next`] wait in the batch for one that may not wait.
pub(crate) struct Batch {
    limit_bytes: usize,
    bytes: Vec<u8>,
    frames: usize,
    /// Holds a frame that may not wait, or is full: it goes out once the queue is empty.
    ready: bool,
    /// The frame that did not fit: the first of the next batch.
    held: Option<Outgoing>,
}

impl Batch {
    /// An empty batch of at most `limit_bytes` (a single larger frame still goes alone).
    pub(crate) fn new(limit_bytes: usize) -> Self {
        Self {
            limit_bytes,
            bytes: Vec::with_capacity(limit_bytes),
            frames: 0,
            ready: false,
            held: None,
        }
    }

    /// Waits until the batch is ready to go: the next frame and those queued behind it while they fit,
    /// and while all of these may wait, the frames after them until one that may not wait arrives or the
    /// limit is reached. False once the queue is closed (or `closed` completes) with nothing to send.
    /// Cancel-safe: what the batch has taken stays in it until [`Batch::count`] empties it.
    pub(crate) async fn fill(
        &mut self,
        queue: &mut mpsc::Receiver<Outgoing>,
        closed: impl Future<Output = ()>,
    ) -> bool {
        let mut closed = std::pin::pin!(closed);
        if self.frames == 0
            && let Some(held) = self.held.take()
        {
            self.take(held);
        }
        loop {
            while self.held.is_none() {
                match queue.try_recv() {
                    Ok(next) => self.take(next),
                    Err(_) => break,
                }
            }
            if self.ready {
                return true;
            }
            tokio::select! {
                () = &mut closed => return self.frames > 0,
                next = queue.recv() => match next {
                    Some(next) => self.take(next),
                    None => return self.frames > 0,
                },
            }
        }
    }

    /// Adds `next` and hands each batch it completes to `write` (true: some peer took it), for a link
    /// whose senders write themselves (TCP): what [`fill`](Self::fill) gathers from a queue, without one.
    pub(crate) fn push(
        &mut self,
        next: Outgoing,
        stats: &LinkStats,
        mut write: impl FnMut(&[u8]) -> bool,
    ) {
        self.take(next);
        while self.ready {
            let sent = write(&self.bytes);
            self.count(stats, sent);
            if let Some(held) = self.held.take() {
                self.take(held);
            }
        }
    }

    fn take(&mut self, next: Outgoing) {
        if self.frames > 0 && self.bytes.len() + next.raw.len() > self.limit_bytes {
            self.held = Some(next);
            self.ready = true;
            return;
        }
        self.bytes.extend_from_slice(&next.raw);
        self.frames += 1;
        self.ready |= !next.may_wait;
    }

    /// The batch's bytes, frame after frame.
    pub(crate) fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// Counts the batch as sent (or, when `sent` is false, as unsent) in `stats`, and empties it.
    pub(crate) fn count(&mut self, stats: &LinkStats, sent: bool) {
        if sent {
            stats.add_frames_out(self.frames, self.bytes.len());
        } else {
            stats.add_frames_unsent(self.frames);
        }
        self.bytes.clear();
        self.frames = 0;
        self.ready = false;
    }
}

/// What every link kind's tasks share: the event queue and the counters.
#[derive(Debug, Clone)]
pub(crate) struct Plumbing {
    pub(crate) events: mpsc::Sender<LinkEvent>,
    pub(crate) stats: Arc<LinkStats>,
}

impl Plumbing {
    /// A new link's plumbing (fresh counters) and the receiving end of its event queue, for the [`Link`].
    pub(crate) fn new() -> (Plumbing, mpsc::Receiver<LinkEvent>) {
        let (events, receiver) = mpsc::channel(EVENT_QUEUE_LEN);
        let stats = Arc::new(LinkStats::new());
        (Plumbing { events, stats }, receiver)
    }

    /// Reports `events` in order (draining them); false once the link has been dropped.
    pub(crate) async fn report(&self, events: &mut Vec<LinkEvent>) -> bool {
        for event in events.drain(..) {
            if self.events.send(event).await.is_err() {
                return false;
            }
        }
        true
    }
}

impl Link {
    /// Opens a link on the current tokio runtime. Listeners are bound (and their errors reported) before this
    /// returns; `tcpout` connects in the background and reports [`LinkEvent::Connected`] when it succeeds.
    pub async fn open(address: &Address, options: &LinkOptions) -> Result<Link, LinkError> {
        match address {
            Address::UdpIn { .. } | Address::UdpOut { .. } => udp::open(address, options).await,
            Address::TcpIn { .. } | Address::TcpOut { .. } => tcp::open(address, options).await,
            Address::Serial { path, baud } => serial::open(address, path, *baud, options),
            Address::InProcess => Err(LinkError::Socket {
                address: address.to_string(),
                cause: std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "in-process links are made with Link::pair",
                ),
            }),
        }
    }

    /// Two links joined in process: a frame sent on one arrives at the other as it was sent (cloned, not
    /// encoded to bytes and parsed again; the socket links exercise the parser) and is counted there as a
    /// received frame of its length. Needs no runtime; each end's `recv` returns `None` once the other end
    /// and all its senders are dropped.
    pub fn pair() -> (Link, Link) {
        let (a_events_tx, a_events) = mpsc::channel(EVENT_QUEUE_LEN);
        let (b_events_tx, b_events) = mpsc::channel(EVENT_QUEUE_LEN);
        let a_stats = Arc::new(LinkStats::new());
        let b_stats = Arc::new(LinkStats::new());
        let end = |events, stats: &Arc<LinkStats>| {
            Arc::new(PairEnd {
                stats: stats.clone(),
                events,
            })
        };
        let make = |events, own_stats: &Arc<LinkStats>, peer: Arc<PairEnd>| Link {
            address: Address::InProcess,
            events: Events::Queue(events),
            sender: LinkSender {
                address: Address::InProcess.to_string().into(),
                stats: own_stats.clone(),
                path: SendPath::Pair(peer),
            },
            local_addr: None,
        };
        let to_b = end(b_events_tx, &b_stats);
        let to_a = end(a_events_tx, &a_stats);
        (
            make(a_events, &a_stats, to_b),
            make(b_events, &b_stats, to_a),
        )
    }

    /// Assembles a link from its parts (used by each transport).
    pub(crate) fn assemble(
        address: &Address,
        events: Events,
        path: SendPath,
        stats: Arc<LinkStats>,
        local_addr: Option<SocketAddr>,
    ) -> Link {
        Link {
            address: address.clone(),
            events,
            sender: LinkSender {
                address: address.to_string().into(),
                stats,
                path,
            },
            local_addr,
        }
    }

    /// The next frame or peer event; `None` once the link is closed for good.
    pub async fn recv(&mut self) -> Option<LinkEvent> {
        std::future::poll_fn(|cx| self.poll_recv(cx)).await
    }

    /// Polls for the next event, for a caller that waits on several links in one future; `Ready(None)` once
    /// the link is closed for good.
    pub fn poll_recv(
        &mut self,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<LinkEvent>> {
        match &mut self.events {
            Events::Queue(queue) => queue.poll_recv(cx),
            Events::Table(table) => table.poll_next(cx),
        }
    }

    /// Waits for the next event, then appends it and up to `limit` − 1 more already queued to `events`;
    /// returns how many (0 once the link is closed for good).
    pub async fn recv_many(&mut self, events: &mut Vec<LinkEvent>, limit: usize) -> usize {
        std::future::poll_fn(|cx| {
            let mut taken = 0;
            while taken < limit {
                match self.poll_recv(cx) {
                    std::task::Poll::Ready(Some(event)) => {
                        events.push(event);
                        taken += 1;
                    }
                    std::task::Poll::Ready(None) => break,
                    std::task::Poll::Pending if taken == 0 => return std::task::Poll::Pending,
                    std::task::Poll::Pending => break,
                }
            }
            std::task::Poll::Ready(taken)
        })
        .await
    }

    /// A sender for this link (clone it freely, move it to other tasks).
    pub fn sender(&self) -> LinkSender {
        self.sender.clone()
    }

    /// The link's counters.
    pub fn stats(&self) -> Arc<LinkStats> {
        self.sender.stats.clone()
    }

    /// The bound local address of `udpin`/`tcpin` (the resolved port when bound to port 0) and of `udpout`'s
    /// socket; `None` for `tcpout`, serial and in-process links.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.local_addr
    }

    /// The address this link was opened with.
    pub fn address(&self) -> &Address {
        &self.address
    }
}

/// Completes at `at`; never without one (the peer table's next tick, when it has one).
pub(crate) async fn sleep_until(at: Option<tokio::time::Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}

/// Resolves a network address's host and port to one socket address.
pub(crate) async fn resolve(address: &Address) -> Result<SocketAddr, LinkError> {
    let host = address.host().unwrap_or_default();
    let port = address.port().unwrap_or_default();
    let resolve_error = |cause| LinkError::Resolve {
        address: address.to_string(),
        cause,
    };
    let mut addrs = tokio::net::lookup_host((host, port))
        .await
        .map_err(resolve_error)?;
    addrs.next().ok_or_else(|| {
        resolve_error(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            "no address for this host",
        ))
    })
}

/// Resolves a listener's address and refuses non-loopback binds unless allowed.
pub(crate) async fn bind_target(
    address: &Address,
    options: &LinkOptions,
) -> Result<SocketAddr, LinkError> {
    let target = resolve(address).await?;
    if !options.allow_non_loopback && !target.ip().is_loopback() {
        return Err(LinkError::NonLoopbackBind {
            address: address.to_string(),
        });
    }
    Ok(target)
}

/// Maps a bind error to [`LinkError::PortInUse`] or [`LinkError::Socket`].
pub(crate) fn bind_error(address: &Address, port: u16, cause: std::io::Error) -> LinkError {
    if cause.kind() == std::io::ErrorKind::AddrInUse {
        LinkError::PortInUse {
            address: address.to_string(),
            port,
        }
    } else {
        LinkError::Socket {
            address: address.to_string(),
            cause,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::common::HEARTBEAT_DATA;
    use crate::frame::FrameEncoder;

    /// Frames of the given lengths (byte `i` for the i-th), each queued to wait or not.
    fn outgoing(frames: &[(usize, bool)]) -> Vec<Outgoing> {
        frames
            .iter()
            .enumerate()
            .map(|(i, &(len, may_wait))| Outgoing {
                raw: Arc::from(vec![i as u8; len]),
                may_wait,
            })
            .collect()
    }

    fn concat(frames: &[Outgoing]) -> Vec<u8> {
        frames.iter().flat_map(|f| f.raw.iter().copied()).collect()
    }

    #[tokio::test]
    async fn a_batch_takes_what_is_queued_up_to_its_limit_and_keeps_the_rest_for_the_next() {
        let (tx, mut queue) = mpsc::channel(8);
        let frames = outgoing(&[(100, false), (100, false), (100, false), (30, false)]);
        for frame in &frames {
            tx.send(frame.clone()).await.expect("queued");
        }
        let stats = LinkStats::new();
        let mut batch = Batch::new(250);
        assert!(batch.fill(&mut queue, std::future::pending()).await);
        assert_eq!(batch.bytes(), concat(&frames[..2]));
        batch.count(&stats, true);
        // The third frame did not fit: it opens the next batch, with the fourth behind it.
        assert!(batch.fill(&mut queue, std::future::pending()).await);
        assert_eq!(batch.bytes(), concat(&frames[2..]));
        batch.count(&stats, false);
        let counts = stats.snapshot();
        assert_eq!((counts.frames_out, counts.bytes_out), (2, 200));
        assert_eq!(counts.frames_unsent, 2);
        drop(tx);
        assert!(!batch.fill(&mut queue, std::future::pending()).await);
    }

    #[tokio::test]
    async fn frames_that_may_wait_leave_with_the_next_that_may_not_or_when_the_batch_is_full() {
        let (tx, mut queue) = mpsc::channel(8);
        let stats = LinkStats::new();
        let mut batch = Batch::new(250);
        let frames = outgoing(&[
            (50, true),
            (50, true),
            (40, false),
            (120, true),
            (120, true),
            (20, true),
        ]);
        tx.send(frames[0].clone()).await.expect("queued");
        // Alone, a frame that may wait keeps the batch waiting (polled once, then dropped).
        tokio::select! {
            biased;
            _ = batch.fill(&mut queue, std::future::pending()) => {
                panic!("a frame that may wait went out alone")
            }
            () = std::future::ready(()) => {}
        }
        // The interrupted fill kept the frame; the next that may not wait takes it along.
        for frame in &frames[1..3] {
            tx.send(frame.clone()).await.expect("queued");
        }
        assert!(batch.fill(&mut queue, std::future::pending()).await);
        assert_eq!(batch.bytes(), concat(&frames[..3]));
        batch.count(&stats, true);
        // Frames that may wait and fill the batch go out when the next does not fit.
        for frame in &frames[3..] {
            tx.send(frame.clone()).await.expect("queued");
        }
        assert!(batch.fill(&mut queue, std::future::pending()).await);
        assert_eq!(batch.bytes(), concat(&frames[3..5]));
        batch.count(&stats, true);
        // Once the queue closes, what waits goes out, then the batch reports the end.
        drop(tx);
        assert!(batch.fill(&mut queue, std::future::pending()).await);
        assert_eq!(batch.bytes(), concat(&frames[5..]));
        batch.count(&stats, true);
        assert!(!batch.fill(&mut queue, std::future::pending()).await);
        assert_eq!(stats.snapshot().frames_out, 6);
    }

    #[tokio::test]
    async fn frames_passed_on_take_only_the_spare_half_of_a_queue() {
        let (a, _b) = Link::pair();
        let frame =
            FrameEncoder::new(1, 1).encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let sender = a.sender();
        // Taken while at least half the queue is free: half of it, and one more.
        for _ in 0..=EVENT_QUEUE_LEN / 2 {
            sender.send_spare(&frame).expect("room");
        }
        assert!(matches!(
            sender.send_spare(&frame),
            Err(LinkError::QueueFull { .. })
        ));
        sender.send(&frame).expect("the link's own frames still go");
        assert_eq!(a.stats().snapshot().frames_unsent, 1);
    }

    #[tokio::test]
    async fn a_pair_delivers_frames_as_sent_and_counts_them_at_both_ends() {
        let (a, mut b) = Link::pair();
        let mut encoder = FrameEncoder::new(1, 1);
        let heartbeat = encoder.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let mut unknown = encoder.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        unknown.msg_id = 0x1234;
        unknown.message = None;
        let mut signed = heartbeat.clone();
        signed.signed = true;
        for frame in [&heartbeat, &unknown, &signed] {
            a.sender().send(frame).expect("queued");
        }
        drop(a);
        let mut received = Vec::new();
        while let Some(LinkEvent::Frame(frame)) = b.recv().await {
            received.push(*frame);
        }
        assert_eq!(
            received,
            [heartbeat.clone(), unknown.clone()],
            "the signed frame is dropped"
        );
        let counts = b.stats().snapshot();
        let all_bytes = (heartbeat.raw.len() + unknown.raw.len() + signed.raw.len()) as u64;
        assert_eq!((counts.frames_in, counts.bytes_in), (2, all_bytes));
        assert_eq!((counts.unknown_msg_ids, counts.signed_frames), (1, 1));
        assert_eq!(
            (counts.crc_errors, counts.bytes_skipped, counts.seq_lost),
            (0, 0, 0)
        );
    }
}
