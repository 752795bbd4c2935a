//! # gcs-cli
//!
//! The bench's ground station, binary `hil-gcs`: a live monitor, the paper's HIL perturbation checks, its
//! flight experiments, and the one-command bench that starts the simulator and the firmware and writes the
//! report. It speaks standard MAVLink to the autopilot (component 1) plus the simulator's documented
//! sim-control commands (component 51), so it works the same against the reference firmware and PX4, and it
//! measures every duration in **simulated** time (the simulator may run many times faster than real time).
//!
//! Layout (`src/main.rs` is only the command line; everything else is this library). The modules are
//! private; what the binary, the end-to-end tests and the benchmarks use is re-exported here.
//! - `session`: one MAVLink connection — telemetry folded in the background, commands with their ACKs,
//!   waiting in simulated time, the "no heartbeat" diagnosis.
//! - `telemetry`: what has been received, latest values and time series (`History`), pure.
//! - `mode`: the flight modes it asks for, the bench's as PX4 modes (from `protocol::px4_mode`).
//! - `flight`: arm, take off, modes, setpoints, back over the mark.
//! - `judge`: the expected response to each perturbation from the airframe's geometry, and verdicts.
//! - `checks`: the perturbation checks (attitude, altitude, position) flown and judged.
//! - `analysis`: the experiments' errors from truth, max and RMS against the paper's bounds, the figures'
//!   data.
//! - `experiments`: the experiments flown (hover, track, attitude, altitude).
//! - `companion`: the off-board vision computer a ground station plays for a firmware without a camera of
//!   its own (PX4): the mark from the simulator's sightings, in the autopilot's frame.
//! - `run`: a plan of checks and experiments run into a [`Summary`].
//! - `report`: `summary.json`, `summary.md` and the terminal tables.
//! - `plot`: PNG and SVG figures with the embedded font.
//! - `ports`: free loopback ports for child processes, from below the kernel's ephemeral range.
//! - `progress`: progress bars that follow simulated time.
//! - `monitor`: the live 80×24 terminal view.
//! - `process`: child processes owned by PID (log files, signals, stop on drop) and the workspace's
//!   binaries next to the running one; the bench, the end-to-end tests and the benchmarks start theirs so.
//! - `bench`: the whole bench run with its child processes (`hil-server`, `hil-firmware`).
//! - `inprocess`: server, reference firmware and ground station in one process, on a simulated clock.
//! - `sweep`: Monte Carlo sweeps of seeds and variations on every core, sharded for Slurm and
//!   Kubernetes, merged, with their reports.

mod analysis;
mod bench;
mod checks;
mod companion;
mod experiments;
mod flight;
mod inprocess;
mod judge;
mod mode;
mod monitor;
mod plot;
mod ports;
mod process;
mod progress;
mod px4;
mod report;
mod run;
mod session;
mod sweep;
mod telemetry;

#[cfg(test)]
mod testing;

pub use bench::{BenchOptions, run_bench};
pub use checks::CheckKind;
pub use experiments::ExperimentKind;
pub use flight::{Flight, TAKEOFF_HEIGHT_M};
pub use inprocess::{Loop, Stopped, Tapped, UnderTest};
pub use monitor::run_monitor;
pub use ports::{free_tcp_port, free_udp_port};
pub use process::{ChildProcess, Signal, sibling_binary};
pub use px4::{PX4_SITL_BIN_ENV, Ports, Px4Build, Px4Instance, free_px4_instance};
pub use report::Summary;
pub use run::{DEFAULT_AIRFRAME, Plan, connect_and_run};
pub use session::{GCS_SYSTEM_ID, Session};
pub use sweep::{Shard, SweepOptions, describe_run, merge_shards, replay_run, sweep};
pub use telemetry::Telemetry;
