//! Position layer: PID with acceleration feedforward, linearised by feedback into thrust and attitude.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use super::gains::PositionGains;
use super::{AttitudeSetpoint, NavState, Pid, PositionSetpoint};

/// a_d = acc_ref + PID(p_ref − p, v_ref − v) per NED axis; f = m·(a_d − g·e_z); U₁ = |f|; body z along −f.
///
/// Limits, in priority order: the thrust never falls below `min_thrust_fraction`·m·g (nor exceeds the
/// rotors' usable maximum), the vertical demand is kept, and the horizontal part is cut to the tilt limit and
/// to what the maximum thrust leaves.
#[derive(Debug, Clone, PartialEq)]
pub struct PositionController {
    mass_kg: f64,
    gravity_m_s2: f64,
    /// Collective thrust with every rotor at its top speed, N (the thrust fractions' reference).
    top_thrust_n: f64,
    max_thrust_n: f64,
    min_thrust_n: f64,
    tan_max_tilt: f64,
    pid: [Pid; 3],
}

impl PositionController {
    /// A position layer for a vehicle of this mass with this thrust ceiling (N, before the gains' fraction).
    pub fn new(mass_kg: f64, max_thrust_n: f64, gains: &PositionGains, gravity_m_s2: f64) -> Self {
        Self {
            mass_kg,
            gravity_m_s2,
            top_thrust_n: max_thrust_n,
            max_thrust_n: gains.max_thrust_fraction * max_thrust_n,
            min_thrust_n: gains.min_thrust_fraction * mass_kg * gravity_m_s2,
            tan_max_tilt: gains.max_tilt_deg.to_radians().tan(),
            pid: [
                Pid::new(&gains.horizontal),
                Pid::new(&gains.horizontal),
                Pid::new(&gains.vertical),
            ],
        }
    }

    /// New gains and limits in flight (the integrators keep what they learned, see [`Pid::set_gains`]).
    pub fn set_gains(&mut self, gains: &PositionGains) {
        self.max_thrust_n = gains.max_thrust_fraction * self.top_thrust_n;
        self.min_thrust_n = gains.min_thrust_fraction * self.mass_kg * self.gravity_m_s2;
        self.tan_max_tilt = gains.max_tilt_deg.to_radians().tan();
        let [north, east, down] = &mut self.pid;
        north.set_gains(&gains.horizontal);
        east.set_gains(&gains.horizontal);
        down.set_gains(&gains.vertical);
    }

    /// One step: the attitude setpoint (desired attitude, zero rate feedforward, thrust) for the reference.
    pub fn update(
        &mut self,
        nav: &NavState,
        setpoint: &PositionSetpoint,
        dt_s: f64,
    ) -> AttitudeSetpoint {
        let pos_error = setpoint.pos_ned_m - nav.pos_ned_m;
        let vel_error = setpoint.vel_ned_m_s - nav.vel_ned_m_s;
        let mut acc = Vector3::zeros();
        for axis in 0..3 {
            acc[axis] = self.pid[axis].update(
                pos_error[axis],
                Some(vel_error[axis]),
                setpoint.acc_ned_m_s2[axis],
                dt_s,
            );
        }
        let force = self.limit(self.mass_kg * (acc - Vector3::new(0.0, 0.0, self.gravity_m_s2)));
        let thrust_n = force.norm();
        AttitudeSetpoint {
            att_frd_to_ned: attitude_from_thrust_direction(&(-force / thrust_n), setpoint.yaw_rad),
            rate_frd_rad_s: Vector3::zeros(),
            thrust_n,
        }
    }

    /// Applies the thrust and tilt limits to the desired thrust vector f (NED, N; upward thrust has f_z < 0).
    fn limit(&self, force: Vector3<f64>) -> Vector3<f64> {
        let up = (-force.z).clamp(self.min_thrust_n, self.max_thrust_n);
        let horizontal = force.xy();
        let max_horizontal =
            (up * self.tan_max_tilt).min((self.max_thrust_n.powi(2) - up * up).max(0.0).sqrt());
        let norm = horizontal.norm();
        let horizontal = if norm > max_horizontal {
            horizontal * (max_horizontal / norm)
        } else {
            horizontal
        };
        Vector3::new(horizontal.x, horizontal.y, -up)
    }

    /// Empties the integrators.
    pub fn reset(&mut self) {
        self.pid.iter_mut().for_each(Pid::reset);
    }
}

/// The attitude whose body z axis points along `body_z_ned` (unit, NED) with heading `yaw_rad`: body x is the
/// heading direction projected onto the plane normal to body z.
pub fn attitude_from_thrust_direction(
    body_z_ned: &Vector3<f64>,
    yaw_rad: f64,
) -> UnitQuaternion<f64> {
    let heading = Vector3::new(yaw_rad.cos(), yaw_rad.sin(), 0.0);
    let y = body_z_ned.cross(&heading);
    // Body z horizontal along the heading cannot happen within the tilt limit; keep east as a fallback.
    let y = y
        .try_normalize(1e-9)
        .unwrap_or_else(|| Vector3::new(-yaw_rad.sin(), yaw_rad.cos(), 0.0));
    let x = y.cross(body_z_ned);
    let matrix = Matrix3::from_columns(&[x, y, *body_z_ned]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(matrix))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Gains;

    fn controller() -> PositionController {
        PositionController::new(
            1.5,
            4.0 * 5.84e-6 * 1100f64.powi(2),
            &Gains::default().position,
            9.81,
        )
    }

    fn nav_at(pos: Vector3<f64>) -> NavState {
        NavState {
            pos_ned_m: pos,
            vel_ned_m_s: Vector3::zeros(),
            att_frd_to_ned: UnitQuaternion::identity(),
            rate_frd_rad_s: Vector3::zeros(),
        }
    }

    #[test]
    fn hover_is_level_with_weight_thrust() {
        let mut c = controller();
        let sp = c.update(
            &nav_at(Vector3::zeros()),
            &PositionSetpoint::hold(Vector3::zeros(), 0.0),
            0.004,
        );
        assert!((sp.thrust_n - 1.5 * 9.81).abs() < 1e-9);
        assert!(sp.att_frd_to_ned.angle() < 1e-9);
        let sp = c.update(
            &nav_at(Vector3::zeros()),
            &PositionSetpoint::hold(Vector3::zeros(), 1.0),
            0.004,
        );
        let (roll, pitch, yaw) = sp.att_frd_to_ned.euler_angles();
        assert!(roll.abs() < 1e-9 && pitch.abs() < 1e-9 && (yaw - 1.0).abs() < 1e-9);
    }

    #[test]
    fn feedforward_acceleration_tilts_toward_it() {
        let mut c = controller();
        let mut sp = PositionSetpoint::hold(Vector3::zeros(), 0.0);
        sp.acc_ned_m_s2 = Vector3::new(1.0, 0.0, 0.0);
        let att = c.update(&nav_at(Vector3::zeros()), &sp, 0.004);
        let (roll, pitch, _) = att.att_frd_to_ned.euler_angles();
        // North acceleration: nose down (negative pitch) by atan(a/g).
        assert!((pitch + (1.0f64 / 9.81).atan()).abs() < 1e-9 && roll.abs() < 1e-9);
        assert!((att.thrust_n - 1.5 * (1.0f64 + 9.81 * 9.81).sqrt()).abs() < 1e-9);
        sp.acc_ned_m_s2 = Vector3::new(0.0, 1.0, 0.0);
        let (roll, _, _) = c
            .update(&nav_at(Vector3::zeros()), &sp, 0.004)
            .att_frd_to_ned
            .euler_angles();
        assert!(roll > 0.0, "east acceleration rolls right");
    }

    #[test]
    fn tilt_and_thrust_are_limited() {
        let mut c = controller();
        // Far away north and below the setpoint: the tilt limit holds, thrust stays within its band.
        let att = c.update(
            &nav_at(Vector3::new(-50.0, 0.0, 50.0)),
            &PositionSetpoint::hold(Vector3::zeros(), 0.0),
            0.004,
        );
        let tilt = (att.att_frd_to_ned * Vector3::z()).z.acos();
        assert!(tilt <= 30f64.to_radians() + 1e-9, "tilt {tilt}");
        assert!(att.thrust_n <= 0.9 * 4.0 * 5.84e-6 * 1100f64.powi(2) + 1e-9);
        // Far above: the vertical output limit, and with a wider one the thrust floor.
        let att = c.update(
            &nav_at(Vector3::new(0.0, 0.0, -50.0)),
            &PositionSetpoint::hold(Vector3::zeros(), 0.0),
            0.004,
        );
        assert!((att.thrust_n - 1.5 * (9.81 - 6.0)).abs() < 1e-9);
        let mut gains = Gains::default().position;
        gains.vertical.output_limit = 20.0;
        let mut c = PositionController::new(1.5, 25.0, &gains, 9.81);
        let att = c.update(
            &nav_at(Vector3::new(0.0, 0.0, -50.0)),
            &PositionSetpoint::hold(Vector3::zeros(), 0.0),
            0.004,
        );
        assert!((att.thrust_n - 0.2 * 1.5 * 9.81).abs() < 1e-9);
    }
}
