//! The async runner: owns the simulator and ground-station links and drives a [`Firmware`] with what they
//! receive, a wall-clock tick, and a shutdown signal; at shutdown it returns the run's [`RunSummary`]. It
//! also answers COMMAND_LONG / COMMAND_INT frames whose command id the dialect lacks (UNSUPPORTED, by number:
//! [`protocol::command`]) and keeps the parameter file ([`crate::params`]) up to date with every change a
//! ground station makes.

use std::fmt;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use mavlink::dialects::common::MavResult;
use protocol::Frame;
use protocol::frame::FrameEncoder;
use protocol::link::{Link, LinkEvent, LinkSender};
use protocol::stats::{LinkStats, LinkStatsSnapshot};
use serde::{Deserialize, Serialize};
// Tokio's clock, which is the wall clock except on a runtime whose clock is paused (in-process runs that
// must repeat bit for bit: there the firmware's wall clock follows simulated time, as the simulator's does).
use tokio::time::Instant;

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

/// What a run came to: printed by `hil-firmware` at exit and written as JSON with `--summary-json FILE`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Wall time from the start of the run to its shutdown, s.
    pub wall_time_s: f64,
    /// Each link's counters, the simulator link (`sim`) first, then the ground-station link (`gcs`) if any.
    pub links: Vec<LinkTraffic>,
}

/// One link's counters at the end of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkTraffic {
    /// `sim` or `gcs`.
    pub name: String,
    /// The address it was opened with.
    pub address: String,
    /// The link's own counters (frames in and out, CRC errors, bytes skipped, …).
    pub stats: LinkStatsSnapshot,
}

impl fmt::Display for RunSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "ran {:.3} s wall", self.wall_time_s)?;
        for link in &self.links {
            writeln!(
                f,
                "{:<4} {:<28} frames in {:>8}, out {:>8}; {}",
                link.name, link.address, link.stats.frames_in, link.stats.frames_out, link.stats
            )?;
        }
        Ok(())
    }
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
        self.send_frame(&frame);
    }

    fn send_frame(&mut self, frame: &Frame) {
        if let Err(error) = self.sender.send(frame) {
            tracing::debug!(link = %self.name, "not sent: {error}");
        }
    }

    /// Answers a frame that did not decode when it is a command to this autopilot with an id the dialect
    /// lacks: COMMAND_ACK UNSUPPORTED with the command's number, to its sender.
    fn answer_undecoded(&mut self, firmware: &Firmware, frame: &Frame) {
        let Some(command) = protocol::command::raw_command(frame) else {
            return;
        };
        if !firmware.takes_undecoded_command(&command) {
            return;
        }
        tracing::debug!(
            command = command.command_id,
            "command unknown to the dialect: UNSUPPORTED"
        );
        let ack = protocol::command::command_ack_frame(
            &mut self.encoder,
            command.command_id,
            MavResult::MAV_RESULT_UNSUPPORTED,
            frame.header.system_id as u8,
            frame.header.component_id,
        );
        self.send_frame(&ack);
    }
}

/// Writes the firmware's parameters to `path` (through a temporary file beside it, renamed over it).
fn save_params(firmware: &Firmware, path: &Path) {
    let text = crate::params::to_file_text(firmware.settings(), SYSTEM_ID, COMPONENT_ID);
    let temporary = path.with_extension("params.tmp");
    let written = std::fs::write(&temporary, text).and_then(|()| std::fs::rename(&temporary, path));
    match written {
        Ok(()) => tracing::info!(file = %path.display(), "parameters saved"),
        Err(error) => tracing::warn!(file = %path.display(), "parameters not saved: {error}"),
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

/// Runs the firmware on its links until `shutdown` completes (`Ok`, with the run's summary) or the
/// simulator link closes (`Err`). `gcs` is `None` when ground-station traffic shares the simulator link.
/// The firmware speaks first: a HEARTBEAT on every link at once.
pub async fn run(
    firmware: Firmware,
    sim: Link,
    gcs: Option<Link>,
    shutdown: impl Future<Output = ()>,
) -> Result<RunSummary, RunError> {
    run_with_params_file(firmware, sim, gcs, None, shutdown).await
}

/// [`run`], saving the parameters to `params_file` (QGroundControl's format) whenever a ground station
/// changes one.
pub async fn run_with_params_file(
    mut firmware: Firmware,
    mut sim: Link,
    mut gcs: Option<Link>,
    params_file: Option<PathBuf>,
    shutdown: impl Future<Output = ()>,
) -> Result<RunSummary, RunError> {
    let mut saved_revision = firmware.settings_revision();
    let start = Instant::now();
    let wall_s = || start.elapsed().as_secs_f64();
    // Taken now: the ground-station link is dropped if it closes, its counters are still reported.
    let counters: Vec<(&str, String, Arc<LinkStats>)> = std::iter::once(("sim", &sim))
        .chain(gcs.as_ref().map(|link| ("gcs", link)))
        .map(|(name, link)| (name, link.address().to_string(), link.stats()))
        .collect();
    let summary = || RunSummary {
        wall_time_s: wall_s(),
        links: counters
            .iter()
            .map(|(name, address, stats)| LinkTraffic {
                name: (*name).to_string(),
                address: address.clone(),
                stats: stats.snapshot(),
            })
            .collect(),
    };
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
            () = &mut shutdown => return Ok(summary()),
            event = sim.recv() => match event {
                Some(LinkEvent::Frame(frame)) => match &frame.message {
                    Some(message) => {
                        let out = firmware.handle(Route::Sim, &frame.header, message, wall_s());
                        dispatch(out, &mut sim_out, &mut gcs_out);
                    }
                    None => sim_out.answer_undecoded(&firmware, &frame),
                },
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
                Some(LinkEvent::Frame(frame)) => match (&frame.message, gcs_out.as_mut()) {
                    (Some(message), _) => {
                        let out = firmware.handle(Route::Gcs, &frame.header, message, wall_s());
                        dispatch(out, &mut sim_out, &mut gcs_out);
                    }
                    (None, Some(gcs_out)) => gcs_out.answer_undecoded(&firmware, &frame),
                    (None, None) => {}
                },
                Some(LinkEvent::Connected { peer }) => tracing::info!(%peer, "ground station connected"),
                Some(LinkEvent::Disconnected { peer }) => tracing::warn!(%peer, "ground station disconnected"),
                Some(LinkEvent::Refused { peer, reason }) => tracing::warn!(%peer, "ground-station link: {reason}"),
                None => {
                    tracing::warn!("ground-station link closed; flying on without it");
                    gcs = None;
                }
            },
        }
        if firmware.settings_revision() != saved_revision {
            saved_revision = firmware.settings_revision();
            if let Some(path) = &params_file {
                save_params(&firmware, path);
            }
        }
    }
}

#[cfg(test)]
mod tests;
