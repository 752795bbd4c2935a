//! TCP links. `tcpin` listens and admits the connections its [`PeerPolicy`](super::PeerPolicy) allows
//! ([`super::peers`]: ground stations as they connect, up to a bound; on the firmware link, one connection
//! that speaks like a firmware, others held), accepting new ones whenever they come (PX4 SITL reconnects
//! after a restart); `tcpout` connects, retrying every [`RECONNECT_INTERVAL`] until the server answers, and
//! again after it drops. Nagle is off: lockstep traffic is one small frame each way per step.
//!
//! The peer table lives in the [`Link`] and works as the link is received from ([`Link::poll_recv`], in the
//! caller's task: no task hop between the socket and the caller). It takes new connections, reads every
//! admitted one itself (each with its own frame parser) and hands over what it reads. The link's senders
//! write themselves: `Outbox` gathers a sender's frames into batches and writes each batch to every
//! connection the table serves, in the sender's own task, when nothing is queued for it (the lockstep case:
//! one small write per step, with no task hop, copy or timer). What a socket does not take goes to that
//! connection's writer task, which holds at most [`PEER_QUEUE_BYTES`] and writes them in order, at most
//! [`MAX_WRITE_BYTES`] at a time. A connection whose queue is full, or whose queued write stalls for
//! [`WRITE_TIMEOUT`], is dropped (reported as refused, then `Disconnected`). So a ground station that stops
//! reading never holds up the others or the loop that sends.

use std::collections::VecDeque;
use std::fmt;
use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::{Arc, Mutex, PoisonError};
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, ReadBuf};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Notify, mpsc, oneshot};
use tokio::task::JoinHandle;
use tokio::time::{Instant, Sleep};

use super::peers::{Peers, Transport};
use super::{Batch, Events, Link, LinkError, LinkEvent, LinkOptions, Outgoing, SendPath};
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
    let stats = Arc::new(LinkStats::new());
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
        stats: stats.clone(),
        opened,
        to_table,
        from_connections,
        reads: Reads::new(),
        tick: None,
        next_id: 0,
        out: VecDeque::new(),
        events: Vec::new(),
    };
    Ok(Link::assemble(
        address,
        Events::Table(Box::new(table)),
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

/// The peer table, kept inside the [`Link`] and driven by its [`Link::poll_recv`] in the caller's own task
/// (no task of its own, no channel between it and the caller): its connections, the senders' [`Outbox`],
/// and the events not yet taken.
pub(crate) struct Table {
    peers: Peers<Connection, Served>,
    outbox: CloseOnDrop,
    stats: Arc<LinkStats>,
    opened: mpsc::Receiver<Opened>,
    to_table: mpsc::UnboundedSender<FromConnection>,
    from_connections: mpsc::UnboundedReceiver<FromConnection>,
    reads: Reads,
    /// When the table next has something to do ([`Peers::next_tick`]); made at the first such instant.
    tick: Option<Pin<Box<Sleep>>>,
    next_id: u64,
    /// What happened and is not yet taken by [`Table::poll_next`].
    out: VecDeque<LinkEvent>,
    /// What the current turn's peer-table calls report; moved to `out` once the outbox serves whom they
    /// say is served.
    events: Vec<LinkEvent>,
}

impl fmt::Debug for Table {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Table").finish_non_exhaustive()
    }
}

impl Table {
    /// The next event: a frame of a served connection, or a connection admitted, held, dropped or closed.
    /// Admits connections, reads every admitted one, drops the ones that closed or stopped reading, and does
    /// the table's expiries, as far as it takes to find one; the link's senders write themselves, through
    /// the outbox this keeps current. `Ready(None)` once connections can no longer come.
    pub(crate) fn poll_next(&mut self, cx: &mut Context<'_>) -> Poll<Option<LinkEvent>> {
        loop {
            if let Some(event) = self.out.pop_front() {
                return Poll::Ready(Some(event));
            }
            match self.turn(cx) {
                Poll::Ready(true) => {}
                Poll::Ready(false) => return Poll::Ready(None),
                Poll::Pending => return Poll::Pending,
            }
        }
    }

    /// One turn over everything that may have happened: ready (true) when something did, false once the
    /// connections' source has ended.
    fn turn(&mut self, cx: &mut Context<'_>) -> Poll<bool> {
        let mut happened = false;
        while let Poll::Ready(opened) = self.opened.poll_recv(cx) {
            let Some(opened) = opened else {
                return Poll::Ready(false);
            };
            self.next_id += 1;
            let connection = Connection {
                id: self.next_id,
                peer: opened.peer,
            };
            let served = start(connection, opened, &self.to_table, &self.stats);
            self.peers
                .admit(connection, served, Instant::now(), &mut self.events);
            happened = true;
        }
        while let Poll::Ready(Some(told)) = self.from_connections.poll_recv(cx) {
            let now = Instant::now();
            match told {
                FromConnection::Closed(connection) => {
                    self.peers.remove(connection, now, &mut self.events);
                }
                FromConnection::Stalled(connection, stall) => {
                    tracing::warn!(%connection, "tcp peer stopped reading ({stall}); dropping it");
                    self.peers.drop_stalled(connection, now, &mut self.events);
                }
            }
            happened = true;
        }
        if self.reads.poll(&mut self.peers, cx).is_ready() {
            let now = Instant::now();
            for (connection, frame) in self.reads.frames.drain(..) {
                if self
                    .peers
                    .frame_on(connection, &frame, now, &mut self.events)
                {
                    self.events.push(LinkEvent::Frame(Box::new(frame)));
                }
            }
            for connection in self.reads.closed.drain(..) {
                self.peers.remove(connection, now, &mut self.events);
            }
            happened = true;
        }
        // A tick that is due counts once the reads are dry (it is done then, and moves on).
        happened |= self.tick_due(cx) && self.reads.dry;
        if !happened {
            return Poll::Pending;
        }
        // Everything the connections had sent is handled: silence is judged from here.
        if self.reads.dry {
            let now = Instant::now();
            self.peers.caught_up(now);
            self.peers.tick(now, &mut self.events);
        }
        // The senders write to whom the events about to be taken say is served.
        self.outbox.0.serve(&mut self.peers);
        self.out.extend(self.events.drain(..));
        Poll::Ready(true)
    }

    /// Whether the table's next instant ([`Peers::next_tick`]) has come; otherwise its timer waits for it.
    fn tick_due(&mut self, cx: &mut Context<'_>) -> bool {
        let Some(at) = self.peers.next_tick() else {
            return false;
        };
        let timer = match &mut self.tick {
            Some(timer) => {
                if timer.deadline() != at {
                    timer.as_mut().reset(at);
                }
                timer
            }
            None => self.tick.insert(Box::pin(tokio::time::sleep_until(at))),
        };
        timer.as_mut().poll(cx).is_ready()
    }
}

/// What one turn of reads found: the frames of each connection, in order, and the connections that closed.
struct Reads {
    frames: Vec<(Connection, Frame)>,
    closed: Vec<Connection>,
    parsed: Vec<Frame>,
    buffer: Vec<u8>,
    /// Whether the last turn read every connection dry (true before the first).
    dry: bool,
}

impl Reads {
    fn new() -> Reads {
        Reads {
            frames: Vec::new(),
            closed: Vec::new(),
            parsed: Vec::new(),
            buffer: vec![0; MAX_WRITE_BYTES],
            dry: true,
        }
    }

    /// Reads every admitted connection that has bytes, at most [`READS_PER_TURN`] times each, and notes
    /// whether every one was read dry; ready once any frame or end of stream was read.
    fn poll(&mut self, peers: &mut Peers<Connection, Served>, cx: &mut Context<'_>) -> Poll<()> {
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
        self.dry = dry;
        if self.frames.is_empty() && self.closed.is_empty() {
            if !dry {
                // Bytes that made no frame yet, and more behind them: another turn.
                cx.waker().wake_by_ref();
            }
            Poll::Pending
        } else {
            Poll::Ready(())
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
