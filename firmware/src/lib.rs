//! # firmware
//!
//! The bench's reference flight stack: the seed paper's estimator and cascade (from `vehicle_model`) behind
//! the HIL messages PX4 speaks, so whatever works with it works with PX4. The binary is `hil-firmware`:
//!
//! ```text
//! hil-firmware --airframe FILE [--gains FILE] [--params FILE] [--sim ADDR] [--gcs ADDR|none]
//!              [--defect flip-north|flip-altitude] [--summary-json FILE]
//! ```
//!
//! `--sim` defaults to `tcpout:127.0.0.1:4560` (PX4 SITL's link, served by `hil-server`'s default),
//! `--gcs` to `udpout:127.0.0.1:14550`; `--gcs none` sends the ground-station traffic on the simulator link,
//! which routes it to its ground stations (one path: each message reaches a ground station once).
//! `--params FILE` (QGroundControl's parameter-file format) is loaded at start when it exists and written
//! after every PARAM_SET a ground station makes.
//!
//! Layout:
//! - [`firmware`]: [`Firmware`], the pure state machine: one primary HIL_SENSOR in, exactly one
//!   HIL_ACTUATOR_CONTROLS out, commands answered in the same call, telemetry on the simulated clock.
//! - [`mode`]: [`FlightMode`], the bench's flight modes as PX4 modes (from `protocol::px4_mode`).
//! - [`commander`]: take-off heights as PX4 reads MAV_CMD_NAV_TAKEOFF, the land detector, failsafe timeouts,
//!   mission speeds.
//! - [`params`]: the parameters ground stations tune ([`params::Settings`], the table, the file format).
//! - [`mission`]: the stored mission, fence and rally plans and which items each accepts.
//! - [`battery`]: the battery the firmware reports and flies on: its battery monitor's BATTERY_STATUS as
//!   heard, with PX4's charge-state thresholds.
//! - [`messages`]: HEARTBEAT and AUTOPILOT_VERSION builders.
//! - [`schedule`]: [`schedule::Rate`], a periodic stream on the simulated clock.
//! - [`runner`]: the async runner owning the links (it also answers command ids the dialect lacks, and saves
//!   the parameter file), and the run's [`RunSummary`] (`hil-firmware` prints it at exit, and writes it as
//!   JSON with `--summary-json FILE`).
//! - [`defect`]: [`Defect`], deliberate sign errors (`--defect`) that prove a ground station's checks fail.
//!
//! Identity: system 1 (shared with the simulator, as PX4 SITL does), component 1 (MAV_COMP_ID_AUTOPILOT1),
//! HEARTBEAT type MAV_TYPE_QUADROTOR with autopilot MAV_AUTOPILOT_PX4 so that QGroundControl, MAVSDK and
//! MAVProxy decode the flight mode in PX4's layout and fly it as they fly PX4. `base_mode` carries the
//! custom-mode flag, HIL_ENABLED, PX4's stabilize/guided/auto flags for the mode and SAFETY_ARMED;
//! `system_status` is STANDBY disarmed, ACTIVE armed, CRITICAL during a failsafe.
//!
//! ## On the HIL link
//! In: HIL_SENSOR (`id` 0 drives the loop; `fields_updated` says which groups are fresh; the reset bit is
//! ignored as PX4 does), DISTANCE_SENSOR, LANDING_TARGET (or VISION_POSITION_ESTIMATE from a simulator
//! that sends no LANDING_TARGET), HIL_GPS (home altitude, GLOBAL_POSITION_INT), BATTERY_STATUS from a
//! component other than the autopilot (the simulator's battery monitor, taken from any link as PX4 takes
//! it; [`battery`]). Ground truth is never read.
//! Out: exactly one HIL_ACTUATOR_CONTROLS per primary HIL_SENSOR, echoing its `time_usec`, flags LOCKSTEP,
//! mode 1 (+128 armed), motors 0..3 in the airframe's output order, zeros while disarmed, always in [0, 1].
//!
//! ## Toward the ground station (rates on the simulated clock; MAV_CMD_SET_MESSAGE_INTERVAL changes them)
//! HEARTBEAT 1 Hz on every link (and at least once per wall-clock second), SYS_STATUS 1 Hz (sensor present /
//! enabled / health bits, pre-arm bit 1<<28, the battery), EXTENDED_SYS_STATE 1 Hz, ATTITUDE 50 Hz,
//! LOCAL_POSITION_NED 50 Hz (estimator frame: horizontally relative to the mark, z above the floor),
//! ATTITUDE_TARGET 50 Hz while flying, POSITION_TARGET_LOCAL_NED 25 Hz while armed, GLOBAL_POSITION_INT 5 Hz
//! with a GPS fix, GPS_RAW_INT 5 Hz once a GPS is heard, VFR_HUD 5 Hz, BATTERY_STATUS 1 Hz once a battery monitor is heard ([`battery`]),
//! MISSION_CURRENT 1 Hz and on every change, HOME_POSITION 0.5 Hz once known (latitude, longitude and
//! altitude low-passed from the GPS fixes while on the floor), STATUSTEXT on events (ASCII; longer texts in
//! MAVLink 2 chunks ending on word boundaries, filled to 50 bytes with spaces).
//!
//! ## Parameters and missions
//! The parameter protocol over [`params`] (PARAM_REQUEST_LIST, PARAM_REQUEST_READ by name or index,
//! PARAM_SET applied live and echoed, refusals echoed unchanged with a reason, unknown names unanswered as
//! PX4 does) and the mission protocol over [`mission`] for the mission, fence and rally plans (upload,
//! download, clear, set current; MISSION_ACK with the first fault). The mission is flown in
//! [`FlightMode::Mission`]: see `firmware::missions` for the legs and the camera-view check at start.
//!
//! ## Commands (one COMMAND_ACK each from component 1, in the same call; refusals with a STATUSTEXT reason)
//! - MAV_CMD_COMPONENT_ARM_DISARM (400): arming is TEMPORARILY_REJECTED until HIL_SENSOR flows, the attitude
//!   is aligned, a height and a home altitude are known and the estimator's level calibration at rest
//!   succeeds; DENIED in land mode. Disarm in flight only with param2 = 21196.
//! - MAV_CMD_NAV_TAKEOFF (22): param7 an AMSL altitude as PX4 reads it; NaN → the default height (1.5 m);
//!   below home + the minimum height (0.5 m) → the minimum height, with a STATUSTEXT; capped at 3.5 m (the
//!   rangefinder's range). DENIED while disarmed (PX4 1.14 accepts it and climbs at the next arming, which
//!   surprises whoever arms next). After the climb the vehicle holds in position mode (altitude mode while
//!   the mark is not in view).
//! - MAV_CMD_NAV_LAND (21): descends at 0.5 m/s and disarms on touchdown.
//! - MAV_CMD_DO_SET_MODE (176) and SET_MODE: PX4 custom modes, see [`mode`]; position and track need the
//!   mark in view (TEMPORARILY_REJECTED until then), other PX4 modes are DENIED.
//! - MAV_CMD_REQUEST_MESSAGE (512): AUTOPILOT_VERSION (148), HOME_POSITION (242), any streamed message;
//!   MAV_CMD_GET_HOME_POSITION (410); MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520);
//!   MAV_CMD_SET_MESSAGE_INTERVAL (511) for the streams above.
//! - MAV_CMD_MISSION_START (300: param1 the first item) and MAV_CMD_DO_SET_MISSION_CURRENT (224).
//! - MAV_CMD_INJECT_FAILURE (420): passed on to the simulator (component 51), whose COMMAND_ACK is relayed,
//!   once the parameter SYS_FAILURE_EN is 1 (DENIED before, as PX4 does).
//! - MAV_CMD_DO_SET_MODE to AUTO.LOITER (4 / 3, PX4's hold): flown as position hold (altitude hold while the
//!   mark is not in view).
//! - Anything else: UNSUPPORTED (with a debug-severity STATUSTEXT), also a command id the common dialect
//!   lacks (the runner reads it from the raw payload, [`protocol::command`]). PING and TIMESYNC are
//!   answered; other systems' heartbeats are ignored.
//!
//! Setpoints: SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED = the estimator's mark frame) sets the
//! position (and velocity / acceleration feedforward, yaw) in position mode and the height in altitude
//! mode. SET_ATTITUDE_TARGET sets roll, pitch and yaw (body rates as feedforward) in attitude mode; its
//! thrust is not used: the vertical loop holds the altitude, its thrust divided by the commanded tilt's
//! cosine.
//!
//! ## Failsafes
//! Armed without HIL_SENSOR for 2 s of wall clock (`--sensor-timeout-s`; in lockstep the simulated clock
//! stops too, so the wall clock is watched) → land; no DISTANCE_SENSOR, or no camera fix in position or
//! track mode (or a mission leg past its climb), for 0.5 s of simulated time while flying, or a GPS fix
//! older than 1 s in mission mode → land; each with a STATUSTEXT, then disarm on
//! touchdown (on the floor: disarm at once). A non-finite estimate disarms at once with a STATUSTEXT. Mode
//! changes other than land are refused during a failsafe landing.

pub mod battery;
pub mod commander;
pub mod defect;
pub mod firmware;
pub mod messages;
pub mod mission;
pub mod mode;
pub mod params;
pub mod runner;
pub mod schedule;
#[cfg(any(test, feature = "testing"))]
pub mod testing;

pub use commander::CommanderConfig;
pub use defect::Defect;
pub use firmware::{Firmware, FirmwareConfig, Landed, Outgoing, Route};
pub use mode::FlightMode;
pub use runner::{LinkTraffic, RunError, RunSummary, run};
