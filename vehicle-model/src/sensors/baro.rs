//! Barometer: ISA static pressure at home altitude − z, plus white noise; temperature from the ISA.

use super::BaroSample;
use super::config::BaroConfig;
use super::noise::{Noise, Stream};
use crate::environment::{Environment, isa_altitude_m, isa_pressure_pa, isa_temperature_k};
use crate::state::Truth;

/// Kelvin at 0 °C.
const ZERO_CELSIUS_K: f64 = 273.15;

/// The barometer model.
#[derive(Debug, Clone)]
pub(super) struct Baro {
    noise_sigma_pa: f64,
    noise: Noise,
}

impl Baro {
    pub(super) fn new(config: &BaroConfig, seed: u64) -> Self {
        Self {
            noise_sigma_pa: config.noise_sigma_pa,
            noise: Noise::new(seed, Stream::Baro),
        }
    }

    pub(super) fn sample(&mut self, truth: &Truth, environment: &Environment) -> BaroSample {
        let alt_msl_m = environment.home.alt_msl_m - truth.state.pos_ned_m.z;
        // Noise never makes an absolute pressure negative (it matters only in the near-vacuum far up).
        let pressure_pa =
            (isa_pressure_pa(alt_msl_m) + self.noise.gaussian(self.noise_sigma_pa)).max(0.0);
        BaroSample {
            time_s: truth.time_s,
            pressure_hpa: pressure_pa / 100.0,
            pressure_alt_m: isa_altitude_m(pressure_pa),
            temperature_degc: isa_temperature_k(alt_msl_m) - ZERO_CELSIUS_K,
        }
    }
}
