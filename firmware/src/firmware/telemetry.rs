//! Telemetry toward the ground station, on the simulated clock: which streams exist, their rates, and the
//! messages built from the firmware's state.
//!
//! | message | id | default rate |
//! |---|---|---|
//! | HEARTBEAT | 0 | 1 Hz (every link) |
//! | SYS_STATUS | 1 | 1 Hz |
//! | EXTENDED_SYS_STATE | 245 | 1 Hz |
//! | ATTITUDE | 30 | 50 Hz |
//! | ATTITUDE_TARGET | 83 | 50 Hz (while flying) |
//! | LOCAL_POSITION_NED | 32 | 50 Hz |
//! | POSITION_TARGET_LOCAL_NED | 85 | 25 Hz (while armed) |
//! | GLOBAL_POSITION_INT | 33 | 5 Hz (with a GPS fix) |
//! | GPS_RAW_INT | 24 | 5 Hz (once a GPS is heard) |
//! | VFR_HUD | 74 | 5 Hz |
//! | BATTERY_STATUS | 147 | 1 Hz |
//! | MISSION_CURRENT | 42 | 1 Hz (and on every change) |
//! | HOME_POSITION | 242 | 0.5 Hz (once home is known) |

use mavlink::dialects::common::{
    ATTITUDE_DATA, ATTITUDE_TARGET_DATA, AttitudeTargetTypemask, EXTENDED_SYS_STATE_DATA,
    GLOBAL_POSITION_INT_DATA, GPS_RAW_INT_DATA, GpsFixType, HOME_POSITION_DATA,
    LOCAL_POSITION_NED_DATA, MavFrame, MavMessage, MavState, MavSysStatusSensor, MavVtolState,
    POSITION_TARGET_LOCAL_NED_DATA, PositionTargetTypemask, SYS_STATUS_DATA, VFR_HUD_DATA,
};

use nalgebra::{UnitQuaternion, Vector3};
use protocol::mapping;

use super::{Firmware, Route};
use crate::messages;
use crate::mode::FlightMode;
use crate::schedule::Rate;

/// A sample older than this (simulated time) makes its sensor unhealthy in SYS_STATUS, s.
const HEALTH_TIMEOUT_S: f64 = 1.0;

/// The periodic streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stream {
    Heartbeat,
    SysStatus,
    ExtendedSysState,
    Attitude,
    AttitudeTarget,
    LocalPositionNed,
    PositionTargetLocalNed,
    GlobalPositionInt,
    GpsRawInt,
    VfrHud,
    BatteryStatus,
    MissionCurrent,
    HomePosition,
}

impl Stream {
    const ALL: [Stream; 13] = [
        Stream::Heartbeat,
        Stream::SysStatus,
        Stream::ExtendedSysState,
        Stream::Attitude,
        Stream::AttitudeTarget,
        Stream::LocalPositionNed,
        Stream::PositionTargetLocalNed,
        Stream::GlobalPositionInt,
        Stream::GpsRawInt,
        Stream::VfrHud,
        Stream::BatteryStatus,
        Stream::MissionCurrent,
        Stream::HomePosition,
    ];

    fn message_id(self) -> u32 {
        match self {
            Stream::Heartbeat => 0,
            Stream::SysStatus => 1,
            Stream::ExtendedSysState => 245,
            Stream::Attitude => 30,
            Stream::AttitudeTarget => 83,
            Stream::LocalPositionNed => 32,
            Stream::PositionTargetLocalNed => 85,
            Stream::GlobalPositionInt => 33,
            Stream::GpsRawInt => 24,
            Stream::VfrHud => 74,
            Stream::BatteryStatus => 147,
            Stream::MissionCurrent => 42,
            Stream::HomePosition => 242,
        }
    }

    fn default_hz(self) -> f64 {
        match self {
            Stream::Heartbeat
            | Stream::SysStatus
            | Stream::ExtendedSysState
            | Stream::BatteryStatus
            | Stream::MissionCurrent => 1.0,
            Stream::Attitude | Stream::AttitudeTarget | Stream::LocalPositionNed => 50.0,
            Stream::PositionTargetLocalNed => 25.0,
            Stream::GlobalPositionInt | Stream::GpsRawInt | Stream::VfrHud => 5.0,
            Stream::HomePosition => 0.5,
        }
    }

    fn from_message_id(id: u32) -> Option<Stream> {
        Stream::ALL.into_iter().find(|s| s.message_id() == id)
    }
}

/// The rate of every stream.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Streams {
    rates: [Rate; Stream::ALL.len()],
}

impl Default for Streams {
    fn default() -> Self {
        Self {
            rates: Stream::ALL.map(|s| Rate::from_hz(s.default_hz())),
        }
    }
}

impl Streams {
    /// MAV_CMD_SET_MESSAGE_INTERVAL: `None` when the message is not streamed, else whether the interval was
    /// valid.
    pub(super) fn set_interval(&mut self, message_id: u32, interval_us: f32) -> Option<bool> {
        let stream = Stream::from_message_id(message_id)?;
        Some(self.rates[stream as usize].set_interval(interval_us))
    }
}

impl Firmware {
    /// The messages due at the current simulated time (`wall_s`: now on the wall clock).
    pub(super) fn stream_telemetry(&mut self, wall_s: f64) {
        let now_us = self.clock.time_usec.unwrap_or(0);
        for stream in Stream::ALL {
            if !self.streams.rates[stream as usize].due(now_us) {
                continue;
            }
            let route = if stream == Stream::Heartbeat {
                self.clock.heartbeat_wall_s = Some(wall_s);
                Route::All
            } else {
                Route::Gcs
            };
            if let Some(message) = self.stream_message(stream) {
                self.send(route, message);
            }
        }
    }

    /// A streamed message by id, for MAV_CMD_REQUEST_MESSAGE; `None` when not streamed or not available.
    pub(super) fn streamed_message(&self, message_id: u32) -> Option<MavMessage> {
        self.stream_message(Stream::from_message_id(message_id)?)
    }

    fn stream_message(&self, stream: Stream) -> Option<MavMessage> {
        match stream {
            Stream::Heartbeat => Some(self.heartbeat()),
            Stream::SysStatus => Some(self.sys_status(true)),
            Stream::ExtendedSysState => {
                Some(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                    vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state: self.landed.mav(),
                }))
            }
            Stream::Attitude => Some(self.attitude()),
            Stream::AttitudeTarget => self.attitude_target(),
            Stream::LocalPositionNed => Some(self.local_position()),
            Stream::PositionTargetLocalNed => self.position_target(),
            Stream::GlobalPositionInt => self.global_position(),
            Stream::GpsRawInt => self.gps_raw(),
            Stream::VfrHud => Some(self.vfr_hud()),
            Stream::BatteryStatus => self.battery_status(),
            Stream::MissionCurrent => Some(self.mission_current()),
            Stream::HomePosition => self.home_position(),
        }
    }

    fn time_boot_ms(&self) -> u32 {
        (self.clock.time_usec.unwrap_or(0) / 1000) as u32
    }

    /// HEARTBEAT: STANDBY disarmed, ACTIVE armed, CRITICAL during a failsafe.
    pub(super) fn heartbeat(&self) -> MavMessage {
        let status = match (self.armed, self.failsafe.is_some()) {
            (_, true) => MavState::MAV_STATE_CRITICAL,
            (true, false) => MavState::MAV_STATE_ACTIVE,
            (false, false) => MavState::MAV_STATE_STANDBY,
        };
        messages::heartbeat(self.mode, self.armed, status)
    }

    /// SYS_STATUS: sensors present, enabled and healthy (healthy = a sample within the last second of
    /// simulated time; the IMU only while HIL_SENSOR flows), the control loops, the pre-arm bit and the
    /// battery (voltage, current, remaining: [`crate::battery`]).
    pub(super) fn sys_status(&self, imu_flowing: bool) -> MavMessage {
        use MavSysStatusSensor as S;
        let now = self.now_s();
        let status = self.estimator.status();
        let fresh = |t: Option<f64>| t.is_some_and(|t| now - t <= HEALTH_TIMEOUT_S);
        let control = S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | S::MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
        let mut present = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
            | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | S::MAV_SYS_STATUS_SENSOR_3D_MAG
            | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | S::MAV_SYS_STATUS_SENSOR_LASER_POSITION
            | S::MAV_SYS_STATUS_SENSOR_VISION_POSITION
            | S::MAV_SYS_STATUS_AHRS
            | S::MAV_SYS_STATUS_PREARM_CHECK
            | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_BATTERY
            | control;
        if self.arrivals.gps.is_some() {
            present |= S::MAV_SYS_STATUS_SENSOR_GPS;
        }
        let mut enabled = present & !(control | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL);
        if self.armed {
            enabled |= control;
            if self.mode.needs_position() {
                enabled |= S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL;
            }
        }
        let mut health = control
            | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_BATTERY;
        let checks = [
            (
                S::MAV_SYS_STATUS_SENSOR_3D_GYRO | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                imu_flowing,
            ),
            (S::MAV_SYS_STATUS_SENSOR_3D_MAG, fresh(status.last_mag_s)),
            (
                S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
                fresh(status.last_baro_s),
            ),
            (
                S::MAV_SYS_STATUS_SENSOR_LASER_POSITION,
                fresh(self.arrivals.range_s),
            ),
            (
                S::MAV_SYS_STATUS_SENSOR_VISION_POSITION,
                fresh(self.arrivals.mark_s),
            ),
            (
                S::MAV_SYS_STATUS_SENSOR_GPS,
                fresh(self.arrivals.gps.map(|fix| fix.time_s)),
            ),
            (S::MAV_SYS_STATUS_AHRS, status.attitude_ok),
            (
                S::MAV_SYS_STATUS_PREARM_CHECK,
                self.armed || self.arming_refusal().is_none(),
            ),
        ];
        for (bits, healthy) in checks {
            if healthy {
                health |= bits;
            }
        }
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: present,
            onboard_control_sensors_enabled: enabled,
            onboard_control_sensors_health: health & present,
            voltage_battery: self
                .battery
                .map_or(u16::MAX, |b| mapping::millivolts(b.voltage_v)),
            current_battery: self.battery.map_or(-1, |b| mapping::centiamps(b.current_a)),
            battery_remaining: self
                .battery
                .map_or(-1, |b| (b.remaining * 100.0).round() as i8),
            ..SYS_STATUS_DATA::DEFAULT
        })
    }

    fn attitude(&self) -> MavMessage {
        let nav = self.estimator.nav_state();
        let (roll, pitch, yaw) = nav.att_frd_to_ned.euler_angles();
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: self.time_boot_ms(),
            roll: roll as f32,
            pitch: pitch as f32,
            yaw: yaw as f32,
            rollspeed: nav.rate_frd_rad_s.x as f32,
            pitchspeed: nav.rate_frd_rad_s.y as f32,
            yawspeed: nav.rate_frd_rad_s.z as f32,
        })
    }

    /// ATTITUDE_TARGET: the attitude setpoint the cascade flies, thrust normalised by the full-speed thrust.
    fn attitude_target(&self) -> Option<MavMessage> {
        let setpoint = self.attitude_setpoint?;
        let q = setpoint.att_frd_to_ned;
        Some(MavMessage::ATTITUDE_TARGET(ATTITUDE_TARGET_DATA {
            time_boot_ms: self.time_boot_ms(),
            q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            body_roll_rate: setpoint.rate_frd_rad_s.x as f32,
            body_pitch_rate: setpoint.rate_frd_rad_s.y as f32,
            body_yaw_rate: setpoint.rate_frd_rad_s.z as f32,
            thrust: (setpoint.thrust_n / self.max_thrust_n) as f32,
            type_mask: AttitudeTargetTypemask::empty(),
        }))
    }

    /// LOCAL_POSITION_NED: the estimate, horizontally relative to the mark, z above the floor.
    fn local_position(&self) -> MavMessage {
        let nav = self.estimator.nav_state();
        let [x, y, z] = f32_components(&nav.pos_ned_m);
        let [vx, vy, vz] = f32_components(&nav.vel_ned_m_s);
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: self.time_boot_ms(),
            x,
            y,
            z,
            vx,
            vy,
            vz,
        })
    }

    /// POSITION_TARGET_LOCAL_NED while armed; the horizontal fields are masked in the vertical-only modes.
    fn position_target(&self) -> Option<MavMessage> {
        if !self.armed {
            return None;
        }
        let sp = &self.setpoint;
        let mut type_mask = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
        if matches!(self.mode, FlightMode::Attitude | FlightMode::Altitude) {
            type_mask |= PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE;
        }
        let [x, y, z] = f32_components(&sp.pos_ned_m);
        let [vx, vy, vz] = f32_components(&sp.vel_ned_m_s);
        let [afx, afy, afz] = f32_components(&sp.acc_ned_m_s2);
        Some(MavMessage::POSITION_TARGET_LOCAL_NED(
            POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: self.time_boot_ms(),
                x,
                y,
                z,
                vx,
                vy,
                vz,
                afx,
                afy,
                afz,
                yaw: sp.yaw_rad as f32,
                yaw_rate: 0.0,
                type_mask,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            },
        ))
    }

    /// GLOBAL_POSITION_INT with a fresh GPS fix: the fix's position and velocity, `relative_alt` from the
    /// height estimate above home, heading from the attitude.
    fn global_position(&self) -> Option<MavMessage> {
        let fix = self.fresh_gps()?;
        let nav = self.estimator.nav_state();
        let yaw_deg = heading_deg(&nav.att_frd_to_ned);
        let cm_s = |v: f64| (v * 100.0).clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16;
        Some(MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: self.time_boot_ms(),
            lat: (fix.lat_deg * 1e7).round() as i32,
            lon: (fix.lon_deg * 1e7).round() as i32,
            alt: (fix.alt_msl_m * 1000.0).round() as i32,
            relative_alt: ((self.home.pos_ned_m.z - nav.pos_ned_m.z) * 1000.0).round() as i32,
            vx: cm_s(fix.vel_ned_m_s.x),
            vy: cm_s(fix.vel_ned_m_s.y),
            vz: cm_s(fix.vel_ned_m_s.z),
            hdg: ((yaw_deg * 100.0).round() as u16) % 36000,
        }))
    }

    /// GPS_RAW_INT of the latest fix (NO_FIX once it is older than the GPS timeout); `None` before any.
    fn gps_raw(&self) -> Option<MavMessage> {
        let fix = self.arrivals.gps?;
        let fresh = self.fresh_gps().is_some();
        let ground_speed = fix.vel_ned_m_s.xy().norm();
        let course_deg = fix
            .vel_ned_m_s
            .y
            .atan2(fix.vel_ned_m_s.x)
            .to_degrees()
            .rem_euclid(360.0);
        let cm = |m: f64| (m * 100.0).round().clamp(0.0, f64::from(u16::MAX - 1)) as u16;
        let mm = |m: f64| (m * 1000.0).round().clamp(0.0, f64::from(u32::MAX)) as u32;
        Some(MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
            time_usec: protocol::mapping::time_usec(fix.time_s),
            lat: (fix.lat_deg * 1e7).round() as i32,
            lon: (fix.lon_deg * 1e7).round() as i32,
            alt: (fix.alt_msl_m * 1000.0).round() as i32,
            eph: cm(fix.eph_m),
            epv: cm(fix.epv_m),
            vel: cm(ground_speed),
            cog: if ground_speed > 0.2 {
                (course_deg * 100.0).round() as u16 % 36000
            } else {
                u16::MAX
            },
            fix_type: if fresh {
                GpsFixType::GPS_FIX_TYPE_3D_FIX
            } else {
                GpsFixType::GPS_FIX_TYPE_NO_FIX
            },
            satellites_visible: fix.satellites,
            alt_ellipsoid: (fix.alt_msl_m * 1000.0).round() as i32,
            h_acc: mm(fix.eph_m),
            v_acc: mm(fix.epv_m),
            vel_acc: 0,
            hdg_acc: 0,
            yaw: 0,
        }))
    }

    /// VFR_HUD: ground speed from the estimate (no airspeed sensor: 0), heading, throttle as the mean motor
    /// command, altitude AMSL (home plus the height estimate), climb rate.
    fn vfr_hud(&self) -> MavMessage {
        let nav = self.estimator.nav_state();
        let yaw_deg = heading_deg(&nav.att_frd_to_ned);
        let throttle = self.motors.iter().sum::<f64>() / self.motors.len() as f64;
        let height = self.home.pos_ned_m.z - nav.pos_ned_m.z;
        MavMessage::VFR_HUD(VFR_HUD_DATA {
            airspeed: 0.0,
            groundspeed: nav.vel_ned_m_s.xy().norm() as f32,
            alt: (self.home.alt_amsl_m.unwrap_or(0.0) + height) as f32,
            climb: (-nav.vel_ned_m_s.z) as f32,
            heading: yaw_deg.round() as i16 % 360,
            throttle: (throttle * 100.0).round() as u16,
        })
    }

    /// BATTERY_STATUS of the battery heard ([`crate::battery`]), its charge state from the thresholds;
    /// `None` before a battery monitor is heard.
    fn battery_status(&self) -> Option<MavMessage> {
        let battery = self.battery?;
        let charge_state = self.settings.battery.charge_state(battery.remaining);
        Some(mapping::battery_status(&battery, charge_state))
    }

    /// HOME_POSITION once the home altitude is known: altitude AMSL (barometer or GPS), the local position
    /// where the vehicle armed, latitude and longitude only with GPS (0 otherwise).
    pub(super) fn home_position(&self) -> Option<MavMessage> {
        let alt = self.home.alt_amsl_m?;
        let (lat, lon) = self.home.lat_lon_deg.unwrap_or((0.0, 0.0));
        Some(MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: (lat * 1e7).round() as i32,
            longitude: (lon * 1e7).round() as i32,
            altitude: (alt * 1000.0).round() as i32,
            x: self.home.pos_ned_m.x as f32,
            y: self.home.pos_ned_m.y as f32,
            z: self.home.pos_ned_m.z as f32,
            q: [1.0, 0.0, 0.0, 0.0],
            approach_x: 0.0,
            approach_y: 0.0,
            approach_z: 0.0,
            time_usec: self.clock.time_usec.unwrap_or(0),
        }))
    }
}

/// The x, y and z components of `v` as the `f32`s MAVLink carries.
fn f32_components(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// The heading of an FRD-to-NED attitude, degrees clockwise from north in [0, 360).
fn heading_deg(att_frd_to_ned: &UnitQuaternion<f64>) -> f64 {
    att_frd_to_ned
        .euler_angles()
        .2
        .to_degrees()
        .rem_euclid(360.0)
}
