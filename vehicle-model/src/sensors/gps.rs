//! Optional GPS: home plus the NED offset on a flat Earth, with white noise on position and velocity.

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
}

impl Gps {
    pub(super) fn new(config: &GpsConfig, seed: u64) -> Self {
        Self {
            config: config.clone(),
            noise: Noise::new(seed, Stream::Gps),
        }
    }

    pub(super) fn sample(&mut self, truth: &Truth, environment: &Environment) -> GpsSample {
        let home = environment.home;
        let horizontal = self.config.horizontal_noise_sigma_m;
        let north_m = truth.state.pos_ned_m.x + self.noise.gaussian(horizontal);
        let east_m = truth.state.pos_ned_m.y + self.noise.gaussian(horizontal);
        let down_m =
            truth.state.pos_ned_m.z + self.noise.gaussian(self.config.vertical_noise_sigma_m);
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
