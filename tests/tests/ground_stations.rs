//! The ground stations people use, unmodified, against the reference firmware on the bench (hil-server and
//! hil-firmware over UDP loopback, lockstep, the shipped airframe with its GPS switched on): MAVSDK 4 (the
//! native Python binding, pinned in scripts/requirements.txt) lists and sets parameters, reads home, the GPS
//! fix and the battery, downloads and uploads a mission of take-off, waypoints and land and flies it to its
//! end; a QGroundControl-style connection (pymavlink, QGroundControl's order of requests) completes, and
//! every command it sends is answered; MAVSDK's Failure plugin turns the GPS off in a mission and a motor off
//! in a hover. The same MAVSDK check runs against PX4 SITL where the project keeps it (`../shared/px4-sitl`),
//! as the reference for "as PX4 does".
//!
//! The Python side lives in tests/python/ and prints one `RESULT {json}` line these tests assert on. The
//! simulator's truth comes to a second ground-station link of the test's own. Wall-clock limits only decide
//! when to give up; the connection script's wall time is printed, not asserted.

use std::path::{Path, PathBuf};
use std::time::Duration;

use end_to_end::gcs::{Gcs, TruthSample};
use end_to_end::{
    Process, ServerSummary, assert_script_finished, fixture, free_udp_port, number,
    one_flight_at_a_time, run_python, script_result, start_reference_firmware, stop_with_summary,
    strings,
};
use gcs_cli::Px4Build;
use serde_json::Value;

/// Simulated seconds per wall second (MAVSDK's timeouts are on the wall clock).
const SPEED: &str = "2";
/// Wall-clock limit for the server to finish after SIGINT.
const SERVER_STOP_LIMIT: Duration = Duration::from_secs(20);
/// MAV_RESULT_DENIED and MAV_RESULT_UNSUPPORTED.
const DENIED: f64 = 2.0;
const UNSUPPORTED: f64 = 3.0;

/// `fixtures/airframes/iris-x.toml` with `[sensors.gps] enabled = true`, written into `dir`.
fn airframe_with_gps(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(fixture("airframes/iris-x.toml")).expect("iris-x.toml");
    let path = dir.join("iris-x-gps.toml");
    std::fs::write(&path, text + "\n[sensors.gps]\nenabled = true\n").expect("write the airframe");
    path
}

/// hil-server (ground-station links to each of `gcs_ports`) and the reference firmware, which sends its
/// ground-station traffic through the server.
struct Bench {
    server: Process,
    /// Held so that the firmware is killed (by PID) when the test ends.
    _firmware: Process,
}

impl Bench {
    fn start(dir: &Path, gcs_ports: &[u16]) -> Bench {
        let airframe = airframe_with_gps(dir).display().to_string();
        let firmware_port = free_udp_port();
        let mut server_args = strings(&[
            "--airframe",
            &airframe,
            "--firmware",
            &format!("udpin:127.0.0.1:{firmware_port}"),
            "--speed",
            SPEED,
        ]);
        for port in gcs_ports {
            server_args.extend(strings(&["--gcs", &format!("udpout:127.0.0.1:{port}")]));
        }
        let server = Process::start_with_summary("hil-server", &server_args, dir);
        let firmware = start_reference_firmware(&airframe, firmware_port, dir);
        Bench {
            server,
            _firmware: firmware,
        }
    }

    fn stop(&mut self) {
        let _: ServerSummary = stop_with_summary(&mut self.server, SERVER_STOP_LIMIT);
    }
}

/// Flies the MAVSDK script `script` against the bench to its end (its own ground-station link, a truth
/// watcher on another): the script's result, checked for an error, and the truth the watcher heard.
fn fly_mavsdk_script(script: &str) -> (Value, Vec<TruthSample>) {
    let dir = tempfile::tempdir().expect("temp dir");
    let mavsdk_port = free_udp_port();
    // The truth watcher's session runs on this runtime's threads while the script runs.
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("a tokio runtime");
    let watcher = runtime.block_on(Gcs::listen());
    let mut bench = Bench::start(dir.path(), &[mavsdk_port, watcher.port()]);
    let mavsdk = run_python(
        script,
        &strings(&["--port", &mavsdk_port.to_string(), "--give-up-s", "150"]),
        dir.path(),
        Duration::from_secs(200),
    );
    bench.stop();
    let r = script_result(&mavsdk);
    println!("{script}: {r}");
    assert_script_finished(&r, &mavsdk);
    (r, watcher.received().truth)
}

#[test]
fn mavsdk_reads_telemetry_sets_a_parameter_and_flies_a_mission_to_its_end() {
    let _flight = one_flight_at_a_time();
    let (r, truth) = fly_mavsdk_script("mavsdk_check.py");

    // Identity and telemetry, as MAVSDK decodes them.
    assert_eq!(
        r["autopilot"], "1",
        "MAVSDK takes it for PX4 (Autopilot.PX4 = 1)"
    );
    assert_eq!(r["gps"]["fix_type"], "3", "a 3D fix");
    assert!(number(&r, "/gps/satellites") > 0.0);
    let voltage = number(&r, "/battery/voltage_v");
    // The plant's full 4S pack at rest (16.8 V open-circuit less the avionics' 10 mV), as the firmware
    // heard it from the simulator; MAVSDK sums the cell voltages.
    assert!(
        (16.5..=16.8).contains(&voltage),
        "a full 4S pack: {voltage} V"
    );
    assert!(number(&r, "/battery/remaining_percent") > 90.0);
    let home_alt = number(&r, "/home/absolute_altitude_m");
    assert!(
        (486.0..490.0).contains(&home_alt),
        "home at the simulator's 488 m: {home_alt}"
    );
    assert!((number(&r, "/home/latitude_deg") - 47.397742).abs() < 1e-4);

    // Parameters: all listed with their types, one set and read back.
    let names: Vec<&str> = r["params"]["names"]
        .as_array()
        .expect("names")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for name in [
        "POS_XY_P",
        "ATT_RP_P",
        "MIS_TAKEOFF_ALT",
        "MPC_XY_CRUISE",
        "BAT_LOW_THR",
        "SYS_FAILURE_EN",
    ] {
        assert!(names.contains(&name), "{name} not listed: {names:?}");
    }
    assert!(number(&r, "/params/int") >= 2.0 && number(&r, "/params/float") >= 40.0);
    assert_eq!(number(&r, "/params/cruise_before"), 0.5);
    assert!((number(&r, "/params/cruise_after") - 0.4).abs() < 1e-6);
    // An INT32 read back by name: failure injection off until enabled, as PX4's default.
    assert_eq!(number(&r, "/params/failure_enabled"), 0.0);

    // The mission: none at first, four items up and down again, flown item by item to its end.
    assert_eq!(number(&r, "/mission/downloaded_before"), 0.0);
    assert_eq!(number(&r, "/mission/downloaded_after"), 4.0);
    assert_eq!(r["mission"]["finished"], true);
    assert_eq!(r["mission"]["in_air_seen"], true);
    let progress = r["mission"]["progress"].as_array().expect("progress");
    let last = progress.last().expect("progress reported");
    assert_eq!(
        last[0], last[1],
        "MAVSDK saw the last item done: {progress:?}"
    );

    // In truth: climbed to the mission's heights, flew the legs, landed back at home.
    let highest = truth
        .iter()
        .map(|s| s.altitude_m())
        .fold(f64::MIN, f64::max);
    let furthest_north = truth
        .iter()
        .map(|s| s.pos_ned_m[0])
        .fold(f64::MIN, f64::max);
    let furthest_east = truth
        .iter()
        .map(|s| s.pos_ned_m[1])
        .fold(f64::MIN, f64::max);
    let landed = truth.last().expect("truth from the simulator");
    println!(
        "truth: {} samples, highest {highest:.2} m, furthest north {furthest_north:.2} m, east \
         {furthest_east:.2} m, landed at {:?}",
        truth.len(),
        landed.pos_ned_m
    );
    assert!(
        (2.2..2.9).contains(&highest),
        "highest {highest} m (legs at 2 and 2.5 m)"
    );
    assert!(
        (0.35..0.7).contains(&furthest_north),
        "north leg: {furthest_north} m"
    );
    assert!(
        (0.35..0.7).contains(&furthest_east),
        "east leg: {furthest_east} m"
    );
    assert!(
        landed.altitude_m() < 0.1,
        "on the floor at the end: {landed:?}"
    );
    let off_home = landed.pos_ned_m[0].hypot(landed.pos_ned_m[1]);
    assert!(off_home < 0.3, "landed {off_home} m from home");
}

#[test]
fn a_qgroundcontrol_style_connection_completes_and_every_command_is_answered() {
    let _flight = one_flight_at_a_time();
    let dir = tempfile::tempdir().expect("temp dir");
    let gcs_port = free_udp_port();
    let mut bench = Bench::start(dir.path(), &[gcs_port]);
    let qgc = run_python(
        "qgc_connect.py",
        &strings(&["--port", &gcs_port.to_string(), "--give-up-s", "60"]),
        dir.path(),
        Duration::from_secs(90),
    );
    bench.stop();
    let r = script_result(&qgc);
    println!(
        "QGroundControl-style connection: {}",
        qgc.stdout().trim_end()
    );
    assert_script_finished(&r, &qgc);
    println!(
        "connection (heartbeat → AUTOPILOT_VERSION → {} parameters → mission, fence, rally → home): {:.3} s wall",
        r["params"]["declared"],
        number(&r, "/connect_wall_s")
    );
    assert_eq!(number(&r, "/heartbeat/type"), 2.0, "MAV_TYPE_QUADROTOR");
    assert_eq!(
        number(&r, "/heartbeat/autopilot"),
        12.0,
        "MAV_AUTOPILOT_PX4"
    );
    // Capabilities: MISSION_INT 4, COMMAND_INT 8, PARAM_ENCODE_BYTEWISE 16, MAVLINK2 8192, MISSION_FENCE
    // 16384, MISSION_RALLY 32768; no FTP (32), which it does not answer.
    let capabilities = number(&r, "/capabilities") as u64;
    for bit in [4, 8, 16, 8192, 16384, 32768] {
        assert_ne!(capabilities & bit, 0, "capability {bit} in {capabilities}");
    }
    assert_eq!(capabilities & 32, 0, "no FTP");
    let declared = number(&r, "/params/declared");
    assert!(declared >= 40.0);
    assert_eq!(
        number(&r, "/params/received"),
        declared,
        "the count is right"
    );
    assert_eq!(number(&r, "/params/names"), declared, "one name per index");
    for plan in ["mission", "fence", "rally"] {
        assert_eq!(
            r["plans"][plan],
            serde_json::json!([]),
            "{plan}: empty at start"
        );
    }
    assert!(number(&r, "/home/altitude_mm") > 480_000.0);
    for key in [
        "long/1/31015",
        "long/1/42000",
        "long/51/31015",
        "long/51/42000",
        "int/1/42000",
    ] {
        assert_eq!(
            r["acks"][key].as_f64(),
            Some(UNSUPPORTED),
            "{key}: {}",
            r["acks"]
        );
    }
    assert_eq!(r["acks"]["takeoff_disarmed"].as_f64(), Some(DENIED));
}

/// The fastest descent in `truth` over any 0.2 s of simulated time, m/s.
fn fastest_descent_m_s(truth: &[TruthSample]) -> f64 {
    let mut fastest = 0.0f64;
    for (i, later) in truth.iter().enumerate() {
        let earlier = truth[..i]
            .iter()
            .rev()
            .find(|s| later.time_usec.saturating_sub(s.time_usec) >= 200_000);
        if let Some(earlier) = earlier.filter(|s| s.time_usec < later.time_usec) {
            let dt_s = (later.time_usec - earlier.time_usec) as f64 * 1e-6;
            fastest = fastest.max((earlier.altitude_m() - later.altitude_m()) / dt_s);
        }
    }
    fastest
}

#[test]
fn mavsdk_failure_injection_gps_off_in_a_mission_and_a_motor_off_in_a_hover() {
    let _flight = one_flight_at_a_time();
    let (r, truth) = fly_mavsdk_script("mavsdk_failure.py");

    // GPS off at the waypoint: the fix lost (MAVSDK's FixType NO_FIX = 1), the failsafe said and flown (a
    // landing, then disarmed), the fix back after OK.
    assert_eq!(r["gps"]["fix_after_off"], "1", "{r:#}");
    let failsafes = r["gps"]["failsafe_texts"].as_array().expect("texts");
    assert!(
        failsafes
            .iter()
            .any(|t| t.as_str().is_some_and(|t| t.contains("GPS lost"))),
        "{failsafes:?}"
    );
    assert_eq!(r["gps"]["landed_disarmed"], true);
    assert_eq!(r["gps"]["fix_after_ok"], "3");
    // A combination the simulator does not realise is refused, not pretended.
    assert!(
        r["gyro_off"]
            .as_str()
            .is_some_and(|e| e.contains("UNSUPPORTED")),
        "{}",
        r["gyro_off"]
    );

    // Motor 1 off in the hover: the vehicle falls, far faster than any controlled descent (0.5 m/s).
    let fastest = fastest_descent_m_s(&truth);
    let last = truth.last().expect("truth from the simulator");
    println!(
        "truth: {} samples, fastest descent over 0.2 s {fastest:.2} m/s, last at {:?}",
        truth.len(),
        last.pos_ned_m
    );
    assert!(
        fastest > 1.5,
        "no loss of control in truth: fastest descent {fastest} m/s"
    );
    assert!(last.altitude_m() < 0.2, "on the floor at the end: {last:?}");
}

/// PX4 SITL as the project keeps it beside the repository (`../shared/px4-sitl`), when it is there.
fn px4_sitl() -> Option<PathBuf> {
    let dir = end_to_end::workspace_root()
        .parent()?
        .join("shared/px4-sitl");
    dir.join("bin/px4").is_file().then_some(dir)
}

#[test]
fn the_same_mavsdk_check_against_px4_sitl_as_the_reference() {
    let Some(sitl) = px4_sitl() else {
        println!("skipped: no PX4 SITL beside the repository (../shared/px4-sitl)");
        return;
    };
    let _flight = one_flight_at_a_time();
    let build = Px4Build::at(&sitl.join("bin/px4")).expect("the PX4 SITL build");
    // Instance 0 is left to whoever runs PX4 by hand.
    let ports = gcs_cli::free_px4_instance(1).expect("a free PX4 instance");
    let dir = tempfile::tempdir().expect("temp dir");
    let airframe = airframe_with_gps(dir.path()).display().to_string();
    let mut server = Process::start_with_summary(
        "hil-server",
        &strings(&[
            "--airframe",
            &airframe,
            "--firmware",
            &format!("tcpin:127.0.0.1:{}", ports.simulator()),
            "--gcs",
            &format!("udpout:127.0.0.1:{}", free_udp_port()),
        ]),
        dir.path(),
    );
    let px4_dir = dir.path().join("px4");
    std::fs::create_dir_all(&px4_dir).expect("PX4's working directory");
    let px4 = build
        .start(ports, &px4_dir, 1.0, None)
        .expect("PX4 SITL starts");
    let mavsdk = run_python(
        "mavsdk_check.py",
        &strings(&[
            "--port",
            &ports.api().to_string(),
            "--give-up-s",
            "240",
            // PX4's start-up (parameters, estimator, the simulator link) takes its time on a loaded machine.
            "--connect-s",
            "120",
        ]),
        dir.path(),
        Duration::from_secs(420),
    );
    // QGroundControl's connection sequence against PX4 too, for its wall time beside the firmware's.
    let qgc = run_python(
        "qgc_connect.py",
        &strings(&["--port", &ports.api().to_string(), "--give-up-s", "60"]),
        dir.path(),
        Duration::from_secs(90),
    );
    let px4_log = px4.log();
    drop(px4);
    let _: ServerSummary = stop_with_summary(&mut server, SERVER_STOP_LIMIT);
    let r = script_result(&mavsdk);
    if !r["error"].is_null() {
        let tail: Vec<&str> = px4_log.lines().rev().take(30).collect();
        println!(
            "PX4's last lines:\n{}",
            tail.into_iter().rev().collect::<Vec<_>>().join("\n")
        );
    }
    println!(
        "PX4 SITL: {}",
        serde_json::json!({"gps": r["gps"], "battery": r["battery"], "home": r["home"], "mission": r["mission"],
            "params": {"int": r["params"]["int"], "float": r["params"]["float"],
                "cruise_before": r["params"]["cruise_before"], "cruise_after": r["params"]["cruise_after"]},
            "error": r["error"], "wall_s": r["wall_s"]})
    );
    assert_script_finished(&r, &mavsdk);
    let q = script_result(&qgc);
    println!(
        "PX4 SITL, QGroundControl-style connection: {:.3} s wall for {} parameters; acks {}",
        q["connect_wall_s"].as_f64().unwrap_or(f64::NAN),
        q["params"]["declared"],
        q["acks"]
    );
    assert_script_finished(&q, &qgc);
    // PX4 also sends _HASH_CHECK (index 65535) besides its declared count.
    assert!(number(&q, "/params/received") >= number(&q, "/params/declared"));
    assert_eq!(r["gps"]["fix_type"], "3");
    assert!(number(&r, "/battery/voltage_v") > 14.0);
    assert!((number(&r, "/params/cruise_after") - 0.4).abs() < 1e-6);
    assert_eq!(number(&r, "/mission/downloaded_after"), 4.0);
    assert_eq!(r["mission"]["finished"], true);
}
