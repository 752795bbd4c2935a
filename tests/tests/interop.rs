//! Interop with MAVLink tools nobody here wrote, each a child process against a loopback flight (hil-server
//! and the reference firmware over UDP, lockstep): pymavlink's `mavutil` as a ground station, MAVProxy
//! headless relaying the ground-station stream, and the Python `mcap` library reading a recording.
//!
//! The tools come from the pinned venv (`.venv/`, made by scripts/python-env.sh); the Python side lives in
//! tests/python/ and prints one `RESULT {json}` line that these tests parse and assert on. Time is the
//! simulated time the simulator stamps on its truth messages; wall-clock limits only decide when to give up.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use end_to_end::{
    Loopback, Process, assert_script_finished, free_udp_port, mcap_check, number,
    one_flight_at_a_time, run_gcs_script, script_result, strings, summary_link, venv_program,
};
use hil_server::{FrameDirection, Topic, link_topic};
use mavlink::MessageData;
use mavlink::dialects::common::{HIL_ACTUATOR_CONTROLS_DATA, HIL_SENSOR_DATA};
use serde_json::Value;

/// Simulated seconds of flight the pymavlink test watches after the take-off.
const FLIGHT_S: f64 = 20.0;
/// Simulated seconds per wall second of the pymavlink and MAVProxy flights.
const SPEED: f64 = 2.0;
/// Roll the simulator holds the vehicle at during the perturbation, degrees.
const HOLD_ROLL_DEG: f64 = 10.0;

/// MAVProxy's default modules less `terrain` and `adsb`, which import numpy/PIL (not in the lean venv;
/// terrain would also download elevation tiles).
const MAVPROXY_MODULES: &str = "log,signing,wp,rally,fence,ftp,param,relay,tuneopt,arm,mode,calibration,\
                                rc,auxopt,misc,cmdlong,battery,output,layout";

/// How many messages `key` (`TYPE/component`) the script counted (0 when none came).
fn count(value: &Value, key: &str) -> u64 {
    value["counts"][key].as_u64().unwrap_or(0)
}

/// The script's own verdict: it ran to its end without giving up and saw no broken frame.
fn assert_clean(value: &Value, process: &Process) {
    assert_script_finished(value, process);
    assert!(number(value, "/frames") > 0.0, "no frames: {value:#}");
    assert_eq!(
        number(value, "/receive_errors"),
        0.0,
        "pymavlink receive errors (bad CRC, prefix or length): {value:#}"
    );
    assert_eq!(
        number(value, "/bad_data"),
        0.0,
        "BAD_DATA frames: {value:#}"
    );
}

/// Runs tests/python/gcs.py `listen` on UDP `port` for 5 simulated seconds, sending one sim-control WIND
/// command (answered through whatever relays the port).
fn listen_with_wind(port: u16, dir: &Path) -> Process {
    let args = ["--sim-s", "5", "--wind", "--give-up-s", "60"];
    run_gcs_script("listen", port, &args, dir, Duration::from_secs(90))
}

fn print_counts(tool: &str, value: &Value) {
    println!(
        "{tool}: {} frames checked ({} bytes), {} receive errors, {} BAD_DATA, sequence gaps by component {}, \
         {:.1} s simulated",
        value["frames"],
        value["bytes"],
        value["receive_errors"],
        value["bad_data"],
        value["seq_lost_by_component"],
        number(value, "/observed_sim_s")
    );
    println!("{tool}: messages by type/component: {}", value["counts"]);
}

#[test]
fn pymavlink_watches_and_commands_a_loopback_flight() {
    let _flight = one_flight_at_a_time();
    let dir = tempfile::tempdir().expect("temp dir");
    let gcs_port = free_udp_port();
    let mut bench = Loopback::start(dir.path(), gcs_port, &SPEED.to_string(), &[]);
    let gcs = run_gcs_script(
        "flight",
        gcs_port,
        &[
            "--flight-s",
            &FLIGHT_S.to_string(),
            "--hold-roll-deg",
            &HOLD_ROLL_DEG.to_string(),
            "--hold-s",
            "1",
            "--give-up-s",
            "150",
        ],
        dir.path(),
        Duration::from_secs(180),
    );
    let summary = bench.stop();
    let r = script_result(&gcs);
    print_counts("pymavlink", &r);
    println!(
        "pymavlink: arm after {} attempt(s), hold: max |roll| {:.1}° over {} samples, last 2 s: max |roll| \
         {:.2}°, min height {:.2} m",
        r["arm_tries"],
        number(&r, "/hold/max_abs_roll_deg"),
        r["hold"]["samples"],
        number(&r, "/last_2s/max_abs_roll_deg"),
        number(&r, "/last_2s/min_height_m")
    );
    assert_clean(&r, &gcs);

    // Identity: the firmware is a quadrotor autopilot on component 1, the simulator a component 51 that no
    // ground station mistakes for an autopilot.
    assert_eq!(number(&r, "/heartbeats/1/type"), 2.0, "MAV_TYPE_QUADROTOR");
    assert_ne!(
        number(&r, "/heartbeats/1/autopilot"),
        8.0,
        "a real autopilot"
    );
    assert_eq!(
        number(&r, "/heartbeats/51/autopilot"),
        8.0,
        "MAV_AUTOPILOT_INVALID"
    );
    for component in ["1", "51"] {
        assert_eq!(
            number(&r, &format!("/heartbeats/{component}/mavlink_version")),
            3.0
        );
    }

    // Over at least FLIGHT_S simulated seconds of flight: heartbeats at 1 Hz from both, the firmware's
    // attitude and position, the simulator's truth.
    let observed_s = number(&r, "/observed_sim_s");
    assert!(number(&r, "/flight_sim_s") >= FLIGHT_S, "{r:#}");
    let per_s = |key: &str| count(&r, key) as f64 / observed_s;
    // The firmware's heartbeat is on the simulated clock, the simulator's on the wall clock (1 Hz each); the
    // run cannot be faster than --speed, so it lasts at least FLIGHT_S / SPEED wall seconds.
    let heartbeats = [
        ("HEARTBEAT/1", FLIGHT_S),
        ("HEARTBEAT/51", FLIGHT_S / SPEED),
    ];
    for (key, at_least) in heartbeats {
        assert!(
            count(&r, key) as f64 >= at_least,
            "{key}: {} in {observed_s:.1} s",
            count(&r, key)
        );
    }
    for key in [
        "ATTITUDE/1",
        "LOCAL_POSITION_NED/1",
        "HIL_STATE_QUATERNION/51",
        "DEBUG_VECT/51",
    ] {
        assert!(
            per_s(key) >= 10.0,
            "{key}: {} in {observed_s:.1} s",
            count(&r, key)
        );
    }

    // Commands from pymavlink take effect: armed (and the heartbeat says so), took off, and the simulator
    // held the vehicle rolled, which it recovered from.
    assert_eq!(number(&r, "/arm_result"), 0.0, "arm ACCEPTED");
    assert_eq!(r["armed_heartbeat"], Value::Bool(true));
    assert_eq!(number(&r, "/takeoff_result"), 0.0, "take-off ACCEPTED");
    assert!(
        -number(&r, "/hover_before_hold/pos_ned_m/2") > 1.0,
        "climbed: {r:#}"
    );
    assert_eq!(number(&r, "/hold_result"), 0.0, "HOLD_ATTITUDE ACCEPTED");
    assert!(number(&r, "/hold/samples") > 0.0, "{r:#}");
    let held = number(&r, "/hold/max_abs_roll_deg");
    assert!(
        held > 0.5 * HOLD_ROLL_DEG && held < 1.5 * HOLD_ROLL_DEG,
        "held at {held:.1}° for a {HOLD_ROLL_DEG}° hold"
    );
    assert!(number(&r, "/last_2s/samples") > 0.0, "{r:#}");
    assert!(
        number(&r, "/last_2s/max_abs_roll_deg") < 0.5 * HOLD_ROLL_DEG,
        "recovered: {r:#}"
    );
    assert!(
        number(&r, "/last_2s/min_height_m") > 1.0,
        "still flying: {r:#}"
    );

    // The server saw the same clean traffic.
    assert_eq!(summary.faults.crc_errors, 0);
    assert!(summary_link(&summary, "gcs0").frames_in > 0);
}

#[test]
fn mavproxy_relays_the_ground_station_stream() {
    let _flight = one_flight_at_a_time();
    let dir = tempfile::tempdir().expect("temp dir");
    let gcs_port = free_udp_port();
    let listener_port = free_udp_port();
    let mut bench = Loopback::start(dir.path(), gcs_port, &SPEED.to_string(), &[]);

    let mut mavproxy = Command::new(venv_program("mavproxy.py"));
    mavproxy
        .args([
            &format!("--master=udpin:127.0.0.1:{gcs_port}"),
            &format!("--out=udpout:127.0.0.1:{listener_port}"),
            "--daemon",
            "--non-interactive",
            "--no-state",
            &format!("--default-modules={MAVPROXY_MODULES}"),
        ])
        .current_dir(dir.path())
        .env("HOME", dir.path());
    let mut mavproxy = Process::spawn("mavproxy", mavproxy, dir.path());

    // The listener sits behind MAVProxy and also sends one sim-control command back through it.
    let listener = listen_with_wind(listener_port, dir.path());
    assert!(
        mavproxy.is_running(),
        "MAVProxy exited early\n{}",
        mavproxy.logs()
    );
    drop(mavproxy);
    let summary = bench.stop();
    let r = script_result(&listener);
    print_counts("pymavlink behind MAVProxy", &r);
    assert_clean(&r, &listener);

    for key in [
        "HEARTBEAT/1",
        "HEARTBEAT/51",
        "ATTITUDE/1",
        "HIL_STATE_QUATERNION/51",
    ] {
        assert!(count(&r, key) > 0, "{key} not relayed: {r:#}");
    }
    assert_eq!(number(&r, "/heartbeats/1/type"), 2.0, "MAV_TYPE_QUADROTOR");
    assert_eq!(
        number(&r, "/wind_result"),
        0.0,
        "WIND through MAVProxy ACCEPTED"
    );
    assert!(number(&r, "/observed_sim_s") >= 5.0);
    assert_eq!(summary.faults.crc_errors, 0);
}

#[test]
fn python_mcap_reads_the_recording_with_the_servers_counts() {
    let _flight = one_flight_at_a_time();
    let dir = tempfile::tempdir().expect("temp dir");
    let record = dir.path().join("run.mcap");
    let gcs_port = free_udp_port();
    let mut bench = Loopback::start(
        dir.path(),
        gcs_port,
        "4",
        &strings(&["--record", &record.display().to_string()]),
    );
    // A ground station that speaks (heartbeats, one sim-control command) so every kind of channel fills.
    let gcs = listen_with_wind(gcs_port, dir.path());
    let summary = bench.stop();
    let recorded = summary
        .record
        .as_ref()
        .unwrap_or_else(|| panic!("no recording in the summary: {summary:?}"));
    let (messages, channels) = (recorded.messages, recorded.channels.len() as u64);
    assert_eq!(number(&script_result(&gcs), "/wind_result"), 0.0);

    let r = mcap_check(&record, dir.path(), Duration::from_secs(60));
    let counts = r["counts"].as_object().expect("counts");
    let topics: Vec<&str> = r["channels"]
        .as_array()
        .expect("channels")
        .iter()
        .map(|c| c["topic"].as_str().expect("topic"))
        .collect();
    let n = |topic: &str| counts.get(topic).and_then(Value::as_u64).unwrap_or(0);
    println!(
        "mcap: {} messages read on {} channels (server: {messages} messages on {channels} channels), \
         problems {}",
        r["messages"],
        topics.len(),
        r["problems"]
    );
    for topic in &topics {
        println!("mcap:   {topic:<45} {:>7}", n(topic));
    }

    // Every message is well formed, numbered without a gap and in time order per channel.
    assert_eq!(r["problems"], serde_json::json!({}), "{:#}", r["examples"]);
    assert_eq!(r["profile"], "hil-bench");

    // Every channel listed, the totals as the server's summary says.
    assert_eq!(topics.len() as u64, channels, "channels: {topics:?}");
    // The topics every recording has, whatever happened in the run (one firmware and one GCS link here).
    let links = ["firmware", "gcs0"]
        .map(|link| [FrameDirection::Rx, FrameDirection::Tx].map(|d| link_topic(link, d)));
    for topic in Topic::ALL
        .map(Topic::name)
        .into_iter()
        .chain(links.iter().flatten().map(String::as_str))
    {
        assert!(topics.contains(&topic), "{topic} missing: {topics:?}");
    }
    assert_eq!(number(&r, "/messages") as u64, messages);
    assert_eq!(number(&r, "/statistics/message_count") as u64, messages);
    assert_eq!(number(&r, "/statistics/channel_count") as u64, channels);
    for (topic, stat) in r["statistics"]["channel_message_counts"]
        .as_object()
        .expect("statistics")
    {
        assert_eq!(
            stat.as_u64(),
            Some(n(topic)),
            "{topic}: statistics vs messages read"
        );
    }

    // Per channel: raw frames as the server counted them per link, one truth, target and IMU sample per
    // simulated cycle, and the decoded topics adding up to no more than the raw frames of their link.
    for link in ["firmware", "gcs0"] {
        let counts = summary_link(&summary, link);
        assert_eq!(
            n(&format!("/link/{link}/rx")),
            counts.frames_in,
            "{link} rx"
        );
        assert_eq!(
            n(&format!("/link/{link}/tx")),
            counts.frames_out,
            "{link} tx"
        );
        for direction in ["rx", "tx"] {
            let prefix = format!("/mavlink/{link}/{direction}/");
            let decoded: u64 = topics
                .iter()
                .filter(|t| t.starts_with(&prefix))
                .map(|t| n(t))
                .sum();
            let raw = n(&format!("/link/{link}/{direction}"));
            assert!(
                decoded > 0 && decoded <= raw,
                "{prefix}*: {decoded} decoded of {raw} frames"
            );
        }
    }
    for topic in ["/truth", "/truth/state", "/target", "/sensors/imu"] {
        assert_eq!(n(topic), summary.cycles, "{topic} vs cycles");
    }
    assert!(n("/sim_control") >= 1, "the WIND command");
    assert!(n("/mavlink/gcs0/rx/COMMAND_LONG") >= n("/sim_control"));
    assert!(n("/events") >= 1);
    // HIL_SENSOR and HIL_ACTUATOR_CONTROLS are recorded raw only (their content is in /sensors/* and
    // /motors): one /motors record per HIL_ACTUATOR_CONTROLS frame received, at least one HIL_SENSOR frame
    // per cycle (resends add).
    assert!(
        !topics
            .iter()
            .any(|t| t.ends_with("/HIL_SENSOR") || t.ends_with("/HIL_ACTUATOR_CONTROLS")),
        "{topics:?}"
    );
    let frames_of =
        |topic: &str, id: u32| r["frame_ids"][topic][id.to_string()].as_u64().unwrap_or(0);
    assert!(n("/motors") > 0);
    assert_eq!(
        n("/motors"),
        frames_of("/link/firmware/rx", HIL_ACTUATOR_CONTROLS_DATA::ID)
    );
    assert!(frames_of("/link/firmware/tx", HIL_SENSOR_DATA::ID) >= summary.cycles);
}
