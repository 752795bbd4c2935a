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
//! | HOME_POSITION | 242 | 0.5 Hz (once home is known) |

use mavlink::dialects::common::{
    ATTITUDE_DATA, ATTITUDE_TARGET_DATA, AttitudeTargetTypemask, EXTENDED_SYS_STATE_DATA,
    GLOBAL_POSITION_INT_DATA, HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA, MavFrame, MavMessage,
    MavState, MavSysStatusSensor, MavVtolState, POSITION_TARGET_LOCAL_NED_DATA,
    PositionTargetTypemask, SYS_STATUS_DATA,
};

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
    HomePosition,
}

impl Stream {
    const ALL: [Stream; 9] = [
        Stream::Heartbeat,
        Stream::SysStatus,
        Stream::ExtendedSysState,
        Stream::Attitude,
        Stream::AttitudeTarget,
        Stream::LocalPositionNed,
        Stream::PositionTargetLocalNed,
        Stream::GlobalPositionInt,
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
            Stream::HomePosition => 242,
        }
    }

    fn default_hz(self) -> f64 {
        match self {
            Stream::Heartbeat | Stream::SysStatus | Stream::ExtendedSysState => 1.0,
            Stream::Attitude | Stream::AttitudeTarget | Stream::LocalPositionNed => 50.0,
            Stream::PositionTargetLocalNed => 25.0,
            Stream::GlobalPositionInt => 5.0,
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
    /// simulated time; the IMU only while HIL_SENSOR flows), the control loops, and the pre-arm bit. No
    /// battery is simulated: voltage and remaining are reported unknown.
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
        let mut health = control | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL;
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
            voltage_battery: u16::MAX,
            current_battery: -1,
            battery_remaining: -1,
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
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: self.time_boot_ms(),
            x: nav.pos_ned_m.x as f32,
            y: nav.pos_ned_m.y as f32,
            z: nav.pos_ned_m.z as f32,
            vx: nav.vel_ned_m_s.x as f32,
            vy: nav.vel_ned_m_s.y as f32,
            vz: nav.vel_ned_m_s.z as f32,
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
        Some(MavMessage::POSITION_TARGET_LOCAL_NED(
            POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: self.time_boot_ms(),
                x: sp.pos_ned_m.x as f32,
                y: sp.pos_ned_m.y as f32,
                z: sp.pos_ned_m.z as f32,
                vx: sp.vel_ned_m_s.x as f32,
                vy: sp.vel_ned_m_s.y as f32,
                vz: sp.vel_ned_m_s.z as f32,
                afx: sp.acc_ned_m_s2.x as f32,
                afy: sp.acc_ned_m_s2.y as f32,
                afz: sp.acc_ned_m_s2.z as f32,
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
        let yaw_deg = nav
            .att_frd_to_ned
            .euler_angles()
            .2
            .to_degrees()
            .rem_euclid(360.0);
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
