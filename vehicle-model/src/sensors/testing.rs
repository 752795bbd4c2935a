//! Test helpers: truths built by hand.

use nalgebra::{UnitQuaternion, Vector3};

use crate::state::{RigidBodyState, Truth};

/// A vehicle at rest at `pos_ned_m` with attitude `att_frd_to_ned`, rotors stopped, at `time_s`.
pub(super) fn truth_at(
    time_s: f64,
    pos_ned_m: Vector3<f64>,
    att_frd_to_ned: UnitQuaternion<f64>,
) -> Truth {
    Truth {
        time_s,
        state: RigidBodyState {
            pos_ned_m,
            att_frd_to_ned,
            ..RigidBodyState::default()
        },
        accel_ned_m_s2: Vector3::zeros(),
        ang_accel_frd_rad_s2: Vector3::zeros(),
        wind_ned_m_s: Vector3::zeros(),
        on_ground: pos_ned_m.z >= 0.0,
    }
}

/// Roll, pitch, yaw in degrees as an attitude.
pub(super) fn attitude_deg(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll.to_radians(), pitch.to_radians(), yaw.to_radians())
}
