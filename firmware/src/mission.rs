//! The three plans a ground station uploads and downloads with MAVLink's mission protocol — the mission,
//! the geofence and the rally points — as the firmware stores them, and which items each accepts.
//!
//! | plan | commands accepted | frames |
//! |---|---|---|
//! | mission | NAV_WAYPOINT (16: param1 hold s, param2 acceptance radius m), NAV_LOITER_TIME (19: param1 s), NAV_RETURN_TO_LAUNCH (20), NAV_LAND (21), NAV_TAKEOFF (22), NAV_DELAY (93: param1 s, what MAVSDK sends for a loiter time), DO_CHANGE_SPEED (178: param2 m/s) | GLOBAL, GLOBAL_RELATIVE_ALT, their `_INT` forms; MISSION for RTL, DELAY and DO items |
//! | fence | NAV_FENCE_RETURN_POINT (5000), NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION (5001, 5002), NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION (5003, 5004) | GLOBAL, GLOBAL_INT (and the relative-altitude forms) |
//! | rally | NAV_RALLY_POINT (5100) | GLOBAL, GLOBAL_RELATIVE_ALT, their `_INT` forms |
//!
//! Anything else is refused at upload with the MISSION_ACK result that names the fault
//! (MAV_MISSION_UNSUPPORTED, MAV_MISSION_UNSUPPORTED_FRAME, MAV_MISSION_INVALID_PARAM*). Items are kept as
//! MISSION_ITEM_INT (MISSION_ITEM's float latitude and longitude are converted at 1e-7°), so a download
//! gives back what was uploaded. Fence and rally points are stored and served; the firmware does not fly to
//! them (it has no return-to-launch over GPS, and its flights stay in the camera's view).

#[allow(deprecated)] // MISSION_ITEM: still sent by older ground stations.
use mavlink::dialects::common::MISSION_ITEM_DATA;
use mavlink::dialects::common::{
    MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMissionResult, MavMissionType,
};

/// Most items one plan takes.
pub const MAX_ITEMS: u16 = 500;

/// The stored plans, one list of items per mission type.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Plans {
    mission: Vec<MISSION_ITEM_INT_DATA>,
    fence: Vec<MISSION_ITEM_INT_DATA>,
    rally: Vec<MISSION_ITEM_INT_DATA>,
}

impl Plans {
    /// The items of one plan (`MAV_MISSION_TYPE_ALL` has none of its own).
    pub fn items(&self, kind: MavMissionType) -> &[MISSION_ITEM_INT_DATA] {
        match kind {
            MavMissionType::MAV_MISSION_TYPE_MISSION => &self.mission,
            MavMissionType::MAV_MISSION_TYPE_FENCE => &self.fence,
            MavMissionType::MAV_MISSION_TYPE_RALLY => &self.rally,
            MavMissionType::MAV_MISSION_TYPE_ALL => &[],
        }
    }

    /// Replaces one plan.
    pub fn replace(&mut self, kind: MavMissionType, items: Vec<MISSION_ITEM_INT_DATA>) {
        match kind {
            MavMissionType::MAV_MISSION_TYPE_MISSION => self.mission = items,
            MavMissionType::MAV_MISSION_TYPE_FENCE => self.fence = items,
            MavMissionType::MAV_MISSION_TYPE_RALLY => self.rally = items,
            MavMissionType::MAV_MISSION_TYPE_ALL => {}
        }
    }

    /// Empties one plan, or all three for `MAV_MISSION_TYPE_ALL`.
    pub fn clear(&mut self, kind: MavMissionType) {
        if kind == MavMissionType::MAV_MISSION_TYPE_ALL {
            *self = Plans::default();
        } else {
            self.replace(kind, Vec::new());
        }
    }
}

/// Whether a frame gives latitude and longitude (the `_INT` forms are what MISSION_ITEM_INT still carries).
#[allow(deprecated)]
pub fn is_global(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

/// Whether a global frame's altitude is relative to home (else above mean sea level).
#[allow(deprecated)]
pub fn is_relative_alt(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

/// Whether the item names a position (a NAV command with a non-zero latitude or longitude).
pub fn has_position(item: &MISSION_ITEM_INT_DATA) -> bool {
    is_global(item.frame) && (item.x != 0 || item.y != 0)
}

/// Checks one uploaded item of plan `kind`: its command, frame and parameters.
pub fn check_item(
    kind: MavMissionType,
    item: &MISSION_ITEM_INT_DATA,
) -> Result<(), MavMissionResult> {
    use MavCmd::*;
    let positioned = match (kind, item.command) {
        (
            MavMissionType::MAV_MISSION_TYPE_MISSION,
            MAV_CMD_NAV_WAYPOINT | MAV_CMD_NAV_LOITER_TIME | MAV_CMD_NAV_LAND | MAV_CMD_NAV_TAKEOFF,
        ) => true,
        (
            MavMissionType::MAV_MISSION_TYPE_MISSION,
            MAV_CMD_NAV_RETURN_TO_LAUNCH | MAV_CMD_NAV_DELAY | MAV_CMD_DO_CHANGE_SPEED,
        ) => false,
        (
            MavMissionType::MAV_MISSION_TYPE_FENCE,
            MAV_CMD_NAV_FENCE_RETURN_POINT
            | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
            | MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
            | MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        )
        | (MavMissionType::MAV_MISSION_TYPE_RALLY, MAV_CMD_NAV_RALLY_POINT) => true,
        _ => return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED),
    };
    if positioned && !is_global(item.frame) {
        return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME);
    }
    if positioned {
        if !(-900_000_000..=900_000_000).contains(&item.x) {
            return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X);
        }
        if !(-1_800_000_000..=1_800_000_000).contains(&item.y) {
            return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y);
        }
        if !item.z.is_finite() {
            return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM7);
        }
    }
    let param_ok = |p: f32| p.is_finite() && p >= 0.0;
    match item.command {
        MAV_CMD_NAV_WAYPOINT | MAV_CMD_NAV_LOITER_TIME | MAV_CMD_NAV_DELAY
            if !param_ok(item.param1) =>
        {
            Err(MavMissionResult::MAV_MISSION_INVALID_PARAM1)
        }
        MAV_CMD_NAV_WAYPOINT if !(item.param2.is_nan() || param_ok(item.param2)) => {
            Err(MavMissionResult::MAV_MISSION_INVALID_PARAM2)
        }
        MAV_CMD_DO_CHANGE_SPEED if !(item.param2 == -1.0 || item.param2 > 0.0) => {
            Err(MavMissionResult::MAV_MISSION_INVALID_PARAM2)
        }
        _ => Ok(()),
    }
}

/// MISSION_ITEM (float latitude and longitude, deprecated but still sent) as MISSION_ITEM_INT.
#[allow(deprecated)]
pub fn from_float(item: &MISSION_ITEM_DATA) -> MISSION_ITEM_INT_DATA {
    let coordinate = |v: f32| {
        if is_global(item.frame) {
            (f64::from(v) * 1e7).round() as i32
        } else {
            v as i32
        }
    };
    MISSION_ITEM_INT_DATA {
        param1: item.param1,
        param2: item.param2,
        param3: item.param3,
        param4: item.param4,
        x: coordinate(item.x),
        y: coordinate(item.y),
        z: item.z,
        seq: item.seq,
        command: item.command,
        target_system: item.target_system,
        target_component: item.target_component,
        frame: item.frame,
        current: item.current,
        autocontinue: item.autocontinue,
        mission_type: item.mission_type,
    }
}

/// MISSION_ITEM_INT as MISSION_ITEM, for a ground station that asked with MISSION_REQUEST.
#[allow(deprecated)]
pub fn to_float(item: &MISSION_ITEM_INT_DATA) -> MISSION_ITEM_DATA {
    let coordinate = |v: i32| {
        if is_global(item.frame) {
            (f64::from(v) * 1e-7) as f32
        } else {
            v as f32
        }
    };
    MISSION_ITEM_DATA {
        param1: item.param1,
        param2: item.param2,
        param3: item.param3,
        param4: item.param4,
        x: coordinate(item.x),
        y: coordinate(item.y),
        z: item.z,
        seq: item.seq,
        command: item.command,
        target_system: item.target_system,
        target_component: item.target_component,
        frame: item.frame,
        current: item.current,
        autocontinue: item.autocontinue,
        mission_type: item.mission_type,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(command: MavCmd, frame: MavFrame) -> MISSION_ITEM_INT_DATA {
        MISSION_ITEM_INT_DATA {
            command,
            frame,
            x: 473_977_420,
            y: 85_455_940,
            z: 2.0,
            ..MISSION_ITEM_INT_DATA::default()
        }
    }

    #[test]
    #[allow(deprecated)] // The `_INT` frames are what MISSION_ITEM_INT carries from ground stations.
    fn items_are_checked_per_plan() {
        let mission = MavMissionType::MAV_MISSION_TYPE_MISSION;
        let relative = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
        assert_eq!(
            check_item(mission, &item(MavCmd::MAV_CMD_NAV_WAYPOINT, relative)),
            Ok(())
        );
        assert_eq!(
            check_item(
                mission,
                &item(MavCmd::MAV_CMD_NAV_WAYPOINT, MavFrame::MAV_FRAME_LOCAL_NED)
            ),
            Err(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME)
        );
        assert_eq!(
            check_item(
                mission,
                &item(MavCmd::MAV_CMD_DO_SET_SERVO, MavFrame::MAV_FRAME_MISSION)
            ),
            Err(MavMissionResult::MAV_MISSION_UNSUPPORTED)
        );
        assert_eq!(
            check_item(mission, &item(MavCmd::MAV_CMD_NAV_RALLY_POINT, relative)),
            Err(MavMissionResult::MAV_MISSION_UNSUPPORTED),
            "a rally point is not a mission item"
        );
        let mut far = item(MavCmd::MAV_CMD_NAV_WAYPOINT, relative);
        far.x = 950_000_000;
        assert_eq!(
            check_item(mission, &far),
            Err(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X)
        );
        let mut hold = item(MavCmd::MAV_CMD_NAV_WAYPOINT, relative);
        hold.param1 = -1.0;
        assert_eq!(
            check_item(mission, &hold),
            Err(MavMissionResult::MAV_MISSION_INVALID_PARAM1)
        );
        let fence = MavMissionType::MAV_MISSION_TYPE_FENCE;
        let vertex = item(
            MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            MavFrame::MAV_FRAME_GLOBAL_INT,
        );
        assert_eq!(check_item(fence, &vertex), Ok(()));
        let rally = MavMissionType::MAV_MISSION_TYPE_RALLY;
        assert_eq!(
            check_item(rally, &item(MavCmd::MAV_CMD_NAV_RALLY_POINT, relative)),
            Ok(())
        );
    }

    #[test]
    fn float_items_convert_both_ways_and_plans_are_kept_apart() {
        let int = item(
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        );
        let back = from_float(&to_float(&int));
        assert!(
            (back.x - int.x).abs() <= 40 && (back.y - int.y).abs() <= 40,
            "f32 degrees: {back:?}"
        );
        let mut plans = Plans::default();
        plans.replace(
            MavMissionType::MAV_MISSION_TYPE_MISSION,
            vec![int.clone(), int.clone()],
        );
        plans.replace(MavMissionType::MAV_MISSION_TYPE_RALLY, vec![int.clone()]);
        assert_eq!(
            plans.items(MavMissionType::MAV_MISSION_TYPE_MISSION).len(),
            2
        );
        assert!(
            plans
                .items(MavMissionType::MAV_MISSION_TYPE_FENCE)
                .is_empty()
        );
        plans.clear(MavMissionType::MAV_MISSION_TYPE_MISSION);
        assert!(
            plans
                .items(MavMissionType::MAV_MISSION_TYPE_MISSION)
                .is_empty()
        );
        assert_eq!(plans.items(MavMissionType::MAV_MISSION_TYPE_RALLY).len(), 1);
        plans.clear(MavMissionType::MAV_MISSION_TYPE_ALL);
        assert!(
            plans
                .items(MavMissionType::MAV_MISSION_TYPE_RALLY)
                .is_empty()
        );
    }
}
