//! Serial end to end: hil-server in real-time (HITL) mode and the reference firmware talk MAVLink over a
//! cross-process pty pair made by socat (`pty,raw,echo=0` at both ends, 921600 baud as a real USB HITL
//! link is configured), while a pymavlink ground station on UDP arms, takes off, and measures the hover
//! against the firmware's setpoints with the simulator's truth (tests/python/gcs.py `hover`).
//!
//! The bounds are the seed paper's: altitude error < 5 cm, horizontal < 10 cm, pitch and roll < 2°, yaw < 5°.

#![cfg(unix)]

use std::time::Duration;

use end_to_end::{
    Process, ServerSummary, fixture, free_udp_port, number, one_flight_at_a_time, pty_pair,
    run_gcs_script, script_result, stop_with_summary, strings, summary_link,
};

const BAUD: u32 = 921_600;
/// Simulated (= wall, in real time) seconds of hover measured.
const HOVER_S: f64 = 20.0;
/// The paper's bounds.
const MAX_ALTITUDE_ERROR_M: f64 = 0.05;
const MAX_HORIZONTAL_ERROR_M: f64 = 0.10;
const MAX_TILT_ERROR_DEG: f64 = 2.0;
const MAX_YAW_ERROR_DEG: f64 = 5.0;

#[test]
fn realtime_hil_over_a_pty_pair_hovers_within_the_papers_bounds() {
    let _flight = one_flight_at_a_time();
    let dir = tempfile::tempdir().expect("temp dir");
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let _socat = pty_pair(&a, &b, dir.path());
    let gcs_port = free_udp_port();
    let airframe = fixture("airframes/iris-x.toml").display().to_string();

    // Neither binary has a flag for protocol's serial bandwidth model (LinkOptions::bandwidth_model): the
    // server checks the link budget at start instead, and prints it.
    let mut server = Process::start_with_summary(
        "hil-server",
        &strings(&[
            "--mode",
            "realtime",
            "--airframe",
            &airframe,
            "--firmware",
            &format!("serial:{}:{BAUD}", a.display()),
            "--gcs",
            &format!("udpout:127.0.0.1:{gcs_port}"),
        ]),
        dir.path(),
    );
    // A generous wall-clock HIL_SENSOR failsafe: a descheduled firmware on a loaded machine would
    // otherwise land mid-hover (see the report of issue 7).
    let _firmware = Process::start(
        "hil-firmware",
        &strings(&[
            "--airframe",
            &airframe,
            "--sim",
            &format!("serial:{}:{BAUD}", b.display()),
            "--gcs",
            "none",
            "--sensor-timeout-s",
            "3",
        ]),
        dir.path(),
    );

    let gcs = run_gcs_script(
        "hover",
        gcs_port,
        &[
            "--settle-s",
            "3",
            "--hover-s",
            &HOVER_S.to_string(),
            "--give-up-s",
            "120",
        ],
        dir.path(),
        Duration::from_secs(150),
    );
    let summary: ServerSummary = stop_with_summary(&mut server, Duration::from_secs(20));
    println!("hil-server exit summary:\n{}", server.stdout().trim_end());
    let stderr = server.stderr();
    if let Some((_, budget)) = stderr.split_once("serial link budget") {
        println!("serial link budget{}", budget.lines().next().unwrap_or(""));
    }

    let r = script_result(&gcs);
    assert!(
        r["error"].is_null(),
        "the ground station gave up: {}\n{}\n{}",
        r["error"],
        gcs.logs(),
        server.logs()
    );
    let h = &r["hover"];
    println!(
        "serial hover over {:.1} s: {} position samples, {} attitude samples; max errors: altitude {:.3} m, \
         horizontal {:.3} m, roll {:.2}°, pitch {:.2}°, yaw {:.2}°; ground station: {} frames, {} receive errors",
        number(&r, "/hover_sim_s"),
        h["position_samples"],
        h["attitude_samples"],
        number(h, "/max_altitude_error_m"),
        number(h, "/max_horizontal_error_m"),
        number(h, "/max_roll_error_deg"),
        number(h, "/max_pitch_error_deg"),
        number(h, "/max_yaw_error_deg"),
        r["frames"],
        r["receive_errors"],
    );

    assert_eq!(number(&r, "/arm_result"), 0.0, "arm ACCEPTED");
    assert_eq!(number(&r, "/takeoff_result"), 0.0, "take-off ACCEPTED");
    assert!(number(&r, "/hover_sim_s") >= HOVER_S);
    // At least 10 samples per simulated second of each (the simulator publishes truth at ~50 Hz).
    for samples in ["/position_samples", "/attitude_samples"] {
        assert!(number(h, samples) >= 10.0 * HOVER_S, "{samples}: {h:#}");
    }
    assert_eq!(
        number(h, "/setpoints_without_horizontal"),
        0.0,
        "position mode"
    );
    assert!(
        number(h, "/max_altitude_error_m") < MAX_ALTITUDE_ERROR_M,
        "{h:#}"
    );
    assert!(
        number(h, "/max_horizontal_error_m") < MAX_HORIZONTAL_ERROR_M,
        "{h:#}"
    );
    assert!(
        number(h, "/max_roll_error_deg") < MAX_TILT_ERROR_DEG,
        "{h:#}"
    );
    assert!(
        number(h, "/max_pitch_error_deg") < MAX_TILT_ERROR_DEG,
        "{h:#}"
    );
    assert!(number(h, "/max_yaw_error_deg") < MAX_YAW_ERROR_DEG, "{h:#}");

    // The serial line itself: nothing broken arrived at either end of the UDP side, nor at the server's
    // end of the pty.
    assert_eq!(number(&r, "/receive_errors"), 0.0);
    assert_eq!(summary.faults.crc_errors, 0, "{summary:?}");
    assert!(summary_link(&summary, "firmware").frames_in > 0);
}
