//! PX4 SITL as the bench starts it: an unmodified PX4 build (its `bin/px4` and `etc/`), one instance in a
//! working directory of its own, with its instance number, speed factor and home in the environment PX4 reads.
//!
//! Where the build is: `--px4 BIN` or the `PX4_SITL_BIN` environment variable, the path of its `bin/px4`.
//! PX4's client commands (`px4-commander`, `px4-listener`, …) are symlinks to `px4` that find their instance
//! by the name they are called with; a copy of a build that lost its symlinks (plain files holding the word
//! `px4`) still runs, because each instance gets a private `bin/` of fresh links.
//!
//! Instance `i` of PX4 v1.14 ([`Ports`]): it connects to the simulator on TCP 4560 + i, answers ground
//! stations on UDP 14540 + i (its API / offboard link; 14550 is QGroundControl's), and keeps a control
//! socket `/tmp/px4-sock-i`. [`free_px4_instance`] picks an instance none of whose ports or socket is taken.

use std::ffi::OsStr;
use std::net::{Ipv4Addr, TcpListener, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use anyhow::{Context as _, bail};

use crate::process::ChildProcess;

/// The environment variable that names PX4's binary (`…/bin/px4`).
pub const PX4_SITL_BIN_ENV: &str = "PX4_SITL_BIN";
/// PX4's airframe without a simulator of its own: it connects to ours (`none_iris`).
pub const NONE_IRIS_AIRFRAME: u32 = 10016;
/// Highest instance with API ports of its own (PX4 v1.14 gives instances above 9 the same 14549).
pub const MAX_INSTANCE: u16 = 9;
/// How long PX4 gets to exit after SIGTERM (while its start-up script still waits for a simulator it
/// ignores SIGTERM; it is then killed).
const STOP_GRACE: Duration = Duration::from_secs(5);

/// The ports of PX4 SITL instance `i` (PX4 v1.14, `px4-rc.mavlink` and `px4-rc.simulator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ports {
    /// The instance.
    pub instance: u16,
}

impl Ports {
    /// TCP port PX4 connects to: the simulator listens here.
    pub fn simulator(self) -> u16 {
        4560 + self.instance
    }

    /// UDP port PX4's API / offboard link sends to: a ground station or MAVSDK listens here.
    pub fn api(self) -> u16 {
        14540 + self.instance
    }

    /// UDP ports PX4 binds for itself (ground-station, API, payload and gimbal links).
    pub fn bound_by_px4(self) -> [u16; 4] {
        let i = self.instance;
        [18570 + i, 14580 + i, 14280 + i, 13030 + i]
    }

    /// UDP ports PX4 sends its payload and gimbal links to.
    pub fn sent_to_by_px4(self) -> [u16; 2] {
        [14030 + self.instance, 13280 + self.instance]
    }

    /// PX4's control socket for this instance.
    pub fn control_socket(self) -> PathBuf {
        PathBuf::from(format!("/tmp/px4-sock-{}", self.instance))
    }

    /// What of this instance is taken on this machine, if anything: PX4's own ports and socket
    /// ([`Ports::taken_for_px4`]), the simulator port, the API port and where PX4 sends its other links.
    pub fn taken(self) -> Option<String> {
        let localhost = Ipv4Addr::LOCALHOST;
        if TcpListener::bind((localhost, self.simulator())).is_err() {
            return Some(format!("TCP {} (the simulator port)", self.simulator()));
        }
        let udp = std::iter::once(self.api()).chain(self.sent_to_by_px4());
        udp_taken(udp).or_else(|| self.taken_for_px4())
    }

    /// What PX4 itself would bind for this instance and is taken: its UDP ports and its control socket.
    pub fn taken_for_px4(self) -> Option<String> {
        let socket = self.control_socket();
        if std::os::unix::net::UnixStream::connect(&socket).is_ok() {
            return Some(format!("{} (a PX4 instance runs)", socket.display()));
        }
        udp_taken(self.bound_by_px4())
    }
}

/// The first of `ports` that cannot be bound on loopback, described.
fn udp_taken(ports: impl IntoIterator<Item = u16>) -> Option<String> {
    ports
        .into_iter()
        .find(|port| UdpSocket::bind((Ipv4Addr::LOCALHOST, *port)).is_err())
        .map(|port| format!("UDP {port}"))
}

/// The lowest PX4 instance from `from` up whose ports and control socket are all free.
pub fn free_px4_instance(from: u16) -> anyhow::Result<Ports> {
    let mut taken = Vec::new();
    for instance in from..=MAX_INSTANCE {
        let ports = Ports { instance };
        match ports.taken() {
            None => return Ok(ports),
            Some(what) => taken.push(format!("{instance}: {what}")),
        }
    }
    bail!(
        "no free PX4 instance in {from}..={MAX_INSTANCE} ({}); stop the other PX4 instances or simulators",
        taken.join("; ")
    )
}

/// A PX4 SITL build: its `bin/px4` and the `etc/` beside `bin/`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Px4Build {
    binary: PathBuf,
    etc: PathBuf,
}

impl Px4Build {
    /// The build whose binary is `binary` (`…/bin/px4`), checked.
    pub fn at(binary: &Path) -> anyhow::Result<Px4Build> {
        let binary = std::path::absolute(binary).unwrap_or_else(|_| binary.to_path_buf());
        if !binary.is_file() {
            bail!(
                "PX4 binary {} not found (give the path of a PX4 SITL build's bin/px4, with --px4 or \
                 {PX4_SITL_BIN_ENV})",
                binary.display()
            );
        }
        let etc = binary
            .parent()
            .and_then(Path::parent)
            .map(|root| root.join("etc"))
            .filter(|etc| etc.join("init.d-posix").join("rcS").is_file())
            .with_context(|| {
                format!(
                    "{} has no etc/init.d-posix/rcS beside its bin/: not a PX4 SITL build",
                    binary.display()
                )
            })?;
        Ok(Px4Build { binary, etc })
    }

    /// Its `bin/px4`.
    pub fn binary(&self) -> &Path {
        &self.binary
    }

    /// The build named by `PX4_SITL_BIN`, if it is set.
    pub fn from_env() -> Option<anyhow::Result<Px4Build>> {
        let path = std::env::var_os(PX4_SITL_BIN_ENV)?;
        Some(
            Px4Build::at(Path::new(&path))
                .with_context(|| format!("{PX4_SITL_BIN_ENV}={}", path.to_string_lossy())),
        )
    }

    /// The client command names of the build (`px4-commander`, …), from its `bin/`.
    fn client_commands(&self) -> anyhow::Result<Vec<String>> {
        let bin = self
            .binary
            .parent()
            .context("the PX4 binary has no directory")?;
        let mut names = Vec::new();
        for entry in std::fs::read_dir(bin).with_context(|| format!("reading {}", bin.display()))? {
            let name = entry?.file_name().to_string_lossy().into_owned();
            if name.starts_with("px4-") && !name.ends_with(".sh") {
                names.push(name);
            }
        }
        names.sort();
        Ok(names)
    }

    /// Starts instance `ports.instance` in `workdir` (made afresh), PX4's output to `workdir/px4.log`:
    /// airframe `none_iris`, `PX4_SIM_SPEED_FACTOR` = `speed_factor`, the home when given. The simulator and
    /// the ground station may hold their ends of the instance's ports already.
    pub fn start(
        &self,
        ports: Ports,
        workdir: &Path,
        speed_factor: f64,
        home: Option<[f64; 3]>,
    ) -> anyhow::Result<Px4Instance> {
        if let Some(what) = ports.taken_for_px4() {
            bail!(
                "PX4 instance {} cannot start: {what} is taken (another PX4 instance, simulator or \
                 ground station?)",
                ports.instance
            );
        }
        // Absolute: PX4 runs in `workdir`, where a relative path to its binary would resolve again.
        let workdir = &std::path::absolute(workdir)
            .with_context(|| format!("PX4 working directory {}", workdir.display()))?;
        let bin = workdir.join("bin");
        std::fs::create_dir_all(&bin).with_context(|| format!("creating {}", bin.display()))?;
        let link = |target: &Path, name: &str| -> anyhow::Result<()> {
            let path = bin.join(name);
            let _ = std::fs::remove_file(&path);
            std::os::unix::fs::symlink(target, &path)
                .with_context(|| format!("linking {} to {}", path.display(), target.display()))
        };
        link(&self.binary, "px4")?;
        for name in self.client_commands()? {
            link(Path::new("px4"), &name)?;
        }
        if let Some(alias) = self.binary.parent().map(|b| b.join("px4-alias.sh"))
            && alias.is_file()
        {
            std::fs::copy(&alias, bin.join("px4-alias.sh"))
                .with_context(|| format!("copying {}", alias.display()))?;
        }
        let mut command = Command::new(bin.join("px4"));
        command
            .current_dir(workdir)
            .arg("-i")
            .arg(ports.instance.to_string())
            .arg("-d")
            .arg(&self.etc)
            .args(["-s", "etc/init.d-posix/rcS"])
            .env("PX4_SYS_AUTOSTART", NONE_IRIS_AIRFRAME.to_string())
            .env("PX4_SIM_SPEED_FACTOR", speed_factor.to_string())
            // PX4's log colours only on a terminal.
            .env("NO_COLOR", "1");
        for (name, value) in ["PX4_HOME_LAT", "PX4_HOME_LON", "PX4_HOME_ALT"]
            .iter()
            .zip(home.into_iter().flatten())
        {
            command.env(name, value.to_string());
        }
        let log = workdir.join("px4.log");
        let process =
            ChildProcess::spawn_group("px4", command, &log, &log)?.with_stop_grace(STOP_GRACE);
        Ok(Px4Instance {
            ports,
            bin,
            workdir: workdir.to_path_buf(),
            process,
        })
    }
}

/// A running PX4 SITL instance; stopped (with the processes of its start-up script) when dropped.
#[derive(Debug)]
pub struct Px4Instance {
    ports: Ports,
    bin: PathBuf,
    workdir: PathBuf,
    process: ChildProcess,
}

impl Px4Instance {
    /// Its ports.
    pub fn ports(&self) -> Ports {
        self.ports
    }

    /// Its working directory (parameters, dataman, `log/*.ulg`, `px4.log`).
    pub fn workdir(&self) -> &Path {
        &self.workdir
    }

    /// What PX4 printed so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(self.process.stdout_log()).unwrap_or_default()
    }

    /// The process, for its PID, signals and exit.
    pub fn process(&mut self) -> &mut ChildProcess {
        &mut self.process
    }

    /// Runs one of PX4's client commands against this instance (`command("commander", ["status"])`) and
    /// returns what it printed.
    pub fn command<I, S>(&self, name: &str, args: I) -> anyhow::Result<String>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        let program = self.bin.join(format!("px4-{name}"));
        let output = Command::new(&program)
            .current_dir(&self.workdir)
            .arg("--instance")
            .arg(self.ports.instance.to_string())
            .args(args)
            .output()
            .with_context(|| format!("running {}", program.display()))?;
        Ok(format!(
            "{}{}",
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        ))
    }

    /// Stops it now (SIGTERM, a grace, SIGKILL; the processes of its start-up script too).
    pub fn stop(&mut self) -> anyhow::Result<()> {
        self.process.stop().map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instance_ports_follow_px4s_scheme() {
        let p = Ports { instance: 3 };
        assert_eq!((p.simulator(), p.api()), (4563, 14543));
        assert_eq!(p.bound_by_px4(), [18573, 14583, 14283, 13033]);
        assert_eq!(p.control_socket(), PathBuf::from("/tmp/px4-sock-3"));
    }

    #[test]
    fn a_taken_port_is_named_and_skipped() {
        let first = free_px4_instance(0).unwrap();
        let _held = UdpSocket::bind((Ipv4Addr::LOCALHOST, first.api())).unwrap();
        assert_eq!(
            first.taken(),
            Some(format!("UDP {}", first.api())),
            "the held API port"
        );
        let next = free_px4_instance(first.instance).unwrap();
        assert!(next.instance > first.instance);
    }

    #[test]
    fn a_missing_or_foreign_binary_is_refused_with_what_to_give() {
        let err = Px4Build::at(Path::new("/no/such/px4"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("not found") && err.contains(PX4_SITL_BIN_ENV),
            "{err}"
        );
        let dir = tempfile::tempdir().unwrap();
        let bin = dir.path().join("bin");
        std::fs::create_dir_all(&bin).unwrap();
        std::fs::write(bin.join("px4"), "").unwrap();
        let err = Px4Build::at(&bin.join("px4")).unwrap_err().to_string();
        assert!(err.contains("not a PX4 SITL build"), "{err}");
    }
}
