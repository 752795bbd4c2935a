//! One run's results as the sweep keeps them: `runs.jsonl` (one [`RunRecord`] a line, read back by
//! `sweep merge`) and `runs.parquet` (one row a run, the same values in columns, for pandas, Polars and
//! DuckDB).

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{BufRead as _, BufReader, BufWriter, Write as _};
use std::path::Path;
use std::sync::Arc;

use anyhow::Context as _;
use parquet::basic::{LogicalType, Repetition, Type as PhysicalType};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;
use serde::{Deserialize, Serialize};

/// One check row of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckRecord {
    /// The check (`attitude`, `altitude`, `position`).
    pub check: String,
    /// The perturbation, described.
    pub perturbation: String,
    /// The judged signal.
    pub signal: String,
    /// The direction it had to move (`up`, `down`, `steady`): the row's bound.
    pub expected: String,
    /// The observed change (`None`: not seen).
    pub value: Option<f64>,
    /// Its unit.
    pub unit: String,
    /// Verdict.
    pub pass: bool,
    /// Why it failed.
    pub reason: Option<String>,
}

/// One experiment metric of a run, judged against the plan's bound.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricRecord {
    /// The experiment.
    pub experiment: String,
    /// The metric, e.g. `hover_error_max`.
    pub metric: String,
    /// Its value (`None`: no data, the experiment did not complete).
    pub value: Option<f64>,
    /// Its bound.
    pub bound: f64,
    /// Unit of both.
    pub unit: String,
    /// `value <= bound`.
    pub pass: bool,
}

/// A failure injected during a run, and the simulator's answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InjectionRecord {
    /// Simulated time it was sent at, s.
    pub at_s: f64,
    /// FAILURE_UNIT name.
    pub unit: String,
    /// FAILURE_TYPE name (`ok` when it ended).
    #[serde(rename = "type")]
    pub kind: String,
    /// The COMMAND_ACK result, or why none came.
    pub result: String,
}

/// One run: what it was flown with, every row and metric, and how to fly it again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Index in the plan's expansion.
    pub run: usize,
    /// The simulator's seed.
    pub seed: u64,
    /// Every parameter's value, by key.
    pub variations: BTreeMap<String, f64>,
    /// Every check row and every metric passed (with the plan's bounds), and nothing stopped the run.
    pub pass: bool,
    /// The check rows.
    pub checks: Vec<CheckRecord>,
    /// The experiment metrics.
    pub experiments: Vec<MetricRecord>,
    /// The failures injected.
    pub failures: Vec<InjectionRecord>,
    /// Run-level notes and the experiments' and checks' notes (errors that stopped a step).
    pub notes: Vec<String>,
    /// Simulated time of the whole run, s.
    pub sim_s: f64,
    /// Wall time of the whole run, s (the only value that differs between two flights of a run).
    pub wall_s: f64,
    /// The command that flies this run alone.
    pub replay: String,
}

impl RunRecord {
    /// The check rows and metrics that failed.
    pub fn failed_rows(&self) -> usize {
        self.checks.iter().filter(|c| !c.pass).count()
            + self.experiments.iter().filter(|m| !m.pass).count()
    }

    /// Whether check `name` ran and every one of its rows passed.
    pub fn check_passed(&self, name: &str) -> Option<bool> {
        let mut rows = self.checks.iter().filter(|c| c.check == name).peekable();
        rows.peek()?;
        Some(rows.all(|c| c.pass))
    }
}

/// A run in words, for the terminal: its verdict, values, every metric and the check rows that failed.
pub fn describe_run(run: &RunRecord) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "run {} (seed {}): {} — {:.0} simulated s in {:.1} s\n",
        run.run,
        run.seed,
        if run.pass { "PASS" } else { "FAIL" },
        run.sim_s,
        run.wall_s
    );
    for (key, value) in &run.variations {
        let _ = writeln!(s, "  {key} = {value}");
    }
    for m in &run.experiments {
        let value = m
            .value
            .map_or("no data".to_string(), |v| format!("{v:.3} {}", m.unit));
        let verdict = if m.pass { "pass" } else { "FAIL" };
        let _ = writeln!(
            s,
            "  {}: {value} (bound {} {}) {verdict}",
            m.metric, m.bound, m.unit
        );
    }
    for c in run.checks.iter().filter(|c| !c.pass) {
        let why = c.reason.as_deref().unwrap_or("failed");
        let _ = writeln!(
            s,
            "  check {}: {} / {}: {why}",
            c.check, c.perturbation, c.signal
        );
    }
    let passed = run.checks.iter().filter(|c| c.pass).count();
    let _ = writeln!(s, "  check rows passed: {passed} of {}", run.checks.len());
    for note in &run.notes {
        let _ = writeln!(s, "  note: {note}");
    }
    s
}

/// Writes `runs` to `path`, one JSON object a line.
pub fn write_jsonl(path: &Path, runs: &[RunRecord]) -> anyhow::Result<()> {
    let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut out = BufWriter::new(file);
    for run in runs {
        serde_json::to_writer(&mut out, run).context("serialising a run")?;
        out.write_all(b"\n")?;
    }
    out.flush()
        .with_context(|| format!("writing {}", path.display()))
}

/// Reads the runs of a `runs.jsonl`; an error names the file and the line.
pub fn read_jsonl(path: &Path) -> anyhow::Result<Vec<RunRecord>> {
    let file = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut runs = Vec::new();
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("reading {}", path.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        runs.push(
            serde_json::from_str(&line)
                .with_context(|| format!("{} line {}: not a run record", path.display(), i + 1))?,
        );
    }
    Ok(runs)
}

/// A column of `runs.parquet`.
enum Column {
    Int(Vec<i64>),
    Bool(Vec<Option<bool>>),
    Double(Vec<Option<f64>>),
    Text(Vec<String>),
}

/// Writes `runs` to `path` as Parquet, one row a run: `run`, `seed`, `pass`, `failed_rows`, `sim_s`,
/// `wall_s`, one column per parameter (its key with `-`, `.`, `[`, `]` made `_`), per metric its value and
/// `<metric>_pass`, per check `check_<name>_pass` (null where it did not run), `notes` (joined by ` | `)
/// and `replay`.
pub fn write_parquet(path: &Path, runs: &[RunRecord]) -> anyhow::Result<()> {
    let parameters: BTreeSet<&String> = runs.iter().flat_map(|r| r.variations.keys()).collect();
    let metrics: BTreeSet<&String> = runs
        .iter()
        .flat_map(|r| r.experiments.iter().map(|m| &m.metric))
        .collect();
    let checks: BTreeSet<&String> = runs
        .iter()
        .flat_map(|r| r.checks.iter().map(|c| &c.check))
        .collect();
    let mut columns: Vec<(String, Column)> = vec![
        (
            "run".into(),
            Column::Int(runs.iter().map(|r| r.run as i64).collect()),
        ),
        (
            "seed".into(),
            Column::Int(runs.iter().map(|r| r.seed as i64).collect()),
        ),
        (
            "pass".into(),
            Column::Bool(runs.iter().map(|r| Some(r.pass)).collect()),
        ),
        (
            "failed_rows".into(),
            Column::Int(runs.iter().map(|r| r.failed_rows() as i64).collect()),
        ),
        (
            "sim_s".into(),
            Column::Double(runs.iter().map(|r| Some(r.sim_s)).collect()),
        ),
        (
            "wall_s".into(),
            Column::Double(runs.iter().map(|r| Some(r.wall_s)).collect()),
        ),
    ];
    for key in parameters {
        columns.push((
            column_name(key),
            Column::Double(
                runs.iter()
                    .map(|r| r.variations.get(key).copied())
                    .collect(),
            ),
        ));
    }
    for metric in metrics {
        let find = |r: &RunRecord| r.experiments.iter().find(|m| &m.metric == metric).cloned();
        columns.push((
            metric.clone(),
            Column::Double(runs.iter().map(|r| find(r).and_then(|m| m.value)).collect()),
        ));
        columns.push((
            format!("{metric}_pass"),
            Column::Bool(runs.iter().map(|r| find(r).map(|m| m.pass)).collect()),
        ));
    }
    for check in checks {
        columns.push((
            format!("check_{check}_pass"),
            Column::Bool(runs.iter().map(|r| r.check_passed(check)).collect()),
        ));
    }
    columns.push((
        "notes".into(),
        Column::Text(runs.iter().map(|r| r.notes.join(" | ")).collect()),
    ));
    columns.push((
        "replay".into(),
        Column::Text(runs.iter().map(|r| r.replay.clone()).collect()),
    ));
    write_columns(path, &columns).with_context(|| format!("writing {}", path.display()))
}

/// A parameter key as a column name SQL can use unquoted.
pub fn column_name(key: &str) -> String {
    key.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect::<String>()
        .trim_end_matches('_')
        .to_string()
}

fn write_columns(path: &Path, columns: &[(String, Column)]) -> parquet::errors::Result<()> {
    let fields = columns
        .iter()
        .map(|(name, column)| {
            let (physical, repetition, logical) = match column {
                Column::Int(_) => (PhysicalType::INT64, Repetition::REQUIRED, None),
                Column::Bool(_) => (PhysicalType::BOOLEAN, Repetition::OPTIONAL, None),
                Column::Double(_) => (PhysicalType::DOUBLE, Repetition::OPTIONAL, None),
                Column::Text(_) => (
                    PhysicalType::BYTE_ARRAY,
                    Repetition::REQUIRED,
                    Some(LogicalType::String),
                ),
            };
            Type::primitive_type_builder(name, physical)
                .with_repetition(repetition)
                .with_logical_type(logical)
                .build()
                .map(Arc::new)
        })
        .collect::<parquet::errors::Result<Vec<_>>>()?;
    let schema = Arc::new(
        Type::group_type_builder("run")
            .with_fields(fields)
            .build()?,
    );
    let file =
        File::create(path).map_err(|e| parquet::errors::ParquetError::External(Box::new(e)))?;
    let mut writer =
        SerializedFileWriter::new(file, schema, Arc::new(WriterProperties::builder().build()))?;
    let mut group = writer.next_row_group()?;
    for (_, column) in columns {
        let mut out = group
            .next_column()?
            .expect("one column writer per schema field");
        match column {
            Column::Int(values) => {
                out.typed::<Int64Type>().write_batch(values, None, None)?;
            }
            Column::Text(values) => {
                let values: Vec<ByteArray> =
                    values.iter().map(|s| ByteArray::from(s.as_str())).collect();
                out.typed::<ByteArrayType>()
                    .write_batch(&values, None, None)?;
            }
            Column::Bool(values) => {
                let (present, levels) = levels(values);
                out.typed::<BoolType>()
                    .write_batch(&present, Some(&levels), None)?;
            }
            Column::Double(values) => {
                let (present, levels) = levels(values);
                out.typed::<DoubleType>()
                    .write_batch(&present, Some(&levels), None)?;
            }
        }
        out.close()?;
    }
    group.close()?;
    writer.close()?;
    Ok(())
}

/// The present values of an optional column and its definition levels (1 present, 0 null).
fn levels<T: Copy>(values: &[Option<T>]) -> (Vec<T>, Vec<i16>) {
    let present = values.iter().flatten().copied().collect();
    let levels = values.iter().map(|v| i16::from(v.is_some())).collect();
    (present, levels)
}

#[cfg(test)]
pub(crate) mod tests {
    use parquet::file::reader::{FileReader as _, SerializedFileReader};
    use parquet::record::Field;
    use rand::RngCore as _;

    use super::*;

    pub(crate) fn record(run: usize, hover_cm: Option<f64>) -> RunRecord {
        RunRecord {
            run,
            seed: 40 + run as u64,
            variations: BTreeMap::from([
                ("mass-percent".to_string(), run as f64 * 1.5),
                ("failures[0].at-s".to_string(), 30.0),
            ]),
            pass: hover_cm.is_some_and(|v| v <= 10.0),
            checks: vec![CheckRecord {
                check: "altitude".into(),
                perturbation: "altitude -0.30 m (held low)".into(),
                signal: "M1 front-right CCW".into(),
                expected: "up".into(),
                value: Some(0.03),
                unit: "command".into(),
                pass: true,
                reason: None,
            }],
            experiments: vec![MetricRecord {
                experiment: "hover".into(),
                metric: "hover_error_max".into(),
                value: hover_cm,
                bound: 10.0,
                unit: "cm".into(),
                pass: hover_cm.is_some_and(|v| v <= 10.0),
            }],
            failures: vec![],
            notes: if hover_cm.is_none() {
                vec!["hover: not completed".into()]
            } else {
                vec![]
            },
            sim_s: 80.25,
            wall_s: 0.5,
            replay: format!("hil-gcs sweep plan.toml --run {run} --out run-{run}"),
        }
    }

    #[test]
    fn jsonl_reads_back_what_was_written_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.jsonl");
        let mut runs = vec![record(0, Some(0.1 + 0.2)), record(1, None)];
        // Values whose shortest decimal form a fast float parser gets wrong by an ulp now and then.
        let mut rng = rand_pcg::Pcg64::new(7, 0);
        runs.extend((2..200).map(|run| {
            let value = f64::from_bits(0x3ff0_0000_0000_0000 | (rng.next_u64() >> 12));
            record(run, Some(value * 3.7))
        }));
        write_jsonl(&path, &runs).unwrap();
        let read = read_jsonl(&path).unwrap();
        assert_eq!(read.len(), runs.len());
        for (read, written) in read.iter().zip(&runs) {
            assert_eq!(read, written, "run {}", written.run);
        }
        std::fs::write(&path, "{\"run\": 1}\n").unwrap();
        let e = format!("{:#}", read_jsonl(&path).unwrap_err());
        assert!(e.contains("runs.jsonl line 1"), "{e}");
    }

    #[test]
    fn parquet_has_a_row_per_run_and_a_column_per_value() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.parquet");
        let runs = vec![record(0, Some(4.5)), record(1, None), record(2, Some(12.0))];
        write_parquet(&path, &runs).unwrap();
        let reader = SerializedFileReader::new(File::open(&path).unwrap()).unwrap();
        assert_eq!(reader.metadata().file_metadata().num_rows(), 3);
        let rows: Vec<_> = reader
            .get_row_iter(None)
            .unwrap()
            .map(|r| r.unwrap())
            .collect();
        let get = |row: usize, name: &str| {
            rows[row]
                .get_column_iter()
                .find(|(n, _)| n.as_str() == name)
                .map(|(_, f)| f.clone())
                .unwrap()
        };
        assert_eq!(get(0, "hover_error_max"), Field::Double(4.5));
        assert_eq!(get(1, "hover_error_max"), Field::Null);
        assert_eq!(get(2, "hover_error_max_pass"), Field::Bool(false));
        assert_eq!(get(2, "mass_percent"), Field::Double(3.0));
        assert_eq!(get(1, "failures_0__at_s"), Field::Double(30.0));
        assert_eq!(get(1, "check_altitude_pass"), Field::Bool(true));
        assert_eq!(get(1, "notes"), Field::Str("hover: not completed".into()));
        assert_eq!(get(2, "seed"), Field::Long(42));
    }
}
