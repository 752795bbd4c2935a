//! A run's progress, following simulated time: one bar per check or experiment on the terminal (indicatif,
//! its length the step's planned simulated seconds; hidden automatically when stderr is not a terminal) and,
//! when stdout is not a terminal (a CI log, a pipe, a file), one plain line per step on stdout as it ends.

use std::io::{IsTerminal as _, Write as _};
use std::sync::Arc;
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use tokio::task::JoinHandle;

use crate::session::Session;

/// Where a run's progress goes.
pub struct Progress {
    multi: MultiProgress,
    lines: bool,
}

impl Progress {
    /// Bars on stderr (shown when it is a terminal) and plain lines on stdout when stdout is not a terminal.
    pub fn standard() -> Progress {
        Progress {
            multi: MultiProgress::new(),
            lines: !std::io::stdout().is_terminal(),
        }
    }

    /// Nothing shown (each run of a sweep: the sweep shows its own progress).
    pub fn hidden() -> Progress {
        Progress {
            multi: MultiProgress::with_draw_target(ProgressDrawTarget::hidden()),
            lines: false,
        }
    }
}

/// Which step of how many, and what it is.
#[derive(Debug, Clone, PartialEq)]
pub struct StepName {
    /// 1-based position in the plan.
    pub index: usize,
    /// Steps in the plan.
    pub of: usize,
    /// `experiment hover`, `check attitude`…
    pub name: String,
}

/// One step's bar; its position follows the simulated clock until [`StepBar::finish`].
pub struct StepBar {
    bar: ProgressBar,
    ticker: JoinHandle<()>,
    step: StepName,
    lines: bool,
    session: Arc<Session>,
    sim_start: Option<f64>,
    wall_start: Instant,
}

impl StepBar {
    /// Adds a bar for `step`, planned to take `planned_s` simulated seconds.
    pub fn start(
        progress: &Progress,
        session: &Arc<Session>,
        step: StepName,
        planned_s: f64,
    ) -> StepBar {
        let length = (planned_s * 10.0).round().max(1.0) as u64;
        let bar = progress.multi.add(ProgressBar::new(length));
        bar.set_style(
            ProgressStyle::with_template("{prefix:>20} [{bar:30}] {percent:>3}%  {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_prefix(step.name.clone());
        let start = session.sim_time();
        let ticker = {
            let bar = bar.clone();
            let session = Arc::clone(session);
            tokio::spawn(async move {
                let mut tick = tokio::time::interval(Duration::from_millis(100));
                loop {
                    tick.tick().await;
                    if let (Some(t0), Some(now)) = (start, session.sim_time()) {
                        let tenths = ((now - t0) * 10.0).max(0.0) as u64;
                        bar.set_position(tenths.min(length.saturating_sub(1)));
                    }
                }
            })
        };
        StepBar {
            bar,
            ticker,
            step,
            lines: progress.lines,
            session: Arc::clone(session),
            sim_start: start,
            wall_start: Instant::now(),
        }
    }

    /// Shows what the step is doing now.
    pub fn message(&self, text: &str) {
        self.bar.set_message(text.to_string());
    }

    /// Completes the bar with the verdict (and prints the step's line, when lines are asked for).
    pub fn finish(self, pass: bool) {
        self.ticker.abort();
        self.bar.set_position(self.bar.length().unwrap_or(0));
        self.bar.finish_with_message(verdict(pass));
        if self.lines {
            let sim_s = match (self.sim_start, self.session.sim_time()) {
                (Some(a), Some(b)) => Some(b - a),
                _ => None,
            };
            let line = step_line(&self.step, pass, sim_s, self.wall_start.elapsed());
            let mut stdout = std::io::stdout().lock();
            // A closed stdout loses the line, not the run.
            let _ = writeln!(stdout, "{line}").and_then(|()| stdout.flush());
        }
    }
}

impl Drop for StepBar {
    fn drop(&mut self) {
        self.ticker.abort();
    }
}

fn verdict(pass: bool) -> &'static str {
    if pass { "PASS" } else { "FAIL" }
}

/// The plain line of a finished step: `[2/7] experiment track: PASS (30.1 s simulated, 4.2 s wall)`.
pub fn step_line(step: &StepName, pass: bool, sim_s: Option<f64>, wall: Duration) -> String {
    let sim = sim_s.map_or_else(
        || "no simulated time".to_string(),
        |s| format!("{s:.1} s simulated"),
    );
    format!(
        "[{}/{}] {}: {} ({sim}, {:.1} s wall)",
        step.index,
        step.of,
        step.name,
        verdict(pass),
        wall.as_secs_f64()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_line_is_plain_text_with_position_verdict_and_times() {
        let step = StepName {
            index: 2,
            of: 7,
            name: "experiment track".to_string(),
        };
        let line = step_line(&step, false, Some(30.06), Duration::from_millis(4240));
        assert_eq!(
            line,
            "[2/7] experiment track: FAIL (30.1 s simulated, 4.2 s wall)"
        );
        assert!(!line.contains('\u{1b}'), "no ANSI codes");
        let line = step_line(&step, true, None, Duration::ZERO);
        assert_eq!(
            line,
            "[2/7] experiment track: PASS (no simulated time, 0.0 s wall)"
        );
    }
}
