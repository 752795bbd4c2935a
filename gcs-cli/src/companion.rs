//! The off-board computer a ground station plays for a firmware that has no camera of its own (PX4), as the
//! paper's ground computer did for its vehicle: the simulator's camera sightings of the mark, projected with
//! the autopilot's own attitude and rangefinder, put the mark into the autopilot's local frame, where the
//! position setpoints go, with the mark's velocity ([`MarkTracker`]) as their feed-forward; and while the
//! autopilot flies on attitude setpoints, a height hold sets the thrust. Pure functions of the [`Telemetry`];
//! [`crate::flight`] streams what they give.

use nalgebra::{UnitQuaternion, Vector3};
use vehicle_model::sensors::body_ray;

use crate::telemetry::Telemetry;

/// A sighting older than this (simulated) is not used: the mark has left the image, s.
pub const SIGHTING_TIMEOUT_S: f64 = 0.5;
/// Share of a sighting's innovation taken into the tracked position.
const TRACK_POSITION_GAIN: f64 = 0.25;
/// Share of a sighting's innovation (per second) taken into the tracked velocity.
const TRACK_VELOCITY_GAIN: f64 = 0.02;
/// Height hold on attitude setpoints: thrust per metre of height error.
const HEIGHT_GAIN_PER_M: f64 = 0.15;
/// Height hold on attitude setpoints: thrust per m/s of vertical speed.
const CLIMB_DAMPING_PER_M_S: f64 = 0.15;

/// Where the mark is in the autopilot's local NED frame, m (its z: the floor it lies on), from the latest
/// sighting, the autopilot's attitude (ATTITUDE), rangefinder (DISTANCE_SENSOR) and local position
/// (LOCAL_POSITION_NED); `None` when one is missing, the sighting is stale, or the ray does not meet the floor.
pub fn mark_in_local_frame(t: &Telemetry) -> Option<[f64; 3]> {
    let sighting = t.sighting?;
    if t.sim_time_s? - sighting.capture_time_s > SIGHTING_TIMEOUT_S {
        return None;
    }
    let attitude = t.attitude?;
    let q =
        UnitQuaternion::from_euler_angles(attitude.roll_rad, attitude.pitch_rad, attitude.yaw_rad);
    let height_m = t.range_m? * q.to_rotation_matrix()[(2, 2)];
    let ray_ned = q * body_ray(sighting.angles_rad.map(f64::tan));
    if ray_ned.z <= 1e-6 || height_m <= 0.0 {
        return None;
    }
    let rel: Vector3<f64> = ray_ned * (height_m / ray_ned.z);
    let local = t.local_pos_ned_m?;
    Some([local[0] + rel.x, local[1] + rel.y, local[2] + rel.z])
}

/// The mark followed over successive sightings: an alpha-beta filter of its horizontal position and velocity
/// in the autopilot's local frame (the velocity is the setpoints' feed-forward, so a moving mark is followed
/// without a lag; the slow wander of the autopilot's own frame stays in it too).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MarkTracker {
    /// Latest estimate: time (simulated s), position NED (m, z the floor's) and horizontal velocity (m/s).
    state: Option<(f64, [f64; 3], [f64; 2])>,
}

impl MarkTracker {
    /// Takes the mark seen at `time_s` at `mark_local_m` (from [`mark_in_local_frame`]); repeats of one
    /// sighting (the same time) are ignored.
    pub fn update(&mut self, time_s: f64, mark_local_m: [f64; 3]) {
        self.state = Some(match self.state {
            Some((then_s, pos, vel)) if time_s > then_s => {
                let dt = time_s - then_s;
                let predicted = [pos[0] + vel[0] * dt, pos[1] + vel[1] * dt];
                let innovation = [
                    mark_local_m[0] - predicted[0],
                    mark_local_m[1] - predicted[1],
                ];
                (
                    time_s,
                    [
                        predicted[0] + TRACK_POSITION_GAIN * innovation[0],
                        predicted[1] + TRACK_POSITION_GAIN * innovation[1],
                        mark_local_m[2],
                    ],
                    [
                        vel[0] + TRACK_VELOCITY_GAIN * innovation[0] / dt,
                        vel[1] + TRACK_VELOCITY_GAIN * innovation[1] / dt,
                    ],
                )
            }
            Some(state) => state,
            None => (time_s, mark_local_m, [0.0, 0.0]),
        });
    }

    /// The mark's position predicted at `time_s` (m) and its velocity (m/s), once it has been seen.
    pub fn at(&self, time_s: f64) -> Option<([f64; 3], [f64; 2])> {
        let (then_s, pos, vel) = self.state?;
        let dt = (time_s - then_s).clamp(0.0, SIGHTING_TIMEOUT_S);
        Some(([pos[0] + vel[0] * dt, pos[1] + vel[1] * dt, pos[2]], vel))
    }
}

/// The collective thrust (0..1) that holds the autopilot's local height at `z_hold_m` (NED) while it flies
/// on attitude setpoints: `hover_thrust` plus a proportional-derivative correction on its own estimate.
pub fn height_hold_thrust(t: &Telemetry, z_hold_m: f64, hover_thrust: f64) -> f64 {
    let (Some(pos), Some(vel)) = (t.local_pos_ned_m, t.local_vel_ned_m_s) else {
        return hover_thrust;
    };
    // NED: below the hold (z greater) or sinking (vz positive) needs more thrust.
    let thrust =
        hover_thrust + HEIGHT_GAIN_PER_M * (pos[2] - z_hold_m) + CLIMB_DAMPING_PER_M_S * vel[2];
    thrust.clamp(0.05, 0.95)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::{Euler, Sighting};

    fn seen(angles_rad: [f64; 2], attitude: Euler, range_m: f64, local: [f64; 3]) -> Telemetry {
        let mut t = Telemetry::new(false);
        t.sim_time_s = Some(10.0);
        t.sighting = Some(Sighting {
            capture_time_s: 9.96,
            angles_rad,
        });
        t.attitude = Some(attitude);
        t.range_m = Some(range_m);
        t.local_pos_ned_m = Some(local);
        t.local_vel_ned_m_s = Some([0.0; 3]);
        t
    }

    #[test]
    fn the_mark_lands_where_the_ray_meets_the_floor_in_the_local_frame() {
        // Level at 2 m, heading north: a mark 0.4 m right (east) and 0.2 m behind (south).
        let (tan_x, tan_y): (f64, f64) = (0.4 / 2.0, 0.2 / 2.0);
        let t = seen(
            [tan_x.atan(), tan_y.atan()],
            Euler::default(),
            2.0,
            [5.0, 1.0, -2.0],
        );
        let mark = mark_in_local_frame(&t).unwrap();
        for (got, want) in mark.iter().zip([4.8, 1.4, 0.0]) {
            assert!((got - want).abs() < 1e-9, "{mark:?}");
        }
        // Heading east, the same image: right is south, behind is west.
        let east = Euler {
            yaw_rad: std::f64::consts::FRAC_PI_2,
            ..Euler::default()
        };
        let t = seen([tan_x.atan(), tan_y.atan()], east, 2.0, [5.0, 1.0, -2.0]);
        let mark = mark_in_local_frame(&t).unwrap();
        for (got, want) in mark.iter().zip([4.6, 0.8, 0.0]) {
            assert!((got - want).abs() < 1e-9, "{mark:?}");
        }
    }

    #[test]
    fn a_stale_or_incomplete_sighting_gives_no_mark() {
        let mut t = seen([0.0, 0.0], Euler::default(), 1.5, [0.0, 0.0, -1.5]);
        assert!(mark_in_local_frame(&t).is_some());
        t.sim_time_s = Some(11.0);
        assert!(mark_in_local_frame(&t).is_none(), "stale");
        t.sim_time_s = Some(10.0);
        t.range_m = None;
        assert!(mark_in_local_frame(&t).is_none(), "no range");
    }

    #[test]
    fn the_tracker_learns_a_moving_marks_velocity_and_ignores_repeats() {
        let mut tracker = MarkTracker::default();
        assert_eq!(tracker.at(0.0), None);
        // 0.3 m/s north, seen at 25 Hz for 10 s.
        for k in 0..250 {
            let t = f64::from(k) * 0.04;
            tracker.update(t, [0.3 * t, 1.0, 0.1]);
            tracker.update(t, [99.0, 99.0, 99.0]);
        }
        let (pos, vel) = tracker.at(9.96).unwrap();
        assert!(
            (vel[0] - 0.3).abs() < 0.01 && vel[1].abs() < 0.01,
            "{vel:?}"
        );
        assert!(
            (pos[0] - 0.3 * 9.96).abs() < 0.02 && (pos[1] - 1.0).abs() < 1e-6,
            "{pos:?}"
        );
        assert_eq!(pos[2], 0.1);
        // Predicted ahead by its velocity, at most the sighting timeout's worth.
        let (ahead, _) = tracker.at(20.0).unwrap();
        assert!((ahead[0] - pos[0] - 0.3 * SIGHTING_TIMEOUT_S).abs() < 0.01);
    }

    #[test]
    fn the_height_hold_pushes_back_toward_the_hold() {
        let mut t = seen([0.0, 0.0], Euler::default(), 1.5, [0.0, 0.0, -1.4]);
        let low = height_hold_thrust(&t, -1.5, 0.5);
        assert!(low > 0.5, "{low}");
        t.local_pos_ned_m = Some([0.0, 0.0, -1.6]);
        assert!(height_hold_thrust(&t, -1.5, 0.5) < 0.5);
        t.local_pos_ned_m = Some([0.0, 0.0, -1.5]);
        t.local_vel_ned_m_s = Some([0.0, 0.0, 0.5]);
        assert!(height_hold_thrust(&t, -1.5, 0.5) > 0.5, "sinking");
        assert_eq!(height_hold_thrust(&Telemetry::default(), -1.5, 0.42), 0.42);
    }
}
