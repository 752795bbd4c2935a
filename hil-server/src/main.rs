//! `hil-server`: the HIL simulator binary. Logs go to stderr, the exit summary to stdout (and as JSON to
//! `--summary-json FILE`).

use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use hil_server::{
    Cli, ClockMode, FIRMWARE_PEERS, LinkBudget, ServerSummary, Settings, shell_words,
};
use protocol::address::Address;
use protocol::link::{Link, LinkOptions, PeerPolicy};
use tracing_subscriber::EnvFilter;

#[tokio::main(flavor = "current_thread")]
async fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    let summary_json = cli.summary_json.clone();
    match serve(cli).await {
        Ok(summary) => {
            print!("{summary}");
            let written = summary_json.map_or(Ok(()), |path| write_json(&path, &summary));
            if let Err(e) = &written {
                eprintln!("hil-server: {e:#}");
            }
            if written.is_err() || summary.record.as_ref().is_some_and(|r| r.error.is_some()) {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => {
            eprintln!("hil-server: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Writes the exit summary to `path` as JSON.
fn write_json(path: &Path, summary: &ServerSummary) -> Result<()> {
    let json = serde_json::to_string_pretty(summary).context("encoding the exit summary")?;
    std::fs::write(path, json + "\n")
        .with_context(|| format!("writing the exit summary to {}", path.display()))
}

async fn serve(cli: Cli) -> Result<ServerSummary> {
    let mut settings = Settings::load(cli)?;
    let command_line: Vec<String> = std::env::args().collect();
    if let Some(run) = settings.config.metadata.get_mut("run") {
        run.insert("command_line".to_owned(), shell_words(&command_line));
    }
    tracing::info!("airframe {}", settings.airframe_path.display());
    if let Address::Serial { baud, .. } = &settings.firmware {
        if settings.config.mode == ClockMode::Lockstep {
            tracing::warn!(
                "lockstep over serial: PX4 HITL has no lockstep (the board keeps its own clock); \
                 use --mode realtime for a real board"
            );
        }
        match LinkBudget::new(&settings.config, *baud).check() {
            Ok(budget) => tracing::info!("serial link budget: {budget}"),
            Err(over) if settings.allow_overbudget => {
                tracing::warn!("{over} (--allow-overbudget given)")
            }
            Err(over) => return Err(over.into()),
        }
    }
    let options = LinkOptions {
        bandwidth_model: settings.bandwidth_model,
        allow_non_loopback: settings.bind_any,
        peers: PeerPolicy::Many,
    };
    let firmware_options = LinkOptions {
        peers: FIRMWARE_PEERS,
        ..options
    };
    let firmware = Link::open(&settings.firmware, &firmware_options)
        .await
        .with_context(|| format!("opening the firmware link {}", settings.firmware))?;
    let mut gcs = Vec::with_capacity(settings.gcs.len());
    for address in &settings.gcs {
        gcs.push(
            Link::open(address, &options)
                .await
                .with_context(|| format!("opening the ground-station link {address}"))?,
        );
    }
    if let Some(record) = &settings.config.record {
        tracing::info!("recording to {}", record.display());
    }
    // The signals are waited for in a task of their own: `run` polls its `shutdown` on every turn of its
    // loop, and a oneshot costs a fraction of what polling two signal streams each step did.
    let (stop, stopped) = tokio::sync::oneshot::channel();
    tokio::spawn(async move {
        shutdown_signal().await;
        let _ = stop.send(());
    });
    Ok(hil_server::run(settings.config, firmware, gcs, stopped).await?)
}

/// Completes on SIGINT (Ctrl-C) or SIGTERM.
async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
    tracing::info!("shutting down: finishing the recording");
}
