//! # end-to-end
//!
//! Helpers for the cross-process tests in `tests/tests/`: locating the workspace's binaries, picking free
//! loopback ports, and running child processes that are killed (by PID) when the test lets go of them;
//! [`gcs`] is the tests' ground station, [`proxy`] puts faults between processes, [`noise`] is what a stray
//! sender throws at a port.
//!
//! The binaries are built by `cargo build --workspace --bins` (the README's test command does it first); the
//! Python tools live in the pinned venv `.venv/` that `scripts/python-env.sh` creates (the README's test
//! command runs it first).

pub mod gcs;
pub mod noise;
pub mod proxy;

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use serde_json::Value;

/// The workspace root (where `fixtures/` lives).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// A file under `fixtures/`.
pub fn fixture(relative: &str) -> PathBuf {
    workspace_root().join("fixtures").join(relative)
}

/// Path of a workspace binary in the same target directory as the running test.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> → target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test executable lives in target/<profile>/deps");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: run `cargo build --workspace --bins` first (scripts/test.sh does)",
        path.display()
    );
    path
}

/// The pinned venv's Python interpreter (`.venv/bin/python` in the workspace root).
pub fn venv_python() -> PathBuf {
    let path = workspace_root().join(".venv/bin/python");
    assert!(
        path.exists(),
        "{} is missing: run scripts/python-env.sh (scripts/test.sh does) to create the pinned Python venv",
        path.display()
    );
    path
}

/// A program installed in the pinned venv (`.venv/bin/NAME`, e.g. `mavproxy.py`).
pub fn venv_program(name: &str) -> PathBuf {
    let path = venv_python().with_file_name(name);
    assert!(
        path.exists(),
        "{} is missing: run scripts/python-env.sh (scripts/test.sh does) to install the pinned tools",
        path.display()
    );
    path
}

/// A script of `tests/python/`.
pub fn python_script(name: &str) -> PathBuf {
    workspace_root().join("tests/python").join(name)
}

/// Whether `program` is found on `PATH`.
pub fn on_path(program: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|dir| dir.join(program).is_file()))
}

/// Holds the other flights of this test binary off while the guard lives: a test that flies the bench (server,
/// firmware, tools) takes it first, so that parallel test threads do not share two cores between several
/// simulations.
pub fn one_flight_at_a_time() -> MutexGuard<'static, ()> {
    static FLIGHT: Mutex<()> = Mutex::new(());
    // A test that panicked while flying has ended its processes (they are dropped); the next one may fly.
    FLIGHT
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// socat joining two ptys (`pty,raw,echo=0` at both ends), whose slave ends are linked at `a` and `b`; a
/// cross-process serial line (ptys ignore the baud rate). Stopped, by PID, when dropped.
pub fn pty_pair(a: &Path, b: &Path, log_dir: &Path) -> Process {
    assert!(
        on_path("socat"),
        "socat is missing: run scripts/test.sh (it installs socat), or `apt-get install socat`"
    );
    let mut command = Command::new("socat");
    command.args([
        "-d",
        "-d",
        &format!("pty,raw,echo=0,link={}", a.display()),
        &format!("pty,raw,echo=0,link={}", b.display()),
    ]);
    let mut socat = Process::spawn("socat", command, log_dir);
    let deadline = Instant::now() + Duration::from_secs(10);
    while !(a.exists() && b.exists()) {
        assert!(socat.is_running(), "socat exited\n{}", socat.logs());
        assert!(
            Instant::now() < deadline,
            "socat made no ptys\n{}",
            socat.logs()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    socat
}

/// A UDP port on 127.0.0.1 for a child process to bind ([`gcs_cli::ports`]).
pub fn free_udp_port() -> u16 {
    gcs_cli::ports::free_udp_port().expect("a free UDP port on loopback")
}

/// A TCP port on 127.0.0.1 for a child process to bind ([`gcs_cli::ports`]).
pub fn free_tcp_port() -> u16 {
    gcs_cli::ports::free_tcp_port().expect("a free TCP port on loopback")
}

/// Owned copies of `args`, for [`Process::start`].
pub fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| (*s).to_string()).collect()
}

/// A child process killed by PID when dropped; its stdout and stderr go to files kept for diagnostics.
pub struct Process {
    name: String,
    child: Child,
    stdout_path: PathBuf,
    stderr_path: PathBuf,
}

impl Process {
    /// Starts workspace binary `name` with `args`, logging into `log_dir`.
    pub fn start(name: &str, args: &[String], log_dir: &Path) -> Process {
        let mut command = Command::new(binary(name));
        command.args(args);
        Process::spawn(name, command, log_dir)
    }

    /// Starts `command` (any program: a Python tool, socat, …) under the label `name`, logging into `log_dir`.
    pub fn spawn(name: &str, mut command: Command, log_dir: &Path) -> Process {
        let stdout_path = log_dir.join(format!("{name}-{}.stdout", unique_suffix()));
        let stderr_path = stdout_path.with_extension("stderr");
        let child = command
            .stdin(Stdio::null())
            .stdout(File::create(&stdout_path).expect("create stdout log"))
            .stderr(File::create(&stderr_path).expect("create stderr log"))
            .spawn()
            .unwrap_or_else(|e| panic!("start {name}: {e}"));
        Process {
            name: name.to_string(),
            child,
            stdout_path,
            stderr_path,
        }
    }

    /// The child's PID.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends a signal (e.g. `"INT"`, `"TERM"`, `"KILL"`) to the child.
    pub fn signal(&self, signal: &str) {
        let status = Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(self.pid().to_string())
            .status()
            .expect("run kill");
        assert!(status.success(), "kill -{signal} {} failed", self.pid());
    }

    /// Waits up to `timeout` for the child to exit; `None` if it is still running.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("poll child") {
                return Some(status);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Whether the child is still running.
    pub fn is_running(&mut self) -> bool {
        self.child.try_wait().expect("poll child").is_none()
    }

    /// What the child printed to stdout so far.
    pub fn stdout(&self) -> String {
        std::fs::read_to_string(&self.stdout_path).unwrap_or_default()
    }

    /// What the child printed to stderr so far.
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }

    /// Both logs, labelled, for assertion messages.
    pub fn logs(&self) -> String {
        format!(
            "--- {} stdout ---\n{}\n--- {} stderr ---\n{}",
            self.name,
            self.stdout(),
            self.name,
            self.stderr()
        )
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        if self.is_running() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

fn unique_suffix() -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    format!(
        "{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

/// One link's line of the server's exit summary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkCounts {
    /// `firmware`, `gcs0`, …
    pub name: String,
    /// Frames the server received on it.
    pub frames_in: u64,
    /// Frames the server sent on it.
    pub frames_out: u64,
    /// CRC failures on it.
    pub crc_errors: u64,
    /// Bytes skipped on it (garbage, false starts, broken frames).
    pub bytes_skipped: u64,
}

/// What `hil-server` printed to stdout at exit (its summary), parsed.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerSummary {
    /// Simulated seconds over all clocks of the run.
    pub sim_time_s: f64,
    /// IMU periods simulated.
    pub cycles: u64,
    /// Lockstep answers applied.
    pub lockstep_answers: u64,
    /// Per-link frame counts, the firmware link first.
    pub links: Vec<LinkCounts>,
    /// Named fault counters (`CRC errors`, `seq lost`, `answer timeouts`, …).
    pub faults: Vec<(String, u64)>,
    /// Messages and channels recorded, when the run was recorded.
    pub recorded: Option<(u64, u64)>,
}

impl ServerSummary {
    /// Parses the exit summary; `None` when `stdout` holds none (the server did not finish).
    pub fn parse(stdout: &str) -> Option<ServerSummary> {
        let number = |word: &str| word.trim_end_matches(',').parse::<u64>().ok();
        let mut summary: Option<ServerSummary> = None;
        for line in stdout.lines() {
            let words: Vec<&str> = line.split_whitespace().collect();
            if let ["simulated", sim, "s", ..] = words.as_slice() {
                let before = |label: &str| {
                    let i = words.iter().position(|w| w.starts_with(label))?;
                    number(words.get(i.checked_sub(1)?)?)
                };
                summary = Some(ServerSummary {
                    sim_time_s: sim.parse().ok()?,
                    cycles: before("cycles")?,
                    lockstep_answers: before("lockstep")?,
                    links: Vec::new(),
                    faults: Vec::new(),
                    recorded: None,
                });
                continue;
            }
            let Some(summary) = summary.as_mut() else {
                continue;
            };
            match words.as_slice() {
                [
                    name,
                    _address,
                    "frames",
                    "in",
                    frames_in,
                    "out",
                    frames_out,
                    rest @ ..,
                ] => {
                    // "…; bytes in N (skipped N); CRC errors N, seq lost N, …"
                    let after = |label: &[&str]| {
                        rest.windows(label.len() + 1)
                            .find(|w| w[..label.len()] == *label)
                            .and_then(|w| number(w[label.len()].trim_end_matches([')', ';'])))
                    };
                    summary.links.push(LinkCounts {
                        name: (*name).to_string(),
                        frames_in: number(frames_in.trim_end_matches(';'))?,
                        frames_out: number(frames_out.trim_end_matches(';'))?,
                        crc_errors: after(&["CRC", "errors"]).unwrap_or(0),
                        bytes_skipped: after(&["(skipped"]).unwrap_or(0),
                    });
                }
                ["faults:", ..] => {
                    let inner = line.split_once('(')?.1.split_once(')')?.0;
                    for item in inner.split(", ") {
                        let (name, count) = item.rsplit_once(' ')?;
                        summary.faults.push((name.to_string(), number(count)?));
                    }
                }
                [
                    "recorded",
                    messages,
                    "messages",
                    "on",
                    channels,
                    "channels",
                    ..,
                ] => {
                    summary.recorded = Some((number(messages)?, number(channels)?));
                }
                _ => {}
            }
        }
        summary
    }

    /// The counts of link `name` (panics when the summary has no such link).
    pub fn link(&self, name: &str) -> &LinkCounts {
        self.links
            .iter()
            .find(|l| l.name == name)
            .unwrap_or_else(|| panic!("no link {name} in the server's summary: {self:?}"))
    }

    /// The fault counter `name`, e.g. `"CRC errors"` (panics when the summary has no such counter).
    pub fn fault(&self, name: &str) -> u64 {
        self.faults
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, count)| *count)
            .unwrap_or_else(|| {
                panic!("no fault counter `{name}` in the server's summary: {self:?}")
            })
    }
}

/// Runs `tests/python/SCRIPT` with the pinned venv's Python and `args` to its end, giving up (panicking with
/// its output) after the wall-clock `limit`; returns the finished process for its output.
pub fn run_python(script: &str, args: &[String], log_dir: &Path, limit: Duration) -> Process {
    let mut command = Command::new(venv_python());
    command.arg(python_script(script)).args(args);
    let label = script.trim_end_matches(".py");
    let mut process = Process::spawn(label, command, log_dir);
    match process.wait_timeout(limit) {
        Some(status) => assert!(
            status.success(),
            "{script} failed: {status}\n{}",
            process.logs()
        ),
        None => panic!("{script} still running after {limit:?}\n{}", process.logs()),
    }
    process
}

/// The JSON text of the last `RESULT {…}` line a tests/python script printed.
pub fn result_line(stdout: &str) -> Option<&str> {
    stdout
        .lines()
        .rev()
        .find_map(|line| line.strip_prefix("RESULT "))
}

/// The `RESULT` JSON a tests/python script printed, panicking with its logs when there is none.
pub fn script_result(process: &Process) -> Value {
    let stdout = process.stdout();
    let line = result_line(&stdout)
        .unwrap_or_else(|| panic!("no RESULT line from the script\n{}", process.logs()));
    serde_json::from_str(line).unwrap_or_else(|e| panic!("RESULT is not JSON ({e}): {line}"))
}

/// The number of `value` at `pointer` (e.g. `/hold/samples`), panicking with the whole value otherwise.
pub fn number(value: &Value, pointer: &str) -> f64 {
    value
        .pointer(pointer)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("no number at {pointer} in {value:#}"))
}

/// Stops `hil-server` with SIGINT (it finishes its recording and prints its summary), waits up to `limit`
/// for it to exit successfully, and returns the parsed summary.
pub fn stop_server(server: &mut Process, limit: Duration) -> ServerSummary {
    server.signal("INT");
    let status = server.wait_timeout(limit).unwrap_or_else(|| {
        panic!(
            "hil-server still running {limit:?} after SIGINT\n{}",
            server.logs()
        )
    });
    assert!(
        status.success(),
        "hil-server exited with {status}\n{}",
        server.logs()
    );
    ServerSummary::parse(&server.stdout())
        .unwrap_or_else(|| panic!("no exit summary from hil-server\n{}", server.logs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_server_summary_parses() {
        let text = "simulated 9.620 s in 2.434 s wall (3.95× real time), 2405 cycles, 1408 lockstep answers\n\
            firmware  udpin:127.0.0.1:53746        frames in     1995, out     3512; bytes in 80311 (skipped 96); CRC errors 2, seq lost 0, unknown ids 0, decode errors 0\n\
            gcs0      udpout:127.0.0.1:53747       frames in        7, out     2545; bytes in 231 (skipped 0); CRC errors 0, seq lost 0, unknown ids 0, decode errors 0\n\
            faults: 3 (answer timeouts 1, stale 0, CRC errors 2, seq lost 0); 2039 frames not delivered\n\
            recorded 28930 messages on 41 channels to run.mcap (1517718 bytes)\n";
        let summary = ServerSummary::parse(text).expect("parses");
        assert_eq!(summary.cycles, 2405);
        assert_eq!(summary.lockstep_answers, 1408);
        assert!((summary.sim_time_s - 9.62).abs() < 1e-9);
        assert_eq!(summary.link("firmware").frames_in, 1995);
        assert_eq!(summary.link("gcs0").frames_out, 2545);
        let firmware = summary.link("firmware");
        assert_eq!((firmware.crc_errors, firmware.bytes_skipped), (2, 96));
        assert_eq!(summary.fault("CRC errors"), 2);
        assert_eq!(summary.fault("answer timeouts"), 1);
        assert_eq!(summary.recorded, Some((28930, 41)));
        assert_eq!(ServerSummary::parse("hil-server: port in use\n"), None);
    }
}
