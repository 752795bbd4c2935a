//! A real 80×24 terminal for the programs that draw one (`hil-gcs monitor`): a detached tmux session running
//! the command, its screen captured on demand, killed when dropped. Needs tmux (scripts/test.sh installs it).

use std::process::Command;
use std::time::Duration;

fn tmux(args: &[&str]) -> Option<String> {
    let out = Command::new("tmux").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).into_owned())
}

/// A tmux session of `columns` × `rows` running one command; Ctrl-C and killed when dropped.
pub struct Terminal {
    name: String,
}

impl Terminal {
    /// Starts `command` (a shell command line) in a detached session of its own.
    pub fn run(command: &str, columns: u16, rows: u16) -> Terminal {
        assert!(
            tmux(&["-V"]).is_some(),
            "tmux is missing: run scripts/test.sh (it installs tmux), or `apt-get install tmux`"
        );
        use std::sync::atomic::{AtomicU32, Ordering};
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let name = format!(
            "hil-bench-test-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        );
        let (columns, rows) = (columns.to_string(), rows.to_string());
        tmux(&[
            "new-session",
            "-d",
            "-s",
            &name,
            "-x",
            &columns,
            "-y",
            &rows,
            command,
        ])
        .expect("tmux starts a session");
        Terminal { name }
    }

    /// The screen now.
    pub fn screen(&self) -> String {
        tmux(&["capture-pane", "-p", "-t", &self.name]).unwrap_or_default()
    }

    /// Captures the screen until `shown` holds for it (at most `limit`, polling), returning the last capture.
    pub fn screen_until(&self, limit: Duration, shown: impl Fn(&str) -> bool) -> String {
        let deadline = std::time::Instant::now() + limit;
        loop {
            let screen = self.screen();
            if shown(&screen) || std::time::Instant::now() >= deadline {
                return screen;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Terminal {
    fn drop(&mut self) {
        let _ = tmux(&["send-keys", "-t", &self.name, "C-c"]);
        let _ = tmux(&["kill-session", "-t", &self.name]);
    }
}
