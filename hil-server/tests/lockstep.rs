//! Lockstep against a scripted firmware over an in-process link pair: freewheel start, exactly one IMU
//! period per answer, stale/duplicate answers ignored, timeout report with resend, firmware-side commands.

mod common;

use std::time::Duration;

use common::{HANG_GUARD, Peer, iris_config, px4_steps, start, start_with_firmware_and_gcs};
use hil_server::Speed;
use mavlink::dialects::common::{MavCmd, MavMessage, MavResult};
use protocol::link::{Link, LinkEvent};
use protocol::mapping::FIELDS_RESET;

const PERIOD_US: u64 = 4000;

#[tokio::test]
async fn freewheels_until_the_first_answer_with_a_heartbeat_every_cycle() {
    let mut config = iris_config();
    config.speed = Speed::Factor(10.0);
    let (server_end, firmware_end) = Link::pair();
    let server = start(config, server_end, Vec::new());
    let mut firmware = Peer::firmware(firmware_end);

    // Nobody answers, yet HIL_SENSOR keeps coming, one period apart, each after a HEARTBEAT from 51.
    let mut heartbeat_since_sensor = false;
    let mut times = Vec::new();
    while times.len() < 10 {
        let LinkEvent::Frame(frame) = firmware.event().await else {
            continue;
        };
        assert_eq!(
            frame.header.component_id, 51,
            "the simulator speaks as component 51"
        );
        match &frame.message {
            Some(MavMessage::HEARTBEAT(hb)) => {
                assert_eq!(hb.mavlink_version, 3);
                heartbeat_since_sensor = true;
            }
            Some(MavMessage::HIL_SENSOR(sensor)) => {
                assert!(
                    heartbeat_since_sensor,
                    "a HEARTBEAT before every freewheel HIL_SENSOR"
                );
                heartbeat_since_sensor = false;
                if times.is_empty() {
                    assert_ne!(
                        sensor.fields_updated.bits() & FIELDS_RESET,
                        0,
                        "first of a fresh clock"
                    );
                }
                times.push(sensor.time_usec);
            }
            _ => {}
        }
    }
    let expected: Vec<u64> = (1..=10).map(|k| k * PERIOD_US).collect();
    assert_eq!(times, expected);

    // The first answer ends freewheel; lockstep carries on from whatever was sent last.
    let latest = firmware.next_sensor().await.time_usec;
    let last = px4_steps(&mut firmware, latest, PERIOD_US, 20).await;
    let summary = server.stop().await;
    assert!(summary.lockstep_answers >= 1);
    assert_eq!(summary.sim_time_s, last as f64 * 1e-6);
    assert_eq!(summary.cycles * PERIOD_US, last);
}

#[tokio::test]
async fn exactly_one_period_per_answer() {
    let mut config = iris_config();
    config.speed = Speed::Max;
    config.answer_timeout = Duration::from_millis(50);
    let (server_end, firmware_end) = Link::pair();
    let server = start(config, server_end, Vec::new());
    let mut firmware = Peer::firmware(firmware_end);

    let first = firmware.next_sensor().await.time_usec;
    assert_eq!(first, PERIOD_US);
    let last = px4_steps(&mut firmware, first, PERIOD_US, 200).await;

    // Unanswered, the server resends the same HIL_SENSOR and never steps on its own.
    let resent = firmware.next_sensor().await;
    assert_eq!(resent.time_usec, last, "a timeout resends, never steps");

    // Duplicate and stale answers are ignored: the next new HIL_SENSOR is exactly one period on.
    firmware.answer(last - PERIOD_US, &[0.3; 4]);
    firmware.answer(last - 2 * PERIOD_US, &[0.3; 4]);
    firmware.answer(last + 7 * PERIOD_US, &[0.3; 4]);
    firmware.answer(last, &[0.0; 4]);
    let next = loop {
        let t = firmware.next_sensor().await.time_usec;
        if t != last {
            break t;
        }
    };
    assert_eq!(next, last + PERIOD_US);

    let summary = server.stop().await;
    assert_eq!(summary.sim_time_s, next as f64 * 1e-6);
    assert_eq!(summary.cycles * PERIOD_US, next);
    assert!(summary.faults.answer_timeouts >= 1);
    assert!(summary.faults.duplicate_answers >= 1);
    assert!(summary.faults.stale_answers >= 1);
    assert!(summary.faults.unexpected_answers >= 1);
    // One step per applied answer, after the freewheel steps before the first one.
    assert!(summary.lockstep_answers > 0);
    assert!(summary.lockstep_answers <= summary.cycles);
}

#[tokio::test]
async fn a_missing_answer_is_reported_and_the_sensor_resent() {
    let mut config = iris_config();
    config.speed = Speed::Max;
    config.answer_timeout = Duration::from_millis(20);
    let (server, mut firmware, mut gcs) = start_with_firmware_and_gcs(config);

    let first = firmware.next_sensor().await.time_usec;
    let last = px4_steps(&mut firmware, first, PERIOD_US, 10).await;
    let report = gcs.statustext_containing("lockstep timeout").await;
    assert!(report.contains(&format!("time_usec {last}")), "{report}");
    let mut resends = 0;
    while resends < 3 {
        let sensor = firmware.next_sensor().await;
        assert_eq!(sensor.time_usec, last, "only resends while unanswered");
        resends += 1;
    }
    firmware.answer(last, &[0.0; 4]);
    let next = loop {
        let t = firmware.next_sensor().await.time_usec;
        if t != last {
            break t;
        }
    };
    assert_eq!(
        next,
        last + PERIOD_US,
        "a resent HIL_SENSOR is stepped once"
    );
    let summary = server.stop().await;
    assert!(summary.faults.answer_timeouts >= 3);
    assert_eq!(summary.cycles * PERIOD_US, next);
}

#[tokio::test]
async fn firmware_asks_for_hil_state_quaternion_and_cannot_use_sim_control() {
    let mut config = iris_config();
    config.speed = Speed::Max;
    let (server_end, firmware_end) = Link::pair();
    let server = start(config, server_end, Vec::new());
    let mut firmware = Peer::firmware(firmware_end);

    // PX4's request: broadcast SET_MESSAGE_INTERVAL(115, 5000 µs).
    firmware.command(
        0,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [115.0, 5000.0, 0.0, 0.0],
    );
    let ack = firmware.next_ack().await;
    assert_eq!(ack.command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
    assert_eq!(ack.result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!((ack.target_system, ack.target_component), (1, 1));

    // Sim control from the firmware side is refused.
    firmware.command(51, MavCmd::MAV_CMD_USER_4, [0.0; 4]);
    let ack = firmware.next_ack().await;
    assert_eq!(ack.command, MavCmd::MAV_CMD_USER_4);
    assert_eq!(ack.result, MavResult::MAV_RESULT_DENIED);

    // In lockstep, HIL_STATE_QUATERNION comes at 200 Hz of simulated time: 4 of every 5 HIL_SENSORs.
    let mut time = firmware.next_sensor().await.time_usec;
    let mut sensors = 0;
    let mut states = 0;
    let deadline = tokio::time::Instant::now() + HANG_GUARD;
    while sensors < 50 {
        assert!(tokio::time::Instant::now() < deadline, "hang guard");
        firmware.answer(time, &[0.0; 4]);
        loop {
            let LinkEvent::Frame(frame) = firmware.event().await else {
                continue;
            };
            match frame.message {
                Some(MavMessage::HIL_STATE_QUATERNION(_)) => states += 1,
                Some(MavMessage::HIL_SENSOR(s)) if s.time_usec > time => {
                    time = s.time_usec;
                    sensors += 1;
                    break;
                }
                _ => {}
            }
        }
    }
    assert!(
        (38..=42).contains(&states),
        "{states} HIL_STATE_QUATERNION for 50 HIL_SENSOR"
    );
    let summary = server.stop().await;
    assert_eq!(summary.faults.refused_commands, 1);
}

#[tokio::test]
async fn silence_is_reported_as_firmware_lost_and_absence_with_a_hint() {
    let mut config = iris_config();
    config.speed = Speed::Max;
    config.firmware_wait = Duration::from_millis(10);
    let (server, mut firmware, mut gcs) = start_with_firmware_and_gcs(config);

    let hint = gcs.statustext_containing("no firmware after").await;
    assert!(hint.contains("hil-firmware --sim"), "{hint}");

    let first = firmware.next_sensor().await.time_usec;
    px4_steps(&mut firmware, first, PERIOD_US, 5).await;
    let lost = gcs.statustext_containing("firmware lost").await;
    assert!(lost.contains("nothing received"), "{lost}");
    let summary = server.stop().await;
    assert_eq!(summary.faults.firmware_lost, 1);
}

#[tokio::test]
async fn only_an_answer_to_the_last_sensor_of_this_clock_starts_lockstep() {
    // A firmware that answers a HIL_SENSOR of an earlier clock (a TCP client written the old clock's
    // sensors before the server handled its connection does) must not leave freewheel: lockstep would then
    // wait for an answer nobody is going to send.
    let mut config = iris_config();
    config.speed = Speed::Max;
    let (server_end, firmware_end) = Link::pair();
    let server = start(config, server_end, Vec::new());
    let mut firmware = Peer::firmware(firmware_end);

    let first = firmware.next_sensor().await.time_usec;
    assert_eq!(first, PERIOD_US);
    firmware.answer(400 * PERIOD_US, &[0.5; 4]);
    firmware.answer(first + 50 * PERIOD_US, &[0.5; 4]);
    // Still freewheeling: new HIL_SENSORs one period apart keep coming, no resend of an awaited one.
    let mut time = first;
    for _ in 0..3 {
        let next = firmware.next_sensor().await.time_usec;
        assert_eq!(
            next,
            time + PERIOD_US,
            "freewheel goes on after a stray answer"
        );
        time = next;
    }

    // The answer to the last HIL_SENSOR starts lockstep: one period per answer from there.
    let latest = firmware.next_sensor().await.time_usec;
    let last = px4_steps(&mut firmware, latest, PERIOD_US, 30).await;
    let summary = server.stop().await;
    assert!(summary.lockstep_answers >= 1);
    assert_eq!(
        summary.cycles * PERIOD_US,
        last,
        "lockstep holds at the last HIL_SENSOR"
    );
    assert!(
        summary.faults.stale_answers + summary.faults.unexpected_answers >= 2,
        "both stray answers ignored: {:?}",
        summary.faults
    );
    assert_eq!(
        summary.faults.answer_timeouts, 0,
        "nothing awaited was left unanswered"
    );
}
