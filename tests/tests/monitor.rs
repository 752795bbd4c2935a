//! `hil-gcs monitor` in a real 80×24 terminal (tmux): the whole view is on screen (nothing scrolled off, no
//! line wrapped), and a silent link gets the likely causes.

use std::time::Duration;

use end_to_end::binary;
use end_to_end::terminal::Terminal;

#[test]
fn monitor_fits_an_80_by_24_terminal() {
    let command = format!(
        "{} monitor --link udpin:127.0.0.1:0",
        binary("hil-gcs").display()
    );
    let terminal = Terminal::run(&command, 80, 24);
    let screen = terminal.screen_until(Duration::from_secs(30), |s| s.contains("wrong port"));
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
