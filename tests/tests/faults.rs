//! Fault tolerance end to end (issue 7): `hil-server` and `hil-firmware` as child processes, faults put in
//! between them, and what the server, the ground station and the recording make of it.
//!
//! - the firmware killed mid-flight and restarted, over UDP and over TCP; a firmware whose first
//!   HIL_ACTUATOR_CONTROLS comes before the first HIL_SENSOR of the server's fresh clock;
//! - 5 % loss, duplication and reordering both ways on UDP (lockstep neither deadlocks nor double-steps);
//! - garbage bytes, truncated and corrupted frames on the UDP firmware link, the UDP ground-station link,
//!   the TCP firmware link and a serial firmware link (two pty pairs and a relay);
//! - non-finite and out-of-range actuator values from a scripted firmware;
//! - SIGINT and SIGKILL while recording;
//! - strangers (issue 17): 10⁵ random datagrams and 10⁵ random valid-CRC frames at the firmware port and at
//!   every ground-station port, 200 extra TCP connections to the firmware port, TCP ground stations that
//!   never read at `--speed 5`, 20,000 strangers at a `udpout` port, extreme sim-control values, SIGINT in
//!   a freewheel at the largest accepted speed and a speed beyond it. Each checks the flight held (truth in
//!   the hover band, no reset, no failsafe, still armed) or the refusal was answered. These take
//!   [`end_to_end::one_flight_at_a_time`]: each loads both cores.
//!
//! Every check is a count or a bound; wall-clock limits only decide when to give up. Each test prints its
//! counts (frames checked, faults injected, frames lost). Run `cargo build --workspace --bins` first.

#![allow(
    clippy::await_holding_lock,
    reason = "the flight lock keeps the other test threads' flights off; each test takes it once, at its \
              start, on a runtime of its own, so nothing awaited here waits on it"
)]

use std::collections::BTreeMap;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use end_to_end::gcs::{Gcs, TruthSample};
use end_to_end::proxy::{DirectionStats, Faults, Injecting, SerialRelay, TcpRelay, UdpProxy};
use end_to_end::{
    FirmwareSummary, Process, ServerSummary, Signal, fixture, free_tcp_port, free_udp_port,
    pty_pair, stop_with_summary, strings, summary_link,
};
use gcs_cli::TAKEOFF_HEIGHT_M;
use mavlink::dialects::common::{
    HIL_ACTUATOR_CONTROLS_DATA, HilActuatorControlsFlags, MavMessage, MavModeFlag,
};
use protocol::Address;
use protocol::frame::FrameEncoder;
use protocol::link::{Link, LinkEvent, LinkOptions};
use protocol::mapping::{self, HeartbeatKind};
use tempfile::TempDir;

/// Band a hover must stay in while faults are injected ("altitude holds").
const HOVER_BAND_M: (f64, f64) = (TAKEOFF_HEIGHT_M - 0.5, TAKEOFF_HEIGHT_M + 0.5);
/// IMU period at the server's default 250 Hz, µs.
const IMU_PERIOD_US: u64 = 4000;
/// Truth samples the ground station gets per simulated second (DEBUG_VECT at 50 Hz).
const TRUTH_HZ: usize = 50;

/// Give-up limits (wall clock): never a pass/fail criterion.
const STARTUP_LIMIT: Duration = Duration::from_secs(20);
const FLIGHT_LIMIT: Duration = Duration::from_secs(60);
const EXIT_LIMIT: Duration = Duration::from_secs(20);

// ---- running the bench --------------------------------------------------------------------------------

/// Truth over a window of simulated time while hovering.
struct Window {
    /// Samples asked for.
    wanted: usize,
    /// Samples that came (fewer if the run gave up).
    samples: usize,
    /// Samples outside [`HOVER_BAND_M`].
    outside: usize,
    /// The first of those.
    first_outside: Option<TruthSample>,
}

impl Window {
    /// The window of `samples`, which wanted `wanted` of them.
    fn of(samples: &[TruthSample], wanted: usize) -> Window {
        let (low, high) = HOVER_BAND_M;
        let mut outside = samples
            .iter()
            .filter(|s| !(low..=high).contains(&s.altitude_m()));
        let first_outside = outside.next().copied();
        Window {
            wanted,
            samples: samples.len(),
            outside: usize::from(first_outside.is_some()) + outside.count(),
            first_outside,
        }
    }
}

/// A server, its ground station and the temporary directory with logs and recording.
struct Bench {
    dir: TempDir,
    server: Process,
    /// Every firmware started, the running one last.
    firmware: Vec<Process>,
    gcs: Gcs,
    record: PathBuf,
}

impl Bench {
    /// Starts `hil-server --firmware <firmware> --gcs udpout:…` (recording) with `extra` flags, and a ground
    /// station on its GCS port.
    async fn start(firmware: &str, extra: &[&str]) -> Bench {
        let dir = tempfile::tempdir().expect("temp dir");
        let gcs = Gcs::listen().await;
        let gcs_port = gcs.port();
        let record = dir.path().join("run.mcap");
        let mut args = strings(&[
            "--firmware",
            firmware,
            "--gcs",
            &format!("udpout:127.0.0.1:{gcs_port}"),
            "--record",
            &record.display().to_string(),
        ]);
        args.extend(strings(extra));
        let server = Process::start_with_summary("hil-server", &args, dir.path());
        Bench {
            dir,
            server,
            firmware: Vec::new(),
            gcs,
            record,
        }
    }

    /// [`Bench::start`] with the reference firmware on simulator link `firmware`, once both the simulator
    /// and the firmware are heard.
    async fn with_firmware(server: &str, firmware: &str, extra: &[&str]) -> Bench {
        let mut bench = Bench::start(server, extra).await;
        bench.start_firmware(firmware);
        bench.wait_heartbeats().await;
        bench
    }

    /// [`Bench::over_udp_at`] a free port.
    async fn over_udp(extra: &[&str]) -> Bench {
        Bench::over_udp_at(free_udp_port(), extra).await
    }

    /// [`Bench::with_firmware`] over UDP on `port`: the server listens, the firmware sends to it.
    async fn over_udp_at(port: u16, extra: &[&str]) -> Bench {
        let (server, firmware) = (
            format!("udpin:127.0.0.1:{port}"),
            format!("udpout:127.0.0.1:{port}"),
        );
        Bench::with_firmware(&server, &firmware, extra).await
    }

    /// Sends the simulator sim-control `command` with `params` (COMMAND_LONG to its component): the result
    /// it answered.
    async fn sim_command(
        &self,
        command: mavlink::dialects::common::MavCmd,
        params: [f32; 7],
    ) -> mavlink::dialects::common::MavResult {
        self.gcs
            .session()
            .command(1, protocol::ids::SIM_COMPONENT_ID, command, params)
            .await
            .unwrap_or_else(|e| panic!("{e:#}\n{}", self.logs()))
    }

    /// How many truth samples and texts the ground station has received so far (where a test's own
    /// window starts).
    fn received_so_far(&self) -> (usize, usize) {
        let received = self.gcs.received();
        (received.truth.len(), received.texts.len())
    }

    /// Starts the reference firmware on simulator link `sim`, its ground-station traffic through the server.
    fn start_firmware(&mut self, sim: &str) {
        let airframe = fixture("airframes/iris-x.toml").display().to_string();
        let args = strings(&["--airframe", &airframe, "--sim", sim, "--gcs", "none"]);
        self.firmware.push(Process::start_with_summary(
            "hil-firmware",
            &args,
            self.dir.path(),
        ));
    }

    /// SIGKILLs the running firmware and waits for it to be gone.
    fn kill_firmware(&mut self) {
        let firmware = self.firmware.last_mut().expect("a firmware");
        firmware.signal(Signal::KILL);
        assert!(firmware.wait_timeout(EXIT_LIMIT).is_some(), "SIGKILL");
    }

    /// The ends of the server's and the firmware's logs and the latest texts, for failure messages.
    fn logs(&self) -> String {
        let texts = &self.gcs.received().texts;
        let mut logs = format!(
            "--- last STATUSTEXTs ---\n{}\n{}",
            texts[texts.len().saturating_sub(10)..].join("\n"),
            tail(&self.server.logs(), 40)
        );
        if let Some(firmware) = self.firmware.last() {
            logs.push('\n');
            logs.push_str(&tail(&firmware.logs(), 20));
        }
        logs
    }

    /// Waits for the heartbeats of the simulator and the firmware.
    async fn wait_heartbeats(&mut self) {
        let seen = self.gcs.session().wait_for_vehicle(STARTUP_LIMIT).await;
        seen.unwrap_or_else(|e| panic!("{e}\n{}", self.logs()));
    }

    /// Simulated time of the latest truth sample, s.
    fn sim_s(&self) -> f64 {
        self.gcs
            .received()
            .truth
            .last()
            .map_or(0.0, |s| s.time_usec as f64 * 1e-6)
    }

    /// Arms (retrying while the firmware is not ready), as `hil-gcs` does.
    async fn arm(&mut self) {
        let armed = self.gcs.flight().arm().await;
        armed.unwrap_or_else(|e| panic!("{e:#}\n{}", self.logs()));
        println!("  armed at simulated t = {:.2} s", self.sim_s());
    }

    /// Takes off as `hil-gcs` does (to the firmware's default height, held); returns the latest truth.
    async fn climb(&mut self) -> TruthSample {
        let took_off = self.sim_s();
        let held = self.gcs.flight().takeoff().await;
        held.unwrap_or_else(|e| panic!("{e:#}\n{}", self.logs()));
        let reached = self.gcs.received().truth.last().copied().expect("truth");
        println!(
            "  take-off from simulated t = {took_off:.2} s, {TAKEOFF_HEIGHT_M} m held at {:.2} s",
            reached.time_usec as f64 * 1e-6
        );
        reached
    }

    /// Arms, takes off and waits for the take-off height.
    async fn fly(&mut self) -> TruthSample {
        self.arm().await;
        self.climb().await
    }

    /// Collects `seconds` of simulated truth from now on.
    async fn hover_window(&mut self, seconds: usize) -> Window {
        let from = self.gcs.received().truth.len();
        let samples = self
            .gcs
            .collect_truth(from, seconds * TRUTH_HZ, FLIGHT_LIMIT)
            .await;
        Window::of(&samples, seconds * TRUTH_HZ)
    }

    /// Checks the hover of `window` stayed in its band for the whole window.
    fn assert_held(&self, window: &Window) {
        assert!(
            window.samples >= window.wanted && window.outside == 0,
            "hover did not hold: {} of {} samples (of {} wanted) outside {HOVER_BAND_M:?} m, first {:?}\n{}",
            window.outside,
            window.samples,
            window.wanted,
            window.first_outside,
            self.logs()
        );
    }

    /// SIGINT to the running firmware, wait for its exit, read its summary.
    fn stop_firmware(&mut self) -> FirmwareSummary {
        let firmware = self.firmware.last_mut().expect("a firmware");
        stop_with_summary(firmware, EXIT_LIMIT)
    }

    /// SIGINT, wait for the exit, read the summary.
    fn stop(&mut self) -> ServerSummary {
        let summary = stop_with_summary(&mut self.server, EXIT_LIMIT);
        for process in std::iter::once(&self.server).chain(&self.firmware) {
            assert!(!process.stderr().contains("panicked"), "{}", process.logs());
        }
        println!("  server summary: {summary:?}");
        summary
    }
}

/// The last `lines` lines of `text`.
fn tail(text: &str, lines: usize) -> String {
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .expect("clock after 1970")
}

fn file_len(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

// ---- reading the recording ----------------------------------------------------------------------------

/// The number right after `label` (spaces skipped).
fn number_after(text: &str, label: &str) -> Option<f64> {
    let rest = text[text.find(label)? + label.len()..].trim_start();
    let end = rest
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(rest.len());
    rest[..end].parse().ok()
}

/// What a (possibly cut-off) recording holds, read with `mcap::MessageStream` up to its first error.
#[derive(Debug, Default)]
struct Recording {
    messages: u64,
    per_topic: BTreeMap<String, u64>,
    /// Publish time (wall ns since the epoch) and log time (simulated ns) of the last message read.
    last_publish_ns: u64,
    last_log_ns: u64,
    /// The first error, if the stream did not read to its end.
    error: Option<String>,
    /// JSON payloads of `/events` and `/motors`, with their log times.
    events: Vec<String>,
    motors: Vec<(u64, String)>,
    /// Log time and `time_s` (the current clock's simulated time) of each `/truth/state`: one per cycle.
    truth: Vec<(u64, f64)>,
}

fn read_recording(path: &Path) -> Recording {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut recording = Recording::default();
    let stream = match mcap::MessageStream::new(&bytes) {
        Ok(stream) => stream,
        Err(e) => {
            recording.error = Some(e.to_string());
            return recording;
        }
    };
    for message in stream {
        let message = match message {
            Ok(message) => message,
            Err(e) => {
                recording.error = Some(e.to_string());
                break;
            }
        };
        recording.messages += 1;
        let topic = message.channel.topic.clone();
        *recording.per_topic.entry(topic.clone()).or_default() += 1;
        recording.last_publish_ns = recording.last_publish_ns.max(message.publish_time);
        recording.last_log_ns = recording.last_log_ns.max(message.log_time);
        let text = || String::from_utf8_lossy(&message.data).into_owned();
        match topic.as_str() {
            "/events" => recording.events.push(text()),
            "/motors" => recording.motors.push((message.log_time, text())),
            "/truth/state" => {
                let time_s = number_after(&text(), "\"time_s\":").expect("time_s");
                recording.truth.push((message.log_time, time_s));
            }
            _ => {}
        }
    }
    recording
}

// ---- 1. firmware killed mid-flight ----------------------------------------------------------------------

/// Kills the flying firmware, checks the server reports it and records on, restarts the firmware on the
/// same server address and flies again.
async fn firmware_killed_mid_flight(tcp: bool) {
    let (server_addr, firmware_addr, loss_text) = if tcp {
        let port = free_tcp_port();
        (
            format!("tcpin:127.0.0.1:{port}"),
            format!("tcpout:127.0.0.1:{port}"),
            "firmware disconnected",
        )
    } else {
        let port = free_udp_port();
        (
            format!("udpin:127.0.0.1:{port}"),
            format!("udpout:127.0.0.1:{port}"),
            "firmware lost",
        )
    };
    println!("firmware killed mid-flight on {server_addr}");
    let mut bench = Bench::with_firmware(&server_addr, &firmware_addr, &["--speed", "max"]).await;
    bench.fly().await;

    let texts = bench.gcs.received().texts.len();
    bench.kill_firmware();
    let killed_at_truth = bench.gcs.received().truth.len();
    let report = bench
        .gcs
        .wait_text(loss_text, texts, STARTUP_LIMIT)
        .await
        .unwrap_or_else(|| {
            panic!(
                "no '{loss_text}' STATUSTEXT; texts {:?}\n{}",
                &bench.gcs.received().texts[texts..],
                bench.logs()
            )
        });
    println!("  GCS got: {report}");
    assert!(bench.server.is_running(), "{}", bench.logs());
    assert!(
        bench.server.stderr().contains(loss_text),
        "server log does not name the loss\n{}",
        bench.logs()
    );

    // The recording goes on without a firmware: wait for the next flush to make the file grow.
    let size = file_len(&bench.record);
    let grew = bench
        .gcs
        .wait_until(STARTUP_LIMIT, |_| file_len(&bench.record) > size)
        .await;
    assert!(grew, "recording stopped growing at {size} bytes");
    let grown = file_len(&bench.record);

    let texts = bench.gcs.received().texts.len();
    bench.start_firmware(&firmware_addr);
    let reconnected = bench
        .gcs
        .wait_text("firmware reconnected", texts, STARTUP_LIMIT)
        .await
        .unwrap_or_else(|| panic!("no reconnect report\n{}", bench.logs()));
    println!("  GCS got: {reconnected}");
    let again = bench.fly().await;
    assert!(bench.server.is_running());

    let summary = bench.stop();
    assert_eq!(summary.faults.firmware_lost, 1, "{summary:?}");
    assert_eq!(summary.faults.reconnects, 1, "{summary:?}");
    let recorded = summary.record.as_ref().expect("recording summary").messages;
    let recording = read_recording(&bench.record);
    assert_eq!(recording.error, None);
    assert_eq!(recording.messages, recorded);
    for needle in [loss_text, "firmware reconnected"] {
        assert!(
            recording.events.iter().any(|e| e.contains(needle)),
            "/events lacks '{needle}'"
        );
    }
    println!(
        "  counts: {} GCS frames checked, {} truth samples ({} before the kill, flew again to {:.2} m), \
         faults injected 1 (SIGKILL), firmware lost {}, reconnects {}; recording {} → {} bytes while no \
         firmware, {} messages recorded",
        bench.gcs.received().frames,
        bench.gcs.received().truth.len(),
        killed_at_truth,
        again.altitude_m(),
        summary.faults.firmware_lost,
        summary.faults.reconnects,
        size,
        grown,
        recording.messages
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn firmware_killed_mid_flight_over_udp_reconnects_and_flies_again() {
    firmware_killed_mid_flight(false).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn firmware_killed_mid_flight_over_tcp_reconnects_and_flies_again() {
    firmware_killed_mid_flight(true).await;
}

// ---- 2. loss, duplication and reordering ------------------------------------------------------------------

/// One `/motors` record: its log time, the answer's `time_usec` and the server's verdict.
fn motor_verdicts(recording: &Recording) -> Vec<(u64, u64, String)> {
    recording
        .motors
        .iter()
        .map(|(log_ns, json)| {
            let time = number_after(json, "\"time_usec\":").expect("time_usec") as u64;
            let verdict = json
                .split("\"verdict\":\"")
                .nth(1)
                .and_then(|rest| rest.split('"').next())
                .expect("verdict")
                .to_owned();
            (*log_ns, time, verdict)
        })
        .collect()
}

/// No step counted twice: every cycle is in /truth/state, each one IMU period after the one before on its
/// clock (the firmware connecting restarts it once); the applied answers answer consecutive HIL_SENSORs;
/// every cycle is either freewheel (before the first applied answer) or one applied answer; and the
/// simulated time is cycles × period. Also checks the recording's duplicate and stale verdicts against the
/// summary's counts. Returns the freewheel cycles.
fn assert_one_step_per_answer(record: &Path, summary: &ServerSummary) -> u64 {
    let recording = read_recording(record);
    assert_eq!(recording.error, None);
    assert_eq!(recording.truth.len() as u64, summary.cycles);
    let period_s = IMU_PERIOD_US as f64 * 1e-6;
    let restarts = recording
        .truth
        .windows(2)
        .filter(|w| (w[1].1 - w[0].1 - period_s).abs() > 1e-9)
        .inspect(|w| assert!((w[1].1 - period_s).abs() < 1e-9, "clock jump {w:?}"))
        .count();
    assert!(restarts <= 1, "{restarts} clock restarts");
    let verdicts = motor_verdicts(&recording);
    let applied: Vec<(u64, u64)> = verdicts
        .iter()
        .filter(|(_, _, v)| v == "applied")
        .map(|(log_ns, t, _)| (*log_ns, *t))
        .collect();
    assert_eq!(applied.len() as u64, summary.lockstep_answers);
    let (first_log_ns, first) = *applied.first().expect("applied answers");
    for (i, (_, t)) in applied.iter().enumerate() {
        assert_eq!(
            *t,
            first + i as u64 * IMU_PERIOD_US,
            "applied answer {i} out of step"
        );
    }
    let count = |verdict: &str| verdicts.iter().filter(|(_, _, v)| v == verdict).count() as u64;
    assert_eq!(count("duplicate"), summary.faults.duplicate_answers);
    // Recorded "stale": older answers in lockstep (faults) and before it (freewheel, not faults).
    assert_eq!(
        count("stale"),
        summary.faults.stale_answers + summary.freewheel_answers
    );
    let freewheel = recording
        .truth
        .iter()
        .filter(|(log_ns, _)| *log_ns <= first_log_ns)
        .count() as u64;
    let stepped = freewheel + summary.lockstep_answers;
    assert!(
        summary.cycles == stepped || summary.cycles + 1 == stepped,
        "{} cycles, {freewheel} freewheel + {} answers",
        summary.cycles,
        summary.lockstep_answers
    );
    let expected_s = summary.cycles as f64 * period_s;
    assert!(
        (summary.sim_time_s - expected_s).abs() <= period_s,
        "simulated {} s for {} cycles",
        summary.sim_time_s,
        summary.cycles
    );
    freewheel
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_survives_loss_duplication_and_reordering() {
    let faults = Faults {
        loss: 0.05,
        duplicate: 0.05,
        reorder: 0.05,
        ..Faults::default()
    };
    let server_port = free_udp_port();
    let proxy = UdpProxy::start(server_port, Faults::default(), 2024);
    println!("5 % loss, duplication, reordering both ways on udpin:127.0.0.1:{server_port}");
    let mut bench = Bench::with_firmware(
        &format!("udpin:127.0.0.1:{server_port}"),
        &format!("udpout:127.0.0.1:{}", proxy.port()),
        &["--speed", "max", "--answer-timeout-ms", "100"],
    )
    .await;
    // Arming needs the vehicle at rest for a while, and the reference firmware's at-rest detection does
    // not survive repeated HIL_SENSORs (see the report): arm on a clean link, fly with the faults.
    bench.arm().await;
    proxy.set_faults(faults);
    bench.climb().await;
    let window = bench.hover_window(2).await;
    bench.assert_held(&window);
    let injected = proxy.stats();
    let summary = bench.stop();
    println!("  {injected}");
    let (up, down) = (injected.to_upstream, injected.to_client);
    for (name, d) in [("to server", up), ("to firmware", down)] {
        assert!(
            d.dropped > 0 && d.duplicated > 0 && d.reordered > 0,
            "{name}: {d}"
        );
    }

    // Lockstep timeouts come only from lost datagrams (an answer or its HIL_SENSOR, or a resend).
    assert!(summary.faults.answer_timeouts > 0, "{summary:?}");
    assert!(
        summary.faults.answer_timeouts <= up.dropped + down.dropped,
        "{} timeouts but only {} datagrams dropped",
        summary.faults.answer_timeouts,
        up.dropped + down.dropped
    );
    // Extra answers come from duplicated answers, duplicated HIL_SENSORs (answered twice) and resends.
    let extra = summary.faults.duplicate_answers + summary.faults.stale_answers;
    assert!(extra > 0, "{summary:?}");
    assert!(
        extra <= up.duplicated + down.duplicated + summary.faults.answer_timeouts,
        "{extra} duplicate/stale answers from {} + {} duplicates and {} resends",
        up.duplicated,
        down.duplicated,
        summary.faults.answer_timeouts
    );
    assert_eq!(summary.faults.unexpected_answers, 0, "{summary:?}");

    let freewheel = assert_one_step_per_answer(&bench.record, &summary);
    // Truth on the (clean) GCS link moves forward only, but for the one restart of the clock when the
    // firmware connects (truth the server published in freewheel before that comes first, if any).
    let truth = &bench.gcs.received().truth;
    let backwards: Vec<_> = truth
        .windows(2)
        .filter(|w| w[0].time_usec >= w[1].time_usec)
        .map(|w| (w[0].time_usec, w[1].time_usec))
        .collect();
    assert!(
        backwards.len() <= 1 && backwards.iter().all(|(_, to)| *to <= 5 * IMU_PERIOD_US),
        "truth went back or repeated other than at the restart: {backwards:?}"
    );

    let (fw_in, fw_out) = {
        let firmware = summary_link(&summary, "firmware");
        (firmware.frames_in, firmware.frames_out)
    };
    println!(
        "  counts: {} frames checked by the server from the firmware ({} sent to it), {} faults injected; \
         frames lost: {} dropped by the proxy, server saw seq lost {}; answer timeouts {}, duplicate {}, \
         stale {}, unexpected {}; {} cycles = {freewheel} freewheel + {} applied answers, simulated {:.3} s",
        fw_in,
        fw_out,
        up.injected() + down.injected(),
        up.dropped + down.dropped,
        summary.faults.seq_lost,
        summary.faults.answer_timeouts,
        summary.faults.duplicate_answers,
        summary.faults.stale_answers,
        summary.faults.unexpected_answers,
        summary.cycles,
        summary.lockstep_answers,
        summary.sim_time_s
    );
}

/// Sends sim control's LINK_FAULT (latency ms, loss fraction, direction 0 both ways) and checks it is
/// ACCEPTED.
async fn link_fault(bench: &mut Bench, latency_ms: f32, loss: f32) {
    use protocol::sim_control::CMD_LINK_FAULT;
    let params = [latency_ms, loss, 0.0, 0.0, 0.0, 0.0, 0.0];
    let result = bench.sim_command(CMD_LINK_FAULT, params).await;
    assert_eq!(
        result,
        mavlink::dialects::common::MavResult::MAV_RESULT_ACCEPTED,
        "LINK_FAULT {latency_ms} ms {loss}\n{}",
        bench.logs()
    );
}

/// Sim control's LINK_FAULT losing 20 % of the frames both ways on the UDP firmware link: the lockstep
/// resends cover the lost HIL_SENSORs and answers, the reference firmware takes off and hovers, and the
/// frames the fault dropped are counted apart from the link's own losses; no step is counted twice.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_percent_link_fault_loss_is_covered_by_the_resends_and_the_firmware_flies() {
    let _flight = end_to_end::one_flight_at_a_time();
    let mut bench = Bench::over_udp(&["--speed", "max", "--answer-timeout-ms", "20"]).await;
    bench.arm().await;
    link_fault(&mut bench, 0.0, 0.2).await;
    bench.climb().await;
    let window = bench.hover_window(2).await;
    bench.assert_held(&window);
    link_fault(&mut bench, 0.0, 0.0).await;
    let summary = bench.stop();
    let firmware = bench.stop_firmware();
    let dropped = summary.link_faults;
    let firmware_link = &firmware.links[0].stats;
    println!("  link faults: {dropped:?}; the firmware's simulator link: {firmware_link:?}");
    assert!(
        dropped.dropped_to_firmware > 0 && dropped.dropped_from_firmware > 0,
        "{dropped:?}"
    );
    assert_eq!(
        dropped.delayed_to_firmware + dropped.delayed_from_firmware,
        0
    );
    // Each lost HIL_SENSOR or answer is one timeout and one resend; nothing else times out.
    let timeouts = summary.faults.answer_timeouts;
    assert!(timeouts > 0, "{summary:?}");
    assert!(
        timeouts <= dropped.dropped_to_firmware + dropped.dropped_from_firmware,
        "{timeouts} timeouts for {dropped:?}"
    );
    // The server's link counted every frame the firmware sent before the fault dropped some: the fault's
    // drops are not the link's sequence losses. The firmware, downstream, sees the ones dropped to it.
    let server_link = &summary.links[0].stats;
    assert!(
        server_link.seq_lost * 10 < dropped.dropped_from_firmware,
        "{} lost on the link, {dropped:?}",
        server_link.seq_lost
    );
    assert!(
        firmware_link.seq_lost >= dropped.dropped_to_firmware / 2,
        "{firmware_link:?} {dropped:?}"
    );
    assert_one_step_per_answer(&bench.record, &summary);
}

/// Sim control's LINK_FAULT adding 10 ms both ways: each lockstep answer comes at least 20 ms of wall
/// time after its HIL_SENSOR left, so the simulation slows to at most one IMU period per 20 ms, and
/// lockstep still takes one step per answer (no timeout, no step counted twice); the hover holds.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn link_fault_latency_delays_each_answer_in_wall_time_and_lockstep_stays_one_step_per_answer()
{
    let _flight = end_to_end::one_flight_at_a_time();
    let mut bench = Bench::over_udp(&["--speed", "max"]).await;
    bench.fly().await;
    link_fault(&mut bench, 10.0, 0.0).await;
    let (wall_from, sim_from) = (std::time::Instant::now(), bench.sim_s());
    let window = bench.hover_window(1).await;
    let (wall_s, sim_s) = (wall_from.elapsed().as_secs_f64(), bench.sim_s() - sim_from);
    bench.assert_held(&window);
    link_fault(&mut bench, 0.0, 0.0).await;
    let summary = bench.stop();
    let cycles = sim_s / (IMU_PERIOD_US as f64 * 1e-6);
    println!(
        "  with 10 ms each way: {cycles:.0} cycles in {wall_s:.2} s wall; link faults {:?}",
        summary.link_faults
    );
    // A cycle cannot complete faster than the round trip the fault adds (plus the one in flight at each
    // end of the window).
    assert!(
        cycles <= wall_s / 0.020 + 2.0,
        "{cycles:.0} cycles in {wall_s:.3} s with 20 ms added per round trip"
    );
    let delayed = summary.link_faults;
    assert!(
        delayed.delayed_to_firmware > 0 && delayed.delayed_from_firmware > 0,
        "{delayed:?}"
    );
    assert_eq!(
        delayed.dropped_to_firmware + delayed.dropped_from_firmware,
        0
    );
    assert_eq!(summary.faults.answer_timeouts, 0, "{summary:?}");
    assert_one_step_per_answer(&bench.record, &summary);
}

// ---- 3. garbage, truncated and corrupted frames --------------------------------------------------------

/// Garbage ahead of 5 % of the frames each way, truncated copies ahead of 5 %, corrupted copies ahead of 5 %.
const GARBAGE: Faults = Faults {
    loss: 0.0,
    duplicate: 0.0,
    reorder: 0.0,
    garbage: 0.05,
    truncate: 0.05,
    corrupt: 0.05,
};

/// Sends `rounds` GCS heartbeats to the server's ground-station socket from a socket of its own, each
/// after its garbage (all three kinds, every round), paced by `interval`. Returns what was injected.
fn spray_gcs_link(target: std::net::SocketAddr, rounds: u32, interval: Duration) -> DirectionStats {
    let socket = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let mut encoder = FrameEncoder::new(gcs_cli::GCS_SYSTEM_ID, 191);
    let faults = Faults {
        garbage: 1.0,
        truncate: 1.0,
        corrupt: 1.0,
        ..Faults::default()
    };
    let mut stats = DirectionStats::default();
    for round in 0..rounds {
        let frame = encoder.encode(&mapping::heartbeat(HeartbeatKind::GroundStation));
        let injected = end_to_end::proxy::precede_with_faults(
            &frame.raw,
            &faults,
            u64::from(round),
            |bytes| {
                let _ = socket.send_to(bytes, target);
            },
        );
        stats.frames += 1;
        stats.garbage += injected.garbage;
        stats.garbage_bytes += injected.garbage_bytes;
        stats.truncated += injected.truncated;
        stats.corrupted += injected.corrupted;
        let _ = socket.send_to(&frame.raw, target);
        std::thread::sleep(interval);
    }
    stats
}

/// The firmware link a garbage test runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LinkKind {
    Udp,
    Tcp,
    /// Two socat pty pairs with [`SerialRelay`] between their inner ends. In lockstep like the others (real
    /// time over serial is tests/serial.rs; here a loaded machine must not decide the verdict).
    Serial,
}

/// What a garbage test keeps alive: the injector and, for serial, the pty pairs.
struct GarbageLink {
    injector: Box<dyn Injecting>,
    server_firmware: String,
    firmware_sim: String,
    _ptys: Option<(TempDir, Process, Process)>,
}

impl GarbageLink {
    /// The server on `<scheme>in` at `port`, the firmware on `<scheme>out` to the injector's `proxy_port`.
    fn through_sockets(
        scheme: &str,
        port: u16,
        proxy_port: u16,
        injector: Box<dyn Injecting>,
    ) -> GarbageLink {
        GarbageLink {
            injector,
            server_firmware: format!("{scheme}in:127.0.0.1:{port}"),
            firmware_sim: format!("{scheme}out:127.0.0.1:{proxy_port}"),
            _ptys: None,
        }
    }

    fn open(kind: LinkKind) -> GarbageLink {
        match kind {
            LinkKind::Udp => {
                let port = free_udp_port();
                let proxy = UdpProxy::start(port, Faults::default(), 7);
                let proxy_port = proxy.port();
                GarbageLink::through_sockets("udp", port, proxy_port, Box::new(proxy))
            }
            LinkKind::Tcp => {
                let port = free_tcp_port();
                let relay = TcpRelay::start(port, Faults::default(), 7);
                let proxy_port = relay.port();
                GarbageLink::through_sockets("tcp", port, proxy_port, Box::new(relay))
            }
            LinkKind::Serial => {
                let dir = tempfile::tempdir().expect("temp dir");
                let path = |name: &str| dir.path().join(name);
                let server_side = pty_pair(&path("server"), &path("relay-up"), dir.path());
                let firmware_side = pty_pair(&path("firmware"), &path("relay-down"), dir.path());
                let relay = SerialRelay::start(
                    &path("relay-up"),
                    &path("relay-down"),
                    Faults::default(),
                    7,
                );
                let device = |name: &str| format!("serial:{}:921600", path(name).display());
                GarbageLink {
                    injector: Box::new(relay),
                    server_firmware: device("server"),
                    firmware_sim: device("firmware"),
                    _ptys: Some((dir, server_side, firmware_side)),
                }
            }
        }
    }
}

/// Takes off cleanly, then hovers for a few simulated seconds with garbage on the firmware link (both
/// ways) and, over UDP, on the ground-station link; checks the hover held and the server and the firmware
/// counted it.
async fn garbage_on_every_link(kind: LinkKind) {
    let link = GarbageLink::open(kind);
    let injector = &link.injector;
    let udp = kind == LinkKind::Udp;
    println!(
        "garbage on the {kind:?} firmware link{}",
        if udp { " and a UDP GCS link" } else { "" }
    );
    // Over UDP a second ground-station link, `udpin`, for the garbage (the first is `udpout`, which hears
    // only the ground station it sends to).
    let gcs_port = free_udp_port();
    let gcs_link = format!("udpin:127.0.0.1:{gcs_port}");
    let mut args = vec!["--speed", "max", "--answer-timeout-ms", "100"];
    if udp {
        args.extend(["--gcs", &gcs_link]);
    }
    let mut bench = Bench::with_firmware(&link.server_firmware, &link.firmware_sim, &args).await;
    bench.fly().await;

    injector.set_faults(GARBAGE);
    let spray = udp.then(|| {
        let target = std::net::SocketAddr::from(([127, 0, 0, 1], gcs_port));
        std::thread::spawn(move || spray_gcs_link(target, 100, Duration::from_millis(20)))
    });
    let window = bench.hover_window(6).await;
    injector.set_faults(Faults::default());
    let sprayed = spray.map(|s| s.join().expect("spray thread"));
    // Two more rounds of statistics, so the firmware link's CRC count is the final one.
    let rounds = bench
        .gcs
        .received()
        .named
        .get("fw_crc_err")
        .map_or(0, |v| v.1);
    let fresh = bench
        .gcs
        .wait_until(STARTUP_LIMIT, |t| {
            t.named.get("fw_crc_err").is_some_and(|v| v.1 >= rounds + 2)
        })
        .await;
    assert!(fresh, "no fw_crc_err statistics");
    let firmware_crc = bench.gcs.received().named["fw_crc_err"].0 as u64;
    // The firmware first: a server gone first would close a TCP firmware's link before its summary.
    let firmware_summary = bench.stop_firmware();
    let summary = bench.stop();
    let injected = injector.stats();
    println!("  {injected}");
    if let Some(sprayed) = &sprayed {
        println!("  GCS link: {sprayed}");
    }

    let up = injected.to_upstream;
    let down = injected.to_client;
    let firmware_sim = &firmware_summary.links[0];
    assert_eq!(firmware_sim.name, "sim", "{firmware_summary:?}");
    let sim_crc = firmware_sim.stats.crc_errors;
    let gcs_crc = if udp {
        summary_link(&summary, "gcs1").stats.crc_errors
    } else {
        0
    };
    assert_eq!(
        summary_link(&summary, "firmware").stats.crc_errors,
        firmware_crc,
        "the exit summary's firmware-link CRC count is the one published in fw_crc_err"
    );
    let fw_in = summary_link(&summary, "firmware").frames_in;
    let gcs_in = summary.links[1..].iter().map(|l| l.frames_in).sum::<u64>();
    // Frames with an unknown id reaching the ground station: the firmware sends none, so each is a frame
    // a parser made up from garbage and the server forwarded.
    let invented = bench.gcs.session().link_stats().unknown_msg_ids;
    println!(
        "  counts: {}/{} truth samples in the band under garbage, {} GCS frames checked; server got {fw_in} \
         firmware frames and {gcs_in} GCS frames; faults injected {} towards the server ({} garbage bursts, \
         {} truncated, {} corrupted) + {} towards the firmware ({} corrupted) + {} on the GCS link; CRC \
         errors: firmware link {firmware_crc}, GCS link {gcs_crc}, the firmware's simulator link {sim_crc}; \
         frames lost: {} answer timeouts, seq lost {}; {invented} \
         made-up frames (unknown ids) forwarded to the GCS",
        window.samples - window.outside,
        window.samples,
        bench.gcs.received().frames,
        up.injected(),
        up.garbage,
        up.truncated,
        up.corrupted,
        down.injected(),
        down.corrupted,
        sprayed.map_or(0, |s| s.injected()),
        summary.faults.answer_timeouts,
        summary.faults.seq_lost
    );
    assert!(
        up.garbage > 0 && up.truncated > 0 && up.corrupted > 0,
        "{up}"
    );
    assert!(firmware_crc > 0, "firmware link CRC errors {firmware_crc}");
    assert!(down.corrupted > 0, "{down}");
    assert!(
        sim_crc > 0,
        "the firmware's simulator link CRC errors {sim_crc}"
    );
    if let Some(sprayed) = &sprayed {
        assert!(sprayed.corrupted > 0);
        assert!(gcs_crc > 0, "GCS link CRC errors {gcs_crc}; {summary:?}");
    }
    bench.assert_held(&window);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_on_udp_firmware_and_gcs_links_is_counted_and_flight_holds() {
    garbage_on_every_link(LinkKind::Udp).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_on_tcp_firmware_link_is_counted_and_flight_holds() {
    garbage_on_every_link(LinkKind::Tcp).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_on_a_serial_firmware_link_is_counted_and_flight_holds() {
    garbage_on_every_link(LinkKind::Serial).await;
}

// ---- 4. non-finite and out-of-range actuator values ----------------------------------------------------

/// Motor values a broken firmware might send, one pattern per answer in turn.
const BAD_PATTERNS: [[f32; 4]; 4] = [
    [f32::NAN, f32::INFINITY, -3.0, 7.0],
    [f32::NEG_INFINITY, 0.5, 1.5, -0.25],
    [0.6, 0.6, 0.6, 0.6],
    [7.0, f32::NAN, 0.0, 1.0],
];

/// What the server must count as clamped: non-finite or outside [0, 1].
fn out_of_range(value: f32) -> bool {
    !(0.0..=1.0).contains(&value)
}

/// HIL_ACTUATOR_CONTROLS answering `time_usec` with `motors`, armed, in lockstep.
fn answer(time_usec: u64, motors: [f32; 4]) -> MavMessage {
    let mut controls = [0.0; 16];
    controls[..4].copy_from_slice(&motors);
    MavMessage::HIL_ACTUATOR_CONTROLS(HIL_ACTUATOR_CONTROLS_DATA {
        time_usec,
        controls,
        mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        flags: HilActuatorControlsFlags::HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP,
    })
}

/// A scripted "firmware" on `udpout:127.0.0.1:server_port`: answers every HIL_SENSOR with the next of
/// `patterns` until `answers` are sent, then waits for the HIL_SENSOR after its last answer (the proof that
/// answer arrived: dropping a link discards what it has queued). Until the first HIL_SENSOR it speaks first
/// (the server may not be listening yet): a HEARTBEAT, or with `answer_first` a HIL_ACTUATOR_CONTROLS, as
/// a restarted firmware still sending its outputs would. Returns the answers sent and the bad values in
/// them, or why it gave up.
async fn scripted_firmware(
    server_port: u16,
    answers: u64,
    patterns: &[[f32; 4]],
    answer_first: bool,
) -> Result<(u64, u64), String> {
    let address: Address = format!("udpout:127.0.0.1:{server_port}")
        .parse()
        .expect("address");
    let mut link = Link::open(&address, &LinkOptions::default())
        .await
        .expect("scripted firmware link");
    let sender = link.sender();
    let mut encoder = FrameEncoder::new(1, 1);
    let hello = if answer_first {
        answer(0, [0.0; 4])
    } else {
        mapping::heartbeat(HeartbeatKind::Quadrotor { armed: true })
    };
    let deadline = tokio::time::Instant::now() + STARTUP_LIMIT;
    let (mut sent, mut bad) = (0, 0);
    let mut last_answered = None;
    loop {
        if tokio::time::Instant::now() > deadline {
            return Err(format!(
                "no HIL_SENSOR for {STARTUP_LIMIT:?} after {sent} answers"
            ));
        }
        if sent == 0 {
            sender
                .send(&encoder.encode(&hello))
                .map_err(|e| e.to_string())?;
        }
        let Ok(event) = tokio::time::timeout(Duration::from_millis(250), link.recv()).await else {
            continue;
        };
        let event = event.ok_or("link closed")?;
        let LinkEvent::Frame(frame) = event else {
            continue;
        };
        let Some(MavMessage::HIL_SENSOR(sensor)) = frame.message else {
            continue;
        };
        if sent == answers {
            if last_answered.is_some_and(|t| sensor.time_usec > t) {
                return Ok((sent, bad));
            }
            continue;
        }
        let pattern = patterns[sent as usize % patterns.len()];
        bad += pattern.iter().filter(|v| out_of_range(**v)).count() as u64;
        sender
            .send(&encoder.encode(&answer(sensor.time_usec, pattern)))
            .map_err(|e| e.to_string())?;
        sent += 1;
        last_answered = Some(sensor.time_usec);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn non_finite_and_out_of_range_actuators_are_clamped_and_counted() {
    let port = free_udp_port();
    println!("NaN, ±inf, -3, 7 … from a scripted firmware on udpin:127.0.0.1:{port}");
    let mut bench = Bench::start(&format!("udpin:127.0.0.1:{port}"), &["--speed", "max"]).await;
    let answers = 2000;
    let firmware = tokio::spawn(scripted_firmware(port, answers, &BAD_PATTERNS, false));
    let done = bench
        .gcs
        .wait_until(FLIGHT_LIMIT, |_| firmware.is_finished())
        .await;
    assert!(done, "scripted firmware did not finish\n{}", bench.logs());
    let (sent, bad) = firmware
        .await
        .expect("scripted firmware")
        .unwrap_or_else(|e| panic!("{e}\n{}", bench.logs()));
    // The statistics of the last second, then stop.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let summary = bench.stop();
    let fw_in = summary_link(&summary, "firmware").frames_in;
    // Loopback loses nothing: every bad value sent was counted, and each answer's count is in /motors.
    let recording = read_recording(&bench.record);
    assert_eq!(summary.faults.clamped_controls, bad, "{summary:?}");
    let recorded: u64 = recording
        .motors
        .iter()
        .map(|(_, json)| number_after(json, "\"clamped\":").expect("clamped") as u64)
        .sum();
    assert_eq!(recording.motors.len() as u64, sent);
    assert_eq!(recorded, bad);
    let t = bench.gcs.received();
    assert!(
        t.named.get("clamped").is_some_and(|v| v.0 > 0.0),
        "{:?}",
        t.named
    );
    assert!(t.truth_messages_checked > 0);
    assert_eq!(t.truth_messages_non_finite, 0);
    assert!(t.servo_messages > 0);
    assert_eq!(t.servo_out_of_range, 0);
    println!(
        "  counts: {sent} answers with {bad} bad motor values injected, server clamped {}; {} truth messages \
         checked finite, {} SERVO_OUTPUT_RAW in 1000..2000 µs; server got {fw_in} firmware frames \
         (answers and heartbeats), {} answers recorded in /motors",
        summary.faults.clamped_controls,
        t.truth_messages_checked,
        t.servo_messages,
        recording.motors.len()
    );
}

// ---- 1b. a firmware that answers before it was asked ----------------------------------------------------

/// A firmware (re)starting while the server freewheels can have its first HIL_ACTUATOR_CONTROLS arrive
/// before the first HIL_SENSOR of the fresh clock (here forced: the answer is its first datagram). Lockstep
/// must go on (the answer is unexpected and ignored), not wait for ever.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_goes_on_when_an_answer_precedes_the_first_sensor() {
    let port = free_udp_port();
    let mut bench = Bench::start(
        &format!("udpin:127.0.0.1:{port}"),
        &["--speed", "max", "--answer-timeout-ms", "100"],
    )
    .await;
    let answers = 500;
    let firmware = tokio::spawn(scripted_firmware(port, answers, &[[0.0; 4]], true));
    let done = bench
        .gcs
        .wait_until(FLIGHT_LIMIT, |_| firmware.is_finished())
        .await;
    assert!(done, "scripted firmware did not finish\n{}", bench.logs());
    let result = firmware.await.expect("scripted firmware");
    let summary = bench.stop();
    let (sent, _) = result.unwrap_or_else(|e| {
        panic!(
            "lockstep stalled: {e}; server summary {summary:?}\n{}",
            bench.logs()
        )
    });
    println!(
        "answer first: {sent} HIL_SENSORs answered after a first answer nobody asked for; unexpected {}, \
         lockstep answers {}",
        summary.faults.unexpected_answers, summary.lockstep_answers
    );
    // Every answer is accounted for: stepped on, or counted as what it was. The forced first answer is
    // one of the latter; so may be an answer that races the server's first HIL_SENSORs (which of the
    // freewheel sensors the firmware reads first is the scheduler's choice).
    let faults = &summary.faults;
    let ignored = faults.unexpected_answers
        + faults.stale_answers
        + faults.duplicate_answers
        + summary.freewheel_answers;
    assert!(
        ignored >= 1,
        "the answer nobody asked for is counted: {summary:?}"
    );
    assert_eq!(
        summary.lockstep_answers + ignored,
        summary_link(&summary, "firmware").frames_in,
        "{summary:?}"
    );
}

// ---- 5. SIGINT and SIGKILL while recording ----------------------------------------------------------

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigint_while_recording_leaves_a_complete_mcap() {
    let mut bench = Bench::over_udp(&["--speed", "max"]).await;
    bench.fly().await;
    let summary = bench.stop();
    let record = summary.record.as_ref().expect("recording summary");
    let (messages, channels) = (record.messages, record.channels.len() as u64);

    let bytes = std::fs::read(&bench.record).expect("read the recording");
    let mcap_summary = mcap::Summary::read(&bytes)
        .expect("summary readable")
        .expect("a finished file has a summary");
    let stats = mcap_summary.stats.expect("statistics record");
    assert_eq!(stats.message_count, messages);
    assert_eq!(mcap_summary.channels.len() as u64, channels);
    let recording = read_recording(&bench.record);
    assert_eq!(recording.error, None, "streams to its end");
    assert_eq!(recording.messages, messages);
    for (id, count) in &stats.channel_message_counts {
        let topic = &mcap_summary.channels[id].topic;
        assert_eq!(
            recording.per_topic.get(topic).copied().unwrap_or(0),
            *count,
            "{topic}"
        );
    }
    println!(
        "SIGINT: {} messages on {} channels read back, {} bytes; matches the server's summary",
        recording.messages,
        channels,
        bytes.len()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_while_recording_loses_at_most_the_last_second() {
    let mut bench = Bench::over_udp(&["--speed", "1"]).await;
    // A few flushes' worth of recording.
    tokio::time::sleep(Duration::from_secs(4)).await;
    let last_truth = bench.gcs.received().truth.last().copied().expect("truth");
    let killed_ns = wall_ns();
    bench.server.signal(Signal::KILL);
    assert!(bench.server.wait_timeout(EXIT_LIMIT).is_some());

    let recording = read_recording(&bench.record);
    assert!(recording.messages > 0, "{recording:?}");
    let lost_wall_s = killed_ns.saturating_sub(recording.last_publish_ns) as f64 * 1e-9;
    let lost_sim_s =
        (last_truth.time_usec * 1000).saturating_sub(recording.last_log_ns) as f64 * 1e-9;
    println!(
        "SIGKILL: {} messages on {} topics read back before '{}'; the last one written {lost_wall_s:.3} s \
         (wall) before the kill, {lost_sim_s:.3} s (simulated) before the last truth the GCS saw",
        recording.messages,
        recording.per_topic.len(),
        recording.error.as_deref().unwrap_or("the end")
    );
    // Chunks are flushed every wall second; allow half a second for the last flush itself on a busy machine.
    assert!(lost_wall_s <= 1.5, "{lost_wall_s} s lost");
    assert!(lost_sim_s <= 1.5, "{lost_sim_s} s lost");
    assert!(recording.per_topic.contains_key("/truth"));
}

// ---- 6. strangers, stalled ground stations, wild commands and signals (issue 17) ------------------------

/// Random datagrams, and random frames whose CRC checks, thrown at each port.
const SPRAYED: u64 = 100_000;

impl Bench {
    /// The truth samples from index `from` on, as a window that wanted at least `wanted` of them.
    fn window_since(&self, from: usize, wanted: usize) -> Window {
        Window::of(&self.gcs.received().truth[from..], wanted)
    }

    /// Checks that, since text `from`, the firmware was neither reset (no new connection taken) nor sent
    /// into its failsafe, and is still armed.
    fn assert_undisturbed(&self, from: usize) {
        let texts = &self.gcs.received().texts[from..];
        for needle in ["firmware connected", "firmware reconnected", "failsafe:"] {
            let hit = texts.iter().find(|t| t.contains(needle));
            assert!(hit.is_none(), "{hit:?}\n{}", self.logs());
        }
        let disarmed = self.gcs.flight().not_armed();
        assert!(disarmed.is_none(), "{disarmed:?}\n{}", self.logs());
    }

    /// The texts since `from` that contain `needle`.
    fn texts_with(&self, from: usize, needle: &str) -> usize {
        self.gcs.received().texts[from..]
            .iter()
            .filter(|t| t.contains(needle))
            .count()
    }
}

/// Resident memory of process `pid`, KiB (Linux).
fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn random_datagrams_and_frames_at_every_port_never_reset_the_flight() {
    let _flight = end_to_end::one_flight_at_a_time();
    let (port, gcs_udp, gcs_tcp) = (free_udp_port(), free_udp_port(), free_tcp_port());
    let gcs_udp_link = format!("udpin:127.0.0.1:{gcs_udp}");
    let gcs_tcp_link = format!("tcpin:127.0.0.1:{gcs_tcp}");
    println!("random bytes and frames at the firmware port and at every ground-station port");
    let mut bench = Bench::over_udp_at(
        port,
        &[
            "--speed",
            "max",
            "--gcs",
            &gcs_udp_link,
            "--gcs",
            &gcs_tcp_link,
        ],
    )
    .await;
    bench.fly().await;
    let udpout = *bench
        .gcs
        .received()
        .peers
        .first()
        .expect("the server's GCS socket");
    let rss_before = rss_kib(bench.server.pid());
    let (truth_from, texts_from) = bench.received_so_far();

    // One after the other (four at once would be four threads taking the two cores from the flight): the
    // firmware port (frames may name any vehicle), the server's udpout socket, its udpin and its tcpin
    // ground-station ports (frames that name no vehicle here), over UDP each from 256 source ports.
    let local = |port| std::net::SocketAddr::from(([127, 0, 0, 1], port));
    let sprays = std::thread::spawn(move || {
        let mut sprayed: Vec<_> = [
            (local(port), true, 1),
            (udpout, false, 2),
            (local(gcs_udp), false, 3),
        ]
        .into_iter()
        .map(|(target, to_vehicle, seed)| {
            end_to_end::noise::spray_udp(target, 256, SPRAYED, SPRAYED, to_vehicle, seed)
        })
        .collect();
        sprayed.push(end_to_end::noise::spray_tcp(
            local(gcs_tcp),
            SPRAYED / 10,
            SPRAYED,
            false,
            4,
        ));
        sprayed
    });
    let done = bench
        .gcs
        .wait_until(FLIGHT_LIMIT, |_| sprays.is_finished())
        .await;
    assert!(done, "the sprays did not finish\n{}", bench.logs());
    let sprayed = sprays.join().expect("spray thread");
    // A simulated second more after the last of it.
    bench.hover_window(1).await;
    let window = bench.window_since(truth_from, TRUTH_HZ);
    bench.assert_held(&window);
    bench.assert_undisturbed(texts_from);
    let rss_after = rss_kib(bench.server.pid());
    let summary = bench.stop();

    assert_eq!(summary.faults.reconnects, 0, "{summary:?}");
    assert!(summary.faults.peers_refused > 0, "{summary:?}");
    for link in ["firmware", "gcs1", "gcs2"] {
        let counts = summary_link(&summary, link);
        assert!(
            counts.stats.crc_errors > 0 && counts.stats.bytes_skipped > 0,
            "{link}: {counts:?}"
        );
    }
    println!(
        "  counts: firmware port {}; udpout port {}; udpin GCS port {}; tcpin GCS port {}; {} truth samples \
         in the band while they came ({} outside), server summary: CRC errors firmware {} / gcs1 {} / gcs2 {}, \
         bytes skipped firmware {}, peers refused {}, reconnects {}; server RSS {rss_before:?} → \
         {rss_after:?} KiB",
        sprayed[0],
        sprayed[1],
        sprayed[2],
        sprayed[3],
        window.samples - window.outside,
        window.outside,
        summary_link(&summary, "firmware").stats.crc_errors,
        summary_link(&summary, "gcs1").stats.crc_errors,
        summary_link(&summary, "gcs2").stats.crc_errors,
        summary_link(&summary, "firmware").stats.bytes_skipped,
        summary.faults.peers_refused,
        summary.faults.reconnects,
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_hundred_extra_connections_to_the_firmware_port_never_reset_the_flight() {
    let _flight = end_to_end::one_flight_at_a_time();
    let port = free_tcp_port();
    println!("200 extra TCP connections to tcpin:127.0.0.1:{port}");
    let mut bench = Bench::with_firmware(
        &format!("tcpin:127.0.0.1:{port}"),
        &format!("tcpout:127.0.0.1:{port}"),
        &["--speed", "max"],
    )
    .await;
    bench.fly().await;
    let (truth_from, texts_from) = bench.received_so_far();
    // A third silent, a third writing garbage, a third valid frames (HEARTBEATs among them).
    let connections = tokio::task::spawn_blocking(move || {
        use rand::SeedableRng;
        use std::io::Write;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(17);
        (0..200)
            .map(|i| {
                let mut stream =
                    std::net::TcpStream::connect(("127.0.0.1", port)).expect("connect");
                let bytes: Vec<u8> = match i % 3 {
                    0 => Vec::new(),
                    1 => end_to_end::noise::garbage(&mut rng),
                    _ => {
                        let heartbeat =
                            |armed| mapping::heartbeat(HeartbeatKind::Quadrotor { armed });
                        let mut bytes = FrameEncoder::new(1, 1)
                            .encode(&heartbeat(true))
                            .raw
                            .to_vec();
                        for _ in 0..20 {
                            bytes.extend(end_to_end::noise::valid_frame(&mut rng, true));
                        }
                        bytes.extend(FrameEncoder::new(2, 1).encode(&heartbeat(false)).raw.iter());
                        bytes
                    }
                };
                // A refused connection may be closed before this write: that is its answer.
                let _ = stream.write_all(&bytes);
                stream
            })
            .collect::<Vec<_>>()
    })
    .await
    .expect("connections");
    let window = bench.hover_window(3).await;
    drop(connections);
    let after = bench.hover_window(1).await;
    bench.assert_held(&window);
    bench.assert_held(&after);
    bench.assert_undisturbed(texts_from);
    let held = bench.texts_with(texts_from, "held: the firmware at");
    let refused = bench.texts_with(texts_from, "refused:");
    assert!(held > 0, "no report of a held connection\n{}", bench.logs());
    let samples = bench.gcs.received().truth.len() - truth_from;
    let summary = bench.stop();
    assert_eq!(summary.faults.reconnects, 0, "{summary:?}");
    assert!(summary.faults.peers_refused >= 200, "{summary:?}");
    println!(
        "  counts: 200 connections (67 silent, 67 garbage, 66 with 22 frames each, HEARTBEATs among them); \
         {samples} truth samples in the band; reports: {held} held, {refused} refused (at most 5 a second, \
         the rest counted); server: peers refused {}, reconnects {}",
        summary.faults.peers_refused, summary.faults.reconnects,
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_ground_stations_that_stop_reading_are_dropped_and_never_stall_the_firmware() {
    let _flight = end_to_end::one_flight_at_a_time();
    let gcs_tcp = free_tcp_port();
    let gcs_tcp_link = format!("tcpin:127.0.0.1:{gcs_tcp}");
    println!("five TCP ground stations that never read, at --speed 5");
    let mut bench = Bench::over_udp(&["--speed", "5", "--gcs", &gcs_tcp_link]).await;
    bench.fly().await;
    let (truth_from, texts_from) = bench.received_so_far();
    let stuck: Vec<socket2::Socket> = (0..5)
        .map(|_| {
            let socket = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None)
                .expect("socket");
            socket
                .set_recv_buffer_size(4096)
                .expect("small receive buffer");
            let server = std::net::SocketAddr::from(([127, 0, 0, 1], gcs_tcp));
            socket.connect(&server.into()).expect("connect");
            socket
        })
        .collect();
    let dropped = bench
        .gcs
        .wait_until(FLIGHT_LIMIT, |r| {
            r.texts[texts_from..]
                .iter()
                .filter(|t| t.contains("dropped: it stopped reading"))
                .count()
                >= 5
        })
        .await;
    assert!(
        dropped,
        "the stuck ground stations were not dropped\n{}",
        bench.logs()
    );
    bench.hover_window(2).await;
    let window = bench.window_since(truth_from, 2 * TRUTH_HZ);
    bench.assert_held(&window);
    bench.assert_undisturbed(texts_from);
    drop(stuck);
    let summary = bench.stop();
    // The firmware link never waited on them: every HIL_SENSOR was answered in time.
    assert_eq!(summary.faults.answer_timeouts, 0, "{summary:?}");
    assert!(summary.faults.peers_refused >= 5, "{summary:?}");
    println!(
        "  counts: 5 stuck ground stations dropped; {} truth samples in the band from their connecting to \
         2 simulated s after the last was dropped; answer timeouts {}, peers refused {}, gcs1 frames out {}",
        window.samples,
        summary.faults.answer_timeouts,
        summary.faults.peers_refused,
        summary_link(&summary, "gcs1").frames_out,
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn strangers_at_a_udpout_port_get_nothing_and_command_nothing() {
    let _flight = end_to_end::one_flight_at_a_time();
    let mut bench = Bench::over_udp(&["--speed", "max"]).await;
    bench.fly().await;
    let target = *bench
        .gcs
        .received()
        .peers
        .first()
        .expect("the server's GCS socket");
    println!("20,000 strangers at the server's udpout socket {target}");
    let rss_before = rss_kib(bench.server.pid());
    let (truth_from, texts_from) = bench.received_so_far();
    // Each a ground station of its own: its HEARTBEAT and a WIND command the simulator would accept.
    let kept = tokio::task::spawn_blocking(move || {
        let wind = protocol::SimCommand::Wind {
            north_m_s: 5.0,
            east_m_s: 0.0,
            down_m_s: 0.0,
            gust_sigma_m_s: 0.0,
        };
        let mut encoder = FrameEncoder::new(gcs_cli::GCS_SYSTEM_ID, 190);
        let mut kept = Vec::new();
        for i in 0..20_000 {
            let socket = UdpSocket::bind("127.0.0.1:0").expect("bind");
            let heartbeat = encoder.encode(&mapping::heartbeat(HeartbeatKind::GroundStation));
            let command = encoder.encode(&wind.to_command_long(1, protocol::ids::SIM_COMPONENT_ID));
            let _ = socket.send_to(&heartbeat.raw, target);
            let _ = socket.send_to(&command.raw, target);
            if i % 200 == 0 {
                kept.push(socket);
            }
        }
        kept
    })
    .await
    .expect("strangers");
    let window = bench.hover_window(2).await;
    let answered = kept
        .iter()
        .filter(|socket| {
            socket.set_nonblocking(true).expect("non-blocking");
            socket.recv(&mut [0; 64]).is_ok()
        })
        .count();
    assert_eq!(answered, 0, "strangers got an answer");
    assert_eq!(
        bench.texts_with(texts_from, "wind N +5.0"),
        0,
        "{}",
        bench.logs()
    );
    bench.assert_held(&window);
    bench.assert_undisturbed(texts_from);
    let samples = bench.gcs.received().truth.len() - truth_from;
    let rss_after = rss_kib(bench.server.pid());
    let summary = bench.stop();
    let gcs0 = summary_link(&summary, "gcs0");
    assert_eq!(
        (gcs0.stats.crc_errors, gcs0.stats.bytes_skipped),
        (0, 0),
        "{gcs0:?}"
    );
    println!(
        "  counts: 20,000 strangers × (HEARTBEAT + WIND) = 40,000 datagrams; {answered} of {} kept strangers \
         answered, 0 WIND commands carried out; the real ground station got {samples} truth samples, all in \
         the band; server RSS {rss_before:?} → {rss_after:?} KiB; gcs0 frames in {}",
        kept.len(),
        gcs0.frames_in,
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn extreme_sim_control_values_are_refused_with_the_parameter_and_its_range() {
    use mavlink::dialects::common::{MavCmd, MavResult};
    use protocol::sim_control::{CMD_DISPLACE, CMD_TARGET, CMD_WIND};
    let _flight = end_to_end::one_flight_at_a_time();
    let mut bench = Bench::over_udp(&["--speed", "max"]).await;
    bench.fly().await;
    let (truth_from, texts_from) = bench.received_so_far();
    let cases = [
        (
            CMD_DISPLACE,
            [0.0, 0.0, 5e4, 0.0, 0.0],
            "DISPLACE param3 (up m) = 50000: expected a number within -10000..=10000 m",
        ),
        (
            CMD_DISPLACE,
            [0.0, 0.0, 9999.0, 0.0, 0.0],
            "DISPLACE refused: param3 (up m) would put the vehicle",
        ),
        (
            CMD_WIND,
            [1e6, 0.0, 0.0, 0.0, 0.0],
            "WIND param1 (north m/s) = 1e6: expected a number within -50..=50 m/s",
        ),
        (
            CMD_TARGET,
            [1.0, f32::NAN, 1e30, 0.0, 0.0],
            "TARGET param3 (speed m/s) = 1e30: expected a number within 0..=20 m/s",
        ),
        (
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [115.0, 1e30, 0.0, 0.0, 0.0],
            "SET_MESSAGE_INTERVAL param2 (interval us) = 1e30: expected more than 0 and at most 3.6e9 us",
        ),
    ];
    for (command, [p1, p2, p3, p4, p5], needle) in cases {
        let params = [p1, p2, p3, p4, p5, 0.0, 0.0];
        let result = bench.sim_command(command, params).await;
        assert_eq!(result, MavResult::MAV_RESULT_DENIED, "{command:?}");
        let text = bench.gcs.wait_text(needle, texts_from, STARTUP_LIMIT).await;
        assert!(text.is_some(), "no STATUSTEXT '{needle}'\n{}", bench.logs());
        println!("  {command:?}: DENIED, '{}'", text.unwrap_or_default());
    }
    let window = bench.hover_window(2).await;
    let all = bench.window_since(truth_from, 2 * TRUTH_HZ);
    bench.assert_held(&window);
    bench.assert_held(&all);
    bench.assert_undisturbed(texts_from);
    let received = bench.gcs.received();
    assert_eq!(received.truth_messages_non_finite, 0);
    let summary = bench.stop();
    assert_eq!(summary.faults.non_finite, 0, "{summary:?}");
    assert_eq!(
        summary.faults.refused_commands,
        cases.len() as u64,
        "{summary:?}"
    );
    println!(
        "  counts: {} extreme commands, all DENIED with the parameter and its range named; {} truth messages \
         checked, {} not finite; {} truth samples in the band; non-finite steps {}",
        cases.len(),
        received.truth_messages_checked,
        received.truth_messages_non_finite,
        all.samples,
        summary.faults.non_finite,
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigint_ends_the_server_at_the_largest_speed_and_a_wild_speed_is_refused() {
    let _flight = end_to_end::one_flight_at_a_time();
    // No firmware answers: the server freewheels at 1000× real time, more than this machine can step.
    let port = free_udp_port();
    let mut bench = Bench::start(&format!("udpin:127.0.0.1:{port}"), &["--speed", "1000"]).await;
    // 20 simulated seconds: far more steps than the machine takes in the time, so the loop is behind all
    // along, as a speed it cannot keep up with leaves it.
    let stepping = bench
        .gcs
        .wait_until(FLIGHT_LIMIT, |r| r.truth.len() >= 20 * TRUTH_HZ)
        .await;
    assert!(
        stepping,
        "no truth from the freewheeling server\n{}",
        bench.logs()
    );
    let summary = bench.stop();
    assert!(summary.cycles > 0, "{summary:?}");
    println!(
        "SIGINT at --speed 1000 in freewheel: exited after {} cycles ({:.1} s simulated), {} clock slips",
        summary.cycles, summary.sim_time_s, summary.faults.clock_slips
    );

    let dir = tempfile::tempdir().expect("temp dir");
    let mut wild = Process::start("hil-server", &strings(&["--speed", "1e6"]), dir.path());
    let status = wild.wait_timeout(EXIT_LIMIT).expect("refused at once");
    assert!(!status.success());
    assert!(
        wild.stderr().contains("from 0.01 to 1000"),
        "{}",
        wild.logs()
    );
    println!("--speed 1e6: {}", wild.stderr().trim());
}
