//! PX4 SITL in lockstep against the bench's simulator and against jMAVSim, the simulator a PX4 user would
//! otherwise run: the real-time factor read off PX4's own clock (ATTITUDE `time_boot_ms` on its API link,
//! which in lockstep is the simulated time) over a wall-clock window, and the CPU time each simulator and PX4
//! spend per simulated second (`/proc/<pid>/stat`). PX4 runs disarmed on the ground after its boot, with every
//! module of its `none_iris` airframe running.

use std::net::{Ipv4Addr, UdpSocket};
use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use gcs_cli::{ChildProcess, Px4Build, free_px4_instance};
use mavlink::dialects::common::MavMessage;
use protocol::frame::FrameParser;
use protocol::stats::LinkStats;
use serde::Serialize;

use crate::procfs::cpu_time_s;

/// PX4's simulated seconds after which the window starts (its start-up script and estimator settled).
const SETTLE_SIM_S: f64 = 10.0;
/// Wall-clock limit for PX4 to boot and reach [`SETTLE_SIM_S`].
const BOOT_LIMIT: Duration = Duration::from_secs(120);

/// Which simulator PX4 runs against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Simulator {
    /// `hil-server --firmware tcpin:… --speed X` (or `max`).
    HilServer,
    /// jMAVSim headless in lockstep (`run-jmavsim -tcp … -r 250 -lockstep -no-gui`).
    Jmavsim,
}

/// One measured run.
#[derive(Debug, Clone, Serialize)]
pub struct Px4Run {
    /// The simulator.
    pub simulator: Simulator,
    /// `PX4_SIM_SPEED_FACTOR` given to PX4 (and to jMAVSim).
    pub speed_factor: f64,
    /// The simulator's own pace: the factor, or `max` (hil-server only).
    pub simulator_speed: String,
    /// Simulated seconds per wall second over the window.
    pub rtf: f64,
    /// The simulator's CPU seconds per simulated second.
    pub simulator_cpu_per_sim_s: f64,
    /// PX4's CPU seconds per simulated second.
    pub px4_cpu_per_sim_s: f64,
    /// The simulator's share of one core over the window, %.
    pub simulator_core_percent: f64,
    /// Wall seconds measured.
    pub window_s: f64,
}

/// What a run needs.
pub struct Px4Bench<'a> {
    /// The PX4 SITL build.
    pub build: &'a Px4Build,
    /// `hil-server`.
    pub hil_server: &'a Path,
    /// jMAVSim's `run-jmavsim`.
    pub jmavsim: &'a Path,
    /// Where the logs and PX4's working directory go.
    pub out: &'a Path,
}

impl Px4Bench<'_> {
    /// Runs PX4 at `speed_factor` against `simulator` (hil-server at the same factor, or at `max` when
    /// `simulator_max`) and measures it over `window_s` wall seconds.
    pub fn measure(
        &self,
        simulator: Simulator,
        speed_factor: f64,
        simulator_max: bool,
        window_s: f64,
    ) -> Result<Px4Run> {
        let ports = free_px4_instance(1)?;
        let tag = format!("{simulator:?}-{speed_factor}-{}", ports.instance);
        let log = |what: &str| self.out.join(format!("px4-{tag}-{what}.log"));
        let simulator_speed = if simulator_max {
            "max".to_string()
        } else {
            speed_factor.to_string()
        };
        let mut command = match simulator {
            Simulator::HilServer => {
                // Its ground-station output to a port nobody reads, as jMAVSim's goes nowhere.
                let gcs = gcs_cli::free_udp_port()?;
                let mut c = Command::new(self.hil_server);
                c.args([
                    "--firmware",
                    &format!("tcpin:127.0.0.1:{}", ports.simulator()),
                    "--gcs",
                    &format!("udpout:127.0.0.1:{gcs}"),
                    "--speed",
                    &simulator_speed,
                ]);
                c
            }
            Simulator::Jmavsim => {
                let mut c = Command::new(self.jmavsim);
                c.args([
                    "-tcp",
                    &format!("127.0.0.1:{}", ports.simulator()),
                    "-r",
                    "250",
                    "-lockstep",
                    "-no-gui",
                ]);
                c.env("PX4_SIM_SPEED_FACTOR", speed_factor.to_string());
                c
            }
        };
        command.env("NO_COLOR", "1");
        let sim = ChildProcess::spawn("simulator", command, &log("sim"), &log("sim"))?;
        // jMAVSim takes a few seconds to listen; PX4 retries its connection until it does.
        let api = UdpSocket::bind((Ipv4Addr::LOCALHOST, ports.api()))
            .with_context(|| format!("binding PX4's API port {}", ports.api()))?;
        api.set_read_timeout(Some(Duration::from_millis(200)))?;
        let workdir = self.out.join(format!("px4-{tag}"));
        let _ = std::fs::remove_dir_all(&workdir);
        let mut instance = self.build.start(ports, &workdir, speed_factor, None)?;
        let mut clock = Px4Clock::new(api);
        let booted = Instant::now();
        while clock.sim_s().is_none_or(|t| t < SETTLE_SIM_S) {
            clock.read()?;
            if booted.elapsed() > BOOT_LIMIT {
                bail!(
                    "PX4 did not reach {SETTLE_SIM_S} s of its time within {BOOT_LIMIT:?} against {simulator:?} \
                     (logs in {})",
                    self.out.display()
                );
            }
        }
        let cpu = |pid: u32| cpu_time_s(pid).unwrap_or(f64::NAN);
        let (sim_pid, px4_pid) = (sim.pid(), instance.process().pid());
        let start = (
            Instant::now(),
            clock.sim_s().unwrap_or(0.0),
            cpu(sim_pid),
            cpu(px4_pid),
        );
        while start.0.elapsed().as_secs_f64() < window_s {
            clock.read()?;
        }
        let end = (
            Instant::now(),
            clock.sim_s().unwrap_or(0.0),
            cpu(sim_pid),
            cpu(px4_pid),
        );
        let wall = end.0.duration_since(start.0).as_secs_f64();
        let simulated = end.1 - start.1;
        instance.stop()?;
        drop(sim);
        Ok(Px4Run {
            simulator,
            speed_factor,
            simulator_speed,
            rtf: simulated / wall,
            simulator_cpu_per_sim_s: (end.2 - start.2) / simulated,
            px4_cpu_per_sim_s: (end.3 - start.3) / simulated,
            simulator_core_percent: 100.0 * (end.2 - start.2) / wall,
            window_s: wall,
        })
    }
}

/// PX4's clock as its API link shows it.
struct Px4Clock {
    socket: UdpSocket,
    parser: FrameParser,
    boot_ms: Option<u32>,
}

impl Px4Clock {
    fn new(socket: UdpSocket) -> Px4Clock {
        Px4Clock {
            socket,
            parser: FrameParser::datagrams(Arc::new(LinkStats::default())),
            boot_ms: None,
        }
    }

    /// PX4's latest time, simulated s.
    fn sim_s(&self) -> Option<f64> {
        self.boot_ms.map(|ms| f64::from(ms) / 1000.0)
    }

    /// Reads what came (a fifth of a second at most).
    fn read(&mut self) -> Result<()> {
        let mut buf = [0_u8; 2048];
        let n = match self.socket.recv(&mut buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return Ok(());
            }
            Err(e) => return Err(e).context("reading PX4's API link"),
        };
        let mut frames = Vec::new();
        self.parser.push(&buf[..n], &mut frames);
        for frame in frames {
            if let Some(MavMessage::ATTITUDE(attitude)) = frame.message {
                self.boot_ms = Some(attitude.time_boot_ms);
            }
        }
        Ok(())
    }
}
