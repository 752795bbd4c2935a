//! How long a physics step may be: RK4 at 1, 2 and 4 ms against a 0.1 ms reference over an aggressive
//! open-loop manoeuvre with every model term on (first-order rotors, thrust and drag ∝ ω², blade flapping,
//! rotor and frame drag in a steady wind, gyroscopic moment), the commands held for each 4 ms period as
//! the simulator holds them for one 250 Hz IMU period. The supply is ideal here: the battery's working
//! point is taken once per step (explicitly, not in the RK4 stages), an error of its own.
//!
//! The bound that matters is what the sensors see: the errors in body rate and specific force at each
//! period's end against the white noise of one 250 Hz IMU sample (gyro σ = 1.9e-4 rad/s/√Hz · √250 ≈
//! 3.0e-3 rad/s, accelerometer σ = 1.9e-3 m/s²/√Hz · √250 ≈ 0.030 m/s², [`crate::sensors::ImuConfig`]),
//! and the drift of the pose over the run against the position sensors' noise (GPS σ 0.3 m, rangefinder
//! σ 0.01 m).

use nalgebra::Vector3;

use super::*;
use crate::airframe::fixtures;
use crate::state::ROTOR_COUNT;

/// The IMU period the commands are held for, s (250 Hz).
const PERIOD_S: f64 = 0.004;
/// Length of the manoeuvre, s.
const DURATION_S: f64 = 4.0;
/// Reference step, s.
const REFERENCE_STEP_S: f64 = 1e-4;
/// One 250 Hz gyro sample's white noise σ, rad/s.
const GYRO_SIGMA_RAD_S: f64 = 3.0e-3;
/// One 250 Hz accelerometer sample's white noise σ, m/s².
const ACCEL_SIGMA_M_S2: f64 = 0.030;

/// Largest differences from the reference over the manoeuvre, sampled at every period's end.
#[derive(Debug, Default, Clone, Copy)]
struct Errors {
    position_m: f64,
    velocity_m_s: f64,
    attitude_rad: f64,
    rate_rad_s: f64,
    specific_force_m_s2: f64,
    rotor_speed_rad_s: f64,
}

/// The commands of period `k`: hover plus a collective and three differential sinusoids (roll, pitch,
/// yaw) of different frequencies, large enough for body rates of several rad/s and thrust swings of ±30 %.
fn commands(airframe: &Airframe, gravity_m_s2: f64, k: usize) -> MotorCommands {
    let t = k as f64 * PERIOD_S;
    let u_h = airframe.hover_command(gravity_m_s2);
    let wave = |hz: f64, amplitude: f64| amplitude * (std::f64::consts::TAU * hz * t).sin();
    let collective = wave(0.7, 0.3);
    let roll = wave(1.9, 0.12);
    let pitch = wave(1.3, 0.12);
    let yaw = wave(0.9, 0.2);
    // iris-x outputs: 0 front right (CCW), 1 rear left (CCW), 2 front left (CW), 3 rear right (CW).
    let mix = [
        collective - roll + pitch + yaw,
        collective + roll - pitch + yaw,
        collective + roll + pitch - yaw,
        collective - roll - pitch - yaw,
    ];
    std::array::from_fn(|i| u_h * (1.0 + mix[i]))
}

/// Standard air with a steady 6 m/s wind from the south (no gusts: their random path depends on the step).
fn windy() -> Environment {
    Environment {
        wind: WindConfig {
            mean_ned_m_s: Vector3::new(6.0, 0.0, 0.0),
            gust_sigma_m_s: 0.0,
            ..WindConfig::CALM
        },
        ..Environment::default()
    }
}

/// The vehicle at 100 m, moving at 3.2 m/s, rotors at hover speed.
fn start(airframe: &Airframe, environment: &Environment) -> Vehicle {
    let mut vehicle = Vehicle::new(airframe.clone(), environment.clone(), 1);
    vehicle.set_state(RigidBodyState {
        pos_ned_m: Vector3::new(0.0, 0.0, -100.0),
        vel_ned_m_s: Vector3::new(3.0, -1.0, 0.0),
        rotor_speed_rad_s: [airframe.hover_speed_rad_s(environment.gravity_m_s2); ROTOR_COUNT],
        ..RigidBodyState::default()
    });
    vehicle
}

/// The truth at every period's end, flown with physics steps of at most `max_step_s`.
fn fly(airframe: &Airframe, environment: &Environment, max_step_s: f64) -> Vec<Truth> {
    let mut vehicle = start(airframe, environment);
    let periods = (DURATION_S / PERIOD_S).round() as usize;
    (0..periods)
        .map(|k| {
            let u = commands(airframe, environment.gravity_m_s2, k);
            vehicle.advance(PERIOD_S, &u, max_step_s);
            vehicle.truth()
        })
        .collect()
}

fn errors(reference: &[Truth], run: &[Truth], gravity_m_s2: f64) -> Errors {
    reference
        .iter()
        .zip(run)
        .fold(Errors::default(), |e, (r, s)| Errors {
            position_m: e
                .position_m
                .max((r.state.pos_ned_m - s.state.pos_ned_m).norm()),
            velocity_m_s: e
                .velocity_m_s
                .max((r.state.vel_ned_m_s - s.state.vel_ned_m_s).norm()),
            attitude_rad: e
                .attitude_rad
                .max(r.state.att_frd_to_ned.angle_to(&s.state.att_frd_to_ned)),
            rate_rad_s: e
                .rate_rad_s
                .max((r.state.rate_frd_rad_s - s.state.rate_frd_rad_s).norm()),
            specific_force_m_s2: e.specific_force_m_s2.max(
                (r.specific_force_frd_m_s2(gravity_m_s2) - s.specific_force_frd_m_s2(gravity_m_s2))
                    .norm(),
            ),
            rotor_speed_rad_s: e.rotor_speed_rad_s.max(
                r.state
                    .rotor_speed_rad_s
                    .iter()
                    .zip(&s.state.rotor_speed_rad_s)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max),
            ),
        })
}

/// The manoeuvre is aggressive: body rates of several rad/s, the vehicle tilted past 90° (it tumbles), and
/// moving at over 15 m/s through the air.
#[test]
fn the_manoeuvre_is_aggressive() {
    let mut airframe = fixtures::iris_x();
    airframe.battery = crate::battery::BatteryConfig::ideal();
    let environment = windy();
    let flight = fly(&airframe, &environment, REFERENCE_STEP_S);
    let peak_rate = flight
        .iter()
        .map(|t| t.state.rate_frd_rad_s.norm())
        .fold(0.0, f64::max);
    let peak_tilt = flight
        .iter()
        .map(|t| {
            // Angle between the body's down axis and the earth's.
            t.state
                .att_frd_to_ned
                .transform_vector(&Vector3::z())
                .angle(&Vector3::z())
        })
        .fold(0.0, f64::max);
    let peak_speed = flight
        .iter()
        .map(|t| t.state.vel_ned_m_s.norm())
        .fold(0.0, f64::max);
    assert!(peak_rate > 3.0, "peak body rate {peak_rate} rad/s");
    assert!(
        peak_tilt > std::f64::consts::FRAC_PI_2,
        "peak tilt {peak_tilt} rad"
    );
    assert!(peak_speed > 15.0, "peak speed {peak_speed} m/s");
}

/// RK4's error against the 0.1 ms reference shrinks with the step as h⁴ and, at 4 ms (one step per 250 Hz
/// period), stays far below one IMU sample's noise and the position sensors' noise. Measured when written:
/// at 4 ms, body rate 2.7e-6 rad/s (0.09 % of σ), specific force 3.5e-6 m/s² (0.01 % of σ), attitude
/// 4.7e-7 rad, position 3.1 µm after 4 s; at 1 ms each about 256 times smaller.
#[test]
fn rk4_steps_up_to_4_ms_are_far_inside_the_sensor_noise() {
    let mut airframe = fixtures::iris_x();
    airframe.battery = crate::battery::BatteryConfig::ideal();
    let environment = windy();
    let g = environment.gravity_m_s2;
    let reference = fly(&airframe, &environment, REFERENCE_STEP_S);
    let by_step: Vec<(f64, Errors)> = [0.001, 0.002, 0.004]
        .into_iter()
        .map(|h| (h, errors(&reference, &fly(&airframe, &environment, h), g)))
        .collect();
    for (h, e) in &by_step {
        println!("step {:.0} ms: {e:?}", h * 1e3);
    }
    let (_, at_4_ms) = by_step[2];
    assert!(
        at_4_ms.rate_rad_s < 0.01 * GYRO_SIGMA_RAD_S,
        "rate error {} rad/s",
        at_4_ms.rate_rad_s
    );
    assert!(
        at_4_ms.specific_force_m_s2 < 0.01 * ACCEL_SIGMA_M_S2,
        "specific-force error {} m/s²",
        at_4_ms.specific_force_m_s2
    );
    assert!(at_4_ms.attitude_rad < 1e-5, "{at_4_ms:?}");
    assert!(at_4_ms.position_m < 1e-3, "{at_4_ms:?}");
    assert!(at_4_ms.rotor_speed_rad_s < 1e-9, "{at_4_ms:?}");
    // Fourth order: each doubling of the step multiplies the errors by about 2⁴ = 16.
    for pair in by_step.windows(2) {
        let ((_, shorter), (_, longer)) = (pair[0], pair[1]);
        for (short, long) in [
            (shorter.position_m, longer.position_m),
            (shorter.rate_rad_s, longer.rate_rad_s),
            (shorter.specific_force_m_s2, longer.specific_force_m_s2),
        ] {
            let ratio = long / short;
            assert!((10.0..25.0).contains(&ratio), "{shorter:?} → {longer:?}");
        }
    }
}
