//! Flight modes in PX4's `custom_mode` layout (`main << 16 | sub << 24`), as the reference firmware uses them.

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
            Mode::Attitude => (7, 0),
            Mode::Altitude => (2, 0),
            Mode::Position => (3, 0),
            Mode::Track => (4, 8),
            Mode::Land => (4, 6),
            Mode::Takeoff => (4, 2),
        }
    }

    /// HEARTBEAT `custom_mode` value of this mode.
    pub fn custom_mode(self) -> u32 {
        let (main, sub) = self.px4_main_sub();
        (u32::from(main) << 16) | (u32::from(sub) << 24)
    }
}

/// Name of a HEARTBEAT `custom_mode` in PX4's layout, e.g. `POSCTL` or `AUTO.FOLLOW_TARGET`.
pub fn px4_mode_name(custom_mode: u32) -> String {
    let main = (custom_mode >> 16) & 0xff;
    let sub = (custom_mode >> 24) & 0xff;
    let main_name = match main {
        0 => "NONE",
        1 => "MANUAL",
        2 => "ALTCTL",
        3 => "POSCTL",
        4 => "AUTO",
        5 => "ACRO",
        6 => "OFFBOARD",
        7 => "STABILIZED",
        8 => "RATTITUDE",
        _ => return format!("custom {custom_mode:#x}"),
    };
    if main != 4 {
        return main_name.to_string();
    }
    let sub_name = match sub {
        1 => "READY",
        2 => "TAKEOFF",
        3 => "LOITER",
        4 => "MISSION",
        5 => "RTL",
        6 => "LAND",
        8 => "FOLLOW_TARGET",
        9 => "PRECLAND",
        _ => return format!("AUTO.{sub}"),
    };
    format!("AUTO.{sub_name}")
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
        assert_eq!(px4_mode_name(0x00ff_0000), "custom 0xff0000");
    }
}
