//! Sim control: carrying out [`SimCommand`]s on the [`Simulation`] and deciding each COMMAND_ACK result.
//!
//! Every COMMAND_LONG addressed to component 51 gets an [`Outcome`]: ACCEPTED, DENIED (a parameter out of
//! range, an action that cannot be done now, or a command from the firmware link) or UNSUPPORTED (not a
//! simulator command); refusals carry the reason the server sends as STATUSTEXT. A SET_MESSAGE_INTERVAL for
//! HIL_STATE_QUATERNION — from the firmware for its state stream, from a ground station for the truth it
//! gets — is carried out by [`set_interval`].

use mavlink::dialects::common::{COMMAND_LONG_DATA, MavCmd, MavResult};
use nalgebra::Vector3;
use protocol::sim_control::{LinkDirection, SimCommand, TargetPathKind};
use vehicle_model::environment::WindConfig;
use vehicle_model::limits::number;

use crate::config::{ClockMode, TargetKind};
use crate::link_fault::{Direction, Fault, LinkFault};
use crate::sim::Simulation;

/// What became of a command.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// The COMMAND_ACK result.
    pub result: MavResult,
    /// What was done, or why not (the STATUSTEXT of a refusal).
    pub detail: String,
}

impl Outcome {
    fn accepted(detail: String) -> Self {
        Self {
            result: MavResult::MAV_RESULT_ACCEPTED,
            detail,
        }
    }

    fn denied(detail: String) -> Self {
        Self {
            result: MavResult::MAV_RESULT_DENIED,
            detail,
        }
    }

    /// True for ACCEPTED.
    pub fn is_accepted(&self) -> bool {
        self.result == MavResult::MAV_RESULT_ACCEPTED
    }
}

/// Carries out a COMMAND_LONG from a ground station (LINK_FAULT on `firmware_link`'s faults).
pub fn execute<O, I>(
    sim: &mut Simulation,
    firmware_link: &mut LinkFault<O, I>,
    mode: ClockMode,
    command: &COMMAND_LONG_DATA,
) -> Outcome {
    if command.command == MavCmd::MAV_CMD_INJECT_FAILURE {
        return inject_failure(sim, command);
    }
    match SimCommand::from_command_long(command) {
        Ok(Some(sim_command)) => apply(sim, firmware_link, mode, sim_command),
        Ok(None) => Outcome {
            result: MavResult::MAV_RESULT_UNSUPPORTED,
            detail: format!(
                "{:?} is not a simulator command (sim control uses MAV_CMD_USER_1..5 and \
                 MAV_CMD_WAYPOINT_USER_1..3)",
                command.command
            ),
        },
        Err(e) => Outcome::denied(e.to_string()),
    }
}

/// MAV_CMD_INJECT_FAILURE: ACCEPTED with what was injected, UNSUPPORTED for a combination not realised.
fn inject_failure(sim: &mut Simulation, command: &COMMAND_LONG_DATA) -> Outcome {
    match sim.inject_failure(command) {
        Ok(done) => Outcome::accepted(format!("failure injected: {done}")),
        Err(reason) => Outcome {
            result: MavResult::MAV_RESULT_UNSUPPORTED,
            detail: reason,
        },
    }
}

/// A COMMAND_LONG to component 51 from the firmware link: MAV_CMD_INJECT_FAILURE is carried out (the
/// reference firmware passes on what a ground station asked of it, as PX4 SITL accepts it), anything else
/// refused.
pub fn from_firmware(sim: &mut Simulation, command: &COMMAND_LONG_DATA) -> Outcome {
    if command.command == MavCmd::MAV_CMD_INJECT_FAILURE {
        return inject_failure(sim, command);
    }
    refuse_from_firmware(command)
}

/// The refusal of a COMMAND_LONG to component 51 that came from the firmware link.
fn refuse_from_firmware(command: &COMMAND_LONG_DATA) -> Outcome {
    Outcome::denied(format!(
        "{:?} refused: sim control is accepted only from ground-station links",
        command.command
    ))
}

fn target_kind(kind: TargetPathKind) -> TargetKind {
    match kind {
        TargetPathKind::Parked => TargetKind::Parked,
        TargetPathKind::Line => TargetKind::Line,
        TargetPathKind::Circle => TargetKind::Circle,
    }
}

fn apply<O, I>(
    sim: &mut Simulation,
    firmware_link: &mut LinkFault<O, I>,
    mode: ClockMode,
    command: SimCommand,
) -> Outcome {
    match command {
        SimCommand::LinkFault {
            latency_ms,
            loss,
            direction,
        } => link_fault(firmware_link, latency_ms, loss, direction),
        SimCommand::HoldAttitude {
            roll_offset_deg,
            pitch_offset_deg,
            yaw_offset_deg,
            duration_s,
        } => {
            sim.hold_attitude(
                [roll_offset_deg, pitch_offset_deg, yaw_offset_deg].map(f64::to_radians),
                duration_s,
            );
            Outcome::accepted(format!(
                "holding attitude offset roll {roll_offset_deg:+.1}° pitch {pitch_offset_deg:+.1}° \
                 yaw {yaw_offset_deg:+.1}° {}",
                until(duration_s)
            ))
        }
        SimCommand::Displace {
            north_m,
            east_m,
            up_m,
            hold_s,
        } => match sim.displace(Vector3::new(north_m, east_m, -up_m), hold_s) {
            Ok(()) => Outcome::accepted(format!(
                "displaced by north {north_m:+.2} m, east {east_m:+.2} m, up {up_m:+.2} m{}",
                if hold_s > 0.0 {
                    format!(", held {hold_s} s")
                } else {
                    String::new()
                }
            )),
            Err(reason) => Outcome::denied(format!("DISPLACE refused: {reason}")),
        },
        SimCommand::Release => Outcome::accepted(if sim.release() {
            "released".into()
        } else {
            "released (nothing was held)".into()
        }),
        SimCommand::Reset => {
            sim.reset_vehicle();
            Outcome::accepted("vehicle reset: landed at the origin (clock kept)".into())
        }
        SimCommand::Pause { paused } => {
            if paused && mode == ClockMode::Realtime {
                return Outcome::denied(
                    "PAUSE refused: needs --mode lockstep (a HITL board keeps its own clock)"
                        .into(),
                );
            }
            sim.set_paused(paused);
            Outcome::accepted(if paused { "paused" } else { "resumed" }.into())
        }
        SimCommand::Wind {
            north_m_s,
            east_m_s,
            down_m_s,
            gust_sigma_m_s,
        } => {
            sim.set_wind(WindConfig {
                mean_ned_m_s: Vector3::new(north_m_s, east_m_s, down_m_s),
                gust_sigma_m_s,
                ..sim.wind()
            });
            Outcome::accepted(format!(
                "wind N {north_m_s:+.1} E {east_m_s:+.1} D {down_m_s:+.1} m/s, gusts σ {gust_sigma_m_s:.1} m/s"
            ))
        }
        SimCommand::Target {
            running,
            path,
            speed_m_s,
        } => {
            sim.set_target(running, path.map(target_kind), speed_m_s);
            Outcome::accepted(format!(
                "target {}{}{}",
                if running { "started" } else { "stopped" },
                path.map(|p| format!(", path {p:?}").to_lowercase())
                    .unwrap_or_default(),
                speed_m_s.map(|v| format!(", {v} m/s")).unwrap_or_default()
            ))
        }
    }
}

/// LINK_FAULT: sets the latency and loss of one direction of the firmware link or both (0 and 0 clear).
fn link_fault<O, I>(
    faults: &mut LinkFault<O, I>,
    latency_ms: f64,
    loss: f64,
    direction: LinkDirection,
) -> Outcome {
    let fault = Fault {
        latency: std::time::Duration::from_secs_f64(latency_ms / 1000.0),
        loss,
    };
    let directions: &[Direction] = match direction {
        LinkDirection::Both => &[Direction::ToFirmware, Direction::FromFirmware],
        LinkDirection::ToFirmware => &[Direction::ToFirmware],
        LinkDirection::FromFirmware => &[Direction::FromFirmware],
    };
    for &d in directions {
        faults.set(d, fault);
    }
    let which = match direction {
        LinkDirection::Both => "both ways",
        LinkDirection::ToFirmware => "to the firmware",
        LinkDirection::FromFirmware => "from the firmware",
    };
    Outcome::accepted(if latency_ms == 0.0 && loss == 0.0 {
        format!("link faults cleared {which}")
    } else {
        format!(
            "firmware link {which}: {} ms added, {} % lost",
            number(latency_ms as f32),
            number((loss * 100.0) as f32)
        )
    })
}

fn until(duration_s: f64) -> String {
    if duration_s > 0.0 {
        format!("for {duration_s} s")
    } else {
        "until released".into()
    }
}

/// What a SET_MESSAGE_INTERVAL asks for (MAVLink's param2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MessageInterval {
    /// Every this many simulated µs (param2 > 0).
    EveryUs(u64),
    /// The stream's default (param2 = 0).
    Default,
    /// Stop it (param2 = −1).
    Off,
}

impl MessageInterval {
    /// The interval in µs, `default_us` for [`MessageInterval::Default`]; `None` for off.
    fn us_or(self, default_us: Option<u64>) -> Option<u64> {
        match self {
            MessageInterval::EveryUs(us) => Some(us),
            MessageInterval::Default => default_us,
            MessageInterval::Off => None,
        }
    }
}

/// Carries out a SET_MESSAGE_INTERVAL on the interval of `stream` (its name in the outcome; `default_us`
/// when the default is asked for): ACCEPTED with the new interval set, or DENIED with the bad parameter and
/// the interval unchanged.
pub fn set_interval(
    interval_us: &mut Option<u64>,
    command: &COMMAND_LONG_DATA,
    default_us: Option<u64>,
    stream: &str,
) -> Outcome {
    match message_interval(command) {
        Ok(asked) => {
            *interval_us = asked.us_or(default_us);
            Outcome::accepted(match *interval_us {
                Some(us) => format!("{stream} every {us} µs"),
                None => format!("{stream} off"),
            })
        }
        Err(reason) => Outcome::denied(reason),
    }
}

/// Longest interval a SET_MESSAGE_INTERVAL may set, simulated µs (an hour; −1 stops a stream).
pub const MAX_INTERVAL_US: f32 = 3.6e9;

/// Reads SET_MESSAGE_INTERVAL's param2. `Err` names the bad parameter and the accepted values.
fn message_interval(command: &COMMAND_LONG_DATA) -> Result<MessageInterval, String> {
    match command.param2 {
        v if v > 0.0 && v <= MAX_INTERVAL_US => {
            Ok(MessageInterval::EveryUs((v.round() as u64).max(1)))
        }
        0.0 => Ok(MessageInterval::Default),
        -1.0 => Ok(MessageInterval::Off),
        v => Err(format!(
            "SET_MESSAGE_INTERVAL param2 (interval µs) = {}: expected more than 0 and at most {} µs \
             (an hour), 0 (default) or -1 (off)",
            number(v),
            number(MAX_INTERVAL_US)
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::iris_config;
    use mavlink::dialects::common::{MavCmd, MavMessage};

    fn long(command: SimCommand) -> COMMAND_LONG_DATA {
        match command.to_command_long(1, 51) {
            MavMessage::COMMAND_LONG(data) => data,
            other => panic!("{other:?}"),
        }
    }

    /// `execute` on a firmware link without faults.
    fn execute_without_link_faults(
        sim: &mut Simulation,
        mode: ClockMode,
        command: &COMMAND_LONG_DATA,
    ) -> Outcome {
        execute(sim, &mut LinkFault::<(), ()>::new(0), mode, command)
    }

    #[test]
    fn link_faults_are_set_per_direction_and_cleared() {
        let mut sim = Simulation::new(&iris_config());
        let mut faults = LinkFault::<(), ()>::new(0);
        let fault = long(SimCommand::LinkFault {
            latency_ms: 30.0,
            loss: 0.2,
            direction: LinkDirection::ToFirmware,
        });
        let outcome = execute(&mut sim, &mut faults, ClockMode::Lockstep, &fault);
        assert!(outcome.is_accepted(), "{outcome:?}");
        assert_eq!(
            outcome.detail,
            "firmware link to the firmware: 30 ms added, 20 % lost"
        );
        let set = faults.fault(Direction::ToFirmware);
        assert_eq!(
            (set.latency.as_millis(), set.loss),
            (30, f64::from(0.2_f32))
        );
        assert_eq!(faults.fault(Direction::FromFirmware), Fault::default());
        let clear = long(SimCommand::LinkFault {
            latency_ms: 0.0,
            loss: 0.0,
            direction: LinkDirection::Both,
        });
        let outcome = execute(&mut sim, &mut faults, ClockMode::Lockstep, &clear);
        assert_eq!(outcome.detail, "link faults cleared both ways");
        assert!(!faults.is_active());
    }

    #[test]
    fn valid_commands_are_accepted_and_applied() {
        let mut sim = Simulation::new(&iris_config());
        let hold = long(SimCommand::HoldAttitude {
            roll_offset_deg: 10.0,
            pitch_offset_deg: 0.0,
            yaw_offset_deg: 0.0,
            duration_s: 0.0,
        });
        let outcome = execute_without_link_faults(&mut sim, ClockMode::Lockstep, &hold);
        assert!(outcome.is_accepted(), "{outcome:?}");
        crate::sim::tests::step_through_the_hand_move(&mut sim);
        assert!((sim.truth().euler_rad().0 - 10f64.to_radians()).abs() < 1e-9);
        let wind = long(SimCommand::Wind {
            north_m_s: 2.0,
            east_m_s: 0.0,
            down_m_s: 0.0,
            gust_sigma_m_s: 0.5,
        });
        assert!(execute_without_link_faults(&mut sim, ClockMode::Lockstep, &wind).is_accepted());
        assert_eq!(sim.wind().mean_ned_m_s.x, 2.0);
        assert_eq!(sim.wind().gust_sigma_m_s, 0.5);
        let pause = long(SimCommand::Pause { paused: true });
        assert!(execute_without_link_faults(&mut sim, ClockMode::Lockstep, &pause).is_accepted());
        assert!(sim.is_paused());
    }

    #[test]
    fn refusals_say_why() {
        let mut sim = Simulation::new(&iris_config());
        let mut bad = long(SimCommand::HoldAttitude {
            roll_offset_deg: 0.0,
            pitch_offset_deg: 0.0,
            yaw_offset_deg: 0.0,
            duration_s: 1.0,
        });
        bad.param4 = -1.0;
        let outcome = execute_without_link_faults(&mut sim, ClockMode::Lockstep, &bad);
        assert_eq!(outcome.result, MavResult::MAV_RESULT_DENIED);
        assert!(outcome.detail.contains("param4"), "{}", outcome.detail);

        let below = long(SimCommand::Displace {
            north_m: 0.0,
            east_m: 0.0,
            up_m: -1.0,
            hold_s: 0.0,
        });
        assert_eq!(
            execute_without_link_faults(&mut sim, ClockMode::Lockstep, &below).result,
            MavResult::MAV_RESULT_DENIED
        );

        let pause = long(SimCommand::Pause { paused: true });
        let outcome = execute_without_link_faults(&mut sim, ClockMode::Realtime, &pause);
        assert_eq!(outcome.result, MavResult::MAV_RESULT_DENIED);
        assert!(!sim.is_paused());

        let unknown = COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_NAV_TAKEOFF,
            ..long(SimCommand::Release)
        };
        assert_eq!(
            execute_without_link_faults(&mut sim, ClockMode::Lockstep, &unknown).result,
            MavResult::MAV_RESULT_UNSUPPORTED
        );
        assert_eq!(
            refuse_from_firmware(&unknown).result,
            MavResult::MAV_RESULT_DENIED
        );
    }

    #[test]
    fn message_interval_parameters() {
        let mut cmd = COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            param1: 115.0,
            param2: 5000.0,
            ..COMMAND_LONG_DATA::default()
        };
        assert_eq!(message_interval(&cmd), Ok(MessageInterval::EveryUs(5000)));
        cmd.param2 = -1.0;
        assert_eq!(message_interval(&cmd), Ok(MessageInterval::Off));
        cmd.param2 = 0.0;
        assert_eq!(message_interval(&cmd), Ok(MessageInterval::Default));
        cmd.param2 = f32::NAN;
        assert!(message_interval(&cmd).unwrap_err().contains("param2"));
        cmd.param2 = 1e30;
        let refused = message_interval(&cmd).unwrap_err();
        assert!(
            refused.contains("= 1e30") && refused.contains("3.6e9"),
            "{refused}"
        );
        assert_eq!(MessageInterval::EveryUs(7).us_or(Some(20_000)), Some(7));
        assert_eq!(MessageInterval::Default.us_or(Some(20_000)), Some(20_000));
        assert_eq!(MessageInterval::Default.us_or(None), None);
        assert_eq!(MessageInterval::Off.us_or(Some(20_000)), None);

        let mut interval = Some(20_000);
        cmd.param2 = 100_000.0;
        let outcome = set_interval(&mut interval, &cmd, Some(20_000), "truth");
        assert!(outcome.is_accepted());
        assert_eq!(outcome.detail, "truth every 100000 µs");
        assert_eq!(interval, Some(100_000));
        cmd.param2 = -2.0;
        let outcome = set_interval(&mut interval, &cmd, Some(20_000), "truth");
        assert_eq!(outcome.result, MavResult::MAV_RESULT_DENIED);
        assert_eq!(
            interval,
            Some(100_000),
            "a refused interval leaves it as it was"
        );
        cmd.param2 = 0.0;
        set_interval(&mut interval, &cmd, Some(20_000), "truth");
        assert_eq!(interval, Some(20_000));
    }
}
