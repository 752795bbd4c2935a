//! Flying the vehicle as a ground station does: arm, take off, modes, setpoints, and getting back to a steady
//! hover over the mark between steps. Only standard MAVLink to the autopilot (component 1) and sim control to
//! the simulator; every wait is in simulated time.

use std::sync::Arc;

use anyhow::{Context as _, bail};
use mavlink::dialects::common::{
    AttitudeTargetTypemask, MavCmd, MavFrame, MavMessage, MavResult, PositionTargetTypemask,
    SET_ATTITUDE_TARGET_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::UnitQuaternion;
use protocol::ids::AUTOPILOT_COMPONENT_ID;
use protocol::sim_control::SimCommand;

use crate::mode::{Mode, px4_mode_name};
use crate::session::Session;
use crate::telemetry::{Euler, Telemetry};

/// The reference firmware's default take-off height (MAV_CMD_NAV_TAKEOFF param7 = NaN), m.
pub const TAKEOFF_HEIGHT_M: f64 = 1.5;
/// Simulated time allowed for the estimator to settle before arming is accepted, s.
const ARM_TIMEOUT_S: f64 = 30.0;
/// Simulated time allowed for the HEARTBEAT to show an accepted arming or disarming, s.
const ARMING_SHOWN_S: f64 = 3.0;
/// MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm in flight (PX4's magic number).
const FORCE_DISARM: f32 = 21196.0;
/// Simulated time a temporarily refused mode change is retried, s.
const MODE_RETRY_S: f64 = 5.0;
/// Simulated time allowed for a take-off, s.
const TAKEOFF_TIMEOUT_S: f64 = 20.0;
/// Simulated time allowed to fly back over the mark, s.
const RETURN_TIMEOUT_S: f64 = 15.0;
/// Close enough over the mark to start a step, m.
const OVER_MARK_M: f64 = 0.1;
/// Over the mark for this long, on its own, before a hover counts (a vehicle just let go over the mark is
/// there by the hand's doing, not the firmware's), simulated s.
const STEADY_OVER_MARK_S: f64 = 2.0;
/// Close enough to the take-off height, m.
const HEIGHT_TOLERANCE_M: f64 = 0.15;
/// Below this true altitude the vehicle counts as on the floor, m.
const ON_FLOOR_M: f64 = 0.3;

/// The vehicle, seen through a session.
pub struct Flight {
    session: Arc<Session>,
}

impl Flight {
    /// Flies through `session` (which must have seen the autopilot's HEARTBEAT).
    pub fn new(session: Arc<Session>) -> Flight {
        Flight { session }
    }

    /// The session.
    pub fn session(&self) -> &Arc<Session> {
        &self.session
    }

    fn firmware_system(&self) -> anyhow::Result<u8> {
        self.session
            .with(|t| t.firmware.as_ref().map(|f| f.system_id))
            .context("no HEARTBEAT from the autopilot (component 1) yet")
    }

    fn last_status(&self) -> String {
        self.session.with(|t| {
            t.status_texts
                .back()
                .map_or(String::new(), |s| format!(" (last STATUSTEXT: \"{s}\")"))
        })
    }

    async fn firmware_command(
        &self,
        command: MavCmd,
        params: [f32; 7],
    ) -> anyhow::Result<MavResult> {
        let system = self.firmware_system()?;
        self.session
            .command(system, AUTOPILOT_COMPONENT_ID, command, params)
            .await
    }

    /// Arms, retrying while the firmware answers TEMPORARILY_REJECTED (estimator settling).
    pub async fn arm(&self) -> anyhow::Result<()> {
        let deadline = self.session.current_sim_time().await? + ARM_TIMEOUT_S;
        loop {
            let result = self
                .firmware_command(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                )
                .await?;
            match result {
                MavResult::MAV_RESULT_ACCEPTED => break,
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                    if self.session.current_sim_time().await? < deadline =>
                {
                    self.session.sleep_sim(0.5).await?;
                }
                other => bail!(
                    "the firmware refused to arm: {other:?}{}",
                    self.last_status()
                ),
            }
        }
        self.heartbeat_shows_armed(true).await
    }

    /// Disarms at once, in flight too (param2 [`FORCE_DISARM`]), and waits for the HEARTBEAT to show it.
    pub async fn force_disarm(&self) -> anyhow::Result<()> {
        let result = self
            .firmware_command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [0.0, FORCE_DISARM, 0.0, 0.0, 0.0, 0.0, 0.0],
            )
            .await?;
        if result != MavResult::MAV_RESULT_ACCEPTED {
            bail!(
                "the firmware refused to disarm: {result:?}{}",
                self.last_status()
            );
        }
        self.heartbeat_shows_armed(false).await
    }

    /// Waits for the HEARTBEAT to show the accepted arming state `armed`.
    async fn heartbeat_shows_armed(&self, armed: bool) -> anyhow::Result<()> {
        let shown = |t: &Telemetry| t.firmware.as_ref().is_some_and(|f| f.armed == armed);
        if !self.session.wait_sim(shown, ARMING_SHOWN_S).await? {
            let state = if armed { "armed" } else { "disarmed" };
            bail!("the firmware accepted, but its HEARTBEAT never showed the vehicle {state}");
        }
        Ok(())
    }

    /// Sends MAV_CMD_NAV_TAKEOFF with the default height (param7 NaN: the firmware's own default).
    async fn command_takeoff(&self) -> anyhow::Result<()> {
        let mut params = [0.0; 7];
        params[3..].fill(f32::NAN);
        let result = self
            .firmware_command(MavCmd::MAV_CMD_NAV_TAKEOFF, params)
            .await?;
        if result != MavResult::MAV_RESULT_ACCEPTED {
            bail!(
                "the firmware refused to take off: {result:?}{}",
                self.last_status()
            );
        }
        Ok(())
    }

    fn taking_off(t: &Telemetry) -> bool {
        t.firmware
            .as_ref()
            .is_some_and(|f| f.custom_mode == Mode::Takeoff.custom_mode())
    }

    /// Takes off to the default height and waits until the vehicle holds it.
    pub async fn takeoff(&self) -> anyhow::Result<()> {
        self.command_takeoff().await?;
        let done = |t: &Telemetry| {
            !Self::taking_off(t)
                && t.truth_altitude_m()
                    .is_some_and(|a| (a - TAKEOFF_HEIGHT_M).abs() < HEIGHT_TOLERANCE_M)
        };
        if !self.session.wait_sim(done, TAKEOFF_TIMEOUT_S).await? {
            let altitude = self.session.with(Telemetry::truth_altitude_m);
            bail!(
                "take-off did not reach {TAKEOFF_HEIGHT_M} m within {TAKEOFF_TIMEOUT_S} s of simulated time \
                 (true altitude {}){}",
                altitude.map_or("unknown".to_string(), |a| format!("{a:.2} m")),
                self.last_status()
            );
        }
        Ok(())
    }

    /// Arms and takes off while the simulator holds the vehicle at the take-off height: waits until the
    /// firmware leaves its take-off mode. Returns a note if it did not.
    pub async fn takeoff_held(&self) -> anyhow::Result<Vec<String>> {
        self.arm().await?;
        self.command_takeoff().await?;
        let done = |t: &Telemetry| !Self::taking_off(t);
        if self.session.wait_sim(done, TAKEOFF_TIMEOUT_S).await? {
            Ok(Vec::new())
        } else {
            Ok(vec![format!(
                "held at the take-off height, the firmware stayed in its take-off mode{}",
                self.last_status()
            )])
        }
    }

    /// MAV_CMD_DO_SET_MODE with PX4's custom main/sub mode; waits until the HEARTBEAT shows it.
    pub async fn set_mode(&self, mode: Mode) -> anyhow::Result<()> {
        let (main, sub) = mode.px4_main_sub();
        let deadline = self.session.current_sim_time().await? + MODE_RETRY_S;
        let result = loop {
            let result = self
                .firmware_command(
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [1.0, f32::from(main), f32::from(sub), 0.0, 0.0, 0.0, 0.0],
                )
                .await?;
            // A mode that needs an estimate not ready yet (the mark not seen) is refused for now: retry.
            if result != MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                || self.session.current_sim_time().await? >= deadline
            {
                break result;
            }
            self.session.sleep_sim(0.5).await?;
        };
        if result != MavResult::MAV_RESULT_ACCEPTED {
            bail!(
                "the firmware refused mode {}: {result:?}{}",
                px4_mode_name(mode.custom_mode()),
                self.last_status()
            );
        }
        let shown = |t: &Telemetry| {
            t.firmware
                .as_ref()
                .is_some_and(|f| f.custom_mode == mode.custom_mode())
        };
        if !self.session.wait_sim(shown, 3.0).await? {
            bail!(
                "mode {} was accepted but the HEARTBEAT never showed it",
                px4_mode_name(mode.custom_mode())
            );
        }
        Ok(())
    }

    /// `Some(explanation)` when the HEARTBEAT shows the firmware disarmed.
    pub fn not_armed(&self) -> Option<String> {
        let armed = self
            .session
            .with(|t| t.firmware.as_ref().is_some_and(|f| f.armed));
        (!armed).then(|| format!("the firmware is disarmed{}", self.last_status()))
    }

    /// The current mode, from the HEARTBEAT.
    pub fn mode(&self) -> Option<u32> {
        self.session
            .with(|t| t.firmware.as_ref().map(|f| f.custom_mode))
    }

    /// SET_POSITION_TARGET_LOCAL_NED: a position (NED, relative to the mark) and heading.
    pub fn goto(&self, pos_ned_m: [f64; 3], yaw_rad: f64) -> anyhow::Result<()> {
        let ignore = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
        let [x, y, z] = pos_ned_m.map(|v| v as f32);
        self.session
            .send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
                SET_POSITION_TARGET_LOCAL_NED_DATA {
                    x,
                    y,
                    z,
                    yaw: yaw_rad as f32,
                    type_mask: ignore,
                    target_system: self.firmware_system()?,
                    target_component: AUTOPILOT_COMPONENT_ID,
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                    ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
                },
            ))
    }

    /// SET_ATTITUDE_TARGET: an attitude (body rates and throttle ignored; the firmware holds the altitude).
    pub fn attitude(&self, attitude: Euler) -> anyhow::Result<()> {
        let q = UnitQuaternion::from_euler_angles(
            attitude.roll_rad,
            attitude.pitch_rad,
            attitude.yaw_rad,
        );
        let q = [q.w, q.i, q.j, q.k].map(|v| v as f32);
        self.session
            .send(&MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                q,
                thrust: 0.5,
                target_system: self.firmware_system()?,
                target_component: AUTOPILOT_COMPONENT_ID,
                type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                    | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                    | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
                    | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE,
                ..SET_ATTITUDE_TARGET_DATA::default()
            }))
    }

    /// Makes sure the vehicle is armed and flying at the take-off height: starts it from the floor (resetting
    /// the simulator first if it came down armed, e.g. after a crash). Returns what it had to do.
    pub async fn ensure_airborne(&self) -> anyhow::Result<Vec<String>> {
        let mut notes = Vec::new();
        let (armed, altitude) = self.session.with(|t| {
            (
                t.firmware.as_ref().is_some_and(|f| f.armed),
                t.truth_altitude_m(),
            )
        });
        let flying = armed && altitude.is_some_and(|a| a > ON_FLOOR_M);
        if flying {
            return Ok(notes);
        }
        if armed {
            notes.push("the vehicle was on the floor while armed: simulator reset".to_string());
            self.session.sim(SimCommand::Reset).await?;
            self.session.sleep_sim(1.0).await?;
        }
        self.arm().await?;
        self.takeoff().await?;
        Ok(notes)
    }

    /// Airborne, in position mode, back over the mark at the take-off height, heading kept.
    pub async fn hover_over_mark(&self) -> anyhow::Result<Vec<String>> {
        let notes = self.ensure_airborne().await?;
        if self.mode() != Some(Mode::Position.custom_mode()) {
            self.set_mode(Mode::Position).await?;
        }
        let yaw = self.session.with(|t| t.attitude.map_or(0.0, |a| a.yaw_rad));
        self.goto([0.0, 0.0, -TAKEOFF_HEIGHT_M], yaw)?;
        let over = |t: &Telemetry| {
            t.truth_offset_from_mark_m()
                .is_some_and(|[n, e]| n.hypot(e) < OVER_MARK_M)
                && t.truth_altitude_m()
                    .is_some_and(|a| (a - TAKEOFF_HEIGHT_M).abs() < HEIGHT_TOLERANCE_M)
        };
        let deadline = self.session.current_sim_time().await? + RETURN_TIMEOUT_S;
        loop {
            let left_s = deadline - self.session.current_sim_time().await?;
            if left_s > 0.0 && self.session.wait_sim(over, left_s).await? {
                self.session.sleep_sim(STEADY_OVER_MARK_S).await?;
                if self.session.with(over) {
                    return Ok(notes);
                }
                continue;
            }
            let offset = self.session.with(Telemetry::truth_offset_from_mark_m);
            bail!(
                "the vehicle did not hover over the mark for {STEADY_OVER_MARK_S} s within \
                 {RETURN_TIMEOUT_S} s of simulated time (offset {}){}",
                offset.map_or("unknown".to_string(), |[n, e]| format!(
                    "N {n:+.2} m, E {e:+.2} m"
                )),
                self.last_status()
            );
        }
    }

    /// Lands (AUTO.LAND) and waits for the firmware to disarm on touchdown.
    pub async fn land(&self) -> anyhow::Result<()> {
        self.set_mode(Mode::Land).await?;
        let disarmed = |t: &Telemetry| t.firmware.as_ref().is_some_and(|f| !f.armed);
        if !self.session.wait_sim(disarmed, 20.0).await? {
            bail!(
                "the vehicle did not land and disarm within 20 s{}",
                self.last_status()
            );
        }
        Ok(())
    }
}
