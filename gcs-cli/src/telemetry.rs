//! What the ground station knows of the vehicle and the simulator, folded from received messages.
//!
//! [`Telemetry::apply`] is pure (the receive instant is passed in), so the monitor's rendering and the checks'
//! windows can be tested on synthetic messages. Every sample is stamped with **simulated** time: the simulator's
//! own messages carry it (`HIL_STATE_QUATERNION` and `DEBUG_VECT` `time_usec`, `SYSTEM_TIME`), and firmware
//! messages get the simulated time last seen when they arrive.

use std::collections::{BTreeMap, VecDeque};
use std::time::Instant;

use mavlink::MavHeader;
use mavlink::dialects::common::{
    MavAutopilot, MavLandedState, MavMessage, MavModeFlag, STATUSTEXT_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion};
use protocol::ids::{AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID};
use vehicle_model::ROTOR_COUNT;

use crate::mode::px4_mode_name;

/// How many STATUSTEXT lines are kept.
const STATUS_LINES: usize = 4;

/// Roll, pitch, yaw (Z-Y-X, as MAVLink's ATTITUDE), rad.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Euler {
    /// Roll, rad.
    pub roll_rad: f64,
    /// Pitch, rad.
    pub pitch_rad: f64,
    /// Yaw, rad.
    pub yaw_rad: f64,
}

impl Euler {
    /// From a MAVLink quaternion `[w, x, y, z]`.
    pub fn from_wxyz(q: [f32; 4]) -> Euler {
        let [w, x, y, z] = q.map(f64::from);
        let (roll_rad, pitch_rad, yaw_rad) =
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).euler_angles();
        Euler {
            roll_rad,
            pitch_rad,
            yaw_rad,
        }
    }

    /// As `[roll, pitch, yaw]` in degrees.
    pub fn degrees(&self) -> [f64; 3] {
        [self.roll_rad, self.pitch_rad, self.yaw_rad].map(f64::to_degrees)
    }
}

/// The firmware's attitude setpoint (ATTITUDE_TARGET).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AttitudeTarget {
    /// Setpoint attitude.
    pub attitude: Euler,
    /// Collective thrust setpoint, normalised 0..1.
    pub thrust: f64,
}

/// The simulator's camera sighting of the mark (its LANDING_TARGET), as an off-board vision computer sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// Simulated time of the capture, s.
    pub capture_time_s: f64,
    /// Offsets from the optical axis along the image axes, rad (`vehicle_model::sensors::MarkObservation`).
    pub angles_rad: [f64; 2],
}

/// The autopilot's (component 1) identity and state from its HEARTBEAT.
#[derive(Debug, Clone, PartialEq)]
pub struct FirmwareState {
    /// Its MAVLink system id.
    pub system_id: u8,
    /// When its last HEARTBEAT arrived (wall clock).
    pub last_heartbeat: Instant,
    /// HEARTBEAT `custom_mode`.
    pub custom_mode: u32,
    /// Whether `base_mode` carries the custom-mode flag (the mode is then meaningful).
    pub custom_mode_valid: bool,
    /// Armed (base_mode bit 128).
    pub armed: bool,
    /// Autopilot type it reports.
    pub autopilot: MavAutopilot,
}

impl FirmwareState {
    /// Flight-mode name (PX4 layout), or `-` when the custom-mode flag is absent.
    pub fn mode_name(&self) -> String {
        if self.custom_mode_valid {
            px4_mode_name(self.custom_mode)
        } else {
            "-".to_string()
        }
    }
}

/// A time series stamped with simulated seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct Series<T> {
    samples: Vec<(f64, T)>,
}

impl<T> Default for Series<T> {
    fn default() -> Self {
        Series {
            samples: Vec::new(),
        }
    }
}

impl<T: Copy> Series<T> {
    /// Appends a sample (a sample older than the last one restarts the series: the simulator was restarted).
    pub fn push(&mut self, time_s: f64, value: T) {
        if self.samples.last().is_some_and(|(t, _)| time_s < *t) {
            self.samples.clear();
        }
        self.samples.push((time_s, value));
    }

    /// Samples with `from_s <= t < to_s`.
    pub fn window(&self, from_s: f64, to_s: f64) -> &[(f64, T)] {
        let start = self.samples.partition_point(|(t, _)| *t < from_s);
        let end = self.samples.partition_point(|(t, _)| *t < to_s);
        &self.samples[start..end.max(start)]
    }

    /// All samples.
    pub fn all(&self) -> &[(f64, T)] {
        &self.samples
    }

    /// The latest sample at or before `time_s`.
    pub fn at(&self, time_s: f64) -> Option<T> {
        let end = self.samples.partition_point(|(t, _)| *t <= time_s);
        end.checked_sub(1).map(|i| self.samples[i].1)
    }
}

/// Mean of array-valued samples, or `None` for an empty window.
pub fn mean<const N: usize>(samples: &[(f64, [f64; N])]) -> Option<[f64; N]> {
    if samples.is_empty() {
        return None;
    }
    let mut sum = [0.0; N];
    for (_, v) in samples {
        for (s, x) in sum.iter_mut().zip(v) {
            *s += x;
        }
    }
    Some(sum.map(|s| s / samples.len() as f64))
}

/// Recorded time series for the checks, experiments and plots.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct History {
    /// Truth attitude (HIL_STATE_QUATERNION).
    pub truth_attitude: Series<Euler>,
    /// Truth position NED, m (DEBUG_VECT `truth_pos`).
    pub truth_pos_ned_m: Series<[f64; 3]>,
    /// Mark position NED, m (DEBUG_VECT `target_pos`).
    pub target_pos_ned_m: Series<[f64; 3]>,
    /// Motor commands the simulator received (SERVO_OUTPUT_RAW), normalised 0..1, output order.
    pub motors: Series<[f64; ROTOR_COUNT]>,
    /// The firmware's attitude setpoint (ATTITUDE_TARGET).
    pub attitude_target: Series<AttitudeTarget>,
    /// The firmware's position setpoint NED, m (POSITION_TARGET_LOCAL_NED, mark-relative frame).
    pub position_target_ned_m: Series<[f64; 3]>,
}

/// Everything the ground station has seen, latest values plus (optionally) the history.
#[derive(Debug, Clone, Default)]
pub struct Telemetry {
    /// The autopilot, once its HEARTBEAT was seen.
    pub firmware: Option<FirmwareState>,
    /// When the simulator's (component 51) last HEARTBEAT arrived.
    pub simulator_heartbeat: Option<Instant>,
    /// Latest simulated time, s.
    pub sim_time_s: Option<f64>,
    /// The firmware's attitude estimate (ATTITUDE).
    pub attitude: Option<Euler>,
    /// The firmware's attitude setpoint (ATTITUDE_TARGET).
    pub attitude_target: Option<AttitudeTarget>,
    /// The firmware's position estimate NED, m (LOCAL_POSITION_NED: the reference firmware's is relative to the
    /// mark, PX4's to its EKF origin).
    pub local_pos_ned_m: Option<[f64; 3]>,
    /// The firmware's velocity estimate NED, m/s (LOCAL_POSITION_NED).
    pub local_vel_ned_m_s: Option<[f64; 3]>,
    /// The firmware's position setpoint NED, m.
    pub position_target_ned_m: Option<[f64; 3]>,
    /// Truth attitude.
    pub truth_attitude: Option<Euler>,
    /// Truth position NED, m.
    pub truth_pos_ned_m: Option<[f64; 3]>,
    /// Mark position NED, m.
    pub target_pos_ned_m: Option<[f64; 3]>,
    /// Motor commands the simulator received, normalised.
    pub motors: Option<[f64; ROTOR_COUNT]>,
    /// The camera's latest sighting of the mark.
    pub sighting: Option<Sighting>,
    /// The autopilot's rangefinder reading (DISTANCE_SENSOR), m; `None` when out of range.
    pub range_m: Option<f64>,
    /// EXTENDED_SYS_STATE landed state.
    pub landed_state: Option<MavLandedState>,
    /// SYS_STATUS battery voltage, V.
    pub battery_v: Option<f64>,
    /// The simulator's NAMED_VALUE_FLOAT statistics (`rtf`, `fw_crc_err`, `fw_lost`, `clamped`, `jitter_us`…).
    pub sim_values: BTreeMap<String, f64>,
    /// Latest STATUSTEXT lines, oldest first.
    pub status_texts: VecDeque<String>,
    /// STATUSTEXT chunks waiting for the rest of their text, by (component, id).
    status_pending: BTreeMap<(u8, u16), String>,
    /// Frames received per (system, component).
    pub frames_by_source: BTreeMap<(u8, u8), u64>,
    /// Time series, when recording.
    pub history: Option<History>,
}

impl Telemetry {
    /// An empty view; `record` keeps the [`History`] (the monitor does not, to stay bounded).
    pub fn new(record: bool) -> Telemetry {
        Telemetry {
            history: record.then(History::default),
            ..Telemetry::default()
        }
    }

    /// Folds one received message in. `now` is the wall-clock receive instant.
    pub fn apply(&mut self, header: &MavHeader, message: &MavMessage, now: Instant) {
        let system_id = u8::try_from(header.system_id).unwrap_or(u8::MAX);
        let component = header.component_id;
        *self
            .frames_by_source
            .entry((system_id, component))
            .or_default() += 1;
        if component == SIM_COMPONENT_ID {
            self.apply_simulator(message, now);
        } else if component == AUTOPILOT_COMPONENT_ID {
            self.apply_firmware(system_id, message, now);
        }
    }

    fn apply_simulator(&mut self, message: &MavMessage, now: Instant) {
        match message {
            MavMessage::HEARTBEAT(_) => self.simulator_heartbeat = Some(now),
            MavMessage::HIL_STATE_QUATERNION(m) => {
                let t = usec(m.time_usec);
                self.sim_time_s = Some(t);
                let attitude = Euler::from_wxyz(m.attitude_quaternion);
                self.truth_attitude = Some(attitude);
                self.record(|h| h.truth_attitude.push(t, attitude));
            }
            MavMessage::DEBUG_VECT(m) => {
                let t = usec(m.time_usec);
                self.sim_time_s = Some(t);
                let v = [m.x, m.y, m.z].map(f64::from);
                match m.name.to_str().unwrap_or("") {
                    "truth_pos" => {
                        self.truth_pos_ned_m = Some(v);
                        self.record(|h| h.truth_pos_ned_m.push(t, v));
                    }
                    "target_pos" => {
                        self.target_pos_ned_m = Some(v);
                        self.record(|h| h.target_pos_ned_m.push(t, v));
                    }
                    _ => {}
                }
            }
            MavMessage::SYSTEM_TIME(m) => {
                self.sim_time_s = Some(f64::from(m.time_boot_ms) / 1000.0);
            }
            MavMessage::SERVO_OUTPUT_RAW(m) if m.port == 0 => {
                let raw = [m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw];
                let motors = raw.map(|r| (f64::from(r) - 1000.0) / 1000.0);
                self.motors = Some(motors);
                self.record_now(|h, t| h.motors.push(t, motors));
            }
            MavMessage::NAMED_VALUE_FLOAT(m) => {
                let name = m.name.to_str().unwrap_or("").to_string();
                let value = f64::from(m.value);
                if name == "sim_time" {
                    self.sim_time_s = Some(value);
                }
                self.sim_values.insert(name, value);
            }
            MavMessage::LANDING_TARGET(m) => {
                self.sighting = Some(Sighting {
                    capture_time_s: usec(m.time_usec),
                    angles_rad: [m.angle_x, m.angle_y].map(f64::from),
                });
            }
            MavMessage::STATUSTEXT(m) => self.status_chunk("sim: ", SIM_COMPONENT_ID, m),
            _ => {}
        }
    }

    fn apply_firmware(&mut self, system_id: u8, message: &MavMessage, now: Instant) {
        match message {
            MavMessage::HEARTBEAT(m) => {
                self.firmware = Some(FirmwareState {
                    system_id,
                    last_heartbeat: now,
                    custom_mode: m.custom_mode,
                    custom_mode_valid: m
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                    armed: m
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                    autopilot: m.autopilot,
                });
            }
            MavMessage::ATTITUDE(m) => {
                self.attitude = Some(Euler {
                    roll_rad: f64::from(m.roll),
                    pitch_rad: f64::from(m.pitch),
                    yaw_rad: f64::from(m.yaw),
                });
            }
            MavMessage::ATTITUDE_TARGET(m) => {
                let target = AttitudeTarget {
                    attitude: Euler::from_wxyz(m.q),
                    thrust: f64::from(m.thrust),
                };
                self.attitude_target = Some(target);
                self.record_now(|h, t| h.attitude_target.push(t, target));
            }
            MavMessage::LOCAL_POSITION_NED(m) => {
                self.local_pos_ned_m = Some([m.x, m.y, m.z].map(f64::from));
                self.local_vel_ned_m_s = Some([m.vx, m.vy, m.vz].map(f64::from));
            }
            MavMessage::POSITION_TARGET_LOCAL_NED(m) => {
                let v = [m.x, m.y, m.z].map(f64::from);
                self.position_target_ned_m = Some(v);
                self.record_now(|h, t| h.position_target_ned_m.push(t, v));
            }
            MavMessage::DISTANCE_SENSOR(m) => {
                self.range_m = (m.current_distance <= m.max_distance
                    && m.current_distance >= m.min_distance)
                    .then(|| f64::from(m.current_distance) / 100.0);
            }
            MavMessage::EXTENDED_SYS_STATE(m) => self.landed_state = Some(m.landed_state),
            MavMessage::SYS_STATUS(m) if m.voltage_battery != u16::MAX => {
                self.battery_v = Some(f64::from(m.voltage_battery) / 1000.0);
            }
            MavMessage::STATUSTEXT(m) => self.status_chunk("", AUTOPILOT_COMPONENT_ID, m),
            _ => {}
        }
    }

    fn record(&mut self, f: impl FnOnce(&mut History)) {
        if let Some(h) = self.history.as_mut() {
            f(h);
        }
    }

    fn record_now(&mut self, f: impl FnOnce(&mut History, f64)) {
        if let (Some(h), Some(t)) = (self.history.as_mut(), self.sim_time_s) {
            f(h, t);
        }
    }

    /// A STATUSTEXT (chunks with the same non-zero `id` are joined; a chunk shorter than 50 bytes ends it).
    fn status_chunk(&mut self, prefix: &str, component: u8, m: &STATUSTEXT_DATA) {
        let piece = text(&m.text);
        let last = m.text.contains(&0);
        if m.id == 0 {
            self.status(format!("{prefix}{piece}"));
            return;
        }
        let key = (component, m.id);
        let mut joined = self.status_pending.remove(&key).unwrap_or_default();
        if !last && piece.ends_with(' ') {
            // A chunk filled with spaces after its last word (the bench's sender): one space between words.
            joined.push_str(piece.trim_end());
            joined.push(' ');
        } else {
            joined.push_str(&piece);
        }
        if last {
            self.status(format!("{prefix}{joined}"));
        } else {
            self.status_pending.insert(key, joined);
        }
    }

    fn status(&mut self, line: String) {
        if self.status_texts.len() == STATUS_LINES {
            self.status_texts.pop_front();
        }
        self.status_texts.push_back(line);
    }

    /// True altitude above the floor, m.
    pub fn truth_altitude_m(&self) -> Option<f64> {
        self.truth_pos_ned_m.map(|p| -p[2])
    }

    /// Horizontal distance between the vehicle and the mark (truth), m.
    pub fn truth_offset_from_mark_m(&self) -> Option<[f64; 2]> {
        let (p, m) = (self.truth_pos_ned_m?, self.target_pos_ned_m?);
        Some([p[0] - m[0], p[1] - m[1]])
    }
}

fn usec(time_usec: u64) -> f64 {
    time_usec as f64 / 1e6
}

fn text<const N: usize>(chars: &mavlink::types::CharArray<N>) -> String {
    chars.to_str().unwrap_or("<not UTF-8>").to_string()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use mavlink::dialects::common::*;

    pub(crate) fn header(component_id: u8) -> MavHeader {
        MavHeader {
            system_id: 1,
            component_id,
            sequence: 0,
        }
    }

    pub(crate) fn debug_vect(name: &str, t_s: f64, v: [f32; 3]) -> MavMessage {
        MavMessage::DEBUG_VECT(DEBUG_VECT_DATA {
            time_usec: (t_s * 1e6) as u64,
            x: v[0],
            y: v[1],
            z: v[2],
            name: name.into(),
        })
    }

    pub(crate) fn servo(raw: [u16; 4]) -> MavMessage {
        MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
            servo1_raw: raw[0],
            servo2_raw: raw[1],
            servo3_raw: raw[2],
            servo4_raw: raw[3],
            ..SERVO_OUTPUT_RAW_DATA::default()
        })
    }

    pub(crate) fn heartbeat(custom_mode: u32, armed: bool) -> MavMessage {
        let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if armed {
            base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_GENERIC,
            base_mode,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    #[test]
    fn simulator_messages_set_sim_time_and_truth() {
        let now = Instant::now();
        let mut t = Telemetry::new(true);
        t.apply(
            &header(51),
            &debug_vect("truth_pos", 2.5, [1.0, 2.0, -1.5]),
            now,
        );
        t.apply(
            &header(51),
            &debug_vect("target_pos", 2.5, [0.5, 2.0, 0.0]),
            now,
        );
        t.apply(&header(51), &servo([1500, 1000, 2000, 1250]), now);
        assert_eq!(t.sim_time_s, Some(2.5));
        assert_eq!(t.truth_altitude_m(), Some(1.5));
        assert_eq!(t.truth_offset_from_mark_m(), Some([0.5, 0.0]));
        assert_eq!(t.motors, Some([0.5, 0.0, 1.0, 0.25]));
        let h = t.history.as_ref().unwrap();
        assert_eq!(h.motors.all(), &[(2.5, [0.5, 0.0, 1.0, 0.25])]);
    }

    #[test]
    fn firmware_heartbeat_decodes_mode_and_arming() {
        let mut t = Telemetry::new(false);
        t.apply(
            &header(1),
            &heartbeat(crate::mode::Mode::Position.custom_mode(), true),
            Instant::now(),
        );
        let fw = t.firmware.unwrap();
        assert!(fw.armed);
        assert_eq!(fw.mode_name(), "POSCTL");
        assert!(t.history.is_none());
    }

    #[test]
    fn other_components_are_counted_but_ignored() {
        let mut t = Telemetry::new(true);
        t.apply(&header(190), &heartbeat(0, true), Instant::now());
        assert!(t.firmware.is_none());
        assert_eq!(t.frames_by_source.get(&(1, 190)), Some(&1));
    }

    fn statustext(id: u16, chunk_seq: u8, text: &str) -> MavMessage {
        MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity: MavSeverity::MAV_SEVERITY_INFO,
            text: text.into(),
            id,
            chunk_seq,
        })
    }

    #[test]
    fn chunked_statustext_is_joined() {
        let mut t = Telemetry::new(false);
        let now = Instant::now();
        let first = "x".repeat(50);
        t.apply(&header(51), &statustext(3, 0, &first), now);
        assert!(t.status_texts.is_empty());
        t.apply(&header(51), &statustext(3, 1, "end"), now);
        t.apply(&header(1), &statustext(0, 0, "single"), now);
        assert_eq!(
            t.status_texts,
            [format!("sim: {first}end"), "single".to_string()]
        );
    }

    #[test]
    fn chunks_filled_with_spaces_join_with_one_space() {
        let mut t = Telemetry::new(false);
        let now = Instant::now();
        let text = "lockstep timeout: no HIL_ACTUATOR_CONTROLS for HIL_SENSOR t = 0.040 s (time_usec 40000)";
        for message in protocol::mapping::statustext(MavSeverity::MAV_SEVERITY_WARNING, text, 7) {
            t.apply(&header(1), &message, now);
        }
        assert_eq!(t.status_texts, [text.to_string()]);
    }

    #[test]
    fn series_windows_and_lookups() {
        let mut s = Series::default();
        for i in 0..10 {
            s.push(f64::from(i), [f64::from(i)]);
        }
        assert_eq!(s.window(2.0, 5.0).len(), 3);
        assert_eq!(mean(s.window(2.0, 5.0)), Some([3.0]));
        assert_eq!(mean::<1>(s.window(20.0, 25.0)), None);
        assert_eq!(s.at(4.5), Some([4.0]));
        assert_eq!(s.at(-1.0), None);
        s.push(0.5, [0.0]);
        assert_eq!(s.all().len(), 1, "a restarted clock restarts the series");
    }
}
