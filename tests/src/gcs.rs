//! A small ground station for the end-to-end tests, written with the `protocol` crate: it listens where
//! `hil-server --gcs udpout:…` sends, keeps what the tests look at (heartbeats, STATUSTEXT reassembled
//! from its chunks, the simulator's truth, its NAMED_VALUE_FLOAT statistics, how many truth messages were
//! finite), and sends commands: arm (retried while the firmware answers TEMPORARILY_REJECTED), take off,
//! sim control.
//!
//! Every wait takes a wall-clock `limit`: a give-up bound so a broken run fails instead of hanging, never
//! a timing requirement.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::net::SocketAddr;
use std::time::Duration;

use mavlink::dialects::common::{
    COMMAND_ACK_DATA, COMMAND_LONG_DATA, MavCmd, MavMessage, MavResult,
};
use protocol::frame::{Frame, FrameEncoder};
use protocol::ids::{AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::link::{Link, LinkEvent, LinkOptions};
use protocol::stats::LinkStatsSnapshot;
use protocol::{Address, SimCommand};
use tokio::time::Instant;

/// System id this ground station sends as (QGroundControl's).
pub const GCS_SYSTEM_ID: u8 = 255;
/// Component id this ground station sends as (MAV_COMP_ID_MISSIONPLANNER).
pub const GCS_COMPONENT_ID: u8 = 190;
/// The firmware's autopilot: system 1, component 1.
pub const AUTOPILOT: (u8, u8) = (SIM_SYSTEM_ID, AUTOPILOT_COMPONENT_ID);
/// The simulator: system 1, component 51.
pub const SIMULATOR: (u8, u8) = (SIM_SYSTEM_ID, SIM_COMPONENT_ID);

/// How long one command attempt waits for its COMMAND_ACK before it is sent again.
const ACK_WAIT: Duration = Duration::from_secs(1);
/// Pause between attempts the firmware answered TEMPORARILY_REJECTED (its estimator is still settling).
const RETRY_PAUSE: Duration = Duration::from_millis(200);
/// Bytes of text one STATUSTEXT carries.
const STATUSTEXT_LEN: usize = 50;

/// One DEBUG_VECT `truth_pos` from the simulator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Simulated time of the sample, µs (a fresh clock after a firmware reconnect starts again from 0).
    pub time_usec: u64,
    /// Truth NED position, m.
    pub pos_ned_m: [f64; 3],
}

impl TruthSample {
    /// Height above the origin, m (−down).
    pub fn altitude_m(&self) -> f64 {
        -self.pos_ned_m[2]
    }
}

/// What the ground station has received so far.
#[derive(Debug, Default)]
pub struct Telemetry {
    /// Frames received.
    pub frames: u64,
    /// (system, component) of every HEARTBEAT seen.
    pub heartbeats: BTreeSet<(u8, u8)>,
    /// Complete STATUSTEXT texts, in arrival order (chunked texts reassembled).
    pub texts: Vec<String>,
    /// Every DEBUG_VECT `truth_pos` from the simulator, in arrival order.
    pub truth: Vec<TruthSample>,
    /// HIL_STATE_QUATERNION and DEBUG_VECT messages from the simulator whose numbers were checked.
    pub truth_messages_checked: u64,
    /// Of those, messages with a NaN or infinite field.
    pub truth_messages_non_finite: u64,
    /// SERVO_OUTPUT_RAW messages from the simulator.
    pub servo_messages: u64,
    /// Servo values outside 1000..=2000 µs (the motor commands the simulator applied, as PWM).
    pub servo_out_of_range: u64,
    /// Latest NAMED_VALUE_FLOAT of each name from the simulator, and how many of that name came.
    pub named: BTreeMap<String, (f32, u64)>,
    /// Every COMMAND_ACK received, in arrival order.
    pub acks: Vec<COMMAND_ACK_DATA>,
}

/// A ground station on a UDP port of its own.
pub struct Gcs {
    link: Link,
    encoder: FrameEncoder,
    telemetry: Telemetry,
    peers: Vec<String>,
    partial_texts: HashMap<(u32, u8, u16), Vec<u8>>,
}

impl Gcs {
    /// Listens on `udpin:127.0.0.1:port` (start the server with `--gcs udpout:127.0.0.1:port`).
    pub async fn listen(port: u16) -> Gcs {
        let address: Address = format!("udpin:127.0.0.1:{port}")
            .parse()
            .expect("a valid udpin address");
        let link = Link::open(&address, &LinkOptions::default())
            .await
            .unwrap_or_else(|e| panic!("ground station on {address}: {e}"));
        Gcs {
            link,
            encoder: FrameEncoder::new(GCS_SYSTEM_ID, GCS_COMPONENT_ID),
            telemetry: Telemetry::default(),
            peers: Vec::new(),
            partial_texts: HashMap::new(),
        }
    }

    /// What was received so far.
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    /// The counters of the ground station's own link (CRC errors, unknown ids, … of what it received).
    pub fn link_stats(&self) -> LinkStatsSnapshot {
        self.link.stats().snapshot()
    }

    /// Addresses that have sent to this ground station (the server's GCS socket among them).
    pub fn peers(&self) -> Vec<SocketAddr> {
        self.peers.iter().filter_map(|p| p.parse().ok()).collect()
    }

    /// Receives for up to `limit`, until `done` holds; returns whether it did.
    pub async fn pump_until(
        &mut self,
        limit: Duration,
        mut done: impl FnMut(&Telemetry) -> bool,
    ) -> bool {
        let deadline = Instant::now() + limit;
        loop {
            if done(&self.telemetry) {
                return true;
            }
            match tokio::time::timeout_at(deadline, self.link.recv()).await {
                Ok(Some(event)) => self.on_event(event),
                Ok(None) | Err(_) => return done(&self.telemetry),
            }
        }
    }

    /// Receives for `duration`, whatever comes.
    pub async fn pump_for(&mut self, duration: Duration) {
        self.pump_until(duration, |_| false).await;
    }

    /// Waits for a HEARTBEAT from each of `components` (system, component).
    pub async fn wait_heartbeats(&mut self, components: &[(u8, u8)], limit: Duration) -> bool {
        self.pump_until(limit, |t| {
            components.iter().all(|c| t.heartbeats.contains(c))
        })
        .await
    }

    /// Waits for a STATUSTEXT containing `needle` among the texts from index `from` on; returns it.
    pub async fn wait_text(
        &mut self,
        needle: &str,
        from: usize,
        limit: Duration,
    ) -> Option<String> {
        let found = |t: &Telemetry| {
            t.texts
                .iter()
                .skip(from)
                .find(|text| text.contains(needle))
                .cloned()
        };
        self.pump_until(limit, |t| found(t).is_some()).await;
        found(&self.telemetry)
    }

    /// Waits for a truth sample from index `from` on at or above `altitude_m`; returns it.
    pub async fn wait_altitude(
        &mut self,
        from: usize,
        altitude_m: f64,
        limit: Duration,
    ) -> Option<TruthSample> {
        let reached = |t: &Telemetry| {
            t.truth
                .iter()
                .skip(from)
                .find(|s| s.altitude_m() >= altitude_m)
                .copied()
        };
        self.pump_until(limit, |t| reached(t).is_some()).await;
        reached(&self.telemetry)
    }

    /// Waits until `count` more truth samples than index `from` have come; returns those samples.
    pub async fn collect_truth(
        &mut self,
        from: usize,
        count: usize,
        limit: Duration,
    ) -> Vec<TruthSample> {
        self.pump_until(limit, |t| t.truth.len() >= from + count)
            .await;
        self.telemetry.truth.iter().skip(from).copied().collect()
    }

    /// Sends a message as this ground station.
    pub fn send(&mut self, message: &MavMessage) {
        let frame = self.encoder.encode(message);
        self.send_frame(&frame);
    }

    fn send_frame(&self, frame: &Frame) {
        self.link
            .sender()
            .send(frame)
            .unwrap_or_else(|e| panic!("ground station send: {e}"));
    }

    /// Sends COMMAND_LONG `command` to `target` once and waits up to `wait` for its COMMAND_ACK.
    pub async fn command_once(
        &mut self,
        target: (u8, u8),
        command: MavCmd,
        params: [f32; 7],
        wait: Duration,
    ) -> Option<MavResult> {
        let [param1, param2, param3, param4, param5, param6, param7] = params;
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: target.0,
            target_component: target.1,
            command,
            confirmation: 0,
            param1,
            param2,
            param3,
            param4,
            param5,
            param6,
            param7,
        }));
        self.wait_ack(command, wait).await
    }

    /// Sends `command` until the target acknowledges it with something other than TEMPORARILY_REJECTED (an
    /// attempt without an answer counts as lost and is sent again); gives up after `limit`. Returns the
    /// final result and the attempts it took.
    pub async fn command(
        &mut self,
        target: (u8, u8),
        command: MavCmd,
        params: [f32; 7],
        limit: Duration,
    ) -> Result<(MavResult, u32), String> {
        let deadline = Instant::now() + limit;
        let mut attempts = 0;
        let mut last = None;
        while Instant::now() < deadline {
            attempts += 1;
            last = self.command_once(target, command, params, ACK_WAIT).await;
            match last {
                Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED) => {
                    self.pump_for(RETRY_PAUSE).await
                }
                Some(result) => return Ok((result, attempts)),
                None => {}
            }
        }
        Err(format!(
            "{command:?} to {target:?}: no final answer after {attempts} attempts (last {last:?}); \
             recent texts: {:?}",
            self.recent_texts()
        ))
    }

    /// Arms the firmware (COMMAND_LONG 400, param1 = 1); returns the attempts it took.
    pub async fn arm(&mut self, limit: Duration) -> Result<u32, String> {
        let params = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let (result, attempts) = self
            .command(
                AUTOPILOT,
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                params,
                limit,
            )
            .await?;
        self.accepted("arm", result)?;
        Ok(attempts)
    }

    /// Takes off to the firmware's default height (COMMAND_LONG 22, param7 = NaN).
    pub async fn take_off(&mut self, limit: Duration) -> Result<(), String> {
        let params = [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, f32::NAN];
        let (result, _) = self
            .command(AUTOPILOT, MavCmd::MAV_CMD_NAV_TAKEOFF, params, limit)
            .await?;
        self.accepted("take-off", result)
    }

    /// Sends a sim-control command to the simulator until it answers; returns the answer.
    pub async fn sim_command(
        &mut self,
        command: &SimCommand,
        limit: Duration,
    ) -> Result<MavResult, String> {
        let MavMessage::COMMAND_LONG(data) = command.to_command_long(SIMULATOR.0, SIMULATOR.1)
        else {
            unreachable!("sim commands are COMMAND_LONG");
        };
        let params = [
            data.param1,
            data.param2,
            data.param3,
            data.param4,
            data.param5,
            data.param6,
            data.param7,
        ];
        self.command(SIMULATOR, data.command, params, limit)
            .await
            .map(|(result, _)| result)
    }

    fn accepted(&self, what: &str, result: MavResult) -> Result<(), String> {
        if result == MavResult::MAV_RESULT_ACCEPTED {
            Ok(())
        } else {
            Err(format!(
                "{what} refused: {result:?}; recent texts: {:?}",
                self.recent_texts()
            ))
        }
    }

    fn recent_texts(&self) -> &[String] {
        let texts = &self.telemetry.texts;
        &texts[texts.len().saturating_sub(5)..]
    }

    async fn wait_ack(&mut self, command: MavCmd, wait: Duration) -> Option<MavResult> {
        let from = self.telemetry.acks.len();
        let ack = |t: &Telemetry| {
            t.acks[from..]
                .iter()
                .find(|a| a.command == command)
                .map(|a| a.result)
        };
        self.pump_until(wait, |t| ack(t).is_some()).await;
        ack(&self.telemetry)
    }

    fn on_event(&mut self, event: LinkEvent) {
        match event {
            LinkEvent::Frame(frame) => self.on_frame(&frame),
            LinkEvent::Connected { peer } => self.peers.push(peer),
            LinkEvent::Disconnected { .. } => {}
        }
    }

    fn on_frame(&mut self, frame: &Frame) {
        self.telemetry.frames += 1;
        let Some(message) = &frame.message else {
            return;
        };
        let from = (
            u8::try_from(frame.header.system_id).unwrap_or(u8::MAX),
            frame.header.component_id,
        );
        let simulator = from == SIMULATOR;
        let t = &mut self.telemetry;
        match message {
            MavMessage::HEARTBEAT(_) => {
                t.heartbeats.insert(from);
            }
            MavMessage::STATUSTEXT(data) => {
                let bytes: [u8; STATUSTEXT_LEN] = data.text.into();
                let len = bytes.iter().position(|&b| b == 0).unwrap_or(STATUSTEXT_LEN);
                let key = (frame.header.system_id, frame.header.component_id, data.id);
                let text = if data.id == 0 {
                    Some(bytes[..len].to_vec())
                } else {
                    let partial = self.partial_texts.entry(key).or_default();
                    partial.extend_from_slice(&bytes[..len]);
                    (len < STATUSTEXT_LEN)
                        .then(|| self.partial_texts.remove(&key).unwrap_or_default())
                };
                if let Some(text) = text {
                    t.texts.push(String::from_utf8_lossy(&text).into_owned());
                }
            }
            MavMessage::COMMAND_ACK(data) => t.acks.push(data.clone()),
            MavMessage::DEBUG_VECT(data) if simulator => {
                t.truth_messages_checked += 1;
                if ![data.x, data.y, data.z].iter().all(|v| v.is_finite()) {
                    t.truth_messages_non_finite += 1;
                }
                if data.name.to_str() == Ok("truth_pos") {
                    t.truth.push(TruthSample {
                        time_usec: data.time_usec,
                        pos_ned_m: [data.x, data.y, data.z].map(f64::from),
                    });
                }
            }
            MavMessage::HIL_STATE_QUATERNION(d) if simulator => {
                t.truth_messages_checked += 1;
                let rates = [d.rollspeed, d.pitchspeed, d.yawspeed];
                let mut floats = d.attitude_quaternion.iter().chain(&rates);
                if !floats.all(|v| v.is_finite()) {
                    t.truth_messages_non_finite += 1;
                }
            }
            MavMessage::SERVO_OUTPUT_RAW(d) if simulator => {
                t.servo_messages += 1;
                let servos = [d.servo1_raw, d.servo2_raw, d.servo3_raw, d.servo4_raw];
                let out = servos
                    .iter()
                    .filter(|s| !(1000..=2000).contains(*s))
                    .count();
                t.servo_out_of_range += out as u64;
            }
            MavMessage::NAMED_VALUE_FLOAT(d) if simulator => {
                let name = d.name.to_str().unwrap_or_default().to_owned();
                let entry = t.named.entry(name).or_insert((0.0, 0));
                *entry = (d.value, entry.1 + 1);
            }
            _ => {}
        }
    }
}
