//! Attitude layer: PID on the SO(3) error, linearised by feedback of the rigid-body, gyroscopic and
//! blade-flapping terms.

use nalgebra::Vector3;

use super::gains::AttitudeGains;
use super::{AttitudeSetpoint, NavState, Pid, TorqueThrust};
use crate::{Airframe, ROTOR_COUNT, aero, rotor};

/// α_d = PID(e_R, ω_ref − ω) per body axis, τ = I·α_d + ω×(I·ω) + ω×h_r − M̂_flap.
///
/// e_R is the rotation vector (axis·angle) of q⁻¹⊗q_d, the shortest rotation from the current to the desired
/// attitude in body axes; its yaw part is clamped to `max_yaw_error_deg`. h_r = J_r·Σ Ωᵢ·(spin axis of rotor i)
/// uses the actuator layer's estimate of the rotor speeds; M̂_flap is the flapping moment the plant produces at
/// the estimated body velocity (still air assumed).
#[derive(Debug, Clone, PartialEq)]
pub struct AttitudeController {
    /// The airframe as the controller believes it to be (inertia, rotor inertia and spins, aerodynamics).
    airframe: Airframe,
    flapping_compensation: bool,
    max_yaw_error_rad: f64,
    pid: [Pid; 3],
}

impl AttitudeController {
    /// An attitude layer for this airframe with these gains.
    pub fn new(airframe: &Airframe, gains: &AttitudeGains) -> Self {
        Self {
            airframe: airframe.clone(),
            flapping_compensation: gains.flapping_compensation,
            max_yaw_error_rad: gains.max_yaw_error_deg.to_radians(),
            pid: [
                Pid::new(&gains.roll_pitch),
                Pid::new(&gains.roll_pitch),
                Pid::new(&gains.yaw),
            ],
        }
    }

    /// New gains in flight (the integrators keep what they learned, see [`Pid::set_gains`]).
    pub fn set_gains(&mut self, gains: &AttitudeGains) {
        self.flapping_compensation = gains.flapping_compensation;
        self.max_yaw_error_rad = gains.max_yaw_error_deg.to_radians();
        let [roll, pitch, yaw] = &mut self.pid;
        roll.set_gains(&gains.roll_pitch);
        pitch.set_gains(&gains.roll_pitch);
        yaw.set_gains(&gains.yaw);
    }

    /// One step: thrust passed through, body torques for the desired attitude.
    pub fn update(
        &mut self,
        nav: &NavState,
        setpoint: &AttitudeSetpoint,
        rotor_speed_rad_s: &[f64; ROTOR_COUNT],
        dt_s: f64,
    ) -> TorqueThrust {
        let error_rotation = nav.att_frd_to_ned.inverse() * setpoint.att_frd_to_ned;
        let mut error = error_rotation.scaled_axis();
        error.z = error
            .z
            .clamp(-self.max_yaw_error_rad, self.max_yaw_error_rad);
        // The rate reference is given in the desired body frame.
        let rate_error = error_rotation * setpoint.rate_frd_rad_s - nav.rate_frd_rad_s;
        let mut ang_acc = Vector3::zeros();
        for axis in 0..3 {
            ang_acc[axis] = self.pid[axis].update(error[axis], Some(rate_error[axis]), 0.0, dt_s);
        }
        let airframe = &self.airframe;
        let omega = nav.rate_frd_rad_s;
        let inertia = airframe.inertia_diag_kg_m2;
        let rotor_momentum = rotor::angular_momentum_frd(airframe, rotor_speed_rad_s);
        let mut torque = inertia.component_mul(&ang_acc)
            + omega.cross(&inertia.component_mul(&omega))
            + omega.cross(&rotor_momentum);
        if self.flapping_compensation {
            let thrust_n: f64 = rotor_speed_rad_s
                .iter()
                .map(|&w| rotor::thrust_n(airframe, w))
                .sum();
            // Still air assumed: the body velocity is the air-relative velocity.
            let vel_frd = nav
                .att_frd_to_ned
                .inverse_transform_vector(&nav.vel_ned_m_s);
            let tilt = aero::flapping(&airframe.aero, &vel_frd);
            torque -= aero::flapping_moment_frd_nm(&airframe.aero, thrust_n, &tilt);
        }
        TorqueThrust {
            thrust_n: setpoint.thrust_n,
            torque_frd_nm: torque,
        }
    }

    /// Empties the integrators.
    pub fn reset(&mut self) {
        self.pid.iter_mut().for_each(Pid::reset);
    }
}
