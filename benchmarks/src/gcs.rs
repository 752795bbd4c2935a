//! A minimal ground station for the loop runs: folds what the simulator publishes (simulated time from
//! DEBUG_VECT `truth_pos`, altitude, heartbeats, COMMAND_ACKs) and flies the bench's opening — arm (retried
//! every 0.5 s of simulated time while TEMPORARILY_REJECTED), take off to the default height — then watches
//! simulated time against the wall clock.
//!
//! It is a task on the caller's tokio runtime reading one [`Link`]: a `udpin` socket for the cross-process
//! runs (`hil-server --gcs udpout:127.0.0.1:PORT`), or the ground-station end of a `Link::pair()` in
//! process, where it shares the server's thread and costs no wake-up across threads.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use protocol::common::{MavCmd, MavMessage, MavResult};
use protocol::frame::{Frame, FrameEncoder};
use protocol::ids::{AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::link::{Link, LinkEvent, LinkOptions, LinkSender};
use protocol::mapping::{self, HeartbeatKind};
use tokio::sync::Notify;
use tokio::task::JoinHandle;

/// The ground station's system id (QGroundControl's).
const GCS_SYSTEM_ID: u8 = 255;
/// Its component id (MAV_COMP_ID_MISSIONPLANNER).
const GCS_COMPONENT_ID: u8 = 190;
/// Wall time to wait for one COMMAND_ACK before resending (a loaded machine may starve a process).
const ACK_TIMEOUT: Duration = Duration::from_secs(1);
/// Sends of one command before giving up.
const COMMAND_ATTEMPTS: u32 = 8;
/// Simulated time between arming attempts while the estimator settles, µs.
const ARM_RETRY_US: u64 = 500_000;
/// True altitude above which the vehicle counts as airborne, m.
const AIRBORNE_M: f64 = 1.0;

/// What the ground station has seen.
#[derive(Debug, Clone, Default)]
pub struct Seen {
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

/// What the reader task and the waiters share.
#[derive(Default)]
struct Shared {
    seen: Mutex<Seen>,
    /// Wakes waiters after a frame, only while someone waits (no cost to the loop otherwise).
    changed: Notify,
    waiters: AtomicUsize,
}

/// A running ground station.
pub struct Gcs {
    shared: Arc<Shared>,
    sender: LinkSender,
    encoder: Mutex<FrameEncoder>,
    local_port: Option<u16>,
    reader: JoinHandle<()>,
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Gcs {
    /// Listens on a free loopback UDP port (give it to `hil-server --gcs udpout:127.0.0.1:PORT`).
    pub async fn udp() -> Result<Gcs> {
        let address = "udpin:127.0.0.1:0".parse()?;
        let link = Link::open(&address, &LinkOptions::default())
            .await
            .context("opening the ground station's udpin:127.0.0.1:0")?;
        Ok(Gcs::over_link(link))
    }

    /// Reads `link` on the current tokio runtime.
    pub fn over_link(mut link: Link) -> Gcs {
        let shared = Arc::new(Shared::default());
        let sender = link.sender();
        let local_port = link.local_addr().map(|a| a.port());
        let reader_shared = shared.clone();
        let reader = tokio::spawn(async move {
            while let Some(event) = link.recv().await {
                if let LinkEvent::Frame(frame) = event {
                    lock(&reader_shared.seen).apply(&frame, Instant::now());
                    if reader_shared.waiters.load(Ordering::Acquire) > 0 {
                        reader_shared.changed.notify_waiters();
                    }
                }
            }
        });
        Gcs {
            shared,
            sender,
            encoder: Mutex::new(FrameEncoder::new(GCS_SYSTEM_ID, GCS_COMPONENT_ID)),
            local_port,
            reader,
        }
    }

    /// The UDP port it listens on (`None` in process).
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
        self.sender.send(&frame)?;
        Ok(())
    }

    /// Waits until `done` holds (true) or `timeout` of wall time passes (false), woken by every frame.
    pub async fn wait(&self, timeout: Duration, done: impl Fn(&Seen) -> bool) -> bool {
        let deadline = tokio::time::Instant::now() + timeout;
        self.shared.waiters.fetch_add(1, Ordering::AcqRel);
        let result = loop {
            let notified = self.shared.changed.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            if done(&lock(&self.shared.seen)) {
                break true;
            }
            tokio::select! {
                () = &mut notified => {}
                () = tokio::time::sleep_until(deadline) => break done(&lock(&self.shared.seen)),
            }
        };
        self.shared.waiters.fetch_sub(1, Ordering::AcqRel);
        result
    }

    /// Waits until simulated time reaches `sim_usec` (false after `timeout` of wall time). Polls every
    /// millisecond instead of waking on every frame: the loop being measured is not interrupted (at 1000×
    /// real time that overshoots by about a simulated second, which no figure depends on).
    pub async fn wait_sim(&self, sim_usec: u64, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self.sim_clock().is_some_and(|(t, _)| t >= sim_usec) {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    }

    /// Waits for `us` of simulated time from the latest seen.
    async fn sleep_sim(&self, us: u64, timeout: Duration) -> bool {
        let now = self.sim_clock().map_or(0, |(t, _)| t);
        self.wait_sim(now + us, timeout).await
    }

    /// Sends COMMAND_LONG to the firmware and returns its COMMAND_ACK result (resent every second).
    pub async fn command(&self, command: MavCmd, params: [f32; 7]) -> Result<MavResult> {
        let message =
            protocol::mapping::command_long(SIM_SYSTEM_ID, AUTOPILOT_COMPONENT_ID, command, params);
        let acked = |s: &Seen| s.acks.iter().find(|(c, _)| *c == command).map(|a| a.1);
        for _ in 0..COMMAND_ATTEMPTS {
            lock(&self.shared.seen).acks.clear();
            self.send(&mapping::heartbeat(HeartbeatKind::GroundStation))?;
            self.send(&message)?;
            if self.wait(ACK_TIMEOUT, |s| acked(s).is_some()).await
                && let Some(result) = acked(&lock(&self.shared.seen))
            {
                return Ok(result);
            }
        }
        bail!("no COMMAND_ACK for {command:?} after {COMMAND_ATTEMPTS} tries")
    }

    /// The bench's opening: waits for both heartbeats, arms (retrying every 0.5 s of simulated time while
    /// the estimator settles) and takes off to the firmware's default height; returns once the vehicle is
    /// above 1 m. `timeout` is wall time for the whole of it.
    pub async fn arm_and_take_off(&self, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        let left = || deadline.saturating_duration_since(Instant::now());
        if !self.wait(left(), |s| s.firmware && s.simulator).await {
            bail!("no HEARTBEAT from both the firmware and the simulator");
        }
        loop {
            let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
            match self
                .command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm)
                .await?
            {
                MavResult::MAV_RESULT_ACCEPTED => break,
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED if !left().is_zero() => {
                    self.sleep_sim(ARM_RETRY_US, left()).await;
                }
                other => bail!("arming refused: {other:?}"),
            }
        }
        let mut takeoff = [0.0; 7];
        takeoff[3..].fill(f32::NAN);
        let result = self.command(MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff).await?;
        if result != MavResult::MAV_RESULT_ACCEPTED {
            bail!("take-off refused: {result:?}");
        }
        if !self.wait(left(), |s| s.altitude_m > AIRBORNE_M).await {
            bail!(
                "the vehicle did not climb above {AIRBORNE_M} m (altitude {:.2} m)",
                self.seen().altitude_m
            );
        }
        Ok(())
    }

    /// Real-time factor over `window` of wall time from now: simulated µs advanced / wall µs, between the
    /// arrival instants of the first and last simulated time seen.
    pub async fn real_time_factor(&self, window: Duration) -> Result<f64> {
        let Some((sim0, wall0)) = self.sim_clock() else {
            bail!("no simulated time seen yet");
        };
        tokio::time::sleep(window).await;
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
        self.reader.abort();
    }
}
