//! Where each received frame goes.
//!
//! - From the firmware: HIL_ACTUATOR_CONTROLS drives the simulation (and goes to the GCS links only at the
//!   interval a ground station asked for, [`FromGcs::ActuatorInterval`]; ground stations then see gaps in
//!   the firmware's sequence numbers where the HIL answers were, as PX4 SITL's own link would); a SET_MESSAGE_INTERVAL for
//!   HIL_STATE_QUATERNION (PX4 sends it broadcast) is the simulator's; any other COMMAND_LONG addressed to
//!   component 51 is a sim-control attempt from the wrong side (refused); other HIL traffic stays on the
//!   firmware link; everything else (telemetry, unknown message ids too) goes to every GCS link.
//! - From a GCS: COMMAND_LONG / COMMAND_INT addressed to component 51 are the simulator's (a
//!   SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION among them sets the truth's interval, one for
//!   HIL_ACTUATOR_CONTROLS the forwarded answers'; a command whose id the dialect lacks is answered
//!   UNSUPPORTED by number); other traffic addressed to component 51 is dropped; HIL messages and the sensor
//!   messages the simulator sends (DISTANCE_SENSOR, LANDING_TARGET, VISION_POSITION_ESTIMATE, ODOMETRY) never
//!   reach the firmware from a ground station (they would corrupt lockstep, or reach the firmware as its
//!   simulator's sensors); everything else is forwarded to the firmware.

use mavlink::Message;
use mavlink::dialects::common::{
    COMMAND_INT_DATA, COMMAND_LONG_DATA, HIL_ACTUATOR_CONTROLS_DATA, MavCmd, MavMessage,
};
use protocol::command::{RawCommand, raw_command};
use protocol::frame::Frame;
use protocol::ids::{SIM_COMPONENT_ID, SIM_SYSTEM_ID};

/// MAVLink id of HIL_STATE_QUATERNION, as SET_MESSAGE_INTERVAL's param1 names it.
pub const HIL_STATE_QUATERNION_ID: u32 = 115;
/// MAVLink id of HIL_ACTUATOR_CONTROLS, as SET_MESSAGE_INTERVAL's param1 names it.
pub const HIL_ACTUATOR_CONTROLS_ID: u32 = 93;

/// A frame from the firmware.
#[derive(Debug, Clone, PartialEq)]
pub enum FromFirmware {
    /// The lockstep answer (or the real-time motor outputs).
    Actuators(HIL_ACTUATOR_CONTROLS_DATA),
    /// SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION.
    StateInterval(COMMAND_LONG_DATA),
    /// Another COMMAND_LONG addressed to the simulator: sim control is refused from this side.
    SimCommand(COMMAND_LONG_DATA),
    /// HIL traffic with no use here; not routed.
    Hil,
    /// Anything else: route to every GCS link.
    ToGcs,
}

/// A frame from a ground station.
#[derive(Debug, Clone, PartialEq)]
pub enum FromGcs {
    /// A sim-control command.
    SimCommand(COMMAND_LONG_DATA),
    /// SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION addressed to the simulator: the truth's interval.
    TruthInterval(COMMAND_LONG_DATA),
    /// SET_MESSAGE_INTERVAL for HIL_ACTUATOR_CONTROLS addressed to the simulator: how often the
    /// firmware's answers are forwarded to ground stations (never by default).
    ActuatorInterval(COMMAND_LONG_DATA),
    /// A COMMAND_LONG / COMMAND_INT to the simulator whose command id the dialect lacks (read from the raw
    /// payload): answered UNSUPPORTED.
    UnknownSimCommand(RawCommand),
    /// A COMMAND_INT to the simulator (answered COMMAND_LONG_ONLY).
    SimCommandInt(COMMAND_INT_DATA),
    /// Other traffic addressed to the simulator: dropped.
    ToSimulator,
    /// A HIL message, or a sensor message only the simulator may send the firmware: dropped.
    Hil,
    /// Anything else: forward to the firmware.
    ToFirmware,
}

/// HIL_STATE, HIL_CONTROLS, HIL_RC_INPUTS_RAW, HIL_ACTUATOR_CONTROLS, HIL_SENSOR, HIL_GPS,
/// HIL_OPTICAL_FLOW, HIL_STATE_QUATERNION.
const HIL_MESSAGE_IDS: [u32; 8] = [90, 91, 92, 93, 107, 113, 114, 115];

fn is_hil(frame: &Frame) -> bool {
    HIL_MESSAGE_IDS.contains(&frame.msg_id)
}

/// VISION_POSITION_ESTIMATE, DISTANCE_SENSOR, LANDING_TARGET, ODOMETRY: sensor messages the firmware
/// reads from its simulator link, so the simulator's alone to send.
const SENSOR_MESSAGE_IDS: [u32; 4] = [102, 132, 149, 331];

/// What only the simulator may send the firmware: HIL messages and its sensor messages.
fn simulator_only(frame: &Frame) -> bool {
    is_hil(frame) || SENSOR_MESSAGE_IDS.contains(&frame.msg_id)
}

/// Addressed to the simulator: component 51 of system 1 or of every system.
fn for_simulator(message: &MavMessage) -> bool {
    message.target_component_id() == Some(SIM_COMPONENT_ID)
        && matches!(message.target_system_id(), Some(0) | Some(SIM_SYSTEM_ID))
}

/// A SET_MESSAGE_INTERVAL for message `id`.
fn is_interval_of(cmd: &COMMAND_LONG_DATA, id: u32) -> bool {
    cmd.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL && cmd.param1 == id as f32
}

/// A SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION.
fn is_state_interval(cmd: &COMMAND_LONG_DATA) -> bool {
    is_interval_of(cmd, HIL_STATE_QUATERNION_ID)
}

/// Classifies a frame from the firmware link.
pub fn from_firmware(frame: &Frame) -> FromFirmware {
    let Some(message) = &frame.message else {
        return if is_hil(frame) {
            FromFirmware::Hil
        } else {
            FromFirmware::ToGcs
        };
    };
    match message {
        MavMessage::HIL_ACTUATOR_CONTROLS(data) => FromFirmware::Actuators(data.clone()),
        MavMessage::COMMAND_LONG(cmd)
            if is_state_interval(cmd) && matches!(cmd.target_component, 0 | SIM_COMPONENT_ID) =>
        {
            FromFirmware::StateInterval(cmd.clone())
        }
        MavMessage::COMMAND_LONG(cmd) if for_simulator(message) => {
            FromFirmware::SimCommand(cmd.clone())
        }
        _ if is_hil(frame) => FromFirmware::Hil,
        _ => FromFirmware::ToGcs,
    }
}

/// Classifies a frame from a GCS link.
pub fn from_gcs(frame: &Frame) -> FromGcs {
    let Some(message) = &frame.message else {
        if let Some(command) = raw_command(frame).filter(|c| {
            c.target_component == SIM_COMPONENT_ID && matches!(c.target_system, 0 | SIM_SYSTEM_ID)
        }) {
            return FromGcs::UnknownSimCommand(command);
        }
        return if simulator_only(frame) {
            FromGcs::Hil
        } else {
            FromGcs::ToFirmware
        };
    };
    match message {
        MavMessage::COMMAND_LONG(cmd) if for_simulator(message) && is_state_interval(cmd) => {
            FromGcs::TruthInterval(cmd.clone())
        }
        MavMessage::COMMAND_LONG(cmd)
            if for_simulator(message) && is_interval_of(cmd, HIL_ACTUATOR_CONTROLS_ID) =>
        {
            FromGcs::ActuatorInterval(cmd.clone())
        }
        MavMessage::COMMAND_LONG(cmd) if for_simulator(message) => FromGcs::SimCommand(cmd.clone()),
        MavMessage::COMMAND_INT(cmd) if for_simulator(message) => {
            FromGcs::SimCommandInt(cmd.clone())
        }
        m if for_simulator(m) => FromGcs::ToSimulator,
        _ if simulator_only(frame) => FromGcs::Hil,
        _ => FromGcs::ToFirmware,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::MavHeader;
    use mavlink::dialects::common::{
        DISTANCE_SENSOR_DATA, HEARTBEAT_DATA, HIL_SENSOR_DATA, PARAM_REQUEST_LIST_DATA,
    };

    fn frame(component_id: u8, message: MavMessage) -> Frame {
        let header = MavHeader {
            system_id: 1,
            component_id,
            sequence: 0,
        };
        Frame::encode(header, &message)
    }

    fn command(target_component: u8, command: MavCmd, param1: f32) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component,
            command,
            param1,
            ..COMMAND_LONG_DATA::default()
        })
    }

    #[test]
    fn firmware_traffic() {
        let actuators = MavMessage::HIL_ACTUATOR_CONTROLS(HIL_ACTUATOR_CONTROLS_DATA::default());
        assert!(matches!(
            from_firmware(&frame(1, actuators)),
            FromFirmware::Actuators(_)
        ));
        let px4_interval = command(0, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 115.0);
        assert!(matches!(
            from_firmware(&frame(1, px4_interval)),
            FromFirmware::StateInterval(_)
        ));
        let other_interval = command(0, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 30.0);
        assert_eq!(
            from_firmware(&frame(1, other_interval)),
            FromFirmware::ToGcs
        );
        let sim = command(SIM_COMPONENT_ID, MavCmd::MAV_CMD_USER_4, 0.0);
        assert!(matches!(
            from_firmware(&frame(1, sim)),
            FromFirmware::SimCommand(_)
        ));
        let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        assert_eq!(from_firmware(&frame(1, heartbeat)), FromFirmware::ToGcs);
        let sensor = MavMessage::HIL_SENSOR(HIL_SENSOR_DATA::default());
        assert_eq!(from_firmware(&frame(1, sensor)), FromFirmware::Hil);
    }

    #[test]
    fn gcs_traffic() {
        let sim = command(SIM_COMPONENT_ID, MavCmd::MAV_CMD_USER_1, 10.0);
        assert!(matches!(from_gcs(&frame(190, sim)), FromGcs::SimCommand(_)));
        let truth = command(
            SIM_COMPONENT_ID,
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            115.0,
        );
        assert!(matches!(
            from_gcs(&frame(190, truth)),
            FromGcs::TruthInterval(_)
        ));
        let to_firmware = command(1, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 115.0);
        assert_eq!(from_gcs(&frame(190, to_firmware)), FromGcs::ToFirmware);
        let actuators = command(SIM_COMPONENT_ID, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 93.0);
        assert!(matches!(
            from_gcs(&frame(190, actuators)),
            FromGcs::ActuatorInterval(_)
        ));
        // A command id the dialect lacks, read from the raw payload.
        let mut unknown = frame(190, command(SIM_COMPONENT_ID, MavCmd::MAV_CMD_USER_1, 0.0));
        let mut raw = unknown.raw.to_vec();
        raw[10 + 28..10 + 30].copy_from_slice(&42_000u16.to_le_bytes());
        unknown = Frame::encode_raw(unknown.header, unknown.msg_id, &raw[10..raw.len() - 2]);
        match from_gcs(&unknown) {
            FromGcs::UnknownSimCommand(c) => assert_eq!(c.command_id, 42_000),
            other => panic!("{other:?}"),
        }
        let other = command(SIM_COMPONENT_ID, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 30.0);
        assert!(matches!(
            from_gcs(&frame(190, other)),
            FromGcs::SimCommand(_)
        ));
        let arm = command(1, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0);
        assert_eq!(from_gcs(&frame(190, arm)), FromGcs::ToFirmware);
        let broadcast = command(0, MavCmd::MAV_CMD_REQUEST_MESSAGE, 148.0);
        assert_eq!(from_gcs(&frame(190, broadcast)), FromGcs::ToFirmware);
        let params = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: SIM_COMPONENT_ID,
        });
        assert_eq!(from_gcs(&frame(190, params)), FromGcs::ToSimulator);
        let sensor = MavMessage::HIL_SENSOR(HIL_SENSOR_DATA::default());
        assert_eq!(from_gcs(&frame(190, sensor)), FromGcs::Hil);
        // A ground station's rangefinder reading would reach the firmware as its simulator's.
        let range = MavMessage::DISTANCE_SENSOR(DISTANCE_SENSOR_DATA::default());
        assert_eq!(from_gcs(&frame(190, range)), FromGcs::Hil);
        let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        assert_eq!(from_gcs(&frame(190, heartbeat)), FromGcs::ToFirmware);
    }
}
