//! The lockstep and real-time rules as a pure state machine: [`Stepper`] is told what happened on the
//! firmware link (a frame, an answer, a connection, a disconnect), that the simulation was paused or
//! resumed, and what time it is; it answers with [`Action`]s (step with these motor commands, resend the
//! HIL_SENSOR, start a fresh clock, do the housekeeping, report) and the instant it next wants to be woken
//! ([`Stepper::next_deadline`], the earliest of its [`Timer`]s). It sends nothing, simulates nothing and
//! reads no clock, so the rules are tested here without sockets; the server loop ([`crate::server`]) only
//! drives it, as `firmware::Firmware` is driven by its runner.
//!
//! Lockstep (docs/px4-contract.md, "Lockstep (SITL)"):
//! - **Freewheel** until the firmware answers the last HIL_SENSOR sent on the current clock: one HIL_SENSOR
//!   per IMU period, paced by the speed factor (real time under `--speed max`: nobody is answering yet),
//!   zero motor commands, a HEARTBEAT before every HIL_SENSOR. Any other answer is ignored and freewheel
//!   goes on: one to an older HIL_SENSOR is counted apart, not as a fault (a firmware that answers each
//!   sensor in turn, as PX4 does at start-up, answers the ones freewheel sent ahead of its first answer);
//!   one to a HIL_SENSOR never sent on this clock is an unexpected answer, a fault.
//! - Then **one IMU period per answer**: the first answer whose `time_usec` is the last HIL_SENSOR's
//!   applies its motor commands and steps once. PX4 answers only once its lockstep components have finished
//!   the step, stamped with the time of the HIL_SENSOR it took, and sends HIL_ACTUATOR_CONTROLS again
//!   whenever its outputs are published within the same step: such a repeat (and a second answer to a
//!   resent HIL_SENSOR) is counted as a duplicate, which is not a fault; stale (older) and unexpected
//!   answers are faults; all three are ignored. `--speed X` caps the pace at X × real time (on average:
//!   a step may lead its instant by [`LOCKSTEP_LEAD`]); `max` steps as soon as the answer is in.
//! - No answer within the answer timeout: a warning naming the HIL_SENSOR and a resend of it (a lost UDP
//!   datagram must not deadlock), never a step.
//! - The firmware (re)connecting — a sender that speaks like a firmware taking the link over, reported by
//!   the link as `Connected` ([`crate::server::FIRMWARE_PEERS`]: never garbage or a silent connection, never
//!   while the firmware served is alive) — gets a reset vehicle and a fresh clock from 0, back in freewheel
//!   ([`Action::NewClock`]; the connection's state is a new [`Session`]). Other senders and connections the
//!   link holds or refuses never reset anything. A disconnect or a second of silence is reported at once.
//!
//! Real time: HIL_SENSOR every IMU period on a monotonic clock (bursting to catch up, re-anchored after a
//! second behind), the latest motor commands applied (zero once older than 0.2 s of simulated time).

use std::collections::VecDeque;
use std::time::Duration;

use tokio::time::Instant;
use vehicle_model::MotorCommands;

use crate::clock::{Pacer, SPIN_BEFORE, Speed, later};
use crate::config::{ClockMode, Config};
use crate::record::Level;
use crate::summary::Faults;

/// Wall time without a firmware frame after which the firmware counts as lost.
pub const LINK_LOSS: Duration = Duration::from_secs(1);
/// Interval of the GCS heartbeat and statistics, and of the firmware heartbeat while time stands still.
pub const HOUSEKEEPING: Duration = Duration::from_secs(1);
/// Simulated age after which real-time motor commands count as stale and the motors stop (as Gazebo does).
pub const STALE_COMMANDS_US: u64 = 200_000;
/// Simulated interval of the firmware heartbeat once it answers.
const FIRMWARE_HEARTBEAT_US: u64 = 1_000_000;
/// How far the real-time clock may fall behind before it is re-anchored.
const MAX_LAG: Duration = Duration::from_secs(1);
/// Most clock-driven steps one [`Stepper::handle_timeout`] takes while the clock is behind; then the loop
/// looks at its links and the shutdown signal before it steps on (a speed the machine cannot keep up with
/// must not lock it up).
const MAX_BURST_STEPS: u32 = 64;
/// How far ahead of its paced instant a lockstep step may be taken (wall time). An answer that comes in
/// less than this before the next step is due steps at once; one that comes earlier waits for the step's
/// instant. So the simulation leads its pace by at most this much, the pace holds on average, and the loop
/// sleeps once per lead instead of once per step (each sleep is an alarm ring and a task wake-up; at speed
/// factor 10 and 250 Hz a step is due every 0.4 ms, so up to 12 steps share one sleep). The firmware goes by
/// the messages' time and sees none of it.
const LOCKSTEP_LEAD: Duration = Duration::from_millis(5);

/// What the server is to do, in the order the stepper asks for it.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Step the simulation one IMU period with `commands` and send the firmware its sensors, a HEARTBEAT
    /// first when `heartbeat`; `late` is how late a paced step is (for the jitter statistics; `None` when
    /// the firmware, not the clock, held it back, or unpaced).
    Step {
        /// Simulated time at the end of the step, µs (its HIL_SENSOR's `time_usec`).
        time_usec: u64,
        /// Motor commands for this period.
        commands: MotorCommands,
        /// Send the firmware a HEARTBEAT before the HIL_SENSOR.
        heartbeat: bool,
        /// Lateness of a paced step against its wall-clock deadline.
        late: Option<Duration>,
    },
    /// Resend the last HIL_SENSOR (its `time_usec`): its answer did not come within the answer timeout.
    Resend {
        /// `time_usec` of the HIL_SENSOR to resend.
        time_usec: u64,
    },
    /// A (re)connected firmware: restart the simulation on a fresh clock from 0.
    NewClock,
    /// The ground-station heartbeat and statistics are due, and the firmware's HEARTBEAT too when
    /// `firmware_heartbeat` (time has stood still for a wall-clock [`HOUSEKEEPING`] period).
    Housekeeping {
        /// Send the firmware a HEARTBEAT as well.
        firmware_heartbeat: bool,
    },
    /// Log, record and tell the ground stations.
    Report(Level, String),
}

/// What became of one HIL_ACTUATOR_CONTROLS (recorded with it in `/motors`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Its motor commands are applied (the awaited answer, or any in real time).
    Applied,
    /// A repeat of the answer already applied (not a fault).
    Duplicate,
    /// An answer to an older HIL_SENSOR than the one awaited.
    Stale,
    /// An answer carrying a `time_usec` never sent on this clock.
    Unexpected,
}

impl Verdict {
    /// The verdict as the recording spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Applied => "applied",
            Verdict::Duplicate => "duplicate",
            Verdict::Stale => "stale",
            Verdict::Unexpected => "unexpected",
        }
    }
}

/// One HIL_ACTUATOR_CONTROLS as the rules read it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    /// The `time_usec` it carries (the HIL_SENSOR it answers, in lockstep).
    pub time_usec: u64,
    /// Its motor commands, clamped to `[0, 1]`.
    pub motors: MotorCommands,
    /// The armed flag of its mode.
    pub armed: bool,
}

/// The stepper's wake-ups; [`Stepper::next_deadline`] is the earliest set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Timer {
    /// The next step: a paced deadline in freewheel and real time, in lockstep once the answer is in.
    Step,
    /// Lockstep: the awaited answer is late (resend).
    AnswerTimeout,
    /// The firmware has been silent for [`LINK_LOSS`].
    LinkLoss,
    /// The ground-station heartbeat and statistics ([`HOUSEKEEPING`]).
    Housekeeping,
}

impl Timer {
    const COUNT: usize = 4;
}

/// One optional deadline per [`Timer`].
#[derive(Debug, Clone, Default)]
struct TimerTable([Option<Instant>; Timer::COUNT]);

impl TimerTable {
    fn set(&mut self, timer: Timer, at: Option<Instant>) {
        self.0[timer as usize] = at;
    }

    fn get(&self, timer: Timer) -> Option<Instant> {
        self.0[timer as usize]
    }

    fn is_due(&self, timer: Timer, now: Instant) -> bool {
        self.get(timer).is_some_and(|at| at <= now)
    }

    fn next(&self) -> Option<Instant> {
        self.0.iter().flatten().min().copied()
    }
}

/// Where the lockstep protocol stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Before the firmware's answer to the last HIL_SENSOR: stepping on the clock with zero commands.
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

/// The settings the rules read.
#[derive(Debug, Clone)]
struct Rules {
    mode: ClockMode,
    speed: Speed,
    period_us: u64,
    answer_timeout: Duration,
    firmware_wait: Duration,
    /// The firmware link's address, for the reports.
    address: String,
}

/// One firmware connection's clock and lockstep state: a (re)connection makes a new one.
#[derive(Debug, Clone)]
struct Session {
    phase: Phase,
    pacer: Pacer,
    /// Simulated time on this clock, µs (the simulation's, which counts whole periods from 0 too).
    time_usec: u64,
    paused: bool,
    /// `time_usec` of the last HIL_SENSOR sent on this clock.
    last_sent_usec: Option<u64>,
    awaiting: Option<Awaiting>,
    last_answered_usec: Option<u64>,
    /// Real time: the latest commands and the simulated time they came.
    latest_commands: Option<(u64, MotorCommands)>,
    stale_reported: bool,
    /// The firmware has answered since it (re)connected or was lost: until then a HEARTBEAT goes before
    /// every HIL_SENSOR.
    answered: bool,
    heartbeat_next_usec: u64,
}

impl Session {
    fn new(rules: &Rules, now: Instant) -> Session {
        let phase = match rules.mode {
            ClockMode::Lockstep => Phase::Freewheel,
            ClockMode::Realtime => Phase::Realtime,
        };
        Session {
            phase,
            pacer: Pacer::new(clock_speed(rules.speed, phase), now, 0),
            time_usec: 0,
            paused: false,
            last_sent_usec: None,
            awaiting: None,
            last_answered_usec: None,
            latest_commands: None,
            stale_reported: false,
            answered: false,
            heartbeat_next_usec: 0,
        }
    }

    fn next_step_usec(&self, rules: &Rules) -> u64 {
        self.time_usec.saturating_add(rules.period_us)
    }
}

/// The firmware link as the rules watch it (kept over connections).
#[derive(Debug, Clone, Default)]
struct Watch {
    heard: Option<Instant>,
    lost_reported: bool,
    connected_once: bool,
    no_firmware_hinted: bool,
}

/// The lockstep and real-time rules (see the module documentation).
#[derive(Debug)]
pub struct Stepper {
    rules: Rules,
    session: Session,
    watch: Watch,
    started: Instant,
    heartbeat_next_wall: Instant,
    timers: TimerTable,
    faults: Faults,
    lockstep_answers: u64,
    freewheel_answers: u64,
    actions: VecDeque<Action>,
}

impl Stepper {
    /// The rules of `config` for the firmware link at `address`, started at `now`: a clock at 0, in
    /// freewheel (lockstep) or real time, housekeeping due at once.
    pub fn new(config: &Config, address: &str, now: Instant) -> Stepper {
        let rules = Rules {
            mode: config.mode,
            speed: config.speed,
            period_us: config.imu_period_us(),
            answer_timeout: config.answer_timeout,
            firmware_wait: config.firmware_wait,
            address: address.to_owned(),
        };
        let mut stepper = Stepper {
            session: Session::new(&rules, now),
            rules,
            watch: Watch::default(),
            started: now,
            heartbeat_next_wall: now,
            timers: TimerTable::default(),
            faults: Faults::default(),
            lockstep_answers: 0,
            freewheel_answers: 0,
            actions: VecDeque::new(),
        };
        stepper.timers.set(Timer::Housekeeping, Some(now));
        stepper.schedule_step(now);
        stepper
    }

    /// The next action asked for, in order.
    pub fn poll_action(&mut self) -> Option<Action> {
        self.actions.pop_front()
    }

    /// The earliest instant a timer is set for: call [`Stepper::handle_timeout`] then (or on any event).
    pub fn next_deadline(&self) -> Instant {
        // Housekeeping is always set.
        self.timers.next().unwrap_or(self.started)
    }

    /// How long the alarm spins before [`Stepper::next_deadline`]: lockstep waits for answers anyway and its
    /// firmware goes by the messages' time, so a ring within the timer's latency costs nothing there (and
    /// spinning would cost a core's fraction × speed); freewheel and real time are paced to the wall clock,
    /// where a late ring is a late send.
    pub fn wake_spin(&self) -> Duration {
        match self.session.phase {
            Phase::Lockstep => Duration::ZERO,
            Phase::Freewheel | Phase::Realtime => SPIN_BEFORE,
        }
    }

    /// When `timer` is set for.
    #[cfg(test)]
    pub fn deadline(&self, timer: Timer) -> Option<Instant> {
        self.timers.get(timer)
    }

    /// Simulated time on the current clock, µs, once the steps asked for are taken.
    #[cfg(test)]
    pub fn time_usec(&self) -> u64 {
        self.session.time_usec
    }

    /// The faults the rules count (answers, timeouts, losses, reconnects, clock slips; the rest zero).
    pub fn faults(&self) -> Faults {
        self.faults
    }

    /// Lockstep answers applied.
    pub fn lockstep_answers(&self) -> u64 {
        self.lockstep_answers
    }

    /// Answers to an older HIL_SENSOR in freewheel, ignored (not faults).
    pub fn freewheel_answers(&self) -> u64 {
        self.freewheel_answers
    }

    /// Does whatever is due at `now`: steps (at most [`MAX_BURST_STEPS`] while behind), a resend, the
    /// firmware-lost report, housekeeping, in that order.
    pub fn handle_timeout(&mut self, now: Instant) {
        self.step_if_due(now);
        if self.timers.is_due(Timer::AnswerTimeout, now) {
            self.answer_timeout(now);
        }
        if self.timers.is_due(Timer::LinkLoss, now) {
            self.lose_link();
        }
        if self.timers.is_due(Timer::Housekeeping, now) {
            self.housekeeping(now);
        }
    }

    /// Any frame from the firmware arrived at `now`.
    pub fn on_frame(&mut self, now: Instant) {
        self.watch.heard = Some(now);
        self.timers.set(Timer::LinkLoss, Some(now + LINK_LOSS));
        if self.watch.lost_reported {
            self.watch.lost_reported = false;
            if self.watch.connected_once || self.session.answered {
                self.report(Level::Info, "firmware heard again".into());
            }
        }
    }

    /// A HIL_ACTUATOR_CONTROLS arrived at `now` (after [`Stepper::on_frame`]): what becomes of it.
    pub fn on_answer(&mut self, now: Instant, answer: &Answer) -> Verdict {
        let first_answer = !self.session.answered;
        self.session.answered = true;
        let armed = if answer.armed { "armed" } else { "disarmed" };
        let verdict = match self.session.phase {
            Phase::Realtime => {
                if first_answer {
                    self.report(
                        Level::Info,
                        format!(
                            "firmware answered (time_usec {}, {armed}): real time",
                            answer.time_usec
                        ),
                    );
                }
                self.session.latest_commands = Some((self.session.time_usec, answer.motors));
                Verdict::Applied
            }
            Phase::Freewheel if self.session.last_sent_usec == Some(answer.time_usec) => {
                self.report(
                    Level::Info,
                    format!(
                        "firmware answered (time_usec {}, {armed}): lockstep from here",
                        answer.time_usec
                    ),
                );
                self.enter_lockstep(now, answer.time_usec);
                self.lockstep_answer(now, answer)
            }
            Phase::Freewheel => {
                // Not an answer to the last HIL_SENSOR of this clock: one sent before a restart and
                // answered after it (a TCP client can be written the old clock's sensors before the server
                // handles its connection), or an older one of ours. Lockstep on it would await an answer
                // that may never come; freewheel on until the last HIL_SENSOR is answered.
                let last = self.session.last_sent_usec;
                tracing::debug!(
                    "answer for time_usec {} in freewheel (last HIL_SENSOR {last:?}): ignored",
                    answer.time_usec
                );
                if last.is_some_and(|t| answer.time_usec < t) {
                    self.freewheel_answers += 1;
                    Verdict::Stale
                } else {
                    self.faults.unexpected_answers += 1;
                    Verdict::Unexpected
                }
            }
            Phase::Lockstep => self.lockstep_answer(now, answer),
        };
        self.schedule_step(now);
        verdict
    }

    /// The firmware link reports a firmware (re)connected from `peer`: a fresh clock.
    pub fn on_connected(&mut self, now: Instant, peer: &str) {
        if self.watch.connected_once {
            self.faults.reconnects += 1;
            self.report(
                Level::Warning,
                format!("firmware reconnected from {peer}: vehicle reset, fresh clock"),
            );
        } else {
            self.watch.connected_once = true;
            self.report(Level::Info, format!("firmware connected from {peer}"));
        }
        self.session = Session::new(&self.rules, now);
        self.actions.push_back(Action::NewClock);
        self.schedule_step(now);
    }

    /// The firmware link reports `peer` gone: back to freewheel (its answers cannot come).
    pub fn on_disconnected(&mut self, now: Instant, peer: &str) {
        if !self.watch.lost_reported {
            self.faults.firmware_lost += 1;
        }
        self.watch.lost_reported = true;
        self.timers.set(Timer::LinkLoss, None);
        let session = &mut self.session;
        if session.phase == Phase::Lockstep {
            session.phase = Phase::Freewheel;
            session.pacer = Pacer::new(
                clock_speed(self.rules.speed, session.phase),
                now,
                session.time_usec,
            );
        }
        session.awaiting = None;
        session.answered = false;
        self.report(
            Level::Warning,
            format!("firmware disconnected ({peer}); waiting for it to come back"),
        );
        self.schedule_step(now);
    }

    /// Sim control paused or resumed simulated time at `now`: no steps and no timeouts while paused; on
    /// resuming, pacing and the awaited answer's timeout start over from `now`.
    pub fn set_paused(&mut self, now: Instant, paused: bool) {
        let session = &mut self.session;
        if session.paused && !paused {
            session.pacer.reanchor(now, session.time_usec);
            if let Some(awaiting) = &mut session.awaiting {
                awaiting.since = now;
            }
        }
        session.paused = paused;
        self.schedule_step(now);
    }

    fn report(&mut self, level: Level, text: String) {
        self.actions.push_back(Action::Report(level, text));
    }

    /// Sets [`Timer::Step`] and [`Timer::AnswerTimeout`] from where the session stands.
    fn schedule_step(&mut self, now: Instant) {
        let session = &self.session;
        let next_usec = session.next_step_usec(&self.rules);
        let (step, timeout) = match session.phase {
            _ if session.paused => (None, None),
            Phase::Freewheel | Phase::Realtime => (session.pacer.deadline(next_usec), None),
            Phase::Lockstep => match session.awaiting {
                Some(Awaiting {
                    answered: Some(_), ..
                }) => {
                    let due = session.pacer.deadline(next_usec).unwrap_or(now);
                    (
                        Some(if due <= later(now, LOCKSTEP_LEAD) {
                            now
                        } else {
                            due
                        }),
                        None,
                    )
                }
                Some(awaiting) => (None, Some(later(awaiting.since, self.rules.answer_timeout))),
                None => (None, None),
            },
        };
        self.timers.set(Timer::Step, step);
        self.timers.set(Timer::AnswerTimeout, timeout);
    }

    fn step_if_due(&mut self, now: Instant) {
        for _ in 0..MAX_BURST_STEPS {
            if !self.timers.is_due(Timer::Step, now) {
                return;
            }
            let next_usec = self.session.next_step_usec(&self.rules);
            let deadline = self.session.pacer.deadline(next_usec);
            let (commands, late) = match self.session.phase {
                Phase::Freewheel | Phase::Realtime => {
                    let mut deadline = deadline.unwrap_or(now);
                    if now.duration_since(deadline) > MAX_LAG {
                        self.faults.clock_slips += 1;
                        tracing::warn!(
                            "clock fell {:.3} s behind at simulated t = {:.3} s; re-anchored (is the machine overloaded?)",
                            now.duration_since(deadline).as_secs_f64(),
                            self.session.time_usec as f64 * 1e-6
                        );
                        self.session.pacer.reanchor(now, next_usec);
                        deadline = now;
                    }
                    (self.clock_commands(), Some(now.duration_since(deadline)))
                }
                Phase::Lockstep => {
                    let Some(Awaiting {
                        answered: Some((answered_at, commands)),
                        ..
                    }) = self.session.awaiting
                    else {
                        return;
                    };
                    let late = match deadline {
                        // Taken ahead of its instant, within the lead: nobody held it back.
                        Some(deadline) if now < deadline => None,
                        // The clock, not the firmware, held this step back.
                        Some(deadline) if answered_at <= deadline => {
                            Some(now.duration_since(deadline))
                        }
                        // The firmware is slower than the speed factor: pace from here, never catch up.
                        Some(_) => {
                            self.session.pacer.reanchor(now, next_usec);
                            None
                        }
                        None => None,
                    };
                    (commands, late)
                }
            };
            self.step(now, commands, late);
        }
    }

    /// Commands for a clock-driven step: zero in freewheel, the latest fresh ones in real time.
    fn clock_commands(&mut self) -> MotorCommands {
        if self.session.phase == Phase::Freewheel {
            return [0.0; 4];
        }
        let now_usec = self.session.time_usec;
        match self.session.latest_commands {
            Some((at, commands)) if now_usec.saturating_sub(at) <= STALE_COMMANDS_US => {
                self.session.stale_reported = false;
                commands
            }
            Some(_) => {
                if !self.session.stale_reported {
                    self.session.stale_reported = true;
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

    /// One IMU period: the clock moves on, its HIL_SENSOR is the one awaited in lockstep.
    fn step(&mut self, now: Instant, commands: MotorCommands, late: Option<Duration>) {
        let session = &mut self.session;
        session.time_usec = session.next_step_usec(&self.rules);
        let t = session.time_usec;
        let heartbeat = !session.answered
            || t >= session.heartbeat_next_usec
            || now >= self.heartbeat_next_wall;
        if heartbeat {
            session.heartbeat_next_usec = t.saturating_add(FIRMWARE_HEARTBEAT_US);
            self.heartbeat_next_wall = now + HOUSEKEEPING;
        }
        session.last_sent_usec = Some(t);
        if session.phase == Phase::Lockstep {
            session.awaiting = Some(Awaiting {
                time_usec: t,
                since: now,
                resends: 0,
                answered: None,
            });
        }
        self.actions.push_back(Action::Step {
            time_usec: t,
            commands,
            heartbeat,
            late,
        });
        self.schedule_step(now);
    }

    fn answer_timeout(&mut self, now: Instant) {
        let Some(awaiting) = &mut self.session.awaiting else {
            return;
        };
        self.faults.answer_timeouts += 1;
        awaiting.resends += 1;
        awaiting.since = now;
        let awaiting = *awaiting;
        let text = format!(
            "lockstep timeout: no HIL_ACTUATOR_CONTROLS for HIL_SENSOR t = {:.3} s (time_usec {}) within {} ms; \
             resending it (is the firmware stalled, or not in lockstep?)",
            awaiting.time_usec as f64 * 1e-6,
            awaiting.time_usec,
            self.rules.answer_timeout.as_millis()
        );
        if awaiting.resends == 1 {
            self.report(Level::Warning, text);
        } else {
            tracing::debug!("{text} (resend {})", awaiting.resends);
        }
        self.actions.push_back(Action::Resend {
            time_usec: awaiting.time_usec,
        });
        self.schedule_step(now);
    }

    /// Freewheel → lockstep on the answer to the last HIL_SENSOR (sent at `time_usec`), which is awaited
    /// from here. The only way into lockstep, so lockstep always has an awaited HIL_SENSOR: its answer
    /// steps, its absence times out and resends it.
    fn enter_lockstep(&mut self, now: Instant, time_usec: u64) {
        let session = &mut self.session;
        session.phase = Phase::Lockstep;
        session
            .pacer
            .set_speed(self.rules.speed, now, session.time_usec);
        session.awaiting = Some(Awaiting {
            time_usec,
            since: now,
            resends: 0,
            answered: None,
        });
    }

    /// Matches an answer against the awaited HIL_SENSOR.
    fn lockstep_answer(&mut self, now: Instant, answer: &Answer) -> Verdict {
        let time_usec = answer.time_usec;
        let Some(awaiting) = self.session.awaiting else {
            self.faults.unexpected_answers += 1;
            return Verdict::Unexpected;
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
            self.session.awaiting = Some(Awaiting {
                answered: Some((now, answer.motors)),
                ..awaiting
            });
            self.session.last_answered_usec = Some(time_usec);
            self.lockstep_answers += 1;
            Verdict::Applied
        } else if Some(time_usec) == self.session.last_answered_usec {
            self.faults.duplicate_answers += 1;
            Verdict::Duplicate
        } else if time_usec < awaiting.time_usec {
            self.faults.stale_answers += 1;
            Verdict::Stale
        } else {
            self.faults.unexpected_answers += 1;
            tracing::debug!(
                "answer for time_usec {time_usec}, which was never sent (last HIL_SENSOR {})",
                awaiting.time_usec
            );
            Verdict::Unexpected
        }
    }

    fn lose_link(&mut self) {
        self.watch.lost_reported = true;
        self.timers.set(Timer::LinkLoss, None);
        self.faults.firmware_lost += 1;
        self.report(
            Level::Warning,
            format!(
                "firmware lost: nothing received on {} for {} s (at simulated t = {:.3} s)",
                self.rules.address,
                LINK_LOSS.as_secs_f64(),
                self.session.time_usec as f64 * 1e-6
            ),
        );
    }

    fn housekeeping(&mut self, now: Instant) {
        self.timers
            .set(Timer::Housekeeping, Some(now + HOUSEKEEPING));
        let firmware_heartbeat = now >= self.heartbeat_next_wall;
        if firmware_heartbeat {
            self.session.heartbeat_next_usec =
                self.session.time_usec.saturating_add(FIRMWARE_HEARTBEAT_US);
            self.heartbeat_next_wall = now + HOUSEKEEPING;
        }
        self.actions
            .push_back(Action::Housekeeping { firmware_heartbeat });
        if self.watch.heard.is_none()
            && !self.watch.no_firmware_hinted
            && now.duration_since(self.started) >= self.rules.firmware_wait
        {
            self.watch.no_firmware_hinted = true;
            let address = &self.rules.address;
            let text = format!(
                "no firmware after {:.0} s on {address}: {}",
                self.rules.firmware_wait.as_secs_f64(),
                no_firmware_hint(address)
            );
            self.report(Level::Warning, text);
        }
    }
}

/// The pacer speed of a phase: only lockstep may run unpaced; freewheel waits for a booting firmware in
/// wall time, so there `max` means 1×.
fn clock_speed(speed: Speed, phase: Phase) -> Speed {
    match (phase, speed) {
        (Phase::Freewheel | Phase::Realtime, Speed::Max) => Speed::Factor(1.0),
        (_, speed) => speed,
    }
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
mod tests;
