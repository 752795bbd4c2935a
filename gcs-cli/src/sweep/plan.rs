//! The sweep plan (TOML): the firmware, the airframe, the seeds, which checks and experiments run and their
//! bounds, the variations (each a constant, a list or a distribution with its own seed), the failures to
//! inject and when, and the pass criteria. Every value is range-checked with its key named; the plan expands
//! into runs ([`Plan::runs`]): every seed times every combination of the lists, each distribution drawn
//! once per run from its own seed and the run's index, so a run is the same whichever shard flies it.
//!
//! ```toml
//! description = "what the sweep is for"
//! airframe = "../airframes/iris-x.toml"   # relative to the plan [default: the bench's]
//! firmware = "reference"                   # or "px4": PX4 SITL, one instance per job
//! px4 = "path/to/bin/px4"                  # with firmware = "px4" [default: $PX4_SITL_BIN]
//! seeds = { first = 0, count = 8 }         # or a list: seeds = [0, 7, 9]
//! checks = ["attitude"]                    # [default: all three]
//! experiments = ["hover", "track"]         # [default: all four]
//! [bounds]                                 # a metric's bound, in its unit [default: the paper's]
//! hover_error_max = 8.0
//! [variations]
//! mass-percent = { uniform = [-10.0, 10.0], seed = 1 }
//! wind-speed-m-s = [0.0, 2.0, 4.0]         # a list: every value with every seed
//! camera-latency-ms = { normal = [40.0, 10.0] }
//! [[failures]]
//! unit = "gps"                             # mag, baro, gps, camera, distance-sensor, motor
//! type = "off"                             # off, stuck, wrong, intermittent
//! at-s = 30.0                              # simulated seconds from the start (a number, list or distribution)
//! duration-s = 5.0                         # then FAILURE_TYPE_OK [default: to the end]
//! [criteria]                               # [default: every run passes]
//! pass-rate = 0.9                          # at least this share of the runs pass every check and metric
//! metric-percentile = 95                   # every metric's 95th percentile within its bound
//! ```

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use rand::Rng as _;
use rand_distr::Distribution as _;
use serde::{Deserialize, Serialize};

use crate::checks::CheckKind;
use crate::experiments::ExperimentKind;
use crate::run::{self, DEFAULT_AIRFRAME};

/// Most runs a plan may expand to.
pub const MAX_RUNS: usize = 1_000_000;
/// A normal distribution is cut at this many standard deviations (draws beyond are drawn again), and its
/// cut range must lie within the variation's range.
pub const NORMAL_CUT_SIGMAS: f64 = 4.0;

/// A variation's key, what it changes, its unit and its range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VariationKind {
    /// The key under `[variations]`.
    pub key: &'static str,
    /// What it changes.
    pub what: &'static str,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Whole numbers only (constants and lists, no distributions).
    pub integer: bool,
    /// The value when the plan does not vary it (the bench's).
    pub nominal: f64,
}

/// Every variation a plan can make (the simulated vehicle and world change; the firmware keeps the plan's
/// airframe, as it would in the field).
pub const VARIATIONS: [VariationKind; 14] = [
    variation(
        "mass-percent",
        "mass, % off the airframe's",
        -50.0,
        100.0,
        0.0,
    ),
    variation(
        "inertia-percent",
        "inertia (all three axes), % off the airframe's",
        -50.0,
        100.0,
        0.0,
    ),
    variation(
        "cog-offset-x-m",
        "centre of gravity forward of the airframe's, m",
        -0.1,
        0.1,
        0.0,
    ),
    variation(
        "cog-offset-y-m",
        "centre of gravity right of the airframe's, m",
        -0.1,
        0.1,
        0.0,
    ),
    variation(
        "cog-offset-z-m",
        "centre of gravity below the airframe's, m",
        -0.1,
        0.1,
        0.0,
    ),
    variation(
        "motor-lag-factor",
        "motor time constants (up and down) ×",
        0.25,
        4.0,
        1.0,
    ),
    variation(
        "thrust-coeff-factor",
        "rotor thrust coefficient ×",
        0.5,
        1.5,
        1.0,
    ),
    VariationKind {
        integer: true,
        ..variation(
            "weak-motor-output",
            "which motor output is weak (0..=3)",
            0.0,
            3.0,
            0.0,
        )
    },
    variation(
        "weak-motor-thrust",
        "the weak motor's thrust, fraction of the others'",
        0.0,
        1.0,
        1.0,
    ),
    variation("wind-speed-m-s", "mean wind speed, m/s", 0.0, 15.0, 0.0),
    variation(
        "wind-from-deg",
        "direction the mean wind blows from, degrees from north",
        -360.0,
        360.0,
        0.0,
    ),
    variation(
        "gust-sigma-m-s",
        "gust standard deviation per axis, m/s",
        0.0,
        5.0,
        0.3,
    ),
    variation(
        "sensor-noise-scale",
        "every sensor noise, bias and vibration term ×",
        0.0,
        10.0,
        1.0,
    ),
    variation(
        "camera-latency-ms",
        "camera processing latency, ms",
        0.0,
        500.0,
        40.0,
    ),
];

const fn variation(
    key: &'static str,
    what: &'static str,
    min: f64,
    max: f64,
    nominal: f64,
) -> VariationKind {
    VariationKind {
        key,
        what,
        min,
        max,
        integer: false,
        nominal,
    }
}

/// The variation named `key`.
pub fn variation_kind(key: &str) -> Option<&'static VariationKind> {
    VARIATIONS.iter().find(|v| v.key == key)
}

/// The values a parameter takes over the runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Values {
    /// The same in every run.
    Constant(f64),
    /// Each value with every seed (and every other list's values).
    List(Vec<f64>),
    /// Drawn uniformly from `[low, high)` once per run.
    Uniform {
        /// Lowest value.
        low: f64,
        /// Highest value (exclusive).
        high: f64,
        /// The distribution's own seed.
        seed: u64,
    },
    /// Drawn from a normal distribution cut at [`NORMAL_CUT_SIGMAS`], once per run.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation.
        sigma: f64,
        /// The distribution's own seed.
        seed: u64,
    },
}

impl Values {
    /// How many grid positions it has (a list's length, else 1).
    fn grid_len(&self) -> usize {
        match self {
            Values::List(values) => values.len(),
            _ => 1,
        }
    }

    /// Whether it takes more than one value over the runs.
    pub fn varies(&self) -> bool {
        match self {
            Values::Constant(_) => false,
            Values::List(values) => values.len() > 1,
            Values::Uniform { .. } | Values::Normal { .. } => true,
        }
    }

    /// The value at grid position `position` in run `run` (the draw of a distribution: its seed's stream
    /// number `run`, so independent of which other runs are flown).
    fn value(&self, position: usize, run: usize) -> f64 {
        let rng = |seed: u64| rand_pcg::Pcg64::new(u128::from(seed), run as u128);
        match *self {
            Values::Constant(value) => value,
            Values::List(ref values) => values[position],
            Values::Uniform { low, high, seed } => rng(seed).random_range(low..high),
            Values::Normal { mean, sigma, seed } => {
                let normal = rand_distr::Normal::new(mean, sigma).expect("sigma checked positive");
                let mut rng = rng(seed);
                loop {
                    let x: f64 = normal.sample(&mut rng);
                    if (x - mean).abs() <= NORMAL_CUT_SIGMAS * sigma {
                        return x;
                    }
                }
            }
        }
    }
}

impl fmt::Display for Values {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Values::Constant(value) => write!(f, "{value}"),
            Values::List(values) => {
                let values: Vec<String> = values.iter().map(f64::to_string).collect();
                write!(f, "each of [{}]", values.join(", "))
            }
            Values::Uniform { low, high, seed } => {
                write!(f, "uniform in [{low}, {high}) (seed {seed})")
            }
            Values::Normal { mean, sigma, seed } => {
                write!(
                    f,
                    "normal, mean {mean}, σ {sigma}, cut at ±{NORMAL_CUT_SIGMAS}σ (seed {seed})"
                )
            }
        }
    }
}

/// One parameter of the runs: a variation or a failure's time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Parameter {
    /// Its key (`mass-percent`, `failures[0].at-s`).
    pub key: String,
    /// What it changes, with its unit.
    pub what: String,
    /// Its values.
    pub values: Values,
}

/// The firmware a plan flies.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FirmwareChoice {
    /// The reference firmware, in process: deterministic.
    Reference,
    /// PX4 SITL from this build's `bin/px4`, one instance per job.
    Px4(PathBuf),
}

/// A failure to inject (MAV_CMD_INJECT_FAILURE to the simulator) during each run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailurePlan {
    /// FAILURE_UNIT's name as the plan gives it.
    pub unit: String,
    /// FAILURE_TYPE's name.
    #[serde(rename = "type")]
    pub kind: String,
    /// FAILURE_UNIT number.
    pub unit_id: u8,
    /// FAILURE_TYPE number.
    pub type_id: u8,
    /// Instance (motors 1..=4; 0 = all).
    pub instance: u8,
    /// The parameter key of its time (`failures[N].at-s`).
    pub at_key: String,
    /// How long it lasts, simulated s (then FAILURE_TYPE_OK); `None`: to the end of the run.
    pub duration_s: Option<f64>,
}

/// MAV_CMD_INJECT_FAILURE's parameters: FAILURE_UNIT, FAILURE_TYPE, instance.
pub fn inject_failure_params(unit_id: u8, type_id: u8, instance: u8) -> [f32; 7] {
    [
        f32::from(unit_id),
        f32::from(type_id),
        f32::from(instance),
        0.0,
        0.0,
        0.0,
        0.0,
    ]
}

/// FAILURE_UNIT names a plan may give, with their numbers.
pub const FAILURE_UNITS: [(&str, u8); 6] = [
    ("mag", 2),
    ("baro", 3),
    ("gps", 4),
    ("camera", 6),
    ("distance-sensor", 7),
    ("motor", 101),
];
/// FAILURE_TYPE names a plan may give, with their numbers.
pub const FAILURE_TYPES: [(&str, u8); 4] =
    [("off", 1), ("stuck", 2), ("wrong", 4), ("intermittent", 7)];

/// When the sweep passes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Criteria {
    /// At least this share of the runs pass every check and metric.
    pub pass_rate: Option<f64>,
    /// Every experiment metric's percentile (0..=100) within its bound.
    pub metric_percentile: Option<f64>,
}

/// A plan, read and checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The file, as given.
    pub path: PathBuf,
    /// FNV-1a 64 of the file's bytes, hex: shards and replays check they read the same plan.
    pub digest: String,
    /// What the sweep is for.
    pub description: String,
    /// The airframe file (resolved).
    pub airframe: PathBuf,
    /// The firmware.
    pub firmware: FirmwareChoice,
    /// The seeds of the simulator's random processes.
    pub seeds: Vec<u64>,
    /// Which checks and experiments each run flies.
    pub run_plan: run::Plan,
    /// Bounds given by the plan, by metric name (the others stay the paper's).
    pub bounds: BTreeMap<String, f64>,
    /// The variations and failure times, by key.
    pub parameters: Vec<Parameter>,
    /// The failures injected in every run.
    pub failures: Vec<FailurePlan>,
    /// When the sweep passes.
    pub criteria: Criteria,
}

/// One run of a plan.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Its index in the plan's expansion (0-based): what `--run` replays.
    pub index: usize,
    /// The simulator's seed.
    pub seed: u64,
    /// Every parameter's value, by key.
    pub values: BTreeMap<String, f64>,
}

impl RunSpec {
    /// The value of `kind` in this run (its nominal value when the plan does not set it).
    pub fn variation(&self, kind: &VariationKind) -> f64 {
        self.values.get(kind.key).copied().unwrap_or(kind.nominal)
    }
}

#[derive(Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
struct RawPlan {
    description: Option<String>,
    airframe: Option<PathBuf>,
    firmware: Option<String>,
    px4: Option<PathBuf>,
    seeds: toml::Value,
    checks: Option<Vec<String>>,
    experiments: Option<Vec<String>>,
    #[serde(default)]
    bounds: BTreeMap<String, f64>,
    #[serde(default)]
    variations: BTreeMap<String, toml::Value>,
    #[serde(default)]
    failures: Vec<RawFailure>,
    criteria: Option<RawCriteria>,
}

#[derive(Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
struct RawFailure {
    unit: String,
    #[serde(rename = "type")]
    kind: String,
    #[serde(default)]
    instance: u8,
    at_s: toml::Value,
    duration_s: Option<f64>,
}

#[derive(Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
struct RawCriteria {
    pass_rate: Option<f64>,
    metric_percentile: Option<f64>,
}

/// FNV-1a, 64 bits: a stable digest of a plan's bytes and a stable default seed of a key.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |hash, byte| {
        (hash ^ u64::from(*byte)).wrapping_mul(0x0100_0000_01b3)
    })
}

impl Plan {
    /// Reads and checks the plan at `path`; every error names the file and the key.
    pub fn load(path: &Path) -> anyhow::Result<Plan> {
        let bytes =
            std::fs::read(path).with_context(|| format!("reading the plan {}", path.display()))?;
        let text = String::from_utf8(bytes.clone())
            .with_context(|| format!("plan {}: not UTF-8 text", path.display()))?;
        Plan::parse(&text, path, &format!("{:016x}", fnv1a(&bytes)))
            .with_context(|| format!("plan {}", path.display()))
    }

    /// Checks the plan `text` read from `path` (relative paths in it are relative to the file's directory).
    pub fn parse(text: &str, path: &Path, digest: &str) -> anyhow::Result<Plan> {
        let raw: RawPlan = toml::from_str(text).map_err(|e| anyhow::anyhow!("{e}"))?;
        let dir = path.parent().unwrap_or(Path::new(""));
        let relative = |p: PathBuf| if p.is_relative() { dir.join(p) } else { p };
        let airframe = match raw.airframe {
            Some(file) => {
                let file = relative(file);
                if !file.is_file() {
                    bail!("`airframe`: {} not found", file.display());
                }
                file
            }
            None => run::resolve_airframe(Path::new(DEFAULT_AIRFRAME)).context("`airframe`")?,
        };
        let firmware = match (raw.firmware.as_deref().unwrap_or("reference"), raw.px4) {
            ("reference", None) => FirmwareChoice::Reference,
            ("reference", Some(_)) => bail!("`px4`: only with firmware = \"px4\""),
            ("px4", Some(binary)) => FirmwareChoice::Px4(relative(binary)),
            ("px4", None) => match std::env::var_os(crate::px4::PX4_SITL_BIN_ENV) {
                Some(binary) => FirmwareChoice::Px4(PathBuf::from(binary)),
                None => bail!(
                    "`px4`: firmware = \"px4\" needs the build's bin/px4, as `px4 = \"…\"` or in {}",
                    crate::px4::PX4_SITL_BIN_ENV
                ),
            },
            (other, _) => bail!("`firmware`: `{other}` is neither \"reference\" nor \"px4\""),
        };
        let seeds = seeds(&raw.seeds)?;
        let run_plan = run::Plan {
            checks: match raw.checks {
                None => CheckKind::ALL.to_vec(),
                Some(names) => named(&names, "checks", &CheckKind::ALL, |c| c.name())?,
            },
            experiments: match raw.experiments {
                None => ExperimentKind::ALL.to_vec(),
                Some(names) => named(&names, "experiments", &ExperimentKind::ALL, |e| e.name())?,
            },
        };
        if run_plan.checks.is_empty() && run_plan.experiments.is_empty() {
            bail!("`checks`, `experiments`: both empty, nothing to fly");
        }
        let metrics: Vec<String> = run_plan
            .experiments
            .iter()
            .flat_map(|e| e.quantities())
            .flat_map(|(q, _, _)| [format!("{q}_error_max"), format!("{q}_error_rms")])
            .collect();
        for (metric, bound) in &raw.bounds {
            if !metrics.contains(metric) {
                bail!(
                    "`bounds.{metric}`: not a metric of the plan's experiments (they have {})",
                    metrics.join(", ")
                );
            }
            if !(bound.is_finite() && *bound > 0.0) {
                bail!("`bounds.{metric}`: must be a positive number, got {bound}");
            }
        }
        let mut parameters = Vec::new();
        for (key, value) in &raw.variations {
            let Some(kind) = variation_kind(key) else {
                let known: Vec<&str> = VARIATIONS.iter().map(|v| v.key).collect();
                bail!(
                    "`variations.{key}`: unknown variation (known: {})",
                    known.join(", ")
                );
            };
            parameters.push(Parameter {
                key: key.clone(),
                what: kind.what.to_string(),
                values: values(&format!("variations.{key}"), value, kind)?,
            });
        }
        let mut failures = Vec::new();
        for (i, failure) in raw.failures.into_iter().enumerate() {
            let key = format!("failures[{i}]");
            let (failure, at) = failure_plan(&key, failure)?;
            parameters.push(at);
            failures.push(failure);
        }
        let criteria = match raw.criteria {
            None => Criteria {
                pass_rate: Some(1.0),
                metric_percentile: None,
            },
            Some(c) => {
                if let Some(rate) = c.pass_rate
                    && !(0.0..=1.0).contains(&rate)
                {
                    bail!("`criteria.pass-rate`: a share of the runs, 0..=1, got {rate}");
                }
                if let Some(p) = c.metric_percentile
                    && !(0.0..=100.0).contains(&p)
                {
                    bail!("`criteria.metric-percentile`: 0..=100, got {p}");
                }
                Criteria {
                    pass_rate: c.pass_rate,
                    metric_percentile: c.metric_percentile,
                }
            }
        };
        let plan = Plan {
            path: path.to_path_buf(),
            digest: digest.to_string(),
            description: raw.description.unwrap_or_default(),
            airframe,
            firmware,
            seeds,
            run_plan,
            bounds: raw.bounds,
            parameters,
            failures,
            criteria,
        };
        let runs = plan.run_count();
        if runs > MAX_RUNS {
            bail!("the seeds and the lists make {runs} runs, more than {MAX_RUNS}");
        }
        Ok(plan)
    }

    /// How many runs the plan expands to: seeds × every list's length.
    pub fn run_count(&self) -> usize {
        self.parameters
            .iter()
            .map(|p| p.values.grid_len())
            .fold(self.seeds.len(), usize::saturating_mul)
    }

    /// Run `index` of the plan: seed `index mod seeds`, the lists' positions from the rest (the last list
    /// fastest), each distribution drawn for this index.
    pub fn run(&self, index: usize) -> RunSpec {
        let seeds = self.seeds.len();
        let seed = self.seeds[index % seeds];
        let mut combination = index / seeds;
        let mut positions = vec![0; self.parameters.len()];
        for (position, parameter) in positions.iter_mut().zip(&self.parameters).rev() {
            let len = parameter.values.grid_len();
            *position = combination % len;
            combination /= len;
        }
        let values = self
            .parameters
            .iter()
            .zip(positions)
            .map(|(p, position)| (p.key.clone(), p.values.value(position, index)))
            .collect();
        RunSpec {
            index,
            seed,
            values,
        }
    }

    /// Every run, in index order.
    pub fn runs(&self) -> impl Iterator<Item = RunSpec> + '_ {
        (0..self.run_count()).map(|i| self.run(i))
    }
}

fn seeds(value: &toml::Value) -> anyhow::Result<Vec<u64>> {
    let seed = |v: &toml::Value, key: &str| -> anyhow::Result<u64> {
        v.as_integer()
            .and_then(|i| u64::try_from(i).ok())
            .with_context(|| format!("`{key}`: a whole number ≥ 0, got {v}"))
    };
    match value {
        toml::Value::Array(list) => {
            if list.is_empty() {
                bail!("`seeds`: empty list");
            }
            list.iter()
                .enumerate()
                .map(|(i, v)| seed(v, &format!("seeds[{i}]")))
                .collect()
        }
        toml::Value::Table(table) => {
            if let Some(key) = table
                .keys()
                .find(|k| !["first", "count"].contains(&k.as_str()))
            {
                bail!("`seeds.{key}`: unknown key (a range is {{ first = 0, count = 8 }})");
            }
            let first = table
                .get("first")
                .map_or(Ok(0), |v| seed(v, "seeds.first"))?;
            let count = seed(
                table.get("count").context("`seeds.count`: missing")?,
                "seeds.count",
            )?;
            if count == 0 {
                bail!("`seeds.count`: empty range (0 seeds)");
            }
            let end = first
                .checked_add(count)
                .context("`seeds`: the range runs past the largest seed")?;
            Ok((first..end).collect())
        }
        other => bail!("`seeds`: a range {{ first = 0, count = 8 }} or a list [0, 7], got {other}"),
    }
}

fn named<T: Copy>(
    names: &[String],
    key: &str,
    all: &[T],
    name: impl Fn(T) -> &'static str,
) -> anyhow::Result<Vec<T>> {
    let mut chosen = Vec::new();
    for (i, given) in names.iter().enumerate() {
        let Some(kind) = all.iter().copied().find(|k| name(*k) == given) else {
            let known: Vec<&str> = all.iter().map(|k| name(*k)).collect();
            bail!("`{key}[{i}]`: `{given}` is not one of {}", known.join(", "));
        };
        chosen.push(kind);
    }
    Ok(chosen)
}

/// A number within `[min, max]` (whole when `integer`), or why not.
fn checked(key: &str, value: &toml::Value, kind: &VariationKind) -> anyhow::Result<f64> {
    let number = match value {
        toml::Value::Integer(i) => *i as f64,
        toml::Value::Float(x) => *x,
        other => bail!("`{key}`: a number, a list or a distribution table, got {other}"),
    };
    within(key, number, kind)
}

fn within(key: &str, number: f64, kind: &VariationKind) -> anyhow::Result<f64> {
    if !number.is_finite() {
        bail!("`{key}`: must be a finite number, got {number}");
    }
    if kind.integer && number.fract() != 0.0 {
        bail!("`{key}`: a whole number, got {number}");
    }
    if !(kind.min..=kind.max).contains(&number) {
        let extra = match kind.key {
            "mass-percent" | "inertia-percent" => {
                format!(" (a factor of {} on the airframe's)", 1.0 + number / 100.0)
            }
            _ => String::new(),
        };
        bail!(
            "`{key}`: {number} is outside {}..={}{extra} ({})",
            kind.min,
            kind.max,
            kind.what
        );
    }
    Ok(number)
}

fn values(key: &str, value: &toml::Value, kind: &VariationKind) -> anyhow::Result<Values> {
    match value {
        toml::Value::Array(list) => {
            if list.is_empty() {
                bail!("`{key}`: empty list");
            }
            let values = list
                .iter()
                .enumerate()
                .map(|(i, v)| checked(&format!("{key}[{i}]"), v, kind))
                .collect::<anyhow::Result<_>>()?;
            Ok(Values::List(values))
        }
        toml::Value::Table(table) => {
            if kind.integer {
                bail!("`{key}`: whole numbers only, as a number or a list, not a distribution");
            }
            let seed = match table.get("seed") {
                None => fnv1a(key.as_bytes()),
                Some(v) => v
                    .as_integer()
                    .and_then(|i| u64::try_from(i).ok())
                    .with_context(|| format!("`{key}.seed`: a whole number ≥ 0, got {v}"))?,
            };
            let pair = |name: &str, v: &toml::Value| -> anyhow::Result<[f64; 2]> {
                let numbers: Option<Vec<f64>> = v.as_array().and_then(|a| {
                    a.iter()
                        .map(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)))
                        .collect()
                });
                match numbers.as_deref() {
                    Some(&[a, b]) if a.is_finite() && b.is_finite() => Ok([a, b]),
                    _ => bail!("`{key}.{name}`: two numbers, got {v}"),
                }
            };
            let mut distributions = table.iter().filter(|(k, _)| k.as_str() != "seed");
            let (name, parameters) = match (distributions.next(), distributions.next()) {
                (Some(one), None) => one,
                (None, _) => bail!(
                    "`{key}`: a distribution table needs `uniform = [low, high]` or `normal = [mean, sigma]`"
                ),
                (Some(_), Some((second, _))) => {
                    bail!("`{key}.{second}`: one distribution per variation")
                }
            };
            match name.as_str() {
                "uniform" => {
                    let [low, high] = pair(name, parameters)?;
                    within(&format!("{key}.uniform[0]"), low, kind)?;
                    within(&format!("{key}.uniform[1]"), high, kind)?;
                    if low >= high {
                        bail!(
                            "`{key}.uniform`: empty range [{low}, {high}) (the first must be below the second)"
                        );
                    }
                    Ok(Values::Uniform { low, high, seed })
                }
                "normal" => {
                    let [mean, sigma] = pair(name, parameters)?;
                    if sigma <= 0.0 {
                        bail!("`{key}.normal`: σ must be positive, got {sigma}");
                    }
                    for (bound, edge) in [
                        ("low", mean - NORMAL_CUT_SIGMAS * sigma),
                        ("high", mean + NORMAL_CUT_SIGMAS * sigma),
                    ] {
                        within(&format!("{key}.normal"), edge, kind).with_context(|| {
                            format!("`{key}.normal`: its {bound} cut, mean ∓ {NORMAL_CUT_SIGMAS}σ, leaves the range")
                        })?;
                    }
                    Ok(Values::Normal { mean, sigma, seed })
                }
                other => {
                    bail!("`{key}.{other}`: unknown distribution (uniform, normal) or key (seed)")
                }
            }
        }
        single => Ok(Values::Constant(checked(key, single, kind)?)),
    }
}

/// The range of a failure's time, simulated s from the start of the run.
const FAILURE_TIME: VariationKind = variation(
    "at-s",
    "failure time, simulated s from the start",
    0.0,
    3600.0,
    0.0,
);

fn failure_plan(key: &str, raw: RawFailure) -> anyhow::Result<(FailurePlan, Parameter)> {
    let lookup = |name: &str, field: &str, table: &[(&str, u8)]| -> anyhow::Result<u8> {
        table
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, id)| *id)
            .with_context(|| {
                let known: Vec<&str> = table.iter().map(|(n, _)| *n).collect();
                format!(
                    "`{key}.{field}`: `{name}` is not one of {}",
                    known.join(", ")
                )
            })
    };
    let unit_id = lookup(&raw.unit, "unit", &FAILURE_UNITS)?;
    let type_id = lookup(&raw.kind, "type", &FAILURE_TYPES)?;
    // The simulator's own rules decide what it realises.
    let command = protocol::mapping::command_long(
        protocol::ids::SIM_SYSTEM_ID,
        protocol::ids::SIM_COMPONENT_ID,
        mavlink::dialects::common::MavCmd::MAV_CMD_INJECT_FAILURE,
        inject_failure_params(unit_id, type_id, raw.instance),
    );
    if let mavlink::dialects::common::MavMessage::COMMAND_LONG(data) = &command
        && let Err(why) =
            hil_server::Failures::default().inject(data, &[0.0; vehicle_model::ROTOR_COUNT])
    {
        bail!("`{key}`: {why}");
    }
    if let Some(duration) = raw.duration_s
        && !(duration.is_finite() && duration > 0.0)
    {
        bail!("`{key}.duration-s`: must be a positive number of seconds, got {duration}");
    }
    let at_key = format!("{key}.at-s");
    let at = Parameter {
        key: at_key.clone(),
        what: format!(
            "{} {} failure time, simulated s from the start",
            raw.unit, raw.kind
        ),
        values: values(&at_key, &raw.at_s, &FAILURE_TIME)?,
    };
    Ok((
        FailurePlan {
            unit: raw.unit,
            kind: raw.kind,
            unit_id,
            type_id,
            instance: raw.instance,
            at_key,
            duration_s: raw.duration_s,
        },
        at,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> anyhow::Result<Plan> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/sweeps/test.toml");
        Plan::parse(text, &path, "0")
    }

    fn error(text: &str) -> String {
        format!("{:#}", parse(text).unwrap_err())
    }

    #[test]
    fn seeds_times_lists_make_the_runs_and_distributions_are_drawn_per_run() {
        let plan = parse(
            "seeds = { first = 10, count = 3 }\n\
             [variations]\n\
             wind-speed-m-s = [0.0, 2.0]\n\
             mass-percent = { uniform = [-10.0, 10.0], seed = 7 }\n\
             camera-latency-ms = 60\n",
        )
        .unwrap();
        assert_eq!(plan.run_count(), 6);
        let runs: Vec<RunSpec> = plan.runs().collect();
        assert_eq!(
            runs.iter().map(|r| r.seed).collect::<Vec<_>>(),
            [10, 11, 12, 10, 11, 12]
        );
        let wind: Vec<f64> = runs.iter().map(|r| r.values["wind-speed-m-s"]).collect();
        assert_eq!(wind, [0.0, 0.0, 0.0, 2.0, 2.0, 2.0]);
        let mass: Vec<f64> = runs.iter().map(|r| r.values["mass-percent"]).collect();
        assert!(mass.iter().all(|m| (-10.0..10.0).contains(m)), "{mass:?}");
        assert!(
            mass.windows(2).all(|w| w[0] != w[1]),
            "a fresh draw per run: {mass:?}"
        );
        assert_eq!(plan.run(4), runs[4], "a run is the same drawn alone");
        assert!(runs.iter().all(|r| r.values["camera-latency-ms"] == 60.0));
        assert_eq!(
            plan.run_plan,
            run::Plan::everything(),
            "the bench's checks and experiments by default"
        );
        assert_eq!(plan.criteria.pass_rate, Some(1.0));
    }

    #[test]
    fn a_normal_distribution_stays_within_its_cut() {
        let plan =
            parse("seeds = [1]\n[variations]\nsensor-noise-scale = { normal = [2.0, 0.4] }\n")
                .unwrap();
        let draws: Vec<f64> = (0..500)
            .map(|run| plan.parameters[0].values.value(0, run))
            .collect();
        assert!(draws.iter().all(|x| (0.4..=3.6).contains(x)));
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        assert!((mean - 2.0).abs() < 0.1, "{mean}");
    }

    #[test]
    fn bad_plans_are_refused_with_the_key_named() {
        assert!(error("seeds = [0]\nseed = 3\n").contains("unknown field `seed`"));
        assert!(error("seeds = { first = 4, count = 0 }\n").contains("`seeds.count`: empty range"));
        assert!(error("seeds = []\n").contains("`seeds`: empty list"));
        let e = error("seeds = [0]\n[variations]\nmass-percent = -150\n");
        assert!(
            e.contains("`variations.mass-percent`") && e.contains("factor of -0.5"),
            "{e}"
        );
        let e = error("seeds = [0]\n[variations]\nmass-percent = { uniform = [5.0, 5.0] }\n");
        assert!(
            e.contains("`variations.mass-percent.uniform`: empty range"),
            "{e}"
        );
        let e = error("seeds = [0]\n[variations]\nmass-pct = 3\n");
        assert!(
            e.contains("`variations.mass-pct`: unknown variation"),
            "{e}"
        );
        let e = error("seeds = [0]\n[variations]\nwind-speed-m-s = [1.0, 99.0]\n");
        assert!(e.contains("`variations.wind-speed-m-s[1]`"), "{e}");
        let e = error("seeds = [0]\n[variations]\nweak-motor-output = 1.5\n");
        assert!(e.contains("whole number"), "{e}");
        let e = error("seeds = [0]\n[variations]\ncamera-latency-ms = { normal = [20.0, 10.0] }\n");
        assert!(e.contains("`variations.camera-latency-ms.normal`"), "{e}");
        let e = error("seeds = [0]\nexperiments = [\"hover\"]\n[bounds]\ntrack_error_max = 3\n");
        assert!(e.contains("`bounds.track_error_max`"), "{e}");
        let e = error("seeds = [0]\nchecks = [\"attitud\"]\n");
        assert!(e.contains("`checks[0]`"), "{e}");
        let e = error("seeds = [0]\n[[failures]]\nunit = \"camera\"\ntype = \"stuck\"\nat-s = 3\n");
        assert!(
            e.contains("`failures[0]`") && e.contains("not realised"),
            "{e}"
        );
        let e = error(
            "seeds = [0]\n[[failures]]\nunit = \"motor\"\ntype = \"off\"\ninstance = 9\nat-s = 3\n",
        );
        assert!(
            e.contains("`failures[0]`") && e.contains("motor instance 9"),
            "{e}"
        );
        let e = error("seeds = [0]\n[criteria]\npass-rate = 2\n");
        assert!(e.contains("`criteria.pass-rate`"), "{e}");
    }

    #[test]
    fn a_failure_time_is_a_parameter_of_the_runs() {
        let plan = parse(
            "seeds = [0, 1]\n[[failures]]\nunit = \"motor\"\ntype = \"off\"\ninstance = 2\nat-s = [20.0, 40.0]\nduration-s = 1.5\n",
        )
        .unwrap();
        assert_eq!(plan.run_count(), 4);
        assert_eq!(plan.failures[0].unit_id, 101);
        assert_eq!(plan.run(3).values["failures[0].at-s"], 40.0);
    }
}
