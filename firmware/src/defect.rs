//! Deliberate defects, for proving that a ground station's checks catch a broken controller: the kind of
//! sign error a wrong axis convention plants in a real flight stack. A firmware with one does not fly; the
//! checks then run with the vehicle held and must say which axis is wrong.

use nalgebra::Vector3;
use vehicle_model::control::NavState;

/// A sign error in the position loop's feedback on one axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Defect {
    /// North position and velocity feedback sign-flipped: displaced north, it tilts to fly further north.
    FlipNorth,
    /// Height feedback sign-flipped: held low, it lowers the thrust.
    FlipAltitude,
}

impl Defect {
    /// The NED axis the defect flips (0 north, 2 down).
    fn axis(self) -> usize {
        match self {
            Defect::FlipNorth => 0,
            Defect::FlipAltitude => 2,
        }
    }

    /// The estimate as the defective position loop sees it: on the flipped axis the position mirrored about
    /// the setpoint (so the error changes sign) and the velocity negated; attitude and rates untouched.
    pub fn distort(self, nav: &NavState, setpoint_ned_m: &Vector3<f64>) -> NavState {
        let axis = self.axis();
        let mut seen = *nav;
        seen.pos_ned_m[axis] = 2.0 * setpoint_ned_m[axis] - nav.pos_ned_m[axis];
        seen.vel_ned_m_s[axis] = -nav.vel_ned_m_s[axis];
        seen
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::UnitQuaternion;

    use super::*;

    #[test]
    fn a_flipped_axis_reverses_its_error_and_velocity_only() {
        let nav = NavState {
            pos_ned_m: Vector3::new(1.3, -0.4, -1.2),
            vel_ned_m_s: Vector3::new(0.2, 0.1, -0.3),
            att_frd_to_ned: UnitQuaternion::from_euler_angles(0.1, 0.0, 0.5),
            rate_frd_rad_s: Vector3::new(0.01, 0.02, 0.03),
        };
        let setpoint = Vector3::new(1.0, -0.5, -1.5);
        let seen = Defect::FlipNorth.distort(&nav, &setpoint);
        assert!(
            (seen.pos_ned_m.x - 0.7).abs() < 1e-12,
            "error +0.3 seen as −0.3"
        );
        assert_eq!(seen.vel_ned_m_s.x, -0.2);
        assert_eq!(
            (seen.pos_ned_m.yz(), seen.vel_ned_m_s.yz()),
            (nav.pos_ned_m.yz(), nav.vel_ned_m_s.yz())
        );
        assert_eq!(
            (seen.att_frd_to_ned, seen.rate_frd_rad_s),
            (nav.att_frd_to_ned, nav.rate_frd_rad_s)
        );
        let seen = Defect::FlipAltitude.distort(&nav, &setpoint);
        assert!((seen.pos_ned_m.z + 1.8).abs() < 1e-12);
        assert_eq!(seen.vel_ned_m_s.z, 0.3);
        assert_eq!(seen.pos_ned_m.xy(), nav.pos_ned_m.xy());
    }
}
