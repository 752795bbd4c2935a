//! The raw ping-pong floor: one request of HIL_SENSOR's size, one answer of HIL_ACTUATOR_CONTROLS' size,
//! over a blocking loopback socket of the same kind as the loop, no parsing, no runtime. A lockstep cycle
//! can go no faster than this round trip.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::Serialize;

use crate::frames;
use crate::stats::Tail;

/// Socket kind of a loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SocketKind {
    /// UDP datagrams (the reference firmware's link).
    Udp,
    /// A TCP stream with TCP_NODELAY (PX4 SITL's link).
    Tcp,
}

impl SocketKind {
    /// `udp` or `tcp`.
    pub fn name(self) -> &'static str {
        match self {
            SocketKind::Udp => "udp",
            SocketKind::Tcp => "tcp",
        }
    }
}

/// How long the answering side waits for a request before giving up.
const IDLE_TIMEOUT: Duration = Duration::from_secs(10);

/// The answering side: binds a loopback port, calls `ready` with it, then answers every request until the
/// peer stops (TCP: closes; UDP: sends a 1-byte datagram) or nothing comes for 10 s.
pub fn pong(kind: SocketKind, ready: impl FnOnce(u16)) -> Result<()> {
    let (request, answer) = frames::cycle_sizes();
    let reply = vec![0x5A_u8; answer];
    match kind {
        SocketKind::Udp => {
            let socket = UdpSocket::bind("127.0.0.1:0")?;
            socket.set_read_timeout(Some(IDLE_TIMEOUT))?;
            ready(socket.local_addr()?.port());
            let mut buffer = vec![0; 2048];
            loop {
                let Ok((len, peer)) = socket.recv_from(&mut buffer) else {
                    return Ok(());
                };
                if len <= 1 {
                    return Ok(());
                }
                socket.send_to(&reply, peer)?;
            }
        }
        SocketKind::Tcp => {
            let listener = TcpListener::bind("127.0.0.1:0")?;
            ready(listener.local_addr()?.port());
            let (mut stream, _) = listener.accept()?;
            stream.set_nodelay(true)?;
            stream.set_read_timeout(Some(IDLE_TIMEOUT))?;
            let mut buffer = vec![0; request];
            while stream.read_exact(&mut buffer).is_ok() {
                stream.write_all(&reply)?;
            }
            Ok(())
        }
    }
}

/// What the requesting side measured.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PingResult {
    /// Round trips per second over the measured window.
    pub round_trips_per_s: f64,
    /// Round-trip times.
    pub rtt: Tail,
}

/// The requesting side: `warmup` of round trips, then `duration` measured, against `127.0.0.1:port`.
pub fn ping(
    kind: SocketKind,
    port: u16,
    warmup: Duration,
    duration: Duration,
) -> Result<PingResult> {
    let (request, answer) = frames::cycle_sizes();
    let payload = vec![0xA5_u8; request];
    let peer = SocketAddr::from(([127, 0, 0, 1], port));
    let mut buffer = vec![0; answer.max(2048)];
    let mut rtts_us = Vec::with_capacity(1 << 20);
    let mut round_trip: Box<dyn FnMut() -> Result<()>> = match kind {
        SocketKind::Udp => {
            let socket = UdpSocket::bind("127.0.0.1:0")?;
            socket.connect(peer)?;
            socket.set_read_timeout(Some(Duration::from_secs(2)))?;
            Box::new(move || {
                socket.send(&payload)?;
                let len = socket.recv(&mut buffer).context("no answer within 2 s")?;
                if len != answer {
                    bail!("answer of {len} bytes, expected {answer}");
                }
                Ok(())
            })
        }
        SocketKind::Tcp => {
            let mut stream = TcpStream::connect(peer)?;
            stream.set_nodelay(true)?;
            stream.set_read_timeout(Some(Duration::from_secs(2)))?;
            Box::new(move || {
                stream.write_all(&payload)?;
                stream.read_exact(&mut buffer[..answer])?;
                Ok(())
            })
        }
    };
    let warm_until = Instant::now() + warmup;
    while Instant::now() < warm_until {
        round_trip()?;
    }
    let start = Instant::now();
    let mut count = 0_u64;
    loop {
        let before = Instant::now();
        if before.duration_since(start) >= duration {
            break;
        }
        round_trip()?;
        rtts_us.push(before.elapsed().as_secs_f64() * 1e6);
        count += 1;
    }
    let elapsed = start.elapsed().as_secs_f64();
    drop(round_trip);
    if kind == SocketKind::Udp {
        // Tell the answering side to stop.
        let socket = UdpSocket::bind("127.0.0.1:0")?;
        socket.send_to(&[0], peer)?;
    }
    Ok(PingResult {
        round_trips_per_s: count as f64 / elapsed,
        rtt: Tail::of(&rtts_us),
    })
}
