//! Airframe parameters, loaded from a TOML file (see `fixtures/airframes/`).
//!
//! Loading is two-stage: the text is deserialised (unknown keys refused) into raw structs that mirror the file,
//! then every value is validated (finite, positive where it must be, each output 0..3 exactly once, a mixer that
//! can be inverted). Every error names the file and the field, e.g.
//! `fixtures/airframes/iris-x.toml: field `motor.time_constant_up_s`: must be positive, got -0.1`.
//!
//! File layout (all keys required unless marked optional):
//! ```toml
//! name = "iris-x"
//! mass_kg = 1.5
//! inertia_diag_kg_m2 = [0.029125, 0.029125, 0.055225]
//! rotor_inertia_kg_m2 = 4.26e-5
//! thrust_coeff_n_per_rad2_s2 = 5.84e-6
//! drag_coeff_nm_per_rad2_s2 = 3.504e-7
//! [motor]
//! time_constant_up_s = 0.0125
//! time_constant_down_s = 0.025
//! gain_rad_s = 1100.0
//! min_speed_rad_s = 100.0
//! max_speed_rad_s = 1100.0
//! [aero]
//! flapping_coeff_rad_per_m_s = 0.03
//! flapping_stiffness_nm_per_rad = 0.05
//! rotor_height_m = 0.023
//! drag_area_frd_m2 = [0.02, 0.02, 0.05]
//! [[rotor]]          # four of them, outputs 0..3 each exactly once
//! output = 0
//! position_frd_m = [0.13, 0.22, -0.023]
//! spin = "ccw"       # "ccw" | "cw", seen from above
//! [sensors]          # optional: crate::sensors::SensorConfig, defaults for missing keys
//! [battery]          # optional: crate::battery::BatteryConfig, defaults for missing keys
//! ```

use std::fmt;
use std::ops::Range as Span;
use std::path::Path;

use nalgebra::{Matrix4, Vector3};
use serde::Deserialize;

use crate::ROTOR_COUNT;
use crate::battery::BatteryConfig;
use crate::limits::{Range, number};
use crate::sensors::SensorConfig;

/// Spin direction of a rotor, seen from above (looking down along body +z).
///
/// A rotor spinning counter-clockwise seen from above has its angular velocity along −z FRD (up). The air's
/// drag on the blades opposes that spin, so the motor pushes the rotor along −z and the body along +z: its
/// reaction torque yaws the body clockwise seen from above, which is +z in FRD. See [`Spin::sign`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Spin {
    /// Counter-clockwise seen from above: its drag torque yaws the body clockwise (+z FRD).
    Ccw,
    /// Clockwise seen from above: its drag torque yaws the body counter-clockwise (−z FRD).
    Cw,
}

impl Spin {
    /// +1 for CCW, −1 for CW: the sign of the rotor's reaction torque on the body about +z FRD.
    ///
    /// The rotor's own angular velocity is `−sign · Ω · e_z` (CCW seen from above points up, −z FRD).
    pub fn sign(self) -> f64 {
        match self {
            Spin::Ccw => 1.0,
            Spin::Cw => -1.0,
        }
    }
}

/// One rotor's place on the airframe. The rotor's index in [`Airframe::rotors`] is its output index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotorGeometry {
    /// Hub position relative to the centre of gravity, body FRD, m.
    pub position_frd_m: Vector3<f64>,
    /// Spin direction.
    pub spin: Spin,
}

/// First-order actuator dynamic ω̇ = (K·u − ω)/T with speed limits.
///
/// A positive command u aims the rotor at `clamp(K·u, min_speed, max_speed)`; u = 0 stops it (motor off).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorParams {
    /// Time constant while speeding up, s.
    pub time_constant_up_s: f64,
    /// Time constant while slowing down, s.
    pub time_constant_down_s: f64,
    /// Gain K: steady-state rotor speed at command 1, rad/s.
    pub gain_rad_s: f64,
    /// Minimum rotor speed for any positive command (idle), rad/s.
    pub min_speed_rad_s: f64,
    /// Maximum rotor speed, rad/s.
    pub max_speed_rad_s: f64,
}

/// Aerodynamic parameters: blade flapping and air friction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AeroParams {
    /// k_f: disk tilt per unit body horizontal air-relative speed, rad/(m/s).
    pub flapping_coeff_rad_per_m_s: f64,
    /// k_β: hub stiffness moment per radian of flapping, N·m/rad.
    pub flapping_stiffness_nm_per_rad: f64,
    /// h: height of the rotor plane above the centre of gravity, m.
    pub rotor_height_m: f64,
    /// C·A per body axis (drag coefficient times area), m².
    pub drag_area_frd_m2: Vector3<f64>,
}

/// A quadrotor airframe: mass, inertia, rotors, motors, aerodynamics and its sensors.
#[derive(Debug, Clone, PartialEq)]
pub struct Airframe {
    /// Human-readable name.
    pub name: String,
    /// Total mass, kg.
    pub mass_kg: f64,
    /// Diagonal of the body part's inertia tensor about the CoG (FRD axes), kg·m².
    pub inertia_diag_kg_m2: Vector3<f64>,
    /// J_r: inertia of one rotor (motor bell + propeller) about its spin axis, kg·m².
    pub rotor_inertia_kg_m2: f64,
    /// b: thrust per rotor speed squared, N/(rad/s)².
    pub thrust_coeff_n_per_rad2_s2: f64,
    /// d: drag torque per rotor speed squared, N·m/(rad/s)².
    pub drag_coeff_nm_per_rad2_s2: f64,
    /// Rotors, indexed by output index (the order of HIL_ACTUATOR_CONTROLS.controls).
    pub rotors: [RotorGeometry; ROTOR_COUNT],
    /// Motor dynamic.
    pub motor: MotorParams,
    /// Aerodynamics.
    pub aero: AeroParams,
    /// Sensor suite parameters.
    pub sensors: SensorConfig,
    /// The battery feeding the motors.
    pub battery: BatteryConfig,
}

/// Why an airframe file was refused. Every variant names the file; field errors name the field's key path.
#[derive(Debug, thiserror::Error)]
pub enum AirframeError {
    /// The file could not be read.
    #[error("{origin}: cannot read airframe file: {cause}")]
    Read {
        /// The file.
        origin: String,
        /// The I/O error (said in the message, so not a `source()` too).
        cause: std::io::Error,
    },
    /// The text is not valid TOML.
    #[error("{origin}: line {line}: invalid TOML: {message}")]
    Syntax {
        /// The file.
        origin: String,
        /// 1-based line of the error.
        line: usize,
        /// What the parser said.
        message: String,
    },
    /// A field is missing, unknown, of the wrong type, or has a value outside its range.
    #[error("{origin}: field `{field}`: {message}{}", line.map(|l| format!(" (line {l})")).unwrap_or_default())]
    Field {
        /// The file.
        origin: String,
        /// Key path of the field, e.g. `motor.time_constant_up_s` or `rotor[2].spin`.
        field: String,
        /// What is wrong with it.
        message: String,
        /// 1-based line, when known.
        line: Option<usize>,
    },
}

impl AirframeError {
    fn field(origin: &str, field: impl Into<String>, message: impl fmt::Display) -> Self {
        AirframeError::Field {
            origin: origin.to_owned(),
            field: field.into(),
            message: message.to_string(),
            line: None,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAirframe {
    name: String,
    mass_kg: f64,
    inertia_diag_kg_m2: [f64; 3],
    rotor_inertia_kg_m2: f64,
    thrust_coeff_n_per_rad2_s2: f64,
    drag_coeff_nm_per_rad2_s2: f64,
    motor: RawMotor,
    aero: RawAero,
    rotor: Vec<RawRotor>,
    #[serde(default)]
    sensors: SensorConfig,
    #[serde(default)]
    battery: BatteryConfig,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotor {
    time_constant_up_s: f64,
    time_constant_down_s: f64,
    gain_rad_s: f64,
    min_speed_rad_s: f64,
    max_speed_rad_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAero {
    flapping_coeff_rad_per_m_s: f64,
    flapping_stiffness_nm_per_rad: f64,
    rotor_height_m: f64,
    drag_area_frd_m2: [f64; 3],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRotor {
    output: i64,
    position_frd_m: [f64; 3],
    spin: Spin,
}

impl Airframe {
    /// Reads and validates an airframe file. Errors name the file (as given) and the field.
    pub fn load(path: &Path) -> Result<Airframe, AirframeError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|cause| AirframeError::Read {
            origin: origin.clone(),
            cause,
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Parses and validates airframe TOML; `origin` names the source (a path) in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Airframe, AirframeError> {
        let raw: RawAirframe = toml::from_str(text).map_err(|e| toml_error(text, origin, &e))?;
        raw.validate(origin)
    }

    /// Hover speed of each rotor, ω_h = √(m·g / (4·b)), rad/s.
    pub fn hover_speed_rad_s(&self, gravity_m_s2: f64) -> f64 {
        (self.mass_kg * gravity_m_s2 / (ROTOR_COUNT as f64 * self.thrust_coeff_n_per_rad2_s2))
            .sqrt()
    }

    /// The command whose steady-state rotor speed is the hover speed: u_h = ω_h / K.
    pub fn hover_command(&self, gravity_m_s2: f64) -> f64 {
        self.hover_speed_rad_s(gravity_m_s2) / self.motor.gain_rad_s
    }

    /// Mixer A: `[U1 (total thrust, N), τx, τy, τz (N·m, FRD)] = A · [ω0², ω1², ω2², ω3²]`, output order.
    ///
    /// Column i: thrust b along −z at rᵢ gives τ = rᵢ × (0, 0, −b) = (−b·yᵢ, b·xᵢ, 0); the reaction torque
    /// is `sᵢ·d` about z with sᵢ = [`Airframe::rotor_spin_sign`].
    pub fn mixer(&self) -> Matrix4<f64> {
        let b = self.thrust_coeff_n_per_rad2_s2;
        let d = self.drag_coeff_nm_per_rad2_s2;
        let mut a = Matrix4::zeros();
        for (i, rotor) in self.rotors.iter().enumerate() {
            let r = rotor.position_frd_m;
            a[(0, i)] = b;
            a[(1, i)] = -b * r.y;
            a[(2, i)] = b * r.x;
            a[(3, i)] = rotor.spin.sign() * d;
        }
        a
    }

    /// Spin sign of output `i`: +1 for CCW (reaction torque yaws the body +z FRD), −1 for CW. See [`Spin`].
    pub fn rotor_spin_sign(&self, i: usize) -> f64 {
        self.rotors[i].spin.sign()
    }

    /// Diagonal inertia tensor of the body part, kg·m².
    pub fn inertia_kg_m2(&self) -> nalgebra::Matrix3<f64> {
        nalgebra::Matrix3::from_diagonal(&self.inertia_diag_kg_m2)
    }
}

impl RawAirframe {
    fn validate(self, origin: &str) -> Result<Airframe, AirframeError> {
        let v = Checker { origin };
        if self.name.trim().is_empty() {
            return Err(AirframeError::field(origin, "name", "must not be empty"));
        }
        v.positive("mass_kg", self.mass_kg)?;
        v.within("mass_kg", self.mass_kg, &MASS_KG)?;
        for (i, x) in self.inertia_diag_kg_m2.iter().enumerate() {
            v.positive(&format!("inertia_diag_kg_m2[{i}]"), *x)?;
            v.within(&format!("inertia_diag_kg_m2[{i}]"), *x, &INERTIA_KG_M2)?;
        }
        let [ixx, iyy, izz] = self.inertia_diag_kg_m2;
        if ixx + iyy < izz || iyy + izz < ixx || izz + ixx < iyy {
            return Err(AirframeError::field(
                origin,
                "inertia_diag_kg_m2",
                format!(
                    "violates the triangle inequality of principal moments (no rigid body has \
                     {ixx}, {iyy}, {izz})"
                ),
            ));
        }
        v.non_negative("rotor_inertia_kg_m2", self.rotor_inertia_kg_m2)?;
        v.within(
            "rotor_inertia_kg_m2",
            self.rotor_inertia_kg_m2,
            &INERTIA_KG_M2,
        )?;
        for (field, coeff) in [
            (
                "thrust_coeff_n_per_rad2_s2",
                self.thrust_coeff_n_per_rad2_s2,
            ),
            ("drag_coeff_nm_per_rad2_s2", self.drag_coeff_nm_per_rad2_s2),
        ] {
            v.positive(field, coeff)?;
            v.within(field, coeff, &ROTOR_COEFF)?;
        }

        let m = &self.motor;
        for (field, tau) in [
            ("motor.time_constant_up_s", m.time_constant_up_s),
            ("motor.time_constant_down_s", m.time_constant_down_s),
        ] {
            v.positive(field, tau)?;
            v.within(field, tau, &TIME_CONSTANT_S)?;
        }
        v.positive("motor.gain_rad_s", m.gain_rad_s)?;
        v.non_negative("motor.min_speed_rad_s", m.min_speed_rad_s)?;
        v.positive("motor.max_speed_rad_s", m.max_speed_rad_s)?;
        for (field, speed) in [
            ("motor.gain_rad_s", m.gain_rad_s),
            ("motor.min_speed_rad_s", m.min_speed_rad_s),
            ("motor.max_speed_rad_s", m.max_speed_rad_s),
        ] {
            v.within(field, speed, &ROTOR_SPEED_RAD_S)?;
        }
        if m.min_speed_rad_s >= m.max_speed_rad_s {
            return Err(AirframeError::field(
                origin,
                "motor.min_speed_rad_s",
                format!(
                    "must be below motor.max_speed_rad_s ({}), got {}",
                    m.max_speed_rad_s, m.min_speed_rad_s
                ),
            ));
        }

        let a = &self.aero;
        v.non_negative(
            "aero.flapping_coeff_rad_per_m_s",
            a.flapping_coeff_rad_per_m_s,
        )?;
        v.non_negative(
            "aero.flapping_stiffness_nm_per_rad",
            a.flapping_stiffness_nm_per_rad,
        )?;
        v.within(
            "aero.flapping_coeff_rad_per_m_s",
            a.flapping_coeff_rad_per_m_s,
            &FLAPPING_COEFF,
        )?;
        v.within(
            "aero.flapping_stiffness_nm_per_rad",
            a.flapping_stiffness_nm_per_rad,
            &FLAPPING_STIFFNESS,
        )?;
        v.finite("aero.rotor_height_m", a.rotor_height_m)?;
        v.within("aero.rotor_height_m", a.rotor_height_m, &ROTOR_HEIGHT_M)?;
        for (i, x) in a.drag_area_frd_m2.iter().enumerate() {
            v.non_negative(&format!("aero.drag_area_frd_m2[{i}]"), *x)?;
            v.within(&format!("aero.drag_area_frd_m2[{i}]"), *x, &DRAG_AREA_M2)?;
        }

        if self.rotor.len() != ROTOR_COUNT {
            return Err(AirframeError::field(
                origin,
                "rotor",
                format!(
                    "expected {ROTOR_COUNT} [[rotor]] tables, got {}",
                    self.rotor.len()
                ),
            ));
        }
        let mut slots: [Option<RotorGeometry>; ROTOR_COUNT] = [None; ROTOR_COUNT];
        for (k, r) in self.rotor.iter().enumerate() {
            let field = format!("rotor[{k}].output");
            let Some(slot) = usize::try_from(r.output).ok().filter(|&o| o < ROTOR_COUNT) else {
                return Err(AirframeError::field(
                    origin,
                    field,
                    format!("must be 0..={}, got {}", ROTOR_COUNT - 1, r.output),
                ));
            };
            if slots[slot].is_some() {
                return Err(AirframeError::field(
                    origin,
                    field,
                    format!("output {slot} is given twice (each output 0..=3 exactly once)"),
                ));
            }
            for (i, x) in r.position_frd_m.iter().enumerate() {
                v.finite(&format!("rotor[{k}].position_frd_m[{i}]"), *x)?;
                v.within(
                    &format!("rotor[{k}].position_frd_m[{i}]"),
                    *x,
                    &ROTOR_POSITION_M,
                )?;
            }
            let [x, y, _] = r.position_frd_m;
            let arm_m = x.hypot(y);
            if arm_m < MIN_ARM_M {
                return Err(AirframeError::field(
                    origin,
                    format!("rotor[{k}].position_frd_m"),
                    format!(
                        "is {arm_m} m from the centre of gravity (horizontally): a rotor must be at \
                         least {MIN_ARM_M} m out to give a moment"
                    ),
                ));
            }
            slots[slot] = Some(RotorGeometry {
                position_frd_m: Vector3::from(r.position_frd_m),
                spin: r.spin,
            });
        }
        // Four entries, outputs in range and none twice: every slot is filled.
        let rotors = slots.map(|s| s.expect("every output given exactly once"));

        self.sensors
            .validate()
            .map_err(|e| AirframeError::field(origin, e.field, e.reason))?;
        self.battery
            .validate()
            .map_err(|e| AirframeError::field(origin, e.field, e.reason))?;

        let airframe = Airframe {
            name: self.name,
            mass_kg: self.mass_kg,
            inertia_diag_kg_m2: Vector3::from(self.inertia_diag_kg_m2),
            rotor_inertia_kg_m2: self.rotor_inertia_kg_m2,
            thrust_coeff_n_per_rad2_s2: self.thrust_coeff_n_per_rad2_s2,
            drag_coeff_nm_per_rad2_s2: self.drag_coeff_nm_per_rad2_s2,
            rotors,
            motor: MotorParams {
                time_constant_up_s: m.time_constant_up_s,
                time_constant_down_s: m.time_constant_down_s,
                gain_rad_s: m.gain_rad_s,
                min_speed_rad_s: m.min_speed_rad_s,
                max_speed_rad_s: m.max_speed_rad_s,
            },
            aero: AeroParams {
                flapping_coeff_rad_per_m_s: a.flapping_coeff_rad_per_m_s,
                flapping_stiffness_nm_per_rad: a.flapping_stiffness_nm_per_rad,
                rotor_height_m: a.rotor_height_m,
                drag_area_frd_m2: Vector3::from(a.drag_area_frd_m2),
            },
            sensors: self.sensors,
            battery: self.battery,
        };
        if airframe.mixer().try_inverse().is_none() {
            return Err(AirframeError::field(
                origin,
                "rotor",
                "geometry and spin directions give a singular mixer: thrust, roll, pitch and yaw \
                 cannot be commanded independently",
            ));
        }
        Ok(airframe)
    }
}

/// The model's bounds on airframe parameters: generous for any multicopter, and within them every term
/// stays finite at the physics step.
const MASS_KG: Range = Range::new(0.0, 1000.0, "kg");
const INERTIA_KG_M2: Range = Range::new(0.0, 1000.0, "kg m²");
const ROTOR_COEFF: Range = Range::new(0.0, 1.0, "per (rad/s)²");
const TIME_CONSTANT_S: Range = Range::new(1e-4, 10.0, "s");
const ROTOR_SPEED_RAD_S: Range = Range::new(0.0, 100_000.0, "rad/s");
const FLAPPING_COEFF: Range = Range::new(0.0, 1.0, "rad per m/s");
const FLAPPING_STIFFNESS: Range = Range::new(0.0, 1000.0, "N m/rad");
const ROTOR_HEIGHT_M: Range = Range::new(-1.0, 1.0, "m");
const DRAG_AREA_M2: Range = Range::new(0.0, 100.0, "m²");
const ROTOR_POSITION_M: Range = Range::new(-10.0, 10.0, "m");
/// Shortest horizontal distance of a rotor from the centre of gravity, m.
const MIN_ARM_M: f64 = 0.01;

/// Range checks that name the field.
struct Checker<'a> {
    origin: &'a str,
}

impl Checker<'_> {
    fn within(&self, field: &str, x: f64, range: &Range) -> Result<(), AirframeError> {
        if range.contains(x) {
            Ok(())
        } else {
            Err(AirframeError::field(
                self.origin,
                field,
                format!("must be within {range}, got {}", number(x)),
            ))
        }
    }

    fn finite(&self, field: &str, x: f64) -> Result<(), AirframeError> {
        if x.is_finite() {
            Ok(())
        } else {
            Err(AirframeError::field(
                self.origin,
                field,
                format!("must be a finite number, got {x}"),
            ))
        }
    }

    fn positive(&self, field: &str, x: f64) -> Result<(), AirframeError> {
        self.finite(field, x)?;
        if x > 0.0 {
            Ok(())
        } else {
            Err(AirframeError::field(
                self.origin,
                field,
                format!("must be positive, got {x}"),
            ))
        }
    }

    fn non_negative(&self, field: &str, x: f64) -> Result<(), AirframeError> {
        self.finite(field, x)?;
        if x >= 0.0 {
            Ok(())
        } else {
            Err(AirframeError::field(
                self.origin,
                field,
                format!("must not be negative, got {x}"),
            ))
        }
    }
}

/// Maps toml's error to one naming the field: the key path is found from the error's span in the document.
fn toml_error(text: &str, origin: &str, error: &toml::de::Error) -> AirframeError {
    let message = error.message().trim().to_owned();
    let line = error
        .span()
        .map(|s| 1 + text[..s.start.min(text.len())].matches('\n').count());
    let Ok(doc) = toml::de::DeTable::parse(text) else {
        return AirframeError::Syntax {
            origin: origin.to_owned(),
            line: line.unwrap_or(1),
            message,
        };
    };
    let mut path = error
        .span()
        .and_then(|span| key_path_in_table(doc.get_ref(), &span))
        .unwrap_or_default();
    // "missing field `x`": the span is the enclosing table; add the key (an unknown key's span is the key).
    for prefix in ["missing field `", "unknown field `"] {
        if let Some(rest) = message.strip_prefix(prefix)
            && let Some(end) = rest.find('`')
            && path.last().map(String::as_str) != Some(&rest[..end])
        {
            path.push(rest[..end].to_owned());
        }
    }
    let field = path.join(".").replace(".[", "[");
    AirframeError::Field {
        origin: origin.to_owned(),
        field: if field.is_empty() {
            "(top level)".to_owned()
        } else {
            field
        },
        message,
        line,
    }
}

fn contains(outer: &Span<usize>, inner: &Span<usize>) -> bool {
    outer.start <= inner.start && inner.end <= outer.end
}

/// Key path (outermost first) of the innermost key or value whose span holds `span`. A table's own span is
/// only its header, so children are searched before the table itself.
fn key_path_in_table(table: &toml::de::DeTable<'_>, span: &Span<usize>) -> Option<Vec<String>> {
    for (key, value) in table {
        let name = key.get_ref().to_string();
        if contains(&key.span(), span) {
            return Some(vec![name]);
        }
        if let Some(mut inner) = key_path_in_value(value.get_ref(), span) {
            inner.insert(0, name);
            return Some(inner);
        }
        if contains(&value.span(), span) {
            return Some(vec![name]);
        }
    }
    None
}

fn key_path_in_value(value: &toml::de::DeValue<'_>, span: &Span<usize>) -> Option<Vec<String>> {
    match value {
        toml::de::DeValue::Table(t) => key_path_in_table(t, span),
        toml::de::DeValue::Array(items) => items.iter().enumerate().find_map(|(i, item)| {
            let mut inner = key_path_in_value(item.get_ref(), span)
                .or_else(|| contains(&item.span(), span).then(Vec::new))?;
            inner.insert(0, format!("[{i}]"));
            Some(inner)
        }),
        _ => None,
    }
}

#[cfg(test)]
pub(crate) mod fixtures {
    //! The shipped airframe files, for tests anywhere in the crate.
    use super::Airframe;
    use std::path::PathBuf;

    /// Path of `fixtures/airframes/<name>.toml`.
    pub(crate) fn path(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../fixtures/airframes")
            .join(format!("{name}.toml"))
    }

    /// The PX4 Iris-like X quad.
    pub(crate) fn iris_x() -> Airframe {
        Airframe::load(&path("iris-x")).expect("iris-x.toml loads")
    }

    /// The paper-like + quad.
    pub(crate) fn paper_plus() -> Airframe {
        Airframe::load(&path("paper-plus")).expect("paper-plus.toml loads")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.80665;

    fn iris_text() -> String {
        std::fs::read_to_string(fixtures::path("iris-x")).expect("iris-x.toml readable")
    }

    /// Loads the iris text with `from` replaced by `to`; returns the error message.
    fn refused(from: &str, to: &str) -> String {
        let text = iris_text();
        assert!(text.contains(from), "fixture lacks {from:?}");
        let err = Airframe::from_toml_str(&text.replacen(from, to, 1), "bad/iris.toml")
            .expect_err("must be refused");
        err.to_string()
    }

    fn assert_names(message: &str, field: &str) {
        assert!(
            message.starts_with("bad/iris.toml: "),
            "no file in: {message}"
        );
        assert!(
            message.contains(&format!("field `{field}`")),
            "no field `{field}` in: {message}"
        );
    }

    #[test]
    fn shipped_airframes_load() {
        let iris = fixtures::iris_x();
        assert_eq!(iris.name, "iris-x");
        assert_eq!(iris.mass_kg, 1.5);
        assert_eq!(
            iris.inertia_diag_kg_m2,
            Vector3::new(0.029125, 0.029125, 0.055225)
        );
        assert_eq!(iris.motor.time_constant_up_s, 0.0125);
        // PX4 quad-X order: 0 front-right CCW, 1 rear-left CCW, 2 front-left CW, 3 rear-right CW.
        let quadrants: Vec<(bool, bool, Spin)> = iris
            .rotors
            .iter()
            .map(|r| (r.position_frd_m.x > 0.0, r.position_frd_m.y > 0.0, r.spin))
            .collect();
        assert_eq!(
            quadrants,
            [
                (true, true, Spin::Ccw),
                (false, false, Spin::Ccw),
                (true, false, Spin::Cw),
                (false, true, Spin::Cw)
            ]
        );
        let plus = fixtures::paper_plus();
        assert_eq!(plus.name, "paper-plus");
        for r in &plus.rotors {
            // "+": every rotor on an axis.
            assert!(r.position_frd_m.x == 0.0 || r.position_frd_m.y == 0.0);
        }
    }

    /// Must-show 1 (first half): ω_h = √(m·g / 4b) from the file's numbers.
    #[test]
    fn hover_trim_from_the_file() {
        let iris = fixtures::iris_x();
        let expected = (1.5 * G / (4.0 * 5.84e-6_f64)).sqrt();
        assert!((iris.hover_speed_rad_s(G) - expected).abs() < 1e-9 * expected);
        assert!((iris.hover_command(G) - expected / 1100.0).abs() < 1e-12);
        let plus = fixtures::paper_plus();
        let expected = (1.0 * G / (4.0 * 1.03e-5_f64)).sqrt();
        assert!((plus.hover_speed_rad_s(G) - expected).abs() < 1e-9 * expected);
        // The mixer at hover: total thrust m·g, no moment.
        for airframe in [iris, plus] {
            let w2 = airframe.hover_speed_rad_s(G).powi(2);
            let out = airframe.mixer() * nalgebra::Vector4::repeat(w2);
            assert!((out[0] - airframe.mass_kg * G).abs() < 1e-9);
            assert!(out.fixed_rows::<3>(1).norm() < 1e-12, "{out}");
        }
    }

    #[test]
    fn spin_sign_follows_the_file() {
        let iris = fixtures::iris_x();
        assert_eq!(
            [0, 1, 2, 3].map(|i| iris.rotor_spin_sign(i)),
            [1.0, 1.0, -1.0, -1.0]
        );
    }

    /// Must-show 9: each kind of bad file is refused with the file and the field named.
    #[test]
    fn bad_files_name_file_and_field() {
        // The brief's example, verbatim.
        assert_eq!(
            refused("time_constant_up_s = 0.0125", "time_constant_up_s = -0.1"),
            "bad/iris.toml: field `motor.time_constant_up_s`: must be positive, got -0.1"
        );
        let m = refused("mass_kg = 1.5", "mass_kg = -1.5");
        assert_eq!(
            m,
            "bad/iris.toml: field `mass_kg`: must be positive, got -1.5"
        );
        // Beyond what the model supports: the range is named.
        assert_eq!(
            refused("gain_rad_s = 1100.0", "gain_rad_s = 1e300"),
            "bad/iris.toml: field `motor.gain_rad_s`: must be within 0..=100000 rad/s, got 1e300"
        );
        // Each case: the fixture's text, what replaces it, the field named and words the message holds.
        let cases: &[(&str, &str, &str, &[&str])] = &[
            ("mass_kg = 1.5", "mass_kg = nan", "mass_kg", &["finite"]),
            (
                "rotor_height_m = 0.023",
                "rotor_height_m = inf",
                "aero.rotor_height_m",
                &[],
            ),
            (
                "position_frd_m = [0.13, 0.22, -0.023]",
                "position_frd_m = [0.0, 0.0, -0.023]",
                "rotor[0].position_frd_m",
                &["centre of gravity"],
            ),
            // Missing fields, top level and in a table.
            ("mass_kg = 1.5\n", "", "mass_kg", &["missing field"]),
            ("gain_rad_s = 1100.0\n", "", "motor.gain_rad_s", &[]),
            // Wrong types, with the line.
            (
                "mass_kg = 1.5",
                "mass_kg = \"heavy\"",
                "mass_kg",
                &["invalid type", "(line "],
            ),
            (
                "drag_area_frd_m2 = [0.02, 0.02, 0.05]",
                "drag_area_frd_m2 = [0.02, 0.05]",
                "aero.drag_area_frd_m2",
                &[],
            ),
            ("spin = \"cw\"", "spin = \"sideways\"", "rotor[2].spin", &[]),
            ("output = 3", "output = \"three\"", "rotor[3].output", &[]),
            // Unknown keys, top level and in a table.
            (
                "mass_kg = 1.5",
                "mass_kg = 1.5\nmass_lb = 3.3",
                "mass_lb",
                &["unknown field"],
            ),
            (
                "rotor_height_m = 0.023",
                "rotor_height_m = 0.023\nrotor_heigth_m = 0.02",
                "aero.rotor_heigth_m",
                &[],
            ),
            // Output map: out of range, twice.
            ("output = 3", "output = 4", "rotor[3].output", &[]),
            ("output = 3", "output = 0", "rotor[3].output", &["twice"]),
            // Limits and physical consistency.
            (
                "min_speed_rad_s = 100.0",
                "min_speed_rad_s = 1200.0",
                "motor.min_speed_rad_s",
                &[],
            ),
            ("0.055225]", "0.09]", "inertia_diag_kg_m2", &[]),
        ];
        for &(from, to, field, words) in cases {
            let m = refused(from, to);
            assert_names(&m, field);
            for word in words {
                assert!(m.contains(word), "{m}");
            }
        }
        // All four spinning the same way: yaw cannot be commanded apart from thrust.
        let text = iris_text().replace("spin = \"cw\"", "spin = \"ccw\"");
        let m = Airframe::from_toml_str(&text, "bad/iris.toml")
            .expect_err("singular mixer")
            .to_string();
        assert_names(&m, "rotor");
        assert!(m.contains("singular"), "{m}");
    }

    /// The `[sensors]` table: its own validation and unknown keys, named with their full path.
    #[test]
    fn bad_sensor_tables_name_file_and_field() {
        let text = iris_text() + "\n[sensors.camera]\nrate_hz = -1.0\n";
        let m = Airframe::from_toml_str(&text, "bad/iris.toml")
            .expect_err("refused")
            .to_string();
        assert_eq!(
            m,
            "bad/iris.toml: field `sensors.camera.rate_hz`: must be positive, got -1"
        );
        let text = iris_text() + "\n[sensors.camera]\nframe_rate_hz = 30.0\n";
        let m = Airframe::from_toml_str(&text, "bad/iris.toml")
            .expect_err("refused")
            .to_string();
        assert_names(&m, "sensors.camera.frame_rate_hz");
    }

    /// The `[battery]` table: its own validation and unknown keys, named with their full path; missing
    /// keys take the defaults.
    #[test]
    fn battery_tables_name_file_and_field() {
        let text = iris_text().replace(
            "internal_resistance_ohm = 0.02",
            "internal_resistance_ohm = -0.02",
        );
        let m = Airframe::from_toml_str(&text, "bad/iris.toml")
            .expect_err("refused")
            .to_string();
        assert_eq!(
            m,
            "bad/iris.toml: field `battery.internal_resistance_ohm`: must be within 0..=10 Ohm, got -0.02"
        );
        let m = refused("cells = 4", "cells = 4\ncell = 4");
        assert_names(&m, "battery.cell");
        let m = refused("cells = 4", "cells = \"four\"");
        assert_names(&m, "battery.cells");
        let m = refused("[0.05, 3.61]", "[0.05, 9.0]");
        assert_names(&m, "battery.open_circuit_cell_v[1]");
        let start = iris_text()
            .find("[battery]")
            .expect("iris-x.toml has a [battery] table");
        let end = iris_text()[start..]
            .find("\n\n")
            .map_or(iris_text().len(), |n| start + n);
        let without = format!("{}{}", &iris_text()[..start], &iris_text()[end..]);
        let airframe =
            Airframe::from_toml_str(&without, "iris.toml").expect("loads without [battery]");
        assert_eq!(airframe.battery, BatteryConfig::default());
        assert_eq!(fixtures::iris_x().battery, BatteryConfig::default());
    }

    #[test]
    fn unreadable_and_invalid_toml_name_the_file() {
        let err = Airframe::load(Path::new("no/such/airframe.toml")).expect_err("missing file");
        assert!(
            err.to_string()
                .starts_with("no/such/airframe.toml: cannot read"),
            "{err}"
        );
        let err = Airframe::from_toml_str("name = \"x\"\nmass_kg = = 1", "broken.toml")
            .expect_err("syntax");
        let m = err.to_string();
        assert!(m.starts_with("broken.toml: line 2: invalid TOML"), "{m}");
    }
}
