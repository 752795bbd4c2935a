//! Height: the 10 Hz ultrasonic (slant range × cos tilt) fused with the vertical acceleration; the
//! barometer takes over while the range is invalid (too low, too high, too tilted), its offset learned
//! while the range was good.

use nalgebra::Vector3;

use super::axis::{AxisFilter, AxisNoise};
use crate::environment::isa_density_kg_m3;
use crate::sensors::{BaroSample, RangeSample};

/// Time constant with which the barometer's offset follows the range-based height, s.
const BARO_OFFSET_TIME_CONSTANT_S: f64 = 5.0;
/// Initial standard deviations: height (landed at the floor), climb rate, accelerometer bias.
const INITIAL_SIGMA: Vector3<f64> = Vector3::new(0.5, 0.5, 0.2);

/// Vertical channel: NED z of the centre of gravity above the floor (negative up) and its rate.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct VerticalFilter {
    filter: AxisFilter,
    noise: AxisNoise,
    gravity_m_s2: f64,
    baro_noise_pa: f64,
    timeout_s: f64,
    /// Pressure altitude minus height above the floor, m.
    baro_offset_m: Option<f64>,
    last_baro_s: Option<f64>,
    last_range_s: Option<f64>,
    last_baro_fused_s: Option<f64>,
}

impl VerticalFilter {
    /// Starts landed (z = 0) at rest.
    pub fn new(noise: AxisNoise, gravity_m_s2: f64, baro_noise_pa: f64, timeout_s: f64) -> Self {
        Self {
            filter: AxisFilter::new(0.0, INITIAL_SIGMA),
            noise,
            gravity_m_s2,
            baro_noise_pa,
            timeout_s,
            baro_offset_m: None,
            last_baro_s: None,
            last_range_s: None,
            last_baro_fused_s: None,
        }
    }

    /// NED z, m.
    pub fn z_m(&self) -> f64 {
        self.filter.position()
    }

    /// NED z rate, m/s.
    pub fn z_rate_m_s(&self) -> f64 {
        self.filter.velocity()
    }

    /// Time of the last valid range fused, s.
    pub fn last_range_s(&self) -> Option<f64> {
        self.last_range_s
    }

    /// Time of the last barometer sample, s.
    pub fn last_baro_s(&self) -> Option<f64> {
        self.last_baro_s
    }

    /// True when a range or (in fallback) a barometer sample was fused within the timeout before `now_s`.
    pub fn height_ok(&self, now_s: f64) -> bool {
        [self.last_range_s, self.last_baro_fused_s]
            .iter()
            .flatten()
            .any(|t| now_s - t <= self.timeout_s)
    }

    /// A valid range within half the timeout: the barometer takes over after that, so that height stays ok.
    fn range_fresh(&self, now_s: f64) -> bool {
        self.last_range_s
            .is_some_and(|t| now_s - t <= 0.5 * self.timeout_s)
    }

    /// Propagates under the NED vertical acceleration (gravity included).
    pub fn predict(&mut self, accel_down_m_s2: f64, dt_s: f64) {
        self.filter.predict(accel_down_m_s2, dt_s, &self.noise);
    }

    /// Fuses a valid range: height = range·cos(tilt), `cos_tilt` from the attitude estimate.
    pub fn on_range(&mut self, range: &RangeSample, cos_tilt: f64) {
        let Some(range_m) = range.range_m.filter(|r| r.is_finite()) else {
            return;
        };
        let z = -range_m * cos_tilt;
        let variance = (range.noise_sigma_m * cos_tilt).powi(2).max(1e-8);
        if self.range_fresh(range.time_s) || self.last_baro_fused_s.is_some() {
            self.filter.update_position(z, variance);
        } else {
            self.filter.reset_position(z, variance);
        }
        self.last_range_s = Some(range.time_s);
    }

    /// Learns the barometer's offset while the range is good; fuses the barometer when it is not.
    pub fn on_baro(&mut self, baro: &BaroSample) {
        if !baro.pressure_alt_m.is_finite() {
            return;
        }
        let interval = self.last_baro_s.map_or(0.0, |t| (baro.time_s - t).max(0.0));
        self.last_baro_s = Some(baro.time_s);
        let height = -self.filter.position();
        let offset = baro.pressure_alt_m - height;
        if self.range_fresh(baro.time_s) {
            let alpha = (interval / BARO_OFFSET_TIME_CONSTANT_S).min(1.0);
            self.baro_offset_m = Some(
                self.baro_offset_m
                    .map_or(offset, |o| o + alpha * (offset - o)),
            );
            return;
        }
        let reference = *self.baro_offset_m.get_or_insert(offset);
        let sigma_m =
            self.baro_noise_pa / (isa_density_kg_m3(baro.pressure_alt_m) * self.gravity_m_s2);
        self.filter
            .update_position(-(baro.pressure_alt_m - reference), sigma_m * sigma_m);
        self.last_baro_fused_s = Some(baro.time_s);
    }
}
