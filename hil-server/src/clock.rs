//! Pacing the simulated clock against the wall clock, and measuring how late paced sends go out.
//!
//! Simulated time is counted in whole microseconds (`time_usec`, what HIL_SENSOR carries). A [`Pacer`]
//! maps a simulated instant to the monotonic wall-clock instant at which it is due at the configured
//! [`Speed`]; an [`Alarm`] wakes the server at such an instant with sub-millisecond precision (tokio's
//! timer works in whole milliseconds, too coarse for a 1 kHz IMU); [`JitterStats`] keeps a fixed-size
//! histogram of how late each paced send was.

use std::fmt;
use std::path::Path;
use std::pin::Pin;
use std::str::FromStr;
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use tokio::sync::Notify;
use tokio::time::{Instant, Sleep};

/// How fast simulated time runs against the wall clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Simulated time runs at this multiple of real time (1 = real time).
    Factor(f64),
    /// Unpaced: as fast as the firmware answers (lockstep only).
    Max,
}

impl Default for Speed {
    fn default() -> Self {
        Speed::Factor(1.0)
    }
}

impl fmt::Display for Speed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Speed::Factor(x) => write!(f, "{x}"),
            Speed::Max => f.write_str("max"),
        }
    }
}

/// Slowest accepted speed factor.
pub const MIN_SPEED: f64 = 0.01;
/// Fastest accepted speed factor (`max` is unpaced).
pub const MAX_SPEED: f64 = 1000.0;

/// A speed that is neither `max` nor a number in [`MIN_SPEED`]..=[`MAX_SPEED`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "speed must be a number from {MIN_SPEED} to {MAX_SPEED} (1 = real time) or `max` (as fast as the \
     firmware answers), got `{0}`"
)]
pub struct SpeedError(pub String);

impl FromStr for Speed {
    type Err = SpeedError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        if s.eq_ignore_ascii_case("max") {
            return Ok(Speed::Max);
        }
        match s.parse::<f64>() {
            Ok(x) if (MIN_SPEED..=MAX_SPEED).contains(&x) => Ok(Speed::Factor(x)),
            _ => Err(SpeedError(s.to_owned())),
        }
    }
}

/// The furthest a deadline is put ahead of now: a year, as good as never for a run.
pub const FAR_FUTURE: Duration = Duration::from_secs(365 * 24 * 3600);

/// `at + by`, saturating: never further than [`FAR_FUTURE`] ahead, never an overflow.
pub fn later(at: Instant, by: Duration) -> Instant {
    at.checked_add(by.min(FAR_FUTURE)).unwrap_or(at)
}

/// Wall-clock time since the Unix epoch, ns (0 before it; saturating far after).
pub(crate) fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// Maps simulated time onto wall-clock deadlines at a speed factor.
///
/// The mapping is anchored at one (wall, simulated) pair; re-anchor it after a stall (waiting for the
/// firmware, pause, fresh clock) so that the lost time is not made up in a burst.
#[derive(Debug, Clone)]
pub struct Pacer {
    speed: Speed,
    anchor_wall: Instant,
    anchor_sim_us: u64,
}

impl Pacer {
    /// A pacer at `speed` whose simulated instant `sim_us` is due at `now`.
    pub fn new(speed: Speed, now: Instant, sim_us: u64) -> Self {
        Self {
            speed,
            anchor_wall: now,
            anchor_sim_us: sim_us,
        }
    }

    /// Moves the anchor: `sim_us` is due at `now`.
    pub fn reanchor(&mut self, now: Instant, sim_us: u64) {
        self.anchor_wall = now;
        self.anchor_sim_us = sim_us;
    }

    /// Changes the speed, keeping `sim_us` due at `now`.
    pub fn set_speed(&mut self, speed: Speed, now: Instant, sim_us: u64) {
        self.speed = speed;
        self.reanchor(now, sim_us);
    }

    /// Wall-clock instant at which simulated instant `sim_us` is due; `None` when unpaced. Saturates: an
    /// instant beyond [`FAR_FUTURE`] from the anchor is due then.
    pub fn deadline(&self, sim_us: u64) -> Option<Instant> {
        match self.speed {
            Speed::Max => None,
            Speed::Factor(factor) => {
                let ahead_us = sim_us.saturating_sub(self.anchor_sim_us) as f64 / factor;
                let ahead = Duration::try_from_secs_f64(ahead_us * 1e-6).unwrap_or(FAR_FUTURE);
                Some(later(self.anchor_wall, ahead))
            }
        }
    }
}

/// How long before its instant the alarm thread stops sleeping and spins: a condition-variable timeout
/// wakes up late by the machine's timer latency (even at `SCHED_FIFO`, and with the thread's timer slack
/// at [`ALARM_TIMER_SLACK_NS`]); spinning the last stretch rings close to the instant, at the cost of up to
/// this much CPU per ring. A longer spin rings little sooner for twice the CPU (BENCHMARKS.md, real time).
pub const SPIN_BEFORE: Duration = Duration::from_micros(100);

/// A wake-up at a monotonic instant, kept by a thread of its own that sleeps on a condition variable
/// (nanosecond timeouts) until the setting's spin before the instant, spins the rest, and then notifies the
/// async side. Setting a new instant replaces the old one.
///
/// [`Alarm::rung`] also waits on tokio's own timer for the same instant (its millisecond resolution makes
/// it ring after the thread on a running clock): on a runtime whose clock is paused, which advances only
/// when every task is idle and then straight to the next tokio timer, the server's instants are reached in
/// simulated order, independent of the thread's wall clock (the in-process runs that must be the same bit
/// for bit, gcs-cli's `inprocess`).
pub struct Alarm {
    shared: Arc<AlarmShared>,
    thread: Option<JoinHandle<()>>,
    /// The latest instant set, for tokio's timer.
    wake: Option<Instant>,
    /// Tokio's timer, made at the first wait and moved from then on: a timer moved later costs an atomic
    /// store, where a new one per wait was registered and deregistered every step.
    timer: Option<Pin<Box<Sleep>>>,
}

struct AlarmShared {
    state: Mutex<AlarmState>,
    changed: Condvar,
    ring: Notify,
}

#[derive(Default)]
struct AlarmState {
    /// The thread's pending instant (cleared when it rings).
    at: Option<std::time::Instant>,
    /// How long before `at` the thread stops sleeping and spins.
    spin_before: Duration,
    stop: bool,
}

impl Default for Alarm {
    fn default() -> Self {
        Self::new()
    }
}

impl Alarm {
    /// Starts the alarm thread, with no wake-up set.
    pub fn new() -> Alarm {
        let shared = Arc::new(AlarmShared {
            state: Mutex::new(AlarmState::default()),
            changed: Condvar::new(),
            ring: Notify::new(),
        });
        let keeper = shared.clone();
        let thread = std::thread::Builder::new()
            .name("hil-alarm".into())
            .spawn(move || keeper.keep())
            .expect("spawn the alarm thread");
        Alarm {
            shared,
            thread: Some(thread),
            wake: None,
            timer: None,
        }
    }

    /// Rings at `at` (replacing any other setting, earlier or later), spinning the last `spin_before` of
    /// the wait ([`SPIN_BEFORE`] where a late ring matters; zero where on time within the timer's latency
    /// is enough, for no CPU spent spinning).
    ///
    /// The alarm thread is woken only when `at` is earlier than the pending instant (or none is pending):
    /// it re-reads the instant whenever it wakes, so a later one needs no wake-up. In lockstep the answer
    /// timeout moves later every cycle, and waking the thread for each move cost a context switch per cycle.
    pub fn set(&mut self, at: Instant, spin_before: Duration) {
        let mut state = self
            .shared
            .state
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        let sooner = state.at.is_none_or(|pending| at.into_std() < pending);
        state.at = Some(at.into_std());
        state.spin_before = spin_before;
        if sooner {
            self.shared.changed.notify_one();
        }
        self.wake = Some(at);
    }

    /// Completes when the alarm rings (at once if it rang since the last wait), or tokio's clock reaches
    /// the instant set.
    pub async fn rung(&mut self) {
        let Some(wake) = self.wake else {
            return self.shared.ring.notified().await;
        };
        let timer = match &mut self.timer {
            Some(timer) => {
                if timer.deadline() != wake {
                    timer.as_mut().reset(wake);
                }
                timer
            }
            None => self.timer.insert(Box::pin(tokio::time::sleep_until(wake))),
        };
        tokio::select! {
            biased;
            () = self.shared.ring.notified() => {}
            () = timer.as_mut() => {}
        }
    }
}

impl AlarmShared {
    fn keep(&self) {
        tighten_timer_slack();
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        loop {
            if state.stop {
                return;
            }
            state = match state.at {
                None => self
                    .changed
                    .wait(state)
                    .unwrap_or_else(PoisonError::into_inner),
                Some(at) => {
                    let now = std::time::Instant::now();
                    if now >= at {
                        state.at = None;
                        self.ring.notify_one();
                        state
                    } else if at - now > state.spin_before {
                        let sleep = at - now - state.spin_before;
                        self.changed
                            .wait_timeout(state, sleep)
                            .unwrap_or_else(PoisonError::into_inner)
                            .0
                    } else {
                        // Spin with the lock released, re-reading the instant (it may move) every turn.
                        drop(state);
                        std::hint::spin_loop();
                        self.state.lock().unwrap_or_else(PoisonError::into_inner)
                    }
                }
            };
        }
    }
}

/// Timer slack of the alarm thread, ns. Linux lets a sleep of a normal thread end up to its slack (50 µs by
/// default) late, so timer wake-ups can be coalesced; the alarm wants its wake-up on time. 1 ns (0 would
/// mean "the default"): it cut the server's send lateness at the median and the 99th percentile
/// (BENCHMARKS.md, F15).
pub const ALARM_TIMER_SLACK_NS: u64 = 1;

/// Sets the calling thread's timer slack to [`ALARM_TIMER_SLACK_NS`] through `/proc/<tid>/timerslack_ns`
/// (Linux ≥ 4.6; a thread may set its own without privileges). Where that is missing the thread keeps
/// its slack, and the alarm rings as late as the slack lets it.
fn tighten_timer_slack() {
    let set = std::fs::read_link("/proc/thread-self").and_then(|link| {
        // "<pid>/task/<tid>": the thread's own directory is /proc/<tid>.
        let tid = link.file_name().unwrap_or_default().to_owned();
        let path = Path::new("/proc").join(tid).join("timerslack_ns");
        std::fs::write(&path, ALARM_TIMER_SLACK_NS.to_string())
    });
    if let Err(e) = set {
        tracing::debug!("alarm thread keeps its timer slack: {e}");
    }
}

impl Drop for Alarm {
    fn drop(&mut self) {
        self.shared
            .state
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .stop = true;
        self.shared.changed.notify_one();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Width of one histogram bucket, µs.
const BUCKET_US: u64 = 10;
/// Number of buckets: lateness up to 100 ms is resolved to 10 µs, beyond that it counts as overflow.
const BUCKETS: usize = 10_000;

/// Lateness of paced sends: a fixed histogram (10 µs buckets up to 100 ms), the maximum, and the
/// maximum since the last [`JitterStats::take_interval_max_us`]. Recording never allocates.
#[derive(Debug, Clone)]
pub struct JitterStats {
    buckets: Vec<u64>,
    overflow: u64,
    samples: u64,
    max_us: u64,
    interval_max_us: u64,
}

/// Send-jitter figures at one moment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct JitterSnapshot {
    /// Paced sends measured.
    pub samples: u64,
    /// Median lateness, µs (upper edge of its 10 µs bucket).
    pub p50_us: u64,
    /// 99th-percentile lateness, µs (upper edge of its 10 µs bucket).
    pub p99_us: u64,
    /// Largest lateness seen, µs.
    pub max_us: u64,
    /// Sends later than half the pacing period (to 10 µs, for periods up to 200 ms): each leaves a gap of
    /// over 1.5 periods before it at the firmware, which a firmware counting such gaps sees as a missed
    /// period.
    pub over_half_period: u64,
}

impl Default for JitterStats {
    fn default() -> Self {
        Self {
            buckets: vec![0; BUCKETS],
            overflow: 0,
            samples: 0,
            max_us: 0,
            interval_max_us: 0,
        }
    }
}

impl JitterStats {
    /// Records one send that went out `lateness` after its deadline.
    pub fn record(&mut self, lateness: Duration) {
        let us = u64::try_from(lateness.as_micros()).unwrap_or(u64::MAX);
        match self.buckets.get_mut((us / BUCKET_US) as usize) {
            Some(bucket) => *bucket += 1,
            None => self.overflow += 1,
        }
        self.samples += 1;
        self.max_us = self.max_us.max(us);
        self.interval_max_us = self.interval_max_us.max(us);
    }

    /// Largest lateness since the previous call, µs; starts a new interval.
    pub fn take_interval_max_us(&mut self) -> u64 {
        std::mem::take(&mut self.interval_max_us)
    }

    /// Percentiles, maximum and late sends so far, for sends paced every `period`.
    pub fn snapshot(&self, period: Duration) -> JitterSnapshot {
        let half_period_us = u64::try_from(period.as_micros() / 2).unwrap_or(u64::MAX);
        let first_late_bucket = (half_period_us / BUCKET_US) as usize;
        let late_in_buckets: u64 = self.buckets.iter().skip(first_late_bucket).sum();
        // Beyond the histogram's range (periods over 200 ms) the overflow cannot be told apart.
        let late_overflow = if first_late_bucket <= BUCKETS {
            self.overflow
        } else {
            0
        };
        JitterSnapshot {
            samples: self.samples,
            p50_us: self.percentile_us(0.50),
            p99_us: self.percentile_us(0.99),
            max_us: self.max_us,
            over_half_period: late_in_buckets + late_overflow,
        }
    }

    fn percentile_us(&self, q: f64) -> u64 {
        if self.samples == 0 {
            return 0;
        }
        let rank = ((q * self.samples as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, count) in self.buckets.iter().enumerate() {
            seen += count;
            if seen >= rank {
                return ((i as u64 + 1) * BUCKET_US).min(self.max_us);
            }
        }
        self.max_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_parses_factor_and_max() {
        assert_eq!("2".parse::<Speed>(), Ok(Speed::Factor(2.0)));
        assert_eq!("MAX".parse::<Speed>(), Ok(Speed::Max));
        assert!("0".parse::<Speed>().is_err());
        assert!("-1".parse::<Speed>().is_err());
        assert_eq!("1000".parse::<Speed>(), Ok(Speed::Factor(MAX_SPEED)));
        let too_fast = "1e6".parse::<Speed>().unwrap_err().to_string();
        assert!(
            too_fast.contains("1e6") && too_fast.contains("1000"),
            "{too_fast}"
        );
        assert!(
            "fast"
                .parse::<Speed>()
                .unwrap_err()
                .to_string()
                .contains("fast")
        );
        assert_eq!(Speed::Factor(0.5).to_string(), "0.5");
    }

    #[test]
    fn pacer_scales_simulated_time() {
        let now = Instant::now();
        let pacer = Pacer::new(Speed::Factor(2.0), now, 1_000);
        assert_eq!(pacer.deadline(1_000), Some(now));
        assert_eq!(
            pacer.deadline(5_001_000),
            Some(now + Duration::from_millis(2_500))
        );
        assert_eq!(Pacer::new(Speed::Max, now, 0).deadline(10), None);
        let slow = Pacer::new(Speed::Factor(MIN_SPEED), now, 0);
        assert_eq!(slow.deadline(u64::MAX), Some(now + FAR_FUTURE), "saturates");
    }

    #[test]
    fn pacer_reanchor_forgets_the_stall() {
        let now = Instant::now();
        let mut pacer = Pacer::new(Speed::Factor(1.0), now, 0);
        let later = now + Duration::from_secs(3);
        pacer.reanchor(later, 4_000);
        assert_eq!(
            pacer.deadline(8_000),
            Some(later + Duration::from_millis(4))
        );
        pacer.set_speed(Speed::Factor(4.0), later, 4_000);
        assert_eq!(
            pacer.deadline(8_000),
            Some(later + Duration::from_millis(1))
        );
    }

    /// Sets an alarm `first` and then `second` after now and waits for it to ring: never before `second`.
    async fn the_latest_setting_wins(first: Duration, second: Duration) {
        let mut alarm = Alarm::new();
        let start = Instant::now();
        alarm.set(start + first, SPIN_BEFORE);
        alarm.set(start + second, SPIN_BEFORE);
        alarm.rung().await;
        assert!(
            Instant::now() >= start + second,
            "rang before {second:?}, the latest setting"
        );
    }

    #[tokio::test]
    async fn alarm_rings_after_its_instant_and_the_latest_setting_wins() {
        the_latest_setting_wins(Duration::from_secs(3600), Duration::from_millis(2)).await;
    }

    #[tokio::test]
    async fn a_later_setting_replaces_an_earlier_one_without_ringing_early() {
        the_latest_setting_wins(Duration::from_millis(1), Duration::from_millis(30)).await;
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn the_alarm_thread_sleeps_with_its_own_timer_slack() {
        let _alarm = Alarm::new();
        crate::test_support::own_threads_come_to(
            "hil-alarm",
            &ALARM_TIMER_SLACK_NS.to_string(),
            |thread| {
                let slack = std::fs::read_to_string(thread.join("timerslack_ns")).ok()?;
                Some(slack.trim().to_owned())
            },
        )
        .unwrap();
    }

    #[tokio::test]
    async fn an_earlier_setting_wakes_the_alarm_thread() {
        let mut alarm = Alarm::new();
        let start = Instant::now();
        alarm.set(start + Duration::from_secs(3600), SPIN_BEFORE);
        // Give the thread time to go to sleep on the far instant, then move it close.
        std::thread::sleep(Duration::from_millis(5));
        let soon = Instant::now() + Duration::from_millis(2);
        alarm.set(soon, SPIN_BEFORE);
        tokio::time::timeout(Duration::from_secs(20), alarm.rung())
            .await
            .expect("rings at the earlier instant, not the hour-later one");
        assert!(Instant::now() >= soon);
    }

    #[test]
    fn jitter_percentiles_from_the_histogram() {
        let period = Duration::from_micros(100);
        let mut stats = JitterStats::default();
        assert_eq!(stats.snapshot(period), JitterSnapshot::default());
        for us in 1..=100 {
            stats.record(Duration::from_micros(us));
        }
        stats.record(Duration::from_secs(1));
        let snap = stats.snapshot(period);
        assert_eq!(snap.samples, 101);
        assert_eq!(snap.p50_us, 60);
        assert_eq!(snap.p99_us, 110);
        assert_eq!(snap.max_us, 1_000_000);
        // 50–100 µs (the buckets from half the period on) and the overflowing second.
        assert_eq!(snap.over_half_period, 52);
        assert_eq!(
            stats.snapshot(Duration::from_millis(100)).over_half_period,
            1
        );
        assert_eq!(stats.take_interval_max_us(), 1_000_000);
        assert_eq!(stats.take_interval_max_us(), 0);
    }
}
