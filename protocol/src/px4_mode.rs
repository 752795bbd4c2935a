//! PX4's flight modes as MAVLink carries them: HEARTBEAT `custom_mode` (with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
//! in `base_mode`) is `main_mode << 16 | sub_mode << 24`, and MAV_CMD_DO_SET_MODE carries the same pair as
//! param2 (main) and param3 (sub). Sub modes are those of AUTO (PX4's `px4_custom_mode.h`).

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
}
