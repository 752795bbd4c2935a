//! The parameters a ground station lists, reads and sets (MAVLink's parameter protocol): the controller
//! gains, the commander's heights, speeds and timeouts, the mission speeds and the battery, each typed
//! (REAL32, or INT32 encoded bytewise in PARAM_VALUE's float, as PX4 does and announces with
//! MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), with its range. Names follow PX4's where the meaning
//! is PX4's (`MIS_TAKEOFF_ALT`, `MPC_TKO_SPEED`, `MPC_LAND_SPEED`, `MPC_XY_CRUISE`, `NAV_ACC_RAD`,
//! `BAT_*_THR`, `SYS_FAILURE_EN`), the firmware's own otherwise (`POS_*`, `ATT_*`, `ACT_*` the cascade, `CMD_*` the commander).
//!
//! [`Settings`] holds the values the flight stack reads; [`PARAMS`] lists every parameter with how to read
//! and write it there. Files use QGroundControl's parameter-file format (`# …` comments, then one
//! `SYSID COMPID NAME VALUE TYPE` line per parameter, tab-separated), so a file QGroundControl saved loads
//! here and the other way round.

use std::sync::LazyLock;

use mavlink::dialects::common::MavParamType;
use vehicle_model::control::Gains;

use crate::battery::BatteryThresholds;
use crate::commander::CommanderConfig;

/// What the flight stack reads that a ground station may tune.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// The cascade's gains and limits.
    pub gains: Gains,
    /// The commander's heights, speeds and timeouts (missions included).
    pub commander: CommanderConfig,
    /// The charge left below which the battery is low, critical, an emergency.
    pub battery: BatteryThresholds,
    /// MAV_CMD_INJECT_FAILURE is passed on to the simulator (PX4's SYS_FAILURE_EN; off by default, as in
    /// PX4).
    pub failure_injection: bool,
}

/// How a parameter's value is typed on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    /// MAV_PARAM_TYPE_REAL32.
    Real,
    /// MAV_PARAM_TYPE_INT32 (bytewise in PARAM_VALUE's float).
    Int,
}

impl ParamKind {
    /// The MAVLink type.
    pub fn mav(self) -> MavParamType {
        match self {
            ParamKind::Real => MavParamType::MAV_PARAM_TYPE_REAL32,
            ParamKind::Int => MavParamType::MAV_PARAM_TYPE_INT32,
        }
    }

    /// A PARAM_VALUE / PARAM_SET float field as this kind's value (INT32 bytewise).
    pub fn decode(self, wire: f32) -> f64 {
        match self {
            ParamKind::Real => f64::from(wire),
            ParamKind::Int => f64::from(i32::from_le_bytes(wire.to_le_bytes())),
        }
    }

    /// A value as PARAM_VALUE's float field (INT32 bytewise).
    pub fn encode(self, value: f64) -> f32 {
        match self {
            ParamKind::Real => value as f32,
            ParamKind::Int => f32::from_le_bytes((value.round() as i32).to_le_bytes()),
        }
    }
}

/// One parameter: its name (at most 16 characters), type, range and unit, and where it lives in
/// [`Settings`].
#[derive(Clone, Copy)]
pub struct ParamSpec {
    /// MAVLink `param_id`.
    pub name: &'static str,
    /// Wire type.
    pub kind: ParamKind,
    /// Smallest value accepted.
    pub min: f64,
    /// Largest value accepted.
    pub max: f64,
    /// Unit (empty when dimensionless), for the documentation.
    pub unit: &'static str,
    get: fn(&Settings) -> f64,
    set: fn(&mut Settings, f64),
}

impl std::fmt::Debug for ParamSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParamSpec")
            .field("name", &self.name)
            .field("kind", &self.kind)
            .field("min", &self.min)
            .field("max", &self.max)
            .finish()
    }
}

impl ParamSpec {
    /// The value in `settings`.
    pub fn get(&self, settings: &Settings) -> f64 {
        (self.get)(settings)
    }

    /// `settings` with this parameter set to `value`, or why the value is refused (out of range, not an
    /// integer for an INT32, or rejected by the gains' own checks).
    pub fn with(&self, settings: &Settings, value: f64) -> Result<Settings, String> {
        if !(value.is_finite() && (self.min..=self.max).contains(&value)) {
            return Err(format!(
                "{} {value} outside [{}, {}]",
                self.name, self.min, self.max
            ));
        }
        if self.kind == ParamKind::Int && value.fract() != 0.0 {
            return Err(format!("{} {value} not an integer", self.name));
        }
        let mut next = *settings;
        (self.set)(&mut next, value);
        next.gains
            .validate(self.name)
            .map_err(|error| error.to_string())?;
        Ok(next)
    }
}

/// A REAL32 parameter.
macro_rules! real {
    ($name:expr, $min:expr, $max:expr, $unit:expr, $($path:ident).+) => {
        ParamSpec {
            name: $name,
            kind: ParamKind::Real,
            min: $min,
            max: $max,
            unit: $unit,
            get: |s| s.$($path).+,
            set: |s, v| s.$($path).+ = v,
        }
    };
}

/// The six parameters of one PID (`PREFIX_P`, `_I`, `_D`, `_I_ERR`, `_I_LIM`, `_OUT_LIM`).
macro_rules! pid {
    ($prefix:literal, $error:literal, $output:literal, $($path:ident).+) => {
        [
            real!(concat!($prefix, "_P"), 0.0, 1e4, "", gains.$($path).+.kp),
            real!(concat!($prefix, "_I"), 0.0, 1e4, "", gains.$($path).+.ki),
            real!(concat!($prefix, "_D"), 0.0, 1e4, "", gains.$($path).+.kd),
            real!(concat!($prefix, "_I_ERR"), 0.0, 1e3, $error, gains.$($path).+.integral_error_limit),
            real!(concat!($prefix, "_I_LIM"), 0.0, 1e3, $output, gains.$($path).+.integral_limit),
            real!(concat!($prefix, "_OUT_LIM"), 1e-3, 1e4, $output, gains.$($path).+.output_limit),
        ]
    };
}

/// Every parameter, sorted by name (the order of PARAM_VALUE's `param_index`).
pub static PARAMS: LazyLock<Vec<ParamSpec>> = LazyLock::new(|| {
    let mut params = vec![
        real!(
            "POS_TILT_MAX",
            1.0,
            80.0,
            "deg",
            gains.position.max_tilt_deg
        ),
        real!(
            "POS_THR_MIN",
            0.0,
            1.0,
            "",
            gains.position.min_thrust_fraction
        ),
        real!(
            "POS_THR_MAX",
            0.1,
            1.0,
            "",
            gains.position.max_thrust_fraction
        ),
        real!(
            "ATT_YAW_ERR_MAX",
            1.0,
            180.0,
            "deg",
            gains.attitude.max_yaw_error_deg
        ),
        ParamSpec {
            name: "ATT_FLAP_COMP",
            kind: ParamKind::Int,
            min: 0.0,
            max: 1.0,
            unit: "",
            get: |s| f64::from(u8::from(s.gains.attitude.flapping_compensation)),
            set: |s, v| s.gains.attitude.flapping_compensation = v != 0.0,
        },
        real!(
            "ACT_LAG_COMP",
            0.0,
            1.0,
            "",
            gains.actuator.lag_compensation
        ),
        real!(
            "ACT_DERIV_TAU",
            1e-4,
            1.0,
            "s",
            gains.actuator.derivative_filter_s
        ),
        real!(
            "MIS_TAKEOFF_ALT",
            0.1,
            10.0,
            "m",
            commander.default_takeoff_height_m
        ),
        real!(
            "CMD_TKO_ALT_MIN",
            0.1,
            10.0,
            "m",
            commander.min_takeoff_height_m
        ),
        real!("CMD_ALT_MAX", 0.5, 100.0, "m", commander.max_height_m),
        real!(
            "MPC_TKO_SPEED",
            0.1,
            5.0,
            "m/s",
            commander.takeoff_speed_m_s
        ),
        real!("MPC_LAND_SPEED", 0.1, 5.0, "m/s", commander.land_speed_m_s),
        real!(
            "MPC_XY_CRUISE",
            0.05,
            5.0,
            "m/s",
            commander.cruise_speed_m_s
        ),
        real!(
            "NAV_ACC_RAD",
            0.02,
            10.0,
            "m",
            commander.acceptance_radius_m
        ),
        real!("CMD_TKO_TOL", 0.01, 1.0, "m", commander.takeoff_tolerance_m),
        real!(
            "CMD_LAND_LEAD",
            0.05,
            2.0,
            "m",
            commander.land_setpoint_lead_m
        ),
        real!(
            "CMD_TD_SPEED",
            0.01,
            1.0,
            "m/s",
            commander.touchdown_speed_m_s
        ),
        real!("CMD_TD_TIME", 0.1, 10.0, "s", commander.touchdown_time_s),
        real!(
            "CMD_LIFTOFF_MRG",
            0.01,
            2.0,
            "m",
            commander.liftoff_margin_m
        ),
        real!(
            "CMD_SENS_TOUT",
            0.1,
            60.0,
            "s",
            commander.sensor_timeout_wall_s
        ),
        real!("CMD_AID_TOUT", 0.05, 10.0, "s", commander.aiding_timeout_s),
        real!("BAT_LOW_THR", 0.12, 0.5, "", battery.low),
        real!("BAT_CRIT_THR", 0.05, 0.25, "", battery.critical),
        real!("BAT_EMERGEN_THR", 0.03, 0.1, "", battery.emergency),
        ParamSpec {
            name: "SYS_FAILURE_EN",
            kind: ParamKind::Int,
            min: 0.0,
            max: 1.0,
            unit: "",
            get: |s| f64::from(u8::from(s.failure_injection)),
            set: |s, v| s.failure_injection = v != 0.0,
        },
    ];
    params.extend(pid!("POS_XY", "m", "m/s^2", position.horizontal));
    params.extend(pid!("POS_Z", "m", "m/s^2", position.vertical));
    params.extend(pid!("ATT_RP", "rad", "rad/s^2", attitude.roll_pitch));
    params.extend(pid!("ATT_Y", "rad", "rad/s^2", attitude.yaw));
    params.sort_by_key(|p| p.name);
    params
});

/// The parameter named `name` and its index.
pub fn find(name: &str) -> Option<(usize, &'static ParamSpec)> {
    PARAMS.iter().enumerate().find(|(_, p)| p.name == name)
}

/// `settings` as a QGroundControl parameter file of system `system_id`, component `component_id`.
pub fn to_file_text(settings: &Settings, system_id: u8, component_id: u8) -> String {
    let mut text = String::from(
        "# Onboard parameters of the bench's reference firmware (hil-firmware)\n\
         #\n\
         # Vehicle-Id Component-Id Name Value Type\n",
    );
    for param in PARAMS.iter() {
        let value = param.get(settings);
        let value = match param.kind {
            ParamKind::Real => format!("{}", value as f32),
            ParamKind::Int => format!("{}", value.round() as i64),
        };
        text.push_str(&format!(
            "{system_id}\t{component_id}\t{}\t{value}\t{}\n",
            param.name,
            param.kind.mav() as u8
        ));
    }
    text
}

/// What loading a parameter file did.
#[derive(Debug, Clone, PartialEq)]
pub struct Loaded {
    /// The settings with the file's values applied.
    pub settings: Settings,
    /// Parameters of the file this firmware does not have (e.g. a PX4 file's), skipped.
    pub unknown: Vec<String>,
}

/// Applies a QGroundControl parameter file's values to `settings`. `origin` (the path) names the file in
/// errors, which also give the line and the parameter; names this firmware lacks are skipped and listed.
pub fn apply_file_text(text: &str, settings: &Settings, origin: &str) -> Result<Loaded, String> {
    let mut settings = *settings;
    let mut unknown = Vec::new();
    for (number, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = || format!("{origin}:{}", number + 1);
        let fields: Vec<&str> = line.split_whitespace().collect();
        let [_, _, name, value, _] = fields[..] else {
            return Err(format!(
                "{}: expected `SYSID COMPID NAME VALUE TYPE`, got {line:?}",
                at()
            ));
        };
        let Some((_, param)) = find(name) else {
            unknown.push(name.to_owned());
            continue;
        };
        let value: f64 = value
            .parse()
            .map_err(|_| format!("{}: {name}: value {value:?} is not a number", at()))?;
        settings = param
            .with(&settings, value)
            .map_err(|reason| format!("{}: {reason}", at()))?;
    }
    Ok(Loaded { settings, unknown })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn defaults() -> Settings {
        Settings {
            gains: Gains::default(),
            commander: CommanderConfig::default(),
            battery: BatteryThresholds::default(),
            failure_injection: false,
        }
    }

    #[test]
    fn names_fit_mavlink_and_are_unique_and_sorted() {
        assert!(PARAMS.len() > 40, "{} parameters", PARAMS.len());
        for pair in PARAMS.windows(2) {
            assert!(pair[0].name < pair[1].name, "{:?}", pair);
        }
        for param in PARAMS.iter() {
            assert!(
                param.name.len() <= 16 && param.name.is_ascii(),
                "{}",
                param.name
            );
            let value = param.get(&defaults());
            assert!(
                (param.min..=param.max).contains(&value),
                "default {} = {value} outside its range",
                param.name
            );
        }
    }

    #[test]
    fn setting_reaches_the_settings_and_ranges_are_enforced() {
        let (_, kp) = find("POS_XY_P").expect("POS_XY_P");
        let next = kp.with(&defaults(), 5.0).expect("in range");
        assert_eq!(next.gains.position.horizontal.kp, 5.0);
        assert_eq!(kp.get(&next), 5.0);
        let refusal = kp.with(&defaults(), -1.0).unwrap_err();
        assert!(
            refusal.contains("POS_XY_P") && refusal.contains("outside"),
            "{refusal}"
        );
        let (_, failure) = find("SYS_FAILURE_EN").expect("SYS_FAILURE_EN");
        assert!(
            failure
                .with(&defaults(), 0.5)
                .unwrap_err()
                .contains("integer")
        );
        assert!(failure.with(&defaults(), 1.0).unwrap().failure_injection);
        let (_, low) = find("BAT_LOW_THR").expect("BAT_LOW_THR");
        assert_eq!(low.with(&defaults(), 0.2).unwrap().battery.low, 0.2);
        let (_, takeoff) = find("MIS_TAKEOFF_ALT").expect("MIS_TAKEOFF_ALT");
        let next = takeoff.with(&defaults(), 2.5).unwrap();
        assert_eq!(next.commander.default_takeoff_height_m, 2.5);
    }

    #[test]
    fn int32_is_bytewise_on_the_wire() {
        let wire = ParamKind::Int.encode(10016.0);
        assert_eq!(wire.to_le_bytes(), 10016i32.to_le_bytes());
        assert_eq!(ParamKind::Int.decode(wire), 10016.0);
        assert_eq!(ParamKind::Real.decode(ParamKind::Real.encode(0.25)), 0.25);
    }

    #[test]
    fn a_saved_file_loads_back_and_errors_name_file_line_and_parameter() {
        let (_, kd) = find("ATT_RP_D").expect("ATT_RP_D");
        let tuned = kd.with(&defaults(), 28.5).unwrap();
        let text = to_file_text(&tuned, 1, 1);
        assert!(text.contains("1\t1\tATT_RP_D\t28.5\t9\n"), "{text}");
        assert!(text.contains("1\t1\tATT_FLAP_COMP\t1\t6\n"), "{text}");
        let loaded = apply_file_text(&text, &defaults(), "p.params").expect("loads");
        assert_eq!(loaded.settings, tuned);
        assert!(loaded.unknown.is_empty());

        let px4 = "# from PX4\n1\t1\tSYS_AUTOSTART\t10016\t6\n1\t1\tMPC_LAND_SPEED\t0.7\t9\n";
        let loaded = apply_file_text(px4, &defaults(), "p.params").expect("loads");
        assert_eq!(loaded.unknown, ["SYS_AUTOSTART"]);
        assert_eq!(loaded.settings.commander.land_speed_m_s, 0.7);

        let bad = "1\t1\tPOS_Z_P\t-3\t9\n";
        let error = apply_file_text(bad, &defaults(), "p.params").unwrap_err();
        assert!(
            error.starts_with("p.params:1: POS_Z_P -3 outside"),
            "{error}"
        );
        let error = apply_file_text("1 1 POS_Z_P\n", &defaults(), "p.params").unwrap_err();
        assert!(error.starts_with("p.params:1: expected"), "{error}");
    }
}
