//! A real single-node Slurm for the end-to-end tests: Debian's `slurm-wlm` and `munge` (installed with
//! apt-get when missing), and `munged`, `slurmctld` and `slurmd` started in the foreground as the test's
//! children on a scratch directory of their own — their own munge key and socket, state, spool and logs, and
//! free loopback ports — so nothing of a system Slurm is used or touched. The daemons are stopped by PID
//! when the cluster is dropped.
//!
//! Only root can run it (slurmd runs jobs as their owner, and the apt install needs root): anyone else gets
//! `Err(why)` from [`SlurmCluster::start`], for the test to say it skipped.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use rand::RngCore as _;

use crate::{Process, free_tcp_port, on_path};

/// How long the node gets to say `idle` after the daemons start.
const NODE_UP_LIMIT: Duration = Duration::from_secs(60);
/// The programs the cluster needs, with their Debian package.
const PROGRAMS: [(&str, &str); 6] = [
    ("munged", "munge"),
    ("munge", "munge"),
    ("slurmctld", "slurmctld"),
    ("slurmd", "slurmd"),
    ("sbatch", "slurm-client"),
    ("squeue", "slurm-client"),
];

/// A running single-node cluster (fields drop in order: slurmd, slurmctld, then munged).
pub struct SlurmCluster {
    slurmd: Process,
    slurmctld: Process,
    munged: Process,
    conf: PathBuf,
    dir: PathBuf,
}

/// Whether this process runs as root.
fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

/// Installs `slurm-wlm` and `munge` with apt-get unless every program is on `PATH`.
fn install() {
    let sbin_path = format!(
        "{}:/usr/sbin:/sbin",
        std::env::var("PATH").unwrap_or_default()
    );
    // The daemons live in /usr/sbin, which the PATH of a non-login root shell may lack.
    let found = |program: &str| on_path(program) || Path::new("/usr/sbin").join(program).is_file();
    if PROGRAMS.iter().all(|(program, _)| found(program)) {
        return;
    }
    eprintln!("slurm: installing slurm-wlm and munge with apt-get");
    let run = |args: &[&str]| {
        let output = Command::new("apt-get")
            .args(args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .env("PATH", &sbin_path)
            .output()
            .unwrap_or_else(|e| panic!("running apt-get {args:?}: {e}"));
        assert!(
            output.status.success(),
            "apt-get {args:?} failed ({}):\n{}{}",
            output.status,
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        );
    };
    run(&["update", "-qq"]);
    run(&["install", "-y", "-qq", "slurm-wlm", "munge"]);
    for (program, package) in PROGRAMS {
        assert!(
            found(program),
            "{program} missing after installing {package}"
        );
    }
}

/// `program` by its full path when it is a daemon in /usr/sbin off `PATH`.
fn program(name: &str) -> PathBuf {
    let sbin = Path::new("/usr/sbin").join(name);
    if !on_path(name) && sbin.is_file() {
        sbin
    } else {
        PathBuf::from(name)
    }
}

impl SlurmCluster {
    /// Installs (when needed) and starts the cluster in `dir` (a fresh scratch directory), logs there too;
    /// `Err(why)` when it cannot run here (not root).
    pub fn start(dir: &Path) -> Result<SlurmCluster, String> {
        if !is_root() {
            return Err("not root: slurmd and apt-get need root".to_string());
        }
        install();
        let dir = dir.to_path_buf();
        // munged wants its socket's directory searchable by all and its key private to its user.
        set_mode(&dir, 0o755);
        let key = dir.join("munge.key");
        let mut bytes = [0_u8; 1024];
        rand::rng().fill_bytes(&mut bytes);
        std::fs::write(&key, bytes).expect("writing the munge key");
        set_mode(&key, 0o400);
        let socket = dir.join("munge.socket");
        let mut munged = Command::new(program("munged"));
        munged
            .arg("--foreground")
            .arg(format!("--socket={}", socket.display()))
            .arg(format!("--key-file={}", key.display()))
            .arg(format!("--pid-file={}", dir.join("munged.pid").display()))
            .arg(format!("--log-file={}", dir.join("munged.log").display()))
            .arg(format!("--seed-file={}", dir.join("munged.seed").display()));
        let mut munged = Process::spawn("munged", munged, &dir);
        wait_until(Duration::from_secs(20), "munged's socket", || {
            assert!(munged.is_running(), "munged exited\n{}", munged.logs());
            socket.exists()
        });

        let host = String::from_utf8(
            Command::new("hostname")
                .arg("-s")
                .output()
                .expect("hostname -s")
                .stdout,
        )
        .expect("a UTF-8 host name")
        .trim()
        .to_string();
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        for sub in ["state", "spool"] {
            std::fs::create_dir_all(dir.join(sub)).expect("creating Slurm's directories");
        }
        let conf = dir.join("slurm.conf");
        let at = |name: &str| dir.join(name).display().to_string();
        let text = format!(
            "ClusterName=hiltest\n\
             SlurmctldHost={host}\n\
             SlurmctldPort={ctld_port}\n\
             SlurmdPort={slurmd_port}\n\
             SlurmUser=root\n\
             SlurmdUser=root\n\
             AuthType=auth/munge\n\
             CredType=cred/munge\n\
             AuthInfo=socket={socket}\n\
             ProctrackType=proctrack/linuxproc\n\
             TaskPlugin=task/none\n\
             JobAcctGatherType=jobacct_gather/none\n\
             SelectType=select/cons_tres\n\
             SelectTypeParameters=CR_Core\n\
             ReturnToService=2\n\
             MpiDefault=none\n\
             StateSaveLocation={state}\n\
             SlurmdSpoolDir={spool}\n\
             SlurmctldPidFile={ctld_pid}\n\
             SlurmdPidFile={slurmd_pid}\n\
             SlurmctldLogFile={ctld_log}\n\
             SlurmdLogFile={slurmd_log}\n\
             NodeName={host} CPUs={cpus} State=UNKNOWN\n\
             PartitionName=sweep Nodes={host} Default=YES MaxTime=INFINITE State=UP\n",
            ctld_port = free_tcp_port(),
            slurmd_port = free_tcp_port(),
            socket = socket.display(),
            state = at("state"),
            spool = at("spool"),
            ctld_pid = at("slurmctld.pid"),
            slurmd_pid = at("slurmd.pid"),
            ctld_log = at("slurmctld.log"),
            slurmd_log = at("slurmd.log"),
        );
        std::fs::write(&conf, text).expect("writing slurm.conf");
        let daemon = |name: &str| {
            let mut command = Command::new(program(name));
            command
                .arg("-D")
                .arg("-f")
                .arg(&conf)
                .env("SLURM_CONF", &conf);
            Process::spawn(name, command, &dir)
        };
        let slurmctld = daemon("slurmctld");
        let slurmd = daemon("slurmd");
        let mut cluster = SlurmCluster {
            slurmd,
            slurmctld,
            munged,
            conf,
            dir,
        };
        wait_until(NODE_UP_LIMIT, "the node idle in sinfo", || {
            cluster.check_daemons();
            let out = cluster.run("sinfo", &["-h", "-o", "%T"]);
            String::from_utf8_lossy(&out.stdout).trim() == "idle"
        });
        Ok(cluster)
    }

    /// Panics, with their logs, when a daemon has exited.
    fn check_daemons(&mut self) {
        for daemon in [&mut self.munged, &mut self.slurmctld, &mut self.slurmd] {
            assert!(
                daemon.is_running(),
                "a Slurm daemon exited\n{}",
                daemon.logs()
            );
        }
    }

    /// A command of the cluster's client tools (`sbatch`, `squeue`, a script calling them): `SLURM_CONF`
    /// set.
    pub fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut command = Command::new(program);
        command.env("SLURM_CONF", &self.conf);
        command
    }

    fn run(&self, program: &str, args: &[&str]) -> Output {
        self.command(program)
            .args(args)
            .output()
            .unwrap_or_else(|e| panic!("running {program}: {e}"))
    }

    /// Waits up to `limit` until none of `jobs` is queued or running; returns each job's (and array
    /// task's) final `JobState`, as `scontrol` says.
    pub fn wait_for(&mut self, jobs: &[&str], limit: Duration) -> Vec<String> {
        let list = jobs.join(",");
        wait_until(limit, &format!("Slurm jobs {list} to end"), || {
            self.check_daemons();
            let out = self.run("squeue", &["-h", "-j", &list, "-o", "%i %T"]);
            out.status.success() && String::from_utf8_lossy(&out.stdout).trim().is_empty()
        });
        let mut states = Vec::new();
        for job in jobs {
            let out = self.run("scontrol", &["-o", "show", "job", job]);
            states.extend(
                String::from_utf8_lossy(&out.stdout)
                    .lines()
                    .filter_map(|line| {
                        let field = |name: &str| {
                            line.split_whitespace()
                                .find_map(|f| f.strip_prefix(name))
                                .unwrap_or("?")
                                .to_string()
                        };
                        line.contains("JobState=")
                            .then(|| format!("{} {}", field("JobId="), field("JobState=")))
                    }),
            );
        }
        states
    }

    /// The daemons' log files, for assertion messages.
    pub fn logs(&self) -> String {
        ["slurmctld.log", "slurmd.log"]
            .iter()
            .map(|name| {
                let text = std::fs::read_to_string(self.dir.join(name)).unwrap_or_default();
                let tail: Vec<&str> = text.lines().rev().take(30).collect();
                let tail: Vec<&str> = tail.into_iter().rev().collect();
                format!("--- {name} ---\n{}", tail.join("\n"))
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

fn set_mode(path: &Path, mode: u32) {
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode))
        .unwrap_or_else(|e| panic!("chmod {mode:o} {}: {e}", path.display()));
}

/// Polls `ready` every 200 ms until it holds; panics naming `what` after `limit`.
fn wait_until(limit: Duration, what: &str, mut ready: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ready() {
        assert!(start.elapsed() < limit, "no {what} within {limit:?}");
        std::thread::sleep(Duration::from_millis(200));
    }
}
