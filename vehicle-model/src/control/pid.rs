//! The paper's basic building block: a PID with feedforward, integral clamp and output clamp.

use super::gains::PidGains;

/// A scalar PID: `u = u_ff + kp·e + ki·∫e + kd·ė`, the integral term and the output clamped.
///
/// The derivative is the error's rate when the caller has it (derivative on measurement: for a setpoint
/// `r` and a measured state `x` with measured rate `ẋ`, pass `ṙ − ẋ`), otherwise the finite difference of
/// the error between calls. Anti-windup: the integrator takes in the error clamped to
/// `±integral_error_limit`, its term is clamped to `±integral_limit`, and it does not grow further in a
/// direction in which the output is already saturated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    gains: PidGains,
    /// The integral term `ki·∫e` in output units.
    integral: f64,
    previous_error: Option<f64>,
}

impl Pid {
    /// A PID with these gains, integrator empty.
    pub fn new(gains: &PidGains) -> Self {
        Self {
            gains: *gains,
            integral: 0.0,
            previous_error: None,
        }
    }

    /// The integral term `ki·∫e` in output units (what the integrator has learned, e.g. a trim).
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// One update: `error` now, `error_rate` when measured (else the finite difference of the error),
    /// `feedforward` added before the output clamp, `dt_s` since the last call.
    pub fn update(
        &mut self,
        error: f64,
        error_rate: Option<f64>,
        feedforward: f64,
        dt_s: f64,
    ) -> f64 {
        let g = &self.gains;
        let rate = match (error_rate, self.previous_error) {
            (Some(rate), _) => rate,
            (None, Some(previous)) if dt_s > 0.0 => (error - previous) / dt_s,
            (None, _) => 0.0,
        };
        self.previous_error = Some(error).filter(|e| e.is_finite());
        let unclamped_without_i = feedforward + g.kp * error + g.kd * rate;
        let step = g.ki * error.clamp(-g.integral_error_limit, g.integral_error_limit) * dt_s;
        let candidate = (self.integral + step).clamp(-g.integral_limit, g.integral_limit);
        let saturated_high = unclamped_without_i + candidate > g.output_limit;
        let saturated_low = unclamped_without_i + candidate < -g.output_limit;
        // Conditional integration: never wind further into a saturated output, never take in a non-finite value.
        if step.is_finite() && !(saturated_high && step > 0.0 || saturated_low && step < 0.0) {
            self.integral = candidate;
        }
        (unclamped_without_i + self.integral).clamp(-g.output_limit, g.output_limit)
    }

    /// New gains in flight: the integral term is kept (within the new integral limit), so a retune does not
    /// drop what the integrator has learned.
    pub fn set_gains(&mut self, gains: &PidGains) {
        self.gains = *gains;
        self.integral = self
            .integral
            .clamp(-gains.integral_limit, gains.integral_limit);
    }

    /// Empties the integrator and forgets the previous error.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.previous_error = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gains() -> PidGains {
        PidGains {
            kp: 2.0,
            ki: 1.0,
            kd: 0.5,
            integral_error_limit: 0.5,
            integral_limit: 0.3,
            output_limit: 1.0,
        }
    }

    #[test]
    fn new_gains_keep_the_integral_within_the_new_limit() {
        let mut pid = Pid::new(&gains());
        for _ in 0..100 {
            pid.update(0.1, Some(0.0), 0.0, 0.1);
        }
        assert!((pid.integral() - 0.3).abs() < 1e-12, "at its limit");
        pid.set_gains(&PidGains { kp: 3.0, ..gains() });
        assert!(
            (pid.integral() - 0.3).abs() < 1e-12,
            "a retune keeps what was learned"
        );
        pid.set_gains(&PidGains {
            integral_limit: 0.1,
            ..gains()
        });
        assert!((pid.integral() - 0.1).abs() < 1e-12, "within the new limit");
        // The new proportional gain acts at once: 3·0.0 + integral.
        let u = pid.update(0.0, Some(0.0), 0.0, 0.1);
        assert!((u - 0.1).abs() < 1e-12);
    }

    #[test]
    fn terms_add_up_with_measured_rate() {
        let mut pid = Pid::new(&gains());
        let u = pid.update(0.1, Some(-0.2), 0.05, 0.1);
        // 0.05 + 2·0.1 + 0.5·(−0.2) + 1·0.1·0.1
        assert!((u - (0.05 + 0.2 - 0.1 + 0.01)).abs() < 1e-12);
        assert!((pid.integral() - 0.01).abs() < 1e-12);
    }

    #[test]
    fn derivative_from_error_difference_without_rate() {
        let mut pid = Pid::new(&PidGains { ki: 0.0, ..gains() });
        assert!((pid.update(0.1, None, 0.0, 0.1) - 0.2).abs() < 1e-12);
        // ė = (0.2 − 0.1)/0.1 = 1 → 2·0.2 + 0.5·1
        assert!((pid.update(0.2, None, 0.0, 0.1) - 0.9).abs() < 1e-12);
    }

    #[test]
    fn integral_and_output_are_clamped_and_do_not_wind_up() {
        let mut pid = Pid::new(&gains());
        for _ in 0..1000 {
            let u = pid.update(1.0, Some(0.0), 0.0, 0.1);
            assert!(u <= 1.0);
        }
        // Output saturated by kp·e alone: the integrator stayed empty.
        assert_eq!(pid.integral(), 0.0);
        let mut pid = Pid::new(&gains());
        for _ in 0..1000 {
            pid.update(0.2, Some(0.0), 0.0, 0.1);
        }
        assert!((pid.integral() - 0.3).abs() < 1e-12);
        // Unwinding is always allowed.
        pid.update(-0.2, Some(0.0), 0.0, 0.1);
        assert!(pid.integral() < 0.3);
        pid.reset();
        assert_eq!(pid.integral(), 0.0);
        // Large errors are integrated as the error limit.
        let mut pid = Pid::new(&PidGains {
            output_limit: 100.0,
            ..gains()
        });
        pid.update(10.0, Some(0.0), 0.0, 0.1);
        assert!((pid.integral() - 0.05).abs() < 1e-12);
    }
}
