//! # firmware
//!
//! The bench's reference flight stack: the seed paper's estimator and cascade (from `vehicle_model`) behind
//! the HIL messages PX4 speaks, so whatever works with it works with PX4. The binary is `hil-firmware`:
//!
//! ```text
//! hil-firmware --airframe FILE [--gains FILE] [--sim ADDR] [--gcs ADDR|none]
//! ```
//!
//! `--sim` defaults to `tcpout:127.0.0.1:4560` (PX4 SITL's link, served by `hil-server`'s default),
//! `--gcs` to `udpout:127.0.0.1:14550`; `--gcs none` sends the ground-station traffic on the simulator link,
//! which routes it to its ground stations (one path: each message reaches a ground station once).
//!
//! Layout:
//! - [`firmware`]: [`Firmware`], the pure state machine: one primary HIL_SENSOR in, exactly one
//!   HIL_ACTUATOR_CONTROLS out, commands answered in the same call, telemetry on the simulated clock.
//! - [`mode`]: [`FlightMode`] and its PX4 `custom_mode` encoding (the table ground stations need).
//! - [`commander`]: take-off heights as PX4 reads MAV_CMD_NAV_TAKEOFF, the land detector, failsafe timeouts.
//! - [`messages`]: HEARTBEAT, STATUSTEXT (chunked), COMMAND_ACK and AUTOPILOT_VERSION builders.
//! - [`schedule`]: [`schedule::Rate`], a periodic stream on the simulated clock.
//! - [`runner`]: the async runner owning the links.
//!
//! Identity: system 1 (shared with the simulator, as PX4 SITL does), component 1 (MAV_COMP_ID_AUTOPILOT1),
//! HEARTBEAT type MAV_TYPE_QUADROTOR with autopilot MAV_AUTOPILOT_PX4 so that QGroundControl, MAVSDK and
//! MAVProxy decode the flight mode in PX4's layout and fly it as they fly PX4.

pub mod commander;
pub mod firmware;
pub mod messages;
pub mod mode;
pub mod runner;
pub mod schedule;

pub use commander::CommanderConfig;
pub use firmware::{Firmware, FirmwareConfig, Landed, Outgoing, Route};
pub use mode::FlightMode;
pub use runner::{RunError, run};
