//! Serial links through `serialport`, 8N1, no flow control.
//!
//! `serialport` is blocking, so a serial link runs two threads: a reader (short read timeouts, so it notices
//! when the link is dropped) and a writer. When the device fails (a board rebooting re-enumerates its USB
//! port) the reader reports [`LinkEvent::Disconnected`], reopens the path every [`REOPEN_INTERVAL`] and
//! reports [`LinkEvent::Connected`] again.
//!
//! With [`LinkOptions::bandwidth_model`] the writer is limited to the line's rate, baud/10 bytes per second
//! (8 data bits + start + stop), by a token bucket that holds at most [`BUCKET_BYTES`]: so a pty, which
//! would otherwise carry anything instantly, shows the congestion a real 921600-baud line would.

use std::io::{ErrorKind as IoKind, Read, Write};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use serialport::{ErrorKind, SerialPort};
use tokio::sync::mpsc;

use super::{
    Events, Link, LinkError, LinkEvent, LinkOptions, Outgoing, Plumbing, SEND_QUEUE_FRAMES,
    SendPath,
};
use crate::address::Address;
use crate::frame::{FrameParser, MAX_FRAME_LEN};

/// How long a blocking read waits before the reader checks whether the link is still wanted.
const READ_TIMEOUT: Duration = Duration::from_millis(20);

/// How long a write may wait for the device to take bytes before the frame counts as unsent.
const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

/// How often a failed device is reopened.
pub const REOPEN_INTERVAL: Duration = Duration::from_millis(500);

/// Capacity of the bandwidth model's token bucket, bytes: one largest frame, like a UART's small FIFO.
pub const BUCKET_BYTES: usize = MAX_FRAME_LEN;

/// The port handle the writer uses; `None` while the device is down.
type SharedPort = Arc<Mutex<Option<Box<dyn SerialPort>>>>;

/// Opens a serial device and maps the driver's errors to ones that name the path.
fn open_port(path: &str, baud: u32) -> Result<Box<dyn SerialPort>, LinkError> {
    serialport::new(path, baud)
        .timeout(READ_TIMEOUT)
        .open()
        .map_err(|cause| match cause.kind() {
            ErrorKind::NoDevice => LinkError::SerialBusy { path: path.into() },
            ErrorKind::Io(IoKind::NotFound) => LinkError::SerialNotFound { path: path.into() },
            ErrorKind::Io(IoKind::PermissionDenied) => {
                LinkError::SerialPermission { path: path.into() }
            }
            _ => LinkError::Serial {
                path: path.into(),
                cause,
            },
        })
}

/// A second handle on the device for the writer, with its own (longer) timeout.
fn writer_handle(port: &dyn SerialPort) -> serialport::Result<Box<dyn SerialPort>> {
    let mut writer = port.try_clone()?;
    writer.set_timeout(WRITE_TIMEOUT)?;
    Ok(writer)
}

/// Opens `serial:PATH:BAUD`; the device is opened before this returns, so its errors are reported here.
pub(super) fn open(
    address: &Address,
    path: &str,
    baud: u32,
    options: &LinkOptions,
) -> Result<Link, LinkError> {
    let port = open_port(path, baud)?;
    let writer_port = writer_handle(&*port).map_err(|cause| LinkError::Serial {
        path: path.into(),
        cause,
    })?;
    let shared: SharedPort = Arc::new(Mutex::new(Some(writer_port)));
    let (plumbing, events) = Plumbing::new();
    let stats = plumbing.stats.clone();
    let (queue_tx, queue) = mpsc::channel(SEND_QUEUE_FRAMES);
    let bucket = options
        .bandwidth_model
        .then(|| TokenBucket::new(f64::from(baud) / 10.0));
    let runtime = tokio::runtime::Handle::current();
    {
        let (path, shared, plumbing) = (path.to_owned(), shared.clone(), plumbing.clone());
        thread::Builder::new()
            .name(format!("serial-read {path}"))
            .spawn(move || read(port, &path, baud, &shared, &plumbing))
            .map_err(|cause| LinkError::Socket {
                address: address.to_string(),
                cause,
            })?;
    }
    thread::Builder::new()
        .name(format!("serial-write {path}"))
        .spawn(move || write(&runtime, queue, &shared, bucket, &plumbing))
        .map_err(|cause| LinkError::Socket {
            address: address.to_string(),
            cause,
        })?;
    Ok(Link::assemble(
        address,
        Events::Queue(events),
        SendPath::Queue(queue_tx),
        stats,
        None,
    ))
}

/// Reads the device, delivering frames; reopens it after a failure.
fn read(
    port: Box<dyn SerialPort>,
    path: &str,
    baud: u32,
    shared: &SharedPort,
    plumbing: &Plumbing,
) {
    let mut port = Some(port);
    let mut parser = FrameParser::new(plumbing.stats.clone());
    let mut buffer = [0; 1024];
    let mut frames = Vec::new();
    let send = |event| plumbing.events.blocking_send(event).is_ok();
    let fail = |port: &mut Option<Box<dyn SerialPort>>, error: &str| {
        tracing::warn!(error, path, "serial device failed; reopening");
        *port = None;
    };
    if !send(LinkEvent::Connected { peer: path.into() }) {
        return;
    }
    while !plumbing.events.is_closed() {
        let Some(device) = port.as_mut() else {
            thread::sleep(REOPEN_INTERVAL);
            let Ok(device) = open_port(path, baud) else {
                continue;
            };
            let Ok(writer) = device.try_clone() else {
                continue;
            };
            *shared.lock().unwrap_or_else(|p| p.into_inner()) = Some(writer);
            port = Some(device);
            if !send(LinkEvent::Connected { peer: path.into() }) {
                return;
            }
            continue;
        };
        match device.read(&mut buffer) {
            Ok(0) => fail(&mut port, "end of file"),
            Ok(len) => {
                parser.push(&buffer[..len], &mut frames);
                for frame in frames.drain(..) {
                    if !send(LinkEvent::Frame(Box::new(frame))) {
                        return;
                    }
                }
            }
            Err(error)
                if matches!(
                    error.kind(),
                    IoKind::TimedOut | IoKind::WouldBlock | IoKind::Interrupted
                ) => {}
            Err(error) => fail(&mut port, &error.to_string()),
        }
        if port.is_none() {
            *shared.lock().unwrap_or_else(|p| p.into_inner()) = None;
            if !send(LinkEvent::Disconnected { peer: path.into() }) {
                return;
            }
        }
    }
}

/// Writes queued frames, paced by the bandwidth model when there is one.
fn write(
    runtime: &tokio::runtime::Handle,
    mut queue: mpsc::Receiver<Outgoing>,
    shared: &SharedPort,
    mut bucket: Option<TokenBucket>,
    plumbing: &Plumbing,
) {
    loop {
        let next = runtime.block_on(async {
            tokio::select! {
                _ = plumbing.events.closed() => None,
                bytes = queue.recv() => bytes,
            }
        });
        let Some(Outgoing { raw: bytes, .. }) = next else {
            return;
        };
        if let Some(bucket) = bucket.as_mut() {
            bucket.take(bytes.len());
        }
        let mut port = shared.lock().unwrap_or_else(|p| p.into_inner());
        let written = match port.as_mut() {
            Some(port) => port.write_all(&bytes).and_then(|()| port.flush()),
            None => Err(IoKind::NotConnected.into()),
        };
        match written {
            Ok(()) => plumbing.stats.add_frame_out(bytes.len()),
            Err(error) => {
                tracing::debug!(%error, "serial write failed");
                plumbing.stats.add_frame_unsent();
            }
        }
    }
}

/// The line-rate model: at most [`BUCKET_BYTES`] plus `rate` bytes per second of elapsed time.
#[derive(Debug)]
struct TokenBucket {
    rate_bytes_per_s: f64,
    tokens: f64,
    last: Instant,
}

impl TokenBucket {
    fn new(rate_bytes_per_s: f64) -> Self {
        Self {
            rate_bytes_per_s,
            tokens: BUCKET_BYTES as f64,
            last: Instant::now(),
        }
    }

    /// Blocks until `len` bytes may go out, then spends them.
    fn take(&mut self, len: usize) {
        let needed = len.min(BUCKET_BYTES) as f64;
        loop {
            let now = Instant::now();
            let elapsed = now.duration_since(self.last).as_secs_f64();
            self.tokens = (self.tokens + elapsed * self.rate_bytes_per_s).min(BUCKET_BYTES as f64);
            self.last = now;
            if self.tokens >= needed {
                self.tokens -= len as f64;
                return;
            }
            thread::sleep(Duration::from_secs_f64(
                (needed - self.tokens) / self.rate_bytes_per_s,
            ));
        }
    }
}
