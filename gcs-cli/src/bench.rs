//! `hil-gcs bench`: the one-command bench. Starts `hil-server` and (unless `--firmware` names an external one)
//! `hil-firmware` from the same target directory as this executable, over UDP loopback on free ports, runs
//! every check and experiment, and writes the report directory: `summary.md`, `summary.json`, the figures,
//! `run.mcap` and the children's logs.
//!
//! Child processes are owned by [`Children`]: dropped on every exit path (an error, a panic unwinding, Ctrl-C
//! or SIGTERM ending the run), it stops each child by its PID — SIGTERM first so the server can finish its
//! recording, then SIGKILL.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use protocol::address::Address;

use crate::flight::Flight;
use crate::ports::free_udp_port;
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

/// One child process, stopped by PID when dropped.
struct ChildProcess {
    name: &'static str,
    log: PathBuf,
    child: Child,
}

impl ChildProcess {
    /// Stops the child: SIGTERM (through `kill`), a grace period, then SIGKILL.
    fn stop(&mut self) {
        if matches!(self.child.try_wait(), Ok(Some(_))) {
            return;
        }
        let terminated = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if terminated {
            let deadline = Instant::now() + STOP_GRACE;
            while Instant::now() < deadline {
                if matches!(self.child.try_wait(), Ok(Some(_))) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// `Some(description)` once the child has exited.
    fn exited(&mut self) -> Option<String> {
        let status = self.child.try_wait().ok().flatten()?;
        Some(format!(
            "{} exited ({status}); its output is in {}{}",
            self.name,
            self.log.display(),
            last_lines(&self.log)
        ))
    }
}

impl Drop for ChildProcess {
    fn drop(&mut self) {
        self.stop();
    }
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
        let file = File::create(&log).with_context(|| format!("creating {}", log.display()))?;
        let child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(
                file.try_clone()
                    .with_context(|| format!("opening {}", log.display()))?,
            )
            .stderr(file)
            .spawn()
            .with_context(|| format!("starting {}", program.display()))?;
        self.processes.push(ChildProcess { name, log, child });
        Ok(())
    }

    /// The first child that exited, described.
    pub fn exited(&mut self) -> Option<String> {
        self.processes.iter_mut().find_map(ChildProcess::exited)
    }

    /// Stops every child, in start order.
    pub fn stop(&mut self) {
        for p in &mut self.processes {
            p.stop();
        }
    }
}

/// The last lines of a log, for error messages.
fn last_lines(log: &Path) -> String {
    let Ok(text) = std::fs::read_to_string(log) else {
        return String::new();
    };
    let lines: Vec<&str> = text.lines().rev().take(5).collect();
    if lines.is_empty() {
        return String::new();
    }
    let tail: Vec<&str> = lines.into_iter().rev().collect();
    format!(":\n    {}", tail.join("\n    "))
}

/// A program built into the same target directory as this executable (`target/<profile>/`; test binaries
/// live one level down in `deps/`).
pub fn sibling_binary(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the running executable")?;
    let file = format!("{name}{}", std::env::consts::EXE_SUFFIX);
    let mut dirs: Vec<PathBuf> = exe.parent().map(Path::to_path_buf).into_iter().collect();
    if let Some(dir) = exe
        .parent()
        .filter(|d| d.ends_with("deps"))
        .and_then(Path::parent)
    {
        dirs.push(dir.to_path_buf());
    }
    for dir in &dirs {
        let candidate = dir.join(&file);
        if candidate.is_file() {
            return Ok(candidate);
        }
    }
    let looked: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    bail!(
        "{file} not found next to {} (looked in {}); build the workspace first: cargo build --release",
        exe.display(),
        looked.join(", ")
    )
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
    fn missing_binary_is_a_clear_error() {
        let err = sibling_binary("no-such-hil-binary")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("no-such-hil-binary not found next to"),
            "{err}"
        );
        assert!(err.contains("cargo build"), "{err}");
    }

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

    #[test]
    fn children_are_stopped_on_drop() {
        let dir = tempfile::tempdir().unwrap();
        let mut children = Children::default();
        children
            .spawn(
                "sleep",
                Path::new("sleep"),
                &["1000".to_string()],
                dir.path().join("sleep.log"),
            )
            .unwrap();
        assert!(children.exited().is_none());
        let pid = children.processes[0].child.id();
        drop(children);
        let alive = Path::new(&format!("/proc/{pid}")).exists()
            && !std::fs::read_to_string(format!("/proc/{pid}/stat"))
                .unwrap_or_default()
                .contains(") Z ");
        assert!(!alive, "child {pid} still running");
    }
}
