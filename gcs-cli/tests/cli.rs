//! The `hil-gcs` binary as a user meets it: its help, and what it says when nobody answers.

use std::process::Command;

fn hil_gcs() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hil-gcs"))
}

#[test]
fn help_lists_the_commands() {
    let out = hil_gcs().arg("--help").output().unwrap();
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    for command in ["monitor", "check", "experiment", "bench"] {
        assert!(help.contains(command), "{help}");
    }
    let out = hil_gcs().args(["bench", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for flag in ["--firmware", "--seed", "--out", "--airframe"] {
        assert!(help.contains(flag), "{help}");
    }
}

#[test]
fn a_bad_address_lists_the_accepted_forms() {
    let out = hil_gcs()
        .args(["monitor", "--link", "udp:127.0.0.1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("udpin:HOST:PORT"), "{err}");
}

#[test]
fn silence_is_an_error_naming_the_address_and_the_causes() {
    let dir = tempfile::tempdir().unwrap();
    let out = hil_gcs()
        .args(["check", "attitude", "--link", "udpin:127.0.0.1:0", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no HEARTBEAT on udpin:127.0.0.1:0"), "{err}");
    assert!(
        err.contains("wrong port") && err.contains("not started"),
        "{err}"
    );
}

#[test]
fn a_missing_airframe_is_named() {
    let out = hil_gcs()
        .args([
            "check",
            "all",
            "--airframe",
            "no/such/airframe.toml",
            "--link",
            "udpin:127.0.0.1:0",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no/such/airframe.toml"), "{err}");
}
