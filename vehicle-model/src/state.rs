//! The vehicle's true state, as the plant integrates it and as sensors see it.

use nalgebra::{UnitQuaternion, Vector3};

/// Number of rotors: the bench simulates quadrotors.
pub const ROTOR_COUNT: usize = 4;

/// Motor commands in output order (PX4's index order for the X airframe), each normalised to `[0, 1]`.
pub type MotorCommands = [f64; ROTOR_COUNT];

/// Integrated state of the rigid body and its rotors. Earth frame NED, body frame FRD, SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyState {
    /// Position of the centre of gravity in NED, m (z positive down; the floor is z = 0).
    pub pos_ned_m: Vector3<f64>,
    /// Velocity in NED, m/s.
    pub vel_ned_m_s: Vector3<f64>,
    /// Attitude: rotation from body FRD to earth NED.
    pub att_frd_to_ned: UnitQuaternion<f64>,
    /// Body angular rate in FRD, rad/s.
    pub rate_frd_rad_s: Vector3<f64>,
    /// Rotor speeds in output order, rad/s (always ≥ 0; spin direction comes from the airframe).
    pub rotor_speed_rad_s: [f64; ROTOR_COUNT],
}

impl Default for RigidBodyState {
    fn default() -> Self {
        Self {
            pos_ned_m: Vector3::zeros(),
            vel_ned_m_s: Vector3::zeros(),
            att_frd_to_ned: UnitQuaternion::identity(),
            rate_frd_rad_s: Vector3::zeros(),
            rotor_speed_rad_s: [0.0; ROTOR_COUNT],
        }
    }
}

/// Ground truth at one instant: the state plus the derived quantities sensors need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Simulated time since the vehicle was created or reset, s.
    pub time_s: f64,
    /// Integrated state.
    pub state: RigidBodyState,
    /// Acceleration of the centre of gravity in NED, m/s² (gravity included: free fall reads (0, 0, g)).
    pub accel_ned_m_s2: Vector3<f64>,
    /// Body angular acceleration in FRD, rad/s².
    pub ang_accel_frd_rad_s2: Vector3<f64>,
    /// Wind velocity at the vehicle in NED, m/s.
    pub wind_ned_m_s: Vector3<f64>,
    /// True while the vehicle rests on (or is pressed against) the floor.
    pub on_ground: bool,
}

impl Truth {
    /// Specific force the accelerometer measures, in FRD, m/s²: Rᵀ·(a − g·e_z). At rest level: (0, 0, −g).
    pub fn specific_force_frd_m_s2(&self, gravity_m_s2: f64) -> Vector3<f64> {
        self.state
            .att_frd_to_ned
            .inverse_transform_vector(&(self.accel_ned_m_s2 - Vector3::new(0.0, 0.0, gravity_m_s2)))
    }

    /// Roll, pitch, yaw in rad (Z-Y-X Tait–Bryan, as MAVLink's ATTITUDE reports them).
    pub fn euler_rad(&self) -> (f64, f64, f64) {
        self.state.att_frd_to_ned.euler_angles()
    }
}
