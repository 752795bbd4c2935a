//! Sensor models: what the firmware gets to see of the truth, seeded and bit-reproducible.
//!
//! The sample types below are the contract with `protocol` (which maps them to MAVLink) and with the
//! firmware's estimators (which consume them). Times are simulated seconds since reset.
//!
//! Layout:
//! - [`SensorConfig`] (`config`): noise, rates and geometry of every sensor, the `[sensors]` table of an
//!   airframe file, with ADIS16448-class defaults.
//! - [`SensorSuite`] (`suite`): all sensors together, sampled once per IMU period on the truth.
//! - `imu`, `mag`, `baro`, `rangefinder`, `camera`, `gps`: one model each; `noise`: the seeded streams.
//!
//! Every sensor draws from its own PCG stream derived from the suite's seed, so a sensor's readings depend
//! only on the seed, its own configuration and the truth — not on which other sensors are enabled.

use nalgebra::Vector3;

mod baro;
mod camera;
mod config;
mod gps;
mod imu;
mod mag;
mod noise;
mod rangefinder;
mod suite;
#[cfg(test)]
mod testing;

pub use camera::{body_ray, image_tangents};
pub use config::{
    BaroConfig, CameraConfig, GpsConfig, ImuConfig, MagConfig, RangefinderConfig, SensorConfig,
    SensorConfigError,
};
pub use suite::SensorSuite;

/// One IMU reading: specific force and angular rate in body FRD.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Sample time, s.
    pub time_s: f64,
    /// Specific force, FRD, m/s² (level at rest: (0, 0, −9.81)).
    pub accel_frd_m_s2: Vector3<f64>,
    /// Angular rate, FRD, rad/s.
    pub gyro_frd_rad_s: Vector3<f64>,
}

/// One magnetometer reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagSample {
    /// Sample time, s.
    pub time_s: f64,
    /// Magnetic field in body FRD, gauss.
    pub field_frd_gauss: Vector3<f64>,
}

/// One barometer reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroSample {
    /// Sample time, s.
    pub time_s: f64,
    /// Absolute pressure, hPa.
    pub pressure_hpa: f64,
    /// Altitude from the pressure by the ISA formula, m above mean sea level.
    pub pressure_alt_m: f64,
    /// Air temperature, °C.
    pub temperature_degc: f64,
}

/// One rangefinder (ultrasonic) reading along body down.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeSample {
    /// Sample time, s.
    pub time_s: f64,
    /// Measured slant range, m; `None` when the ground is outside the cone or the range limits.
    pub range_m: Option<f64>,
    /// Sensor minimum range, m.
    pub min_range_m: f64,
    /// Sensor maximum range, m.
    pub max_range_m: f64,
    /// 1-σ noise, m.
    pub noise_sigma_m: f64,
}

/// The downward camera's view of the ground target's coloured mark.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraSample {
    /// Time the image was captured, s (the sample is delivered `latency` later).
    pub capture_time_s: f64,
    /// Time the sample becomes available to the firmware, s.
    pub delivery_time_s: f64,
    /// What the camera saw; `None` when the mark is outside the field of view.
    pub mark: Option<MarkObservation>,
}

/// The mark as seen in one image.
///
/// The camera is mounted as PX4 expects its default IR-LOCK sensor (`LTEST_SENS_ROT` = 2, yaw 90°): image x
/// along body right, image y along body aft, optical axis along body down ([`body_ray`]). What a
/// real camera gives is the image angles and the mark's size; `rel_pos_ned_m` and `distance_m` are the
/// camera model's own reconstruction (true attitude and height), kept for the recording and for tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkObservation {
    /// Angular offset of the mark from the optical axis along image x, rad (LANDING_TARGET's angle_x):
    /// positive when the mark is to the vehicle's right.
    pub angle_x_rad: f64,
    /// Angular offset along image y, rad (LANDING_TARGET's angle_y): positive when the mark is behind.
    pub angle_y_rad: f64,
    /// Angular diameter of the mark, rad (LANDING_TARGET's size_x and size_y).
    pub size_rad: f64,
    /// Distance to the mark along the line of sight, m (the model's reconstruction).
    pub distance_m: f64,
    /// Position of the mark relative to the vehicle, rotated into NED (north, east, down), m (the model's
    /// reconstruction).
    pub rel_pos_ned_m: Vector3<f64>,
    /// Pixel coordinates of the mark's centroid (column along image x, row along image y), after
    /// quantisation to whole pixels; the optical axis is at (width/2, height/2).
    pub pixel: (f64, f64),
}

/// One GPS fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsSample {
    /// Sample time, s.
    pub time_s: f64,
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
    /// Velocity in NED, m/s.
    pub vel_ned_m_s: Vector3<f64>,
    /// Horizontal position accuracy (1 σ), m.
    pub eph_m: f64,
    /// Vertical position accuracy (1 σ), m.
    pub epv_m: f64,
    /// Satellites visible.
    pub satellites: u8,
}

/// Everything the sensor suite produced at one IMU tick: the IMU always, the others when a new sample is due.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFrame {
    /// The IMU sample (every tick).
    pub imu: ImuSample,
    /// A fresh magnetometer sample, if one is due.
    pub mag: Option<MagSample>,
    /// A fresh barometer sample, if one is due.
    pub baro: Option<BaroSample>,
    /// A fresh rangefinder sample, if one is due.
    pub range: Option<RangeSample>,
    /// A camera sample whose delivery time has come, if any.
    pub camera: Option<CameraSample>,
    /// A fresh GPS fix, if GPS is enabled and one is due.
    pub gps: Option<GpsSample>,
}
