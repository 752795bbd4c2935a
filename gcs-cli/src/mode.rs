//! The flight modes the ground station asks for: the bench's, as PX4 modes ([`protocol::px4_mode`] has
//! them, PX4's encoding and the names of its modes).

pub use protocol::px4_mode::{FlightMode as Mode, name as px4_mode_name};
