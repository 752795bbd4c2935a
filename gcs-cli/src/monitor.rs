//! `hil-gcs monitor`: a live terminal view of the vehicle and the simulator.
//!
//! [`render`] is a pure function of a [`MonitorView`] (telemetry, link statistics, the wall-clock instant) to at
//! most [`ROWS`] lines of at most [`COLUMNS`] visible characters, so it fits a standard 80×24 terminal and is
//! tested without one. [`run`] redraws it a few times a second with plain ANSI (cursor home, clear to end of
//! line) until Ctrl-C.
//!
//! A link whose heartbeats stop for [`LINK_LOST_AFTER`] is shown lost at once: a red banner under the title
//! with the wall-clock time of the last heartbeat and how long ago it was, and the component's line says
//! "LINK LOST" with what it last reported (armed, in air) marked as such, until heartbeats come back.

use std::time::{Duration, Instant, SystemTime};

use protocol::address::Address;
use protocol::stats::LinkStatsSnapshot;

use crate::session::{Session, diagnose_silence};
use crate::telemetry::{Euler, Telemetry};

/// Terminal width the view fits.
pub const COLUMNS: usize = 80;
/// Terminal height the view fits.
pub const ROWS: usize = 24;
/// Redraw period.
const REFRESH: Duration = Duration::from_millis(250);
/// A heartbeat older than this is shown as stale.
const STALE: Duration = Duration::from_secs(3);
/// No heartbeat for this long (one and a half periods of the 1 Hz heartbeat) is a lost link.
pub const LINK_LOST_AFTER: Duration = Duration::from_millis(1500);
/// After this long with no heartbeat the view shows the likely causes.
const SILENCE_HINT_AFTER: Duration = Duration::from_secs(5);

const BOLD: &str = "\x1b[1m";
const RED: &str = "\x1b[31m";
const GREEN: &str = "\x1b[32m";
const YELLOW: &str = "\x1b[33m";
const RESET: &str = "\x1b[0m";

/// Everything one frame of the view shows.
#[derive(Debug, Clone)]
pub struct MonitorView<'a> {
    /// The link's address, as given.
    pub address: &'a Address,
    /// What has been received.
    pub telemetry: &'a Telemetry,
    /// The link's counters.
    pub link: LinkStatsSnapshot,
    /// Real-time factor measured by the monitor from simulated vs wall time (used when the simulator's own
    /// `rtf` value has not arrived).
    pub measured_rtf: Option<f64>,
    /// When the monitor started listening.
    pub started: Instant,
    /// The instant being drawn.
    pub now: Instant,
    /// The same instant on the wall clock (for "since when").
    pub now_wall: SystemTime,
}

/// When a heartbeat last came, if it is longer ago than [`LINK_LOST_AFTER`]: how long ago, and the wall-clock
/// time it came as `HH:MM:SS` UTC.
fn lost_since(view: &MonitorView, last_heartbeat: Instant) -> Option<(Duration, String)> {
    let age = view.now.saturating_duration_since(last_heartbeat);
    if age <= LINK_LOST_AFTER {
        return None;
    }
    let then = view.now_wall.checked_sub(age).unwrap_or(view.now_wall);
    let seconds = then
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
        % 86_400;
    let clock = format!(
        "{:02}:{:02}:{:02}",
        seconds / 3600,
        seconds / 60 % 60,
        seconds % 60
    );
    Some((age, clock))
}

/// The view's lines: at most [`ROWS`], each at most [`COLUMNS`] visible characters (ANSI colour codes aside).
pub fn render(view: &MonitorView) -> Vec<String> {
    let t = view.telemetry;
    let mut lines = Vec::with_capacity(ROWS);
    let sim = t
        .sim_time_s
        .map_or("sim time -".to_string(), |s| format!("sim {s:9.2} s"));
    let rtf = t
        .sim_values
        .get("rtf")
        .copied()
        .or(view.measured_rtf)
        .map_or("rtf -".to_string(), |r| format!("rtf {r:6.1}x"));
    lines.push(format!(
        "{BOLD}hil-gcs monitor{RESET}  {:<32} {sim}  {rtf}",
        clip(&view.address.to_string(), 32)
    ));
    let firmware_lost = t
        .firmware
        .as_ref()
        .and_then(|fw| lost_since(view, fw.last_heartbeat));
    let simulator_lost = t
        .simulator_heartbeat
        .and_then(|seen| lost_since(view, seen));
    lines.push(match (&firmware_lost, &simulator_lost) {
        (Some((age, clock)), _) => format!(
            "{RED}{BOLD}LINK LOST{RESET}{RED} to the firmware since {clock} UTC ({:.1} s): last values below{RESET}",
            age.as_secs_f64()
        ),
        (None, Some((age, clock))) => format!(
            "{RED}{BOLD}LINK LOST{RESET}{RED} to the simulator since {clock} UTC ({:.1} s){RESET}",
            age.as_secs_f64()
        ),
        (None, None) => "-".repeat(COLUMNS),
    });
    lines.push(firmware_line(view));
    lines.push(simulator_line(view));
    lines.push(String::new());
    lines.push(format!(
        "{BOLD}Attitude (deg)     roll     pitch       yaw{RESET}"
    ));
    lines.push(euler_line("  estimate", t.attitude.as_ref(), ""));
    let thrust = t
        .attitude_target
        .map_or(String::new(), |a| format!("   thrust {:.3}", a.thrust));
    lines.push(euler_line(
        "  setpoint",
        t.attitude_target.as_ref().map(|a| &a.attitude),
        &thrust,
    ));
    lines.push(euler_line("  truth", t.truth_attitude.as_ref(), ""));
    lines.push(format!(
        "{BOLD}Position (m)      north      east      down   altitude{RESET}"
    ));
    lines.push(vector_line("  estimate", t.local_pos_ned_m, ""));
    lines.push(vector_line("  setpoint", t.position_target_ned_m, ""));
    let altitude = t
        .truth_altitude_m()
        .map_or(String::new(), |a| format!("  {a:9.3}"));
    lines.push(vector_line("  truth", t.truth_pos_ned_m, &altitude));
    lines.push(vector_line("  mark", t.target_pos_ned_m, ""));
    lines.extend(motor_lines(t.motors));
    lines.push(link_line(&view.link));
    lines.push(String::new());
    let silent = t.firmware.is_none() && view.now.duration_since(view.started) > SILENCE_HINT_AFTER;
    let mut notes: Vec<String> = if silent {
        let message = diagnose_silence(view.address, t, view.now.duration_since(view.started));
        wrap(&message, COLUMNS)
            .into_iter()
            .map(|l| format!("{YELLOW}{l}{RESET}"))
            .collect()
    } else {
        t.status_texts.iter().map(|s| clip(s, COLUMNS)).collect()
    };
    let room = ROWS - 1 - lines.len();
    if notes.len() > room {
        notes.drain(..notes.len() - room);
    }
    lines.extend(notes);
    while lines.len() < ROWS - 1 {
        lines.push(String::new());
    }
    lines.push("Ctrl-C to quit".to_string());
    lines.into_iter().map(|l| fit(&l)).collect()
}

fn firmware_line(view: &MonitorView) -> String {
    match &view.telemetry.firmware {
        None => format!("Firmware   {YELLOW}no heartbeat from component 1 yet{RESET}"),
        Some(fw) => {
            let age = view.now.saturating_duration_since(fw.last_heartbeat);
            let armed = if fw.armed {
                format!("{RED}ARMED{RESET}   ")
            } else {
                format!("{GREEN}disarmed{RESET}")
            };
            let landed = match view.telemetry.landed_state {
                Some(mavlink::dialects::common::MavLandedState::MAV_LANDED_STATE_IN_AIR) => {
                    "in air"
                }
                Some(mavlink::dialects::common::MavLandedState::MAV_LANDED_STATE_ON_GROUND) => {
                    "landed"
                }
                Some(mavlink::dialects::common::MavLandedState::MAV_LANDED_STATE_TAKEOFF) => {
                    "take-off"
                }
                Some(mavlink::dialects::common::MavLandedState::MAV_LANDED_STATE_LANDING) => {
                    "landing"
                }
                _ => "",
            };
            if age > LINK_LOST_AFTER {
                let last = if fw.armed { "ARMED" } else { "disarmed" };
                return format!(
                    "Firmware   {RED}{BOLD}LINK LOST{RESET}  hb {}  last: {last} {landed}, {}",
                    age_text(age),
                    clip(&fw.mode_name(), 18)
                );
            }
            format!(
                "Firmware   sys {:<3} hb {}  {armed}  mode {:<18} {landed}",
                fw.system_id,
                age_text(age),
                clip(&fw.mode_name(), 18)
            )
        }
    }
}

fn simulator_line(view: &MonitorView) -> String {
    let t = view.telemetry;
    match t.simulator_heartbeat {
        None => format!("Simulator  {YELLOW}no heartbeat from component 51 yet{RESET}"),
        Some(seen) if view.now.saturating_duration_since(seen) > LINK_LOST_AFTER => format!(
            "Simulator  {RED}{BOLD}LINK LOST{RESET}  comp 51 hb {}",
            age_text(view.now.saturating_duration_since(seen))
        ),
        Some(seen) => {
            let value = |name: &str| {
                t.sim_values
                    .get(name)
                    .map_or("-".to_string(), |v| format!("{v:.0}"))
            };
            format!(
                "Simulator  comp 51 hb {}  fw crc {}  fw lost {}  clamped {}  jitter {} us",
                age_text(view.now.saturating_duration_since(seen)),
                value("fw_crc_err"),
                value("fw_lost"),
                value("clamped"),
                value("jitter_us")
            )
        }
    }
}

fn age_text(age: Duration) -> String {
    let text = format!("{:4.1} s ago", age.as_secs_f64().min(999.9));
    if age > STALE {
        format!("{RED}{text}{RESET}")
    } else {
        text
    }
}

fn euler_line(label: &str, e: Option<&Euler>, suffix: &str) -> String {
    match e {
        None => format!("{label:<12}        -         -         -"),
        Some(e) => {
            let [r, p, y] = e.degrees();
            format!("{label:<12}{r:+9.2} {p:+9.2} {y:+9.2}{suffix}")
        }
    }
}

fn vector_line(label: &str, v: Option<[f64; 3]>, suffix: &str) -> String {
    match v {
        None => format!("{label:<12}        -         -         -"),
        Some([n, e, d]) => format!("{label:<12}{n:+10.3}{e:+10.3}{d:+10.3}{suffix}"),
    }
}

fn motor_lines(motors: Option<[f64; 4]>) -> Vec<String> {
    let Some(m) = motors else {
        return vec![
            format!("{BOLD}Motors{RESET}     no SERVO_OUTPUT_RAW yet"),
            String::new(),
        ];
    };
    let bar = |u: f64| {
        let filled = (u.clamp(0.0, 1.0) * 20.0).round() as usize;
        format!("[{}{}]", "#".repeat(filled), ".".repeat(20 - filled))
    };
    let cell = |i: usize| format!("M{} {} {:.3}", i + 1, bar(m[i]), m[i]);
    vec![
        format!("{BOLD}Motors{RESET} {}  {}", cell(0), cell(1)),
        format!("       {}  {}", cell(2), cell(3)),
    ]
}

fn link_line(s: &LinkStatsSnapshot) -> String {
    format!(
        "Link  in {} fr/{}  out {} fr  crc {}  skip {} B  seq gaps {}  unknown {}",
        s.frames_in,
        bytes_text(s.bytes_in),
        s.frames_out,
        s.crc_errors,
        s.bytes_skipped,
        s.seq_lost,
        s.unknown_msg_ids
    )
}

fn bytes_text(bytes: u64) -> String {
    match bytes {
        b if b >= 10 << 20 => format!("{} MB", b >> 20),
        b if b >= 10 << 10 => format!("{} kB", b >> 10),
        b => format!("{b} B"),
    }
}

/// Visible characters of a line (ANSI escape sequences excluded).
pub fn visible_width(line: &str) -> usize {
    let mut width = 0;
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c == '\x1b' {
            for c in chars.by_ref() {
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            width += 1;
        }
    }
    width
}

/// Cuts a line to [`COLUMNS`] visible characters, keeping escape sequences and resetting colours at the cut.
fn fit(line: &str) -> String {
    if visible_width(line) <= COLUMNS {
        return line.to_string();
    }
    let mut out = String::new();
    let mut width = 0;
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c == '\x1b' {
            out.push(c);
            for c in chars.by_ref() {
                out.push(c);
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else if width < COLUMNS {
            out.push(c);
            width += 1;
        }
    }
    out + RESET
}

fn clip(text: &str, max: usize) -> String {
    if text.chars().count() <= max {
        text.to_string()
    } else {
        text.chars().take(max.saturating_sub(1)).collect::<String>() + "~"
    }
}

/// Greedy word wrap to `width` characters.
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        if !line.is_empty() && line.chars().count() + 1 + word.chars().count() > width {
            lines.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// Listens on `address` (and on PX4 SITL's own MAVLink `autopilot`, when given) and redraws the view until
/// Ctrl-C.
pub async fn run_monitor(address: Address, autopilot: Option<Address>) -> anyhow::Result<()> {
    let session = match &autopilot {
        Some(autopilot) => Session::open_with_autopilot(&address, autopilot, false).await?,
        None => Session::open(&address, false).await?,
    };
    let started = Instant::now();
    let mut last_sample: Option<(Instant, f64)> = None;
    let mut measured_rtf = None;
    let mut ticker = tokio::time::interval(REFRESH);
    print!("\x1b[?25l\x1b[2J");
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    loop {
        tokio::select! {
            _ = &mut ctrl_c => break,
            _ = ticker.tick() => {}
        }
        let now = Instant::now();
        let telemetry = session.telemetry();
        if let Some(sim) = telemetry.sim_time_s {
            if let Some((then, sim_then)) = last_sample {
                let wall = now.duration_since(then).as_secs_f64();
                if wall >= 1.0 {
                    measured_rtf = Some((sim - sim_then) / wall);
                    last_sample = Some((now, sim));
                }
            } else {
                last_sample = Some((now, sim));
            }
        }
        let view = MonitorView {
            address: &address,
            telemetry: &telemetry,
            link: session.link_stats(),
            measured_rtf,
            started,
            now,
            now_wall: SystemTime::now(),
        };
        // Home, each line cleared to its end; no newline after the last (it would scroll a 24-row terminal).
        let frame = format!("\x1b[H{}\x1b[K\x1b[J", render(&view).join("\x1b[K\r\n"));
        print!("{frame}");
        use std::io::Write as _;
        let _ = std::io::stdout().flush();
    }
    println!("\x1b[?25h");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::AttitudeTarget;
    use crate::telemetry::tests::{debug_vect, header, heartbeat, servo};
    use mavlink::dialects::common::{MavMessage, MavSeverity, STATUSTEXT_DATA};

    fn address() -> Address {
        "udpin:127.0.0.1:14550".parse().unwrap()
    }

    fn full_telemetry(now: Instant) -> Telemetry {
        let mut t = Telemetry::new(false);
        t.apply(
            &header(1),
            &heartbeat(crate::mode::Mode::Track.custom_mode(), true),
            now,
        );
        t.apply(&header(51), &heartbeat(0, false), now);
        t.apply(
            &header(51),
            &debug_vect("truth_pos", 12345.678, [-123.456, 999.999, -1.5]),
            now,
        );
        t.apply(
            &header(51),
            &debug_vect("target_pos", 12345.678, [-123.0, 1000.0, 0.0]),
            now,
        );
        t.apply(&header(51), &servo([1999, 1000, 1500, 2000]), now);
        t.attitude = Some(Euler {
            roll_rad: -3.1,
            pitch_rad: 1.5,
            yaw_rad: 3.1,
        });
        t.attitude_target = Some(AttitudeTarget {
            attitude: Euler::default(),
            thrust: 0.55,
        });
        t.local_pos_ned_m = Some([-9999.999, 9999.999, -99.0]);
        t.position_target_ned_m = Some([0.0, 0.0, -1.5]);
        for name in ["rtf", "fw_crc_err", "fw_lost", "clamped", "jitter_us"] {
            t.sim_values.insert(name.to_string(), 123456.0);
        }
        for i in 0..6 {
            let text = format!("status line {i} with a long enough text to fill fifty ch");
            t.apply(
                &header(1),
                &MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                    severity: MavSeverity::MAV_SEVERITY_INFO,
                    text: text.as_str().into(),
                    id: 0,
                    chunk_seq: 0,
                }),
                now,
            );
        }
        t
    }

    fn assert_fits(lines: &[String]) {
        assert!(lines.len() <= ROWS, "{} rows", lines.len());
        for l in lines {
            assert!(
                visible_width(l) <= COLUMNS,
                "{} columns: {l:?}",
                visible_width(l)
            );
        }
    }

    #[test]
    fn full_view_fits_80_by_24() {
        let now = Instant::now();
        let t = full_telemetry(now);
        let link = LinkStatsSnapshot {
            frames_in: u64::MAX,
            bytes_in: u64::MAX,
            frames_out: u64::MAX,
            crc_errors: u64::MAX,
            bytes_skipped: u64::MAX,
            seq_lost: u64::MAX,
            unknown_msg_ids: u64::MAX,
            ..LinkStatsSnapshot::default()
        };
        let address = address();
        let view = MonitorView {
            address: &address,
            telemetry: &t,
            link,
            measured_rtf: None,
            started: now,
            now: now + Duration::from_secs(2000),
            now_wall: SystemTime::UNIX_EPOCH + Duration::from_secs(2000),
        };
        let lines = render(&view);
        assert_fits(&lines);
        let text = lines.join("\n");
        assert!(text.contains("AUTO.FOLLOW_TARGET"));
        assert!(text.contains("ARMED"));
        assert!(text.contains("M4 [####################] 1.000"));
        assert!(text.contains("status line 5"));
    }

    #[test]
    fn empty_view_fits_and_explains_silence() {
        let now = Instant::now();
        let t = Telemetry::new(false);
        let address = address();
        let view = MonitorView {
            address: &address,
            telemetry: &t,
            link: LinkStatsSnapshot::default(),
            measured_rtf: Some(3.0),
            started: now,
            now: now + Duration::from_secs(10),
            now_wall: SystemTime::now(),
        };
        let lines = render(&view);
        assert_fits(&lines);
        let text = lines.join("\n");
        assert!(text.contains("no heartbeat from component 1"));
        assert!(text.contains("14550"), "{text}");
        assert!(text.contains("rtf    3.0x"));
    }

    #[test]
    fn link_lost_shows_at_once_with_since_when_and_recovers() {
        let start = Instant::now();
        let mut t = full_telemetry(start);
        let address = address();
        let at = |t: &Telemetry, after: Duration| {
            let view = MonitorView {
                address: &address,
                telemetry: t,
                link: LinkStatsSnapshot::default(),
                measured_rtf: None,
                started: start,
                now: start + after,
                // The last heartbeat (at `start`) was at 12:00:00 UTC.
                now_wall: SystemTime::UNIX_EPOCH + Duration::from_secs(12 * 3600) + after,
            };
            let lines = render(&view);
            assert_fits(&lines);
            lines.join("\n")
        };
        let live = at(&t, Duration::from_millis(900));
        assert!(!live.contains("LINK LOST"), "{live}");
        assert!(live.contains("ARMED"));
        let lost = at(&t, Duration::from_secs(2));
        assert!(lost.contains("LINK LOST"), "{lost}");
        assert!(lost.contains("since 12:00:00 UTC (2.0 s)"), "{lost}");
        assert!(
            lost.contains("last: ARMED"),
            "what it last said is marked so: {lost}"
        );
        // Heartbeats again: back to normal.
        let later = start + Duration::from_secs(5);
        t.apply(
            &header(1),
            &heartbeat(crate::mode::Mode::Track.custom_mode(), true),
            later,
        );
        t.apply(&header(51), &heartbeat(0, false), later);
        let back = at(&t, Duration::from_millis(5200));
        assert!(!back.contains("LINK LOST"), "{back}");
        assert!(back.contains("ARMED"));
    }

    #[test]
    fn fit_cuts_long_lines_keeping_escapes() {
        let long = format!("{RED}{}{RESET}", "x".repeat(200));
        let cut = fit(&long);
        assert_eq!(visible_width(&cut), COLUMNS);
        assert!(cut.starts_with(RED) && cut.ends_with(RESET));
    }

    #[test]
    fn wrap_breaks_on_words() {
        assert_eq!(wrap("aaa bbb ccc", 7), vec!["aaa bbb", "ccc"]);
    }
}
