//! Helpers for the server's integration tests: a scripted firmware, a scripted ground station, and a
//! server started on links the test made (in process, or sockets on port 0).
//!
//! Waits are bounded by [`HANG_GUARD`] so a broken server fails a test instead of hanging it; no test
//! asserts on how long anything took.

#![allow(dead_code)] // each test binary uses its own subset of these helpers

use std::path::Path;
use std::time::Duration;

use hil_server::FIRMWARE_PEERS;
use hil_server::{Config, ServerSummary};
use mavlink::dialects::common::{
    COMMAND_ACK_DATA, HIL_SENSOR_DATA, MavCmd, MavMessage, STATUSTEXT_DATA,
};
use protocol::address::Address;
use protocol::frame::{Frame, FrameEncoder};
use protocol::link::{Link, LinkEvent, LinkOptions, PeerPolicy};
use protocol::mapping::{self, HeartbeatKind};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use vehicle_model::{Airframe, MotorCommands};

/// Upper bound on any single wait: only reached when something is broken.
pub const HANG_GUARD: Duration = Duration::from_secs(20);

/// The Iris-like airframe with default settings.
pub fn iris_config() -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/airframes/iris-x.toml");
    Config::new(Airframe::load(&path).expect("iris airframe loads"))
}

/// Opens a link on `address` (e.g. `udpin:127.0.0.1:0`) with the default options.
pub async fn open(address: &str) -> Link {
    open_with(address, PeerPolicy::Many).await
}

/// Opens the server's firmware link on `address` as the binary does ([`FIRMWARE_PEERS`]).
pub async fn open_firmware_link(address: &str) -> Link {
    open_with(address, FIRMWARE_PEERS).await
}

async fn open_with(address: &str, peers: PeerPolicy) -> Link {
    let address: Address = address.parse().expect("valid address");
    let options = LinkOptions {
        peers,
        ..LinkOptions::default()
    };
    Link::open(&address, &options).await.expect("link opens")
}

/// A server running on a task, stopped by [`Running::stop`].
pub struct Running {
    stop: oneshot::Sender<()>,
    task: JoinHandle<Result<ServerSummary, hil_server::ServerError>>,
}

/// Starts the server with `config` on the given links.
pub fn start(config: Config, firmware: Link, gcs: Vec<Link>) -> Running {
    let (stop, stopped) = oneshot::channel::<()>();
    let task = tokio::spawn(hil_server::run(config, firmware, gcs, async move {
        let _ = stopped.await;
    }));
    Running { stop, task }
}

/// Starts the server with `config`, a firmware and a ground station in process (`Link::pair()`); returns
/// it with the firmware's end and the ground station's.
pub fn start_with_firmware_and_gcs(config: Config) -> (Running, Peer, Peer) {
    let (server_end, firmware_end) = Link::pair();
    let (gcs_server_end, gcs_end) = Link::pair();
    let server = start(config, server_end, vec![gcs_server_end]);
    (server, Peer::firmware(firmware_end), Peer::gcs(gcs_end))
}

impl Running {
    /// Stops the server and returns its summary.
    pub async fn stop(self) -> ServerSummary {
        let _ = self.stop.send(());
        tokio::time::timeout(HANG_GUARD, self.task)
            .await
            .expect("server stops")
            .expect("server task")
            .expect("server runs")
    }
}

/// One end of a link driven by the test, speaking as `system_id`/`component_id`.
pub struct Peer {
    pub link: Link,
    encoder: FrameEncoder,
}

impl Peer {
    /// The firmware's side (system 1, component 1) on a link already open; see [`Peer::connect_firmware`]
    /// for a TCP client.
    pub fn firmware(link: Link) -> Self {
        Self {
            link,
            encoder: FrameEncoder::new(1, 1),
        }
    }

    /// The firmware's side as PX4 SITL connects: a `tcpout` client that, once connected, says HEARTBEAT.
    pub async fn connect_firmware(address: &str) -> Self {
        let mut firmware = Self::firmware(open(address).await);
        match firmware.event().await {
            LinkEvent::Connected { .. } => firmware.heartbeat(),
            other => panic!("expected the connection first, got {other:?}"),
        }
        firmware
    }

    /// A ground station (system 255, component 190, like QGroundControl).
    pub fn gcs(link: Link) -> Self {
        Self {
            link,
            encoder: FrameEncoder::new(255, 190),
        }
    }

    /// Sends a message.
    pub fn send(&mut self, message: &MavMessage) {
        let frame = self.encoder.encode(message);
        self.link.sender().send(&frame).expect("frame queued");
    }

    /// The next event; panics after [`HANG_GUARD`].
    pub async fn event(&mut self) -> LinkEvent {
        tokio::time::timeout(HANG_GUARD, self.link.recv())
            .await
            .expect("an event within the hang guard")
            .expect("link open")
    }

    /// The next frame matching `pick`, skipping everything else.
    pub async fn next<T>(&mut self, mut pick: impl FnMut(&Frame) -> Option<T>) -> T {
        loop {
            if let LinkEvent::Frame(frame) = self.event().await
                && let Some(found) = pick(&frame)
            {
                return found;
            }
        }
    }

    /// The next HIL_SENSOR.
    pub async fn next_sensor(&mut self) -> HIL_SENSOR_DATA {
        self.next(|f| match &f.message {
            Some(MavMessage::HIL_SENSOR(d)) => Some(d.clone()),
            _ => None,
        })
        .await
    }

    /// The next COMMAND_ACK.
    pub async fn next_ack(&mut self) -> COMMAND_ACK_DATA {
        self.next(|f| match &f.message {
            Some(MavMessage::COMMAND_ACK(d)) => Some(d.clone()),
            _ => None,
        })
        .await
    }

    /// The next STATUSTEXT (reassembled from its chunks) whose text contains `needle`.
    pub async fn statustext_containing(&mut self, needle: &str) -> String {
        let mut chunks: Vec<(u16, String)> = Vec::new();
        self.next(|f| {
            let Some(MavMessage::STATUSTEXT(d)) = &f.message else {
                return None;
            };
            let part = text(d);
            let complete = if d.id == 0 {
                part
            } else {
                let last = part.len() < 50;
                chunks.push((d.id, part));
                if !last {
                    return None;
                }
                let whole: String = chunks
                    .iter()
                    .filter(|(id, _)| *id == d.id)
                    .map(|(_, p)| p.as_str())
                    .collect();
                chunks.retain(|(id, _)| *id != d.id);
                whole
            };
            complete.contains(needle).then_some(complete)
        })
        .await
    }

    /// Answers a HIL_SENSOR as PX4 SITL does (lockstep flag, echoed `time_usec`).
    pub fn answer(&mut self, time_usec: u64, motors: &MotorCommands) {
        self.send(&mapping::hil_actuator_controls(
            time_usec, motors, true, true,
        ));
    }

    /// Sends the firmware's HEARTBEAT.
    pub fn heartbeat(&mut self) {
        self.send(&mapping::heartbeat(HeartbeatKind::Quadrotor {
            armed: false,
        }));
    }

    /// Sends a COMMAND_LONG to system 1, `component` (params 5 to 7 zero).
    pub fn command(&mut self, component: u8, command: MavCmd, params: [f32; 4]) {
        let [p1, p2, p3, p4] = params;
        let params = [p1, p2, p3, p4, 0.0, 0.0, 0.0];
        self.send(&mapping::command_long(1, component, command, params));
    }
}

/// The text of a STATUSTEXT.
pub fn text(d: &STATUSTEXT_DATA) -> String {
    let bytes: [u8; 50] = d.text.into();
    let len = bytes.iter().position(|&b| b == 0).unwrap_or(50);
    String::from_utf8_lossy(&bytes[..len]).into_owned()
}

/// Skips HIL_SENSORs until the first of a fresh clock (time_usec = one period) and returns it.
pub async fn fresh_clock(firmware: &mut Peer, period_us: u64) -> HIL_SENSOR_DATA {
    loop {
        let sensor = firmware.next_sensor().await;
        if sensor.time_usec == period_us {
            return sensor;
        }
    }
}

/// Acts as PX4 SITL does for `answers` answers: answers the HIL_SENSOR at `time_usec`, then every one that
/// follows, checking each new one is exactly one period later (a resend repeats the time and is answered
/// again). Returns the time of the last HIL_SENSOR received, which is left unanswered.
pub async fn px4_steps(
    firmware: &mut Peer,
    mut time_usec: u64,
    period_us: u64,
    answers: usize,
) -> u64 {
    for _ in 0..answers {
        firmware.answer(time_usec, &[0.0; 4]);
        let next = firmware.next_sensor().await.time_usec;
        assert!(
            next == time_usec || next == time_usec + period_us,
            "HIL_SENSOR {next} after {time_usec}: not a resend nor one period later"
        );
        time_usec = next;
    }
    time_usec
}
