//! A minimal ground station for the loop runs: folds what the simulator publishes (simulated time from
//! DEBUG_VECT `truth_pos`, altitude, heartbeats, COMMAND_ACKs) and flies the bench's opening — arm (retried
//! while TEMPORARILY_REJECTED), take off to the default height — then watches simulated time against the
//! wall clock. The logic is blocking; frames come either from a UDP socket (cross-process runs) or from an
//! in-process [`Link`] read by a tokio task.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use protocol::common::{COMMAND_LONG_DATA, MavCmd, MavMessage, MavResult};
use protocol::frame::{Frame, FrameEncoder, FrameParser};
use protocol::ids::{AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::link::{Link, LinkEvent, LinkSender};
use protocol::mapping::{self, HeartbeatKind};
use protocol::stats::LinkStats;

/// The ground station's system id (QGroundControl's).
const GCS_SYSTEM_ID: u8 = 255;
/// Its component id (MAV_COMP_ID_MISSIONPLANNER).
const GCS_COMPONENT_ID: u8 = 190;
/// Wall time to wait for one COMMAND_ACK before resending.
const ACK_TIMEOUT: Duration = Duration::from_millis(1000);
/// True altitude above which the vehicle counts as airborne, m.
const AIRBORNE_M: f64 = 1.0;

/// What the ground station has seen.
#[derive(Debug, Clone, Default)]
pub struct Seen {
    /// The simulator's address (UDP: where its datagrams come from).
    pub server: Option<SocketAddr>,
    /// A HEARTBEAT from the firmware (component 1).
    pub firmware: bool,
    /// A HEARTBEAT from the simulator (component 51).
    pub simulator: bool,
    /// The latest simulated time (DEBUG_VECT `truth_pos`), µs, and when it arrived.
    pub sim_clock: Option<(u64, Instant)>,
    /// True altitude above the floor, m (−z of `truth_pos`).
    pub altitude_m: f64,
    /// COMMAND_ACKs from the firmware not yet consumed.
    pub acks: Vec<(MavCmd, MavResult)>,
    /// Frames received.
    pub frames: u64,
}

impl Seen {
    fn apply(&mut self, frame: &Frame, now: Instant) {
        self.frames += 1;
        let Some(message) = &frame.message else {
            return;
        };
        match message {
            MavMessage::HEARTBEAT(_) => match frame.header.component_id {
                AUTOPILOT_COMPONENT_ID => self.firmware = true,
                SIM_COMPONENT_ID => self.simulator = true,
                _ => {}
            },
            MavMessage::DEBUG_VECT(v) if v.name.to_str().unwrap_or("") == "truth_pos" => {
                self.sim_clock = Some((v.time_usec, now));
                self.altitude_m = -f64::from(v.z);
            }
            MavMessage::COMMAND_ACK(ack) if frame.header.component_id == AUTOPILOT_COMPONENT_ID => {
                self.acks.push((ack.command, ack.result));
            }
            _ => {}
        }
    }
}

enum Out {
    Udp(UdpSocket),
    Link(LinkSender),
}

struct Shared {
    seen: Mutex<Seen>,
    stop: AtomicBool,
}

/// A running ground station.
pub struct Gcs {
    shared: Arc<Shared>,
    out: Out,
    encoder: Mutex<FrameEncoder>,
    local_port: Option<u16>,
    reader: Option<JoinHandle<()>>,
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Gcs {
    /// Listens on a free loopback UDP port (give it to `hil-server --gcs udpout:127.0.0.1:PORT`).
    pub fn udp() -> Result<Gcs> {
        let socket = UdpSocket::bind("127.0.0.1:0")?;
        socket.set_read_timeout(Some(Duration::from_millis(50)))?;
        let local_port = socket.local_addr()?.port();
        let shared = Arc::new(Shared {
            seen: Mutex::new(Seen::default()),
            stop: AtomicBool::new(false),
        });
        let reader = {
            let socket = socket.try_clone()?;
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("bench-gcs".into())
                .spawn(move || {
                    let mut parser = FrameParser::new(Arc::new(LinkStats::new()));
                    let mut frames = Vec::new();
                    let mut buffer = vec![0; 65_536];
                    while !shared.stop.load(Ordering::Relaxed) {
                        let Ok((len, peer)) = socket.recv_from(&mut buffer) else {
                            continue;
                        };
                        parser.push(&buffer[..len], &mut frames);
                        let now = Instant::now();
                        let mut seen = lock(&shared.seen);
                        seen.server = Some(peer);
                        for frame in frames.drain(..) {
                            seen.apply(&frame, now);
                        }
                    }
                })?
        };
        Ok(Gcs {
            shared,
            out: Out::Udp(socket),
            encoder: Mutex::new(FrameEncoder::new(GCS_SYSTEM_ID, GCS_COMPONENT_ID)),
            local_port: Some(local_port),
            reader: Some(reader),
        })
    }

    /// Reads `link` (the ground-station end of an in-process pair) on the current tokio runtime.
    pub fn over_link(mut link: Link) -> Gcs {
        let shared = Arc::new(Shared {
            seen: Mutex::new(Seen::default()),
            stop: AtomicBool::new(false),
        });
        let sender = link.sender();
        let reader_shared = shared.clone();
        tokio::spawn(async move {
            while let Some(event) = link.recv().await {
                if reader_shared.stop.load(Ordering::Relaxed) {
                    return;
                }
                if let LinkEvent::Frame(frame) = event {
                    lock(&reader_shared.seen).apply(&frame, Instant::now());
                }
            }
        });
        Gcs {
            shared,
            out: Out::Link(sender),
            encoder: Mutex::new(FrameEncoder::new(GCS_SYSTEM_ID, GCS_COMPONENT_ID)),
            local_port: None,
            reader: None,
        }
    }

    /// The UDP port it listens on.
    pub fn port(&self) -> Option<u16> {
        self.local_port
    }

    /// A copy of what it has seen.
    pub fn seen(&self) -> Seen {
        lock(&self.shared.seen).clone()
    }

    /// The latest simulated time, µs, and when it arrived.
    pub fn sim_clock(&self) -> Option<(u64, Instant)> {
        lock(&self.shared.seen).sim_clock
    }

    fn send(&self, message: &MavMessage) -> Result<()> {
        let frame = lock(&self.encoder).encode(message);
        match &self.out {
            Out::Udp(socket) => {
                let Some(server) = lock(&self.shared.seen).server else {
                    bail!("nothing heard from the simulator yet");
                };
                socket.send_to(&frame.raw, server)?;
            }
            Out::Link(sender) => sender.send(&frame)?,
        }
        Ok(())
    }

    /// Polls until `done` holds (true) or `timeout` passes (false).
    pub fn wait(&self, timeout: Duration, done: impl Fn(&Seen) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if done(&lock(&self.shared.seen)) {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Sends COMMAND_LONG to the firmware and returns its COMMAND_ACK result (resent after 1 s, 8 tries: a
    /// loaded machine may starve either process for a while).
    pub fn command(&self, command: MavCmd, params: [f32; 7]) -> Result<MavResult> {
        let message = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: params[3],
            param5: params[4],
            param6: params[5],
            param7: params[6],
            command,
            target_system: SIM_SYSTEM_ID,
            target_component: AUTOPILOT_COMPONENT_ID,
            confirmation: 0,
        });
        for _ in 0..8 {
            lock(&self.shared.seen).acks.clear();
            self.send(&mapping::heartbeat(HeartbeatKind::GroundStation))?;
            self.send(&message)?;
            let acked = self.wait(ACK_TIMEOUT, |s| s.acks.iter().any(|(c, _)| *c == command));
            if acked {
                let seen = lock(&self.shared.seen);
                if let Some((_, result)) = seen.acks.iter().find(|(c, _)| *c == command) {
                    return Ok(*result);
                }
            }
        }
        bail!("no COMMAND_ACK for {command:?} after 8 tries")
    }

    /// The bench's opening: waits for both heartbeats, arms (retrying while the estimator settles) and
    /// takes off to the firmware's default height; returns once the vehicle is above 1 m. `timeout` is wall
    /// time for the whole of it.
    pub fn arm_and_take_off(&self, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        let left = || deadline.saturating_duration_since(Instant::now());
        if !self.wait(left(), |s| s.firmware && s.simulator) {
            bail!("no HEARTBEAT from both the firmware and the simulator");
        }
        loop {
            match self.command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            )? {
                MavResult::MAV_RESULT_ACCEPTED => break,
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED if !left().is_zero() => {
                    std::thread::sleep(Duration::from_millis(20));
                }
                other => bail!("arming refused: {other:?}"),
            }
        }
        let mut takeoff = [0.0; 7];
        takeoff[3..].fill(f32::NAN);
        let result = self.command(MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff)?;
        if result != MavResult::MAV_RESULT_ACCEPTED {
            bail!("take-off refused: {result:?}");
        }
        if !self.wait(left(), |s| s.altitude_m > AIRBORNE_M) {
            bail!("the vehicle did not climb above {AIRBORNE_M} m");
        }
        Ok(())
    }

    /// Waits until simulated time reaches `sim_usec` (false after `timeout` wall time).
    pub fn wait_sim(&self, sim_usec: u64, timeout: Duration) -> bool {
        self.wait(timeout, |s| s.sim_clock.is_some_and(|(t, _)| t >= sim_usec))
    }

    /// Real-time factor over `window` of wall time from now: simulated µs advanced / wall µs, between the
    /// arrival instants of the first and last simulated time seen.
    pub fn real_time_factor(&self, window: Duration) -> Result<f64> {
        let Some((sim0, wall0)) = self.sim_clock() else {
            bail!("no simulated time seen yet");
        };
        std::thread::sleep(window);
        let Some((sim1, wall1)) = self.sim_clock() else {
            bail!("no simulated time seen");
        };
        let wall_us = wall1.duration_since(wall0).as_secs_f64() * 1e6;
        if wall_us <= 0.0 || sim1 <= sim0 {
            bail!("simulated time did not advance in {window:?}");
        }
        Ok((sim1 - sim0) as f64 / wall_us)
    }
}

impl Drop for Gcs {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(reader) = self.reader.take() {
            let _ = reader.join();
        }
    }
}
