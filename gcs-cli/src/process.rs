//! Child processes owned by PID, and the workspace's binaries next to the running one: what the bench, the
//! end-to-end tests and the loop benchmarks all start their `hil-server`, `hil-firmware` and tools with.
//!
//! A [`ChildProcess`] writes its stdout and stderr to files (the same file when both paths are equal), takes
//! signals by PID through `rustix` (no `kill` subprocess), and is stopped when dropped on every exit path:
//! SIGTERM, a grace period for it to finish (the server writes its recording's summary), then SIGKILL.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use rustix::process::{Pid, kill_process, kill_process_group};

pub use rustix::process::Signal;

/// How long a child gets to exit after SIGTERM, when its owner does not say otherwise.
pub const DEFAULT_STOP_GRACE: Duration = Duration::from_secs(10);
/// How often a wait polls the child.
const POLL: Duration = Duration::from_millis(10);

/// A running child process, stopped by PID when dropped.
#[derive(Debug)]
pub struct ChildProcess {
    name: String,
    child: Child,
    stdout_log: PathBuf,
    stderr_log: PathBuf,
    stop_grace: Duration,
    /// Signals go to its whole process group (it leads one of its own).
    group: bool,
}

impl ChildProcess {
    /// Starts `command` under the label `name`, its stdin closed, its stdout written to `stdout_log` and its
    /// stderr to `stderr_log` (one file for both when the paths are equal); the files are created afresh.
    pub fn spawn(
        name: &str,
        mut command: Command,
        stdout_log: &Path,
        stderr_log: &Path,
    ) -> anyhow::Result<ChildProcess> {
        let create = |path: &Path| {
            File::create(path).with_context(|| format!("creating {name}'s log {}", path.display()))
        };
        let stdout = create(stdout_log)?;
        let stderr = if stderr_log == stdout_log {
            stdout
                .try_clone()
                .with_context(|| format!("opening {name}'s log {}", stderr_log.display()))?
        } else {
            create(stderr_log)?
        };
        let child = command
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(stderr)
            .spawn()
            .with_context(|| {
                format!(
                    "starting {name} ({})",
                    command.get_program().to_string_lossy()
                )
            })?;
        Ok(ChildProcess {
            name: name.to_string(),
            child,
            stdout_log: stdout_log.to_path_buf(),
            stderr_log: stderr_log.to_path_buf(),
            stop_grace: DEFAULT_STOP_GRACE,
            group: false,
        })
    }

    /// As [`ChildProcess::spawn`], in a process group of its own that every signal (and the stop) reaches
    /// whole: for a program whose own children must end with it (PX4's start-up shell and client commands).
    pub fn spawn_group(
        name: &str,
        mut command: Command,
        stdout_log: &Path,
        stderr_log: &Path,
    ) -> anyhow::Result<ChildProcess> {
        use std::os::unix::process::CommandExt as _;
        command.process_group(0);
        let mut child = ChildProcess::spawn(name, command, stdout_log, stderr_log)?;
        child.group = true;
        Ok(child)
    }

    /// Sets how long [`ChildProcess::stop`] (and dropping) waits after SIGTERM before SIGKILL.
    pub fn with_stop_grace(mut self, grace: Duration) -> ChildProcess {
        self.stop_grace = grace;
        self
    }

    /// The label it was started under.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its PID.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Where its stdout goes.
    pub fn stdout_log(&self) -> &Path {
        &self.stdout_log
    }

    /// Where its stderr goes.
    pub fn stderr_log(&self) -> &Path {
        &self.stderr_log
    }

    /// Sends `signal` to it by PID (to its process group when it leads one, [`ChildProcess::spawn_group`]).
    pub fn signal(&self, signal: Signal) -> anyhow::Result<()> {
        let pid = Pid::from_child(&self.child);
        let sent = if self.group {
            kill_process_group(pid, signal)
        } else {
            kill_process(pid, signal)
        };
        sent.with_context(|| {
            format!(
                "signalling {} (PID {}) with {signal:?}",
                self.name,
                self.pid()
            )
        })
    }

    /// Its exit status once it has exited, `None` while it runs.
    pub fn exit_status(&mut self) -> anyhow::Result<Option<ExitStatus>> {
        self.child
            .try_wait()
            .with_context(|| format!("polling {} (PID {})", self.name, self.pid()))
    }

    /// Waits up to `timeout` for it to exit; `None` if it is still running then.
    pub fn wait_timeout(&mut self, timeout: Duration) -> anyhow::Result<Option<ExitStatus>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.exit_status()? {
                return Ok(Some(status));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            std::thread::sleep(POLL);
        }
    }

    /// Stops it: SIGTERM, up to the stop grace for it to exit, then SIGKILL; returns how it ended. A group
    /// leader's stragglers are killed after it.
    pub fn stop(&mut self) -> anyhow::Result<ExitStatus> {
        let status = self.stop_leader();
        if self.group {
            // What is left of its group (none left: the signal finds no one, which is fine).
            let _ = kill_process_group(Pid::from_child(&self.child), Signal::KILL);
        }
        status
    }

    fn stop_leader(&mut self) -> anyhow::Result<ExitStatus> {
        if let Some(status) = self.exit_status()? {
            return Ok(status);
        }
        if self.signal(Signal::TERM).is_ok()
            && let Some(status) = self.wait_timeout(self.stop_grace)?
        {
            return Ok(status);
        }
        // It may have exited between the poll and the signal: then kill fails and wait reaps it.
        let _ = self.child.kill();
        self.child
            .wait()
            .with_context(|| format!("waiting for {} (PID {})", self.name, self.pid()))
    }

    /// The last `count` lines of its stderr log (empty when there are none or the log cannot be read).
    pub fn last_lines(&self, count: usize) -> Vec<String> {
        let text = std::fs::read_to_string(&self.stderr_log).unwrap_or_default();
        let mut lines: Vec<String> = text.lines().rev().take(count).map(str::to_string).collect();
        lines.reverse();
        lines
    }
}

impl Drop for ChildProcess {
    fn drop(&mut self) {
        if let Err(e) = self.stop() {
            tracing::warn!("stopping {}: {e:#}", self.name);
        }
    }
}

/// A program built into the same target directory as the running executable (`target/<profile>/`; test
/// binaries live one level down in `deps/`).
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
        "{file} not found next to {} (looked in {}); build the workspace's binaries first: \
         cargo build --workspace --bins (--release for a release build)",
        exe.display(),
        looked.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `sh -c SCRIPT` logging both streams to `log`.
    fn shell(script: &str, log: &Path) -> ChildProcess {
        let mut command = Command::new("sh");
        command.args(["-c", script]);
        ChildProcess::spawn("sh", command, log, log).unwrap()
    }

    fn is_running(pid: u32) -> bool {
        std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .is_ok_and(|stat| !stat.contains(") Z "))
    }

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
    fn a_child_is_stopped_when_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let child = shell("exec sleep 1000", &dir.path().join("sleep.log"));
        let pid = child.pid();
        assert!(is_running(pid));
        drop(child);
        assert!(!is_running(pid), "child {pid} still running");
    }

    #[test]
    fn a_child_that_ignores_sigterm_is_killed_after_the_grace() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("stubborn.log");
        let mut child = shell("trap '' TERM; echo ready; exec sleep 1000", &log)
            .with_stop_grace(Duration::from_millis(200));
        while child.last_lines(1).is_empty() {
            std::thread::sleep(POLL);
        }
        let status = child.stop().unwrap();
        use std::os::unix::process::ExitStatusExt as _;
        assert_eq!(status.signal(), Some(Signal::KILL.as_raw()), "{status}");
    }

    #[test]
    fn a_signal_reaches_the_child_and_its_exit_is_seen() {
        let dir = tempfile::tempdir().unwrap();
        let mut child = shell("exec sleep 1000", &dir.path().join("sleep.log"));
        assert!(
            child
                .wait_timeout(Duration::from_millis(50))
                .unwrap()
                .is_none()
        );
        // SIGTERM: SIGINT may be ignored by a child the test runner starts in the background.
        child.signal(Signal::TERM).unwrap();
        let status = child
            .wait_timeout(Duration::from_secs(10))
            .unwrap()
            .expect("exited after SIGTERM");
        use std::os::unix::process::ExitStatusExt as _;
        assert_eq!(status.signal(), Some(Signal::TERM.as_raw()), "{status}");
        assert!(child.exit_status().unwrap().is_some());
    }

    #[test]
    fn the_logs_are_kept_apart_or_together() {
        let dir = tempfile::tempdir().unwrap();
        let script = "echo out one; echo err one >&2; echo out two; echo err two >&2";
        let (out, err) = (dir.path().join("a.stdout"), dir.path().join("a.stderr"));
        let mut command = Command::new("sh");
        command.args(["-c", script]);
        let mut apart = ChildProcess::spawn("apart", command, &out, &err).unwrap();
        assert!(
            apart
                .wait_timeout(Duration::from_secs(10))
                .unwrap()
                .is_some()
        );
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "out one\nout two\n");
        assert_eq!(apart.last_lines(1), ["err two"]);
        assert_eq!(apart.last_lines(5), ["err one", "err two"]);
        assert_eq!(apart.stdout_log(), out);
        assert_eq!(apart.stderr_log(), err);

        let mut together = shell(script, &dir.path().join("b.log"));
        assert!(
            together
                .wait_timeout(Duration::from_secs(10))
                .unwrap()
                .is_some()
        );
        assert_eq!(together.last_lines(3), ["err one", "out two", "err two"]);
    }
}
