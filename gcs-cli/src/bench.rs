//! `hil-gcs bench`: the one-command bench. Starts `hil-server` and the firmware under test — `hil-firmware`
//! from the same target directory as this executable over UDP loopback on free ports, or PX4 SITL on a free
//! instance (`--px4`), or none when `--firmware` names an external one — runs every check and experiment,
//! and writes the report directory: `summary.md`, `summary.json`, the figures, `run.mcap` and the children's
//! logs.
//!
//! PX4 (started here or beside it) is reached on its own API link, UDP 14540 + instance (its instance is the
//! simulator port's offset from 4560), and flown in [`FlightStyle::Px4`]; the parameters the bench sets
//! ([`px4_parameters`] and `--param`) are listed in the report with their old values.
//!
//! Child processes are owned by [`Children`] ([`crate::process`]): dropped on every exit path (an error, a
//! panic unwinding, Ctrl-C or SIGTERM ending the run), it stops each child by its PID — SIGTERM first so the
//! server can finish its recording, then SIGKILL.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context as _, bail};
use protocol::address::Address;

use crate::flight::{Flight, FlightStyle, TAKEOFF_HEIGHT_M};
use crate::ports::free_udp_port;
use crate::process::{ChildProcess, sibling_binary};
use crate::px4::{self, Px4Build, Px4Instance};
use crate::report::{ParameterChange, Recording, RunInfo, Summary};
use crate::run::{self, Plan};
use crate::session::{ParamValue, Session};

/// Wall-clock time allowed for the children to start and both heartbeats to arrive.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(15);
/// The same for PX4, which boots only once the simulator answers and takes seconds more at real time.
pub(crate) const PX4_STARTUP_TIMEOUT: Duration = Duration::from_secs(90);
/// PX4's speed factor when the bench runs it at `--speed max`: its wall-clock timeouts are scaled by it, and
/// it keeps up with about this much on two cores (BENCHMARKS.md).
pub(crate) const PX4_MAX_SPEED_FACTOR: f64 = 20.0;
/// The PX4 parameter whose value tells the speed factor PX4 was started with (data-link loss timeout).
const PX4_LOSS_TIMEOUT_PARAM: &str = "COM_DL_LOSS_T";
/// [`PX4_LOSS_TIMEOUT_PARAM`] at speed factor 1 (PX4's default), s.
const PX4_LOSS_TIMEOUT_S: f64 = 10.0;

/// Simulated time the bench waits after setting parameters, before it arms: PX4 takes some of them only
/// while disarmed — an output function (`PWM_MAIN_FUNCn`) set just before the arming waits for the next
/// disarm (pwm_out_sim applies function changes only disarmed). With 1 s the swapped-outputs test planted
/// its defect in 2 runs of 3, with 3 s in 6 of 6.
const PARAMETERS_APPLIED_S: f64 = 3.0;

/// The PX4 parameters the bench sets before flying PX4: name, value and why.
pub fn px4_parameters() -> [(&'static str, String, &'static str); 2] {
    [
        (
            "MIS_TAKEOFF_ALT",
            TAKEOFF_HEIGHT_M.to_string(),
            "take off to the bench's take-off height, the paper's hover height (PX4's default is 2.5 m)",
        ),
        (
            "EKF2_HGT_REF",
            "2".to_string(),
            "height from the range sensor, as the paper's altitude is from its ultrasonic (PX4's default, GPS, \
             puts the GPS height error of tens of cm into every altitude figure)",
        ),
    ]
}
/// Wall-clock time a child gets to exit after SIGTERM before it is killed: the server drains its recording
/// queue and writes the MCAP summary first, which takes seconds on a loaded machine.
const STOP_GRACE: Duration = Duration::from_secs(60);

/// What `hil-gcs bench` was asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchOptions {
    /// External firmware link for the server (PX4 SITL `tcpin:…`, HITL `serial:…`); `None` starts
    /// `hil-firmware` (or PX4, with `px4`).
    pub firmware: Option<Address>,
    /// Start PX4 SITL from this build as the firmware, on a free instance (or `px4_instance`).
    pub px4: Option<Px4Build>,
    /// The PX4 instance to start (with `px4`); `None`: the first free one.
    pub px4_instance: Option<u16>,
    /// The autopilot's own MAVLink link for an external PX4 SITL; `None`: its API link by its instance.
    pub autopilot: Option<Address>,
    /// Firmware parameters to set before flying (`NAME=VALUE`), after the bench's own.
    pub parameters: Vec<(String, String)>,
    /// Seed of the simulator's random processes.
    pub seed: u64,
    /// Simulated seconds per wall second (`max`: as fast as the firmware answers in lockstep).
    pub speed: String,
    /// Report directory.
    pub out: PathBuf,
    /// Airframe file (simulator, firmware and judge).
    pub airframe: PathBuf,
    /// Airframe file for the reference firmware only, when it is to differ from `airframe`.
    pub firmware_airframe: Option<PathBuf>,
    /// A deliberate defect for the reference firmware (its `--defect` value), if any.
    pub firmware_defect: Option<String>,
    /// Gust standard deviation per axis for the simulator, m/s.
    pub gust_sigma_m_s: f64,
    /// Serve the run live to Foxglove on this HOST:PORT (`hil-server --foxglove`).
    pub foxglove: Option<String>,
    /// What to run.
    pub plan: Plan,
}

/// The reference firmware's gains file beside `airframe`'s fixtures (`fixtures/airframes/X.toml` →
/// `fixtures/gains/default.toml`), if it is there.
fn reference_gains(airframe: &Path) -> Option<PathBuf> {
    let fixtures = airframe.parent()?.parent()?;
    Some(fixtures.join("gains").join("default.toml")).filter(|path| path.is_file())
}

/// The bench's child processes; dropping it stops them all (server first, so it finishes its recording).
#[derive(Default)]
pub struct Children {
    processes: Vec<ChildProcess>,
}

impl Children {
    /// Starts `program` with `args`, its stdout and stderr going to `log`.
    fn spawn(
        &mut self,
        name: &'static str,
        program: &Path,
        args: &[String],
        log: PathBuf,
    ) -> anyhow::Result<()> {
        let mut command = Command::new(program);
        command.args(args);
        let child = ChildProcess::spawn(name, command, &log, &log)?.with_stop_grace(STOP_GRACE);
        self.processes.push(child);
        Ok(())
    }

    /// The first child that exited, described with the end of its log.
    pub fn exited(&mut self) -> Option<String> {
        self.processes.iter_mut().find_map(|child| {
            let status = child.exit_status().ok().flatten()?;
            let tail = child.last_lines(5);
            let tail = if tail.is_empty() {
                String::new()
            } else {
                format!(":\n    {}", tail.join("\n    "))
            };
            Some(format!(
                "{} exited ({status}); its output is in {}{tail}",
                child.name(),
                child.stderr_log().display(),
            ))
        })
    }

    /// Stops every child, in start order.
    pub fn stop(&mut self) {
        for child in &mut self.processes {
            if let Err(e) = child.stop() {
                tracing::warn!("{e:#}");
            }
        }
    }
}

/// Reads the recording back and counts its messages.
pub fn read_recording(path: &Path, out: &Path) -> Recording {
    let name = path
        .strip_prefix(out)
        .map_or_else(|_| path.display().to_string(), |p| p.display().to_string());
    let bytes = match std::fs::read(path) {
        Ok(bytes) => bytes,
        Err(e) => {
            return Recording {
                path: name,
                bytes: 0,
                messages: None,
                error: Some(format!("cannot read {}: {e}", path.display())),
            };
        }
    };
    let counted = mcap::MessageStream::new(&bytes)
        .and_then(|mut stream| stream.try_fold(0_u64, |n, message| message.map(|_| n + 1)));
    let (messages, error) = match counted {
        Ok(n) => (Some(n), None),
        Err(e) => (None, Some(e.to_string())),
    };
    Recording {
        path: name,
        bytes: bytes.len() as u64,
        messages,
        error,
    }
}

/// The firmware under test, as the bench runs it.
enum UnderTest {
    /// `hil-firmware`, started here.
    Reference(PathBuf),
    /// PX4 SITL, started here.
    Px4(Px4Build, px4::Ports),
    /// Whatever answers on the given link (PX4 SITL beside the bench, or HITL on a board).
    External(Address),
}

impl UnderTest {
    fn from_options(options: &BenchOptions) -> anyhow::Result<UnderTest> {
        Ok(match (&options.px4, &options.firmware) {
            (Some(_), Some(address)) => bail!(
                "--px4 starts PX4 on a simulator port of its own instance; leave out --firmware {address}"
            ),
            (Some(build), None) => {
                let ports = match options.px4_instance {
                    Some(instance) => px4::Ports { instance },
                    None => px4::free_px4_instance(0)?,
                };
                UnderTest::Px4(build.clone(), ports)
            }
            (None, Some(address)) => UnderTest::External(address.clone()),
            (None, None) => UnderTest::Reference(sibling_binary("hil-firmware")?),
        })
    }

    fn style(&self) -> FlightStyle {
        match self {
            UnderTest::Reference(_) => FlightStyle::Reference,
            UnderTest::Px4(..) | UnderTest::External(_) => FlightStyle::Px4,
        }
    }

    /// The server's firmware link.
    fn firmware_link(&self) -> anyhow::Result<Address> {
        Ok(match self {
            UnderTest::Reference(_) => format!(
                "udpin:127.0.0.1:{}",
                free_udp_port().context("finding a free UDP port for the firmware link")?
            )
            .parse()?,
            UnderTest::Px4(_, ports) => format!("tcpin:127.0.0.1:{}", ports.simulator()).parse()?,
            UnderTest::External(address) => address.clone(),
        })
    }

    /// The autopilot's own MAVLink link, for PX4 SITL (HITL and the reference firmware go through the
    /// simulator's).
    fn autopilot_link(&self, given: Option<&Address>) -> anyhow::Result<Option<Address>> {
        if let Some(address) = given {
            return Ok(Some(address.clone()));
        }
        let instance = match self {
            UnderTest::Px4(_, ports) => ports.instance,
            UnderTest::External(address @ Address::TcpIn { .. }) => {
                px4_instance_of(address).with_context(|| {
                    format!(
                        "{address} is not the simulator port of a PX4 instance (4560 + 0..={}): give the \
                         autopilot's MAVLink link with --autopilot udpin:127.0.0.1:PORT",
                        px4::MAX_INSTANCE
                    )
                })?
            }
            UnderTest::Reference(_) | UnderTest::External(_) => return Ok(None),
        };
        Ok(Some(
            format!("udpin:127.0.0.1:{}", px4::Ports { instance }.api()).parse()?,
        ))
    }

    fn describe(&self) -> String {
        match self {
            UnderTest::Reference(_) => "reference firmware (hil-firmware)".to_string(),
            UnderTest::Px4(_, ports) => format!(
                "PX4 SITL instance {} started by the bench (simulator TCP {}, API UDP {})",
                ports.instance,
                ports.simulator(),
                ports.api()
            ),
            UnderTest::External(address) => {
                format!("external, through hil-server --firmware {address}")
            }
        }
    }
}

/// The PX4 SITL instance whose simulator port `address` is (PX4 connects to TCP 4560 + its instance).
fn px4_instance_of(address: &Address) -> Option<u16> {
    let port = address.port()?;
    (0..=px4::MAX_INSTANCE).find(|&instance| px4::Ports { instance }.simulator() == port)
}

/// PX4's speed factor for the bench's `--speed`.
fn px4_speed_factor(speed: &str) -> anyhow::Result<f64> {
    if speed == "max" {
        return Ok(PX4_MAX_SPEED_FACTOR);
    }
    speed
        .parse::<f64>()
        .ok()
        .filter(|f| f.is_finite() && *f > 0.0)
        .with_context(|| format!("--speed `{speed}`: a positive number or `max`"))
}

/// Runs the bench; returns the summary (already written and printed).
pub async fn run_bench(options: BenchOptions) -> anyhow::Result<Summary> {
    let (airframe, geometry) = run::load_geometry(&options.airframe)?;
    let airframe = std::path::absolute(&airframe).unwrap_or(airframe);
    let out = &options.out;
    std::fs::create_dir_all(out)
        .with_context(|| format!("creating report directory {}", out.display()))?;
    let server = sibling_binary("hil-server")?;
    let under_test = UnderTest::from_options(&options)?;
    let firmware_link = under_test.firmware_link()?;
    let listen: Address = "udpin:127.0.0.1:0".parse()?;
    let session = Arc::new(
        match under_test.autopilot_link(options.autopilot.as_ref())? {
            Some(autopilot) => Session::open_with_autopilot(&listen, &autopilot, true).await?,
            None => Session::open(&listen, true).await?,
        },
    );
    let gcs_port = session
        .local_addr()
        .context("the ground-station socket has no local address")?
        .port();
    let recording = out.join("run.mcap");
    let mut server_args = vec![
        "--airframe".to_string(),
        airframe.display().to_string(),
        "--firmware".to_string(),
        firmware_link.to_string(),
        "--gcs".to_string(),
        format!("udpout:127.0.0.1:{gcs_port}"),
        "--seed".to_string(),
        options.seed.to_string(),
        "--gust-sigma".to_string(),
        options.gust_sigma_m_s.to_string(),
        "--record".to_string(),
        recording.display().to_string(),
    ];
    if let Some(address) = &options.foxglove {
        server_args.extend(["--foxglove".to_string(), address.clone()]);
    }
    // The reference firmware flies its built-in gains, fixtures/gains/default.toml: given to both, the
    // recording's metadata has them.
    let gains =
        reference_gains(&airframe).filter(|_| matches!(under_test, UnderTest::Reference(_)));
    if let Some(gains) = &gains {
        server_args.extend(["--gains".to_string(), gains.display().to_string()]);
    }
    if matches!(firmware_link, Address::Serial { .. }) {
        // HITL: the board keeps its own clock, so the bench runs in real time.
        server_args.extend(["--mode".to_string(), "realtime".to_string()]);
    } else {
        server_args.extend(["--speed".to_string(), options.speed.clone()]);
    }
    let children = Arc::new(Mutex::new(Children::default()));
    let lock = || children.lock().unwrap_or_else(|p| p.into_inner());
    lock().spawn(
        "hil-server",
        &server,
        &server_args,
        out.join("hil-server.log"),
    )?;
    let mut px4: Option<Px4Instance> = None;
    match &under_test {
        UnderTest::Reference(binary) => {
            let firmware_airframe = options.firmware_airframe.as_deref().unwrap_or(&airframe);
            let mut args = vec![
                "--airframe".to_string(),
                firmware_airframe.display().to_string(),
                "--sim".to_string(),
                format!("udpout:127.0.0.1:{}", firmware_link.port().unwrap_or(0)),
                "--gcs".to_string(),
                "none".to_string(),
            ];
            if let Some(gains) = &gains {
                args.extend(["--gains".to_string(), gains.display().to_string()]);
            }
            if let Some(defect) = &options.firmware_defect {
                args.extend(["--defect".to_string(), defect.clone()]);
            }
            lock().spawn("hil-firmware", binary, &args, out.join("hil-firmware.log"))?;
        }
        UnderTest::Px4(build, ports) => {
            let workdir = out.join("px4");
            let _ = std::fs::remove_dir_all(&workdir);
            let speed_factor = px4_speed_factor(&options.speed)?;
            px4 = Some(build.start(*ports, &workdir, speed_factor, None)?);
        }
        UnderTest::External(_) => {}
    }
    let px4_exited = |px4: &mut Option<Px4Instance>| -> Option<String> {
        let instance = px4.as_mut()?;
        let status = instance.process().exit_status().ok().flatten()?;
        Some(format!(
            "PX4 exited ({status}); its output is in {}",
            instance.workdir().join("px4.log").display()
        ))
    };
    let px4 = Mutex::new(px4);
    let liveness = || {
        lock()
            .exited()
            .or_else(|| px4_exited(&mut px4.lock().unwrap_or_else(|p| p.into_inner())))
    };
    let startup = match under_test.style() {
        FlightStyle::Reference => STARTUP_TIMEOUT,
        FlightStyle::Px4 => PX4_STARTUP_TIMEOUT,
    };
    let started = tokio::select! {
        r = session.wait_for_vehicle(startup) => r,
        reason = watch_children(&liveness) => Err(anyhow::anyhow!(reason)),
    };
    if let Err(e) = started {
        if let Some(reason) = liveness() {
            bail!("{reason}");
        }
        let hint = match &under_test {
            UnderTest::External(address @ Address::TcpIn { .. }) => {
                let factor = px4_speed_factor(&options.speed).unwrap_or(1.0);
                let start = match px4_instance_of(address) {
                    Some(instance) => {
                        format!("`PX4_SIM_SPEED_FACTOR={factor} run-px4 -i {instance}`")
                    }
                    None => format!(
                        "PX4_SIM_SPEED_FACTOR={factor}; PX4 SITL connects to TCP 4560 + its instance \
                         0..={}, which {address} is not",
                        px4::MAX_INSTANCE
                    ),
                };
                format!(
                    "hil-server waits for PX4 on {address}: start PX4 SITL beside the bench with the same \
                     speed factor ({start}), with a none_* airframe (a PX4 running a simulator of its own \
                     never connects), or let the bench start it (--px4 BIN or {})",
                    px4::PX4_SITL_BIN_ENV
                )
            }
            _ => "the bench's simulator and firmware did not come up".to_string(),
        };
        return Err(e.context(hint));
    }
    // A PX4 SITL started beside the bench (over TCP; HITL over serial keeps its own clock).
    if let UnderTest::External(address @ (Address::TcpIn { .. } | Address::TcpOut { .. })) =
        &under_test
    {
        check_px4_speed_factor(&session, address, &options.speed).await?;
    }
    let parameters = match under_test.style() {
        FlightStyle::Reference => options.parameters.clone(),
        FlightStyle::Px4 => px4_parameters()
            .into_iter()
            .map(|(name, value, _)| (name.to_string(), value))
            .chain(options.parameters.iter().cloned())
            .collect(),
    };
    let changes = set_parameters(&session, &parameters).await?;
    let run = RunInfo {
        airframe: airframe.display().to_string(),
        firmware: under_test.describe(),
        seed: Some(options.seed),
        gust_sigma_m_s: Some(options.gust_sigma_m_s),
        gains: gains.as_ref().map(|g| g.display().to_string()),
        parameters: changes,
        ..RunInfo::of_this_process()
    };
    let flight = Flight::with_style(Arc::clone(&session), under_test.style());
    let mut summary = run::execute(&flight, &geometry, &options.plan, out, run, &liveness).await;
    if liveness().is_none() {
        // Bring it down gently for the recording's sake; the verdict does not depend on it.
        if let Err(e) = flight.land().await {
            tracing::warn!("landing at the end of the bench: {e:#}");
        }
    }
    drop(flight);
    drop(session);
    // PX4 first: stopped after the simulator, it would wait for it and need killing.
    if let Some(mut instance) = px4.lock().unwrap_or_else(|p| p.into_inner()).take()
        && let Err(e) = instance.stop()
    {
        tracing::warn!("stopping PX4: {e:#}");
    }
    lock().stop();
    summary.recording = Some(read_recording(&recording, out));
    summary.write(out)?;
    print!("{}", summary.text());
    println!("report: {}", out.join("summary.md").display());
    Ok(summary)
}

/// Refuses a PX4 SITL started beside the bench with another `PX4_SIM_SPEED_FACTOR` than the bench's
/// `--speed` (20 at `max`, as `--px4` starts it). PX4's rcS sets `COM_DL_LOSS_T` to 10 s × the factor when
/// the variable is set (10 s, the default, without it), and PX4 keeps its timeouts in simulated time: a
/// bench faster than the factor makes the ground station's 1 Hz heartbeats look lost to PX4 (a
/// data-link-loss failsafe mid-check), a slower one stretches every timeout the checks may meet.
async fn check_px4_speed_factor(
    session: &Session,
    address: &Address,
    speed: &str,
) -> anyhow::Result<()> {
    let bench = px4_speed_factor(speed)?;
    let loss_s = match session.read_param(PX4_LOSS_TIMEOUT_PARAM).await? {
        ParamValue::Real(value) => f64::from(value),
        ParamValue::Int(value) => f64::from(value),
    };
    let factor = loss_s / PX4_LOSS_TIMEOUT_S;
    if (factor - bench).abs() > 1e-3 * bench {
        bail!(
            "PX4 on {address} runs at PX4_SIM_SPEED_FACTOR={factor} (its {PX4_LOSS_TIMEOUT_PARAM} is {loss_s} \
             s, {PX4_LOSS_TIMEOUT_S} s × the factor as its rcS sets it; PX4 keeps parameters in its working \
             directory), the bench at --speed {speed}: restart PX4 with PX4_SIM_SPEED_FACTOR={bench}, or run \
             the bench with --speed {factor}"
        );
    }
    Ok(())
}

/// Sets each `NAME=VALUE` on the autopilot (typed as the autopilot reports the parameter) and returns what
/// changed, with the old values.
pub(crate) async fn set_parameters(
    session: &Session,
    parameters: &[(String, String)],
) -> anyhow::Result<Vec<ParameterChange>> {
    let mut changes = Vec::new();
    for (name, text) in parameters {
        let old = session
            .read_param(name)
            .await
            .with_context(|| format!("--param {name}={text}"))?;
        let value = ParamValue::parse_like(old, text).with_context(|| {
            format!("--param {name}={text}: `{text}` is not a value of {name}'s type (now {old})")
        })?;
        let new = session
            .set_param(name, value)
            .await
            .with_context(|| format!("--param {name}={text}"))?;
        let why = px4_parameters()
            .into_iter()
            .find(|(n, _, _)| n == name)
            .map_or("asked for (--param)", |(_, _, why)| why);
        changes.push(ParameterChange {
            name: name.clone(),
            old: old.to_string(),
            new: new.to_string(),
            why: why.to_string(),
        });
    }
    if !changes.is_empty() {
        session.sleep_sim(PARAMETERS_APPLIED_S).await?;
    }
    Ok(changes)
}

/// Resolves when a child has exited, with its description.
async fn watch_children(liveness: &dyn Fn() -> Option<String>) -> String {
    let mut tick = tokio::time::interval(Duration::from_millis(200));
    loop {
        tick.tick().await;
        if let Some(reason) = liveness() {
            return reason;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unreadable_recording_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let r = read_recording(&path, dir.path());
        assert_eq!(r.path, "run.mcap");
        assert!(r.messages.is_none() && r.error.is_some());
        std::fs::write(&path, b"not an mcap file").unwrap();
        let r = read_recording(&path, dir.path());
        assert!(r.messages.is_none() && r.error.is_some());
    }

    #[test]
    fn a_px4_instance_is_read_from_its_simulator_port_only() {
        let instance = |address: &str| px4_instance_of(&address.parse().unwrap());
        assert_eq!(instance("tcpin:127.0.0.1:4560"), Some(0));
        assert_eq!(instance("tcpin:127.0.0.1:4569"), Some(px4::MAX_INSTANCE));
        assert_eq!(instance("tcpin:127.0.0.1:4570"), None);
        assert_eq!(instance("tcpin:127.0.0.1:4559"), None);
        assert_eq!(instance("tcpin:127.0.0.1:40123"), None);
    }
}
