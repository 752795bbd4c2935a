//! The envelope the model is built for: the ranges sim control and the configuration may ask of it. Within
//! them every model stays physical and finite; the simulator refuses values outside them, naming the range.

use std::fmt;

/// A closed range of accepted values, with their unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
    /// Unit of both (`m`, `m/s`, …).
    pub unit: &'static str,
}

impl Range {
    /// The range `min..=max` in `unit`.
    pub const fn new(min: f64, max: f64, unit: &'static str) -> Self {
        Self { min, max, unit }
    }

    /// Whether `value` is a finite number inside the range.
    pub fn contains(&self, value: f64) -> bool {
        value.is_finite() && value >= self.min && value <= self.max
    }
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}..={}", number(self.min), number(self.max))?;
        if self.unit.is_empty() {
            Ok(())
        } else {
            write!(f, " {}", self.unit)
        }
    }
}

/// A value for a message: plain, or in exponent form when it is huge or tiny (`1e300`, not 301 digits;
/// an `f32` as the `f32` it is: `1e30`, not `1.0000000150474662e30`).
pub fn number<T: Copy + Into<f64> + fmt::Display + fmt::LowerExp>(value: T) -> String {
    let magnitude = value.into().abs();
    if magnitude >= 1e6 || (magnitude > 0.0 && magnitude < 1e-4) {
        format!("{value:e}")
    } else {
        format!("{value}")
    }
}

/// Height of the vehicle above home: the ISA layers ([`crate::environment::isa_pressure_pa`]) and the
/// flat-earth GPS conversion hold far beyond it, and no multicopter flies higher.
pub const HEIGHT_ABOVE_HOME_M: Range = Range::new(0.0, 10_000.0, "m");

/// North or east offset from home, of the vehicle or the ground target: the flat-earth GPS conversion
/// stays within centimetres of the ellipsoid over it.
pub const HORIZONTAL_OFFSET_M: Range = Range::new(-10_000.0, 10_000.0, "m");

/// Mean wind along each NED axis: air friction and blade flapping are modelled for flight speeds, and
/// beyond storm force no multicopter flies.
pub const WIND_M_S: Range = Range::new(-50.0, 50.0, "m/s");

/// Gust standard deviation per axis.
pub const GUST_SIGMA_M_S: Range = Range::new(0.0, 20.0, "m/s");

/// Gust correlation time.
pub const GUST_TIME_CONSTANT_S: Range = Range::new(0.01, 3600.0, "s");

/// Speed of the ground target (the paper's UGV).
pub const TARGET_SPEED_M_S: Range = Range::new(0.0, 20.0, "m/s");

/// Radius of the ground target's circle.
pub const TARGET_RADIUS_M: Range = Range::new(0.01, 10_000.0, "m");

/// Direction of the ground target's line, from north towards east.
pub const HEADING_DEG: Range = Range::new(-360.0, 360.0, "deg");

/// Attitude offset a hand holds the vehicle at, per axis.
pub const ATTITUDE_OFFSET_DEG: Range = Range::new(-180.0, 180.0, "deg");

/// How long a hand holds the vehicle (0 = until released).
pub const HOLD_S: Range = Range::new(0.0, 3600.0, "s");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_take_finite_values_inside_and_say_themselves() {
        assert!(WIND_M_S.contains(-50.0) && WIND_M_S.contains(50.0));
        assert!(!WIND_M_S.contains(1e6) && !WIND_M_S.contains(f64::NAN));
        assert!(!TARGET_SPEED_M_S.contains(-1.0));
        assert_eq!(WIND_M_S.to_string(), "-50..=50 m/s");
        assert_eq!(HEIGHT_ABOVE_HOME_M.to_string(), "0..=10000 m");
        assert_eq!(number(1e30), "1e30");
        assert_eq!(number(-2.5), "-2.5");
        assert_eq!(number(f64::NAN), "NaN");
        assert_eq!(number(1e30_f32), "1e30");
    }
}
