//! The async runner: owns the simulator and ground-station links and drives a [`Firmware`] with what they
//! receive, a wall-clock tick, and a shutdown signal.

use std::future::Future;
use std::time::{Duration, Instant};

use protocol::frame::FrameEncoder;
use protocol::link::{Link, LinkEvent, LinkSender};

use crate::firmware::{COMPONENT_ID, Firmware, Outgoing, Route, SYSTEM_ID};

/// Period of the wall-clock tick ([`Firmware::idle`]).
pub const IDLE_TICK: Duration = Duration::from_millis(100);

/// Why the runner stopped before its shutdown signal.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The simulator link closed for good.
    #[error("simulator link {address} closed")]
    SimulatorClosed {
        /// The link's address.
        address: String,
    },
}

/// One link's sending side with its own MAVLink sequence numbers.
struct Endpoint {
    sender: LinkSender,
    encoder: FrameEncoder,
    name: String,
}

impl Endpoint {
    fn new(link: &Link) -> Endpoint {
        Endpoint {
            sender: link.sender(),
            encoder: FrameEncoder::new(SYSTEM_ID, COMPONENT_ID),
            name: link.address().to_string(),
        }
    }

    fn send(&mut self, message: &mavlink::dialects::common::MavMessage) {
        let frame = self.encoder.encode(message);
        if let Err(error) = self.sender.send(&frame) {
            tracing::debug!(link = %self.name, "not sent: {error}");
        }
    }
}

/// Sends each message on its route: [`Route::Gcs`] goes to the simulator link when there is no GCS link
/// (the simulator routes it to the ground stations), [`Route::All`] to every link once.
fn dispatch(out: Vec<Outgoing>, sim: &mut Endpoint, gcs: &mut Option<Endpoint>) {
    for Outgoing { route, message } in out {
        match (route, gcs.as_mut()) {
            (Route::Sim, _) | (Route::Gcs, None) | (Route::All, None) => sim.send(&message),
            (Route::Gcs, Some(gcs)) => gcs.send(&message),
            (Route::All, Some(gcs)) => {
                sim.send(&message);
                gcs.send(&message);
            }
        }
    }
}

/// The next event of an optional link; pending forever when there is none (or it closed).
async fn recv_optional(link: &mut Option<Link>) -> Option<LinkEvent> {
    match link {
        Some(link) => link.recv().await,
        None => std::future::pending().await,
    }
}

/// Runs the firmware on its links until `shutdown` completes (`Ok`) or the simulator link closes (`Err`).
/// `gcs` is `None` when ground-station traffic shares the simulator link. The firmware speaks first: a
/// HEARTBEAT on every link at once.
pub async fn run(
    mut firmware: Firmware,
    mut sim: Link,
    mut gcs: Option<Link>,
    shutdown: impl Future<Output = ()>,
) -> Result<(), RunError> {
    let start = Instant::now();
    let wall_s = || start.elapsed().as_secs_f64();
    let mut sim_out = Endpoint::new(&sim);
    let mut gcs_out = gcs.as_ref().map(Endpoint::new);
    let mut tick = tokio::time::interval(IDLE_TICK);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tokio::pin!(shutdown);
    loop {
        // Biased: sensors already waiting in the socket are handled before the wall-clock tick, so a
        // descheduled firmware does not mistake its own stall for a silent simulator.
        tokio::select! {
            biased;
            () = &mut shutdown => return Ok(()),
            event = sim.recv() => match event {
                Some(LinkEvent::Frame(frame)) => {
                    if let Some(message) = &frame.message {
                        let out = firmware.handle(Route::Sim, &frame.header, message, wall_s());
                        dispatch(out, &mut sim_out, &mut gcs_out);
                    }
                }
                Some(LinkEvent::Connected { peer }) => {
                    tracing::info!(%peer, "simulator connected");
                    dispatch(firmware.sim_connected(), &mut sim_out, &mut gcs_out);
                }
                Some(LinkEvent::Disconnected { peer }) => tracing::warn!(%peer, "simulator disconnected"),
                Some(LinkEvent::Refused { peer, reason }) => tracing::warn!(%peer, "simulator link: {reason}"),
                None => {
                    return Err(RunError::SimulatorClosed { address: sim.address().to_string() });
                }
            },
            _ = tick.tick() => dispatch(firmware.idle(wall_s()), &mut sim_out, &mut gcs_out),
            event = recv_optional(&mut gcs) => match event {
                Some(LinkEvent::Frame(frame)) => {
                    if let Some(message) = &frame.message {
                        let out = firmware.handle(Route::Gcs, &frame.header, message, wall_s());
                        dispatch(out, &mut sim_out, &mut gcs_out);
                    }
                }
                Some(LinkEvent::Connected { peer }) => tracing::info!(%peer, "ground station connected"),
                Some(LinkEvent::Disconnected { peer }) => tracing::warn!(%peer, "ground station disconnected"),
                Some(LinkEvent::Refused { peer, reason }) => tracing::warn!(%peer, "ground-station link: {reason}"),
                None => {
                    tracing::warn!("ground-station link closed; flying on without it");
                    gcs = None;
                }
            },
        }
    }
}

#[cfg(test)]
mod tests;
