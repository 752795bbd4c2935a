//! `hil-gcs bench`, the main job, end to end: the simulator and the reference firmware over UDP loopback
//! (sensor noise, vibration, camera latency and light gusts on), every check and experiment, the report.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use end_to_end::{
    Process, binary, fixture, number, on_path, one_flight_at_a_time, run_bench, run_python,
    script_result, strings,
};
use serde_json::Value;

/// Seeds whose flights must meet the paper's bounds (issue: the paper's bounds for 20 different seeds).
const SEEDS: std::ops::RangeInclusive<u64> = 0..=19;
/// Give-up limit for one bench run (wall clock).
const BENCH_LIMIT: Duration = Duration::from_secs(240);

/// Runs `hil-gcs bench` on iris-x with `args` into `out`; its exit code and its summary.json.
fn bench(out: &Path, args: &[&str]) -> (i32, Value) {
    let airframe = fixture("airframes/iris-x.toml").display().to_string();
    let args = [&["--airframe", airframe.as_str()], args].concat();
    let run = run_bench(out, &args, BENCH_LIMIT);
    progress_is_plain_lines(&run.process.stdout());
    (run.code, run.summary().clone())
}

/// Its stdout is not a terminal: the progress is one plain line per step, in the bench's order, before the
/// tables, and nothing it printed has an ANSI escape.
fn progress_is_plain_lines(stdout: &str) {
    let steps = [
        "experiment hover",
        "experiment track",
        "experiment attitude",
        "experiment altitude",
        "check attitude",
        "check altitude",
        "check position",
    ];
    let lines: Vec<&str> = stdout.lines().filter(|l| l.starts_with('[')).collect();
    assert_eq!(lines.len(), steps.len(), "{stdout}");
    for (i, (line, step)) in lines.iter().zip(steps).enumerate() {
        let prefix = format!("[{}/{}] {step}: ", i + 1, steps.len());
        assert!(
            line.starts_with(&prefix),
            "{line} is not {prefix}…\n{stdout}"
        );
    }
    assert!(
        !stdout.contains('\u{1b}'),
        "ANSI codes on stdout:\n{stdout}"
    );
}

/// A metric's value (NaN when the experiment could not measure it).
fn experiment_value(summary: &Value, metric: &str) -> f64 {
    summary["experiments"]
        .as_array()
        .expect("experiments array")
        .iter()
        .find(|e| e["metric"] == metric)
        .unwrap_or_else(|| panic!("metric {metric} missing"))["value"]
        .as_f64()
        .unwrap_or(f64::NAN)
}

/// The failed checks' failing rows and the failed experiments, for assertion messages.
fn failures(summary: &Value) -> String {
    let mut lines = Vec::new();
    for check in summary["checks"].as_array().into_iter().flatten() {
        for row in check["rows"].as_array().into_iter().flatten() {
            if row["pass"] != true {
                lines.push(format!("check {}: {row}", check["name"]));
            }
        }
        for note in check["notes"].as_array().into_iter().flatten() {
            lines.push(format!("check {} note: {note}", check["name"]));
        }
    }
    for experiment in summary["experiments"].as_array().into_iter().flatten() {
        if experiment["pass"] != true {
            lines.push(format!("experiment: {experiment}"));
        }
    }
    lines.push(format!("recording: {}", summary["recording"]));
    lines.join("\n")
}

/// The paper's bounds, from the simulator's truth, for 20 seeds (noise, vibration, camera latency and
/// gusts drawn anew each time), and every held-perturbation check passing. Seeds 0–2 fly the bench as a
/// user does (simulator and firmware as processes over UDP loopback; the bench's verdict is a pass, the
/// report of seed 0 opens); all 20 fly as a sweep of the same server, firmware and ground station in one
/// process (`hil-gcs sweep`, the bench's world and bounds), where each run's record must pass.
#[test]
fn every_check_and_experiment_passes_for_twenty_seeds() {
    let _flight = one_flight_at_a_time();
    let dir = tempfile::tempdir().expect("temp dir");
    println!("seed  {}  checks", COLUMNS.join("  "));
    for seed in BENCH_SEEDS {
        let out = dir.path().join(format!("seed-{seed}"));
        let (code, summary) = bench(&out, &["--seed", &seed.to_string()]);
        let values: Vec<String> = COLUMNS
            .iter()
            .map(|m| format!("{:.3}", experiment_value(&summary, m)))
            .collect();
        let checks: Vec<String> = summary["checks"]
            .as_array()
            .expect("checks")
            .iter()
            .map(|c| {
                format!(
                    "{}:{}",
                    c["name"].as_str().unwrap_or("?"),
                    if c["pass"] == true { "pass" } else { "FAIL" }
                )
            })
            .collect();
        println!("{seed:>4}  {}  {}", values.join("  "), checks.join(" "));
        for experiment in summary["experiments"].as_array().expect("experiments") {
            let (value, bound) = (experiment["value"].as_f64(), experiment["bound"].as_f64());
            assert!(
                experiment["pass"] == true && value.zip(bound).is_some_and(|(v, b)| v < b),
                "seed {seed}: {experiment}\n{}",
                failures(&summary)
            );
        }
        for check in summary["checks"].as_array().expect("checks") {
            assert_eq!(
                check["pass"],
                true,
                "seed {seed}: check {}\n{}",
                check["name"],
                failures(&summary)
            );
        }
        assert_eq!(
            (code, &summary["pass"]),
            (0, &Value::Bool(true)),
            "seed {seed}: the verdict\n{}",
            failures(&summary)
        );
        if seed == *BENCH_SEEDS.start() {
            report_opens(&out, &summary);
        }
    }
    every_seed_passes_in_process(dir.path());
}

/// The cross-process bench's seeds.
const BENCH_SEEDS: std::ops::RangeInclusive<u64> = 0..=2;
/// The experiment metrics printed per seed.
const COLUMNS: [&str; 6] = [
    "roll_step_error_max",
    "pitch_step_error_max",
    "yaw_step_error_max",
    "altitude_error_max",
    "hover_error_max",
    "track_error_max",
];

/// [`SEEDS`] flown by `hil-gcs sweep` (a plan of the seeds alone, on two jobs, the bench's airframe):
/// every run's checks and experiments pass.
fn every_seed_passes_in_process(dir: &Path) {
    let plan = dir.join("seeds.toml");
    std::fs::write(
        &plan,
        format!(
            "description = \"the bench for seeds {first}–{last}\"\n\
             seeds = {{ first = {first}, count = {count} }}\n\
             [criteria]\npass-rate = 1.0\n",
            first = SEEDS.start(),
            last = SEEDS.end(),
            count = SEEDS.end() - SEEDS.start() + 1,
        ),
    )
    .expect("the plan written");
    let out = dir.join("sweep");
    let mut command = Command::new(binary("hil-gcs"));
    command
        .arg("sweep")
        .arg(&plan)
        .arg("--out")
        .arg(&out)
        .args(["--jobs", "2"]);
    let mut process = Process::spawn("hil-gcs-sweep", command, dir);
    let status = process
        .wait_timeout(BENCH_LIMIT)
        .unwrap_or_else(|| panic!("hil-gcs sweep did not finish\n{}", process.logs()));
    let runs: Vec<Value> = std::fs::read_to_string(out.join("runs.jsonl"))
        .unwrap_or_else(|e| panic!("no runs.jsonl ({e})\n{}", process.logs()))
        .lines()
        .map(|line| serde_json::from_str(line).expect("a run is JSON"))
        .collect();
    let seeds: Vec<u64> = runs.iter().filter_map(|r| r["seed"].as_u64()).collect();
    assert_eq!(seeds, SEEDS.collect::<Vec<_>>(), "one run per seed");
    for run in &runs {
        let metric = |name: &str| {
            run["experiments"]
                .as_array()
                .expect("experiments")
                .iter()
                .find(|m| m["metric"] == name)
                .and_then(|m| m["value"].as_f64())
                .map_or("—".to_string(), |v| format!("{v:.3}"))
        };
        let values: Vec<String> = COLUMNS.iter().map(|m| metric(m)).collect();
        println!("{:>4}  {}  (in process)", run["seed"], values.join("  "));
        assert_eq!(run["pass"], true, "seed {}: {run:#}", run["seed"]);
    }
    assert!(
        status.success(),
        "the sweep's verdict\n{}\n{}",
        process.stdout(),
        process.stderr()
    );
}

/// The report's figures: one per experiment, one per check.
const FIGURES: [&str; 7] = [
    "hover",
    "track",
    "attitude",
    "altitude",
    "check-attitude",
    "check-altitude",
    "check-position",
];

/// The report's files: the markdown embeds the plots, the PNGs and SVGs are real images, the recording was
/// read back by the bench.
fn report_opens(out: &Path, summary: &Value) {
    let markdown = std::fs::read_to_string(out.join("summary.md")).expect("summary.md");
    for name in FIGURES {
        let png = std::fs::read(out.join(format!("{name}.png"))).expect("png written");
        assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "{name}.png is a PNG");
        let svg = std::fs::read_to_string(out.join(format!("{name}.svg"))).expect("svg written");
        assert!(svg.contains("<svg") && svg.contains("</svg>"), "{name}.svg");
        assert!(
            markdown.contains(&format!("{name}.png")),
            "summary.md embeds {name}.png"
        );
    }
    let recording = &summary["recording"];
    assert!(recording["error"].is_null(), "recording: {recording}");
    assert!(
        recording["messages"].as_u64().unwrap_or(0) > 10_000,
        "{recording}"
    );
    assert!(out.join("run.mcap").metadata().expect("run.mcap").len() > 0);
}

/// A check of `summary` by name, asserted to have failed.
fn failed_check<'a>(summary: &'a Value, name: &str) -> &'a Value {
    let failed = summary["checks"]
        .as_array()
        .expect("checks")
        .iter()
        .find(|c| c["name"] == name)
        .unwrap_or_else(|| panic!("check {name} missing"));
    assert_eq!(failed["pass"], false, "{failed:#}");
    failed
}

/// The rows of `check` for perturbations starting with `perturbation` and signals starting with `signal`.
fn rows<'a>(check: &'a Value, perturbation: &str, signal: &str) -> Vec<&'a Value> {
    let rows: Vec<&Value> = check["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .filter(|r| {
            r["perturbation"]
                .as_str()
                .is_some_and(|p| p.starts_with(perturbation))
                && r["signal"].as_str().is_some_and(|s| s.starts_with(signal))
        })
        .collect();
    assert!(
        !rows.is_empty(),
        "no rows {perturbation} / {signal} in {check:#}"
    );
    rows
}

/// Runs the bench against a deliberately broken reference firmware (extra `args`): the verdict is a
/// failure and the report's tables show it. Returns the summary.
fn bench_broken(name: &str, args: &[&str]) -> Value {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join(name);
    let (code, summary) = bench(&out, args);
    assert_eq!(code, 1, "the verdict is a failure: {summary:#}");
    assert_eq!(summary["pass"], false);
    let markdown = std::fs::read_to_string(out.join("summary.md")).expect("summary.md");
    assert!(markdown.contains("FAIL"), "the table shows the failures");
    let first = markdown
        .find("**First failure:**")
        .expect("summary.md names the first failure");
    assert!(
        first < markdown.find("## ").unwrap_or(markdown.len()),
        "the first failure is at the top"
    );
    // A failing run has its figures, as a passing one does.
    for figure in FIGURES {
        let png = out.join(format!("{figure}.png"));
        assert!(png.is_file(), "{} written for a failing run", png.display());
        assert!(
            markdown.contains(&format!("({figure}.png)")),
            "summary.md embeds {figure}.png"
        );
    }
    report_shows_its_plots_in_a_browser(&out);
    for check in summary["checks"].as_array().expect("checks") {
        let failed = check["rows"]
            .as_array()
            .expect("rows")
            .iter()
            .filter(|r| r["pass"] == false)
            .count();
        println!("{name}: check {} {failed} rows FAIL", check["name"]);
    }
    summary
}

/// The browser the report's test renders it with (scripts/test.sh installs it).
const BROWSER: &str = "chromium-headless-shell";
/// Colour pixels each embedded figure must add on screen (a figure is drawn 1024 px wide; its lines,
/// legend and shaded windows come to tens of thousands).
const COLOUR_PIXELS_PER_FIGURE: f64 = 5_000.0;

/// The report as a browser shows it: summary.md rendered to HTML and screenshotted by a headless Chromium
/// (tests/python/report_screenshot.py). Every image it embeds is in the report, and the page with them has
/// at least [`COLOUR_PIXELS_PER_FIGURE`] more colour pixels per image on screen than the same page without.
fn report_shows_its_plots_in_a_browser(out: &Path) {
    assert!(
        on_path(BROWSER),
        "{BROWSER} is missing: scripts/test.sh installs it (apt-get install {BROWSER})"
    );
    let report = out.to_str().expect("utf-8 path");
    let script = run_python(
        "report_screenshot.py",
        &strings(&["--report", report, "--browser", BROWSER]),
        out,
        Duration::from_secs(180),
    );
    let result = script_result(&script);
    println!("report in a browser: {result}");
    let embedded = result["embedded"].as_array().expect("embedded").len();
    assert!(embedded >= FIGURES.len(), "{result:#}");
    assert_eq!(result["embedded_present"], embedded, "{result:#}");
    let with_images = number(&result, "/with_images_colour_pixels");
    let without_images = number(&result, "/without_images_colour_pixels");
    assert!(
        with_images - without_images >= COLOUR_PIXELS_PER_FIGURE * embedded as f64,
        "the screenshot shows no plots: {result:#}"
    );
}

fn assert_moved_the_wrong_way(rows: &[&Value]) {
    for row in rows {
        assert_eq!(row["pass"], false, "{row}");
        assert_eq!(row["reason"], "moved the wrong way", "{row}");
    }
}

#[test]
fn the_attitude_check_fails_against_a_firmware_with_its_motors_swapped() {
    let _flight = one_flight_at_a_time();
    let broken = fixture("airframes/broken/iris-x-motors-swapped.toml");
    let summary = bench_broken(
        "motors-swapped",
        &["--firmware-airframe", broken.to_str().expect("utf-8 path")],
    );
    let attitude = failed_check(&summary, "attitude");
    // The two front motors swapped: a roll or a yaw torque comes out wrong (pitch, both being in front,
    // does not tell).
    let wrong = [rows(attitude, "roll", ""), rows(attitude, "yaw", "")]
        .concat()
        .into_iter()
        .filter(|r| r["pass"] == false)
        .count();
    assert!(wrong > 0, "{attitude:#}");
}

#[test]
fn the_position_check_fails_on_north_only_against_a_firmware_with_north_flipped() {
    let _flight = one_flight_at_a_time();
    let summary = bench_broken("flip-north", &["--firmware-defect", "flip-north"]);
    let position = failed_check(&summary, "position");
    assert_moved_the_wrong_way(&rows(position, "position N +0.30", "pitch"));
    assert_moved_the_wrong_way(&rows(position, "position N -0.30", "pitch"));
    // East answers the right way (its steady pitch rows may drift: north's integrator, fed back the wrong
    // way, winds up while the vehicle is held).
    for row in rows(position, "position N +0.00", "roll") {
        assert_eq!(row["pass"], true, "east is right: {row}");
    }
}

#[test]
fn the_altitude_check_fails_against_a_firmware_with_its_height_feedback_flipped() {
    let _flight = one_flight_at_a_time();
    let summary = bench_broken("flip-altitude", &["--firmware-defect", "flip-altitude"]);
    let altitude = failed_check(&summary, "altitude");
    // Measured, and judged wrong: with its height feedback flipped, the firmware's held-high or held-low
    // response moves the wrong way, or stays at a limit its wound-up loop drove it to (which of the two,
    // and on which rows, depends on where the unstable loop went while held: seen both ways in CI).
    let measured_and_wrong = rows(altitude, "altitude", "")
        .into_iter()
        .filter(|r| !r["observed"].is_null() && r["pass"] == false)
        .count();
    assert!(measured_and_wrong > 0, "{altitude:#}");
}
