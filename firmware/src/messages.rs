//! Builders for the MAVLink messages the firmware sends that do not depend on the flight state's details.

use mavlink::dialects::common::{
    AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage,
    MavModeFlag, MavProtocolCapability, MavResult, MavSeverity, MavState, MavType, STATUSTEXT_DATA,
};

use crate::mode::FlightMode;

/// MAVLink's version field in HEARTBEAT (PX4 on USB insists on 3).
const MAVLINK_VERSION: u8 = 3;
/// STATUSTEXT carries at most this many bytes per message; longer texts go in chunks.
const STATUSTEXT_LEN: usize = 50;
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
        FlightMode::Track | FlightMode::Land | FlightMode::Takeoff => {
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

/// STATUSTEXT messages for a text: one message up to 50 bytes; longer texts are split into 50-byte chunks
/// sharing `chunk_id` (MAVLink 2 chunking; a text of an exact multiple of 50 bytes ends with an empty chunk).
pub fn statustext(severity: MavSeverity, text: &str, chunk_id: u16) -> Vec<MavMessage> {
    let bytes = text.as_bytes();
    let message = |chunk: &[u8], id: u16, chunk_seq: u8| {
        let mut field = [0u8; STATUSTEXT_LEN];
        field[..chunk.len()].copy_from_slice(chunk);
        MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity,
            text: field.into(),
            id,
            chunk_seq,
        })
    };
    if bytes.len() <= STATUSTEXT_LEN {
        return vec![message(bytes, 0, 0)];
    }
    let mut chunks: Vec<&[u8]> = bytes.chunks(STATUSTEXT_LEN).collect();
    if bytes.len().is_multiple_of(STATUSTEXT_LEN) {
        chunks.push(&[]);
    }
    chunks
        .iter()
        .enumerate()
        .map(|(seq, chunk)| message(chunk, chunk_id, seq as u8))
        .collect()
}

/// COMMAND_ACK for a command from `(target_system, target_component)`.
pub fn command_ack(
    command: MavCmd,
    result: MavResult,
    target_system: u8,
    target_component: u8,
) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system,
        target_component,
    })
}

/// AUTOPILOT_VERSION: MAVLink 2, COMMAND_INT and the offboard setpoints; the crate version in PX4's
/// `major << 24 | minor << 16 | patch << 8 | type` layout; `uid` identifies this vehicle.
pub fn autopilot_version(uid: u64) -> MavMessage {
    let part = |s: &str| s.parse::<u32>().unwrap_or(0) & 0xff;
    let version = (part(env!("CARGO_PKG_VERSION_MAJOR")) << 24)
        | (part(env!("CARGO_PKG_VERSION_MINOR")) << 16)
        | (part(env!("CARGO_PKG_VERSION_PATCH")) << 8)
        | FIRMWARE_VERSION_TYPE_OFFICIAL;
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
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

    fn text_of(message: &MavMessage) -> (String, u16, u8) {
        let MavMessage::STATUSTEXT(data) = message else {
            panic!("not a STATUSTEXT: {message:?}");
        };
        let bytes: Vec<u8> = data.text.iter().copied().take_while(|&b| b != 0).collect();
        (String::from_utf8(bytes).unwrap(), data.id, data.chunk_seq)
    }

    #[test]
    fn short_statustext_is_one_unchunked_message() {
        let messages = statustext(MavSeverity::MAV_SEVERITY_INFO, "armed", 7);
        assert_eq!(messages.len(), 1);
        assert_eq!(text_of(&messages[0]), ("armed".to_owned(), 0, 0));
    }

    #[test]
    fn long_statustext_is_chunked() {
        let text = "x".repeat(120);
        let messages = statustext(MavSeverity::MAV_SEVERITY_WARNING, &text, 9);
        let parts: Vec<_> = messages.iter().map(text_of).collect();
        assert_eq!(parts.len(), 3);
        assert!(parts.iter().all(|(_, id, _)| *id == 9));
        assert_eq!(
            parts.iter().map(|(_, _, seq)| *seq).collect::<Vec<_>>(),
            [0, 1, 2]
        );
        assert_eq!(
            parts.iter().map(|(t, _, _)| t.as_str()).collect::<String>(),
            text
        );
        // An exact multiple of 50 bytes ends with an empty chunk so the receiver sees the end.
        assert_eq!(
            statustext(MavSeverity::MAV_SEVERITY_INFO, &"y".repeat(100), 1).len(),
            3
        );
    }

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
