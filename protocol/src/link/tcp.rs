//! TCP links. `tcpin` listens and admits the connections its [`PeerPolicy`](super::PeerPolicy) allows ([`super::peers`]:
//! ground stations as they connect, up to a bound; on the firmware link, one connection that speaks like a
//! firmware, others held), accepting new ones whenever they come (PX4 SITL reconnects after a restart);
//! `tcpout` connects, retrying every [`RECONNECT_INTERVAL`] until the server answers, and again after it
//! drops. Nagle is off: lockstep traffic is one small frame each way per step.
//!
//! One task per link keeps the peer table: it takes new connections, reads every admitted connection
//! itself (each with its own frame parser) and reports what it reads. The link's senders write themselves:
//! `Outbox` gathers a sender's frames into batches, as the table lists whom to serve, and writes each batch
//! to every served connection in the sender's own task when nothing is queued for it (the lockstep case: one
//! small write per step, with no task hop, copy or timer). What a socket does not take goes to that
//! connection's writer task, which holds at most [`PEER_QUEUE_BYTES`] and writes them in order, at most
//! [`MAX_WRITE_BYTES`] at a time. A connection whose queue is full, or whose queued write stalls for
//! [`WRITE_TIMEOUT`], is dropped (reported as refused, then `Disconnected`). So a ground station that stops reading never holds up the others or the loop that sends.

use std::fmt;
use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::{Arc, Mutex, PoisonError};
use std::task::Poll;
use std::time::Duration;

use tokio::io::{AsyncRead, ReadBuf};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Notify, mpsc, oneshot};
use tokio::task::JoinHandle;
use tokio::time::Instant;

use super::peers::{Peers, Transport};
use super::{Batch, Link, LinkError, LinkEvent, LinkOptions, Outgoing, Plumbing, SendPath};
use crate::address::Address;
use crate::frame::{Frame, FrameParser};
use crate::stats::LinkStats;

/// How long `tcpout` waits between connection attempts.
pub const RECONNECT_INTERVAL: Duration = Duration::from_millis(250);

/// Most bytes of queued frames written to a connection at once.
pub const MAX_WRITE_BYTES: usize = 4096;

/// How long a write to one connection may take before that connection is dropped.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

/// Bytes a connection's writer holds (what its socket did not take) before the connection counts as not
/// reading and is dropped: 64 batches of [`MAX_WRITE_BYTES`].
pub const PEER_QUEUE_BYTES: usize = 64 * MAX_WRITE_BYTES;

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

/// What a connection's writer (or a sender writing to it) tells the table.
enum FromConnection {
    Closed(Connection),
    Stalled(Connection, Stall),
}

/// Why a connection counts as no longer reading.
#[derive(Debug, Clone, Copy)]
enum Stall {
    /// Its queue of batches is full.
    QueueFull,
    /// A queued write did not finish within [`WRITE_TIMEOUT`].
    WriteTimeout,
}

impl fmt::Display for Stall {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Stall::QueueFull => write!(f, "its send queue ({PEER_QUEUE_BYTES} bytes) is full"),
            Stall::WriteTimeout => write!(f, "a write stalled for {WRITE_TIMEOUT:?}"),
        }
    }
}

/// An admitted connection, as the table keeps it: its read half (the table reads it), its write end
/// (shared with the link's senders) and its writer task. Dropping it stops the writer and, once the
/// [`Outbox`] lets go of its write end too, closes the connection.
struct Served {
    reader: OwnedReadHalf,
    parser: FrameParser,
    end: WriteEnd,
    writer: JoinHandle<()>,
    _closed: Option<oneshot::Sender<()>>,
}

impl Drop for Served {
    fn drop(&mut self) {
        self.writer.abort();
    }
}

/// A connection's write side: the socket's write half, shared by the senders (direct writes) and the
/// writer task (what the socket did not take), and what waits for the writer.
#[derive(Clone)]
struct WriteEnd {
    socket: Arc<OwnedWriteHalf>,
    queue: Arc<WriteQueue>,
}

/// The bytes a connection's socket has not taken yet, in order, for its writer task.
#[derive(Default)]
struct WriteQueue {
    unwritten: Mutex<Unwritten>,
    /// Told when bytes arrive in an empty queue.
    arrived: Notify,
}

#[derive(Default)]
struct Unwritten {
    bytes: Vec<u8>,
    /// The writer is writing bytes it took: new ones queue behind them.
    writing: bool,
    /// The writer has ended: its `Closed` or `Stalled` is on the way.
    ended: bool,
}

impl WriteQueue {
    fn lock(&self) -> std::sync::MutexGuard<'_, Unwritten> {
        self.unwritten
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }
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

impl WriteEnd {
    /// Writes `bytes` at once if nothing waits for the writer and the socket takes them; queues what it does
    /// not (the queue's lock keeps the writer from taking bytes meanwhile, so the order holds).
    fn send(&self, bytes: &[u8], connection: Connection) -> Sent {
        let mut unwritten = self.queue.lock();
        if unwritten.ended {
            return Sent::Gone;
        }
        let mut rest = bytes;
        if unwritten.bytes.is_empty() && !unwritten.writing {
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
        if unwritten.bytes.len() + rest.len() > PEER_QUEUE_BYTES {
            return Sent::QueueFull;
        }
        if unwritten.bytes.is_empty() {
            self.queue.arrived.notify_one();
        }
        unwritten.bytes.extend_from_slice(rest);
        Sent::Taken
    }
}

/// The send side of a TCP link, shared by its [`LinkSender`](super::LinkSender)s and the table: each sender
/// gathers its frames into the batch and writes a full one to every served connection itself, in the
/// sender's own task (the lockstep step's answer leaves with no task hop). The table keeps the list of
/// served connections current and learns from it which ones stopped reading.
pub(crate) struct Outbox {
    inner: Mutex<OutboxInner>,
}

struct OutboxInner {
    batch: Batch,
    /// The connections served, as the table last set them.
    served: Vec<(Connection, WriteEnd)>,
    stats: Arc<LinkStats>,
    to_table: mpsc::UnboundedSender<FromConnection>,
    /// False once the table has ended: the link is closed.
    open: bool,
}

impl fmt::Debug for Outbox {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Outbox").finish_non_exhaustive()
    }
}

impl Outbox {
    fn lock(&self) -> std::sync::MutexGuard<'_, OutboxInner> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Adds a frame to the batch and writes every batch that is complete; false once the link is closed.
    pub(crate) fn send(&self, next: Outgoing) -> bool {
        let mut inner = self.lock();
        let OutboxInner {
            batch,
            served,
            stats,
            to_table,
            open,
        } = &mut *inner;
        if !*open {
            return false;
        }
        batch.push(next, stats, |bytes| {
            let mut sent = false;
            served.retain(|(connection, end)| {
                let told = match end.send(bytes, *connection) {
                    Sent::Taken => {
                        sent = true;
                        return true;
                    }
                    Sent::Gone => return true,
                    Sent::QueueFull => FromConnection::Stalled(*connection, Stall::QueueFull),
                    Sent::Failed => FromConnection::Closed(*connection),
                };
                // Not written to again; the table drops it.
                let _ = to_table.send(told);
                false
            });
            sent
        });
        true
    }

    /// Whether every served connection's queue is at most half full (frames passed on from other links
    /// are sent only then).
    pub(crate) fn spare(&self) -> bool {
        self.lock()
            .served
            .iter()
            .all(|(_, end)| end.queue.lock().bytes.len() * 2 <= PEER_QUEUE_BYTES)
    }

    /// Sets the served connections to the table's, when they differ.
    fn serve(&self, peers: &mut Peers<Connection, Served>) {
        let mut inner = self.lock();
        if !inner
            .served
            .iter()
            .map(|(c, _)| *c)
            .eq(peers.served().map(|(c, _)| c))
        {
            inner.served = peers.served().map(|(c, s)| (c, s.end.clone())).collect();
        }
    }

    /// The table has ended: no more writes, and the write ends are let go (their connections close).
    fn close(&self) {
        let mut inner = self.lock();
        inner.open = false;
        inner.served.clear();
    }
}

/// Closes the [`Outbox`] when the table's task ends, however it ends (the runtime drops it on shutdown).
struct CloseOnDrop(Arc<Outbox>);

impl Drop for CloseOnDrop {
    fn drop(&mut self) {
        self.0.close();
    }
}

/// Opens `tcpin` or `tcpout`.
pub(super) async fn open(address: &Address, options: &LinkOptions) -> Result<Link, LinkError> {
    let (plumbing, events) = Plumbing::new();
    let stats = plumbing.stats.clone();
    let (to_table, from_connections) = mpsc::unbounded_channel();
    let outbox = Arc::new(Outbox {
        inner: Mutex::new(OutboxInner {
            batch: Batch::new(MAX_WRITE_BYTES),
            served: Vec::new(),
            stats: stats.clone(),
            to_table: to_table.clone(),
            open: true,
        }),
    });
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
    let table = Table {
        peers: Peers::new(options.peers, Transport::Stream, stats.clone()),
        outbox: CloseOnDrop(outbox.clone()),
        to_table,
        plumbing,
    };
    tokio::spawn(table.keep(opened, from_connections));
    Ok(Link::assemble(
        address,
        events,
        SendPath::Tcp(outbox),
        stats,
        local_addr,
    ))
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

/// Reads a connection takes per turn of the table before the others get theirs.
const READS_PER_TURN: usize = 8;

/// The peer table's task: its connections, the senders' [`Outbox`], and the link's events.
struct Table {
    peers: Peers<Connection, Served>,
    outbox: CloseOnDrop,
    to_table: mpsc::UnboundedSender<FromConnection>,
    plumbing: Plumbing,
}

impl Table {
    /// Keeps the table: admits connections, reads every admitted one and delivers the frames of the served,
    /// drops the ones that closed or stopped reading, and does the table's expiries; the link's senders
    /// write themselves, through the outbox this keeps current.
    async fn keep(
        mut self,
        mut opened: mpsc::Receiver<Opened>,
        mut from_connections: mpsc::UnboundedReceiver<FromConnection>,
    ) {
        let mut next_id = 0;
        let mut out = Vec::new();
        let mut read = Reads::new();
        // Whether the last turn of reads found every connection drained.
        let mut drained = true;
        loop {
            let tick = self.peers.next_tick();
            tokio::select! {
                _ = self.plumbing.events.closed() => return,
                opened_one = opened.recv() => {
                    let Some(opened_one) = opened_one else {
                        return;
                    };
                    next_id += 1;
                    let connection = Connection { id: next_id, peer: opened_one.peer };
                    let served = start(connection, opened_one, &self.to_table, &self.plumbing.stats);
                    self.peers.admit(connection, served, Instant::now(), &mut out);
                }
                told = from_connections.recv() => {
                    let now = Instant::now();
                    match told {
                        Some(FromConnection::Closed(connection)) => {
                            self.peers.remove(connection, now, &mut out);
                        }
                        Some(FromConnection::Stalled(connection, stall)) => {
                            tracing::warn!(%connection, "tcp peer stopped reading ({stall}); dropping it");
                            self.peers.drop_stalled(connection, now, &mut out);
                        }
                        None => return,
                    }
                }
                all_read = std::future::poll_fn(|cx| read.poll(&mut self.peers, cx)) => {
                    drained = all_read;
                    let now = Instant::now();
                    for (connection, frame) in read.frames.drain(..) {
                        if self.peers.frame_on(connection, &frame, now, &mut out) {
                            out.push(LinkEvent::Frame(Box::new(frame)));
                        }
                    }
                    for connection in read.closed.drain(..) {
                        self.peers.remove(connection, now, &mut out);
                    }
                }
                () = super::sleep_until(tick) => {}
            }
            // Everything the connections had sent is handled: silence is judged from here.
            if drained {
                let now = Instant::now();
                self.peers.caught_up(now);
                self.peers.tick(now, &mut out);
            }
            // The senders write to whom the events about to be reported say is served.
            self.outbox.0.serve(&mut self.peers);
            if !self.plumbing.report(&mut out).await {
                return;
            }
        }
    }
}

/// What one turn of reads found: the frames of each connection, in order, and the connections that closed.
struct Reads {
    frames: Vec<(Connection, Frame)>,
    closed: Vec<Connection>,
    parsed: Vec<Frame>,
    buffer: Vec<u8>,
}

impl Reads {
    fn new() -> Reads {
        Reads {
            frames: Vec::new(),
            closed: Vec::new(),
            parsed: Vec::new(),
            buffer: vec![0; MAX_WRITE_BYTES],
        }
    }

    /// Reads every admitted connection that has bytes, at most [`READS_PER_TURN`] times each; ready once
    /// any frame or end of stream was read, with whether every connection was read dry.
    fn poll(
        &mut self,
        peers: &mut Peers<Connection, Served>,
        cx: &mut std::task::Context<'_>,
    ) -> Poll<bool> {
        let mut dry = true;
        for (connection, served) in peers.all() {
            let mut reads = 0;
            loop {
                if reads == READS_PER_TURN {
                    dry = false;
                    break;
                }
                reads += 1;
                let mut filled = ReadBuf::new(&mut self.buffer);
                match Pin::new(&mut served.reader).poll_read(cx, &mut filled) {
                    Poll::Pending => break,
                    Poll::Ready(Ok(())) if filled.filled().is_empty() => {
                        self.closed.push(connection);
                        break;
                    }
                    Poll::Ready(Ok(())) => {
                        served.parser.push(filled.filled(), &mut self.parsed);
                        self.frames
                            .extend(self.parsed.drain(..).map(|frame| (connection, frame)));
                    }
                    Poll::Ready(Err(error)) => {
                        tracing::debug!(%error, %connection, "tcp read error");
                        self.closed.push(connection);
                        break;
                    }
                }
            }
        }
        if self.frames.is_empty() && self.closed.is_empty() {
            if !dry {
                // Bytes that made no frame yet, and more behind them: another turn.
                cx.waker().wake_by_ref();
            }
            Poll::Pending
        } else {
            Poll::Ready(dry)
        }
    }
}

/// Starts a connection's writer; the table reads it.
fn start(
    connection: Connection,
    opened: Opened,
    to_table: &mpsc::UnboundedSender<FromConnection>,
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
    let end = WriteEnd {
        socket: Arc::new(writer),
        queue: Arc::default(),
    };
    let writer = Writer {
        connection,
        end: end.clone(),
    };
    Served {
        reader,
        parser: FrameParser::new(stats.clone()),
        end,
        writer: tokio::spawn(writer.write(to_table.clone())),
        _closed: opened.closed,
    }
}

/// One connection's writer task: what the socket did not take at once.
struct Writer {
    connection: Connection,
    end: WriteEnd,
}

impl Writer {
    /// Writes the queued bytes in order, at most [`MAX_WRITE_BYTES`] at a time; tells the table when a
    /// write fails or stalls.
    async fn write(self, to_table: mpsc::UnboundedSender<FromConnection>) {
        let connection = self.connection;
        let queue = &self.end.queue;
        let mut chunk = Vec::with_capacity(MAX_WRITE_BYTES);
        let told = loop {
            let took = {
                let mut unwritten = queue.lock();
                let take = unwritten.bytes.len().min(MAX_WRITE_BYTES);
                chunk.extend(unwritten.bytes.drain(..take));
                unwritten.writing = take > 0;
                unwritten.writing
            };
            if !took {
                queue.arrived.notified().await;
                continue;
            }
            match tokio::time::timeout(WRITE_TIMEOUT, self.write_all(&chunk)).await {
                Ok(Ok(())) => chunk.clear(),
                Ok(Err(error)) => {
                    tracing::debug!(%error, %connection, "tcp write error");
                    break FromConnection::Closed(connection);
                }
                Err(_) => break FromConnection::Stalled(connection, Stall::WriteTimeout),
            }
        };
        queue.lock().ended = true;
        let _ = to_table.send(told);
    }

    async fn write_all(&self, mut bytes: &[u8]) -> io::Result<()> {
        let socket = &self.end.socket;
        while !bytes.is_empty() {
            socket.writable().await?;
            match socket.try_write(bytes) {
                Ok(written) => bytes = &bytes[written..],
                Err(error) if error.kind() == io::ErrorKind::WouldBlock => {}
                Err(error) => return Err(error),
            }
        }
        Ok(())
    }
}
