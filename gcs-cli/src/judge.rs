//! Judging the paper's HIL checks against what the airframe's geometry requires.
//!
//! Nothing here is hard-coded per airframe: the expected change of each motor output follows from the rotor
//! positions and spin directions of the airframe file ([`Geometry::from_airframe`]). Near hover a small change of
//! command `Δu` changes the rotor speed squared in proportion, so the wrench change is `A·Δu` with the unit-free
//! mixer `A` (rows: thrust `1`, roll torque `−y`, pitch torque `x`, yaw torque `±1` by spin). The firmware, seeing
//! the vehicle held away from its setpoint, must ask for the wrench that brings it back:
//!
//! - held rolled/pitched/yawed by `+θ` → torque `−θ` about that axis: the motors move along `A⁻¹·(−e_axis)`.
//!   Each motor is judged on its *axis part*: the observed wrench change `A·Δu` is split into thrust, roll,
//!   pitch and yaw, and the motor's share of the torque about the perturbed axis is kept. The collective part
//!   (tilting also asks for a little more thrust) and cross-axis reactions (a yaw estimate disturbed by the
//!   tilt) are left out; a motor order or spin direction the firmware gets wrong still shows, because the
//!   torque the motors actually produce about that axis then vanishes or has the wrong sign;
//! - held low (high) → more (less) thrust: every motor rises (falls), and so does the thrust setpoint;
//! - held displaced horizontally by `d` → the attitude setpoint tilts to accelerate along `−d` (north → nose up
//!   to fly back south, east → roll left to fly back west, rotated by the heading).
//!
//! A firmware with a motor order swapped or an axis sign flipped therefore fails rows: some motor moves against
//! its expected direction. [`judge`] turns one perturbation and its observation into table rows.

use nalgebra::{Matrix4, Vector4};
use serde::Serialize;
use thiserror::Error;
use vehicle_model::{Airframe, ROTOR_COUNT, airframe::Spin};

/// Smallest motor-command change (normalised 0..1; 0.004 = 4 µs of PWM) that counts as a response.
pub const MIN_MOTOR_CHANGE: f64 = 0.004;
/// Smallest attitude-setpoint change that counts as a response, degrees.
pub const MIN_SETPOINT_CHANGE_DEG: f64 = 0.5;
/// Smallest thrust-setpoint change (ATTITUDE_TARGET.thrust, normalised) that counts as a response.
pub const MIN_THRUST_CHANGE: f64 = 0.005;
/// A signal expected to stay steady may move at most this fraction of the largest expected response.
pub const STEADY_FRACTION: f64 = 0.5;
/// A pattern entry smaller than this fraction of the largest entry is expected to stay steady.
const PATTERN_STEADY_FRACTION: f64 = 0.25;

/// Why an airframe cannot be judged.
#[derive(Debug, Error, PartialEq)]
pub enum GeometryError {
    /// The rotor layout cannot produce independent thrust, roll, pitch and yaw.
    #[error(
        "airframe `{name}`: the rotor layout cannot control thrust, roll, pitch and yaw independently"
    )]
    Singular {
        /// Airframe name.
        name: String,
    },
}

/// A rotation axis of the body (FRD).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// About body x (forward): positive = right side down.
    Roll,
    /// About body y (right): positive = nose up.
    Pitch,
    /// About body z (down): positive = nose right.
    Yaw,
}

impl Axis {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Axis::Roll => "roll",
            Axis::Pitch => "pitch",
            Axis::Yaw => "yaw",
        }
    }

    fn mixer_row(self) -> usize {
        match self {
            Axis::Roll => 1,
            Axis::Pitch => 2,
            Axis::Yaw => 3,
        }
    }
}

/// Expected direction of a signal's change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Must rise by at least the signal's minimum change.
    Up,
    /// Must fall by at least the signal's minimum change.
    Down,
    /// Must stay within [`STEADY_FRACTION`] of the largest expected response.
    Steady,
}

impl Direction {
    fn from_value(value: f64, scale: f64) -> Direction {
        if value.abs() < PATTERN_STEADY_FRACTION * scale {
            Direction::Steady
        } else if value > 0.0 {
            Direction::Up
        } else {
            Direction::Down
        }
    }

    /// Arrow for tables.
    pub fn arrow(self) -> &'static str {
        match self {
            Direction::Up => "up",
            Direction::Down => "down",
            Direction::Steady => "steady",
        }
    }
}

/// One sim-control perturbation of the paper's checks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Perturbation {
    /// Vehicle held with an attitude offset (HOLD_ATTITUDE).
    Attitude {
        /// Axis of the offset.
        axis: Axis,
        /// Offset, degrees (positive = right side down / nose up / nose right).
        offset_deg: f64,
    },
    /// Vehicle held above (positive) or below its hover height (DISPLACE up).
    Altitude {
        /// Displacement up, m.
        up_m: f64,
    },
    /// Vehicle held displaced horizontally (DISPLACE north/east).
    Position {
        /// Displacement north, m.
        north_m: f64,
        /// Displacement east, m.
        east_m: f64,
    },
}

impl Perturbation {
    /// Short human-readable description, e.g. `pitch +10° (nose up)`.
    pub fn describe(&self) -> String {
        match *self {
            Perturbation::Attitude { axis, offset_deg } => {
                let what = match (axis, offset_deg >= 0.0) {
                    (Axis::Roll, true) => "right side down",
                    (Axis::Roll, false) => "left side down",
                    (Axis::Pitch, true) => "nose up",
                    (Axis::Pitch, false) => "nose down",
                    (Axis::Yaw, true) => "nose right",
                    (Axis::Yaw, false) => "nose left",
                };
                format!("{} {offset_deg:+.0}° ({what})", axis.name())
            }
            Perturbation::Altitude { up_m } => {
                let what = if up_m >= 0.0 { "held high" } else { "held low" };
                format!("altitude {up_m:+.2} m ({what})")
            }
            Perturbation::Position { north_m, east_m } => {
                format!("position N {north_m:+.2} m, E {east_m:+.2} m")
            }
        }
    }
}

/// What was seen of the firmware's outputs during a perturbation, relative to just before it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Observation {
    /// Change of each motor command (output order, normalised 0..1), mean during the hold minus before.
    pub motors_delta: Option<[f64; ROTOR_COUNT]>,
    /// Change of the attitude setpoint (ATTITUDE_TARGET): roll, pitch, yaw in degrees.
    pub setpoint_delta_deg: Option<[f64; 3]>,
    /// Change of the thrust setpoint (ATTITUDE_TARGET.thrust, normalised).
    pub thrust_delta: Option<f64>,
    /// Vehicle heading during the perturbation, rad (rotates horizontal displacements into the body frame).
    pub yaw_rad: f64,
}

impl Observation {
    /// Whether every signal had samples in both windows (motors, attitude and thrust setpoints).
    pub fn is_complete(&self) -> bool {
        self.motors_delta.is_some()
            && self.setpoint_delta_deg.is_some()
            && self.thrust_delta.is_some()
    }
}

/// One judged line of a check's table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckRow {
    /// The perturbation, described.
    pub perturbation: String,
    /// The judged signal, e.g. `M1 front-right CCW` or `pitch setpoint`.
    pub signal: String,
    /// Expected direction of change.
    pub expected: Direction,
    /// Observed change of the judged quantity (the axis part for attitude checks), or `None` if unseen.
    pub observed: Option<f64>,
    /// Raw observed change where the judged value is an axis part (attitude checks).
    pub observed_raw: Option<f64>,
    /// Unit of `observed`.
    pub unit: String,
    /// Verdict.
    pub pass: bool,
    /// Why it failed, when it did.
    pub reason: Option<String>,
}

/// The rotor layout of an airframe, as far as the checks need it.
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    labels: [String; ROTOR_COUNT],
    mixer: Matrix4<f64>,
    inverse: Matrix4<f64>,
}

impl Geometry {
    /// The airframe's mixer ([`Airframe::mixer`]) made unit-free, and its inverse: the thrust and torque
    /// rows divided by the thrust coefficient, the yaw row by the drag coefficient.
    pub fn from_airframe(airframe: &Airframe) -> Result<Geometry, GeometryError> {
        let mut mixer = airframe.mixer();
        for row in 0..3 {
            mixer
                .row_mut(row)
                .unscale_mut(airframe.thrust_coeff_n_per_rad2_s2);
        }
        mixer
            .row_mut(3)
            .unscale_mut(airframe.drag_coeff_nm_per_rad2_s2);
        let labels: [String; ROTOR_COUNT] = std::array::from_fn(|i| {
            let rotor = &airframe.rotors[i];
            let p = rotor.position_frd_m;
            format!("M{} {} {}", i + 1, place(p.x, p.y), spin_name(rotor.spin))
        });
        let singular = || GeometryError::Singular {
            name: airframe.name.clone(),
        };
        let sv = mixer.singular_values();
        let well_conditioned = sv.min() > 1e-9 * sv.max();
        if !well_conditioned {
            return Err(singular());
        }
        let inverse = mixer.try_inverse().ok_or_else(singular)?;
        Ok(Geometry {
            labels,
            mixer,
            inverse,
        })
    }

    /// Label of output `i` (0-based), e.g. `M1 front-right CCW`.
    pub fn label(&self, i: usize) -> &str {
        &self.labels[i]
    }

    /// Motor-command direction that produces a positive torque about `axis` and nothing else.
    pub fn torque_pattern(&self, axis: Axis) -> [f64; ROTOR_COUNT] {
        self.column(axis.mixer_row())
    }

    /// Motor-command direction that adds thrust and no torque.
    pub fn collective_pattern(&self) -> [f64; ROTOR_COUNT] {
        self.column(0)
    }

    /// The part of a motor change that torques about `axis`: `A⁻¹·e_axis · (A·Δu)_axis`.
    pub fn axis_part(&self, axis: Axis, delta: &[f64; ROTOR_COUNT]) -> [f64; ROTOR_COUNT] {
        let row = axis.mixer_row();
        let torque: f64 = (0..ROTOR_COUNT)
            .map(|i| self.mixer[(row, i)] * delta[i])
            .sum();
        self.torque_pattern(axis).map(|p| p * torque)
    }

    /// Expected motor directions for a perturbation (empty for horizontal displacements, judged on setpoints).
    pub fn expected_motors(&self, perturbation: &Perturbation) -> Option<[Direction; ROTOR_COUNT]> {
        let pattern = match *perturbation {
            Perturbation::Attitude { axis, offset_deg } => {
                scaled(self.torque_pattern(axis), -offset_deg.signum())
            }
            Perturbation::Altitude { up_m } => scaled(self.collective_pattern(), -up_m.signum()),
            Perturbation::Position { .. } => return None,
        };
        let scale = pattern.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        Some(pattern.map(|v| Direction::from_value(v, scale)))
    }

    fn column(&self, row: usize) -> [f64; ROTOR_COUNT] {
        let column: Vector4<f64> = self.inverse.column(row).into();
        column.into()
    }
}

fn scaled(pattern: [f64; ROTOR_COUNT], factor: f64) -> [f64; ROTOR_COUNT] {
    pattern.map(|v| v * factor)
}

fn spin_name(spin: Spin) -> &'static str {
    match spin {
        Spin::Ccw => "CCW",
        Spin::Cw => "CW",
    }
}

/// Where a rotor sits, in words: `front-right`, `rear`, `left`, …
fn place(x: f64, y: f64) -> String {
    let tolerance = 0.25 * x.abs().max(y.abs());
    let fore_aft = if x > tolerance {
        Some("front")
    } else if x < -tolerance {
        Some("rear")
    } else {
        None
    };
    let side = if y > tolerance {
        Some("right")
    } else if y < -tolerance {
        Some("left")
    } else {
        None
    };
    match (fore_aft, side) {
        (Some(a), Some(b)) => format!("{a}-{b}"),
        (Some(a), None) | (None, Some(a)) => a.to_string(),
        (None, None) => "centre".to_string(),
    }
}

/// Expected attitude-setpoint directions (roll, pitch) for a horizontal displacement at heading `yaw_rad`:
/// the setpoint tilts to accelerate back along `−d`.
pub fn expected_setpoint(north_m: f64, east_m: f64, yaw_rad: f64) -> [Direction; 2] {
    let (sin, cos) = yaw_rad.sin_cos();
    // Desired acceleration −d, rotated from NED into the heading frame.
    let forward = -(cos * north_m + sin * east_m);
    let right = -(-sin * north_m + cos * east_m);
    // Forward acceleration needs nose down (negative pitch); rightward needs right side down (positive roll).
    let roll = right;
    let pitch = -forward;
    let scale = roll.abs().max(pitch.abs());
    [
        Direction::from_value(roll, scale),
        Direction::from_value(pitch, scale),
    ]
}

/// Judges one perturbation: one row per motor (attitude, altitude), plus the thrust setpoint (altitude) or the
/// roll and pitch setpoints (position).
pub fn judge(
    geometry: &Geometry,
    perturbation: &Perturbation,
    observation: &Observation,
) -> Vec<CheckRow> {
    let description = perturbation.describe();
    let mut rows = Vec::new();
    if let Some(expected) = geometry.expected_motors(perturbation) {
        let axis = match *perturbation {
            Perturbation::Attitude { axis, .. } => Some(axis),
            _ => None,
        };
        let judged = observation.motors_delta.map(|raw| match axis {
            Some(axis) => geometry.axis_part(axis, &raw),
            None => raw,
        });
        let signals: Vec<Signal> = (0..ROTOR_COUNT)
            .map(|i| Signal {
                name: geometry.label(i).to_string(),
                expected: expected[i],
                observed: judged.map(|d| d[i]),
                observed_raw: axis.and(observation.motors_delta.map(|d| d[i])),
                minimum: MIN_MOTOR_CHANGE,
                unit: if axis.is_some() {
                    "command (axis part)"
                } else {
                    "command"
                },
                missing: "no SERVO_OUTPUT_RAW seen",
            })
            .collect();
        rows.extend(judge_group(&description, &signals));
    }
    match *perturbation {
        Perturbation::Altitude { up_m } => {
            let expected = if up_m < 0.0 {
                Direction::Up
            } else {
                Direction::Down
            };
            rows.extend(judge_group(
                &description,
                &[Signal {
                    name: "thrust setpoint".to_string(),
                    expected,
                    observed: observation.thrust_delta,
                    observed_raw: None,
                    minimum: MIN_THRUST_CHANGE,
                    unit: "normalised",
                    missing: "no ATTITUDE_TARGET seen",
                }],
            ));
        }
        Perturbation::Position { north_m, east_m } => {
            let expected = expected_setpoint(north_m, east_m, observation.yaw_rad);
            let signals: Vec<Signal> = ["roll setpoint", "pitch setpoint"]
                .iter()
                .enumerate()
                .map(|(i, name)| Signal {
                    name: name.to_string(),
                    expected: expected[i],
                    observed: observation.setpoint_delta_deg.map(|d| d[i]),
                    observed_raw: None,
                    minimum: MIN_SETPOINT_CHANGE_DEG,
                    unit: "deg",
                    missing: "no ATTITUDE_TARGET seen",
                })
                .collect();
            rows.extend(judge_group(&description, &signals));
        }
        Perturbation::Attitude { .. } => {}
    }
    rows
}

/// One signal of a group judged together (steady signals are compared with the group's largest response).
struct Signal {
    name: String,
    expected: Direction,
    observed: Option<f64>,
    observed_raw: Option<f64>,
    minimum: f64,
    unit: &'static str,
    missing: &'static str,
}

fn judge_group(perturbation: &str, signals: &[Signal]) -> Vec<CheckRow> {
    let largest_response = signals
        .iter()
        .filter(|s| s.expected != Direction::Steady)
        .filter_map(|s| s.observed)
        .fold(0.0_f64, |m, v| m.max(v.abs()));
    signals
        .iter()
        .map(|s| {
            let reason = match s.observed {
                None => Some(s.missing.to_string()),
                Some(v) if !v.is_finite() => Some("observed change is not a number".to_string()),
                Some(v) => verdict(s, v, largest_response),
            };
            CheckRow {
                perturbation: perturbation.to_string(),
                signal: s.name.clone(),
                expected: s.expected,
                observed: s.observed,
                observed_raw: s.observed_raw,
                unit: s.unit.to_string(),
                pass: reason.is_none(),
                reason,
            }
        })
        .collect()
}

fn verdict(signal: &Signal, value: f64, largest_response: f64) -> Option<String> {
    let minimum = signal.minimum;
    match signal.expected {
        Direction::Up if value >= minimum => None,
        Direction::Down if value <= -minimum => None,
        Direction::Up | Direction::Down if value.abs() >= minimum => {
            Some("moved the wrong way".to_string())
        }
        Direction::Up | Direction::Down => Some(match signal.observed_raw {
            Some(raw) if raw.abs() >= minimum => format!(
                "moved ({raw:+.3}) but gives no torque about this axis: motor order, spin or mixer wrong?"
            ),
            _ => format!("changed by less than {minimum}"),
        }),
        Direction::Steady => {
            let allowed = (STEADY_FRACTION * largest_response).max(minimum);
            (value.abs() > allowed)
                .then(|| format!("should stay steady, moved more than {allowed:.3}"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{iris_x, paper_plus};

    const FR: usize = 0;
    const RL: usize = 1;
    const FL: usize = 2;
    const RR: usize = 3;

    fn hold(axis: Axis, offset_deg: f64) -> Perturbation {
        Perturbation::Attitude { axis, offset_deg }
    }

    #[test]
    fn iris_x_nose_up_speeds_up_rear_and_slows_front() {
        let g = Geometry::from_airframe(&iris_x()).unwrap();
        let e = g.expected_motors(&hold(Axis::Pitch, 10.0)).unwrap();
        assert_eq!(e[FR], Direction::Down);
        assert_eq!(e[FL], Direction::Down);
        assert_eq!(e[RL], Direction::Up);
        assert_eq!(e[RR], Direction::Up);
    }

    #[test]
    fn iris_x_right_side_down_speeds_up_right_rotors() {
        let g = Geometry::from_airframe(&iris_x()).unwrap();
        let e = g.expected_motors(&hold(Axis::Roll, 10.0)).unwrap();
        assert_eq!([e[FR], e[RR]], [Direction::Up; 2]);
        assert_eq!([e[FL], e[RL]], [Direction::Down; 2]);
    }

    #[test]
    fn iris_x_nose_right_speeds_up_clockwise_rotors() {
        // Yawing back left needs −z torque: the CW rotors' drag gives it.
        let g = Geometry::from_airframe(&iris_x()).unwrap();
        let e = g.expected_motors(&hold(Axis::Yaw, 20.0)).unwrap();
        assert_eq!([e[FL], e[RR]], [Direction::Up; 2]);
        assert_eq!([e[FR], e[RL]], [Direction::Down; 2]);
        let e = g.expected_motors(&hold(Axis::Yaw, -20.0)).unwrap();
        assert_eq!([e[FL], e[RR]], [Direction::Down; 2]);
    }

    #[test]
    fn held_low_raises_all_four_on_both_airframes() {
        for airframe in [iris_x(), paper_plus()] {
            let g = Geometry::from_airframe(&airframe).unwrap();
            let low = g.expected_motors(&Perturbation::Altitude { up_m: -0.3 });
            assert_eq!(low, Some([Direction::Up; 4]), "{}", airframe.name);
            let high = g.expected_motors(&Perturbation::Altitude { up_m: 0.3 });
            assert_eq!(high, Some([Direction::Down; 4]), "{}", airframe.name);
        }
    }

    #[test]
    fn plus_layout_pitch_moves_front_and_rear_only() {
        let airframe = paper_plus();
        let g = Geometry::from_airframe(&airframe).unwrap();
        let e = g.expected_motors(&hold(Axis::Pitch, 10.0)).unwrap();
        for (i, rotor) in airframe.rotors.iter().enumerate() {
            let x = rotor.position_frd_m.x;
            let want = if x > 0.01 {
                Direction::Down
            } else if x < -0.01 {
                Direction::Up
            } else {
                Direction::Steady
            };
            assert_eq!(e[i], want, "rotor {i} at x = {x}");
        }
        let e = g.expected_motors(&hold(Axis::Roll, -10.0)).unwrap();
        for (i, rotor) in airframe.rotors.iter().enumerate() {
            let y = rotor.position_frd_m.y;
            let want = if y > 0.01 {
                Direction::Down
            } else if y < -0.01 {
                Direction::Up
            } else {
                Direction::Steady
            };
            assert_eq!(e[i], want, "rotor {i} at y = {y}");
        }
    }

    #[test]
    fn labels_name_place_and_spin() {
        let g = Geometry::from_airframe(&iris_x()).unwrap();
        assert_eq!(g.label(0), "M1 front-right CCW");
        assert_eq!(g.label(1), "M2 rear-left CCW");
        assert_eq!(g.label(2), "M3 front-left CW");
        assert_eq!(g.label(3), "M4 rear-right CW");
    }

    #[test]
    fn coincident_rotors_are_rejected() {
        let mut airframe = iris_x();
        airframe.rotors[1] = airframe.rotors[0];
        assert!(matches!(
            Geometry::from_airframe(&airframe),
            Err(GeometryError::Singular { .. })
        ));
    }

    #[test]
    fn axis_part_keeps_only_that_axis() {
        let g = Geometry::from_airframe(&iris_x()).unwrap();
        // Pure collective: no torque about any axis.
        let d = g.axis_part(Axis::Pitch, &[0.05, 0.05, 0.05, 0.05]);
        assert!(d.iter().all(|v| v.abs() < 1e-12));
        // Rear pair up: nose-up pitch torque plus collective; the pitch part is rear up, front down.
        let d = g.axis_part(Axis::Pitch, &[0.0, 0.1, 0.0, 0.1]);
        assert!(
            (d[RL] - 0.05).abs() < 1e-9 && (d[FR] + 0.05).abs() < 1e-9,
            "{d:?}"
        );
        // A yaw reaction on top of a roll response leaves the roll part unchanged.
        let roll = g.torque_pattern(Axis::Roll);
        let yaw = g.torque_pattern(Axis::Yaw);
        let mixed: [f64; 4] = std::array::from_fn(|i| roll[i] + 0.8 * yaw[i]);
        let d = g.axis_part(Axis::Roll, &mixed);
        assert!((0..4).all(|i| (d[i] - roll[i]).abs() < 1e-9));
    }

    /// The response a correct firmware gives: motors along the expected pattern plus some collective.
    fn good_response(g: &Geometry, p: &Perturbation) -> Observation {
        let pattern = match *p {
            Perturbation::Attitude { axis, offset_deg } => {
                scaled(g.torque_pattern(axis), -offset_deg.signum())
            }
            Perturbation::Altitude { up_m } => scaled(g.collective_pattern(), -up_m.signum()),
            Perturbation::Position { .. } => [0.0; 4],
        };
        let max = pattern.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        Observation {
            motors_delta: Some(pattern.map(|v| 0.05 * v / max + 0.01)),
            setpoint_delta_deg: None,
            thrust_delta: Some(-0.05 * p_up_sign(p)),
            yaw_rad: 0.0,
        }
    }

    fn p_up_sign(p: &Perturbation) -> f64 {
        match *p {
            Perturbation::Altitude { up_m } => up_m.signum(),
            _ => 0.0,
        }
    }

    fn all_perturbations() -> Vec<Perturbation> {
        let mut v = Vec::new();
        for axis in [Axis::Roll, Axis::Pitch, Axis::Yaw] {
            v.push(hold(axis, 10.0));
            v.push(hold(axis, -10.0));
        }
        v.push(Perturbation::Altitude { up_m: -0.3 });
        v.push(Perturbation::Altitude { up_m: 0.3 });
        v
    }

    #[test]
    fn a_correct_response_passes_every_row() {
        for airframe in [iris_x(), paper_plus()] {
            let g = Geometry::from_airframe(&airframe).unwrap();
            for p in all_perturbations() {
                let rows = judge(&g, &p, &good_response(&g, &p));
                assert!(rows.iter().all(|r| r.pass), "{}: {rows:#?}", airframe.name);
            }
        }
    }

    #[test]
    fn swapped_motor_order_fails_some_attitude_row() {
        for airframe in [iris_x(), paper_plus()] {
            let g = Geometry::from_airframe(&airframe).unwrap();
            for (a, b) in [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)] {
                let failed = all_perturbations().iter().any(|p| {
                    let mut obs = good_response(&g, p);
                    let mut m = obs.motors_delta.unwrap();
                    m.swap(a, b);
                    obs.motors_delta = Some(m);
                    judge(&g, p, &obs).iter().any(|r| !r.pass)
                });
                assert!(
                    failed,
                    "{}: swapping outputs {a} and {b} went unnoticed",
                    airframe.name
                );
            }
        }
    }

    #[test]
    fn flipped_axis_sign_fails_that_axis() {
        let g = Geometry::from_airframe(&iris_x()).unwrap();
        for axis in [Axis::Roll, Axis::Pitch, Axis::Yaw] {
            let p = hold(axis, 10.0);
            // A firmware with this axis's sign flipped corrects the wrong way.
            let flipped = good_response(&g, &hold(axis, -10.0));
            let rows = judge(&g, &p, &flipped);
            assert!(
                rows.iter().filter(|r| !r.pass).count() >= 2,
                "{axis:?}: {rows:#?}"
            );
            assert!(
                rows.iter()
                    .any(|r| r.reason.as_deref() == Some("moved the wrong way"))
            );
        }
    }

    #[test]
    fn motors_that_move_without_torque_are_called_out() {
        let g = Geometry::from_airframe(&iris_x()).unwrap();
        // Outputs 0 and 1 swapped: the firmware's pitch correction lands on the wrong rotors.
        let p = hold(Axis::Pitch, 10.0);
        let mut obs = good_response(&g, &p);
        let mut m = obs.motors_delta.unwrap();
        m.swap(FR, RL);
        obs.motors_delta = Some(m);
        let rows = judge(&g, &p, &obs);
        assert!(rows.iter().all(|r| !r.pass), "{rows:#?}");
        assert!(
            rows[0].reason.as_deref().unwrap().contains("motor order"),
            "{rows:#?}"
        );
    }

    #[test]
    fn no_response_fails() {
        let g = Geometry::from_airframe(&iris_x()).unwrap();
        let obs = Observation {
            motors_delta: Some([0.001; 4]),
            ..Observation::default()
        };
        let rows = judge(&g, &hold(Axis::Pitch, 10.0), &obs);
        assert!(rows.iter().all(|r| !r.pass));
        let rows = judge(&g, &hold(Axis::Pitch, 10.0), &Observation::default());
        assert!(
            rows.iter()
                .all(|r| r.reason.as_deref() == Some("no SERVO_OUTPUT_RAW seen"))
        );
    }

    #[test]
    fn displaced_north_tilts_setpoint_nose_up_to_fly_south() {
        assert_eq!(
            expected_setpoint(0.5, 0.0, 0.0),
            [Direction::Steady, Direction::Up]
        );
        assert_eq!(
            expected_setpoint(0.0, 0.5, 0.0),
            [Direction::Down, Direction::Steady]
        );
        // Facing east, a northward displacement lies to the left: roll right to fly back.
        let east = std::f64::consts::FRAC_PI_2;
        assert_eq!(
            expected_setpoint(0.5, 0.0, east),
            [Direction::Up, Direction::Steady]
        );
    }

    #[test]
    fn position_rows_judge_setpoints() {
        let g = Geometry::from_airframe(&iris_x()).unwrap();
        let p = Perturbation::Position {
            north_m: 0.5,
            east_m: 0.0,
        };
        let good = Observation {
            setpoint_delta_deg: Some([0.2, 4.0, 0.0]),
            ..Observation::default()
        };
        let rows = judge(&g, &p, &good);
        assert_eq!(rows.len(), 2);
        assert!(rows.iter().all(|r| r.pass), "{rows:#?}");
        let flipped = Observation {
            setpoint_delta_deg: Some([0.2, -4.0, 0.0]),
            ..Observation::default()
        };
        assert!(!judge(&g, &p, &flipped)[1].pass);
        let crossed = Observation {
            setpoint_delta_deg: Some([4.0, 0.2, 0.0]),
            ..Observation::default()
        };
        let rows = judge(&g, &p, &crossed);
        assert!(!rows[0].pass && !rows[1].pass);
    }

    #[test]
    fn altitude_rows_include_thrust_setpoint() {
        let g = Geometry::from_airframe(&iris_x()).unwrap();
        let p = Perturbation::Altitude { up_m: -0.3 };
        let rows = judge(&g, &p, &good_response(&g, &p));
        assert_eq!(rows.len(), 5);
        assert_eq!(rows[4].signal, "thrust setpoint");
        assert_eq!(rows[4].expected, Direction::Up);
        assert!(rows[4].pass);
    }
}
