//! Monte Carlo sweeps, `hil-gcs sweep`: a plan of seeds and variations of the airframe and the world, every
//! run flown in process (or against PX4 SITL, one instance per job) on `--jobs` threads, and the results a
//! user can work with — `runs.jsonl`, `runs.parquet`, `sweep.json`, `sweep.md` and the figures.
//!
//! Layout:
//! - [`plan`]: the plan file, checked key by key, and its expansion into runs.
//! - [`runner`]: one run — the varied airframe and world, the flight, the failures injected, the verdict.
//! - [`record`]: a run's record, `runs.jsonl` and `runs.parquet`.
//! - [`report`]: pass rates, percentiles, the worst runs, the criteria: `sweep.json` and `sweep.md`.
//! - [`plot`]: each metric's distribution and its dependence on each varied parameter.
//! - here: the job pool and its progress, shards ([`Shard`]: `--shard I/N`, Slurm's and Kubernetes' array
//!   indices), replaying one run, and merging shards into the report of the whole plan.
//!
//! A run depends on the plan and its index only (its seed, its list positions and its distributions' draws
//! all follow from the index), so which job or which shard flies it changes nothing: the in-process runs
//! are the same bit for bit, and the merged shards' report is the unsharded sweep's.

pub mod plan;
pub mod plot;
pub mod record;
pub mod report;
pub mod runner;

pub use record::describe_run;

use std::fmt;
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use indicatif::{ProgressBar, ProgressStyle};

use self::plan::{FirmwareChoice, Plan, RunSpec};
use self::record::RunRecord;
use self::report::{PlanInfo, Report, ShardInfo, Timing};
use self::runner::Px4Slot;
use crate::px4::{self, Px4Build};

/// Stack of each job's thread: a run's runtime and its futures live on it.
const JOB_STACK_BYTES: usize = 8 << 20;
/// Subdirectory of the output directory that holds the figures.
pub const PLOTS_DIR: &str = "plots";

/// Slice `index` of `count` of a plan: the runs whose index mod `count` is `index` (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// 0-based, below `count`.
    pub index: usize,
    /// How many slices the plan is cut into (≥ 1).
    pub count: usize,
}

impl Shard {
    /// Whether run `run` belongs to this slice.
    pub fn holds(self, run: usize) -> bool {
        run % self.count == self.index
    }

    fn checked(index: usize, count: usize, from: &str) -> anyhow::Result<Shard> {
        if count == 0 {
            bail!("{from}: a plan is cut into at least 1 shard, got 0");
        }
        if index >= count {
            bail!("{from}: shard {index} of {count}: the index is 0-based, below {count}");
        }
        Ok(Shard { index, count })
    }

    /// The shard a job of an array runs: `flag` (`--shard I/N`) when given; else with `shards`
    /// (`--shards N`) the index from the array engine; else Slurm's `SLURM_ARRAY_TASK_ID` (less
    /// `SLURM_ARRAY_TASK_MIN`) of `SLURM_ARRAY_TASK_COUNT` when set; else none (the whole plan). The index
    /// comes from `SLURM_ARRAY_TASK_ID` or Kubernetes' `JOB_COMPLETION_INDEX` (an Indexed Job does not say
    /// its completion count: give it as `--shards`). `env` reads a variable.
    pub fn resolve(
        flag: Option<Shard>,
        shards: Option<usize>,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> anyhow::Result<Option<Shard>> {
        let number = |name: &str| -> anyhow::Result<Option<usize>> {
            env(name)
                .map(|v| {
                    v.trim()
                        .parse::<usize>()
                        .with_context(|| format!("{name}: `{v}` is not a whole number ≥ 0"))
                })
                .transpose()
        };
        let slurm_index = || -> anyhow::Result<Option<usize>> {
            let Some(id) = number(SLURM_TASK_ID)? else {
                return Ok(None);
            };
            let min = number(SLURM_TASK_MIN)?.unwrap_or(0);
            id.checked_sub(min)
                .map(Some)
                .with_context(|| format!("{SLURM_TASK_ID} {id} is below {SLURM_TASK_MIN} {min}"))
        };
        match (flag, shards) {
            (Some(_), Some(_)) => bail!("--shard I/N and --shards N: give one"),
            (Some(shard), None) => Ok(Some(shard)),
            (None, Some(count)) => {
                let (index, from) = match (slurm_index()?, number(JOB_COMPLETION_INDEX)?) {
                    (Some(index), _) => (index, SLURM_TASK_ID),
                    (None, Some(index)) => (index, JOB_COMPLETION_INDEX),
                    (None, None) => bail!(
                        "--shards {count}: the shard's index comes from {SLURM_TASK_ID} or \
                         {JOB_COMPLETION_INDEX}, and neither is set (give --shard I/N)"
                    ),
                };
                Shard::checked(index, count, &format!("--shards {count} with {from}")).map(Some)
            }
            (None, None) => match (slurm_index()?, number(SLURM_TASK_COUNT)?) {
                (None, _) => Ok(None),
                (Some(index), Some(count)) => Shard::checked(
                    index,
                    count,
                    &format!("{SLURM_TASK_ID} of {SLURM_TASK_COUNT}"),
                )
                .map(Some),
                (Some(_), None) => bail!(
                    "{SLURM_TASK_ID} is set without {SLURM_TASK_COUNT}: give --shards N or --shard I/N"
                ),
            },
        }
    }
}

/// Slurm's index of the array task.
pub const SLURM_TASK_ID: &str = "SLURM_ARRAY_TASK_ID";
/// Slurm's lowest index of the array.
pub const SLURM_TASK_MIN: &str = "SLURM_ARRAY_TASK_MIN";
/// Slurm's number of tasks in the array.
pub const SLURM_TASK_COUNT: &str = "SLURM_ARRAY_TASK_COUNT";
/// Kubernetes' index of an Indexed Job's pod.
pub const JOB_COMPLETION_INDEX: &str = "JOB_COMPLETION_INDEX";

impl FromStr for Shard {
    type Err = anyhow::Error;

    fn from_str(text: &str) -> anyhow::Result<Shard> {
        let parse = |part: &str| part.trim().parse::<usize>().ok();
        match text.split_once('/').map(|(i, n)| (parse(i), parse(n))) {
            Some((Some(index), Some(count))) => Shard::checked(index, count, &format!("`{text}`")),
            _ => bail!("`{text}`: a shard is I/N, the 0-based index I of N shards (e.g. 0/4)"),
        }
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What `hil-gcs sweep PLAN` is asked.
#[derive(Debug, Clone)]
pub struct SweepOptions {
    /// The plan file.
    pub plan: PathBuf,
    /// The output directory.
    pub out: PathBuf,
    /// Parallel jobs; `None`: every core.
    pub jobs: Option<usize>,
    /// The slice of the plan to fly; `None`: all of it.
    pub shard: Option<Shard>,
}

/// Flies `options.plan` (its shard) on the jobs and writes the results into `options.out`; returns the
/// report (its `pass`: the plan's criteria hold). Stops between runs once `cancel` is set.
pub fn sweep(options: &SweepOptions, cancel: &AtomicBool) -> anyhow::Result<Report> {
    let plan = Plan::load(&options.plan)?;
    let total = plan.run_count();
    if let Some(shard) = options.shard
        && shard.count > total
    {
        bail!(
            "--shard {shard}: the plan {} has {total} runs, fewer than {} shards",
            options.plan.display(),
            shard.count
        );
    }
    let specs: Vec<RunSpec> = plan
        .runs()
        .filter(|r| options.shard.is_none_or(|s| s.holds(r.index)))
        .collect();
    let jobs = match options.jobs {
        Some(0) => bail!("--jobs: at least 1"),
        Some(jobs) => jobs,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    }
    .min(specs.len())
    .max(1);
    std::fs::create_dir_all(&options.out)
        .with_context(|| format!("creating {}", options.out.display()))?;
    let slots = px4_slots(&plan, jobs, &options.out)?;
    let shard_text = options
        .shard
        .map_or(String::new(), |s| format!(", shard {s}"));
    eprintln!(
        "sweep {}: {} of the plan's {total} runs{shard_text} on {jobs} job{}",
        options.plan.display(),
        specs.len(),
        if jobs == 1 { "" } else { "s" },
    );
    let wall = Instant::now();
    let runs = fly_all(&plan, &specs, &slots, cancel);
    let wall_s = wall.elapsed().as_secs_f64();
    if cancel.load(Ordering::Relaxed) {
        bail!("stopped after {} of {} runs", runs.len(), specs.len());
    }
    let timing = timing(&runs, jobs, wall_s);
    let shard = options.shard.map(|s| ShardInfo {
        index: s.index,
        count: s.count,
    });
    write_results(&options.out, PlanInfo::of(&plan), shard, runs, Some(timing))
}

/// Flies run `index` of the plan alone (the replay command), the experiments' figures and the bench's
/// `summary.md` / `summary.json` into `out` beside `runs.jsonl` (its one record); returns the record.
pub fn replay_run(plan_path: &Path, index: usize, out: &Path) -> anyhow::Result<RunRecord> {
    let plan = Plan::load(plan_path)?;
    let total = plan.run_count();
    if index >= total {
        bail!(
            "--run {index}: the plan {} has runs 0..{total}",
            plan_path.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let slot = px4_slots(&plan, 1, out)?.pop().flatten();
    let flown = runner::fly(&plan, &plan.run(index), slot.as_ref(), Some(out));
    flown.summary.write(out)?;
    record::write_jsonl(&out.join("runs.jsonl"), std::slice::from_ref(&flown.record))?;
    Ok(flown.record)
}

/// A PX4 instance for each job when the plan flies PX4 (the first free instances), else none.
fn px4_slots(plan: &Plan, jobs: usize, out: &Path) -> anyhow::Result<Vec<Option<Px4Slot>>> {
    let FirmwareChoice::Px4(binary) = &plan.firmware else {
        return Ok((0..jobs).map(|_| None).collect());
    };
    let build = Px4Build::at(binary).context("`px4`")?;
    // PX4 runs in its working directory: a relative one would not find itself from there.
    let out = std::path::absolute(out).with_context(|| format!("the path of {}", out.display()))?;
    let mut slots = Vec::new();
    let mut from = 0;
    for _ in 0..jobs {
        let ports = px4::free_px4_instance(from)
            .with_context(|| format!("a PX4 instance for each of {jobs} jobs"))?;
        from = ports.instance + 1;
        slots.push(Some(Px4Slot {
            build: build.clone(),
            ports,
            workdir: out.join(format!("px4-{}", ports.instance)),
        }));
    }
    Ok(slots)
}

/// Flies `specs` on one thread per slot, each taking the next run as it finishes one; returns the records
/// in run order.
fn fly_all(
    plan: &Plan,
    specs: &[RunSpec],
    slots: &[Option<Px4Slot>],
    cancel: &AtomicBool,
) -> Vec<RunRecord> {
    let next = AtomicUsize::new(0);
    let mut progress = Progress::new(specs.len());
    let (done, finished) = mpsc::channel::<RunRecord>();
    let mut runs = std::thread::scope(|scope| {
        for (job, slot) in slots.iter().enumerate() {
            let (next, done) = (&next, done.clone());
            let spawned = std::thread::Builder::new()
                .name(format!("sweep-job-{job}"))
                .stack_size(JOB_STACK_BYTES)
                .spawn_scoped(scope, move || {
                    while !cancel.load(Ordering::Relaxed) {
                        let Some(spec) = specs.get(next.fetch_add(1, Ordering::Relaxed)) else {
                            break;
                        };
                        let flown = runner::fly(plan, spec, slot.as_ref(), None);
                        if done.send(flown.record).is_err() {
                            break;
                        }
                    }
                });
            if let Err(e) = spawned {
                tracing::warn!("starting sweep job {job}: {e}");
            }
        }
        drop(done);
        let mut runs = Vec::with_capacity(specs.len());
        for record in finished {
            progress.finished(&record);
            runs.push(record);
        }
        runs
    });
    progress.end();
    runs.sort_by_key(|r| r.run);
    runs
}

/// Writes `runs.jsonl`, `runs.parquet`, the figures and `sweep.json` / `sweep.md` of `runs` into `out`;
/// returns the report.
fn write_results(
    out: &Path,
    plan: PlanInfo,
    shard: Option<ShardInfo>,
    runs: Vec<RunRecord>,
    timing: Option<Timing>,
) -> anyhow::Result<Report> {
    record::write_jsonl(&out.join("runs.jsonl"), &runs)?;
    record::write_parquet(&out.join("runs.parquet"), &runs)?;
    let varied: Vec<String> = plan
        .parameters
        .iter()
        .filter(|p| p.values.varies())
        .map(|p| p.key.clone())
        .collect();
    let mut report = Report::of(plan, shard, &runs, timing);
    let plots = out.join(PLOTS_DIR);
    std::fs::create_dir_all(&plots).with_context(|| format!("creating {}", plots.display()))?;
    for file in plot::write_figures(&plots, &report.metrics, &runs, &varied)? {
        let name = file.file_name().map(|n| n.to_string_lossy().into_owned());
        report
            .plots
            .extend(name.map(|n| format!("{PLOTS_DIR}/{n}")));
    }
    report.write(out)?;
    Ok(report)
}

/// Throughput of the sweep: all runs' simulated time over its wall time, each run's own rate, the peak
/// memory.
fn timing(runs: &[RunRecord], jobs: usize, wall_s: f64) -> Timing {
    let sim_s: f64 = runs.iter().map(|r| r.sim_s).sum();
    let mut rates: Vec<f64> = runs
        .iter()
        .filter(|r| r.wall_s > 0.0)
        .map(|r| r.sim_s / r.wall_s)
        .collect();
    rates.sort_by(f64::total_cmp);
    Timing {
        jobs,
        wall_s,
        sim_s,
        sim_per_wall: if wall_s > 0.0 { sim_s / wall_s } else { 0.0 },
        run_sim_per_wall_p50: report::percentile(&rates, 50.0),
        run_sim_per_wall_min: rates.first().copied(),
        peak_rss_mib: peak_rss_mib(),
    }
}

/// The process's peak resident memory (`VmHWM` of `/proc/self/status`), MiB; `None` off Linux.
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Reads the shards in `dirs` (each a sweep's output directory), checks they are every shard of one plan
/// once, each complete, and writes the report of the whole plan into `out`; returns it.
pub fn merge_shards(dirs: &[PathBuf], out: &Path) -> anyhow::Result<Report> {
    let Some(first) = dirs.first() else {
        bail!("sweep merge: no shard directories given");
    };
    let mut shards: Vec<(PathBuf, Report)> = Vec::new();
    for dir in dirs {
        let report = Report::read(&dir.join("sweep.json"))?;
        shards.push((dir.clone(), report));
    }
    let (plan, count) = {
        let report = &shards[0].1;
        (report.plan.clone(), report.shard.map_or(1, |s| s.count))
    };
    let mut seen: Vec<Option<&PathBuf>> = vec![None; count];
    let mut runs = Vec::new();
    for (dir, report) in &shards {
        if report.plan.digest != plan.digest || report.plan != plan {
            bail!(
                "{}: a shard of plan {} (digest {}), not of {}'s plan {} (digest {})",
                dir.display(),
                report.plan.path,
                report.plan.digest,
                first.display(),
                plan.path,
                plan.digest
            );
        }
        let shard = report.shard.unwrap_or(ShardInfo { index: 0, count: 1 });
        if shard.count != count {
            bail!(
                "{}: shard {}/{}, but {} is one of {count} shards",
                dir.display(),
                shard.index,
                shard.count,
                first.display()
            );
        }
        if let Some(other) = seen[shard.index].replace(dir) {
            bail!(
                "shard {}/{count} given twice: {} and {}",
                shard.index,
                other.display(),
                dir.display()
            );
        }
        let shard = Shard {
            index: shard.index,
            count,
        };
        let expected: Vec<usize> = (0..plan.runs).filter(|&i| shard.holds(i)).collect();
        let records = record::read_jsonl(&dir.join("runs.jsonl"))?;
        let mut found: Vec<usize> = records.iter().map(|r| r.run).collect();
        found.sort_unstable();
        if found != expected {
            let missing: Vec<String> = expected
                .iter()
                .filter(|i| !found.contains(i))
                .map(usize::to_string)
                .collect();
            bail!(
                "{}: shard {shard} should hold runs {} of the plan's {}, its runs.jsonl has {} (missing: {})",
                dir.display(),
                describe_slice(shard, plan.runs),
                plan.runs,
                found.len(),
                if missing.is_empty() {
                    "none; others are extra".to_string()
                } else {
                    missing.join(", ")
                }
            );
        }
        runs.extend(records);
    }
    let missing: Vec<String> = seen
        .iter()
        .enumerate()
        .filter(|(_, dir)| dir.is_none())
        .map(|(index, _)| {
            let shard = Shard { index, count };
            format!("{shard} (runs {})", describe_slice(shard, plan.runs))
        })
        .collect();
    if !missing.is_empty() {
        bail!(
            "sweep merge: shard{} {} of {count} missing",
            if missing.len() == 1 { "" } else { "s" },
            missing.join(", ")
        );
    }
    runs.sort_by_key(|r| r.run);
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    write_results(out, plan, None, runs, None)
}

/// `i, i + N, …` of a shard, the first few.
fn describe_slice(shard: Shard, runs: usize) -> String {
    let indices: Vec<String> = (shard.index..runs)
        .step_by(shard.count)
        .take(4)
        .map(|i| i.to_string())
        .collect();
    let more = (shard.index..runs).step_by(shard.count).count() > 4;
    format!("{}{}", indices.join(", "), if more { ", …" } else { "" })
}

/// The sweep's progress: a bar with the ETA on a terminal, a plain line a run otherwise (logs, CI, Slurm).
struct Progress {
    bar: Option<ProgressBar>,
    total: usize,
    done: usize,
    failed: usize,
    started: Instant,
}

impl Progress {
    fn new(total: usize) -> Progress {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total as u64);
            bar.set_style(
                ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:40}] {pos}/{len} runs  {msg}  ETA {eta}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            bar.enable_steady_tick(Duration::from_millis(250));
            bar
        });
        Progress {
            bar,
            total,
            done: 0,
            failed: 0,
            started: Instant::now(),
        }
    }

    fn finished(&mut self, run: &RunRecord) {
        self.done += 1;
        self.failed += usize::from(!run.pass);
        let elapsed = self.started.elapsed().as_secs_f64();
        let eta_s = elapsed / self.done as f64 * (self.total - self.done) as f64;
        match &self.bar {
            Some(bar) => {
                bar.set_message(format!("{} failed", self.failed));
                bar.inc(1);
            }
            None => eprintln!(
                "sweep: {}/{} runs, {} failed; run {} (seed {}) {} in {:.1} s, {:.0} simulated s; ETA {:.0} s",
                self.done,
                self.total,
                self.failed,
                run.run,
                run.seed,
                if run.pass { "passed" } else { "FAILED" },
                run.wall_s,
                run.sim_s,
                eta_s
            ),
        }
    }

    fn end(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use super::*;

    fn resolve(
        flag: Option<&str>,
        shards: Option<usize>,
        vars: &[(&str, &str)],
    ) -> anyhow::Result<Option<Shard>> {
        let vars: HashMap<String, String> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        let flag = flag.map(str::parse).transpose()?;
        Shard::resolve(flag, shards, &|name| vars.get(name).cloned())
    }

    #[test]
    fn a_shard_comes_from_the_flag_or_the_array_engine() {
        let shard = |index, count| Some(Shard { index, count });
        assert_eq!(resolve(Some("1/4"), None, &[]).unwrap(), shard(1, 4));
        assert_eq!(resolve(None, None, &[]).unwrap(), None);
        let slurm = [(SLURM_TASK_ID, "3"), (SLURM_TASK_COUNT, "4")];
        assert_eq!(resolve(None, None, &slurm).unwrap(), shard(3, 4));
        let from_one = [
            (SLURM_TASK_ID, "2"),
            (SLURM_TASK_MIN, "1"),
            (SLURM_TASK_COUNT, "3"),
        ];
        assert_eq!(resolve(None, None, &from_one).unwrap(), shard(1, 3));
        let kubernetes = [(JOB_COMPLETION_INDEX, "2")];
        assert_eq!(resolve(None, Some(3), &kubernetes).unwrap(), shard(2, 3));
        assert_eq!(resolve(None, None, &kubernetes).unwrap(), None);
        assert_eq!(
            resolve(Some("0/2"), None, &slurm).unwrap(),
            shard(0, 2),
            "the flag wins"
        );
    }

    #[test]
    fn bad_shards_are_refused_naming_where_they_came_from() {
        let error = |flag, shards, vars: &[(&str, &str)]| {
            format!("{:#}", resolve(flag, shards, vars).unwrap_err())
        };
        assert!(error(Some("4/4"), None, &[]).contains("0-based, below 4"));
        assert!(error(Some("0/0"), None, &[]).contains("at least 1 shard"));
        assert!(error(Some("a/b"), None, &[]).contains("I/N"));
        assert!(error(None, Some(2), &[]).contains(JOB_COMPLETION_INDEX));
        let e = error(None, Some(2), &[(JOB_COMPLETION_INDEX, "2")]);
        assert!(
            e.contains(JOB_COMPLETION_INDEX) && e.contains("below 2"),
            "{e}"
        );
        let e = error(None, None, &[(SLURM_TASK_ID, "x"), (SLURM_TASK_COUNT, "2")]);
        assert!(e.contains(SLURM_TASK_ID), "{e}");
        assert!(error(None, None, &[(SLURM_TASK_ID, "1")]).contains(SLURM_TASK_COUNT));
    }

    #[test]
    fn shards_cut_the_plan_into_disjoint_slices_that_cover_it() {
        let runs = 11;
        let mut covered = vec![0; runs];
        for index in 0..3 {
            for (run, count) in covered.iter_mut().enumerate() {
                *count += usize::from(Shard { index, count: 3 }.holds(run));
            }
        }
        assert!(covered.iter().all(|&c| c == 1), "{covered:?}");
        assert_eq!(
            describe_slice(Shard { index: 1, count: 3 }, runs),
            "1, 4, 7, 10"
        );
        assert_eq!(
            describe_slice(Shard { index: 0, count: 2 }, runs),
            "0, 2, 4, 6, …"
        );
    }
}
