//! Configuration: command-line flags, a `--config FILE.toml` with the same keys, validation naming the key.
//!
//! [`Options`] is both the clap argument group and the TOML layout (keys are the flag names without the
//! leading dashes: `imu-hz = 500`, `gcs = ["udpout:127.0.0.1:14550"]`, `wind = [2.0, 0.0, 0.0]`,
//! `speed = "max"` or `speed = 2.0`). Flags win over the file, the file over the defaults. Relative paths
//! in a file are relative to the file. A file may also give the full target path as a `[target-path]`
//! table in vehicle-model's `TargetPath` layout (`kind = "waypoints"`, …), which the flags cannot express.
//! [`Settings::load`] merges and validates them and loads the airframe into the [`Config`] the server runs.

use std::collections::BTreeMap;
use std::fmt;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use nalgebra::Vector3;
use protocol::address::Address;
use serde::{Deserialize, Deserializer};
use vehicle_model::airframe::AirframeError;
use vehicle_model::control::Gains;
use vehicle_model::environment::{GeoPoint, WindConfig};
use vehicle_model::limits::{self, Range, number};
use vehicle_model::target::TargetPath;
use vehicle_model::{Airframe, Environment};

use crate::clock::Speed;

/// The airframe used when none is given, relative to the workspace root.
pub const DEFAULT_AIRFRAME: &str = "fixtures/airframes/iris-x.toml";
/// PX4 SITL's simulator port: PX4 connects out to the simulator, which listens.
pub const DEFAULT_FIRMWARE: &str = "tcpin:127.0.0.1:4560";
/// Where `--foxglove` serves when given without an address (Foxglove's default).
pub const DEFAULT_FOXGLOVE: &str = "127.0.0.1:8765";
/// Where ground stations listen (QGroundControl autoconnects to it).
pub const DEFAULT_GCS: &str = "udpout:127.0.0.1:14550";
/// Lowest accepted IMU rate, Hz (at least the magnetometer's 100 Hz).
pub const MIN_IMU_HZ: u32 = 100;
/// Highest accepted IMU rate, Hz.
pub const MAX_IMU_HZ: u32 = 1000;

/// How the simulated clock advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// SITL: one IMU period per HIL_ACTUATOR_CONTROLS answer, with a freewheel start and timeouts.
    #[default]
    Lockstep,
    /// HITL: sensors paced by a monotonic clock; the firmware keeps its own clock.
    Realtime,
}

impl fmt::Display for ClockMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ClockMode::Lockstep => "lockstep",
            ClockMode::Realtime => "realtime",
        })
    }
}

/// Kind of ground-target path the flags describe (the TOML `[target-path]` table can also give waypoints).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TargetKind {
    /// Standing at `target-at`.
    #[default]
    Parked,
    /// A straight line from `target-at` along `target-heading-deg`.
    Line,
    /// A circle of `target-radius-m` around `target-at`.
    Circle,
}

/// Three numbers `A,B,C` on the command line, `[A, B, C]` in TOML (a NED vector).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Triple(pub [f64; 3]);

/// Two numbers `A,B` on the command line, `[A, B]` in TOML (a north, east position).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair(pub [f64; 2]);

fn parse_numbers<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!("expected {N} comma-separated numbers, got `{s}`"));
    }
    let mut out = [0.0; N];
    for (slot, part) in out.iter_mut().zip(parts) {
        *slot = part
            .parse()
            .map_err(|_| format!("`{part}` is not a number (in `{s}`)"))?;
    }
    Ok(out)
}

impl FromStr for Triple {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        parse_numbers(s).map(Triple)
    }
}

impl FromStr for Pair {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        parse_numbers(s).map(Pair)
    }
}

impl<'de> Deserialize<'de> for Triple {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        <[f64; 3]>::deserialize(d).map(Triple)
    }
}

impl<'de> Deserialize<'de> for Pair {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        <[f64; 2]>::deserialize(d).map(Pair)
    }
}

/// A TOML value parsed with the type's `FromStr`, as the flag would be.
fn de_parsed<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: Deserializer<'de>,
    T: FromStr,
    T::Err: fmt::Display,
{
    let s = String::deserialize(d)?;
    s.parse().map(Some).map_err(serde::de::Error::custom)
}

fn de_parsed_vec<'de, D, T>(d: D) -> Result<Vec<T>, D::Error>
where
    D: Deserializer<'de>,
    T: FromStr,
    T::Err: fmt::Display,
{
    Vec::<String>::deserialize(d)?
        .iter()
        .map(|s| s.parse().map_err(serde::de::Error::custom))
        .collect()
}

/// `speed = 2.0`, `speed = 2` or `speed = "max"`.
fn de_speed<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Speed>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Raw {
        Number(f64),
        Text(String),
    }
    let text = match Raw::deserialize(d)? {
        Raw::Number(x) => x.to_string(),
        Raw::Text(s) => s,
    };
    text.parse().map(Some).map_err(serde::de::Error::custom)
}

/// Every setting, as flags and as TOML keys of the same names. `None`/empty/false: not given here.
#[derive(Debug, Clone, Default, PartialEq, clap::Args, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct Options {
    /// Airframe TOML file [default: fixtures/airframes/iris-x.toml, looked up from the working
    /// directory, the executable's directory and the build workspace]
    #[arg(long, value_name = "FILE")]
    pub airframe: Option<PathBuf>,

    /// Firmware link: tcpin:HOST:PORT (PX4 SITL connects to it), udpin:/udpout:…, or serial:PATH:BAUD
    /// (PX4 HITL) [default: tcpin:127.0.0.1:4560]
    #[arg(long, value_name = "ADDR")]
    #[serde(default, deserialize_with = "de_parsed")]
    pub firmware: Option<Address>,

    /// Ground-station link, repeatable [default: udpout:127.0.0.1:14550]
    #[arg(long = "gcs", value_name = "ADDR")]
    #[serde(default, deserialize_with = "de_parsed_vec")]
    pub gcs: Vec<Address>,

    /// lockstep (SITL: one IMU period per firmware answer) or realtime (HITL: paced by the wall clock)
    /// [default: lockstep]
    #[arg(long, value_enum)]
    pub mode: Option<ClockMode>,

    /// Simulated seconds per wall second, 0.01 to 1000, or `max` (lockstep only: as fast as the firmware
    /// answers).
    /// With PX4, export PX4_SIM_SPEED_FACTOR with the same value (it scales PX4's own timeouts) [default: 1]
    #[arg(long, value_name = "X|max")]
    #[serde(default, deserialize_with = "de_speed")]
    pub speed: Option<Speed>,

    /// IMU rate, Hz: one HIL_SENSOR per period, the lockstep step (100..=1000) [default: 250]
    #[arg(long, value_name = "HZ")]
    pub imu_hz: Option<u32>,

    /// Seed of every random process (sensor noise, gusts): the same seed replays the same run [default: 0]
    #[arg(long)]
    pub seed: Option<u64>,

    /// Record the run to this MCAP file (zstd chunks, flushed every wall second)
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,

    /// Serve the run live to Foxglove (WebSocket, subprotocol foxglove.sdk.v1) on HOST:PORT: the channels
    /// the recording has, the 3D scene among them. Loopback unless --bind-any [default when given without a
    /// value: 127.0.0.1:8765]
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = DEFAULT_FOXGLOVE)]
    #[serde(default, deserialize_with = "de_parsed")]
    pub foxglove: Option<SocketAddr>,

    /// The firmware's gains file (TOML), recorded in the MCAP's metadata as `gains` (the simulator does not
    /// read it otherwise)
    #[arg(long, value_name = "FILE.toml")]
    pub gains: Option<PathBuf>,

    /// Allow listening on non-loopback addresses (e.g. tcpin:0.0.0.0:4560)
    #[arg(long)]
    #[serde(default)]
    pub bind_any: bool,

    /// Serial links: limit throughput to baud/10 bytes per second as the real line does (a pty pair
    /// ignores the baud rate)
    #[arg(long)]
    #[serde(default)]
    pub bandwidth_model: bool,

    /// On a serial firmware link, warn instead of refusing when the configured rates need more than
    /// 80 % of the line
    #[arg(long)]
    #[serde(default)]
    pub allow_overbudget: bool,

    /// Lockstep: wall milliseconds (1..=60000) to wait for the firmware's answer before reporting a timeout
    /// and resending the last HIL_SENSOR [default: 500]
    #[arg(long, value_name = "MS")]
    pub answer_timeout_ms: Option<u64>,

    /// Wall seconds (at most 3600) without any firmware frame before the "no firmware" hint [default: 10]
    #[arg(long, value_name = "S")]
    pub firmware_wait_s: Option<f64>,

    /// Mean wind N,E,D, m/s, each -50..=50 (the velocity of the air) [default: 0,0,0]
    #[arg(long, value_name = "N,E,D", allow_hyphen_values = true)]
    pub wind: Option<Triple>,

    /// Gust standard deviation per axis, m/s, 0..=20 [default: 0]
    #[arg(long, value_name = "M_S")]
    pub gust_sigma: Option<f64>,

    /// Gust correlation time, s, 0.01..=3600 [default: 2]
    #[arg(long, value_name = "S")]
    pub gust_time_constant_s: Option<f64>,

    /// Ground-target path [default: parked]
    #[arg(long, value_enum)]
    pub target: Option<TargetKind>,

    /// Ground target's start (parked, line) or centre (circle), north,east m, each -10000..=10000
    /// [default: 0,0]
    #[arg(long, value_name = "N,E", allow_hyphen_values = true)]
    pub target_at: Option<Pair>,

    /// Ground-target speed, m/s, 0..=20 [default: 0.5]
    #[arg(long, value_name = "M_S", allow_hyphen_values = true)]
    pub target_speed: Option<f64>,

    /// Direction of a line path, degrees from north towards east, -360..=360 [default: 0]
    #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
    pub target_heading_deg: Option<f64>,

    /// Radius of a circle path, m, 0.01..=10000 [default: 1.5]
    #[arg(long, value_name = "M")]
    pub target_radius_m: Option<f64>,

    /// Start the ground target at t = 0 (otherwise it stays parked until a TARGET sim command starts it)
    #[arg(long)]
    #[serde(default)]
    pub target_running: bool,

    /// Home (the NED origin): latitude deg, longitude deg, altitude m above sea level; the GPS, the
    /// barometer and the magnetometer (World Magnetic Model) follow it. Without it, PX4_HOME_LAT,
    /// PX4_HOME_LON and PX4_HOME_ALT as jMAVSim and Gazebo read them [default: PX4's 47.397742,8.545594,488]
    #[arg(long, value_name = "LAT,LON,ALT", allow_hyphen_values = true)]
    pub home: Option<Triple>,

    /// The paper's indoor flight: no GPS (the camera and the ultrasonic only), whatever the airframe's
    /// `[sensors.gps]` says. PX4 in its default configuration does not arm without GPS
    #[arg(long)]
    #[serde(default)]
    pub indoor: bool,

    /// Also send each camera sighting as VISION_POSITION_ESTIMATE (the vehicle relative to the mark), for a
    /// firmware set up to fuse it as external vision. Off by default: PX4's EKF2 fuses it out of the box
    /// (EKF2_EV_CTRL 15) as the vehicle's own position, which a moving mark would drag along
    #[arg(long)]
    #[serde(default)]
    pub vision_position: bool,

    /// Ideal sensors: zero every noise, bias and vibration term of the airframe's `[sensors]`
    /// (quantisation, latency, rates and limits stay)
    #[arg(long)]
    #[serde(default)]
    pub no_noise: bool,

    /// Full target path (config files only, `[target-path]` table): overrides `target` and its geometry.
    #[arg(skip)]
    pub target_path: Option<TargetPath>,
}

macro_rules! first_given {
    ($flags:ident, $file:ident; $($field:ident),*) => {
        Options {
            $($field: $flags.$field.or($file.$field),)*
            gcs: if $flags.gcs.is_empty() { $file.gcs } else { $flags.gcs },
            bind_any: $flags.bind_any || $file.bind_any,
            allow_overbudget: $flags.allow_overbudget || $file.allow_overbudget,
            bandwidth_model: $flags.bandwidth_model || $file.bandwidth_model,
            target_running: $flags.target_running || $file.target_running,
            no_noise: $flags.no_noise || $file.no_noise,
            indoor: $flags.indoor || $file.indoor,
            vision_position: $flags.vision_position || $file.vision_position,
            // A path kind given as a flag replaces the file's full path.
            target_path: if $flags.target.is_some() { None } else { $flags.target_path.or($file.target_path) },
        }
    };
}

impl Options {
    /// Field by field: these (the flags) where given, else `file`.
    pub fn or(self, file: Options) -> Options {
        let flags = self;
        first_given!(flags, file; airframe, firmware, mode, speed, imu_hz, seed, record,
            foxglove, gains, answer_timeout_ms, firmware_wait_s, wind, gust_sigma, gust_time_constant_s, target,
            target_at, target_speed, target_heading_deg, target_radius_m, home)
    }

    /// Parses a config file; its relative paths are made relative to the file's directory.
    pub fn from_file(path: &Path) -> Result<Options, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|cause| ConfigError::Read {
            path: path.to_owned(),
            cause,
        })?;
        let mut options: Options = toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let dir = path.parent().unwrap_or(Path::new(""));
        for file in [
            &mut options.airframe,
            &mut options.record,
            &mut options.gains,
        ]
        .into_iter()
        .flatten()
        {
            if file.is_relative() {
                *file = dir.join(&*file);
            }
        }
        Ok(options)
    }
}

/// The command line: [`Options`] plus the config file.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "hil-server",
    version,
    allow_negative_numbers = true,
    about = "Hardware-in-the-loop simulator of a quadrotor for PX4 and the reference firmware, over MAVLink.",
    after_long_help = HELP_EXAMPLES
)]
pub struct Cli {
    /// TOML file with the same keys as the flags (flags win)
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,

    /// Also write the exit summary to FILE as JSON (the figures printed on stdout, for programs)
    #[arg(long, value_name = "FILE.json")]
    pub summary_json: Option<PathBuf>,

    /// Everything else.
    #[command(flatten)]
    pub options: Options,
}

/// Worked examples shown by `--help`.
const HELP_EXAMPLES: &str = "\
Examples:

  PX4 SITL, lockstep over TCP 4560 (the simulator listens, PX4 connects out):
      hil-server --mode lockstep
      # in PX4-Autopilot, with a none_* airframe so PX4 starts no simulator of its own:
      PX4_SIM_MODEL=none_iris make px4_sitl none
  Twice real time (PX4 must be told the same factor):
      hil-server --speed 2
      PX4_SIM_SPEED_FACTOR=2 PX4_SIM_MODEL=none_iris make px4_sitl none
  As fast as PX4 answers:
      hil-server --speed max        # and PX4_SIM_SPEED_FACTOR large enough for PX4's timeouts

  PX4 HITL over USB/serial, real time (close QGroundControl's hold on the port first; QGC then
  connects over UDP through the simulator):
      hil-server --mode realtime --firmware serial:/dev/ttyACM0:921600
  The link-budget check refuses rates that need more than 80 % of the line; --allow-overbudget
  warns instead.

  The reference firmware over UDP loopback, as fast as it answers, recorded:
      hil-server --firmware udpin:127.0.0.1:14560 --speed max --record run.mcap
      hil-firmware --airframe fixtures/airframes/iris-x.toml --sim udpout:127.0.0.1:14560
  (without --sim it connects to tcpin:127.0.0.1:4560 as PX4 does; `--gcs none` there sends its
  telemetry through the simulator, which routes it to the ground stations)

  A scenario file (same keys as the flags):
      hil-server --config fixtures/scenarios/moving-target.toml

Sim control: COMMAND_LONG to system 1, component 51 (see the crate docs for ids and parameters);
every command is answered with COMMAND_ACK, refusals with a STATUSTEXT reason.";

/// Everything the server runs with, resolved and validated (the links are opened by the caller).
#[derive(Debug, Clone)]
pub struct Config {
    /// The simulated airframe (with its sensor suite parameters).
    pub airframe: Airframe,
    /// Lockstep or real time.
    pub mode: ClockMode,
    /// Speed factor.
    pub speed: Speed,
    /// IMU rate, Hz; the IMU period is `1e6 / imu_rate_hz` rounded to whole microseconds.
    pub imu_rate_hz: u32,
    /// Seed of the vehicle's and the sensors' random processes.
    pub seed: u64,
    /// MCAP file to record to.
    pub record: Option<PathBuf>,
    /// Where to serve the run live to Foxglove.
    pub foxglove: Option<SocketAddr>,
    /// How the run was made, for the recording's metadata records: record name → key → value.
    pub metadata: RunMetadata,
    /// Lockstep: wall time to wait for an answer before a timeout report and a resend.
    pub answer_timeout: Duration,
    /// Wall time without any firmware frame before the "no firmware" hint.
    pub firmware_wait: Duration,
    /// Gravity, home, magnetic field and wind.
    pub environment: Environment,
    /// The ground target.
    pub target: TargetSetup,
    /// Camera sightings also go out as VISION_POSITION_ESTIMATE.
    pub vision_position: bool,
    /// Thrust of each motor (output order) as a fraction of the airframe's, 0..=1: a weak motor (a worn
    /// motor or a damaged propeller) whose rotor reaches √f of the commanded speed, so f of the thrust at
    /// any command. All 1 by default; the sweep's `weak-motor-thrust` sets one.
    pub motor_thrust_factor: [f64; vehicle_model::ROTOR_COUNT],
}

/// MCAP metadata records describing a run: record name (`run`, `airframe`, `gains`) → key → value.
pub type RunMetadata = BTreeMap<String, BTreeMap<String, String>>;

/// The commit the binary was built from (`git rev-parse HEAD` at build time; `unknown` outside a checkout).
pub const BUILD_COMMIT: &str = env!("HIL_BUILD_COMMIT");

/// `args` as a shell would take them back: words with anything but `[A-Za-z0-9_./:=,+-]` single-quoted.
pub fn shell_words(args: &[String]) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "_./:=,+-".contains(c);
    args.iter()
        .map(|arg| {
            if !arg.is_empty() && arg.chars().all(plain) {
                arg.clone()
            } else {
                format!("'{}'", arg.replace('\'', r"'\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The ground target's path and the geometry that TARGET sim commands use when they switch paths.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetSetup {
    /// Initial path.
    pub path: TargetPath,
    /// Driving from t = 0.
    pub running: bool,
    /// Speed for paths started by sim command, m/s.
    pub speed_m_s: f64,
    /// Heading of line paths, degrees from north towards east.
    pub heading_deg: f64,
    /// Radius of circle paths, m.
    pub radius_m: f64,
    /// Centre of circle paths, NED, m.
    pub centre_ned_m: [f64; 3],
}

impl Default for TargetSetup {
    fn default() -> Self {
        Self {
            path: TargetPath::default(),
            running: false,
            speed_m_s: 0.5,
            heading_deg: 0.0,
            radius_m: 1.5,
            centre_ned_m: [0.0; 3],
        }
    }
}

impl TargetSetup {
    /// A path of `kind` from `from_ned_m` (parked, line) or around the configured centre (circle).
    pub fn path(&self, kind: TargetKind, from_ned_m: [f64; 3], speed_m_s: f64) -> TargetPath {
        match kind {
            TargetKind::Parked => TargetPath::Parked {
                pos_ned_m: from_ned_m,
            },
            TargetKind::Line => TargetPath::Line {
                start_ned_m: from_ned_m,
                heading_deg: self.heading_deg,
                speed_m_s,
            },
            TargetKind::Circle => TargetPath::Circle {
                centre_ned_m: self.centre_ned_m,
                radius_m: self.radius_m,
                speed_m_s,
            },
        }
    }
}

impl Config {
    /// Defaults (lockstep, real-time speed, 250 Hz IMU, seed 0, calm air, parked target) for `airframe`.
    pub fn new(airframe: Airframe) -> Config {
        Config {
            airframe,
            mode: ClockMode::Lockstep,
            speed: Speed::default(),
            imu_rate_hz: 250,
            seed: 0,
            record: None,
            foxglove: None,
            metadata: RunMetadata::new(),
            answer_timeout: Duration::from_millis(500),
            firmware_wait: Duration::from_secs(10),
            environment: Environment::default(),
            target: TargetSetup::default(),
            vision_position: false,
            motor_thrust_factor: [1.0; vehicle_model::ROTOR_COUNT],
        }
    }

    /// IMU period, µs.
    pub fn imu_period_us(&self) -> u64 {
        (1e6 / f64::from(self.imu_rate_hz)).round() as u64
    }
}

/// The resolved settings: the server's [`Config`] and the links to open.
#[derive(Debug, Clone)]
pub struct Settings {
    /// What the server runs with.
    pub config: Config,
    /// Where the airframe came from.
    pub airframe_path: PathBuf,
    /// The firmware link.
    pub firmware: Address,
    /// The ground-station links.
    pub gcs: Vec<Address>,
    /// Listening beyond loopback allowed.
    pub bind_any: bool,
    /// Over-budget serial rates only warn.
    pub allow_overbudget: bool,
    /// Serial links are limited to baud/10 bytes per second.
    pub bandwidth_model: bool,
}

/// Why the settings are unusable. Every message names the file or the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A value out of its domain.
    #[error("`{key}`: {reason}")]
    Invalid {
        /// The flag / TOML key (without dashes).
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The config file cannot be read.
    #[error("config file {}: cannot read it: {cause}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error (said in the message, so not a `source()` too).
        cause: std::io::Error,
    },
    /// The config file is not valid TOML or has unknown keys or wrong types.
    #[error("config file {}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (names the key and the line).
        message: String,
    },
    /// No airframe given and the default one is nowhere to be found.
    #[error(
        "airframe: no --airframe given and the default {DEFAULT_AIRFRAME} is not in the working \
         directory, the executable's or the build workspace (looked at: {}); pass --airframe FILE",
        tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    NoDefaultAirframe {
        /// Where it was looked for.
        tried: Vec<PathBuf>,
    },
    /// The given airframe file does not exist.
    #[error("airframe file {} not found (the shipped airframes are in fixtures/airframes/)", .0.display())]
    AirframeMissing(PathBuf),
    /// The given airframe path is a directory.
    #[error(
        "airframe {} is a directory, not a TOML file (the shipped airframes are \
         fixtures/airframes/*.toml)",
        .0.display()
    )]
    AirframeIsDirectory(PathBuf),
    /// The airframe file is invalid (the message names the file and the field, once).
    #[error(transparent)]
    Airframe(#[from] AirframeError),
}

fn invalid(key: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key,
        reason: reason.into(),
    }
}

fn finite(key: &'static str, value: f64) -> Result<f64, ConfigError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(invalid(
            key,
            format!("must be a finite number, got {value}"),
        ))
    }
}

fn positive(key: &'static str, value: f64) -> Result<f64, ConfigError> {
    if finite(key, value)? > 0.0 {
        Ok(value)
    } else {
        Err(invalid(key, format!("must be positive, got {value}")))
    }
}

/// `value` within the model's `range`; `part` names which part of `key` it is (`"the north component"`),
/// empty when it is the whole value.
fn within(key: &'static str, part: &str, value: f64, range: &Range) -> Result<f64, ConfigError> {
    if range.contains(value) {
        return Ok(value);
    }
    let subject = if part.is_empty() {
        String::new()
    } else {
        format!("{part} ")
    };
    Err(invalid(
        key,
        format!("{subject}must be within {range}, got {}", number(value)),
    ))
}

/// The metadata records of a run of `config`: `run` (version, commit, seed, mode, speed, IMU rate, wind and
/// gusts), `airframe` (its file, name and text) and, with `gains`, `gains` (the file and its text, checked
/// to be a gains file). The binary adds the command line to `run`.
fn run_metadata(
    config: &Config,
    airframe_path: &Path,
    gains: Option<&Path>,
) -> Result<RunMetadata, ConfigError> {
    let file_record =
        |key: &'static str, path: &Path| -> Result<BTreeMap<String, String>, ConfigError> {
            let text = std::fs::read_to_string(path)
                .map_err(|e| invalid(key, format!("cannot read {}: {e}", path.display())))?;
            Ok(BTreeMap::from([
                ("path".to_owned(), path.display().to_string()),
                ("toml".to_owned(), text),
            ]))
        };
    let run = BTreeMap::from([
        ("version".to_owned(), env!("CARGO_PKG_VERSION").to_owned()),
        ("commit".to_owned(), BUILD_COMMIT.to_owned()),
        ("seed".to_owned(), config.seed.to_string()),
        ("mode".to_owned(), config.mode.to_string()),
        ("speed".to_owned(), config.speed.to_string()),
        ("imu_hz".to_owned(), config.imu_rate_hz.to_string()),
        (
            "wind_ned_m_s".to_owned(),
            format!("{:?}", config.environment.wind.mean_ned_m_s.as_slice()),
        ),
        (
            "gust_sigma_m_s".to_owned(),
            config.environment.wind.gust_sigma_m_s.to_string(),
        ),
    ]);
    let mut airframe = file_record("airframe", airframe_path)?;
    airframe.insert("name".to_owned(), config.airframe.name.clone());
    let mut metadata =
        RunMetadata::from([("run".to_owned(), run), ("airframe".to_owned(), airframe)]);
    if let Some(path) = gains {
        let gains = file_record("gains", path)?;
        Gains::from_toml_str(&gains["toml"], &path.display().to_string())
            .map_err(|e| invalid("gains", e.to_string()))?;
        metadata.insert("gains".to_owned(), gains);
    }
    Ok(metadata)
}

/// Longest accepted lockstep answer timeout, ms.
const MAX_ANSWER_TIMEOUT_MS: u64 = 60_000;
/// Longest accepted wait before the "no firmware" hint, s.
const MAX_FIRMWARE_WAIT_S: f64 = 3600.0;

/// Where the default airframe may be: the working directory and its ancestors, the executable's
/// directory and its ancestors, and the workspace this binary was built in.
fn default_airframe_candidates() -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        roots.extend(cwd.ancestors().map(Path::to_owned));
    }
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(Path::to_owned))
    {
        roots.extend(dir.ancestors().map(Path::to_owned));
    }
    roots.push(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
    let mut candidates: Vec<PathBuf> = Vec::new();
    for root in roots {
        let candidate = root.join(DEFAULT_AIRFRAME);
        if !candidates.contains(&candidate) {
            candidates.push(candidate);
        }
    }
    candidates
}

impl Settings {
    /// Reads the config file (if any), merges it under the flags, validates, and loads the airframe.
    pub fn load(cli: Cli) -> Result<Settings, ConfigError> {
        let file = match &cli.config {
            Some(path) => Options::from_file(path)?,
            None => Options::default(),
        };
        Settings::from_options(cli.options.or(file))
    }

    /// Validates merged options and loads the airframe.
    pub fn from_options(options: Options) -> Result<Settings, ConfigError> {
        let target = target_setup(&options)?;
        let airframe_path = match options.airframe {
            Some(path) if path.is_dir() => return Err(ConfigError::AirframeIsDirectory(path)),
            Some(path) if !path.exists() => return Err(ConfigError::AirframeMissing(path)),
            Some(path) => path,
            None => {
                let tried = default_airframe_candidates();
                match tried.iter().find(|p| p.is_file()) {
                    Some(found) => found.clone(),
                    None => return Err(ConfigError::NoDefaultAirframe { tried }),
                }
            }
        };
        let mut airframe = Airframe::load(&airframe_path)?;
        if options.no_noise {
            airframe.sensors = airframe.sensors.without_noise();
        }
        if options.indoor {
            airframe.sensors.gps.enabled = false;
        }
        let home = home(options.home, |name| std::env::var(name).ok())?;
        let mut config = Config::new(airframe);
        config.environment = Environment::at(home);
        config.vision_position = options.vision_position;
        config.mode = options.mode.unwrap_or_default();
        config.speed = options.speed.unwrap_or_default();
        if config.mode == ClockMode::Realtime && config.speed == Speed::Max {
            return Err(invalid(
                "speed",
                "`max` needs --mode lockstep: in real time the wall clock paces the sensors",
            ));
        }
        config.imu_rate_hz = options.imu_hz.unwrap_or(config.imu_rate_hz);
        if !(MIN_IMU_HZ..=MAX_IMU_HZ).contains(&config.imu_rate_hz) {
            return Err(invalid(
                "imu-hz",
                format!(
                    "must be between {MIN_IMU_HZ} and {MAX_IMU_HZ} Hz, got {}",
                    config.imu_rate_hz
                ),
            ));
        }
        config.seed = options.seed.unwrap_or(config.seed);
        config.record = options.record;
        config.foxglove = options.foxglove;
        if let Some(ms) = options.answer_timeout_ms {
            if !(1..=MAX_ANSWER_TIMEOUT_MS).contains(&ms) {
                return Err(invalid(
                    "answer-timeout-ms",
                    format!("must be within 1..={MAX_ANSWER_TIMEOUT_MS} ms, got {ms}"),
                ));
            }
            config.answer_timeout = Duration::from_millis(ms);
        }
        if let Some(s) = options.firmware_wait_s {
            if positive("firmware-wait-s", s)? > MAX_FIRMWARE_WAIT_S {
                return Err(invalid(
                    "firmware-wait-s",
                    format!("must be at most {MAX_FIRMWARE_WAIT_S} s, got {}", number(s)),
                ));
            }
            config.firmware_wait = Duration::from_secs_f64(s);
        }
        let mut wind = WindConfig::CALM;
        if let Some(Triple(w)) = options.wind {
            for (axis, value) in ["north", "east", "down"].iter().zip(w) {
                within(
                    "wind",
                    &format!("the {axis} component"),
                    value,
                    &limits::WIND_M_S,
                )?;
            }
            wind.mean_ned_m_s = Vector3::from(w);
        }
        if let Some(sigma) = options.gust_sigma {
            wind.gust_sigma_m_s = within("gust-sigma", "", sigma, &limits::GUST_SIGMA_M_S)?;
        }
        if let Some(tau) = options.gust_time_constant_s {
            let range = &limits::GUST_TIME_CONSTANT_S;
            wind.gust_time_constant_s = within("gust-time-constant-s", "", tau, range)?;
        }
        config.environment.wind = wind;
        config.target = target;
        config.metadata = run_metadata(&config, &airframe_path, options.gains.as_deref())?;
        Ok(Settings {
            config,
            airframe_path,
            firmware: options
                .firmware
                .unwrap_or_else(|| DEFAULT_FIRMWARE.parse().expect("valid default address")),
            gcs: if options.gcs.is_empty() {
                vec![DEFAULT_GCS.parse().expect("valid default address")]
            } else {
                options.gcs
            },
            bind_any: options.bind_any,
            allow_overbudget: options.allow_overbudget,
            bandwidth_model: options.bandwidth_model,
        })
        .and_then(Settings::check_listeners)
    }

    /// Refuses listeners, and `udpout` sockets, beyond loopback unless `bind-any` is set.
    fn check_listeners(self) -> Result<Settings, ConfigError> {
        if self.bind_any {
            return Ok(self);
        }
        if let Some(address) = self.config.foxglove
            && !address.ip().is_loopback()
        {
            return Err(invalid(
                "foxglove",
                format!(
                    "{address} would serve beyond loopback; pass --bind-any (or bind-any = true) to \
                     allow it"
                ),
            ));
        }
        let firmware = std::iter::once(("firmware", &self.firmware));
        let gcs = self.gcs.iter().map(|a| ("gcs", a));
        for (key, address) in firmware.chain(gcs) {
            let binds = matches!(
                address,
                Address::UdpIn { .. } | Address::TcpIn { .. } | Address::UdpOut { .. }
            );
            if binds && !address.is_loopback() {
                return Err(invalid(
                    key,
                    format!(
                        "{address} would bind a socket beyond loopback; pass --bind-any (or bind-any = \
                         true) to allow it"
                    ),
                ));
            }
        }
        Ok(self)
    }
}

/// Environment variables that give the home when `--home` does not (PX4's and its simulators' convention).
pub const HOME_ENV: [&str; 3] = ["PX4_HOME_LAT", "PX4_HOME_LON", "PX4_HOME_ALT"];

/// The home: `given` (the flag or the file), else each coordinate from its [`HOME_ENV`] variable (read with
/// `env`), else PX4's default; validated.
fn home(
    given: Option<Triple>,
    env: impl Fn(&str) -> Option<String>,
) -> Result<GeoPoint, ConfigError> {
    let default = GeoPoint::PX4_DEFAULT_HOME;
    let [lat_deg, lon_deg, alt_msl_m] = match given {
        Some(Triple(home)) => home,
        None => {
            let mut home = [default.lat_deg, default.lon_deg, default.alt_msl_m];
            for (value, name) in home.iter_mut().zip(HOME_ENV) {
                if let Some(text) = env(name) {
                    *value = text
                        .trim()
                        .parse()
                        .map_err(|_| invalid("home", format!("{name}=`{text}` is not a number")))?;
                }
            }
            home
        }
    };
    let within = |what: &str, value: f64, range: std::ops::RangeInclusive<f64>| {
        if range.contains(&value) {
            Ok(value)
        } else {
            Err(invalid(
                "home",
                format!(
                    "{what} must be within {} to {}, got {value}",
                    range.start(),
                    range.end()
                ),
            ))
        }
    };
    Ok(GeoPoint {
        // The GPS model's flat Earth degenerates at the poles.
        lat_deg: within("latitude (deg)", lat_deg, -89.0..=89.0)?,
        lon_deg: within("longitude (deg)", lon_deg, -180.0..=180.0)?,
        // The ISA troposphere the barometer models ends at 11 km.
        alt_msl_m: within("altitude (m above sea level)", alt_msl_m, -400.0..=9000.0)?,
    })
}

fn target_setup(options: &Options) -> Result<TargetSetup, ConfigError> {
    let mut setup = TargetSetup::default();
    let horizontal = &limits::HORIZONTAL_OFFSET_M;
    let [north, east] = match options.target_at {
        Some(Pair([north, east])) => [
            within("target-at", "north", north, horizontal)?,
            within("target-at", "east", east, horizontal)?,
        ],
        None => [0.0, 0.0],
    };
    setup.centre_ned_m = [north, east, 0.0];
    if let Some(speed) = options.target_speed {
        setup.speed_m_s = within("target-speed", "", speed, &limits::TARGET_SPEED_M_S)?;
    }
    if let Some(heading) = options.target_heading_deg {
        setup.heading_deg = within("target-heading-deg", "", heading, &limits::HEADING_DEG)?;
    }
    if let Some(radius) = options.target_radius_m {
        setup.radius_m = within("target-radius-m", "", radius, &limits::TARGET_RADIUS_M)?;
    }
    setup.running = options.target_running;
    setup.path = match &options.target_path {
        Some(path) => {
            path.validate()
                .map_err(|e| invalid("target-path", e.to_string()))?;
            path.clone()
        }
        None => {
            let kind = options.target.unwrap_or_default();
            let from = match kind {
                // A circle starts north of its centre.
                TargetKind::Circle => setup.centre_ned_m,
                TargetKind::Parked | TargetKind::Line => [north, east, 0.0],
            };
            setup.path(kind, from, setup.speed_m_s)
        }
    };
    Ok(setup)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    fn iris() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(DEFAULT_AIRFRAME)
    }

    fn parse(args: &[&str]) -> Cli {
        Cli::try_parse_from(std::iter::once("hil-server").chain(args.iter().copied()))
            .expect("valid command line")
    }

    fn settings(args: &[&str]) -> Result<Settings, ConfigError> {
        let iris = iris();
        let mut cli = parse(args);
        cli.options.airframe.get_or_insert(iris);
        Settings::load(cli)
    }

    #[test]
    fn foxglove_serves_on_its_default_or_the_given_loopback_address_only() {
        assert_eq!(settings(&[]).expect("valid").config.foxglove, None);
        let default = settings(&["--foxglove"]).expect("valid");
        assert_eq!(
            default.config.foxglove,
            Some(DEFAULT_FOXGLOVE.parse().expect("address"))
        );
        let given = settings(&["--foxglove", "127.0.0.1:9000"]).expect("valid");
        assert_eq!(given.config.foxglove.map(|a| a.port()), Some(9000));
        let wide = settings(&["--foxglove", "0.0.0.0:8765"]).expect_err("beyond loopback");
        assert!(
            wide.to_string()
                .contains("`foxglove`: 0.0.0.0:8765 would serve beyond loopback"),
            "{wide}"
        );
        let allowed = settings(&["--foxglove", "0.0.0.0:8765", "--bind-any"]).expect("allowed");
        assert!(allowed.config.foxglove.is_some());
    }

    #[test]
    fn the_metadata_says_how_the_run_was_made_and_holds_the_airframe_and_gains_files() {
        let gains = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/gains/default.toml");
        let gains = gains.display().to_string();
        let s =
            settings(&["--seed", "7", "--gust-sigma", "0.3", "--gains", &gains]).expect("valid");
        let metadata = &s.config.metadata;
        let run = &metadata["run"];
        assert_eq!(run["seed"], "7");
        assert_eq!(run["gust_sigma_m_s"], "0.3");
        assert_eq!(run["version"], env!("CARGO_PKG_VERSION"));
        assert_eq!(run["commit"], BUILD_COMMIT);
        assert_eq!(metadata["airframe"]["name"], "iris-x");
        assert!(metadata["airframe"]["toml"].contains("[[rotor]]"));
        assert!(
            metadata["gains"]["toml"].contains("[position]"),
            "{:?}",
            metadata["gains"]
        );
        let not_gains = iris().display().to_string();
        let refused = settings(&["--gains", &not_gains]).expect_err("an airframe is no gains file");
        assert!(refused.to_string().starts_with("`gains`: "), "{refused}");
    }

    #[test]
    fn defaults_are_px4_sitl() {
        let s = settings(&[]).expect("defaults are valid");
        assert_eq!(s.firmware.to_string(), DEFAULT_FIRMWARE);
        assert_eq!(s.gcs.len(), 1);
        assert_eq!(s.gcs[0].to_string(), DEFAULT_GCS);
        assert_eq!(s.config.mode, ClockMode::Lockstep);
        assert_eq!(s.config.speed, Speed::Factor(1.0));
        assert_eq!(s.config.imu_rate_hz, 250);
        assert_eq!(s.config.imu_period_us(), 4000);
    }

    #[test]
    fn flags_are_parsed() {
        let s = settings(&[
            "--mode",
            "realtime",
            "--speed",
            "0.5",
            "--imu-hz",
            "500",
            "--gcs",
            "udpout:127.0.0.1:1",
            "--gcs",
            "udpin:127.0.0.1:0",
            "--wind",
            "-1,2,0",
            "--target",
            "circle",
            "--target-radius-m",
            "2",
            "--target-at",
            "1,-1",
        ])
        .expect("valid flags");
        assert_eq!(s.config.mode, ClockMode::Realtime);
        assert_eq!(s.config.speed, Speed::Factor(0.5));
        assert_eq!(s.config.imu_period_us(), 2000);
        assert_eq!(s.gcs.len(), 2);
        assert_eq!(
            s.config.environment.wind.mean_ned_m_s,
            Vector3::new(-1.0, 2.0, 0.0)
        );
        assert_eq!(
            s.config.target.path,
            TargetPath::Circle {
                centre_ned_m: [1.0, -1.0, 0.0],
                radius_m: 2.0,
                speed_m_s: 0.5
            }
        );
    }

    #[test]
    fn validation_names_the_key() {
        let err = settings(&["--imu-hz", "2000"]).unwrap_err().to_string();
        assert!(err.contains("imu-hz") && err.contains("2000"), "{err}");
        let err = settings(&["--mode", "realtime", "--speed", "max"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("speed"), "{err}");
        let err = settings(&["--firmware", "tcpin:0.0.0.0:4560"])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("firmware") && err.contains("--bind-any"),
            "{err}"
        );
        assert!(settings(&["--firmware", "tcpin:0.0.0.0:4560", "--bind-any"]).is_ok());
        let err = settings(&["--gcs", "udpout:192.0.2.1:14550"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("gcs") && err.contains("--bind-any"), "{err}");
        let err = settings(&["--target-radius-m", "0"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("target-radius-m"), "{err}");
        assert!(Cli::try_parse_from(["hil-server", "--speed", "fast"]).is_err());
    }

    #[test]
    fn flags_beyond_the_model_name_the_flag_and_the_range() {
        for (args, needle) in [
            (&["--speed", "-1"][..], "got `-1`"),
            (&["--speed", "1e6"], "from 0.01 to 1000"),
            (
                &["--wind", "1e9,0,0"],
                "`wind`: the north component must be within -50..=50 m/s, got 1e9",
            ),
            (
                &["--target-at", "1e30,0"],
                "`target-at`: north must be within -10000..=10000 m, got 1e30",
            ),
            (
                &["--target-speed", "-0.5"],
                "`target-speed`: must be within 0..=20 m/s, got -0.5",
            ),
            (
                &["--gust-sigma", "100"],
                "`gust-sigma`: must be within 0..=20 m/s",
            ),
            (&["--answer-timeout-ms", "0"], "within 1..=60000 ms"),
        ] {
            let err = match Cli::try_parse_from(
                std::iter::once("hil-server").chain(args.iter().copied()),
            ) {
                Err(e) => e.to_string(),
                Ok(mut cli) => {
                    cli.options.airframe.get_or_insert(iris());
                    Settings::load(cli).map(|_| ()).unwrap_err().to_string()
                }
            };
            assert!(err.contains(needle), "{args:?}: {err}");
        }
    }

    #[test]
    fn airframe_errors_say_each_cause_once_and_a_directory_as_such() {
        let dir = tempfile::tempdir().expect("temp dir");
        let err = settings(&["--airframe", &dir.path().display().to_string()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("is a directory"), "{err}");
        let file = dir.path().join("light.toml");
        let text = std::fs::read_to_string(iris()).expect("iris");
        std::fs::write(&file, text.replace("mass_kg = 1.5", "mass_kg = -1.5")).expect("write");
        let err = settings(&["--airframe", &file.display().to_string()]).unwrap_err();
        let chain = format!("{:#}", anyhow::Error::from(err));
        assert_eq!(chain.matches("mass_kg").count(), 1, "{chain}");
    }

    #[test]
    fn no_noise_gives_ideal_sensors_that_read_the_truth() {
        let s = settings(&["--no-noise"]).expect("valid");
        let mut sim = crate::sim::Simulation::new(&s.config);
        let step = sim.step(&[0.0; 4]);
        let gravity = s.config.environment.gravity_m_s2;
        let truth_accel = step.truth.specific_force_frd_m_s2(gravity);
        assert!((step.sensors.imu.accel_frd_m_s2 - truth_accel).norm() < 1e-9);
        assert!(step.sensors.imu.gyro_frd_rad_s.norm() < 1e-12);
        assert_ne!(
            settings(&[]).expect("valid").config.airframe.sensors,
            s.config.airframe.sensors
        );
    }

    #[test]
    fn missing_airframe_names_the_path() {
        let err = settings(&["--airframe", "/nonexistent/quad.toml"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/quad.toml"), "{err}");
    }

    #[test]
    fn config_file_has_the_same_keys_and_flags_win() {
        let dir = tempfile::tempdir().expect("temp dir");
        let file = dir.path().join("run.toml");
        std::fs::write(
            &file,
            r#"
                airframe = "IRIS"
                imu-hz = 500
                speed = "max"
                gcs = ["udpout:127.0.0.1:14551"]
                record = "out.mcap"
                wind = [1.0, 0.0, 0.0]
                target-running = true
                [target-path]
                kind = "waypoints"
                points_ned_m = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
                speed_m_s = 0.2
            "#
            .replace("IRIS", &iris().display().to_string()),
        )
        .expect("write config");
        let config = file.display().to_string();
        let s =
            Settings::load(parse(&["--config", &config, "--imu-hz", "1000"])).expect("valid file");
        assert_eq!(s.config.imu_rate_hz, 1000);
        assert_eq!(s.config.speed, Speed::Max);
        assert_eq!(s.gcs[0].to_string(), "udpout:127.0.0.1:14551");
        assert_eq!(s.config.record, Some(dir.path().join("out.mcap")));
        assert!(s.config.target.running);
        assert!(matches!(s.config.target.path, TargetPath::Waypoints { .. }));

        std::fs::write(&file, "imu-hz = 250\nimu_rate = 3\n").expect("write config");
        let err = Settings::load(parse(&["--config", &config]))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("run.toml") && err.contains("imu_rate"),
            "{err}"
        );
    }

    #[test]
    fn shipped_scenarios_are_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/scenarios");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).expect("fixtures/scenarios exists") {
            let path = entry.expect("dir entry").path();
            if path.extension().is_some_and(|e| e == "toml") {
                let mut cli = parse(&["--config", &path.display().to_string()]);
                cli.options.airframe.get_or_insert(iris());
                Settings::load(cli).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                seen += 1;
            }
        }
        assert!(seen > 0, "no scenario in {}", dir.display());
    }

    #[test]
    fn the_home_comes_from_the_flag_else_px4s_variables_else_px4s_default() {
        let none = |_: &str| None;
        assert_eq!(home(None, none).unwrap(), GeoPoint::PX4_DEFAULT_HOME);
        let sydney = home(Some(Triple([-33.87, 151.21, 50.0])), none).unwrap();
        assert_eq!(
            (sydney.lat_deg, sydney.lon_deg, sydney.alt_msl_m),
            (-33.87, 151.21, 50.0)
        );
        let env = |name: &str| (name == "PX4_HOME_LAT").then(|| " 40.5 ".to_string());
        let partly = home(None, env).unwrap();
        assert_eq!(partly.lat_deg, 40.5);
        assert_eq!(partly.lon_deg, GeoPoint::PX4_DEFAULT_HOME.lon_deg);
        assert_eq!(
            home(Some(Triple([1.0, 2.0, 3.0])), env).unwrap().lat_deg,
            1.0,
            "the flag wins over the variables"
        );
    }

    #[test]
    fn a_bad_home_is_refused_with_what_is_wrong() {
        let none = |_: &str| None;
        let err = home(Some(Triple([95.0, 0.0, 0.0])), none)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`home`") && err.contains("latitude") && err.contains("95"),
            "{err}"
        );
        let err = home(Some(Triple([0.0, 0.0, 20_000.0])), none)
            .unwrap_err()
            .to_string();
        assert!(err.contains("altitude") && err.contains("9000"), "{err}");
        let env = |name: &str| (name == "PX4_HOME_ALT").then(|| "high".to_string());
        let err = home(None, env).unwrap_err().to_string();
        assert!(err.contains("PX4_HOME_ALT=`high`"), "{err}");
    }

    #[test]
    fn indoor_turns_the_gps_off_and_the_default_keeps_it() {
        let defaults = Settings::from_options(Options::default()).unwrap();
        assert!(defaults.config.airframe.sensors.gps.enabled);
        let indoor = Settings::from_options(Options {
            indoor: true,
            ..Options::default()
        })
        .unwrap();
        assert!(!indoor.config.airframe.sensors.gps.enabled);
    }
}
