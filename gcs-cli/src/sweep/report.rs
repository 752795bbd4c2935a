//! The sweep's verdict: `sweep.json` ([`Report`]) and `sweep.md` — the pass rate of every check and
//! metric, p50 / p95 / max of each metric beside its bound, the worst runs with their replay commands, the
//! plan's criteria and whether they hold, the figures. A report is a function of the plan's description
//! ([`PlanInfo`]) and the runs alone, so the shards of a sweep merge into the report of the whole
//! (everything but [`Report::timing`], which says how this report's runs were flown).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde::{Deserialize, Serialize};

use super::plan::{Criteria, FailurePlan, FirmwareChoice, Parameter, Plan};
use super::record::RunRecord;
use crate::report::text_table;

/// How many of the worst runs the report lists.
pub const WORST_RUNS: usize = 5;

/// What the report needs of the plan (kept in every shard's `sweep.json`, so merging needs no plan file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanInfo {
    /// The plan file as given.
    pub path: String,
    /// Its digest (shards of one sweep have the same).
    pub digest: String,
    /// What the sweep is for.
    pub description: String,
    /// `reference` or `px4 <binary>`.
    pub firmware: String,
    /// The airframe file.
    pub airframe: String,
    /// Runs the plan expands to.
    pub runs: usize,
    /// Its seeds.
    pub seeds: Vec<u64>,
    /// The checks each run flies.
    pub checks: Vec<String>,
    /// The experiments each run flies.
    pub experiments: Vec<String>,
    /// The variations and failure times.
    pub parameters: Vec<Parameter>,
    /// The failures injected.
    pub failures: Vec<FailurePlan>,
    /// Bounds the plan sets.
    pub bounds: BTreeMap<String, f64>,
    /// When the sweep passes.
    pub criteria: Criteria,
}

impl PlanInfo {
    /// The description of `plan`.
    pub fn of(plan: &Plan) -> PlanInfo {
        PlanInfo {
            path: plan.path.display().to_string(),
            digest: plan.digest.clone(),
            description: plan.description.clone(),
            firmware: match &plan.firmware {
                FirmwareChoice::Reference => "reference".to_string(),
                FirmwareChoice::Px4(binary) => format!("px4 {}", binary.display()),
            },
            airframe: plan.airframe.display().to_string(),
            runs: plan.run_count(),
            seeds: plan.seeds.clone(),
            checks: plan
                .run_plan
                .checks
                .iter()
                .map(|c| c.name().to_string())
                .collect(),
            experiments: plan
                .run_plan
                .experiments
                .iter()
                .map(|e| e.name().to_string())
                .collect(),
            parameters: plan.parameters.clone(),
            failures: plan.failures.clone(),
            bounds: plan.bounds.clone(),
            criteria: plan.criteria,
        }
    }
}

/// Which slice of the plan a report covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardInfo {
    /// 0-based index.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

/// One criterion of the plan, evaluated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CriterionResult {
    /// What it requires.
    pub criterion: String,
    /// What was found.
    pub found: String,
    /// Whether it holds.
    pub pass: bool,
}

/// How often a failing check row failed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RowFailures {
    /// The perturbation.
    pub perturbation: String,
    /// The signal.
    pub signal: String,
    /// Runs in which it failed.
    pub failures: usize,
}

/// A check over the runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckStats {
    /// The check.
    pub check: String,
    /// Runs that flew it.
    pub runs: usize,
    /// Runs in which every row passed.
    pub passed: usize,
    /// `passed / runs`.
    pub pass_rate: f64,
    /// The rows that failed somewhere, most often first.
    pub failing_rows: Vec<RowFailures>,
}

/// An experiment metric over the runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricStats {
    /// The experiment.
    pub experiment: String,
    /// The metric.
    pub metric: String,
    /// Its unit.
    pub unit: String,
    /// Its bound.
    pub bound: f64,
    /// Runs that flew it.
    pub runs: usize,
    /// Runs with a value (the others did not complete the experiment).
    pub measured: usize,
    /// Runs within the bound.
    pub passed: usize,
    /// `passed / runs`.
    pub pass_rate: f64,
    /// Median of the measured values.
    pub p50: Option<f64>,
    /// 95th percentile of the measured values.
    pub p95: Option<f64>,
    /// Largest measured value.
    pub max: Option<f64>,
    /// The run with the largest value (or without one).
    pub worst_run: Option<usize>,
}

/// One of the worst runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorstRun {
    /// Its index.
    pub run: usize,
    /// Its seed.
    pub seed: u64,
    /// Its verdict.
    pub pass: bool,
    /// Rows and metrics that failed.
    pub failed_rows: usize,
    /// The first reasons, in words.
    pub why: String,
    /// Its parameter values.
    pub variations: BTreeMap<String, f64>,
    /// How to fly it again.
    pub replay: String,
}

/// How the report's runs were flown (differs between two sweeps of the same plan; not part of a merge's
/// equality).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Parallel jobs.
    pub jobs: usize,
    /// Wall time of the whole sweep, s.
    pub wall_s: f64,
    /// Simulated time of all runs, s.
    pub sim_s: f64,
    /// `sim_s / wall_s`: simulated seconds per wall second, all jobs together.
    pub sim_per_wall: f64,
    /// Median simulated seconds per wall second of one run.
    pub run_sim_per_wall_p50: Option<f64>,
    /// The slowest run's simulated seconds per wall second.
    pub run_sim_per_wall_min: Option<f64>,
    /// Peak resident memory of the process, MiB (Linux `VmHWM`), and per job.
    pub peak_rss_mib: Option<f64>,
}

/// `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The plan's criteria hold.
    pub pass: bool,
    /// The plan.
    pub plan: PlanInfo,
    /// The slice of the plan this report covers (`None`: all of it).
    pub shard: Option<ShardInfo>,
    /// The indices of the runs it covers.
    pub run_indices: Vec<usize>,
    /// Runs flown.
    pub runs: usize,
    /// Runs that passed everything.
    pub passed: usize,
    /// `passed / runs`.
    pub pass_rate: f64,
    /// The criteria, evaluated.
    pub criteria: Vec<CriterionResult>,
    /// Per check.
    pub checks: Vec<CheckStats>,
    /// Per metric.
    pub metrics: Vec<MetricStats>,
    /// The worst runs, worst first.
    pub worst: Vec<WorstRun>,
    /// Figure files relative to the report directory.
    pub plots: Vec<String>,
    /// How the runs were flown.
    pub timing: Option<Timing>,
}

/// The `p`-th percentile (0..=100) of sorted values, linear between neighbours.
pub fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let rank = p / 100.0 * last as f64;
    let (low, high) = (rank.floor() as usize, rank.ceil() as usize);
    Some(sorted[low] + (sorted[high] - sorted[low]) * (rank - low as f64))
}

fn rate(passed: usize, runs: usize) -> f64 {
    if runs == 0 {
        0.0
    } else {
        passed as f64 / runs as f64
    }
}

impl Report {
    /// The report of `runs` (any order; sorted by index here) of the plan `plan`.
    pub fn of(
        plan: PlanInfo,
        shard: Option<ShardInfo>,
        runs: &[RunRecord],
        timing: Option<Timing>,
    ) -> Report {
        let mut runs: Vec<&RunRecord> = runs.iter().collect();
        runs.sort_by_key(|r| r.run);
        let passed = runs.iter().filter(|r| r.pass).count();
        let checks = plan
            .checks
            .iter()
            .map(|check| check_stats(check, &runs))
            .collect();
        let metrics = metric_names(&runs)
            .into_iter()
            .map(|(experiment, metric)| metric_stats(&experiment, &metric, &runs))
            .collect::<Vec<_>>();
        let criteria = evaluate(&plan.criteria, passed, runs.len(), &metrics, &runs);
        let mut worst: Vec<&&RunRecord> = runs.iter().collect();
        worst.sort_by(|a, b| {
            (a.pass, std::cmp::Reverse(a.failed_rows()))
                .cmp(&(b.pass, std::cmp::Reverse(b.failed_rows())))
                .then(worst_ratio(b).total_cmp(&worst_ratio(a)))
                .then(a.run.cmp(&b.run))
        });
        let worst = worst
            .into_iter()
            .take(WORST_RUNS)
            .map(|r| WorstRun {
                run: r.run,
                seed: r.seed,
                pass: r.pass,
                failed_rows: r.failed_rows(),
                why: why(r),
                variations: r.variations.clone(),
                replay: r.replay.clone(),
            })
            .collect();
        Report {
            pass: !runs.is_empty() && criteria.iter().all(|c| c.pass),
            plan,
            shard,
            run_indices: runs.iter().map(|r| r.run).collect(),
            runs: runs.len(),
            passed,
            pass_rate: rate(passed, runs.len()),
            criteria,
            checks,
            metrics,
            worst,
            plots: Vec::new(),
            timing,
        }
    }

    /// Writes `sweep.json` and `sweep.md` into `dir`.
    pub fn write(&self, dir: &Path) -> anyhow::Result<[PathBuf; 2]> {
        let json = dir.join("sweep.json");
        let text = serde_json::to_string_pretty(self).context("serialising sweep.json")?;
        std::fs::write(&json, text + "\n")
            .with_context(|| format!("writing {}", json.display()))?;
        let md = dir.join("sweep.md");
        std::fs::write(&md, self.markdown())
            .with_context(|| format!("writing {}", md.display()))?;
        Ok([json, md])
    }

    /// Reads a `sweep.json`.
    pub fn read(path: &Path) -> anyhow::Result<Report> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{}: not a sweep report", path.display()))
    }

    /// The verdict line and the tables printed at the end of a sweep.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "\nsweep: {} of {} runs passed ({:.1} %)",
            self.passed,
            self.runs,
            100.0 * self.pass_rate
        );
        if !self.metrics.is_empty() {
            s.push_str(&text_table(&METRIC_HEADERS, &self.metric_cells()));
        }
        for w in self.worst.iter().filter(|w| !w.pass) {
            let _ = writeln!(
                s,
                "worst: run {} (seed {}): {}\n  replay: {}",
                w.run, w.seed, w.why, w.replay
            );
        }
        for c in &self.criteria {
            let _ = writeln!(
                s,
                "criterion {}: {} — {}",
                c.criterion,
                c.found,
                if c.pass { "holds" } else { "FAILS" }
            );
        }
        let _ = writeln!(
            s,
            "sweep verdict: {}",
            if self.pass { "PASS" } else { "FAIL" }
        );
        s
    }

    fn metric_cells(&self) -> Vec<[String; 8]> {
        let number =
            |v: Option<f64>, unit: &str| v.map_or("—".to_string(), |v| format!("{v:.2} {unit}"));
        self.metrics
            .iter()
            .map(|m| {
                [
                    m.experiment.clone(),
                    m.metric.clone(),
                    format!("≤ {} {}", m.bound, m.unit),
                    format!("{}/{} ({:.0} %)", m.passed, m.runs, 100.0 * m.pass_rate),
                    number(m.p50, &m.unit),
                    number(m.p95, &m.unit),
                    number(m.max, &m.unit),
                    match (m.worst_run, m.runs - m.measured) {
                        (worst, 0) => worst.map_or("—".into(), |r| format!("run {r}")),
                        (worst, missing) => {
                            format!(
                                "{}, {missing} without data",
                                worst.map_or("—".into(), |r| format!("run {r}"))
                            )
                        }
                    },
                ]
            })
            .collect()
    }

    /// `sweep.md`.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let p = &self.plan;
        let _ = writeln!(s, "# Sweep report\n");
        let _ = writeln!(
            s,
            "**Verdict: {}** — {} of {} runs passed ({:.1} %)\n",
            if self.pass { "PASS" } else { "FAIL" },
            self.passed,
            self.runs,
            100.0 * self.pass_rate
        );
        if !p.description.is_empty() {
            let _ = writeln!(s, "{}\n", p.description);
        }
        let _ = writeln!(s, "| plan | |\n|---|---|");
        let _ = writeln!(s, "| file | `{}` (digest `{}`) |", p.path, p.digest);
        let _ = writeln!(s, "| firmware | {} |", p.firmware);
        let _ = writeln!(s, "| airframe | `{}` |", p.airframe);
        let _ = writeln!(s, "| runs | {} of the plan's {} |", self.runs, p.runs);
        let _ = writeln!(s, "| seeds | {} |", describe_seeds(&p.seeds));
        let _ = writeln!(s, "| checks | {} |", list_or_none(&p.checks));
        let _ = writeln!(s, "| experiments | {} |", list_or_none(&p.experiments));
        if let Some(shard) = self.shard {
            let _ = writeln!(
                s,
                "| shard | {}/{} (the runs whose index mod {} is {}; `--shard` is 0-based) |",
                shard.index, shard.count, shard.count, shard.index
            );
        }
        if !p.parameters.is_empty() {
            let _ = writeln!(
                s,
                "\n## Variations\n\n| key | what | values |\n|---|---|---|"
            );
            for parameter in &p.parameters {
                let _ = writeln!(
                    s,
                    "| `{}` | {} | {} |",
                    parameter.key, parameter.what, parameter.values
                );
            }
        }
        for f in &p.failures {
            let duration = f
                .duration_s
                .map_or("to the end".to_string(), |d| format!("for {d} s"));
            let _ = writeln!(
                s,
                "\nFailure injected: {} {} (instance {}) at `{}`, {duration}.",
                f.unit, f.kind, f.instance, f.at_key
            );
        }
        let _ = writeln!(s, "\n## Criteria\n\n| criterion | found | |\n|---|---|---|");
        for c in &self.criteria {
            let _ = writeln!(
                s,
                "| {} | {} | {} |",
                c.criterion,
                c.found,
                if c.pass { "holds" } else { "**fails**" }
            );
        }
        if !self.checks.is_empty() {
            let _ = writeln!(
                s,
                "\n## Checks\n\n| check | passed | pass rate | rows failing most |\n|---|---|---|---|"
            );
            for c in &self.checks {
                let rows: Vec<String> = c
                    .failing_rows
                    .iter()
                    .take(3)
                    .map(|r| format!("{} / {} ({}×)", r.perturbation, r.signal, r.failures))
                    .collect();
                let _ = writeln!(
                    s,
                    "| {} | {}/{} | {:.1} % | {} |",
                    c.check,
                    c.passed,
                    c.runs,
                    100.0 * c.pass_rate,
                    if rows.is_empty() {
                        "—".into()
                    } else {
                        rows.join("; ")
                    }
                );
            }
        }
        if !self.metrics.is_empty() {
            let _ = writeln!(s, "\n## Experiment metrics\n");
            let _ = writeln!(
                s,
                "| {} |\n|{}",
                METRIC_HEADERS.join(" | "),
                "---|".repeat(METRIC_HEADERS.len())
            );
            for row in self.metric_cells() {
                let _ = writeln!(s, "| {} |", row.join(" | "));
            }
        }
        if !self.worst.is_empty() {
            let _ = writeln!(
                s,
                "\n## Worst runs\n\n| run | seed | verdict | why | values | replay |\n|---|---|---|---|---|---|"
            );
            for w in &self.worst {
                let values: Vec<String> = w
                    .variations
                    .iter()
                    .map(|(k, v)| format!("{k} {}", short(*v)))
                    .collect();
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | `{}` |",
                    w.run,
                    w.seed,
                    if w.pass { "pass" } else { "FAIL" },
                    w.why.replace('|', "\\|"),
                    if values.is_empty() {
                        "—".into()
                    } else {
                        values.join(", ")
                    },
                    w.replay
                );
            }
        }
        if !self.plots.is_empty() {
            let _ = writeln!(s, "\n## Figures\n");
            for png in self.plots.iter().filter(|p| p.ends_with(".png")) {
                let svg = png.trim_end_matches(".png").to_string() + ".svg";
                let _ = writeln!(s, "![{png}]({png})\n[SVG]({svg})\n");
            }
        }
        if let Some(t) = &self.timing {
            let _ = writeln!(s, "\n## Timing\n");
            let _ = writeln!(
                s,
                "{} jobs, {:.1} s wall, {:.0} simulated s: {:.0} simulated s per wall s over all jobs",
                t.jobs, t.wall_s, t.sim_s, t.sim_per_wall
            );
            if let (Some(p50), Some(min)) = (t.run_sim_per_wall_p50, t.run_sim_per_wall_min) {
                let _ = writeln!(
                    s,
                    "(one run: median {p50:.0}, slowest {min:.0} simulated s per wall s)"
                );
            }
            if let Some(rss) = t.peak_rss_mib {
                let _ = writeln!(
                    s,
                    "; peak resident memory {rss:.0} MiB ({:.0} MiB per job).",
                    rss / t.jobs.max(1) as f64
                );
            }
        }
        s
    }
}

const METRIC_HEADERS: [&str; 8] = [
    "experiment",
    "metric",
    "bound",
    "passed",
    "p50",
    "p95",
    "max",
    "worst",
];

fn list_or_none(names: &[String]) -> String {
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

fn short(v: f64) -> String {
    let text = format!("{v:.3}");
    text.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn describe_seeds(seeds: &[u64]) -> String {
    let contiguous = seeds.windows(2).all(|w| w[1] == w[0] + 1);
    match (seeds.first(), seeds.last()) {
        (Some(first), Some(last)) if contiguous && seeds.len() > 2 => {
            format!("{first}..={last} ({})", seeds.len())
        }
        _ => seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
    }
}

fn check_stats(check: &str, runs: &[&RunRecord]) -> CheckStats {
    let flown: Vec<&&RunRecord> = runs
        .iter()
        .filter(|r| r.check_passed(check).is_some())
        .collect();
    let passed = flown
        .iter()
        .filter(|r| r.check_passed(check) == Some(true))
        .count();
    let mut failing: BTreeMap<(String, String), usize> = BTreeMap::new();
    for run in &flown {
        for row in run.checks.iter().filter(|c| c.check == check && !c.pass) {
            *failing
                .entry((row.perturbation.clone(), row.signal.clone()))
                .or_default() += 1;
        }
    }
    let mut failing_rows: Vec<RowFailures> = failing
        .into_iter()
        .map(|((perturbation, signal), failures)| RowFailures {
            perturbation,
            signal,
            failures,
        })
        .collect();
    failing_rows.sort_by_key(|r| std::cmp::Reverse(r.failures));
    CheckStats {
        check: check.to_string(),
        runs: flown.len(),
        passed,
        pass_rate: rate(passed, flown.len()),
        failing_rows,
    }
}

/// Every (experiment, metric) of the runs, in the order of the first run that has it.
fn metric_names(runs: &[&RunRecord]) -> Vec<(String, String)> {
    let mut names = Vec::new();
    for run in runs {
        for m in &run.experiments {
            let name = (m.experiment.clone(), m.metric.clone());
            if !names.contains(&name) {
                names.push(name);
            }
        }
    }
    names
}

fn metric_stats(experiment: &str, metric: &str, runs: &[&RunRecord]) -> MetricStats {
    let rows: Vec<(usize, &super::record::MetricRecord)> = runs
        .iter()
        .filter_map(|r| {
            r.experiments
                .iter()
                .find(|m| m.metric == metric)
                .map(|m| (r.run, m))
        })
        .collect();
    let mut values: Vec<f64> = rows.iter().filter_map(|(_, m)| m.value).collect();
    values.sort_by(f64::total_cmp);
    let passed = rows.iter().filter(|(_, m)| m.pass).count();
    let worst_run = rows
        .iter()
        .max_by(|a, b| {
            let value = |m: &super::record::MetricRecord| m.value.unwrap_or(f64::INFINITY);
            value(a.1).total_cmp(&value(b.1)).then(b.0.cmp(&a.0))
        })
        .map(|(run, _)| *run);
    let (unit, bound) = rows.first().map_or((String::new(), f64::NAN), |(_, m)| {
        (m.unit.clone(), m.bound)
    });
    MetricStats {
        experiment: experiment.to_string(),
        metric: metric.to_string(),
        unit,
        bound,
        runs: rows.len(),
        measured: values.len(),
        passed,
        pass_rate: rate(passed, rows.len()),
        p50: percentile(&values, 50.0),
        p95: percentile(&values, 95.0),
        max: values.last().copied(),
        worst_run,
    }
}

fn evaluate(
    criteria: &Criteria,
    passed: usize,
    runs: usize,
    metrics: &[MetricStats],
    records: &[&RunRecord],
) -> Vec<CriterionResult> {
    let mut results = Vec::new();
    if let Some(required) = criteria.pass_rate {
        let found = rate(passed, runs);
        results.push(CriterionResult {
            criterion: format!("at least {:.1} % of the runs pass", 100.0 * required),
            found: format!("{:.1} % ({passed} of {runs})", 100.0 * found),
            pass: runs > 0 && found >= required,
        });
    }
    if let Some(p) = criteria.metric_percentile {
        for m in metrics {
            // A run without a value (the experiment did not complete) counts as an infinite error.
            let mut values: Vec<f64> = records
                .iter()
                .filter_map(|r| r.experiments.iter().find(|x| x.metric == m.metric))
                .map(|x| x.value.unwrap_or(f64::INFINITY))
                .collect();
            values.sort_by(f64::total_cmp);
            let value = percentile(&values, p);
            results.push(CriterionResult {
                criterion: format!("p{p} of {} within {} {}", m.metric, m.bound, m.unit),
                found: value.map_or("no runs".into(), |v| {
                    if v.is_finite() {
                        format!("{v:.2} {}", m.unit)
                    } else {
                        "no data".into()
                    }
                }),
                pass: value.is_some_and(|v| v <= m.bound),
            });
        }
    }
    results
}

/// The largest value / bound over a run's metrics (∞ without a value): how far off its worst metric is.
fn worst_ratio(run: &RunRecord) -> f64 {
    run.experiments
        .iter()
        .map(|m| m.value.map_or(f64::INFINITY, |v| v / m.bound))
        .fold(f64::NEG_INFINITY, f64::max)
}

/// The first few reasons a run failed: its failing metrics and rows, then its notes (or, when it passed,
/// its metric closest to its bound).
fn why(run: &RunRecord) -> String {
    let mut reasons: Vec<String> = Vec::new();
    reasons.extend(
        run.experiments
            .iter()
            .filter(|m| !m.pass)
            .map(|m| match m.value {
                Some(v) => format!("{} {v:.2} {} > {} {}", m.metric, m.unit, m.bound, m.unit),
                None => format!("{} without data", m.metric),
            }),
    );
    reasons.extend(run.checks.iter().filter(|c| !c.pass).map(|c| {
        format!(
            "check {}: {} / {}: {}",
            c.check,
            c.perturbation,
            c.signal,
            c.reason.as_deref().unwrap_or("failed")
        )
    }));
    if !run.pass {
        // What stopped a step, after the rows it failed.
        reasons.extend(run.notes.iter().cloned());
    }
    if reasons.is_empty() {
        return match run.experiments.iter().max_by(|a, b| {
            let ratio =
                |m: &super::record::MetricRecord| m.value.map_or(f64::INFINITY, |v| v / m.bound);
            ratio(a).total_cmp(&ratio(b))
        }) {
            Some(m) => format!(
                "passed; closest to its bound: {} {:.2} of {} {}",
                m.metric,
                m.value.unwrap_or(f64::NAN),
                m.bound,
                m.unit
            ),
            None => "passed".into(),
        };
    }
    let more = reasons.len().saturating_sub(3);
    let mut text = reasons.into_iter().take(3).collect::<Vec<_>>().join("; ");
    if more > 0 {
        let _ = write!(text, "; and {more} more");
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::record::tests::record;

    fn info(criteria: Criteria) -> PlanInfo {
        PlanInfo {
            path: "plan.toml".into(),
            digest: "0".into(),
            description: String::new(),
            firmware: "reference".into(),
            airframe: "iris-x.toml".into(),
            runs: 4,
            seeds: vec![0, 1, 2, 3],
            checks: vec!["altitude".into()],
            experiments: vec!["hover".into()],
            parameters: vec![],
            failures: vec![],
            bounds: BTreeMap::new(),
            criteria,
        }
    }

    #[test]
    fn percentiles_interpolate_between_neighbours() {
        assert_eq!(percentile(&[], 50.0), None);
        assert_eq!(percentile(&[3.0], 95.0), Some(3.0));
        assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0, 5.0], 50.0), Some(3.0));
        assert_eq!(percentile(&[0.0, 10.0], 95.0), Some(9.5));
    }

    #[test]
    fn the_report_counts_what_the_runs_say() {
        let runs = vec![
            record(2, Some(12.0)),
            record(0, Some(4.0)),
            record(1, None),
            record(3, Some(6.0)),
        ];
        let criteria = Criteria {
            pass_rate: Some(0.5),
            metric_percentile: Some(50.0),
        };
        let report = Report::of(info(criteria), None, &runs, None);
        assert_eq!(report.run_indices, [0, 1, 2, 3]);
        assert_eq!((report.runs, report.passed), (4, 2));
        let hover = &report.metrics[0];
        assert_eq!((hover.runs, hover.measured, hover.passed), (4, 3, 2));
        assert_eq!(
            (hover.p50, hover.max, hover.worst_run),
            (Some(6.0), Some(12.0), Some(1))
        );
        assert_eq!(report.checks[0].pass_rate, 1.0);
        assert_eq!(report.worst[0].run, 1, "no data is worse than too much");
        assert_eq!(report.worst[1].run, 2);
        assert!(
            report.worst[0].why.contains("hover: not completed"),
            "{}",
            report.worst[0].why
        );
        // 50 % pass, as required; the median of 4, 6, 12, ∞ is 9 cm, within 10.
        assert!(report.pass, "{:?}", report.criteria);
        let strict = Report::of(
            info(Criteria {
                pass_rate: Some(0.75),
                metric_percentile: None,
            }),
            None,
            &runs,
            None,
        );
        assert!(!strict.pass);
        let p95 = Report::of(
            info(Criteria {
                pass_rate: None,
                metric_percentile: Some(95.0),
            }),
            None,
            &runs,
            None,
        );
        assert!(
            !p95.pass && p95.criteria[0].found == "no data",
            "{:?}",
            p95.criteria
        );
        let md = report.markdown();
        assert!(
            md.contains("**Verdict: PASS** — 2 of 4 runs passed (50.0 %)"),
            "{md}"
        );
        assert!(
            md.contains("`hil-gcs sweep plan.toml --run 1 --out run-1`"),
            "{md}"
        );
    }
}
