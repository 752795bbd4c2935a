//! The ground station of the loop runs: `gcs_cli`'s [`Session`] (the one `hil-gcs` flies with) and its
//! [`Flight`] for the bench's opening — arm (retried while the estimator settles), take off to the default
//! height and hold it — plus what only the benchmark needs on top: simulated time in µs, waits that poll
//! instead of waking on every frame, a sparser truth while a loop is measured, and the real-time factor over
//! a window of wall time.
//!
//! It reads one [`Link`] on the caller's tokio runtime: a `udpin` socket for the cross-process runs
//! (`hil-server --gcs udpout:127.0.0.1:PORT`), or the ground-station end of a `Link::pair()` in process,
//! where it shares the server's thread and costs no wake-up across threads.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use gcs_cli::{Flight, Session, Telemetry};
use hil_server::HIL_STATE_QUATERNION_ID;
use mavlink::dialects::common::{MavCmd, MavResult};
use protocol::ids::{SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::link::Link;

/// How often the simulated-time waits look at the telemetry (they do not wake on frames, so the loop being
/// measured is not interrupted; at 1000× real time that overshoots by about a simulated second, which no
/// figure depends on).
const POLL: Duration = Duration::from_millis(1);

/// Simulated µs between the simulator's truth messages while a loop is measured ([`Gcs::quiet_truth`]):
/// sparse enough that the truth rarely adds a datagram to the ones the firmware's forwarded traffic fills
/// (every ≈ 15 cycles), dense enough to time a 4 s window to 0.2 % at 40× real time.
pub const QUIET_TRUTH_US: f32 = 250_000.0;

/// A running ground station.
pub struct Gcs {
    session: Arc<Session>,
}

impl Gcs {
    /// Listens on a free loopback UDP port (give it to `hil-server --gcs udpout:127.0.0.1:PORT`).
    pub async fn udp() -> Result<Gcs> {
        let address = "udpin:127.0.0.1:0".parse()?;
        let session = Session::open(&address, false).await?;
        Ok(Gcs {
            session: Arc::new(session),
        })
    }

    /// Reads `link` on the current tokio runtime.
    pub fn over_link(link: Link) -> Gcs {
        Gcs {
            session: Arc::new(Session::from_link(link, false)),
        }
    }

    /// The UDP port it listens on (`None` in process).
    pub fn port(&self) -> Option<u16> {
        self.session.local_addr().map(|a| a.port())
    }

    /// The latest simulated time, µs.
    pub fn sim_usec(&self) -> Option<u64> {
        self.session.sim_time().map(|s| (s * 1e6).round() as u64)
    }

    /// The simulator's latest NAMED_VALUE_FLOAT `name` (`jitter_us`, `rtf`, …).
    pub fn sim_value(&self, name: &str) -> Option<f64> {
        self.session.with(|t| t.sim_values.get(name).copied())
    }

    /// True altitude above the floor, m (NaN before the first truth).
    pub fn altitude_m(&self) -> f64 {
        self.session
            .with(Telemetry::truth_altitude_m)
            .unwrap_or(f64::NAN)
    }

    /// Waits until simulated time reaches `sim_usec` (false after `timeout` of wall time), looking every
    /// [`POLL`].
    pub async fn wait_sim(&self, sim_usec: u64, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self.sim_usec().is_some_and(|t| t >= sim_usec) {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(POLL).await;
        }
    }

    /// The bench's opening: waits for both heartbeats, arms and takes off to the firmware's default height
    /// with `gcs_cli`'s [`Flight`], returning once the vehicle holds it. `timeout` is wall time for the whole.
    pub async fn arm_and_take_off(&self, timeout: Duration) -> Result<()> {
        let opening = async {
            self.session.wait_for_vehicle(timeout).await?;
            let flight = Flight::new(self.session.clone());
            flight.arm().await?;
            flight.takeoff().await
        };
        tokio::time::timeout(timeout, opening)
            .await
            .with_context(|| format!("arming and taking off took more than {timeout:?}"))?
    }

    /// Asks the simulator for truth every [`QUIET_TRUTH_US`] instead of every 20 ms simulated, so the
    /// measuring ground station wakes less often in the loop it measures (BENCHMARKS.md, F19).
    pub async fn quiet_truth(&self) -> Result<()> {
        let result = self
            .session
            .command(
                SIM_SYSTEM_ID,
                SIM_COMPONENT_ID,
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [
                    HIL_STATE_QUATERNION_ID as f32,
                    QUIET_TRUTH_US,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                ],
            )
            .await?;
        if result != MavResult::MAV_RESULT_ACCEPTED {
            bail!("the simulator answered the truth interval with {result:?}");
        }
        Ok(())
    }

    /// Real-time factor over `window` of wall time from now: simulated µs advanced / wall µs, the simulated
    /// time read at the two ends of the window.
    pub async fn real_time_factor(&self, window: Duration) -> Result<f64> {
        let sim0 = self.sim_usec().context("no simulated time seen yet")?;
        let wall0 = Instant::now();
        tokio::time::sleep(window).await;
        let sim1 = self.sim_usec().context("no simulated time seen")?;
        let wall_us = wall0.elapsed().as_secs_f64() * 1e6;
        if wall_us <= 0.0 || sim1 <= sim0 {
            bail!("simulated time did not advance in {window:?}");
        }
        Ok((sim1 - sim0) as f64 / wall_us)
    }
}
