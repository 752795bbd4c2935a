//! # end-to-end
//!
//! Helpers for the cross-process tests in `tests/tests/`: locating the workspace's binaries, picking free
//! loopback ports, and running child processes ([`gcs_cli::process`]) that are stopped by PID when the test
//! lets go of them; [`gcs`] is the tests' ground station, [`proxy`] puts faults between processes,
//! [`noise`] is what a stray sender throws at a port, [`px4`] runs real PX4 SITL, [`slurm`] a real
//! single-node Slurm, [`terminal`] a real terminal; [`Loopback`] is hil-server and the reference firmware flying
//! each other.
//!
//! The binaries are built by `cargo build --workspace --bins` (the README's test command does it first); the
//! Python tools live in the pinned venv `.venv/` that `scripts/python-env.sh` creates (the README's test
//! command runs it first).

pub mod gcs;
pub mod noise;
pub mod proxy;
pub mod px4;
pub mod slurm;
pub mod terminal;

use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

pub use firmware::RunSummary as FirmwareSummary;
pub use gcs_cli::Signal;
use gcs_cli::{ChildProcess, sibling_binary};
use hil_server::LinkSummary;
pub use hil_server::ServerSummary;
use serde::de::DeserializeOwned;
use serde_json::Value;

/// `hil-firmware` with `airframe`, flying a server's `udpin` firmware port on loopback and sending its
/// ground-station traffic through the server (`--gcs none`). Its wall-clock HIL_SENSOR failsafe (default
/// 0.5 s) also fires when the firmware itself was descheduled on a loaded machine (see the report of
/// issue 7); lockstep needs no such guard, so it is 3 s here.
pub fn start_reference_firmware(airframe: &str, server_port: u16, dir: &Path) -> Process {
    Process::start(
        "hil-firmware",
        &strings(&[
            "--airframe",
            airframe,
            "--sim",
            &format!("udpout:127.0.0.1:{server_port}"),
            "--gcs",
            "none",
            "--sensor-timeout-s",
            "3",
        ]),
        dir,
    )
}

/// Wall-clock limit for a [`Loopback`] server to finish after SIGINT.
pub const LOOPBACK_STOP_LIMIT: Duration = Duration::from_secs(20);

/// hil-server and the reference firmware flying each other over UDP loopback.
pub struct Loopback {
    /// The server (its logs, its PID).
    pub server: Process,
    /// The firmware (its logs); killed by PID when the test ends.
    pub firmware: Process,
}

impl Loopback {
    /// Starts the server (GCS link `udpout:127.0.0.1:gcs_port`, `--speed speed`, plus `extra` flags) and the
    /// firmware, which sends its ground-station traffic through the server (`--gcs none`).
    pub fn start(dir: &Path, gcs_port: u16, speed: &str, extra: &[String]) -> Loopback {
        let firmware_port = free_udp_port();
        let airframe = fixture("airframes/iris-x.toml").display().to_string();
        let mut server_args = strings(&[
            "--airframe",
            &airframe,
            "--firmware",
            &format!("udpin:127.0.0.1:{firmware_port}"),
            "--gcs",
            &format!("udpout:127.0.0.1:{gcs_port}"),
            "--speed",
            speed,
        ]);
        server_args.extend_from_slice(extra);
        let server = Process::start_with_summary("hil-server", &server_args, dir);
        let firmware = start_reference_firmware(&airframe, firmware_port, dir);
        Loopback { server, firmware }
    }

    /// Stops the server with SIGINT and returns its exit summary.
    pub fn stop(&mut self) -> ServerSummary {
        let summary = stop_with_summary(&mut self.server, LOOPBACK_STOP_LIMIT);
        println!(
            "hil-server exit summary:\n{}",
            self.server.stdout().trim_end()
        );
        summary
    }
}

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

/// Path of a workspace binary in the same target directory as the running test ([`sibling_binary`]).
pub fn binary(name: &str) -> PathBuf {
    sibling_binary(name).unwrap_or_else(|e| panic!("{e:#}"))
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
    gcs_cli::free_udp_port().expect("a free UDP port on loopback")
}

/// A TCP port on 127.0.0.1 for a child process to bind ([`gcs_cli::ports`]).
pub fn free_tcp_port() -> u16 {
    gcs_cli::free_tcp_port().expect("a free TCP port on loopback")
}

/// Owned copies of `args`, for [`Process::start`].
pub fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| (*s).to_string()).collect()
}

/// How long a test's child gets to exit after SIGTERM when the test lets go of it, before SIGKILL.
const STOP_GRACE: Duration = Duration::from_secs(5);

/// A child process of a test ([`ChildProcess`]), stopped by PID when dropped; its stdout and stderr go to
/// files kept for diagnostics, and, when started with [`Process::start_with_summary`], its JSON exit
/// summary to a third. Its methods panic, with the child's logs where they help, instead of returning
/// errors.
pub struct Process {
    child: ChildProcess,
    summary_json: Option<PathBuf>,
}

impl Process {
    /// Starts workspace binary `name` with `args`, logging into `log_dir`.
    pub fn start(name: &str, args: &[String], log_dir: &Path) -> Process {
        let mut command = Command::new(binary(name));
        command.args(args);
        Process::spawn(name, command, log_dir)
    }

    /// Starts workspace binary `name` (`hil-server`, `hil-firmware`) with `args` and `--summary-json` to a
    /// file in `log_dir`, logging into `log_dir`; [`Process::summary`] reads the summary once it has exited.
    pub fn start_with_summary(name: &str, args: &[String], log_dir: &Path) -> Process {
        let json = log_dir.join(format!("{name}-{}.summary.json", unique_suffix()));
        let mut command = Command::new(binary(name));
        command.args(args).arg("--summary-json").arg(&json);
        let mut process = Process::spawn(name, command, log_dir);
        process.summary_json = Some(json);
        process
    }

    /// Starts `command` (any program: a Python tool, socat, …) under the label `name`, logging into `log_dir`.
    pub fn spawn(name: &str, command: Command, log_dir: &Path) -> Process {
        let stdout = log_dir.join(format!("{name}-{}.stdout", unique_suffix()));
        let stderr = stdout.with_extension("stderr");
        let child = ChildProcess::spawn(name, command, &stdout, &stderr)
            .unwrap_or_else(|e| panic!("{e:#}"))
            .with_stop_grace(STOP_GRACE);
        Process {
            child,
            summary_json: None,
        }
    }

    /// The JSON exit summary it wrote (panics, with its logs, when it was not started with
    /// [`Process::start_with_summary`] or wrote none that reads as a `T`).
    pub fn summary<T: DeserializeOwned>(&self) -> T {
        let path = self
            .summary_json
            .as_ref()
            .unwrap_or_else(|| panic!("{} was not started with --summary-json", self.child.name()));
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| {
            panic!(
                "no exit summary from {} in {} ({e})\n{}",
                self.child.name(),
                path.display(),
                self.logs()
            )
        });
        serde_json::from_str(&text).unwrap_or_else(|e| {
            panic!(
                "{}'s exit summary {} does not read ({e}):\n{text}",
                self.child.name(),
                path.display()
            )
        })
    }

    /// The child's PID.
    pub fn pid(&self) -> u32 {
        self.child.pid()
    }

    /// Sends `signal` (e.g. [`Signal::INT`], [`Signal::KILL`]) to the child.
    pub fn signal(&self, signal: Signal) {
        self.child
            .signal(signal)
            .unwrap_or_else(|e| panic!("{e:#}"));
    }

    /// Waits up to `timeout` for the child to exit; `None` if it is still running.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        self.child
            .wait_timeout(timeout)
            .unwrap_or_else(|e| panic!("{e:#}"))
    }

    /// Whether the child is still running.
    pub fn is_running(&mut self) -> bool {
        self.child
            .exit_status()
            .unwrap_or_else(|e| panic!("{e:#}"))
            .is_none()
    }

    /// What the child printed to stdout so far.
    pub fn stdout(&self) -> String {
        std::fs::read_to_string(self.child.stdout_log()).unwrap_or_default()
    }

    /// What the child printed to stderr so far.
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(self.child.stderr_log()).unwrap_or_default()
    }

    /// Both logs, labelled, for assertion messages.
    pub fn logs(&self) -> String {
        let name = self.child.name();
        format!(
            "--- {name} stdout ---\n{}\n--- {name} stderr ---\n{}",
            self.stdout(),
            self.stderr()
        )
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

/// The link `name` (`firmware`, `gcs0`, …) of a server's summary (panics, with the summary, when it has none).
pub fn summary_link<'a>(summary: &'a ServerSummary, name: &str) -> &'a LinkSummary {
    summary
        .links
        .iter()
        .find(|l| l.name == name)
        .unwrap_or_else(|| panic!("no link {name} in the server's summary: {summary:?}"))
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

/// Runs tests/python/gcs.py's `command` (`flight`, `hover`, `listen`) against a server's ground-station
/// link on UDP `port`, with `args`, to its end (panicking with its logs after `limit`).
pub fn run_gcs_script(
    command: &str,
    port: u16,
    args: &[&str],
    dir: &Path,
    limit: Duration,
) -> Process {
    let port = port.to_string();
    let args = [&[command, "--port", port.as_str()], args].concat();
    run_python("gcs.py", &strings(&args), dir, limit)
}

/// Reads the MCAP recording `record` with Python's `mcap` (tests/python/mcap_check.py): its `RESULT`.
pub fn mcap_check(record: &Path, dir: &Path, limit: Duration) -> Value {
    let reader = run_python("mcap_check.py", &[record.display().to_string()], dir, limit);
    script_result(&reader)
}

/// Asserts that a tests/python script ran to its end: its `RESULT` has no `error` (the script gave up).
pub fn assert_script_finished(result: &Value, process: &Process) {
    assert!(
        result["error"].is_null(),
        "the script gave up: {}\n{result:#}\n{}",
        result["error"],
        process.logs()
    );
}

/// A finished `hil-gcs bench` run: its exit code, the process (its output and logs) and its report's
/// summary.json, or why that could not be read.
pub struct BenchRun {
    /// The bench's exit code (−1 when a signal ended it).
    pub code: i32,
    /// The finished process.
    pub process: Process,
    /// summary.json, parsed; or the read or parse error, naming the file.
    pub summary: Result<Value, String>,
}

impl BenchRun {
    /// summary.json, panicking with why it is missing or unreadable and the bench's logs.
    pub fn summary(&self) -> &Value {
        self.summary
            .as_ref()
            .unwrap_or_else(|e| panic!("{e}\n{}", self.process.logs()))
    }
}

/// Runs `hil-gcs bench --out OUT ARGS…` to its end (panicking with its logs after `limit`).
pub fn run_bench(out: &Path, args: &[&str], limit: Duration) -> BenchRun {
    let mut command = Command::new(binary("hil-gcs"));
    command.arg("bench").arg("--out").arg(out).args(args);
    let mut process = Process::spawn("hil-gcs", command, out.parent().expect("out has a parent"));
    let status = process
        .wait_timeout(limit)
        .unwrap_or_else(|| panic!("hil-gcs bench did not finish\n{}", process.logs()));
    let path = out.join("summary.json");
    let summary = std::fs::read_to_string(&path)
        .map_err(|e| format!("{}: {e}", path.display()))
        .and_then(|json| {
            serde_json::from_str(&json).map_err(|e| format!("{}: {e}", path.display()))
        });
    BenchRun {
        code: status.code().unwrap_or(-1),
        process,
        summary,
    }
}

/// The number of `value` at `pointer` (e.g. `/hold/samples`), panicking with the whole value otherwise.
pub fn number(value: &Value, pointer: &str) -> f64 {
    value
        .pointer(pointer)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("no number at {pointer} in {value:#}"))
}

/// Stops a process started with [`Process::start_with_summary`] with SIGINT (the server finishes its
/// recording first), waits up to `limit` for it to exit successfully, and returns its JSON exit summary
/// ([`ServerSummary`] of `hil-server`, [`FirmwareSummary`] of `hil-firmware`).
pub fn stop_with_summary<T: DeserializeOwned>(process: &mut Process, limit: Duration) -> T {
    process.signal(Signal::INT);
    let status = process.wait_timeout(limit).unwrap_or_else(|| {
        panic!(
            "{} still running {limit:?} after SIGINT\n{}",
            process.child.name(),
            process.logs()
        )
    });
    assert!(
        status.success(),
        "{} exited with {status}\n{}",
        process.child.name(),
        process.logs()
    );
    process.summary()
}
