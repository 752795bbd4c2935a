//! The estimators the reference firmware runs on the sensor samples it really gets (never the truth).
//!
//! Layout:
//! - [`attitude`]: complementary filter on SO(3) from gyro, accelerometer and magnetometer, gyro bias
//!   estimated.
//! - [`vertical`]: height above the floor from the ultrasonic (range·cos tilt) fused with the vertical
//!   acceleration in a small Kalman filter; the barometer as fallback while the range is invalid.
//! - [`horizontal`]: position and velocity relative to the camera's mark from the 25 Hz camera fused with the
//!   horizontal acceleration, the camera latency compensated by replaying a short state history.
//! - `axis`: the 3-state (position, velocity, accelerometer bias) Kalman filter both translation channels use.
//!
//! Every update is allocation-free (the replay ring is allocated once, by [`Estimator::new`]).

mod attitude;
mod axis;
mod history;
mod horizontal;
mod vertical;

use nalgebra::{Vector2, Vector3};

use self::attitude::AttitudeFilter;
#[cfg(test)]
pub(crate) use self::attitude::wrap_pi;
use self::axis::AxisNoise;
use self::history::{Pose, PoseHistory};
use self::horizontal::{HorizontalFilter, TIME_TOLERANCE_S};
use self::vertical::VerticalFilter;
use crate::Airframe;
use crate::control::NavState;
use crate::environment::{GeoPoint, STANDARD_GRAVITY_M_S2, geomag};
use crate::sensors::{BaroSample, ImuSample, MagSample, RangeSample, body_ray};

/// Estimator tuning. The sensors' own noise figures come from the airframe's `[sensors]` table and from the
/// samples; these are the filter gains and the process noise.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorConfig {
    /// Gravity, m/s².
    pub gravity_m_s2: f64,
    /// Magnetic declination at home (heading of the horizontal field east of true north), rad.
    pub mag_declination_rad: f64,
    /// Tilt correction gain from the accelerometer, rad/s per rad (the tilt filter's bandwidth).
    pub tilt_gain_per_s: f64,
    /// Heading correction gain from the magnetometer, rad/s per rad.
    pub heading_gain_per_s: f64,
    /// Gyro-bias learning gain, rad/s² per rad of tilt or heading error.
    pub gyro_bias_gain_per_s2: f64,
    /// Tilt correction gain while airborne ([`Estimator::set_airborne`]), rad/s per rad. A multirotor's
    /// accelerometer sees the thrust direction, not "up", whenever it accelerates, so in the air the gyro is
    /// trusted for seconds and the accelerometer only trims slow drift.
    pub airborne_tilt_gain_per_s: f64,
    /// Gyro-bias learning gain while airborne, rad/s² per rad.
    pub airborne_gyro_bias_gain_per_s2: f64,
    /// After the first IMU sample, the tilt and heading gains are ten times higher for this long, s.
    pub alignment_time_s: f64,
    /// The accelerometer's tilt correction fades out as |specific force| departs from g by this much, m/s².
    pub accel_gate_m_s2: f64,
    /// A gap between IMU samples longer than this is not integrated, s.
    pub max_imu_interval_s: f64,
    /// Vertical process noise: white acceleration density (accelerometer noise, vibration), m/s²/√Hz.
    pub vertical_accel_noise_m_s2_sqrt_hz: f64,
    /// Horizontal process noise: white acceleration density (includes the mark's own accelerations), m/s²/√Hz.
    pub horizontal_accel_noise_m_s2_sqrt_hz: f64,
    /// Accelerometer bias random walk assumed by both translation filters, m/s³/√Hz.
    pub accel_bias_walk_m_s3_sqrt_hz: f64,
    /// Smallest standard deviation of a camera position fix (added to the pixel quantisation), m.
    pub camera_noise_floor_m: f64,
    /// Attitude error assumed when a sighting's image angles are projected with the estimated attitude, rad
    /// (its share of a fix's standard deviation grows with the height).
    pub camera_attitude_sigma_rad: f64,
    /// Fuse camera fixes at their capture time by replay (true) or as if they were current (false).
    pub compensate_camera_latency: bool,
    /// Height is not ok when neither a valid range nor (in fallback) a barometer sample came for this long, s.
    pub height_timeout_s: f64,
    /// Position is not ok when no mark was seen for this long, s; the next fix resets the position.
    pub mark_timeout_s: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            gravity_m_s2: STANDARD_GRAVITY_M_S2,
            mag_declination_rad: geomag::declination_rad(&GeoPoint::PX4_DEFAULT_HOME),
            tilt_gain_per_s: 0.5,
            heading_gain_per_s: 0.5,
            gyro_bias_gain_per_s2: 0.05,
            airborne_tilt_gain_per_s: 0.05,
            airborne_gyro_bias_gain_per_s2: 0.0005,
            alignment_time_s: 2.0,
            accel_gate_m_s2: 2.0,
            max_imu_interval_s: 0.1,
            vertical_accel_noise_m_s2_sqrt_hz: 0.1,
            horizontal_accel_noise_m_s2_sqrt_hz: 0.1,
            accel_bias_walk_m_s3_sqrt_hz: 0.01,
            camera_noise_floor_m: 0.003,
            camera_attitude_sigma_rad: 0.003,
            compensate_camera_latency: true,
            height_timeout_s: 0.5,
            mark_timeout_s: 0.5,
        }
    }
}

/// Health of the estimate and the time of the latest sample of each kind (None: none yet), s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorStatus {
    /// Tilt and heading initialised (first IMU and magnetometer samples seen).
    pub attitude_ok: bool,
    /// Height fused from a valid range (or the barometer fallback) within the height timeout.
    pub height_ok: bool,
    /// Position relative to the mark fused within the mark timeout.
    pub position_ok: bool,
    /// Latest IMU sample.
    pub last_imu_s: Option<f64>,
    /// Latest magnetometer sample.
    pub last_mag_s: Option<f64>,
    /// Latest barometer sample.
    pub last_baro_s: Option<f64>,
    /// Latest valid range fused.
    pub last_range_s: Option<f64>,
    /// Capture time of the latest mark observation fused.
    pub last_mark_s: Option<f64>,
}

/// The reference firmware's state estimator: attitude, height above the floor, position relative to the mark.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator {
    config: EstimatorConfig,
    baro_noise_pa: f64,
    /// Camera position-fix σ per metre of height from the pixel quantisation and centroid noise.
    camera_noise_per_m: f64,
    attitude: AttitudeFilter,
    vertical: VerticalFilter,
    horizontal: HorizontalFilter,
    rate_frd_rad_s: Vector3<f64>,
    last_imu_s: Option<f64>,
    last_mag_s: Option<f64>,
    /// Running means of the raw gyro and specific force, and how long they have been averaging, s.
    still_gyro_rad_s: Vector3<f64>,
    still_accel_m_s2: Vector3<f64>,
    still_time_s: f64,
    /// Accelerometer bias from the level calibration, subtracted from every sample, FRD, m/s².
    accel_bias_frd_m_s2: Vector3<f64>,
    /// Recent attitude and height estimates, for camera sightings delivered late.
    poses: PoseHistory,
}

/// Time constant of the running means [`Estimator::calibrate_level`] uses, s.
const STILL_AVERAGE_S: f64 = 1.0;
/// Largest departure of the mean specific force from g for the vehicle to count as resting, m/s².
const STILL_ACCEL_TOLERANCE_M_S2: f64 = 0.5;
/// Largest mean rate for the vehicle to count as resting, rad/s.
const STILL_RATE_TOLERANCE_RAD_S: f64 = 0.05;

impl Estimator {
    /// An estimator for this airframe's sensors (noise figures from its `[sensors]` table).
    pub fn new(airframe: &Airframe, config: &EstimatorConfig) -> Self {
        let camera = &airframe.sensors.camera;
        // Metres per pixel at 1 m: the larger of the two axes' angular pixel sizes.
        let pixel_tan = ((0.5 * camera.fov_x_deg).to_radians().tan()
            / (0.5 * f64::from(camera.width_px)))
        .max((0.5 * camera.fov_y_deg).to_radians().tan() / (0.5 * f64::from(camera.height_px)));
        let camera_noise_px = (1.0 / 12.0 + camera.centroid_noise_px.powi(2)).sqrt();
        let baro_noise_pa = airframe.sensors.baro.noise_sigma_pa;
        Self {
            attitude: AttitudeFilter::new(config),
            vertical: Self::vertical_filter(config, baro_noise_pa),
            horizontal: Self::horizontal_filter(config),
            config: config.clone(),
            baro_noise_pa,
            camera_noise_per_m: pixel_tan * camera_noise_px,
            rate_frd_rad_s: Vector3::zeros(),
            last_imu_s: None,
            last_mag_s: None,
            still_gyro_rad_s: Vector3::zeros(),
            still_accel_m_s2: Vector3::zeros(),
            still_time_s: 0.0,
            accel_bias_frd_m_s2: Vector3::zeros(),
            poses: PoseHistory::default(),
        }
    }

    fn vertical_filter(config: &EstimatorConfig, baro_noise_pa: f64) -> VerticalFilter {
        let noise = AxisNoise {
            accel_density: config.vertical_accel_noise_m_s2_sqrt_hz,
            bias_walk: config.accel_bias_walk_m_s3_sqrt_hz,
        };
        VerticalFilter::new(
            noise,
            config.gravity_m_s2,
            baro_noise_pa,
            config.height_timeout_s,
        )
    }

    fn horizontal_filter(config: &EstimatorConfig) -> HorizontalFilter {
        let noise = AxisNoise {
            accel_density: config.horizontal_accel_noise_m_s2_sqrt_hz,
            bias_walk: config.accel_bias_walk_m_s3_sqrt_hz,
        };
        HorizontalFilter::new(
            noise,
            config.compensate_camera_latency,
            config.mark_timeout_s,
        )
    }

    /// An IMU sample: attitude propagated and corrected, translation filters propagated. Samples with a
    /// non-finite value are ignored (they never poison the state), and so are samples no newer than the
    /// last one (a resent or duplicated HIL_SENSOR adds nothing; a new clock needs [`Estimator::reset`]).
    pub fn on_imu(&mut self, imu: &ImuSample) {
        if !(imu.time_s.is_finite()
            && all_finite(&imu.accel_frd_m_s2)
            && all_finite(&imu.gyro_frd_rad_s))
            || self.last_imu_s.is_some_and(|last| imu.time_s <= last)
        {
            return;
        }
        let previous = self.last_imu_s;
        self.last_imu_s = Some(imu.time_s);
        let dt = previous.map(|t| imu.time_s - t);
        self.average_still(imu, dt);
        let imu = ImuSample {
            accel_frd_m_s2: imu.accel_frd_m_s2 - self.accel_bias_frd_m_s2,
            ..*imu
        };
        self.attitude.on_imu(&imu);
        self.rate_frd_rad_s = imu.gyro_frd_rad_s - self.attitude.gyro_bias_rad_s();
        let Some(dt) = dt.filter(|dt| *dt > 0.0 && *dt <= self.config.max_imu_interval_s) else {
            return;
        };
        let accel_ned =
            self.attitude.attitude() * imu.accel_frd_m_s2 + Vector3::z() * self.config.gravity_m_s2;
        self.vertical.predict(accel_ned.z, dt);
        self.horizontal
            .predict(imu.time_s, accel_ned.xy(), dt, !self.attitude.airborne());
        self.poses.push(Pose {
            time_s: imu.time_s,
            att_frd_to_ned: self.attitude.attitude(),
            z_m: self.vertical.z_m(),
        });
    }

    fn average_still(&mut self, imu: &ImuSample, dt: Option<f64>) {
        match dt.filter(|dt| *dt > 0.0 && *dt <= self.config.max_imu_interval_s) {
            Some(dt) => {
                let alpha = dt / (STILL_AVERAGE_S + dt);
                self.still_gyro_rad_s += (imu.gyro_frd_rad_s - self.still_gyro_rad_s) * alpha;
                self.still_accel_m_s2 += (imu.accel_frd_m_s2 - self.still_accel_m_s2) * alpha;
                self.still_time_s += dt;
            }
            None => {
                self.still_gyro_rad_s = imu.gyro_frd_rad_s;
                self.still_accel_m_s2 = imu.accel_frd_m_s2;
                self.still_time_s = 0.0;
            }
        }
    }

    /// Level calibration (PX4's "level horizon" and gyro calibration at rest), for a vehicle resting level
    /// and still, e.g. landed before arming: the mean gyro (over about the last second) becomes the gyro
    /// bias, the mean specific force's departure from (0, 0, −g) the accelerometer bias, and the attitude
    /// estimate is set level with its heading kept. Refused (false) before three seconds of samples and a
    /// heading, or if the means do not look like rest.
    pub fn calibrate_level(&mut self) -> bool {
        let gravity = Vector3::new(0.0, 0.0, -self.config.gravity_m_s2);
        let resting = self.still_time_s >= 3.0 * STILL_AVERAGE_S
            && (self.still_accel_m_s2.norm() - self.config.gravity_m_s2).abs()
                < STILL_ACCEL_TOLERANCE_M_S2
            && self.still_gyro_rad_s.norm() < STILL_RATE_TOLERANCE_RAD_S;
        let ok = resting && self.attitude.is_aligned();
        if ok {
            self.accel_bias_frd_m_s2 = self.still_accel_m_s2 - gravity;
            self.attitude.level(self.still_gyro_rad_s);
        }
        ok
    }

    /// Every sample of a [`SensorFrame`](crate::sensors::SensorFrame) in turn (IMU, magnetometer, range, barometer, camera mark): for
    /// in-process users of the sensor suite.
    pub fn on_sensor_frame(&mut self, frame: &crate::sensors::SensorFrame) {
        self.on_imu(&frame.imu);
        if let Some(mag) = &frame.mag {
            self.on_mag(mag);
        }
        if let Some(range) = &frame.range {
            self.on_range(range);
        }
        if let Some(baro) = &frame.baro {
            self.on_baro(baro);
        }
        if let Some(camera) = &frame.camera
            && let Some(mark) = &camera.mark
        {
            self.on_mark_angles(camera.capture_time_s, mark.angle_x_rad, mark.angle_y_rad);
        }
    }

    /// Tells the estimator whether the vehicle flies (true) or rests on the floor (false, the default):
    /// airborne, the accelerometer's tilt correction uses the airborne gains; resting, the horizontal
    /// velocity is held at zero (a zero-velocity update, so an unaided position does not drift).
    pub fn set_airborne(&mut self, airborne: bool) {
        self.attitude.set_airborne(airborne);
    }

    /// A magnetometer sample: heading correction (non-finite samples ignored).
    pub fn on_mag(&mut self, mag: &MagSample) {
        if !(mag.time_s.is_finite() && all_finite(&mag.field_frd_gauss)) {
            return;
        }
        self.attitude.on_mag(mag);
        self.last_mag_s = Some(mag.time_s);
    }

    /// A barometer sample: offset learning, or the height while the range is invalid.
    pub fn on_baro(&mut self, baro: &BaroSample) {
        self.vertical.on_baro(baro);
    }

    /// A rangefinder sample: height = range·cos(tilt) when valid.
    pub fn on_range(&mut self, range: &RangeSample) {
        let cos_tilt = self.attitude.attitude().to_rotation_matrix()[(2, 2)];
        self.vertical.on_range(range, cos_tilt);
    }

    /// A camera sighting of the mark captured at `capture_time_s` (delivered later) as its image angles
    /// (LANDING_TARGET without a position: what a camera gives, and the form PX4 takes): the ray through them
    /// ([`body_ray`]) is rotated into NED with the attitude estimated at the capture and scaled to the height
    /// estimated then above the floor, where the mark lies. Ignored without a pose, or with the ray at or
    /// above the horizon.
    pub fn on_mark_angles(&mut self, capture_time_s: f64, angle_x_rad: f64, angle_y_rad: f64) {
        let Some(pose) = self.poses.at(capture_time_s, TIME_TOLERANCE_S) else {
            return;
        };
        let ray_ned = pose.att_frd_to_ned * body_ray([angle_x_rad.tan(), angle_y_rad.tan()]);
        let height_m = -pose.z_m;
        if ray_ned.z > 1e-6 && height_m > 0.0 {
            let rel = ray_ned * (height_m / ray_ned.z);
            let attitude_sigma_m = self.config.camera_attitude_sigma_rad * height_m;
            self.fuse_mark(capture_time_s, &rel, attitude_sigma_m);
        }
    }

    /// A position fix of the mark relative to the vehicle, NED, captured at `capture_time_s`: the vehicle is at
    /// −`rel_pos_ned_m` from the mark. Fused at the capture time when latency compensation is on.
    pub fn on_mark_position(&mut self, capture_time_s: f64, rel_pos_ned_m: &Vector3<f64>) {
        self.fuse_mark(capture_time_s, rel_pos_ned_m, 0.0);
    }

    /// Fuses a fix of the mark with the camera's own σ and `extra_sigma_m` on top.
    fn fuse_mark(&mut self, capture_time_s: f64, rel: &Vector3<f64>, extra_sigma_m: f64) {
        if !(all_finite(rel) && capture_time_s.is_finite()) {
            return;
        }
        let sigma = (self.camera_noise_per_m * rel.z.abs())
            .hypot(self.config.camera_noise_floor_m)
            .hypot(extra_sigma_m);
        self.horizontal
            .on_mark(capture_time_s, Vector2::new(-rel.x, -rel.y), sigma * sigma);
    }

    /// The estimate for the controllers: horizontal position and velocity relative to the mark, NED z above
    /// the floor, attitude, bias-corrected body rate.
    pub fn nav_state(&self) -> NavState {
        let position = self.horizontal.position_m();
        let velocity = self.horizontal.velocity_m_s();
        NavState {
            pos_ned_m: Vector3::new(position.x, position.y, self.vertical.z_m()),
            vel_ned_m_s: Vector3::new(velocity.x, velocity.y, self.vertical.z_rate_m_s()),
            att_frd_to_ned: self.attitude.attitude(),
            rate_frd_rad_s: self.rate_frd_rad_s,
        }
    }

    /// Health flags (judged at the latest IMU time) and the latest sample times.
    pub fn status(&self) -> EstimatorStatus {
        let now = self.last_imu_s.unwrap_or(f64::NEG_INFINITY);
        EstimatorStatus {
            attitude_ok: self.attitude.is_aligned(),
            height_ok: self.vertical.height_ok(now),
            position_ok: self.horizontal.position_ok(now),
            last_imu_s: self.last_imu_s,
            last_mag_s: self.last_mag_s,
            last_baro_s: self.vertical.last_baro_s(),
            last_range_s: self.vertical.last_range_s(),
            last_mark_s: self.horizontal.last_mark_s(),
        }
    }

    /// Sets the magnetic declination at home, rad (as PX4 looks it up from its first GPS fix).
    pub fn set_declination_rad(&mut self, declination_rad: f64) {
        self.config.mag_declination_rad = declination_rad;
        self.attitude.set_declination_rad(declination_rad);
    }

    /// Back to the state [`Estimator::new`] made (nothing known, landed assumed).
    pub fn reset(&mut self) {
        self.attitude = AttitudeFilter::new(&self.config);
        self.vertical = Self::vertical_filter(&self.config, self.baro_noise_pa);
        self.horizontal = Self::horizontal_filter(&self.config);
        self.rate_frd_rad_s = Vector3::zeros();
        self.last_imu_s = None;
        self.last_mag_s = None;
        self.still_time_s = 0.0;
        self.accel_bias_frd_m_s2 = Vector3::zeros();
        self.poses = PoseHistory::default();
    }
}

fn all_finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

#[cfg(test)]
mod tests {
    use nalgebra::{UnitQuaternion, Vector3};

    use super::*;
    use crate::airframe::fixtures;
    use crate::control::harness::{RATE_HZ, Stats};
    use crate::environment::Environment;
    use crate::sensors::{SensorFrame, SensorSuite};
    use crate::target::{GroundTarget, TargetPath};
    use crate::{RigidBodyState, Truth};

    /// Landed and still until this time, s.
    const LANDED_S: f64 = 4.0;
    /// Climb duration to the pattern's height, s.
    const CLIMB_S: f64 = 4.0;
    /// Errors are measured from here on, s.
    const MEASURE_FROM_S: f64 = 12.0;

    /// A smooth 0 → 1 ramp over [start, start + duration] with its first two derivatives.
    fn ramp(t: f64, start: f64, duration: f64) -> (f64, f64, f64) {
        let x = ((t - start) / duration).clamp(0.0, 1.0);
        if x <= 0.0 || x >= 1.0 {
            return (x, 0.0, 0.0);
        }
        let w = std::f64::consts::PI / duration;
        let phase = w * (t - start);
        (
            0.5 * (1.0 - phase.cos()),
            0.5 * w * phase.sin(),
            0.5 * w * w * phase.cos(),
        )
    }

    /// `a·sin(w·t + p)` and its derivatives, faded in by `fade` (value, rate, accel of the fade).
    fn wave(t: f64, a: f64, w: f64, p: f64, fade: (f64, f64, f64)) -> (f64, f64, f64) {
        let (s, c) = (w * t + p).sin_cos();
        let (x, dx, ddx) = (a * s, a * w * c, -a * w * w * s);
        let (f, df, ddf) = fade;
        (f * x, df * x + f * dx, ddf * x + 2.0 * df * dx + f * ddx)
    }

    /// The scripted truth: landed at (0.1, −0.1) facing 30°, climb to `height_m`, then a slow weave of
    /// position (±0.3 m), attitude (±5° roll, ±4° pitch, ±20° yaw) and height (±0.2 m). Rotors at hover speed
    /// once climbing (the IMU vibrates with them).
    fn scripted_truth(t: f64, height_m: f64, hover_speed_rad_s: f64) -> Truth {
        let climb = ramp(t, LANDED_S, CLIMB_S);
        let weave = ramp(t, LANDED_S + CLIMB_S, 2.0);
        let north = wave(t, 0.3, 0.5, 0.0, weave);
        let east = wave(t, 0.25, 0.4, 1.0, weave);
        let height = wave(t, 0.2, 0.3, 0.0, weave);
        let roll = wave(t, 5f64.to_radians(), 1.1, 0.0, weave);
        let pitch = wave(t, 4f64.to_radians(), 0.9, 0.5, weave);
        let yaw = wave(t, 20f64.to_radians(), 0.3, 0.0, weave);
        let (phi, theta, psi) = (roll.0, pitch.0, 30f64.to_radians() + yaw.0);
        let (dphi, dtheta, dpsi) = (roll.1, pitch.1, yaw.1);
        let rate = Vector3::new(
            dphi - dpsi * theta.sin(),
            dtheta * phi.cos() + dpsi * theta.cos() * phi.sin(),
            -dtheta * phi.sin() + dpsi * theta.cos() * phi.cos(),
        );
        let z = -(height_m * climb.0 + height.0);
        let state = RigidBodyState {
            pos_ned_m: Vector3::new(0.1 + north.0, -0.1 + east.0, z),
            vel_ned_m_s: Vector3::new(north.1, east.1, -(height_m * climb.1 + height.1)),
            att_frd_to_ned: UnitQuaternion::from_euler_angles(phi, theta, psi),
            rate_frd_rad_s: rate,
            rotor_speed_rad_s: [if t < LANDED_S { 0.0 } else { hover_speed_rad_s }; 4],
        };
        Truth {
            time_s: t,
            state,
            accel_ned_m_s2: Vector3::new(north.2, east.2, -(height_m * climb.2 + height.2)),
            ang_accel_frd_rad_s2: Vector3::zeros(),
            wind_ned_m_s: Vector3::zeros(),
            on_ground: t < LANDED_S,
        }
    }

    /// A recorded stream: the scripted truth and what the sensor suite made of it, over a parked mark.
    fn record(
        airframe: &Airframe,
        height_m: f64,
        duration_s: f64,
        seed: u64,
    ) -> Vec<(Truth, SensorFrame)> {
        let environment = Environment::default();
        let target = GroundTarget::new(TargetPath::default());
        let mut suite = SensorSuite::new(&airframe.sensors, RATE_HZ, seed);
        let hover = airframe.hover_speed_rad_s(environment.gravity_m_s2);
        (0..(duration_s * RATE_HZ) as usize)
            .map(|i| {
                let truth = scripted_truth(i as f64 / RATE_HZ, height_m, hover);
                (truth, suite.sample(&truth, &environment, &target))
            })
            .collect()
    }

    /// The paper's airframe sensors: 60 Hz vibration.
    fn airframe_with_latency(latency_s: f64) -> Airframe {
        let mut airframe = fixtures::iris_x();
        airframe.sensors.imu.vibration_frequency_hz = Some(60.0);
        airframe.sensors.camera.latency_s = latency_s;
        airframe
    }

    /// Estimate errors over a replayed recording.
    #[derive(Default)]
    struct Errors {
        attitude_deg: Stats,
        height_m: Stats,
        rel_pos_m: Stats,
        rel_vel_m_s: Stats,
    }

    fn replay(
        airframe: &Airframe,
        config: &EstimatorConfig,
        stream: &[(Truth, SensorFrame)],
    ) -> Errors {
        let mut estimator = Estimator::new(airframe, config);
        let mut errors = Errors::default();
        for (truth, frame) in stream {
            estimator.set_airborne(!truth.on_ground);
            estimator.on_sensor_frame(frame);
            if (truth.time_s - (LANDED_S - 0.5)).abs() < 0.5 / RATE_HZ {
                assert!(estimator.calibrate_level(), "calibration refused at rest");
            }
            if truth.time_s < MEASURE_FROM_S {
                continue;
            }
            let nav = estimator.nav_state();
            let state = &truth.state;
            errors.attitude_deg.add(
                nav.att_frd_to_ned
                    .angle_to(&state.att_frd_to_ned)
                    .to_degrees(),
            );
            errors.height_m.add(nav.pos_ned_m.z - state.pos_ned_m.z);
            errors
                .rel_pos_m
                .add((nav.pos_ned_m - state.pos_ned_m).xy().norm());
            errors
                .rel_vel_m_s
                .add((nav.vel_ned_m_s - state.vel_ned_m_s).xy().norm());
        }
        errors
    }

    fn print(name: &str, e: &Errors) {
        println!("{name}:");
        for (row, s, unit) in [
            ("attitude", &e.attitude_deg, "deg"),
            ("height", &e.height_m, "m"),
            ("position rel. mark", &e.rel_pos_m, "m"),
            ("velocity", &e.rel_vel_m_s, "m/s"),
        ] {
            println!(
                "  {row:<20} max {:>8.4} {unit:<3} rms {:>8.4} {unit}",
                s.max(),
                s.rms()
            );
        }
    }

    #[test]
    fn estimate_of_a_recorded_stream_is_accurate_and_latency_compensation_helps() {
        // The shorter the latency, the less replaying it can win against the sightings' own errors (the
        // image angles are projected with the estimated attitude and height).
        for (latency_s, replay_gain) in [(0.04, 0.7), (0.1, 0.5)] {
            let airframe = airframe_with_latency(latency_s);
            let stream = record(&airframe, 1.2, 40.0, 21);
            let on = replay(&airframe, &EstimatorConfig::default(), &stream);
            let off_config = EstimatorConfig {
                compensate_camera_latency: false,
                ..EstimatorConfig::default()
            };
            let off = replay(&airframe, &off_config, &stream);
            print(&format!("camera latency {latency_s} s, compensated"), &on);
            print(
                &format!("camera latency {latency_s} s, not compensated"),
                &off,
            );
            assert!(on.attitude_deg.max() < 1.0, "attitude");
            assert!(on.height_m.max() < 0.03, "height");
            // The sightings' angles are projected with the estimated attitude (≈ 0.3° at worst: 6 mm at
            // 1.2 m) and height (2–3 cm at worst, scaled by the mark's offset over the height).
            assert!(on.rel_pos_m.max() < 0.02, "relative position");
            assert!(on.rel_vel_m_s.max() < 0.05, "velocity");
            assert!(
                on.rel_pos_m.rms() < replay_gain * off.rel_pos_m.rms(),
                "replay beats no replay"
            );
        }
    }

    /// A coordinated turn-free tilt: roll held at 4° while the vehicle accelerates sideways at g·tan 4°, so the
    /// specific force stays along body z (what a multirotor's accelerometer sees). The resting gains pull the
    /// estimate toward level; the airborne gains keep it on the gyro.
    #[test]
    fn airborne_gains_keep_a_sustained_tilt() {
        let airframe = airframe_with_latency(0.04);
        let environment = Environment::default();
        let target = GroundTarget::new(TargetPath::default());
        let hover = airframe.hover_speed_rad_s(environment.gravity_m_s2);
        let roll = 4f64.to_radians();
        let tilt_from_s = 5.0;
        let truth_at = |t: f64| {
            let tilted = t >= tilt_from_s;
            // The roll ramps in over 0.25 s at a constant rate, so the gyro sees the rotation.
            let ramp_s = 0.25;
            let ramping = tilted && t < tilt_from_s + ramp_s;
            let phi = roll * ((t - tilt_from_s) / ramp_s).clamp(0.0, 1.0);
            let accel_east = environment.gravity_m_s2 * phi.tan();
            Truth {
                time_s: t,
                state: RigidBodyState {
                    pos_ned_m: Vector3::new(0.0, 0.0, if tilted { -1.5 } else { 0.0 }),
                    att_frd_to_ned: UnitQuaternion::from_euler_angles(phi, 0.0, 0.0),
                    rate_frd_rad_s: Vector3::new(
                        if ramping { roll / ramp_s } else { 0.0 },
                        0.0,
                        0.0,
                    ),
                    rotor_speed_rad_s: [if tilted { hover } else { 0.0 }; 4],
                    ..RigidBodyState::default()
                },
                accel_ned_m_s2: Vector3::new(0.0, accel_east, 0.0),
                ang_accel_frd_rad_s2: Vector3::zeros(),
                wind_ned_m_s: Vector3::zeros(),
                on_ground: !tilted,
            }
        };
        let roll_error_deg = |airborne: bool| {
            let mut suite = SensorSuite::new(&airframe.sensors, RATE_HZ, 3);
            let mut estimator = Estimator::new(&airframe, &EstimatorConfig::default());
            let mut calibrated = false;
            for i in 0..(7.0 * RATE_HZ) as usize {
                let truth = truth_at(i as f64 / RATE_HZ);
                if truth.time_s >= tilt_from_s - 0.1 && !calibrated {
                    calibrated = estimator.calibrate_level();
                    assert!(calibrated, "level calibration at rest");
                }
                estimator.set_airborne(airborne && !truth.on_ground);
                estimator.on_sensor_frame(&suite.sample(&truth, &environment, &target));
            }
            let (estimated_roll, _, _) = estimator.nav_state().att_frd_to_ned.euler_angles();
            (estimated_roll - roll).abs().to_degrees()
        };
        let (airborne, resting) = (roll_error_deg(true), roll_error_deg(false));
        println!(
            "roll error after 2 s at 4°: airborne gains {airborne:.2}°, resting gains {resting:.2}°"
        );
        assert!(airborne < 0.5, "airborne gains: {airborne:.2}°");
        assert!(
            resting > 2.0 * airborne,
            "resting gains drift more: {resting:.2}°"
        );
    }

    #[test]
    fn resting_on_the_floor_the_unaided_horizontal_velocity_stays_zero() {
        // An uncalibrated gyro bias of 0.01 rad/s leaves the tilt estimate a little off while the filter
        // learns it, so the unaided horizontal channel integrates a spurious acceleration (no camera fix).
        let airframe = fixtures::iris_x();
        let drift_after_40_s = |airborne: bool| {
            let mut estimator = Estimator::new(&airframe, &EstimatorConfig::default());
            estimator.set_airborne(airborne);
            for i in 0..(40.0 * RATE_HZ) as usize {
                estimator.on_imu(&ImuSample {
                    time_s: i as f64 / RATE_HZ,
                    accel_frd_m_s2: Vector3::new(0.0, 0.0, -9.80665),
                    gyro_frd_rad_s: Vector3::new(0.0, 0.01, 0.0),
                });
            }
            let nav = estimator.nav_state();
            (nav.vel_ned_m_s.xy().norm(), nav.pos_ned_m.xy().norm())
        };
        let (resting_m_s, resting_m) = drift_after_40_s(false);
        let (airborne_m_s, _) = drift_after_40_s(true);
        println!(
            "after 40 s: resting {resting_m_s:.4} m/s {resting_m:.3} m, airborne {airborne_m_s:.2} m/s"
        );
        assert!(
            resting_m_s < 0.01 && resting_m < 0.05,
            "{resting_m_s} m/s, {resting_m} m"
        );
        assert!(
            airborne_m_s > 10.0 * resting_m_s,
            "airborne, nothing holds it: {airborne_m_s} m/s"
        );
    }

    #[test]
    fn barometer_takes_over_above_the_rangefinder_and_hands_back() {
        // Pattern at 3.9 m ± 0.2 m: the 4 m ultrasonic drops out on the upper part of each swing.
        let airframe = airframe_with_latency(0.04);
        let stream = record(&airframe, 3.9, 40.0, 22);
        let mut estimator = Estimator::new(&airframe, &EstimatorConfig::default());
        let (mut in_range, mut fallback) = (Stats::default(), Stats::default());
        for (truth, frame) in &stream {
            estimator.on_sensor_frame(frame);
            if truth.time_s < MEASURE_FROM_S {
                continue;
            }
            let status = estimator.status();
            assert!(status.height_ok, "height lost at {} s", truth.time_s);
            let error = estimator.nav_state().pos_ned_m.z - truth.state.pos_ned_m.z;
            let range_fresh = status.last_range_s.is_some_and(|t| truth.time_s - t < 0.15);
            if range_fresh {
                in_range.add(error)
            } else {
                fallback.add(error)
            }
        }
        println!(
            "height with range: max {:.4} rms {:.4} m; on barometer: max {:.4} rms {:.4} m",
            in_range.max(),
            in_range.rms(),
            fallback.max(),
            fallback.rms()
        );
        assert!(fallback.rms() > 0.0, "the range never dropped out");
        assert!(fallback.max() < 0.3 && in_range.max() < 0.05);
    }

    #[test]
    fn status_tracks_the_sensors_and_reset_forgets() {
        let airframe = airframe_with_latency(0.04);
        let stream = record(&airframe, 1.2, 14.0, 23);
        let mut estimator = Estimator::new(&airframe, &EstimatorConfig::default());
        let fresh = estimator.status();
        assert!(!fresh.attitude_ok && !fresh.height_ok && !fresh.position_ok);
        assert_eq!(fresh.last_imu_s, None);
        // Landed: attitude and (barometer) height, no mark in view.
        for (_, frame) in stream.iter().take((2.0 * RATE_HZ) as usize) {
            estimator.on_sensor_frame(frame);
        }
        let landed = estimator.status();
        assert!(
            landed.attitude_ok && landed.height_ok && !landed.position_ok,
            "{landed:?}"
        );
        assert!(landed.last_range_s.is_none() && landed.last_mark_s.is_none());
        // Airborne over the mark: everything.
        for (_, frame) in &stream {
            estimator.on_sensor_frame(frame);
        }
        let flying = estimator.status();
        assert!(
            flying.attitude_ok && flying.height_ok && flying.position_ok,
            "{flying:?}"
        );
        let last_mark = flying.last_mark_s.unwrap();
        assert!(flying.last_imu_s.unwrap() - last_mark < 0.1 + 0.04);
        // The camera goes blind: position is no longer ok after the timeout; IMU-only samples keep coming.
        let (truth, frame) = stream.last().unwrap();
        for i in 1..=200 {
            let mut frame = *frame;
            frame.imu.time_s = truth.time_s + i as f64 / RATE_HZ;
            frame.camera = None;
            frame.mag = None;
            frame.baro = None;
            frame.range = None;
            estimator.on_sensor_frame(&frame);
        }
        let before = estimator.nav_state();
        let mut broken = frame.imu;
        broken.time_s += 1.0;
        broken.gyro_frd_rad_s.x = f64::NAN;
        estimator.on_imu(&broken);
        assert_eq!(
            estimator.nav_state(),
            before,
            "a non-finite sample is ignored"
        );
        let blind = estimator.status();
        assert!(
            !blind.position_ok && !blind.height_ok && blind.attitude_ok,
            "{blind:?}"
        );
        estimator.reset();
        assert_eq!(estimator.status(), fresh);
        assert!(!estimator.calibrate_level(), "calibration needs samples");
    }
}
