//! Physics micro-benchmarks: one RK4 step of the full model (four first-order rotors, thrust and drag ∝ ω²,
//! blade flapping, rotor and frame drag, gyroscopic moment, ground contact), flying and on the ground, and
//! one 250 Hz IMU period (four 1 ms substeps, what the server runs per lockstep cycle).

use std::hint::black_box;
use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};
use vehicle_model::environment::{STANDARD_GRAVITY_M_S2, WindConfig};
use vehicle_model::{Airframe, Environment, RigidBodyState, Vehicle};

fn main() {
    divan::main();
}

fn airframe() -> Airframe {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/airframes/iris-x.toml");
    Airframe::load(&path).expect("fixtures/airframes/iris-x.toml loads")
}

/// A vehicle in forward flight at 10 m, tilted and turning, in a gusty wind: every term of the model active.
fn flying() -> (Vehicle, [f64; 4]) {
    let airframe = airframe();
    let hover = airframe.hover_command(STANDARD_GRAVITY_M_S2);
    let hover_speed = airframe.hover_speed_rad_s(STANDARD_GRAVITY_M_S2);
    let mut vehicle = Vehicle::new(airframe, Environment::default(), 1);
    vehicle.set_wind(WindConfig {
        mean_ned_m_s: Vector3::new(2.0, -1.0, 0.0),
        gust_sigma_m_s: 0.5,
        ..WindConfig::CALM
    });
    vehicle.set_state(RigidBodyState {
        pos_ned_m: Vector3::new(0.0, 0.0, -10.0),
        vel_ned_m_s: Vector3::new(3.0, 0.5, -0.2),
        att_frd_to_ned: UnitQuaternion::from_euler_angles(0.05, -0.1, 0.3),
        rate_frd_rad_s: Vector3::new(0.1, -0.05, 0.2),
        rotor_speed_rad_s: [hover_speed; 4],
    });
    (vehicle, [hover + 0.01, hover - 0.01, hover + 0.005, hover - 0.005])
}

/// One 1 ms RK4 step, flying.
#[divan::bench]
fn rk4_step_flying(bencher: divan::Bencher) {
    let (mut vehicle, commands) = flying();
    bencher.bench_local(|| vehicle.step(black_box(0.001), black_box(&commands)));
}

/// One 1 ms RK4 step, resting on the ground with idling rotors (contact model active).
#[divan::bench]
fn rk4_step_on_ground(bencher: divan::Bencher) {
    let mut vehicle = Vehicle::new(airframe(), Environment::default(), 1);
    let commands = [0.05; 4];
    bencher.bench_local(|| vehicle.step(black_box(0.001), black_box(&commands)));
}

/// One 4 ms IMU period at 250 Hz: four 1 ms RK4 substeps, flying.
#[divan::bench]
fn imu_period_250hz_flying(bencher: divan::Bencher) {
    let (mut vehicle, commands) = flying();
    bencher.bench_local(|| vehicle.advance(black_box(0.004), black_box(&commands), 0.001));
}
