//! Physics micro-benchmarks: one RK4 step of the full model (four first-order rotors, thrust and drag ∝ ω²,
//! blade flapping, rotor and frame drag, gyroscopic moment, ground contact), flying and on the ground, and
//! one 250 Hz IMU period in the server's substeps (`hil_server::PHYSICS_MAX_STEP_S`: one 4 ms step,
//! what the server runs per lockstep cycle).

use std::hint::black_box;
use std::path::Path;

use benchmarks::frames;
use vehicle_model::{Airframe, Environment, Vehicle};

fn main() {
    divan::main();
}

fn airframe() -> Airframe {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/airframes/iris-x.toml");
    Airframe::load(&path).expect("fixtures/airframes/iris-x.toml loads")
}

/// One 1 ms RK4 step, flying.
#[divan::bench]
fn rk4_step_flying(bencher: divan::Bencher) {
    let (mut vehicle, commands) = frames::flying_vehicle(airframe());
    bencher.bench_local(|| vehicle.step(black_box(0.001), black_box(&commands)));
}

/// One 1 ms RK4 step, resting on the ground with idling rotors (contact model active).
#[divan::bench]
fn rk4_step_on_ground(bencher: divan::Bencher) {
    let mut vehicle = Vehicle::new(airframe(), Environment::default(), 1);
    let commands = [0.05; 4];
    bencher.bench_local(|| vehicle.step(black_box(0.001), black_box(&commands)));
}

/// One 4 ms IMU period at 250 Hz in the server's substeps, flying.
#[divan::bench]
fn imu_period_250hz_flying(bencher: divan::Bencher) {
    let (mut vehicle, commands) = frames::flying_vehicle(airframe());
    bencher.bench_local(|| {
        vehicle.advance(
            black_box(0.004),
            black_box(&commands),
            hil_server::PHYSICS_MAX_STEP_S,
        )
    });
}
