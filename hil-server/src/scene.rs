//! The run's 3D scene for Foxglove: the frame tree (`/tf`) and the scene entities (`/scene`), built from the
//! airframe's file and the truth. The recording thread ([`crate::record`]) steps a [`Scene`] with every
//! truth record and writes what it returns to the recording and the live view alike.
//!
//! Frames ([`FrameTransforms`], parent → child):
//!
//! | frame | parent | what |
//! |---|---|---|
//! | `world` | — | z up: x east, y north (ENU), origin at home; Foxglove's grid lies on the ground |
//! | `ned` | `world` | the simulator's NED frame, same origin (a fixed rotation) |
//! | `base_link` | `ned` | the body, FRD (x forward, y right, z down), at the centre of gravity |
//! | `rotor_N` | `base_link` | rotor N (output order) at its hub, turned about the body z by its spin angle |
//!
//! Entities ([`SceneUpdate`], by id): `airframe` (body and arms from the hub positions, a nose arrow),
//! `rotor_N` (its disc and a blade that turns with the rotor at its simulated speed, blue counter-clockwise,
//! green clockwise), `thrust` (an arrow up from each hub, [`THRUST_ARROW_M`] long at hover thrust), `target`
//! (the ground target's platform and its mark), `trail` (where the vehicle was over the last
//! [`TRAIL_POINTS`] × [`TRAIL_PERIOD_NS`]), and `hold` while the hand holds the vehicle (the held pose, the
//! hand's arm above it and a label; deleted on release).

use std::collections::VecDeque;

use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms,
    LinePrimitive, Pose, SceneEntity, SceneEntityDeletion, SceneUpdate, TextPrimitive,
    line_primitive, scene_entity_deletion,
};
use nalgebra::{UnitQuaternion, Vector3};
use vehicle_model::airframe::{RotorGeometry, Spin};
use vehicle_model::{Airframe, Hold, ROTOR_COUNT, Truth};

use crate::record::format::{quaternion, timestamp, vector3};

/// The z-up world frame (ENU) the 3D view displays.
pub const WORLD_FRAME: &str = "world";
/// The simulator's NED frame.
pub const NED_FRAME: &str = "ned";
/// The body frame (FRD).
pub const BODY_FRAME: &str = "base_link";

/// Simulated time between two scene frames (`/tf` and `/scene`), ns: 50 Hz, the ground stations' truth
/// rate.
pub const SCENE_PERIOD_NS: u64 = 20_000_000;
/// Simulated time between two points of the trail, ns.
pub const TRAIL_PERIOD_NS: u64 = 200_000_000;
/// Points of the trail (30 s at [`TRAIL_PERIOD_NS`]).
pub const TRAIL_POINTS: usize = 150;
/// Simulated time between two sendings of the entities that never change (airframe, rotors), ns: a viewer
/// that connects later has them within this time.
pub const STATIC_PERIOD_NS: u64 = 1_000_000_000;
/// Length of a thrust arrow at hover thrust (a quarter of the weight), m.
pub const THRUST_ARROW_M: f64 = 0.3;
/// Side of the ground target's platform, m.
pub const PLATFORM_SIDE_M: f64 = 0.6;

/// Rotor `i`'s frame.
pub fn rotor_frame(i: usize) -> String {
    format!("rotor_{i}")
}

/// One frame of the scene: the frame tree and the entities that changed.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneFrame {
    /// Every frame's transform from its parent.
    pub transforms: FrameTransforms,
    /// Entities added, replaced or deleted.
    pub update: SceneUpdate,
}

/// The scene's state between truth records: rotor angles, the trail, what was sent when.
#[derive(Debug, Clone)]
pub struct Scene {
    rotors: [RotorGeometry; ROTOR_COUNT],
    rotor_radius_m: f64,
    hover_thrust_n: f64,
    thrust_coeff_n_per_rad2_s2: f64,
    mark_diameter_m: f64,
    /// Each rotor's angle about the body z, rad, integrated from its speed.
    rotor_angle_rad: [f64; ROTOR_COUNT],
    last_time_s: Option<f64>,
    next_frame_ns: u64,
    next_trail_ns: u64,
    next_static_ns: u64,
    trail_ned_m: VecDeque<Vector3<f64>>,
    holding: bool,
}

impl Scene {
    /// The scene of `airframe` (its rotor hubs, spins, thrust coefficient, mass and camera mark).
    pub fn new(airframe: &Airframe, gravity_m_s2: f64) -> Scene {
        Scene {
            rotors: airframe.rotors,
            rotor_radius_m: rotor_radius_m(&airframe.rotors),
            hover_thrust_n: airframe.mass_kg * gravity_m_s2 / ROTOR_COUNT as f64,
            thrust_coeff_n_per_rad2_s2: airframe.thrust_coeff_n_per_rad2_s2,
            mark_diameter_m: airframe.sensors.camera.mark_diameter_m,
            rotor_angle_rad: [0.0; ROTOR_COUNT],
            last_time_s: None,
            next_frame_ns: 0,
            next_trail_ns: 0,
            next_static_ns: 0,
            trail_ned_m: VecDeque::with_capacity(TRAIL_POINTS),
            holding: false,
        }
    }

    /// Takes the truth at `log_ns` (the recording's time), the mark's position (NED, m) and the hand's hold,
    /// if any: turns the rotors on, and every [`SCENE_PERIOD_NS`] returns a frame.
    pub fn step(
        &mut self,
        log_ns: u64,
        truth: &Truth,
        target_ned_m: &Vector3<f64>,
        hold: Option<&Hold>,
    ) -> Option<SceneFrame> {
        // A fresh clock (the firmware restarted) goes back in time: no turn then.
        let dt_s = self
            .last_time_s
            .map_or(0.0, |last| (truth.time_s - last).max(0.0));
        self.last_time_s = Some(truth.time_s);
        for (i, rotor) in self.rotors.iter().enumerate() {
            // The rotor turns at −sign·Ω about the body z (counter-clockwise seen from above is −z FRD).
            let turn = -rotor.spin.sign() * truth.state.rotor_speed_rad_s[i] * dt_s;
            self.rotor_angle_rad[i] =
                (self.rotor_angle_rad[i] + turn).rem_euclid(std::f64::consts::TAU);
        }
        if log_ns < self.next_frame_ns {
            return None;
        }
        self.next_frame_ns = log_ns + SCENE_PERIOD_NS;
        let stamp = Some(timestamp(log_ns));
        let mut entities = vec![self.thrust(truth), self.target(target_ned_m)];
        if log_ns >= self.next_trail_ns {
            self.next_trail_ns = log_ns + TRAIL_PERIOD_NS;
            if self.trail_ned_m.len() == TRAIL_POINTS {
                self.trail_ned_m.pop_front();
            }
            self.trail_ned_m.push_back(truth.state.pos_ned_m);
            entities.push(self.trail());
        }
        if log_ns >= self.next_static_ns {
            self.next_static_ns = log_ns + STATIC_PERIOD_NS;
            entities.push(self.airframe());
            entities.extend((0..ROTOR_COUNT).map(|i| self.rotor(i)));
        }
        let mut deletions = Vec::new();
        match hold {
            Some(hold) => {
                self.holding = true;
                entities.push(self.hold(hold));
            }
            None if self.holding => {
                self.holding = false;
                deletions.push(SceneEntityDeletion {
                    timestamp: stamp,
                    r#type: scene_entity_deletion::Type::MatchingId as i32,
                    id: "hold".into(),
                });
            }
            None => {}
        }
        for entity in &mut entities {
            entity.timestamp = stamp;
        }
        Some(SceneFrame {
            transforms: self.transforms(log_ns, truth),
            update: SceneUpdate {
                deletions,
                entities,
            },
        })
    }

    fn transforms(&self, log_ns: u64, truth: &Truth) -> FrameTransforms {
        let transform =
            |parent: &str, child: String, translation: Vector3<f64>, rotation| FrameTransform {
                timestamp: Some(timestamp(log_ns)),
                parent_frame_id: parent.into(),
                child_frame_id: child,
                translation: Some(vector3(&translation)),
                rotation: Some(quaternion(&rotation)),
            };
        let mut transforms = vec![
            transform(
                WORLD_FRAME,
                NED_FRAME.into(),
                Vector3::zeros(),
                ned_to_world(),
            ),
            transform(
                NED_FRAME,
                BODY_FRAME.into(),
                truth.state.pos_ned_m,
                truth.state.att_frd_to_ned,
            ),
        ];
        for (i, rotor) in self.rotors.iter().enumerate() {
            transforms.push(transform(
                BODY_FRAME,
                rotor_frame(i),
                rotor.position_frd_m,
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.rotor_angle_rad[i]),
            ));
        }
        FrameTransforms { transforms }
    }

    /// The body, the arms to the hubs and a nose arrow, in `base_link`.
    fn airframe(&self) -> SceneEntity {
        let arms = self
            .rotors
            .iter()
            .flat_map(|r| [Vector3::zeros(), r.position_frd_m])
            .map(|p| point(&p))
            .collect();
        let span_m = self.rotor_radius_m;
        SceneEntity {
            cubes: vec![CubePrimitive {
                pose: Some(pose(&Vector3::zeros(), &UnitQuaternion::identity())),
                size: Some(vector3(&Vector3::new(span_m, span_m * 0.7, span_m * 0.35))),
                color: Some(rgba(0.25, 0.25, 0.28, 1.0)),
            }],
            lines: vec![LinePrimitive {
                r#type: line_primitive::Type::LineList as i32,
                thickness: 0.02,
                points: arms,
                color: Some(rgba(0.4, 0.4, 0.42, 1.0)),
                ..LinePrimitive::default()
            }],
            arrows: vec![ArrowPrimitive {
                pose: Some(pose(&Vector3::zeros(), &UnitQuaternion::identity())),
                shaft_length: span_m,
                shaft_diameter: 0.015,
                head_length: 0.05,
                head_diameter: 0.04,
                color: Some(rgba(0.9, 0.2, 0.2, 1.0)),
            }],
            ..entity(BODY_FRAME, "airframe")
        }
    }

    /// Rotor `i`'s disc and a blade, in its own frame (which turns with it).
    fn rotor(&self, i: usize) -> SceneEntity {
        let r = self.rotor_radius_m;
        let (red, green, blue) = match self.rotors[i].spin {
            Spin::Ccw => (0.2, 0.45, 0.95),
            Spin::Cw => (0.2, 0.8, 0.35),
        };
        SceneEntity {
            cylinders: vec![CylinderPrimitive {
                pose: Some(pose(&Vector3::zeros(), &UnitQuaternion::identity())),
                size: Some(vector3(&Vector3::new(2.0 * r, 2.0 * r, 0.004))),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: Some(rgba(red, green, blue, 0.25)),
            }],
            cubes: vec![CubePrimitive {
                pose: Some(pose(&Vector3::zeros(), &UnitQuaternion::identity())),
                size: Some(vector3(&Vector3::new(2.0 * r, 0.025, 0.006))),
                color: Some(rgba(red, green, blue, 1.0)),
            }],
            ..entity(&rotor_frame(i), &rotor_frame(i))
        }
    }

    /// An arrow up from each hub, its length the rotor's thrust ([`THRUST_ARROW_M`] at hover), in
    /// `base_link`.
    fn thrust(&self, truth: &Truth) -> SceneEntity {
        // An arrow points along its +x: turned +90° about y, +x goes to −z FRD, up.
        let up = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let arrows = self
            .rotors
            .iter()
            .zip(truth.state.rotor_speed_rad_s)
            .map(|(rotor, speed)| {
                let thrust_n = self.thrust_coeff_n_per_rad2_s2 * speed * speed;
                ArrowPrimitive {
                    pose: Some(pose(&rotor.position_frd_m, &up)),
                    shaft_length: THRUST_ARROW_M * thrust_n / self.hover_thrust_n,
                    shaft_diameter: 0.012,
                    head_length: 0.04,
                    head_diameter: 0.035,
                    color: Some(rgba(1.0, 0.6, 0.1, 0.9)),
                }
            })
            .collect();
        SceneEntity {
            arrows,
            ..entity(BODY_FRAME, "thrust")
        }
    }

    /// The ground target's platform and the camera's mark on it, in `ned`.
    fn target(&self, target_ned_m: &Vector3<f64>) -> SceneEntity {
        let level = UnitQuaternion::identity();
        let platform = target_ned_m + Vector3::new(0.0, 0.0, -0.005);
        let mark = target_ned_m + Vector3::new(0.0, 0.0, -0.012);
        SceneEntity {
            cubes: vec![CubePrimitive {
                pose: Some(pose(&platform, &level)),
                size: Some(vector3(&Vector3::new(
                    PLATFORM_SIDE_M,
                    PLATFORM_SIDE_M,
                    0.01,
                ))),
                color: Some(rgba(0.85, 0.85, 0.85, 1.0)),
            }],
            cylinders: vec![CylinderPrimitive {
                pose: Some(pose(&mark, &level)),
                size: Some(vector3(&Vector3::new(
                    self.mark_diameter_m,
                    self.mark_diameter_m,
                    0.004,
                ))),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: Some(rgba(0.9, 0.1, 0.1, 1.0)),
            }],
            ..entity(NED_FRAME, "target")
        }
    }

    /// Where the vehicle was, in `ned`.
    fn trail(&self) -> SceneEntity {
        SceneEntity {
            lines: vec![LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                thickness: 0.015,
                points: self.trail_ned_m.iter().map(point).collect(),
                color: Some(rgba(0.95, 0.85, 0.2, 0.8)),
                ..LinePrimitive::default()
            }],
            ..entity(NED_FRAME, "trail")
        }
    }

    /// The hand's hold: the pose it holds the vehicle in, its arm from above and a label, in `ned`.
    fn hold(&self, hold: &Hold) -> SceneEntity {
        let span_m = 2.0 * self.rotor_radius_m + self.rotors[0].position_frd_m.xy().norm();
        let above = hold.pos_ned_m + Vector3::new(0.0, 0.0, -1.0);
        SceneEntity {
            cubes: vec![CubePrimitive {
                pose: Some(pose(&hold.pos_ned_m, &hold.att_frd_to_ned)),
                size: Some(vector3(&Vector3::new(span_m, span_m, 0.05))),
                color: Some(rgba(1.0, 0.55, 0.0, 0.3)),
            }],
            lines: vec![LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                thickness: 0.03,
                points: vec![point(&above), point(&hold.pos_ned_m)],
                color: Some(rgba(1.0, 0.55, 0.0, 0.9)),
                ..LinePrimitive::default()
            }],
            texts: vec![TextPrimitive {
                pose: Some(pose(&above, &UnitQuaternion::identity())),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: Some(rgba(1.0, 0.55, 0.0, 1.0)),
                text: "held by the hand".into(),
            }],
            ..entity(NED_FRAME, "hold")
        }
    }
}

/// The radius the rotor discs are drawn with: the airframe file has hubs, not propellers, so 0.45 × the
/// shortest distance between two hubs (discs that nearly touch, as on a real quadrotor).
fn rotor_radius_m(rotors: &[RotorGeometry; ROTOR_COUNT]) -> f64 {
    let mut shortest = f64::INFINITY;
    for (i, a) in rotors.iter().enumerate() {
        for b in &rotors[i + 1..] {
            shortest = shortest.min((a.position_frd_m - b.position_frd_m).xy().norm());
        }
    }
    0.45 * shortest
}

/// The rotation from `ned` to the z-up `world` (ENU): x ↔ y, z → −z, a half turn about (1, 1, 0)/√2.
pub fn ned_to_world() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(
        &nalgebra::Unit::new_normalize(Vector3::new(1.0, 1.0, 0.0)),
        std::f64::consts::PI,
    )
}

/// An entity `id` in `frame`, following the frame as it moves; no primitives yet.
fn entity(frame: &str, id: &str) -> SceneEntity {
    SceneEntity {
        frame_id: frame.into(),
        id: id.into(),
        frame_locked: true,
        ..SceneEntity::default()
    }
}

fn pose(position: &Vector3<f64>, orientation: &UnitQuaternion<f64>) -> Pose {
    Pose {
        position: Some(vector3(position)),
        orientation: Some(quaternion(orientation)),
    }
}

fn point(p: &Vector3<f64>) -> foxglove::messages::Point3 {
    foxglove::messages::Point3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

#[cfg(test)]
mod tests {
    use vehicle_model::RigidBodyState;

    use super::*;
    use crate::test_support::iris_config;

    fn hovering(time_s: f64, speed_rad_s: f64) -> Truth {
        Truth {
            time_s,
            state: RigidBodyState {
                pos_ned_m: Vector3::new(1.0, 2.0, -1.5),
                vel_ned_m_s: Vector3::zeros(),
                att_frd_to_ned: UnitQuaternion::identity(),
                rate_frd_rad_s: Vector3::zeros(),
                rotor_speed_rad_s: [speed_rad_s; ROTOR_COUNT],
            },
            accel_ned_m_s2: Vector3::zeros(),
            ang_accel_frd_rad_s2: Vector3::zeros(),
            wind_ned_m_s: Vector3::zeros(),
            on_ground: false,
        }
    }

    #[test]
    fn ned_turns_into_the_z_up_world() {
        let q = ned_to_world();
        let north_east_down = Vector3::new(1.0, 2.0, 3.0);
        let world = q * north_east_down;
        assert!(
            (world - Vector3::new(2.0, 1.0, -3.0)).norm() < 1e-12,
            "{world}"
        );
    }

    #[test]
    fn the_frame_tree_holds_the_body_and_each_rotor_and_rotors_turn_with_their_spin() {
        let config = iris_config();
        let mut scene = Scene::new(&config.airframe, 9.80665);
        let target = Vector3::zeros();
        let first = scene
            .step(0, &hovering(0.0, 800.0), &target, None)
            .expect("the first step makes a frame");
        let children: Vec<&str> = first
            .transforms
            .transforms
            .iter()
            .map(|t| t.child_frame_id.as_str())
            .collect();
        assert_eq!(
            children,
            [
                "ned",
                "base_link",
                "rotor_0",
                "rotor_1",
                "rotor_2",
                "rotor_3"
            ]
        );
        assert!(
            scene
                .step(4_000_000, &hovering(0.004, 800.0), &target, None)
                .is_none(),
            "no frame within a scene period"
        );
        // 1 ms at 800 rad/s: 0.8 rad (after the 4 ms before it: 4 rad); CCW seen from above is −z FRD.
        let later = scene
            .step(SCENE_PERIOD_NS, &hovering(0.005, 800.0), &target, None)
            .expect("a frame a period later");
        let angle = |frame: &SceneFrame, i: usize| {
            let r = frame.transforms.transforms[2 + i]
                .rotation
                .expect("rotation");
            2.0 * r.z.atan2(r.w)
        };
        let ccw = std::f64::consts::TAU - 4.0;
        assert!(
            (angle(&later, 0) - ccw).abs() < 1e-9,
            "{}",
            angle(&later, 0)
        );
        assert_eq!(config.airframe.rotors[2].spin, Spin::Cw);
        assert!(
            (angle(&later, 2) - 4.0).abs() < 1e-9,
            "{}",
            angle(&later, 2)
        );
        let ids: Vec<&str> = first
            .update
            .entities
            .iter()
            .map(|e| e.id.as_str())
            .collect();
        for id in [
            "airframe", "rotor_0", "rotor_3", "thrust", "target", "trail",
        ] {
            assert!(ids.contains(&id), "{id} in {ids:?}");
        }
        let later_ids: Vec<&str> = later
            .update
            .entities
            .iter()
            .map(|e| e.id.as_str())
            .collect();
        assert_eq!(
            later_ids,
            ["thrust", "target"],
            "the static entities once a second"
        );
    }

    #[test]
    fn thrust_arrows_scale_with_thrust_and_the_hold_shows_until_released() {
        let config = iris_config();
        let airframe = &config.airframe;
        let mut scene = Scene::new(airframe, 9.80665);
        let hover = airframe.hover_speed_rad_s(9.80665);
        let hold = Hold {
            pos_ned_m: Vector3::new(0.0, 0.0, -1.5),
            att_frd_to_ned: UnitQuaternion::from_euler_angles(0.0, 0.14, 0.0),
        };
        let target = Vector3::zeros();
        let held = scene
            .step(0, &hovering(0.0, hover), &target, Some(&hold))
            .expect("a frame");
        let thrust = held
            .update
            .entities
            .iter()
            .find(|e| e.id == "thrust")
            .expect("thrust");
        for arrow in &thrust.arrows {
            assert!(
                (arrow.shaft_length - THRUST_ARROW_M).abs() < 1e-9,
                "{}",
                arrow.shaft_length
            );
        }
        assert!(held.update.entities.iter().any(|e| e.id == "hold"));
        let released = scene
            .step(SCENE_PERIOD_NS, &hovering(0.02, 2.0 * hover), &target, None)
            .expect("a frame");
        assert_eq!(released.update.deletions.len(), 1);
        assert_eq!(released.update.deletions[0].id, "hold");
        let thrust = released
            .update
            .entities
            .iter()
            .find(|e| e.id == "thrust")
            .expect("thrust");
        assert!((thrust.arrows[0].shaft_length - 4.0 * THRUST_ARROW_M).abs() < 1e-9);
        let free = scene
            .step(2 * SCENE_PERIOD_NS, &hovering(0.04, hover), &target, None)
            .expect("a frame");
        assert!(free.update.deletions.is_empty(), "deleted once");
    }

    #[test]
    fn the_rotor_discs_of_the_iris_are_about_its_ten_inch_propellers() {
        let r = rotor_radius_m(&iris_config().airframe.rotors);
        assert!((0.1..0.13).contains(&r), "{r}");
    }
}
