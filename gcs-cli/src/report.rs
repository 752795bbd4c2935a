//! The verdict on paper: `summary.json`, `summary.md` (tables and the figures embedded) and the terminal table.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde::Serialize;

use crate::analysis::{ExperimentOutcome, Metric};
use crate::judge::CheckRow;

/// One check (`attitude`, `altitude`, `position`) with its table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckOutcome {
    /// Check name.
    pub name: String,
    /// Every row passed (and there was at least one).
    pub pass: bool,
    /// The table.
    pub rows: Vec<CheckRow>,
    /// Anything the reader should know (a failed take-off before the check…).
    pub notes: Vec<String>,
}

impl CheckOutcome {
    /// Builds the outcome, deriving `pass` from the rows.
    pub fn new(name: &str, rows: Vec<CheckRow>, notes: Vec<String>) -> CheckOutcome {
        CheckOutcome {
            name: name.to_string(),
            pass: !rows.is_empty() && rows.iter().all(|r| r.pass),
            rows,
            notes,
        }
    }
}

/// One entry of `summary.json`'s `experiments`: a metric plus where its figure is.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExperimentEntry {
    /// The metric (`name`, `metric`, `value`, `bound`, `unit`, `pass`, …).
    #[serde(flatten)]
    pub metric: Metric,
    /// Figure files relative to the report directory (PNG, SVG).
    pub plots: Vec<String>,
    /// The experiment's notes.
    pub notes: Vec<String>,
}

/// The MCAP recording of the run, as read back after the server stopped.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recording {
    /// File name relative to the report directory.
    pub path: String,
    /// Bytes on disk.
    pub bytes: u64,
    /// Messages read back (`None` when the file could not be read).
    pub messages: Option<u64>,
    /// Why it could not be read.
    pub error: Option<String>,
}

/// How the run was made.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct RunInfo {
    /// Airframe file used to judge the checks.
    pub airframe: String,
    /// `reference firmware` or the external firmware's address.
    pub firmware: String,
    /// Seed passed to the simulator, when the bench started it.
    pub seed: Option<u64>,
    /// Simulated seconds the run took.
    pub sim_time_s: f64,
    /// Wall-clock seconds the run took.
    pub wall_time_s: f64,
    /// Mean real-time factor.
    pub real_time_factor: f64,
    /// What drove each flight (the firmware's own modes, or PX4's OFFBOARD and stick modes).
    pub flown_with: String,
    /// Every firmware parameter the bench set, with its value before.
    pub parameters: Vec<ParameterChange>,
}

/// A firmware parameter the bench set (PARAM_SET), as the firmware echoed it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParameterChange {
    /// Parameter name, e.g. `MIS_TAKEOFF_ALT`.
    pub name: String,
    /// Value before.
    pub old: String,
    /// Value after (the firmware's echo).
    pub new: String,
    /// Why the bench set it.
    pub why: String,
}

/// The whole report, as written to `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Every check and every experiment metric passed.
    pub pass: bool,
    /// How the run was made.
    pub run: RunInfo,
    /// The checks.
    pub checks: Vec<CheckOutcome>,
    /// The experiments' metrics.
    pub experiments: Vec<ExperimentEntry>,
    /// The recording, when the bench made one.
    pub recording: Option<Recording>,
    /// Run-level notes (errors that stopped a step).
    pub notes: Vec<String>,
}

impl Summary {
    /// Assembles the summary; `figures` gives each experiment's written figure files (by experiment name).
    pub fn new(
        run: RunInfo,
        checks: Vec<CheckOutcome>,
        experiments: &[ExperimentOutcome],
        figures: &[(String, Vec<String>)],
        notes: Vec<String>,
    ) -> Summary {
        let entries: Vec<ExperimentEntry> = experiments
            .iter()
            .flat_map(|e| {
                let plots = figures
                    .iter()
                    .find(|(name, _)| *name == e.name)
                    .map(|(_, files)| files.clone())
                    .unwrap_or_default();
                e.metrics.iter().map(move |m| ExperimentEntry {
                    metric: m.clone(),
                    plots: plots.clone(),
                    notes: e.notes.clone(),
                })
            })
            .collect();
        let anything = !checks.is_empty() || !entries.is_empty();
        let pass = anything
            && notes.is_empty()
            && checks.iter().all(|c| c.pass)
            && entries.iter().all(|e| e.metric.pass)
            && experiments.iter().all(|e| e.pass());
        Summary {
            pass,
            run,
            checks,
            experiments: entries,
            recording: None,
            notes,
        }
    }

    /// Writes `summary.json` and `summary.md` into `dir`; returns their paths.
    pub fn write(&self, dir: &Path) -> anyhow::Result<[PathBuf; 2]> {
        let json = dir.join("summary.json");
        let text = serde_json::to_string_pretty(self).context("serialising summary.json")?;
        std::fs::write(&json, text + "\n")
            .with_context(|| format!("writing {}", json.display()))?;
        let md = dir.join("summary.md");
        std::fs::write(&md, self.markdown())
            .with_context(|| format!("writing {}", md.display()))?;
        Ok([json, md])
    }

    /// The Markdown report: verdict, run, one table per check, the metrics table, the figures.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# HIL bench report\n");
        let _ = writeln!(s, "**Verdict: {}**\n", verdict(self.pass));
        let r = &self.run;
        let _ = writeln!(s, "| run | |\n|---|---|");
        let _ = writeln!(s, "| airframe | `{}` |", r.airframe);
        let _ = writeln!(s, "| firmware | {} |", r.firmware);
        if let Some(seed) = r.seed {
            let _ = writeln!(s, "| seed | {seed} |");
        }
        if !r.flown_with.is_empty() {
            let _ = writeln!(s, "| flown with | {} |", r.flown_with);
        }
        let _ = writeln!(
            s,
            "| simulated time | {:.1} s |\n| wall time | {:.1} s |\n| real-time factor | {:.1} |",
            r.sim_time_s, r.wall_time_s, r.real_time_factor
        );
        if let Some(rec) = &self.recording {
            let read = match (rec.messages, &rec.error) {
                (Some(n), _) => format!("{n} messages read back"),
                (None, Some(e)) => format!("unreadable: {e}"),
                (None, None) => "not read".to_string(),
            };
            let _ = writeln!(
                s,
                "| recording | [{}]({}) ({} bytes, {read}) |",
                rec.path, rec.path, rec.bytes
            );
        }
        if !r.parameters.is_empty() {
            let _ = writeln!(s, "\n## Parameters set by the bench\n");
            let rows: Vec<[String; 4]> = r
                .parameters
                .iter()
                .map(|p| {
                    [
                        format!("`{}`", p.name),
                        p.old.clone(),
                        p.new.clone(),
                        p.why.clone(),
                    ]
                })
                .collect();
            s.push_str(&markdown_table(
                &["parameter", "before", "set to", "why"],
                &rows,
            ));
        }
        for note in &self.notes {
            let _ = writeln!(s, "\n> {note}");
        }
        if !self.checks.is_empty() {
            let _ = writeln!(s, "\n## HIL checks\n");
            let _ = writeln!(
                s,
                "The simulator holds the vehicle at hover over the mark and applies each perturbation by sim \
                 control; the change of each motor command (SERVO_OUTPUT_RAW, mean during the perturbation minus \
                 before) or of the setpoint (ATTITUDE_TARGET) is judged against the direction the airframe's \
                 geometry requires. Attitude \
                 rows judge each motor's share of the torque about the perturbed axis (its axis part; the raw \
                 change is shown beside it)."
            );
        }
        for check in &self.checks {
            let _ = writeln!(s, "\n### {} — {}\n", check.name, verdict(check.pass));
            for note in &check.notes {
                let _ = writeln!(s, "> {note}\n");
            }
            s.push_str(&markdown_table(&CHECK_HEADERS, &check_cells(&check.rows)));
        }
        if !self.experiments.is_empty() {
            let _ = writeln!(s, "\n## Flight experiments\n");
            let _ = writeln!(
                s,
                "Errors from the simulator's truth after settling, against the paper's bounds.\n"
            );
            s.push_str(&markdown_table(
                &METRIC_HEADERS,
                &metric_cells(&self.experiments),
            ));
            let mut seen = Vec::new();
            for entry in &self.experiments {
                if seen.contains(&entry.metric.name) {
                    continue;
                }
                seen.push(entry.metric.name.clone());
                let _ = writeln!(s, "\n### {}\n", entry.metric.name);
                for note in &entry.notes {
                    let _ = writeln!(s, "> {note}\n");
                }
                if let Some(png) = entry.plots.iter().find(|p| p.ends_with(".png")) {
                    let _ = writeln!(s, "![{}]({png})\n", entry.metric.name);
                }
                if let Some(svg) = entry.plots.iter().find(|p| p.ends_with(".svg")) {
                    let _ = writeln!(s, "[SVG]({svg})");
                }
            }
        }
        s
    }

    /// The plain-text tables printed at the end of a run.
    pub fn text(&self) -> String {
        let mut s = String::new();
        for check in &self.checks {
            let _ = writeln!(s, "\ncheck {}: {}", check.name, verdict(check.pass));
            for note in &check.notes {
                let _ = writeln!(s, "  note: {note}");
            }
            s.push_str(&text_table(&CHECK_HEADERS, &check_cells(&check.rows)));
        }
        if !self.experiments.is_empty() {
            let _ = writeln!(s, "\nexperiments:");
            s.push_str(&text_table(
                &METRIC_HEADERS,
                &metric_cells(&self.experiments),
            ));
        }
        for note in &self.notes {
            let _ = writeln!(s, "note: {note}");
        }
        let _ = writeln!(s, "\nverdict: {}", verdict(self.pass));
        s
    }
}

const CHECK_HEADERS: [&str; 5] = ["perturbation", "signal", "expected", "observed", "verdict"];
const METRIC_HEADERS: [&str; 5] = ["experiment", "metric", "value", "bound", "verdict"];

fn verdict(pass: bool) -> &'static str {
    if pass { "PASS" } else { "FAIL" }
}

/// The observed column: the judged change with its unit (and the raw change where an axis part is judged).
pub fn observed_text(row: &CheckRow) -> String {
    let Some(v) = row.observed else {
        return "—".to_string();
    };
    match (row.unit.as_str(), row.observed_raw) {
        ("deg", _) => format!("{v:+.2}°"),
        (_, Some(raw)) => format!("{v:+.4} (raw {raw:+.4})"),
        _ => format!("{v:+.4}"),
    }
}

fn check_cells(rows: &[CheckRow]) -> Vec<[String; 5]> {
    rows.iter()
        .map(|r| {
            let verdict = match &r.reason {
                None => "PASS".to_string(),
                Some(why) => format!("FAIL: {why}"),
            };
            [
                r.perturbation.clone(),
                r.signal.clone(),
                r.expected.arrow().to_string(),
                observed_text(r),
                verdict,
            ]
        })
        .collect()
}

fn metric_cells(entries: &[ExperimentEntry]) -> Vec<[String; 5]> {
    entries
        .iter()
        .map(|e| {
            let m = &e.metric;
            let value = if m.value.is_finite() {
                format!("{:.2} {}", m.value, m.unit)
            } else {
                "no data".to_string()
            };
            [
                m.name.clone(),
                m.metric.clone(),
                value,
                format!("≤ {} {}", m.bound, m.unit),
                verdict(m.pass).to_string(),
            ]
        })
        .collect()
}

fn markdown_table<const N: usize>(headers: &[&str; N], rows: &[[String; N]]) -> String {
    let mut s = format!("| {} |\n|{}\n", headers.join(" | "), "---|".repeat(N));
    for row in rows {
        let cells: Vec<String> = row.iter().map(|c| c.replace('|', "\\|")).collect();
        let _ = writeln!(s, "| {} |", cells.join(" | "));
    }
    s
}

/// Columns padded to their widest cell (by characters).
pub fn text_table<const N: usize>(headers: &[&str; N], rows: &[[String; N]]) -> String {
    let mut widths = headers.map(|h| h.chars().count());
    for row in rows {
        for (w, c) in widths.iter_mut().zip(row) {
            *w = (*w).max(c.chars().count());
        }
    }
    let line = |cells: Vec<&str>| {
        let mut l = String::new();
        for (i, c) in cells.iter().enumerate() {
            let pad = widths[i] - c.chars().count();
            l.push_str(c);
            if i + 1 < N {
                l.push_str(&" ".repeat(pad + 2));
            }
        }
        l.trim_end().to_string() + "\n"
    };
    let mut s = line(headers.to_vec());
    let rule: Vec<String> = widths.iter().map(|w| "-".repeat(*w)).collect();
    s.push_str(&line(rule.iter().map(String::as_str).collect()));
    for row in rows {
        s.push_str(&line(row.iter().map(String::as_str).collect()));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::{Figure, error_metrics};
    use crate::judge::Direction;

    fn row(pass: bool) -> CheckRow {
        CheckRow {
            perturbation: "pitch +10° (nose up)".to_string(),
            signal: "M1 front-right CCW".to_string(),
            expected: Direction::Down,
            observed: Some(if pass { -0.03 } else { 0.03 }),
            observed_raw: Some(-0.02),
            unit: "command (axis part)".to_string(),
            pass,
            reason: (!pass).then(|| "moved the wrong way".to_string()),
        }
    }

    fn summary(check_pass: bool) -> Summary {
        let hover = ExperimentOutcome {
            name: "hover".to_string(),
            metrics: error_metrics("hover", "hover", &[3.0, 4.0], 10.0, "cm", [10.0, 30.0]),
            figure: Figure::default(),
            notes: vec!["a note".to_string()],
        };
        Summary::new(
            RunInfo {
                airframe: "fixtures/airframes/iris-x.toml".to_string(),
                firmware: "reference firmware".to_string(),
                seed: Some(7),
                ..RunInfo::default()
            },
            vec![CheckOutcome::new(
                "attitude",
                vec![row(true), row(check_pass)],
                vec![],
            )],
            &[hover],
            &[(
                "hover".to_string(),
                vec!["hover.png".to_string(), "hover.svg".to_string()],
            )],
            vec![],
        )
    }

    #[test]
    fn json_has_the_documented_shape() {
        let v = serde_json::to_value(summary(true)).unwrap();
        assert_eq!(v["pass"], true);
        assert_eq!(v["checks"][0]["name"], "attitude");
        assert_eq!(v["checks"][0]["pass"], true);
        assert_eq!(v["checks"][0]["rows"][0]["expected"], "down");
        let e = &v["experiments"][0];
        for key in ["name", "metric", "value", "bound", "unit", "pass"] {
            assert!(!e[key].is_null(), "missing {key}: {e}");
        }
        assert_eq!(e["metric"], "hover_error_max");
        assert_eq!(e["plots"][0], "hover.png");
        assert_eq!(v["experiments"].as_array().unwrap().len(), 2);
    }

    #[test]
    fn one_failing_row_fails_the_check_and_the_run() {
        let s = summary(false);
        assert!(!s.pass);
        assert!(!s.checks[0].pass);
        assert!(s.text().contains("FAIL: moved the wrong way"));
        assert!(s.text().ends_with("verdict: FAIL\n"));
    }

    #[test]
    fn nothing_run_is_no_pass() {
        let s = Summary::new(RunInfo::default(), vec![], &[], &[], vec![]);
        assert!(!s.pass);
        let s = Summary::new(
            RunInfo::default(),
            vec![CheckOutcome::new("attitude", vec![row(true)], vec![])],
            &[],
            &[],
            vec!["firmware exited".to_string()],
        );
        assert!(!s.pass, "a run-level error fails the run");
    }

    #[test]
    fn markdown_has_tables_and_embedded_figures() {
        let md = summary(true).markdown();
        assert!(md.contains("**Verdict: PASS**"));
        assert!(md.contains("| perturbation | signal | expected | observed | verdict |"));
        assert!(md.contains(
            "| pitch +10° (nose up) | M1 front-right CCW | down | -0.0300 (raw -0.0200) | PASS |"
        ));
        assert!(md.contains("![hover](hover.png)"));
        assert!(md.contains("[SVG](hover.svg)"));
        assert!(md.contains("| hover | hover_error_max | 4.00 cm | ≤ 10 cm | PASS |"));
    }

    #[test]
    fn write_produces_both_files() {
        let dir = tempfile::tempdir().unwrap();
        let [json, md] = summary(true).write(dir.path()).unwrap();
        let parsed: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
        assert_eq!(parsed["pass"], true);
        assert!(
            std::fs::read_to_string(md)
                .unwrap()
                .starts_with("# HIL bench report")
        );
    }

    #[test]
    fn text_table_aligns_columns() {
        let t = text_table(&["a", "bb"], &[["xxx".to_string(), "y".to_string()]]);
        assert_eq!(t, "a    bb\n---  --\nxxx  y\n");
    }
}
