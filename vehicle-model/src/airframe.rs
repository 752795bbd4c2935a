//! Airframe parameters, loaded from a TOML file (see `fixtures/airframes/`).
//!
//! OWNER: physics helper — loading, validation with errors naming file and field, mixer, hover trim.

use nalgebra::Vector3;

use crate::ROTOR_COUNT;
use crate::sensors::SensorConfig;

/// Spin direction of a rotor, seen from above (looking down along body +z).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spin {
    /// Counter-clockwise seen from above: its drag torque yaws the body clockwise (+z FRD).
    Ccw,
    /// Clockwise seen from above: its drag torque yaws the body counter-clockwise (−z FRD).
    Cw,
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
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorParams {
    /// Time constant while speeding up, s.
    pub time_constant_up_s: f64,
    /// Time constant while slowing down, s.
    pub time_constant_down_s: f64,
    /// Gain K: steady-state rotor speed at command 1, rad/s.
    pub gain_rad_s: f64,
    /// Minimum rotor speed, rad/s.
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
}
