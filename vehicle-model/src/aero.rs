//! Aerodynamics: blade flapping (moment and rotor drag) and air friction, from the body's air-relative velocity.
//!
//! Flapping: with the body-frame air-relative velocity (u, v, w), the rotor disks tilt back by a_lon = k_f·u and
//! sideways by a_lat = k_f·v. The total thrust T, tilted by a and applied at the rotor plane h above the CoG,
//! has a horizontal part F = (−T·sin a_lon, −T·sin a_lat) (rotor drag) whose moment about the CoG is
//! r × F with r = (0, 0, −h): (−T·h·sin a_lat, +T·h·sin a_lon, 0). With the hub stiffness k_β:
//! M_y = +(T·h·sin a_lon + k_β·a_lon) (nose up when flying forward), M_x = −(T·h·sin a_lat + k_β·a_lat)
//! (left roll when flying right).
//!
//! Friction: F = −½·ρ·(C·A)ᵢ·|v_rel|·v_rel,ᵢ per body axis i.

use nalgebra::Vector3;

use crate::airframe::AeroParams;

/// Rotor disk tilt from blade flapping, rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flapping {
    /// Longitudinal tilt (back, for forward motion): k_f·u.
    pub lon_rad: f64,
    /// Lateral tilt (to the left, for rightward motion): k_f·v.
    pub lat_rad: f64,
}

/// Disk tilt for a body-frame air-relative velocity (m/s, FRD).
pub fn flapping(aero: &AeroParams, vel_air_frd_m_s: &Vector3<f64>) -> Flapping {
    Flapping {
        lon_rad: aero.flapping_coeff_rad_per_m_s * vel_air_frd_m_s.x,
        lat_rad: aero.flapping_coeff_rad_per_m_s * vel_air_frd_m_s.y,
    }
}

/// Flapping moment on the body, FRD, N·m, for total thrust `thrust_n`.
pub fn flapping_moment_frd_nm(aero: &AeroParams, thrust_n: f64, tilt: &Flapping) -> Vector3<f64> {
    let h = aero.rotor_height_m;
    let k_beta = aero.flapping_stiffness_nm_per_rad;
    Vector3::new(
        -(thrust_n * h * tilt.lat_rad.sin() + k_beta * tilt.lat_rad),
        thrust_n * h * tilt.lon_rad.sin() + k_beta * tilt.lon_rad,
        0.0,
    )
}

/// Rotor drag: the horizontal part of the tilted thrust, FRD, N.
pub fn rotor_drag_frd_n(thrust_n: f64, tilt: &Flapping) -> Vector3<f64> {
    Vector3::new(
        -thrust_n * tilt.lon_rad.sin(),
        -thrust_n * tilt.lat_rad.sin(),
        0.0,
    )
}

/// Air friction, FRD, N: −½·ρ·(C·A)ᵢ·|v_rel|·v_rel,ᵢ.
pub fn friction_frd_n(
    aero: &AeroParams,
    air_density_kg_m3: f64,
    vel_air_frd_m_s: &Vector3<f64>,
) -> Vector3<f64> {
    -0.5 * air_density_kg_m3
        * vel_air_frd_m_s.norm()
        * aero.drag_area_frd_m2.component_mul(vel_air_frd_m_s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::airframe::fixtures;

    /// Flapping moment: the equation's sign and magnitude on each axis, zero without horizontal air speed.
    #[test]
    fn flapping_moment_sign_magnitude_and_zero() {
        let aero = fixtures::iris_x().aero;
        let (k_f, k_beta, h) = (
            aero.flapping_coeff_rad_per_m_s,
            aero.flapping_stiffness_nm_per_rad,
            aero.rotor_height_m,
        );
        let thrust = 14.7;
        // Forward 3 m/s: nose-up moment only.
        let tilt = flapping(&aero, &Vector3::new(3.0, 0.0, 0.0));
        let m = flapping_moment_frd_nm(&aero, thrust, &tilt);
        let expected = thrust * h * (3.0 * k_f).sin() + k_beta * 3.0 * k_f;
        assert!(
            m.y > 0.0 && (m.y - expected).abs() < 1e-12 * expected,
            "{m}"
        );
        assert_eq!((m.x, m.z), (0.0, 0.0));
        // Right 2 m/s: left roll (negative) only.
        let tilt = flapping(&aero, &Vector3::new(0.0, 2.0, 0.0));
        let m = flapping_moment_frd_nm(&aero, thrust, &tilt);
        let expected = thrust * h * (2.0 * k_f).sin() + k_beta * 2.0 * k_f;
        assert!(
            m.x < 0.0 && (m.x + expected).abs() < 1e-12 * expected,
            "{m}"
        );
        assert_eq!((m.y, m.z), (0.0, 0.0));
        // Vertical motion or none: no flapping.
        for v in [Vector3::zeros(), Vector3::new(0.0, 0.0, -4.0)] {
            let tilt = flapping(&aero, &v);
            assert_eq!(
                flapping_moment_frd_nm(&aero, thrust, &tilt),
                Vector3::zeros()
            );
            assert_eq!(rotor_drag_frd_n(thrust, &tilt), Vector3::zeros());
        }
    }

    /// The moment equals r × F of the rotor drag applied at the rotor plane, plus the hub stiffness term.
    #[test]
    fn flapping_moment_is_the_moment_of_the_tilted_thrust() {
        let aero = fixtures::paper_plus().aero;
        let thrust = 9.8;
        let tilt = flapping(&aero, &Vector3::new(2.5, -1.5, 0.3));
        let arm = Vector3::new(0.0, 0.0, -aero.rotor_height_m);
        let lever = arm.cross(&rotor_drag_frd_n(thrust, &tilt));
        let stiffness =
            aero.flapping_stiffness_nm_per_rad * Vector3::new(-tilt.lat_rad, tilt.lon_rad, 0.0);
        let m = flapping_moment_frd_nm(&aero, thrust, &tilt);
        assert!(
            (m - (lever + stiffness)).norm() < 1e-14,
            "{m} vs {}",
            lever + stiffness
        );
    }

    #[test]
    fn friction_opposes_motion_quadratically() {
        let aero = fixtures::iris_x().aero;
        let v = Vector3::new(4.0, 0.0, 0.0);
        let f = friction_frd_n(&aero, 1.2, &v);
        assert!((f.x + 0.5 * 1.2 * aero.drag_area_frd_m2.x * 16.0).abs() < 1e-12);
        let f2 = friction_frd_n(&aero, 1.2, &(2.0 * v));
        assert!((f2.x - 4.0 * f.x).abs() < 1e-12);
        assert_eq!(
            friction_frd_n(&aero, 1.2, &Vector3::zeros()),
            Vector3::zeros()
        );
    }
}
