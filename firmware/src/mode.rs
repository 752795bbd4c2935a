//! Flight modes and the PX4 modes they are ([`protocol::px4_mode`] has PX4's encoding).
//!
//! Ground stations decode the flight mode from HEARTBEAT `custom_mode` in PX4's layout when `base_mode` carries
//! the custom-mode flag: `custom_mode = main_mode << 16 | sub_mode << 24`. MAV_CMD_DO_SET_MODE carries the
//! same pair as param2 (main) and param3 (sub). This firmware's modes map as follows:
//!
//! | mode | what it flies | PX4 main | PX4 sub | PX4 name |
//! |---|---|---|---|---|
//! | [`FlightMode::Attitude`] | roll/pitch/yaw from SET_ATTITUDE_TARGET, altitude held by the vertical loop | 7 | 0 | STABILIZED |
//! | [`FlightMode::Altitude`] | level attitude, held yaw, altitude setpoint | 2 | 0 | ALTCTL |
//! | [`FlightMode::Position`] | position setpoint in the estimator's mark frame (SET_POSITION_TARGET_LOCAL_NED) | 3 | 0 | POSCTL |
//! | [`FlightMode::Track`] | hold the altitude right over the camera's mark, following it | 4 | 8 | AUTO FOLLOW_TARGET |
//! | [`FlightMode::Land`] | descend, then disarm on touchdown | 4 | 6 | AUTO LAND |
//! | [`FlightMode::Takeoff`] | climb to the take-off height, then hold in [`FlightMode::Position`] | 4 | 2 | AUTO TAKEOFF |
//! | [`FlightMode::Mission`] | fly the uploaded mission (take-off, waypoints, land), see `crate::mission` | 4 | 4 | AUTO MISSION |
//!
//! AUTO LOITER (4 / 3, PX4's hold) is accepted and flown as position hold (altitude hold while the mark is
//! not in view), reported as that mode.

pub use protocol::px4_mode::main_sub as px4_main_sub;
use protocol::px4_mode::{
    self, AUTO_FOLLOW_TARGET, AUTO_LAND, AUTO_LOITER, AUTO_MISSION, AUTO_TAKEOFF, MAIN_ALTCTL,
    MAIN_AUTO, MAIN_POSCTL, MAIN_STABILIZED,
};

/// Whether a PX4 (main, sub) pair is AUTO.LOITER, PX4's hold: flown as [`FlightMode::Position`] (or
/// [`FlightMode::Altitude`] while the mark is not in view) and reported as that.
pub fn is_px4_hold(main: u8, sub: u8) -> bool {
    (main, sub) == (MAIN_AUTO, AUTO_LOITER)
}

/// The firmware's flight modes (see the module docs for the PX4 encoding).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightMode {
    /// Attitude from SET_ATTITUDE_TARGET; the vertical loop holds the altitude.
    Attitude,
    /// Level attitude and held yaw; the vertical loop holds the altitude setpoint.
    Altitude,
    /// Position hold at a setpoint in the estimator's mark frame.
    Position,
    /// Hold the altitude over the camera's mark, following it when it moves.
    Track,
    /// Descend and disarm on touchdown.
    Land,
    /// Climb to the take-off height, then switch to [`FlightMode::Position`].
    Takeoff,
    /// Fly the uploaded mission.
    Mission,
}

impl FlightMode {
    /// Every mode, in the order of the module docs' table.
    pub const ALL: [FlightMode; 7] = [
        FlightMode::Attitude,
        FlightMode::Altitude,
        FlightMode::Position,
        FlightMode::Track,
        FlightMode::Land,
        FlightMode::Takeoff,
        FlightMode::Mission,
    ];

    /// PX4's (main, sub) mode pair for this mode.
    pub fn px4_main_sub(self) -> (u8, u8) {
        match self {
            FlightMode::Attitude => (MAIN_STABILIZED, 0),
            FlightMode::Altitude => (MAIN_ALTCTL, 0),
            FlightMode::Position => (MAIN_POSCTL, 0),
            FlightMode::Track => (MAIN_AUTO, AUTO_FOLLOW_TARGET),
            FlightMode::Land => (MAIN_AUTO, AUTO_LAND),
            FlightMode::Takeoff => (MAIN_AUTO, AUTO_TAKEOFF),
            FlightMode::Mission => (MAIN_AUTO, AUTO_MISSION),
        }
    }

    /// HEARTBEAT `custom_mode` in PX4's layout: `main << 16 | sub << 24`.
    pub fn custom_mode(self) -> u32 {
        let (main, sub) = self.px4_main_sub();
        px4_mode::custom_mode(main, sub)
    }

    /// The mode a PX4 (main, sub) pair names, as MAV_CMD_DO_SET_MODE sends it; `None` for modes this firmware
    /// does not fly. The sub mode is ignored for the non-AUTO main modes, as PX4 does.
    pub fn from_px4(main: u8, sub: u8) -> Option<FlightMode> {
        match (main, sub) {
            (MAIN_STABILIZED, _) => Some(FlightMode::Attitude),
            (MAIN_ALTCTL, _) => Some(FlightMode::Altitude),
            (MAIN_POSCTL, _) => Some(FlightMode::Position),
            (MAIN_AUTO, AUTO_FOLLOW_TARGET) => Some(FlightMode::Track),
            (MAIN_AUTO, AUTO_LAND) => Some(FlightMode::Land),
            (MAIN_AUTO, AUTO_TAKEOFF) => Some(FlightMode::Takeoff),
            (MAIN_AUTO, AUTO_MISSION) => Some(FlightMode::Mission),
            _ => None,
        }
    }

    /// Whether the mode flies on the camera's horizontal position estimate.
    pub fn needs_position(self) -> bool {
        matches!(self, FlightMode::Position | FlightMode::Track)
    }

    /// Short name for STATUSTEXT and logs.
    pub fn name(self) -> &'static str {
        match self {
            FlightMode::Attitude => "attitude",
            FlightMode::Altitude => "altitude",
            FlightMode::Position => "position",
            FlightMode::Track => "track",
            FlightMode::Land => "land",
            FlightMode::Takeoff => "takeoff",
            FlightMode::Mission => "mission",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom_mode_matches_px4_layout() {
        assert_eq!(FlightMode::Position.custom_mode(), 3 << 16);
        assert_eq!(FlightMode::Altitude.custom_mode(), 2 << 16);
        assert_eq!(FlightMode::Attitude.custom_mode(), 7 << 16);
        assert_eq!(FlightMode::Land.custom_mode(), (4 << 16) | (6 << 24));
        assert_eq!(FlightMode::Takeoff.custom_mode(), (4 << 16) | (2 << 24));
        assert_eq!(FlightMode::Track.custom_mode(), (4 << 16) | (8 << 24));
        assert_eq!(FlightMode::Mission.custom_mode(), (4 << 16) | (4 << 24));
    }

    #[test]
    fn custom_mode_round_trips() {
        for mode in FlightMode::ALL {
            let (main, sub) = px4_main_sub(mode.custom_mode());
            assert_eq!((main, sub), mode.px4_main_sub());
            assert_eq!(FlightMode::from_px4(main, sub), Some(mode));
        }
    }

    #[test]
    fn unsupported_px4_modes_are_none() {
        assert_eq!(FlightMode::from_px4(1, 0), None); // MANUAL
        assert_eq!(FlightMode::from_px4(6, 0), None); // OFFBOARD
        assert_eq!(FlightMode::from_px4(4, 3), None); // AUTO LOITER
    }
}
