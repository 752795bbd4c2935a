//! Commands by number: COMMAND_LONG and COMMAND_INT read from a frame's raw payload, and COMMAND_ACK written
//! as raw bytes, so that a command whose id the common dialect's `MavCmd` lacks (the `mavlink` crate cannot
//! decode such a frame: [`crate::Frame::message`] is `None`) is still answered, as MAVLink promises every
//! command an answer.
//!
//! Both commands carry the id at payload bytes 28–29 and the target at 30–31 (after seven 4-byte fields);
//! a MAVLink 2 payload truncated of its trailing zeros reads as zero-filled.

use mavlink::dialects::common::MavResult;

use crate::frame::{Frame, FrameEncoder};

/// MAVLink id of COMMAND_INT.
pub const COMMAND_INT_ID: u32 = 75;
/// MAVLink id of COMMAND_LONG.
pub const COMMAND_LONG_ID: u32 = 76;
/// MAVLink id of COMMAND_ACK.
pub const COMMAND_ACK_ID: u32 = 77;

/// Which of the two command messages carried a [`RawCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandKind {
    /// COMMAND_LONG.
    Long,
    /// COMMAND_INT.
    Int,
}

/// A command read from the raw payload: its id as a number, its target and its first four parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawCommand {
    /// COMMAND_LONG or COMMAND_INT.
    pub kind: CommandKind,
    /// The MAV_CMD number.
    pub command_id: u16,
    /// Target system (0 = every system).
    pub target_system: u8,
    /// Target component (0 = every component).
    pub target_component: u8,
    /// param1..param4 (the same bytes in both messages).
    pub params: [f32; 4],
}

/// The command a COMMAND_LONG or COMMAND_INT frame carries, read from its payload whether or not the dialect
/// knows the command id; `None` for other messages.
pub fn raw_command(frame: &Frame) -> Option<RawCommand> {
    let kind = match frame.msg_id {
        COMMAND_LONG_ID => CommandKind::Long,
        COMMAND_INT_ID => CommandKind::Int,
        _ => return None,
    };
    let mut payload = [0u8; 32];
    let bytes = frame.payload();
    let len = bytes.len().min(payload.len());
    payload[..len].copy_from_slice(&bytes[..len]);
    let param = |i: usize| {
        f32::from_le_bytes([
            payload[4 * i],
            payload[4 * i + 1],
            payload[4 * i + 2],
            payload[4 * i + 3],
        ])
    };
    Some(RawCommand {
        kind,
        command_id: u16::from_le_bytes([payload[28], payload[29]]),
        target_system: payload[30],
        target_component: payload[31],
        params: [param(0), param(1), param(2), param(3)],
    })
}

/// COMMAND_ACK for command number `command_id` with `result`, addressed to the command's sender
/// `(target_system, target_component)`, as the next frame of `encoder`.
pub fn command_ack_frame(
    encoder: &mut FrameEncoder,
    command_id: u16,
    result: MavResult,
    target_system: u8,
    target_component: u8,
) -> Frame {
    // command u16, result u8; extensions: progress u8, result_param2 i32, target_system u8, target_component u8.
    let [c0, c1] = command_id.to_le_bytes();
    let payload = [
        c0,
        c1,
        result as u8,
        0,
        0,
        0,
        0,
        0,
        target_system,
        target_component,
    ];
    encoder.encode_raw(COMMAND_ACK_ID, &payload)
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::common::{COMMAND_LONG_DATA, MavCmd, MavMessage};
    use mavlink::{MavHeader, Message};

    use super::*;
    use crate::frame::FrameParser;
    use crate::stats::LinkStats;

    /// COMMAND_LONG 31010 to (1, 1), with its id patched to `command_id` and the CRC made for the new bytes.
    fn long_with_id(command_id: u16) -> Frame {
        let message = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command: MavCmd::MAV_CMD_USER_1,
            param1: 2.5,
            param4: -1.0,
            ..COMMAND_LONG_DATA::default()
        });
        let mut payload = [0u8; 33];
        let len = message.ser(mavlink::MavlinkVersion::V2, &mut payload);
        payload[28..30].copy_from_slice(&command_id.to_le_bytes());
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 7,
        };
        Frame::encode_raw(header, COMMAND_LONG_ID, &payload[..len.max(30)])
    }

    fn parse(frame: &Frame) -> Frame {
        let mut parser = FrameParser::datagrams(std::sync::Arc::new(LinkStats::default()));
        let mut out = Vec::new();
        parser.push(&frame.raw, &mut out);
        assert_eq!(out.len(), 1, "the frame parses back");
        out.remove(0)
    }

    #[test]
    fn a_command_id_the_dialect_lacks_is_read_from_the_payload() {
        let frame = parse(&long_with_id(42_000));
        assert!(
            frame.message.is_none(),
            "the crate cannot decode MAV_CMD 42000"
        );
        let command = raw_command(&frame).expect("a COMMAND_LONG");
        assert_eq!(command.kind, CommandKind::Long);
        assert_eq!(command.command_id, 42_000);
        assert_eq!((command.target_system, command.target_component), (1, 1));
        assert_eq!(command.params, [2.5, 0.0, 0.0, -1.0]);
        // A known id reads the same.
        let known = parse(&long_with_id(31_010));
        assert!(known.message.is_some());
        assert_eq!(raw_command(&known).map(|c| c.command_id), Some(31_010));
    }

    #[test]
    fn the_raw_ack_decodes_as_a_command_ack_of_a_known_id_and_names_an_unknown_one() {
        let mut encoder = FrameEncoder::new(1, 1);
        let known = command_ack_frame(
            &mut encoder,
            MavCmd::MAV_CMD_NAV_TAKEOFF as u16,
            MavResult::MAV_RESULT_DENIED,
            255,
            190,
        );
        let Some(MavMessage::COMMAND_ACK(ack)) = parse(&known).message else {
            panic!("not a COMMAND_ACK: {known:?}");
        };
        assert_eq!(ack.command, MavCmd::MAV_CMD_NAV_TAKEOFF);
        assert_eq!(ack.result, MavResult::MAV_RESULT_DENIED);
        assert_eq!((ack.target_system, ack.target_component), (255, 190));
        let unknown = parse(&command_ack_frame(
            &mut encoder,
            42_000,
            MavResult::MAV_RESULT_UNSUPPORTED,
            255,
            190,
        ));
        assert_eq!(unknown.msg_id, COMMAND_ACK_ID);
        assert_eq!(
            unknown.header.sequence, 1,
            "the encoder's sequence advances"
        );
        let payload = unknown.payload();
        assert_eq!(u16::from_le_bytes([payload[0], payload[1]]), 42_000);
        assert_eq!(payload[2], MavResult::MAV_RESULT_UNSUPPORTED as u8);
        assert_eq!(&payload[8..10], &[255, 190]);
    }
}
