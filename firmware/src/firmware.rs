//! [`Firmware`]: the flight stack as a pure state machine stepping on decoded MAVLink messages.
//!
//! Each call to [`Firmware::handle`] takes one received message and returns what to send, each with a
//! [`Route`]; [`Firmware::idle`] is called on a wall-clock tick for what must happen when no sensor data
//! arrives (heartbeats, the sensor-stall failsafe). No sockets, no clock of its own: simulated time is the
//! `time_usec` of the primary HIL_SENSOR, wall time is passed in. The [`crate::runner`] owns the links.
//!
//! One primary HIL_SENSOR (`id` 0) is one control cycle: estimator update, commander, the cascade, exactly
//! one HIL_ACTUATOR_CONTROLS back on the simulator link, then the telemetry that is due. Commands are
//! answered within the message that brought them (MAV_CMD_INJECT_FAILURE when the simulator has answered).
//!
//! Submodules, each an `impl Firmware` of one protocol: `commands` (COMMAND_LONG / COMMAND_INT, setpoints,
//! PING, TIMESYNC), `parameters` (the parameter protocol), `missions` (the mission protocol and the mission
//! flown), `telemetry` (the streams).

mod commands;
mod missions;
mod parameters;
mod telemetry;

use mavlink::MavHeader;
use mavlink::dialects::common::{
    BATTERY_STATUS_DATA, DISTANCE_SENSOR_DATA, HIL_GPS_DATA, HIL_SENSOR_DATA, LANDING_TARGET_DATA,
    MavLandedState, MavMessage, MavSeverity, VISION_POSITION_ESTIMATE_DATA,
};
use nalgebra::{UnitQuaternion, Vector3};
use protocol::command::RawCommand;
use protocol::ids::{AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::mapping;
use vehicle_model::battery::{BatteryConfig, BatteryReading};
use vehicle_model::control::{
    AttitudeSetpoint, Cascade, Gains, NavState, PositionSetpoint, TorqueThrust,
};
use vehicle_model::environment::{GeoPoint, STANDARD_GRAVITY_M_S2, geomag};
use vehicle_model::estimate::{Estimator, EstimatorConfig};
use vehicle_model::sensors::GpsSample;
use vehicle_model::{Airframe, MotorCommands, ROTOR_COUNT};

use crate::battery::BatteryThresholds;
use crate::commander::{CommanderConfig, LandDetector};
use crate::defect::Defect;
use crate::mission::Plans;
use crate::mode::FlightMode;
use crate::params::Settings;

use self::missions::{MissionProgress, MissionStep, Upload};
use self::telemetry::Streams;

/// The firmware's MAVLink system id: the simulated vehicle's (shared with the simulator, like PX4 SITL).
pub const SYSTEM_ID: u8 = SIM_SYSTEM_ID;
/// The firmware's MAVLink component id: MAV_COMP_ID_AUTOPILOT1.
pub const COMPONENT_ID: u8 = AUTOPILOT_COMPONENT_ID;

/// Control period assumed when the gap to the previous HIL_SENSOR is unusable (first sample, jump), s.
const DEFAULT_DT_S: f64 = 0.004;
/// Longest control period integrated as such, s (longer gaps are stalls, not steps).
const MAX_DT_S: f64 = 0.05;
/// The vertical-only modes never divide the vertical thrust by less than this tilt cosine (60°).
const MIN_TILT_COS: f64 = 0.5;
/// Home altitude low-pass gain per barometer sample while disarmed.
const HOME_ALT_FILTER_GAIN: f64 = 0.1;
/// Home latitude, longitude and altitude: the mean of the first GPS fixes, then kept (a receiver's error
/// wanders for minutes, so following it would only move the home under a mission planned from it, as PX4
/// keeps its home once set).
const HOME_GPS_FIXES: u32 = 20;
/// A GPS fix older than this (simulated time) is not used, s.
const GPS_TIMEOUT_S: f64 = 1.0;
/// Longest wall-clock gap between heartbeats (and, without HIL_SENSOR, between SYS_STATUS), s.
const WALL_HEARTBEAT_PERIOD_S: f64 = 1.0;

/// Where an outgoing message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    /// The simulator link (HIL_ACTUATOR_CONTROLS; replies to what arrived there).
    Sim,
    /// The ground-station path: the GCS link, or the simulator link when there is none (it routes it on).
    Gcs,
    /// Every link once (HEARTBEAT: each peer must hear the vehicle first).
    All,
}

/// One message to send and where.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    /// Which link(s).
    pub route: Route,
    /// The message.
    pub message: MavMessage,
}

/// Everything tunable in the firmware besides the airframe and the gains.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FirmwareConfig {
    /// The commander's heights, speeds and timeouts.
    pub commander: CommanderConfig,
    /// The estimator's tuning.
    pub estimator: EstimatorConfig,
    /// A deliberate defect (None: the firmware as designed).
    pub defect: Option<Defect>,
}

/// Whether and how the vehicle is in the air (EXTENDED_SYS_STATE `landed_state`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Landed {
    /// On the floor: disarmed, or armed with the motors idle.
    OnGround,
    /// Climbing in [`FlightMode::Takeoff`].
    Takeoff,
    /// Flying.
    InAir,
    /// Descending in [`FlightMode::Land`].
    Landing,
}

impl Landed {
    /// The MAVLink landed state.
    pub fn mav(self) -> MavLandedState {
        match self {
            Landed::OnGround => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            Landed::Takeoff => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
            Landed::InAir => MavLandedState::MAV_LANDED_STATE_IN_AIR,
            Landed::Landing => MavLandedState::MAV_LANDED_STATE_LANDING,
        }
    }
}

/// What the position layer does horizontally.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Horizontal {
    /// Hold the horizontal setpoint (a position estimate relative to the mark is available).
    Hold,
    /// No position: drive the estimated horizontal velocity to zero.
    Brake,
    /// No horizontal feedback at all (the attitude is commanded; only the vertical loop and the heading act).
    Free,
}

/// The direct attitude command of [`FlightMode::Attitude`] (SET_ATTITUDE_TARGET).
#[derive(Debug, Clone, Copy, PartialEq)]
struct AttitudeCommand {
    att_frd_to_ned: UnitQuaternion<f64>,
    rate_frd_rad_s: Vector3<f64>,
}

/// Home: where the vehicle armed. Its altitude follows the barometer (or GPS) while disarmed.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Home {
    /// Altitude above mean sea level, m; `None` before the first barometer or GPS sample.
    alt_amsl_m: Option<f64>,
    /// Position in the estimator's frame, m: horizontally where the vehicle armed, z on the floor (0).
    pos_ned_m: Vector3<f64>,
    /// Latitude and longitude, degrees, when GPS is present.
    lat_lon_deg: Option<(f64, f64)>,
    /// GPS fixes averaged into it so far (up to [`HOME_GPS_FIXES`]).
    gps_fixes: u32,
}

/// Sensor arrival times on the simulated clock (the latest primary HIL_SENSOR's time at arrival), s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Arrivals {
    range_s: Option<f64>,
    /// A camera fix of either kind.
    mark_s: Option<f64>,
    /// A LANDING_TARGET (preferred over VISION_POSITION_ESTIMATE).
    landing_target_s: Option<f64>,
    gps: Option<GpsSample>,
}

/// The clocks: simulated time from HIL_SENSOR, wall time from the caller.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Clock {
    /// `time_usec` of the latest primary HIL_SENSOR.
    time_usec: Option<u64>,
    /// Wall time of its arrival, s.
    sensor_wall_s: Option<f64>,
    /// Wall time of the latest heartbeat, s.
    heartbeat_wall_s: Option<f64>,
    /// The current sensor stall has been handled.
    stall_reported: bool,
}

/// The reference flight firmware: estimator, commander and the paper's cascade behind PX4's HIL messages.
#[derive(Debug, Clone)]
pub struct Firmware {
    /// What a ground station may tune (PARAM_SET), [`crate::params`].
    settings: Settings,
    settings_revision: u64,
    defect: Option<Defect>,
    cascade: Cascade,
    estimator: Estimator,
    /// Collective thrust with every rotor at full speed (ATTITUDE_TARGET's normalisation), N.
    max_thrust_n: f64,
    uid: u64,
    armed: bool,
    mode: FlightMode,
    landed: Landed,
    /// Why a failsafe landing is under way.
    failsafe: Option<String>,
    setpoint: PositionSetpoint,
    attitude_command: AttitudeCommand,
    /// Target height above home of the take-off under way or asked for, m.
    takeoff_height_m: f64,
    land_detector: LandDetector,
    /// The estimator had a position at the previous armed cycle.
    position_was_ok: bool,
    home: Home,
    /// The latest attitude setpoint the cascade flew (None while not flying).
    attitude_setpoint: Option<AttitudeSetpoint>,
    clock: Clock,
    arrivals: Arrivals,
    streams: Streams,
    /// The stored mission, fence and rally plans.
    plans: Plans,
    /// A plan being uploaded.
    upload: Option<Upload>,
    /// Where the mission flown in [`FlightMode::Mission`] is.
    mission: MissionProgress,
    /// Who asked for the MAV_CMD_INJECT_FAILURE passed on to the simulator, awaiting its answer.
    pending_failure: Option<(Route, MavHeader)>,
    /// Tangent of the camera's narrower half field of view (how far off the mark a leg may go per metre).
    mark_view_tan: f64,
    /// The battery monitor's latest BATTERY_STATUS ([`crate::battery`]); `None` before one is heard.
    battery: Option<BatteryReading>,
    /// The pack as the airframe file has it (its nominal voltage is the supply fraction's base).
    battery_config: BatteryConfig,
    /// The motor commands of the latest cycle.
    motors: MotorCommands,
    statustext_chunk_id: u16,
    out: Vec<Outgoing>,
}

impl Firmware {
    /// A disarmed firmware in [`FlightMode::Position`] for this airframe (as the firmware believes it to be)
    /// and these gains.
    pub fn new(airframe: &Airframe, gains: &Gains, config: &FirmwareConfig) -> Firmware {
        let top_speed = airframe
            .motor
            .max_speed_rad_s
            .min(airframe.motor.gain_rad_s);
        let camera = &airframe.sensors.camera;
        Firmware {
            settings: Settings {
                gains: *gains,
                commander: config.commander,
                battery: BatteryThresholds::default(),
                failure_injection: false,
            },
            settings_revision: 0,
            defect: config.defect,
            cascade: Cascade::new(airframe, gains, STANDARD_GRAVITY_M_S2),
            estimator: Estimator::new(airframe, &config.estimator),
            max_thrust_n: ROTOR_COUNT as f64
                * airframe.thrust_coeff_n_per_rad2_s2
                * top_speed
                * top_speed,
            // "HIL" and the system id: stable across runs, distinct per vehicle.
            uid: 0x4849_4c00 | u64::from(SYSTEM_ID),
            armed: false,
            mode: FlightMode::Position,
            landed: Landed::OnGround,
            failsafe: None,
            setpoint: PositionSetpoint::hold(Vector3::zeros(), 0.0),
            attitude_command: AttitudeCommand {
                att_frd_to_ned: UnitQuaternion::identity(),
                rate_frd_rad_s: Vector3::zeros(),
            },
            takeoff_height_m: config.commander.default_takeoff_height_m,
            land_detector: LandDetector::default(),
            position_was_ok: false,
            home: Home {
                alt_amsl_m: None,
                pos_ned_m: Vector3::zeros(),
                lat_lon_deg: None,
                gps_fixes: 0,
            },
            attitude_setpoint: None,
            clock: Clock::default(),
            arrivals: Arrivals::default(),
            streams: Streams::default(),
            plans: Plans::default(),
            upload: None,
            mission: MissionProgress::default(),
            pending_failure: None,
            mark_view_tan: (0.5 * camera.fov_x_deg.min(camera.fov_y_deg))
                .to_radians()
                .tan(),
            battery: None,
            battery_config: airframe.battery.clone(),
            motors: [0.0; ROTOR_COUNT],
            statustext_chunk_id: 0,
            out: Vec::new(),
        }
    }

    /// Whether the motors are armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The flight mode.
    pub fn mode(&self) -> FlightMode {
        self.mode
    }

    /// Whether and how the vehicle is in the air.
    pub fn landed(&self) -> Landed {
        self.landed
    }

    /// Why a failsafe landing is under way, if one is.
    pub fn failsafe(&self) -> Option<&str> {
        self.failsafe.as_deref()
    }

    /// The estimate the controllers fly on.
    pub fn nav_state(&self) -> NavState {
        self.estimator.nav_state()
    }

    /// The position setpoint in force (estimator frame: horizontally relative to the mark).
    pub fn setpoint(&self) -> &PositionSetpoint {
        &self.setpoint
    }

    /// Takes one received message (`header` is its sender, `origin` the link it came on, `wall_s` a monotonic
    /// wall clock in seconds) and returns what to send. HIL inputs count only from the simulator link; ground
    /// truth (HIL_STATE_QUATERNION, DEBUG_VECT) and other systems' heartbeats are ignored.
    pub fn handle(
        &mut self,
        origin: Route,
        header: &MavHeader,
        message: &MavMessage,
        wall_s: f64,
    ) -> Vec<Outgoing> {
        match message {
            MavMessage::HIL_SENSOR(data) if origin == Route::Sim => {
                self.on_hil_sensor(data, wall_s)
            }
            MavMessage::DISTANCE_SENSOR(data) if origin == Route::Sim => {
                self.on_distance_sensor(data)
            }
            MavMessage::LANDING_TARGET(data) if origin == Route::Sim => {
                self.on_landing_target(data)
            }
            MavMessage::VISION_POSITION_ESTIMATE(data) if origin == Route::Sim => {
                self.on_vision_position(data);
            }
            MavMessage::HIL_GPS(data) if origin == Route::Sim => self.on_gps(data),
            // As PX4's MAVLink receiver: from any link, the own system, not the autopilot itself.
            MavMessage::BATTERY_STATUS(data)
                if header.system_id == u32::from(SYSTEM_ID)
                    && header.component_id != COMPONENT_ID =>
            {
                self.on_battery_status(data)
            }
            MavMessage::COMMAND_ACK(data)
                if origin == Route::Sim && header.component_id == SIM_COMPONENT_ID =>
            {
                self.on_simulator_ack(data);
            }
            MavMessage::COMMAND_LONG(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_command(origin, header, &commands::Command::from_long(data));
            }
            MavMessage::COMMAND_INT(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_command(origin, header, &commands::Command::from_int(data));
            }
            #[allow(deprecated)] // Older tools still send SET_MODE.
            MavMessage::SET_MODE(data) if data.target_system == SYSTEM_ID => {
                self.on_set_mode(origin, header, data)
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_position_target(data);
            }
            MavMessage::SET_ATTITUDE_TARGET(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_attitude_target(data);
            }
            #[allow(deprecated)] // Ground stations still send PING unasked.
            MavMessage::PING(data) if data.target_system == 0 => self.on_ping(origin, header, data),
            MavMessage::PARAM_REQUEST_LIST(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_param_request_list(origin);
            }
            MavMessage::PARAM_REQUEST_READ(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_param_request_read(origin, data);
            }
            MavMessage::PARAM_SET(data) if addressed(data.target_system, data.target_component) => {
                self.on_param_set(origin, data);
            }
            MavMessage::MISSION_COUNT(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_mission_count(origin, header, data);
            }
            MavMessage::MISSION_ITEM_INT(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_mission_item(origin, header, data);
            }
            #[allow(deprecated)] // Older tools still upload MISSION_ITEM.
            MavMessage::MISSION_ITEM(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_mission_item_float(origin, header, data);
            }
            MavMessage::MISSION_REQUEST_LIST(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_mission_request_list(origin, header, data);
            }
            MavMessage::MISSION_REQUEST_INT(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_mission_request_int(origin, header, data);
            }
            #[allow(deprecated)] // Older tools still download with MISSION_REQUEST.
            MavMessage::MISSION_REQUEST(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_mission_request_float(origin, header, data);
            }
            MavMessage::MISSION_CLEAR_ALL(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_mission_clear_all(origin, header, data);
            }
            #[allow(deprecated)] // Superseded by MAV_CMD_DO_SET_MISSION_CURRENT, still sent.
            MavMessage::MISSION_SET_CURRENT(data)
                if addressed(data.target_system, data.target_component) =>
            {
                self.on_mission_set_current_message(origin, data.seq);
            }
            MavMessage::TIMESYNC(data) if addressed(data.target_system, data.target_component) => {
                self.on_timesync(origin, header, data);
            }
            _ => {}
        }
        std::mem::take(&mut self.out)
    }

    /// A COMMAND_LONG or COMMAND_INT whose command id the dialect lacks (the frame did not decode; `command`
    /// was read from its raw payload by [`protocol::command::raw_command`]): whether it is addressed to this
    /// autopilot, which the runner then answers UNSUPPORTED by number.
    pub fn takes_undecoded_command(&self, command: &RawCommand) -> bool {
        addressed(command.target_system, command.target_component)
    }

    /// The wall-clock tick (call it every 100 ms or so, and once at start): a heartbeat whenever none went
    /// out for a wall-clock second (so the vehicle speaks first and stays visible however slow the
    /// simulation), SYS_STATUS with it while no HIL_SENSOR flows, and the sensor-stall failsafe when armed
    /// without HIL_SENSOR for [`CommanderConfig::sensor_timeout_wall_s`].
    pub fn idle(&mut self, wall_s: f64) -> Vec<Outgoing> {
        let since_sensor_s = self.clock.sensor_wall_s.map(|t| wall_s - t);
        if self.armed
            && !self.clock.stall_reported
            && since_sensor_s.is_some_and(|gap| gap > self.settings.commander.sensor_timeout_wall_s)
        {
            self.clock.stall_reported = true;
            let gap = since_sensor_s.unwrap_or_default();
            self.trigger_failsafe(&format!("no HIL_SENSOR for {gap:.1} s"));
        }
        // The heartbeat follows the simulated clock, but never lapses on the wall clock (a slow or stopped
        // simulation must not make ground stations lose the vehicle).
        let heartbeat_due = self
            .clock
            .heartbeat_wall_s
            .is_none_or(|t| wall_s - t >= WALL_HEARTBEAT_PERIOD_S);
        if heartbeat_due {
            self.clock.heartbeat_wall_s = Some(wall_s);
            let heartbeat = self.heartbeat();
            self.send(Route::All, heartbeat);
            if !since_sensor_s.is_some_and(|gap| gap < WALL_HEARTBEAT_PERIOD_S) {
                let sys_status = self.sys_status(false);
                self.send(Route::Gcs, sys_status);
            }
        }
        std::mem::take(&mut self.out)
    }

    /// The simulator link connected (a TCP connection opened): a HEARTBEAT on it at once, as PX4 SITL says
    /// HEARTBEAT as soon as it connects — a simulator's firmware link takes a connection for the firmware's
    /// only once it speaks like one.
    pub fn sim_connected(&mut self) -> Vec<Outgoing> {
        let heartbeat = self.heartbeat();
        self.send(Route::Sim, heartbeat);
        std::mem::take(&mut self.out)
    }

    /// Simulated time of the latest primary HIL_SENSOR, s (0 before the first).
    fn now_s(&self) -> f64 {
        self.clock.time_usec.map_or(0.0, |t| t as f64 * 1e-6)
    }

    fn send(&mut self, route: Route, message: MavMessage) {
        self.out.push(Outgoing { route, message });
    }

    /// STATUSTEXT toward `route`, chunked when longer than 50 bytes.
    fn say(&mut self, route: Route, severity: MavSeverity, text: &str) {
        tracing::info!(severity = ?severity, "{text}");
        self.statustext_chunk_id = self.statustext_chunk_id.wrapping_add(1).max(1);
        for message in protocol::mapping::statustext(severity, text, self.statustext_chunk_id) {
            self.send(route, message);
        }
    }

    /// One control cycle.
    fn on_hil_sensor(&mut self, data: &HIL_SENSOR_DATA, wall_s: f64) {
        let (imu, mag, baro, sensor_id) = mapping::read_hil_sensor(data);
        if sensor_id != 0 {
            return; // Only the primary IMU drives the loop; this firmware does not fuse secondary IMUs.
        }
        // The `fields_updated` reset bit (a teleport, the vehicle put back on the floor) is ignored, as PX4
        // does: the estimator sees the jump in its measurements and flying goes on, which is what the
        // simulator's held perturbations test. Only a clock that runs backwards is a new simulation.
        let previous_usec = self.clock.time_usec;
        if previous_usec.is_some_and(|p| data.time_usec < p) {
            self.on_clock_restart();
        }
        let sim_gap_s = previous_usec.map(|p| data.time_usec.saturating_sub(p) as f64 * 1e-6);
        let wall_gap_s = self.clock.sensor_wall_s.map(|t| wall_s - t);
        self.clock.time_usec = Some(data.time_usec);
        self.clock.sensor_wall_s = Some(wall_s);
        let gap_s = sim_gap_s.unwrap_or(0.0).max(wall_gap_s.unwrap_or(0.0));
        if self.armed && gap_s > self.settings.commander.sensor_timeout_wall_s {
            self.trigger_failsafe(&format!("HIL_SENSOR gap {gap_s:.1} s"));
        }
        self.clock.stall_reported = false;

        self.estimator.set_airborne(self.landed != Landed::OnGround);
        self.estimator.on_imu(&imu);
        if let Some(mag) = &mag {
            self.estimator.on_mag(mag);
        }
        if let Some(baro) = &baro {
            self.estimator.on_baro(baro);
            self.track_home_altitude(baro.pressure_alt_m);
        }
        let dt_s = sim_gap_s
            .filter(|&g| g > 0.0 && g <= MAX_DT_S)
            .unwrap_or(DEFAULT_DT_S);
        let nav = self.estimator.nav_state();
        let motors = self.cycle(&nav, dt_s);
        self.motors = motors;
        let controls = mapping::hil_actuator_controls(data.time_usec, &motors, self.armed, true);
        self.send(Route::Sim, controls);
        self.stream_telemetry(wall_s);
    }

    /// The motor commands of one cycle: zeros when disarmed or when the estimate is not finite (which
    /// disarms), else the commander and the cascade.
    fn cycle(&mut self, nav: &NavState, dt_s: f64) -> MotorCommands {
        if !nav_is_finite(nav) {
            self.on_non_finite_estimate();
            return [0.0; ROTOR_COUNT];
        }
        if !self.armed {
            return [0.0; ROTOR_COUNT];
        }
        self.check_aiding();
        self.control(nav, dt_s)
    }

    fn on_distance_sensor(&mut self, data: &DISTANCE_SENSOR_DATA) {
        if self.clock.time_usec.is_none() {
            return;
        }
        let now = self.now_s();
        let range = mapping::read_distance_sensor(data, now);
        self.estimator.on_range(&range);
        self.arrivals.range_s = Some(now);
    }

    /// LANDING_TARGET: the image angles (PX4's form, what the bench sends) projected with the estimated
    /// attitude and height, or the relative position when the sender gives one.
    fn on_landing_target(&mut self, data: &LANDING_TARGET_DATA) {
        if self.clock.time_usec.is_none() {
            return;
        }
        let capture_s = mapping::time_s(data.time_usec);
        let mark = mapping::read_landing_target(data);
        if data.position_valid.as_bool() {
            self.estimator
                .on_mark_position(capture_s, &mark.rel_pos_ned_m);
        } else {
            self.estimator
                .on_mark_angles(capture_s, mark.angle_x_rad, mark.angle_y_rad);
        }
        self.arrivals.mark_s = Some(self.now_s());
        self.arrivals.landing_target_s = Some(self.now_s());
    }

    /// VISION_POSITION_ESTIMATE (the vehicle relative to the mark, as external vision) is fused only from a
    /// simulator that sends no LANDING_TARGET: both describe the same camera frame. Its attitude fields are
    /// not used (the estimator has its own).
    fn on_vision_position(&mut self, data: &VISION_POSITION_ESTIMATE_DATA) {
        let now = self.now_s();
        let landing_targets = self
            .arrivals
            .landing_target_s
            .is_some_and(|t| now - t <= self.settings.commander.aiding_timeout_s);
        if self.clock.time_usec.is_none() || landing_targets {
            return;
        }
        let rel_pos_ned_m = -Vector3::new(f64::from(data.x), f64::from(data.y), f64::from(data.z));
        self.estimator
            .on_mark_position(mapping::time_s(data.usec), &rel_pos_ned_m);
        self.arrivals.mark_s = Some(now);
    }

    /// HIL_GPS: the fix kept for telemetry; while disarmed home follows the fixes, low-passed.
    /// The battery monitor's reading: reported on, and the supply fraction the actuator layer compensates.
    fn on_battery_status(&mut self, data: &BATTERY_STATUS_DATA) {
        let reading = mapping::read_battery_status(data);
        self.cascade
            .set_supply_fraction(self.battery_config.supply_fraction(reading.voltage_v));
        self.battery = Some(reading);
    }

    fn on_gps(&mut self, data: &HIL_GPS_DATA) {
        let fix = mapping::read_hil_gps(data);
        if !self.armed && self.home.gps_fixes < HOME_GPS_FIXES {
            // A running mean of the first fixes (the first one after the barometer's home altitude starts
            // the GPS one over).
            let n = f64::from(self.home.gps_fixes);
            let mean = |home: f64, fix: f64| home + (fix - home) / (n + 1.0);
            let (lat, lon, alt) = match (self.home.lat_lon_deg, self.home.alt_amsl_m) {
                (Some((lat, lon)), Some(alt)) if self.home.gps_fixes > 0 => (
                    mean(lat, fix.lat_deg),
                    mean(lon, fix.lon_deg),
                    mean(alt, fix.alt_msl_m),
                ),
                _ => (fix.lat_deg, fix.lon_deg, fix.alt_msl_m),
            };
            self.home.lat_lon_deg = Some((lat, lon));
            self.home.alt_amsl_m = Some(alt);
            self.home.gps_fixes += 1;
            // As PX4 looks the declination up for where its GPS says it is.
            self.estimator
                .set_declination_rad(geomag::declination_rad(&GeoPoint {
                    lat_deg: fix.lat_deg,
                    lon_deg: fix.lon_deg,
                    alt_msl_m: fix.alt_msl_m,
                }));
        }
        self.arrivals.gps = Some(fix);
    }

    /// A GPS fix no older than [`GPS_TIMEOUT_S`].
    fn fresh_gps(&self) -> Option<GpsSample> {
        let now = self.now_s();
        self.arrivals
            .gps
            .filter(|fix| now - fix.time_s <= GPS_TIMEOUT_S)
    }

    /// While disarmed the home altitude follows the barometer (low-passed), unless GPS gives it.
    fn track_home_altitude(&mut self, pressure_alt_m: f64) {
        if self.armed || self.fresh_gps().is_some() || !pressure_alt_m.is_finite() {
            return;
        }
        let alt = self.home.alt_amsl_m.map_or(pressure_alt_m, |alt| {
            alt + HOME_ALT_FILTER_GAIN * (pressure_alt_m - alt)
        });
        self.home.alt_amsl_m = Some(alt);
    }

    /// The simulator's clock went back (a new simulation): start over.
    fn on_clock_restart(&mut self) {
        if self.armed {
            self.disarm(
                MavSeverity::MAV_SEVERITY_WARNING,
                "simulator clock restarted: disarmed",
            );
        }
        self.estimator.reset();
        self.cascade.reset();
        self.arrivals = Arrivals::default();
        self.home.alt_amsl_m = None;
        self.home.lat_lon_deg = None;
    }

    fn on_non_finite_estimate(&mut self) {
        if self.armed {
            self.disarm(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "estimate not finite: disarmed",
            );
        }
        self.estimator.reset();
    }

    /// Sensor failsafes on the simulated clock: a rangefinder or camera that stopped while flying on it.
    fn check_aiding(&mut self) {
        if self.landed == Landed::OnGround {
            return;
        }
        let now = self.now_s();
        let stale =
            |t: Option<f64>| t.is_some_and(|t| now - t > self.settings.commander.aiding_timeout_s);
        let flies_on_mark = self.mode.needs_position()
            || (self.mode == FlightMode::Mission
                && self.landed == Landed::InAir
                && !self.mission_climbing());
        let gps_lost = self.arrivals.gps.is_some() && self.fresh_gps().is_none();
        if stale(self.arrivals.range_s) {
            self.trigger_failsafe("rangefinder stale");
        } else if self.mode == FlightMode::Mission && gps_lost {
            self.trigger_failsafe("GPS lost");
        } else if flies_on_mark && stale(self.arrivals.mark_s) {
            self.trigger_failsafe("camera mark lost");
        }
    }

    /// Failsafe: land (or disarm, if on the floor), once, with a STATUSTEXT.
    fn trigger_failsafe(&mut self, reason: &str) {
        if self.failsafe.is_some() || !self.armed {
            return;
        }
        if self.landed == Landed::OnGround {
            self.disarm(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                &format!("failsafe: {reason}: disarmed"),
            );
            return;
        }
        self.failsafe = Some(reason.to_owned());
        self.say(
            Route::Gcs,
            MavSeverity::MAV_SEVERITY_CRITICAL,
            &format!("failsafe: {reason}: landing"),
        );
        self.enter_mode(FlightMode::Land);
    }

    /// Whether the current estimate supports a position mode.
    fn position_ok(&self) -> bool {
        self.estimator.status().position_ok
    }

    /// The mode a finished take-off or landing returns to.
    fn hold_mode(&self) -> FlightMode {
        if self.position_ok() {
            FlightMode::Position
        } else {
            FlightMode::Altitude
        }
    }

    /// Height target of a take-off as an estimator-frame z, m.
    fn takeoff_target_z(&self) -> f64 {
        self.home.pos_ned_m.z - self.takeoff_height_m
    }

    /// Switches mode and sets the setpoints the new mode starts from.
    fn enter_mode(&mut self, mode: FlightMode) {
        let nav = self.estimator.nav_state();
        let yaw = nav.att_frd_to_ned.euler_angles().2;
        if self.landed == Landed::OnGround {
            self.setpoint = PositionSetpoint::hold(nav.pos_ned_m, yaw);
        } else {
            self.setpoint.vel_ned_m_s = Vector3::zeros();
            self.setpoint.acc_ned_m_s2 = Vector3::zeros();
        }
        match mode {
            FlightMode::Track => {
                self.setpoint.pos_ned_m.x = 0.0;
                self.setpoint.pos_ned_m.y = 0.0;
            }
            FlightMode::Attitude => {
                self.attitude_command = AttitudeCommand {
                    att_frd_to_ned: UnitQuaternion::from_euler_angles(
                        0.0,
                        0.0,
                        self.setpoint.yaw_rad,
                    ),
                    rate_frd_rad_s: Vector3::zeros(),
                };
            }
            FlightMode::Land => {
                self.land_detector.reset();
                if self.landed != Landed::OnGround {
                    self.landed = Landed::Landing;
                }
            }
            FlightMode::Takeoff => {
                if self.landed != Landed::OnGround {
                    self.landed = Landed::Takeoff;
                }
            }
            FlightMode::Position | FlightMode::Altitude => {
                if matches!(self.landed, Landed::Takeoff | Landed::Landing) {
                    self.landed = Landed::InAir;
                }
            }
            FlightMode::Mission => {
                if matches!(self.landed, Landed::Takeoff | Landed::Landing) {
                    self.landed = Landed::InAir;
                }
                self.resume_mission();
            }
        }
        let changed = self.mode != mode;
        self.mode = mode;
        if changed {
            let current = self.mission_current();
            self.send(Route::Gcs, current);
        }
    }

    /// Disarms (motors to zero), with a STATUSTEXT; a landing or take-off mode falls back to the hold mode.
    fn disarm(&mut self, severity: MavSeverity, text: &str) {
        self.armed = false;
        self.landed = Landed::OnGround;
        self.failsafe = None;
        self.attitude_setpoint = None;
        self.cascade.reset();
        if matches!(self.mode, FlightMode::Land | FlightMode::Takeoff) {
            self.mode = self.hold_mode();
        }
        self.say(Route::Gcs, severity, text);
    }

    /// Whether an armed vehicle on the floor should take off: in take-off mode, or when a setpoint asks for
    /// a height clearly above the present one.
    fn wants_liftoff(&self, nav: &NavState) -> bool {
        match self.mode {
            FlightMode::Takeoff => true,
            FlightMode::Mission => self.mission_wants_liftoff(),
            FlightMode::Land => false,
            _ => {
                self.setpoint.pos_ned_m.z
                    < nav.pos_ned_m.z - self.settings.commander.liftoff_margin_m
            }
        }
    }

    /// The commander and the cascade for one armed cycle.
    fn control(&mut self, nav: &NavState, dt_s: f64) -> MotorCommands {
        if self.landed == Landed::OnGround {
            if self.mode == FlightMode::Land {
                self.disarm(MavSeverity::MAV_SEVERITY_INFO, "landed: disarmed");
                return [0.0; ROTOR_COUNT];
            }
            if !self.wants_liftoff(nav) {
                // Armed on the floor: the actuator layer's idle (no thrust, no torque).
                let idle = TorqueThrust {
                    thrust_n: 0.0,
                    torque_frd_nm: Vector3::zeros(),
                };
                return bounded(self.cascade.actuator(&idle, dt_s));
            }
            self.cascade.reset();
            self.landed = if matches!(self.mode, FlightMode::Takeoff | FlightMode::Mission) {
                Landed::Takeoff
            } else {
                Landed::InAir
            };
        }
        let position_ok = self.position_ok();
        if position_ok && !self.position_was_ok {
            // The estimator (re)started its position at this fix: a setpoint from before is in another frame.
            self.setpoint.pos_ned_m.x = nav.pos_ned_m.x;
            self.setpoint.pos_ned_m.y = nav.pos_ned_m.y;
        }
        self.position_was_ok = position_ok;
        let hold_or_brake = if position_ok {
            Horizontal::Hold
        } else {
            Horizontal::Brake
        };
        let distorted;
        let nav = match self.defect {
            Some(defect) => {
                distorted = defect.distort(nav, &self.setpoint.pos_ned_m);
                &distorted
            }
            None => nav,
        };
        let attitude_setpoint = match self.mode {
            FlightMode::Takeoff => {
                self.ramp_takeoff(nav, dt_s);
                self.fly_position(nav, hold_or_brake, dt_s)
            }
            FlightMode::Land => {
                if self.ramp_landing(nav, dt_s) {
                    self.disarm(MavSeverity::MAV_SEVERITY_INFO, "landed: disarmed");
                    return [0.0; ROTOR_COUNT];
                }
                self.fly_position(nav, hold_or_brake, dt_s)
            }
            FlightMode::Position => self.fly_position(nav, hold_or_brake, dt_s),
            FlightMode::Mission => {
                if self.mission_step(nav, dt_s) == MissionStep::Touchdown {
                    self.disarm(MavSeverity::MAV_SEVERITY_INFO, "landed: disarmed");
                    return [0.0; ROTOR_COUNT];
                }
                self.fly_position(nav, hold_or_brake, dt_s)
            }
            FlightMode::Track => {
                self.setpoint.pos_ned_m.x = 0.0;
                self.setpoint.pos_ned_m.y = 0.0;
                self.fly_position(nav, hold_or_brake, dt_s)
            }
            FlightMode::Altitude => {
                let level = AttitudeCommand {
                    att_frd_to_ned: UnitQuaternion::from_euler_angles(
                        0.0,
                        0.0,
                        self.setpoint.yaw_rad,
                    ),
                    rate_frd_rad_s: Vector3::zeros(),
                };
                self.fly_vertical_only(nav, &level, dt_s)
            }
            FlightMode::Attitude => {
                let command = self.attitude_command;
                self.fly_vertical_only(nav, &command, dt_s)
            }
        };
        self.attitude_setpoint = Some(attitude_setpoint);
        let torque_thrust = self.cascade.attitude(nav, &attitude_setpoint, dt_s);
        bounded(self.cascade.actuator(&torque_thrust, dt_s))
    }

    /// Take-off: the height setpoint climbs toward the target at the take-off speed; once there and the
    /// estimate is within tolerance, the vehicle holds in the hold mode.
    fn ramp_takeoff(&mut self, nav: &NavState, dt_s: f64) {
        let target_z = self.takeoff_target_z();
        let step = self.settings.commander.takeoff_speed_m_s * dt_s;
        let to_go = target_z - self.setpoint.pos_ned_m.z;
        if to_go.abs() <= step {
            self.setpoint.pos_ned_m.z = target_z;
            self.setpoint.vel_ned_m_s.z = 0.0;
            if (nav.pos_ned_m.z - target_z).abs() <= self.settings.commander.takeoff_tolerance_m {
                let mode = self.hold_mode();
                self.enter_mode(mode);
                let text = format!(
                    "takeoff done: {:.1} m, {}",
                    self.takeoff_height_m,
                    mode.name()
                );
                self.say(Route::Gcs, MavSeverity::MAV_SEVERITY_INFO, &text);
            }
        } else {
            self.setpoint.pos_ned_m.z += step.copysign(to_go);
            self.setpoint.vel_ned_m_s.z = self.settings.commander.takeoff_speed_m_s.copysign(to_go);
        }
    }

    /// Landing: the height setpoint descends at the land speed, leading the estimate by at most the land lead;
    /// returns `true` on touchdown.
    fn ramp_landing(&mut self, nav: &NavState, dt_s: f64) -> bool {
        let lowest = nav.pos_ned_m.z + self.settings.commander.land_setpoint_lead_m;
        let next = self.setpoint.pos_ned_m.z + self.settings.commander.land_speed_m_s * dt_s;
        if next >= lowest {
            self.setpoint.pos_ned_m.z = lowest;
            self.setpoint.vel_ned_m_s.z = 0.0;
        } else {
            self.setpoint.pos_ned_m.z = next;
            self.setpoint.vel_ned_m_s.z = self.settings.commander.land_speed_m_s;
        }
        let lead = self.setpoint.pos_ned_m.z - nav.pos_ned_m.z;
        self.land_detector
            .update(&self.settings.commander, lead, nav.vel_ned_m_s.z, dt_s)
    }

    /// The position layer on the setpoint, horizontally as `horizontal` says.
    fn fly_position(
        &mut self,
        nav: &NavState,
        horizontal: Horizontal,
        dt_s: f64,
    ) -> AttitudeSetpoint {
        if horizontal == Horizontal::Hold {
            return self.cascade.position(nav, &self.setpoint, dt_s);
        }
        // No horizontal position to hold: the setpoint follows the estimate, so a later hold starts here.
        self.setpoint.pos_ned_m.x = nav.pos_ned_m.x;
        self.setpoint.pos_ned_m.y = nav.pos_ned_m.y;
        self.setpoint.vel_ned_m_s.x = 0.0;
        self.setpoint.vel_ned_m_s.y = 0.0;
        let mut setpoint = self.setpoint;
        if horizontal == Horizontal::Free {
            setpoint.vel_ned_m_s.x = nav.vel_ned_m_s.x;
            setpoint.vel_ned_m_s.y = nav.vel_ned_m_s.y;
        }
        self.cascade.position(nav, &setpoint, dt_s)
    }

    /// Attitude and altitude modes: the attitude is commanded, the vertical loop holds the height setpoint.
    /// The thrust is the vertical loop's vertical component divided by the commanded tilt's cosine, so the
    /// vehicle neither climbs nor sinks while tilted (SET_ATTITUDE_TARGET's thrust is not used).
    fn fly_vertical_only(
        &mut self,
        nav: &NavState,
        command: &AttitudeCommand,
        dt_s: f64,
    ) -> AttitudeSetpoint {
        let vertical = self.fly_position(nav, Horizontal::Free, dt_s);
        let vertical_thrust_n = vertical.thrust_n * tilt_cos(&vertical.att_frd_to_ned);
        AttitudeSetpoint {
            att_frd_to_ned: command.att_frd_to_ned,
            rate_frd_rad_s: command.rate_frd_rad_s,
            thrust_n: vertical_thrust_n / tilt_cos(&command.att_frd_to_ned).max(MIN_TILT_COS),
        }
    }
}

/// Whether a message's target is this vehicle's autopilot (or a broadcast).
fn addressed(target_system: u8, target_component: u8) -> bool {
    (target_system == 0 || target_system == SYSTEM_ID)
        && (target_component == 0 || target_component == COMPONENT_ID)
}

/// Cosine of an attitude's tilt: the NED z component of the body z axis.
fn tilt_cos(att_frd_to_ned: &UnitQuaternion<f64>) -> f64 {
    (att_frd_to_ned * Vector3::z()).z
}

fn nav_is_finite(nav: &NavState) -> bool {
    nav.pos_ned_m.iter().all(|v| v.is_finite())
        && nav.vel_ned_m_s.iter().all(|v| v.is_finite())
        && nav.rate_frd_rad_s.iter().all(|v| v.is_finite())
        && nav.att_frd_to_ned.coords.iter().all(|v| v.is_finite())
}

/// Motor commands clamped to `[0, 1]`, non-finite values to 0.
fn bounded(motors: MotorCommands) -> MotorCommands {
    motors.map(|u| {
        if u.is_finite() {
            u.clamp(0.0, 1.0)
        } else {
            0.0
        }
    })
}

#[cfg(test)]
mod tests;
