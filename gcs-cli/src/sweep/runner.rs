//! One run of a sweep: the plan's variations applied to the simulated airframe and world
//! ([`Setup::of`]), the simulator in process flying the reference firmware in process on a
//! [`Clock::Simulated`] runtime (deterministic) or PX4 SITL on an instance of its own over TCP (real time ×
//! its speed factor), the plan's checks and experiments run by [`run::execute_with`] while the plan's
//! failures are injected at their simulated times, and the outcome judged against the plan's bounds into a
//! [`RunRecord`].
//!
//! The firmware keeps the plan's airframe (its mass, inertia, motors and sensors as the user believes them)
//! and the checks are judged against its geometry; only the simulated vehicle and world vary.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use firmware::{Firmware, FirmwareConfig};
use hil_server::Speed;
use mavlink::dialects::common::MavCmd;
use nalgebra::Vector3;
use protocol::ids::{SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::link::{Link, LinkOptions};
use vehicle_model::Airframe;
use vehicle_model::control::Gains;

use super::plan::{
    FailurePlan, FirmwareChoice, Plan, RunSpec, inject_failure_params, variation_kind,
};
use super::record::{CheckRecord, InjectionRecord, MetricRecord, RunRecord};
use crate::bench;
use crate::flight::{Flight, FlightStyle};
use crate::inprocess::{self, Clock, Loop, UnderTest};
use crate::judge::Geometry;
use crate::progress::Progress;
use crate::px4::{self, Px4Build};
use crate::report::{RunInfo, Summary};
use crate::run;
use crate::session::Session;

/// Wall time the in-process reference firmware gets to say hello (simulated time on its paused clock).
const STARTUP_TIMEOUT: Duration = Duration::from_secs(15);

/// What a run is flown with: the server's configuration (the varied airframe and world), the plan's own
/// airframe for the firmware, and its geometry for the judge.
pub struct Setup {
    /// The simulator's configuration.
    pub config: hil_server::Config,
    /// The airframe the firmware is configured for (the plan's).
    pub nominal: Airframe,
    /// The judge's geometry (of the plan's airframe).
    pub geometry: Geometry,
}

impl Setup {
    /// The plan's airframe with `spec`'s variations applied, and the bench's world (light gusts) with its
    /// wind and seed.
    pub fn of(plan: &Plan, spec: &RunSpec) -> anyhow::Result<Setup> {
        let (_, geometry) = run::load_geometry(&plan.airframe)?;
        let nominal = Airframe::load(&plan.airframe)?;
        let value = |key: &str| spec.variation(variation_kind(key).expect("a known variation key"));
        let mut varied = nominal.clone();
        varied.mass_kg *= 1.0 + value("mass-percent") / 100.0;
        varied.inertia_diag_kg_m2 *= 1.0 + value("inertia-percent") / 100.0;
        let cog_frd_m = Vector3::new(
            value("cog-offset-x-m"),
            value("cog-offset-y-m"),
            value("cog-offset-z-m"),
        );
        for rotor in &mut varied.rotors {
            rotor.position_frd_m -= cog_frd_m;
        }
        // The rotor plane is above the centre of gravity: a lower centre puts it further above.
        varied.aero.rotor_height_m += cog_frd_m.z;
        varied.motor.time_constant_up_s *= value("motor-lag-factor");
        varied.motor.time_constant_down_s *= value("motor-lag-factor");
        varied.thrust_coeff_n_per_rad2_s2 *= value("thrust-coeff-factor");
        varied.sensors = varied
            .sensors
            .with_noise_scaled(value("sensor-noise-scale"));
        varied.sensors.camera.latency_s = value("camera-latency-ms") / 1000.0;
        Geometry::from_airframe(&varied).context("the varied airframe")?;
        let mut config = hil_server::Config::new(varied);
        config.seed = spec.seed;
        config.motor_thrust_factor[value("weak-motor-output") as usize] =
            value("weak-motor-thrust");
        let (speed, from) = (value("wind-speed-m-s"), value("wind-from-deg").to_radians());
        // The wind blows from `from`: the air moves the other way.
        config.environment.wind.mean_ned_m_s =
            Vector3::new(-speed * from.cos(), -speed * from.sin(), 0.0);
        config.environment.wind.gust_sigma_m_s = value("gust-sigma-m-s");
        Ok(Setup {
            config,
            nominal,
            geometry,
        })
    }
}

/// Where a job flies PX4: its build, its instance and its working directory.
pub struct Px4Slot {
    /// The build.
    pub build: Px4Build,
    /// The instance this job owns.
    pub ports: px4::Ports,
    /// Its working directory (emptied before every run).
    pub workdir: PathBuf,
}

/// A run flown: its record, and the bench's summary of it (for a replay's own report).
pub struct Flown {
    /// The record.
    pub record: RunRecord,
    /// The summary as `hil-gcs bench` writes it.
    pub summary: Summary,
}

/// The command that replays run `index` of the plan at `plan_path` alone.
pub fn replay_command(plan_path: &Path, index: usize) -> String {
    format!(
        "hil-gcs sweep {} --run {index} --out replay-{index}",
        plan_path.display()
    )
}

/// Flies run `spec` of `plan` (PX4 in `px4`, when the plan flies PX4), writing the experiments' figures into
/// `figures_dir` when given. An error (the run could not be set up or started) becomes a failing record.
pub fn fly(
    plan: &Plan,
    spec: &RunSpec,
    px4: Option<&Px4Slot>,
    figures_dir: Option<&Path>,
) -> Flown {
    let wall = Instant::now();
    let flown = match (&plan.firmware, px4) {
        (FirmwareChoice::Reference, _) => inprocess::runtime(Clock::Simulated)
            .context("building the run's runtime")
            .and_then(|rt| rt.block_on(fly_reference(plan, spec, figures_dir))),
        (FirmwareChoice::Px4(_), Some(slot)) => inprocess::runtime(Clock::Wall)
            .context("building the run's runtime")
            .and_then(|rt| rt.block_on(fly_px4(plan, spec, slot, figures_dir))),
        (FirmwareChoice::Px4(_), None) => Err(anyhow::anyhow!("no PX4 instance for this job")),
    };
    let (summary, injections, sim_s) = match flown {
        Ok(flown) => flown,
        Err(e) => {
            let summary = Summary::new(
                RunInfo::default(),
                Vec::new(),
                &[],
                &[],
                vec![format!("{e:#}")],
            );
            (summary, Vec::new(), 0.0)
        }
    };
    let record = judge(
        plan,
        spec,
        &summary,
        injections,
        sim_s,
        wall.elapsed().as_secs_f64(),
    );
    Flown { record, summary }
}

/// The reference firmware (with the plan's airframe) in process on the simulated clock.
async fn fly_reference(
    plan: &Plan,
    spec: &RunSpec,
    figures_dir: Option<&Path>,
) -> anyhow::Result<(Summary, Vec<InjectionRecord>, f64)> {
    let setup = Setup::of(plan, spec)?;
    let mut config = setup.config;
    // Speed 1 on the paused clock: a cycle each time everything else is idle (see `inprocess`).
    config.speed = Speed::Factor(1.0);
    let firmware = Firmware::new(
        &setup.nominal,
        &Gains::default(),
        &FirmwareConfig::default(),
    );
    let mut flying = Loop::start(config, UnderTest::Reference(Box::new(firmware)), false);
    let session = Arc::new(Session::from_link(
        flying
            .gcs
            .take()
            .context("the loop's ground-station link")?,
        true,
    ));
    let flown = async {
        session.wait_for_vehicle(STARTUP_TIMEOUT).await?;
        let info = run_info(plan, spec, "reference firmware, in process".to_string());
        let flight = Flight::with_style(Arc::clone(&session), FlightStyle::Reference);
        Ok::<_, anyhow::Error>(
            flown_with_failures(
                &flight,
                plan,
                spec,
                &setup.geometry,
                figures_dir,
                info,
                &|| None,
            )
            .await,
        )
    }
    .await;
    drop(session);
    let stopped = flying.stop().await?;
    let (summary, injections) = flown?;
    Ok((summary, injections, stopped.server.sim_time_s))
}

/// PX4 SITL on the slot's instance, the simulator in process listening on the instance's TCP port.
async fn fly_px4(
    plan: &Plan,
    spec: &RunSpec,
    slot: &Px4Slot,
    figures_dir: Option<&Path>,
) -> anyhow::Result<(Summary, Vec<InjectionRecord>, f64)> {
    let setup = Setup::of(plan, spec)?;
    let mut config = setup.config;
    config.speed = Speed::Max;
    let ports = slot.ports;
    let listen = format!("tcpin:127.0.0.1:{}", ports.simulator()).parse()?;
    let firmware_link = Link::open(&listen, &LinkOptions::default())
        .await
        .with_context(|| format!("listening for PX4 instance {} on {listen}", ports.instance))?;
    let mut flying = Loop::start(config, UnderTest::Link(firmware_link), false);
    let _ = std::fs::remove_dir_all(&slot.workdir);
    let px4 =
        Mutex::new(
            slot.build
                .start(ports, &slot.workdir, bench::PX4_MAX_SPEED_FACTOR, None)?,
        );
    let autopilot = format!("udpin:127.0.0.1:{}", ports.api()).parse()?;
    let autopilot_link = Link::open(&autopilot, &LinkOptions::default())
        .await
        .with_context(|| format!("PX4's API link {autopilot}"))?;
    let session = Arc::new(Session::from_links(
        flying
            .gcs
            .take()
            .context("the loop's ground-station link")?,
        Some(autopilot_link),
        true,
    ));
    let liveness = || {
        let mut px4 = px4.lock().unwrap_or_else(|p| p.into_inner());
        let status = px4.process().exit_status().ok().flatten()?;
        Some(format!(
            "PX4 exited ({status}); its output is in {}",
            px4.workdir().join("px4.log").display()
        ))
    };
    let flown = async {
        session
            .wait_for_vehicle(bench::PX4_STARTUP_TIMEOUT)
            .await
            .with_context(|| liveness().unwrap_or_else(|| "PX4 did not come up".to_string()))?;
        let parameters: Vec<(String, String)> = bench::px4_parameters()
            .into_iter()
            .map(|(name, value, _)| (name.to_string(), value))
            .collect();
        let info = RunInfo {
            parameters: bench::set_parameters(&session, &parameters).await?,
            ..run_info(plan, spec, format!("PX4 SITL instance {}", ports.instance))
        };
        let flight = Flight::with_style(Arc::clone(&session), FlightStyle::Px4);
        Ok::<_, anyhow::Error>(
            flown_with_failures(
                &flight,
                plan,
                spec,
                &setup.geometry,
                figures_dir,
                info,
                &liveness,
            )
            .await,
        )
    }
    .await;
    drop(session);
    if let Err(e) = px4.lock().unwrap_or_else(|p| p.into_inner()).stop() {
        tracing::warn!("stopping PX4: {e:#}");
    }
    let stopped = flying.stop().await?;
    let (summary, injections) = flown?;
    Ok((summary, injections, stopped.server.sim_time_s))
}

/// How run `spec` of `plan` is made, for its report: the plan's airframe, `firmware`, the seed.
fn run_info(plan: &Plan, spec: &RunSpec, firmware: String) -> RunInfo {
    RunInfo {
        airframe: plan.airframe.display().to_string(),
        firmware,
        seed: Some(spec.seed),
        ..RunInfo::default()
    }
}

/// The plan's checks and experiments, with its failures injected meanwhile.
async fn flown_with_failures(
    flight: &Flight,
    plan: &Plan,
    spec: &RunSpec,
    geometry: &Geometry,
    figures_dir: Option<&Path>,
    info: RunInfo,
    liveness: &dyn Fn() -> Option<String>,
) -> (Summary, Vec<InjectionRecord>) {
    let hidden = Progress::hidden();
    let execute = run::execute_with(
        flight,
        geometry,
        &plan.run_plan,
        figures_dir,
        &hidden,
        info,
        liveness,
    );
    let inject = inject_failures(flight.session(), &plan.failures, spec);
    tokio::pin!(execute, inject);
    let mut injections = Vec::new();
    let mut injecting = true;
    loop {
        tokio::select! {
            biased;
            summary = &mut execute => return (summary, injections),
            done = &mut inject, if injecting => {
                injections = done;
                injecting = false;
            }
        }
    }
}

/// Sends each failure (and its end) to the simulator at its simulated time; returns what was sent and the
/// answers. Times the run never reaches are not sent.
async fn inject_failures(
    session: &Session,
    failures: &[FailurePlan],
    spec: &RunSpec,
) -> Vec<InjectionRecord> {
    let mut events: Vec<(f64, &FailurePlan, u8, &str)> = Vec::new();
    for failure in failures {
        let at = spec.values[&failure.at_key];
        events.push((at, failure, failure.type_id, failure.kind.as_str()));
        if let Some(duration) = failure.duration_s {
            events.push((at + duration, failure, 0, "ok"));
        }
    }
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut sent = Vec::new();
    for (at, failure, type_id, kind) in events {
        if session.until_sim(at).await.is_err() {
            break;
        }
        let params = inject_failure_params(failure.unit_id, type_id, failure.instance);
        let result = session
            .command(
                SIM_SYSTEM_ID,
                SIM_COMPONENT_ID,
                MavCmd::MAV_CMD_INJECT_FAILURE,
                params,
            )
            .await
            .map_or_else(|e| format!("{e:#}"), |r| format!("{r:?}"));
        sent.push(InjectionRecord {
            at_s: session.sim_time().unwrap_or(at),
            unit: failure.unit.clone(),
            kind: kind.to_string(),
            result,
        });
    }
    sent
}

/// The run's record: every row and metric, the metrics judged against the plan's bounds.
fn judge(
    plan: &Plan,
    spec: &RunSpec,
    summary: &Summary,
    failures: Vec<InjectionRecord>,
    sim_s: f64,
    wall_s: f64,
) -> RunRecord {
    let mut notes = summary.notes.clone();
    let mut checks = Vec::new();
    for check in &summary.checks {
        notes.extend(
            check
                .notes
                .iter()
                .map(|n| format!("check {}: {n}", check.name)),
        );
        if check.rows.is_empty() {
            checks.push(CheckRecord {
                check: check.name.clone(),
                perturbation: "—".into(),
                signal: "—".into(),
                expected: "—".into(),
                value: None,
                unit: String::new(),
                pass: false,
                reason: Some("the check produced no rows".into()),
            });
        }
        checks.extend(check.rows.iter().map(|row| CheckRecord {
            check: check.name.clone(),
            perturbation: row.perturbation.clone(),
            signal: row.signal.clone(),
            expected: row.expected.arrow().to_string(),
            value: row.observed,
            unit: row.unit.clone(),
            pass: row.pass,
            reason: row.reason.clone(),
        }));
    }
    let mut experiments = Vec::new();
    for entry in &summary.experiments {
        let m = &entry.metric;
        for note in &entry.notes {
            let note = format!("experiment {}: {note}", m.name);
            if !notes.contains(&note) {
                notes.push(note);
            }
        }
        let bound = plan.bounds.get(&m.metric).copied().unwrap_or(m.bound);
        let value = m.value.is_finite().then_some(m.value);
        experiments.push(MetricRecord {
            experiment: m.name.clone(),
            metric: m.metric.clone(),
            value,
            bound,
            unit: m.unit.clone(),
            pass: value.is_some_and(|v| v <= bound),
        });
    }
    let pass = summary.notes.is_empty()
        && (!checks.is_empty() || !experiments.is_empty())
        && checks.iter().all(|c| c.pass)
        && experiments.iter().all(|m| m.pass);
    RunRecord {
        run: spec.index,
        seed: spec.seed,
        variations: spec.values.clone(),
        pass,
        checks,
        experiments,
        failures,
        notes,
        sim_s,
        wall_s,
        replay: replay_command(&plan.path, spec.index),
    }
}
