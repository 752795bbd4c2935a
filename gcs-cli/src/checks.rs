//! The paper's HIL checks: the simulator holds the vehicle (a hand holding it on the bench), perturbs it
//! through sim control, and the firmware's motor outputs (SERVO_OUTPUT_RAW) and attitude setpoint
//! (ATTITUDE_TARGET) are judged with [`crate::judge`].
//!
//! The vehicle first takes off and hovers over the mark; the simulator then holds it there, level, and the
//! firmware is switched to the check's mode ([`CheckKind::mode`]). If the
//! firmware cannot fly (a broken one flips on take-off), the simulator resets the vehicle, lifts it to the
//! take-off height over the mark and holds it there while the firmware arms and takes off — so the checks
//! still run and show *which* motor or axis is wrong. Each perturbation, with the vehicle held throughout:
//! the mean of the signals over [`BASELINE_S`] is the baseline; the perturbed hold lasts [`HOLD_S`] and the
//! mean over it (after [`RESPONSE_DELAY_S`]) minus the baseline is the observed change; the opposite command
//! brings the vehicle back, then [`RECOVERY_S`] pass before the next baseline (a perturbation whose windows
//! lack telemetry, datagrams lost on the way, is repeated once). The vehicle is released at the end.

use protocol::sim_control::SimCommand;
use serde::Serialize;

use crate::analysis::{Figure, Mark, Panel};
use crate::flight::{Flight, FlightStyle};
use crate::judge::{Axis, CheckRow, Direction, Geometry, Observation, Perturbation, judge};
use crate::mode::Mode;
use crate::progress::StepBar;
use crate::report::CheckOutcome;
use crate::session::Session;
use crate::telemetry::{Euler, History, Series, mean};

/// How long each perturbation is held, simulated s.
pub const HOLD_S: f64 = 2.0;
/// Held level over the mark before the first baseline, simulated s.
pub const SETTLE_S: f64 = 2.0;
/// Duration given to position holds (superseded by the next command; holds ended by a release), s.
const HELD_S: f64 = 3600.0;
/// Baseline window before the perturbation, simulated s.
pub const BASELINE_S: f64 = 1.0;
/// Part of the hold left out of the observation (the response building up), simulated s.
pub const RESPONSE_DELAY_S: f64 = 0.3;
/// Held level after each perturbation, before the vehicle is let go (or, when it cannot fly, the next baseline), simulated s.
pub const RECOVERY_S: f64 = 3.0;
/// Attitude offset of the attitude checks (well inside the rangefinder's 15° cone), degrees.
pub const TILT_DEG: f64 = 8.0;
/// Yaw offset of the yaw checks, degrees.
pub const YAW_DEG: f64 = 20.0;
/// Vertical displacement of the altitude checks, m.
pub const ALTITUDE_STEP_M: f64 = 0.3;
/// Horizontal displacement of the position checks (the mark stays in the camera's view), m.
pub const POSITION_STEP_M: f64 = 0.3;

/// Which check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum CheckKind {
    /// Pitch ±, roll ±, yaw ± → each motor's command.
    Attitude,
    /// Held low / high → all four motors and the thrust setpoint.
    Altitude,
    /// Displaced ±north, ±east → the attitude setpoint.
    Position,
}

impl CheckKind {
    /// All checks, in the bench's order.
    pub const ALL: [CheckKind; 3] = [
        CheckKind::Attitude,
        CheckKind::Altitude,
        CheckKind::Position,
    ];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            CheckKind::Attitude => "attitude",
            CheckKind::Altitude => "altitude",
            CheckKind::Position => "position",
        }
    }

    /// The perturbations applied, in order.
    pub fn perturbations(self) -> Vec<Perturbation> {
        match self {
            CheckKind::Attitude => [
                (Axis::Pitch, TILT_DEG),
                (Axis::Pitch, -TILT_DEG),
                (Axis::Roll, TILT_DEG),
                (Axis::Roll, -TILT_DEG),
                (Axis::Yaw, YAW_DEG),
                (Axis::Yaw, -YAW_DEG),
            ]
            .into_iter()
            .map(|(axis, offset_deg)| Perturbation::Attitude { axis, offset_deg })
            .collect(),
            CheckKind::Altitude => [-ALTITUDE_STEP_M, ALTITUDE_STEP_M]
                .into_iter()
                .map(|up_m| Perturbation::Altitude { up_m })
                .collect(),
            CheckKind::Position => [
                (POSITION_STEP_M, 0.0),
                (-POSITION_STEP_M, 0.0),
                (0.0, POSITION_STEP_M),
                (0.0, -POSITION_STEP_M),
            ]
            .into_iter()
            .map(|(north_m, east_m)| Perturbation::Position { north_m, east_m })
            .collect(),
        }
    }

    /// The flight mode the check runs in: attitude mode for the attitude check (so only the attitude loop
    /// answers, as in the paper's manual flight), altitude mode for the altitude check, position mode for the
    /// position check.
    pub fn mode(self) -> Mode {
        match self {
            CheckKind::Attitude => Mode::Attitude,
            CheckKind::Altitude => Mode::Altitude,
            CheckKind::Position => Mode::Position,
        }
    }

    /// Simulated seconds the check takes when all goes well (for the progress bar).
    pub fn planned_s(self) -> f64 {
        SETTLE_S + self.perturbations().len() as f64 * (BASELINE_S + HOLD_S + RECOVERY_S)
    }
}

/// The sim-control command that applies a perturbation to the held vehicle (`sign` 1) or takes it back
/// (`sign` −1). Attitude offsets are relative to the current attitude, displacements to the current position;
/// both keep the vehicle held.
pub fn sim_command(perturbation: &Perturbation, sign: f64) -> SimCommand {
    match *perturbation {
        Perturbation::Attitude { axis, offset_deg } => {
            let pick = |a: Axis| if a == axis { sign * offset_deg } else { 0.0 };
            SimCommand::HoldAttitude {
                roll_offset_deg: pick(Axis::Roll),
                pitch_offset_deg: pick(Axis::Pitch),
                yaw_offset_deg: pick(Axis::Yaw),
                duration_s: 0.0,
            }
        }
        Perturbation::Altitude { up_m } => displace(0.0, 0.0, sign * up_m),
        Perturbation::Position { north_m, east_m } => displace(sign * north_m, sign * east_m, 0.0),
    }
}

/// Farther than this from the mark, the vehicle is carried back over it before a check, m.
const OFF_MARK_M: f64 = 0.3;
/// Held over the mark after being carried back, so the camera sees it again, simulated s.
const CARRY_BACK_S: f64 = 2.0;

/// Time given to the hand to level the vehicle before carrying it (its move takes
/// `vehicle_model::vehicle::HAND_MOVE_S`, plus the telemetry's way to the ground station), simulated s.
const LEVELLING_S: f64 = 0.5;

/// Moves the vehicle by an offset and holds it there.
fn displace(north_m: f64, east_m: f64, up_m: f64) -> SimCommand {
    SimCommand::Displace {
        north_m,
        east_m,
        up_m,
        hold_s: HELD_S,
    }
}

fn mean_change<const N: usize, T: Copy>(
    series: &Series<T>,
    value: impl Fn(&T) -> [f64; N],
    baseline: [f64; 2],
    response: [f64; 2],
) -> Option<[f64; N]> {
    let values = |w: [f64; 2]| -> Vec<(f64, [f64; N])> {
        series
            .window(w[0], w[1])
            .iter()
            .map(|(t, v)| (*t, value(v)))
            .collect()
    };
    let (before, during) = (mean(&values(baseline))?, mean(&values(response))?);
    Some(std::array::from_fn(|i| during[i] - before[i]))
}

/// The observed change of the firmware's outputs: mean over `response` minus mean over `baseline` (simulated
/// time windows), with the heading from the truth at the baseline's end.
pub fn observe(history: &History, baseline: [f64; 2], response: [f64; 2]) -> Observation {
    let setpoint = mean_change(
        &history.attitude_target,
        |a| {
            let [r, p, y] = a.attitude.degrees();
            [r, p, y, a.thrust]
        },
        baseline,
        response,
    );
    Observation {
        motors_delta: mean_change(&history.motors, |m| *m, baseline, response),
        setpoint_delta_deg: setpoint.map(|s| [s[0], s[1], crate::analysis::wrap_deg(s[2])]),
        thrust_delta: setpoint.map(|s| s[3]),
        yaw_rad: history
            .truth_attitude
            .at(baseline[1])
            .map_or(0.0, |e| e.yaw_rad),
    }
}

/// One applied perturbation: its response window (simulated s) and its judged rows.
pub type Applied = ([f64; 2], Vec<CheckRow>);

/// Runs one check and judges it, with its figure ([`figure`]). Errors (a refused command, a stalled
/// simulator) become notes and failing rows; the check goes on with the next perturbation.
pub async fn run(
    flight: &Flight,
    geometry: &Geometry,
    kind: CheckKind,
    bar: &StepBar,
) -> CheckOutcome {
    let session = flight.session();
    let from = session.sim_time();
    let mut applied = Vec::new();
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    bar.message("taking off, then held over the mark");
    match hold_in_hover(flight, kind.mode()).await {
        Ok((mut n, flies)) => {
            notes.append(&mut n);
            for perturbation in kind.perturbations() {
                bar.message(&perturbation.describe());
                // The motor checks let go between perturbations (a wound-up integrator saturates the
                // motors and masks the next response); the position check reads the attitude setpoint,
                // which the held vehicle's position integrator only strengthens, and stays held throughout.
                let fly_between = (flies && kind != CheckKind::Position).then_some(kind.mode());
                match perturb(flight, geometry, &perturbation, fly_between, &mut notes).await {
                    Ok((window, judged)) => {
                        rows.extend(judged.iter().cloned());
                        applied.push((window, judged));
                    }
                    Err(e) => {
                        notes.push(format!("{}: {e:#}", perturbation.describe()));
                        rows.extend(not_measured(geometry, &perturbation));
                    }
                }
            }
            // Back to position mode over the mark before letting go, so a working firmware simply hovers
            // on.
            if kind.mode() != Mode::Position
                && let Err(e) = flight.set_mode(Mode::Position).await
            {
                notes.push(format!("back to position mode: {e:#}"));
            }
            if let Err(e) = session.sim(SimCommand::Release).await {
                notes.push(format!("releasing the vehicle: {e:#}"));
            }
        }
        Err(e) => {
            notes.push(format!("could not hold the vehicle in hover: {e:#}"));
            for perturbation in kind.perturbations() {
                rows.extend(not_measured(geometry, &perturbation));
            }
        }
    }
    let mut outcome = CheckOutcome::new(kind.name(), rows, notes);
    if let (Some(from), Some(to)) = (from, session.sim_time()) {
        outcome.figure = session.with(|t| {
            let empty = History::default();
            let history = t.history.as_ref().unwrap_or(&empty);
            figure(history, geometry, kind, [from, to], &applied)
        });
    }
    outcome
}

/// A check's figure, `check-<name>`: each signal it judges (each motor's command; the thrust setpoint of
/// the altitude check, the roll and pitch setpoints of the position check) over the check, each
/// perturbation's response window shaded and marked with the direction expected of that signal (green
/// where it moved so, red where not).
pub fn figure(
    history: &History,
    geometry: &Geometry,
    kind: CheckKind,
    span: [f64; 2],
    applied: &[Applied],
) -> Figure {
    let motors = history.motors.window(span[0], span[1]);
    let setpoints = history.attitude_target.window(span[0], span[1]);
    let signal = |name: &str, unit: &str, actual: Vec<(f64, f64)>| Panel {
        title: name.to_string(),
        unit: unit.to_string(),
        actual,
        actual_label: Some(name.to_string()),
        judged_s: applied.iter().map(|(window, _)| *window).collect(),
        marks: applied
            .iter()
            .flat_map(|(window, rows)| {
                rows.iter().filter(|r| r.signal == name).map(|r| Mark {
                    t_s: window[0],
                    text: format!("{} {}", direction_symbol(r.expected), r.expected.arrow()),
                    pass: r.pass,
                })
            })
            .collect(),
        ..Panel::default()
    };
    let mut panels = Vec::new();
    if kind != CheckKind::Position {
        for i in 0..vehicle_model::ROTOR_COUNT {
            let series = motors.iter().map(|(t, m)| (*t, m[i])).collect();
            panels.push(signal(geometry.label(i), "command", series));
        }
    }
    match kind {
        CheckKind::Altitude => {
            let series = setpoints.iter().map(|(t, a)| (*t, a.thrust)).collect();
            panels.push(signal("thrust setpoint", "normalised", series));
        }
        CheckKind::Position => {
            for (i, name) in ["roll setpoint", "pitch setpoint"].into_iter().enumerate() {
                let series = setpoints
                    .iter()
                    .map(|(t, a)| (*t, a.attitude.degrees()[i]))
                    .collect();
                panels.push(signal(name, "deg", series));
            }
        }
        CheckKind::Attitude => {}
    }
    Figure {
        name: format!("check-{}", kind.name()),
        title: format!(
            "Check {}: each perturbation's response window shaded, the expected change marked",
            kind.name()
        ),
        panels,
    }
}

fn direction_symbol(direction: Direction) -> &'static str {
    match direction {
        Direction::Up => "↑",
        Direction::Down => "↓",
        Direction::Steady => "=",
    }
}

/// The rows of a perturbation that could not be applied, all failing.
fn not_measured(geometry: &Geometry, perturbation: &Perturbation) -> Vec<CheckRow> {
    judge(geometry, perturbation, &Observation::default())
        .into_iter()
        .map(|row| CheckRow {
            pass: false,
            reason: Some("not measured (see the notes)".to_string()),
            ..row
        })
        .collect()
}

/// Flies to a hover over the mark and has the simulator hold the vehicle there, level, then switches to
/// `mode` (attitude mode with a level setpoint at the present heading). If the firmware cannot fly, lifts the
/// reset vehicle to the take-off height over the mark and lets the firmware take off held. Also says
/// whether the vehicle flies (hovered on its own).
async fn hold_in_hover(flight: &Flight, mode: Mode) -> anyhow::Result<(Vec<String>, bool)> {
    let session = flight.session();
    let [north, east] = session
        .with(|t| t.truth_offset_from_mark_m())
        .unwrap_or([0.0, 0.0]);
    if north.hypot(east) > OFF_MARK_M && flight.style() == FlightStyle::Reference {
        // Drifted away from the mark (the attitude and altitude experiments do), out of the camera's
        // view: the hand carries it back over the mark and lets go there. PX4 flies back on its own: its
        // estimator would take a carried vehicle's GPS jump for a glitch and fly its old estimate for a while.
        session.sim(displace(-north, -east, 0.0)).await?;
        session.sleep_sim(CARRY_BACK_S).await?;
        session.sim(SimCommand::Release).await?;
    }
    let (notes, flies) = match flight.hover_over_mark().await {
        Ok(notes) => {
            hold_at_setpoint(session).await?;
            (notes, true)
        }
        Err(e) if flight.style() == FlightStyle::Px4 && flight.not_armed().is_none() => {
            // PX4 flies on (its estimator would take a reset vehicle for a failure and refuse to arm): the
            // hand takes it where it should be.
            hold_at_setpoint(session).await?;
            (
                vec![format!(
                    "the vehicle did not settle over the mark ({e:#}): the hand carried it there"
                )],
                false,
            )
        }
        Err(e) => {
            let mut notes = vec![format!(
                "the vehicle could not hover ({e:#}): the checks run with it held at the take-off height"
            )];
            // A fresh start: on the floor, disarmed (which also ends a failsafe landing that never lands).
            // Disarmed unconditionally: the last HEARTBEAT seen may be older than a re-arm (and arming an
            // armed vehicle is accepted, leaving its failsafe on).
            session.sim(SimCommand::Reset).await?;
            flight.force_disarm().await?;
            session.sleep_sim(1.0).await?;
            hold_at_setpoint(session).await?;
            notes.extend(flight.takeoff_held().await?);
            (notes, false)
        }
    };
    if !flight.in_mode(mode) {
        flight.set_mode(mode).await?;
    }
    if mode == Mode::Attitude {
        let yaw_rad = session.with(|t| t.attitude.map_or(0.0, |a| a.yaw_rad));
        flight.attitude(Euler {
            yaw_rad,
            ..Euler::default()
        })?;
    }
    session.sleep_sim(SETTLE_S).await?;
    Ok((notes, flies))
}

/// Has the hand carry the vehicle from where it is to exactly where the firmware is told to be — level,
/// over the mark at the take-off height — and hold it there. Held even a little off its setpoint (the hover
/// is only within [`crate::flight`]'s tolerances, and tilted against the gusts), the firmware's integrators
/// would wind up against the hand during the check and saturate the motors or tilt the setpoint before the
/// first perturbation.
async fn hold_at_setpoint(session: &Session) -> anyhow::Result<()> {
    let tilt = session.with(|t| t.truth_attitude).unwrap_or_default();
    session
        .sim(SimCommand::HoldAttitude {
            roll_offset_deg: -tilt.roll_rad.to_degrees(),
            pitch_offset_deg: -tilt.pitch_rad.to_degrees(),
            yaw_offset_deg: 0.0,
            duration_s: 0.0,
        })
        .await?;
    // The hand levels the vehicle first; a displacement keeps the attitude it finds.
    session.sleep_sim(LEVELLING_S).await?;
    let (offset, altitude_m) =
        session.with(|t| (t.truth_offset_from_mark_m(), t.truth_altitude_m()));
    let [north, east] = offset.unwrap_or([0.0, 0.0]);
    let up = crate::flight::TAKEOFF_HEIGHT_M - altitude_m.unwrap_or(0.0);
    session.sim(displace(-north, -east, up)).await
}

/// Applies one perturbation and judges it; repeated once if telemetry is missing from its windows.
async fn perturb(
    flight: &Flight,
    geometry: &Geometry,
    perturbation: &Perturbation,
    fly_between: Option<Mode>,
    notes: &mut Vec<String>,
) -> anyhow::Result<([f64; 2], Vec<CheckRow>)> {
    let session = flight.session();
    let (mut observation, mut window) = hold_and_observe(flight, perturbation, notes).await?;
    if !observation.is_complete() {
        notes.push(format!(
            "{}: no motor or setpoint telemetry in a window (datagrams lost on the ground-station link?): \
             repeated",
            perturbation.describe()
        ));
        session.sleep_sim(RECOVERY_S).await?;
        (observation, window) = hold_and_observe(flight, perturbation, notes).await?;
    }
    session.sleep_sim(RECOVERY_S).await?;
    if let Some(mode) = fly_between {
        // Let go, as the paper's hand does: held, the firmware's integrators would stay wound up from this
        // perturbation and saturate the motors for the next one. It flies back over the mark in position
        // mode, then it is held again in the check's mode.
        session.sim(SimCommand::Release).await?;
        hold_in_hover(flight, mode).await?;
    }
    Ok((window, judge(geometry, perturbation, &observation)))
}

/// Baseline, perturbed hold, the opposite command; the observed change and its response window.
async fn hold_and_observe(
    flight: &Flight,
    perturbation: &Perturbation,
    notes: &mut Vec<String>,
) -> anyhow::Result<(Observation, [f64; 2])> {
    let session = flight.session();
    let before = session.sleep_sim(BASELINE_S).await?;
    session.sim(sim_command(perturbation, 1.0)).await?;
    let start = session.current_sim_time().await?;
    let end = session.sleep_sim(HOLD_S).await?;
    session.sim(sim_command(perturbation, -1.0)).await?;
    if let Some(why) = flight.not_armed() {
        notes.push(format!("{}: {why}", perturbation.describe()));
    }
    let response = [start + RESPONSE_DELAY_S, end];
    let observation = session.with(|t| {
        t.history
            .as_ref()
            .map(|h| observe(h, [before - BASELINE_S, before], response))
    });
    Ok((observation.unwrap_or_default(), response))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::AttitudeTarget;

    #[test]
    fn perturbations_cover_both_signs_of_each_axis() {
        assert_eq!(CheckKind::Attitude.perturbations().len(), 6);
        assert_eq!(CheckKind::Altitude.perturbations().len(), 2);
        assert_eq!(CheckKind::Position.perturbations().len(), 4);
    }

    #[test]
    fn unmeasured_perturbations_fail_every_row() {
        let g = Geometry::from_airframe(&crate::testing::iris_x()).unwrap();
        let rows = not_measured(&g, &Perturbation::Altitude { up_m: -0.3 });
        assert_eq!(rows.len(), 5);
        assert!(rows.iter().all(|r| !r.pass));
    }

    #[test]
    fn the_figure_has_a_panel_per_judged_signal_with_each_expected_change_marked() {
        let g = Geometry::from_airframe(&crate::testing::iris_x()).unwrap();
        let mut h = History::default();
        for i in 0..100 {
            let t = f64::from(i) * 0.1;
            h.motors.push(t, [0.5; 4]);
            h.attitude_target.push(
                t,
                AttitudeTarget {
                    attitude: Euler::default(),
                    thrust: 0.5,
                },
            );
        }
        let perturbation = Perturbation::Altitude { up_m: -0.3 };
        let mut rows = not_measured(&g, &perturbation);
        rows[4].pass = true;
        let applied = vec![([2.0, 4.0], rows)];
        let f = figure(&h, &g, CheckKind::Altitude, [1.0, 9.0], &applied);
        assert_eq!(f.name, "check-altitude");
        let titles: Vec<&str> = f.panels.iter().map(|p| p.title.as_str()).collect();
        assert_eq!(
            titles,
            [
                "M1 front-right CCW",
                "M2 rear-left CCW",
                "M3 front-left CW",
                "M4 rear-right CW",
                "thrust setpoint"
            ]
        );
        for panel in &f.panels {
            assert_eq!(panel.judged_s, vec![[2.0, 4.0]]);
            assert_eq!(panel.marks.len(), 1, "{}", panel.title);
            assert_eq!(panel.marks[0].t_s, 2.0);
            assert!(!panel.actual.is_empty());
        }
        // Held low: every motor and the thrust setpoint must go up.
        assert_eq!(f.panels[0].marks[0].text, "↑ up");
        assert!(!f.panels[0].marks[0].pass);
        assert!(f.panels[4].marks[0].pass);
        let f = figure(&h, &g, CheckKind::Position, [1.0, 9.0], &[]);
        let titles: Vec<&str> = f.panels.iter().map(|p| p.title.as_str()).collect();
        assert_eq!(titles, ["roll setpoint", "pitch setpoint"]);
    }

    #[test]
    fn perturbations_map_to_sim_commands() {
        let p = Perturbation::Attitude {
            axis: Axis::Pitch,
            offset_deg: 8.0,
        };
        assert_eq!(
            sim_command(&p, 1.0),
            SimCommand::HoldAttitude {
                roll_offset_deg: 0.0,
                pitch_offset_deg: 8.0,
                yaw_offset_deg: 0.0,
                duration_s: 0.0
            }
        );
        assert!(matches!(
            sim_command(&p, -1.0),
            SimCommand::HoldAttitude { pitch_offset_deg, .. } if pitch_offset_deg == -8.0
        ));
        let p = Perturbation::Position {
            north_m: 0.3,
            east_m: 0.0,
        };
        assert!(matches!(
            sim_command(&p, -1.0),
            SimCommand::Displace { north_m, up_m, hold_s, .. } if north_m == -0.3 && up_m == 0.0 && hold_s > 0.0
        ));
    }

    #[test]
    fn observation_is_mean_during_minus_mean_before() {
        let mut h = History::default();
        for i in 0..40 {
            let t = f64::from(i) * 0.1;
            let during = t >= 2.0;
            let m = if during {
                [0.6, 0.4, 0.5, 0.5]
            } else {
                [0.5; 4]
            };
            h.motors.push(t, m);
            let pitch = if during { 5.0_f64 } else { 0.0 };
            h.attitude_target.push(
                t,
                AttitudeTarget {
                    attitude: Euler {
                        pitch_rad: pitch.to_radians(),
                        ..Euler::default()
                    },
                    thrust: if during { 0.6 } else { 0.5 },
                },
            );
        }
        let o = observe(&h, [1.0, 2.0], [2.5, 4.0]);
        let m = o.motors_delta.unwrap();
        assert!((m[0] - 0.1).abs() < 1e-9 && (m[1] + 0.1).abs() < 1e-9 && m[2].abs() < 1e-9);
        assert!((o.setpoint_delta_deg.unwrap()[1] - 5.0).abs() < 1e-6);
        assert!((o.thrust_delta.unwrap() - 0.1).abs() < 1e-6);
        let none = observe(&h, [10.0, 11.0], [11.0, 12.0]);
        assert!(none.motors_delta.is_none() && none.thrust_delta.is_none());
    }
}
