//! The minimal echo firmware: answers every primary HIL_SENSOR at once with HIL_ACTUATOR_CONTROLS carrying
//! its `time_usec` and fixed motor commands, over a blocking socket, no runtime, no estimator, no control. It
//! measures what the server costs on top of the socket round trip. As a probe in real-time mode it also
//! records the arrival interval of every HIL_SENSOR.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use protocol::common::MavMessage;
use protocol::frame::{Frame, FrameEncoder, FrameParser};
use protocol::ids::{AUTOPILOT_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::mapping::{self, HeartbeatKind};
use protocol::stats::LinkStats;
use serde::Serialize;
use vehicle_model::MotorCommands;

use crate::pingpong::SocketKind;
use crate::stats::Tail;

/// How the echo firmware runs.
#[derive(Debug, Clone)]
pub struct EchoOptions {
    /// Socket kind; UDP sends to the server's `udpin`, TCP connects to its `tcpin`.
    pub kind: SocketKind,
    /// The server's firmware port on 127.0.0.1.
    pub port: u16,
    /// Motor commands of every answer.
    pub commands: MotorCommands,
    /// Probe: record HIL_SENSOR arrival intervals for this long after the first one, then report them.
    pub probe: Option<Duration>,
    /// Nominal IMU period of the probed stream, µs (a gap above 1.5 periods counts as a missed period).
    pub period_us: f64,
}

/// HIL_SENSOR arrival intervals seen by the probe.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ProbeResult {
    /// |interval − period|.
    pub interval_jitter: Tail,
    /// Intervals longer than 1.5 periods (a period without a HIL_SENSOR).
    pub missed_periods: usize,
    /// Mean arrival rate, Hz.
    pub rate_hz: f64,
}

enum Socket {
    Udp(UdpSocket),
    Tcp(TcpStream),
}

impl Socket {
    fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self {
            Socket::Udp(s) => s.send(bytes).map(|_| ()),
            Socket::Tcp(s) => s.write_all(bytes),
        }
    }

    fn recv(&mut self, buffer: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Socket::Udp(s) => s.recv(buffer),
            Socket::Tcp(s) => s.read(buffer),
        }
    }
}

fn connect(kind: SocketKind, port: u16) -> Result<Socket> {
    let server = SocketAddr::from(([127, 0, 0, 1], port));
    let deadline = Instant::now() + Duration::from_secs(10);
    match kind {
        SocketKind::Udp => {
            let socket = UdpSocket::bind("127.0.0.1:0")?;
            socket.connect(server)?;
            Ok(Socket::Udp(socket))
        }
        SocketKind::Tcp => loop {
            match TcpStream::connect(server) {
                Ok(stream) => {
                    stream.set_nodelay(true)?;
                    return Ok(Socket::Tcp(stream));
                }
                Err(e) if Instant::now() > deadline => {
                    return Err(e).with_context(|| format!("connecting to tcpin {server}"));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        },
    }
}

/// Runs the echo firmware until the server goes quiet for 5 s (or the process is stopped); with a probe,
/// `report` gets the intervals once the probe window has passed (answering goes on).
pub fn run(options: &EchoOptions, mut report: impl FnMut(ProbeResult)) -> Result<()> {
    let mut socket = connect(options.kind, options.port)?;
    let mut encoder = FrameEncoder::new(SIM_SYSTEM_ID, AUTOPILOT_COMPONENT_ID);
    let heartbeat = mapping::heartbeat(HeartbeatKind::Quadrotor { armed: true });
    let mut parser = FrameParser::new(Arc::new(LinkStats::new()));
    let mut frames: Vec<Frame> = Vec::new();
    let mut buffer = vec![0; 65_536];
    let quiet_limit = Duration::from_secs(5);
    if let Socket::Udp(s) = &socket {
        // Until the server speaks, say hello every 100 ms (the udpin side answers peers it has heard).
        s.set_read_timeout(Some(Duration::from_millis(100)))?;
    } else if let Socket::Tcp(s) = &socket {
        s.set_read_timeout(Some(Duration::from_millis(100)))?;
    }
    socket.send(&encoder.encode(&heartbeat).raw)?;
    let mut last_heard = Instant::now();
    let mut last_heartbeat = Instant::now();
    let mut arrivals: Vec<Instant> = Vec::new();
    let mut probe_until: Option<Instant> = None;
    let mut reported = false;
    let mut heard_sensor = false;
    loop {
        let len = match socket.recv(&mut buffer) {
            Ok(0) => return Ok(()),
            Ok(len) => len,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::ConnectionRefused
                ) =>
            {
                if last_heard.elapsed() > quiet_limit && heard_sensor {
                    return Ok(());
                }
                if !heard_sensor || last_heartbeat.elapsed() >= Duration::from_secs(1) {
                    last_heartbeat = Instant::now();
                    let _ = socket.send(&encoder.encode(&heartbeat).raw);
                }
                continue;
            }
            Err(e) => return Err(e).context("receiving from the server"),
        };
        let now = Instant::now();
        last_heard = now;
        parser.push(&buffer[..len], &mut frames);
        for frame in frames.drain(..) {
            let Some(MavMessage::HIL_SENSOR(sensor)) = &frame.message else {
                continue;
            };
            if sensor.id != 0 {
                continue;
            }
            heard_sensor = true;
            let answer =
                mapping::hil_actuator_controls(sensor.time_usec, &options.commands, true, true);
            socket.send(&encoder.encode(&answer).raw)?;
            if let Some(window) = options.probe
                && !reported
            {
                let until = *probe_until.get_or_insert(now + window);
                if now < until {
                    arrivals.push(now);
                } else {
                    reported = true;
                    report(probe_result(&arrivals, options.period_us));
                }
            }
        }
        if last_heartbeat.elapsed() >= Duration::from_secs(1) {
            last_heartbeat = Instant::now();
            socket.send(&encoder.encode(&heartbeat).raw)?;
        }
    }
}

/// Interval statistics of HIL_SENSOR arrival instants against the nominal period.
pub fn probe_result(arrivals: &[Instant], period_us: f64) -> ProbeResult {
    let intervals: Vec<f64> = arrivals
        .windows(2)
        .map(|w| w[1].duration_since(w[0]).as_secs_f64() * 1e6)
        .collect();
    let jitter: Vec<f64> = intervals.iter().map(|i| (i - period_us).abs()).collect();
    let span = match (arrivals.first(), arrivals.last()) {
        (Some(a), Some(b)) => b.duration_since(*a).as_secs_f64(),
        _ => 0.0,
    };
    ProbeResult {
        interval_jitter: Tail::of(&jitter),
        missed_periods: intervals.iter().filter(|i| **i > 1.5 * period_us).count(),
        rate_hz: if span > 0.0 {
            intervals.len() as f64 / span
        } else {
            0.0
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probe_counts_gaps_as_missed_periods() {
        let t0 = Instant::now();
        let at = |us: u64| t0 + Duration::from_micros(us);
        let arrivals = [at(0), at(4000), at(8000), at(16_000), at(20_000)];
        let result = probe_result(&arrivals, 4000.0);
        assert_eq!(result.missed_periods, 1);
        assert_eq!(result.interval_jitter.samples, 4);
        assert_eq!(result.interval_jitter.max_us, 4000.0);
        assert_eq!(result.interval_jitter.p50_us, 0.0);
    }
}
