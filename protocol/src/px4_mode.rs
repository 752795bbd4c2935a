//! PX4's flight modes as MAVLink carries them: HEARTBEAT `custom_mode` (with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
//! in `base_mode`) is `main_mode << 16 | sub_mode << 24`, and MAV_CMD_DO_SET_MODE carries the same pair as
//! param2 (main) and param3 (sub). Sub modes are those of AUTO (PX4's `px4_custom_mode.h`).
//!
//! The bench's own flight modes ([`FlightMode`]: what the reference firmware flies, what its ground station
//! asks for) are these PX4 modes:
//!
//! | mode | what it flies | PX4 main | PX4 sub | PX4 name |
//! |---|---|---|---|---|
//! | [`FlightMode::Attitude`] | roll/pitch/yaw from SET_ATTITUDE_TARGET, altitude held by the vertical loop | 7 | 0 | STABILIZED |
//! | [`FlightMode::Altitude`] | level attitude, held yaw, altitude setpoint | 2 | 0 | ALTCTL |
//! | [`FlightMode::Position`] | position setpoint in the estimator's mark frame (SET_POSITION_TARGET_LOCAL_NED) | 3 | 0 | POSCTL |
//! | [`FlightMode::Track`] | hold the altitude right over the camera's mark, following it | 4 | 8 | AUTO FOLLOW_TARGET |
//! | [`FlightMode::Land`] | descend, then disarm on touchdown | 4 | 6 | AUTO LAND |
//! | [`FlightMode::Takeoff`] | climb to the take-off height, then hold in [`FlightMode::Position`] | 4 | 2 | AUTO TAKEOFF |
//! | [`FlightMode::Mission`] | fly the uploaded mission (take-off, waypoints, land) | 4 | 4 | AUTO MISSION |

/// PX4 main mode MANUAL.
pub const MAIN_MANUAL: u8 = 1;
/// PX4 main mode ALTCTL (altitude control).
pub const MAIN_ALTCTL: u8 = 2;
/// PX4 main mode POSCTL (position control).
pub const MAIN_POSCTL: u8 = 3;
/// PX4 main mode AUTO (its sub mode says which).
pub const MAIN_AUTO: u8 = 4;
/// PX4 main mode ACRO.
pub const MAIN_ACRO: u8 = 5;
/// PX4 main mode OFFBOARD.
pub const MAIN_OFFBOARD: u8 = 6;
/// PX4 main mode STABILIZED.
pub const MAIN_STABILIZED: u8 = 7;
/// PX4 main mode RATTITUDE (legacy).
pub const MAIN_RATTITUDE: u8 = 8;

/// PX4 AUTO sub mode READY.
pub const AUTO_READY: u8 = 1;
/// PX4 AUTO sub mode TAKEOFF.
pub const AUTO_TAKEOFF: u8 = 2;
/// PX4 AUTO sub mode LOITER (HOLD in QGroundControl).
pub const AUTO_LOITER: u8 = 3;
/// PX4 AUTO sub mode MISSION.
pub const AUTO_MISSION: u8 = 4;
/// PX4 AUTO sub mode RTL.
pub const AUTO_RTL: u8 = 5;
/// PX4 AUTO sub mode LAND.
pub const AUTO_LAND: u8 = 6;
/// PX4 AUTO sub mode FOLLOW_TARGET.
pub const AUTO_FOLLOW_TARGET: u8 = 8;
/// PX4 AUTO sub mode PRECLAND.
pub const AUTO_PRECLAND: u8 = 9;

/// The `custom_mode` of PX4's (main, sub) mode pair: `main << 16 | sub << 24`.
pub fn custom_mode(main: u8, sub: u8) -> u32 {
    (u32::from(main) << 16) | (u32::from(sub) << 24)
}

/// PX4's (main, sub) mode pair in a HEARTBEAT or SET_MODE `custom_mode`.
pub fn main_sub(custom_mode: u32) -> (u8, u8) {
    (
        ((custom_mode >> 16) & 0xff) as u8,
        ((custom_mode >> 24) & 0xff) as u8,
    )
}

/// The name of a `custom_mode` as PX4 and QGroundControl spell it, e.g. `POSCTL` or `AUTO.FOLLOW_TARGET`;
/// `custom 0x…` for a main mode PX4 does not have, `AUTO.N` for an AUTO sub mode it does not have.
pub fn name(custom_mode: u32) -> String {
    let (main, sub) = main_sub(custom_mode);
    let main_name = match main {
        0 => "NONE",
        MAIN_MANUAL => "MANUAL",
        MAIN_ALTCTL => "ALTCTL",
        MAIN_POSCTL => "POSCTL",
        MAIN_AUTO => "AUTO",
        MAIN_ACRO => "ACRO",
        MAIN_OFFBOARD => "OFFBOARD",
        MAIN_STABILIZED => "STABILIZED",
        MAIN_RATTITUDE => "RATTITUDE",
        _ => return format!("custom {custom_mode:#x}"),
    };
    if main != MAIN_AUTO {
        return main_name.to_string();
    }
    let sub_name = match sub {
        AUTO_READY => "READY",
        AUTO_TAKEOFF => "TAKEOFF",
        AUTO_LOITER => "LOITER",
        AUTO_MISSION => "MISSION",
        AUTO_RTL => "RTL",
        AUTO_LAND => "LAND",
        AUTO_FOLLOW_TARGET => "FOLLOW_TARGET",
        AUTO_PRECLAND => "PRECLAND",
        _ => return format!("AUTO.{sub}"),
    };
    format!("AUTO.{sub_name}")
}

/// The bench's flight modes: what the reference firmware flies and its ground station asks for, as PX4
/// modes (the table of the module docs).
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
        custom_mode(main, sub)
    }

    /// The mode a PX4 (main, sub) pair names, as MAV_CMD_DO_SET_MODE sends it; `None` for modes the bench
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

    /// Whether the mode flies on the camera's horizontal position estimate (the reference firmware refuses it,
    /// TEMPORARILY_REJECTED, until the mark is in view).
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
    fn the_layout_is_main_in_the_third_byte_and_sub_in_the_fourth() {
        assert_eq!(custom_mode(MAIN_POSCTL, 0), 0x0003_0000);
        assert_eq!(custom_mode(MAIN_AUTO, AUTO_LAND), 0x0604_0000);
        for (main, sub) in [
            (MAIN_STABILIZED, 0),
            (MAIN_AUTO, AUTO_FOLLOW_TARGET),
            (255, 255),
        ] {
            assert_eq!(main_sub(custom_mode(main, sub)), (main, sub));
        }
        // The low 16 bits are not PX4's; they do not change the pair.
        assert_eq!(main_sub(0x0804_ffff), (MAIN_AUTO, AUTO_FOLLOW_TARGET));
    }

    #[test]
    fn names_are_px4s() {
        assert_eq!(name(custom_mode(MAIN_STABILIZED, 0)), "STABILIZED");
        assert_eq!(name(custom_mode(MAIN_ALTCTL, 0)), "ALTCTL");
        assert_eq!(name(custom_mode(MAIN_POSCTL, 0)), "POSCTL");
        assert_eq!(
            name(custom_mode(MAIN_AUTO, AUTO_FOLLOW_TARGET)),
            "AUTO.FOLLOW_TARGET"
        );
        assert_eq!(name(custom_mode(MAIN_AUTO, AUTO_LAND)), "AUTO.LAND");
        assert_eq!(name(custom_mode(MAIN_AUTO, AUTO_TAKEOFF)), "AUTO.TAKEOFF");
        assert_eq!(name(custom_mode(MAIN_AUTO, 7)), "AUTO.7");
        assert_eq!(name(0x00ff_0000), "custom 0xff0000");
    }

    #[test]
    fn custom_mode_matches_px4_layout() {
        assert_eq!(FlightMode::Position.custom_mode(), 3 << 16);
        assert_eq!(FlightMode::Altitude.custom_mode(), 2 << 16);
        assert_eq!(FlightMode::Attitude.custom_mode(), 7 << 16);
        assert_eq!(FlightMode::Land.custom_mode(), (4 << 16) | (6 << 24));
        assert_eq!(FlightMode::Takeoff.custom_mode(), (4 << 16) | (2 << 24));
        assert_eq!(FlightMode::Track.custom_mode(), (4 << 16) | (8 << 24));
    }

    #[test]
    fn custom_mode_round_trips() {
        for mode in FlightMode::ALL {
            let (main, sub) = main_sub(mode.custom_mode());
            assert_eq!((main, sub), mode.px4_main_sub());
            assert_eq!(FlightMode::from_px4(main, sub), Some(mode));
        }
    }

    #[test]
    fn unsupported_px4_modes_are_none() {
        assert_eq!(FlightMode::from_px4(1, 0), None); // MANUAL
        assert_eq!(FlightMode::from_px4(6, 0), None); // OFFBOARD
        assert_eq!(FlightMode::from_px4(4, 3), None); // AUTO LOITER (the firmware flies it as a hold)
    }
}
