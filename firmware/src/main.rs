//! `hil-firmware`: the reference flight firmware as a MAVLink HIL peer (see the `firmware` crate docs).
//! Logs go to stderr; at shutdown (SIGINT or SIGTERM) the exit summary goes to stdout, and as JSON to
//! `--summary-json FILE`.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use anyhow::Context;
use clap::Parser;
use firmware::{CommanderConfig, Defect, Firmware, FirmwareConfig};
use protocol::{Address, AddressError, Link, LinkOptions};
use vehicle_model::Airframe;
use vehicle_model::control::Gains;

/// Where ground-station traffic goes: a link, or `none` for the simulator link.
#[derive(Debug, Clone)]
struct GcsTarget(Option<Address>);

impl FromStr for GcsTarget {
    type Err = AddressError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("none") {
            Ok(GcsTarget(None))
        } else {
            s.parse().map(|address| GcsTarget(Some(address)))
        }
    }
}

/// The reference flight firmware: the paper's estimator and cascade behind PX4's HIL messages.
#[derive(Debug, Parser)]
#[command(name = "hil-firmware", version, about)]
struct Cli {
    /// Airframe file (TOML, the same one the simulator uses or a deliberately different one).
    #[arg(long, value_name = "FILE")]
    airframe: PathBuf,
    /// Controller gains (TOML, see fixtures/gains/default.toml); the built-in defaults without it.
    #[arg(long, value_name = "FILE")]
    gains: Option<PathBuf>,
    /// Simulator link: udpin:|udpout:|tcpin:|tcpout:HOST:PORT or serial:PATH:BAUD.
    #[arg(long, value_name = "ADDR", default_value = "tcpout:127.0.0.1:4560")]
    sim: Address,
    /// Ground-station link, or `none` to send ground-station traffic on the simulator link (one path).
    #[arg(
        long,
        value_name = "ADDR|none",
        default_value = "udpout:127.0.0.1:14550"
    )]
    gcs: GcsTarget,
    /// Failsafe: land when armed without HIL_SENSOR for this long (wall clock), s.
    #[arg(long, value_name = "S", default_value_t = CommanderConfig::default().sensor_timeout_wall_s)]
    sensor_timeout_s: f64,
    /// Serial links: limit throughput to baud/10 bytes per second as the real line does (a pty pair
    /// ignores the baud rate).
    #[arg(long)]
    bandwidth_model: bool,
    /// Plant a deliberate sign error in the position loop, to prove the ground station's checks fail.
    #[arg(long, value_enum, value_name = "DEFECT")]
    defect: Option<Defect>,
    /// Also write the exit summary to FILE as JSON (the figures printed on stdout, for programs).
    #[arg(long, value_name = "FILE.json")]
    summary_json: Option<PathBuf>,
    /// Parameter file (QGroundControl's format): loaded at start when it exists, written after every
    /// change a ground station makes (PARAM_SET).
    #[arg(long, value_name = "FILE")]
    params: Option<PathBuf>,
}

fn load_gains(path: &Path) -> anyhow::Result<Gains> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read gains file {}", path.display()))?;
    Ok(Gains::from_toml_str(&text, &path.display().to_string())?)
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    anyhow::ensure!(
        cli.sensor_timeout_s.is_finite() && cli.sensor_timeout_s > 0.0,
        "--sensor-timeout-s must be positive, got {}",
        cli.sensor_timeout_s
    );
    let airframe = Airframe::load(&cli.airframe)?;
    let gains = match &cli.gains {
        Some(path) => load_gains(path)?,
        None => Gains::default(),
    };
    let mut config = FirmwareConfig::default();
    config.commander.sensor_timeout_wall_s = cli.sensor_timeout_s;
    config.defect = cli.defect;
    if let Some(defect) = cli.defect {
        tracing::warn!(?defect, "deliberately defective firmware (--defect)");
    }
    let mut firmware = Firmware::new(&airframe, &gains, &config);
    if let Some(path) = cli.params.as_ref().filter(|path| path.exists()) {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read parameter file {}", path.display()))?;
        let loaded = firmware::params::apply_file_text(
            &text,
            firmware.settings(),
            &path.display().to_string(),
        )
        .map_err(anyhow::Error::msg)?;
        if !loaded.unknown.is_empty() {
            tracing::warn!(file = %path.display(), skipped = ?loaded.unknown, "parameters this firmware does not have");
        }
        firmware.set_settings(loaded.settings);
        tracing::info!(file = %path.display(), "parameters loaded");
    }

    let options = LinkOptions {
        bandwidth_model: cli.bandwidth_model,
        ..LinkOptions::default()
    };
    let sim = Link::open(&cli.sim, &options)
        .await
        .with_context(|| format!("opening the simulator link {}", cli.sim))?;
    let gcs = match &cli.gcs.0 {
        Some(address) => Some(
            Link::open(address, &options)
                .await
                .with_context(|| format!("opening the ground-station link {address}"))?,
        ),
        None => None,
    };
    let gcs_name = cli
        .gcs
        .0
        .as_ref()
        .map_or("none (via the simulator)".to_owned(), |a| a.to_string());
    tracing::info!(airframe = %airframe.name, sim = %cli.sim, gcs = %gcs_name, "hil-firmware running");
    let summary =
        firmware::runner::run_with_params_file(firmware, sim, gcs, cli.params, shutdown_signal())
            .await?;
    tracing::info!("hil-firmware stopped");
    print!("{summary}");
    if let Some(path) = &cli.summary_json {
        let json = serde_json::to_string_pretty(&summary).context("encoding the exit summary")?;
        std::fs::write(path, json + "\n")
            .with_context(|| format!("writing the exit summary to {}", path.display()))?;
    }
    Ok(())
}

/// Completes on SIGINT (Ctrl-C) or SIGTERM; a signal whose handler cannot be installed never completes it
/// (the firmware then runs until its simulator link closes, or the other signal).
async fn shutdown_signal() {
    let interrupt = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                term.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = interrupt => {}
        () = terminate => {}
    }
}
