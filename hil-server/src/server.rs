//! The server loop: one task owns the simulation; link readers feed it events; it steps the world on the
//! lockstep answers or the wall clock, routes traffic, answers sim control, publishes and records.
//!
//! Lockstep (docs/px4-contract.md):
//! - **Freewheel** until the firmware answers the last HIL_SENSOR sent on the current clock: one HIL_SENSOR
//!   per IMU period, paced by the speed factor (real time under `--speed max`: nobody is answering yet),
//!   zero motor commands, a HEARTBEAT before every HIL_SENSOR. Any other answer (to an older sensor, or to
//!   one of a clock before a restart) is counted stale or unexpected and freewheel goes on.
//! - Then **one IMU period per answer**: the first answer whose `time_usec` is the last HIL_SENSOR's
//!   applies its motor commands and steps once. PX4 answers only once its lockstep components have finished
//!   the step, stamped with the time of the HIL_SENSOR it took, and sends HIL_ACTUATOR_CONTROLS again
//!   whenever its outputs are published within the same step: such a repeat (and a second answer to a
//!   resent HIL_SENSOR) is counted as a duplicate, which is not a fault; stale (older) and unexpected
//!   answers are faults; all three are ignored. `--speed X` caps the pace at X × real time; `max` steps as
//!   soon as the answer is in.
//! - No answer within the answer timeout: a warning naming the HIL_SENSOR and a resend of it (a lost UDP
//!   datagram must not deadlock), never a step.
//! - The firmware (re)connecting — a sender that speaks like a firmware taking the link over, reported by
//!   the link as `Connected` ([`FIRMWARE_PEERS`]: never garbage or a silent connection, never while the
//!   firmware served is alive) — gets a reset vehicle and a fresh clock from 0, back in freewheel. Other
//!   senders and connections the link holds or refuses are reported and never reset anything. A disconnect
//!   or a second of silence is reported at once.
//!
//! Real time: HIL_SENSOR every IMU period on a monotonic clock (bursting to catch up, re-anchored after a
//! second behind), the latest motor commands applied (zero once older than 0.2 s of simulated time).

use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use mavlink::dialects::common::{
    COMMAND_LONG_DATA, HIL_ACTUATOR_CONTROLS_DATA, MavMessage, MavResult, MavSeverity,
};
use protocol::frame::{Frame, FrameEncoder};
use protocol::ids::{SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::link::{Link, LinkEvent, LinkSender, PeerPolicy};
use protocol::mapping::{self, HeartbeatKind};
use protocol::stats::LinkStats;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use tokio::time::Instant;
use vehicle_model::MotorCommands;

use crate::clock::{Alarm, JitterStats, Pacer, SPIN_BEFORE, Speed};
use crate::config::{Config, Mode};
use crate::control::{self, Outcome};
use crate::publish;
use crate::record::{Direction, Level, MotorRecord, Recorder, SimControlRecord};
use crate::router::{self, FromFirmware, FromGcs};
use crate::sim::{Simulation, Step};
use crate::summary::{Faults, LinkSummary, Summary};

/// Wall time without a firmware frame after which the firmware counts as lost.
pub const LINK_LOSS: Duration = Duration::from_secs(1);
/// The peer policy of the firmware link (open it with this in [`protocol::LinkOptions::peers`]): one
/// firmware, taken over by another sender that speaks like one only after [`LINK_LOSS`] of silence.
pub const FIRMWARE_PEERS: PeerPolicy = PeerPolicy::Firmware { alive: LINK_LOSS };
/// Interval of the GCS heartbeat and statistics, and of the firmware heartbeat while time stands still.
pub const HOUSEKEEPING: Duration = Duration::from_secs(1);
/// Simulated interval of the truth published to ground stations (50 Hz).
pub const TRUTH_INTERVAL_US: u64 = 20_000;
/// Simulated age after which real-time motor commands count as stale and the motors stop (as Gazebo does).
pub const STALE_COMMANDS_US: u64 = 200_000;
/// Simulated interval of the firmware heartbeat once it answers.
const FIRMWARE_HEARTBEAT_US: u64 = 1_000_000;
/// How far the real-time clock may fall behind before it is re-anchored.
const MAX_LAG: Duration = Duration::from_secs(1);
/// Index of the firmware link among the server's links.
const FIRMWARE: usize = 0;
/// Most clock-driven steps one poll takes while the clock is behind; then the loop looks at its links and
/// the shutdown signal before it steps on (a speed the machine cannot keep up with must not lock it up).
const MAX_BURST_STEPS: u32 = 64;
/// Longest wall time the loop runs without yielding to the runtime, which then polls its sockets, timers
/// and signals: at any speed a busy loop yields at least this often, so SIGINT is seen within about that.
const YIELD_EVERY: Duration = Duration::from_millis(1);

/// Where a frame the server sends comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Origin {
    /// Written by the server.
    Own,
    /// Written by the server from what the recording has already (truth and motor commands): its
    /// bytes are recorded, its content is in `/truth` and `/motors`.
    Derived,
    /// Received on another link and passed on as it came.
    Forwarded,
}

/// The server cannot start.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The recording file cannot be created.
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
}

/// Runs the simulator until `shutdown` completes (or the firmware link closes for good).
///
/// `firmware` is the link to the flight firmware, `gcs` the ground-station links; open them on port 0 or
/// with `Link::pair()` in tests. Returns the run's [`Summary`] after finishing the recording.
pub async fn run(
    config: Config,
    firmware: Link,
    gcs: Vec<Link>,
    shutdown: impl Future,
) -> Result<Summary, ServerError> {
    let links: Vec<Link> = std::iter::once(firmware).chain(gcs).collect();
    let names: Vec<String> = (0..links.len()).map(link_name).collect();
    let recorder = Recorder::for_run(&config, &names)?;
    let (tx, mut rx) = mpsc::channel(1024);
    let mut ports = Vec::with_capacity(links.len());
    let mut readers: Vec<JoinHandle<()>> = Vec::with_capacity(links.len());
    for (index, mut link) in links.into_iter().enumerate() {
        ports.push(Port {
            name: names[index].clone(),
            address: link.address().to_string(),
            sender: link.sender(),
            stats: link.stats(),
            frames_in: 0,
            frames_out: 0,
            open: true,
        });
        let tx = tx.clone();
        readers.push(tokio::spawn(async move {
            while let Some(event) = link.recv().await {
                if tx
                    .send(Inbound::Event(index, Box::new(event)))
                    .await
                    .is_err()
                {
                    return;
                }
            }
            let _ = tx.send(Inbound::Closed(index)).await;
        }));
    }
    drop(tx);

    let mut server = Server::new(config, ports, recorder);
    tracing::info!(
        firmware = %server.ports[FIRMWARE].address,
        mode = %server.config.mode,
        speed = %server.config.speed,
        imu_hz = server.config.imu_rate_hz,
        "simulating {}",
        server.config.airframe.name
    );
    let alarm = Alarm::new();
    tokio::pin!(shutdown);
    let mut yielded = Instant::now();
    while !server.stopped {
        alarm.set(server.next_wake(), server.wake_spin());
        tokio::select! {
            biased;
            _ = &mut shutdown => break,
            inbound = rx.recv() => match inbound {
                Some(inbound) => server.on_inbound(inbound),
                None => break,
            },
            _ = alarm.rung() => {}
        }
        let now = Instant::now();
        server.poll(now);
        // A loop that always finds something ready (the alarm of a step already due, an answer already in)
        // never returns to the runtime by itself: make it, so signals and the link tasks get their turn.
        if now >= yielded + YIELD_EVERY {
            tokio::task::yield_now().await;
            yielded = Instant::now();
        }
    }
    for reader in &readers {
        reader.abort();
    }
    Ok(server.finish().await)
}

fn link_name(index: usize) -> String {
    if index == FIRMWARE {
        "firmware".into()
    } else {
        format!("gcs{}", index - 1)
    }
}

/// A link as the server sees it.
struct Port {
    name: String,
    address: String,
    sender: LinkSender,
    stats: Arc<LinkStats>,
    frames_in: u64,
    frames_out: u64,
    open: bool,
}

enum Inbound {
    Event(usize, Box<LinkEvent>),
    Closed(usize),
}

/// Where the lockstep protocol stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Before the firmware's first answer: stepping on the clock with zero commands.
    Freewheel,
    /// Stepping on answers.
    Lockstep,
    /// Stepping on the clock with the latest commands.
    Realtime,
}

/// The lockstep answer being waited for.
#[derive(Debug, Clone, Copy)]
struct Awaiting {
    time_usec: u64,
    since: Instant,
    resends: u32,
    /// When the matching answer came, with its motor commands.
    answered: Option<(Instant, MotorCommands)>,
}

struct Server {
    config: Config,
    sim: Simulation,
    ports: Vec<Port>,
    recorder: Option<Recorder>,
    to_firmware: FrameEncoder,
    to_gcs: FrameEncoder,
    phase: Phase,
    pacer: Pacer,
    jitter: JitterStats,
    faults: Faults,
    cycles: u64,
    lockstep_answers: u64,
    stopped: bool,
    started: Instant,
    /// Simulated µs of the clocks before the current one (recording time stays monotonic).
    epoch_usec: u64,
    last_sensor: Option<MavMessage>,
    awaiting: Option<Awaiting>,
    last_answered_usec: Option<u64>,
    /// Real time: the latest commands and the simulated time they came.
    latest_commands: Option<(u64, MotorCommands)>,
    stale_reported: bool,
    applied: MotorCommands,
    firmware_answered: bool,
    firmware_heard: Option<Instant>,
    firmware_connected_once: bool,
    firmware_lost_reported: bool,
    no_firmware_hinted: bool,
    clamped_reported: bool,
    non_finite_reported: Option<Instant>,
    state_interval_us: Option<u64>,
    state_next_usec: u64,
    /// Simulated µs between truth messages to ground stations; `None`: off.
    truth_interval_us: Option<u64>,
    truth_next_usec: u64,
    /// Simulated µs between the firmware's HIL_ACTUATOR_CONTROLS forwarded to ground stations; `None`
    /// (the default): none forwarded.
    actuators_interval_us: Option<u64>,
    actuators_next_usec: u64,
    firmware_heartbeat_next_usec: u64,
    firmware_heartbeat_next_wall: Instant,
    housekeeping_next: Instant,
    rtf_window: (Instant, u64),
    statustext_id: u16,
}

impl Server {
    fn new(config: Config, ports: Vec<Port>, recorder: Option<Recorder>) -> Self {
        let now = Instant::now();
        let phase = match config.mode {
            Mode::Lockstep => Phase::Freewheel,
            Mode::Realtime => Phase::Realtime,
        };
        let sim = Simulation::new(&config);
        let pacer = Pacer::new(clock_speed(&config, phase), now, 0);
        Server {
            sim,
            ports,
            recorder,
            to_firmware: FrameEncoder::new(SIM_SYSTEM_ID, SIM_COMPONENT_ID),
            to_gcs: FrameEncoder::new(SIM_SYSTEM_ID, SIM_COMPONENT_ID),
            phase,
            pacer,
            jitter: JitterStats::default(),
            faults: Faults::default(),
            cycles: 0,
            lockstep_answers: 0,
            stopped: false,
            started: now,
            epoch_usec: 0,
            last_sensor: None,
            awaiting: None,
            last_answered_usec: None,
            latest_commands: None,
            stale_reported: false,
            applied: [0.0; 4],
            firmware_answered: false,
            firmware_heard: None,
            firmware_connected_once: false,
            firmware_lost_reported: false,
            no_firmware_hinted: false,
            clamped_reported: false,
            non_finite_reported: None,
            state_interval_us: None,
            state_next_usec: 0,
            truth_interval_us: Some(TRUTH_INTERVAL_US),
            truth_next_usec: 0,
            actuators_interval_us: None,
            actuators_next_usec: 0,
            firmware_heartbeat_next_usec: 0,
            firmware_heartbeat_next_wall: now,
            housekeeping_next: now,
            rtf_window: (now, 0),
            statustext_id: 0,
            config,
        }
    }

    /// Simulated µs since the server started, over all clocks.
    fn total_usec(&self) -> u64 {
        self.epoch_usec + self.sim.time_usec()
    }

    fn log_ns(&self) -> u64 {
        self.total_usec().saturating_mul(1000)
    }

    // ---- sending -------------------------------------------------------------------------------------

    /// Sends `frame` on link `index` and records it: its bytes, and its decoded copy if `origin` is
    /// [`Origin::Own`] (a forwarded frame is decoded once, on the link where it arrived). A frame forwarded
    /// to a ground station waits for the next the server sends there of its own (the truth, every 20 ms
    /// simulated unless a ground station asks otherwise, a 1 Hz heartbeat), so a loop at hundreds of times
    /// real time sends a ground station one datagram per truth period instead of one per cycle
    /// (BENCHMARKS.md, F16). A frame forwarded to the firmware takes only the spare half of its queue.
    fn send_frame(&mut self, index: usize, frame: &Frame, origin: Origin) {
        let port = &mut self.ports[index];
        if !port.open {
            return;
        }
        let sent = match (index, origin) {
            // Ground-station traffic for the firmware never crowds out its sensors.
            (FIRMWARE, Origin::Forwarded) => port.sender.send_spare(frame),
            (_, Origin::Forwarded) => port.sender.send_with_next(frame),
            _ => port.sender.send(frame),
        };
        match sent {
            Ok(()) => {
                port.frames_out += 1;
                if let Some(recorder) = &self.recorder {
                    let decoded_copy = origin == Origin::Own;
                    recorder.frame(self.log_ns(), index, Direction::Tx, frame, decoded_copy);
                }
            }
            Err(e) => tracing::debug!("{}: frame {} not sent: {e}", port.name, frame.msg_id),
        }
    }

    fn send_firmware(&mut self, message: &MavMessage) {
        let frame = self.to_firmware.encode(message);
        self.send_frame(FIRMWARE, &frame, Origin::Own);
    }

    fn send_gcs(&mut self, message: &MavMessage, origin: Origin) {
        let frame = self.to_gcs.encode(message);
        self.send_every_gcs(&frame, origin);
    }

    fn send_every_gcs(&mut self, frame: &Frame, origin: Origin) {
        for index in 1..self.ports.len() {
            self.send_frame(index, frame, origin);
        }
    }

    fn statustext(&mut self, severity: MavSeverity, text: &str) -> Vec<MavMessage> {
        self.statustext_id = self.statustext_id.wrapping_add(1).max(1);
        protocol::mapping::statustext(severity, text, self.statustext_id)
    }

    /// Logs, records and tells the ground stations.
    fn report(&mut self, level: Level, text: String) {
        let severity = match level {
            Level::Info => {
                tracing::info!("{text}");
                MavSeverity::MAV_SEVERITY_INFO
            }
            Level::Warning => {
                tracing::warn!("{text}");
                MavSeverity::MAV_SEVERITY_WARNING
            }
        };
        if let Some(recorder) = &self.recorder {
            recorder.event(self.log_ns(), level, &text);
        }
        for message in self.statustext(severity, &text) {
            self.send_gcs(&message, Origin::Own);
        }
    }

    // ---- timing --------------------------------------------------------------------------------------

    /// Simulated time at the end of the next step, µs.
    fn next_step_usec(&self) -> u64 {
        self.sim.time_usec().saturating_add(self.sim.period_us())
    }

    /// The next instant something may be due (a step, a timeout, housekeeping, a loss check).
    fn next_wake(&self) -> Instant {
        let mut wake = self.housekeeping_next;
        let next_usec = self.next_step_usec();
        let step_due = match self.phase {
            _ if self.sim.is_paused() => None,
            Phase::Freewheel | Phase::Realtime => self.pacer.deadline(next_usec),
            Phase::Lockstep => match self.awaiting {
                Some(Awaiting {
                    answered: Some(_), ..
                }) => Some(self.pacer.deadline(next_usec).unwrap_or_else(Instant::now)),
                Some(a) => Some(a.since + self.config.answer_timeout),
                None => None,
            },
        };
        if let Some(due) = step_due {
            wake = wake.min(due);
        }
        if let (Some(heard), false) = (self.firmware_heard, self.firmware_lost_reported) {
            wake = wake.min(heard + LINK_LOSS);
        }
        wake
    }

    /// How long the alarm spins before [`Server::next_wake`]: lockstep waits for answers anyway and its
    /// firmware goes by the messages' time, so a ring within the timer's latency costs nothing there (and
    /// spinning would cost a core's fraction × speed); freewheel and real time are paced to the wall clock,
    /// where a late ring is a late send.
    fn wake_spin(&self) -> Duration {
        match self.phase {
            Phase::Lockstep => Duration::ZERO,
            Phase::Freewheel | Phase::Realtime => SPIN_BEFORE,
        }
    }

    /// Does whatever is due at `now`.
    fn poll(&mut self, now: Instant) {
        self.step_if_due(now);
        if let (Phase::Lockstep, Some(a), false) = (self.phase, self.awaiting, self.sim.is_paused())
            && a.answered.is_none()
            && now >= a.since + self.config.answer_timeout
        {
            self.answer_timeout(now);
        }
        if let (Some(heard), false) = (self.firmware_heard, self.firmware_lost_reported)
            && now >= heard + LINK_LOSS
        {
            self.firmware_lost_reported = true;
            self.faults.firmware_lost += 1;
            self.report(
                Level::Warning,
                format!(
                    "firmware lost: nothing received on {} for {} s (at simulated t = {:.3} s)",
                    self.ports[FIRMWARE].address,
                    LINK_LOSS.as_secs_f64(),
                    self.sim.time_s()
                ),
            );
        }
        if now >= self.housekeeping_next {
            self.housekeeping(now);
        }
    }

    fn step_if_due(&mut self, now: Instant) {
        if self.sim.is_paused() {
            return;
        }
        let mut burst = 0;
        match self.phase {
            Phase::Freewheel | Phase::Realtime => loop {
                burst += 1;
                if burst > MAX_BURST_STEPS {
                    return;
                }
                let next_usec = self.next_step_usec();
                let Some(mut deadline) = self.pacer.deadline(next_usec) else {
                    return;
                };
                if deadline > now {
                    return;
                }
                if now.duration_since(deadline) > MAX_LAG {
                    self.faults.clock_slips += 1;
                    tracing::warn!(
                        "clock fell {:.3} s behind at simulated t = {:.3} s; re-anchored (is the machine overloaded?)",
                        now.duration_since(deadline).as_secs_f64(),
                        self.sim.time_s()
                    );
                    self.pacer.reanchor(now, next_usec);
                    deadline = now;
                }
                self.jitter.record(now.duration_since(deadline));
                let commands = self.clock_commands();
                self.step(now, &commands);
            },
            Phase::Lockstep => {
                let Some(Awaiting {
                    answered: Some((answered_at, commands)),
                    ..
                }) = self.awaiting
                else {
                    return;
                };
                let next_usec = self.next_step_usec();
                if let Some(deadline) = self.pacer.deadline(next_usec) {
                    if deadline > now {
                        return;
                    }
                    if answered_at <= deadline {
                        // The clock, not the firmware, held this step back.
                        self.jitter.record(now.duration_since(deadline));
                    } else {
                        // The firmware is slower than the speed factor: pace from here, never catch up.
                        self.pacer.reanchor(now, next_usec);
                    }
                }
                self.step(now, &commands);
            }
        }
    }

    /// Commands for a clock-driven step: zero in freewheel, the latest fresh ones in real time.
    fn clock_commands(&mut self) -> MotorCommands {
        if self.phase == Phase::Freewheel {
            return [0.0; 4];
        }
        let now_usec = self.sim.time_usec();
        match self.latest_commands {
            Some((at, commands)) if now_usec.saturating_sub(at) <= STALE_COMMANDS_US => {
                self.stale_reported = false;
                commands
            }
            Some(_) => {
                if !self.stale_reported {
                    self.stale_reported = true;
                    self.report(
                        Level::Warning,
                        format!(
                            "no HIL_ACTUATOR_CONTROLS for {} ms of simulated time: motors stopped",
                            STALE_COMMANDS_US / 1000
                        ),
                    );
                }
                [0.0; 4]
            }
            None => [0.0; 4],
        }
    }

    // ---- one IMU period ------------------------------------------------------------------------------

    fn step(&mut self, now: Instant, commands: &MotorCommands) {
        let step = self.sim.step(commands);
        if let Some(what) = step.non_finite {
            self.non_finite(now, what, step.time_usec);
        }
        self.cycles += 1;
        self.applied = *commands;
        if step.hold_released {
            self.report(
                Level::Info,
                format!("hold released at t = {:.3} s", step.truth.time_s),
            );
        }
        self.send_sensors(now, &step);
        self.publish_truth(&step);
        if let Some(recorder) = &self.recorder {
            let log_ns = self.log_ns();
            let target_ned_m = self.sim.target_position_ned_m();
            recorder.truth(log_ns, &step.truth, &target_ned_m, step.hold.as_ref());
            recorder.sensors(log_ns, &step.sensors);
        }
    }

    /// Counts a step that was not finite (the simulation has reset the vehicle) and reports it: the first
    /// at once, then at most one report per [`HOUSEKEEPING`] period.
    fn non_finite(&mut self, now: Instant, what: &str, time_usec: u64) {
        self.faults.non_finite += 1;
        if self
            .non_finite_reported
            .is_some_and(|at| now < at + HOUSEKEEPING)
        {
            return;
        }
        self.non_finite_reported = Some(now);
        self.report(
            Level::Warning,
            format!(
                "{what} not finite at simulated t = {:.3} s: not sent; vehicle reset, landed at the origin \
                 ({} such steps so far, counted in `non-finite`)",
                time_usec as f64 * 1e-6,
                self.faults.non_finite
            ),
        );
    }

    fn send_sensors(&mut self, now: Instant, step: &Step) {
        let t = step.time_usec;
        if !self.firmware_answered
            || t >= self.firmware_heartbeat_next_usec
            || now >= self.firmware_heartbeat_next_wall
        {
            self.firmware_heartbeat(now);
        }
        let s = &step.sensors;
        let hil_sensor =
            mapping::hil_sensor(t, &s.imu, s.mag.as_ref(), s.baro.as_ref(), 0, step.reset);
        self.send_firmware(&hil_sensor);
        self.last_sensor = Some(hil_sensor);
        if self.phase == Phase::Lockstep {
            self.awaiting = Some(Awaiting {
                time_usec: t,
                since: now,
                resends: 0,
                answered: None,
            });
        }
        if let Some(range) = &s.range {
            self.send_firmware(&mapping::distance_sensor((t / 1000) as u32, range));
        }
        if let Some(mark) = s.camera.and_then(|c| c.mark.map(|m| (c.capture_time_s, m))) {
            let (capture_s, mark) = mark;
            let capture_usec = mapping::time_usec(capture_s);
            let sighting = mapping::landing_target(capture_usec, &mark);
            self.send_firmware(&sighting);
            // A firmware without a camera of its own (PX4) is flown over the mark by a ground station that
            // plays the off-board vision computer: it gets the sightings too.
            self.send_gcs(&sighting, Origin::Derived);
            if self.config.vision_position {
                self.send_firmware(&mapping::vision_position_estimate(capture_usec, &mark));
            }
        }
        if let Some(gps) = &s.gps {
            self.send_firmware(&mapping::hil_gps(t, gps));
        }
        if let Some(interval) = self.state_interval_us
            && t >= self.state_next_usec
        {
            self.state_next_usec = next_due(self.state_next_usec, interval, t);
            let state = mapping::hil_state_quaternion(t, &step.truth, self.sim.environment());
            self.send_firmware(&state);
        }
    }

    fn firmware_heartbeat(&mut self, now: Instant) {
        self.send_firmware(&mapping::heartbeat(HeartbeatKind::Simulator));
        self.firmware_heartbeat_next_usec =
            self.sim.time_usec().saturating_add(FIRMWARE_HEARTBEAT_US);
        self.firmware_heartbeat_next_wall = now + HOUSEKEEPING;
    }

    fn publish_truth(&mut self, step: &Step) {
        let t = step.time_usec;
        let Some(interval_us) = self.truth_interval_us else {
            return;
        };
        if t < self.truth_next_usec {
            return;
        }
        self.truth_next_usec = next_due(self.truth_next_usec, interval_us, t);
        let target = self.sim.target_position_ned_m();
        let messages = [
            mapping::hil_state_quaternion(t, &step.truth, self.sim.environment()),
            publish::debug_vect("truth_pos", t, &step.truth.state.pos_ned_m),
            publish::debug_vect("target_pos", t, &target),
            publish::servo_output_raw(t, &self.applied),
        ];
        for message in &messages {
            self.send_gcs(message, Origin::Derived);
        }
    }

    // ---- lockstep ------------------------------------------------------------------------------------

    fn answer_timeout(&mut self, now: Instant) {
        let Some(mut awaiting) = self.awaiting else {
            return;
        };
        self.faults.answer_timeouts += 1;
        awaiting.resends += 1;
        awaiting.since = now;
        self.awaiting = Some(awaiting);
        let text = format!(
            "lockstep timeout: no HIL_ACTUATOR_CONTROLS for HIL_SENSOR t = {:.3} s (time_usec {}) within {} ms; \
             resending it (is the firmware stalled, or not in lockstep?)",
            awaiting.time_usec as f64 * 1e-6,
            awaiting.time_usec,
            self.config.answer_timeout.as_millis()
        );
        if awaiting.resends == 1 {
            self.report(Level::Warning, text);
        } else {
            tracing::debug!("{text} (resend {})", awaiting.resends);
        }
        if let Some(sensor) = self.last_sensor.clone() {
            self.send_firmware(&sensor);
        }
    }

    fn on_actuators(&mut self, now: Instant, data: &HIL_ACTUATOR_CONTROLS_DATA) {
        let controls = mapping::read_actuator_controls(data);
        if controls.clamped > 0 {
            self.ports[FIRMWARE]
                .stats
                .add_clamped_controls(u64::from(controls.clamped));
            if !self.clamped_reported {
                self.clamped_reported = true;
                self.report(
                    Level::Warning,
                    format!(
                        "firmware sent {} non-finite or out-of-range motor values (clamped to [0, 1]; counted in `clamped`)",
                        controls.clamped
                    ),
                );
            }
        }
        let first_answer = !self.firmware_answered;
        self.firmware_answered = true;
        let armed = if controls.armed { "armed" } else { "disarmed" };
        let verdict = match self.phase {
            Phase::Realtime => {
                if first_answer {
                    self.report(
                        Level::Info,
                        format!(
                            "firmware answered (time_usec {}, {armed}): real time",
                            controls.time_usec
                        ),
                    );
                }
                self.latest_commands = Some((self.sim.time_usec(), controls.motors));
                "applied"
            }
            Phase::Freewheel if self.last_sensor_usec() == Some(controls.time_usec) => {
                self.report(
                    Level::Info,
                    format!(
                        "firmware answered (time_usec {}, {armed}): lockstep from here",
                        controls.time_usec
                    ),
                );
                self.enter_lockstep(now, controls.time_usec);
                self.lockstep_answer(now, controls.time_usec, controls.motors)
            }
            Phase::Freewheel => {
                // Not an answer to the last HIL_SENSOR of this clock: one sent before a restart and
                // answered after it (a TCP client can be written the old clock's sensors before the server
                // handles its connection), or an older one of ours. Lockstep on it would await an answer
                // that may never come; freewheel on until the last HIL_SENSOR is answered.
                let last = self.last_sensor_usec();
                tracing::debug!(
                    "answer for time_usec {} in freewheel (last HIL_SENSOR {last:?}): ignored",
                    controls.time_usec
                );
                if last.is_some_and(|t| controls.time_usec < t) {
                    self.faults.stale_answers += 1;
                    "stale"
                } else {
                    self.faults.unexpected_answers += 1;
                    "unexpected"
                }
            }
            Phase::Lockstep => self.lockstep_answer(now, controls.time_usec, controls.motors),
        };
        if let Some(recorder) = &self.recorder {
            recorder.motors(
                self.log_ns(),
                &MotorRecord {
                    time_usec: controls.time_usec,
                    motors: controls.motors.map(|u| u as f32),
                    armed: controls.armed,
                    lockstep: controls.lockstep,
                    clamped: controls.clamped,
                    verdict,
                },
            );
        }
    }

    /// `time_usec` of the last HIL_SENSOR sent on the current clock.
    fn last_sensor_usec(&self) -> Option<u64> {
        match &self.last_sensor {
            Some(MavMessage::HIL_SENSOR(sensor)) => Some(sensor.time_usec),
            _ => None,
        }
    }

    /// Freewheel → lockstep on the answer to the last HIL_SENSOR (sent at `time_usec`), which is awaited
    /// from here. The only way into lockstep, so lockstep always has an awaited HIL_SENSOR: its answer
    /// steps, its absence times out and resends it.
    fn enter_lockstep(&mut self, now: Instant, time_usec: u64) {
        self.phase = Phase::Lockstep;
        self.pacer
            .set_speed(self.config.speed, now, self.sim.time_usec());
        self.awaiting = Some(Awaiting {
            time_usec,
            since: now,
            resends: 0,
            answered: None,
        });
    }

    /// Matches an answer against the awaited HIL_SENSOR; returns the verdict.
    fn lockstep_answer(
        &mut self,
        now: Instant,
        time_usec: u64,
        motors: MotorCommands,
    ) -> &'static str {
        let Some(mut awaiting) = self.awaiting else {
            self.faults.unexpected_answers += 1;
            return "unexpected";
        };
        if time_usec == awaiting.time_usec && awaiting.answered.is_none() {
            if awaiting.resends > 0 {
                self.report(
                    Level::Info,
                    format!(
                        "firmware answered HIL_SENSOR t = {:.3} s after {} resend(s)",
                        time_usec as f64 * 1e-6,
                        awaiting.resends
                    ),
                );
            }
            awaiting.answered = Some((now, motors));
            self.awaiting = Some(awaiting);
            self.last_answered_usec = Some(time_usec);
            self.lockstep_answers += 1;
            "applied"
        } else if Some(time_usec) == self.last_answered_usec {
            self.faults.duplicate_answers += 1;
            "duplicate"
        } else if time_usec < awaiting.time_usec {
            self.faults.stale_answers += 1;
            "stale"
        } else {
            self.faults.unexpected_answers += 1;
            tracing::debug!(
                "answer for time_usec {time_usec}, which was never sent (last HIL_SENSOR {})",
                awaiting.time_usec
            );
            "unexpected"
        }
    }

    /// A fresh clock for a (re)connected firmware.
    fn restart(&mut self, now: Instant) {
        self.epoch_usec += self.sim.time_usec();
        self.sim.restart();
        self.phase = match self.config.mode {
            Mode::Lockstep => Phase::Freewheel,
            Mode::Realtime => Phase::Realtime,
        };
        self.pacer = Pacer::new(clock_speed(&self.config, self.phase), now, 0);
        self.awaiting = None;
        self.last_sensor = None;
        self.last_answered_usec = None;
        self.latest_commands = None;
        self.applied = [0.0; 4];
        self.firmware_answered = false;
        self.state_interval_us = None;
        self.state_next_usec = 0;
        self.truth_next_usec = 0;
        self.firmware_heartbeat_next_usec = 0;
    }

    /// Back to freewheel after the firmware went away (its answers cannot come).
    fn lose_firmware(&mut self, now: Instant) {
        if self.phase == Phase::Lockstep {
            self.phase = Phase::Freewheel;
            self.pacer = Pacer::new(
                clock_speed(&self.config, self.phase),
                now,
                self.sim.time_usec(),
            );
        }
        self.awaiting = None;
        self.firmware_answered = false;
    }

    // ---- inbound -------------------------------------------------------------------------------------

    fn on_inbound(&mut self, inbound: Inbound) {
        let now = Instant::now();
        let (index, event) = match inbound {
            Inbound::Event(index, event) => (index, *event),
            Inbound::Closed(index) => {
                self.ports[index].open = false;
                if index == FIRMWARE {
                    self.report(
                        Level::Warning,
                        "firmware link closed for good; stopping".into(),
                    );
                    self.stopped = true;
                } else {
                    tracing::warn!("{} closed", self.ports[index].name);
                }
                return;
            }
        };
        match (index, event) {
            (index, LinkEvent::Frame(frame)) => {
                self.ports[index].frames_in += 1;
                if let Some(recorder) = &self.recorder {
                    recorder.frame(self.log_ns(), index, Direction::Rx, &frame, true);
                }
                if index == FIRMWARE {
                    self.on_firmware_frame(now, &frame);
                } else {
                    self.on_gcs_frame(index, &frame);
                }
            }
            (FIRMWARE, LinkEvent::Connected { peer }) => {
                if self.firmware_connected_once {
                    self.faults.reconnects += 1;
                    self.report(
                        Level::Warning,
                        format!("firmware reconnected from {peer}: vehicle reset, fresh clock"),
                    );
                } else {
                    self.firmware_connected_once = true;
                    self.report(Level::Info, format!("firmware connected from {peer}"));
                }
                self.restart(now);
            }
            (FIRMWARE, LinkEvent::Disconnected { peer }) => {
                if !self.firmware_lost_reported {
                    self.faults.firmware_lost += 1;
                }
                self.firmware_lost_reported = true;
                self.lose_firmware(now);
                self.report(
                    Level::Warning,
                    format!("firmware disconnected ({peer}); waiting for it to come back"),
                );
            }
            (index, LinkEvent::Connected { peer }) => {
                tracing::info!(
                    "{}: ground station {peer} connected",
                    self.ports[index].name
                );
            }
            (index, LinkEvent::Disconnected { peer }) => {
                tracing::info!(
                    "{}: ground station {peer} disconnected",
                    self.ports[index].name
                );
            }
            (index, LinkEvent::Refused { peer, reason }) => {
                let port = &self.ports[index];
                let text = format!("{} link {}: {peer} {reason}", port.name, port.address);
                self.report(Level::Warning, text);
            }
        }
    }

    fn on_firmware_frame(&mut self, now: Instant, frame: &Frame) {
        self.firmware_heard = Some(now);
        if self.firmware_lost_reported {
            self.firmware_lost_reported = false;
            if self.firmware_connected_once || self.firmware_answered {
                self.report(Level::Info, "firmware heard again".into());
            }
        }
        match router::from_firmware(frame) {
            FromFirmware::Actuators(data) => {
                self.on_actuators(now, &data);
                // Only at the interval a ground station asked for (at the IMU rate, and × speed, they
                // would crowd out everything else on its link).
                let t = self.sim.time_usec();
                if let Some(interval_us) = self.actuators_interval_us
                    && t >= self.actuators_next_usec
                {
                    self.actuators_next_usec = next_due(self.actuators_next_usec, interval_us, t);
                    self.send_every_gcs(frame, Origin::Forwarded);
                }
            }
            FromFirmware::StateInterval(command) => {
                let outcome = control::set_interval(
                    &mut self.state_interval_us,
                    &command,
                    None,
                    "HIL_STATE_QUATERNION to the firmware",
                );
                if outcome.is_accepted() {
                    self.state_next_usec = self.sim.time_usec();
                }
                self.answer_firmware_command(frame, &command, outcome);
            }
            FromFirmware::SimCommand(command) => {
                let outcome = control::from_firmware(&mut self.sim, &command);
                if !outcome.is_accepted() {
                    self.faults.refused_commands += 1;
                }
                self.answer_firmware_command(frame, &command, outcome);
            }
            FromFirmware::Hil => {
                tracing::debug!("firmware sent HIL message {}: not routed", frame.msg_id)
            }
            FromFirmware::ToGcs => self.send_every_gcs(frame, Origin::Forwarded),
        }
    }

    fn answer_firmware_command(
        &mut self,
        frame: &Frame,
        command: &COMMAND_LONG_DATA,
        outcome: Outcome,
    ) {
        let (system, component) = sender(frame);
        self.send_firmware(&protocol::mapping::command_ack(
            command.command,
            outcome.result,
            system,
            component,
        ));
        self.record_command(FIRMWARE, frame, command, &outcome);
        let level = if outcome.is_accepted() {
            Level::Info
        } else {
            Level::Warning
        };
        self.report(level, format!("firmware: {}", outcome.detail));
    }

    fn on_gcs_frame(&mut self, index: usize, frame: &Frame) {
        match router::from_gcs(frame) {
            FromGcs::SimCommand(command) => {
                let was_paused = self.sim.is_paused();
                let outcome = control::execute(&mut self.sim, self.config.mode, &command);
                if was_paused && !self.sim.is_paused() {
                    let now = Instant::now();
                    let next = self.sim.time_usec();
                    self.pacer.reanchor(now, next);
                    if let Some(awaiting) = &mut self.awaiting {
                        awaiting.since = now;
                    }
                }
                self.answer_gcs_command(index, frame, command.command, &outcome);
                self.record_command(index, frame, &command, &outcome);
            }
            FromGcs::TruthInterval(command) => {
                let outcome = control::set_interval(
                    &mut self.truth_interval_us,
                    &command,
                    Some(TRUTH_INTERVAL_US),
                    "truth to ground stations",
                );
                if outcome.is_accepted() {
                    self.truth_next_usec = self.sim.time_usec();
                }
                self.answer_gcs_command(index, frame, command.command, &outcome);
                self.record_command(index, frame, &command, &outcome);
            }
            FromGcs::ActuatorInterval(command) => {
                let outcome = control::set_interval(
                    &mut self.actuators_interval_us,
                    &command,
                    None,
                    "HIL_ACTUATOR_CONTROLS to ground stations",
                );
                if outcome.is_accepted() {
                    self.actuators_next_usec = self.sim.time_usec();
                }
                self.answer_gcs_command(index, frame, command.command, &outcome);
                self.record_command(index, frame, &command, &outcome);
            }
            FromGcs::UnknownSimCommand(command) => {
                let (system, component) = sender(frame);
                let ack = protocol::command::command_ack_frame(
                    &mut self.to_gcs,
                    command.command_id,
                    MavResult::MAV_RESULT_UNSUPPORTED,
                    system,
                    component,
                );
                self.send_every_gcs(&ack, Origin::Own);
                self.faults.refused_commands += 1;
                let name = self.ports[index].name.clone();
                self.report(
                    Level::Warning,
                    format!(
                        "sim control from {name}: command {} unsupported",
                        command.command_id
                    ),
                );
            }
            FromGcs::SimCommandInt(command) => {
                let outcome = Outcome {
                    result: MavResult::MAV_RESULT_COMMAND_LONG_ONLY,
                    detail: format!("{:?}: send sim control as COMMAND_LONG", command.command),
                };
                self.answer_gcs_command(index, frame, command.command, &outcome);
            }
            FromGcs::ToSimulator => tracing::debug!(
                "{}: message {} to the simulator ignored",
                self.ports[index].name,
                frame.msg_id
            ),
            FromGcs::Hil => tracing::debug!(
                "{}: HIL message {} from a ground station dropped",
                self.ports[index].name,
                frame.msg_id
            ),
            FromGcs::ToFirmware => self.send_frame(FIRMWARE, frame, Origin::Forwarded),
        }
    }

    fn answer_gcs_command(
        &mut self,
        index: usize,
        frame: &Frame,
        command: mavlink::dialects::common::MavCmd,
        outcome: &Outcome,
    ) {
        let (system, component) = sender(frame);
        self.send_gcs(
            &protocol::mapping::command_ack(command, outcome.result, system, component),
            Origin::Own,
        );
        let name = self.ports[index].name.clone();
        if outcome.is_accepted() {
            self.report(
                Level::Info,
                format!("sim control from {name}: {}", outcome.detail),
            );
        } else {
            self.faults.refused_commands += 1;
            self.report(
                Level::Warning,
                format!("sim control from {name}: {}", outcome.detail),
            );
        }
    }

    fn record_command(
        &self,
        index: usize,
        frame: &Frame,
        command: &COMMAND_LONG_DATA,
        outcome: &Outcome,
    ) {
        if let Some(recorder) = &self.recorder {
            let c = command;
            recorder.sim_control(
                self.log_ns(),
                &SimControlRecord {
                    link: self.ports[index].name.clone(),
                    from: sender(frame),
                    command: c.command as u32,
                    params: [
                        c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                    ],
                    result: outcome.result,
                    detail: outcome.detail.clone(),
                },
            );
        }
    }

    // ---- housekeeping --------------------------------------------------------------------------------

    fn housekeeping(&mut self, now: Instant) {
        self.housekeeping_next = now + HOUSEKEEPING;
        self.send_gcs(&mapping::heartbeat(HeartbeatKind::Simulator), Origin::Own);
        if now >= self.firmware_heartbeat_next_wall {
            self.firmware_heartbeat(now);
        }
        let total = self.total_usec();
        let (since, usec_then) = self.rtf_window;
        let wall = now.duration_since(since).as_secs_f64();
        let rtf = if wall > 0.0 {
            (total - usec_then) as f64 * 1e-6 / wall
        } else {
            0.0
        };
        self.rtf_window = (now, total);
        let firmware = self.ports[FIRMWARE].stats.snapshot();
        let boot_ms = (self.sim.time_usec() / 1000) as u32;
        let values = [
            ("sim_time", self.sim.time_s()),
            ("rtf", rtf),
            ("fw_crc_err", firmware.crc_errors as f64),
            ("fw_lost", self.faults.firmware_lost as f64),
            ("clamped", firmware.clamped_controls as f64),
            ("jitter_us", self.jitter.take_interval_max_us() as f64),
        ];
        for (name, value) in values {
            self.send_gcs(&publish::named_value(boot_ms, name, value), Origin::Own);
        }
        self.send_gcs(&publish::system_time(unix_usec(), boot_ms), Origin::Own);
        if self.firmware_heard.is_none()
            && !self.no_firmware_hinted
            && now.duration_since(self.started) >= self.config.firmware_wait
        {
            self.no_firmware_hinted = true;
            let hint = no_firmware_hint(&self.ports[FIRMWARE].address);
            self.report(
                Level::Warning,
                format!(
                    "no firmware after {:.0} s on {}: {hint}",
                    self.config.firmware_wait.as_secs_f64(),
                    self.ports[FIRMWARE].address
                ),
            );
        }
    }

    async fn finish(mut self) -> Summary {
        let mut faults = self.faults;
        let links: Vec<LinkSummary> = self
            .ports
            .iter()
            .map(|port| {
                let stats = port.stats.snapshot();
                faults.crc_errors += stats.crc_errors;
                faults.seq_lost += stats.seq_lost;
                faults.clamped_controls += stats.clamped_controls;
                faults.frames_unsent += stats.frames_unsent;
                faults.peers_refused += stats.peers_refused;
                LinkSummary {
                    name: port.name.clone(),
                    address: port.address.clone(),
                    frames_in: port.frames_in,
                    frames_out: port.frames_out,
                    stats,
                }
            })
            .collect();
        let record = match self.recorder.take() {
            Some(recorder) => tokio::task::spawn_blocking(move || recorder.finish())
                .await
                .ok(),
            None => None,
        };
        Summary {
            sim_time_s: self.total_usec() as f64 * 1e-6,
            wall_time_s: self.started.elapsed().as_secs_f64(),
            cycles: self.cycles,
            lockstep_answers: self.lockstep_answers,
            faults,
            jitter: self
                .jitter
                .snapshot(Duration::from_micros(self.config.imu_period_us())),
            links,
            record,
        }
    }
}

/// The pacer speed of a phase: only lockstep may run unpaced; freewheel waits for a booting firmware in
/// wall time, so there `max` means 1×.
fn clock_speed(config: &Config, phase: Phase) -> Speed {
    match (phase, config.speed) {
        (Phase::Freewheel | Phase::Realtime, Speed::Max) => Speed::Factor(1.0),
        (_, speed) => speed,
    }
}

/// The next due time of a stream with `interval` after sending at `now` (keeps the average rate exact
/// when the interval is not a multiple of the IMU period; never schedules in the past; saturates, so an
/// interval beyond the clock's range means never again).
fn next_due(due: u64, interval: u64, now: u64) -> u64 {
    let next = due.saturating_add(interval);
    if next <= now {
        now.saturating_add(interval)
    } else {
        next
    }
}

fn sender(frame: &Frame) -> (u8, u8) {
    (
        u8::try_from(frame.header.system_id).unwrap_or(u8::MAX),
        frame.header.component_id,
    )
}

fn unix_usec() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX))
}

/// What to check when no firmware shows up on `address`.
fn no_firmware_hint(address: &str) -> &'static str {
    if address.starts_with("serial:") {
        "is the board connected and in HITL mode (SYS_HITL = 1), and is no ground station holding the port?"
    } else if address.starts_with("tcpin:") {
        "is PX4 started with a none_* airframe (PX4_SIM_MODEL=none_iris make px4_sitl none)?"
    } else {
        "is the firmware started with the matching address (hil-firmware --sim udpout:…)?"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn next_due_keeps_the_average_rate() {
        // 200 Hz on a 250 Hz IMU: 4 of every 5 ticks, 200 sends in the 996 ms of 249 ticks.
        let mut due = 0;
        let mut sent = 0;
        for tick in 1..250u64 {
            let t = tick * 4000;
            if t >= due {
                due = next_due(due, 5000, t);
                sent += 1;
            }
        }
        assert_eq!(sent, 200);
        assert_eq!(next_due(0, 10, 100), 110, "never schedules in the past");
        assert_eq!(next_due(8000, u64::MAX, 8000), u64::MAX, "saturates: never");
    }

    #[test]
    fn hints_name_the_likely_cause() {
        assert!(no_firmware_hint("tcpin:127.0.0.1:4560").contains("none_iris"));
        assert!(no_firmware_hint("serial:/dev/ttyACM0:921600").contains("ground station"));
        assert!(no_firmware_hint("udpin:127.0.0.1:14560").contains("hil-firmware"));
    }
}
