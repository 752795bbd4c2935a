//! Model types ⇄ MAVLink messages, field by field and unit by unit as `docs/px4-contract.md` has them.
//!
//! Times: MAVLink carries microseconds (`time_usec`) or milliseconds (`time_boot_ms`) of simulated time;
//! the model uses seconds ([`time_usec`], [`time_s`]). Integer fields are rounded and saturate at their
//! type's limits (a NaN becomes 0), never wrap.

use mavlink::dialects::common::{
    BATTERY_STATUS_DATA, COMMAND_ACK_DATA, COMMAND_LONG_DATA, DISTANCE_SENSOR_DATA, HEARTBEAT_DATA,
    HIL_ACTUATOR_CONTROLS_DATA, HIL_GPS_DATA, HIL_OPTICAL_FLOW_DATA, HIL_SENSOR_DATA,
    HIL_STATE_QUATERNION_DATA, HilActuatorControlsFlags, HilSensorUpdatedFlags,
    LANDING_TARGET_DATA, LandingTargetType, MavAutopilot, MavBatteryChargeState,
    MavBatteryFunction, MavBatteryType, MavBool, MavCmd, MavDistanceSensor, MavFrame, MavMessage,
    MavModeFlag, MavResult, MavSensorOrientation, MavSeverity, MavState, MavType, STATUSTEXT_DATA,
    VISION_POSITION_ESTIMATE_DATA,
};
use nalgebra::Vector3;
use vehicle_model::battery::BatteryReading;
use vehicle_model::sensors::{
    BaroSample, GpsSample, ImuSample, MagSample, MarkObservation, RangeSample,
};
use vehicle_model::{Environment, MotorCommands, ROTOR_COUNT, Truth};

/// HIL_SENSOR `fields_updated` bits of the accelerometer (xacc, yacc, zacc).
pub const FIELDS_ACCEL: u32 = 0x7;
/// HIL_SENSOR `fields_updated` bits of the gyroscope (xgyro, ygyro, zgyro).
pub const FIELDS_GYRO: u32 = 0x38;
/// HIL_SENSOR `fields_updated` bits of the magnetometer (xmag, ymag, zmag).
pub const FIELDS_MAG: u32 = 0x1C0;
/// HIL_SENSOR `fields_updated` bits of the barometer (abs_pressure, pressure_alt, temperature).
pub const FIELDS_BARO: u32 = 0x1A00;
/// HIL_SENSOR `fields_updated` bit 31: the simulation was reset.
pub const FIELDS_RESET: u32 = 1 << 31;

/// `HEARTBEAT.mavlink_version` the bench sends (PX4 on USB waits for a full 9-byte v2 HEARTBEAT).
pub const MAVLINK_VERSION: u8 = 3;
/// Earth radius PX4's map projection uses, m.
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;
/// DISTANCE_SENSOR covariance meaning "unknown".
pub const COVARIANCE_UNKNOWN: u8 = u8::MAX;
/// HIL_GPS `cog` meaning "unknown".
pub const COG_UNKNOWN: u16 = u16::MAX;
/// HIL_GPS `fix_type` of a 3D fix.
pub const GPS_FIX_3D: u8 = 3;
/// DISTANCE_SENSOR `signal_quality` of a valid reading (percent).
pub const SIGNAL_QUALITY_GOOD: u8 = 100;
/// DISTANCE_SENSOR `signal_quality` of an invalid reading (MAVLink: 1 = invalid signal).
pub const SIGNAL_QUALITY_INVALID: u8 = 1;
/// Sea-level ISA air density, kg/m³ (indicated airspeed reference).
const SEA_LEVEL_DENSITY_KG_M3: f64 = 1.225;

/// Seconds → microseconds, rounded (negative and NaN → 0).
pub fn time_usec(time_s: f64) -> u64 {
    (time_s * 1e6).round() as u64
}

/// Microseconds → seconds.
pub fn time_s(time_usec: u64) -> f64 {
    time_usec as f64 * 1e-6
}

fn f32s(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn vec3(x: f32, y: f32, z: f32) -> Vector3<f64> {
    Vector3::new(f64::from(x), f64::from(y), f64::from(z))
}

/// Metres → centimetres as u16 (rounded, saturating).
fn cm_u16(m: f64) -> u16 {
    (m * 100.0).round() as u16
}

/// HIL_SENSOR: IMU always (accel FRD specific force m/s², gyro rad/s), magnetometer (gauss) and barometer
/// (hPa, m, °C) only when a fresh sample is given; `fields_updated` flags exactly the groups present, plus
/// bit 31 when `reset`. `sensor_id` is the `id` extension: 0 is PX4's primary IMU and drives lockstep.
pub fn hil_sensor(
    time_usec: u64,
    imu: &ImuSample,
    mag: Option<&MagSample>,
    baro: Option<&BaroSample>,
    sensor_id: u8,
    reset: bool,
) -> MavMessage {
    let [xacc, yacc, zacc] = f32s(&imu.accel_frd_m_s2);
    let [xgyro, ygyro, zgyro] = f32s(&imu.gyro_frd_rad_s);
    let mut fields = FIELDS_ACCEL | FIELDS_GYRO;
    let mut data = HIL_SENSOR_DATA {
        time_usec,
        xacc,
        yacc,
        zacc,
        xgyro,
        ygyro,
        zgyro,
        id: sensor_id,
        ..HIL_SENSOR_DATA::DEFAULT
    };
    if let Some(mag) = mag {
        [data.xmag, data.ymag, data.zmag] = f32s(&mag.field_frd_gauss);
        fields |= FIELDS_MAG;
    }
    if let Some(baro) = baro {
        data.abs_pressure = baro.pressure_hpa as f32;
        data.pressure_alt = baro.pressure_alt_m as f32;
        data.temperature = baro.temperature_degc as f32;
        fields |= FIELDS_BARO;
    }
    if reset {
        fields |= FIELDS_RESET;
    }
    data.fields_updated = HilSensorUpdatedFlags::from_bits_retain(fields);
    MavMessage::HIL_SENSOR(data)
}

/// Reads HIL_SENSOR back: the IMU, the magnetometer and barometer when all their `fields_updated` bits are
/// set, and the sensor id. Sample times come from `time_usec`.
pub fn read_hil_sensor(
    data: &HIL_SENSOR_DATA,
) -> (ImuSample, Option<MagSample>, Option<BaroSample>, u8) {
    let time_s = time_s(data.time_usec);
    let fields = data.fields_updated.bits();
    let imu = ImuSample {
        time_s,
        accel_frd_m_s2: vec3(data.xacc, data.yacc, data.zacc),
        gyro_frd_rad_s: vec3(data.xgyro, data.ygyro, data.zgyro),
    };
    let mag = (fields & FIELDS_MAG == FIELDS_MAG).then(|| MagSample {
        time_s,
        field_frd_gauss: vec3(data.xmag, data.ymag, data.zmag),
    });
    let baro = (fields & FIELDS_BARO == FIELDS_BARO).then(|| BaroSample {
        time_s,
        pressure_hpa: f64::from(data.abs_pressure),
        pressure_alt_m: f64::from(data.pressure_alt),
        temperature_degc: f64::from(data.temperature),
    });
    (imu, mag, baro, data.id)
}

/// DISTANCE_SENSOR for the downward ultrasonic rangefinder: distances in cm, type ULTRASOUND, orientation
/// PITCH_270 (down), covariance σ² in cm² (255 unknown). A reading outside the cone or limits (`None`) is
/// sent as max + 1 cm with signal quality 1 (invalid); a valid one has quality 100.
pub fn distance_sensor(time_boot_ms: u32, range: &RangeSample) -> MavMessage {
    let max_distance = cm_u16(range.max_range_m);
    let (current_distance, signal_quality) = match range.range_m {
        Some(range_m) => (cm_u16(range_m), SIGNAL_QUALITY_GOOD),
        None => (max_distance.saturating_add(1), SIGNAL_QUALITY_INVALID),
    };
    let sigma_cm = range.noise_sigma_m * 100.0;
    let covariance = if sigma_cm.is_finite() && sigma_cm >= 0.0 {
        (sigma_cm * sigma_cm)
            .round()
            .min(f64::from(COVARIANCE_UNKNOWN - 1)) as u8
    } else {
        COVARIANCE_UNKNOWN
    };
    MavMessage::DISTANCE_SENSOR(DISTANCE_SENSOR_DATA {
        time_boot_ms,
        min_distance: cm_u16(range.min_range_m),
        max_distance,
        current_distance,
        mavtype: MavDistanceSensor::MAV_DISTANCE_SENSOR_ULTRASOUND,
        id: 0,
        orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
        covariance,
        signal_quality,
        ..DISTANCE_SENSOR_DATA::DEFAULT
    })
}

/// Reads DISTANCE_SENSOR back (at `time_s`): the range is `None` outside [min, max] or when the signal quality
/// says invalid; the noise σ is √covariance (NaN when the covariance is unknown).
pub fn read_distance_sensor(data: &DISTANCE_SENSOR_DATA, time_s: f64) -> RangeSample {
    let m = |cm: u16| f64::from(cm) / 100.0;
    let valid = data.signal_quality != SIGNAL_QUALITY_INVALID
        && (data.min_distance..=data.max_distance).contains(&data.current_distance);
    RangeSample {
        time_s,
        range_m: valid.then(|| m(data.current_distance)),
        min_range_m: m(data.min_distance),
        max_range_m: m(data.max_distance),
        noise_sigma_m: if data.covariance == COVARIANCE_UNKNOWN {
            f64::NAN
        } else {
            f64::from(data.covariance).sqrt() / 100.0
        },
    }
}

/// LANDING_TARGET for a camera sighting of the mark (`time_usec`: the capture time), in the one form PX4's
/// simulator module and its MAVLink receiver in HITL take (`simulator_mavlink` /
/// `mavlink_receiver` `handle_message_landing_target`): relative to the captured image, `position_valid` = 0,
/// `angle_x` / `angle_y` the mark's offset from the optical axis along the image axes (rad; PX4 copies them
/// into `irlock_report.pos_x` / `pos_y`, which it reads as the tangents — the same to 1 % up to 10°),
/// `size_x` / `size_y` its angular diameter (rad). The image axes are PX4's default IR-LOCK mounting (see
/// `vehicle_model::sensors::MarkObservation`); frame BODY_FRD; type VISION_OTHER (a coloured mark, not a
/// fiducial). Position, distance and pixel coordinates are not sent: a camera does not measure them.
pub fn landing_target(time_usec: u64, mark: &MarkObservation) -> MavMessage {
    MavMessage::LANDING_TARGET(LANDING_TARGET_DATA {
        time_usec,
        angle_x: mark.angle_x_rad as f32,
        angle_y: mark.angle_y_rad as f32,
        size_x: mark.size_rad as f32,
        size_y: mark.size_rad as f32,
        target_num: 0,
        frame: MavFrame::MAV_FRAME_BODY_FRD,
        mavtype: LandingTargetType::LANDING_TARGET_TYPE_VISION_OTHER,
        position_valid: MavBool::MAV_BOOL_FALSE,
        ..LANDING_TARGET_DATA::DEFAULT
    })
}

/// Reads LANDING_TARGET back. The relative position is NaN unless `position_valid` (another simulator may
/// send one, in LOCAL_OFFSET_NED); the pixel coordinates, which LANDING_TARGET does not carry, are NaN.
pub fn read_landing_target(data: &LANDING_TARGET_DATA) -> MarkObservation {
    let rel_pos_ned_m = if data.position_valid.as_bool() {
        vec3(data.x, data.y, data.z)
    } else {
        Vector3::repeat(f64::NAN)
    };
    MarkObservation {
        angle_x_rad: f64::from(data.angle_x),
        angle_y_rad: f64::from(data.angle_y),
        size_rad: f64::from(data.size_x),
        distance_m: f64::from(data.distance),
        rel_pos_ned_m,
        pixel: (f64::NAN, f64::NAN),
    }
}

/// VISION_POSITION_ESTIMATE from a sighting of the mark: the vehicle's position relative to the mark
/// (−`rel_pos_ned_m`, NED, m); roll, pitch and yaw NaN (a downward camera seeing a round mark measures no
/// attitude, so PX4's EKF2 takes no heading from it: its quaternion is not finite); covariance unknown
/// (first element NaN, as MAVLink asks).
pub fn vision_position_estimate(time_usec: u64, mark: &MarkObservation) -> MavMessage {
    let [x, y, z] = f32s(&-mark.rel_pos_ned_m);
    let mut covariance = [0.0; 21];
    covariance[0] = f32::NAN;
    MavMessage::VISION_POSITION_ESTIMATE(VISION_POSITION_ESTIMATE_DATA {
        usec: time_usec,
        x,
        y,
        z,
        roll: f32::NAN,
        pitch: f32::NAN,
        yaw: f32::NAN,
        covariance,
        reset_counter: 0,
    })
}

/// HIL_GPS: lat/lon degE7, altitude mm MSL, eph/epv ×100 (cm), velocities cm/s (NED and ground speed),
/// course over ground cdeg in [0, 36000) (65535 when not moving), fix type 3D.
pub fn hil_gps(time_usec: u64, gps: &GpsSample) -> MavMessage {
    let cm_s = |v: f64| (v * 100.0).round() as i16;
    let ground_speed = gps.vel_ned_m_s.x.hypot(gps.vel_ned_m_s.y);
    let vel = (ground_speed * 100.0).round() as u16;
    let cog = if vel == 0 {
        COG_UNKNOWN
    } else {
        let deg = gps
            .vel_ned_m_s
            .y
            .atan2(gps.vel_ned_m_s.x)
            .to_degrees()
            .rem_euclid(360.0);
        ((deg * 100.0).round() as u16) % 36_000
    };
    MavMessage::HIL_GPS(HIL_GPS_DATA {
        time_usec,
        lat: (gps.lat_deg * 1e7).round() as i32,
        lon: (gps.lon_deg * 1e7).round() as i32,
        alt: (gps.alt_msl_m * 1000.0).round() as i32,
        eph: cm_u16(gps.eph_m),
        epv: cm_u16(gps.epv_m),
        vel,
        vn: cm_s(gps.vel_ned_m_s.x),
        ve: cm_s(gps.vel_ned_m_s.y),
        vd: cm_s(gps.vel_ned_m_s.z),
        cog,
        fix_type: GPS_FIX_3D,
        satellites_visible: gps.satellites,
        id: 0,
        yaw: 0,
    })
}

/// Reads HIL_GPS back (time from `time_usec`).
pub fn read_hil_gps(data: &HIL_GPS_DATA) -> GpsSample {
    let cm = |v: f64| v / 100.0;
    GpsSample {
        time_s: time_s(data.time_usec),
        lat_deg: f64::from(data.lat) * 1e-7,
        lon_deg: f64::from(data.lon) * 1e-7,
        alt_msl_m: f64::from(data.alt) / 1000.0,
        vel_ned_m_s: Vector3::new(cm(data.vn.into()), cm(data.ve.into()), cm(data.vd.into())),
        eph_m: cm(data.eph.into()),
        epv_m: cm(data.epv.into()),
        satellites: data.satellites_visible,
    }
}

/// Volts as MAVLink's millivolts, rounded (u16::MAX is "unknown", so the largest value is one below).
pub fn millivolts(volts: f64) -> u16 {
    (volts * 1000.0).round().clamp(0.0, f64::from(u16::MAX - 1)) as u16
}

/// Amperes as MAVLink's centiamperes, rounded (−1 is "unknown", so a current is never below 0).
pub fn centiamps(amps: f64) -> i16 {
    (amps * 100.0).round().clamp(0.0, f64::from(i16::MAX)) as i16
}

/// BATTERY_STATUS of a LiPo pack: each cell's voltage in `voltages[0..cells]` (the pack's terminal
/// voltage shared equally; the rest u16::MAX, so a reader summing the cells, as PX4 does, gets the pack
/// and its cell count), current cA, charge drawn mAh, remaining %, id 0, function ALL, time remaining 0
/// (unknown), with the charge state given.
pub fn battery_status(battery: &BatteryReading, charge_state: MavBatteryChargeState) -> MavMessage {
    let cells = (battery.cells as usize).clamp(1, 10);
    let mut voltages = [u16::MAX; 10];
    for cell in &mut voltages[..cells] {
        *cell = millivolts(battery.voltage_v / cells as f64);
    }
    MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
        current_consumed: battery.consumed_mah.round().clamp(0.0, f64::from(i32::MAX)) as i32,
        energy_consumed: -1,
        temperature: i16::MAX,
        voltages,
        current_battery: centiamps(battery.current_a),
        id: 0,
        battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
        mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
        battery_remaining: (battery.remaining.clamp(0.0, 1.0) * 100.0).round() as i8,
        time_remaining: 0,
        charge_state,
        ..BATTERY_STATUS_DATA::DEFAULT
    })
}

/// Reads BATTERY_STATUS as PX4's MAVLink receiver does: the pack's voltage is the sum of `voltages` up to
/// the first u16::MAX (their count the cells), current from cA (−1, unknown, reads 0), charge drawn
/// (−1 reads 0), remaining from % (−1, unknown, reads as full).
pub fn read_battery_status(data: &BATTERY_STATUS_DATA) -> BatteryReading {
    let cells: Vec<f64> = data
        .voltages
        .iter()
        .take_while(|&&mv| mv != u16::MAX)
        .map(|&mv| f64::from(mv) / 1000.0)
        .collect();
    BatteryReading {
        cells: cells.len() as u32,
        voltage_v: cells.iter().sum(),
        current_a: f64::from(data.current_battery.max(0)) / 100.0,
        consumed_mah: f64::from(data.current_consumed.max(0)),
        remaining: if data.battery_remaining < 0 {
            1.0
        } else {
            f64::from(data.battery_remaining.min(100)) / 100.0
        },
    }
}

/// An optical-flow reading, integrated over one interval (HIL_OPTICAL_FLOW in model units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpticalFlow {
    /// Integration interval, µs.
    pub integration_time_us: u32,
    /// Flow integrated about body x and y (right-hand rotation), rad.
    pub integrated_xy_rad: (f64, f64),
    /// Gyro rotation integrated over the same interval, FRD, rad.
    pub integrated_gyro_frd_rad: Vector3<f64>,
    /// Time since the distance was sampled, µs.
    pub time_delta_distance_us: u32,
    /// Distance to the ground, m; `None` when unknown (sent as a negative value).
    pub distance_m: Option<f64>,
    /// Sensor temperature, °C.
    pub temperature_degc: f64,
    /// Sensor id.
    pub sensor_id: u8,
    /// Quality, 0 (bad) to 255 (best).
    pub quality: u8,
}

/// HIL_OPTICAL_FLOW: integrated flow and gyro (rad), distance m (−1 unknown), temperature cdegC.
pub fn hil_optical_flow(time_usec: u64, flow: &OpticalFlow) -> MavMessage {
    let [integrated_xgyro, integrated_ygyro, integrated_zgyro] =
        f32s(&flow.integrated_gyro_frd_rad);
    MavMessage::HIL_OPTICAL_FLOW(HIL_OPTICAL_FLOW_DATA {
        time_usec,
        integration_time_us: flow.integration_time_us,
        integrated_x: flow.integrated_xy_rad.0 as f32,
        integrated_y: flow.integrated_xy_rad.1 as f32,
        integrated_xgyro,
        integrated_ygyro,
        integrated_zgyro,
        time_delta_distance_us: flow.time_delta_distance_us,
        distance: flow.distance_m.map_or(-1.0, |d| d as f32),
        temperature: (flow.temperature_degc * 100.0).round() as i16,
        sensor_id: flow.sensor_id,
        quality: flow.quality,
    })
}

/// Reads HIL_OPTICAL_FLOW back (a negative distance is `None`).
pub fn read_hil_optical_flow(data: &HIL_OPTICAL_FLOW_DATA) -> OpticalFlow {
    OpticalFlow {
        integration_time_us: data.integration_time_us,
        integrated_xy_rad: (f64::from(data.integrated_x), f64::from(data.integrated_y)),
        integrated_gyro_frd_rad: vec3(
            data.integrated_xgyro,
            data.integrated_ygyro,
            data.integrated_zgyro,
        ),
        time_delta_distance_us: data.time_delta_distance_us,
        distance_m: (data.distance >= 0.0).then_some(f64::from(data.distance)),
        temperature_degc: f64::from(data.temperature) / 100.0,
        sensor_id: data.sensor_id,
        quality: data.quality,
    }
}

/// Latitude and longitude, degrees, of a point `north_m`, `east_m` from `home` (PX4's azimuthal equidistant
/// map projection, Earth radius [`EARTH_RADIUS_M`]).
pub fn ned_to_lat_lon_deg(
    home_lat_deg: f64,
    home_lon_deg: f64,
    north_m: f64,
    east_m: f64,
) -> (f64, f64) {
    let (lat0, lon0) = (home_lat_deg.to_radians(), home_lon_deg.to_radians());
    let (x, y) = (north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M);
    let c = x.hypot(y);
    if c == 0.0 {
        return (home_lat_deg, home_lon_deg);
    }
    let (sin_c, cos_c) = c.sin_cos();
    let (sin_lat0, cos_lat0) = lat0.sin_cos();
    let lat = (cos_c * sin_lat0 + x * sin_c * cos_lat0 / c).asin();
    let lon = lon0 + (y * sin_c).atan2(c * cos_lat0 * cos_c - x * sin_lat0 * sin_c);
    (lat.to_degrees(), lon.to_degrees())
}

/// HIL_STATE_QUATERNION (ground truth): attitude quaternion (w, x, y, z) FRD→NED, body rates rad/s,
/// position as lat/lon degE7 and altitude mm MSL from home, NED velocity cm/s, indicated and true airspeed
/// cm/s against the wind, and the accelerometer's specific force in FRD as m/s² × 1000 (what PX4 and its
/// simulators send in xacc..zacc).
pub fn hil_state_quaternion(
    time_usec: u64,
    truth: &Truth,
    environment: &Environment,
) -> MavMessage {
    let state = &truth.state;
    let q = state.att_frd_to_ned.quaternion();
    let [rollspeed, pitchspeed, yawspeed] = f32s(&state.rate_frd_rad_s);
    let home = &environment.home;
    let (lat, lon) = ned_to_lat_lon_deg(
        home.lat_deg,
        home.lon_deg,
        state.pos_ned_m.x,
        state.pos_ned_m.y,
    );
    let cm_s = |v: f64| (v * 100.0).round() as i16;
    let true_airspeed = (state.vel_ned_m_s - truth.wind_ned_m_s).norm();
    let density = environment.air_density_kg_m3(-state.pos_ned_m.z);
    let indicated_airspeed = true_airspeed * (density / SEA_LEVEL_DENSITY_KG_M3).sqrt();
    let accel = truth.specific_force_frd_m_s2(environment.gravity_m_s2) * 1000.0;
    let milli = |v: f64| v.round() as i16;
    MavMessage::HIL_STATE_QUATERNION(HIL_STATE_QUATERNION_DATA {
        time_usec,
        attitude_quaternion: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        rollspeed,
        pitchspeed,
        yawspeed,
        lat: (lat * 1e7).round() as i32,
        lon: (lon * 1e7).round() as i32,
        alt: ((home.alt_msl_m - state.pos_ned_m.z) * 1000.0).round() as i32,
        vx: cm_s(state.vel_ned_m_s.x),
        vy: cm_s(state.vel_ned_m_s.y),
        vz: cm_s(state.vel_ned_m_s.z),
        ind_airspeed: (indicated_airspeed * 100.0).round() as u16,
        true_airspeed: (true_airspeed * 100.0).round() as u16,
        xacc: milli(accel.x),
        yacc: milli(accel.y),
        zacc: milli(accel.z),
    })
}

/// HIL_ACTUATOR_CONTROLS as the firmware sends it: motors in `controls[0..4]` (output order, 0..1), the
/// rest 0; `mode` MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (1) plus SAFETY_ARMED (128) when armed; `flags` bit 0
/// when in lockstep.
pub fn hil_actuator_controls(
    time_usec: u64,
    motors: &MotorCommands,
    armed: bool,
    lockstep: bool,
) -> MavMessage {
    let mut controls = [0.0; 16];
    for (control, motor) in controls.iter_mut().zip(motors) {
        *control = *motor as f32;
    }
    let mut mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HIL_ACTUATOR_CONTROLS(HIL_ACTUATOR_CONTROLS_DATA {
        time_usec,
        controls,
        mode,
        flags: if lockstep {
            HilActuatorControlsFlags::HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
        } else {
            HilActuatorControlsFlags::empty()
        },
    })
}

/// HIL_ACTUATOR_CONTROLS as the simulator reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorControls {
    /// The firmware's `time_usec` (PX4 SITL echoes the HIL_SENSOR it answers).
    pub time_usec: u64,
    /// Motor commands in output order, each in [0, 1].
    pub motors: MotorCommands,
    /// `mode` has MAV_MODE_FLAG_SAFETY_ARMED (128).
    pub armed: bool,
    /// `flags` has HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP (bit 0).
    pub lockstep: bool,
    /// Motor values in this message that were non-finite (→ 0) or outside [0, 1] (→ the nearer limit).
    pub clamped: u32,
}

/// Reads HIL_ACTUATOR_CONTROLS: `controls[i]` is motor output `i`; non-finite values become 0 and values
/// outside [0, 1] are clamped, each counted in [`ActuatorControls::clamped`] (add it to the link's
/// [`crate::LinkStats::add_clamped_controls`]); a bad value is never passed on.
pub fn read_actuator_controls(data: &HIL_ACTUATOR_CONTROLS_DATA) -> ActuatorControls {
    let mut motors = [0.0; ROTOR_COUNT];
    let mut clamped = 0;
    for (motor, control) in motors.iter_mut().zip(data.controls) {
        let value = f64::from(control);
        *motor = if value.is_finite() {
            value.clamp(0.0, 1.0)
        } else {
            0.0
        };
        if !(0.0..=1.0).contains(&value) {
            clamped += 1;
        }
    }
    ActuatorControls {
        time_usec: data.time_usec,
        motors,
        armed: data.mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
        lockstep: data
            .flags
            .contains(HilActuatorControlsFlags::HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP),
        clamped,
    }
}

/// Who sends a HEARTBEAT.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeartbeatKind {
    /// The simulator's own component: MAV_TYPE_GENERIC, MAV_AUTOPILOT_INVALID, active.
    Simulator,
    /// A ground station: MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, active.
    GroundStation,
    /// The reference flight firmware: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_GENERIC, custom mode enabled,
    /// armed flag and state (active / standby) as given.
    Quadrotor {
        /// Motors armed.
        armed: bool,
    },
}

/// HEARTBEAT for `kind`, `mavlink_version` 3 (its last byte is never 0, so the v2 payload stays 9 bytes).
pub fn heartbeat(kind: HeartbeatKind) -> MavMessage {
    let (mavtype, autopilot, base_mode, system_status) = match kind {
        HeartbeatKind::Simulator => (
            MavType::MAV_TYPE_GENERIC,
            MavAutopilot::MAV_AUTOPILOT_INVALID,
            MavModeFlag::empty(),
            MavState::MAV_STATE_ACTIVE,
        ),
        HeartbeatKind::GroundStation => (
            MavType::MAV_TYPE_GCS,
            MavAutopilot::MAV_AUTOPILOT_INVALID,
            MavModeFlag::empty(),
            MavState::MAV_STATE_ACTIVE,
        ),
        HeartbeatKind::Quadrotor { armed } => {
            let mut mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if armed {
                mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            let state = if armed {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_STANDBY
            };
            (
                MavType::MAV_TYPE_QUADROTOR,
                MavAutopilot::MAV_AUTOPILOT_GENERIC,
                mode,
                state,
            )
        }
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype,
        autopilot,
        base_mode,
        system_status,
        mavlink_version: MAVLINK_VERSION,
    })
}

/// Length of STATUSTEXT's text field, bytes.
const STATUSTEXT_LEN: usize = 50;

/// `text` in ASCII, as every ground station displays it: the units and symbols the bench's texts use are
/// spelled out (`°` → ` deg`, `σ` → `sigma`, `±` → `+/-`, `µ` → `u`, `²` → `^2`, `·` → `*`, `×` → `x`,
/// `→` → `->`, `≥` → `>=`, `≤` → `<=`, dashes → `-`), anything else outside ASCII becomes `?`.
pub fn ascii_text(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            c if c.is_ascii() => out.push(c),
            '°' => out.push_str(" deg"),
            'σ' => out.push_str("sigma"),
            '±' => out.push_str("+/-"),
            'µ' | 'μ' => out.push('u'),
            '²' => out.push_str("^2"),
            '³' => out.push_str("^3"),
            '·' => out.push('*'),
            '×' => out.push('x'),
            '→' => out.push_str("->"),
            '≥' => out.push_str(">="),
            '≤' => out.push_str("<="),
            '–' | '—' | '−' => out.push('-'),
            _ => out.push('?'),
        }
    }
    out
}

/// `text` as STATUSTEXT messages, in ASCII ([`ascii_text`]): one when it fits 50 bytes (id 0), else chunks
/// sharing `id` (≠ 0) with `chunk_seq` 0, 1, … as MAVLink 2 defines them. Every chunk but the last holds
/// whole words and is filled to its 50 bytes with spaces (a word longer than a chunk is cut at 50 bytes):
/// a receiver that shows each chunk on its own line reads whole words, and one that joins them (MAVLink 2:
/// a chunk shorter than 50 bytes is the last) gets the text with a few more spaces where the chunks meet.
/// The last chunk is shorter than 50 bytes (an empty terminator when the text fills its chunks exactly).
pub fn statustext(severity: MavSeverity, text: &str, id: u16) -> Vec<MavMessage> {
    let message = |bytes: &[u8], id: u16, chunk_seq: u8| {
        let mut data = [0u8; STATUSTEXT_LEN];
        data[..bytes.len()].copy_from_slice(bytes);
        MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity,
            text: data.into(),
            id,
            chunk_seq,
        })
    };
    let ascii = ascii_text(text);
    let mut rest = ascii.as_bytes();
    if rest.len() <= STATUSTEXT_LEN {
        return vec![message(rest, 0, 0)];
    }
    let id = id.max(1);
    let mut chunks: Vec<Vec<u8>> = Vec::new();
    while rest.len() > STATUSTEXT_LEN {
        // The chunk ends after the last space it can hold (at 50 bytes when it holds none), then spaces.
        let cut = rest[..STATUSTEXT_LEN]
            .iter()
            .rposition(|&b| b == b' ')
            .map_or(STATUSTEXT_LEN, |space| space + 1);
        let mut chunk = rest[..cut].to_vec();
        chunk.resize(STATUSTEXT_LEN, b' ');
        chunks.push(chunk);
        rest = &rest[cut..];
    }
    chunks.push(rest.to_vec());
    if rest.len() == STATUSTEXT_LEN {
        chunks.push(Vec::new());
    }
    chunks
        .into_iter()
        .enumerate()
        .map(|(seq, chunk)| message(&chunk, id, seq.min(usize::from(u8::MAX)) as u8))
        .collect()
}

/// COMMAND_LONG `command` with `params` (param1..7) to `(target_system, target_component)`, confirmation 0.
pub fn command_long(
    target_system: u8,
    target_component: u8,
    command: MavCmd,
    params: [f32; 7],
) -> MavMessage {
    let [param1, param2, param3, param4, param5, param6, param7] = params;
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system,
        target_component,
        command,
        confirmation: 0,
        param1,
        param2,
        param3,
        param4,
        param5,
        param6,
        param7,
    })
}

/// COMMAND_ACK for `command` to its sender `(target_system, target_component)`.
pub fn command_ack(
    command: MavCmd,
    result: MavResult,
    target_system: u8,
    target_component: u8,
) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system,
        target_component,
    })
}

#[cfg(test)]
mod tests {
    use nalgebra::UnitQuaternion;
    use vehicle_model::RigidBodyState;

    use super::*;

    #[test]
    fn battery_status_carries_each_cell_and_reads_back_as_px4_sums_them() {
        let pack = BatteryReading {
            cells: 4,
            voltage_v: 15.68,
            current_a: 56.3,
            consumed_mah: 1234.4,
            remaining: 0.877,
        };
        let message = battery_status(&pack, MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK);
        let MavMessage::BATTERY_STATUS(data) = &message else {
            panic!("{message:?}")
        };
        assert_eq!(data.voltages[..5], [3920, 3920, 3920, 3920, u16::MAX]);
        assert_eq!(data.current_battery, 5630);
        assert_eq!(data.current_consumed, 1234);
        assert_eq!(data.battery_remaining, 88);
        let heard = read_battery_status(data);
        assert_eq!(heard.cells, 4);
        assert!((heard.voltage_v - 15.68).abs() < 1e-9, "{heard:?}");
        assert!((heard.current_a - 56.3).abs() < 1e-9);
        assert_eq!(heard.remaining, 0.88);
        // One pack voltage in cell 0 (the other form MAVLink allows), unknown current and charge.
        let mut voltages = [u16::MAX; 10];
        voltages[0] = 16_200;
        let heard = read_battery_status(&BATTERY_STATUS_DATA {
            voltages,
            current_battery: -1,
            battery_remaining: -1,
            current_consumed: -1,
            ..BATTERY_STATUS_DATA::DEFAULT
        });
        assert_eq!(
            (heard.cells, heard.voltage_v, heard.current_a),
            (1, 16.2, 0.0)
        );
        assert_eq!((heard.remaining, heard.consumed_mah), (1.0, 0.0));
        assert_eq!(millivolts(1e9), u16::MAX - 1);
        assert_eq!(centiamps(-3.0), 0);
    }

    fn text_of(message: &MavMessage) -> (Vec<u8>, u16, u8) {
        match message {
            MavMessage::STATUSTEXT(d) => {
                let bytes: [u8; 50] = d.text.into();
                let len = bytes.iter().position(|&b| b == 0).unwrap_or(50);
                (bytes[..len].to_vec(), d.id, d.chunk_seq)
            }
            other => panic!("not a STATUSTEXT: {other:?}"),
        }
    }

    #[test]
    fn short_statustext_is_one_message() {
        let out = statustext(MavSeverity::MAV_SEVERITY_INFO, "hello", 7);
        assert_eq!(out.len(), 1);
        assert_eq!(text_of(&out[0]), (b"hello".to_vec(), 0, 0));
    }

    #[test]
    fn long_statustext_is_chunked_on_word_boundaries_and_reassembles() {
        let text = "lockstep timeout: no HIL_ACTUATOR_CONTROLS for HIL_SENSOR t = 12.345 s within 500 ms; \
                    the firmware is not a simulator peer";
        let out = statustext(MavSeverity::MAV_SEVERITY_WARNING, text, 3);
        let parts: Vec<_> = out.iter().map(text_of).collect();
        assert!(parts.len() >= 3, "{parts:?}");
        assert!(parts.iter().all(|(_, id, _)| *id == 3));
        let seqs: Vec<u8> = parts.iter().map(|p| p.2).collect();
        assert_eq!(seqs, (0..parts.len() as u8).collect::<Vec<_>>());
        for (bytes, _, _) in &parts[..parts.len() - 1] {
            assert_eq!(
                bytes.len(),
                50,
                "only the last chunk is shorter (MAVLink 2's end mark)"
            );
            assert!(
                bytes.ends_with(b" "),
                "a chunk ends on a word boundary: {bytes:?}"
            );
        }
        assert!(parts.last().expect("chunks").0.len() < 50);
        let joined: Vec<u8> = parts.iter().flat_map(|p| p.0.clone()).collect();
        let words = |t: &str| t.split_whitespace().map(str::to_owned).collect::<Vec<_>>();
        assert_eq!(
            words(&String::from_utf8(joined).expect("ascii")),
            words(text)
        );

        // A word longer than a chunk is cut at 50 bytes; a text filling its chunks gets an empty terminator.
        let exact = "x".repeat(100);
        let out = statustext(MavSeverity::MAV_SEVERITY_WARNING, &exact, 4);
        assert_eq!(
            out.len(),
            3,
            "an empty chunk terminates a text that fills its chunks"
        );
        assert!(text_of(&out[2]).0.is_empty());
        // A chunked text never uses id 0 (which means "not chunked").
        assert!(
            statustext(MavSeverity::MAV_SEVERITY_INFO, &exact, 0)
                .iter()
                .all(|m| text_of(m).1 == 1)
        );
    }

    #[test]
    fn statustext_is_ascii_with_units_spelled_out() {
        let out = statustext(
            MavSeverity::MAV_SEVERITY_INFO,
            "hold 8.0° for 2 s, gust σ 0.3 m/s, ±1 µs → ok, é",
            0,
        );
        let bytes: Vec<u8> = out.iter().flat_map(|m| text_of(m).0).collect();
        assert!(bytes.is_ascii());
        let text = String::from_utf8(bytes).expect("ascii");
        assert_eq!(
            text.split_whitespace().collect::<Vec<_>>().join(" "),
            "hold 8.0 deg for 2 s, gust sigma 0.3 m/s, +/-1 us -> ok, ?"
        );
    }

    #[test]
    fn command_ack_names_the_command_and_the_sender() {
        let MavMessage::COMMAND_ACK(ack) = command_ack(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            255,
            190,
        ) else {
            panic!("not a COMMAND_ACK")
        };
        assert_eq!(ack.command, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
        assert_eq!(ack.result, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        assert_eq!((ack.target_system, ack.target_component), (255, 190));
    }
    use crate::frame::Frame;

    fn imu() -> ImuSample {
        ImuSample {
            time_s: 0.004,
            accel_frd_m_s2: Vector3::new(0.1, -0.2, -9.81),
            gyro_frd_rad_s: Vector3::new(0.01, 0.02, -0.03),
        }
    }

    fn close(a: f64, b: f64, tolerance: f64) -> bool {
        (a - b).abs() <= tolerance
    }

    #[test]
    fn hil_sensor_flags_only_the_groups_present() {
        let mag = MagSample {
            time_s: 0.004,
            field_frd_gauss: Vector3::new(0.2, 0.01, 0.43),
        };
        let baro = BaroSample {
            time_s: 0.004,
            pressure_hpa: 955.0,
            pressure_alt_m: 488.0,
            temperature_degc: 15.0,
        };
        let flags = |m: MavMessage| match m {
            MavMessage::HIL_SENSOR(d) => d.fields_updated.bits(),
            _ => unreachable!(),
        };
        assert_eq!(flags(hil_sensor(4000, &imu(), None, None, 0, false)), 0x3F);
        assert_eq!(
            flags(hil_sensor(4000, &imu(), Some(&mag), None, 0, false)),
            0x1FF
        );
        assert_eq!(
            flags(hil_sensor(4000, &imu(), None, Some(&baro), 0, false)),
            0x1A3F
        );
        assert_eq!(
            flags(hil_sensor(4000, &imu(), Some(&mag), Some(&baro), 0, true)),
            0x8000_1BFF
        );

        let MavMessage::HIL_SENSOR(data) =
            hil_sensor(4000, &imu(), Some(&mag), Some(&baro), 2, false)
        else {
            unreachable!()
        };
        assert_eq!(
            (data.abs_pressure, data.xmag),
            (955.0, 0.2),
            "hPa and gauss, unconverted"
        );
        let (imu_back, mag_back, baro_back, id) = read_hil_sensor(&data);
        assert_eq!(id, 2);
        assert!(close(imu_back.time_s, 0.004, 1e-12));
        assert!((imu_back.accel_frd_m_s2 - imu().accel_frd_m_s2).norm() < 1e-5);
        assert!((mag_back.unwrap().field_frd_gauss - mag.field_frd_gauss).norm() < 1e-6);
        assert!(close(baro_back.unwrap().pressure_hpa, 955.0, 1e-4));

        let MavMessage::HIL_SENSOR(imu_only) = hil_sensor(4000, &imu(), None, None, 0, false)
        else {
            unreachable!()
        };
        let (_, mag_back, baro_back, _) = read_hil_sensor(&imu_only);
        assert_eq!((mag_back, baro_back), (None, None));
    }

    #[test]
    fn distance_sensor_in_cm_down_facing_and_invalid_out_of_range() {
        let mut range = RangeSample {
            time_s: 1.0,
            range_m: Some(1.234),
            min_range_m: 0.02,
            max_range_m: 4.0,
            noise_sigma_m: 0.02,
        };
        let MavMessage::DISTANCE_SENSOR(data) = distance_sensor(1000, &range) else {
            unreachable!()
        };
        assert_eq!(
            (data.min_distance, data.max_distance, data.current_distance),
            (2, 400, 123)
        );
        assert_eq!(
            data.mavtype,
            MavDistanceSensor::MAV_DISTANCE_SENSOR_ULTRASOUND
        );
        assert_eq!(
            data.orientation,
            MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270
        );
        assert_eq!(data.covariance, 4, "σ 2 cm → 4 cm²");
        let back = read_distance_sensor(&data, 1.0);
        assert!(close(back.range_m.unwrap(), 1.23, 1e-12));
        assert!(close(back.noise_sigma_m, 0.02, 1e-12));

        range.range_m = None;
        let MavMessage::DISTANCE_SENSOR(data) = distance_sensor(1000, &range) else {
            unreachable!()
        };
        assert_eq!(
            (data.current_distance, data.signal_quality),
            (401, SIGNAL_QUALITY_INVALID)
        );
        assert_eq!(read_distance_sensor(&data, 1.0).range_m, None);

        range.noise_sigma_m = f64::NAN;
        let MavMessage::DISTANCE_SENSOR(data) = distance_sensor(1000, &range) else {
            unreachable!()
        };
        assert_eq!(data.covariance, COVARIANCE_UNKNOWN);
        assert!(read_distance_sensor(&data, 1.0).noise_sigma_m.is_nan());
    }

    #[test]
    fn camera_sighting_as_landing_target_and_vision_position() {
        let mark = MarkObservation {
            angle_x_rad: 0.1,
            angle_y_rad: -0.05,
            size_rad: 0.09,
            distance_m: 2.0,
            rel_pos_ned_m: Vector3::new(0.5, -0.25, 1.9),
            pixel: (100.0, 200.0),
        };
        let MavMessage::LANDING_TARGET(data) = landing_target(42, &mark) else {
            unreachable!()
        };
        // PX4 takes only sightings relative to the image: no position.
        assert!(!data.position_valid.as_bool());
        assert_eq!(
            (data.x, data.y, data.z, data.distance),
            (0.0, 0.0, 0.0, 0.0)
        );
        assert_eq!(data.frame, MavFrame::MAV_FRAME_BODY_FRD);
        assert_eq!((data.size_x, data.size_y), (0.09, 0.09));
        let back = read_landing_target(&data);
        assert!(back.rel_pos_ned_m.iter().all(|v| v.is_nan()));
        assert!(close(back.angle_x_rad, 0.1, 1e-7) && close(back.angle_y_rad, -0.05, 1e-7));
        assert!(close(back.size_rad, 0.09, 1e-7));
        assert!(back.pixel.0.is_nan(), "LANDING_TARGET has no pixel fields");
        // A sighting with a position (another simulator's form) reads back with it.
        let with_position = LANDING_TARGET_DATA {
            x: 0.5,
            y: -0.25,
            z: 1.9,
            position_valid: MavBool::MAV_BOOL_TRUE,
            ..data
        };
        let back = read_landing_target(&with_position);
        assert!((back.rel_pos_ned_m - mark.rel_pos_ned_m).norm() < 1e-6);

        let MavMessage::VISION_POSITION_ESTIMATE(vision) = vision_position_estimate(42, &mark)
        else {
            unreachable!()
        };
        assert_eq!(
            (vision.x, vision.y, vision.z),
            (-0.5, 0.25, -1.9),
            "vehicle relative to the mark"
        );
        assert!(vision.covariance[0].is_nan(), "covariance unknown");
        assert!(
            [vision.roll, vision.pitch, vision.yaw]
                .iter()
                .all(|a| a.is_nan()),
            "no attitude from the camera"
        );
    }

    #[test]
    fn hil_gps_units_and_course() {
        let gps = GpsSample {
            time_s: 3.0,
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_msl_m: 488.0,
            vel_ned_m_s: Vector3::new(0.0, -3.0, 0.5),
            eph_m: 0.8,
            epv_m: 1.2,
            satellites: 12,
        };
        let MavMessage::HIL_GPS(data) = hil_gps(3_000_000, &gps) else {
            unreachable!()
        };
        assert_eq!(
            (data.lat, data.lon, data.alt),
            (473_977_420, 85_455_940, 488_000)
        );
        assert_eq!((data.eph, data.epv, data.vel), (80, 120, 300));
        assert_eq!(
            (data.vn, data.ve, data.vd, data.cog),
            (0, -300, 50, 27_000),
            "moving west"
        );
        assert_eq!((data.fix_type, data.satellites_visible), (3, 12));
        let back = read_hil_gps(&data);
        assert!(close(back.lat_deg, gps.lat_deg, 1e-7) && close(back.alt_msl_m, 488.0, 1e-9));
        assert!((back.vel_ned_m_s - gps.vel_ned_m_s).norm() < 1e-9);
        assert_eq!(back.time_s, 3.0);

        let still = GpsSample {
            vel_ned_m_s: Vector3::zeros(),
            ..gps
        };
        let MavMessage::HIL_GPS(data) = hil_gps(0, &still) else {
            unreachable!()
        };
        assert_eq!(data.cog, COG_UNKNOWN);
    }

    #[test]
    fn optical_flow_round_trip() {
        let flow = OpticalFlow {
            integration_time_us: 40_000,
            integrated_xy_rad: (0.5, -0.25),
            integrated_gyro_frd_rad: Vector3::new(0.125, 0.0, -0.5),
            time_delta_distance_us: 500,
            distance_m: None,
            temperature_degc: 21.5,
            sensor_id: 1,
            quality: 255,
        };
        let MavMessage::HIL_OPTICAL_FLOW(data) = hil_optical_flow(1, &flow) else {
            unreachable!()
        };
        assert_eq!((data.distance, data.temperature), (-1.0, 2150));
        assert_eq!(read_hil_optical_flow(&data), flow);
    }

    #[test]
    fn state_quaternion_at_rest_at_home() {
        let truth = Truth {
            time_s: 1.0,
            state: RigidBodyState::default(),
            accel_ned_m_s2: Vector3::zeros(),
            ang_accel_frd_rad_s2: Vector3::zeros(),
            wind_ned_m_s: Vector3::zeros(),
            on_ground: true,
        };
        let environment = Environment::default();
        let MavMessage::HIL_STATE_QUATERNION(data) =
            hil_state_quaternion(1_000_000, &truth, &environment)
        else {
            unreachable!()
        };
        assert_eq!(data.attitude_quaternion, [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(
            (data.lat, data.lon, data.alt),
            (473_977_420, 85_455_940, 488_000)
        );
        assert_eq!(
            (data.xacc, data.yacc, data.zacc),
            (0, 0, -9807),
            "specific force, m/s² × 1000"
        );

        let rolled = Truth {
            state: RigidBodyState {
                att_frd_to_ned: UnitQuaternion::from_euler_angles(
                    std::f64::consts::FRAC_PI_2,
                    0.0,
                    0.0,
                ),
                ..RigidBodyState::default()
            },
            ..truth
        };
        let MavMessage::HIL_STATE_QUATERNION(data) = hil_state_quaternion(0, &rolled, &environment)
        else {
            unreachable!()
        };
        assert_eq!(
            (data.xacc, data.yacc, data.zacc),
            (0, -9807, 0),
            "rolled right: gravity along body y"
        );
    }

    #[test]
    fn map_projection_is_one_degree_per_111_km_north() {
        let (lat, lon) = ned_to_lat_lon_deg(47.0, 8.0, EARTH_RADIUS_M.to_radians(), 0.0);
        assert!(close(lat, 48.0, 1e-9) && close(lon, 8.0, 1e-12));
        let (_, lon) = ned_to_lat_lon_deg(0.0, 8.0, 0.0, EARTH_RADIUS_M.to_radians());
        assert!(close(lon, 9.0, 1e-9));
    }

    #[test]
    fn actuator_controls_armed_lockstep_and_clamped() {
        let MavMessage::HIL_ACTUATOR_CONTROLS(data) =
            hil_actuator_controls(7, &[0.1, 0.2, 0.3, 0.4], true, true)
        else {
            unreachable!()
        };
        assert_eq!(data.mode.bits(), 129);
        assert_eq!(data.flags.bits(), 1);
        let read = read_actuator_controls(&data);
        assert_eq!(
            (read.time_usec, read.armed, read.lockstep, read.clamped),
            (7, true, true, 0)
        );
        assert!(
            read.motors
                .iter()
                .zip([0.1, 0.2, 0.3, 0.4])
                .all(|(a, b)| close(*a, b, 1e-7))
        );

        let mut bad = data.clone();
        bad.controls[..4].copy_from_slice(&[f32::NAN, -0.5, 1.5, f32::INFINITY]);
        bad.controls[7] = f32::NAN; // not a motor: ignored
        bad.mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        bad.flags = HilActuatorControlsFlags::empty();
        let read = read_actuator_controls(&bad);
        assert_eq!(read.motors, [0.0, 0.0, 1.0, 0.0]);
        assert_eq!((read.clamped, read.armed, read.lockstep), (4, false, false));
    }

    #[test]
    fn heartbeats_keep_their_full_payload() {
        for kind in [
            HeartbeatKind::Simulator,
            HeartbeatKind::GroundStation,
            HeartbeatKind::Quadrotor { armed: false },
            HeartbeatKind::Quadrotor { armed: true },
        ] {
            let message = heartbeat(kind);
            let frame = Frame::encode(mavlink::MavHeader::default(), &message);
            assert_eq!(frame.payload().len(), 9, "{kind:?}");
        }
        let MavMessage::HEARTBEAT(data) = heartbeat(HeartbeatKind::Simulator) else {
            unreachable!()
        };
        assert_eq!(
            (data.mavtype, data.autopilot),
            (
                MavType::MAV_TYPE_GENERIC,
                MavAutopilot::MAV_AUTOPILOT_INVALID
            )
        );
        let MavMessage::HEARTBEAT(data) = heartbeat(HeartbeatKind::Quadrotor { armed: true })
        else {
            unreachable!()
        };
        assert!(
            data.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
        );
    }

    #[test]
    fn times_convert_both_ways() {
        assert_eq!(time_usec(1.2345675), 1_234_568);
        assert_eq!(time_usec(-1.0), 0);
        assert_eq!(time_s(2_500_000), 2.5);
    }
}
