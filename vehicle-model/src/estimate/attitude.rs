//! Attitude: a nonlinear complementary filter (Mahony) on SO(3) with gyro-bias estimation.
//!
//! The gyro is integrated; the accelerometer pulls the estimated "up" toward the measured specific force
//! (tilt), the magnetometer's horizontal field pulls the heading toward the magnetic declination (yaw only,
//! about the earth's vertical, so the magnetometer never tilts the estimate). Both corrections feed an
//! integral that is the gyro-bias estimate.

use std::f64::consts::PI;

use nalgebra::{UnitQuaternion, Vector3};

use super::EstimatorConfig;
use crate::sensors::{ImuSample, MagSample};

/// Gain boost during the alignment period just after the first IMU sample.
const ALIGNMENT_BOOST: f64 = 10.0;
/// Time constant of the low-pass on the specific force used for the tilt correction and its gate, s.
const ACCEL_FILTER_S: f64 = 0.05;
/// Largest gap between magnetometer samples taken as one correction interval, s.
const MAX_MAG_INTERVAL_S: f64 = 0.1;

/// The attitude filter's state.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct AttitudeFilter {
    config: EstimatorConfig,
    att_frd_to_ned: UnitQuaternion<f64>,
    gyro_bias_rad_s: Vector3<f64>,
    accel_filtered_ned_m_s2: Vector3<f64>,
    /// Time of the first IMU sample (tilt initialised from its accelerometer).
    start_s: Option<f64>,
    last_imu_s: Option<f64>,
    last_mag_s: Option<f64>,
    /// True once a magnetometer sample has set the heading.
    heading_aligned: bool,
    /// Airborne: the accelerometer's tilt correction uses the airborne gains.
    airborne: bool,
}

impl AttitudeFilter {
    pub fn new(config: &EstimatorConfig) -> Self {
        Self {
            config: config.clone(),
            att_frd_to_ned: UnitQuaternion::identity(),
            gyro_bias_rad_s: Vector3::zeros(),
            accel_filtered_ned_m_s2: Vector3::zeros(),
            start_s: None,
            last_imu_s: None,
            last_mag_s: None,
            heading_aligned: false,
            airborne: false,
        }
    }

    /// Sets the magnetic declination the heading is pulled toward, rad (east of true north).
    pub fn set_declination_rad(&mut self, declination_rad: f64) {
        self.config.mag_declination_rad = declination_rad;
    }

    /// Switches between the resting and the airborne tilt gains.
    pub fn set_airborne(&mut self, airborne: bool) {
        self.airborne = airborne;
    }

    /// Whether the vehicle flies (as last told by [`AttitudeFilter::set_airborne`]).
    pub fn airborne(&self) -> bool {
        self.airborne
    }

    /// Tilt correction and gyro-bias gains in force, rad/s and rad/s² per rad.
    fn tilt_gains(&self) -> (f64, f64) {
        if self.airborne {
            (
                self.config.airborne_tilt_gain_per_s,
                self.config.airborne_gyro_bias_gain_per_s2,
            )
        } else {
            (
                self.config.tilt_gain_per_s,
                self.config.gyro_bias_gain_per_s2,
            )
        }
    }

    /// Estimated attitude, body FRD → NED.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        self.att_frd_to_ned
    }

    /// Estimated gyro bias, FRD, rad/s.
    pub fn gyro_bias_rad_s(&self) -> Vector3<f64> {
        self.gyro_bias_rad_s
    }

    /// True once tilt and heading are initialised.
    pub fn is_aligned(&self) -> bool {
        self.start_s.is_some() && self.heading_aligned
    }

    fn boost(&self, time_s: f64) -> f64 {
        match self.start_s {
            Some(start) if time_s - start < self.config.alignment_time_s => ALIGNMENT_BOOST,
            _ => 1.0,
        }
    }

    /// Integrates the gyro over the time since the previous sample and applies the tilt correction.
    pub fn on_imu(&mut self, imu: &ImuSample) {
        let accel = imu.accel_frd_m_s2;
        let Some(last) = self.last_imu_s.filter(|_| self.start_s.is_some()) else {
            self.initialise_tilt(&accel, imu.time_s);
            return;
        };
        self.last_imu_s = Some(imu.time_s);
        let dt = imu.time_s - last;
        if !(dt > 0.0 && dt <= self.config.max_imu_interval_s) {
            return;
        }
        // The specific force is low-passed in the earth frame: that rejects the rotor vibration (normalising raw
        // samples would rectify it, x and z being correlated, into a tilt bias) without lagging rotations.
        let accel_ned = self.att_frd_to_ned * accel;
        self.accel_filtered_ned_m_s2 +=
            (accel_ned - self.accel_filtered_ned_m_s2) * (dt / (ACCEL_FILTER_S + dt));
        let excess = (self.accel_filtered_ned_m_s2.norm() - self.config.gravity_m_s2).abs();
        let weight = (1.0 - excess / self.config.accel_gate_m_s2).clamp(0.0, 1.0);
        let mut correction = Vector3::zeros();
        // At rest the specific force points up: measured "up" against the estimate's "up" (−z NED).
        if let Some(measured_up) = self.accel_filtered_ned_m_s2.try_normalize(1e-6) {
            let error_ned = measured_up.cross(&-Vector3::z()) * weight;
            let error = self.att_frd_to_ned.inverse_transform_vector(&error_ned);
            let (tilt_gain, bias_gain) = self.tilt_gains();
            correction = error * (tilt_gain * self.boost(imu.time_s));
            self.gyro_bias_rad_s -= error * (bias_gain * dt);
        }
        let rate = imu.gyro_frd_rad_s - self.gyro_bias_rad_s + correction;
        self.att_frd_to_ned *= UnitQuaternion::from_scaled_axis(rate * dt);
        self.att_frd_to_ned.renormalize_fast();
    }

    fn initialise_tilt(&mut self, accel: &Vector3<f64>, time_s: f64) {
        // Specific force at rest is −g along body "down" rotated: (g·sinθ, −g·sinφ·cosθ, −g·cosφ·cosθ).
        let roll = (-accel.y).atan2(-accel.z);
        let pitch = accel
            .x
            .atan2((accel.y * accel.y + accel.z * accel.z).sqrt());
        self.att_frd_to_ned = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
        self.accel_filtered_ned_m_s2 = self.att_frd_to_ned * accel;
        self.start_s = Some(time_s);
        self.last_imu_s = Some(time_s);
        self.heading_aligned = false;
    }

    /// Sets the attitude level, heading kept, and the gyro bias to a measured one (level calibration).
    pub fn level(&mut self, gyro_bias_rad_s: Vector3<f64>) {
        let (_, _, yaw) = self.att_frd_to_ned.euler_angles();
        self.att_frd_to_ned = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        self.gyro_bias_rad_s = gyro_bias_rad_s;
    }

    /// Corrects the heading toward the magnetometer's (the first sample sets it outright).
    pub fn on_mag(&mut self, mag: &MagSample) {
        if self.start_s.is_none() {
            return;
        }
        let interval = self.last_mag_s.map_or(0.0, |last| {
            (mag.time_s - last).clamp(0.0, MAX_MAG_INTERVAL_S)
        });
        self.last_mag_s = Some(mag.time_s);
        let field_ned = self.att_frd_to_ned * mag.field_frd_gauss;
        if field_ned.xy().norm() < 1e-3 {
            return;
        }
        let error = wrap_pi(self.config.mag_declination_rad - field_ned.y.atan2(field_ned.x));
        let turn = if self.heading_aligned {
            let gain = self.config.heading_gain_per_s * self.boost(mag.time_s);
            let down_frd = self.att_frd_to_ned.inverse_transform_vector(&Vector3::z());
            self.gyro_bias_rad_s -=
                down_frd * (self.config.gyro_bias_gain_per_s2 * error * interval);
            gain * error * interval
        } else {
            self.heading_aligned = true;
            error
        };
        // A turn about the earth's vertical: left-multiplied.
        self.att_frd_to_ned =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn) * self.att_frd_to_ned;
    }
}

/// An angle wrapped into (−π, π].
pub(crate) fn wrap_pi(angle_rad: f64) -> f64 {
    let wrapped = (angle_rad + PI).rem_euclid(2.0 * PI) - PI;
    if wrapped <= -PI {
        wrapped + 2.0 * PI
    } else {
        wrapped
    }
}
