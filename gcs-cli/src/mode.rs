//! Flight modes the ground station asks for, as the PX4 modes they are (PX4's `custom_mode` layout and the
//! names of its modes are [`protocol::px4_mode`]'s), the same the reference firmware flies.

pub use protocol::px4_mode::name as px4_mode_name;
use protocol::px4_mode::{
    self, AUTO_FOLLOW_TARGET, AUTO_LAND, AUTO_TAKEOFF, MAIN_ALTCTL, MAIN_AUTO, MAIN_POSCTL,
    MAIN_STABILIZED,
};

/// A flight mode the checks and experiments ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Attitude mode (PX4 STABILIZED, main 7): SET_ATTITUDE_TARGET steers, the firmware holds the altitude.
    Attitude,
    /// Altitude mode (PX4 ALTCTL, main 2).
    Altitude,
    /// Position mode (PX4 POSCTL, main 3): hold SET_POSITION_TARGET_LOCAL_NED relative to the mark.
    Position,
    /// Track the moving mark (PX4 AUTO / FOLLOW_TARGET, main 4 sub 8).
    Track,
    /// Land (PX4 AUTO / LAND, main 4 sub 6).
    Land,
    /// Taking off (PX4 AUTO / TAKEOFF, main 4 sub 2): the firmware's mode during MAV_CMD_NAV_TAKEOFF.
    Takeoff,
}

impl Mode {
    /// PX4 main and sub mode numbers.
    pub fn px4_main_sub(self) -> (u8, u8) {
        match self {
            Mode::Attitude => (MAIN_STABILIZED, 0),
            Mode::Altitude => (MAIN_ALTCTL, 0),
            Mode::Position => (MAIN_POSCTL, 0),
            Mode::Track => (MAIN_AUTO, AUTO_FOLLOW_TARGET),
            Mode::Land => (MAIN_AUTO, AUTO_LAND),
            Mode::Takeoff => (MAIN_AUTO, AUTO_TAKEOFF),
        }
    }

    /// HEARTBEAT `custom_mode` value of this mode.
    pub fn custom_mode(self) -> u32 {
        let (main, sub) = self.px4_main_sub();
        px4_mode::custom_mode(main, sub)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom_mode_round_trips_through_names() {
        assert_eq!(px4_mode_name(Mode::Attitude.custom_mode()), "STABILIZED");
        assert_eq!(px4_mode_name(Mode::Altitude.custom_mode()), "ALTCTL");
        assert_eq!(px4_mode_name(Mode::Position.custom_mode()), "POSCTL");
        assert_eq!(
            px4_mode_name(Mode::Track.custom_mode()),
            "AUTO.FOLLOW_TARGET"
        );
        assert_eq!(px4_mode_name(Mode::Land.custom_mode()), "AUTO.LAND");
        assert_eq!(px4_mode_name(Mode::Takeoff.custom_mode()), "AUTO.TAKEOFF");
        assert_eq!(Mode::Track.custom_mode(), (4 << 16) | (8 << 24));
    }
}
