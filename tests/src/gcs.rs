//! The end-to-end tests' ground station: `hil-gcs`'s own [`Session`] and [`Flight`] (the connection, the
//! telemetry, commands with their ACKs, arming and take-off in simulated time) listening where
//! `hil-server --gcs udpout:…` sends, plus a log of what the tests assert on and the session's telemetry
//! does not keep ([`Received`]): every STATUSTEXT in arrival order, every truth sample with its simulated
//! time, how many truth and servo messages were finite and in range, how many of each NAMED_VALUE_FLOAT
//! came, and who sent to it.
//!
//! Every wait here takes a wall-clock `limit`: a give-up bound so a broken run fails instead of hanging,
//! never a timing requirement.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use gcs_cli::{Flight, Session, Telemetry};
use mavlink::dialects::common::MavMessage;
use protocol::Address;
use protocol::frame::Frame;
use protocol::ids::{SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::link::{Link, LinkEvent, LinkOptions};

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

/// What the ground station has received so far, beyond the session's telemetry.
#[derive(Debug, Clone, Default)]
pub struct Received {
    /// Frames received, decoded or not.
    pub frames: u64,
    /// Complete STATUSTEXT texts, in arrival order (chunks joined as `hil-gcs` joins them; the simulator's
    /// start with `sim: `).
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
    /// Addresses that have sent to this ground station (the server's GCS socket among them).
    pub peers: Vec<SocketAddr>,
    /// Joins STATUSTEXT chunks; each completed text is moved to `texts` at once.
    statustext: Telemetry,
}

impl Received {
    fn on_event(&mut self, event: &LinkEvent) {
        match event {
            LinkEvent::Frame(frame) => self.on_frame(frame),
            LinkEvent::Connected { peer } => self.peers.extend(peer.parse::<SocketAddr>().ok()),
            LinkEvent::Disconnected { .. } | LinkEvent::Refused { .. } => {}
        }
    }

    fn on_frame(&mut self, frame: &Frame) {
        self.frames += 1;
        let Some(message) = &frame.message else {
            return;
        };
        let simulator = u8::try_from(frame.header.system_id) == Ok(SIM_SYSTEM_ID)
            && frame.header.component_id == SIM_COMPONENT_ID;
        match message {
            MavMessage::STATUSTEXT(_) => {
                self.statustext
                    .apply(&frame.header, message, Instant::now());
                self.texts.extend(self.statustext.status_texts.drain(..));
            }
            MavMessage::DEBUG_VECT(data) if simulator => {
                self.truth_messages_checked += 1;
                if ![data.x, data.y, data.z].iter().all(|v| v.is_finite()) {
                    self.truth_messages_non_finite += 1;
                }
                if data.name.to_str() == Ok("truth_pos") {
                    self.truth.push(TruthSample {
                        time_usec: data.time_usec,
                        pos_ned_m: [data.x, data.y, data.z].map(f64::from),
                    });
                }
            }
            MavMessage::HIL_STATE_QUATERNION(d) if simulator => {
                self.truth_messages_checked += 1;
                let rates = [d.rollspeed, d.pitchspeed, d.yawspeed];
                let mut floats = d.attitude_quaternion.iter().chain(&rates);
                if !floats.all(|v| v.is_finite()) {
                    self.truth_messages_non_finite += 1;
                }
            }
            MavMessage::SERVO_OUTPUT_RAW(d) if simulator => {
                self.servo_messages += 1;
                let servos = [d.servo1_raw, d.servo2_raw, d.servo3_raw, d.servo4_raw];
                let out = servos
                    .iter()
                    .filter(|s| !(1000..=2000).contains(*s))
                    .count();
                self.servo_out_of_range += out as u64;
            }
            MavMessage::NAMED_VALUE_FLOAT(d) if simulator => {
                let name = d.name.to_str().unwrap_or_default().to_owned();
                let entry = self.named.entry(name).or_insert((0.0, 0));
                *entry = (d.value, entry.1 + 1);
            }
            _ => {}
        }
    }
}

/// A ground station on a UDP port of its own.
pub struct Gcs {
    flight: Flight,
    received: Arc<Mutex<Received>>,
}

impl Gcs {
    /// Listens on a UDP port of its own on 127.0.0.1 (start the server with `--gcs udpout:127.0.0.1:`
    /// [`Gcs::port`]).
    pub async fn listen() -> Gcs {
        let address: Address = "udpin:127.0.0.1:0".parse().expect("a valid udpin address");
        let link = Link::open(&address, &LinkOptions::default())
            .await
            .unwrap_or_else(|e| panic!("ground station on {address}: {e}"));
        let received = Arc::new(Mutex::new(Received::default()));
        let session = {
            let received = Arc::clone(&received);
            Session::from_link_observed(link, false, move |event| lock(&received).on_event(event))
        };
        Gcs {
            flight: Flight::new(Arc::new(session)),
            received,
        }
    }

    /// The UDP port it listens on.
    pub fn port(&self) -> u16 {
        self.session()
            .local_addr()
            .expect("a bound UDP socket has a local address")
            .port()
    }

    /// The session: telemetry, link counters, commands, waiting for the vehicle.
    pub fn session(&self) -> &Session {
        self.flight.session()
    }

    /// Flying as `hil-gcs` does: arm, take off, modes.
    pub fn flight(&self) -> &Flight {
        &self.flight
    }

    /// A copy of what was received so far.
    pub fn received(&self) -> Received {
        lock(&self.received).clone()
    }

    /// Waits for up to `limit` until `done` holds (checked as frames arrive); returns whether it did.
    pub async fn wait_until(&self, limit: Duration, done: impl Fn(&Received) -> bool) -> bool {
        self.session()
            .wait_until(|_| done(&lock(&self.received)), limit)
            .await
            .is_ok()
    }

    /// Waits for a STATUSTEXT containing `needle` among the texts from index `from` on; returns it.
    pub async fn wait_text(&self, needle: &str, from: usize, limit: Duration) -> Option<String> {
        let found = |r: &Received| {
            r.texts
                .iter()
                .skip(from)
                .find(|text| text.contains(needle))
                .cloned()
        };
        self.wait_until(limit, |r| found(r).is_some()).await;
        found(&lock(&self.received))
    }

    /// Waits until `count` more truth samples than index `from` have come; returns those samples.
    pub async fn collect_truth(
        &self,
        from: usize,
        count: usize,
        limit: Duration,
    ) -> Vec<TruthSample> {
        self.wait_until(limit, |r| r.truth.len() >= from + count)
            .await;
        lock(&self.received)
            .truth
            .iter()
            .skip(from)
            .copied()
            .collect()
    }
}

fn lock(received: &Mutex<Received>) -> MutexGuard<'_, Received> {
    received
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}
