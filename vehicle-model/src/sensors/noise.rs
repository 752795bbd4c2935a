//! Seeded random streams and sample scheduling shared by the sensor models.

use nalgebra::Vector3;
use rand::Rng;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

/// Which sensor a stream belongs to: each has its own stream, so enabling one never shifts another.
#[derive(Debug, Clone, Copy)]
pub(super) enum Stream {
    Imu = 1,
    Mag = 2,
    Baro = 3,
    Rangefinder = 4,
    Camera = 5,
    Gps = 6,
}

/// SplitMix64 finaliser: spreads nearby seeds over the whole state space.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A sensor's noise source: a PCG stream whose state and increment both derive from (seed, sensor).
#[derive(Debug, Clone)]
pub(super) struct Noise {
    rng: Pcg64,
}

impl Noise {
    pub(super) fn new(seed: u64, stream: Stream) -> Self {
        let id = stream as u64;
        let high = splitmix64(seed ^ id.wrapping_mul(0xD6E8_FEB8_6659_FD93));
        let low = splitmix64(high ^ seed);
        let state = (u128::from(high) << 64) | u128::from(low);
        Self {
            rng: Pcg64::new(state, u128::from(id)),
        }
    }

    /// One standard-normal draw scaled by `sigma`.
    pub(super) fn gaussian(&mut self, sigma: f64) -> f64 {
        let unit: f64 = self.rng.sample(StandardNormal);
        sigma * unit
    }

    /// Three independent draws scaled by `sigma`.
    pub(super) fn gaussian3(&mut self, sigma: f64) -> Vector3<f64> {
        let x = self.gaussian(sigma);
        let y = self.gaussian(sigma);
        let z = self.gaussian(sigma);
        Vector3::new(x, y, z)
    }
}

/// Decides at which IMU ticks a slower sensor samples: due at anchor + n·period, taken at the first tick
/// at or after that time (within a quarter tick, so float rounding never skips a sample).
#[derive(Debug, Clone)]
pub(super) struct Schedule {
    period_s: f64,
    tolerance_s: f64,
    anchor_s: Option<f64>,
    count: u64,
}

impl Schedule {
    pub(super) fn new(rate_hz: f64, tick_s: f64) -> Self {
        Self {
            period_s: 1.0 / rate_hz,
            tolerance_s: 0.25 * tick_s,
            anchor_s: None,
            count: 0,
        }
    }

    fn next_s(&self, anchor_s: f64) -> f64 {
        anchor_s + self.count as f64 * self.period_s
    }

    /// True when a sample is due at `time_s`; advances to the next due time. The first call is always
    /// due; a clock that jumps backwards, or forwards by more than a period, restarts the schedule there.
    pub(super) fn due(&mut self, time_s: f64) -> bool {
        let Some(anchor_s) = self.anchor_s else {
            self.anchor_s = Some(time_s);
            self.count = 1;
            return true;
        };
        let next_s = self.next_s(anchor_s);
        let restarted = time_s + self.tolerance_s < next_s - self.period_s
            || time_s - self.tolerance_s > next_s + self.period_s;
        if restarted {
            self.anchor_s = None;
            return self.due(time_s);
        }
        if time_s + self.tolerance_s >= next_s {
            self.count += 1;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_per_sensor_and_seed() {
        let first = |seed, stream| Noise::new(seed, stream).gaussian(1.0);
        assert_eq!(first(7, Stream::Imu), first(7, Stream::Imu));
        assert_ne!(first(7, Stream::Imu), first(7, Stream::Mag));
        assert_ne!(first(7, Stream::Imu), first(8, Stream::Imu));
    }

    #[test]
    fn schedule_takes_the_rate_on_average_on_a_coarser_grid() {
        // 100 Hz on a 250 Hz grid: due at 0, 10, 20 … ms, taken at 0, 12, 20, 32, 40 … ms.
        let tick_s = 1.0 / 250.0;
        let mut schedule = Schedule::new(100.0, tick_s);
        let taken: Vec<u64> = (0..250u64)
            .filter(|&k| schedule.due(k as f64 * tick_s))
            .collect();
        assert_eq!(taken.len(), 100);
        assert_eq!(&taken[..5], &[0, 3, 5, 8, 10]);
    }

    #[test]
    fn schedule_restarts_when_the_clock_goes_back() {
        let mut schedule = Schedule::new(10.0, 0.01);
        assert!(schedule.due(5.0));
        assert!(!schedule.due(5.05));
        assert!(schedule.due(0.0));
        assert!(!schedule.due(0.05));
        assert!(schedule.due(0.1));
    }
}
