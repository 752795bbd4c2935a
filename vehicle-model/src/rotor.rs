//! The rotors: first-order actuator dynamic, thrust and reaction torque per rotor, and the rotors' angular
//! momentum (for the gyroscopic moment).
//!
//! Actuator: ω̇ = (ω_target − ω)/T with ω_target = clamp(K·u·V/V_nominal, ω_min, ω_max) for u > 0 and 0
//! for u = 0 (motor off; V/V_nominal the battery's terminal over its nominal voltage, [`crate::battery`]),
//! T = T_up while speeding up and T_down while slowing down. With the command held over a step the
//! target is constant and ω approaches it monotonically, so the step has the exact solution
//! ω(t) = ω_target + (ω₀ − ω_target)·e^(−t/T) ([`speed_after`]): exact for any step length, unconditionally
//! stable, and the RK4 stages of the rigid body read it at their own times.
//!
//! Spin convention (see [`Spin`]): a rotor turning counter-clockwise seen from above spins about −z FRD (up);
//! its reaction torque on the body is +d·ω² about z. Its angular momentum in the body is J_r·ω·(−e_z).

use nalgebra::Vector3;

use crate::ROTOR_COUNT;
use crate::airframe::{Airframe, MotorParams, Spin};

/// A motor command made safe: clamped to `[0, 1]`, non-finite values read as 0 (motor off).
pub fn sanitize_command(u: f64) -> f64 {
    if u.is_finite() {
        u.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// Steady-state speed a command aims at, rad/s: 0 for u ≤ 0, else K·u·s clamped to the motor's speed
/// limits, s = V / V_nominal the supply's terminal voltage over the voltage K was measured at (the pack's
/// nominal voltage): the ESC switches the pack's voltage, so the speed follows it.
pub fn speed_target_rad_s(motor: &MotorParams, u: f64, supply_fraction: f64) -> f64 {
    let u = sanitize_command(u);
    if u <= 0.0 {
        0.0
    } else {
        (motor.gain_rad_s * u * supply_fraction).clamp(motor.min_speed_rad_s, motor.max_speed_rad_s)
    }
}

/// Time constant that applies on the way from `speed` to `target`, s.
pub fn time_constant_s(motor: &MotorParams, speed_rad_s: f64, target_rad_s: f64) -> f64 {
    if target_rad_s > speed_rad_s {
        motor.time_constant_up_s
    } else {
        motor.time_constant_down_s
    }
}

/// Rotor speed `t_s` after a speed `speed_rad_s`, the target held constant: the exact first-order solution.
pub fn speed_after(motor: &MotorParams, speed_rad_s: f64, target_rad_s: f64, t_s: f64) -> f64 {
    let tau = time_constant_s(motor, speed_rad_s, target_rad_s);
    let speed = target_rad_s + (speed_rad_s - target_rad_s) * (-t_s / tau).exp();
    speed.clamp(0.0, motor.max_speed_rad_s)
}

/// Rotor acceleration ω̇ = (ω_target − ω)/T, rad/s².
pub fn speed_rate_rad_s2(motor: &MotorParams, speed_rad_s: f64, target_rad_s: f64) -> f64 {
    (target_rad_s - speed_rad_s) / time_constant_s(motor, speed_rad_s, target_rad_s)
}

/// Thrust of one rotor, N (along body −z): b·ω².
pub fn thrust_n(airframe: &Airframe, speed_rad_s: f64) -> f64 {
    airframe.thrust_coeff_n_per_rad2_s2 * speed_rad_s * speed_rad_s
}

/// Shaft power one rotor takes, W: its drag torque times its speed, d·ω³.
pub fn shaft_power_w(airframe: &Airframe, speed_rad_s: f64) -> f64 {
    airframe.drag_coeff_nm_per_rad2_s2 * speed_rad_s.abs().powi(3)
}

/// Reaction (drag) torque of one rotor on the body about +z FRD, N·m: s·d·ω² (s = +1 CCW, −1 CW).
pub fn reaction_torque_nm(airframe: &Airframe, spin: Spin, speed_rad_s: f64) -> f64 {
    spin.sign() * airframe.drag_coeff_nm_per_rad2_s2 * speed_rad_s * speed_rad_s
}

/// Unit vector of a rotor's angular velocity in FRD: CCW seen from above is up (−z), CW is down (+z).
pub fn spin_axis_frd(spin: Spin) -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -spin.sign())
}

/// Angular momentum of the rotors relative to the body, in FRD, N·m·s: h_r = J_r·Σᵢ Ωᵢ·(spin axis of i).
pub fn angular_momentum_frd(
    airframe: &Airframe,
    speeds_rad_s: &[f64; ROTOR_COUNT],
) -> Vector3<f64> {
    airframe
        .rotors
        .iter()
        .zip(speeds_rad_s)
        .map(|(rotor, &speed)| spin_axis_frd(rotor.spin) * (airframe.rotor_inertia_kg_m2 * speed))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::airframe::fixtures;

    #[test]
    fn commands_are_clamped_and_non_finite_is_off() {
        assert_eq!(sanitize_command(1.7), 1.0);
        assert_eq!(sanitize_command(-0.3), 0.0);
        assert_eq!(sanitize_command(f64::NAN), 0.0);
        assert_eq!(sanitize_command(f64::INFINITY), 0.0);
        let motor = fixtures::iris_x().motor;
        assert_eq!(speed_target_rad_s(&motor, 0.0, 1.0), 0.0);
        assert_eq!(speed_target_rad_s(&motor, 0.01, 1.0), motor.min_speed_rad_s);
        assert_eq!(speed_target_rad_s(&motor, 0.5, 1.0), 0.5 * motor.gain_rad_s);
        assert_eq!(speed_target_rad_s(&motor, 3.0, 1.0), motor.max_speed_rad_s);
    }

    /// The top speed follows the supply voltage: at 90 % of V_full full command reaches 90 % of K, and
    /// the hover speed needs a command larger by 1/0.9.
    #[test]
    fn top_speed_follows_the_supply_voltage() {
        let motor = fixtures::iris_x().motor;
        assert_eq!(speed_target_rad_s(&motor, 1.0, 0.9), 0.9 * motor.gain_rad_s);
        let hover = 793.0;
        let u_full = hover / motor.gain_rad_s;
        assert!((speed_target_rad_s(&motor, u_full / 0.9, 0.9) - hover).abs() < 1e-9);
        assert!(speed_target_rad_s(&motor, u_full, 0.9) < hover);
    }

    #[test]
    fn exact_solution_satisfies_the_differential_equation() {
        let motor = fixtures::iris_x().motor;
        for (w0, target) in [(0.0, 800.0), (900.0, 300.0)] {
            let t = 0.004;
            let dt = 1e-7;
            let numeric = (speed_after(&motor, w0, target, t + dt)
                - speed_after(&motor, w0, target, t - dt))
                / (2.0 * dt);
            let w = speed_after(&motor, w0, target, t);
            let exact = speed_rate_rad_s2(&motor, w, target);
            assert!(
                (numeric - exact).abs() < 1e-5 * exact.abs(),
                "{numeric} vs {exact}"
            );
        }
    }

    /// Spin convention: CCW from above has angular velocity up (−z FRD) and yaws the body +z.
    #[test]
    fn spin_axis_and_reaction_torque_signs() {
        let airframe = fixtures::iris_x();
        assert_eq!(spin_axis_frd(Spin::Ccw), Vector3::new(0.0, 0.0, -1.0));
        assert_eq!(spin_axis_frd(Spin::Cw), Vector3::new(0.0, 0.0, 1.0));
        assert!(reaction_torque_nm(&airframe, Spin::Ccw, 500.0) > 0.0);
        assert!(reaction_torque_nm(&airframe, Spin::Cw, 500.0) < 0.0);
        // Only the CCW rotors (outputs 0 and 1) turning: momentum points up, 2·J_r·Ω.
        let h = angular_momentum_frd(&airframe, &[500.0, 500.0, 0.0, 0.0]);
        assert!(
            (h - Vector3::new(0.0, 0.0, -2.0 * airframe.rotor_inertia_kg_m2 * 500.0)).norm()
                < 1e-15
        );
        // Balanced: no net momentum.
        assert_eq!(
            angular_momentum_frd(&airframe, &[500.0; 4]),
            Vector3::zeros()
        );
    }
}
