//! Child processes pinned to cores with `taskset`, and stopping children by pid.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

/// Which cores a process may run on (`taskset -c LIST`), or anywhere.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Cores(pub Option<String>);

impl Cores {
    /// The `taskset -c` list, or `any`.
    pub fn describe(&self) -> String {
        self.0.clone().unwrap_or_else(|| "any".into())
    }
}

/// Spawns `program args` pinned to `cores`, stdout to `stdout` (piped when `None`), stderr to `log`.
pub fn spawn(
    program: &Path,
    args: &[String],
    cores: &Cores,
    stdout: Option<&Path>,
    log: &Path,
) -> Result<Child> {
    let mut command = match &cores.0 {
        Some(list) => {
            let mut c = Command::new("taskset");
            c.arg("-c").arg(list).arg(program);
            c
        }
        None => Command::new(program),
    };
    command.args(args).stdin(Stdio::null());
    command
        .stderr(File::create(log).with_context(|| format!("creating log file {}", log.display()))?);
    match stdout {
        Some(path) => {
            command.stdout(
                File::create(path)
                    .with_context(|| format!("creating output file {}", path.display()))?,
            );
        }
        None => {
            command.stdout(Stdio::piped());
        }
    }
    command.spawn().with_context(|| {
        format!(
            "starting {} on cores {} (is taskset installed?)",
            program.display(),
            cores.describe()
        )
    })
}

/// Sends `signal` (e.g. `TERM`, `INT`) to `child` and waits up to `grace` for it to exit, then kills it.
pub fn stop(child: &mut Child, signal: &str, grace: Duration) -> Result<()> {
    if child.try_wait()?.is_some() {
        return Ok(());
    }
    let _ = Command::new("kill")
        .arg(format!("-{signal}"))
        .arg(child.id().to_string())
        .status();
    let deadline = Instant::now() + grace;
    while Instant::now() < deadline {
        if child.try_wait()?.is_some() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill()?;
    child.wait()?;
    Ok(())
}

/// A binary next to the running executable (`target/release/hil-server` beside `hil-bench-loops`).
pub fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the running executable")?;
    let path = exe.with_file_name(name);
    if !path.exists() {
        bail!(
            "{} not found next to {}: build the workspace first (cargo build --release --workspace)",
            path.display(),
            exe.display()
        );
    }
    Ok(path)
}
