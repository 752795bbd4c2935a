//! Downward ultrasonic rangefinder: slant range along body +z to the floor plane z = 0.

use super::RangeSample;
use super::config::RangefinderConfig;
use super::noise::{Noise, Stream};
use crate::state::Truth;

/// The rangefinder model.
#[derive(Debug, Clone)]
pub(super) struct Rangefinder {
    cos_half_angle: f64,
    min_range_m: f64,
    max_range_m: f64,
    noise_sigma_m: f64,
    noise: Noise,
}

impl Rangefinder {
    pub(super) fn new(config: &RangefinderConfig, seed: u64) -> Self {
        Self {
            cos_half_angle: config.cone_half_angle_deg.to_radians().cos(),
            min_range_m: config.min_range_m,
            max_range_m: config.max_range_m,
            noise_sigma_m: config.noise_sigma_m,
            noise: Noise::new(seed, Stream::Rangefinder),
        }
    }

    /// True slant range r = h / cos(tilt), with cos(tilt) = (R·e_z)·e_z; `None` when the tilt exceeds the
    /// cone half-angle or r lies outside [min, max]. Noise is added to valid ranges, kept within the limits.
    fn true_range_m(&self, truth: &Truth) -> Option<f64> {
        let height_m = -truth.state.pos_ned_m.z;
        let cos_tilt = truth.state.att_frd_to_ned.to_rotation_matrix()[(2, 2)];
        if cos_tilt < self.cos_half_angle {
            return None;
        }
        let range_m = height_m / cos_tilt;
        (self.min_range_m..=self.max_range_m)
            .contains(&range_m)
            .then_some(range_m)
    }

    pub(super) fn sample(&mut self, truth: &Truth) -> RangeSample {
        // Draw every time, valid or not, so the stream does not depend on the flight.
        let noise_m = self.noise.gaussian(self.noise_sigma_m);
        let range_m = self
            .true_range_m(truth)
            .map(|range_m| (range_m + noise_m).clamp(self.min_range_m, self.max_range_m));
        RangeSample {
            time_s: truth.time_s,
            range_m,
            min_range_m: self.min_range_m,
            max_range_m: self.max_range_m,
            noise_sigma_m: self.noise_sigma_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::sensors::testing::{attitude_deg, truth_at};

    fn exact() -> Rangefinder {
        let config = RangefinderConfig {
            noise_sigma_m: 0.0,
            ..RangefinderConfig::default()
        };
        Rangefinder::new(&config, 1)
    }

    fn range(
        rangefinder: &mut Rangefinder,
        height_m: f64,
        roll_deg: f64,
        pitch_deg: f64,
    ) -> Option<f64> {
        let truth = truth_at(
            0.0,
            Vector3::new(0.3, -0.2, -height_m),
            attitude_deg(roll_deg, pitch_deg, 40.0),
        );
        rangefinder.sample(&truth).range_m
    }

    #[test]
    fn slant_range_when_tilted() {
        let mut rangefinder = exact();
        assert!((range(&mut rangefinder, 2.0, 0.0, 0.0).unwrap() - 2.0).abs() < 1e-12);
        let r = range(&mut rangefinder, 2.0, 10.0, 0.0).unwrap();
        assert!((r - 2.0 / 10f64.to_radians().cos()).abs() < 1e-12, "{r}");
        // Roll and pitch together: cos(tilt) = cos(roll)·cos(pitch).
        let r = range(&mut rangefinder, 1.5, 8.0, -9.0).unwrap();
        let cos_tilt = 8f64.to_radians().cos() * 9f64.to_radians().cos();
        assert!((r - 1.5 / cos_tilt).abs() < 1e-12, "{r}");
    }

    #[test]
    fn invalid_outside_cone_and_range() {
        let mut rangefinder = exact();
        assert!(range(&mut rangefinder, 2.0, 14.9, 0.0).is_some());
        assert_eq!(range(&mut rangefinder, 2.0, 15.1, 0.0), None);
        assert_eq!(range(&mut rangefinder, 2.0, 0.0, -20.0), None);
        assert_eq!(range(&mut rangefinder, 2.0, 180.0, 0.0), None);
        assert_eq!(range(&mut rangefinder, 4.01, 0.0, 0.0), None);
        assert!(range(&mut rangefinder, 3.99, 0.0, 0.0).is_some());
        // 3.9 m high at 12° the slant range is 3.99 m, at 14° it is 4.02 m: out of range.
        assert!(range(&mut rangefinder, 3.9, 12.0, 0.0).is_some());
        assert_eq!(range(&mut rangefinder, 3.9, 14.0, 0.0), None);
        assert_eq!(range(&mut rangefinder, 0.01, 0.0, 0.0), None);
        assert_eq!(range(&mut rangefinder, 0.0, 0.0, 0.0), None);
    }

    #[test]
    fn noise_stays_within_the_limits() {
        let config = RangefinderConfig {
            noise_sigma_m: 0.05,
            ..RangefinderConfig::default()
        };
        let mut rangefinder = Rangefinder::new(&config, 3);
        for _ in 0..1000 {
            let r = range(&mut rangefinder, 3.99, 0.0, 0.0).unwrap();
            assert!((config.min_range_m..=config.max_range_m).contains(&r));
        }
    }
}
