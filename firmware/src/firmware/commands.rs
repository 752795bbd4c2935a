//! Commands and setpoints from ground stations: COMMAND_LONG / COMMAND_INT (each answered by one COMMAND_ACK
//! from component 1 in the same call, refusals with a STATUSTEXT reason), SET_MODE,
//! SET_POSITION_TARGET_LOCAL_NED, SET_ATTITUDE_TARGET, PING and TIMESYNC.

use mavlink::MavHeader;
use mavlink::dialects::common::{
    AttitudeTargetTypemask, COMMAND_ACK_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA, MavCmd,
    MavFrame, MavMessage, MavModeFlag, MavResult, MavSeverity, PositionTargetTypemask,
    SET_ATTITUDE_TARGET_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA, TIMESYNC_DATA,
};
#[allow(deprecated)] // PING and SET_MODE are deprecated but still sent by ground stations.
use mavlink::dialects::common::{PING_DATA, SET_MODE_DATA};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use protocol::ids::{SIM_COMPONENT_ID, SIM_SYSTEM_ID};

use super::{AttitudeCommand, Firmware, Landed, Route};
use crate::messages;
use crate::mode::{self, FlightMode};

/// MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm in flight (PX4's magic number).
const FORCE_MAGIC: f32 = 21196.0;
/// AUTOPILOT_VERSION message id.
const MSG_AUTOPILOT_VERSION: u32 = 148;
/// HOME_POSITION message id.
const MSG_HOME_POSITION: u32 = 242;

/// A command as COMMAND_LONG or COMMAND_INT carries it (COMMAND_INT's x, y, z as params 5, 6, 7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Command {
    command: MavCmd,
    params: [f32; 7],
}

impl Command {
    pub(super) fn from_long(data: &COMMAND_LONG_DATA) -> Command {
        let first = [data.param1, data.param2, data.param3, data.param4];
        Command::new(data.command, first, [data.param5, data.param6, data.param7])
    }

    pub(super) fn from_int(data: &COMMAND_INT_DATA) -> Command {
        let first = [data.param1, data.param2, data.param3, data.param4];
        Command::new(data.command, first, [data.x as f32, data.y as f32, data.z])
    }

    /// A command with params 1 to 4 from `first` and params 5 to 7 from `last`.
    fn new(command: MavCmd, first: [f32; 4], last: [f32; 3]) -> Command {
        let mut params = [0.0; 7];
        params[..4].copy_from_slice(&first);
        params[4..].copy_from_slice(&last);
        Command { command, params }
    }
}

/// A refusal: the result and the STATUSTEXT reason.
pub(super) type Refusal = (MavResult, String);

/// The outcome of a command: accepted, or refused with a reason.
type Outcome = Result<(), Refusal>;

fn temporarily_rejected(reason: impl Into<String>) -> Refusal {
    (MavResult::MAV_RESULT_TEMPORARILY_REJECTED, reason.into())
}

fn denied(reason: impl Into<String>) -> Refusal {
    (MavResult::MAV_RESULT_DENIED, reason.into())
}

impl Firmware {
    /// Executes one command and answers it with one COMMAND_ACK toward where it came from.
    pub(super) fn on_command(&mut self, origin: Route, from: &MavHeader, command: &Command) {
        let [p1, p2, p3, _, _, _, p7] = command.params;
        if command.command == MavCmd::MAV_CMD_INJECT_FAILURE && self.settings.failure_injection {
            self.pass_on_failure(origin, from, command);
            return;
        }
        let mut replies = Vec::new();
        let outcome = match command.command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if p1 == 1.0 => self.arm(),
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if p1 == 0.0 => {
                self.disarm_command(p2 == FORCE_MAGIC)
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                Err(denied(format!("arm/disarm: param1 {p1} not 0 or 1")))
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => self.takeoff(origin, p7),
            MavCmd::MAV_CMD_MISSION_START => self.start_mission(p1),
            MavCmd::MAV_CMD_INJECT_FAILURE => {
                Err(denied("failure injection disabled (SYS_FAILURE_EN 0)"))
            }
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT => {
                if self.on_mission_set_current(p1 as u16) {
                    Ok(())
                } else {
                    Err(denied(format!("mission: no item {p1}")))
                }
            }
            #[allow(deprecated)]
            // Superseded by REQUEST_MESSAGE 242, still sent by ground stations.
            MavCmd::MAV_CMD_GET_HOME_POSITION => {
                self.request_message(MSG_HOME_POSITION as f32, &mut replies)
            }
            MavCmd::MAV_CMD_NAV_LAND => self.request_mode(FlightMode::Land),
            MavCmd::MAV_CMD_DO_SET_MODE => self.set_px4_mode(p1, p2, p3),
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => self.set_message_interval(p1, p2),
            MavCmd::MAV_CMD_REQUEST_MESSAGE => self.request_message(p1, &mut replies),
            #[allow(deprecated)]
            // Superseded by REQUEST_MESSAGE 148, still sent by older ground stations.
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                replies.push(messages::autopilot_version(self.uid));
                Ok(())
            }
            other => Err((
                MavResult::MAV_RESULT_UNSUPPORTED,
                format!("command {} unsupported", other as u32),
            )),
        };
        self.acknowledge(origin, from, command.command, outcome);
        for reply in replies {
            self.send(origin, reply);
        }
    }

    /// MAV_CMD_INJECT_FAILURE: passed on to the simulator, which realises it (PX4 SITL accepts it too, so
    /// MAVSDK's Failure plugin works against this firmware); the simulator's COMMAND_ACK is relayed to the
    /// sender ([`Firmware::on_simulator_ack`]).
    fn pass_on_failure(&mut self, origin: Route, from: &MavHeader, command: &Command) {
        self.pending_failure = Some((origin, *from));
        let message = protocol::mapping::command_long(
            SIM_SYSTEM_ID,
            SIM_COMPONENT_ID,
            MavCmd::MAV_CMD_INJECT_FAILURE,
            command.params,
        );
        self.send(Route::Sim, message);
    }

    /// A COMMAND_ACK from the simulator: the answer to a passed-on MAV_CMD_INJECT_FAILURE goes to whoever
    /// asked.
    pub(super) fn on_simulator_ack(&mut self, data: &COMMAND_ACK_DATA) {
        if data.command != MavCmd::MAV_CMD_INJECT_FAILURE {
            return;
        }
        let Some((origin, from)) = self.pending_failure.take() else {
            return;
        };
        let ack = protocol::mapping::command_ack(
            data.command,
            data.result,
            from.system_id as u8,
            from.component_id,
        );
        self.send(origin, ack);
    }

    /// COMMAND_ACK toward the sender, and a STATUSTEXT with the reason of a refusal (at debug severity for
    /// commands this firmware does not implement, which ground stations send unasked).
    fn acknowledge(&mut self, origin: Route, from: &MavHeader, command: MavCmd, outcome: Outcome) {
        let result = match outcome {
            Ok(()) => MavResult::MAV_RESULT_ACCEPTED,
            Err((result, reason)) => {
                let severity = if result == MavResult::MAV_RESULT_UNSUPPORTED {
                    MavSeverity::MAV_SEVERITY_DEBUG
                } else {
                    MavSeverity::MAV_SEVERITY_WARNING
                };
                self.say(origin, severity, &reason);
                result
            }
        };
        let ack = protocol::mapping::command_ack(
            command,
            result,
            from.system_id as u8,
            from.component_id,
        );
        self.send(origin, ack);
    }

    /// Why the vehicle cannot arm now, if it cannot (also the SYS_STATUS pre-arm bit). The camera cannot see
    /// the mark from the floor, so arming does not wait for a position: position modes fly level until the
    /// mark is in view.
    pub(super) fn arming_refusal(&self) -> Option<Refusal> {
        if self.clock.time_usec.is_none() {
            return Some(temporarily_rejected("arming refused: no HIL_SENSOR yet"));
        }
        if self.mode == FlightMode::Land {
            return Some(denied("arming refused: in land mode"));
        }
        let status = self.estimator.status();
        if !status.attitude_ok {
            return Some(temporarily_rejected("arming refused: attitude aligning"));
        }
        if !status.height_ok {
            return Some(temporarily_rejected(
                "arming refused: no height (range/baro)",
            ));
        }
        if self.home.alt_amsl_m.is_none() {
            return Some(temporarily_rejected("arming refused: no home altitude yet"));
        }
        None
    }

    /// Arms (home set and the estimator's level calibration done here), unless a check refuses.
    fn arm(&mut self) -> Outcome {
        if self.armed {
            return Ok(());
        }
        if let Some(refusal) = self.arming_refusal() {
            return Err(refusal);
        }
        // PX4's level-horizon and gyro calibration at rest, just before the motors start.
        if !self.estimator.calibrate_level() {
            return Err(temporarily_rejected(
                "arming refused: not at rest (level calibration)",
            ));
        }
        // The estimator's z is the height above the floor: home is on the floor under the vehicle (its
        // latitude, longitude and altitude are the low-passed fixes of the time on the floor).
        let nav = self.estimator.nav_state();
        self.home.pos_ned_m = Vector3::new(nav.pos_ned_m.x, nav.pos_ned_m.y, 0.0);
        self.armed = true;
        self.landed = Landed::OnGround;
        self.cascade.reset();
        self.position_was_ok = self.position_ok();
        let mode = self.mode;
        self.enter_mode(mode);
        self.say(Route::Gcs, MavSeverity::MAV_SEVERITY_INFO, "armed");
        if let Some(home) = self.home_position() {
            self.send(Route::Gcs, home);
        }
        Ok(())
    }

    /// Disarms on the floor; in flight only when forced.
    fn disarm_command(&mut self, force: bool) -> Outcome {
        if !self.armed {
            return Ok(());
        }
        if self.landed != Landed::OnGround && !force {
            return Err(denied("disarm refused: flying (param2 21196 forces)"));
        }
        self.disarm(MavSeverity::MAV_SEVERITY_INFO, "disarmed");
        Ok(())
    }

    /// MAV_CMD_NAV_TAKEOFF as PX4 reads it (param7 AMSL altitude, NaN = default height). Refused while
    /// disarmed (PX4 1.14 accepts it and climbs at the next arming, which surprises whoever arms next).
    fn takeoff(&mut self, origin: Route, param7: f32) -> Outcome {
        if !self.armed {
            return Err(denied("takeoff refused: disarmed (arm first)"));
        }
        let Some(home_alt) = self.home.alt_amsl_m else {
            return Err(temporarily_rejected(
                "takeoff refused: no home altitude yet",
            ));
        };
        self.check_mode_change(FlightMode::Takeoff)?;
        let height = self.settings.commander.takeoff_height(param7, home_alt);
        if let Some(notice) = &height.notice {
            self.say(origin, MavSeverity::MAV_SEVERITY_WARNING, notice);
        }
        self.takeoff_height_m = height.height_m;
        self.enter_mode(FlightMode::Takeoff);
        Ok(())
    }

    /// Whether a mode may be entered now.
    fn check_mode_change(&self, mode: FlightMode) -> Outcome {
        if let Some(reason) = &self.failsafe
            && mode != FlightMode::Land
        {
            return Err(temporarily_rejected(format!(
                "failsafe ({reason}): landing"
            )));
        }
        if mode.needs_position() && !self.position_ok() {
            return Err(temporarily_rejected(format!(
                "{}: no position (mark not seen)",
                mode.name()
            )));
        }
        if mode == FlightMode::Takeoff && self.home.alt_amsl_m.is_none() {
            return Err(temporarily_rejected(
                "takeoff refused: no home altitude yet",
            ));
        }
        if mode == FlightMode::Mission
            && let Some(refusal) = self.mission_refusal()
        {
            return Err(refusal);
        }
        Ok(())
    }

    /// MAV_CMD_MISSION_START: the mission from item `first` (param1) in mission mode.
    fn start_mission(&mut self, first: f32) -> Outcome {
        self.check_mode_change(FlightMode::Mission)?;
        if !self.on_mission_set_current(first.max(0.0) as u16) {
            return Err(denied(format!("mission: no item {first}")));
        }
        self.request_mode(FlightMode::Mission)
    }

    /// Enters a mode after the checks; entering take-off this way climbs to the default height.
    fn request_mode(&mut self, mode: FlightMode) -> Outcome {
        self.check_mode_change(mode)?;
        if mode == FlightMode::Takeoff && self.mode != FlightMode::Takeoff {
            self.takeoff_height_m = self.settings.commander.default_takeoff_height_m;
        }
        if mode != self.mode {
            self.enter_mode(mode);
        }
        Ok(())
    }

    /// MAV_CMD_DO_SET_MODE: param1 base mode (custom-mode flag required), param2 PX4 main mode, param3 sub.
    fn set_px4_mode(&mut self, base_mode: f32, main: f32, sub: f32) -> Outcome {
        let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits();
        if (base_mode as u8) & custom == 0 {
            return Err(denied("set mode: only PX4 custom modes"));
        }
        if mode::is_px4_hold(main as u8, sub as u8) {
            // AUTO.LOITER (MAVSDK asks for it before arming in mission mode, and to pause a mission): hold
            // where the vehicle is.
            return self.request_mode(self.hold_mode());
        }
        let Some(mode) = FlightMode::from_px4(main as u8, sub as u8) else {
            return Err(denied(format!(
                "set mode: PX4 mode {main}/{sub} not flown here"
            )));
        };
        self.request_mode(mode)
    }

    /// SET_MODE (deprecated, still sent by older tools): the same as MAV_CMD_DO_SET_MODE, acknowledged so.
    #[allow(deprecated)]
    pub(super) fn on_set_mode(&mut self, origin: Route, from: &MavHeader, data: &SET_MODE_DATA) {
        let (main, sub) = mode::px4_main_sub(data.custom_mode);
        let outcome = self.set_px4_mode(
            f32::from(data.base_mode.bits()),
            f32::from(main),
            f32::from(sub),
        );
        self.acknowledge(origin, from, MavCmd::MAV_CMD_DO_SET_MODE, outcome);
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL for the streams this firmware sends.
    fn set_message_interval(&mut self, message_id: f32, interval_us: f32) -> Outcome {
        match self.streams.set_interval(message_id as u32, interval_us) {
            Some(true) => Ok(()),
            Some(false) => Err(denied(format!("interval {interval_us} us invalid"))),
            None => Err((
                MavResult::MAV_RESULT_UNSUPPORTED,
                format!("message {message_id} not streamed"),
            )),
        }
    }

    /// MAV_CMD_REQUEST_MESSAGE: AUTOPILOT_VERSION, HOME_POSITION and every streamed message, sent once.
    fn request_message(&mut self, message_id: f32, replies: &mut Vec<MavMessage>) -> Outcome {
        let id = message_id as u32;
        let message = match id {
            MSG_AUTOPILOT_VERSION => Some(messages::autopilot_version(self.uid)),
            MSG_HOME_POSITION => match self.home_position() {
                Some(home) => Some(home),
                None => return Err(temporarily_rejected("no home position yet")),
            },
            _ => self.streamed_message(id),
        };
        match message {
            Some(message) => {
                replies.push(message);
                Ok(())
            }
            None => Err((
                MavResult::MAV_RESULT_UNSUPPORTED,
                format!("message {id} not available"),
            )),
        }
    }

    /// SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED = the estimator's mark frame): the full setpoint in
    /// position mode, the height in altitude mode, ignored otherwise. Fields the type mask ignores keep their
    /// value; velocity and acceleration are feedforward to the position loop; heights are capped at the
    /// ceiling.
    pub(super) fn on_position_target(&mut self, data: &SET_POSITION_TARGET_LOCAL_NED_DATA) {
        if data.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
            return;
        }
        let mask = data.type_mask;
        let use_field =
            |flag: PositionTargetTypemask, value: f32| !mask.contains(flag) && value.is_finite();
        let ceiling_z = self.home.pos_ned_m.z - self.settings.commander.max_height_m;
        let setpoint = &mut self.setpoint;
        match self.mode {
            FlightMode::Position => {
                let fields = [
                    (
                        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE,
                        data.x,
                    ),
                    (
                        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE,
                        data.y,
                    ),
                    (
                        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE,
                        data.z,
                    ),
                ];
                for (axis, (flag, value)) in fields.into_iter().enumerate() {
                    if use_field(flag, value) {
                        setpoint.pos_ned_m[axis] = f64::from(value);
                    }
                }
                let velocity = [
                    (
                        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE,
                        data.vx,
                    ),
                    (
                        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE,
                        data.vy,
                    ),
                    (
                        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
                        data.vz,
                    ),
                ];
                setpoint.vel_ned_m_s = feedforward(velocity, &use_field);
                let acceleration = [
                    (
                        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE,
                        data.afx,
                    ),
                    (
                        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE,
                        data.afy,
                    ),
                    (
                        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
                        data.afz,
                    ),
                ];
                setpoint.acc_ned_m_s2 =
                    if mask.contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_FORCE_SET) {
                        Vector3::zeros()
                    } else {
                        feedforward(acceleration, &use_field)
                    };
                if use_field(
                    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE,
                    data.yaw,
                ) {
                    setpoint.yaw_rad = f64::from(data.yaw);
                }
            }
            FlightMode::Altitude => {
                if use_field(
                    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE,
                    data.z,
                ) {
                    setpoint.pos_ned_m.z = f64::from(data.z);
                }
            }
            _ => return,
        }
        setpoint.pos_ned_m.z = setpoint.pos_ned_m.z.max(ceiling_z);
    }

    /// SET_ATTITUDE_TARGET in attitude mode: the quaternion's roll, pitch and yaw, body rates as
    /// feedforward unless masked. The thrust field is not used: the vertical loop holds the altitude.
    pub(super) fn on_attitude_target(&mut self, data: &SET_ATTITUDE_TARGET_DATA) {
        if self.mode != FlightMode::Attitude {
            return;
        }
        let mask = data.type_mask;
        if !mask.contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) {
            let [w, x, y, z] = data.q.map(f64::from);
            let q = Quaternion::new(w, x, y, z);
            if q.coords.iter().all(|c| c.is_finite()) && q.norm() > 0.5 {
                self.attitude_command.att_frd_to_ned = UnitQuaternion::from_quaternion(q);
            }
        }
        let rates = [
            (
                AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
                data.body_roll_rate,
            ),
            (
                AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
                data.body_pitch_rate,
            ),
            (
                AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
                data.body_yaw_rate,
            ),
        ];
        let mut rate = Vector3::zeros();
        for (axis, (flag, value)) in rates.into_iter().enumerate() {
            if !mask.contains(flag) && value.is_finite() {
                rate[axis] = f64::from(value);
            }
        }
        self.attitude_command = AttitudeCommand {
            rate_frd_rad_s: rate,
            ..self.attitude_command
        };
    }

    /// PING request (target 0): answered with the same time and sequence, addressed to the sender.
    #[allow(deprecated)]
    pub(super) fn on_ping(&mut self, origin: Route, from: &MavHeader, data: &PING_DATA) {
        let reply = MavMessage::PING(PING_DATA {
            time_usec: data.time_usec,
            seq: data.seq,
            target_system: from.system_id as u8,
            target_component: from.component_id,
        });
        self.send(origin, reply);
    }

    /// TIMESYNC request (tc1 = 0): answered with our simulated time in ns, as PX4 does.
    pub(super) fn on_timesync(&mut self, origin: Route, from: &MavHeader, data: &TIMESYNC_DATA) {
        if data.tc1 != 0 {
            return;
        }
        let now_ns = self.clock.time_usec.map_or(0, |t| t as i64 * 1000);
        let reply = MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: now_ns,
            ts1: data.ts1,
            target_system: from.system_id as u8,
            target_component: from.component_id,
        });
        self.send(origin, reply);
    }
}

/// A feedforward vector from masked fields: ignored or non-finite components are zero.
fn feedforward(
    fields: [(PositionTargetTypemask, f32); 3],
    use_field: &impl Fn(PositionTargetTypemask, f32) -> bool,
) -> Vector3<f64> {
    let mut v = Vector3::zeros();
    for (axis, (flag, value)) in fields.into_iter().enumerate() {
        if use_field(flag, value) {
            v[axis] = f64::from(value);
        }
    }
    v
}
