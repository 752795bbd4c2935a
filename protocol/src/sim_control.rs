//! Sim-control commands: what a ground station asks of the simulator (the paper's manual perturbations,
//! reset, pause, wind, the moving target), carried as COMMAND_LONG addressed to
//! [`crate::ids::SIM_COMPONENT_ID`] with MAV_CMD user ids that exist in common.xml.
//!
//! | command | MAV_CMD | params |
//! |---|---|---|
//! | [`SimCommand::HoldAttitude`] | 31010 USER_1 | p1 roll, p2 pitch, p3 yaw offset deg, p4 duration s (0 = until released) |
//! | [`SimCommand::Displace`] | 31011 USER_2 | p1 north, p2 east, p3 up m, p4 hold s (0 = teleport, then free) |
//! | [`SimCommand::Release`] | 31012 USER_3 | — |
//! | [`SimCommand::Reset`] | 31013 USER_4 | — |
//! | [`SimCommand::Pause`] | 31014 USER_5 | p1 1 = pause, 0 = resume |
//! | [`SimCommand::Wind`] | 31000 WAYPOINT_USER_1 | p1 north, p2 east, p3 down m/s, p4 gust σ m/s |
//! | [`SimCommand::Target`] | 31001 WAYPOINT_USER_2 | p1 1 = start, 0 = stop; p2 path 0 parked, 1 line, 2 circle (NaN keeps); p3 speed m/s (NaN keeps) |
//! | [`SimCommand::LinkFault`] | 31002 WAYPOINT_USER_3 | p1 added latency ms, p2 loss fraction, p3 direction 0 both, 1 to the firmware, 2 from it (0 ms and 0 clear it) |

use mavlink::dialects::common::{COMMAND_LONG_DATA, MavCmd, MavMessage};
use thiserror::Error;
use vehicle_model::limits::{self, Range, number};

/// Which way on the firmware link a LINK_FAULT applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkDirection {
    /// Both ways (param 0).
    Both,
    /// Frames to the firmware (param 1).
    ToFirmware,
    /// Frames from the firmware (param 2).
    FromFirmware,
}

/// Latency a LINK_FAULT may add: up to 10 s (beyond any answer timeout worth testing).
pub const LINK_LATENCY_MS: Range = Range::new(0.0, 10_000.0, "ms");

/// Fraction of the frames a LINK_FAULT may lose (1: the link is cut).
pub const LINK_LOSS: Range = Range::new(0.0, 1.0, "");

/// The moving target's path shapes a TARGET command can select.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetPathKind {
    /// Standing still (param 0).
    Parked,
    /// A straight line (param 1).
    Line,
    /// A circle (param 2).
    Circle,
}

/// A sim-control command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimCommand {
    /// Hold the vehicle at its position with its attitude offset from the current one (a hand tilting it).
    HoldAttitude {
        /// Roll offset, deg.
        roll_offset_deg: f64,
        /// Pitch offset, deg.
        pitch_offset_deg: f64,
        /// Yaw offset, deg.
        yaw_offset_deg: f64,
        /// How long to hold, s; 0 = until [`SimCommand::Release`].
        duration_s: f64,
    },
    /// Move the vehicle by an offset (a hand displacing it).
    Displace {
        /// North offset, m.
        north_m: f64,
        /// East offset, m.
        east_m: f64,
        /// Up offset (altitude), m.
        up_m: f64,
        /// How long to hold it there, s; 0 = teleport, then free.
        hold_s: f64,
    },
    /// End any hold.
    Release,
    /// Vehicle landed at the origin again; the clock keeps running.
    Reset,
    /// Pause or resume the simulation.
    Pause {
        /// True to pause, false to resume.
        paused: bool,
    },
    /// Set the wind.
    Wind {
        /// Mean wind north, m/s.
        north_m_s: f64,
        /// Mean wind east, m/s.
        east_m_s: f64,
        /// Mean wind down, m/s.
        down_m_s: f64,
        /// Gust standard deviation, m/s.
        gust_sigma_m_s: f64,
    },
    /// Start or stop the ground target, optionally changing its path and speed.
    Target {
        /// True to start, false to stop.
        running: bool,
        /// New path shape; `None` keeps the current one.
        path: Option<TargetPathKind>,
        /// New speed, m/s; `None` keeps the current one.
        speed_m_s: Option<f64>,
    },
    /// Add latency and loss on the firmware link, one way or both, until set again (0 ms and 0 clear).
    LinkFault {
        /// Latency added to every frame that is not lost, ms.
        latency_ms: f64,
        /// Fraction of the frames lost, 0..=1.
        loss: f64,
        /// Which way.
        direction: LinkDirection,
    },
}

/// A COMMAND_LONG for the simulator with a parameter it cannot accept. The message names the parameter
/// and what it accepts (for numbers, the range the model supports: `vehicle_model::limits`).
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{command} param{param} ({name}) = {}: expected {expected}", number(*value))]
pub struct SimCommandError {
    /// The command's name (`HOLD_ATTITUDE`, …).
    pub command: &'static str,
    /// The parameter number, 1 to 7.
    pub param: u8,
    /// What the parameter means.
    pub name: &'static str,
    /// The value received.
    pub value: f32,
    /// What would have been accepted.
    pub expected: String,
}

/// An offset up or down that stays within [`limits::HEIGHT_ABOVE_HOME_M`] from anywhere inside it.
const UP_OFFSET_M: Range = Range::new(
    -limits::HEIGHT_ABOVE_HOME_M.max,
    limits::HEIGHT_ABOVE_HOME_M.max,
    "m",
);

/// A north or east offset that stays within [`limits::HORIZONTAL_OFFSET_M`] from its centre.
const HORIZONTAL_STEP_M: Range = limits::HORIZONTAL_OFFSET_M;

/// Command id of [`SimCommand::HoldAttitude`].
pub const CMD_HOLD_ATTITUDE: MavCmd = MavCmd::MAV_CMD_USER_1;
/// Command id of [`SimCommand::Displace`].
pub const CMD_DISPLACE: MavCmd = MavCmd::MAV_CMD_USER_2;
/// Command id of [`SimCommand::Release`].
pub const CMD_RELEASE: MavCmd = MavCmd::MAV_CMD_USER_3;
/// Command id of [`SimCommand::Reset`].
pub const CMD_RESET: MavCmd = MavCmd::MAV_CMD_USER_4;
/// Command id of [`SimCommand::Pause`].
pub const CMD_PAUSE: MavCmd = MavCmd::MAV_CMD_USER_5;
/// Command id of [`SimCommand::Wind`].
pub const CMD_WIND: MavCmd = MavCmd::MAV_CMD_WAYPOINT_USER_1;
/// Command id of [`SimCommand::Target`].
pub const CMD_TARGET: MavCmd = MavCmd::MAV_CMD_WAYPOINT_USER_2;
/// Command id of [`SimCommand::LinkFault`].
pub const CMD_LINK_FAULT: MavCmd = MavCmd::MAV_CMD_WAYPOINT_USER_3;

/// Reads the parameters of one command, naming the command in every error.
struct Params<'a> {
    command: &'static str,
    data: &'a COMMAND_LONG_DATA,
}

impl Params<'_> {
    fn raw(&self, param: u8) -> f32 {
        let d = self.data;
        [
            d.param1, d.param2, d.param3, d.param4, d.param5, d.param6, d.param7,
        ][usize::from(param - 1)]
    }

    fn error(&self, param: u8, name: &'static str, expected: impl Into<String>) -> SimCommandError {
        SimCommandError {
            command: self.command,
            param,
            name,
            value: self.raw(param),
            expected: expected.into(),
        }
    }

    /// A number within `range`.
    fn within(&self, param: u8, name: &'static str, range: &Range) -> Result<f64, SimCommandError> {
        let value = f64::from(self.raw(param));
        if range.contains(value) {
            Ok(value)
        } else {
            Err(self.error(param, name, format!("a number within {range}")))
        }
    }

    /// Params 1, 2 and 3, named `names`, each a number within `range`.
    fn three_within(
        &self,
        names: [&'static str; 3],
        range: &Range,
    ) -> Result<[f64; 3], SimCommandError> {
        let [a, b, c] = names;
        Ok([
            self.within(1, a, range)?,
            self.within(2, b, range)?,
            self.within(3, c, range)?,
        ])
    }

    fn flag(&self, param: u8, name: &'static str) -> Result<bool, SimCommandError> {
        match self.raw(param) {
            0.0 => Ok(false),
            1.0 => Ok(true),
            _ => Err(self.error(param, name, "0 or 1")),
        }
    }
}

impl SimCommand {
    /// Reads a COMMAND_LONG: `Ok(None)` when its command is not a sim-control one (let someone else handle
    /// it), an error naming the parameter when a value is out of range.
    pub fn from_command_long(
        data: &COMMAND_LONG_DATA,
    ) -> Result<Option<SimCommand>, SimCommandError> {
        let params = |command| Params { command, data };
        let command = match data.command {
            CMD_HOLD_ATTITUDE => {
                let p = params("HOLD_ATTITUDE");
                let names = ["roll offset deg", "pitch offset deg", "yaw offset deg"];
                let [roll_offset_deg, pitch_offset_deg, yaw_offset_deg] =
                    p.three_within(names, &limits::ATTITUDE_OFFSET_DEG)?;
                SimCommand::HoldAttitude {
                    roll_offset_deg,
                    pitch_offset_deg,
                    yaw_offset_deg,
                    duration_s: p.within(4, "duration s", &limits::HOLD_S)?,
                }
            }
            CMD_DISPLACE => {
                let p = params("DISPLACE");
                SimCommand::Displace {
                    north_m: p.within(1, "north m", &HORIZONTAL_STEP_M)?,
                    east_m: p.within(2, "east m", &HORIZONTAL_STEP_M)?,
                    up_m: p.within(3, "up m", &UP_OFFSET_M)?,
                    hold_s: p.within(4, "hold s", &limits::HOLD_S)?,
                }
            }
            CMD_RELEASE => SimCommand::Release,
            CMD_RESET => SimCommand::Reset,
            CMD_PAUSE => SimCommand::Pause {
                paused: params("PAUSE").flag(1, "1 = pause, 0 = resume")?,
            },
            CMD_WIND => {
                let p = params("WIND");
                let [north_m_s, east_m_s, down_m_s] =
                    p.three_within(["north m/s", "east m/s", "down m/s"], &limits::WIND_M_S)?;
                SimCommand::Wind {
                    north_m_s,
                    east_m_s,
                    down_m_s,
                    gust_sigma_m_s: p.within(4, "gust sigma m/s", &limits::GUST_SIGMA_M_S)?,
                }
            }
            CMD_TARGET => {
                let p = params("TARGET");
                let path = match p.raw(2) {
                    v if v.is_nan() => None,
                    0.0 => Some(TargetPathKind::Parked),
                    1.0 => Some(TargetPathKind::Line),
                    2.0 => Some(TargetPathKind::Circle),
                    _ => {
                        return Err(p.error(2, "path", "0 parked, 1 line, 2 circle or NaN (keep)"));
                    }
                };
                let speed_m_s = if p.raw(3).is_nan() {
                    None
                } else {
                    Some(p.within(3, "speed m/s", &limits::TARGET_SPEED_M_S)?)
                };
                SimCommand::Target {
                    running: p.flag(1, "1 = start, 0 = stop")?,
                    path,
                    speed_m_s,
                }
            }
            CMD_LINK_FAULT => {
                let p = params("LINK_FAULT");
                let direction = match p.raw(3) {
                    0.0 => LinkDirection::Both,
                    1.0 => LinkDirection::ToFirmware,
                    2.0 => LinkDirection::FromFirmware,
                    _ => {
                        return Err(p.error(
                            3,
                            "direction",
                            "0 both, 1 to the firmware, 2 from the firmware",
                        ));
                    }
                };
                SimCommand::LinkFault {
                    latency_ms: p.within(1, "latency ms", &LINK_LATENCY_MS)?,
                    loss: p.within(2, "loss fraction", &LINK_LOSS)?,
                    direction,
                }
            }
            _ => return Ok(None),
        };
        Ok(Some(command))
    }

    /// The COMMAND_LONG that carries this command (unused params 0, confirmation 0).
    pub fn to_command_long(&self, target_system: u8, target_component: u8) -> MavMessage {
        let f = |v: f64| v as f32;
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        let (command, [param1, param2, param3, param4]) = match *self {
            SimCommand::HoldAttitude {
                roll_offset_deg,
                pitch_offset_deg,
                yaw_offset_deg,
                duration_s,
            } => (
                CMD_HOLD_ATTITUDE,
                [
                    f(roll_offset_deg),
                    f(pitch_offset_deg),
                    f(yaw_offset_deg),
                    f(duration_s),
                ],
            ),
            SimCommand::Displace {
                north_m,
                east_m,
                up_m,
                hold_s,
            } => (CMD_DISPLACE, [f(north_m), f(east_m), f(up_m), f(hold_s)]),
            SimCommand::Release => (CMD_RELEASE, [0.0; 4]),
            SimCommand::Reset => (CMD_RESET, [0.0; 4]),
            SimCommand::Pause { paused } => (CMD_PAUSE, [flag(paused), 0.0, 0.0, 0.0]),
            SimCommand::Wind {
                north_m_s,
                east_m_s,
                down_m_s,
                gust_sigma_m_s,
            } => (
                CMD_WIND,
                [f(north_m_s), f(east_m_s), f(down_m_s), f(gust_sigma_m_s)],
            ),
            SimCommand::Target {
                running,
                path,
                speed_m_s,
            } => {
                let path = match path {
                    None => f32::NAN,
                    Some(TargetPathKind::Parked) => 0.0,
                    Some(TargetPathKind::Line) => 1.0,
                    Some(TargetPathKind::Circle) => 2.0,
                };
                (
                    CMD_TARGET,
                    [flag(running), path, speed_m_s.map_or(f32::NAN, f), 0.0],
                )
            }
            SimCommand::LinkFault {
                latency_ms,
                loss,
                direction,
            } => {
                let direction = match direction {
                    LinkDirection::Both => 0.0,
                    LinkDirection::ToFirmware => 1.0,
                    LinkDirection::FromFirmware => 2.0,
                };
                (CMD_LINK_FAULT, [f(latency_ms), f(loss), direction, 0.0])
            }
        };
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1,
            param2,
            param3,
            param4,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command,
            target_system,
            target_component,
            confirmation: 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command_long(message: MavMessage) -> COMMAND_LONG_DATA {
        match message {
            MavMessage::COMMAND_LONG(data) => data,
            other => panic!("not a COMMAND_LONG: {other:?}"),
        }
    }

    #[test]
    fn every_command_round_trips_through_command_long() {
        let commands = [
            SimCommand::HoldAttitude {
                roll_offset_deg: 15.0,
                pitch_offset_deg: -10.0,
                yaw_offset_deg: 30.0,
                duration_s: 0.0,
            },
            SimCommand::Displace {
                north_m: 0.5,
                east_m: -0.25,
                up_m: 1.0,
                hold_s: 2.0,
            },
            SimCommand::Release,
            SimCommand::Reset,
            SimCommand::Pause { paused: true },
            SimCommand::Pause { paused: false },
            SimCommand::Wind {
                north_m_s: 3.0,
                east_m_s: -1.0,
                down_m_s: 0.0,
                gust_sigma_m_s: 0.5,
            },
            SimCommand::Target {
                running: true,
                path: Some(TargetPathKind::Circle),
                speed_m_s: Some(0.5),
            },
            SimCommand::Target {
                running: false,
                path: None,
                speed_m_s: None,
            },
            SimCommand::LinkFault {
                latency_ms: 20.0,
                loss: 0.25,
                direction: LinkDirection::FromFirmware,
            },
            SimCommand::LinkFault {
                latency_ms: 0.0,
                loss: 0.0,
                direction: LinkDirection::Both,
            },
        ];
        for command in commands {
            let data = command_long(command.to_command_long(1, crate::ids::SIM_COMPONENT_ID));
            assert_eq!((data.target_system, data.target_component), (1, 51));
            assert_eq!(
                SimCommand::from_command_long(&data),
                Ok(Some(command)),
                "{command:?}"
            );
        }
        let data = command_long(SimCommand::Reset.to_command_long(1, 51));
        assert_eq!(data.command as u32, 31013);
        let data = command_long(SimCommand::Pause { paused: true }.to_command_long(1, 51));
        assert_eq!((data.command as u32, data.param1), (31014, 1.0));
    }

    #[test]
    fn other_commands_are_not_ours() {
        let data = COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            ..COMMAND_LONG_DATA::DEFAULT
        };
        assert_eq!(SimCommand::from_command_long(&data), Ok(None));
    }

    #[test]
    fn errors_name_the_bad_parameter() {
        let with = |command, params: [f32; 4]| COMMAND_LONG_DATA {
            command,
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: params[3],
            ..COMMAND_LONG_DATA::DEFAULT
        };
        for (data, text) in [
            (
                with(CMD_HOLD_ATTITUDE, [1.0, 2.0, 3.0, -1.0]),
                "HOLD_ATTITUDE param4 (duration s) = -1: expected a number within 0..=3600 s",
            ),
            (
                with(CMD_DISPLACE, [0.0, 0.0, 5e4, 0.0]),
                "DISPLACE param3 (up m) = 50000: expected a number within -10000..=10000 m",
            ),
            (
                with(CMD_WIND, [1e6, 0.0, 0.0, 0.0]),
                "WIND param1 (north m/s) = 1e6: expected a number within -50..=50 m/s",
            ),
            (
                with(CMD_TARGET, [1.0, f32::NAN, 1e30, 0.0]),
                "TARGET param3 (speed m/s) = 1e30: expected a number within 0..=20 m/s",
            ),
            (
                with(CMD_DISPLACE, [f32::NAN, 0.0, 0.0, 0.0]),
                "DISPLACE param1 (north m) = NaN",
            ),
            (
                with(CMD_PAUSE, [0.5, 0.0, 0.0, 0.0]),
                "PAUSE param1 (1 = pause, 0 = resume) = 0.5: expected 0 or 1",
            ),
            (
                with(CMD_WIND, [0.0, 0.0, f32::INFINITY, 0.0]),
                "WIND param3 (down m/s) = inf",
            ),
            (
                with(CMD_TARGET, [1.0, 3.0, 1.0, 0.0]),
                "TARGET param2 (path) = 3",
            ),
            (with(CMD_TARGET, [2.0, 1.0, 1.0, 0.0]), "TARGET param1"),
            (
                with(CMD_LINK_FAULT, [0.0, 1.5, 0.0, 0.0]),
                "LINK_FAULT param2 (loss fraction) = 1.5: expected a number within 0..=1",
            ),
            (
                with(CMD_LINK_FAULT, [-5.0, 0.1, 0.0, 0.0]),
                "LINK_FAULT param1 (latency ms) = -5: expected a number within 0..=10000 ms",
            ),
            (
                with(CMD_LINK_FAULT, [5.0, 0.1, 3.0, 0.0]),
                "LINK_FAULT param3 (direction) = 3",
            ),
            (
                with(CMD_TARGET, [1.0, 1.0, -2.0, 0.0]),
                "TARGET param3 (speed m/s) = -2",
            ),
        ] {
            let error = SimCommand::from_command_long(&data).unwrap_err();
            assert!(error.to_string().starts_with(text), "{error}");
        }
    }
}
