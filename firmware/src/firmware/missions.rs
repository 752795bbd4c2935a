//! The mission protocol toward ground stations (mission, fence and rally: upload, download, clear, set
//! current; see [`crate::mission`] for what each plan accepts) and the mission flown in
//! [`FlightMode::Mission`] (PX4's AUTO.MISSION).
//!
//! Upload: MISSION_COUNT → MISSION_REQUEST_INT for each item in turn (an item out of turn is asked for
//! again) → MISSION_ACK: ACCEPTED, or the first item's fault (the upload is then dropped and the stored plan
//! kept), NO_SPACE above [`crate::mission::MAX_ITEMS`]. A count of 0 clears the plan. Download:
//! MISSION_REQUEST_LIST → MISSION_COUNT, then MISSION_ITEM_INT (MISSION_ITEM for MISSION_REQUEST) per
//! request, INVALID_SEQUENCE past the end. MISSION_CLEAR_ALL → ACCEPTED.
//!
//! Flying: positions are the items' latitude and longitude relative to the GPS home, flown in the
//! estimator's frame (the camera's mark): home is where the vehicle armed, over the mark when it starts
//! there. Heights are above home (relative frames) or AMSL; waypoints are flown no lower than
//! CMD_TKO_ALT_MIN (MAVSDK puts one at 0 m before each landing). Each item is a leg: NAV_TAKEOFF climbs at
//! MPC_TKO_SPEED; NAV_WAYPOINT and NAV_LOITER_TIME fly straight at MPC_XY_CRUISE (DO_CHANGE_SPEED changes
//! it), are reached within NAV_ACC_RAD (or the item's param2) and held for param1 s; NAV_DELAY holds where
//! the vehicle is for param1 s; NAV_LAND (at its
//! position, if it has one) and NAV_RETURN_TO_LAUNCH (over home) descend at MPC_LAND_SPEED and disarm on
//! touchdown. MISSION_ITEM_REACHED goes out as each leg ends, MISSION_CURRENT at 1 Hz and on every change.
//! After the last item the vehicle holds where it is (PX4 would loiter). A mission whose legs leave the
//! camera's view of the mark (horizontally further from it than [`MARK_VIEW_FRACTION`] of the half-view at
//! the leg's height) or rise above CMD_ALT_MAX is refused at start with the item named.

use mavlink::MavHeader;
use mavlink::dialects::common::{
    MISSION_ACK_DATA, MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA, MISSION_CURRENT_DATA,
    MISSION_ITEM_INT_DATA, MISSION_ITEM_REACHED_DATA, MISSION_REQUEST_INT_DATA,
    MISSION_REQUEST_LIST_DATA, MavCmd, MavMessage, MavMissionResult, MavMissionType, MavSeverity,
    MissionState,
};
#[allow(deprecated)]
// MISSION_ITEM and MISSION_REQUEST are deprecated but still sent by ground stations.
use mavlink::dialects::common::{MISSION_ITEM_DATA, MISSION_REQUEST_DATA};
use nalgebra::{Vector2, Vector3};
use protocol::mapping::EARTH_RADIUS_M;
use vehicle_model::control::NavState;

use super::{Firmware, Landed, Route};
use crate::mission::{self, MAX_ITEMS};
use crate::mode::FlightMode;

/// A leg may take the vehicle at most this fraction of the camera's half-view away from the mark.
pub const MARK_VIEW_FRACTION: f64 = 0.7;

/// An upload under way.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Upload {
    kind: MavMissionType,
    count: u16,
    items: Vec<MISSION_ITEM_INT_DATA>,
}

/// Where the flown mission is.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct MissionProgress {
    /// The current item's index.
    current: u16,
    phase: Phase,
    /// Horizontal speed set by DO_CHANGE_SPEED, m/s (None: MPC_XY_CRUISE).
    speed_m_s: Option<f64>,
    /// Every item was flown.
    complete: bool,
}

/// What the current leg is doing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
enum Phase {
    /// The item has not been looked at yet.
    #[default]
    Start,
    /// Climbing straight up to this estimator-frame z.
    Climb { target_z: f64 },
    /// Flying a straight line to the target, then holding for `hold_s` within `radius_m`.
    Fly {
        target: Vector3<f64>,
        radius_m: f64,
        hold_s: f64,
        then_descend: bool,
    },
    /// Held at the target since this simulated time.
    Hold { until_s: f64 },
    /// Descending to touchdown.
    Descend,
}

/// What one mission cycle asks of the control loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum MissionStep {
    /// Fly the position setpoint.
    Fly,
    /// Touched down on a landing leg: disarm.
    Touchdown,
}

fn ack(from: &MavHeader, kind: MavMissionType, result: MavMissionResult) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: from.system_id as u8,
        target_component: from.component_id,
        mavtype: result,
        mission_type: kind,
        opaque_id: 0,
    })
}

fn request(from: &MavHeader, kind: MavMissionType, seq: u16) -> MavMessage {
    MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq,
        target_system: from.system_id as u8,
        target_component: from.component_id,
        mission_type: kind,
    })
}

impl Firmware {
    /// MISSION_COUNT: an upload starts (or, with 0 items, the plan is cleared).
    pub(super) fn on_mission_count(
        &mut self,
        origin: Route,
        from: &MavHeader,
        data: &MISSION_COUNT_DATA,
    ) {
        let kind = data.mission_type;
        if kind == MavMissionType::MAV_MISSION_TYPE_ALL {
            self.send(
                origin,
                ack(from, kind, MavMissionResult::MAV_MISSION_UNSUPPORTED),
            );
        } else if data.count > MAX_ITEMS {
            self.send(
                origin,
                ack(from, kind, MavMissionResult::MAV_MISSION_NO_SPACE),
            );
        } else if data.count == 0 {
            self.upload = None;
            self.store_plan(kind, Vec::new());
            self.send(
                origin,
                ack(from, kind, MavMissionResult::MAV_MISSION_ACCEPTED),
            );
        } else {
            self.upload = Some(Upload {
                kind,
                count: data.count,
                items: Vec::with_capacity(usize::from(data.count)),
            });
            self.send(origin, request(from, kind, 0));
        }
    }

    /// MISSION_ITEM (float): converted and taken as MISSION_ITEM_INT.
    #[allow(deprecated)]
    pub(super) fn on_mission_item_float(
        &mut self,
        origin: Route,
        from: &MavHeader,
        data: &MISSION_ITEM_DATA,
    ) {
        self.on_mission_item(origin, from, &mission::from_float(data));
    }

    /// MISSION_ITEM_INT of an upload: checked, stored, the next one asked for; the last one answered.
    pub(super) fn on_mission_item(
        &mut self,
        origin: Route,
        from: &MavHeader,
        item: &MISSION_ITEM_INT_DATA,
    ) {
        let Some(upload) = &mut self.upload else {
            tracing::debug!(seq = item.seq, "MISSION_ITEM_INT outside an upload");
            return;
        };
        let kind = upload.kind;
        let expected = upload.items.len() as u16;
        if item.mission_type != kind || item.seq != expected {
            self.send(origin, request(from, kind, expected));
            return;
        }
        if let Err(result) = mission::check_item(kind, item) {
            self.upload = None;
            self.send(origin, ack(from, kind, result));
            let text = format!("{kind:?} item {} {:?}: {result:?}", item.seq, item.command);
            self.say(origin, MavSeverity::MAV_SEVERITY_WARNING, &text);
            return;
        }
        upload.items.push(item.clone());
        if upload.items.len() < usize::from(upload.count) {
            self.send(origin, request(from, kind, expected + 1));
            return;
        }
        let items = std::mem::take(&mut upload.items);
        self.upload = None;
        self.store_plan(kind, items);
        self.send(
            origin,
            ack(from, kind, MavMissionResult::MAV_MISSION_ACCEPTED),
        );
    }

    /// A plan replaced: a new mission starts over at its first item.
    fn store_plan(&mut self, kind: MavMissionType, items: Vec<MISSION_ITEM_INT_DATA>) {
        self.plans.replace(kind, items);
        if matches!(
            kind,
            MavMissionType::MAV_MISSION_TYPE_MISSION | MavMissionType::MAV_MISSION_TYPE_ALL
        ) {
            self.restart_mission(0);
        }
    }

    /// MISSION_REQUEST_LIST: the plan's item count.
    pub(super) fn on_mission_request_list(
        &mut self,
        origin: Route,
        from: &MavHeader,
        data: &MISSION_REQUEST_LIST_DATA,
    ) {
        let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: self.plans.items(data.mission_type).len() as u16,
            target_system: from.system_id as u8,
            target_component: from.component_id,
            mission_type: data.mission_type,
            opaque_id: 0,
        });
        self.send(origin, count);
    }

    /// The stored item `seq` of plan `kind` as the firmware sends it (addressed to `from`, `current` set on
    /// the mission's current item), or the MISSION_ACK refusing a sequence past the end.
    fn stored_item(
        &self,
        from: &MavHeader,
        kind: MavMissionType,
        seq: u16,
    ) -> Option<MISSION_ITEM_INT_DATA> {
        let item = self.plans.items(kind).get(usize::from(seq))?;
        let current =
            kind == MavMissionType::MAV_MISSION_TYPE_MISSION && seq == self.mission.current;
        Some(MISSION_ITEM_INT_DATA {
            seq,
            target_system: from.system_id as u8,
            target_component: from.component_id,
            current: u8::from(current),
            mission_type: kind,
            ..item.clone()
        })
    }

    /// MISSION_REQUEST_INT: one stored item.
    pub(super) fn on_mission_request_int(
        &mut self,
        origin: Route,
        from: &MavHeader,
        data: &MISSION_REQUEST_INT_DATA,
    ) {
        let reply = match self.stored_item(from, data.mission_type, data.seq) {
            Some(item) => MavMessage::MISSION_ITEM_INT(item),
            None => ack(
                from,
                data.mission_type,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
            ),
        };
        self.send(origin, reply);
    }

    /// MISSION_REQUEST (deprecated): one stored item as MISSION_ITEM.
    #[allow(deprecated)]
    pub(super) fn on_mission_request_float(
        &mut self,
        origin: Route,
        from: &MavHeader,
        data: &MISSION_REQUEST_DATA,
    ) {
        let reply = match self.stored_item(from, data.mission_type, data.seq) {
            Some(item) => MavMessage::MISSION_ITEM(mission::to_float(&item)),
            None => ack(
                from,
                data.mission_type,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
            ),
        };
        self.send(origin, reply);
    }

    /// MISSION_CLEAR_ALL: the plan (or all three) emptied.
    pub(super) fn on_mission_clear_all(
        &mut self,
        origin: Route,
        from: &MavHeader,
        data: &MISSION_CLEAR_ALL_DATA,
    ) {
        self.upload = None;
        self.plans.clear(data.mission_type);
        if matches!(
            data.mission_type,
            MavMissionType::MAV_MISSION_TYPE_MISSION | MavMissionType::MAV_MISSION_TYPE_ALL
        ) {
            self.restart_mission(0);
        }
        self.send(
            origin,
            ack(
                from,
                data.mission_type,
                MavMissionResult::MAV_MISSION_ACCEPTED,
            ),
        );
    }

    /// MISSION_SET_CURRENT or MAV_CMD_DO_SET_MISSION_CURRENT: the mission goes on from item `seq`; `false`
    /// when it has no such item.
    pub(super) fn on_mission_set_current(&mut self, seq: u16) -> bool {
        let exists = usize::from(seq)
            < self
                .plans
                .items(MavMissionType::MAV_MISSION_TYPE_MISSION)
                .len();
        if exists {
            self.restart_mission(seq);
        }
        exists
    }

    /// MISSION_SET_CURRENT: as [`Firmware::on_mission_set_current`], a missing item said in a STATUSTEXT.
    pub(super) fn on_mission_set_current_message(&mut self, origin: Route, seq: u16) {
        if !self.on_mission_set_current(seq) {
            let text = format!("mission: no item {seq}");
            self.say(origin, MavSeverity::MAV_SEVERITY_WARNING, &text);
        }
    }

    /// The current item begins again from where the vehicle is (mission mode entered, or armed in it).
    pub(super) fn resume_mission(&mut self) {
        self.mission.phase = Phase::Start;
    }

    /// Starts the mission over at item `seq`, and says so with MISSION_CURRENT.
    pub(super) fn restart_mission(&mut self, seq: u16) {
        self.mission = MissionProgress {
            current: seq,
            ..MissionProgress::default()
        };
        let current = self.mission_current();
        self.send(Route::Gcs, current);
    }

    /// MISSION_CURRENT: the current item, the item count and the mission's state.
    pub(super) fn mission_current(&self) -> MavMessage {
        let total = self
            .plans
            .items(MavMissionType::MAV_MISSION_TYPE_MISSION)
            .len() as u16;
        let flying = self.mode == FlightMode::Mission;
        let started = self.mission.current > 0 || self.mission.phase != Phase::Start;
        let mission_state = match (total, self.mission.complete, flying, started) {
            (0, ..) => MissionState::MISSION_STATE_NO_MISSION,
            (_, true, ..) => MissionState::MISSION_STATE_COMPLETE,
            (_, _, true, _) => MissionState::MISSION_STATE_ACTIVE,
            (_, _, false, true) => MissionState::MISSION_STATE_PAUSED,
            (_, _, false, false) => MissionState::MISSION_STATE_NOT_STARTED,
        };
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq: self.mission.current,
            total,
            mission_state,
            mission_mode: if flying { 1 } else { 2 },
            mission_id: 0,
            fence_id: 0,
            rally_points_id: 0,
        })
    }

    /// An item's position in the estimator's frame: its latitude and longitude from the GPS home (the
    /// present setpoint's when it has none), its height above home; `None` without a GPS home.
    fn item_target(&self, item: &MISSION_ITEM_INT_DATA) -> Option<Vector3<f64>> {
        let (home_lat, home_lon) = self.home.lat_lon_deg?;
        let home_alt = self.home.alt_amsl_m?;
        let horizontal = if mission::has_position(item) {
            let north = (f64::from(item.x) * 1e-7 - home_lat).to_radians() * EARTH_RADIUS_M;
            let east = (f64::from(item.y) * 1e-7 - home_lon).to_radians()
                * EARTH_RADIUS_M
                * home_lat.to_radians().cos();
            self.home.pos_ned_m.xy() + Vector2::new(north, east)
        } else {
            self.setpoint.pos_ned_m.xy()
        };
        let mut height = if mission::is_relative_alt(item.frame) {
            f64::from(item.z)
        } else {
            f64::from(item.z) - home_alt
        };
        if matches!(
            item.command,
            MavCmd::MAV_CMD_NAV_WAYPOINT | MavCmd::MAV_CMD_NAV_LOITER_TIME
        ) {
            // MAVSDK puts a waypoint at 0 m before each landing: waypoints are flown no lower than this.
            height = height.max(self.settings.commander.min_takeoff_height_m);
        }
        Some(Vector3::new(
            horizontal.x,
            horizontal.y,
            self.home.pos_ned_m.z - height,
        ))
    }

    /// Why the stored mission cannot be flown now, if it cannot: no mission, no GPS home, or a leg that
    /// leaves the camera's view of the mark or the ceiling.
    pub(super) fn mission_refusal(&self) -> Option<super::commands::Refusal> {
        use mavlink::dialects::common::MavResult;
        let items = self.plans.items(MavMissionType::MAV_MISSION_TYPE_MISSION);
        if items.is_empty() {
            return Some((
                MavResult::MAV_RESULT_DENIED,
                "mission: none uploaded".into(),
            ));
        }
        if self.home.lat_lon_deg.is_none() {
            return Some((
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                "mission: no GPS home yet".into(),
            ));
        }
        let mut height = 0.0;
        for (seq, item) in items.iter().enumerate() {
            let Some(target) = self.item_target(item) else {
                continue;
            };
            let denied = |reason: String| {
                Some((
                    MavResult::MAV_RESULT_DENIED,
                    format!("mission item {seq}: {reason}"),
                ))
            };
            if matches!(
                item.command,
                MavCmd::MAV_CMD_NAV_TAKEOFF
                    | MavCmd::MAV_CMD_NAV_WAYPOINT
                    | MavCmd::MAV_CMD_NAV_LOITER_TIME
            ) {
                height = self.home.pos_ned_m.z - target.z;
            }
            if height > self.settings.commander.max_height_m {
                return denied(format!("{height:.1} m above the ceiling"));
            }
            if mission::has_position(item) {
                let off_mark = target.xy().norm();
                let reach = MARK_VIEW_FRACTION * self.mark_view_tan * height;
                if off_mark > reach {
                    return denied(format!(
                        "{off_mark:.1} m off the mark, camera sees {reach:.1} m at {height:.1} m"
                    ));
                }
            }
        }
        None
    }

    /// Whether the mission is climbing (its take-off leg, or the first climb of a leg begun on the floor).
    pub(super) fn mission_climbing(&self) -> bool {
        matches!(self.mission.phase, Phase::Climb { .. })
    }

    /// Whether an armed vehicle on the floor in mission mode should take off: a leg is left that flies.
    pub(super) fn mission_wants_liftoff(&self) -> bool {
        let items = self.plans.items(MavMissionType::MAV_MISSION_TYPE_MISSION);
        !self.mission.complete
            && items
                .get(usize::from(self.mission.current))
                .is_some_and(|item| {
                    !matches!(
                        item.command,
                        MavCmd::MAV_CMD_NAV_LAND | MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH
                    )
                })
    }

    /// One cycle of the mission: the setpoint moved along the current leg, legs ended and the next begun.
    pub(super) fn mission_step(&mut self, nav: &NavState, dt_s: f64) -> MissionStep {
        let nav_pos_ned_m = &nav.pos_ned_m;
        let items = self.plans.items(MavMissionType::MAV_MISSION_TYPE_MISSION);
        let Some(item) = items.get(usize::from(self.mission.current)).cloned() else {
            self.hold_here();
            return MissionStep::Fly;
        };
        if self.mission.complete {
            return MissionStep::Fly;
        }
        match self.mission.phase {
            Phase::Start => self.begin_leg(&item),
            Phase::Climb { target_z } => {
                let target = Vector3::new(
                    self.setpoint.pos_ned_m.x,
                    self.setpoint.pos_ned_m.y,
                    target_z,
                );
                let arrived = self.ramp_setpoint(&target, dt_s);
                if arrived
                    && (nav_pos_ned_m.z - target_z).abs()
                        <= self.settings.commander.takeoff_tolerance_m
                {
                    if self.landed == Landed::Takeoff {
                        self.landed = Landed::InAir;
                    }
                    if item.command == MavCmd::MAV_CMD_NAV_TAKEOFF {
                        self.end_leg();
                    } else {
                        self.mission.phase = Phase::Start;
                        self.begin_leg_in_air(&item);
                    }
                }
            }
            Phase::Fly {
                target,
                radius_m,
                hold_s,
                then_descend,
            } => {
                let arrived = self.ramp_setpoint(&target, dt_s);
                if arrived && (nav_pos_ned_m - target).norm() <= radius_m {
                    if then_descend {
                        self.start_descent();
                    } else {
                        self.mission.phase = Phase::Hold {
                            until_s: self.now_s() + hold_s,
                        };
                    }
                }
            }
            Phase::Hold { until_s } => {
                if self.now_s() >= until_s {
                    self.end_leg();
                }
            }
            Phase::Descend => {
                if self.ramp_landing(nav, dt_s) {
                    self.end_leg();
                    return MissionStep::Touchdown;
                }
            }
        }
        MissionStep::Fly
    }

    /// Sets up the current leg.
    fn begin_leg(&mut self, item: &MISSION_ITEM_INT_DATA) {
        match item.command {
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                self.mission.speed_m_s = (item.param2 > 0.0).then_some(f64::from(item.param2));
                self.end_leg();
            }
            MavCmd::MAV_CMD_NAV_DELAY => {
                self.mission.phase = Phase::Hold {
                    until_s: self.now_s() + f64::from(item.param1),
                };
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                let target_z = self
                    .item_target(item)
                    .map_or(self.setpoint.pos_ned_m.z, |t| t.z);
                self.mission.phase = Phase::Climb { target_z };
                if self.landed == Landed::InAir && self.setpoint.pos_ned_m.z <= target_z {
                    self.end_leg(); // Already above the take-off altitude.
                }
            }
            _ if self.landed == Landed::OnGround || self.landed == Landed::Takeoff => {
                // A leg begun on the floor climbs to its height first.
                let target_z = match item.command {
                    MavCmd::MAV_CMD_NAV_LAND | MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                        self.setpoint.pos_ned_m.z
                    }
                    _ => self
                        .item_target(item)
                        .map_or(self.setpoint.pos_ned_m.z, |t| t.z),
                };
                self.mission.phase = Phase::Climb { target_z };
            }
            _ => self.begin_leg_in_air(item),
        }
    }

    /// Sets up a flying leg (waypoint, loiter, land, return).
    fn begin_leg_in_air(&mut self, item: &MISSION_ITEM_INT_DATA) {
        let here = self.setpoint.pos_ned_m;
        let default_radius = self.settings.commander.acceptance_radius_m;
        self.mission.phase = match item.command {
            MavCmd::MAV_CMD_NAV_WAYPOINT | MavCmd::MAV_CMD_NAV_LOITER_TIME => Phase::Fly {
                target: self.item_target(item).unwrap_or(here),
                radius_m: if item.command == MavCmd::MAV_CMD_NAV_WAYPOINT && item.param2 > 0.0 {
                    f64::from(item.param2)
                } else {
                    default_radius
                },
                hold_s: f64::from(item.param1.max(0.0)),
                then_descend: false,
            },
            MavCmd::MAV_CMD_NAV_LAND | MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                let over = if item.command == MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH {
                    self.home.pos_ned_m.xy()
                } else if mission::has_position(item) {
                    self.item_target(item).map_or(here.xy(), |t| t.xy())
                } else {
                    here.xy()
                };
                Phase::Fly {
                    target: Vector3::new(over.x, over.y, here.z),
                    radius_m: default_radius,
                    hold_s: 0.0,
                    then_descend: true,
                }
            }
            _ => Phase::Hold {
                until_s: self.now_s(),
            },
        };
    }

    fn start_descent(&mut self) {
        self.land_detector.reset();
        self.landed = Landed::Landing;
        self.mission.phase = Phase::Descend;
    }

    /// The current leg is done: MISSION_ITEM_REACHED, then the next leg (or the mission complete).
    fn end_leg(&mut self) {
        let reached = MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA {
            seq: self.mission.current,
        });
        self.send(Route::Gcs, reached);
        let count = self
            .plans
            .items(MavMissionType::MAV_MISSION_TYPE_MISSION)
            .len() as u16;
        if self.mission.current + 1 < count {
            self.mission.current += 1;
        } else {
            self.mission.complete = true;
            self.say(
                Route::Gcs,
                MavSeverity::MAV_SEVERITY_INFO,
                "mission complete",
            );
        }
        self.mission.phase = Phase::Start;
        if self.landed == Landed::Landing {
            self.landed = Landed::InAir;
        }
        let current = self.mission_current();
        self.send(Route::Gcs, current);
    }

    /// Holds the present setpoint (no mission, or the mission complete).
    fn hold_here(&mut self) {
        self.setpoint.vel_ned_m_s = Vector3::zeros();
        self.setpoint.acc_ned_m_s2 = Vector3::zeros();
    }

    /// Moves the setpoint toward `target` along a straight line, horizontally at the mission speed,
    /// vertically at the take-off speed up and the land speed down, with the velocity as feedforward;
    /// returns `true` once it is there.
    fn ramp_setpoint(&mut self, target: &Vector3<f64>, dt_s: f64) -> bool {
        let commander = &self.settings.commander;
        let speed_xy = self.mission.speed_m_s.unwrap_or(commander.cruise_speed_m_s);
        let to_go = target - self.setpoint.pos_ned_m;
        let speed_z = if to_go.z < 0.0 {
            commander.takeoff_speed_m_s
        } else {
            commander.land_speed_m_s
        };
        // The time the longer of the two motions takes sets the pace of both (a straight line).
        let time_s = (to_go.xy().norm() / speed_xy).max(to_go.z.abs() / speed_z);
        if time_s <= dt_s {
            self.setpoint.pos_ned_m = *target;
            self.hold_here();
            return true;
        }
        let velocity = to_go / time_s;
        self.setpoint.pos_ned_m += velocity * dt_s;
        self.setpoint.vel_ned_m_s = velocity;
        self.setpoint.acc_ned_m_s2 = Vector3::zeros();
        false
    }
}
