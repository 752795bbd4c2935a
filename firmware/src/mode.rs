//! The firmware's flight modes: the bench's, as PX4 modes ([`protocol::px4_mode`] has them, with the table
//! of what each flies and PX4's encoding).

pub use protocol::px4_mode::{FlightMode, main_sub as px4_main_sub};
