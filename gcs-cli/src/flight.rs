//! Flying the vehicle as a ground station does: arm, take off, modes, setpoints, and getting back to a steady
//! hover over the mark between steps. Only standard MAVLink to the autopilot (component 1) and sim control to
//! the simulator; every wait is in simulated time.
//!
//! Two ways to fly, [`FlightStyle`]: the reference firmware takes attitude and mark-relative position
//! setpoints in its own modes and reads the camera itself; PX4 is flown with nothing PX4 v1.14 does not
//! accept from a ground station — OFFBOARD on setpoints streamed before and during the switch, a centred
//! MANUAL_CONTROL stream for its stick modes, and the ground station as the off-board vision computer
//! ([`crate::companion`]): the mark's position from the simulator's camera sightings.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use anyhow::{Context as _, bail};
use mavlink::dialects::common::{
    AttitudeTargetTypemask, MANUAL_CONTROL_DATA, MavCmd, MavFrame, MavMessage, MavResult,
    PositionTargetTypemask, SET_ATTITUDE_TARGET_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::UnitQuaternion;
use protocol::ids::AUTOPILOT_COMPONENT_ID;
use protocol::px4_mode;
use protocol::sim_control::SimCommand;
use tokio::task::JoinHandle;

use crate::analysis::SetpointFrame;
use crate::companion::{self, MarkTracker};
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
/// Simulated interval of the streamed setpoints and MANUAL_CONTROL (PX4 counts offboard control lost after
/// COM_OF_LOSS_T, 1 s, and manual control after COM_RC_LOSS_T, 0.5 s, of its own time), s.
const STREAM_PERIOD_S: f64 = 0.02;
/// Simulated time the setpoints stream before the switch to OFFBOARD (PX4 refuses OFFBOARD without them), s.
const STREAM_LEAD_S: f64 = 0.5;
/// Thrust assumed for a hover when the autopilot's ATTITUDE_TARGET has shown none yet.
const DEFAULT_HOVER_THRUST: f64 = 0.5;

/// How a firmware is flown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightStyle {
    /// The bench's reference firmware: its attitude, altitude, position and track modes take
    /// SET_ATTITUDE_TARGET and mark-relative SET_POSITION_TARGET_LOCAL_NED directly, and it reads the camera.
    Reference,
    /// PX4 v1.14: attitude and position flights in OFFBOARD (attitude setpoints with the ground station
    /// holding the height; position setpoints over the mark from the ground station's vision computer),
    /// altitude flights in ALTCTL with centred sticks (MANUAL_CONTROL), take-off and land as commands.
    Px4,
}

impl FlightStyle {
    /// PX4 main and sub mode numbers that realise `mode` in this style.
    fn main_sub(self, mode: Mode) -> (u8, u8) {
        match (self, mode) {
            (FlightStyle::Px4, Mode::Attitude | Mode::Position | Mode::Track) => {
                (px4_mode::MAIN_OFFBOARD, 0)
            }
            _ => mode.px4_main_sub(),
        }
    }

    /// HEARTBEAT `custom_mode` that shows `mode` in this style.
    fn custom_mode(self, mode: Mode) -> u32 {
        let (main, sub) = self.main_sub(mode);
        px4_mode::custom_mode(main, sub)
    }

    /// What the firmware's position setpoints are measured from.
    pub fn setpoint_frame(self) -> SetpointFrame {
        match self {
            FlightStyle::Reference => SetpointFrame::Floor,
            FlightStyle::Px4 => SetpointFrame::Own,
        }
    }

    /// What drives each flight, for the report.
    pub fn describe(self) -> &'static str {
        match self {
            FlightStyle::Reference => {
                "the reference firmware's own modes: SET_ATTITUDE_TARGET in attitude mode (it holds the \
                 height), mark-relative SET_POSITION_TARGET_LOCAL_NED in position mode, its track mode \
                 reading the camera itself"
            }
            FlightStyle::Px4 => {
                "PX4 as a ground station flies it: OFFBOARD position setpoints over the mark from the ground \
                 station acting as the off-board vision computer (the simulator's camera sightings projected \
                 with PX4's attitude and rangefinder) for hover, track and the position check; OFFBOARD \
                 attitude setpoints with the ground station holding the height for the attitude steps and \
                 check; ALTCTL with centred MANUAL_CONTROL sticks for the altitude hold and check; \
                 MAV_CMD_NAV_TAKEOFF and AUTO.LAND"
            }
        }
    }
}

/// What the ground station streams to PX4 besides its centred MANUAL_CONTROL.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Setpoints {
    /// Nothing (yet).
    Idle,
    /// OFFBOARD position: over the mark, at `offset_ned_m` from it, moving with it (the mark followed by
    /// `tracker` while the camera sees it, predicted on from the last sighting while it does not).
    OverMark {
        offset_ned_m: [f64; 3],
        yaw_rad: f64,
        tracker: MarkTracker,
    },
    /// OFFBOARD attitude, the height held at `z_hold_m` of the autopilot's local frame.
    Attitude {
        attitude: Euler,
        hover_thrust: f64,
        z_hold_m: f64,
    },
}

impl Setpoints {
    /// The messages for this period (updates the mark kept).
    fn messages(&mut self, t: &Telemetry, system: u8) -> Vec<MavMessage> {
        let mut messages = vec![MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
            target: system,
            x: 0,
            y: 0,
            z: 500,
            r: 0,
            ..MANUAL_CONTROL_DATA::default()
        })];
        match self {
            Setpoints::Idle => {}
            Setpoints::OverMark {
                offset_ned_m,
                yaw_rad,
                tracker,
            } => {
                if let (Some(mark), Some(sighting)) =
                    (companion::mark_in_local_frame(t), t.sighting)
                {
                    if let (Some(local), Some(truth), Some(target)) =
                        (t.local_pos_ned_m, t.truth_pos_ned_m, t.target_pos_ned_m)
                    {
                        let error: [f64; 2] =
                            std::array::from_fn(|i| mark[i] - (local[i] + target[i] - truth[i]));
                        tracing::debug!(
                            "vision computer: mark at {mark:.2?} in the autopilot's frame, off by \
                             {error:.3?} m from the truth"
                        );
                    }
                    tracker.update(sighting.capture_time_s, mark);
                }
                let now_s = t.sim_time_s.unwrap_or_default();
                // Before any sighting (the mark out of the camera's view, e.g. after the attitude
                // experiment's drift) the operator points the autopilot at the mark: where the truth sees
                // it, in the autopilot's frame. Without the truth, it holds where it believes it is.
                let pointed = || {
                    let (here, [off_n, off_e], height) = (
                        t.local_pos_ned_m?,
                        t.truth_offset_from_mark_m()?,
                        t.truth_altitude_m()?,
                    );
                    Some([here[0] - off_n, here[1] - off_e, here[2] + height])
                };
                let over = |mark: [f64; 3]| std::array::from_fn(|i| mark[i] + offset_ned_m[i]);
                let (target, velocity) = match (tracker.at(now_s), pointed(), t.local_pos_ned_m) {
                    (Some((mark, velocity)), _, _) => (over(mark), velocity),
                    (None, Some(mark), _) => (over(mark), [0.0, 0.0]),
                    (None, None, Some(here)) => (here, [0.0, 0.0]),
                    (None, None, None) => return messages,
                };
                messages.push(position_target(system, target, Some(velocity), *yaw_rad));
            }
            Setpoints::Attitude {
                attitude,
                hover_thrust,
                z_hold_m,
            } => {
                let thrust = companion::height_hold_thrust(t, *z_hold_m, *hover_thrust);
                messages.push(attitude_target(system, *attitude, thrust, false));
            }
        }
        messages
    }
}

/// The PX4 setpoint stream: a task sending [`Setpoints`] every [`STREAM_PERIOD_S`] of simulated time.
struct Stream {
    setpoints: Arc<Mutex<Setpoints>>,
    task: JoinHandle<()>,
}

impl Drop for Stream {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl Stream {
    fn start(session: Arc<Session>) -> Stream {
        let setpoints = Arc::new(Mutex::new(Setpoints::Idle));
        let shared = Arc::clone(&setpoints);
        let task = tokio::spawn(async move {
            let mut sent_s = f64::NEG_INFINITY;
            loop {
                let due = |t: &Telemetry| {
                    t.sim_time_s
                        .is_some_and(|now| now >= sent_s + STREAM_PERIOD_S)
                        && t.firmware.is_some()
                };
                if session
                    .wait_until(due, Duration::from_secs(1))
                    .await
                    .is_err()
                {
                    continue;
                }
                let messages = session.with(|t| {
                    sent_s = t.sim_time_s.unwrap_or(sent_s);
                    let system = t.firmware.as_ref().map_or(1, |f| f.system_id);
                    lock(&shared).messages(t, system)
                });
                for message in &messages {
                    if let Err(e) = session.send(message) {
                        tracing::debug!("setpoint stream: {e:#}");
                    }
                }
            }
        });
        Stream { setpoints, task }
    }
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// SET_POSITION_TARGET_LOCAL_NED of a position, a horizontal velocity feed-forward when given (vertical 0;
/// velocity ignored otherwise) and a heading.
fn position_target(
    system: u8,
    pos_ned_m: [f64; 3],
    vel_ne_m_s: Option<[f64; 2]>,
    yaw_rad: f64,
) -> MavMessage {
    let mut ignore = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    if vel_ne_m_s.is_none() {
        ignore |= PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
    }
    let [x, y, z] = pos_ned_m.map(|v| v as f32);
    let [vx, vy] = vel_ne_m_s.unwrap_or_default().map(|v| v as f32);
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        x,
        y,
        z,
        vx,
        vy,
        yaw: yaw_rad as f32,
        type_mask: ignore,
        target_system: system,
        target_component: AUTOPILOT_COMPONENT_ID,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
    })
}

/// SET_ATTITUDE_TARGET of an attitude and a collective thrust (ignored when `thrust_ignored`: the reference
/// firmware holds the height itself); body rates ignored.
fn attitude_target(system: u8, attitude: Euler, thrust: f64, thrust_ignored: bool) -> MavMessage {
    let q =
        UnitQuaternion::from_euler_angles(attitude.roll_rad, attitude.pitch_rad, attitude.yaw_rad);
    let q = [q.w, q.i, q.j, q.k].map(|v| v as f32);
    let mut type_mask = AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
        | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
        | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE;
    if thrust_ignored {
        type_mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE;
    }
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        q,
        thrust: thrust as f32,
        target_system: system,
        target_component: AUTOPILOT_COMPONENT_ID,
        type_mask,
        ..SET_ATTITUDE_TARGET_DATA::default()
    })
}

/// The vehicle, seen through a session.
pub struct Flight {
    session: Arc<Session>,
    style: FlightStyle,
    stream: Option<Stream>,
}

impl Flight {
    /// Flies through `session` (which must have seen the autopilot's HEARTBEAT) in the reference firmware's
    /// style.
    pub fn new(session: Arc<Session>) -> Flight {
        Flight::with_style(session, FlightStyle::Reference)
    }

    /// Flies through `session` in `style`; for PX4 the MANUAL_CONTROL and setpoint stream starts now.
    pub fn with_style(session: Arc<Session>, style: FlightStyle) -> Flight {
        let stream = (style == FlightStyle::Px4).then(|| Stream::start(Arc::clone(&session)));
        Flight {
            session,
            style,
            stream,
        }
    }

    /// How this flight flies the firmware.
    pub fn style(&self) -> FlightStyle {
        self.style
    }

    /// Replaces what the PX4 stream sends (no-op for the reference firmware).
    fn stream(&self, setpoints: Setpoints) {
        if let Some(stream) = &self.stream {
            *lock(&stream.setpoints) = setpoints;
        }
    }

    /// Changes what the PX4 stream sends, in place.
    fn update_stream(&self, f: impl FnOnce(&mut Setpoints)) {
        if let Some(stream) = &self.stream {
            f(&mut lock(&stream.setpoints));
        }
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
    ///
    /// PX4 climbs to MIS_TAKEOFF_ALT by its own height estimate, which follows the GPS's (and is metres off
    /// where the GPS is): its take-off is done once it has left AUTO.TAKEOFF in the air; its position
    /// flights then hold the height over the mark by the rangefinder.
    pub async fn takeoff(&self) -> anyhow::Result<()> {
        self.command_takeoff().await?;
        let style = self.style;
        let done = |t: &Telemetry| {
            !Self::taking_off(t)
                && t.truth_altitude_m().is_some_and(|a| match style {
                    FlightStyle::Reference => (a - TAKEOFF_HEIGHT_M).abs() < HEIGHT_TOLERANCE_M,
                    FlightStyle::Px4 => a > ON_FLOOR_M,
                })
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

    /// MAV_CMD_DO_SET_MODE with PX4's custom main/sub mode for `mode` in this flight's style; waits until the
    /// HEARTBEAT shows it. For PX4's OFFBOARD flights the setpoints stream first.
    pub async fn set_mode(&self, mode: Mode) -> anyhow::Result<()> {
        if self.style == FlightStyle::Px4 {
            self.prepare_px4_stream(mode).await?;
        }
        let (main, sub) = self.style.main_sub(mode);
        let wanted = self.style.custom_mode(mode);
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
                px4_mode_name(wanted),
                self.last_status()
            );
        }
        let shown = |t: &Telemetry| t.firmware.as_ref().is_some_and(|f| f.custom_mode == wanted);
        if !self.session.wait_sim(shown, 3.0).await? {
            bail!(
                "mode {} was accepted but the HEARTBEAT never showed it",
                px4_mode_name(wanted)
            );
        }
        Ok(())
    }

    /// The stream PX4 needs before and during `mode`: OFFBOARD attitude (level at the present heading, the
    /// hover thrust it last showed, the present height held), OFFBOARD position over the mark at the take-off
    /// height, or just the sticks.
    async fn prepare_px4_stream(&self, mode: Mode) -> anyhow::Result<()> {
        let (yaw_rad, z_m, hover_thrust) = self.session.with(|t| {
            let hover = t.history.as_ref().and_then(|h| {
                let now = t.sim_time_s?;
                let window = h.attitude_target.window(now - 1.0, now + 1.0);
                (!window.is_empty()).then(|| {
                    window.iter().map(|(_, a)| a.thrust).sum::<f64>() / window.len() as f64
                })
            });
            (
                t.attitude.map_or(0.0, |a| a.yaw_rad),
                t.local_pos_ned_m.map_or(-TAKEOFF_HEIGHT_M, |p| p[2]),
                hover
                    .or(t.attitude_target.map(|a| a.thrust))
                    .unwrap_or(DEFAULT_HOVER_THRUST),
            )
        });
        let setpoints = match mode {
            Mode::Attitude => Setpoints::Attitude {
                attitude: Euler {
                    yaw_rad,
                    ..Euler::default()
                },
                hover_thrust,
                z_hold_m: z_m,
            },
            Mode::Position | Mode::Track => Setpoints::OverMark {
                offset_ned_m: [0.0, 0.0, -TAKEOFF_HEIGHT_M],
                yaw_rad,
                tracker: MarkTracker::default(),
            },
            Mode::Altitude | Mode::Land | Mode::Takeoff | Mode::Mission => return Ok(()),
        };
        self.stream(setpoints);
        self.session.sleep_sim(STREAM_LEAD_S).await?;
        Ok(())
    }

    /// Whether the HEARTBEAT shows `mode` as this flight's style realises it (for PX4's OFFBOARD modes, with
    /// the stream that makes it that mode).
    pub fn in_mode(&self, mode: Mode) -> bool {
        let streams = |s: &Setpoints| match mode {
            Mode::Attitude => matches!(s, Setpoints::Attitude { .. }),
            Mode::Position | Mode::Track => matches!(s, Setpoints::OverMark { .. }),
            Mode::Altitude | Mode::Land | Mode::Takeoff | Mode::Mission => true,
        };
        self.mode() == Some(self.style.custom_mode(mode))
            && self
                .stream
                .as_ref()
                .is_none_or(|stream| streams(&lock(&stream.setpoints)))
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

    /// A position (NED, relative to the mark) and heading: SET_POSITION_TARGET_LOCAL_NED to the reference
    /// firmware (its frame is the mark's); for PX4 the offset from the mark its OFFBOARD stream flies to.
    pub fn goto(&self, pos_ned_m: [f64; 3], yaw_rad: f64) -> anyhow::Result<()> {
        match self.style {
            FlightStyle::Reference => self.session.send(&position_target(
                self.firmware_system()?,
                pos_ned_m,
                None,
                yaw_rad,
            )),
            FlightStyle::Px4 => {
                self.update_stream(|s| {
                    if let Setpoints::OverMark {
                        offset_ned_m,
                        yaw_rad: yaw,
                        ..
                    } = s
                    {
                        (*offset_ned_m, *yaw) = (pos_ned_m, yaw_rad);
                    }
                });
                Ok(())
            }
        }
    }

    /// An attitude: SET_ATTITUDE_TARGET with the thrust ignored to the reference firmware (it holds the
    /// height); for PX4 the attitude of its OFFBOARD stream, whose thrust holds the height.
    pub fn attitude(&self, attitude: Euler) -> anyhow::Result<()> {
        match self.style {
            FlightStyle::Reference => self.session.send(&attitude_target(
                self.firmware_system()?,
                attitude,
                DEFAULT_HOVER_THRUST,
                true,
            )),
            FlightStyle::Px4 => {
                self.update_stream(|s| {
                    if let Setpoints::Attitude { attitude: a, .. } = s {
                        *a = attitude;
                    }
                });
                Ok(())
            }
        }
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
            match self.style {
                FlightStyle::Reference => {
                    notes.push(
                        "the vehicle was on the floor while armed: simulator reset".to_string(),
                    );
                    self.session.sim(SimCommand::Reset).await?;
                }
                FlightStyle::Px4 => {
                    // PX4's estimator would take a reset vehicle for a failure and refuse to arm.
                    notes.push("the vehicle was on the floor while armed: disarmed".to_string());
                    self.force_disarm().await?;
                }
            }
            self.session.sleep_sim(1.0).await?;
        }
        self.arm().await?;
        self.takeoff().await?;
        Ok(notes)
    }

    /// Airborne, in position mode, back over the mark at the take-off height, heading kept.
    pub async fn hover_over_mark(&self) -> anyhow::Result<Vec<String>> {
        let notes = self.ensure_airborne().await?;
        if !self.in_mode(Mode::Position) {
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
