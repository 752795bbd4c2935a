//! Real PX4 v1.14 SITL (unmodified) against hil-server: it flies on the simulator's defaults with a clean log
//! and honest counters, `hil-gcs bench` judges it, and a PX4 misconfigured through its parameters fails the
//! rows it must. PX4 comes from `PX4_SITL_BIN` or the build beside the workspace (`end_to_end::px4`); without
//! one these tests say so and skip.

use std::path::Path;
use std::sync::MutexGuard;
use std::time::Duration;

use end_to_end::gcs::Gcs;
use end_to_end::terminal::Terminal;
use end_to_end::{
    BenchRun, Process, binary, number, one_flight_at_a_time, px4, run_bench, run_python,
    script_result,
};
use end_to_end::{free_udp_port, stop_with_summary, strings};
use gcs_cli::{Ports, Px4Build, Px4Instance};
use hil_server::ServerSummary;
use serde_json::Value;
use tempfile::TempDir;
use vehicle_model::sensors::GpsConfig;

/// PX4's speed factor in these tests, with the simulator at `--speed max` (PX4 keeps up with about 20 on
/// two cores; its wall-clock timeouts are scaled by the factor).
const SPEED_FACTOR: f64 = 20.0;
/// Simulated seconds of hover after the take-off (issue: 60 s of take-off and hover).
const HOVER_S: f64 = 60.0;
/// The noise seed of the hover test. PX4 v1.14 holds the GPS's height (its `EKF2_HGT_REF` is 1, GPS), so
/// its hover moves with the GPS's vertical error, which wanders (σ 0.5 m, correlation time 60 s): over a
/// flight of a few minutes it moves by 1–2 m, and on the default seed 0's path it climbs 2 m between 0 and
/// 180 s, enough to bring PX4's 1.7 m hover to the ground. Seed 3's path stays within 1.3 m over any 70 s
/// (from arming to the hover's end), so the hover's judgement needs no luck in when PX4 arms.
const HOVER_SEED: &str = "3";
/// Give-up limit for one PX4 flight or bench run (wall clock; PX4's boot included).
const LIMIT: Duration = Duration::from_secs(600);
/// PX4's own start-up lines that are WARN or ERROR and harmless: optional parameters this build lacks
/// (the uXRCE-DDS client and the gyro FFT are left out of it).
const PX4_STARTUP_NOISE: [&str; 3] = [
    "ERROR [param] Parameter UXRCE_DDS_KEY not found.",
    "ERROR [param] Parameter UXRCE_DDS_DOM_ID not found.",
    "ERROR [param] Parameter IMU_GYRO_FFT_EN not found.",
];
/// The PX4 modules whose warnings and errors speak about the simulator's contract: its simulator module,
/// the sensor pipeline, the estimator and the commander (with its arming checks).
const CONTRACT_MODULES: [&str; 5] = [
    "[simulator_mavlink]",
    "[sensors]",
    "[ekf2]",
    "[commander]",
    "[health_and_arming_checks]",
];

/// A `timestamp:` of `px4-listener TOPIC` output.
fn listener_timestamp(output: &str) -> Option<u64> {
    output
        .lines()
        .find_map(|line| line.trim().strip_prefix("timestamp:"))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
}

/// What `px4-listener topic` prints.
fn listen(px4: &Px4Instance, topic: &str) -> String {
    px4.command("listener", [topic])
        .unwrap_or_else(|e| panic!("px4-listener {topic}: {e:#}"))
}

/// Whether `topic` is published and updating: two listens a little apart show different timestamps.
fn topic_updates(px4: &Px4Instance, topic: &str) -> Result<(), String> {
    let first = listen(px4, topic);
    std::thread::sleep(Duration::from_millis(300));
    let second = listen(px4, topic);
    match (listener_timestamp(&first), listener_timestamp(&second)) {
        (Some(a), Some(b)) if a != b => Ok(()),
        _ => Err(format!("{topic} not updating:\n{first}\n{second}")),
    }
}

/// PX4's WARN and ERROR lines, but for its documented start-up noise.
fn px4_complaints(log: &str) -> Vec<String> {
    log.lines()
        .map(str::trim)
        .filter(|line| line.starts_with("WARN") || line.starts_with("ERROR"))
        .filter(|line| !PX4_STARTUP_NOISE.contains(line))
        .map(str::to_string)
        .collect()
}

#[test]
fn px4_arms_takes_off_and_hovers_on_the_simulators_defaults_with_a_clean_log() {
    let Some(build) = px4::build("px4_arms_takes_off_and_hovers_on_the_simulators_defaults") else {
        return;
    };
    let _flight = one_flight_at_a_time();
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a tokio runtime")
        .block_on(fly_px4_on_the_simulators_defaults(build));
}

async fn fly_px4_on_the_simulators_defaults(build: Px4Build) {
    let dir = tempfile::tempdir().unwrap();
    let gcs = Gcs::listen().await;
    let ports = px4::free_instance();
    // hil-server on its defaults (airframe, sensors with GPS, home), but for the ports of this instance and
    // the seed of the GPS's wander.
    let mut server = Process::start_with_summary(
        "hil-server",
        &strings(&[
            "--firmware",
            &format!("tcpin:127.0.0.1:{}", ports.simulator()),
            "--gcs",
            &format!("udpout:127.0.0.1:{}", gcs.port()),
            "--speed",
            "max",
            "--seed",
            HOVER_SEED,
        ]),
        dir.path(),
    );
    let mut px4 = px4::start(&build, ports, dir.path(), SPEED_FACTOR);
    let log_dir = dir.path().to_path_buf();
    let api = ports.api().to_string();
    let hover = HOVER_S.to_string();
    let script = tokio::task::spawn_blocking(move || {
        run_python(
            "px4_takeoff.py",
            &strings(&["--port", &api, "--hover-s", &hover]),
            &log_dir,
            LIMIT,
        )
    })
    .await
    .expect("the pymavlink script ran");
    let result = script_result(&script);
    println!("PX4 flight: {result}");
    let fail = |what: &str| -> ! {
        panic!(
            "{what}\nscript: {result:#}\n--- PX4 ---\n{}\n{}",
            px4.log(),
            server.logs()
        )
    };
    if result.get("gave_up").is_some() {
        fail("the pymavlink script gave up");
    }
    // PX4 armed (after refusing while its estimator settled, if it did) and took off.
    let arms = result["arm_results"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    if arms.last().and_then(Value::as_u64) != Some(0) || number(&result, "/takeoff_result") != 0.0 {
        fail("PX4 did not accept arming and take-off");
    }
    let modes: Vec<&str> = result["modes"]
        .as_array()
        .map(|m| m.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    if !(modes.contains(&"AUTO.TAKEOFF") && modes.last() == Some(&"AUTO.LOITER")) {
        fail("PX4 did not take off into its hold");
    }
    if result["armed"] != Value::Bool(true) {
        fail("PX4 disarmed during the hover");
    }
    // Its own height estimate above home is steady over the second half of the hover.
    let (low, high) = (
        number(&result, "/height_min_m"),
        number(&result, "/height_max_m"),
    );
    if !(low > 1.0 && high - low < 0.3) {
        fail("PX4's own height above home was not a steady hover in the second half");
    }
    // Judged from the simulator's truth: airborne, near home, and where PX4 believes it is but for the
    // GPS's wander (PX4 holds the GPS's height): bounds of 4 σ of the GPS's vertical error.
    let gps_sigma_m = GpsConfig::default().vertical_noise_sigma_m;
    let truth = gcs.received().truth;
    let end_usec = truth.last().map_or(0, |s| s.time_usec);
    let late: Vec<_> = truth
        .iter()
        .filter(|s| s.time_usec + 20_000_000 >= end_usec)
        .collect();
    let altitudes: Vec<f64> = late.iter().map(|s| s.altitude_m()).collect();
    let lowest = altitudes.iter().copied().fold(f64::INFINITY, f64::min);
    let highest = altitudes.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mean = altitudes.iter().sum::<f64>() / altitudes.len().max(1) as f64;
    let believed = (low + high) / 2.0;
    let farthest = late
        .iter()
        .map(|s| s.pos_ned_m[0].hypot(s.pos_ned_m[1]))
        .fold(0.0, f64::max);
    let seen = format!(
        "{} samples, altitude {lowest:.2}–{highest:.2} m (mean {mean:.2} m, PX4's belief {believed:.2} m), at \
         most {farthest:.2} m from home, last truth NED {:?} m, PX4's own local NED at the hover's end {}",
        late.len(),
        late.last().map(|s| s.pos_ned_m),
        result["local_ned_m"]
    );
    let bound_m = 4.0 * gps_sigma_m;
    if late.len() < 500
        || lowest < 0.2
        || highest - lowest > bound_m
        || (mean - believed).abs() > bound_m
        || farthest > 3.0
    {
        fail(&format!(
            "the truth over the last 20 s was no hover (at least 500 samples, at least 0.2 m up, within \
             {bound_m} m of height and of PX4's belief, within 3 m of home): {seen}"
        ));
    }
    println!("truth over the last 20 s: {seen}");
    // PX4 takes the rangefinder, which always sees the ground, and the camera's sightings, which it gets
    // while the mark is in the camera's field of view (±22.5° across): PX4 drifts with the GPS's wander, by
    // up to half a metre at 1.5 m up, and can leave the mark at the image's edge. So the rangefinder must
    // be updating at the end, and the last sighting must have come after the take-off.
    if let Err(e) = topic_updates(&px4, "distance_sensor") {
        fail(&e);
    }
    let sighting = listen(&px4, "irlock_report");
    let takeoff_us = number(&result, "/takeoff_at_s") * 1e6;
    if !listener_timestamp(&sighting).is_some_and(|t| t as f64 > takeoff_us) {
        fail(&format!(
            "no camera sighting (irlock_report) since the take-off at {takeoff_us} µs:\n{sighting}"
        ));
    }
    // PX4's own log: nothing from the modules that judge the contract but its documented start-up lines.
    let log = px4.log();
    let complaints: Vec<String> = px4_complaints(&log)
        .into_iter()
        .filter(|line| CONTRACT_MODULES.iter().any(|m| line.contains(m)))
        .collect();
    if !complaints.is_empty() {
        fail(&format!("PX4 complained: {complaints:#?}"));
    }
    println!(
        "PX4's warnings and errors (all modules): {:#?}",
        px4_complaints(&log)
    );
    // The server's counters: a healthy PX4 flight has no fault, one connection, lockstep without a timeout
    // or a double step.
    let connections = gcs
        .received()
        .texts
        .iter()
        .filter(|t| t.contains("firmware connected") || t.contains("firmware reconnected"))
        .count();
    let summary: ServerSummary = stop_with_summary(&mut server, Duration::from_secs(60));
    println!(
        "server: {} cycles, {} lockstep answers, {:.1} s simulated, faults {:?}",
        summary.cycles, summary.lockstep_answers, summary.sim_time_s, summary.faults
    );
    assert_eq!(summary.faults.total(), 0, "{summary:#?}");
    assert_eq!(connections, 1, "{:#?}", gcs.received().texts);
    assert!(
        (summary.sim_time_s - summary.cycles as f64 * 0.004).abs() < 1e-6,
        "one IMU period per cycle: {summary:#?}"
    );
    assert!(summary.lockstep_answers <= summary.cycles, "{summary:#?}");
    px4.stop().unwrap_or_else(|e| panic!("stopping PX4: {e:#}"));
}

/// Runs `hil-gcs bench` with `args` into `out`, printing its output.
fn bench(out: &Path, args: &[&str]) -> BenchRun {
    let run = run_bench(out, args, LIMIT);
    println!("{}", run.process.stdout());
    run
}

/// Runs `hil-gcs bench` with `args` into `out`; its exit code and summary.json.
fn bench_summary(out: &Path, args: &[&str]) -> (i32, Value) {
    let run = bench(out, args);
    (run.code, run.summary().clone())
}

/// Runs `hil-gcs bench --px4 BIN --speed max` (the bench starts PX4) with `args` into `out`.
fn bench_px4(bin: &Path, out: &Path, args: &[&str]) -> (i32, Value) {
    let bin = bin.to_str().expect("a UTF-8 path");
    bench_summary(out, &[&["--px4", bin, "--speed", "max"], args].concat())
}

/// Runs `hil-gcs bench` into `out` for a PX4 SITL started beside it on `ports` (or not started), at
/// `speed`, as the README says: `--firmware tcpin:127.0.0.1:4560+i --speed X`.
fn bench_beside(out: &Path, ports: Ports, speed: f64) -> BenchRun {
    let firmware = format!("tcpin:127.0.0.1:{}", ports.simulator());
    bench(
        out,
        &["--firmware", &firmware, "--speed", &speed.to_string()],
    )
}

/// What the PX4 test running on this thread (libtest names it after the test) starts from: the PX4 build
/// (none: the test is skipped, and says so), the flight lock, a scratch directory.
fn px4_test() -> Option<(Px4Build, MutexGuard<'static, ()>, TempDir)> {
    let build = px4::build(std::thread::current().name().unwrap_or("a PX4 test"))?;
    let dir = tempfile::tempdir().expect("a scratch directory");
    Some((build, one_flight_at_a_time(), dir))
}

/// The check `name` of a summary.
fn check<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["checks"]
        .as_array()
        .and_then(|checks| checks.iter().find(|c| c["name"] == name))
        .unwrap_or_else(|| panic!("no check {name} in {summary:#}"))
}

#[test]
fn the_bench_flies_a_px4_started_beside_it_and_every_check_passes() {
    let Some((build, _flight, dir)) = px4_test() else {
        return;
    };
    let out = dir.path().join("report");
    // The README's way: PX4 started beside the bench at the bench's speed, the bench reaching its API link.
    let ports = px4::free_instance();
    let px4 = px4::start(&build, ports, dir.path(), SPEED_FACTOR);
    let summary = bench_beside(&out, ports, SPEED_FACTOR).summary().clone();
    drop(px4);
    for name in ["attitude", "altitude", "position"] {
        let check = check(&summary, name);
        assert_eq!(check["pass"], Value::Bool(true), "check {name}: {check:#}");
    }
    // Every experiment flown and measured; its values are printed (stock PX4 is judged honestly against the
    // paper's bounds, so a row may fail).
    for metric in summary["experiments"].as_array().expect("experiments") {
        let value = metric["value"].as_f64();
        assert!(
            value.is_some_and(f64::is_finite),
            "not measured: {metric:#}"
        );
        println!(
            "PX4 {:<22} {:>8.2} {} (bound {}) {}",
            metric["metric"].as_str().unwrap_or("?"),
            value.unwrap_or(f64::NAN),
            metric["unit"].as_str().unwrap_or(""),
            metric["bound"],
            if metric["pass"] == Value::Bool(true) {
                "PASS"
            } else {
                "FAIL"
            }
        );
    }
    let run = &summary["run"];
    assert!(
        run["flown_with"]
            .as_str()
            .is_some_and(|s| s.contains("OFFBOARD")),
        "{run:#}"
    );
    let parameters = run["parameters"].as_array().expect("parameters");
    assert!(
        parameters
            .iter()
            .any(|p| p["name"] == "MIS_TAKEOFF_ALT" && p["old"] == "2.5" && p["new"] == "1.5"),
        "{parameters:#?}"
    );
}

#[test]
fn a_px4_started_at_another_speed_factor_than_the_bench_is_refused_naming_both() {
    let Some((build, _flight, dir)) = px4_test() else {
        return;
    };
    let ports = px4::free_instance();
    let px4 = px4::start(&build, ports, dir.path(), SPEED_FACTOR);
    let BenchRun { code, process, .. } = bench_beside(&dir.path().join("report"), ports, 5.0);
    drop(px4);
    assert_ne!(code, 0, "{}", process.logs());
    let stderr = process.stderr();
    assert!(
        stderr.contains("PX4_SIM_SPEED_FACTOR=20") && stderr.contains("--speed 5"),
        "the refusal names both speeds:\n{}",
        process.logs()
    );
}

#[test]
fn a_bench_waiting_for_a_px4_never_started_names_the_ports_and_the_command_to_start_it() {
    // No PX4 is needed: none is started. The flight lock keeps the instance's ports this test's alone.
    let _flight = one_flight_at_a_time();
    let dir = tempfile::tempdir().expect("a scratch directory");
    let ports = px4::free_instance();
    let BenchRun { code, process, .. } =
        bench_beside(&dir.path().join("report"), ports, SPEED_FACTOR);
    assert_ne!(code, 0, "{}", process.logs());
    let stderr = process.stderr();
    let named = [
        format!("tcpin:127.0.0.1:{}", ports.simulator()),
        format!("udpin:127.0.0.1:{}", ports.api()),
        format!("PX4_SIM_SPEED_FACTOR=20 run-px4 -i {}", ports.instance),
        "none_*".to_string(),
    ];
    for needle in &named {
        assert!(
            stderr.contains(needle.as_str()),
            "the error names `{needle}`:\n{}",
            process.logs()
        );
    }
    println!("{}", stderr.trim());
}

#[test]
fn a_px4_with_two_motor_outputs_swapped_fails_the_attitude_check() {
    let Some((build, _flight, dir)) = px4_test() else {
        return;
    };
    let out = dir.path().join("report");
    // Motor 1 (front right) drives output 2 (rear left) and the other way round: a wiring mistake made
    // only through PX4's parameters.
    let (code, summary) = bench_px4(
        build.binary(),
        &out,
        &[
            "--param",
            "PWM_MAIN_FUNC1=102",
            "--param",
            "PWM_MAIN_FUNC2=101",
        ],
    );
    assert_ne!(code, 0, "the bench must fail");
    let attitude = check(&summary, "attitude");
    assert_eq!(attitude["pass"], Value::Bool(false), "{attitude:#}");
    let wrong: Vec<&Value> = attitude["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .filter(|row| row["pass"] == Value::Bool(false))
        .collect();
    let motors = |name: &str| {
        wrong
            .iter()
            .any(|row| row["signal"].as_str().is_some_and(|s| s.contains(name)))
    };
    assert!(
        motors("M1") && motors("M2"),
        "the swapped motors' rows fail: {wrong:#?}"
    );
    let parameters = summary["run"]["parameters"].as_array().expect("parameters");
    assert!(
        parameters
            .iter()
            .any(|p| p["name"] == "PWM_MAIN_FUNC1" && p["new"] == "102")
    );
}

#[test]
fn the_monitor_shows_px4s_mode_arming_and_position() {
    let Some((build, _flight, dir)) = px4_test() else {
        return;
    };
    let ports = px4::free_instance();
    let gcs_port = free_udp_port();
    let _server = Process::start(
        "hil-server",
        &strings(&[
            "--firmware",
            &format!("tcpin:127.0.0.1:{}", ports.simulator()),
            "--gcs",
            &format!("udpout:127.0.0.1:{gcs_port}"),
            "--speed",
            "max",
        ]),
        dir.path(),
    );
    let px4 = px4::start(&build, ports, dir.path(), SPEED_FACTOR);
    // The monitor holds PX4's API link; PX4 is flown from its payload link (14030 + instance), which takes
    // commands as any of its MAVLink links does.
    let terminal = Terminal::run(
        &format!(
            "{} monitor --link udpin:127.0.0.1:{gcs_port} --autopilot udpin:127.0.0.1:{}",
            binary("hil-gcs").display(),
            ports.api()
        ),
        80,
        24,
    );
    let before = terminal.screen_until(LIMIT, |s| {
        s.contains("disarmed") && s.contains("AUTO.LOITER")
    });
    assert!(
        before.contains("disarmed") && before.contains("AUTO.LOITER"),
        "PX4 disarmed in its hold:\n{before}\n{}",
        px4.log()
    );
    let payload = ports.sent_to_by_px4()[0].to_string();
    let script = run_python(
        "px4_takeoff.py",
        &strings(&["--port", &payload, "--hover-s", "10"]),
        dir.path(),
        LIMIT,
    );
    let result = script_result(&script);
    assert_eq!(result["armed"], Value::Bool(true), "{result:#}");
    let flying = terminal.screen_until(Duration::from_secs(30), |s| {
        s.contains("ARMED") && s.contains("AUTO.LOITER") && s.contains("in air")
    });
    println!("{flying}");
    assert!(
        flying.contains("ARMED") && flying.contains("AUTO.LOITER") && flying.contains("in air"),
        "{flying}"
    );
    // PX4's own position estimate: the estimate row carries numbers, its height up in the air.
    let estimate = flying
        .lines()
        .skip_while(|l| !l.starts_with("Position"))
        .find(|l| l.trim_start().starts_with("estimate"))
        .unwrap_or_else(|| panic!("no position estimate row:\n{flying}"));
    let down: f64 = estimate
        .split_whitespace()
        .nth(3)
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no down value in `{estimate}`"));
    assert!(
        down < -0.5,
        "PX4's position estimate is up in the air: {estimate}"
    );
}
