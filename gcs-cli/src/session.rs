//! One ground-station connection: a [`protocol::link::Link`], the [`Telemetry`] folded from it, commands with
//! their COMMAND_ACKs, and waiting in **simulated** time.
//!
//! The session speaks as a ground station (system 255, component 190), sends its own HEARTBEAT at 1 Hz and
//! talks to the firmware (component 1) and the simulator (component 51) only over MAVLink.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow, bail};
use mavlink::dialects::common::{
    COMMAND_ACK_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult,
    MavState, MavType,
};
use protocol::address::Address;
use protocol::frame::FrameEncoder;
use protocol::ids::{AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::link::{Link, LinkEvent, LinkOptions, LinkSender};
use protocol::sim_control::SimCommand;
use protocol::stats::{LinkStats, LinkStatsSnapshot};
use tokio::sync::{broadcast, watch};
use tokio::task::JoinHandle;

use crate::telemetry::Telemetry;

/// The ground station's MAVLink system id (QGroundControl's).
pub const GCS_SYSTEM_ID: u8 = 255;
/// The ground station's component id (MAV_COMP_ID_MISSIONPLANNER).
pub const GCS_COMPONENT_ID: u8 = 190;
/// Most link events the session's reader applies under one lock.
const READ_BATCH: usize = 64;
/// How long to wait for a COMMAND_ACK before resending, wall clock.
const ACK_TIMEOUT: Duration = Duration::from_millis(1000);
/// Sends of one command before giving up.
const COMMAND_ATTEMPTS: u32 = 4;
/// Simulated time that does not advance for this long (wall clock) is a stalled simulator.
const STALL_TIMEOUT: Duration = Duration::from_secs(15);

/// Explains why nothing (or not everything) was heard on `address` after `waited`.
pub fn diagnose_silence(address: &Address, telemetry: &Telemetry, waited: Duration) -> String {
    let waited = waited.as_secs_f64();
    match (
        telemetry.firmware.is_some(),
        telemetry.simulator_heartbeat.is_some(),
    ) {
        (true, false) => format!(
            "heartbeats from the autopilot on {address} but none from the simulator (component \
             {SIM_COMPONENT_ID}) within {waited:.0} s: this link does not go through hil-server, so there is \
             no truth and no sim control. Connect to hil-server's --gcs output instead."
        ),
        (false, true) => format!(
            "the simulator (component {SIM_COMPONENT_ID}) is heard on {address}, but no HEARTBEAT from the \
             autopilot (component {AUTOPILOT_COMPONENT_ID}) within {waited:.0} s: the firmware is not \
             started, not connected to hil-server's --firmware link, or still booting."
        ),
        _ => {
            let any = if telemetry.frames_by_source.is_empty() {
                "nothing was received"
            } else {
                "frames arrived, but no HEARTBEAT from component 1 or 51"
            };
            let serial = if matches!(address, Address::Serial { .. }) {
                ", or a ground station (QGroundControl, MAVProxy) already holding the serial port"
            } else {
                ", or another ground station already bound to this port"
            };
            format!(
                "no HEARTBEAT on {address} within {waited:.0} s ({any}). Likely causes: wrong port (hil-server's \
                 --gcs must send to this address), firmware or simulator not started{serial}."
            )
        }
    }
}

struct Shared {
    telemetry: Mutex<Telemetry>,
}

/// A live ground-station connection.
pub struct Session {
    address: Address,
    sender: LinkSender,
    stats: Arc<LinkStats>,
    local_addr: Option<std::net::SocketAddr>,
    shared: Arc<Shared>,
    changes: watch::Receiver<u64>,
    acks: broadcast::Sender<(u8, COMMAND_ACK_DATA)>,
    encoder: Mutex<FrameEncoder>,
    tasks: Vec<JoinHandle<()>>,
}

impl Drop for Session {
    fn drop(&mut self) {
        for task in &self.tasks {
            task.abort();
        }
    }
}

impl Session {
    /// Opens `address` and starts listening; `record` keeps the telemetry history (checks, experiments).
    pub async fn open(address: &Address, record: bool) -> anyhow::Result<Session> {
        let link = Link::open(address, &LinkOptions::default())
            .await
            .with_context(|| format!("opening the ground-station link {address}"))?;
        Ok(Session::from_link(link, record))
    }

    /// Wraps an already open link (tests use [`Link::pair`]).
    pub fn from_link(link: Link, record: bool) -> Session {
        Session::from_link_observed(link, record, |_| {})
    }

    /// Wraps an already open link as [`Session::from_link`] does, and hands every event of the link to
    /// `observe` first, on the session's reader task: each frame as received (decoded or not) and each peer
    /// change. For callers that keep more than [`Telemetry`] does (the end-to-end tests keep every truth
    /// sample and every STATUSTEXT); the telemetry is updated, and waiters woken, after `observe` returns.
    pub fn from_link_observed(
        mut link: Link,
        record: bool,
        mut observe: impl FnMut(&LinkEvent) + Send + 'static,
    ) -> Session {
        let shared = Arc::new(Shared {
            telemetry: Mutex::new(Telemetry::new(record)),
        });
        let (change_tx, changes) = watch::channel(0_u64);
        let (acks, _) = broadcast::channel(64);
        let sender = link.sender();
        let stats = link.stats();
        let address = link.address().clone();
        let local_addr = link.local_addr();
        let reader = {
            let shared = Arc::clone(&shared);
            let acks = acks.clone();
            tokio::spawn(async move {
                // What has queued up is applied under one lock and announced with one change.
                let mut events = Vec::with_capacity(READ_BATCH);
                while link.recv_many(&mut events, READ_BATCH).await > 0 {
                    let now = Instant::now();
                    let mut telemetry = lock(&shared.telemetry);
                    for event in events.drain(..) {
                        observe(&event);
                        let LinkEvent::Frame(frame) = event else {
                            continue;
                        };
                        let Some(message) = &frame.message else {
                            continue;
                        };
                        telemetry.apply(&frame.header, message, now);
                        if let MavMessage::COMMAND_ACK(ack) = message {
                            let _ = acks.send((frame.header.component_id, ack.clone()));
                        }
                    }
                    drop(telemetry);
                    change_tx.send_modify(|n| *n = n.wrapping_add(1));
                }
            })
        };
        let heartbeat = {
            let sender = sender.clone();
            tokio::spawn(async move {
                let mut encoder = FrameEncoder::new(GCS_SYSTEM_ID, GCS_COMPONENT_ID);
                let mut tick = tokio::time::interval(Duration::from_secs(1));
                loop {
                    tick.tick().await;
                    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                        custom_mode: 0,
                        mavtype: MavType::MAV_TYPE_GCS,
                        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                        base_mode: MavModeFlag::empty(),
                        system_status: MavState::MAV_STATE_ACTIVE,
                        mavlink_version: 3,
                    });
                    if sender.send(&encoder.encode(&hb)).is_err() {
                        break;
                    }
                }
            })
        };
        Session {
            address,
            sender,
            stats,
            local_addr,
            shared,
            changes,
            acks,
            encoder: Mutex::new(FrameEncoder::new(GCS_SYSTEM_ID, GCS_COMPONENT_ID)),
            tasks: vec![reader, heartbeat],
        }
    }

    /// The bound local address (for `udpin` on port 0: the port to tell the simulator).
    pub fn local_addr(&self) -> Option<std::net::SocketAddr> {
        self.local_addr
    }

    /// A copy of the telemetry (cheap without history).
    pub fn telemetry(&self) -> Telemetry {
        lock(&self.shared.telemetry).clone()
    }

    /// Reads the telemetry in place.
    pub fn with<R>(&self, f: impl FnOnce(&Telemetry) -> R) -> R {
        f(&lock(&self.shared.telemetry))
    }

    /// The link's counters.
    pub fn link_stats(&self) -> LinkStatsSnapshot {
        self.stats.snapshot()
    }

    /// Latest simulated time, s.
    pub fn sim_time(&self) -> Option<f64> {
        self.with(|t| t.sim_time_s)
    }

    /// Sends a message as the ground station.
    pub fn send(&self, message: &MavMessage) -> anyhow::Result<()> {
        let frame = lock(&self.encoder).encode(message);
        self.sender
            .send(&frame)
            .with_context(|| format!("sending {} on {}", message_name(message), self.address))
    }

    /// Waits (wall clock, at most `timeout`) until both the autopilot and the simulator have sent a HEARTBEAT;
    /// the error explains the likely causes.
    pub async fn wait_for_vehicle(&self, timeout: Duration) -> anyhow::Result<()> {
        let started = Instant::now();
        let ready = |t: &Telemetry| t.firmware.is_some() && t.simulator_heartbeat.is_some();
        self.wait_until(ready, timeout).await.map_err(|_| {
            anyhow!(self.with(|t| diagnose_silence(&self.address, t, started.elapsed())))
        })
    }

    /// Waits until `condition` holds on the telemetry, at most `timeout` of wall-clock time.
    pub async fn wait_until(
        &self,
        condition: impl Fn(&Telemetry) -> bool,
        timeout: Duration,
    ) -> Result<(), tokio::time::error::Elapsed> {
        let mut changes = self.changes.clone();
        tokio::time::timeout(timeout, async {
            loop {
                if self.with(&condition) {
                    return;
                }
                if changes.changed().await.is_err() {
                    // The link closed: nothing will change any more; let the timeout report it.
                    std::future::pending::<()>().await;
                }
            }
        })
        .await
    }

    /// Waits until simulated time reaches `time_s`. Fails if simulated time stops advancing.
    pub async fn until_sim(&self, time_s: f64) -> anyhow::Result<()> {
        let reached = |t: &Telemetry| t.sim_time_s.is_some_and(|now| now >= time_s);
        while !self.wait_sim(reached, f64::INFINITY).await? {}
        Ok(())
    }

    /// Waits until `condition` holds, at most `timeout_s` of simulated time; `Ok(false)` if it never did.
    /// Fails if simulated time stops advancing.
    pub async fn wait_sim(
        &self,
        condition: impl Fn(&Telemetry) -> bool,
        timeout_s: f64,
    ) -> anyhow::Result<bool> {
        let deadline = self.current_sim_time().await? + timeout_s;
        loop {
            let (done, now) =
                self.with(|t| (condition(t), t.sim_time_s.unwrap_or(f64::NEG_INFINITY)));
            if done {
                return Ok(true);
            }
            if now >= deadline {
                return Ok(false);
            }
            let changed = |t: &Telemetry| condition(t) || t.sim_time_s.is_some_and(|s| s > now);
            self.wait_until(changed, STALL_TIMEOUT)
                .await
                .map_err(|_| self.stalled(Some(now)))?;
        }
    }

    fn stalled(&self, at_s: Option<f64>) -> anyhow::Error {
        anyhow!(
            "simulated time {} on {} for {} s: the simulator stopped publishing (paused, exited, or the \
             firmware stopped answering in lockstep)",
            at_s.map_or("never arrived".to_string(), |t| format!(
                "stalled at {t:.2} s"
            )),
            self.address,
            STALL_TIMEOUT.as_secs()
        )
    }

    /// Waits `seconds` of simulated time; returns the simulated time reached.
    pub async fn sleep_sim(&self, seconds: f64) -> anyhow::Result<f64> {
        let now = self.current_sim_time().await?;
        self.until_sim(now + seconds).await?;
        self.current_sim_time().await
    }

    /// The latest simulated time, waiting for the first one if none was seen yet.
    pub async fn current_sim_time(&self) -> anyhow::Result<f64> {
        if let Some(t) = self.sim_time() {
            return Ok(t);
        }
        self.wait_until(|t| t.sim_time_s.is_some(), STALL_TIMEOUT)
            .await
            .map_err(|_| self.stalled(None))?;
        self.sim_time().context("no simulated time")
    }

    /// Sends a COMMAND_LONG and waits for its COMMAND_ACK from `target_component` (resending a few times);
    /// returns the ACK's result.
    pub async fn command(
        &self,
        target_system: u8,
        target_component: u8,
        command: MavCmd,
        params: [f32; 7],
    ) -> anyhow::Result<MavResult> {
        let message =
            protocol::mapping::command_long(target_system, target_component, command, params);
        self.command_message(message, target_component, command)
            .await
    }

    async fn command_message(
        &self,
        mut message: MavMessage,
        target_component: u8,
        command: MavCmd,
    ) -> anyhow::Result<MavResult> {
        let mut acks = self.acks.subscribe();
        for attempt in 0..COMMAND_ATTEMPTS {
            if let MavMessage::COMMAND_LONG(data) = &mut message {
                data.confirmation = u8::try_from(attempt).unwrap_or(u8::MAX);
            }
            self.send(&message)?;
            let deadline = tokio::time::Instant::now() + ACK_TIMEOUT;
            loop {
                match tokio::time::timeout_at(deadline, acks.recv()).await {
                    Err(_) => break,
                    Ok(Ok((component, ack)))
                        if component == target_component && ack.command == command =>
                    {
                        return Ok(ack.result);
                    }
                    Ok(Ok(_)) | Ok(Err(broadcast::error::RecvError::Lagged(_))) => {}
                    Ok(Err(broadcast::error::RecvError::Closed)) => {
                        bail!("link {} closed", self.address)
                    }
                }
            }
        }
        bail!(
            "no COMMAND_ACK for {command:?} from component {target_component} on {} after {COMMAND_ATTEMPTS} tries",
            self.address
        )
    }

    /// Sends a sim-control command to the simulator and requires it accepted.
    pub async fn sim(&self, command: SimCommand) -> anyhow::Result<()> {
        let message = command.to_command_long(SIM_SYSTEM_ID, SIM_COMPONENT_ID);
        let id = match &message {
            MavMessage::COMMAND_LONG(data) => data.command,
            _ => unreachable!("sim-control commands are COMMAND_LONG"),
        };
        let result = self.command_message(message, SIM_COMPONENT_ID, id).await?;
        if result != MavResult::MAV_RESULT_ACCEPTED {
            bail!("the simulator answered {command:?} with {result:?}");
        }
        Ok(())
    }
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn message_name(message: &MavMessage) -> &'static str {
    use mavlink::Message as _;
    message.message_name()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::tests::{debug_vect, heartbeat};
    use mavlink::dialects::common::MavResult;
    use protocol::frame::FrameEncoder;

    fn address() -> Address {
        "udpin:127.0.0.1:14550".parse().unwrap()
    }

    #[test]
    fn silence_names_address_and_causes() {
        let t = Telemetry::new(false);
        let m = diagnose_silence(&address(), &t, Duration::from_secs(5));
        assert!(m.contains("udpin:127.0.0.1:14550"), "{m}");
        assert!(m.contains("wrong port") && m.contains("not started"), "{m}");
        let serial: Address = "serial:/dev/ttyACM0:921600".parse().unwrap();
        let m = diagnose_silence(&serial, &t, Duration::from_secs(5));
        assert!(m.contains("holding the serial port"), "{m}");
    }

    #[test]
    fn missing_simulator_is_named() {
        let mut t = Telemetry::new(false);
        t.apply(
            &crate::telemetry::tests::header(1),
            &heartbeat(0, false),
            Instant::now(),
        );
        let m = diagnose_silence(&address(), &t, Duration::from_secs(5));
        assert!(m.contains("none from the simulator"), "{m}");
    }

    #[tokio::test]
    async fn the_observer_sees_each_frame_before_the_telemetry_does() {
        let (gcs_side, sim_side) = Link::pair();
        let seen = Arc::new(Mutex::new(Vec::new()));
        let session = {
            let seen = Arc::clone(&seen);
            Session::from_link_observed(gcs_side, false, move |event| {
                if let LinkEvent::Frame(frame) = event {
                    lock(&seen).push(frame.header.component_id);
                }
            })
        };
        let mut fw = FrameEncoder::new(1, AUTOPILOT_COMPONENT_ID);
        let _ = sim_side.sender().send(&fw.encode(&heartbeat(0, false)));
        session
            .wait_until(|t| t.firmware.is_some(), Duration::from_secs(5))
            .await
            .unwrap();
        assert_eq!(*lock(&seen), [AUTOPILOT_COMPONENT_ID]);
    }

    #[tokio::test]
    async fn commands_wait_for_their_ack_and_time_follows_the_simulator() {
        let (gcs_side, mut sim_side) = Link::pair();
        let session = Session::from_link(gcs_side, true);
        let sim_tx = sim_side.sender();
        let sim = Arc::new(Mutex::new(FrameEncoder::new(1, SIM_COMPONENT_ID)));
        let mut fw = FrameEncoder::new(1, AUTOPILOT_COMPONENT_ID);
        let send = {
            let (sim, sim_tx) = (Arc::clone(&sim), sim_tx.clone());
            move |m: &MavMessage| {
                let _ = sim_tx.send(&lock(&sim).encode(m));
            }
        };
        send(&heartbeat(0, false));
        let _ = sim_tx.send(&fw.encode(&heartbeat(0, false)));
        // The simulator's clock: 20 ms of simulated time per tick.
        let clock = {
            let send = send.clone();
            tokio::spawn(async move {
                let mut t = 0.0;
                loop {
                    t += 0.02;
                    send(&debug_vect("truth_pos", t, [0.0; 3]));
                    tokio::time::sleep(Duration::from_millis(2)).await;
                }
            })
        };
        let responder = tokio::spawn(async move {
            while let Some(event) = sim_side.recv().await {
                let LinkEvent::Frame(frame) = event else {
                    continue;
                };
                if let Some(MavMessage::COMMAND_LONG(c)) = frame.message {
                    send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                        command: c.command,
                        result: MavResult::MAV_RESULT_ACCEPTED,
                        ..COMMAND_ACK_DATA::default()
                    }));
                }
            }
        });
        session
            .wait_for_vehicle(Duration::from_secs(5))
            .await
            .unwrap();
        session.sim(SimCommand::Release).await.unwrap();
        let before = session.current_sim_time().await.unwrap();
        let reached = session.sleep_sim(0.2).await.unwrap();
        assert!(reached >= before + 0.2);
        let history_len = session.with(|t| {
            t.history
                .as_ref()
                .map_or(0, |h| h.truth_pos_ned_m.all().len())
        });
        assert!(history_len >= 10);
        clock.abort();
        responder.abort();
    }
}
