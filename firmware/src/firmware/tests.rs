//! The firmware core driven by scripted messages (a vehicle at rest on the floor): the HIL answer contract,
//! command acknowledgement, requests, streams and identity. Flights with a plant in the loop are in
//! `tests/flight.rs`.

use mavlink::dialects::common::{
    HEARTBEAT_DATA, MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA,
    MISSION_REQUEST_INT_DATA, MISSION_REQUEST_LIST_DATA, MavAutopilot, MavCmd, MavFrame,
    MavMessage, MavMissionResult, MavMissionType, MavModeFlag, MavParamType, MavResult, MavState,
    MavSysStatusSensor, MavType, PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
    TIMESYNC_DATA,
};
use nalgebra::Vector3;
use protocol::mapping;
use vehicle_model::Environment;
use vehicle_model::sensors::{BaroSample, ImuSample, MagSample, RangeSample};

use super::*;
use crate::testing::{GCS, SIM, acks, actuator_answers, firmware, gcs_ack, statustexts};

const PERIOD_USEC: u64 = 4_000;

/// HIL_SENSOR of a vehicle at rest, level, facing north; the barometer every 5th message.
fn hil_sensor(time_usec: u64, sensor_id: u8) -> MavMessage {
    let environment = Environment::default();
    let time_s = mapping::time_s(time_usec);
    let imu = ImuSample {
        time_s,
        accel_frd_m_s2: Vector3::new(0.0, 0.0, -environment.gravity_m_s2),
        gyro_frd_rad_s: Vector3::zeros(),
    };
    let mag = MagSample {
        time_s,
        field_frd_gauss: environment.mag_field_ned_gauss,
    };
    let baro = BaroSample {
        time_s,
        pressure_hpa: 955.0,
        pressure_alt_m: environment.home.alt_msl_m,
        temperature_degc: 15.0,
    };
    let with_baro = (time_usec / PERIOD_USEC).is_multiple_of(5);
    mapping::hil_sensor(
        time_usec,
        &imu,
        Some(&mag),
        with_baro.then_some(&baro),
        sensor_id,
        false,
    )
}

/// COMMAND_LONG `command` to system 1, `target_component`.
fn command(command: MavCmd, params: [f32; 7], target_component: u8) -> MavMessage {
    mapping::command_long(1, target_component, command, params)
}

/// Sends a command from the ground station and returns its single ACK's result.
fn ask(fw: &mut Firmware, cmd: MavCmd, params: [f32; 7]) -> (MavResult, Vec<Outgoing>) {
    let out = fw.handle(Route::Gcs, &GCS, &command(cmd, params, 1), 0.0);
    (gcs_ack(&out, cmd), out)
}

/// Asks to arm (MAV_CMD_COMPONENT_ARM_DISARM, param1 = 1).
fn arm(fw: &mut Firmware) -> (MavResult, Vec<Outgoing>) {
    ask(
        fw,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// Requests message `id` once (MAV_CMD_REQUEST_MESSAGE).
fn request(fw: &mut Firmware, id: u16) -> (MavResult, Vec<Outgoing>) {
    let params = [f32::from(id), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    ask(fw, MavCmd::MAV_CMD_REQUEST_MESSAGE, params)
}

/// A firmware that has seen `seconds` of a vehicle at rest and was armed; returns it and the next time.
fn armed_at_rest(seconds: f64) -> (Firmware, u64) {
    let mut fw = firmware();
    let (_, time) = run(&mut fw, 0, seconds);
    let (result, _) = arm(&mut fw);
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    (fw, time)
}

/// Runs `seconds` of HIL_SENSOR at 250 Hz (plus a valid range at 10 Hz) from `start_usec`; returns all
/// outputs and the next time.
fn run(fw: &mut Firmware, start_usec: u64, seconds: f64) -> (Vec<Outgoing>, u64) {
    let mut out = Vec::new();
    let steps = (seconds * 1e6 / PERIOD_USEC as f64).round() as u64;
    let mut time = start_usec;
    for _ in 0..steps {
        let wall = mapping::time_s(time);
        out.extend(fw.handle(Route::Sim, &SIM, &hil_sensor(time, 0), wall));
        if (time / PERIOD_USEC).is_multiple_of(25) {
            let range = RangeSample {
                time_s: mapping::time_s(time),
                range_m: Some(0.05),
                min_range_m: 0.02,
                max_range_m: 4.0,
                noise_sigma_m: 0.01,
            };
            let message = mapping::distance_sensor((time / 1000) as u32, &range);
            out.extend(fw.handle(Route::Sim, &SIM, &message, wall));
        }
        time += PERIOD_USEC;
    }
    (out, time)
}

fn heartbeats(out: &[Outgoing]) -> Vec<(Route, HEARTBEAT_DATA)> {
    out.iter()
        .filter_map(|o| match &o.message {
            MavMessage::HEARTBEAT(hb) => Some((o.route, hb.clone())),
            _ => None,
        })
        .collect()
}

#[test]
fn speaks_first_with_a_px4_quadrotor_heartbeat_on_every_link() {
    let mut fw = firmware();
    let out = fw.idle(0.0);
    let beats = heartbeats(&out);
    assert_eq!(beats.len(), 1);
    let (route, hb) = &beats[0];
    assert_eq!(*route, Route::All);
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert!(hb.base_mode.contains(
        MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MavModeFlag::MAV_MODE_FLAG_HIL_ENABLED
    ));
    assert!(
        !hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!(hb.custom_mode, FlightMode::Position.custom_mode());
    assert_eq!(hb.system_status, MavState::MAV_STATE_STANDBY);
    assert!(
        out.iter()
            .any(|o| matches!(o.message, MavMessage::SYS_STATUS(_)))
    );
    // Wall-clock heartbeats at 1 Hz while no sensor data flows.
    assert!(heartbeats(&fw.idle(0.5)).is_empty());
    assert_eq!(heartbeats(&fw.idle(1.0)).len(), 1);
    // Once HIL_SENSOR flows, heartbeats follow the simulated clock (the first at once)...
    let (out, _) = run(&mut fw, 2_000_000, 0.1);
    assert_eq!(heartbeats(&out).len(), 1);
    assert!(heartbeats(&fw.idle(2.5)).is_empty());
    // ... but a simulation slower than real time never lets them lapse a wall-clock second.
    let beats = heartbeats(&fw.idle(3.05));
    assert_eq!(beats.len(), 1);
    assert_eq!(beats[0].0, Route::All);
}

#[test]
fn one_actuator_answer_per_primary_hil_sensor_echoing_its_time() {
    let mut fw = firmware();
    for i in 0..100u64 {
        let time = 1_000_000 + i * PERIOD_USEC;
        let out = fw.handle(Route::Sim, &SIM, &hil_sensor(time, 0), 0.0);
        let answers = actuator_answers(&out);
        assert_eq!(answers.len(), 1);
        let (route, data) = &answers[0];
        assert_eq!(*route, Route::Sim);
        let controls = mapping::read_actuator_controls(data);
        assert_eq!(controls.time_usec, time);
        assert!(controls.lockstep);
        assert!(!controls.armed);
        assert_eq!(data.mode.bits(), 1, "mode 1 while disarmed, as PX4 sends");
        assert_eq!(data.controls, [0.0; 16], "all zeros while disarmed");
        // A secondary IMU does not drive the loop and gets no answer.
        let secondary = fw.handle(Route::Sim, &SIM, &hil_sensor(time, 1), 0.0);
        assert!(actuator_answers(&secondary).is_empty());
    }
    // HIL inputs arriving from a ground station are not sensor data.
    let from_gcs = fw.handle(Route::Gcs, &GCS, &hil_sensor(2_000_000, 0), 0.0);
    assert!(from_gcs.is_empty());
}

#[test]
fn arming_is_refused_with_a_reason_until_ready_then_accepted_and_reported() {
    let mut fw = firmware();
    let (result, out) = arm(&mut fw);
    assert_eq!(result, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert_eq!(statustexts(&out), ["arming refused: no HIL_SENSOR yet"]);
    let (_, time) = run(&mut fw, 0, 0.5);
    let (result, out) = arm(&mut fw);
    assert_eq!(result, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert_eq!(
        statustexts(&out),
        ["arming refused: not at rest (level calibration)"]
    );
    let (out, _) = run(&mut fw, time, 3.0);
    let sys_status = out
        .iter()
        .rev()
        .find_map(|o| match &o.message {
            MavMessage::SYS_STATUS(s) => Some(s.clone()),
            _ => None,
        })
        .unwrap();
    assert!(
        sys_status
            .onboard_control_sensors_health
            .contains(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK)
    );
    assert!(
        sys_status
            .onboard_control_sensors_health
            .contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_LASER_POSITION)
    );
    let (result, out) = arm(&mut fw);
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(fw.armed());
    assert!(
        out.iter()
            .any(|o| matches!(o.message, MavMessage::HOME_POSITION(_))),
        "home is reported on arming"
    );
    let (result, _) = ask(&mut fw, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7]);
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(!fw.armed());
}

#[test]
fn unknown_commands_are_acknowledged_unsupported_and_other_components_ignored() {
    let mut fw = firmware();
    let (result, _) = ask(
        &mut fw,
        MavCmd::MAV_CMD_DO_SET_SERVO,
        [1.0, 1500.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_UNSUPPORTED);
    let (result, _) = ask(&mut fw, MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0; 7]);
    assert_eq!(result, MavResult::MAV_RESULT_UNSUPPORTED);
    // A command for the simulator's component is not ours to answer.
    let for_sim = fw.handle(
        Route::Gcs,
        &GCS,
        &command(MavCmd::MAV_CMD_USER_1, [0.0; 7], 51),
        0.0,
    );
    assert!(for_sim.is_empty());
    // A broadcast command (component 0) is answered by the autopilot.
    let broadcast = fw.handle(
        Route::Gcs,
        &GCS,
        &command(MavCmd::MAV_CMD_DO_SET_SERVO, [0.0; 7], 0),
        0.0,
    );
    assert_eq!(acks(&broadcast).len(), 1);
    // Commands that arrive through the simulator's routing are answered on that link.
    let routed = fw.handle(
        Route::Sim,
        &GCS,
        &command(MavCmd::MAV_CMD_DO_SET_SERVO, [0.0; 7], 1),
        0.0,
    );
    assert_eq!(acks(&routed)[0].0, Route::Sim);
}

#[test]
fn mode_changes_are_acknowledged_and_checked() {
    let mut fw = firmware();
    let base = f32::from(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits());
    let (result, _) = ask(
        &mut fw,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [base, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(fw.mode(), FlightMode::Altitude);
    let (result, _) = ask(
        &mut fw,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [base, 7.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(fw.mode(), FlightMode::Attitude);
    assert_eq!(
        heartbeats(&fw.idle(0.0))[0].1.custom_mode,
        FlightMode::Attitude.custom_mode()
    );
    // Track needs the mark in view.
    let (result, out) = ask(
        &mut fw,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [base, 4.0, 8.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert_eq!(statustexts(&out), ["track: no position (mark not seen)"]);
    // Not a PX4 custom mode, or one this firmware does not fly.
    let (result, _) = ask(
        &mut fw,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_DENIED);
    let (result, out) = ask(
        &mut fw,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [base, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_DENIED);
    assert_eq!(statustexts(&out).len(), 1);
    assert_eq!(fw.mode(), FlightMode::Attitude);
    // Land while disarmed on the floor is just a mode; arming in it is denied.
    let (result, _) = ask(&mut fw, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    run(&mut fw, 0, 3.0);
    let (result, _) = arm(&mut fw);
    assert_eq!(result, MavResult::MAV_RESULT_DENIED);
}

#[test]
#[allow(deprecated)] // SET_MODE is deprecated but still sent by older tools.
fn set_mode_message_is_acknowledged_like_do_set_mode() {
    let mut fw = firmware();
    let message = MavMessage::SET_MODE(mavlink::dialects::common::SET_MODE_DATA {
        custom_mode: FlightMode::Altitude.custom_mode(),
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    });
    let out = fw.handle(Route::Gcs, &GCS, &message, 0.0);
    assert_eq!(
        gcs_ack(&out, MavCmd::MAV_CMD_DO_SET_MODE),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(fw.mode(), FlightMode::Altitude);
}

#[test]
fn takeoff_is_refused_while_disarmed_and_accepted_once_armed() {
    let nan = f32::NAN;
    let takeoff = [0.0, 0.0, 0.0, nan, nan, nan, nan];
    let mut fw = firmware();
    let (result, out) = ask(&mut fw, MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff);
    assert_eq!(result, MavResult::MAV_RESULT_DENIED);
    assert_eq!(statustexts(&out), ["takeoff refused: disarmed (arm first)"]);
    assert_eq!(
        fw.mode(),
        FlightMode::Position,
        "no take-off waits for the next arming"
    );
    let (mut fw, _) = armed_at_rest(3.5);
    let (result, _) = ask(&mut fw, MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff);
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(fw.mode(), FlightMode::Takeoff);
}

#[test]
fn requested_messages_are_sent_after_their_ack() {
    let mut fw = firmware();
    let (result, out) = request(&mut fw, 148);
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(matches!(
        out.last().unwrap().message,
        MavMessage::AUTOPILOT_VERSION(_)
    ));
    let (result, _) = request(&mut fw, 242);
    assert_eq!(
        result,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        "no home before the first barometer sample"
    );
    run(&mut fw, 0, 0.1);
    let (result, out) = request(&mut fw, 242);
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    let Some(MavMessage::HOME_POSITION(home)) = out.last().map(|o| &o.message) else {
        panic!("{out:?}");
    };
    assert_eq!(home.altitude, 488_000);
    let (result, out) = request(&mut fw, 245);
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(matches!(
        out.last().unwrap().message,
        MavMessage::EXTENDED_SYS_STATE(_)
    ));
    let (result, _) = request(&mut fw, 395);
    assert_eq!(result, MavResult::MAV_RESULT_UNSUPPORTED);
    #[allow(deprecated)] // Older ground stations still use it.
    let legacy = MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES;
    let (result, out) = ask(&mut fw, legacy, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(matches!(
        out.last().unwrap().message,
        MavMessage::AUTOPILOT_VERSION(_)
    ));
}

/// Counts of each message id sent toward the ground station.
fn count(out: &[Outgoing], id: u32) -> usize {
    use mavlink::Message;
    out.iter()
        .filter(|o| o.route != Route::Sim && o.message.message_id() == id)
        .count()
}

#[test]
fn telemetry_rates_follow_the_simulated_clock_and_set_message_interval() {
    let mut fw = firmware();
    let (out, time) = run(&mut fw, 0, 10.0);
    assert_eq!(count(&out, 0), 10, "HEARTBEAT 1 Hz");
    assert_eq!(count(&out, 1), 10, "SYS_STATUS 1 Hz");
    assert_eq!(count(&out, 245), 10, "EXTENDED_SYS_STATE 1 Hz");
    assert_eq!(count(&out, 30), 500, "ATTITUDE 50 Hz");
    assert_eq!(count(&out, 32), 500, "LOCAL_POSITION_NED 50 Hz");
    assert_eq!(count(&out, 83), 0, "no ATTITUDE_TARGET while not flying");
    let (result, _) = ask(
        &mut fw,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [30.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    let (result, _) = ask(
        &mut fw,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [32.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    let (result, _) = ask(
        &mut fw,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [115.0, 5_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(
        result,
        MavResult::MAV_RESULT_UNSUPPORTED,
        "ground truth is not ours to stream"
    );
    let (out, _) = run(&mut fw, time, 10.0);
    assert_eq!(count(&out, 30), 100, "ATTITUDE at the requested 10 Hz");
    assert_eq!(count(&out, 32), 0, "LOCAL_POSITION_NED stopped");
}

#[test]
#[allow(deprecated)] // PING is deprecated but ground stations still send it.
fn ping_and_timesync_are_answered_and_gcs_heartbeats_ignored() {
    use mavlink::dialects::common::PING_DATA;
    let mut fw = firmware();
    run(&mut fw, 0, 0.1);
    let ping = MavMessage::PING(PING_DATA {
        time_usec: 42,
        seq: 7,
        target_system: 0,
        target_component: 0,
    });
    let out = fw.handle(Route::Gcs, &GCS, &ping, 0.0);
    let [
        Outgoing {
            route: Route::Gcs,
            message: MavMessage::PING(reply),
        },
    ] = out.as_slice()
    else {
        panic!("{out:?}");
    };
    assert_eq!(
        (
            reply.time_usec,
            reply.seq,
            reply.target_system,
            reply.target_component
        ),
        (42, 7, 255, 190)
    );
    let timesync = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: 123,
        target_system: 0,
        target_component: 0,
    });
    let out = fw.handle(Route::Gcs, &GCS, &timesync, 0.0);
    let [
        Outgoing {
            message: MavMessage::TIMESYNC(reply),
            ..
        },
    ] = out.as_slice()
    else {
        panic!("{out:?}");
    };
    assert_eq!(reply.ts1, 123);
    assert!(reply.tc1 > 0);
    let gcs_heartbeat = mapping::heartbeat(mapping::HeartbeatKind::GroundStation);
    assert!(fw.handle(Route::Gcs, &GCS, &gcs_heartbeat, 0.0).is_empty());
}

#[test]
fn reset_bit_is_ignored_and_a_clock_restart_starts_over() {
    let (mut fw, time) = armed_at_rest(3.5);
    // A teleport sets the reset bit: PX4 flies on, and so does this firmware.
    let MavMessage::HIL_SENSOR(mut data) = hil_sensor(time, 0) else {
        unreachable!()
    };
    data.fields_updated |=
        mavlink::dialects::common::HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_RESET;
    let out = fw.handle(
        Route::Sim,
        &SIM,
        &MavMessage::HIL_SENSOR(data),
        mapping::time_s(time),
    );
    assert!(fw.armed());
    assert!(statustexts(&out).is_empty());
    // A clock that runs backwards is a new simulation.
    let out = fw.handle(
        Route::Sim,
        &SIM,
        &hil_sensor(PERIOD_USEC, 0),
        mapping::time_s(time) + 0.004,
    );
    assert!(!fw.armed());
    assert_eq!(statustexts(&out), ["simulator clock restarted: disarmed"]);
    let (result, _) = arm(&mut fw);
    assert_eq!(
        result,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        "the estimator starts over"
    );
}

#[test]
fn non_finite_sensor_data_never_reaches_the_motors() {
    let (mut fw, time) = armed_at_rest(3.5);
    let MavMessage::HIL_SENSOR(mut data) = hil_sensor(time, 0) else {
        unreachable!()
    };
    data.xacc = f32::NAN;
    data.xgyro = f32::INFINITY;
    let out = fw.handle(
        Route::Sim,
        &SIM,
        &MavMessage::HIL_SENSOR(data),
        mapping::time_s(time),
    );
    let (_, answer) = &actuator_answers(&out)[0];
    let controls = mapping::read_actuator_controls(answer);
    assert_eq!(controls.clamped, 0);
    assert!(controls.motors.iter().all(|u| (0.0..=1.0).contains(u)));
    assert!(nav_is_finite(&fw.nav_state()));
}

#[test]
fn non_finite_estimate_disarms_with_a_statustext_and_zero_outputs() {
    let (mut fw, _) = armed_at_rest(3.5);
    let mut nav = fw.nav_state();
    nav.vel_ned_m_s.z = f64::NAN;
    assert_eq!(fw.cycle(&nav, 0.004), [0.0; 4]);
    assert!(!fw.armed(), "a non-finite estimate disarms");
    assert_eq!(statustexts(&fw.out), ["estimate not finite: disarmed"]);
}

#[test]
fn bounded_clamps_and_zeroes_non_finite_commands() {
    assert_eq!(bounded([f64::NAN, -0.5, 1.5, 0.25]), [0.0, 0.0, 1.0, 0.25]);
    assert_eq!(
        bounded([f64::INFINITY, f64::NEG_INFINITY, 0.0, 1.0]),
        [0.0, 0.0, 0.0, 1.0]
    );
}

/// The PARAM_VALUEs in `out`, in order.
fn param_values(out: &[Outgoing]) -> Vec<mavlink::dialects::common::PARAM_VALUE_DATA> {
    out.iter()
        .filter_map(|o| match &o.message {
            MavMessage::PARAM_VALUE(p) => Some(p.clone()),
            _ => None,
        })
        .collect()
}

fn param_set(name: &str, value: f32, param_type: MavParamType) -> MavMessage {
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type,
    })
}

#[test]
fn every_parameter_is_listed_with_its_index_and_count_read_and_set_live() {
    let mut fw = firmware();
    let list = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    });
    let values = param_values(&fw.handle(Route::Gcs, &GCS, &list, 0.0));
    assert_eq!(values.len(), crate::params::PARAMS.len());
    for (index, value) in values.iter().enumerate() {
        assert_eq!(usize::from(value.param_index), index);
        assert_eq!(usize::from(value.param_count), values.len());
    }
    let flap = values
        .iter()
        .find(|v| v.param_id.to_str() == Ok("ATT_FLAP_COMP"))
        .expect("ATT_FLAP_COMP");
    assert_eq!(flap.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
    assert_eq!(
        flap.param_value.to_le_bytes(),
        1i32.to_le_bytes(),
        "INT32 bytewise"
    );

    // Set, echoed, in force; read back by name and by index.
    let out = fw.handle(
        Route::Gcs,
        &GCS,
        &param_set("MIS_TAKEOFF_ALT", 2.5, MavParamType::MAV_PARAM_TYPE_REAL32),
        0.0,
    );
    let echo = param_values(&out);
    assert_eq!(echo.len(), 1);
    assert_eq!(
        (echo[0].param_id.to_str(), echo[0].param_value),
        (Ok("MIS_TAKEOFF_ALT"), 2.5)
    );
    assert_eq!(fw.settings().commander.default_takeoff_height_m, 2.5);
    assert_eq!(fw.settings_revision(), 1);
    let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "MIS_TAKEOFF_ALT".into(),
    });
    let by_name = param_values(&fw.handle(Route::Gcs, &GCS, &read, 0.0));
    assert_eq!(by_name[0].param_value, 2.5);
    let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: i16::try_from(by_name[0].param_index).unwrap(),
        target_system: 1,
        target_component: 1,
        param_id: "".into(),
    });
    assert_eq!(
        param_values(&fw.handle(Route::Gcs, &GCS, &read, 0.0)),
        by_name
    );

    // Refused: the value in force echoed, the reason said; unknown names are not answered (as PX4).
    let out = fw.handle(
        Route::Gcs,
        &GCS,
        &param_set("POS_Z_P", -1.0, MavParamType::MAV_PARAM_TYPE_REAL32),
        0.0,
    );
    assert_eq!(param_values(&out)[0].param_value, 14.0);
    assert!(
        statustexts(&out)[0].contains("outside"),
        "{:?}",
        statustexts(&out)
    );
    let out = fw.handle(
        Route::Gcs,
        &GCS,
        &param_set("POS_Z_P", 3.0, MavParamType::MAV_PARAM_TYPE_INT32),
        0.0,
    );
    assert_eq!(param_values(&out)[0].param_value, 14.0);
    assert!(
        statustexts(&out)[0].contains("type"),
        "{:?}",
        statustexts(&out)
    );
    let out = fw.handle(
        Route::Gcs,
        &GCS,
        &param_set("NO_SUCH_PARAM", 1.0, MavParamType::MAV_PARAM_TYPE_REAL32),
        0.0,
    );
    assert!(out.is_empty(), "{out:?}");
    assert_eq!(fw.settings_revision(), 1, "refusals change nothing");
}

fn mission_count(kind: MavMissionType, count: u16) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count,
        target_system: 1,
        target_component: 1,
        mission_type: kind,
        opaque_id: 0,
    })
}

#[allow(deprecated)] // The `_INT` frame is what MISSION_ITEM_INT carries from ground stations.
fn waypoint(kind: MavMissionType, seq: u16, command: MavCmd) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        x: 473_977_420 + i32::from(seq),
        y: 85_455_940,
        z: 2.0,
        mission_type: kind,
        ..MISSION_ITEM_INT_DATA::default()
    }
}

fn mission_acks(out: &[Outgoing]) -> Vec<MavMissionResult> {
    out.iter()
        .filter_map(|o| match &o.message {
            MavMessage::MISSION_ACK(a) => Some(a.mavtype),
            _ => None,
        })
        .collect()
}

fn requested(out: &[Outgoing]) -> Vec<u16> {
    out.iter()
        .filter_map(|o| match &o.message {
            MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
            _ => None,
        })
        .collect()
}

/// Uploads `items` of plan `kind`; returns the final MISSION_ACK results.
fn upload(
    fw: &mut Firmware,
    kind: MavMissionType,
    items: &[MISSION_ITEM_INT_DATA],
) -> Vec<MavMissionResult> {
    let mut out = fw.handle(
        Route::Gcs,
        &GCS,
        &mission_count(kind, items.len() as u16),
        0.0,
    );
    for item in items {
        assert_eq!(requested(&out), [item.seq]);
        out = fw.handle(
            Route::Gcs,
            &GCS,
            &MavMessage::MISSION_ITEM_INT(item.clone()),
            0.0,
        );
    }
    mission_acks(&out)
}

#[test]
fn mission_fence_and_rally_upload_and_download_with_their_acks() {
    let mut fw = firmware();
    let mission = MavMissionType::MAV_MISSION_TYPE_MISSION;
    let rally = MavMissionType::MAV_MISSION_TYPE_RALLY;
    let fence = MavMissionType::MAV_MISSION_TYPE_FENCE;
    let items = [
        waypoint(mission, 0, MavCmd::MAV_CMD_NAV_TAKEOFF),
        waypoint(mission, 1, MavCmd::MAV_CMD_NAV_WAYPOINT),
        waypoint(mission, 2, MavCmd::MAV_CMD_NAV_LAND),
    ];
    assert_eq!(
        upload(&mut fw, mission, &items),
        [MavMissionResult::MAV_MISSION_ACCEPTED]
    );
    assert_eq!(
        upload(
            &mut fw,
            rally,
            &[waypoint(rally, 0, MavCmd::MAV_CMD_NAV_RALLY_POINT)]
        ),
        [MavMissionResult::MAV_MISSION_ACCEPTED]
    );
    // Each list has its own count; items come back as uploaded, the current one flagged.
    for (kind, count) in [(mission, 3), (fence, 0), (rally, 1)] {
        let list = MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: kind,
        });
        let out = fw.handle(Route::Gcs, &GCS, &list, 0.0);
        let counts: Vec<(u16, MavMissionType)> = out
            .iter()
            .filter_map(|o| match &o.message {
                MavMessage::MISSION_COUNT(c) => Some((c.count, c.mission_type)),
                _ => None,
            })
            .collect();
        assert_eq!(counts, [(count, kind)]);
    }
    let ask_item = |seq| {
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 1,
            target_component: 1,
            mission_type: mission,
        })
    };
    let out = fw.handle(Route::Gcs, &GCS, &ask_item(1), 0.0);
    let MavMessage::MISSION_ITEM_INT(item) = &out[0].message else {
        panic!("{out:?}");
    };
    assert_eq!(
        (item.command, item.x, item.current),
        (MavCmd::MAV_CMD_NAV_WAYPOINT, items[1].x, 0)
    );
    assert_eq!((item.target_system, item.target_component), (255, 190));
    let out = fw.handle(Route::Gcs, &GCS, &ask_item(3), 0.0);
    assert_eq!(
        mission_acks(&out),
        [MavMissionResult::MAV_MISSION_INVALID_SEQUENCE]
    );

    // An item out of turn is asked for again; a bad one ends the upload with its fault, the old plan kept.
    let out = fw.handle(Route::Gcs, &GCS, &mission_count(mission, 2), 0.0);
    assert_eq!(requested(&out), [0]);
    let out = fw.handle(
        Route::Gcs,
        &GCS,
        &MavMessage::MISSION_ITEM_INT(waypoint(mission, 1, MavCmd::MAV_CMD_NAV_WAYPOINT)),
        0.0,
    );
    assert_eq!(requested(&out), [0], "out of turn: asked again");
    let out = fw.handle(
        Route::Gcs,
        &GCS,
        &MavMessage::MISSION_ITEM_INT(waypoint(mission, 0, MavCmd::MAV_CMD_DO_SET_SERVO)),
        0.0,
    );
    assert_eq!(
        mission_acks(&out),
        [MavMissionResult::MAV_MISSION_UNSUPPORTED]
    );
    assert_eq!(
        fw.plans.items(mission).len(),
        3,
        "the stored mission is kept"
    );
    assert_eq!(
        upload(
            &mut fw,
            fence,
            &[waypoint(fence, 0, MavCmd::MAV_CMD_NAV_RALLY_POINT)]
        ),
        [MavMissionResult::MAV_MISSION_UNSUPPORTED],
        "a rally point is not a fence item"
    );

    // Clearing.
    let clear = MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_ALL,
    });
    let out = fw.handle(Route::Gcs, &GCS, &clear, 0.0);
    assert_eq!(mission_acks(&out), [MavMissionResult::MAV_MISSION_ACCEPTED]);
    assert!(fw.plans.items(mission).is_empty() && fw.plans.items(rally).is_empty());
    assert_eq!(
        upload(&mut fw, mission, &[]),
        [MavMissionResult::MAV_MISSION_ACCEPTED]
    );
}

#[test]
fn mission_mode_needs_a_mission_and_a_gps_home() {
    let mut fw = firmware();
    let (main, sub) = FlightMode::Mission.px4_main_sub();
    let base = f32::from(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits());
    let params = [base, f32::from(main), f32::from(sub), 0.0, 0.0, 0.0, 0.0];
    let (result, out) = ask(&mut fw, MavCmd::MAV_CMD_DO_SET_MODE, params);
    assert_eq!(result, MavResult::MAV_RESULT_DENIED);
    assert_eq!(statustexts(&out), ["mission: none uploaded"]);
    let mission = MavMissionType::MAV_MISSION_TYPE_MISSION;
    upload(
        &mut fw,
        mission,
        &[waypoint(mission, 0, MavCmd::MAV_CMD_NAV_TAKEOFF)],
    );
    let (result, out) = ask(&mut fw, MavCmd::MAV_CMD_MISSION_START, [0.0; 7]);
    assert_eq!(result, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert_eq!(statustexts(&out), ["mission: no GPS home yet"]);
}

#[test]
fn home_position_is_answered_on_get_home_position_and_the_version_names_the_protocols() {
    let mut fw = firmware();
    run(&mut fw, 0, 0.5);
    #[allow(deprecated)] // Still sent by ground stations.
    let (result, out) = ask(&mut fw, MavCmd::MAV_CMD_GET_HOME_POSITION, [0.0; 7]);
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(
        out.iter()
            .any(|o| matches!(o.message, MavMessage::HOME_POSITION(_)))
    );
    let (_, out) = request(&mut fw, 148);
    let version = out
        .iter()
        .find_map(|o| match &o.message {
            MavMessage::AUTOPILOT_VERSION(v) => Some(v.capabilities),
            _ => None,
        })
        .expect("AUTOPILOT_VERSION");
    use mavlink::dialects::common::MavProtocolCapability as C;
    for capability in [
        C::MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        C::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
        C::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
        C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
        C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
    ] {
        assert!(version.contains(capability), "{capability:?}");
    }
    assert!(
        !version.contains(C::MAV_PROTOCOL_CAPABILITY_FTP),
        "no FTP here"
    );
}

fn sys_status(out: &[Outgoing]) -> mavlink::dialects::common::SYS_STATUS_DATA {
    out.iter()
        .rev()
        .find_map(|o| match &o.message {
            MavMessage::SYS_STATUS(s) => Some(s.clone()),
            _ => None,
        })
        .expect("SYS_STATUS")
}

/// The battery is the one heard: unknown (and no BATTERY_STATUS) until the simulator's monitor speaks,
/// then its voltage, current and charge, with PX4's charge states; the autopilot's own component and other
/// systems are not battery monitors.
#[test]
fn the_battery_reported_is_the_one_heard() {
    let mut fw = firmware();
    let (out, time) = run(&mut fw, 0, 2.0);
    assert_eq!(
        count(&out, 147),
        0,
        "no BATTERY_STATUS before a monitor is heard"
    );
    assert!(
        out.iter()
            .any(|o| matches!(o.message, MavMessage::VFR_HUD(_)))
    );
    let status = sys_status(&out);
    assert_eq!(
        (
            status.voltage_battery,
            status.current_battery,
            status.battery_remaining
        ),
        (u16::MAX, -1, -1),
        "unknown"
    );
    let pack = |voltage_v: f64, remaining: f64| {
        mapping::battery_status(
            &vehicle_model::battery::BatteryReading {
                cells: 4,
                voltage_v,
                current_a: 56.25,
                consumed_mah: 420.0,
                remaining,
            },
            mavlink::dialects::common::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_UNDEFINED,
        )
    };
    let autopilot = MavHeader {
        component_id: COMPONENT_ID,
        ..SIM
    };
    let stranger = MavHeader {
        system_id: 2,
        ..SIM
    };
    for header in [autopilot, stranger] {
        fw.handle(Route::Sim, &header, &pack(10.0, 0.1), 0.0);
    }
    let (out, time) = run(&mut fw, time, 1.1);
    assert_eq!(count(&out, 147), 0, "{out:?}");
    fw.handle(Route::Sim, &SIM, &pack(15.68, 0.96), 0.0);
    let (out, time) = run(&mut fw, time, 1.1);
    let battery = out
        .iter()
        .find_map(|o| match &o.message {
            MavMessage::BATTERY_STATUS(b) => Some(b.clone()),
            _ => None,
        })
        .expect("BATTERY_STATUS once heard");
    assert_eq!(battery.voltages[..5], [3920, 3920, 3920, 3920, u16::MAX]);
    assert_eq!(
        (
            battery.current_battery,
            battery.current_consumed,
            battery.battery_remaining
        ),
        (5625, 420, 96)
    );
    assert_eq!(
        battery.charge_state,
        mavlink::dialects::common::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK
    );
    let status = sys_status(&out);
    assert_eq!(
        (
            status.voltage_battery,
            status.current_battery,
            status.battery_remaining
        ),
        (15_680, 5625, 96)
    );
    fw.handle(Route::Sim, &SIM, &pack(13.9, 0.1), 0.0);
    let (out, _) = run(&mut fw, time, 1.1);
    let low = out.iter().rev().find_map(|o| match &o.message {
        MavMessage::BATTERY_STATUS(b) => Some(b.charge_state),
        _ => None,
    });
    assert_eq!(
        low,
        Some(mavlink::dialects::common::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW)
    );
}

#[test]
fn inject_failure_is_denied_until_enabled_then_passed_on_and_the_simulators_answer_relayed() {
    let mut fw = firmware();
    let params = [4.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]; // GPS off
    let (result, out) = ask(&mut fw, MavCmd::MAV_CMD_INJECT_FAILURE, params);
    assert_eq!(result, MavResult::MAV_RESULT_DENIED);
    assert!(statustexts(&out)[0].contains("SYS_FAILURE_EN"));
    fw.handle(
        Route::Gcs,
        &GCS,
        &param_set(
            "SYS_FAILURE_EN",
            f32::from_le_bytes(1i32.to_le_bytes()),
            MavParamType::MAV_PARAM_TYPE_INT32,
        ),
        0.0,
    );
    let out = fw.handle(
        Route::Gcs,
        &GCS,
        &command(MavCmd::MAV_CMD_INJECT_FAILURE, params, 1),
        0.0,
    );
    assert!(
        acks(&out).is_empty(),
        "answered when the simulator has answered"
    );
    let passed: Vec<_> = out
        .iter()
        .filter_map(|o| match &o.message {
            MavMessage::COMMAND_LONG(c) => Some((o.route, c.clone())),
            _ => None,
        })
        .collect();
    assert_eq!(passed.len(), 1);
    let (route, to_sim) = &passed[0];
    assert_eq!(*route, Route::Sim);
    assert_eq!(
        (
            to_sim.target_system,
            to_sim.target_component,
            to_sim.param1,
            to_sim.param2
        ),
        (1, 51, 4.0, 1.0)
    );
    let answer = mapping::command_ack(
        MavCmd::MAV_CMD_INJECT_FAILURE,
        MavResult::MAV_RESULT_ACCEPTED,
        1,
        1,
    );
    let out = fw.handle(Route::Sim, &SIM, &answer, 0.0);
    assert_eq!(
        gcs_ack(&out, MavCmd::MAV_CMD_INJECT_FAILURE),
        MavResult::MAV_RESULT_ACCEPTED
    );
}
