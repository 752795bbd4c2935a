//! A short history of the attitude and height estimates, so a camera sighting delivered late is projected
//! with the pose the vehicle had when the image was captured.

use nalgebra::UnitQuaternion;

/// Samples kept: half a second at 250 Hz (longer than any camera latency the bench models by default).
const LEN: usize = 128;

/// One estimated pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Pose {
    /// Time of the IMU sample it follows, s.
    pub time_s: f64,
    /// Attitude, body FRD → NED.
    pub att_frd_to_ned: UnitQuaternion<f64>,
    /// NED z above the floor, m.
    pub z_m: f64,
}

/// A fixed ring of the latest [`Pose`]s; never allocates.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct PoseHistory {
    poses: [Option<Pose>; LEN],
    newest: usize,
}

impl Default for PoseHistory {
    fn default() -> Self {
        Self {
            poses: [None; LEN],
            newest: LEN - 1,
        }
    }
}

impl PoseHistory {
    /// Appends the pose after an IMU sample (the oldest falls out).
    pub fn push(&mut self, pose: Pose) {
        self.newest = (self.newest + 1) % LEN;
        self.poses[self.newest] = Some(pose);
    }

    /// The newest pose at or before `time_s` (within `tolerance_s`); the oldest kept when `time_s` is older
    /// than the whole history, `None` when it is empty.
    pub fn at(&self, time_s: f64, tolerance_s: f64) -> Option<Pose> {
        let mut oldest = None;
        for age in 0..LEN {
            let Some(pose) = self.poses[(self.newest + LEN - age) % LEN] else {
                break;
            };
            if pose.time_s <= time_s + tolerance_s {
                return Some(pose);
            }
            oldest = Some(pose);
        }
        oldest
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(time_s: f64) -> Pose {
        Pose {
            time_s,
            att_frd_to_ned: UnitQuaternion::identity(),
            z_m: -time_s,
        }
    }

    #[test]
    fn finds_the_pose_at_a_past_time_and_keeps_only_the_latest() {
        let mut history = PoseHistory::default();
        assert_eq!(history.at(1.0, 0.0), None);
        for k in 0..300 {
            history.push(pose(f64::from(k) * 0.004));
        }
        assert_eq!(history.at(1.0, 1e-6).map(|p| p.time_s), Some(1.0));
        assert_eq!(history.at(1.001, 0.0).map(|p| p.time_s), Some(1.0));
        // Older than what is kept: the oldest kept, sample 300 - 128 = 172.
        assert_eq!(history.at(0.1, 0.0).map(|p| p.time_s), Some(172.0 * 0.004));
        assert_eq!(history.at(99.0, 0.0).map(|p| p.time_s), Some(299.0 * 0.004));
    }
}
