//! `hil-gcs monitor` in a real 80×24 terminal (tmux): the whole view is on screen (nothing scrolled off, no
//! line wrapped), and a silent link gets the likely causes. Skipped where tmux is not installed.

use std::process::Command;
use std::time::Duration;

fn tmux(args: &[&str]) -> Option<String> {
    let out = Command::new("tmux").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Captures the pane until `wanted` shows (a bounded number of polls), returning the last capture.
fn capture_until(session: &str, wanted: &str) -> String {
    let mut screen = String::new();
    for _ in 0..300 {
        screen = tmux(&["capture-pane", "-p", "-t", session]).unwrap_or_default();
        if screen.contains(wanted) {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    screen
}

/// Kills the tmux session even if an assertion fails.
struct Session(String);

impl Drop for Session {
    fn drop(&mut self) {
        let _ = tmux(&["send-keys", "-t", &self.0, "C-c"]);
        let _ = tmux(&["kill-session", "-t", &self.0]);
    }
}

#[test]
fn monitor_fits_an_80_by_24_terminal() {
    if tmux(&["-V"]).is_none() {
        eprintln!("tmux not installed: skipping the terminal test");
        return;
    }
    let name = format!("hil-gcs-monitor-test-{}", std::process::id());
    let command = format!(
        "{} monitor --link udpin:127.0.0.1:0",
        env!("CARGO_BIN_EXE_hil-gcs")
    );
    tmux(&[
        "new-session",
        "-d",
        "-s",
        &name,
        "-x",
        "80",
        "-y",
        "24",
        &command,
    ])
    .expect("tmux starts a session");
    let session = Session(name);

    let screen = capture_until(&session.0, "wrong port");
    let lines: Vec<&str> = screen.lines().collect();
    assert!(lines.len() <= 24, "{screen}");
    assert!(
        lines
            .first()
            .is_some_and(|l| l.starts_with("hil-gcs monitor")),
        "the header scrolled off:\n{screen}"
    );
    assert!(lines.iter().all(|l| l.chars().count() <= 80), "{screen}");
    assert!(screen.contains("no heartbeat from component 1"), "{screen}");
    assert!(screen.contains("wrong port"), "{screen}");
    assert!(screen.contains("Ctrl-C to quit"), "{screen}");
}
