//! The verdict on paper: `summary.json`, `summary.md` (tables and the figures embedded) and the terminal table.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde::Serialize;

use crate::analysis::{ExperimentOutcome, Figure, Metric, SETTLING_BAND, StepResponse};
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
    /// Figure files relative to the report directory (PNG, SVG).
    pub plots: Vec<String>,
    /// The judged signals through the perturbations, written as `plots`.
    #[serde(skip)]
    pub figure: Figure,
}

impl CheckOutcome {
    /// Builds the outcome, deriving `pass` from the rows (no figure yet).
    pub fn new(name: &str, rows: Vec<CheckRow>, notes: Vec<String>) -> CheckOutcome {
        CheckOutcome {
            name: name.to_string(),
            pass: !rows.is_empty() && rows.iter().all(|r| r.pass),
            rows,
            notes,
            plots: Vec::new(),
            figure: Figure::default(),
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
    /// Version of the ground station (`hil-gcs`) that made the report.
    pub version: String,
    /// The commit it was built from (`unknown` outside a git checkout).
    pub commit: String,
    /// Its command line, as a shell would take it back.
    pub command_line: String,
    /// Gust standard deviation per axis given to the simulator, m/s, when the bench started it.
    pub gust_sigma_m_s: Option<f64>,
    /// Gains file the firmware flew, when the bench knows it (the reference firmware's).
    pub gains: Option<String>,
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

impl RunInfo {
    /// This process's version, commit and command line; the rest left for the caller.
    pub fn of_this_process() -> RunInfo {
        let args: Vec<String> = std::env::args().collect();
        RunInfo {
            version: env!("CARGO_PKG_VERSION").to_string(),
            commit: hil_server::BUILD_COMMIT.to_string(),
            command_line: hil_server::shell_words(&args),
            ..RunInfo::default()
        }
    }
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
    /// How each attitude step was answered (rise time, overshoot, settling time).
    pub step_responses: Vec<StepResponse>,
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
            step_responses: experiments
                .iter()
                .flat_map(|e| e.step_responses.iter().cloned())
                .collect(),
            recording: None,
            notes,
        }
    }

    /// The first thing that failed, in the order the run went (the experiments fly first, then the
    /// checks), else the first run-level note; `None` for a pass.
    pub fn first_failure(&self) -> Option<String> {
        if self.pass {
            return None;
        }
        let experiment = self.experiments.iter().find(|e| !e.metric.pass).map(|e| {
            let m = &e.metric;
            if m.value.is_finite() {
                format!(
                    "experiment {}: {} {:.2} {} over the bound of {} {}",
                    m.name, m.metric, m.value, m.unit, m.bound, m.unit
                )
            } else {
                let why = e.notes.first().map_or(String::new(), |n| format!(" ({n})"));
                format!("experiment {}: {} not measured{why}", m.name, m.metric)
            }
        });
        let check = || {
            self.checks.iter().find_map(|c| {
                let row = c.rows.iter().find(|r| !r.pass)?;
                Some(format!(
                    "check {}: {} / {}: {} (expected {}, observed {})",
                    c.name,
                    row.perturbation,
                    row.signal,
                    row.reason.as_deref().unwrap_or("failed"),
                    row.expected.arrow(),
                    observed_text(row)
                ))
            })
        };
        experiment
            .or_else(check)
            .or_else(|| self.notes.first().cloned())
            .or_else(|| Some("nothing was run".to_string()))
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
        if let Some(first) = self.first_failure() {
            let _ = writeln!(s, "**First failure:** {}\n", first.replace('|', "\\|"));
        }
        let r = &self.run;
        let _ = writeln!(s, "| run | |\n|---|---|");
        if !r.version.is_empty() {
            let _ = writeln!(s, "| hil-gcs | {} (commit `{}`) |", r.version, r.commit);
        }
        if !r.command_line.is_empty() {
            let _ = writeln!(
                s,
                "| command line | `{}` |",
                r.command_line.replace('|', "\\|")
            );
        }
        let _ = writeln!(s, "| airframe | `{}` |", r.airframe);
        let _ = writeln!(s, "| firmware | {} |", r.firmware);
        if let Some(gains) = &r.gains {
            let _ = writeln!(s, "| gains | `{gains}` |");
        }
        if let Some(seed) = r.seed {
            let _ = writeln!(s, "| seed | {seed} |");
        }
        if let Some(sigma) = r.gust_sigma_m_s {
            let _ = writeln!(s, "| gusts | σ {sigma} m/s per axis |");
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
            embed_figures(&mut s, &format!("check {}", check.name), &check.plots);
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
                if entry.metric.name == "attitude" && !self.step_responses.is_empty() {
                    let _ = writeln!(
                        s,
                        "Step responses (truth): rise time 10–90 % of the step, overshoot past the new \
                         setpoint, settling time until it stays within {:.0} % of the step.\n",
                        SETTLING_BAND * 100.0
                    );
                    s.push_str(&markdown_table(
                        &STEP_HEADERS,
                        &step_cells(&self.step_responses),
                    ));
                    s.push('\n');
                }
                embed_figures(&mut s, &entry.metric.name, &entry.plots);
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
        if !self.step_responses.is_empty() {
            let _ = writeln!(s, "\nattitude step responses:");
            s.push_str(&text_table(
                &STEP_HEADERS,
                &step_cells(&self.step_responses),
            ));
        }
        for note in &self.notes {
            let _ = writeln!(s, "note: {note}");
        }
        if let Some(first) = self.first_failure() {
            let _ = writeln!(s, "\nfirst failure: {first}");
        }
        let _ = writeln!(s, "\nverdict: {}", verdict(self.pass));
        s
    }
}

const CHECK_HEADERS: [&str; 5] = ["perturbation", "signal", "expected", "observed", "verdict"];
const METRIC_HEADERS: [&str; 5] = ["experiment", "metric", "value", "bound", "verdict"];
const STEP_HEADERS: [&str; 5] = ["step", "at", "rise time", "overshoot", "settling time"];

fn step_cells(steps: &[StepResponse]) -> Vec<[String; 5]> {
    let seconds =
        |v: Option<f64>, none: &str| v.map_or_else(|| none.to_string(), |v| format!("{v:.2} s"));
    steps
        .iter()
        .map(|r| {
            [
                format!("{} {:+.1}° → {:+.1}°", r.axis, r.from_deg, r.to_deg),
                format!("{:.1} s", r.at_s),
                seconds(r.rise_time_s, "not reached"),
                r.overshoot_pct
                    .map_or_else(|| "—".to_string(), |v| format!("{v:.1} %")),
                seconds(r.settling_time_s, "not settled"),
            ]
        })
        .collect()
}

/// The PNG embedded, the SVG linked.
fn embed_figures(s: &mut String, name: &str, plots: &[String]) {
    if let Some(png) = plots.iter().find(|p| p.ends_with(".png")) {
        let _ = writeln!(s, "\n![{name}]({png})\n");
    }
    if let Some(svg) = plots.iter().find(|p| p.ends_with(".svg")) {
        let _ = writeln!(s, "[SVG]({svg})");
    }
}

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
            step_responses: vec![StepResponse {
                axis: "roll".to_string(),
                from_deg: 0.0,
                to_deg: 4.0,
                at_s: 31.0,
                rise_time_s: Some(0.16),
                overshoot_pct: Some(16.3),
                settling_time_s: None,
            }],
        };
        Summary::new(
            RunInfo {
                airframe: "fixtures/airframes/iris-x.toml".to_string(),
                firmware: "reference firmware".to_string(),
                seed: Some(7),
                gust_sigma_m_s: Some(0.2),
                gains: Some("fixtures/gains/default.toml".to_string()),
                ..RunInfo::of_this_process()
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
        let first = "check attitude: pitch +10° (nose up) / M1 front-right CCW: moved the wrong way \
                     (expected down, observed +0.0300 (raw -0.0200))";
        assert_eq!(s.first_failure().as_deref(), Some(first));
        assert!(s.text().contains(&format!("first failure: {first}")));
        let md = s.markdown();
        let top = md.find("**First failure:**").expect("at the top");
        assert!(top < md.find("## HIL checks").unwrap(), "{md}");
        assert_eq!(summary(true).first_failure(), None);
    }

    #[test]
    fn the_first_failure_is_the_first_in_run_order() {
        let mut s = summary(false);
        s.experiments[0].metric.pass = false;
        s.experiments[0].metric.value = 12.5;
        assert_eq!(
            s.first_failure().as_deref(),
            Some("experiment hover: hover_error_max 12.50 cm over the bound of 10 cm"),
            "the experiments fly before the checks"
        );
        s.experiments[0].metric.value = f64::NAN;
        assert_eq!(
            s.first_failure().as_deref(),
            Some("experiment hover: hover_error_max not measured (a note)")
        );
        let stopped = Summary::new(
            RunInfo::default(),
            vec![],
            &[],
            &[],
            vec!["hil-firmware exited".to_string()],
        );
        assert_eq!(
            stopped.first_failure().as_deref(),
            Some("hil-firmware exited")
        );
    }

    #[test]
    fn the_header_says_how_the_run_was_made() {
        let md = summary(true).markdown();
        assert!(md.contains(&format!(
            "| hil-gcs | {} (commit `{}`) |",
            env!("CARGO_PKG_VERSION"),
            hil_server::BUILD_COMMIT
        )));
        assert!(md.contains("| command line | `"), "{md}");
        assert!(md.contains("| seed | 7 |"));
        assert!(md.contains("| gusts | σ 0.2 m/s per axis |"));
        assert!(md.contains("| gains | `fixtures/gains/default.toml` |"));
        let v = serde_json::to_value(summary(true)).unwrap();
        assert_eq!(v["run"]["version"], env!("CARGO_PKG_VERSION"));
        assert_eq!(v["run"]["gust_sigma_m_s"], 0.2);
    }

    #[test]
    fn step_responses_are_tabled_under_the_attitude_experiment() {
        let mut s = summary(true);
        s.experiments[0].metric.name = "attitude".to_string();
        let md = s.markdown();
        assert!(md.contains("| step | at | rise time | overshoot | settling time |"));
        assert!(
            md.contains("| roll +0.0° → +4.0° | 31.0 s | 0.16 s | 16.3 % | not settled |"),
            "{md}"
        );
        assert!(s.text().contains("attitude step responses:"));
        let v = serde_json::to_value(&s).unwrap();
        assert_eq!(v["step_responses"][0]["rise_time_s"], 0.16);
        assert!(v["step_responses"][0]["settling_time_s"].is_null());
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
        let mut s = summary(true);
        s.checks[0].plots = vec![
            "check-attitude.png".to_string(),
            "check-attitude.svg".to_string(),
        ];
        let md = s.markdown();
        assert!(md.contains("![check attitude](check-attitude.png)"), "{md}");
        assert!(md.contains("[SVG](check-attitude.svg)"));
        let v = serde_json::to_value(&s).unwrap();
        assert_eq!(v["checks"][0]["plots"][0], "check-attitude.png");
        assert!(v["checks"][0].get("figure").is_none());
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
