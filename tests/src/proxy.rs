//! Fault injection between two processes: a lossy UDP proxy ([`UdpProxy`]), a TCP relay ([`TcpRelay`])
//! and a serial relay ([`SerialRelay`], between the inner ends of two pty pairs) that put faults into the
//! traffic both ways, from a seeded RNG, and count each one.
//!
//! The client (the firmware) talks to the proxy instead of the server; the proxy forwards to the server
//! from a port or device of its own, so the server sees one peer for the whole run. Per datagram (UDP) or
//! per frame (TCP and serial, where the relay splits the stream at MAVLink frame boundaries), with the
//! probabilities of [`Faults`] and in this order:
//! - `garbage`: first a burst of 1–48 random bytes with no MAVLink start byte (a receiver can only skip
//!   them);
//! - `truncate`: first a copy of the frame cut short (a receiver waits for the rest, then fails its CRC);
//! - `corrupt`: first a copy of the frame with one payload byte changed (a CRC failure, always: CRC-16
//!   catches every single-byte error);
//! - UDP only: `loss` drops the datagram; `reorder` holds it back until the next datagram of that direction
//!   has gone (or [`TICK`] has passed with none); `duplicate` sends it twice.
//!
//! The frame itself always follows its garbage intact (unless lost), so a perfect receiver loses nothing
//! but the frames the proxy dropped. Faults can be changed while running ([`Injecting::set_faults`]).

use std::fmt;
use std::io::{ErrorKind, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// Socket read timeout of the proxy's threads: how often they look at the stop flag, and the longest a
/// held-back (reordered) datagram waits for a successor.
pub const TICK: Duration = Duration::from_millis(5);

/// MAVLink 2 start byte.
const STX_V2: u8 = 0xFD;
/// MAVLink 1 start byte.
const STX_V1: u8 = 0xFE;
/// MAVLink 2 header length (start byte to message id).
const V2_HEADER: usize = 10;

/// Probabilities (0..=1) of each fault, per datagram or frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Faults {
    /// Drop it (UDP only).
    pub loss: f64,
    /// Send it twice (UDP only).
    pub duplicate: f64,
    /// Send it after the next one (UDP only).
    pub reorder: f64,
    /// Precede it with random bytes that contain no start byte.
    pub garbage: f64,
    /// Precede it with a truncated copy of itself.
    pub truncate: f64,
    /// Precede it with a copy of itself with one payload byte changed.
    pub corrupt: f64,
}

/// What the proxy did in one direction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DirectionStats {
    /// Datagrams (UDP) or frames (TCP) that came in.
    pub frames: u64,
    /// Dropped.
    pub dropped: u64,
    /// Sent twice.
    pub duplicated: u64,
    /// Held back behind a later one.
    pub reordered: u64,
    /// Garbage bursts sent.
    pub garbage: u64,
    /// Bytes in those bursts.
    pub garbage_bytes: u64,
    /// Truncated copies sent.
    pub truncated: u64,
    /// Corrupted copies sent.
    pub corrupted: u64,
}

impl DirectionStats {
    /// Every fault injected in this direction.
    pub fn injected(&self) -> u64 {
        self.dropped
            + self.duplicated
            + self.reordered
            + self.garbage
            + self.truncated
            + self.corrupted
    }
}

impl fmt::Display for DirectionStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} frames: {} dropped, {} duplicated, {} reordered, {} garbage bursts ({} bytes), \
             {} truncated copies, {} corrupted copies",
            self.frames,
            self.dropped,
            self.duplicated,
            self.reordered,
            self.garbage,
            self.garbage_bytes,
            self.truncated,
            self.corrupted
        )
    }
}

/// What the proxy did, both ways.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ProxyStats {
    /// Client (firmware) → upstream (server).
    pub to_upstream: DirectionStats,
    /// Upstream (server) → client (firmware).
    pub to_client: DirectionStats,
}

impl fmt::Display for ProxyStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "proxy → server: {}", self.to_upstream)?;
        write!(f, "proxy → client: {}", self.to_client)
    }
}

#[derive(Debug, Default)]
struct Counters {
    frames: AtomicU64,
    dropped: AtomicU64,
    duplicated: AtomicU64,
    reordered: AtomicU64,
    garbage: AtomicU64,
    garbage_bytes: AtomicU64,
    truncated: AtomicU64,
    corrupted: AtomicU64,
}

impl Counters {
    fn snapshot(&self) -> DirectionStats {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        DirectionStats {
            frames: get(&self.frames),
            dropped: get(&self.dropped),
            duplicated: get(&self.duplicated),
            reordered: get(&self.reordered),
            garbage: get(&self.garbage),
            garbage_bytes: get(&self.garbage_bytes),
            truncated: get(&self.truncated),
            corrupted: get(&self.corrupted),
        }
    }
}

fn bump(counter: &AtomicU64, n: u64) {
    counter.fetch_add(n, Ordering::Relaxed);
}

/// State shared by a proxy's threads.
#[derive(Debug, Default)]
struct Shared {
    faults: Mutex<Faults>,
    stop: AtomicBool,
    to_upstream: Counters,
    to_client: Counters,
}

impl Shared {
    fn new(faults: Faults) -> Arc<Shared> {
        Arc::new(Shared {
            faults: Mutex::new(faults),
            ..Shared::default()
        })
    }

    fn faults(&self) -> Faults {
        *self.faults.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn stats(&self) -> ProxyStats {
        ProxyStats {
            to_upstream: self.to_upstream.snapshot(),
            to_client: self.to_client.snapshot(),
        }
    }

    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

/// What every proxy and relay here offers while it runs.
pub trait Injecting {
    /// Changes the faults from the next datagram or frame on.
    fn set_faults(&self, faults: Faults);
    /// What it has done so far, both ways.
    fn stats(&self) -> ProxyStats;
}

/// [`Injecting`] for a type whose state is a `shared: Arc<Shared>` field.
macro_rules! injecting {
    ($($kind:ty),*) => {$(
        impl Injecting for $kind {
            fn set_faults(&self, faults: Faults) {
                *self.shared.faults.lock().unwrap_or_else(|p| p.into_inner()) = faults;
            }

            fn stats(&self) -> ProxyStats {
                self.shared.stats()
            }
        }
    )*};
}

injecting!(UdpProxy, TcpRelay, SerialRelay);

/// The faults of one direction: its RNG and a held-back datagram.
struct Injector {
    rng: Pcg64,
    held: Option<Vec<u8>>,
}

impl Injector {
    fn new(seed: u64) -> Self {
        Injector {
            rng: Pcg64::seed_from_u64(seed),
            held: None,
        }
    }

    /// Garbage, truncated and corrupted copies ahead of `frame` (all kinds of link).
    fn precede(
        &mut self,
        frame: &[u8],
        faults: &Faults,
        counters: &Counters,
        send: &mut impl FnMut(&[u8]),
    ) {
        if self.rng.random_bool(faults.garbage) {
            let len = self.rng.random_range(1..=48);
            let noise: Vec<u8> = (0..len)
                .map(|_| match self.rng.random::<u8>() {
                    STX_V2 | STX_V1 => 0x55,
                    b => b,
                })
                .collect();
            send(&noise);
            bump(&counters.garbage, 1);
            bump(&counters.garbage_bytes, len);
        }
        if frame.len() > 1 && self.rng.random_bool(faults.truncate) {
            let cut = self.rng.random_range(1..frame.len());
            send(&frame[..cut]);
            bump(&counters.truncated, 1);
        }
        if self.rng.random_bool(faults.corrupt) {
            let mut copy = frame.to_vec();
            // A payload byte of a MAVLink 2 frame; else (v1, or no payload) the last CRC byte.
            let index = if frame.first() == Some(&STX_V2) && frame.len() > V2_HEADER + 2 {
                self.rng.random_range(V2_HEADER..frame.len() - 2)
            } else {
                frame.len() - 1
            };
            copy[index] ^= self.rng.random_range(1..=u8::MAX);
            send(&copy);
            bump(&counters.corrupted, 1);
        }
    }

    /// One UDP datagram through every fault.
    fn datagram(
        &mut self,
        datagram: &[u8],
        faults: &Faults,
        counters: &Counters,
        send: &mut impl FnMut(&[u8]),
    ) {
        bump(&counters.frames, 1);
        self.precede(datagram, faults, counters, send);
        if self.rng.random_bool(faults.loss) {
            bump(&counters.dropped, 1);
            return;
        }
        if self.held.is_none() && self.rng.random_bool(faults.reorder) {
            self.held = Some(datagram.to_vec());
            bump(&counters.reordered, 1);
            return;
        }
        send(datagram);
        if self.rng.random_bool(faults.duplicate) {
            send(datagram);
            bump(&counters.duplicated, 1);
        }
        self.release(send);
    }

    /// Sends the held-back datagram, if any.
    fn release(&mut self, send: &mut impl FnMut(&[u8])) {
        if let Some(held) = self.held.take() {
            send(&held);
        }
    }
}

/// Sends garbage, truncated and corrupted copies of `frame` with the probabilities of `faults` (loss,
/// duplication and reordering ignored) through `send`, from an RNG seeded with `seed`; the frame itself is
/// not sent. Returns what was injected. For injecting from a socket of one's own rather than a proxy.
pub fn precede_with_faults(
    frame: &[u8],
    faults: &Faults,
    seed: u64,
    mut send: impl FnMut(&[u8]),
) -> DirectionStats {
    let counters = Counters::default();
    Injector::new(seed).precede(frame, faults, &counters, &mut send);
    counters.snapshot()
}

/// Direction constants mixed into the seed so both ways draw different faults.
const SEED_TO_UPSTREAM: u64 = 0x5eed_0001;
const SEED_TO_CLIENT: u64 = 0x5eed_0002;

/// A UDP proxy on 127.0.0.1 with faults both ways. Its threads stop when it is dropped.
pub struct UdpProxy {
    port: u16,
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl UdpProxy {
    /// Listens on a free port for the client and forwards to `127.0.0.1:upstream_port`.
    pub fn start(upstream_port: u16, faults: Faults, seed: u64) -> UdpProxy {
        let bind = || {
            let socket = UdpSocket::bind("127.0.0.1:0").expect("bind a proxy socket");
            socket.set_read_timeout(Some(TICK)).expect("read timeout");
            Arc::new(socket)
        };
        let client_side = bind();
        let upstream_side = bind();
        let port = client_side.local_addr().expect("proxy address").port();
        let upstream = SocketAddr::from(([127, 0, 0, 1], upstream_port));
        let shared = Shared::new(faults);
        let client: Arc<Mutex<Option<SocketAddr>>> = Arc::new(Mutex::new(None));

        let to_upstream = {
            let (from, to, shared, client) = (
                client_side.clone(),
                upstream_side.clone(),
                shared.clone(),
                client.clone(),
            );
            std::thread::spawn(move || {
                pump_udp(
                    &from,
                    &shared,
                    seed ^ SEED_TO_UPSTREAM,
                    true,
                    |peer, bytes| {
                        *client.lock().unwrap_or_else(|p| p.into_inner()) = Some(peer);
                        let _ = to.send_to(bytes, upstream);
                    },
                )
            })
        };
        let to_client = {
            let shared = shared.clone();
            std::thread::spawn(move || {
                pump_udp(
                    &upstream_side,
                    &shared,
                    seed ^ SEED_TO_CLIENT,
                    false,
                    |_, bytes| {
                        let peer = *client.lock().unwrap_or_else(|p| p.into_inner());
                        if let Some(peer) = peer {
                            let _ = client_side.send_to(bytes, peer);
                        }
                    },
                )
            })
        };
        UdpProxy {
            port,
            shared,
            threads: vec![to_upstream, to_client],
        }
    }

    /// The port the client sends to.
    pub fn port(&self) -> u16 {
        self.port
    }
}

impl Drop for UdpProxy {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}

/// Reads datagrams from `socket` until stopped, passing each (and its faults) to `send` with the sender's
/// address.
fn pump_udp(
    socket: &UdpSocket,
    shared: &Shared,
    seed: u64,
    upstream: bool,
    mut send: impl FnMut(SocketAddr, &[u8]),
) {
    let counters = if upstream {
        &shared.to_upstream
    } else {
        &shared.to_client
    };
    let mut injector = Injector::new(seed);
    let mut buffer = vec![0; 65_536];
    let mut last_peer = None;
    while !shared.stopped() {
        match socket.recv_from(&mut buffer) {
            Ok((len, peer)) => {
                last_peer = Some(peer);
                let faults = shared.faults();
                injector.datagram(&buffer[..len], &faults, counters, &mut |bytes| {
                    send(peer, bytes)
                });
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                if let Some(peer) = last_peer {
                    injector.release(&mut |bytes| send(peer, bytes));
                }
            }
            // ICMP port unreachable from a client that went away: keep serving.
            Err(_) => {}
        }
    }
}

/// A TCP relay on 127.0.0.1 that puts garbage, truncated and corrupted copies between the frames (loss,
/// duplication and reordering do not exist on TCP). Each client gets its own upstream connection; when
/// either side closes, so does the other. Its threads stop when it is dropped.
pub struct TcpRelay {
    port: u16,
    shared: Arc<Shared>,
    accept: Option<JoinHandle<()>>,
}

impl TcpRelay {
    /// Listens on a free port for clients and connects each to `127.0.0.1:upstream_port`.
    pub fn start(upstream_port: u16, faults: Faults, seed: u64) -> TcpRelay {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind the relay");
        listener.set_nonblocking(true).expect("non-blocking accept");
        let port = listener.local_addr().expect("relay address").port();
        let shared = Shared::new(faults);
        let accept = {
            let shared = shared.clone();
            std::thread::spawn(move || accept_clients(&listener, upstream_port, &shared, seed))
        };
        TcpRelay {
            port,
            shared,
            accept: Some(accept),
        }
    }

    /// The port clients connect to.
    pub fn port(&self) -> u16 {
        self.port
    }
}

impl Drop for TcpRelay {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(accept) = self.accept.take() {
            let _ = accept.join();
        }
    }
}

fn accept_clients(listener: &TcpListener, upstream_port: u16, shared: &Arc<Shared>, seed: u64) {
    let mut pumps = Vec::new();
    let mut connection = 0u64;
    while !shared.stopped() {
        let client = match listener.accept() {
            Ok((client, _)) => client,
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                std::thread::sleep(TICK);
                continue;
            }
            Err(_) => continue,
        };
        let Ok(upstream) = TcpStream::connect(("127.0.0.1", upstream_port)) else {
            let _ = client.shutdown(Shutdown::Both);
            continue;
        };
        connection += 1;
        let streams = [client, upstream];
        for stream in &streams {
            stream.set_nonblocking(false).expect("blocking stream");
            stream.set_nodelay(true).expect("no Nagle");
            stream.set_read_timeout(Some(TICK)).expect("read timeout");
        }
        let [client, upstream] = streams;
        let pairs = [
            (client.try_clone(), upstream.try_clone(), true),
            (upstream.try_clone(), client.try_clone(), false),
        ];
        for (from, to, up) in pairs {
            let (Ok(from), Ok(to)) = (from, to) else {
                continue;
            };
            let shared = shared.clone();
            let seed = seed
                ^ connection.rotate_left(32)
                ^ if up { SEED_TO_UPSTREAM } else { SEED_TO_CLIENT };
            pumps.push(std::thread::spawn(move || {
                pump_tcp(from, to, &shared, seed, up)
            }));
        }
    }
    for pump in pumps {
        let _ = pump.join();
    }
}

/// Copies `from` to `to` over TCP (see [`pump_frames`]); then closes both.
fn pump_tcp(mut from: TcpStream, mut to: TcpStream, shared: &Shared, seed: u64, upstream: bool) {
    pump_frames(&mut from, &mut to, shared, seed, upstream);
    let _ = from.shutdown(Shutdown::Both);
    let _ = to.shutdown(Shutdown::Both);
}

/// Copies a byte stream from `from` to `to` frame by frame with faults ahead of the frames, until `from`
/// ends or fails, a write fails, or the relay stops. `from` must time out its reads now and then (every
/// [`TICK`]) so the stop flag is seen.
fn pump_frames(
    from: &mut impl Read,
    to: &mut impl Write,
    shared: &Shared,
    seed: u64,
    upstream: bool,
) {
    let counters = if upstream {
        &shared.to_upstream
    } else {
        &shared.to_client
    };
    let mut injector = Injector::new(seed);
    let mut pending = Vec::new();
    let mut buffer = vec![0; 4096];
    let mut out = Vec::new();
    while !shared.stopped() {
        match from.read(&mut buffer) {
            Ok(0) => break,
            Ok(len) => pending.extend_from_slice(&buffer[..len]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => continue,
            Err(_) => break,
        }
        let faults = shared.faults();
        let mut pos = 0;
        while let Some(len) = frame_len(&pending[pos..]) {
            let frame = &pending[pos..pos + len];
            if len > 1 {
                bump(&counters.frames, 1);
                injector.precede(frame, &faults, counters, &mut |bytes| {
                    out.extend_from_slice(bytes)
                });
            }
            out.extend_from_slice(frame);
            pos += len;
        }
        pending.drain(..pos);
        if to.write_all(&out).and_then(|()| to.flush()).is_err() {
            break;
        }
        out.clear();
    }
}

/// A relay between two serial devices — in tests the inner ends of two pty pairs, the server on the far
/// end of one and the firmware on the far end of the other — that puts garbage, truncated and corrupted
/// copies between the frames, both ways (loss, duplication and reordering do not exist on a serial line).
/// Its threads stop when it is dropped.
pub struct SerialRelay {
    shared: Arc<Shared>,
    pumps: Vec<JoinHandle<()>>,
}

impl SerialRelay {
    /// Opens `upstream` (towards the server) and `client` (towards the firmware) and relays between them.
    pub fn start(upstream: &Path, client: &Path, faults: Faults, seed: u64) -> SerialRelay {
        let open = |path: &Path| {
            serialport::new(path.to_string_lossy(), 921_600)
                .timeout(TICK)
                .open_native()
                .unwrap_or_else(|e| panic!("serial relay: cannot open {}: {e}", path.display()))
        };
        let clone = |port: &serialport::TTYPort| {
            port.try_clone_native()
                .unwrap_or_else(|e| panic!("serial relay: cannot clone a port handle: {e}"))
        };
        let (up, client) = (open(upstream), open(client));
        let (up_writer, client_writer) = (clone(&up), clone(&client));
        let shared = Shared::new(faults);
        let pumps = [(client, up_writer, true), (up, client_writer, false)]
            .map(|(mut from, mut to, towards_upstream)| {
                let shared = shared.clone();
                let seed = seed
                    ^ if towards_upstream {
                        SEED_TO_UPSTREAM
                    } else {
                        SEED_TO_CLIENT
                    };
                std::thread::spawn(move || {
                    pump_frames(&mut from, &mut to, &shared, seed, towards_upstream)
                })
            })
            .into();
        SerialRelay { shared, pumps }
    }
}

impl Drop for SerialRelay {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        for pump in self.pumps.drain(..) {
            let _ = pump.join();
        }
    }
}

/// Length of the complete MAVLink frame at the front of `bytes` (1 for a stray byte before a start byte);
/// `None` until it is all there.
fn frame_len(bytes: &[u8]) -> Option<usize> {
    let len = match *bytes.first()? {
        STX_V2 if bytes.len() >= 3 => {
            let signature = if bytes[2] & 0x01 != 0 { 13 } else { 0 };
            12 + usize::from(bytes[1]) + signature
        }
        STX_V1 if bytes.len() >= 2 => 8 + usize::from(bytes[1]),
        STX_V2 | STX_V1 => return None,
        _ => 1,
    };
    (bytes.len() >= len).then_some(len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_split_at_their_boundaries() {
        let mut stream = vec![0x00];
        stream.extend([STX_V2, 3, 0, 0, 7, 1, 1, 0, 0, 0, 9, 9, 9, 0xAA, 0xBB]);
        assert_eq!(frame_len(&stream), Some(1));
        assert_eq!(frame_len(&stream[1..]), Some(15));
        assert_eq!(frame_len(&stream[1..10]), None);
        let signed = [STX_V2, 0, 0x01];
        assert_eq!(frame_len(&signed), None, "needs 25 bytes");
    }

    #[test]
    fn the_same_seed_injects_the_same_faults() {
        let faults = Faults {
            loss: 0.1,
            duplicate: 0.1,
            reorder: 0.1,
            garbage: 0.1,
            truncate: 0.1,
            corrupt: 0.1,
        };
        let frame = [STX_V2, 4, 0, 0, 0, 1, 1, 0, 0, 0, 1, 2, 3, 4, 5, 6];
        let run = || {
            let counters = Counters::default();
            let mut injector = Injector::new(7);
            let mut sent = Vec::new();
            for _ in 0..1000 {
                injector.datagram(&frame, &faults, &counters, &mut |b| sent.push(b.to_vec()));
            }
            let held = u64::from(injector.held.is_some());
            (counters.snapshot(), sent, held)
        };
        let (stats, sent, held) = run();
        assert_eq!(run(), (stats, sent.clone(), held), "same seed, same faults");
        assert_eq!(stats.frames, 1000);
        for count in [
            stats.dropped,
            stats.duplicated,
            stats.reordered,
            stats.garbage,
            stats.truncated,
            stats.corrupted,
        ] {
            assert!((50..=150).contains(&count), "{stats}");
        }
        let intact = sent.iter().filter(|b| **b == frame).count() as u64;
        assert_eq!(intact, 1000 - stats.dropped + stats.duplicated - held);
        let corrupted = sent
            .iter()
            .filter(|b| b[0] == STX_V2 && b.len() == frame.len() && **b != frame)
            .count() as u64;
        assert_eq!(corrupted, stats.corrupted);
        let noise = sent.iter().filter(|b| b[0] != STX_V2);
        assert!(noise.flatten().all(|b| *b != STX_V2 && *b != STX_V1));
    }
}
