//! The lockstep contract (docs/px4-contract.md, "Lockstep (SITL)") and the real-time rules, on the state
//! machine alone: no sockets, no simulation, instants made up.

use super::*;
use crate::test_support::iris_config;

const ADDRESS: &str = "tcpin:127.0.0.1:4560";
const MS: Duration = Duration::from_millis(1);

/// A stepper for `mode` at `speed` started at the returned instant, its IMU period in µs, and the
/// firmware connected (the start-up actions drained).
fn connected(mode: ClockMode, speed: Speed) -> (Stepper, Instant, u64) {
    let mut config = iris_config();
    config.mode = mode;
    config.speed = speed;
    let start = Instant::now();
    let mut stepper = Stepper::new(&config, ADDRESS, start);
    stepper.on_connected(start, "127.0.0.1:50000");
    let actions = drain(&mut stepper);
    assert_eq!(
        actions,
        [
            Action::Report(
                Level::Info,
                "firmware connected from 127.0.0.1:50000".into()
            ),
            Action::NewClock
        ]
    );
    (stepper, start, config.imu_period_us())
}

fn drain(stepper: &mut Stepper) -> Vec<Action> {
    std::iter::from_fn(|| stepper.poll_action()).collect()
}

/// The steps among `actions`: their commands and whether a HEARTBEAT goes first.
fn steps(actions: &[Action]) -> Vec<(MotorCommands, bool)> {
    actions
        .iter()
        .filter_map(|action| match action {
            Action::Step {
                commands,
                heartbeat,
                ..
            } => Some((*commands, *heartbeat)),
            _ => None,
        })
        .collect()
}

/// The texts of the reports among `actions`.
fn reports(actions: &[Action]) -> Vec<(Level, String)> {
    actions
        .iter()
        .filter_map(|action| match action {
            Action::Report(level, text) => Some((*level, text.clone())),
            _ => None,
        })
        .collect()
}

fn answer(time_usec: u64, motors: MotorCommands) -> Answer {
    Answer {
        time_usec,
        motors,
        armed: true,
    }
}

/// Steps once in freewheel at `at` and answers that HIL_SENSOR: lockstep from here, the answer applied.
fn into_lockstep(stepper: &mut Stepper, at: Instant) {
    stepper.handle_timeout(at);
    assert_eq!(steps(&drain(stepper)).len(), 1);
    let t = stepper.time_usec();
    let verdict = stepper.on_answer(at, &answer(t, [0.1; 4]));
    assert_eq!(verdict, Verdict::Applied);
    let said = reports(&drain(stepper));
    assert!(said[0].1.contains("lockstep from here"), "{said:?}");
}

/// A lockstep stepper at `max` that has stepped once on the first answer and awaits the next: with the
/// instant it stepped and the awaited HIL_SENSOR's `time_usec`.
fn awaiting_an_answer() -> (Stepper, Instant, u64) {
    let (mut stepper, start, period_us) = connected(ClockMode::Lockstep, Speed::Max);
    let now = start + Duration::from_micros(period_us);
    into_lockstep(&mut stepper, now);
    stepper.handle_timeout(now);
    assert_eq!(steps(&drain(&mut stepper)).len(), 1);
    let t = stepper.time_usec();
    (stepper, now, t)
}

#[test]
fn freewheel_steps_on_the_clock_with_zero_commands_and_a_heartbeat_each_until_the_last_sensor_is_answered()
 {
    let (mut stepper, start, period_us) = connected(ClockMode::Lockstep, Speed::Max);
    let period = Duration::from_micros(period_us);
    // Unanswered, `max` paces at real time: the first step is due one period after the start.
    assert_eq!(stepper.deadline(Timer::Step), Some(start + period));
    stepper.handle_timeout(start);
    let actions = drain(&mut stepper);
    assert!(steps(&actions).is_empty(), "{actions:?}");
    assert_eq!(
        actions,
        [Action::Housekeeping {
            firmware_heartbeat: true
        }]
    );

    stepper.handle_timeout(start + period * 10);
    let actions = drain(&mut stepper);
    assert_eq!(steps(&actions), vec![([0.0; 4], true); 10]);
    let times: Vec<u64> = actions
        .iter()
        .filter_map(|action| match action {
            Action::Step { time_usec, .. } => Some(*time_usec),
            _ => None,
        })
        .collect();
    assert_eq!(times, (1..=10).map(|n| n * period_us).collect::<Vec<_>>());
    assert_eq!(stepper.time_usec(), 10 * period_us);

    // Answers to anything but the last HIL_SENSOR: counted, ignored, freewheel goes on.
    let older = stepper.on_answer(start + period * 10, &answer(5 * period_us, [0.5; 4]));
    let never_sent = stepper.on_answer(start + period * 10, &answer(99 * period_us, [0.5; 4]));
    assert_eq!((older, never_sent), (Verdict::Stale, Verdict::Unexpected));
    assert_eq!(stepper.deadline(Timer::AnswerTimeout), None);
    stepper.handle_timeout(start + period * 11);
    let actions = drain(&mut stepper);
    assert_eq!(
        steps(&actions),
        vec![([0.0; 4], false)],
        "answered: the heartbeat goes to 1 Hz"
    );

    // The answer to the last one: lockstep, its commands applied at once at `max`.
    let at = start + period * 11;
    let verdict = stepper.on_answer(at, &answer(11 * period_us, [0.3; 4]));
    assert_eq!(verdict, Verdict::Applied);
    assert_eq!(
        reports(&drain(&mut stepper)),
        [(
            Level::Info,
            format!(
                "firmware answered (time_usec {}, armed): lockstep from here",
                11 * period_us
            )
        )]
    );
    assert_eq!(stepper.deadline(Timer::Step), Some(at));
    stepper.handle_timeout(at);
    assert_eq!(steps(&drain(&mut stepper)), [([0.3; 4], false)]);
    // The older one is how a firmware answering in turn starts, not a fault; the never-sent one is.
    let faults = stepper.faults();
    assert_eq!((faults.stale_answers, faults.unexpected_answers), (0, 1));
    assert_eq!(stepper.freewheel_answers(), 1);
    assert_eq!(stepper.lockstep_answers(), 1);
}

#[test]
fn lockstep_steps_once_per_answer_and_a_repeated_answer_is_a_duplicate_not_a_fault() {
    let (mut stepper, start, period_us) = connected(ClockMode::Lockstep, Speed::Max);
    let mut now = start + Duration::from_micros(period_us);
    into_lockstep(&mut stepper, now);
    stepper.handle_timeout(now);
    assert_eq!(steps(&drain(&mut stepper)), [([0.1; 4], false)]);
    for cycle in 0..100u32 {
        let motors = [f64::from(cycle) * 0.001; 4];
        // No answer, no step, however often it is polled.
        now += MS;
        stepper.handle_timeout(now);
        assert!(steps(&drain(&mut stepper)).is_empty(), "cycle {cycle}");
        let t = stepper.time_usec();
        assert_eq!(stepper.on_answer(now, &answer(t, motors)), Verdict::Applied);
        // PX4 publishes its outputs twice in a step once armed: the repeat carries the same time.
        assert_eq!(
            stepper.on_answer(now, &answer(t, [1.0; 4])),
            Verdict::Duplicate
        );
        stepper.handle_timeout(now);
        assert_eq!(
            steps(&drain(&mut stepper)),
            [(motors, false)],
            "cycle {cycle}"
        );
    }
    let faults = stepper.faults();
    assert_eq!(faults.duplicate_answers, 100);
    assert_eq!(faults.total(), 0, "duplicates are not faults: {faults:?}");
    assert_eq!(stepper.lockstep_answers(), 101);
}

/// Answers every step at `at` and takes it while the next one is due at once (within the lead): how many.
fn steps_taken_at_once(stepper: &mut Stepper, at: Instant) -> usize {
    let mut taken = 0;
    while stepper.deadline(Timer::Step) == Some(at) {
        stepper.handle_timeout(at);
        let actions = drain(stepper);
        assert!(
            matches!(actions[..], [Action::Step { late: None, .. }]),
            "{actions:?}"
        );
        let t = stepper.time_usec();
        assert_eq!(
            stepper.on_answer(at, &answer(t, [0.2; 4])),
            Verdict::Applied
        );
        taken += 1;
    }
    taken
}

#[test]
fn a_speed_factor_caps_the_lockstep_pace_within_its_lead_and_a_slow_firmware_is_never_caught_up_with()
 {
    let (mut stepper, start, period_us) = connected(ClockMode::Lockstep, Speed::Factor(2.0));
    let half_period = Duration::from_micros(period_us / 2);
    // Freewheel is paced at the factor too.
    assert_eq!(stepper.deadline(Timer::Step), Some(start + half_period));
    let entered = start + half_period;
    into_lockstep(&mut stepper, entered);
    // Answered at once: the steps due within the lead are taken at once, the next waits for its instant.
    let within_lead = (LOCKSTEP_LEAD.as_micros() / half_period.as_micros()) as usize;
    assert!(within_lead >= 1, "the test wants a lead of a step or more");
    assert_eq!(steps_taken_at_once(&mut stepper, entered), within_lead);
    let due = entered + half_period * (within_lead as u32 + 1);
    assert_eq!(stepper.deadline(Timer::Step), Some(due));
    stepper.handle_timeout(due - MS / 10);
    assert!(steps(&drain(&mut stepper)).is_empty());
    stepper.handle_timeout(due + MS / 10);
    let actions = drain(&mut stepper);
    assert!(
        matches!(actions[..], [Action::Step { late: Some(late), .. }] if late == MS / 10),
        "{actions:?}"
    );
    // Answered after its instant: stepped at once, nobody's lateness, paced from there (the steps
    // behind are not caught up with: again only those within the lead are taken at once).
    let t = stepper.time_usec();
    let slow = due + half_period * 3;
    stepper.on_answer(slow, &answer(t, [0.2; 4]));
    stepper.handle_timeout(slow);
    let actions = drain(&mut stepper);
    assert!(
        matches!(actions[..], [Action::Step { late: None, .. }]),
        "{actions:?}"
    );
    let t = stepper.time_usec();
    stepper.on_answer(slow, &answer(t, [0.2; 4]));
    assert_eq!(steps_taken_at_once(&mut stepper, slow), within_lead);
    assert_eq!(
        stepper.deadline(Timer::Step),
        Some(slow + half_period * (within_lead as u32 + 1))
    );
}

#[test]
fn a_missing_answer_times_out_and_resends_the_sensor_and_never_steps() {
    let (mut stepper, entered, t) = awaiting_an_answer();
    let timeout = Duration::from_millis(500);
    assert_eq!(
        stepper.deadline(Timer::AnswerTimeout),
        Some(entered + timeout)
    );
    stepper.handle_timeout(entered + timeout - MS);
    assert!(drain(&mut stepper).is_empty());

    stepper.handle_timeout(entered + timeout);
    let actions = drain(&mut stepper);
    assert_eq!(actions.len(), 2, "{actions:?}");
    assert!(
        matches!(&actions[0], Action::Report(Level::Warning, text)
            if text.contains(&format!("time_usec {t}")) && text.contains("within 500 ms")),
        "{actions:?}"
    );
    assert_eq!(actions[1], Action::Resend { time_usec: t });
    // The next timeout counts from the resend, and is not reported again.
    assert_eq!(
        stepper.deadline(Timer::AnswerTimeout),
        Some(entered + timeout * 2)
    );
    stepper.handle_timeout(entered + timeout * 2);
    let actions = drain(&mut stepper);
    assert_eq!(actions[0], Action::Resend { time_usec: t });
    assert!(reports(&actions).is_empty(), "{actions:?}");
    assert_eq!(stepper.faults().answer_timeouts, 2);
    assert_eq!(stepper.time_usec(), t, "a timeout never steps");

    let late = entered + timeout * 2 + MS;
    assert_eq!(
        stepper.on_answer(late, &answer(t, [0.4; 4])),
        Verdict::Applied
    );
    assert_eq!(
        reports(&drain(&mut stepper)),
        [(
            Level::Info,
            format!(
                "firmware answered HIL_SENSOR t = {:.3} s after 2 resend(s)",
                t as f64 * 1e-6
            )
        )]
    );
    // Each resent HIL_SENSOR may be answered too: duplicates.
    assert_eq!(
        stepper.on_answer(late, &answer(t, [0.4; 4])),
        Verdict::Duplicate
    );
    assert_eq!(stepper.deadline(Timer::AnswerTimeout), None);
    stepper.handle_timeout(late);
    assert_eq!(steps(&drain(&mut stepper)), [([0.4; 4], false)]);
}

#[test]
fn stale_and_never_sent_answers_in_lockstep_are_faults_and_step_nothing() {
    let (mut stepper, now, t) = awaiting_an_answer();
    let period_us = iris_config().imu_period_us();
    let awaited_timeout = stepper.deadline(Timer::AnswerTimeout);
    assert_eq!(
        stepper.on_answer(now, &answer(t - 2 * period_us, [0.9; 4])),
        Verdict::Stale
    );
    assert_eq!(
        stepper.on_answer(now, &answer(t + period_us, [0.9; 4])),
        Verdict::Unexpected
    );
    stepper.handle_timeout(now + MS);
    assert!(steps(&drain(&mut stepper)).is_empty());
    assert_eq!(
        stepper.deadline(Timer::AnswerTimeout),
        awaited_timeout,
        "still awaited"
    );
    let faults = stepper.faults();
    assert_eq!((faults.stale_answers, faults.unexpected_answers), (1, 1));
    assert_eq!(
        stepper.on_answer(now + MS, &answer(t, [0.5; 4])),
        Verdict::Applied
    );
}

#[test]
fn a_reconnect_starts_a_fresh_clock_in_freewheel_and_ignores_the_old_clocks_answers() {
    let (mut stepper, start, period_us) = connected(ClockMode::Lockstep, Speed::Max);
    let period = Duration::from_micros(period_us);
    let mut now = start + period;
    into_lockstep(&mut stepper, now);
    for _ in 0..5 {
        stepper.handle_timeout(now);
        drain(&mut stepper);
        let t = stepper.time_usec();
        stepper.on_answer(now, &answer(t, [0.5; 4]));
        now += MS;
    }
    let old_t = stepper.time_usec();

    stepper.on_connected(now, "127.0.0.1:50001");
    assert_eq!(
        drain(&mut stepper),
        [
            Action::Report(
                Level::Warning,
                "firmware reconnected from 127.0.0.1:50001: vehicle reset, fresh clock".into()
            ),
            Action::NewClock
        ]
    );
    assert_eq!(stepper.time_usec(), 0);
    assert_eq!(stepper.faults().reconnects, 1);
    assert_eq!(
        stepper.deadline(Timer::Step),
        Some(now + period),
        "freewheel again"
    );
    stepper.handle_timeout(now + period * 3);
    let actions = drain(&mut stepper);
    assert_eq!(steps(&actions), vec![([0.0; 4], true); 3], "{actions:?}");
    assert_eq!(stepper.time_usec(), 3 * period_us);
    // The old clock's answers, written before the reconnect was handled: never sent on this clock.
    assert_eq!(
        stepper.on_answer(now + period * 3, &answer(old_t, [0.5; 4])),
        Verdict::Unexpected
    );
    assert_eq!(
        stepper.on_answer(now + period * 3, &answer(period_us, [0.5; 4])),
        Verdict::Stale
    );
    assert_eq!(
        stepper.deadline(Timer::AnswerTimeout),
        None,
        "still freewheeling"
    );
}

#[test]
fn a_disconnect_falls_back_to_freewheel_and_silence_is_reported_once_per_loss() {
    let (mut stepper, start, period_us) = connected(ClockMode::Lockstep, Speed::Max);
    let period = Duration::from_micros(period_us);
    let now = start + period;
    stepper.on_frame(now);
    assert_eq!(stepper.deadline(Timer::LinkLoss), Some(now + LINK_LOSS));
    into_lockstep(&mut stepper, now);
    stepper.handle_timeout(now);
    drain(&mut stepper);

    let silent = now + LINK_LOSS;
    stepper.handle_timeout(silent);
    let said = reports(&drain(&mut stepper));
    assert!(
        said.iter().any(|(level, text)| *level == Level::Warning
            && text.starts_with(&format!(
                "firmware lost: nothing received on {ADDRESS} for 1 s"
            ))),
        "{said:?}"
    );
    assert_eq!(stepper.deadline(Timer::LinkLoss), None);
    stepper.on_disconnected(silent, "127.0.0.1:50000");
    let said = reports(&drain(&mut stepper));
    assert_eq!(
        said,
        [(
            Level::Warning,
            "firmware disconnected (127.0.0.1:50000); waiting for it to come back".into()
        )]
    );
    assert_eq!(stepper.faults().firmware_lost, 1, "one loss, counted once");
    assert_eq!(
        stepper.deadline(Timer::AnswerTimeout),
        None,
        "nobody to answer"
    );
    assert_eq!(
        stepper.deadline(Timer::Step),
        Some(silent + period),
        "freewheel"
    );

    stepper.on_frame(silent + MS);
    assert_eq!(
        reports(&drain(&mut stepper)),
        [(Level::Info, "firmware heard again".into())]
    );
}

#[test]
fn a_pause_stops_steps_and_timeouts_and_a_resume_counts_from_then() {
    let (mut stepper, now, t) = awaiting_an_answer();
    stepper.set_paused(now, true);
    assert_eq!(stepper.deadline(Timer::AnswerTimeout), None);
    let resumed = now + Duration::from_secs(30);
    assert_eq!(
        stepper.on_answer(resumed, &answer(t, [0.5; 4])),
        Verdict::Applied
    );
    assert_eq!(
        stepper.deadline(Timer::Step),
        None,
        "paused: the answer waits"
    );
    stepper.set_paused(resumed, false);
    stepper.handle_timeout(resumed);
    // A wall-clock second and more without a HEARTBEAT: one goes before the HIL_SENSOR.
    assert_eq!(steps(&drain(&mut stepper)), [([0.5; 4], true)]);
    assert_eq!(
        stepper.deadline(Timer::AnswerTimeout),
        Some(resumed + Duration::from_millis(500))
    );
}

#[test]
fn real_time_applies_the_latest_commands_and_stops_the_motors_once_they_are_stale() {
    let (mut stepper, start, period_us) = connected(ClockMode::Realtime, Speed::Factor(1.0));
    let period = Duration::from_micros(period_us);
    stepper.handle_timeout(start + period);
    drain(&mut stepper);
    assert_eq!(
        stepper.on_answer(start + period, &answer(123, [0.6; 4])),
        Verdict::Applied
    );
    assert_eq!(
        reports(&drain(&mut stepper)),
        [(
            Level::Info,
            "firmware answered (time_usec 123, armed): real time".into()
        )]
    );
    let fresh_steps = (STALE_COMMANDS_US / period_us) as u32;
    stepper.handle_timeout(start + period * (1 + fresh_steps));
    let actions = drain(&mut stepper);
    assert_eq!(steps(&actions).len(), fresh_steps as usize);
    assert!(
        steps(&actions)
            .iter()
            .all(|(commands, _)| *commands == [0.6; 4])
    );
    assert!(reports(&actions).is_empty());
    // Older than 0.2 s of simulated time: zero, reported once.
    stepper.handle_timeout(start + period * (4 + fresh_steps));
    let actions = drain(&mut stepper);
    assert_eq!(
        steps(&actions),
        [([0.6; 4], false), ([0.0; 4], false), ([0.0; 4], false)]
    );
    assert_eq!(reports(&actions).len(), 1, "{actions:?}");
    assert!(reports(&actions)[0].1.contains("motors stopped"));
}

#[test]
fn a_clock_far_behind_bursts_a_bounded_number_of_steps_and_reanchors_after_a_second() {
    let (mut stepper, start, period_us) = connected(ClockMode::Realtime, Speed::Factor(1.0));
    let period = Duration::from_micros(period_us);
    // 0.5 s behind: bursts of at most MAX_BURST_STEPS, each step reporting its lateness.
    let behind = start + Duration::from_millis(500);
    stepper.handle_timeout(behind);
    let actions = drain(&mut stepper);
    assert_eq!(steps(&actions).len(), MAX_BURST_STEPS as usize);
    assert!(stepper.next_deadline() <= behind, "the rest is due at once");
    // 2 s behind: re-anchored at once, counted as a clock slip; on time from there.
    let far = behind + Duration::from_secs(2);
    stepper.handle_timeout(far);
    let actions = drain(&mut stepper);
    assert!(
        matches!(actions[..], [Action::Step { late: Some(late), .. }, ..] if late == Duration::ZERO),
        "{actions:?}"
    );
    assert_eq!(steps(&actions).len(), 1);
    assert_eq!(stepper.faults().clock_slips, 1);
    assert_eq!(stepper.deadline(Timer::Step), Some(far + period));
}

#[test]
fn housekeeping_heartbeats_the_firmware_only_while_time_stands_still_and_hints_at_a_missing_one() {
    let mut config = iris_config();
    config.firmware_wait = Duration::from_secs(3);
    let start = Instant::now();
    let mut stepper = Stepper::new(&config, "serial:/dev/ttyACM0:921600", start);
    assert_eq!(stepper.next_deadline(), start, "housekeeping at once");
    stepper.handle_timeout(start);
    assert_eq!(
        drain(&mut stepper),
        [Action::Housekeeping {
            firmware_heartbeat: true
        }]
    );
    assert_eq!(
        stepper.deadline(Timer::Housekeeping),
        Some(start + HOUSEKEEPING)
    );
    // Freewheel steps heartbeat the firmware every cycle, so housekeeping need not.
    let second = start + HOUSEKEEPING;
    stepper.handle_timeout(second - MS);
    drain(&mut stepper);
    stepper.handle_timeout(second);
    let actions = drain(&mut stepper);
    assert!(
        actions.contains(&Action::Housekeeping {
            firmware_heartbeat: false
        }),
        "{actions:?}"
    );
    // Nobody heard for the firmware wait: one hint naming what to check on that link.
    for s in 2..6 {
        stepper.handle_timeout(start + HOUSEKEEPING * s);
    }
    let hints: Vec<_> = reports(&drain(&mut stepper))
        .into_iter()
        .filter(|(_, text)| text.starts_with("no firmware after 3 s on serial:/dev/ttyACM0:921600"))
        .collect();
    assert_eq!(hints.len(), 1, "{hints:?}");
    assert!(hints[0].1.contains("SYS_HITL"));
}

#[test]
fn the_next_deadline_is_the_earliest_timer() {
    let (mut stepper, start, period_us) = connected(ClockMode::Lockstep, Speed::Max);
    stepper.handle_timeout(start);
    drain(&mut stepper);
    let step = start + Duration::from_micros(period_us);
    assert_eq!(stepper.next_deadline(), step);
    stepper.set_paused(start, true);
    assert_eq!(stepper.next_deadline(), start + HOUSEKEEPING);
    let heard = start + HOUSEKEEPING / 2;
    stepper.on_frame(heard);
    assert_eq!(stepper.next_deadline(), start + HOUSEKEEPING);
    stepper.handle_timeout(start + HOUSEKEEPING);
    assert_eq!(stepper.next_deadline(), heard + LINK_LOSS);
}

#[test]
fn hints_name_the_likely_cause() {
    assert!(no_firmware_hint("tcpin:127.0.0.1:4560").contains("none_iris"));
    assert!(no_firmware_hint("serial:/dev/ttyACM0:921600").contains("ground station"));
    assert!(no_firmware_hint("udpin:127.0.0.1:14560").contains("hil-firmware"));
}
