//! `hil-gcs bench`: the one-command bench. Starts `hil-server` and (unless `--firmware` names an external one)
//! `hil-firmware` from the same target directory as this executable, over UDP loopback on free ports, runs
//! every check and experiment, and writes the report directory: `summary.md`, `summary.json`, the figures,
//! `run.mcap` and the children's logs.
//!
//! Child processes are owned by [`Children`] ([`crate::process`]): dropped on every exit path (an error, a
//! panic unwinding, Ctrl-C or SIGTERM ending the run), it stops each child by its PID — SIGTERM first so the
//! server can finish its recording, then SIGKILL.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context as _, bail};
use protocol::address::Address;

use crate::flight::Flight;
use crate::ports::free_udp_port;
use crate::process::{ChildProcess, sibling_binary};
use crate::report::{Recording, RunInfo, Summary};
use crate::run::{self, Plan};
use crate::session::Session;

/// Wall-clock time allowed for the children to start and both heartbeats to arrive.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(15);
/// Wall-clock time a child gets to exit after SIGTERM before it is killed: the server drains its recording
/// queue and writes the MCAP summary first, which takes seconds on a loaded machine.
const STOP_GRACE: Duration = Duration::from_secs(60);

/// What `hil-gcs bench` was asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchOptions {
    /// External firmware link for the server (PX4 SITL `tcpin:…`, HITL `serial:…`); `None` starts
    /// `hil-firmware`.
    pub firmware: Option<Address>,
    /// Seed of the simulator's random processes.
    pub seed: u64,
    /// Simulated seconds per wall second (`max`: as fast as the firmware answers in lockstep).
    pub speed: String,
    /// Report directory.
    pub out: PathBuf,
    /// Airframe file (simulator, firmware and judge).
    pub airframe: PathBuf,
    /// Airframe file for the reference firmware only, when it is to differ from `airframe`.
    pub firmware_airframe: Option<PathBuf>,
    /// A deliberate defect for the reference firmware (its `--defect` value), if any.
    pub firmware_defect: Option<String>,
    /// Gust standard deviation per axis for the simulator, m/s.
    pub gust_sigma_m_s: f64,
    /// What to run.
    pub plan: Plan,
}

/// The bench's child processes; dropping it stops them all (server first, so it finishes its recording).
#[derive(Default)]
pub struct Children {
    processes: Vec<ChildProcess>,
}

impl Children {
    /// Starts `program` with `args`, its stdout and stderr going to `log`.
    fn spawn(
        &mut self,
        name: &'static str,
        program: &Path,
        args: &[String],
        log: PathBuf,
    ) -> anyhow::Result<()> {
        let mut command = Command::new(program);
        command.args(args);
        let child = ChildProcess::spawn(name, command, &log, &log)?.with_stop_grace(STOP_GRACE);
        self.processes.push(child);
        Ok(())
    }

    /// The first child that exited, described with the end of its log.
    pub fn exited(&mut self) -> Option<String> {
        self.processes.iter_mut().find_map(|child| {
            let status = child.exit_status().ok().flatten()?;
            let tail = child.last_lines(5);
            let tail = if tail.is_empty() {
                String::new()
            } else {
                format!(":\n    {}", tail.join("\n    "))
            };
            Some(format!(
                "{} exited ({status}); its output is in {}{tail}",
                child.name(),
                child.stderr_log().display(),
            ))
        })
    }

    /// Stops every child, in start order.
    pub fn stop(&mut self) {
        for child in &mut self.processes {
            if let Err(e) = child.stop() {
                tracing::warn!("{e:#}");
            }
        }
    }
}

/// Reads the recording back and counts its messages.
pub fn read_recording(path: &Path, out: &Path) -> Recording {
    let name = path
        .strip_prefix(out)
        .map_or_else(|_| path.display().to_string(), |p| p.display().to_string());
    let bytes = match std::fs::read(path) {
        Ok(bytes) => bytes,
        Err(e) => {
            return Recording {
                path: name,
                bytes: 0,
                messages: None,
                error: Some(format!("cannot read {}: {e}", path.display())),
            };
        }
    };
    let counted = mcap::MessageStream::new(&bytes)
        .and_then(|mut stream| stream.try_fold(0_u64, |n, message| message.map(|_| n + 1)));
    let (messages, error) = match counted {
        Ok(n) => (Some(n), None),
        Err(e) => (None, Some(e.to_string())),
    };
    Recording {
        path: name,
        bytes: bytes.len() as u64,
        messages,
        error,
    }
}

/// Runs the bench; returns the summary (already written and printed).
pub async fn run(options: BenchOptions) -> anyhow::Result<Summary> {
    let (airframe, geometry) = run::load_geometry(&options.airframe)?;
    let airframe = std::path::absolute(&airframe).unwrap_or(airframe);
    let out = &options.out;
    std::fs::create_dir_all(out)
        .with_context(|| format!("creating report directory {}", out.display()))?;
    let server = sibling_binary("hil-server")?;
    let firmware_binary = match options.firmware {
        Some(_) => None,
        None => Some(sibling_binary("hil-firmware")?),
    };
    let listen: Address = "udpin:127.0.0.1:0".parse()?;
    let session = Arc::new(Session::open(&listen, true).await?);
    let gcs_port = session
        .local_addr()
        .context("the ground-station socket has no local address")?
        .port();
    let recording = out.join("run.mcap");
    let firmware_link: Address = match &options.firmware {
        Some(address) => address.clone(),
        None => format!(
            "udpin:127.0.0.1:{}",
            free_udp_port().context("finding a free UDP port for the firmware link")?
        )
        .parse()?,
    };
    let mut server_args = vec![
        "--airframe".to_string(),
        airframe.display().to_string(),
        "--firmware".to_string(),
        firmware_link.to_string(),
        "--gcs".to_string(),
        format!("udpout:127.0.0.1:{gcs_port}"),
        "--seed".to_string(),
        options.seed.to_string(),
        "--gust-sigma".to_string(),
        options.gust_sigma_m_s.to_string(),
        "--record".to_string(),
        recording.display().to_string(),
    ];
    if matches!(firmware_link, Address::Serial { .. }) {
        // HITL: the board keeps its own clock, so the bench runs in real time.
        server_args.extend(["--mode".to_string(), "realtime".to_string()]);
    } else {
        server_args.extend(["--speed".to_string(), options.speed.clone()]);
    }
    let children = Arc::new(Mutex::new(Children::default()));
    let lock = || children.lock().unwrap_or_else(|p| p.into_inner());
    lock().spawn(
        "hil-server",
        &server,
        &server_args,
        out.join("hil-server.log"),
    )?;
    if let Some(binary) = &firmware_binary {
        let sim = match &firmware_link {
            Address::UdpIn { .. } => {
                format!("udpout:127.0.0.1:{}", firmware_link.port().unwrap_or(0))
            }
            other => other.to_string(),
        };
        let firmware_airframe = options.firmware_airframe.as_deref().unwrap_or(&airframe);
        let mut args = vec![
            "--airframe".to_string(),
            firmware_airframe.display().to_string(),
            "--sim".to_string(),
            sim,
            "--gcs".to_string(),
            "none".to_string(),
        ];
        if let Some(defect) = &options.firmware_defect {
            args.extend(["--defect".to_string(), defect.clone()]);
        }
        lock().spawn("hil-firmware", binary, &args, out.join("hil-firmware.log"))?;
    }
    let liveness = || lock().exited();
    let started = tokio::select! {
        r = session.wait_for_vehicle(STARTUP_TIMEOUT) => r,
        reason = watch_children(&liveness) => Err(anyhow::anyhow!(reason)),
    };
    if let Err(e) = started {
        if let Some(reason) = liveness() {
            bail!("{reason}");
        }
        return Err(e.context("the bench's simulator and firmware did not come up"));
    }
    let run = RunInfo {
        airframe: airframe.display().to_string(),
        firmware: match &options.firmware {
            Some(address) => format!("external, through hil-server --firmware {address}"),
            None => "reference firmware (hil-firmware)".to_string(),
        },
        seed: Some(options.seed),
        ..RunInfo::default()
    };
    let mut summary = run::execute(
        Arc::clone(&session),
        &geometry,
        &options.plan,
        out,
        run,
        &liveness,
    )
    .await;
    if liveness().is_none() {
        // Bring it down gently for the recording's sake; the verdict does not depend on it.
        if let Err(e) = Flight::new(Arc::clone(&session)).land().await {
            tracing::warn!("landing at the end of the bench: {e:#}");
        }
    }
    drop(session);
    lock().stop();
    summary.recording = Some(read_recording(&recording, out));
    summary.write(out)?;
    print!("{}", summary.text());
    println!("report: {}", out.join("summary.md").display());
    Ok(summary)
}

/// Resolves when a child has exited, with its description.
async fn watch_children(liveness: &dyn Fn() -> Option<String>) -> String {
    let mut tick = tokio::time::interval(Duration::from_millis(200));
    loop {
        tick.tick().await;
        if let Some(reason) = liveness() {
            return reason;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unreadable_recording_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let r = read_recording(&path, dir.path());
        assert_eq!(r.path, "run.mcap");
        assert!(r.messages.is_none() && r.error.is_some());
        std::fs::write(&path, b"not an mcap file").unwrap();
        let r = read_recording(&path, dir.path());
        assert!(r.messages.is_none() && r.error.is_some());
    }
}
