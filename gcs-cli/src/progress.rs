//! Progress bars (indicatif) that follow simulated time: one bar per check or experiment, its length the
//! step's planned simulated seconds. Hidden automatically when stderr is not a terminal.

use std::sync::Arc;
use std::time::Duration;

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use tokio::task::JoinHandle;

use crate::session::Session;

/// One step's bar; its position follows the simulated clock until [`StepBar::finish`].
pub struct StepBar {
    bar: ProgressBar,
    ticker: JoinHandle<()>,
}

impl StepBar {
    /// Adds a bar named `name` for a step planned to take `planned_s` simulated seconds.
    pub fn start(
        multi: &MultiProgress,
        session: &Arc<Session>,
        name: &str,
        planned_s: f64,
    ) -> StepBar {
        let length = (planned_s * 10.0).round().max(1.0) as u64;
        let bar = multi.add(ProgressBar::new(length));
        bar.set_style(
            ProgressStyle::with_template("{prefix:>20} [{bar:30}] {percent:>3}%  {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_prefix(name.to_string());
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
        StepBar { bar, ticker }
    }

    /// Shows what the step is doing now.
    pub fn message(&self, text: &str) {
        self.bar.set_message(text.to_string());
    }

    /// Completes the bar with the verdict.
    pub fn finish(self, pass: bool) {
        self.ticker.abort();
        self.bar.set_position(self.bar.length().unwrap_or(0));
        self.bar
            .finish_with_message(if pass { "PASS" } else { "FAIL" });
    }
}

impl Drop for StepBar {
    fn drop(&mut self) {
        self.ticker.abort();
    }
}
