//! The moving ground target (the paper's remote-controlled UGV) carrying the camera's coloured mark.
//!
//! A [`TargetPath`] maps the distance travelled along it to a position; a [`GroundTarget`] advances that
//! distance at the path's speed while it runs. Positions are the mark's, in NED: the mark lies on the
//! target's top, so a path's z is the mark's height (0 = on the floor, −0.2 = 20 cm above it).
//!
//! Scenario files describe paths as TOML tables tagged by `kind`:
//! ```toml
//! [target]
//! kind = "circle"            # "parked" | "line" | "circle" | "waypoints"
//! centre_ned_m = [0.0, 0.0, 0.0]
//! radius_m = 1.0
//! speed_m_s = 0.3
//! ```

use nalgebra::Vector3;
use serde::Deserialize;

use crate::limits::{self, Range, number};

/// Where the target drives. Distances in m, speeds in m/s, positions NED in m.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TargetPath {
    /// Standing still.
    Parked {
        /// Mark position, NED, m.
        pos_ned_m: [f64; 3],
    },
    /// A straight line from `start_ned_m`, forever.
    Line {
        /// Start of the line, NED, m.
        start_ned_m: [f64; 3],
        /// Direction of travel, degrees from north towards east.
        heading_deg: f64,
        /// Speed along the line, m/s (negative drives backwards).
        speed_m_s: f64,
    },
    /// A horizontal circle, starting north of the centre and driving clockwise seen from above
    /// (north → east) at positive speed.
    Circle {
        /// Centre, NED, m (its z is the mark's).
        centre_ned_m: [f64; 3],
        /// Radius, m.
        radius_m: f64,
        /// Speed along the circle, m/s (negative drives anticlockwise).
        speed_m_s: f64,
    },
    /// Straight legs through the points in order at constant speed; stops at the last point unless looped.
    Waypoints {
        /// The points, NED, m (at least one).
        points_ned_m: Vec<[f64; 3]>,
        /// Speed along the legs, m/s.
        speed_m_s: f64,
        /// After the last point, drive back to the first and go round again. Default false.
        #[serde(default)]
        looped: bool,
    },
}

impl Default for TargetPath {
    /// Parked at the origin, on the floor.
    fn default() -> Self {
        TargetPath::Parked {
            pos_ned_m: [0.0; 3],
        }
    }
}

/// A path parameter out of its domain. Display: `target.radius_m: must be within 0.01..=10000 m, got 0`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("target.{field}: {reason}")]
pub struct TargetPathError {
    /// The offending key, e.g. `radius_m`.
    pub field: &'static str,
    /// What is wrong with its value.
    pub reason: String,
}

/// Checks that every value is within `range`.
fn check_range(field: &'static str, values: &[f64], range: &Range) -> Result<(), TargetPathError> {
    match values.iter().find(|value| !range.contains(**value)) {
        Some(value) => Err(TargetPathError {
            field,
            reason: format!("must be within {range}, got {}", number(*value)),
        }),
        None => Ok(()),
    }
}

/// Checks a point: each coordinate within [`limits::HORIZONTAL_OFFSET_M`] of home.
fn check_point(field: &'static str, point: &[f64; 3]) -> Result<(), TargetPathError> {
    check_range(field, point, &limits::HORIZONTAL_OFFSET_M)
}

impl TargetPath {
    /// Checks the path against the model's envelope ([`crate::limits`]): points within
    /// [`limits::HORIZONTAL_OFFSET_M`] of home, speeds within [`limits::TARGET_SPEED_M_S`], a line's heading
    /// within [`limits::HEADING_DEG`], a circle's radius within [`limits::TARGET_RADIUS_M`], waypoints not
    /// empty.
    pub fn validate(&self) -> Result<(), TargetPathError> {
        let speed =
            |speed_m_s: &f64| check_range("speed_m_s", &[*speed_m_s], &limits::TARGET_SPEED_M_S);
        match self {
            TargetPath::Parked { pos_ned_m } => check_point("pos_ned_m", pos_ned_m),
            TargetPath::Line {
                start_ned_m,
                heading_deg,
                speed_m_s,
            } => {
                check_point("start_ned_m", start_ned_m)?;
                check_range("heading_deg", &[*heading_deg], &limits::HEADING_DEG)?;
                speed(speed_m_s)
            }
            TargetPath::Circle {
                centre_ned_m,
                radius_m,
                speed_m_s,
            } => {
                check_point("centre_ned_m", centre_ned_m)?;
                check_range("radius_m", &[*radius_m], &limits::TARGET_RADIUS_M)?;
                speed(speed_m_s)
            }
            TargetPath::Waypoints {
                points_ned_m,
                speed_m_s,
                ..
            } => {
                if points_ned_m.is_empty() {
                    return Err(TargetPathError {
                        field: "points_ned_m",
                        reason: "must hold at least one point".to_string(),
                    });
                }
                points_ned_m
                    .iter()
                    .try_for_each(|point| check_point("points_ned_m", point))?;
                speed(speed_m_s)
            }
        }
    }

    /// Speed along the path, m/s (0 when parked).
    pub fn speed_m_s(&self) -> f64 {
        match self {
            TargetPath::Parked { .. } => 0.0,
            TargetPath::Line { speed_m_s, .. }
            | TargetPath::Circle { speed_m_s, .. }
            | TargetPath::Waypoints { speed_m_s, .. } => *speed_m_s,
        }
    }

    /// The same path at another speed (a parked target stays parked).
    pub fn with_speed(mut self, speed: f64) -> Self {
        match &mut self {
            TargetPath::Parked { .. } => {}
            TargetPath::Line { speed_m_s, .. }
            | TargetPath::Circle { speed_m_s, .. }
            | TargetPath::Waypoints { speed_m_s, .. } => *speed_m_s = speed,
        }
        self
    }

    /// Position and unit direction of travel (zero where the target cannot move) after `distance_m`.
    fn pose_at(&self, distance_m: f64) -> (Vector3<f64>, Vector3<f64>) {
        match self {
            TargetPath::Parked { pos_ned_m } => (Vector3::from(*pos_ned_m), Vector3::zeros()),
            TargetPath::Line {
                start_ned_m,
                heading_deg,
                ..
            } => {
                let (sin, cos) = heading_deg.to_radians().sin_cos();
                let direction = Vector3::new(cos, sin, 0.0);
                (
                    Vector3::from(*start_ned_m) + distance_m * direction,
                    direction,
                )
            }
            TargetPath::Circle {
                centre_ned_m,
                radius_m,
                ..
            } => {
                let (sin, cos) = (distance_m / radius_m).sin_cos();
                (
                    Vector3::from(*centre_ned_m) + *radius_m * Vector3::new(cos, sin, 0.0),
                    Vector3::new(-sin, cos, 0.0),
                )
            }
            TargetPath::Waypoints {
                points_ned_m,
                looped,
                ..
            } => waypoints_pose(points_ned_m, *looped, distance_m),
        }
    }
}

/// The legs of a waypoint path in order (with the closing leg when looped).
fn legs(
    points: &[[f64; 3]],
    looped: bool,
) -> impl Iterator<Item = (Vector3<f64>, Vector3<f64>)> + '_ {
    let closing = looped && points.len() > 1;
    let ends = points
        .iter()
        .skip(1)
        .chain(points.first().filter(|_| closing));
    points
        .iter()
        .zip(ends)
        .map(|(from, to)| (Vector3::from(*from), Vector3::from(*to)))
}

fn waypoints_pose(
    points: &[[f64; 3]],
    looped: bool,
    distance_m: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    let Some(first) = points.first() else {
        return (Vector3::zeros(), Vector3::zeros());
    };
    let total_m: f64 = legs(points, looped).map(|(a, b)| (b - a).norm()).sum();
    if total_m <= 0.0 {
        return (Vector3::from(*first), Vector3::zeros());
    }
    let mut remaining_m = if looped {
        distance_m.rem_euclid(total_m)
    } else if distance_m <= 0.0 {
        return (Vector3::from(*first), Vector3::zeros());
    } else {
        distance_m
    };
    for (from, to) in legs(points, looped) {
        let length_m = (to - from).norm();
        if remaining_m < length_m {
            let direction = (to - from) / length_m;
            return (from + remaining_m * direction, direction);
        }
        remaining_m -= length_m;
    }
    // Past the end of an open path: parked at the last point.
    let last = points.last().copied().unwrap_or(*first);
    (Vector3::from(last), Vector3::zeros())
}

/// The ground target: parked at its path's start until started; position and velocity are continuous in
/// time across stop/start and speed changes.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTarget {
    path: TargetPath,
    running: bool,
    /// Distance travelled along the path at `since_s`, m.
    travelled_m: f64,
    /// Time the current running (or stopped) stretch began, s.
    since_s: f64,
}

impl GroundTarget {
    /// A target at the start of `path`, not running.
    pub fn new(path: TargetPath) -> Self {
        Self {
            path,
            running: false,
            travelled_m: 0.0,
            since_s: 0.0,
        }
    }

    /// Starts driving at `time_s` from where the target stands (no effect if already running).
    pub fn start(&mut self, time_s: f64) {
        if !self.running {
            self.since_s = time_s;
            self.running = true;
        }
    }

    /// Stops at `time_s` where the target is then (no effect if already stopped).
    pub fn stop(&mut self, time_s: f64) {
        if self.running {
            self.travelled_m = self.distance_m(time_s);
            self.since_s = time_s;
            self.running = false;
        }
    }

    /// True while the target drives.
    pub fn is_running(&self) -> bool {
        self.running
    }

    /// Switches to `path` at `time_s`, from the new path's start (the position jumps there); keeps
    /// running or stopped as before.
    pub fn set_path(&mut self, path: TargetPath, time_s: f64) {
        self.path = path;
        self.travelled_m = 0.0;
        self.since_s = time_s;
    }

    /// Changes the speed at `time_s` without moving the target.
    pub fn set_speed_m_s(&mut self, speed_m_s: f64, time_s: f64) {
        self.travelled_m = self.distance_m(time_s);
        self.since_s = time_s;
        self.path = std::mem::take(&mut self.path).with_speed(speed_m_s);
    }

    /// The current path.
    pub fn path(&self) -> &TargetPath {
        &self.path
    }

    fn distance_m(&self, time_s: f64) -> f64 {
        if self.running {
            self.travelled_m + self.path.speed_m_s() * (time_s - self.since_s)
        } else {
            self.travelled_m
        }
    }

    /// Mark position at `time_s`, NED, m.
    pub fn position_ned_m(&self, time_s: f64) -> Vector3<f64> {
        self.path.pose_at(self.distance_m(time_s)).0
    }

    /// Target velocity at `time_s`, NED, m/s (zero while stopped or parked).
    pub fn velocity_ned_m_s(&self, time_s: f64) -> Vector3<f64> {
        if !self.running {
            return Vector3::zeros();
        }
        self.path.pose_at(self.distance_m(time_s)).1 * self.path.speed_m_s()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Vector3<f64>, b: Vector3<f64>) -> bool {
        (a - b).norm() < 1e-9
    }

    #[test]
    fn line_moves_at_its_speed_along_its_heading() {
        let mut target = GroundTarget::new(TargetPath::Line {
            start_ned_m: [1.0, 2.0, -0.2],
            heading_deg: 90.0,
            speed_m_s: 0.5,
        });
        assert!(close(
            target.position_ned_m(3.0),
            Vector3::new(1.0, 2.0, -0.2)
        ));
        assert!(!target.is_running());
        target.start(1.0);
        assert!(target.is_running());
        assert!(close(
            target.position_ned_m(5.0),
            Vector3::new(1.0, 4.0, -0.2)
        ));
        assert!(close(
            target.velocity_ned_m_s(5.0),
            Vector3::new(0.0, 0.5, 0.0)
        ));
    }

    #[test]
    fn stop_and_start_are_continuous() {
        let mut target = GroundTarget::new(TargetPath::Line {
            start_ned_m: [0.0; 3],
            heading_deg: 0.0,
            speed_m_s: 1.0,
        });
        target.start(0.0);
        target.stop(2.0);
        assert!(close(
            target.position_ned_m(2.0),
            Vector3::new(2.0, 0.0, 0.0)
        ));
        assert!(close(
            target.position_ned_m(10.0),
            Vector3::new(2.0, 0.0, 0.0)
        ));
        assert_eq!(target.velocity_ned_m_s(10.0), Vector3::zeros());
        target.start(10.0);
        assert!(close(
            target.position_ned_m(10.0),
            Vector3::new(2.0, 0.0, 0.0)
        ));
        assert!(close(
            target.position_ned_m(11.5),
            Vector3::new(3.5, 0.0, 0.0)
        ));
        target.set_speed_m_s(2.0, 11.5);
        assert!(close(
            target.position_ned_m(11.5),
            Vector3::new(3.5, 0.0, 0.0)
        ));
        assert!(close(
            target.position_ned_m(12.5),
            Vector3::new(5.5, 0.0, 0.0)
        ));
    }

    #[test]
    fn circle_keeps_its_radius_and_speed() {
        let mut target = GroundTarget::new(TargetPath::Circle {
            centre_ned_m: [1.0, -1.0, 0.0],
            radius_m: 2.0,
            speed_m_s: 0.4,
        });
        assert!(close(
            target.position_ned_m(0.0),
            Vector3::new(3.0, -1.0, 0.0)
        ));
        target.start(0.0);
        let centre = Vector3::new(1.0, -1.0, 0.0);
        for k in 0..100 {
            let t = 0.37 * f64::from(k);
            let offset = target.position_ned_m(t) - centre;
            assert!((offset.norm() - 2.0).abs() < 1e-9);
            let velocity = target.velocity_ned_m_s(t);
            assert!((velocity.norm() - 0.4).abs() < 1e-9);
            assert!(velocity.dot(&offset).abs() < 1e-9);
        }
        // Clockwise seen from above: from north of the centre it heads east.
        assert!(target.velocity_ned_m_s(0.0).y > 0.0);
        // A quarter turn (π·r/2 at 0.4 m/s) puts it east of the centre.
        let quarter_s = std::f64::consts::PI * 2.0 / 2.0 / 0.4;
        assert!(close(
            target.position_ned_m(quarter_s),
            Vector3::new(1.0, 1.0, 0.0)
        ));
    }

    #[test]
    fn waypoints_follow_the_legs_and_stop_or_loop() {
        let points = vec![[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 1.0, 0.0]];
        let mut open = GroundTarget::new(TargetPath::Waypoints {
            points_ned_m: points.clone(),
            speed_m_s: 1.0,
            looped: false,
        });
        open.start(0.0);
        assert!(close(open.position_ned_m(1.0), Vector3::new(1.0, 0.0, 0.0)));
        assert!(close(
            open.velocity_ned_m_s(1.0),
            Vector3::new(1.0, 0.0, 0.0)
        ));
        assert!(close(open.position_ned_m(2.5), Vector3::new(2.0, 0.5, 0.0)));
        assert!(close(
            open.velocity_ned_m_s(2.5),
            Vector3::new(0.0, 1.0, 0.0)
        ));
        assert!(close(
            open.position_ned_m(100.0),
            Vector3::new(2.0, 1.0, 0.0)
        ));
        assert_eq!(open.velocity_ned_m_s(100.0), Vector3::zeros());

        let mut looped = GroundTarget::new(TargetPath::Waypoints {
            points_ned_m: points,
            speed_m_s: 1.0,
            looped: true,
        });
        looped.start(0.0);
        // Perimeter 2 + 1 + √5; one lap later it is back where it started the lap.
        let lap_s = 3.0 + 5.0_f64.sqrt();
        assert!(close(
            looped.position_ned_m(lap_s + 1.0),
            Vector3::new(1.0, 0.0, 0.0)
        ));
        let closing = looped.velocity_ned_m_s(3.0 + 0.5 * 5.0_f64.sqrt());
        assert!(close(
            closing,
            Vector3::new(-2.0, -1.0, 0.0) / 5.0_f64.sqrt()
        ));
    }

    #[test]
    fn paths_parse_from_tagged_toml_and_validate() {
        let path: TargetPath = toml::from_str(
            "kind = \"line\"\nstart_ned_m = [0, 0, 0]\nheading_deg = 45\nspeed_m_s = 0.3\n",
        )
        .unwrap();
        assert_eq!(path.speed_m_s(), 0.3);
        let path: TargetPath = toml::from_str(
            "kind = \"waypoints\"\npoints_ned_m = [[0, 0, 0], [1, 0, 0]]\nspeed_m_s = 1\n",
        )
        .unwrap();
        assert_eq!(
            path,
            TargetPath::Waypoints {
                points_ned_m: vec![[0.0; 3], [1.0, 0.0, 0.0]],
                speed_m_s: 1.0,
                looped: false
            }
        );
        path.validate().unwrap();
        assert!(
            toml::from_str::<TargetPath>("kind = \"parked\"\npos_ned_m = [0, 0, 0]\nspeed = 1\n")
                .is_err()
        );
        assert!(toml::from_str::<TargetPath>("kind = \"spiral\"\n").is_err());

        let bad = TargetPath::Circle {
            centre_ned_m: [0.0; 3],
            radius_m: 0.0,
            speed_m_s: 1.0,
        };
        assert_eq!(
            bad.validate().unwrap_err().to_string(),
            "target.radius_m: must be within 0.01..=10000 m, got 0"
        );
        let parked_far = TargetPath::Parked {
            pos_ned_m: [1e30, 0.0, 0.0],
        };
        assert_eq!(
            parked_far.validate().unwrap_err().to_string(),
            "target.pos_ned_m: must be within -10000..=10000 m, got 1e30"
        );
        let empty = TargetPath::Waypoints {
            points_ned_m: vec![],
            speed_m_s: 1.0,
            looped: true,
        };
        assert_eq!(empty.validate().unwrap_err().field, "points_ned_m");
    }
}
