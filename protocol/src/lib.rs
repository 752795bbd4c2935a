//! # protocol
//!
//! Everything that crosses the wire between the simulator, the flight firmware and ground stations:
//! MAVLink 2 frames, the mapping between model types and messages, links, and honest link statistics.
//! It knows no physics. The facts it implements are in the repository's `docs/px4-contract.md`.
//!
//! Layout:
//! - [`ids`]: the system and component ids the bench uses.
//! - [`address`]: [`Address`], the one link syntax of every binary (`udpin:`, `udpout:`, `tcpin:`, `tcpout:`,
//!   `serial:`).
//! - [`crc`]: the MAVLink checksum (CRC-16/MCRF4XX with CRC_EXTRA), slicing-by-8.
//! - [`frame`]: [`Frame`], the MAVLink 2 encoder and a [`FrameParser`] that parses raw bytes itself and counts
//!   CRC failures, skipped bytes, sequence gaps, unknown ids and signed frames.
//! - [`stats`]: [`LinkStats`], atomic per-link counters, and their [`LinkStatsSnapshot`].
//! - [`link`]: [`Link`], async links over UDP, TCP, serial (with a line-rate model) and in process, and the
//!   peer policy of the socket links ([`link::peers`]: who is served, held or refused).
//! - [`mapping`]: model types ⇄ MAVLink messages (HIL_SENSOR, HIL_GPS, DISTANCE_SENSOR, LANDING_TARGET,
//!   VISION_POSITION_ESTIMATE, HIL_OPTICAL_FLOW, HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS, HEARTBEAT;
//!   STATUSTEXT in ASCII, chunked on word boundaries).
//! - [`sim_control`]: [`SimCommand`], the ground station's perturbation and control commands as COMMAND_LONG.
//! - [`command`]: COMMAND_LONG / COMMAND_INT read by number from the raw payload and COMMAND_ACK written raw,
//!   so that a command id the dialect lacks is still answered.
//! - [`px4_mode`]: PX4's flight modes in HEARTBEAT `custom_mode` and MAV_CMD_DO_SET_MODE (main and sub mode
//!   numbers, the layout, the names) and [`px4_mode::FlightMode`], the bench's flight modes as PX4 modes.
//!
//! Golden frames made by an independent encoder (pymavlink) live in `fixtures/golden/`; the tests check that
//! this crate reproduces them byte for byte and reads them back field for field.

pub mod address;
pub mod command;
pub mod crc;
pub mod frame;
pub mod ids;
pub mod link;
pub mod mapping;
pub mod px4_mode;
pub mod sim_control;
pub mod stats;

pub use address::{Address, AddressError};
pub use frame::{Frame, FrameEncoder, FrameParser};
pub use link::{Link, LinkError, LinkEvent, LinkOptions, LinkSender};
/// The common dialect's messages and enums (`mavlink::dialects::common`; the crate has no `mavlink::common`).
pub use mavlink::dialects::common;
pub use mavlink::dialects::common::MavMessage;
pub use mavlink::{MavHeader, MavlinkVersion};
pub use sim_control::{SimCommand, SimCommandError};
pub use stats::{LinkStats, LinkStatsSnapshot};
