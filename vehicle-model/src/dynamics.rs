//! Newton–Euler rigid-body dynamics with the rotors' gyroscopic moment, ground contact and RK4.
//!
//! Body part (mass m, diagonal inertia I about the CoG), earth NED, body FRD, R = R(q) body → earth:
//! - m·v̇ = m·g·e_z + R·(F_thrust + F_rotor_drag + F_friction)
//! - I·ω̇ = M − ω × (I·ω), M = Σᵢ rᵢ × Tᵢ(−e_z) + Σᵢ sᵢ·d·Ωᵢ² e_z + M_flap + M_gyro
//! - q̇ = ½·q ⊗ (0, ω), ṗ = v
//!
//! Gyroscopic moment: the rotors' angular momentum relative to the body is h_r = J_r·Σᵢ Ωᵢ·(spin axis of i)
//! (CCW seen from above: axis −e_z, see [`crate::rotor`]). The total angular momentum I·ω + h_r changes, in
//! the rotating body frame, as I·ω̇ + ω × (I·ω + h_r) = M (rotor speeds' own change left out: that torque is
//! internal, motor against rotor), so the body feels M_gyro = −ω × h_r.
//!
//! Ground contact (floor at z = 0, the CoG on it when landed): at the start of a step the vehicle *rests* if
//! it is at or below the floor, not moving up, and the forces press it down (its free vertical acceleration
//! is ≥ 0). Resting, the normal force cancels the downward push and ground friction stops sliding and
//! spinning: velocity and rates are zero, the attitude settles level (yaw kept), and only the rotors evolve.
//! Otherwise the step is free flight; a free step that ends below the floor touches down (z = 0, at rest).
//! The contact mode is fixed for a whole step, so RK4 never integrates across the discontinuity.
//!
//! Air density: [`step_with_contact`] and [`rk4_step`] evaluate the ISA density (a `powf`) once per step, at
//! the height the step is halfway through (z + ½·ż·h), and hold it for the step's four stages and its
//! contact check. Held at the starting height instead, the error would be first order in the step (the
//! density changes by about 1e-4 per metre, so a fast climb or fall sees a slightly wrong drag for the
//! whole step); at the midpoint it is second order and below RK4's own error at 4 ms (see the step-accuracy
//! test, `vehicle/step_accuracy.rs`).

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::airframe::Airframe;
use crate::environment::Environment;
use crate::state::{ROTOR_COUNT, RigidBodyState};
use crate::{aero, rotor};

/// Every force and moment on the vehicle, term by term (for tests and docs). Body terms in FRD.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcesAndMoments {
    /// Total rotor thrust Σ b·Ωᵢ² along −z, FRD, N.
    pub thrust_frd_n: Vector3<f64>,
    /// Moment of the thrusts about the CoG, Σ rᵢ × Tᵢ(−e_z), FRD, N·m.
    pub thrust_moment_frd_nm: Vector3<f64>,
    /// Rotor reaction (drag) torques Σ sᵢ·d·Ωᵢ² about z, FRD, N·m.
    pub reaction_moment_frd_nm: Vector3<f64>,
    /// Blade-flapping moment, FRD, N·m.
    pub flapping_moment_frd_nm: Vector3<f64>,
    /// Rotor drag (horizontal part of the flapped thrust), FRD, N.
    pub rotor_drag_frd_n: Vector3<f64>,
    /// Air friction against the relative wind, FRD, N.
    pub friction_frd_n: Vector3<f64>,
    /// Gyroscopic moment of the rotors, −ω × h_r, FRD, N·m.
    pub gyro_moment_frd_nm: Vector3<f64>,
    /// Weight m·g·e_z, NED, N.
    pub gravity_ned_n: Vector3<f64>,
    /// Body-frame velocity relative to the air, FRD, m/s (what flapping and friction see).
    pub vel_air_frd_m_s: Vector3<f64>,
}

impl ForcesAndMoments {
    /// Sum of the body-frame forces (thrust, rotor drag, friction), FRD, N.
    pub fn body_force_frd_n(&self) -> Vector3<f64> {
        self.thrust_frd_n + self.rotor_drag_frd_n + self.friction_frd_n
    }

    /// Total force in NED, N: gravity + R·(body forces).
    pub fn total_force_ned_n(&self, att_frd_to_ned: &UnitQuaternion<f64>) -> Vector3<f64> {
        self.gravity_ned_n + att_frd_to_ned.transform_vector(&self.body_force_frd_n())
    }

    /// Total moment about the CoG, FRD, N·m.
    pub fn total_moment_frd_nm(&self) -> Vector3<f64> {
        self.thrust_moment_frd_nm
            + self.reaction_moment_frd_nm
            + self.flapping_moment_frd_nm
            + self.gyro_moment_frd_nm
    }
}

/// Forces and moments at a state, with the wind at the vehicle (NED, m/s). Air density from the
/// environment's ISA at the vehicle's height.
pub fn forces_and_moments(
    airframe: &Airframe,
    environment: &Environment,
    state: &RigidBodyState,
    wind_ned_m_s: &Vector3<f64>,
) -> ForcesAndMoments {
    let rho = environment.air_density_kg_m3(-state.pos_ned_m.z);
    forces_and_moments_at_density(airframe, environment, state, wind_ned_m_s, rho)
}

/// [`forces_and_moments`] with the air density given, kg/m³.
fn forces_and_moments_at_density(
    airframe: &Airframe,
    environment: &Environment,
    state: &RigidBodyState,
    wind_ned_m_s: &Vector3<f64>,
    air_density_kg_m3: f64,
) -> ForcesAndMoments {
    let mut thrust_total = 0.0;
    let mut thrust_moment = Vector3::zeros();
    let mut reaction = 0.0;
    for (geometry, &speed) in airframe.rotors.iter().zip(&state.rotor_speed_rad_s) {
        let thrust = rotor::thrust_n(airframe, speed);
        thrust_total += thrust;
        thrust_moment += geometry
            .position_frd_m
            .cross(&Vector3::new(0.0, 0.0, -thrust));
        reaction += rotor::reaction_torque_nm(airframe, geometry.spin, speed);
    }
    let vel_air_frd = state
        .att_frd_to_ned
        .inverse_transform_vector(&(state.vel_ned_m_s - wind_ned_m_s));
    let tilt = aero::flapping(&airframe.aero, &vel_air_frd);
    let h_r = rotor::angular_momentum_frd(airframe, &state.rotor_speed_rad_s);
    ForcesAndMoments {
        thrust_frd_n: Vector3::new(0.0, 0.0, -thrust_total),
        thrust_moment_frd_nm: thrust_moment,
        reaction_moment_frd_nm: Vector3::new(0.0, 0.0, reaction),
        flapping_moment_frd_nm: aero::flapping_moment_frd_nm(&airframe.aero, thrust_total, &tilt),
        rotor_drag_frd_n: aero::rotor_drag_frd_n(thrust_total, &tilt),
        friction_frd_n: aero::friction_frd_n(&airframe.aero, air_density_kg_m3, &vel_air_frd),
        gyro_moment_frd_nm: -state.rate_frd_rad_s.cross(&h_r),
        gravity_ned_n: Vector3::new(0.0, 0.0, airframe.mass_kg * environment.gravity_m_s2),
        vel_air_frd_m_s: vel_air_frd,
    }
}

/// Time derivative of the rigid-body part of the state in free flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derivative {
    /// ṗ, NED, m/s.
    pub vel_ned_m_s: Vector3<f64>,
    /// v̇, NED, m/s².
    pub accel_ned_m_s2: Vector3<f64>,
    /// q̇ = ½·q ⊗ (0, ω).
    pub att_rate: Quaternion<f64>,
    /// ω̇, FRD, rad/s².
    pub ang_accel_frd_rad_s2: Vector3<f64>,
}

/// Free-flight derivative at a state (rotor speeds as in the state).
pub fn derivative(
    airframe: &Airframe,
    environment: &Environment,
    state: &RigidBodyState,
    wind_ned_m_s: &Vector3<f64>,
) -> Derivative {
    let fm = forces_and_moments(airframe, environment, state, wind_ned_m_s);
    derivative_from(airframe, state, &fm)
}

/// The free-flight derivative at `state` given the forces and moments `fm` acting there.
fn derivative_from(
    airframe: &Airframe,
    state: &RigidBodyState,
    fm: &ForcesAndMoments,
) -> Derivative {
    let w = state.rate_frd_rad_s;
    let inertia = airframe.inertia_diag_kg_m2;
    let torque = fm.total_moment_frd_nm() - w.cross(&inertia.component_mul(&w));
    Derivative {
        vel_ned_m_s: state.vel_ned_m_s,
        accel_ned_m_s2: fm.total_force_ned_n(&state.att_frd_to_ned) / airframe.mass_kg,
        att_rate: state.att_frd_to_ned.quaternion() * Quaternion::from_imag(w) * 0.5,
        ang_accel_frd_rad_s2: torque.component_div(&inertia),
    }
}

/// True when the vehicle rests on the floor at this state: at or below z = 0, not moving up, and pressed
/// down (free vertical acceleration ≥ 0).
pub fn rests_on_ground(
    airframe: &Airframe,
    environment: &Environment,
    state: &RigidBodyState,
    wind_ned_m_s: &Vector3<f64>,
) -> bool {
    state.pos_ned_m.z >= 0.0
        && state.vel_ned_m_s.z >= 0.0
        && derivative(airframe, environment, state, wind_ned_m_s)
            .accel_ned_m_s2
            .z
            >= 0.0
}

/// [`rests_on_ground`] given the free derivative at `state`.
pub(crate) fn rests_given(state: &RigidBodyState, d: &Derivative) -> bool {
    state.pos_ned_m.z >= 0.0 && state.vel_ned_m_s.z >= 0.0 && d.accel_ned_m_s2.z >= 0.0
}

/// The state of a vehicle at rest on the floor where `state` is: z = 0, no velocity or rate, level with
/// its yaw kept. Rotor speeds unchanged.
pub fn settled_on_ground(state: &RigidBodyState) -> RigidBodyState {
    let (_, _, yaw) = state.att_frd_to_ned.euler_angles();
    RigidBodyState {
        pos_ned_m: Vector3::new(state.pos_ned_m.x, state.pos_ned_m.y, 0.0),
        vel_ned_m_s: Vector3::zeros(),
        att_frd_to_ned: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        rate_frd_rad_s: Vector3::zeros(),
        rotor_speed_rad_s: state.rotor_speed_rad_s,
    }
}

/// Rotor speeds `t_s` into a step towards constant targets (exact first-order solution).
fn rotor_speeds_after(
    airframe: &Airframe,
    start: &[f64; ROTOR_COUNT],
    targets: &[f64; ROTOR_COUNT],
    t_s: f64,
) -> [f64; ROTOR_COUNT] {
    std::array::from_fn(|i| rotor::speed_after(&airframe.motor, start[i], targets[i], t_s))
}

/// `state` moved along `d` for `h` seconds (one RK stage), rotor speeds as given.
fn stage(
    state: &RigidBodyState,
    d: &Derivative,
    h: f64,
    rotor_speed_rad_s: [f64; ROTOR_COUNT],
) -> RigidBodyState {
    RigidBodyState {
        pos_ned_m: state.pos_ned_m + d.vel_ned_m_s * h,
        vel_ned_m_s: state.vel_ned_m_s + d.accel_ned_m_s2 * h,
        att_frd_to_ned: UnitQuaternion::new_normalize(
            state.att_frd_to_ned.quaternion() + d.att_rate * h,
        ),
        rate_frd_rad_s: state.rate_frd_rad_s + d.ang_accel_frd_rad_s2 * h,
        rotor_speed_rad_s,
    }
}

/// One classical RK4 step of free flight over `h_s`, the rotors approaching `rotor_targets_rad_s` along
/// their exact first-order solution, wind held constant; the quaternion is renormalised.
/// Air density held at the starting height for the whole step.
pub fn rk4_step(
    airframe: &Airframe,
    environment: &Environment,
    state: &RigidBodyState,
    wind_ned_m_s: &Vector3<f64>,
    rotor_targets_rad_s: &[f64; ROTOR_COUNT],
    h_s: f64,
) -> RigidBodyState {
    let step = Rk4Step::new(airframe, environment, wind_ned_m_s, state, h_s);
    step.from(state, &step.derivative(state), rotor_targets_rad_s, h_s)
}

/// The air density an RK4 step of `h_s` from `state` holds, kg/m³: the ISA density at the height the
/// step is halfway through, z + ½·ż·h (a second-order estimate of the step's mean density).
fn step_air_density_kg_m3(environment: &Environment, state: &RigidBodyState, h_s: f64) -> f64 {
    environment.air_density_kg_m3(-(state.pos_ned_m.z + 0.5 * h_s * state.vel_ned_m_s.z))
}

/// What an RK4 step holds constant: the airframe, the environment, the wind and the air density.
struct Rk4Step<'a> {
    airframe: &'a Airframe,
    environment: &'a Environment,
    wind_ned_m_s: &'a Vector3<f64>,
    air_density_kg_m3: f64,
}

impl<'a> Rk4Step<'a> {
    /// What a step of `h_s` from `state` holds constant, its air density from
    /// [`step_air_density_kg_m3`].
    fn new(
        airframe: &'a Airframe,
        environment: &'a Environment,
        wind_ned_m_s: &'a Vector3<f64>,
        state: &RigidBodyState,
        h_s: f64,
    ) -> Self {
        Self {
            airframe,
            environment,
            wind_ned_m_s,
            air_density_kg_m3: step_air_density_kg_m3(environment, state, h_s),
        }
    }

    /// The free derivative at `state`.
    fn derivative(&self, state: &RigidBodyState) -> Derivative {
        let fm = forces_and_moments_at_density(
            self.airframe,
            self.environment,
            state,
            self.wind_ned_m_s,
            self.air_density_kg_m3,
        );
        derivative_from(self.airframe, state, &fm)
    }

    /// One RK4 step from `state`, whose derivative `k1` is already known.
    fn from(
        &self,
        state: &RigidBodyState,
        k1: &Derivative,
        rotor_targets_rad_s: &[f64; ROTOR_COUNT],
        h_s: f64,
    ) -> RigidBodyState {
        let airframe = self.airframe;
        let start = &state.rotor_speed_rad_s;
        let mid_rotors = rotor_speeds_after(airframe, start, rotor_targets_rad_s, 0.5 * h_s);
        let end_rotors = rotor_speeds_after(airframe, start, rotor_targets_rad_s, h_s);
        let f = |s: &RigidBodyState| self.derivative(s);
        let k1 = *k1;
        let k2 = f(&stage(state, &k1, 0.5 * h_s, mid_rotors));
        let k3 = f(&stage(state, &k2, 0.5 * h_s, mid_rotors));
        let k4 = f(&stage(state, &k3, h_s, end_rotors));
        let w = h_s / 6.0;
        RigidBodyState {
            pos_ned_m: state.pos_ned_m
                + (k1.vel_ned_m_s + 2.0 * (k2.vel_ned_m_s + k3.vel_ned_m_s) + k4.vel_ned_m_s) * w,
            vel_ned_m_s: state.vel_ned_m_s
                + (k1.accel_ned_m_s2
                    + 2.0 * (k2.accel_ned_m_s2 + k3.accel_ned_m_s2)
                    + k4.accel_ned_m_s2)
                    * w,
            att_frd_to_ned: UnitQuaternion::new_normalize(
                state.att_frd_to_ned.quaternion()
                    + (k1.att_rate + (k2.att_rate + k3.att_rate) * 2.0 + k4.att_rate) * w,
            ),
            rate_frd_rad_s: state.rate_frd_rad_s
                + (k1.ang_accel_frd_rad_s2
                    + 2.0 * (k2.ang_accel_frd_rad_s2 + k3.ang_accel_frd_rad_s2)
                    + k4.ang_accel_frd_rad_s2)
                    * w,
            rotor_speed_rad_s: end_rotors,
        }
    }
}

/// One step with ground contact: resting → settle (only the rotors evolve); else free RK4, then touch down
/// if the step ended below the floor. Returns the new state.
pub fn step_with_contact(
    airframe: &Airframe,
    environment: &Environment,
    state: &RigidBodyState,
    wind_ned_m_s: &Vector3<f64>,
    rotor_targets_rad_s: &[f64; ROTOR_COUNT],
    h_s: f64,
) -> RigidBodyState {
    let step = Rk4Step::new(airframe, environment, wind_ned_m_s, state, h_s);
    // The contact check's derivative is the first RK4 stage's.
    let k1 = step.derivative(state);
    if rests_given(state, &k1) {
        let mut next = settled_on_ground(state);
        next.rotor_speed_rad_s =
            rotor_speeds_after(airframe, &state.rotor_speed_rad_s, rotor_targets_rad_s, h_s);
        return next;
    }
    let next = step.from(state, &k1, rotor_targets_rad_s, h_s);
    if next.pos_ned_m.z > 0.0 {
        settled_on_ground(&next)
    } else {
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::airframe::fixtures;

    fn hovering(airframe: &Airframe, environment: &Environment) -> RigidBodyState {
        RigidBodyState {
            pos_ned_m: Vector3::new(0.0, 0.0, -10.0),
            rotor_speed_rad_s: [airframe.hover_speed_rad_s(environment.gravity_m_s2); ROTOR_COUNT],
            ..RigidBodyState::default()
        }
    }

    /// Must-show 5 (gyroscopic): M_gyro = −ω × h_r with h_r = J_r·Σ Ωᵢ·(spin axis), CCW axis −z.
    #[test]
    fn gyroscopic_moment_sign_magnitude_and_zero() {
        let airframe = fixtures::iris_x();
        let env = Environment::default();
        let j = airframe.rotor_inertia_kg_m2;
        let omega = 700.0;
        let calm = Vector3::zeros();
        // Only output 0 (CCW: momentum up, −z) spinning.
        let mut state = hovering(&airframe, &env);
        state.rotor_speed_rad_s = [omega, 0.0, 0.0, 0.0];
        // Rolling right (p > 0): the rotor's momentum tips right, the body is pushed nose-down: −J·Ω·p about y.
        state.rate_frd_rad_s = Vector3::new(2.0, 0.0, 0.0);
        let m = forces_and_moments(&airframe, &env, &state, &calm).gyro_moment_frd_nm;
        assert!(
            (m - Vector3::new(0.0, -j * omega * 2.0, 0.0)).norm() < 1e-15,
            "{m}"
        );
        // Pitching up (q > 0): +J·Ω·q about x.
        state.rate_frd_rad_s = Vector3::new(0.0, 3.0, 0.0);
        let m = forces_and_moments(&airframe, &env, &state, &calm).gyro_moment_frd_nm;
        assert!(
            (m - Vector3::new(j * omega * 3.0, 0.0, 0.0)).norm() < 1e-15,
            "{m}"
        );
        // A CW rotor reverses it.
        state.rotor_speed_rad_s = [0.0, 0.0, omega, 0.0];
        let m = forces_and_moments(&airframe, &env, &state, &calm).gyro_moment_frd_nm;
        assert!(
            (m - Vector3::new(-j * omega * 3.0, 0.0, 0.0)).norm() < 1e-15,
            "{m}"
        );
        // Zero without rates, with balanced rotors, or with a pure yaw rate (ω ∥ h_r).
        state.rate_frd_rad_s = Vector3::zeros();
        assert_eq!(
            forces_and_moments(&airframe, &env, &state, &calm).gyro_moment_frd_nm,
            Vector3::zeros()
        );
        state.rate_frd_rad_s = Vector3::new(1.0, -2.0, 0.5);
        state.rotor_speed_rad_s = [omega; 4];
        assert_eq!(
            forces_and_moments(&airframe, &env, &state, &calm).gyro_moment_frd_nm,
            Vector3::zeros()
        );
        state.rate_frd_rad_s = Vector3::new(0.0, 0.0, 4.0);
        state.rotor_speed_rad_s = [omega, 0.0, 0.0, 0.0];
        assert_eq!(
            forces_and_moments(&airframe, &env, &state, &calm).gyro_moment_frd_nm,
            Vector3::zeros()
        );
    }

    /// The gyroscopic term enters the body's angular acceleration: ω̇_y = −J_r·Ω·p / I_yy (no thrust here).
    #[test]
    fn gyroscopic_moment_drives_the_body() {
        let mut airframe = fixtures::iris_x();
        airframe.thrust_coeff_n_per_rad2_s2 = 0.0;
        airframe.drag_coeff_nm_per_rad2_s2 = 0.0;
        let env = Environment::default();
        let mut state = hovering(&airframe, &env);
        state.rotor_speed_rad_s = [800.0, 0.0, 0.0, 0.0];
        state.rate_frd_rad_s = Vector3::new(0.5, 0.0, 0.0);
        let d = derivative(&airframe, &env, &state, &Vector3::zeros());
        let expected = -airframe.rotor_inertia_kg_m2 * 800.0 * 0.5 / airframe.inertia_diag_kg_m2.y;
        assert!(
            (d.ang_accel_frd_rad_s2.y - expected).abs() < 1e-12,
            "{}",
            d.ang_accel_frd_rad_s2
        );
        assert!(d.ang_accel_frd_rad_s2.x.abs() < 1e-15);
    }

    /// Must-show 5 (flapping), through the whole force model: a head wind flaps the disks like forward flight.
    #[test]
    fn flapping_from_air_relative_velocity() {
        let airframe = fixtures::iris_x();
        let env = Environment::default();
        let state = hovering(&airframe, &env);
        let thrust = airframe.mass_kg * env.gravity_m_s2;
        // Wind blowing south at 3 m/s on a vehicle at rest = flying north at 3 m/s in still air.
        let head_wind = forces_and_moments(&airframe, &env, &state, &Vector3::new(-3.0, 0.0, 0.0));
        let flying = forces_and_moments(
            &airframe,
            &env,
            &RigidBodyState {
                vel_ned_m_s: Vector3::new(3.0, 0.0, 0.0),
                ..state
            },
            &Vector3::zeros(),
        );
        assert_eq!(head_wind, flying);
        let a = airframe.aero.flapping_coeff_rad_per_m_s * 3.0;
        let m_y = thrust * airframe.aero.rotor_height_m * a.sin()
            + airframe.aero.flapping_stiffness_nm_per_rad * a;
        let fm = head_wind.flapping_moment_frd_nm;
        assert!(
            (fm.y - m_y).abs() < 1e-12 && fm.y > 0.0 && fm.x == 0.0,
            "{fm}"
        );
        assert!((head_wind.rotor_drag_frd_n.x + thrust * a.sin()).abs() < 1e-12);
        assert!(head_wind.friction_frd_n.x < 0.0);
        // Still air, at rest: no flapping, no rotor drag, no friction.
        let still = forces_and_moments(&airframe, &env, &state, &Vector3::zeros());
        assert_eq!(still.flapping_moment_frd_nm, Vector3::zeros());
        assert_eq!(still.rotor_drag_frd_n, Vector3::zeros());
        assert_eq!(still.friction_frd_n, Vector3::zeros());
    }

    /// Must-show 7: for both shipped airframes, speeding up one side's rotors gives the expected moment sign
    /// on each axis (+: nose up / right roll / yaw right; 0: none), yaw from the spin directions; the force
    /// model agrees with the mixer.
    #[test]
    fn one_side_faster_gives_the_expected_moments() {
        let env = Environment::default();
        // (rotors raised, expected sign of [Mx, My, Mz]); None: not asserted (iris's arms are not symmetric
        // between front and rear, 0.22 vs 0.20 m, so a diagonal pair also rolls a little).
        type Case = (&'static str, [usize; 2], usize, [Option<f64>; 3]);
        let cases: [(&str, Vec<Case>); 2] = [
            (
                "iris-x",
                vec![
                    ("front", [0, 2], 2, [Some(0.0), Some(1.0), Some(0.0)]),
                    ("rear", [1, 3], 2, [Some(0.0), Some(-1.0), Some(0.0)]),
                    ("right", [0, 3], 2, [Some(-1.0), Some(0.0), Some(0.0)]),
                    ("left", [1, 2], 2, [Some(1.0), Some(0.0), Some(0.0)]),
                    ("ccw", [0, 1], 2, [None, Some(0.0), Some(1.0)]),
                    ("cw", [2, 3], 2, [None, Some(0.0), Some(-1.0)]),
                ],
            ),
            (
                "paper-plus",
                vec![
                    ("front", [0, 0], 1, [Some(0.0), Some(1.0), Some(1.0)]),
                    ("right", [1, 1], 1, [Some(-1.0), Some(0.0), Some(-1.0)]),
                    ("rear", [2, 2], 1, [Some(0.0), Some(-1.0), Some(1.0)]),
                    ("left", [3, 3], 1, [Some(1.0), Some(0.0), Some(-1.0)]),
                    ("ccw", [0, 2], 2, [Some(0.0), Some(0.0), Some(1.0)]),
                    ("cw", [1, 3], 2, [Some(0.0), Some(0.0), Some(-1.0)]),
                ],
            ),
        ];
        for (name, list) in cases {
            let airframe = Airframe::load(&fixtures::path(name)).expect("fixture loads");
            let base = hovering(&airframe, &env);
            for (side, raised, count, expected) in list {
                let mut state = base;
                for &i in &raised[..count] {
                    state.rotor_speed_rad_s[i] *= 1.1;
                }
                let fm = forces_and_moments(&airframe, &env, &state, &Vector3::zeros());
                let m = fm.total_moment_frd_nm();
                for axis in 0..3 {
                    match expected[axis] {
                        Some(0.0) => {
                            assert!(m[axis].abs() < 1e-12, "{name} {side}: axis {axis} {m}")
                        }
                        Some(sign) => {
                            assert!(m[axis] * sign > 1e-4, "{name} {side}: axis {axis} {m}")
                        }
                        None => {}
                    }
                }
                let w2 = nalgebra::Vector4::from(state.rotor_speed_rad_s.map(|w| w * w));
                let mixed = airframe.mixer() * w2;
                assert!((mixed[0] + fm.thrust_frd_n.z).abs() < 1e-9);
                assert!(
                    (mixed.fixed_rows::<3>(1) - m).norm() < 1e-12,
                    "{name} {side}: mixer {mixed}"
                );
            }
        }
    }

    /// Steady level flight at `speed_m_s` north in still air: the pitch and equal rotor speed at which the
    /// world-frame force vanishes (Newton on the two unknowns; the moment is the controller's to balance).
    fn level_flight_trim(airframe: &Airframe, env: &Environment, speed_m_s: f64) -> (f64, f64) {
        let residual = |pitch: f64, omega: f64| {
            let state = RigidBodyState {
                pos_ned_m: Vector3::new(0.0, 0.0, -10.0),
                vel_ned_m_s: Vector3::new(speed_m_s, 0.0, 0.0),
                att_frd_to_ned: UnitQuaternion::from_euler_angles(0.0, pitch, 0.0),
                rate_frd_rad_s: Vector3::zeros(),
                rotor_speed_rad_s: [omega; ROTOR_COUNT],
            };
            let f = forces_and_moments(airframe, env, &state, &Vector3::zeros());
            let total = f.total_force_ned_n(&state.att_frd_to_ned);
            nalgebra::Vector2::new(total.x, total.z)
        };
        let mut x = nalgebra::Vector2::new(0.0, airframe.hover_speed_rad_s(env.gravity_m_s2));
        for _ in 0..50 {
            let r = residual(x[0], x[1]);
            let (dp, dw) = (1e-7, 1e-4);
            let jacobian = nalgebra::Matrix2::from_columns(&[
                (residual(x[0] + dp, x[1]) - r) / dp,
                (residual(x[0], x[1] + dw) - r) / dw,
            ]);
            x -= jacobian.try_inverse().expect("regular jacobian") * r;
        }
        assert!(residual(x[0], x[1]).norm() < 1e-9, "trim did not converge");
        (x[0], x[1])
    }

    /// The calibration target: the Iris-like quad trims near 0.2 rad nose-down at 5 m/s forward.
    #[test]
    fn iris_trims_near_0_2_rad_at_5_m_s() {
        let airframe = fixtures::iris_x();
        let env = Environment::default();
        let (pitch, omega) = level_flight_trim(&airframe, &env, 5.0);
        assert!((pitch + 0.2).abs() < 0.03, "trim pitch {pitch} rad");
        assert!(omega < airframe.motor.max_speed_rad_s);
        // Without flapping and friction there is nothing to lean against: level.
        let mut bare = airframe.clone();
        bare.aero.flapping_coeff_rad_per_m_s = 0.0;
        bare.aero.drag_area_frd_m2 = Vector3::zeros();
        assert!(level_flight_trim(&bare, &env, 5.0).0.abs() < 1e-9);
    }
}
