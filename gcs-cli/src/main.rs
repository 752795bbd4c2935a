//! `hil-gcs`: the bench's ground station. The command line only; the work is in the `gcs_cli` library (see its
//! docs for the layout).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Args, Parser, Subcommand, ValueEnum};
use gcs_cli::{
    BenchOptions, CheckKind, DEFAULT_AIRFRAME, ExperimentKind, PX4_SITL_BIN_ENV, Plan, Px4Build,
    Shard, SweepOptions,
};
use protocol::address::Address;

/// Set on Ctrl-C or SIGTERM: a sweep stops starting runs.
static CANCELLED: AtomicBool = AtomicBool::new(false);

/// Where QGroundControl listens, and so where hil-server sends by default.
const DEFAULT_LINK: &str = "udpin:127.0.0.1:14550";

/// Ground station of the HIL bench: monitor, the paper's checks and experiments, the one-command bench.
#[derive(Debug, Parser)]
#[command(
    name = "hil-gcs",
    version,
    about,
    after_help = "Exit status: 0 when every check and experiment passed, 1 when one failed, 2 on an error.\n\
                  Reports (check, experiment, bench): DIR/summary.md, DIR/summary.json, figures as PNG and SVG; \
                  the bench adds run.mcap and the children's logs."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Live terminal view (80×24): heartbeats, mode, arming, attitude, position, motors, link, simulated time.
    Monitor {
        /// Link to listen on (hil-server's --gcs sends here).
        #[arg(long, value_name = "ADDR", default_value = DEFAULT_LINK)]
        link: Address,
        /// PX4 SITL's own MAVLink link (its API link, udpin:127.0.0.1:14540 for instance 0), where PX4's mode,
        /// arming and position come from.
        #[arg(long, value_name = "ADDR")]
        autopilot: Option<Address>,
    },
    /// The paper's HIL checks: perturb through sim control, judge motor and setpoint responses against the
    /// airframe's geometry. Exit status 0 only if every row passes.
    Check {
        /// Which check.
        which: CheckChoice,
        #[command(flatten)]
        flight: FlightArgs,
    },
    /// The paper's flight experiments, judged on the simulator's truth against the paper's bounds, with plots.
    Experiment {
        /// Which experiment.
        which: ExperimentChoice,
        #[command(flatten)]
        flight: FlightArgs,
    },
    /// Start hil-server and hil-firmware on free loopback ports, run every check and experiment, write the
    /// report (summary.md, summary.json, figures, run.mcap). Exit status 0 only if everything passes.
    Bench {
        /// Fly external firmware instead (PX4 SITL started beside the bench: tcpin:127.0.0.1:4560 for its
        /// instance 0, 4561 for 1…; HITL: serial:/dev/ttyACM0:921600); only hil-server is started.
        #[arg(long, value_name = "ADDR")]
        firmware: Option<Address>,
        /// Start PX4 SITL as the firmware: the build's bin/px4 (or PX4_SITL_BIN when no path follows), on
        /// the first free instance, with the bench's speed factor (20 at --speed max).
        #[arg(long, value_name = "BIN", num_args = 0..=1)]
        px4: Option<Option<PathBuf>>,
        /// The PX4 instance --px4 starts (0..=9) [default: the first whose ports are free].
        #[arg(long, value_name = "N")]
        px4_instance: Option<u16>,
        /// PX4 SITL's own MAVLink link, where the bench reaches the autopilot [default: its API link,
        /// udpin:127.0.0.1:14540 + the instance of --firmware's port]. QGroundControl keeps 14550.
        #[arg(long, value_name = "ADDR")]
        autopilot: Option<Address>,
        /// Set a firmware parameter before flying (PARAM_SET, repeatable): NAME=VALUE, typed as the
        /// firmware reports it; listed in the report with its old value.
        #[arg(long = "param", value_name = "NAME=VALUE", value_parser = parse_parameter)]
        parameters: Vec<(String, String)>,
        /// Seed of the simulator's noise and gusts.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Simulated seconds per wall second, or `max` (lockstep: as fast as the firmware answers). With PX4
        /// SITL export PX4_SIM_SPEED_FACTOR with the same value. Ignored for serial (HITL runs in real time).
        #[arg(long, value_name = "X|max", default_value = "max")]
        speed: String,
        /// Report directory.
        #[arg(long, value_name = "DIR", default_value = "report")]
        out: PathBuf,
        /// Airframe file for the simulator, the firmware and the judge.
        #[arg(long, value_name = "FILE", default_value = DEFAULT_AIRFRAME)]
        airframe: PathBuf,
        /// A different airframe file for the reference firmware only (a deliberately wrong one — motors
        /// swapped, an axis mirrored — shows the checks failing).
        #[arg(long, value_name = "FILE")]
        firmware_airframe: Option<PathBuf>,
        /// A deliberate defect for the reference firmware (`hil-firmware --defect`: flip-north,
        /// flip-altitude) — shows the position or the altitude check failing.
        #[arg(long, value_name = "DEFECT")]
        firmware_defect: Option<String>,
        /// Gust standard deviation per axis, m/s (light gusts by default; 0 for still air).
        #[arg(long, value_name = "M_S", default_value_t = 0.3)]
        gust_sigma: f64,
        /// Serve the run live to Foxglove (hil-server --foxglove): the 3D scene and every channel of the
        /// recording, on HOST:PORT [default when given without a value: 127.0.0.1:8765]
        #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
        foxglove: Option<String>,
    },
    /// Monte Carlo sweep: every run of PLAN.toml (seeds × variations) flown in process on --jobs threads;
    /// DIR/runs.jsonl, runs.parquet, sweep.md, sweep.json and plots/. Exit status 0 only if the plan's
    /// criteria hold. `hil-gcs sweep merge` joins shards.
    Sweep(SweepArgs),
}

/// Where `check` and `experiment` fly: the links, the airframe, the report.
#[derive(Debug, Args)]
struct FlightArgs {
    /// Link to listen on.
    #[arg(long, value_name = "ADDR", default_value = DEFAULT_LINK)]
    link: Address,
    /// PX4 SITL's own MAVLink link (its API link, udpin:127.0.0.1:14540 for instance 0): fly PX4 its way.
    #[arg(long, value_name = "ADDR")]
    autopilot: Option<Address>,
    /// Airframe whose geometry the responses are judged against (and named in the report).
    #[arg(long, value_name = "FILE", default_value = DEFAULT_AIRFRAME)]
    airframe: PathBuf,
    /// Report directory.
    #[arg(long, value_name = "DIR", default_value = "report")]
    out: PathBuf,
}

impl FlightArgs {
    /// Connects and flies `plan`; whether every row passed.
    async fn run(&self, plan: &Plan) -> anyhow::Result<bool> {
        let FlightArgs {
            link,
            autopilot,
            airframe,
            out,
        } = self;
        gcs_cli::connect_and_run(link, autopilot.as_ref(), airframe, plan, out).await
    }
}

/// `hil-gcs sweep`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct SweepArgs {
    #[command(subcommand)]
    command: Option<SweepCommand>,
    /// The plan (see fixtures/sweeps/ for examples).
    #[arg(value_name = "PLAN.toml", required = true)]
    plan: Option<PathBuf>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "sweep")]
    out: PathBuf,
    /// Parallel jobs [default: every core].
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Fly only shard I of N (0-based: the runs whose index mod N is I). Without it a Slurm array task
    /// takes its shard from SLURM_ARRAY_TASK_ID and SLURM_ARRAY_TASK_COUNT.
    #[arg(long, value_name = "I/N")]
    shard: Option<Shard>,
    /// Cut the plan into N shards, this one's index from SLURM_ARRAY_TASK_ID or Kubernetes'
    /// JOB_COMPLETION_INDEX.
    #[arg(long, value_name = "N")]
    shards: Option<usize>,
    /// Replay run N of the plan alone (the replay command of runs.jsonl and sweep.md), with its figures
    /// and the bench's summary.md.
    #[arg(long, value_name = "N", conflicts_with_all = ["jobs", "shard", "shards"])]
    run: Option<usize>,
}

#[derive(Debug, Subcommand)]
enum SweepCommand {
    /// Join the output directories of every shard of a sweep into the report of the whole plan (the same
    /// as the unsharded sweep's). Refuses a shard given twice and names a missing one.
    Merge {
        /// The shards' output directories, in any order.
        #[arg(value_name = "DIR", required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory of the merged report.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
}

/// A check or all of them.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum CheckChoice {
    /// Pitch ±, roll ±, yaw ± (attitude mode) → each motor's command.
    Attitude,
    /// Held low / high (altitude mode) → all four motors and the thrust setpoint.
    Altitude,
    /// Displaced ±north, ±east (position mode) → the attitude setpoint.
    Position,
    /// All three.
    All,
}

/// An experiment or all of them.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum ExperimentChoice {
    /// Attitude hold and steps (bounds 2° roll/pitch, 5° yaw).
    Attitude,
    /// Altitude hold after the switch from attitude mode (bound 5 cm).
    Altitude,
    /// Hovering over the mark (bound 10 cm).
    Hover,
    /// Tracking the mark moving at 0.3 m/s (bound 10 cm).
    Track,
    /// All four.
    All,
}

impl CheckChoice {
    fn plan(self) -> Plan {
        let checks = match self {
            CheckChoice::Attitude => vec![CheckKind::Attitude],
            CheckChoice::Altitude => vec![CheckKind::Altitude],
            CheckChoice::Position => vec![CheckKind::Position],
            CheckChoice::All => CheckKind::ALL.to_vec(),
        };
        Plan {
            checks,
            experiments: Vec::new(),
        }
    }
}

impl ExperimentChoice {
    fn plan(self) -> Plan {
        let experiments = match self {
            ExperimentChoice::Attitude => vec![ExperimentKind::Attitude],
            ExperimentChoice::Altitude => vec![ExperimentKind::Altitude],
            ExperimentChoice::Hover => vec![ExperimentKind::Hover],
            ExperimentChoice::Track => vec![ExperimentKind::Track],
            ExperimentChoice::All => ExperimentKind::ALL.to_vec(),
        };
        Plan {
            checks: Vec::new(),
            experiments,
        }
    }
}

async fn dispatch(command: Command) -> anyhow::Result<bool> {
    match command {
        Command::Monitor { link, autopilot } => {
            gcs_cli::run_monitor(link, autopilot).await.map(|()| true)
        }
        Command::Check { which, flight } => flight.run(&which.plan()).await,
        Command::Experiment { which, flight } => flight.run(&which.plan()).await,
        Command::Bench {
            firmware,
            px4,
            px4_instance,
            autopilot,
            parameters,
            seed,
            speed,
            out,
            airframe,
            firmware_airframe,
            firmware_defect,
            gust_sigma,
            foxglove,
        } => {
            let px4 = match px4 {
                None => None,
                Some(None) => Some(Px4Build::from_env().unwrap_or_else(|| {
                    Err(anyhow::anyhow!(
                        "--px4 without a path needs {PX4_SITL_BIN_ENV} (the build's bin/px4)"
                    ))
                })?),
                Some(Some(path)) => Some(Px4Build::at(&path)?),
            };
            let options = BenchOptions {
                firmware,
                px4,
                px4_instance,
                autopilot,
                parameters,
                seed,
                speed,
                out,
                airframe,
                firmware_airframe,
                firmware_defect,
                gust_sigma_m_s: gust_sigma,
                foxglove,
                plan: Plan::everything(),
            };
            gcs_cli::run_bench(options)
                .await
                .map(|summary| summary.pass)
        }
        Command::Sweep(args) => tokio::task::spawn_blocking(move || run_sweep(args))
            .await
            .context("the sweep panicked")?,
    }
}

/// `hil-gcs sweep` and `hil-gcs sweep merge`, on the calling (blocking) thread; prints the verdict.
fn run_sweep(args: SweepArgs) -> anyhow::Result<bool> {
    let report = match (args.command, args.plan) {
        (Some(SweepCommand::Merge { dirs, out }), _) => gcs_cli::merge_shards(&dirs, &out)?,
        (None, Some(plan)) => match args.run {
            Some(index) => {
                let record = gcs_cli::replay_run(&plan, index, &args.out)?;
                println!("{}", gcs_cli::describe_run(&record));
                return Ok(record.pass);
            }
            None => {
                let shard =
                    Shard::resolve(args.shard, args.shards, &|name| std::env::var(name).ok())?;
                let options = SweepOptions {
                    plan,
                    out: args.out,
                    jobs: args.jobs,
                    shard,
                };
                gcs_cli::sweep(&options, &CANCELLED)?
            }
        },
        (None, None) => anyhow::bail!("hil-gcs sweep: give PLAN.toml, or `merge DIR...`"),
    };
    print!("{}", report.text());
    Ok(report.pass)
}

/// `NAME=VALUE` of `--param`.
fn parse_parameter(text: &str) -> Result<(String, String), String> {
    match text.split_once('=') {
        Some((name, value)) if !name.trim().is_empty() && !value.trim().is_empty() => {
            Ok((name.trim().to_string(), value.trim().to_string()))
        }
        _ => Err(format!(
            "`{text}`: expected NAME=VALUE, e.g. MPC_XY_VEL_MAX=5"
        )),
    }
}

/// Resolves on Ctrl-C or SIGTERM.
async fn interrupted() -> anyhow::Result<&'static str> {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    tokio::select! {
        r = tokio::signal::ctrl_c() => r.map(|()| "interrupted (Ctrl-C)").context("waiting for Ctrl-C"),
        _ = term.recv() => Ok("terminated (SIGTERM)"),
    }
}

#[tokio::main]
async fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    let monitor = matches!(cli.command, Command::Monitor { .. });
    // The monitor handles Ctrl-C itself (it restores the cursor and exits 0); everything else stops on it,
    // dropping the run, which stops any child processes by PID.
    let result = if monitor {
        dispatch(cli.command).await
    } else {
        tokio::select! {
            r = dispatch(cli.command) => r,
            why = interrupted() => {
                CANCELLED.store(true, Ordering::Relaxed);
                why.and_then(|why| Err(anyhow::anyhow!(why)))
            }
        }
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("hil-gcs: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
