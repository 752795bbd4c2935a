//! The records of the recording: what the server hands over ([`MotorRecord`], [`SimControlRecord`],
//! [`Level`]), the JSON each JSON channel carries, written by serde straight from these types (field names
//! are the recording's format; values at f32 precision, times and GPS coordinates at f64; enums also as
//! numbers, for plotting) with its JSON Schema derived ([`JsonSchema`]), and the Foxglove messages of the
//! well-known channels (protobuf, the SDK's types).

use foxglove::messages::{self, Timestamp};
use mavlink::MavHeader;
use mavlink::dialects::common::{MavMessage, MavResult};
use nalgebra::{UnitQuaternion, Vector3};
use schemars::JsonSchema;
use serde::Serialize;
use vehicle_model::Truth;
use vehicle_model::sensors::{
    BaroSample, CameraSample, GpsSample, ImuSample, MagSample, RangeSample,
};

/// Severity of an event (foxglove.Log levels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Normal operation worth a line.
    Info = 2,
    /// Something the user should look at.
    Warning = 3,
}

/// What the server made of a HIL_ACTUATOR_CONTROLS ([`MotorRecord::verdict`]); `/motors` carries the name
/// and, for plotting, its index here as `verdict_code`.
pub const VERDICTS: [&str; 4] = ["applied", "stale", "duplicate", "unexpected"];

/// One HIL_ACTUATOR_CONTROLS as received, with the server's verdict.
#[derive(Debug, Clone)]
pub struct MotorRecord {
    /// The message's `time_usec` (the HIL_SENSOR it answers, in lockstep).
    pub time_usec: u64,
    /// Motor commands, output order, after clamping to `[0, 1]` (f32, as the message carries them).
    pub motors: [f32; 4],
    /// Armed flag of the message's mode.
    pub armed: bool,
    /// Lockstep flag of the message.
    pub lockstep: bool,
    /// Values that were non-finite or out of range in this message.
    pub clamped: u32,
    /// One of [`VERDICTS`]: `applied`, `stale` (an older HIL_SENSOR's answer), `duplicate` (answered
    /// already) or `unexpected`.
    pub verdict: &'static str,
}

/// `/motors`: a [`MotorRecord`], its verdict also as a number.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "hil_bench.MotorRecord")]
pub(super) struct MotorJson<'a> {
    time_usec: u64,
    motors: [f32; 4],
    armed: bool,
    lockstep: bool,
    clamped: u32,
    verdict: &'a str,
    /// Index of `verdict` in applied, stale, duplicate, unexpected.
    verdict_code: u8,
}

impl MotorJson<'_> {
    /// The record of `record`.
    pub(super) fn of(record: &MotorRecord) -> MotorJson<'_> {
        let code = VERDICTS.iter().position(|v| *v == record.verdict);
        MotorJson {
            time_usec: record.time_usec,
            motors: record.motors,
            armed: record.armed,
            lockstep: record.lockstep,
            clamped: record.clamped,
            verdict: record.verdict,
            verdict_code: code.map_or(u8::MAX, |c| c as u8),
        }
    }
}

/// One sim-control command and its outcome.
#[derive(Debug, Clone)]
pub struct SimControlRecord {
    /// Link it came from.
    pub link: String,
    /// Sender system and component.
    pub from: (u8, u8),
    /// MAV_CMD id.
    pub command: u32,
    /// param1..param7.
    pub params: [f32; 7],
    /// The answer's MAV_RESULT.
    pub result: MavResult,
    /// What was done, or why not.
    pub detail: String,
}

/// `/sim_control`: a [`SimControlRecord`], its MAV_RESULT by name and by number.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "hil_bench.SimControlRecord")]
pub(super) struct SimControlJson<'a> {
    link: &'a str,
    from: (u8, u8),
    command: u32,
    params: [f32; 7],
    result: String,
    /// MAV_RESULT's value.
    result_code: u8,
    detail: &'a str,
}

impl SimControlJson<'_> {
    /// The record of `record`.
    pub(super) fn of(record: &SimControlRecord) -> SimControlJson<'_> {
        SimControlJson {
            link: &record.link,
            from: record.from,
            command: record.command,
            params: record.params,
            result: format!("{:?}", record.result),
            result_code: record.result as u8,
            detail: &record.detail,
        }
    }
}

/// A Foxglove timestamp of `ns` nanoseconds (simulated time since the server started).
pub(crate) fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new(
        u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
        (ns % 1_000_000_000) as u32,
    )
}

/// A Foxglove vector of `v`.
pub(crate) fn vector3(v: &Vector3<f64>) -> messages::Vector3 {
    messages::Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

/// A Foxglove quaternion of `q`.
pub(crate) fn quaternion(q: &UnitQuaternion<f64>) -> messages::Quaternion {
    messages::Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

/// `/truth` and `/target`: the pose at `pos` (NED, m) with attitude `att` (FRD → NED) in frame `ned`,
/// stamped `log_ns`.
pub(super) fn pose_in_ned(
    log_ns: u64,
    pos: &Vector3<f64>,
    att: &UnitQuaternion<f64>,
) -> messages::PoseInFrame {
    messages::PoseInFrame {
        timestamp: Some(timestamp(log_ns)),
        frame_id: "ned".into(),
        pose: Some(messages::Pose {
            position: Some(vector3(pos)),
            orientation: Some(quaternion(att)),
        }),
    }
}

/// `/events`: the server's report `message` at `level`, stamped `log_ns`.
pub(super) fn log(log_ns: u64, level: Level, message: &str) -> messages::Log {
    messages::Log {
        timestamp: Some(timestamp(log_ns)),
        level: level as i32,
        message: message.to_owned(),
        name: "hil-server".into(),
        file: String::new(),
        line: 0,
    }
}

/// `/truth/state`.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "hil_bench.TruthState")]
pub(super) struct TruthState {
    time_s: f64,
    pos_ned_m: [f32; 3],
    vel_ned_m_s: [f32; 3],
    att_frd_to_ned_wxyz: [f32; 4],
    euler_rad: [f32; 3],
    rate_frd_rad_s: [f32; 3],
    rotor_speed_rad_s: [f32; 4],
    accel_ned_m_s2: [f32; 3],
    wind_ned_m_s: [f32; 3],
    on_ground: bool,
}

impl TruthState {
    /// The record of `truth`.
    pub(super) fn of(truth: &Truth) -> TruthState {
        let s = &truth.state;
        let (roll, pitch, yaw) = truth.euler_rad();
        let q = &s.att_frd_to_ned;
        TruthState {
            time_s: truth.time_s,
            pos_ned_m: vec3(&s.pos_ned_m),
            vel_ned_m_s: vec3(&s.vel_ned_m_s),
            att_frd_to_ned_wxyz: [q.w, q.i, q.j, q.k].map(|v| v as f32),
            euler_rad: [roll, pitch, yaw].map(|v| v as f32),
            rate_frd_rad_s: vec3(&s.rate_frd_rad_s),
            rotor_speed_rad_s: s.rotor_speed_rad_s.map(|v| v as f32),
            accel_ned_m_s2: vec3(&truth.accel_ned_m_s2),
            wind_ned_m_s: vec3(&truth.wind_ned_m_s),
            on_ground: truth.on_ground,
        }
    }
}

/// `/sensors/imu`.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "hil_bench.Imu")]
pub(super) struct ImuJson {
    time_s: f64,
    accel_frd_m_s2: [f32; 3],
    gyro_frd_rad_s: [f32; 3],
}

impl ImuJson {
    /// The record of `imu`.
    pub(super) fn of(imu: &ImuSample) -> ImuJson {
        ImuJson {
            time_s: imu.time_s,
            accel_frd_m_s2: vec3(&imu.accel_frd_m_s2),
            gyro_frd_rad_s: vec3(&imu.gyro_frd_rad_s),
        }
    }
}

/// `/sensors/mag`.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "hil_bench.Mag")]
pub(super) struct MagJson {
    time_s: f64,
    field_frd_gauss: [f32; 3],
}

impl MagJson {
    /// The record of `mag`.
    pub(super) fn of(mag: &MagSample) -> MagJson {
        MagJson {
            time_s: mag.time_s,
            field_frd_gauss: vec3(&mag.field_frd_gauss),
        }
    }
}

/// `/sensors/baro`.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "hil_bench.Baro")]
pub(super) struct BaroJson {
    time_s: f64,
    pressure_hpa: f32,
    pressure_alt_m: f32,
    temperature_degc: f32,
}

impl BaroJson {
    /// The record of `baro`.
    pub(super) fn of(baro: &BaroSample) -> BaroJson {
        BaroJson {
            time_s: baro.time_s,
            pressure_hpa: baro.pressure_hpa as f32,
            pressure_alt_m: baro.pressure_alt_m as f32,
            temperature_degc: baro.temperature_degc as f32,
        }
    }
}

/// `/sensors/range`.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "hil_bench.Range")]
pub(super) struct RangeJson {
    time_s: f64,
    range_m: Option<f32>,
    min_range_m: f32,
    max_range_m: f32,
}

impl RangeJson {
    /// The record of `range`.
    pub(super) fn of(range: &RangeSample) -> RangeJson {
        RangeJson {
            time_s: range.time_s,
            range_m: range.range_m.map(|r| r as f32),
            min_range_m: range.min_range_m as f32,
            max_range_m: range.max_range_m as f32,
        }
    }
}

/// The mark in a `/sensors/camera` record.
#[derive(Serialize, JsonSchema)]
struct MarkJson {
    angle_x_rad: f32,
    angle_y_rad: f32,
    distance_m: f32,
    rel_pos_ned_m: [f32; 3],
    pixel: [f32; 2],
}

/// `/sensors/camera`.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "hil_bench.Camera")]
pub(super) struct CameraJson {
    capture_time_s: f64,
    delivery_time_s: f64,
    mark: Option<MarkJson>,
}

impl CameraJson {
    /// The record of `camera`.
    pub(super) fn of(camera: &CameraSample) -> CameraJson {
        CameraJson {
            capture_time_s: camera.capture_time_s,
            delivery_time_s: camera.delivery_time_s,
            mark: camera.mark.map(|m| MarkJson {
                angle_x_rad: m.angle_x_rad as f32,
                angle_y_rad: m.angle_y_rad as f32,
                distance_m: m.distance_m as f32,
                rel_pos_ned_m: vec3(&m.rel_pos_ned_m),
                pixel: [m.pixel.0 as f32, m.pixel.1 as f32],
            }),
        }
    }
}

/// `/sensors/gps`.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "hil_bench.Gps")]
pub(super) struct GpsJson {
    time_s: f64,
    lat_deg: f64,
    lon_deg: f64,
    alt_msl_m: f64,
    vel_ned_m_s: [f32; 3],
    eph_m: f32,
    epv_m: f32,
    satellites: u8,
}

impl GpsJson {
    /// The record of `gps`.
    pub(super) fn of(gps: &GpsSample) -> GpsJson {
        GpsJson {
            time_s: gps.time_s,
            lat_deg: gps.lat_deg,
            lon_deg: gps.lon_deg,
            alt_msl_m: gps.alt_msl_m,
            vel_ned_m_s: vec3(&gps.vel_ned_m_s),
            eph_m: gps.eph_m as f32,
            epv_m: gps.epv_m as f32,
            satellites: gps.satellites,
        }
    }
}

/// The header of a decoded frame.
#[derive(Serialize)]
struct HeaderJson {
    system_id: u32,
    component_id: u8,
    sequence: u8,
}

/// `/mavlink/{link}/{direction}/{MESSAGE}`: a frame's header and its message (serde of `MavMessage`).
#[derive(Serialize)]
pub(super) struct DecodedJson<'a> {
    header: HeaderJson,
    message: &'a MavMessage,
}

impl DecodedJson<'_> {
    /// The record of `message` under `header`.
    pub(super) fn new<'a>(header: &MavHeader, message: &'a MavMessage) -> DecodedJson<'a> {
        DecodedJson {
            header: HeaderJson {
                system_id: header.system_id,
                component_id: header.component_id,
                sequence: header.sequence,
            },
            message,
        }
    }
}

/// A vector at the recording's f32 precision.
fn vec3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}
