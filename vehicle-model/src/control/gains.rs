//! Controller gains and limits, loaded from TOML (`fixtures/gains/default.toml` is [`Gains::default`]).
//!
//! Every layer is a PID on a feedback-linearised double integrator, so the gains are in plain kinematic
//! units: position gains turn metres into m/s², attitude gains turn radians into rad/s². They do not depend
//! on the airframe's mass or inertia (those come from the airframe file), which is what lets one gain set fly
//! different airframes.

use serde::Deserialize;

/// Gains and limits of one PID (see [`super::Pid`]).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// Proportional gain (output per unit error).
    pub kp: f64,
    /// Integral gain (output per unit error·s).
    pub ki: f64,
    /// Derivative gain (output per unit error rate).
    pub kd: f64,
    /// Largest |error| the integrator takes in, error units: a larger error is integrated as this much, so a
    /// big step does not wind the integrator up while a steady disturbance is still learned.
    pub integral_error_limit: f64,
    /// Largest magnitude of the integral term, output units.
    pub integral_limit: f64,
    /// Largest magnitude of the output, output units.
    pub output_limit: f64,
}

/// Position layer: a_d = acc_ref + PID(p_ref − p, v_ref − v), then f = m·(a_d − g·e_z).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PositionGains {
    /// North and east PID, m → m/s².
    pub horizontal: PidGains,
    /// Down PID, m → m/s².
    pub vertical: PidGains,
    /// Largest tilt of the thrust vector from vertical, degrees.
    pub max_tilt_deg: f64,
    /// Smallest collective thrust, as a fraction of the weight m·g (keeps the vehicle controllable).
    pub min_thrust_fraction: f64,
    /// Largest collective thrust, as a fraction of the rotors' maximum (leaves headroom for attitude).
    pub max_thrust_fraction: f64,
}

/// Attitude layer: α_d = ω̇_ref + PID(attitude error, rate error), then τ = I·α_d + ω×(I·ω) + ω×h_r − M̂_flap.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttitudeGains {
    /// Roll and pitch PID, rad → rad/s² (the derivative acts on the body-rate error).
    pub roll_pitch: PidGains,
    /// Yaw PID, rad → rad/s².
    pub yaw: PidGains,
    /// Largest yaw error the yaw PID sees, degrees (a large heading change becomes a gentle turn).
    pub max_yaw_error_deg: f64,
    /// Cancel the estimated blade-flapping moment (the paper's M̂_flap).
    pub flapping_compensation: bool,
}

/// Actuator layer: mixer inversion, then u = (T·ω̇_d + ω_d)/K.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorGains {
    /// Fraction of the motor lag T that is compensated (0 = none, 1 = the paper's full inversion).
    pub lag_compensation: f64,
    /// Time constant of the filter on the desired rotor speed's derivative ω̇_d, s (limits noise gain).
    pub derivative_filter_s: f64,
}

/// All controller gains and limits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Position layer.
    pub position: PositionGains,
    /// Attitude layer.
    pub attitude: AttitudeGains,
    /// Actuator layer.
    pub actuator: ActuatorGains,
}

impl Default for Gains {
    /// The tuned set, identical to `fixtures/gains/default.toml`.
    fn default() -> Self {
        Self {
            position: PositionGains {
                horizontal: PidGains {
                    kp: 6.0,
                    ki: 2.0,
                    kd: 4.0,
                    integral_error_limit: 0.05,
                    integral_limit: 2.0,
                    output_limit: 6.0,
                },
                vertical: PidGains {
                    kp: 14.0,
                    ki: 9.0,
                    kd: 6.0,
                    integral_error_limit: 0.1,
                    integral_limit: 3.0,
                    output_limit: 6.0,
                },
                max_tilt_deg: 30.0,
                min_thrust_fraction: 0.2,
                max_thrust_fraction: 0.9,
            },
            attitude: AttitudeGains {
                roll_pitch: PidGains {
                    kp: 400.0,
                    ki: 150.0,
                    kd: 32.0,
                    integral_error_limit: 0.035,
                    integral_limit: 10.0,
                    output_limit: 200.0,
                },
                yaw: PidGains {
                    kp: 30.0,
                    ki: 5.0,
                    kd: 10.0,
                    integral_error_limit: 0.02,
                    integral_limit: 2.0,
                    output_limit: 20.0,
                },
                max_yaw_error_deg: 30.0,
                flapping_compensation: true,
            },
            actuator: ActuatorGains {
                lag_compensation: 1.0,
                derivative_filter_s: 0.008,
            },
        }
    }
}

/// A gain file that could not be used; the message names the file and the field.
#[derive(Debug, thiserror::Error)]
pub enum GainsError {
    /// Not valid TOML, a missing or unknown key, or a wrong type.
    #[error("{origin}: {message}")]
    Parse {
        /// The file (or other origin) the text came from.
        origin: String,
        /// The parser's message, naming the key.
        message: String,
    },
    /// A value outside its range.
    #[error("{origin}: field `{field}`: {reason}, got {value}")]
    Invalid {
        /// The file (or other origin) the text came from.
        origin: String,
        /// Dotted path of the field.
        field: String,
        /// What the value must be.
        reason: &'static str,
        /// The value found.
        value: f64,
    },
}

impl Gains {
    /// Parses and validates a gain file's text; `origin` (usually the path) names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Gains, GainsError> {
        let gains: Gains = toml::from_str(text).map_err(|e| GainsError::Parse {
            origin: origin.to_owned(),
            message: e.message().to_owned()
                + &e.span()
                    .map(|s| format!(" (at byte {})", s.start))
                    .unwrap_or_default(),
        })?;
        gains.validate(origin)?;
        Ok(gains)
    }

    /// Checks every value's range; `origin` names the source in the error.
    pub fn validate(&self, origin: &str) -> Result<(), GainsError> {
        let invalid = |field: &str, reason: &'static str, value: f64| GainsError::Invalid {
            origin: origin.to_owned(),
            field: field.to_owned(),
            reason,
            value,
        };
        let pids = [
            ("position.horizontal", &self.position.horizontal),
            ("position.vertical", &self.position.vertical),
            ("attitude.roll_pitch", &self.attitude.roll_pitch),
            ("attitude.yaw", &self.attitude.yaw),
        ];
        for (name, pid) in pids {
            for (key, value) in [
                ("kp", pid.kp),
                ("ki", pid.ki),
                ("kd", pid.kd),
                ("integral_error_limit", pid.integral_error_limit),
                ("integral_limit", pid.integral_limit),
            ] {
                if !(value.is_finite() && value >= 0.0) {
                    return Err(invalid(
                        &format!("{name}.{key}"),
                        "must be finite and ≥ 0",
                        value,
                    ));
                }
            }
            if !(pid.output_limit.is_finite() && pid.output_limit > 0.0) {
                let field = format!("{name}.output_limit");
                return Err(invalid(&field, "must be finite and > 0", pid.output_limit));
            }
        }
        let ranges = [
            (
                "position.max_tilt_deg",
                self.position.max_tilt_deg,
                (1.0, 80.0),
                "must be within [1, 80]",
            ),
            (
                "position.min_thrust_fraction",
                self.position.min_thrust_fraction,
                (0.0, 1.0),
                "must be within [0, 1]",
            ),
            (
                "position.max_thrust_fraction",
                self.position.max_thrust_fraction,
                (0.1, 1.0),
                "must be within [0.1, 1]",
            ),
            (
                "attitude.max_yaw_error_deg",
                self.attitude.max_yaw_error_deg,
                (1.0, 180.0),
                "must be within [1, 180]",
            ),
            (
                "actuator.lag_compensation",
                self.actuator.lag_compensation,
                (0.0, 1.0),
                "must be within [0, 1]",
            ),
            (
                "actuator.derivative_filter_s",
                self.actuator.derivative_filter_s,
                (1e-4, 1.0),
                "must be within [0.0001, 1]",
            ),
        ];
        for (field, value, (low, high), reason) in ranges {
            if !(low..=high).contains(&value) {
                return Err(invalid(field, reason, value));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEFAULT_TOML: &str = include_str!("../../../fixtures/gains/default.toml");

    #[test]
    fn default_file_equals_default() {
        let parsed = Gains::from_toml_str(DEFAULT_TOML, "fixtures/gains/default.toml").unwrap();
        assert_eq!(parsed, Gains::default());
    }

    #[test]
    fn errors_name_file_and_field() {
        let text = DEFAULT_TOML.replacen("kp = 6.0", "kp = -6.0", 1);
        let err = Gains::from_toml_str(&text, "g.toml")
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "g.toml: field `position.horizontal.kp`: must be finite and ≥ 0, got -6"
        );

        let text = DEFAULT_TOML.replacen("max_tilt_deg = 30.0", "max_tilt_deg = 95.0", 1);
        let err = Gains::from_toml_str(&text, "g.toml")
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "g.toml: field `position.max_tilt_deg`: must be within [1, 80], got 95"
        );

        let text = DEFAULT_TOML.replacen("[actuator]", "[actuator]\nbogus = 1.0", 1);
        let err = Gains::from_toml_str(&text, "g.toml")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("g.toml: unknown field `bogus`"), "{err}");
    }
}
