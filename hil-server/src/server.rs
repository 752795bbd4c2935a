//! The server loop: one task owns the simulation and polls its links' events itself; the [`Stepper`] says
//! when the world steps and with which motor commands (the lockstep and real-time rules,
//! docs/px4-contract.md); the loop carries that out, routes traffic, answers sim control, publishes and
//! records. Everything the recording gets passes through [`Server::record`].

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use mavlink::dialects::common::{
    COMMAND_LONG_DATA, HIL_ACTUATOR_CONTROLS_DATA, MavBatteryChargeState, MavCmd, MavMessage,
    MavResult, MavSeverity,
};
use nalgebra::Vector3;
use protocol::frame::{Frame, FrameEncoder};
use protocol::ids::{SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::link::{Link, LinkEvent, LinkSender, PeerPolicy};
use protocol::mapping::{self, HeartbeatKind};
use protocol::stats::LinkStats;
use tokio::time::Instant;
use vehicle_model::sensors::SensorFrame;
use vehicle_model::vehicle::Hold;
use vehicle_model::{MotorCommands, Truth};

use crate::clock::{Alarm, JitterStats, unix_ns};
use crate::config::Config;
use crate::control::{self, Outcome};
use crate::link_fault::LinkFault;
use crate::publish;
use crate::record::{Direction, Level, MotorRecord, Recorder, SimControlRecord};
use crate::router::{self, FromFirmware, FromGcs};
use crate::sim::{Simulation, Step};
use crate::stepper::{Action, Answer, HOUSEKEEPING, LINK_LOSS, Stepper};
use crate::summary::{Faults, LinkSummary, ServerSummary};

/// The peer policy of the firmware link (open it with this in [`protocol::LinkOptions::peers`]): one
/// firmware, taken over by another sender that speaks like one only after [`LINK_LOSS`] of silence.
pub const FIRMWARE_PEERS: PeerPolicy = PeerPolicy::Firmware { alive: LINK_LOSS };
/// Simulated interval of the truth published to ground stations (50 Hz).
pub const TRUTH_INTERVAL_US: u64 = 20_000;
/// Index of the firmware link among the server's links.
const FIRMWARE: usize = 0;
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

/// Runs the simulator until `shutdown` completes (or the firmware link closes for good). `shutdown` is
/// polled on every turn of the loop, so it should be cheap to poll (a channel's receiver, not a signal).
///
/// `firmware` is the link to the flight firmware, `gcs` the ground-station links; open them on port 0 or
/// with `Link::pair()` in tests. Returns the run's [`ServerSummary`] after finishing the recording.
pub async fn run(
    config: Config,
    firmware: Link,
    gcs: Vec<Link>,
    shutdown: impl Future,
) -> Result<ServerSummary, ServerError> {
    let links: Vec<Link> = std::iter::once(firmware).chain(gcs).collect();
    let names: Vec<String> = (0..links.len()).map(link_name).collect();
    let recorder = Recorder::for_run(&config, &names)?;
    let mut ports = Vec::with_capacity(links.len());
    for (index, link) in links.iter().enumerate() {
        ports.push(Port {
            name: names[index].clone(),
            address: link.address().to_string(),
            sender: link.sender(),
            stats: link.stats(),
            frames_in: 0,
            frames_out: 0,
            open: true,
        });
    }
    let mut inbox = Inbox::new(links);
    let mut server = Server::new(config, ports, recorder);
    tracing::info!(
        firmware = %server.ports[FIRMWARE].address,
        mode = %server.config.mode,
        speed = %server.config.speed,
        imu_hz = server.config.imu_rate_hz,
        "simulating {}",
        server.config.airframe.name
    );
    let mut alarm = Alarm::new();
    tokio::pin!(shutdown);
    let mut yielded = Instant::now();
    while !server.stopped {
        let (wake, spin) = server.next_wake();
        alarm.set(wake, spin);
        tokio::select! {
            biased;
            _ = &mut shutdown => break,
            inbound = std::future::poll_fn(|cx| inbox.poll_next(cx)) => match inbound {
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
    // The links close as the run ends (`finish` only reads their counters).
    drop(inbox);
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

/// What came in on link `usize`: an event, or its end.
enum Inbound {
    Event(usize, LinkEvent),
    Closed(usize),
}

/// The links' events, polled in the server's own loop (no task or channel between a link and the loop):
/// in turn, starting after the link last heard from, so a busy one cannot starve the others.
struct Inbox {
    /// The links by index; `None` once one has closed.
    links: Vec<Option<Link>>,
    /// The link polled first next time.
    next: usize,
}

impl Inbox {
    fn new(links: Vec<Link>) -> Inbox {
        Inbox {
            links: links.into_iter().map(Some).collect(),
            next: 0,
        }
    }

    /// The next event of any link; `Ready(None)` once every link has closed.
    fn poll_next(&mut self, cx: &mut std::task::Context<'_>) -> std::task::Poll<Option<Inbound>> {
        use std::task::Poll;
        let count = self.links.len();
        for turn in 0..count {
            let index = (self.next + turn) % count;
            let Some(link) = &mut self.links[index] else {
                continue;
            };
            let inbound = match link.poll_recv(cx) {
                Poll::Ready(Some(event)) => Inbound::Event(index, event),
                Poll::Ready(None) => {
                    self.links[index] = None;
                    Inbound::Closed(index)
                }
                Poll::Pending => continue,
            };
            self.next = (index + 1) % count;
            return Poll::Ready(Some(inbound));
        }
        if self.links.iter().all(Option::is_none) {
            Poll::Ready(None)
        } else {
            Poll::Pending
        }
    }
}

/// A stream on the simulated clock: its interval (`None`: off) and when it is next due.
#[derive(Debug, Clone, Copy, Default)]
struct Stream {
    interval_us: Option<u64>,
    next_usec: u64,
}

impl Stream {
    /// Whether the stream is due at simulated `t`; if so, it moves on to its next due time.
    fn due(&mut self, t: u64) -> bool {
        match self.interval_us {
            Some(interval_us) if t >= self.next_usec => {
                self.next_usec = next_due(self.next_usec, interval_us, t);
                true
            }
            _ => false,
        }
    }

    /// Carries out a SET_MESSAGE_INTERVAL for the stream named `what` (`default_us` for "default"); an
    /// accepted one is due from simulated `now_usec`.
    fn set_interval(
        &mut self,
        command: &COMMAND_LONG_DATA,
        default_us: Option<u64>,
        what: &str,
        now_usec: u64,
    ) -> Outcome {
        let outcome = control::set_interval(&mut self.interval_us, command, default_us, what);
        if outcome.is_accepted() {
            self.next_usec = now_usec;
        }
        outcome
    }
}

/// What the server sends on the current clock: a (re)connected firmware gets [`ClockStreams::restarted`].
#[derive(Debug)]
struct ClockStreams {
    /// The last HIL_SENSOR sent (resent when its answer is late).
    last_sensor: Option<MavMessage>,
    /// HIL_STATE_QUATERNION to the firmware: none until it asks for them.
    state: Stream,
    /// Truth to ground stations.
    truth: Stream,
    /// The firmware's HIL_ACTUATOR_CONTROLS forwarded to ground stations: none by default.
    actuators: Stream,
}

impl ClockStreams {
    fn new() -> ClockStreams {
        ClockStreams {
            last_sensor: None,
            state: Stream::default(),
            truth: Stream {
                interval_us: Some(TRUTH_INTERVAL_US),
                next_usec: 0,
            },
            actuators: Stream::default(),
        }
    }

    /// The streams of a fresh clock: the intervals the ground stations set kept, all due from 0; the
    /// firmware asks for its own again.
    fn restarted(&self) -> ClockStreams {
        let from_zero = |stream: Stream| Stream {
            next_usec: 0,
            ..stream
        };
        ClockStreams {
            truth: from_zero(self.truth),
            actuators: from_zero(self.actuators),
            ..ClockStreams::new()
        }
    }
}

/// What the server hands the recorder ([`Server::record`]).
enum ToRecord<'a> {
    /// A frame received or sent on link `link`, with its decoded copy when `decoded_copy`.
    Frame {
        link: usize,
        direction: Direction,
        frame: &'a Frame,
        decoded_copy: bool,
    },
    /// Ground truth, the mark's position and the hand's hold after a step.
    Truth(&'a Truth, &'a Vector3<f64>, Option<&'a Hold>),
    /// The sensor samples of a step.
    Sensors(&'a SensorFrame),
    /// A HIL_ACTUATOR_CONTROLS with its verdict.
    Motors(&'a MotorRecord),
    /// A report.
    Event(Level, &'a str),
    /// A sim-control command and its outcome.
    SimControl(&'a SimControlRecord),
}

struct Server {
    config: Config,
    sim: Simulation,
    ports: Vec<Port>,
    recorder: Option<Recorder>,
    to_firmware: FrameEncoder,
    to_gcs: FrameEncoder,
    /// When to step, with which commands; answers, timeouts, connections.
    stepper: Stepper,
    streams: ClockStreams,
    jitter: JitterStats,
    cycles: u64,
    refused_commands: u64,
    non_finite_steps: u64,
    stopped: bool,
    started: Instant,
    /// Simulated µs of the clocks before the current one (recording time stays monotonic).
    epoch_usec: u64,
    clamped_reported: bool,
    non_finite_reported: Option<Instant>,
    rtf_window: (Instant, u64),
    statustext_id: u16,
    /// Latency and loss sim control adds on the firmware link.
    link_fault: LinkFault<(Frame, Origin), Frame>,
}

impl Server {
    fn new(config: Config, ports: Vec<Port>, recorder: Option<Recorder>) -> Self {
        let now = Instant::now();
        Server {
            sim: Simulation::new(&config),
            stepper: Stepper::new(&config, &ports[FIRMWARE].address, now),
            ports,
            recorder,
            to_firmware: FrameEncoder::new(SIM_SYSTEM_ID, SIM_COMPONENT_ID),
            to_gcs: FrameEncoder::new(SIM_SYSTEM_ID, SIM_COMPONENT_ID),
            streams: ClockStreams::new(),
            jitter: JitterStats::default(),
            cycles: 0,
            refused_commands: 0,
            non_finite_steps: 0,
            stopped: false,
            started: now,
            epoch_usec: 0,
            clamped_reported: false,
            non_finite_reported: None,
            rtf_window: (now, 0),
            statustext_id: 0,
            link_fault: LinkFault::new(config.seed),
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

    /// Hands `item` to the recorder, stamped with the simulated time over all clocks: the one place
    /// where the server's traffic, truth, sensors, motor commands, reports and sim control are recorded.
    fn record(&self, item: ToRecord<'_>) {
        let Some(recorder) = &self.recorder else {
            return;
        };
        let log_ns = self.log_ns();
        match item {
            ToRecord::Frame {
                link,
                direction,
                frame,
                decoded_copy,
            } => recorder.frame(log_ns, link, direction, frame, decoded_copy),
            ToRecord::Truth(truth, target_ned_m, hold) => {
                recorder.truth(log_ns, truth, target_ned_m, hold)
            }
            ToRecord::Sensors(sensors) => recorder.sensors(log_ns, sensors),
            ToRecord::Motors(record) => recorder.motors(log_ns, record),
            ToRecord::Event(level, text) => recorder.event(log_ns, level, text),
            ToRecord::SimControl(record) => recorder.sim_control(log_ns, record),
        }
    }

    // ---- sending -------------------------------------------------------------------------------------

    /// Sends `frame` on link `index` and records it: its bytes, and its decoded copy if `origin` is
    /// [`Origin::Own`] (a forwarded frame is decoded once, on the link where it arrived). A frame forwarded
    /// to a ground station waits for the next the server sends there of its own (the truth, every 20 ms
    /// simulated unless a ground station asks otherwise, a 1 Hz heartbeat), so a loop at hundreds of times
    /// real time sends a ground station one datagram per truth period instead of one per cycle
    /// (BENCHMARKS.md, F16). A frame forwarded to the firmware takes only the spare half of its queue.
    fn send_frame(&mut self, index: usize, frame: &Frame, origin: Origin) {
        if index == FIRMWARE && self.link_fault.is_active() {
            if let Some((frame, origin)) = self
                .link_fault
                .outbound(Instant::now(), (frame.clone(), origin))
            {
                self.deliver_frame(index, &frame, origin);
            }
            return;
        }
        self.deliver_frame(index, frame, origin);
    }

    /// [`Server::send_frame`] past the firmware link's faults.
    fn deliver_frame(&mut self, index: usize, frame: &Frame, origin: Origin) {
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
                self.record(ToRecord::Frame {
                    link: index,
                    direction: Direction::Tx,
                    frame,
                    decoded_copy: origin == Origin::Own,
                });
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
        self.record(ToRecord::Event(level, &text));
        for message in self.statustext(severity, &text) {
            self.send_gcs(&message, Origin::Own);
        }
    }

    // ---- the stepper's actions ---------------------------------------------------------------------

    /// When the loop must wake next, and how long before that to spin: the stepper's deadline or a frame
    /// the firmware link's faults hold back, whichever is first.
    fn next_wake(&self) -> (Instant, Duration) {
        let stepper = self.stepper.next_deadline();
        match self.link_fault.next_due() {
            Some(due) if due < stepper => (due, Duration::ZERO),
            _ => (stepper, self.stepper.wake_spin()),
        }
    }

    /// Does whatever is due at `now`: frames the firmware link's faults held back, then the stepper's
    /// timeouts.
    fn poll(&mut self, now: Instant) {
        while let Some(frame) = self.link_fault.due_inbound(now) {
            self.on_frame(now, FIRMWARE, frame);
        }
        while let Some((frame, origin)) = self.link_fault.due_outbound(now) {
            self.deliver_frame(FIRMWARE, &frame, origin);
        }
        self.stepper.handle_timeout(now);
        self.act(now);
    }

    /// Carries out what the stepper asks for, in order.
    fn act(&mut self, now: Instant) {
        while let Some(action) = self.stepper.poll_action() {
            match action {
                Action::Step {
                    time_usec,
                    commands,
                    heartbeat,
                    late,
                } => {
                    if let Some(late) = late {
                        self.jitter.record(late);
                    }
                    let step = self.step(now, &commands, heartbeat);
                    debug_assert_eq!(
                        step, time_usec,
                        "one clock: the stepper's and the simulation's"
                    );
                }
                Action::Resend { time_usec } => {
                    if let Some(sensor) = self.streams.last_sensor.clone() {
                        debug_assert!(
                            matches!(&sensor, MavMessage::HIL_SENSOR(s) if s.time_usec == time_usec)
                        );
                        self.send_firmware(&sensor);
                    }
                }
                Action::NewClock => {
                    self.epoch_usec += self.sim.time_usec();
                    self.sim.restart();
                    self.streams = self.streams.restarted();
                }
                Action::Housekeeping { firmware_heartbeat } => {
                    self.housekeeping(now, firmware_heartbeat)
                }
                Action::Report(level, text) => self.report(level, text),
            }
        }
    }

    // ---- one IMU period ------------------------------------------------------------------------------

    /// Steps the simulation, sends and records it; returns its `time_usec`.
    fn step(&mut self, now: Instant, commands: &MotorCommands, heartbeat: bool) -> u64 {
        let step = self.sim.step(commands);
        if let Some(what) = step.non_finite {
            self.non_finite(now, what, step.time_usec);
        }
        self.cycles += 1;
        if step.hold_released {
            self.report(
                Level::Info,
                format!("hold released at t = {:.3} s", step.truth.time_s),
            );
        }
        if heartbeat {
            self.send_firmware(&mapping::heartbeat(HeartbeatKind::Simulator));
        }
        self.send_sensors(&step);
        self.publish_truth(&step, commands);
        self.record(ToRecord::Truth(
            &step.truth,
            &self.sim.target_position_ned_m(),
            step.hold.as_ref(),
        ));
        self.record(ToRecord::Sensors(&step.sensors));
        step.time_usec
    }

    /// Counts a step that was not finite (the simulation has reset the vehicle) and reports it: the first
    /// at once, then at most one report per [`HOUSEKEEPING`] period.
    fn non_finite(&mut self, now: Instant, what: &str, time_usec: u64) {
        self.non_finite_steps += 1;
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
                self.non_finite_steps
            ),
        );
    }

    fn send_sensors(&mut self, step: &Step) {
        let t = step.time_usec;
        let s = &step.sensors;
        let hil_sensor =
            mapping::hil_sensor(t, &s.imu, s.mag.as_ref(), s.baro.as_ref(), 0, step.reset);
        self.send_firmware(&hil_sensor);
        self.streams.last_sensor = Some(hil_sensor);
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
        if let Some(battery) = &step.battery {
            let charge_state = MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_UNDEFINED;
            self.send_firmware(&mapping::battery_status(battery, charge_state));
        }
        if self.streams.state.due(t) {
            let state = mapping::hil_state_quaternion(t, &step.truth, self.sim.environment());
            self.send_firmware(&state);
        }
    }

    fn publish_truth(&mut self, step: &Step, applied: &MotorCommands) {
        let t = step.time_usec;
        if !self.streams.truth.due(t) {
            return;
        }
        let target = self.sim.target_position_ned_m();
        let messages = [
            mapping::hil_state_quaternion(t, &step.truth, self.sim.environment()),
            publish::debug_vect("truth_pos", t, &step.truth.state.pos_ned_m),
            publish::debug_vect("target_pos", t, &target),
            publish::servo_output_raw(t, applied),
        ];
        for message in &messages {
            self.send_gcs(message, Origin::Derived);
        }
    }

    // ---- lockstep ------------------------------------------------------------------------------------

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
        let answer = Answer {
            time_usec: controls.time_usec,
            motors: controls.motors,
            armed: controls.armed,
        };
        let verdict = self.stepper.on_answer(now, &answer);
        self.act(now);
        self.record(ToRecord::Motors(&MotorRecord {
            time_usec: controls.time_usec,
            motors: controls.motors.map(|u| u as f32),
            armed: controls.armed,
            lockstep: controls.lockstep,
            clamped: controls.clamped,
            verdict: verdict.as_str(),
        }));
    }

    // ---- inbound -------------------------------------------------------------------------------------

    fn on_inbound(&mut self, inbound: Inbound) {
        let now = Instant::now();
        let (index, event) = match inbound {
            Inbound::Event(index, event) => (index, event),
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
            (FIRMWARE, LinkEvent::Frame(frame)) if self.link_fault.is_active() => {
                if let Some(frame) = self.link_fault.inbound(now, *frame) {
                    self.on_frame(now, FIRMWARE, frame);
                }
            }
            (index, LinkEvent::Frame(frame)) => self.on_frame(now, index, *frame),
            (FIRMWARE, LinkEvent::Connected { peer }) => {
                self.stepper.on_connected(now, &peer);
                self.act(now);
            }
            (FIRMWARE, LinkEvent::Disconnected { peer }) => {
                self.stepper.on_disconnected(now, &peer);
                self.act(now);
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

    /// A frame received on link `index` (past the firmware link's faults).
    fn on_frame(&mut self, now: Instant, index: usize, frame: Frame) {
        self.ports[index].frames_in += 1;
        self.record(ToRecord::Frame {
            link: index,
            direction: Direction::Rx,
            frame: &frame,
            decoded_copy: true,
        });
        if index == FIRMWARE {
            self.on_firmware_frame(now, &frame);
        } else {
            self.on_gcs_frame(now, index, &frame);
        }
    }

    fn on_firmware_frame(&mut self, now: Instant, frame: &Frame) {
        self.stepper.on_frame(now);
        self.act(now);
        match router::from_firmware(frame) {
            FromFirmware::Actuators(data) => {
                self.on_actuators(now, &data);
                // Only at the interval a ground station asked for (at the IMU rate, and × speed, they
                // would crowd out everything else on its link).
                if self.streams.actuators.due(self.sim.time_usec()) {
                    self.send_every_gcs(frame, Origin::Forwarded);
                }
            }
            FromFirmware::StateInterval(command) => {
                let outcome = self.streams.state.set_interval(
                    &command,
                    None,
                    "HIL_STATE_QUATERNION to the firmware",
                    self.sim.time_usec(),
                );
                self.answer_firmware_command(frame, &command, outcome);
            }
            FromFirmware::SimCommand(command) => {
                let outcome = control::from_firmware(&mut self.sim, &command);
                if !outcome.is_accepted() {
                    self.refused_commands += 1;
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

    fn on_gcs_frame(&mut self, now: Instant, index: usize, frame: &Frame) {
        match router::from_gcs(frame) {
            FromGcs::SimCommand(command) => {
                let was_paused = self.sim.is_paused();
                let outcome = control::execute(
                    &mut self.sim,
                    &mut self.link_fault,
                    self.config.mode,
                    &command,
                );
                if was_paused != self.sim.is_paused() {
                    self.stepper.set_paused(now, self.sim.is_paused());
                }
                self.answer_gcs_command(index, frame, command.command, &outcome);
                self.record_command(index, frame, &command, &outcome);
            }
            FromGcs::TruthInterval(command) => {
                let t = self.sim.time_usec();
                let outcome = self.streams.truth.set_interval(
                    &command,
                    Some(TRUTH_INTERVAL_US),
                    "truth to ground stations",
                    t,
                );
                self.answer_gcs_command(index, frame, command.command, &outcome);
                self.record_command(index, frame, &command, &outcome);
            }
            FromGcs::ActuatorInterval(command) => {
                let t = self.sim.time_usec();
                let what = "HIL_ACTUATOR_CONTROLS to ground stations";
                let outcome = self.streams.actuators.set_interval(&command, None, what, t);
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
                self.refused_commands += 1;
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
        command: MavCmd,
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
            self.refused_commands += 1;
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
        if self.recorder.is_none() {
            return;
        }
        let c = command;
        self.record(ToRecord::SimControl(&SimControlRecord {
            link: self.ports[index].name.clone(),
            from: sender(frame),
            command: c.command as u32,
            params: [
                c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
            ],
            result: outcome.result,
            detail: outcome.detail.clone(),
        }));
    }

    // ---- housekeeping --------------------------------------------------------------------------------

    fn housekeeping(&mut self, now: Instant, firmware_heartbeat: bool) {
        self.send_gcs(&mapping::heartbeat(HeartbeatKind::Simulator), Origin::Own);
        if firmware_heartbeat {
            self.send_firmware(&mapping::heartbeat(HeartbeatKind::Simulator));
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
            ("fw_lost", self.stepper.faults().firmware_lost as f64),
            ("clamped", firmware.clamped_controls as f64),
            ("jitter_us", self.jitter.take_interval_max_us() as f64),
        ];
        for (name, value) in values {
            self.send_gcs(&publish::named_value(boot_ms, name, value), Origin::Own);
        }
        self.send_gcs(
            &publish::system_time(unix_ns() / 1000, boot_ms),
            Origin::Own,
        );
    }

    async fn finish(mut self) -> ServerSummary {
        let mut faults = Faults {
            refused_commands: self.refused_commands,
            non_finite: self.non_finite_steps,
            ..self.stepper.faults()
        };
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
        ServerSummary {
            sim_time_s: self.total_usec() as f64 * 1e-6,
            wall_time_s: self.started.elapsed().as_secs_f64(),
            cycles: self.cycles,
            lockstep_answers: self.stepper.lockstep_answers(),
            freewheel_answers: self.stepper.freewheel_answers(),
            faults,
            jitter: self
                .jitter
                .snapshot(Duration::from_micros(self.config.imu_period_us())),
            links,
            link_faults: self.link_fault.counts(),
            record,
        }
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
}
