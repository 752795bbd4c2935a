//! The full loop: sensor suite (noise, 60 Hz vibration, camera latency) → estimator → cascade → plant in
//! light gusts, against the paper's bounds, measured on the truth.

use nalgebra::Vector3;

use super::PositionSetpoint;
use super::harness::{Flight, LIGHT_GUSTS};
use crate::airframe::fixtures;
use crate::estimate::EstimatorConfig;
use crate::target::TargetPath;
use crate::{Airframe, RigidBodyState};

/// Landed with the motors off while the estimator aligns, before the level calibration, s.
const ON_GROUND_S: f64 = 3.5;
/// Take-off flown on the truth (the estimator keeps running and finds the mark), s.
const TAKE_OFF_S: f64 = 4.0;
/// Start of the flight on the estimate, s of sim time.
const ON_ESTIMATE_S: f64 = ON_GROUND_S + TAKE_OFF_S;
/// Hover height over the mark, m.
const HEIGHT_M: f64 = 1.0;

/// The iris with the paper's ~60 Hz vibration at any rotor speed (amplitude scaled as configured).
fn vibrating_iris() -> Airframe {
    let mut airframe = fixtures::iris_x();
    airframe.sensors.imu.vibration_frequency_hz = Some(60.0);
    airframe
}

/// A flight of `truth` with the estimator and controller believing `believed`: landed next to the mark,
/// level calibration, take-off on the truth to 1 m over the mark, then on the estimate from `ON_ESTIMATE_S`.
fn sensed_flight(truth: &Airframe, believed: &Airframe, seed: u64) -> Flight {
    let mut flight = Flight::new(truth, believed, seed).with_sensing(
        believed,
        &EstimatorConfig::default(),
        seed,
    );
    flight.vehicle.set_wind(LIGHT_GUSTS);
    flight.vehicle.set_state(RigidBodyState {
        pos_ned_m: Vector3::new(0.1, -0.1, 0.0),
        ..RigidBodyState::default()
    });
    flight.idle(ON_GROUND_S);
    let sensing = flight.sensing.as_mut().unwrap();
    assert!(
        sensing.estimator.calibrate_level(),
        "level calibration refused"
    );
    let over_mark = PositionSetpoint::hold(Vector3::new(0.0, 0.0, -HEIGHT_M), 0.0);
    flight.fly(TAKE_OFF_S, f64::INFINITY, |_| over_mark);
    let status = flight
        .sensing
        .as_ref()
        .map(|s| s.estimator.status())
        .unwrap();
    assert!(
        status.attitude_ok && status.height_ok && status.position_ok,
        "{status:?}"
    );
    flight.on_estimate = true;
    flight
}

#[test]
fn hover_over_a_parked_mark_on_the_estimator() {
    let airframe = vibrating_iris();
    let mut flight = sensed_flight(&airframe, &airframe, 11);
    let over_mark = PositionSetpoint::hold(Vector3::new(0.0, 0.0, -HEIGHT_M), 0.0);
    // 3 s to settle on the estimate, then 22 s measured.
    let report = flight.fly(25.0, ON_ESTIMATE_S + 3.0, |_| over_mark);
    println!("hover over a parked mark on the estimator, 22 s:{report}");
    report.assert_paper_bounds();
}

#[test]
fn track_a_mark_moving_at_0_3_m_s_on_the_estimator() {
    let airframe = vibrating_iris();
    let mut flight = sensed_flight(&airframe, &airframe, 12);
    let start_s = flight.vehicle.time_s() + 1.0;
    flight.target.set_path(
        TargetPath::Line {
            start_ned_m: [0.0; 3],
            heading_deg: 30.0,
            speed_m_s: 0.3,
        },
        0.0,
    );
    let over_mark = PositionSetpoint::hold(Vector3::new(0.0, 0.0, -HEIGHT_M), 0.0);
    flight.fly(1.0, f64::INFINITY, |_| over_mark);
    flight.target.start(start_s);
    // 6 s to settle on the moving mark, then 20 s measured (the mark covers 7.8 m in all).
    let report = flight.fly(26.0, start_s + 6.0, |_| over_mark);
    println!("tracking a mark moving at 0.3 m/s on the estimator, 20 s:{report}");
    report.assert_paper_bounds();
}

#[test]
fn mismatched_airframe_still_flies() {
    // The controller and the estimator believe a vehicle 20 % heavier with 30 % more inertia.
    let truth = vibrating_iris();
    let mut believed = truth.clone();
    believed.mass_kg *= 1.2;
    believed.inertia_diag_kg_m2 *= 1.3;
    let mut flight = sensed_flight(&truth, &believed, 13);
    let over_mark = PositionSetpoint::hold(Vector3::new(0.0, 0.0, -HEIGHT_M), 0.0);
    let report = flight.fly(20.0, ON_ESTIMATE_S + 8.0, |_| over_mark);
    println!("mismatched airframe (+20 % mass, +30 % inertia), hover 10 s:{report}");
    report.assert_paper_bounds();
    // And the other way round: 20 % lighter, 30 % less inertia than the truth.
    believed.mass_kg = truth.mass_kg * 0.8;
    believed.inertia_diag_kg_m2 = truth.inertia_diag_kg_m2 * 0.7;
    let mut flight = sensed_flight(&truth, &believed, 14);
    let report = flight.fly(20.0, ON_ESTIMATE_S + 8.0, |_| over_mark);
    println!("mismatched airframe (−20 % mass, −30 % inertia), hover 10 s:{report}");
    report.assert_paper_bounds();
}
