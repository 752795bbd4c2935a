//! Child processes pinned to cores with `taskset`, owned as [`gcs_cli::ChildProcess`]es.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use anyhow::{Context, Result};
use gcs_cli::ChildProcess;

/// Which cores a process may run on (`taskset -c LIST`), or anywhere.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Cores(pub Option<String>);

impl Cores {
    /// The `taskset -c` list, or `any`.
    pub fn describe(&self) -> String {
        self.0.clone().unwrap_or_else(|| "any".into())
    }
}

/// Spawns `program args` pinned to `cores`, stdout to `stdout`, stderr to `log`; stopped (SIGTERM, then
/// SIGKILL after `stop_grace`) when dropped.
pub fn spawn(
    program: &Path,
    args: &[String],
    cores: &Cores,
    stdout: &Path,
    log: &Path,
    stop_grace: Duration,
) -> Result<ChildProcess> {
    let mut command = match &cores.0 {
        Some(list) => {
            let mut c = Command::new("taskset");
            c.arg("-c").arg(list).arg(program);
            c
        }
        None => Command::new(program),
    };
    command.args(args);
    let name = program.file_name().map_or_else(
        || program.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let child = ChildProcess::spawn(&name, command, stdout, log)
        .with_context(|| format!("on cores {} (is taskset installed?)", cores.describe()))?;
    Ok(child.with_stop_grace(stop_grace))
}
