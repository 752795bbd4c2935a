//! MAVLink system and component ids the bench uses.

/// System id of the simulated vehicle: the simulator and the firmware share it, like PX4 SITL and jMAVSim.
pub const SIM_SYSTEM_ID: u8 = 1;

/// Component id of the simulator itself (jMAVSim's choice); sim-control commands are addressed to it.
pub const SIM_COMPONENT_ID: u8 = 51;

/// Component id of the flight firmware (MAV_COMP_ID_AUTOPILOT1).
pub const AUTOPILOT_COMPONENT_ID: u8 = 1;
