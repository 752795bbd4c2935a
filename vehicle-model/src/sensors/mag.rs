//! Magnetometer: the Earth's field at home, seen in the body frame, plus white noise.

use super::MagSample;
use super::config::MagConfig;
use super::noise::{Noise, Stream};
use crate::environment::Environment;
use crate::state::Truth;

/// The magnetometer model.
#[derive(Debug, Clone)]
pub(super) struct Mag {
    noise_sigma_gauss: f64,
    noise: Noise,
}

impl Mag {
    pub(super) fn new(config: &MagConfig, seed: u64) -> Self {
        Self {
            noise_sigma_gauss: config.noise_sigma_gauss,
            noise: Noise::new(seed, Stream::Mag),
        }
    }

    pub(super) fn sample(&mut self, truth: &Truth, environment: &Environment) -> MagSample {
        let field = truth
            .state
            .att_frd_to_ned
            .inverse_transform_vector(&environment.mag_field_ned_gauss);
        MagSample {
            time_s: truth.time_s,
            field_frd_gauss: field + self.noise.gaussian3(self.noise_sigma_gauss),
        }
    }
}
