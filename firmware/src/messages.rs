//! Builders for the MAVLink messages the firmware sends that do not depend on the flight state's details.

use mavlink::dialects::common::{
    AUTOPILOT_VERSION_DATA, HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag,
    MavProtocolCapability, MavState, MavType,
};

use crate::mode::FlightMode;

/// MAVLink's version field in HEARTBEAT (PX4 on USB insists on 3).
const MAVLINK_VERSION: u8 = 3;
/// FIRMWARE_VERSION_TYPE_OFFICIAL, the low byte of AUTOPILOT_VERSION.flight_sw_version.
const FIRMWARE_VERSION_TYPE_OFFICIAL: u32 = 255;

/// HEARTBEAT as PX4 sends it: a quadrotor with the PX4 autopilot type (so ground stations decode the
/// `custom_mode` layout and take their PX4 path), HIL enabled, the mode's flags, and the armed bit.
pub fn heartbeat(mode: FlightMode, armed: bool, system_status: MavState) -> MavMessage {
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_HIL_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    // PX4's mapping of its navigation states onto the standard flags.
    base_mode |= match mode {
        FlightMode::Attitude | FlightMode::Altitude => {
            MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        }
        FlightMode::Position => {
            MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        }
        FlightMode::Track | FlightMode::Land | FlightMode::Takeoff | FlightMode::Mission => {
            MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        }
    };
    if armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: mode.custom_mode(),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode,
        system_status,
        mavlink_version: MAVLINK_VERSION,
    })
}

/// AUTOPILOT_VERSION with the capabilities this firmware answers to: MAVLink 2, COMMAND_INT, the mission
/// protocol (MISSION_ITEM_INT and MISSION_ITEM, with fence and rally plans), the parameter protocol with
/// INT32 values encoded bytewise (as PX4), SET_ATTITUDE_TARGET and SET_POSITION_TARGET_LOCAL_NED; the
/// crate version in PX4's `major << 24 | minor << 16 | patch << 8 | type` layout; `uid` identifies this
/// vehicle.
pub fn autopilot_version(uid: u64) -> MavMessage {
    let part = |s: &str| s.parse::<u32>().unwrap_or(0) & 0xff;
    let version = (part(env!("CARGO_PKG_VERSION_MAJOR")) << 24)
        | (part(env!("CARGO_PKG_VERSION_MINOR")) << 16)
        | (part(env!("CARGO_PKG_VERSION_PATCH")) << 8)
        | FIRMWARE_VERSION_TYPE_OFFICIAL;
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
        uid,
        flight_sw_version: version,
        ..AUTOPILOT_VERSION_DATA::DEFAULT
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heartbeat_carries_mode_armed_and_hil_flags() {
        let MavMessage::HEARTBEAT(hb) =
            heartbeat(FlightMode::Track, true, MavState::MAV_STATE_ACTIVE)
        else {
            unreachable!()
        };
        assert_eq!(hb.custom_mode, FlightMode::Track.custom_mode());
        assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
        assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
        assert!(hb.base_mode.contains(
            MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_HIL_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
        ));
        assert_eq!(hb.mavlink_version, 3);
        let MavMessage::HEARTBEAT(hb) =
            heartbeat(FlightMode::Position, false, MavState::MAV_STATE_STANDBY)
        else {
            unreachable!()
        };
        assert!(
            !hb.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
        );
    }

    #[test]
    fn autopilot_version_is_the_crate_version() {
        let MavMessage::AUTOPILOT_VERSION(v) = autopilot_version(42) else {
            unreachable!()
        };
        let part = |shift: u32| (v.flight_sw_version >> shift) & 0xff;
        let version = format!("{}.{}.{}", part(24), part(16), part(8));
        assert_eq!(version, env!("CARGO_PKG_VERSION"));
        assert_eq!(v.flight_sw_version & 0xff, 255);
        assert_eq!(v.uid, 42);
        assert!(
            v.capabilities
                .contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        );
    }
}
