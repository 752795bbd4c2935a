//! # benchmarks
//!
//! The bench measured against its peers and its physical limits; BENCHMARKS.md at the repository root has
//! the figures and `scripts/bench.sh` regenerates them. Nothing here is a test: no timing is asserted.
//!
//! - `benches/physics.rs`, `benches/codec.rs`: divan micro-benchmarks (one RK4 step of the full model, the
//!   HIL_SENSOR codec).
//! - The `hil-bench-loops` binary (`src/main.rs`): the end-to-end loop modes — raw ping-pong floor,
//!   lockstep over UDP/TCP with the reference or the [`echo`] firmware, the in-process link, real time,
//!   serial budget, recording cost, peak memory. Each prints one JSON object per result on stdout.
//!
//! Library modules (shared by the binary and the benches):
//! - [`frames`]: typical samples and frames (what one lockstep cycle carries).
//! - [`stats`]: medians, percentiles and spreads.
//! - [`procfs`]: CPU time and peak RSS of a process from `/proc`.
//! - [`spawn`]: child processes pinned with `taskset` (`gcs_cli::process` owns them).
//! - [`pingpong`]: the raw socket ping-pong floor.
//! - [`echo`]: the minimal echo firmware (answers every HIL_SENSOR at once; records arrival intervals).
//! - [`gcs`]: the loop runs' ground station, `gcs_cli`'s session and flight behind a thin adapter (arm,
//!   take off, watch simulated time).
//! - [`inprocess`]: server, reference firmware and ground station in one process over `Link::pair()`.
//! - [`px4`]: PX4 SITL in lockstep against hil-server and against jMAVSim: real-time factor from PX4's clock,
//!   CPU per simulated second.
//! - [`compression`]: a recording's chunks compressed again in one call each — what any recorder of
//!   those bytes would pay for the compression alone.

pub mod compression;
pub mod echo;
pub mod frames;
pub mod gcs;
pub mod inprocess;
pub mod pingpong;
pub mod procfs;
pub mod px4;
pub mod spawn;
pub mod stats;
