//! GPS: home plus the NED offset on a flat Earth. The position error wanders as a receiver's does, a
//! first-order Gauss–Markov process per axis (standard deviation `*_noise_sigma_m`, correlation time
//! `error_time_constant_s`; 0 gives white noise), and the velocity carries white noise.

use nalgebra::Vector3;

use super::GpsSample;
use super::config::GpsConfig;
use super::noise::{Noise, Stream};
use crate::environment::Environment;
use crate::state::Truth;

/// WGS-84 equatorial radius, m (the flat-Earth scale; fine over the bench's few hundred metres).
const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// The GPS model.
#[derive(Debug, Clone)]
pub(super) struct Gps {
    config: GpsConfig,
    noise: Noise,
    /// The position error and the time it was last drawn at; `None` before the first fix.
    error: Option<(f64, Vector3<f64>)>,
}

impl Gps {
    pub(super) fn new(config: &GpsConfig, seed: u64) -> Self {
        Self {
            config: config.clone(),
            noise: Noise::new(seed, Stream::Gps),
            error: None,
        }
    }

    /// The position error at `time_s`, NED, m: drawn from its stationary distribution at the first fix, then
    /// carried forward by the Gauss–Markov process.
    fn position_error_m(&mut self, time_s: f64) -> Vector3<f64> {
        let sigma = Vector3::new(
            self.config.horizontal_noise_sigma_m,
            self.config.horizontal_noise_sigma_m,
            self.config.vertical_noise_sigma_m,
        );
        let tau_s = self.config.error_time_constant_s;
        let mut fresh = || sigma.map(|s| self.noise.gaussian(s));
        let error = match self.error {
            Some((then_s, previous)) if tau_s > 0.0 => {
                let keep = (-(time_s - then_s).max(0.0) / tau_s).exp();
                previous * keep + fresh() * (1.0 - keep * keep).sqrt()
            }
            _ => fresh(),
        };
        self.error = Some((time_s, error));
        error
    }

    pub(super) fn sample(&mut self, truth: &Truth, environment: &Environment) -> GpsSample {
        let home = environment.home;
        let horizontal = self.config.horizontal_noise_sigma_m;
        let [north_m, east_m, down_m]: [f64; 3] =
            (truth.state.pos_ned_m + self.position_error_m(truth.time_s)).into();
        let vel_ned_m_s =
            truth.state.vel_ned_m_s + self.noise.gaussian3(self.config.velocity_noise_sigma_m_s);
        GpsSample {
            time_s: truth.time_s,
            lat_deg: home.lat_deg + (north_m / EARTH_RADIUS_M).to_degrees(),
            lon_deg: home.lon_deg
                + (east_m / (EARTH_RADIUS_M * home.lat_deg.to_radians().cos())).to_degrees(),
            alt_msl_m: home.alt_msl_m - down_m,
            vel_ned_m_s,
            eph_m: horizontal,
            epv_m: self.config.vertical_noise_sigma_m,
            satellites: self.config.satellites,
        }
    }
}
