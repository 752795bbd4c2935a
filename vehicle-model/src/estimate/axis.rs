//! One axis of translation: a 3-state Kalman filter on position, velocity and accelerometer bias, driven by
//! the measured acceleration and corrected by position measurements. The vertical and both horizontal
//! filters are made of it.

use nalgebra::{Matrix3, RowVector3, Vector3};

/// Process noise of an axis filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct AxisNoise {
    /// White acceleration noise density (sensor noise, vibration, unmodelled motion), m/s²/√Hz.
    pub accel_density: f64,
    /// Accelerometer bias random walk, m/s³/√Hz.
    pub bias_walk: f64,
}

/// State x = [position, velocity, accelerometer bias] with covariance P.
///
/// Model: ṗ = v, v̇ = a_measured − b + w_a, ḃ = w_b.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct AxisFilter {
    x: Vector3<f64>,
    p: Matrix3<f64>,
}

impl AxisFilter {
    /// At rest at `position`, with these standard deviations of position, velocity and bias.
    pub fn new(position: f64, sigma: Vector3<f64>) -> Self {
        Self {
            x: Vector3::new(position, 0.0, 0.0),
            p: Matrix3::from_diagonal(&sigma.component_mul(&sigma)),
        }
    }

    /// Position estimate.
    pub fn position(&self) -> f64 {
        self.x[0]
    }

    /// Velocity estimate.
    pub fn velocity(&self) -> f64 {
        self.x[1]
    }

    /// Propagates by `dt_s` under the measured acceleration.
    pub fn predict(&mut self, accel: f64, dt_s: f64, noise: &AxisNoise) {
        let dt = dt_s;
        let dt2 = dt * dt;
        let f = Matrix3::new(1.0, dt, -0.5 * dt2, 0.0, 1.0, -dt, 0.0, 0.0, 1.0);
        let a = accel - self.x[2];
        self.x[0] += self.x[1] * dt + 0.5 * a * dt2;
        self.x[1] += a * dt;
        // Discretised white acceleration (density q) and bias walk.
        let q = noise.accel_density * noise.accel_density;
        let qb = noise.bias_walk * noise.bias_walk;
        let process = Matrix3::new(
            q * dt2 * dt / 3.0,
            q * dt2 / 2.0,
            0.0,
            q * dt2 / 2.0,
            q * dt,
            0.0,
            0.0,
            0.0,
            qb * dt,
        );
        self.p = f * self.p * f.transpose() + process;
    }

    /// Fuses a position measurement with this variance.
    pub fn update_position(&mut self, measured: f64, variance: f64) {
        self.update(0, measured, variance);
    }

    /// Fuses a velocity measurement with this variance (zero, while the vehicle rests on the floor).
    pub fn update_velocity(&mut self, measured: f64, variance: f64) {
        self.update(1, measured, variance);
    }

    /// Fuses a direct measurement of state component `index` (0 position, 1 velocity).
    fn update(&mut self, index: usize, measured: f64, variance: f64) {
        let mut h = RowVector3::zeros();
        h[index] = 1.0;
        let innovation = measured - self.x[index];
        let s = self.p[(index, index)] + variance;
        let k = self.p.column(index) / s;
        self.x += k * innovation;
        // Joseph form keeps P symmetric and positive.
        let i_kh = Matrix3::identity() - k * h;
        self.p = i_kh * self.p * i_kh.transpose() + k * k.transpose() * variance;
    }

    /// Sets the position outright (first fix, or a fix after a long outage), keeping velocity and bias.
    pub fn reset_position(&mut self, position: f64, variance: f64) {
        self.x[0] = position;
        self.p.row_mut(0).fill(0.0);
        self.p.column_mut(0).fill(0.0);
        self.p[(0, 0)] = variance;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learns_an_accelerometer_bias_from_positions() {
        let noise = AxisNoise {
            accel_density: 0.1,
            bias_walk: 0.01,
        };
        let mut filter = AxisFilter::new(0.0, Vector3::new(1.0, 1.0, 0.5));
        // Standing still while the accelerometer reads 0.2 too much; position fixes at 10 Hz.
        for step in 0..2500 {
            filter.predict(0.2, 0.004, &noise);
            if step % 25 == 0 {
                filter.update_position(0.0, 1e-4);
            }
        }
        assert!((filter.x[2] - 0.2).abs() < 0.02, "bias {}", filter.x[2]);
        assert!(filter.velocity().abs() < 0.01 && filter.position().abs() < 0.01);
        assert!(filter.p[(0, 0)] > 0.0 && filter.p[(0, 0)] < 1e-3);
    }
}
