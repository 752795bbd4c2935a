//! Simulator, reference firmware and ground station in one process, joined by `Link::pair()` (the same
//! frames as over UDP, through channels, no socket): `hil_server::run`, `firmware::run` and a
//! [`crate::session::Session`] on one tokio runtime. The sweep flies its runs so, and the benchmarks
//! measure the loop so.
//!
//! On a [`Clock::Simulated`] runtime tokio's clock is paused: it advances only when every task is idle, and
//! then straight to the next timer. The server runs at speed 1 on that clock, so each lockstep cycle
//! starts only once the ground station, the server and the firmware have handled everything the previous
//! one produced, and then at exactly its simulated instant: what the ground station does lands between the
//! same two cycles in every run, and every timer (acknowledgement resends, heartbeats, timeouts) follows
//! simulated time. With the server's seed fixed a flight is the same bit for bit, however loaded the
//! machine; it still runs as fast as the loop can (nothing waits for the wall clock). [`Clock::Wall`]
//! leaves timing to the caller's runtime and speed (`Speed::Max`: as fast as the firmware answers).

use std::collections::BTreeMap;

use anyhow::Context as _;
use firmware::Firmware;
use mavlink::Message as _;
use protocol::Frame;
use protocol::link::{Link, LinkEvent};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// How the in-process runtime keeps time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    /// Tokio's clock paused, advanced by the server's own pacing at speed 1: deterministic runs whose
    /// timers follow simulated time (one thread).
    Simulated,
    /// The wall clock.
    Wall,
}

/// The runtime an in-process flight with `clock` runs on: one thread, its clock paused for
/// [`Clock::Simulated`].
pub fn runtime(clock: Clock) -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(clock == Clock::Simulated)
        .build()
}

/// Bytes of each message kind seen on the firmware link.
pub type Tapped = BTreeMap<String, u64>;

/// The firmware the in-process server flies.
pub enum UnderTest {
    /// The reference firmware, in process.
    Reference(Box<Firmware>),
    /// A firmware outside the process, on this link (PX4 SITL connecting to a `tcpin:` link).
    Link(Link),
}

/// A running loop: server (and firmware) tasks on the current runtime, and the ground-station end of the
/// simulator's ground-station link.
pub struct Loop {
    /// The ground-station end of the server's ground-station link (wrap it in a
    /// [`crate::session::Session`]); taken by the caller.
    pub gcs: Option<Link>,
    server: JoinHandle<Result<hil_server::Summary, hil_server::ServerError>>,
    firmware: Option<FirmwareTask>,
    tap: Option<JoinHandle<(Tapped, Tapped)>>,
    stop_server: oneshot::Sender<()>,
}

/// The in-process reference firmware's task and its stop signal.
struct FirmwareTask {
    task: JoinHandle<Result<firmware::RunSummary, firmware::RunError>>,
    stop: oneshot::Sender<()>,
}

/// What a stopped loop reports.
pub struct Stopped {
    /// The server's exit summary.
    pub server: hil_server::Summary,
    /// Tapped loops: bytes per message kind, server → firmware and firmware → server.
    pub tapped: Option<(Tapped, Tapped)>,
}

impl Loop {
    /// Starts the server with `config` flying `firmware` on the current tokio runtime; with `tap` (and the
    /// reference firmware), a relay between the two counts the bytes of every message kind both ways.
    pub fn start(config: hil_server::Config, firmware: UnderTest, tap: bool) -> Loop {
        let (server_firmware_end, firmware, tap) = match firmware {
            UnderTest::Link(link) => (link, None, None),
            UnderTest::Reference(firmware) => {
                let (server_end, firmware_end) = Link::pair();
                let (firmware_link, tap) = if tap {
                    let (relay_end, firmware_link) = Link::pair();
                    let relay = tokio::spawn(relay_both(firmware_end, relay_end));
                    (firmware_link, Some(relay))
                } else {
                    (firmware_end, None)
                };
                let (stop, stopped) = oneshot::channel::<()>();
                let task =
                    tokio::spawn(firmware::run(*firmware, firmware_link, None, async move {
                        let _ = stopped.await;
                    }));
                (server_end, Some(FirmwareTask { task, stop }), tap)
            }
        };
        let (server_gcs, gcs) = Link::pair();
        let (stop_server, server_stop) = oneshot::channel::<()>();
        let server = tokio::spawn(hil_server::run(
            config,
            server_firmware_end,
            vec![server_gcs],
            async move {
                let _ = server_stop.await;
            },
        ));
        Loop {
            gcs: Some(gcs),
            server,
            firmware,
            tap,
            stop_server,
        }
    }

    /// Stops the server (which finishes its recording), then the firmware; returns the server's summary.
    pub async fn stop(self) -> anyhow::Result<Stopped> {
        let _ = self.stop_server.send(());
        let server = self
            .server
            .await
            .context("the in-process server panicked")?
            .context("the in-process server")?;
        if let Some(firmware) = self.firmware {
            let _ = firmware.stop.send(());
            let _ = firmware.task.await;
        }
        let tapped = match self.tap {
            Some(tap) => Some(tap.await.context("the firmware-link tap panicked")?),
            None => None,
        };
        Ok(Stopped { server, tapped })
    }
}

/// Relays both directions between two links until either closes; returns (first → second, second → first)
/// bytes per message kind.
async fn relay_both(mut a: Link, mut b: Link) -> (Tapped, Tapped) {
    let (to_b, to_a) = (b.sender(), a.sender());
    let (mut ab, mut ba) = (Tapped::new(), Tapped::new());
    let count = |counts: &mut Tapped, frame: &Frame| {
        let name = frame.message.as_ref().map_or_else(
            || format!("id {}", frame.msg_id),
            |m| m.message_name().to_string(),
        );
        *counts.entry(name).or_default() += frame.raw.len() as u64;
    };
    loop {
        tokio::select! {
            biased;
            event = a.recv() => match event {
                Some(LinkEvent::Frame(frame)) => { count(&mut ab, &frame); let _ = to_b.send(&frame); }
                Some(_) => {}
                None => break,
            },
            event = b.recv() => match event {
                Some(LinkEvent::Frame(frame)) => { count(&mut ba, &frame); let _ = to_a.send(&frame); }
                Some(_) => {}
                None => break,
            },
        }
    }
    (ab, ba)
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::time::Duration;

    use firmware::FirmwareConfig;
    use hil_server::Speed;
    use vehicle_model::control::Gains;

    use super::*;
    use crate::flight::Flight;
    use crate::session::Session;
    use crate::testing::iris_x;

    /// Arms, takes off, holds the vehicle pitched for a second and lets it hover: the truth at the end and
    /// the simulated time of the take-off.
    fn fly_once(seed: u64) -> (u64, [f64; 3], f64) {
        let runtime = runtime(Clock::Simulated).unwrap();
        runtime.block_on(async {
            let airframe = iris_x();
            let mut config = hil_server::Config::new(airframe.clone());
            config.speed = Speed::Factor(1.0);
            config.seed = seed;
            config.environment.wind.gust_sigma_m_s = 0.3;
            let firmware = Firmware::new(&airframe, &Gains::default(), &FirmwareConfig::default());
            let mut flying = Loop::start(config, UnderTest::Reference(Box::new(firmware)), false);
            let session = Arc::new(Session::from_link(flying.gcs.take().unwrap(), false));
            session
                .wait_for_vehicle(Duration::from_secs(10))
                .await
                .unwrap();
            let flight = Flight::new(Arc::clone(&session));
            flight.arm().await.unwrap();
            flight.takeoff().await.unwrap();
            let took_off = session.sim_time().unwrap();
            session
                .sim(protocol::SimCommand::HoldAttitude {
                    roll_offset_deg: 0.0,
                    pitch_offset_deg: 8.0,
                    yaw_offset_deg: 0.0,
                    duration_s: 1.0,
                })
                .await
                .unwrap();
            session.sleep_sim(3.0).await.unwrap();
            let truth = session.with(|t| t.truth_pos_ned_m.unwrap());
            drop(flight);
            drop(session);
            let stopped = flying.stop().await.unwrap();
            (stopped.server.cycles, truth, took_off)
        })
    }

    #[test]
    fn a_simulated_clock_flight_is_the_same_bit_for_bit() {
        let first = fly_once(3);
        let second = fly_once(3);
        assert_eq!(first.0, second.0, "cycles");
        assert_eq!(
            first.1.map(f64::to_bits),
            second.1.map(f64::to_bits),
            "{first:?} / {second:?}"
        );
        assert_eq!(first.2.to_bits(), second.2.to_bits());
        let other = fly_once(4);
        assert_ne!(first.1, other.1, "another seed flies differently");
    }
}
