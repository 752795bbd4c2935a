//! The firmware's flight modes: the bench's, as PX4 modes ([`protocol::px4_mode`] has them, with the table
//! of what each flies and PX4's encoding). AUTO.LOITER (4 / 3, PX4's hold) is accepted and flown as position
//! hold (altitude hold while the mark is not in view), reported as that mode.

use protocol::px4_mode::{AUTO_LOITER, MAIN_AUTO};
pub use protocol::px4_mode::{FlightMode, main_sub as px4_main_sub};

/// Whether a PX4 (main, sub) pair is AUTO.LOITER, PX4's hold: flown as [`FlightMode::Position`] (or
/// [`FlightMode::Altitude`] while the mark is not in view) and reported as that.
pub fn is_px4_hold(main: u8, sub: u8) -> bool {
    (main, sub) == (MAIN_AUTO, AUTO_LOITER)
}
