//! The live Foxglove view against viewers nobody here wrote: hil-server with `--foxglove` and `--record`,
//! the reference firmware flying it over UDP (lockstep), pymavlink's ground station arming, taking off and
//! having the hand hold the vehicle rolled, and tests/python/foxglove_client.py — Python `websockets` and
//! `protobuf`, decoding from the schemas the server advertises — watching the flight live, beside a viewer
//! that subscribes to everything and never reads. Then Python `mcap` reads the recording the same run made.

use std::process::Command;
use std::time::Duration;

use end_to_end::{
    Loopback, Process, free_tcp_port, free_udp_port, mcap_check, number, one_flight_at_a_time,
    python_script, run_gcs_script, script_result, strings, venv_python,
};
use serde_json::Value;

/// Wall-clock limit for the viewer to see the vehicle fly and the hold come and go.
const VIEWER_LIMIT: Duration = Duration::from_secs(150);

/// Starts tests/python/foxglove_client.py with `args` in the background.
fn viewer(args: &[&str], dir: &std::path::Path) -> Process {
    let mut command = Command::new(venv_python());
    command.arg(python_script("foxglove_client.py")).args(args);
    Process::spawn("foxglove_client", command, dir)
}

/// The entry of `channels` (the client's list of advertised channels) for `topic`.
fn channel<'a>(channels: &'a Value, topic: &str) -> &'a Value {
    channels
        .as_array()
        .expect("channels")
        .iter()
        .find(|c| c["topic"] == topic)
        .unwrap_or_else(|| panic!("{topic} not advertised: {channels:#}"))
}

#[test]
fn independent_viewers_watch_the_flight_live_and_python_mcap_reads_its_scene_and_metadata() {
    let _flight = one_flight_at_a_time();
    let dir = tempfile::tempdir().expect("temp dir");
    let record = dir.path().join("run.mcap");
    let live_port = free_tcp_port();
    let url = format!("ws://127.0.0.1:{live_port}");
    let gcs_port = free_udp_port();
    let mut bench = Loopback::start(
        dir.path(),
        gcs_port,
        "2",
        &strings(&[
            "--record",
            &record.display().to_string(),
            "--foxglove",
            &format!("127.0.0.1:{live_port}"),
        ]),
    );
    let mut watching = viewer(
        &[
            "watch",
            "--url",
            &url,
            "--until-altitude-m",
            "0.8",
            "--until-hold",
            "--give-up-s",
            "140",
        ],
        dir.path(),
    );
    let mut stalled = viewer(&["stall", "--url", &url, "--stall-s", "600"], dir.path());
    // Arms, takes off, has the hand hold the vehicle rolled 10° for 1 s and watches 12 simulated seconds.
    let gcs = run_gcs_script(
        "flight",
        gcs_port,
        &["--flight-s", "12", "--give-up-s", "120"],
        dir.path(),
        VIEWER_LIMIT,
    );
    assert!(script_result(&gcs)["error"].is_null(), "{}", gcs.logs());
    let status = watching
        .wait_timeout(VIEWER_LIMIT)
        .unwrap_or_else(|| panic!("the viewer still watches\n{}", watching.logs()));
    assert!(status.success(), "{}", watching.logs());
    let seen = script_result(&watching);
    assert!(
        stalled.is_running(),
        "the stalled viewer is still connected"
    );
    let summary = bench.stop();
    drop(stalled);

    println!(
        "viewer: {} ({}), counts {}, frames {}, entities {}, deletions {}, highest {:.2} m, {} time messages",
        seen["server_name"],
        seen["subprotocol"],
        seen["counts"],
        seen["frames"],
        seen["entities"],
        seen["deletions"],
        number(&seen, "/max_altitude_m"),
        seen["time_messages"]
    );
    assert!(
        seen["error"].is_null(),
        "{:#}\n{}",
        seen["error"],
        watching.logs()
    );
    assert_eq!(seen["subprotocol"], "foxglove.sdk.v1");
    // The channels the recording has, with their schemas: Foxglove's well-known ones as protobuf.
    let channels = &seen["channels"];
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransforms"),
        ("/scene", "foxglove.SceneUpdate"),
        ("/truth", "foxglove.PoseInFrame"),
        ("/target", "foxglove.PoseInFrame"),
        ("/events", "foxglove.Log"),
    ] {
        let c = channel(channels, topic);
        assert_eq!(c["schemaName"], schema, "{c}");
        assert_eq!(
            (&c["encoding"], &c["schemaEncoding"]),
            (&"protobuf".into(), &"protobuf".into()),
            "{c}"
        );
    }
    let motors = channel(channels, "/motors");
    assert_eq!(
        (&motors["encoding"], &motors["schemaEncoding"]),
        (&"json".into(), &"jsonschema".into())
    );
    assert_eq!(
        channel(channels, "/link/firmware/rx")["encoding"],
        "mavlink"
    );
    let recorded = summary.record.as_ref().expect("a recording");
    for topic in recorded
        .channels
        .keys()
        .filter(|t| !t.starts_with("/mavlink/"))
    {
        channel(channels, topic);
    }
    // The frame tree, decoded: world (z up) → ned → base_link → each rotor.
    let frames = &seen["frames"];
    assert_eq!(frames["ned"], "world");
    assert_eq!(frames["base_link"], "ned");
    for rotor in 0..4 {
        assert_eq!(frames[format!("rotor_{rotor}")], "base_link", "{frames}");
    }
    // Flying: base_link rose above 0.8 m in the z-up world; the rotors turned between frames.
    assert!(number(&seen, "/max_altitude_m") >= 0.8, "{seen:#}");
    for rotor in 0..4 {
        let turns = number(&seen, &format!("/rotor_turns/rotor_{rotor}"));
        assert!(
            turns >= 1.0,
            "rotor_{rotor} never turned: {}",
            seen["rotor_turns"]
        );
    }
    // The scene: the airframe, its rotors and thrust, the ground target, the trail, and the hand's hold
    // that came and was deleted.
    for id in [
        "airframe", "rotor_0", "rotor_3", "thrust", "target", "trail", "hold",
    ] {
        assert!(
            number(&seen, &format!("/entities/{id}")) >= 1.0,
            "{id}: {}",
            seen["entities"]
        );
    }
    assert!(
        number(&seen, "/deletions/hold") >= 1.0,
        "{}",
        seen["deletions"]
    );
    assert!(
        seen["time_messages"].as_u64().unwrap_or(0) > 0,
        "the server's clock"
    );
    // The loop went on with a viewer that never read: the flight finished (above) and nothing was lost
    // from the recording.
    assert_eq!(recorded.dropped, 0);
    assert_eq!(summary.faults.non_finite, 0);
    // Logs that are files, not terminals, carry no ANSI colour codes.
    for process in [&bench.server, &bench.firmware] {
        assert!(!process.stderr().contains('\u{1b}'), "{}", process.logs());
        assert!(process.stderr().contains(" INFO "), "{}", process.logs());
    }

    // The same run's recording, read by Python `mcap`: schemas, metadata, a FrameTransform per body.
    let r = mcap_check(&record, dir.path(), Duration::from_secs(120));
    assert_eq!(r["problems"], serde_json::json!({}), "{:#}", r["examples"]);
    let schema_of = |topic: &str| {
        r["channels"]
            .as_array()
            .expect("channels")
            .iter()
            .find(|c| c["topic"] == topic)
            .map(|c| (c["schema"].clone(), c["schema_encoding"].clone()))
            .unwrap_or_else(|| panic!("{topic} not in the recording"))
    };
    assert_eq!(
        schema_of("/tf"),
        ("foxglove.FrameTransforms".into(), "protobuf".into())
    );
    assert_eq!(
        schema_of("/scene"),
        ("foxglove.SceneUpdate".into(), "protobuf".into())
    );
    assert_eq!(
        schema_of("/truth/state"),
        ("hil_bench.TruthState".into(), "jsonschema".into())
    );
    let transforms = &r["transforms"];
    for (child, parent) in [
        ("ned", "world"),
        ("base_link", "ned"),
        ("rotor_0", "base_link"),
        ("rotor_1", "base_link"),
        ("rotor_2", "base_link"),
        ("rotor_3", "base_link"),
    ] {
        assert_eq!(transforms[child]["parent"], parent, "{transforms:#}");
        assert!(number(transforms, &format!("/{child}/count")) >= 1.0);
    }
    assert!(number(&r, "/entities/hold") >= 1.0, "{}", r["entities"]);
    let metadata = &r["metadata"];
    let run = &metadata["run"];
    assert_eq!(run["version"], env!("CARGO_PKG_VERSION"), "{metadata:#}");
    assert!(
        run["commit"].as_str().is_some_and(|c| !c.is_empty()),
        "{run}"
    );
    assert_eq!(run["seed"], "0");
    let command_line = run["command_line"].as_str().expect("command line");
    assert!(command_line.contains("--foxglove"), "{command_line}");
    assert_eq!(metadata["airframe"]["name"], "iris-x");
    assert!(
        metadata["airframe"]["toml"]
            .as_str()
            .is_some_and(|t| t.contains("[[rotor]]")),
        "{metadata:#}"
    );
}
