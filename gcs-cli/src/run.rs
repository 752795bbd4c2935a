//! Running a plan of checks and experiments on a connected vehicle and assembling the [`Summary`]: one
//! progress bar per step, the figures written next to the summary.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use vehicle_model::Airframe;

use crate::checks::{self, CheckKind};
use crate::experiments::{self, ExperimentKind};
use crate::flight::{Flight, FlightStyle};
use crate::judge::Geometry;
use crate::plot;
use crate::progress::{Progress, StepBar, StepName};
use crate::report::{RunInfo, Summary};
use crate::session::Session;

/// How long to wait for the first heartbeats, wall clock.
pub const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(5);

/// What to run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Plan {
    /// Checks, in order.
    pub checks: Vec<CheckKind>,
    /// Experiments, in order.
    pub experiments: Vec<ExperimentKind>,
}

impl Plan {
    /// Every check and every experiment (the bench).
    pub fn everything() -> Plan {
        Plan {
            checks: CheckKind::ALL.to_vec(),
            experiments: ExperimentKind::ALL.to_vec(),
        }
    }
}

/// The default airframe, relative to the workspace root.
pub const DEFAULT_AIRFRAME: &str = "fixtures/airframes/iris-x.toml";

/// Finds an airframe file: as given (relative to the working directory), else relative to the executable's
/// ancestors (a `target/<profile>/` build inside the workspace), else to the workspace this was built in.
pub fn resolve_airframe(path: &Path) -> anyhow::Result<PathBuf> {
    if path.is_absolute() || path.exists() {
        return Ok(path.to_path_buf());
    }
    let mut candidates = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        candidates.extend(exe.ancestors().skip(1).map(|dir| dir.join(path)));
    }
    candidates.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path));
    candidates
        .into_iter()
        .find(|p| p.exists())
        .with_context(|| {
            format!(
                "airframe file {} not found (looked in the working directory, next to the executable and in \
                 the build workspace)",
                path.display()
            )
        })
}

/// Loads the airframe and its geometry for judging.
pub fn load_geometry(path: &Path) -> anyhow::Result<(PathBuf, Geometry)> {
    let path = resolve_airframe(path)?;
    let airframe = Airframe::load(&path)?;
    let geometry = Geometry::from_airframe(&airframe)?;
    Ok((path, geometry))
}

/// Runs `plan` with `flight` and assembles the summary, writing the figures into `out`, with a progress
/// bar per step on the terminal (a plain line per step on stdout when it is not one). `liveness` is asked after every step whether the run can go on
/// (`Some(reason)` stops it: a child process died). Nothing here fails the whole run: errors become failing
/// rows, metrics or notes.
pub async fn execute(
    flight: &Flight,
    geometry: &Geometry,
    plan: &Plan,
    out: &Path,
    run: RunInfo,
    liveness: &dyn Fn() -> Option<String>,
) -> Summary {
    let progress = Progress::standard();
    execute_with(flight, geometry, plan, Some(out), &progress, run, liveness).await
}

/// [`execute`] with its progress shown by `progress` (hidden, for runs of a sweep) and the figures written
/// into `figures_dir` only when given.
pub async fn execute_with(
    flight: &Flight,
    geometry: &Geometry,
    plan: &Plan,
    figures_dir: Option<&Path>,
    progress: &Progress,
    mut run: RunInfo,
    liveness: &dyn Fn() -> Option<String>,
) -> Summary {
    let session = flight.session();
    let wall_start = Instant::now();
    let sim_start = session.sim_time();
    run.flown_with = flight.style().describe().to_string();
    let mut notes = Vec::new();
    let mut check_outcomes = Vec::new();
    let mut experiment_outcomes = Vec::new();
    let mut alive = || -> bool {
        if let Some(reason) = liveness() {
            notes.push(reason);
            return false;
        }
        true
    };
    // The flights first, the held perturbations after them: a hand-held vehicle winds the firmware's
    // integrators up, which would spoil the first seconds of a flight that followed.
    let steps = plan.experiments.len() + plan.checks.len();
    let step = |index: usize, name: String| StepName {
        index: index + 1,
        of: steps,
        name,
    };
    for (i, &kind) in plan.experiments.iter().enumerate() {
        let bar = StepBar::start(
            progress,
            session,
            step(i, format!("experiment {}", kind.name())),
            kind.planned_s(),
        );
        let outcome = experiments::run(flight, kind, &bar).await;
        bar.finish(outcome.pass());
        experiment_outcomes.push(outcome);
        if !alive() {
            break;
        }
    }
    if alive() {
        for (i, &kind) in plan.checks.iter().enumerate() {
            let bar = StepBar::start(
                progress,
                session,
                step(plan.experiments.len() + i, format!("check {}", kind.name())),
                kind.planned_s(),
            );
            let outcome = checks::run(flight, geometry, kind, &bar).await;
            bar.finish(outcome.pass);
            check_outcomes.push(outcome);
            if !alive() {
                break;
            }
        }
    }
    let mut write = |figure: &crate::analysis::Figure| -> Vec<String> {
        let Some(out) = figures_dir.filter(|_| !figure.panels.is_empty()) else {
            return Vec::new();
        };
        match plot::write_figure(figure, out) {
            Ok(paths) => paths.iter().map(|p| file_name(p)).collect(),
            Err(e) => {
                notes.push(format!("figure {}: {e}", figure.name));
                Vec::new()
            }
        }
    };
    let figures: Vec<(String, Vec<String>)> = experiment_outcomes
        .iter()
        .map(|outcome| (outcome.name.clone(), write(&outcome.figure)))
        .filter(|(_, files)| !files.is_empty())
        .collect();
    for outcome in &mut check_outcomes {
        outcome.plots = write(&outcome.figure);
    }
    run.wall_time_s = wall_start.elapsed().as_secs_f64();
    run.sim_time_s = match (sim_start, session.sim_time()) {
        (Some(a), Some(b)) => b - a,
        _ => 0.0,
    };
    run.real_time_factor = if run.wall_time_s > 0.0 {
        run.sim_time_s / run.wall_time_s
    } else {
        0.0
    };
    Summary::new(run, check_outcomes, &experiment_outcomes, &figures, notes)
}

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// `hil-gcs check` / `hil-gcs experiment`: connect to `address` (and to PX4 SITL's own MAVLink `autopilot`,
/// which flies it PX4's way), run `plan`, write the report into `out`, print the tables; returns the verdict.
pub async fn connect_and_run(
    address: &protocol::address::Address,
    autopilot: Option<&protocol::address::Address>,
    airframe: &Path,
    plan: &Plan,
    out: &Path,
) -> anyhow::Result<bool> {
    let (airframe, geometry) = load_geometry(airframe)?;
    std::fs::create_dir_all(out)
        .with_context(|| format!("creating report directory {}", out.display()))?;
    let (session, style) = match autopilot {
        Some(autopilot) => (
            Session::open_with_autopilot(address, autopilot, true).await?,
            FlightStyle::Px4,
        ),
        None => (Session::open(address, true).await?, FlightStyle::Reference),
    };
    let session = Arc::new(session);
    session.wait_for_vehicle(HEARTBEAT_TIMEOUT).await?;
    let run = RunInfo {
        airframe: airframe.display().to_string(),
        firmware: format!("connected through {address}"),
        ..RunInfo::of_this_process()
    };
    let flight = Flight::with_style(session, style);
    let summary = execute(&flight, &geometry, plan, out, run, &|| None).await;
    summary.write(out)?;
    print!("{}", summary.text());
    println!("report: {}", out.join("summary.md").display());
    Ok(summary.pass)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_airframe_resolves_from_anywhere_in_the_build() {
        let path = resolve_airframe(Path::new(DEFAULT_AIRFRAME)).unwrap();
        assert!(path.ends_with("fixtures/airframes/iris-x.toml"));
        let err = resolve_airframe(Path::new("fixtures/airframes/none.toml")).unwrap_err();
        assert!(err.to_string().contains("none.toml"));
    }

    #[test]
    fn geometry_loads_for_both_shipped_airframes() {
        for file in [
            "fixtures/airframes/iris-x.toml",
            "fixtures/airframes/paper-plus.toml",
        ] {
            load_geometry(Path::new(file)).unwrap();
        }
    }
}
