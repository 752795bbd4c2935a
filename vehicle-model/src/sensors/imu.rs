//! IMU: specific force and angular rate with white noise, bias random walk, turn-on bias and vibration.

use std::f64::consts::TAU;

use nalgebra::Vector3;

use super::ImuSample;
use super::config::ImuConfig;
use super::noise::{Noise, Stream};
use crate::state::{ROTOR_COUNT, Truth};

/// The IMU model, sampled every tick of the suite.
#[derive(Debug, Clone)]
pub(super) struct Imu {
    config: ImuConfig,
    tick_s: f64,
    noise: Noise,
    gyro_sigma_rad_s: f64,
    accel_sigma_m_s2: f64,
    gyro_bias_rad_s: Vector3<f64>,
    accel_bias_m_s2: Vector3<f64>,
    vibration_phase_rad: f64,
}

impl Imu {
    pub(super) fn new(config: &ImuConfig, rate_hz: f64, seed: u64) -> Self {
        let mut noise = Noise::new(seed, Stream::Imu);
        let gyro_bias_rad_s = noise.gaussian3(config.gyro_turn_on_bias_sigma_rad_s);
        let accel_bias_m_s2 = noise.gaussian3(config.accel_turn_on_bias_sigma_m_s2);
        Self {
            config: config.clone(),
            tick_s: 1.0 / rate_hz,
            noise,
            gyro_sigma_rad_s: config.gyro_noise_density_rad_s_sqrt_hz * rate_hz.sqrt(),
            accel_sigma_m_s2: config.accel_noise_density_m_s2_sqrt_hz * rate_hz.sqrt(),
            gyro_bias_rad_s,
            accel_bias_m_s2,
            vibration_phase_rad: 0.0,
        }
    }

    /// Vibration acceleration at the current phase, then the phase advanced by one tick.
    fn vibration_m_s2(&mut self, rotor_speed_rad_s: &[f64; ROTOR_COUNT]) -> Vector3<f64> {
        let mean_speed_rad_s = rotor_speed_rad_s.iter().sum::<f64>() / ROTOR_COUNT as f64;
        let scale = (mean_speed_rad_s / self.config.vibration_reference_speed_rad_s).powi(2);
        let [ax, ay, az] = self.config.vibration_amplitude_frd_m_s2;
        let (sin, cos) = self.vibration_phase_rad.sin_cos();
        let frequency_hz = self
            .config
            .vibration_frequency_hz
            .unwrap_or(mean_speed_rad_s / TAU);
        self.vibration_phase_rad =
            (self.vibration_phase_rad + TAU * frequency_hz * self.tick_s) % TAU;
        scale * Vector3::new(ax * sin, ay * cos, az * sin)
    }

    pub(super) fn sample(&mut self, truth: &Truth, gravity_m_s2: f64) -> ImuSample {
        let vibration = self.vibration_m_s2(&truth.state.rotor_speed_rad_s);
        let accel = truth.specific_force_frd_m_s2(gravity_m_s2)
            + self.accel_bias_m_s2
            + vibration
            + self.noise.gaussian3(self.accel_sigma_m_s2);
        let gyro = truth.state.rate_frd_rad_s
            + self.gyro_bias_rad_s
            + self.noise.gaussian3(self.gyro_sigma_rad_s);
        let sqrt_tick = self.tick_s.sqrt();
        self.accel_bias_m_s2 += self
            .noise
            .gaussian3(self.config.accel_bias_random_walk_m_s3_sqrt_hz * sqrt_tick);
        self.gyro_bias_rad_s += self
            .noise
            .gaussian3(self.config.gyro_bias_random_walk_rad_s2_sqrt_hz * sqrt_tick);
        ImuSample {
            time_s: truth.time_s,
            accel_frd_m_s2: accel,
            gyro_frd_rad_s: gyro,
        }
    }
}
