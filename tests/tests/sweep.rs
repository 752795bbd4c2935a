//! `hil-gcs sweep`, end to end: the smoke plan on two jobs (its report against its runs, runs.parquet
//! against runs.jsonl), a run replayed alone and the plan flown as two shards (one from `--shard`, one as a
//! Kubernetes Indexed Job pod) giving the same runs bit for bit, merging (out of order, a shard missing, a
//! shard twice), a variation that breaks the firmware, bad plans, and a real single-node Slurm flying the
//! sweep as an array job whose merged report is the local run's. The sweeps fly one at a time: each takes
//! both cores, and the PX4 sweep flown beside the others once missed its hover over the mark (N −0.37 m).

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use end_to_end::slurm::SlurmCluster;
use end_to_end::{Process, binary, fixture, one_flight_at_a_time, workspace_root};
use parquet::file::reader::{FileReader as _, SerializedFileReader};
use parquet::record::Field;
use serde_json::Value;

/// Give-up limit for one `hil-gcs sweep` (wall clock).
const SWEEP_LIMIT: Duration = Duration::from_secs(300);
/// Give-up limit for the Slurm array and its merge.
const SLURM_LIMIT: Duration = Duration::from_secs(300);

/// What a finished `hil-gcs` said.
struct Finished {
    code: i32,
    stdout: String,
    stderr: String,
}

/// Runs `hil-gcs` with `args` (and `env`) in `dir`, logging there.
fn hil_gcs(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Finished {
    let mut command = Command::new(binary("hil-gcs"));
    command.args(args).current_dir(dir);
    command.envs(env.iter().copied());
    let mut process = Process::spawn("hil-gcs", command, dir);
    let status = process
        .wait_timeout(SWEEP_LIMIT)
        .unwrap_or_else(|| panic!("hil-gcs {args:?} did not finish\n{}", process.logs()));
    Finished {
        code: status.code().unwrap_or(-1),
        stdout: process.stdout(),
        stderr: process.stderr(),
    }
}

/// The smoke plan's path as every sweep here names it (it is in the replay commands and the reports).
fn smoke_plan() -> String {
    fixture("sweeps/smoke.toml").display().to_string()
}

/// The smoke plan flown once on two jobs, shared by the tests that compare against it: its directory.
fn local_smoke() -> &'static Path {
    static LOCAL: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, out) = LOCAL.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("local");
        let plan = smoke_plan();
        let done = hil_gcs(
            dir.path(),
            &["sweep", &plan, "--out", "local", "--jobs", "2"],
            &[],
        );
        assert_eq!(
            done.code, 0,
            "the smoke sweep passes\n{}\n{}",
            done.stdout, done.stderr
        );
        (dir, out)
    });
    out
}

/// The runs of a `runs.jsonl`.
fn runs(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("runs.jsonl"))
        .unwrap_or_else(|e| panic!("{}/runs.jsonl: {e}", dir.display()))
        .lines()
        .map(|line| serde_json::from_str(line).expect("a run is JSON"))
        .collect()
}

/// The runs without their wall time (the only value two flights of a run may differ in).
fn runs_flown(dir: &Path) -> Vec<Value> {
    let mut runs = runs(dir);
    for run in &mut runs {
        run.as_object_mut().unwrap().remove("wall_s");
    }
    runs
}

/// `sweep.json`.
fn report(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("sweep.json"))
        .unwrap_or_else(|e| panic!("{}/sweep.json: {e}", dir.display()));
    serde_json::from_str(&text).expect("sweep.json is JSON")
}

/// `sweep.json` without how its runs were flown (jobs, wall time, memory).
fn report_judged(dir: &Path) -> Value {
    let mut report = report(dir);
    report.as_object_mut().unwrap().remove("timing");
    report
}

/// The `p`-th percentile of sorted values, linear between neighbours (numpy's default).
fn percentile(sorted: &[f64], p: f64) -> f64 {
    let rank = p / 100.0 * (sorted.len() - 1) as f64;
    let (low, high) = (rank.floor() as usize, rank.ceil() as usize);
    sorted[low] + (sorted[high] - sorted[low]) * (rank - low as f64)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * b.abs().max(1.0)
}

#[test]
fn a_small_sweep_on_two_jobs_reports_what_its_runs_say() {
    let _flight = one_flight_at_a_time();
    let out = local_smoke();
    let runs = runs(out);
    let report = report(out);
    assert!(runs.len() >= 8, "the smoke plan has at least 8 runs");
    let indices: Vec<u64> = runs.iter().map(|r| r["run"].as_u64().unwrap()).collect();
    assert_eq!(indices, (0..runs.len() as u64).collect::<Vec<_>>());
    assert_eq!(report["runs"], runs.len());
    assert_eq!(report["timing"]["jobs"], 2);
    let passed = runs.iter().filter(|r| r["pass"] == true).count();
    assert_eq!(report["passed"], passed);
    assert_eq!(report["pass"], true);

    // Every metric's pass count and percentiles, from the runs.
    let metrics = report["metrics"].as_array().unwrap();
    assert!(!metrics.is_empty());
    for stats in metrics {
        let name = stats["metric"].as_str().unwrap();
        let rows: Vec<&Value> = runs
            .iter()
            .filter_map(|r| {
                r["experiments"]
                    .as_array()?
                    .iter()
                    .find(|m| m["metric"] == name)
            })
            .collect();
        assert_eq!(stats["runs"], rows.len(), "{name}");
        assert_eq!(
            stats["passed"],
            rows.iter().filter(|m| m["pass"] == true).count(),
            "{name}"
        );
        let mut values: Vec<f64> = rows.iter().filter_map(|m| m["value"].as_f64()).collect();
        values.sort_by(f64::total_cmp);
        for (key, expected) in [
            ("p50", percentile(&values, 50.0)),
            ("p95", percentile(&values, 95.0)),
            ("max", *values.last().unwrap()),
        ] {
            let found = stats[key].as_f64().unwrap();
            assert!(close(found, expected), "{name} {key}: {found} ≠ {expected}");
        }
    }
    // Every check's pass count: runs whose every row of it passed.
    for stats in report["checks"].as_array().unwrap() {
        let name = &stats["check"];
        let passed = runs
            .iter()
            .filter(|r| {
                let rows: Vec<&Value> = r["checks"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter(|c| &c["check"] == name)
                    .collect();
                !rows.is_empty() && rows.iter().all(|c| c["pass"] == true)
            })
            .count();
        assert_eq!(stats["passed"], passed, "check {name}");
    }

    // runs.parquet holds the same runs, a row each.
    let parquet = SerializedFileReader::new(File::open(out.join("runs.parquet")).unwrap()).unwrap();
    let rows: Vec<_> = parquet
        .get_row_iter(None)
        .unwrap()
        .map(|r| r.unwrap())
        .collect();
    assert_eq!(rows.len(), runs.len());
    for (row, run) in rows.iter().zip(&runs) {
        let columns: BTreeMap<&str, &Field> = row
            .get_column_iter()
            .map(|(n, f)| (n.as_str(), f))
            .collect();
        assert_eq!(columns["run"], &Field::Long(run["run"].as_i64().unwrap()));
        assert_eq!(columns["pass"], &Field::Bool(run["pass"] == true));
        let hover = run["experiments"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["metric"] == "hover_error_max")
            .unwrap();
        assert_eq!(
            columns["hover_error_max"],
            &Field::Double(hover["value"].as_f64().unwrap())
        );
        assert_eq!(
            columns["mass_percent"],
            &Field::Double(run["variations"]["mass-percent"].as_f64().unwrap())
        );
        assert_eq!(
            columns["replay"],
            &Field::Str(run["replay"].as_str().unwrap().to_string())
        );
    }

    // The figures exist, and sweep.md gives the worst runs' replay commands.
    let plots = report["plots"].as_array().unwrap();
    assert!(
        plots.iter().any(|p| p == "plots/hover_error_max.png"),
        "{plots:?}"
    );
    for plot in plots {
        let bytes = std::fs::read(out.join(plot.as_str().unwrap())).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG") || bytes.starts_with(b"<svg"),
            "{plot}"
        );
    }
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    assert!(md.contains("**Verdict: PASS**"), "{md}");
    for worst in report["worst"].as_array().unwrap() {
        assert!(md.contains(worst["replay"].as_str().unwrap()), "{md}");
    }
}

#[test]
fn a_replayed_run_and_the_shards_of_the_plan_fly_the_same_runs_bit_for_bit() {
    let _flight = one_flight_at_a_time();
    let local = local_smoke();
    let flown = runs_flown(local);
    let dir = tempfile::tempdir().unwrap();

    // The replay command of a run, as runs.jsonl gives it, with the workspace's hil-gcs.
    let run = &runs(local)[5];
    let replay = run["replay"].as_str().unwrap();
    let args: Vec<&str> = replay.split_whitespace().collect();
    assert_eq!(args[0], "hil-gcs", "{replay}");
    let done = hil_gcs(dir.path(), &args[1..], &[]);
    assert!(done.code == 0 || done.code == 1, "{}", done.stderr);
    let replayed = runs_flown(&dir.path().join("replay-5"));
    assert_eq!(
        replayed,
        [flown[5].clone()],
        "run 5 alone is run 5 of the sweep"
    );
    assert!(done.stdout.contains("run 5 (seed"), "{}", done.stdout);
    assert!(dir.path().join("replay-5/summary.md").is_file());

    // Two shards, one from --shard, one as pod 1 of a Kubernetes Indexed Job, each on one job.
    let plan = smoke_plan();
    let shard_0 = std::thread::scope(|scope| {
        let zero = scope.spawn(|| {
            hil_gcs(
                dir.path(),
                &[
                    "sweep", &plan, "--shard", "0/2", "--jobs", "1", "--out", "a",
                ],
                &[],
            )
        });
        let one = hil_gcs(
            dir.path(),
            &["sweep", &plan, "--shards", "2", "--jobs", "1", "--out", "b"],
            &[("JOB_COMPLETION_INDEX", "1")],
        );
        assert!(one.code == 0 || one.code == 1, "{}", one.stderr);
        zero.join().unwrap()
    });
    assert!(shard_0.code == 0 || shard_0.code == 1, "{}", shard_0.stderr);
    assert_eq!(report(&dir.path().join("b"))["shard"]["index"], 1);

    // Merged out of order, they are the unsharded sweep.
    let merged = hil_gcs(
        dir.path(),
        &["sweep", "merge", "b", "a", "--out", "merged"],
        &[],
    );
    assert_eq!(merged.code, 0, "{}\n{}", merged.stdout, merged.stderr);
    let merged_dir = dir.path().join("merged");
    assert_eq!(runs_flown(&merged_dir), flown);
    assert_eq!(report_judged(&merged_dir), report_judged(local));
    assert!(merged_dir.join("runs.parquet").is_file());

    // A shard missing is named; a shard twice is refused.
    let missing = hil_gcs(dir.path(), &["sweep", "merge", "b", "--out", "m1"], &[]);
    assert_eq!(missing.code, 2, "{}", missing.stdout);
    assert!(
        missing
            .stderr
            .contains("shard 0/2 (runs 0, 2, 4, 6) of 2 missing"),
        "{}",
        missing.stderr
    );
    let twice = hil_gcs(
        dir.path(),
        &["sweep", "merge", "a", "b", "a", "--out", "m2"],
        &[],
    );
    assert_eq!(twice.code, 2, "{}", twice.stdout);
    assert!(
        twice.stderr.contains("shard 0/2 given twice"),
        "{}",
        twice.stderr
    );
    assert!(!dir.path().join("m1").exists() && !dir.path().join("m2").exists());
}

#[test]
fn a_variation_that_breaks_the_firmware_fails_the_sweep_and_names_the_runs() {
    let _flight = one_flight_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let plan = fixture("sweeps/weak-motor.toml").display().to_string();
    let done = hil_gcs(dir.path(), &["sweep", &plan, "--out", "weak"], &[]);
    assert_eq!(
        done.code, 1,
        "a failed sweep exits 1\n{}\n{}",
        done.stdout, done.stderr
    );
    assert!(
        done.stdout.contains("sweep verdict: FAIL"),
        "{}",
        done.stdout
    );
    let out = dir.path().join("weak");
    let runs = runs(&out);
    let report = report(&out);
    assert!(runs.len() >= 2);
    assert!(
        runs.iter().all(|r| r["pass"] == false),
        "one motor at 35 % must break every run"
    );
    assert_eq!(report["pass"], false);
    assert_eq!(report["passed"], 0);
    let criterion = &report["criteria"][0];
    assert_eq!(criterion["pass"], false, "{criterion}");
    let worst = report["worst"].as_array().unwrap();
    assert_eq!(worst.len(), runs.len());
    for w in worst {
        assert_eq!(w["pass"], false);
        assert!(w["why"].as_str().is_some_and(|why| !why.is_empty()), "{w}");
        assert!(
            done.stdout.contains(w["replay"].as_str().unwrap()),
            "{}",
            done.stdout
        );
    }
    for run in &runs {
        assert_eq!(run["variations"]["weak-motor-thrust"], 0.35);
    }
}

#[test]
fn bad_plans_are_refused_with_the_key_named() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "unknown-key.toml",
            "seeds = [0]\nfrobnicate = 3\n",
            "unknown field `frobnicate`",
        ),
        (
            "empty-range.toml",
            "seeds = { first = 5, count = 0 }\n",
            "`seeds.count`: empty range",
        ),
        (
            "empty-uniform.toml",
            "seeds = [0]\n[variations]\nwind-speed-m-s = { uniform = [3.0, 3.0] }\n",
            "`variations.wind-speed-m-s.uniform`: empty range",
        ),
        (
            "negative-mass.toml",
            "seeds = [0]\n[variations]\nmass-percent = [0.0, -150.0]\n",
            "`variations.mass-percent[1]`: -150 is outside -50..=100 (a factor of -0.5",
        ),
        (
            "unknown-variation.toml",
            "seeds = [0]\n[variations]\nmass-pct = 3\n",
            "`variations.mass-pct`: unknown variation",
        ),
    ];
    for (name, text, expected) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let done = hil_gcs(dir.path(), &["sweep", name, "--out", "never"], &[]);
        assert_eq!(done.code, 2, "{name}: {}", done.stderr);
        assert!(
            done.stderr.contains(expected) && done.stderr.contains(name),
            "{name}: expected `{expected}` in\n{}",
            done.stderr
        );
    }
    assert!(
        !dir.path().join("never").exists(),
        "nothing is written for a bad plan"
    );
}

#[test]
fn a_single_node_slurm_flies_the_sweep_as_an_array_job_and_its_merge_is_the_local_run() {
    let _flight = one_flight_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let cluster_dir = dir.path().join("slurm");
    std::fs::create_dir_all(&cluster_dir).unwrap();
    let mut cluster = match SlurmCluster::start(&cluster_dir) {
        Ok(cluster) => cluster,
        Err(why) => {
            eprintln!("a_single_node_slurm_…: skipped — {why}");
            return;
        }
    };
    let local = local_smoke();
    let out = dir.path().join("out");
    let submitted = cluster
        .command(workspace_root().join("deploy/slurm/submit.sh"))
        .args([smoke_plan().as_str(), out.to_str().unwrap(), "2", "1"])
        .env("HIL_GCS", binary("hil-gcs"))
        .output()
        .expect("running deploy/slurm/submit.sh");
    let stdout = String::from_utf8_lossy(&submitted.stdout).to_string();
    assert!(
        submitted.status.success(),
        "submit.sh: {stdout}{}\n{}",
        String::from_utf8_lossy(&submitted.stderr),
        cluster.logs()
    );
    let id = |what: &str| {
        stdout
            .lines()
            .find_map(|l| l.strip_prefix(what))
            .unwrap_or_else(|| panic!("no `{what}` in {stdout}"))
            .trim()
            .to_string()
    };
    let (array, merge) = (id("array "), id("merge "));
    let states = cluster.wait_for(&[&array, &merge], SLURM_LIMIT);
    let log = |name: &str| std::fs::read_to_string(out.join("logs").join(name)).unwrap_or_default();
    let context = format!(
        "{states:?}\n--- shard 0 ---\n{}\n--- shard 1 ---\n{}\n--- merge ---\n{}\n{}",
        log("shard-0.log"),
        log("shard-1.log"),
        log("merge.log"),
        cluster.logs()
    );
    assert_eq!(states.len(), 3, "two array tasks and the merge: {context}");
    assert!(
        states.iter().all(|s| s.ends_with(" COMPLETED")),
        "{context}"
    );
    for shard in 0..2 {
        let report = report(&out.join(format!("shard-{shard}")));
        assert_eq!(report["shard"]["index"], shard, "{context}");
        assert_eq!(report["shard"]["count"], 2, "{context}");
    }
    let merged = out.join("merged");
    assert_eq!(runs_flown(&merged), runs_flown(local), "{context}");
    assert_eq!(report_judged(&merged), report_judged(local), "{context}");
}

#[test]
fn px4_sitl_flies_a_sweep_one_instance_per_job() {
    let _flight = one_flight_at_a_time();
    let test = "px4_sitl_flies_a_sweep_one_instance_per_job";
    let Some(build) = end_to_end::px4::build(test) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let plan = fixture("sweeps/px4-hover.toml").display().to_string();
    let px4 = build.binary().display().to_string();
    let done = hil_gcs(
        dir.path(),
        &["sweep", &plan, "--out", "px4", "--jobs", "2"],
        &[(gcs_cli::PX4_SITL_BIN_ENV, &px4)],
    );
    let out = dir.path().join("px4");
    let runs = runs(&out);
    let context = format!("{}\n{}", done.stdout, done.stderr);
    // PX4 flies in wall-clock time at its speed factor: how well it hovers depends on the machine's load,
    // so this asserts that every run was flown and judged, and that the exit status follows the verdict.
    let verdict = report(&out)["pass"] == true;
    assert_eq!(done.code, if verdict { 0 } else { 1 }, "{context}");
    assert_eq!(runs.len(), 2, "{context}");
    for run in &runs {
        assert!(run["sim_s"].as_f64().unwrap() > 20.0, "{run}");
        let metrics = run["experiments"].as_array().unwrap();
        assert_eq!(metrics.len(), 2, "{run}");
        assert!(
            metrics.iter().all(|m| m["value"].is_f64()),
            "the hover was flown: {run}"
        );
        assert_eq!(run["notes"], serde_json::json!([]), "{run}");
    }
    // Each job had a PX4 instance of its own, each with its own working directory and log.
    let workdirs: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("px4-"))
        .collect();
    assert_eq!(workdirs.len(), 2, "{context}");
    for workdir in &workdirs {
        assert!(workdir.path().join("px4.log").is_file(), "{context}");
    }
    assert_eq!(report(&out)["plan"]["firmware"], format!("px4 {px4}"));
}
