//! Server, reference firmware and ground station in one process, joined by `Link::pair()` (the same frames
//! over channels, no socket; `gcs_cli::inprocess`, which the sweep flies with), measured on the wall clock. One flight is the bench's opening
//! — arm, take off, hover over the mark — until a simulated duration has passed, lockstep at `--speed max`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use firmware::{Firmware, FirmwareConfig};
use gcs_cli::{Loop, Stopped, UnderTest};
use hil_server::Faults;
use hil_server::{Config, Speed};
use serde::Serialize;
use vehicle_model::Airframe;
use vehicle_model::control::Gains;

use crate::gcs::Gcs;

/// Which tokio runtime carries the flight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Runtime {
    /// One thread for server, firmware and links (plus the server's alarm thread).
    Current,
    /// tokio's multi-threaded runtime, one worker per core.
    Multi,
}

/// One in-process flight.
#[derive(Debug, Clone)]
pub struct FlightOptions {
    /// The simulated airframe (also the firmware's).
    pub airframe: Airframe,
    /// IMU rate, Hz.
    pub imu_hz: u32,
    /// Seed of the simulation.
    pub seed: u64,
    /// Simulated duration of the flight, s.
    pub sim_s: f64,
    /// Record to this MCAP file.
    pub record: Option<PathBuf>,
    /// The runtime.
    pub runtime: Runtime,
    /// Count the bytes of every message on the firmware link (a relay between the two pairs).
    pub tap: bool,
}

pub use gcs_cli::Tapped;

/// What a flight measured.
#[derive(Debug, Clone, Serialize)]
pub struct FlightResult {
    /// Seed.
    pub seed: u64,
    /// Simulated time of the whole run (server summary), s.
    pub sim_s: f64,
    /// Wall time of the whole run, s.
    pub wall_s: f64,
    /// sim_s / wall_s: the real-time factor of the whole flight, arming included.
    pub rtf: f64,
    /// Real-time factor while hovering (from take-off done to the end).
    pub hover_rtf: f64,
    /// IMU periods simulated.
    pub cycles: u64,
    /// Server faults (must be 0 for a valid figure).
    pub faults: u64,
    /// The faults by kind.
    pub fault_detail: Faults,
    /// True altitude at the end, m.
    pub altitude_m: f64,
    /// Recording size, bytes, when recorded.
    pub record_bytes: Option<u64>,
    /// Records the recorder dropped (it fell behind the loop), when recorded.
    pub record_dropped: Option<u64>,
    /// Tapped flights: bytes per message, server → firmware.
    pub to_firmware: Option<Tapped>,
    /// Tapped flights: bytes per message, firmware → server.
    pub from_firmware: Option<Tapped>,
}

/// Flies once and reports.
pub fn fly(options: &FlightOptions) -> Result<FlightResult> {
    let runtime = match options.runtime {
        Runtime::Current => tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?,
        Runtime::Multi => tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()?,
    };
    runtime.block_on(flight(options))
}

async fn flight(options: &FlightOptions) -> Result<FlightResult> {
    let mut config = Config::new(options.airframe.clone());
    config.speed = Speed::Max;
    config.imu_rate_hz = options.imu_hz;
    config.seed = options.seed;
    config.record = options.record.clone();
    let firmware = Firmware::new(
        &options.airframe,
        &Gains::default(),
        &FirmwareConfig::default(),
    );

    let mut flying = Loop::start(
        config,
        UnderTest::Reference(Box::new(firmware)),
        options.tap,
    );
    let gcs = Gcs::over_link(
        flying
            .gcs
            .take()
            .context("the loop's ground-station link")?,
    );
    let end_usec = (options.sim_s * 1e6) as u64;
    let flown = async {
        gcs.arm_and_take_off(Duration::from_secs(60)).await?;
        let sim0 = gcs.sim_usec().context("no simulated time")?;
        let wall0 = std::time::Instant::now();
        if !gcs.wait_sim(end_usec, Duration::from_secs(600)).await {
            bail!("the flight did not reach {end_usec} µs of simulated time");
        }
        let sim1 = gcs.sim_usec().context("no simulated time")?;
        let wall_us = wall0.elapsed().as_secs_f64() * 1e6;
        Ok(((sim1 - sim0) as f64 / wall_us.max(1.0), gcs.altitude_m()))
    }
    .await;
    let Stopped {
        server: summary,
        tapped,
    } = flying.stop().await?;
    let (hover_rtf, altitude_m) = flown?;
    let (to_firmware, from_firmware) = tapped.unzip();
    Ok(FlightResult {
        seed: options.seed,
        sim_s: summary.sim_time_s,
        wall_s: summary.wall_time_s,
        rtf: summary.sim_time_s / summary.wall_time_s,
        hover_rtf,
        cycles: summary.cycles,
        faults: summary.faults.total(),
        fault_detail: summary.faults,
        altitude_m,
        record_bytes: summary.record.as_ref().map(|r| r.bytes),
        record_dropped: summary.record.as_ref().map(|r| r.dropped),
        to_firmware,
        from_firmware,
    })
}

/// Measured wall time of `flights` run `parallel` at a time (each on its own current-thread runtime): the
/// aggregate simulated seconds per wall second of a seed sweep.
pub fn sweep(
    template: &FlightOptions,
    seeds: &[u64],
    parallel: usize,
) -> Result<(Vec<FlightResult>, f64)> {
    let start = Instant::now();
    let mut results = Vec::new();
    for chunk in seeds.chunks(parallel.max(1)) {
        let handles: Vec<_> = chunk
            .iter()
            .map(|&seed| {
                let options = FlightOptions {
                    seed,
                    ..template.clone()
                };
                std::thread::spawn(move || fly(&options))
            })
            .collect();
        for handle in handles {
            results.push(
                handle
                    .join()
                    .map_err(|_| anyhow::anyhow!("a sweep flight panicked"))??,
            );
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let sim: f64 = results.iter().map(|r| r.sim_s).sum();
    Ok((results, sim / wall))
}
