//! `hil-bench-loops`: the end-to-end loop modes of the benchmarks (see BENCHMARKS.md). Every measuring
//! subcommand prints one JSON object on stdout; progress and child logs go to stderr and `--out`.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use benchmarks::echo::{self, EchoOptions};
use benchmarks::gcs::Gcs;
use benchmarks::inprocess::{self, FlightOptions, Runtime};
use benchmarks::pingpong::{self, SocketKind};
use benchmarks::spawn::{self, Cores};
use benchmarks::stats::Spread;
use benchmarks::{frames, procfs};
use clap::{Parser, Subcommand, ValueEnum};
use gcs_cli::{ChildProcess, sibling_binary};
use hil_server::LinkBudget;
use hil_server::{Config, ServerSummary};
use serde::Serialize;
use serde_json::{Value, json};
use vehicle_model::Airframe;
use vehicle_model::environment::STANDARD_GRAVITY_M_S2;

/// End-to-end loop benchmarks of the HIL bench.
#[derive(Debug, Parser)]
#[command(name = "hil-bench-loops", version, about)]
struct Cli {
    /// Airframe of the simulated vehicle and the reference firmware.
    #[arg(long, global = true, default_value = "fixtures/airframes/iris-x.toml")]
    airframe: PathBuf,
    /// Directory for child logs, summaries and recordings.
    #[arg(long, global = true, default_value = "target/bench/logs")]
    out: PathBuf,
    /// What to measure.
    #[command(subcommand)]
    command: Command,
}

/// Where the two ends of a loop run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
enum Placement {
    /// Both ends pinned to core 0.
    Same,
    /// Simulator side on core 0, firmware side on core 1.
    Cross,
}

impl Placement {
    fn cores(self) -> (Cores, Cores) {
        match self {
            Placement::Same => (Cores(Some("0".into())), Cores(Some("0".into()))),
            Placement::Cross => (Cores(Some("0".into())), Cores(Some("1".into()))),
        }
    }
}

/// Which firmware answers the simulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
enum FirmwareKind {
    /// `hil-firmware`, the bench's reference flight stack, flying (armed, taken off).
    Reference,
    /// The minimal echo firmware (answers every HIL_SENSOR at once).
    Echo,
}

/// A hot path for profiling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum HotPath {
    /// HIL_SENSOR encode + decode (benches/codec.rs `hil_sensor_round_trip`).
    Codec,
    /// One 1 ms RK4 step, flying (benches/physics.rs `rk4_step_flying`).
    Physics,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Raw ping-pong floor: round trips per second of a HIL_SENSOR-sized request and an answer of
    /// HIL_ACTUATOR_CONTROLS' size.
    Floor {
        /// Socket kind.
        #[arg(long, value_enum)]
        socket: SocketKind,
        /// Core placement.
        #[arg(long, value_enum)]
        placement: Placement,
        /// Measured seconds per repeat.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Repeats.
        #[arg(long, default_value_t = 3)]
        repeats: usize,
    },
    /// Lockstep cycles per second with a firmware over a loopback socket (`--speed max`).
    Lockstep {
        /// Socket kind.
        #[arg(long, value_enum)]
        socket: SocketKind,
        /// Firmware.
        #[arg(long, value_enum)]
        firmware: FirmwareKind,
        /// Core placement.
        #[arg(long, value_enum)]
        placement: Placement,
        /// Measured wall seconds per repeat.
        #[arg(long, default_value_t = 4.0)]
        seconds: f64,
        /// Repeats.
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// IMU rate, Hz.
        #[arg(long, default_value_t = 250)]
        imu_hz: u32,
        /// Record every run to MCAP.
        #[arg(long)]
        record: bool,
    },
    /// Loop throughput with and without MCAP recording, alternating runs (reference firmware, UDP; and in
    /// process), and the first in-process recording's chunks compressed again in one call each.
    Recording {
        /// Core placement.
        #[arg(long, value_enum, default_value = "cross")]
        placement: Placement,
        /// Measured wall seconds per run.
        #[arg(long, default_value_t = 4.0)]
        seconds: f64,
        /// Pairs of runs (without, with).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Simulated seconds of each in-process flight.
        #[arg(long, default_value_t = 120.0)]
        sim_seconds: f64,
    },
    /// In-process link: server, reference firmware and ground station in one process over `Link::pair()`.
    Inprocess {
        /// Simulated seconds per flight.
        #[arg(long, default_value_t = 120.0)]
        sim_seconds: f64,
        /// Seeds flown one after the other (0..N).
        #[arg(long, default_value_t = 5)]
        seeds: u64,
        /// Runtime of the single flights.
        #[arg(long, value_enum, default_value = "current")]
        runtime: Runtime,
        /// IMU rate, Hz.
        #[arg(long, default_value_t = 250)]
        imu_hz: u32,
        /// Also sweep the seeds this many at a time (each on its own thread) for the aggregate rate.
        #[arg(long, default_value_t = 2)]
        parallel: usize,
        /// Record each single flight to MCAP in `--out` (for profiling the recorder).
        #[arg(long)]
        record: bool,
    },
    /// Real time: send-interval jitter at the firmware end, the server's own lateness statistics and its CPU.
    Realtime {
        /// IMU rate, Hz.
        #[arg(long, default_value_t = 250)]
        imu_hz: u32,
        /// Measured seconds.
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
        /// Core placement.
        #[arg(long, value_enum, default_value = "cross")]
        placement: Placement,
    },
    /// PX4 SITL in lockstep against hil-server and against jMAVSim (the simulator a PX4 user would
    /// otherwise run) at each speed factor: real-time factor from PX4's own clock, each simulator's CPU per
    /// simulated second. Needs PX4_SITL_BIN and jMAVSim's run-jmavsim.
    Px4 {
        /// PX4_SIM_SPEED_FACTOR values to run at (jMAVSim and hil-server at the same factor, and hil-server
        /// also at `--speed max`).
        #[arg(long, value_delimiter = ',', default_value = "1,10,20,50")]
        factors: Vec<f64>,
        /// Measured wall seconds per run.
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// jMAVSim's `run-jmavsim` script.
        #[arg(long, value_name = "FILE")]
        jmavsim: PathBuf,
    },
    /// Serial budget of each message set against a line, and the bytes a flight actually sends.
    Budget {
        /// Line speed, baud.
        #[arg(long, default_value_t = 921_600)]
        baud: u32,
        /// Simulated seconds of the measured (tapped, in-process) flight.
        #[arg(long, default_value_t = 60.0)]
        sim_seconds: f64,
    },
    /// Wall time from SIGINT to the server's exit: at `--speed max` flying the reference firmware (UDP), and
    /// at the largest accepted speed in a freewheel nobody answers (more steps than the machine can take).
    Shutdown {
        /// Runs of each.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// A lockstep flight at `--speed 5` (reference firmware, UDP) with a `tcpin` ground-station link that
    /// `stuck` clients connect to and never read, against runs with nobody connected: the loop's pace, the
    /// server's send lateness, answer timeouts and the clients dropped.
    SlowGcs {
        /// Clients that never read.
        #[arg(long, default_value_t = 5)]
        stuck: usize,
        /// Measured wall seconds per run.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Pairs of runs (none stuck, `stuck` stuck).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
    },
    /// Peak RSS (VmHWM) of server and firmware over a bench-like flight (UDP, recording, like the bench).
    Memory {
        /// Simulated seconds of the flight.
        #[arg(long, default_value_t = 600.0)]
        sim_seconds: f64,
    },
    /// A hot path repeated `iterations` times with nothing else around it, for `valgrind --tool=callgrind`
    /// or `perf record` (prints the iterations per second, unpinned).
    Hot {
        /// Which path.
        #[arg(long, value_enum)]
        path: HotPath,
        /// Repetitions.
        #[arg(long, default_value_t = 100_000)]
        iterations: u64,
    },
    /// (internal) The answering side of the floor.
    Pong {
        /// Socket kind.
        #[arg(long, value_enum)]
        socket: SocketKind,
    },
    /// (internal) The requesting side of the floor.
    Ping {
        /// Socket kind.
        #[arg(long, value_enum)]
        socket: SocketKind,
        /// The pong's port.
        #[arg(long)]
        port: u16,
        /// Measured seconds.
        #[arg(long)]
        seconds: f64,
    },
    /// (internal) The minimal echo firmware.
    EchoFirmware {
        /// Socket kind.
        #[arg(long, value_enum)]
        socket: SocketKind,
        /// The server's firmware port.
        #[arg(long)]
        port: u16,
        /// Motor command of every output, 0..1.
        #[arg(long, default_value_t = 0.0)]
        command: f64,
        /// Probe: record HIL_SENSOR arrivals for this long, then print their interval statistics.
        #[arg(long)]
        probe_seconds: Option<f64>,
        /// Nominal IMU period for the probe, µs.
        #[arg(long, default_value_t = 4000.0)]
        period_us: f64,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    std::fs::create_dir_all(&cli.out).with_context(|| format!("creating {}", cli.out.display()))?;
    let ctx = Ctx {
        airframe: std::path::absolute(&cli.airframe)?,
        out: std::path::absolute(&cli.out)?,
    };
    let result = match cli.command {
        Command::Floor {
            socket,
            placement,
            seconds,
            repeats,
        } => floor(&ctx, socket, placement, seconds, repeats)?,
        Command::Lockstep {
            socket,
            firmware,
            placement,
            seconds,
            repeats,
            imu_hz,
            record,
        } => {
            let run = LoopRun {
                socket,
                firmware,
                placement,
                seconds,
                imu_hz,
                record,
            };
            let mut samples = Vec::new();
            let mut failures = Vec::new();
            for i in 0..repeats {
                match ctx.lockstep_once(&run, i) {
                    Ok(sample) => samples.push(sample),
                    Err(e) => {
                        eprintln!("{e:#}");
                        failures.push(format!("{e:#}"));
                    }
                }
            }
            if samples.is_empty() {
                bail!("every repeat failed:\n{}", failures.join("\n"));
            }
            let mut summary = loop_summary(&run, &samples);
            summary["failures"] = json!(failures);
            summary
        }
        Command::Recording {
            placement,
            seconds,
            repeats,
            sim_seconds,
        } => recording(&ctx, placement, seconds, repeats, sim_seconds)?,
        Command::Inprocess {
            sim_seconds,
            seeds,
            runtime,
            imu_hz,
            parallel,
            record,
        } => in_process(&ctx, sim_seconds, seeds, runtime, imu_hz, parallel, record)?,
        Command::Realtime {
            imu_hz,
            seconds,
            placement,
        } => ctx.realtime(imu_hz, seconds, placement)?,
        Command::Px4 {
            factors,
            seconds,
            jmavsim,
        } => px4_vs_jmavsim(&ctx, &factors, seconds, &jmavsim)?,
        Command::Budget { baud, sim_seconds } => budget(&ctx, baud, sim_seconds)?,
        Command::Memory { sim_seconds } => ctx.memory(sim_seconds)?,
        Command::Shutdown { repeats } => ctx.shutdown(repeats)?,
        Command::SlowGcs {
            stuck,
            seconds,
            repeats,
        } => ctx.slow_gcs(stuck, seconds, repeats)?,
        Command::Hot { path, iterations } => hot(&ctx, path, iterations)?,
        Command::Pong { socket } => {
            pingpong::pong(socket, |port| println!("{port}"))?;
            return Ok(());
        }
        Command::Ping {
            socket,
            port,
            seconds,
        } => serde_json::to_value(pingpong::ping(
            socket,
            port,
            Duration::from_millis(300),
            Duration::from_secs_f64(seconds),
        )?)?,
        Command::EchoFirmware {
            socket,
            port,
            command,
            probe_seconds,
            period_us,
        } => {
            let options = EchoOptions {
                kind: socket,
                port,
                commands: [command; 4],
                probe: probe_seconds.map(Duration::from_secs_f64),
                period_us,
            };
            echo::run(&options, |probe| {
                if let Ok(text) = serde_json::to_string(&probe) {
                    println!("{text}");
                }
            })?;
            return Ok(());
        }
    };
    println!("{}", serde_json::to_string(&result)?);
    Ok(())
}

/// Paths every run needs.
struct Ctx {
    airframe: PathBuf,
    out: PathBuf,
}

/// One loop configuration.
#[derive(Debug, Clone, Serialize)]
struct LoopRun {
    socket: SocketKind,
    firmware: FirmwareKind,
    placement: Placement,
    seconds: f64,
    imu_hz: u32,
    record: bool,
}

/// What one loop run measured.
#[derive(Debug, Clone, Serialize)]
struct LoopSample {
    rtf: f64,
    cycles_per_s: f64,
    server_cpu_percent: f64,
    firmware_cpu_percent: f64,
    server_peak_rss_mib: f64,
    firmware_peak_rss_mib: f64,
    altitude_m: f64,
    load: [f64; 3],
    record_bytes: Option<u64>,
}

/// How long the server gets to exit after SIGTERM (it prints its summary and finishes its recording).
const SERVER_STOP_GRACE: Duration = Duration::from_secs(10);
/// How long a firmware (reference or echo) gets to exit after SIGTERM.
const FIRMWARE_STOP_GRACE: Duration = Duration::from_secs(5);

/// The first whole line written to `path`, waiting up to `timeout` for it.
fn first_line(path: &Path, timeout: Duration) -> Result<String> {
    let deadline = Instant::now() + timeout;
    loop {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        if let Some((line, _)) = text.split_once('\n') {
            return Ok(line.to_string());
        }
        if Instant::now() > deadline {
            bail!("nothing in {} after {timeout:?}", path.display());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The server and firmware processes of a run.
struct Processes {
    server: ChildProcess,
    firmware: ChildProcess,
}

impl Processes {
    /// Stops both (server first, so that it writes its summary) and returns the server's summary as it
    /// printed it, for error messages.
    fn stop(mut self) -> Result<String> {
        self.server.stop()?;
        self.firmware.stop()?;
        Ok(std::fs::read_to_string(self.server.stdout_log()).unwrap_or_default())
    }
}

/// `--summary-json PATH` for `hil-server`, with PATH next to its printed summary `stdout`.
fn summary_json_args(stdout: &Path) -> [String; 2] {
    [
        "--summary-json".into(),
        stdout.with_extension("json").display().to_string(),
    ]
}

/// The exit summary a server started with [`summary_json_args`] wrote next to its printed one.
fn read_summary(stdout: &Path) -> Result<ServerSummary> {
    let path = stdout.with_extension("json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("reading the server's summary {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("reading the server's summary {}", path.display()))
}

/// A current-thread tokio runtime for the ground station of a cross-process run.
fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?)
}

fn hover_command(airframe: &Path) -> Result<f64> {
    Ok(Airframe::load(airframe)?.hover_command(STANDARD_GRAVITY_M_S2))
}

impl Ctx {
    fn bin(name: &str) -> Result<PathBuf> {
        sibling_binary(name)
    }

    /// Starts `hil-server args` pinned to `cores`: its printed summary to `{tag}.server.summary`, its JSON
    /// summary next to that ([`read_summary`]), its log to `{tag}.server.log`.
    fn spawn_server(
        &self,
        tag: &str,
        mut args: Vec<String>,
        cores: &Cores,
    ) -> Result<ChildProcess> {
        let summary = self.out.join(format!("{tag}.server.summary"));
        args.extend(summary_json_args(&summary));
        spawn::spawn(
            &Self::bin("hil-server")?,
            &args,
            cores,
            &summary,
            &self.out.join(format!("{tag}.server.log")),
            SERVER_STOP_GRACE,
        )
    }

    /// Starts `hil-server` and a firmware on `socket`, the ground station listening on `gcs_port`.
    fn start(
        &self,
        tag: &str,
        socket: SocketKind,
        firmware: FirmwareKind,
        placement: Placement,
        server_extra: &[String],
        gcs_port: u16,
    ) -> Result<Processes> {
        let (port, listen, connect) = match socket {
            SocketKind::Udp => {
                let p = gcs_cli::free_udp_port()?;
                (
                    p,
                    format!("udpin:127.0.0.1:{p}"),
                    format!("udpout:127.0.0.1:{p}"),
                )
            }
            SocketKind::Tcp => {
                let p = gcs_cli::free_tcp_port()?;
                (
                    p,
                    format!("tcpin:127.0.0.1:{p}"),
                    format!("tcpout:127.0.0.1:{p}"),
                )
            }
        };
        let (server_cores, firmware_cores) = placement.cores();
        let airframe = self.airframe.display().to_string();
        let mut args = vec![
            "--airframe".into(),
            airframe.clone(),
            "--firmware".into(),
            listen,
            "--gcs".into(),
            format!("udpout:127.0.0.1:{gcs_port}"),
            "--seed".into(),
            "0".into(),
        ];
        args.extend_from_slice(server_extra);
        let server = self.spawn_server(tag, args, &server_cores)?;
        let firmware_out = self.out.join(format!("{tag}.firmware.out"));
        let firmware_log = self.out.join(format!("{tag}.firmware.log"));
        let firmware = match firmware {
            FirmwareKind::Reference => spawn::spawn(
                &Self::bin("hil-firmware")?,
                &[
                    "--airframe".into(),
                    airframe,
                    "--sim".into(),
                    connect,
                    "--gcs".into(),
                    "none".into(),
                ],
                &firmware_cores,
                &firmware_out,
                &firmware_log,
                FIRMWARE_STOP_GRACE,
            )?,
            FirmwareKind::Echo => {
                let mut echo_args = vec![
                    "echo-firmware".into(),
                    "--socket".into(),
                    socket.name().into(),
                    "--port".into(),
                    port.to_string(),
                    "--command".into(),
                    hover_command(&self.airframe)?.to_string(),
                ];
                if let Some(i) = server_extra.iter().position(|a| a == "--imu-hz") {
                    let hz: f64 = server_extra[i + 1].parse()?;
                    echo_args.extend(["--period-us".into(), (1e6 / hz).to_string()]);
                }
                spawn::spawn(
                    &std::env::current_exe()?,
                    &echo_args,
                    &firmware_cores,
                    &firmware_out,
                    &firmware_log,
                    FIRMWARE_STOP_GRACE,
                )?
            }
        };
        Ok(Processes { server, firmware })
    }

    /// [`Ctx::start`] for a bench-like flight: UDP, the reference firmware, server and firmware on
    /// separate cores.
    fn start_reference(
        &self,
        tag: &str,
        server_extra: &[String],
        gcs_port: u16,
    ) -> Result<Processes> {
        self.start(
            tag,
            SocketKind::Udp,
            FirmwareKind::Reference,
            Placement::Cross,
            server_extra,
            gcs_port,
        )
    }

    /// One lockstep run: start, fly (reference) or warm up (echo), measure, stop.
    fn lockstep_once(&self, run: &LoopRun, index: usize) -> Result<LoopSample> {
        runtime()?.block_on(self.lockstep_run(run, index))
    }

    async fn lockstep_run(&self, run: &LoopRun, index: usize) -> Result<LoopSample> {
        let tag = format!(
            "lockstep-{}-{}-{}{}-{index}",
            run.socket.name(),
            firmware_name(run.firmware),
            placement_name(run.placement),
            if run.record { "-record" } else { "" }
        );
        let gcs = Gcs::udp().await?;
        let record = self.out.join(format!("{tag}.mcap"));
        let mut extra = vec![
            "--speed".to_string(),
            "max".into(),
            "--imu-hz".into(),
            run.imu_hz.to_string(),
        ];
        if run.record {
            extra.extend(["--record".into(), record.display().to_string()]);
        }
        let gcs_port = gcs.port().context("the ground station has no port")?;
        let processes = self.start(
            &tag,
            run.socket,
            run.firmware,
            run.placement,
            &extra,
            gcs_port,
        )?;
        let measured = async {
            match run.firmware {
                FirmwareKind::Reference => gcs
                    .arm_and_take_off(Duration::from_secs(60))
                    .await
                    .with_context(|| format!("{tag}: flying the reference firmware"))?,
                FirmwareKind::Echo => {
                    if !gcs.wait_sim(1_000_000, Duration::from_secs(30)).await {
                        bail!("{tag}: the echo loop did not reach 1 s of simulated time");
                    }
                }
            }
            gcs.quiet_truth()
                .await
                .with_context(|| format!("{tag}: setting the truth interval"))?;
            // Settle: 2 s of simulated time in the hover (or echo loop) before measuring.
            let now_usec = gcs.sim_usec().unwrap_or(0);
            gcs.wait_sim(now_usec + 2_000_000, Duration::from_secs(30))
                .await;
            let (server_pid, firmware_pid) = (processes.server.pid(), processes.firmware.pid());
            let cpu0 = (
                procfs::cpu_time_s(server_pid),
                procfs::cpu_time_s(firmware_pid),
            );
            let t0 = Instant::now();
            let rtf = gcs
                .real_time_factor(Duration::from_secs_f64(run.seconds))
                .await?;
            let wall = t0.elapsed().as_secs_f64();
            let cpu1 = (
                procfs::cpu_time_s(server_pid),
                procfs::cpu_time_s(firmware_pid),
            );
            let percent = |a: Option<f64>, b: Option<f64>| match (a, b) {
                (Some(a), Some(b)) => 100.0 * (b - a) / wall,
                _ => f64::NAN,
            };
            Ok(LoopSample {
                rtf,
                cycles_per_s: rtf * f64::from(run.imu_hz),
                server_cpu_percent: percent(cpu0.0, cpu1.0),
                firmware_cpu_percent: percent(cpu0.1, cpu1.1),
                server_peak_rss_mib: procfs::peak_rss_mib(server_pid).unwrap_or(f64::NAN),
                firmware_peak_rss_mib: procfs::peak_rss_mib(firmware_pid).unwrap_or(f64::NAN),
                altitude_m: gcs.altitude_m(),
                load: procfs::load_average().unwrap_or([f64::NAN; 3]),
                record_bytes: None,
            })
        }
        .await;
        let summary = processes.stop()?;
        let mut sample = measured.with_context(|| {
            format!(
                "{tag} (logs in {}); server summary:\n{summary}",
                self.out.display()
            )
        })?;
        if run.record {
            sample.record_bytes = std::fs::metadata(&record).ok().map(|m| m.len());
            let _ = std::fs::remove_file(&record);
        }
        eprintln!(
            "{tag}: {:.0} cycles/s (RTF {:.1}×), server CPU {:.0} %, firmware CPU {:.0} %, altitude {:.2} m",
            sample.cycles_per_s,
            sample.rtf,
            sample.server_cpu_percent,
            sample.firmware_cpu_percent,
            sample.altitude_m
        );
        Ok(sample)
    }

    /// Real time at `imu_hz` with the echo firmware as a probe of the arrival intervals.
    fn realtime(&self, imu_hz: u32, seconds: f64, placement: Placement) -> Result<Value> {
        let tag = format!("realtime-{imu_hz}hz");
        // Someone must listen on the server's ground-station port; nothing flies here, so nobody reads.
        let gcs = std::net::UdpSocket::bind("127.0.0.1:0")?;
        let gcs_port = gcs.local_addr()?.port();
        let port = gcs_cli::free_udp_port()?;
        let (server_cores, firmware_cores) = placement.cores();
        let args = vec![
            "--airframe".into(),
            self.airframe.display().to_string(),
            "--firmware".into(),
            format!("udpin:127.0.0.1:{port}"),
            "--gcs".into(),
            format!("udpout:127.0.0.1:{gcs_port}"),
            "--mode".into(),
            "realtime".into(),
            "--imu-hz".into(),
            imu_hz.to_string(),
        ];
        let mut server = self.spawn_server(&tag, args, &server_cores)?;
        let probe_path = self.out.join(format!("{tag}.probe.json"));
        let mut probe = spawn::spawn(
            &std::env::current_exe()?,
            &[
                "echo-firmware".into(),
                "--socket".into(),
                "udp".into(),
                "--port".into(),
                port.to_string(),
                "--command".into(),
                hover_command(&self.airframe)?.to_string(),
                "--probe-seconds".into(),
                seconds.to_string(),
                "--period-us".into(),
                (1e6 / f64::from(imu_hz)).to_string(),
            ],
            &firmware_cores,
            &probe_path,
            &self.out.join(format!("{tag}.probe.log")),
            FIRMWARE_STOP_GRACE,
        )?;
        // The probe window opens at the first HIL_SENSOR (within a few ms of the start): measure the server's
        // CPU over the same window, from 0.5 s in.
        std::thread::sleep(Duration::from_millis(500));
        let pid = server.pid();
        let cpu0 = procfs::cpu_time_s(pid);
        let t0 = Instant::now();
        let deadline = Instant::now() + Duration::from_secs_f64(seconds + 30.0);
        while std::fs::metadata(&probe_path).map_or(0, |m| m.len()) == 0 {
            if Instant::now() > deadline {
                bail!(
                    "{tag}: the probe never reported (see {})",
                    self.out.display()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let wall = t0.elapsed().as_secs_f64();
        let cpu = procfs::cpu_time_s(pid)
            .zip(cpu0)
            .map_or(f64::NAN, |(b, a)| 100.0 * (b - a) / wall);
        let rss = procfs::peak_rss_mib(pid);
        let load = procfs::load_average();
        server.stop()?;
        probe.stop()?;
        let summary = read_summary(server.stdout_log()).with_context(|| tag.clone())?;
        let probe: Value = serde_json::from_str(std::fs::read_to_string(&probe_path)?.trim())
            .context("parsing the probe's report")?;
        // No paced send measured: no lateness figures (null), as before any send.
        let server_jitter = Some(summary.jitter).filter(|jitter| jitter.samples > 0);
        drop(gcs);
        eprintln!(
            "{tag}: probe {probe}, server lateness {server_jitter:?}, server CPU {cpu:.1} % over {wall:.1} s"
        );
        Ok(json!({
            "figure": "realtime",
            "imu_hz": imu_hz,
            "seconds": seconds,
            "placement": placement,
            "probe": probe,
            "server_lateness_us": server_jitter,
            "clock_slips": summary.faults.clock_slips,
            "server_cpu_percent": cpu,
            "server_peak_rss_mib": rss,
            "load": load,
        }))
    }

    /// A bench-like flight (UDP, recording, reference firmware), peak RSS of both processes.
    fn memory(&self, sim_seconds: f64) -> Result<Value> {
        runtime()?.block_on(self.memory_run(sim_seconds))
    }

    async fn memory_run(&self, sim_seconds: f64) -> Result<Value> {
        let tag = "memory";
        let gcs = Gcs::udp().await?;
        let record = self.out.join("memory.mcap");
        let extra = [
            "--speed".to_string(),
            "max".into(),
            "--record".into(),
            record.display().to_string(),
        ];
        let gcs_port = gcs.port().context("the ground station has no port")?;
        let processes = self.start_reference(tag, &extra, gcs_port)?;
        let measured = async {
            gcs.arm_and_take_off(Duration::from_secs(60)).await?;
            let t0 = Instant::now();
            if !gcs
                .wait_sim((sim_seconds * 1e6) as u64, Duration::from_secs(600))
                .await
            {
                bail!("{tag}: the flight did not reach {sim_seconds} s of simulated time");
            }
            let (s, f) = (processes.server.pid(), processes.firmware.pid());
            Ok((
                procfs::peak_rss_mib(s).unwrap_or(f64::NAN),
                procfs::peak_rss_mib(f).unwrap_or(f64::NAN),
                t0.elapsed().as_secs_f64(),
            ))
        }
        .await;
        let summary = processes.stop()?;
        let (server_mib, firmware_mib, wall) =
            measured.with_context(|| format!("server summary:\n{summary}"))?;
        let record_bytes = std::fs::metadata(&record).ok().map(|m| m.len());
        let _ = std::fs::remove_file(&record);
        eprintln!(
            "{tag}: server {server_mib:.1} MiB, firmware {firmware_mib:.1} MiB over {sim_seconds} s simulated ({wall:.1} s wall)"
        );
        Ok(json!({
            "figure": "memory",
            "sim_seconds": sim_seconds,
            "server_peak_rss_mib": server_mib,
            "firmware_peak_rss_mib": firmware_mib,
            "record_bytes": record_bytes,
            "load": procfs::load_average(),
        }))
    }
}

impl Ctx {
    /// SIGINT to exit, ms, `repeats` times each at `--speed max` flying and in a freewheel at the largest
    /// speed.
    fn shutdown(&self, repeats: usize) -> Result<Value> {
        let mut flying = Vec::new();
        let mut freewheel = Vec::new();
        for i in 0..repeats {
            flying.push(runtime()?.block_on(self.shutdown_flying(i))?);
            freewheel.push(self.shutdown_freewheel(i)?);
        }
        let spread = |ms: &[f64]| json!({"runs_ms": ms, "spread": Spread::of(ms)});
        eprintln!(
            "shutdown: flying at max {flying:?} ms, freewheel at {MAX_SPEED} {freewheel:?} ms"
        );
        Ok(json!({
            "figure": "shutdown",
            "flying_at_max": spread(&flying),
            "freewheel_at_largest_speed": spread(&freewheel),
            "largest_speed": MAX_SPEED,
            "load": procfs::load_average(),
        }))
    }

    async fn shutdown_flying(&self, index: usize) -> Result<f64> {
        let tag = format!("shutdown-max-{index}");
        let gcs = Gcs::udp().await?;
        let gcs_port = gcs.port().context("the ground station has no port")?;
        let extra = ["--speed".to_string(), "max".into()];
        let mut processes = self.start_reference(&tag, &extra, gcs_port)?;
        let flown = gcs.arm_and_take_off(Duration::from_secs(60)).await;
        let ms = match flown {
            Ok(()) => {
                tokio::time::sleep(Duration::from_secs(1)).await;
                interrupt_and_time(&mut processes.server)
            }
            Err(e) => Err(e),
        };
        let summary = processes.stop()?;
        ms.with_context(|| format!("{tag}; server summary:\n{summary}"))
    }

    fn shutdown_freewheel(&self, index: usize) -> Result<f64> {
        let tag = format!("shutdown-freewheel-{index}");
        // Someone must listen on the server's ground-station port; nobody reads.
        let gcs = std::net::UdpSocket::bind("127.0.0.1:0")?;
        let port = gcs_cli::free_udp_port()?;
        let mut server = spawn::spawn(
            &Self::bin("hil-server")?,
            &[
                "--airframe".into(),
                self.airframe.display().to_string(),
                "--firmware".into(),
                format!("udpin:127.0.0.1:{port}"),
                "--gcs".into(),
                format!("udpout:127.0.0.1:{}", gcs.local_addr()?.port()),
                "--speed".into(),
                MAX_SPEED.to_string(),
            ],
            &Placement::Cross.cores().0,
            &self.out.join(format!("{tag}.server.summary")),
            &self.out.join(format!("{tag}.server.log")),
            Duration::from_secs(1),
        )?;
        std::thread::sleep(Duration::from_secs(2));
        let ms = interrupt_and_time(&mut server);
        server.stop()?;
        ms.with_context(|| format!("{tag} (logs in {})", self.out.display()))
    }

    /// Pairs of `--speed 5` flights without and with `stuck` TCP ground stations that never read.
    fn slow_gcs(&self, stuck: usize, seconds: f64, repeats: usize) -> Result<Value> {
        let mut runs = Vec::new();
        for i in 0..repeats {
            for clients in [0, stuck] {
                runs.push(runtime()?.block_on(self.slow_gcs_run(clients, seconds, i))?);
            }
        }
        Ok(json!({
            "figure": "slow_gcs",
            "speed": 5,
            "seconds": seconds,
            "runs": runs,
            "load": procfs::load_average(),
        }))
    }

    async fn slow_gcs_run(&self, stuck: usize, seconds: f64, index: usize) -> Result<Value> {
        let tag = format!("slow-gcs-{stuck}-{index}");
        let gcs = Gcs::udp().await?;
        let gcs_port = gcs.port().context("the ground station has no port")?;
        let tcp_port = gcs_cli::free_tcp_port()?;
        let extra = [
            "--speed".to_string(),
            "5".into(),
            "--gcs".into(),
            format!("tcpin:127.0.0.1:{tcp_port}"),
        ];
        let processes = self.start_reference(&tag, &extra, gcs_port)?;
        let measured = async {
            gcs.arm_and_take_off(Duration::from_secs(60)).await?;
            // Settle, then the window: the clients connect at its start.
            let now_usec = gcs.sim_usec().unwrap_or(0);
            gcs.wait_sim(now_usec + 2_000_000, Duration::from_secs(30))
                .await;
            let clients = (0..stuck)
                .map(|_| stuck_client(tcp_port))
                .collect::<Result<Vec<_>>>()?;
            let window = Duration::from_secs_f64(seconds);
            let (rtf, lateness_us) = tokio::join!(gcs.real_time_factor(window), async {
                // The server's `jitter_us`: the latest paced send of each housekeeping second, µs.
                let mut worst: f64 = 0.0;
                let end = Instant::now() + window;
                while Instant::now() < end {
                    tokio::time::sleep(Duration::from_millis(250)).await;
                    worst = worst.max(gcs.sim_value("jitter_us").unwrap_or(0.0));
                }
                worst
            });
            Ok::<_, anyhow::Error>((rtf?, lateness_us, gcs.altitude_m(), clients))
        }
        .await;
        let printed = processes.stop()?;
        let (rtf, lateness_us, altitude_m, clients) =
            measured.with_context(|| format!("{tag}; server summary:\n{printed}"))?;
        drop(clients);
        let summary = read_summary(&self.out.join(format!("{tag}.server.summary")))?;
        let (timeouts, refused) = (summary.faults.answer_timeouts, summary.faults.peers_refused);
        eprintln!(
            "{tag}: RTF {rtf:.2}, worst lateness in the window {lateness_us:.0} µs, answer timeouts \
             {timeouts:?} (whole run), peers refused {refused:?}"
        );
        Ok(json!({
            "stuck": stuck,
            "rtf": rtf,
            "window_worst_lateness_us": lateness_us,
            "altitude_m": altitude_m,
            "answer_timeouts_whole_run": timeouts,
            "peers_refused": refused,
            "server_lateness_whole_run_us": summary.jitter,
        }))
    }
}

/// The largest speed hil-server accepts.
const MAX_SPEED: f64 = hil_server::MAX_SPEED;

/// Sends SIGINT to `server` and waits for it to exit; the wall time between, ms.
fn interrupt_and_time(server: &mut ChildProcess) -> Result<f64> {
    let t0 = Instant::now();
    server.signal(gcs_cli::Signal::INT)?;
    if server.wait_timeout(Duration::from_secs(30))?.is_none() {
        bail!("the server was still running 30 s after SIGINT");
    }
    Ok(t0.elapsed().as_secs_f64() * 1e3)
}

/// A TCP client of `127.0.0.1:port` with a small receive buffer that never reads.
fn stuck_client(port: u16) -> Result<std::net::TcpStream> {
    let socket = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None)?;
    socket.set_recv_buffer_size(4096)?;
    socket.connect(&std::net::SocketAddr::from(([127, 0, 0, 1], port)).into())?;
    Ok(socket.into())
}

fn firmware_name(kind: FirmwareKind) -> &'static str {
    match kind {
        FirmwareKind::Reference => "reference",
        FirmwareKind::Echo => "echo",
    }
}

fn placement_name(placement: Placement) -> &'static str {
    match placement {
        Placement::Same => "same",
        Placement::Cross => "cross",
    }
}

/// Spreads of a set of loop samples.
fn loop_summary(run: &LoopRun, samples: &[LoopSample]) -> Value {
    let of = |f: fn(&LoopSample) -> f64| Spread::of(&samples.iter().map(f).collect::<Vec<_>>());
    json!({
        "figure": "lockstep",
        "run": run,
        "cycles_per_s": of(|s| s.cycles_per_s),
        "rtf": of(|s| s.rtf),
        "server_cpu_percent": of(|s| s.server_cpu_percent),
        "firmware_cpu_percent": of(|s| s.firmware_cpu_percent),
        "server_peak_rss_mib": of(|s| s.server_peak_rss_mib),
        "firmware_peak_rss_mib": of(|s| s.firmware_peak_rss_mib),
        "samples": samples,
    })
}

/// The floor: pong and ping as separate processes pinned like the loop's two ends.
fn floor(
    ctx: &Ctx,
    socket: SocketKind,
    placement: Placement,
    seconds: f64,
    repeats: usize,
) -> Result<Value> {
    let (server_cores, firmware_cores) = placement.cores();
    let exe = std::env::current_exe()?;
    let mut samples = Vec::new();
    for i in 0..repeats {
        let tag = format!("floor-{}-{}-{i}", socket.name(), placement_name(placement));
        // As in the loop: the simulator's end asks (HIL_SENSOR), the firmware's end answers.
        let pong_out = ctx.out.join(format!("{tag}.pong.out"));
        let mut pong = spawn::spawn(
            &exe,
            &["pong".into(), "--socket".into(), socket.name().into()],
            &firmware_cores,
            &pong_out,
            &ctx.out.join(format!("{tag}.pong.log")),
            Duration::from_secs(2),
        )?;
        let port: u16 = {
            let line = first_line(&pong_out, Duration::from_secs(10))
                .with_context(|| format!("{tag}: pong printed no port"))?;
            line.trim()
                .parse()
                .with_context(|| format!("{tag}: pong printed `{line}`, not a port"))?
        };
        let out = ctx.out.join(format!("{tag}.ping.json"));
        let mut ping = spawn::spawn(
            &exe,
            &[
                "ping".into(),
                "--socket".into(),
                socket.name().into(),
                "--port".into(),
                port.to_string(),
                "--seconds".into(),
                seconds.to_string(),
            ],
            &server_cores,
            &out,
            &ctx.out.join(format!("{tag}.ping.log")),
            Duration::from_secs(2),
        )?;
        let status = ping
            .wait_timeout(Duration::from_secs_f64(seconds + 60.0))?
            .with_context(|| format!("{tag}: ping still running a minute after its {seconds} s"))?;
        pong.stop()?;
        if !status.success() {
            bail!("{tag}: ping failed (see {})", ctx.out.display());
        }
        let result: Value = serde_json::from_str(std::fs::read_to_string(&out)?.trim())?;
        eprintln!("{tag}: {result}");
        samples.push(result);
    }
    let rates: Vec<f64> = samples
        .iter()
        .filter_map(|s| s["round_trips_per_s"].as_f64())
        .collect();
    let rtt_p50: Vec<f64> = samples
        .iter()
        .filter_map(|s| s["rtt"]["p50_us"].as_f64())
        .collect();
    let (request, answer) = frames::cycle_sizes();
    Ok(json!({
        "figure": "floor",
        "socket": socket,
        "placement": placement,
        "request_bytes": request,
        "answer_bytes": answer,
        "round_trips_per_s": Spread::of(&rates),
        "rtt_p50_us": Spread::of(&rtt_p50),
        "load": procfs::load_average(),
        "samples": samples,
    }))
}

fn load_airframe(ctx: &Ctx) -> Result<Airframe> {
    Airframe::load(&ctx.airframe).with_context(|| format!("loading {}", ctx.airframe.display()))
}

/// In-process flights: one after the other (the single-flight RTF), then a parallel sweep.
fn in_process(
    ctx: &Ctx,
    sim_seconds: f64,
    seeds: u64,
    runtime: Runtime,
    imu_hz: u32,
    parallel: usize,
    record: bool,
) -> Result<Value> {
    let template = FlightOptions {
        airframe: load_airframe(ctx)?,
        imu_hz,
        seed: 0,
        sim_s: sim_seconds,
        record: None,
        runtime,
        tap: false,
    };
    let mut flights = Vec::new();
    for seed in 0..seeds {
        let path = ctx.out.join(format!("inprocess-{seed}.mcap"));
        let flight = inprocess::fly(&FlightOptions {
            seed,
            record: record.then(|| path.clone()),
            ..template.clone()
        })?;
        let _ = std::fs::remove_file(&path);
        let dropped = flight
            .record_dropped
            .map_or(String::new(), |n| format!(", {n} records dropped"));
        eprintln!(
            "inprocess seed {seed}: RTF {:.0}× (hover {:.0}×), {} faults, altitude {:.2} m{dropped}",
            flight.rtf, flight.hover_rtf, flight.faults, flight.altitude_m
        );
        flights.push(flight);
    }
    let seeds_list: Vec<u64> = (0..seeds.max(parallel as u64)).collect();
    let sweep_template = FlightOptions {
        runtime: Runtime::Current,
        ..template
    };
    let (sweep, sweep_rate) = inprocess::sweep(&sweep_template, &seeds_list, parallel)?;
    eprintln!(
        "inprocess sweep of {} seeds, {parallel} at a time: {sweep_rate:.0} simulated s per wall s",
        seeds_list.len()
    );
    Ok(json!({
        "figure": "inprocess",
        "imu_hz": imu_hz,
        "sim_seconds": sim_seconds,
        "runtime": runtime,
        "rtf": Spread::of(&flights.iter().map(|f| f.rtf).collect::<Vec<_>>()),
        "hover_rtf": Spread::of(&flights.iter().map(|f| f.hover_rtf).collect::<Vec<_>>()),
        "faults": flights.iter().map(|f| f.faults).sum::<u64>(),
        "altitude_m": Spread::of(&flights.iter().map(|f| f.altitude_m).collect::<Vec<_>>()),
        "sweep": {
            "parallel": parallel,
            "flights": sweep.len(),
            "sim_s_per_wall_s": sweep_rate,
            "faults": sweep.iter().map(|f| f.faults).sum::<u64>(),
        },
        "load": procfs::load_average(),
        "flights": flights,
    }))
}

/// Recording cost: alternating runs without and with MCAP, over UDP and in process.
fn recording(
    ctx: &Ctx,
    placement: Placement,
    seconds: f64,
    repeats: usize,
    sim_seconds: f64,
) -> Result<Value> {
    let mut udp = (Vec::new(), Vec::new());
    let mut inproc = (Vec::new(), Vec::new());
    let template = FlightOptions {
        airframe: load_airframe(ctx)?,
        imu_hz: 250,
        seed: 0,
        sim_s: sim_seconds,
        record: None,
        runtime: Runtime::Current,
        tap: false,
    };
    let mut record_bytes = Vec::new();
    let mut compression = None;
    for i in 0..repeats {
        for record in [false, true] {
            let run = LoopRun {
                socket: SocketKind::Udp,
                firmware: FirmwareKind::Reference,
                placement,
                seconds,
                imu_hz: 250,
                record,
            };
            let sample = ctx.lockstep_once(&run, i)?;
            let path = ctx.out.join(format!("inprocess-record-{i}.mcap"));
            let flight = inprocess::fly(&FlightOptions {
                record: record.then(|| path.clone()),
                ..template.clone()
            })?;
            if record && compression.is_none() {
                let measured = benchmarks::compression::measure(&path, 5)?;
                compression = Some((measured, flight.cycles));
            }
            let _ = std::fs::remove_file(&path);
            if record {
                udp.1.push(sample.cycles_per_s);
                inproc.1.push(flight.rtf * 250.0);
                record_bytes.extend(flight.record_bytes);
            } else {
                udp.0.push(sample.cycles_per_s);
                inproc.0.push(flight.rtf * 250.0);
            }
            eprintln!(
                "recording {record}: in-process {:.0} cycles/s",
                flight.rtf * 250.0
            );
        }
    }
    let cost = |(without, with): &(Vec<f64>, Vec<f64>)| {
        let (a, b) = (Spread::of(without), Spread::of(with));
        json!({
            "without_cycles_per_s": a,
            "with_cycles_per_s": b,
            "cost_percent": 100.0 * (1.0 - b.median / a.median),
        })
    };
    Ok(json!({
        "figure": "recording",
        "placement": placement,
        "udp_reference": cost(&udp),
        "inprocess": cost(&inproc),
        "inprocess_sim_seconds": sim_seconds,
        "inprocess_record_bytes": Spread::of(&record_bytes.iter().map(|b| *b as f64).collect::<Vec<_>>()),
        "inprocess_compression": compression.map(|(c, cycles)| {
            let bytes_per_cycle = c.uncompressed_bytes as f64 / cycles as f64;
            json!({
                "uncompressed_bytes_per_cycle": bytes_per_cycle,
                "ceiling_cycles_per_s": c.levels[0].bytes_per_s.median / bytes_per_cycle,
                "chunks": c,
            })
        }),
        "load": procfs::load_average(),
    }))
}

/// PX4 SITL against hil-server and against jMAVSim at each factor (and hil-server at `max` beside it),
/// alternating the simulators, one run each.
fn px4_vs_jmavsim(ctx: &Ctx, factors: &[f64], seconds: f64, jmavsim: &Path) -> Result<Value> {
    let build = gcs_cli::Px4Build::from_env()
        .context("PX4_SITL_BIN is not set: it names the PX4 SITL build's bin/px4")??;
    let hil_server = Ctx::bin("hil-server")?;
    let bench = benchmarks::px4::Px4Bench {
        build: &build,
        hil_server: &hil_server,
        jmavsim,
        out: &ctx.out,
    };
    let mut runs = Vec::new();
    for &factor in factors {
        for (simulator, max) in [
            (benchmarks::px4::Simulator::HilServer, false),
            (benchmarks::px4::Simulator::Jmavsim, false),
            (benchmarks::px4::Simulator::HilServer, true),
        ] {
            let run = bench.measure(simulator, factor, max, seconds)?;
            eprintln!(
                "px4: {simulator:?} at {} (PX4 factor {factor}): RTF {:.2}, simulator {:.1} % of a core, \
                 {:.4} CPU s per simulated s",
                run.simulator_speed,
                run.rtf,
                run.simulator_core_percent,
                run.simulator_cpu_per_sim_s
            );
            runs.push(run);
        }
    }
    Ok(json!({ "mode": "px4", "seconds": seconds, "runs": runs }))
}

/// Serial budget: the server's budget module per IMU rate, and a tapped in-process flight's real bytes.
fn budget(ctx: &Ctx, baud: u32, sim_seconds: f64) -> Result<Value> {
    let airframe = load_airframe(ctx)?;
    let mut sets = Vec::new();
    for imu_hz in [250, 500, 1000] {
        let mut config = Config::new(airframe.clone());
        config.imu_rate_hz = imu_hz;
        let budget = LinkBudget::new(&config, baud);
        let items = |items: &[hil_server::BudgetItem]| {
            items
                .iter()
                .map(|i| {
                    json!({
                        "message": i.message,
                        "rate_hz": i.rate_hz,
                        "frame_bytes": i.frame_bytes,
                        "bytes_per_s": i.bytes_per_s(),
                    })
                })
                .collect::<Vec<_>>()
        };
        sets.push(json!({
            "imu_hz": imu_hz,
            "line_bytes_per_s": budget.line_bytes_per_s(),
            "outbound_bytes_per_s": budget.outbound_bytes_per_s(),
            "inbound_bytes_per_s": budget.inbound_bytes_per_s(),
            "outbound_percent": 100.0 * budget.outbound_bytes_per_s() / budget.line_bytes_per_s(),
            "inbound_percent": 100.0 * budget.inbound_bytes_per_s() / budget.line_bytes_per_s(),
            "fits": budget.fits(),
            "outbound": items(&budget.outbound),
            "inbound": items(&budget.inbound),
        }));
    }
    let flight = inprocess::fly(&FlightOptions {
        airframe,
        imu_hz: 250,
        seed: 0,
        sim_s: sim_seconds,
        record: None,
        runtime: Runtime::Current,
        tap: true,
    })?;
    let per_s = |counts: &Option<inprocess::Tapped>| -> Value {
        counts.as_ref().map_or(Value::Null, |c| {
            c.iter()
                .map(|(name, bytes)| (name.clone(), json!(*bytes as f64 / flight.sim_s)))
                .collect::<serde_json::Map<_, _>>()
                .into()
        })
    };
    Ok(json!({
        "figure": "budget",
        "baud": baud,
        "sets": sets,
        "measured": {
            "imu_hz": 250,
            "sim_seconds": flight.sim_s,
            "to_firmware_bytes_per_s": per_s(&flight.to_firmware),
            "from_firmware_bytes_per_s": per_s(&flight.from_firmware),
        },
    }))
}

/// Runs a hot path `iterations` times.
fn hot(ctx: &Ctx, path: HotPath, iterations: u64) -> Result<Value> {
    let start = Instant::now();
    match path {
        HotPath::Codec => {
            let mut codec = frames::RoundTrip::new();
            for i in 0..iterations {
                std::hint::black_box(codec.run(i));
            }
        }
        HotPath::Physics => {
            let (mut vehicle, commands) = frames::flying_vehicle(load_airframe(ctx)?);
            for _ in 0..iterations {
                vehicle.step(std::hint::black_box(0.001), &commands);
            }
            std::hint::black_box(vehicle.truth());
        }
    }
    let rate = iterations as f64 / start.elapsed().as_secs_f64();
    Ok(
        json!({"figure": "hot", "path": format!("{path:?}"), "iterations": iterations, "per_s": rate}),
    )
}
