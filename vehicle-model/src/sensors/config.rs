//! Sensor parameters: the `[sensors]` table of an airframe file, one nested table per sensor.
//!
//! ```toml
//! [sensors.imu]
//! gyro_noise_density_rad_s_sqrt_hz = 1.9e-4
//! vibration_amplitude_frd_m_s2 = [0.3, 0.3, 0.3]
//! [sensors.rangefinder]
//! max_range_m = 4.0
//! [sensors.gps]
//! enabled = false   # the paper's indoor flight
//! ```
//! Every table and every key is optional (missing ones take the defaults below); unknown keys are refused.

use serde::Deserialize;

/// All sensor parameters. Defaults: an ADIS16448-class IMU, the paper's 10 Hz ultrasonic and 25 Hz camera, and
/// a 10 Hz GPS (PX4 needs one to arm; the paper's indoor flight turns it off).
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// `[sensors.imu]`: gyroscope and accelerometer.
    pub imu: ImuConfig,
    /// `[sensors.mag]`: magnetometer.
    pub mag: MagConfig,
    /// `[sensors.baro]`: barometer.
    pub baro: BaroConfig,
    /// `[sensors.rangefinder]`: downward ultrasonic rangefinder.
    pub rangefinder: RangefinderConfig,
    /// `[sensors.camera]`: downward camera watching the ground target's mark.
    pub camera: CameraConfig,
    /// `[sensors.gps]`: GPS receiver (on unless `enabled = false`).
    pub gps: GpsConfig,
}

/// IMU noise model: white noise, bias random walk, turn-on bias, and a rotor-driven vibration.
///
/// The noise densities are the ADIS16448 datasheet's angular and velocity random walks (0.66 °/√h,
/// 0.11 m/s/√h). The bias terms are half the values of the `rotors_simulator`/PX4 Gazebo ADIS16448 preset
/// (which doubles the datasheet as a safety factor). The IMU rate itself is the suite's sampling rate.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuConfig {
    /// Gyro white-noise density, rad/s/√Hz (per-sample σ = density·√rate). Default 1.9e-4.
    pub gyro_noise_density_rad_s_sqrt_hz: f64,
    /// Gyro bias random walk, rad/s²/√Hz (bias step σ = value·√dt). Default 1.94e-5.
    pub gyro_bias_random_walk_rad_s2_sqrt_hz: f64,
    /// Gyro turn-on bias σ per axis, rad/s, drawn once per reset. Default 4.4e-3 (0.25 °/s).
    pub gyro_turn_on_bias_sigma_rad_s: f64,
    /// Accelerometer white-noise density, m/s²/√Hz. Default 1.9e-3.
    pub accel_noise_density_m_s2_sqrt_hz: f64,
    /// Accelerometer bias random walk, m/s³/√Hz. Default 3.0e-3.
    pub accel_bias_random_walk_m_s3_sqrt_hz: f64,
    /// Accelerometer turn-on bias σ per axis, m/s², drawn once per reset. Default 0.098 (10 mg).
    pub accel_turn_on_bias_sigma_m_s2: f64,
    /// Vibration acceleration amplitude per FRD axis at `vibration_reference_speed_rad_s`, m/s².
    /// x and z follow sin φ, y follows cos φ (a rotating imbalance). Default [0.3, 0.3, 0.3].
    pub vibration_amplitude_frd_m_s2: [f64; 3],
    /// Mean rotor speed at which the vibration has its configured amplitude, rad/s; the amplitude scales
    /// with the square of the mean rotor speed (an imbalance force), so rotors at rest do not vibrate.
    /// Default 400 (≈ 64 Hz, the paper's ~60 Hz vibration).
    pub vibration_reference_speed_rad_s: f64,
    /// Fixed vibration frequency, Hz; absent: the rotor frequency, mean rotor speed / 2π. Default absent.
    pub vibration_frequency_hz: Option<f64>,
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            gyro_noise_density_rad_s_sqrt_hz: 1.9e-4,
            gyro_bias_random_walk_rad_s2_sqrt_hz: 1.94e-5,
            gyro_turn_on_bias_sigma_rad_s: 4.4e-3,
            accel_noise_density_m_s2_sqrt_hz: 1.9e-3,
            accel_bias_random_walk_m_s3_sqrt_hz: 3.0e-3,
            accel_turn_on_bias_sigma_m_s2: 0.098,
            vibration_amplitude_frd_m_s2: [0.3, 0.3, 0.3],
            vibration_reference_speed_rad_s: 400.0,
            vibration_frequency_hz: None,
        }
    }
}

/// Magnetometer: the Earth's field at home rotated into the body, plus white noise.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MagConfig {
    /// Sample rate, Hz. Default 100.
    pub rate_hz: f64,
    /// White noise σ per axis and sample, gauss. Default 0.004 (PX4 Gazebo's 0.4 mG/√Hz at 100 Hz).
    pub noise_sigma_gauss: f64,
}

impl Default for MagConfig {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            noise_sigma_gauss: 0.004,
        }
    }
}

/// Barometer: ISA static pressure at the vehicle's altitude, plus white noise.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaroConfig {
    /// Sample rate, Hz. Default 50.
    pub rate_hz: f64,
    /// White noise σ of the pressure, Pa. Default 2 (≈ 17 cm of altitude).
    pub noise_sigma_pa: f64,
}

impl Default for BaroConfig {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            noise_sigma_pa: 2.0,
        }
    }
}

/// Downward ultrasonic rangefinder: slant range along body +z to the floor.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RangefinderConfig {
    /// Sample rate, Hz. Default 10 (the paper's ultrasonic).
    pub rate_hz: f64,
    /// Half-angle of the beam cone, degrees: tilted further than this, the echo is lost. Default 15.
    pub cone_half_angle_deg: f64,
    /// Minimum range, m. Default 0.02.
    pub min_range_m: f64,
    /// Maximum range, m. Default 4.
    pub max_range_m: f64,
    /// White noise σ, m. Default 0.01.
    pub noise_sigma_m: f64,
}

impl Default for RangefinderConfig {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            cone_half_angle_deg: 15.0,
            min_range_m: 0.02,
            max_range_m: 4.0,
            noise_sigma_m: 0.01,
        }
    }
}

/// Downward pinhole camera at the centre of gravity. Its frame is the body frame: image x (columns)
/// along body forward, image y (rows) along body right, optical axis along body down (+z).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Frame rate, Hz. Default 25 (the paper's camera).
    pub rate_hz: f64,
    /// Image width (columns, along image x = body right), pixels. Default 240.
    pub width_px: u32,
    /// Image height (rows, along image y = body aft), pixels. Default 320 (a 320×240 sensor mounted with its
    /// long side along the body's length).
    pub height_px: u32,
    /// Full field of view across the width (body right), degrees. Default 45.
    pub fov_x_deg: f64,
    /// Full field of view across the height (body forward), degrees. Default 60.
    pub fov_y_deg: f64,
    /// Image processing latency: a frame captured at t is delivered at t + latency, s. Default 0.04.
    pub latency_s: f64,
    /// White noise σ of the mark's centroid before quantisation, pixels. Default 0 (quantisation only).
    pub centroid_noise_px: f64,
    /// Diameter of the coloured mark, m (its angular size in LANDING_TARGET). Default 0.2.
    pub mark_diameter_m: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            rate_hz: 25.0,
            width_px: 240,
            height_px: 320,
            fov_x_deg: 45.0,
            fov_y_deg: 60.0,
            latency_s: 0.04,
            centroid_noise_px: 0.0,
            mark_diameter_m: 0.2,
        }
    }
}

/// GPS receiver: on by default, as PX4 needs a horizontal position to arm; the paper's indoor flight has none
/// (`enabled = false`, or hil-server's `--indoor`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GpsConfig {
    /// Whether the suite produces GPS fixes. Default true.
    pub enabled: bool,
    /// Fix rate, Hz. Default 10.
    pub rate_hz: f64,
    /// Horizontal position error σ per axis, m (also reported as eph). Default 0.3.
    pub horizontal_noise_sigma_m: f64,
    /// Vertical position error σ, m (also reported as epv). Default 0.5.
    pub vertical_noise_sigma_m: f64,
    /// Correlation time of the position error (a first-order Gauss–Markov process), s; 0 = white noise.
    /// Default 60.
    pub error_time_constant_s: f64,
    /// Velocity white noise σ per axis, m/s. Default 0.05.
    pub velocity_noise_sigma_m_s: f64,
    /// Satellites reported as visible. Default 10.
    pub satellites: u8,
}

impl Default for GpsConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            rate_hz: 10.0,
            horizontal_noise_sigma_m: 0.3,
            vertical_noise_sigma_m: 0.5,
            error_time_constant_s: 60.0,
            velocity_noise_sigma_m_s: 0.05,
            satellites: 10,
        }
    }
}

/// A sensor parameter out of its domain. Display: `sensors.camera.rate_hz: must be positive, got -1`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct SensorConfigError {
    /// Dotted path of the offending key, e.g. `sensors.camera.rate_hz`.
    pub field: String,
    /// What is wrong with its value.
    pub reason: String,
}

/// Validates the keys of one table, naming the first offending one.
struct Checker {
    table: &'static str,
}

impl Checker {
    fn fail(&self, key: &str, reason: String) -> SensorConfigError {
        SensorConfigError {
            field: format!("sensors.{}.{key}", self.table),
            reason,
        }
    }

    fn finite(&self, key: &str, value: f64) -> Result<(), SensorConfigError> {
        if value.is_finite() {
            Ok(())
        } else {
            Err(self.fail(key, format!("must be a finite number, got {value}")))
        }
    }

    fn positive(&self, key: &str, value: f64) -> Result<(), SensorConfigError> {
        self.finite(key, value)?;
        if value > 0.0 {
            Ok(())
        } else {
            Err(self.fail(key, format!("must be positive, got {value}")))
        }
    }

    fn non_negative(&self, key: &str, value: f64) -> Result<(), SensorConfigError> {
        self.finite(key, value)?;
        if value >= 0.0 {
            Ok(())
        } else {
            Err(self.fail(key, format!("must not be negative, got {value}")))
        }
    }

    fn below(&self, key: &str, value: f64, limit: f64) -> Result<(), SensorConfigError> {
        if value < limit {
            Ok(())
        } else {
            Err(self.fail(key, format!("must be less than {limit}, got {value}")))
        }
    }
}

impl SensorConfig {
    /// Checks every value's domain (rates and ranges positive, noise not negative, angles below their
    /// limits, everything finite). The error names the key, e.g. `sensors.camera.rate_hz`.
    pub fn validate(&self) -> Result<(), SensorConfigError> {
        self.imu.validate()?;
        self.mag.validate()?;
        self.baro.validate()?;
        self.rangefinder.validate()?;
        self.camera.validate()?;
        self.gps.validate()
    }

    /// The same suite with ideal sensors: every random term zeroed (white noise, bias random walks, turn-on
    /// biases, vibration), everything else (rates, ranges, latencies, which sensors are on) kept.
    pub fn without_noise(self) -> SensorConfig {
        self.with_noise_scaled(0.0)
    }

    /// The same suite with every random term (white noise, bias random walks, turn-on biases, vibration)
    /// multiplied by `scale` (≥ 0), everything else kept: a noisier or quieter sensor set of the same kind.
    pub fn with_noise_scaled(self, scale: f64) -> SensorConfig {
        let imu = &self.imu;
        SensorConfig {
            imu: ImuConfig {
                gyro_noise_density_rad_s_sqrt_hz: imu.gyro_noise_density_rad_s_sqrt_hz * scale,
                gyro_bias_random_walk_rad_s2_sqrt_hz: imu.gyro_bias_random_walk_rad_s2_sqrt_hz
                    * scale,
                gyro_turn_on_bias_sigma_rad_s: imu.gyro_turn_on_bias_sigma_rad_s * scale,
                accel_noise_density_m_s2_sqrt_hz: imu.accel_noise_density_m_s2_sqrt_hz * scale,
                accel_bias_random_walk_m_s3_sqrt_hz: imu.accel_bias_random_walk_m_s3_sqrt_hz
                    * scale,
                accel_turn_on_bias_sigma_m_s2: imu.accel_turn_on_bias_sigma_m_s2 * scale,
                vibration_amplitude_frd_m_s2: imu.vibration_amplitude_frd_m_s2.map(|a| a * scale),
                ..self.imu
            },
            mag: MagConfig {
                noise_sigma_gauss: self.mag.noise_sigma_gauss * scale,
                ..self.mag
            },
            baro: BaroConfig {
                noise_sigma_pa: self.baro.noise_sigma_pa * scale,
                ..self.baro
            },
            rangefinder: RangefinderConfig {
                noise_sigma_m: self.rangefinder.noise_sigma_m * scale,
                ..self.rangefinder
            },
            camera: CameraConfig {
                centroid_noise_px: self.camera.centroid_noise_px * scale,
                ..self.camera
            },
            gps: GpsConfig {
                horizontal_noise_sigma_m: self.gps.horizontal_noise_sigma_m * scale,
                vertical_noise_sigma_m: self.gps.vertical_noise_sigma_m * scale,
                velocity_noise_sigma_m_s: self.gps.velocity_noise_sigma_m_s * scale,
                ..self.gps
            },
        }
    }
}

impl ImuConfig {
    fn validate(&self) -> Result<(), SensorConfigError> {
        let c = Checker { table: "imu" };
        c.non_negative(
            "gyro_noise_density_rad_s_sqrt_hz",
            self.gyro_noise_density_rad_s_sqrt_hz,
        )?;
        c.non_negative(
            "gyro_bias_random_walk_rad_s2_sqrt_hz",
            self.gyro_bias_random_walk_rad_s2_sqrt_hz,
        )?;
        c.non_negative(
            "gyro_turn_on_bias_sigma_rad_s",
            self.gyro_turn_on_bias_sigma_rad_s,
        )?;
        c.non_negative(
            "accel_noise_density_m_s2_sqrt_hz",
            self.accel_noise_density_m_s2_sqrt_hz,
        )?;
        c.non_negative(
            "accel_bias_random_walk_m_s3_sqrt_hz",
            self.accel_bias_random_walk_m_s3_sqrt_hz,
        )?;
        c.non_negative(
            "accel_turn_on_bias_sigma_m_s2",
            self.accel_turn_on_bias_sigma_m_s2,
        )?;
        for amplitude in self.vibration_amplitude_frd_m_s2 {
            c.non_negative("vibration_amplitude_frd_m_s2", amplitude)?;
        }
        c.positive(
            "vibration_reference_speed_rad_s",
            self.vibration_reference_speed_rad_s,
        )?;
        if let Some(frequency) = self.vibration_frequency_hz {
            c.positive("vibration_frequency_hz", frequency)?;
        }
        Ok(())
    }
}

impl MagConfig {
    fn validate(&self) -> Result<(), SensorConfigError> {
        let c = Checker { table: "mag" };
        c.positive("rate_hz", self.rate_hz)?;
        c.non_negative("noise_sigma_gauss", self.noise_sigma_gauss)
    }
}

impl BaroConfig {
    fn validate(&self) -> Result<(), SensorConfigError> {
        let c = Checker { table: "baro" };
        c.positive("rate_hz", self.rate_hz)?;
        c.non_negative("noise_sigma_pa", self.noise_sigma_pa)
    }
}

impl RangefinderConfig {
    fn validate(&self) -> Result<(), SensorConfigError> {
        let c = Checker {
            table: "rangefinder",
        };
        c.positive("rate_hz", self.rate_hz)?;
        c.positive("cone_half_angle_deg", self.cone_half_angle_deg)?;
        c.below("cone_half_angle_deg", self.cone_half_angle_deg, 90.0)?;
        c.non_negative("min_range_m", self.min_range_m)?;
        c.positive("max_range_m", self.max_range_m)?;
        c.below("min_range_m", self.min_range_m, self.max_range_m)?;
        c.non_negative("noise_sigma_m", self.noise_sigma_m)
    }
}

impl CameraConfig {
    fn validate(&self) -> Result<(), SensorConfigError> {
        let c = Checker { table: "camera" };
        c.positive("rate_hz", self.rate_hz)?;
        c.positive("width_px", f64::from(self.width_px))?;
        c.positive("height_px", f64::from(self.height_px))?;
        c.positive("fov_x_deg", self.fov_x_deg)?;
        c.below("fov_x_deg", self.fov_x_deg, 180.0)?;
        c.positive("fov_y_deg", self.fov_y_deg)?;
        c.below("fov_y_deg", self.fov_y_deg, 180.0)?;
        c.non_negative("latency_s", self.latency_s)?;
        c.below("latency_s", self.latency_s, 10.0)?;
        c.non_negative("centroid_noise_px", self.centroid_noise_px)?;
        c.positive("mark_diameter_m", self.mark_diameter_m)
    }
}

impl GpsConfig {
    fn validate(&self) -> Result<(), SensorConfigError> {
        let c = Checker { table: "gps" };
        c.positive("rate_hz", self.rate_hz)?;
        c.non_negative("horizontal_noise_sigma_m", self.horizontal_noise_sigma_m)?;
        c.non_negative("vertical_noise_sigma_m", self.vertical_noise_sigma_m)?;
        c.non_negative("error_time_constant_s", self.error_time_constant_s)?;
        c.non_negative("velocity_noise_sigma_m_s", self.velocity_noise_sigma_m_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_match_the_paper() {
        let config = SensorConfig::default();
        config.validate().unwrap();
        assert_eq!(config.imu.gyro_noise_density_rad_s_sqrt_hz, 1.9e-4);
        assert_eq!(config.imu.accel_noise_density_m_s2_sqrt_hz, 1.9e-3);
        assert_eq!(config.rangefinder.rate_hz, 10.0);
        assert_eq!(config.camera.rate_hz, 25.0);
        assert!(config.gps.enabled, "PX4 needs a GPS to arm");
    }

    #[test]
    fn without_noise_zeroes_every_random_term_and_keeps_the_rest() {
        let mut noisy = SensorConfig::default();
        noisy.camera.centroid_noise_px = 0.5;
        let ideal = noisy.clone().without_noise();
        ideal.validate().unwrap();
        let imu = &ideal.imu;
        let random = [
            imu.gyro_noise_density_rad_s_sqrt_hz,
            imu.gyro_bias_random_walk_rad_s2_sqrt_hz,
            imu.gyro_turn_on_bias_sigma_rad_s,
            imu.accel_noise_density_m_s2_sqrt_hz,
            imu.accel_bias_random_walk_m_s3_sqrt_hz,
            imu.accel_turn_on_bias_sigma_m_s2,
            ideal.mag.noise_sigma_gauss,
            ideal.baro.noise_sigma_pa,
            ideal.rangefinder.noise_sigma_m,
            ideal.camera.centroid_noise_px,
            ideal.gps.horizontal_noise_sigma_m,
            ideal.gps.vertical_noise_sigma_m,
            ideal.gps.velocity_noise_sigma_m_s,
        ];
        assert_eq!(random, [0.0; 13]);
        assert_eq!(imu.vibration_amplitude_frd_m_s2, [0.0; 3]);
        // Everything deterministic is kept.
        assert_eq!(ideal.camera.rate_hz, noisy.camera.rate_hz);
        assert_eq!(ideal.camera.latency_s, noisy.camera.latency_s);
        assert_eq!(ideal.rangefinder.max_range_m, noisy.rangefinder.max_range_m);
        assert_eq!(ideal.mag.rate_hz, noisy.mag.rate_hz);
        assert!(ideal.gps.enabled);
        assert_eq!(
            ideal.imu.vibration_reference_speed_rad_s,
            noisy.imu.vibration_reference_speed_rad_s
        );
        assert_eq!(ideal.clone().without_noise(), ideal, "idempotent");
    }

    #[test]
    fn scaled_noise_multiplies_every_random_term_and_keeps_the_rest() {
        let nominal = SensorConfig::default();
        let doubled = nominal.clone().with_noise_scaled(2.0);
        doubled.validate().unwrap();
        assert_eq!(
            doubled.imu.gyro_noise_density_rad_s_sqrt_hz,
            2.0 * nominal.imu.gyro_noise_density_rad_s_sqrt_hz
        );
        assert_eq!(
            doubled.imu.vibration_amplitude_frd_m_s2,
            nominal.imu.vibration_amplitude_frd_m_s2.map(|a| 2.0 * a)
        );
        assert_eq!(
            doubled.baro.noise_sigma_pa,
            2.0 * nominal.baro.noise_sigma_pa
        );
        assert_eq!(
            doubled.gps.horizontal_noise_sigma_m,
            2.0 * nominal.gps.horizontal_noise_sigma_m
        );
        assert_eq!(doubled.camera.latency_s, nominal.camera.latency_s);
        assert_eq!(nominal.clone().with_noise_scaled(1.0), nominal);
    }

    #[test]
    fn empty_and_partial_tables_take_defaults() {
        let empty: SensorConfig = toml::from_str("").unwrap();
        assert_eq!(empty, SensorConfig::default());
        let partial: SensorConfig =
            toml::from_str("[camera]\nlatency_s = 0.1\n[gps]\nenabled = false\n").unwrap();
        assert_eq!(partial.camera.latency_s, 0.1);
        assert_eq!(partial.camera.rate_hz, 25.0);
        assert!(!partial.gps.enabled);
        assert_eq!(partial.gps.rate_hz, GpsConfig::default().rate_hz);
        assert_eq!(partial.imu, ImuConfig::default());
    }

    #[test]
    fn unknown_keys_are_refused() {
        let error = toml::from_str::<SensorConfig>("[camera]\nframe_rate = 30.0\n").unwrap_err();
        assert!(error.to_string().contains("frame_rate"), "{error}");
        let error = toml::from_str::<SensorConfig>("[lidar]\n").unwrap_err();
        assert!(error.to_string().contains("lidar"), "{error}");
    }

    #[test]
    fn validation_names_the_field() {
        let mut config = SensorConfig::default();
        config.camera.rate_hz = -1.0;
        assert_eq!(
            config.validate().unwrap_err().to_string(),
            "sensors.camera.rate_hz: must be positive, got -1"
        );

        let mut config = SensorConfig::default();
        config.imu.accel_noise_density_m_s2_sqrt_hz = f64::NAN;
        let error = config.validate().unwrap_err();
        assert_eq!(error.field, "sensors.imu.accel_noise_density_m_s2_sqrt_hz");

        let mut config = SensorConfig::default();
        config.rangefinder.min_range_m = 5.0;
        assert_eq!(
            config.validate().unwrap_err().field,
            "sensors.rangefinder.min_range_m"
        );

        let mut config = SensorConfig::default();
        config.camera.width_px = 0;
        assert_eq!(
            config.validate().unwrap_err().field,
            "sensors.camera.width_px"
        );
    }
}
