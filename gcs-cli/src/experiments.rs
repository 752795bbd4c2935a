//! The paper's flight experiments, flown through the firmware and judged on the simulator's truth after
//! settling, each over at least [`MEASURE_S`] of steady flight (see [`crate::analysis`] for the judging).
//!
//! | experiment | flight |
//! |---|---|
//! | hover | position mode over the mark at the take-off height |
//! | track | the mark's target drives a line at [`TRACK_SPEED_M_S`] (sim-control TARGET); track mode follows it |
//! | attitude | attitude mode: level hold, then roll, pitch and yaw steps (SET_ATTITUDE_TARGET) |
//! | altitude | attitude mode ("manual"), then the switch to altitude mode, whose hold is judged |

use protocol::sim_control::{SimCommand, TargetPathKind};
use serde::Serialize;

use crate::analysis::{self, AttitudeSegment, ExperimentOutcome, error_metrics};
use crate::flight::Flight;
use crate::mode::Mode;
use crate::progress::StepBar;
use crate::telemetry::{Euler, History, Telemetry};

/// Steady flight judged per experiment, simulated s.
pub const MEASURE_S: f64 = 20.0;
/// Settling before the judged window (after a mode switch or the target's start), simulated s.
pub const SETTLE_S: f64 = 5.0;
/// Settling before the hover is judged, simulated s (after the climb to the take-off height).
pub const HOVER_SETTLE_S: f64 = 10.0;
/// Settling of the tracking loop after the target starts, simulated s.
pub const TRACK_SETTLE_S: f64 = 10.0;
/// The paper's target speed, m/s.
pub const TRACK_SPEED_M_S: f64 = 0.3;
/// Size of the roll and pitch steps, degrees.
pub const TILT_STEP_DEG: f64 = 4.0;
/// Size of the yaw step, degrees.
pub const YAW_STEP_DEG: f64 = 15.0;
/// Duration of each attitude step, simulated s.
pub const STEP_S: f64 = 2.0;
/// Settling after each attitude step before it is judged, simulated s.
pub const STEP_SETTLE_S: f64 = 1.0;
/// Longest wait for the firmware's ATTITUDE_TARGET to show a commanded attitude, simulated s.
const CONFIRM_S: f64 = 1.0;
/// How close the shown setpoint must be to the commanded one, degrees.
const CONFIRM_TOLERANCE_DEG: f64 = 0.5;
/// Manual (attitude-mode) flight before the switch to altitude mode, simulated s.
pub const MANUAL_S: f64 = 5.0;

/// Which experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ExperimentKind {
    /// Attitude hold and steps.
    Attitude,
    /// Altitude hold after the switch from attitude mode.
    Altitude,
    /// Hovering over the mark.
    Hover,
    /// Tracking the moving mark.
    Track,
}

/// Attitude steps after the level hold: (roll, pitch, yaw offset) in degrees, each held [`STEP_S`]. Doublets,
/// so the vehicle ends near where it started.
const STEPS_DEG: [[f64; 3]; 8] = [
    [TILT_STEP_DEG, 0.0, 0.0],
    [-TILT_STEP_DEG, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, TILT_STEP_DEG, 0.0],
    [0.0, -TILT_STEP_DEG, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, YAW_STEP_DEG],
    [0.0, 0.0, 0.0],
];

impl ExperimentKind {
    /// All experiments, in the bench's order (the attitude and altitude ones last: they drift off the mark).
    pub const ALL: [ExperimentKind; 4] = [
        ExperimentKind::Hover,
        ExperimentKind::Track,
        ExperimentKind::Attitude,
        ExperimentKind::Altitude,
    ];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            ExperimentKind::Attitude => "attitude",
            ExperimentKind::Altitude => "altitude",
            ExperimentKind::Hover => "hover",
            ExperimentKind::Track => "track",
        }
    }

    /// Simulated seconds the experiment takes when all goes well (for the progress bar).
    pub fn planned_s(self) -> f64 {
        match self {
            ExperimentKind::Hover => HOVER_SETTLE_S + MEASURE_S,
            ExperimentKind::Track => TRACK_SETTLE_S + MEASURE_S,
            ExperimentKind::Attitude => SETTLE_S + MEASURE_S + STEPS_DEG.len() as f64 * STEP_S,
            ExperimentKind::Altitude => MANUAL_S + SETTLE_S + MEASURE_S,
        }
    }

    /// The judged quantities: name (the metrics are `<name>_error_max` and `<name>_error_rms`), the paper's
    /// bound and its unit.
    pub fn quantities(self) -> &'static [(&'static str, f64, &'static str)] {
        use analysis::{ALTITUDE_BOUND_CM, POSITION_BOUND_CM, ROLL_PITCH_BOUND_DEG, YAW_BOUND_DEG};
        match self {
            ExperimentKind::Attitude => &[
                ("roll", ROLL_PITCH_BOUND_DEG, "deg"),
                ("pitch", ROLL_PITCH_BOUND_DEG, "deg"),
                ("yaw", YAW_BOUND_DEG, "deg"),
                ("roll_step", ROLL_PITCH_BOUND_DEG, "deg"),
                ("pitch_step", ROLL_PITCH_BOUND_DEG, "deg"),
                ("yaw_step", YAW_BOUND_DEG, "deg"),
            ],
            ExperimentKind::Altitude => &[("altitude", ALTITUDE_BOUND_CM, "cm")],
            ExperimentKind::Hover => &[("hover", POSITION_BOUND_CM, "cm")],
            ExperimentKind::Track => &[("track", POSITION_BOUND_CM, "cm")],
        }
    }

    /// The outcome of an experiment that could not be flown: its metrics, failing without data.
    pub fn failed(self, error: &anyhow::Error) -> ExperimentOutcome {
        let quantities = self.quantities();
        let metrics = quantities
            .iter()
            .flat_map(|(q, bound, unit)| {
                error_metrics(self.name(), q, &[], *bound, unit, [0.0, 0.0])
            })
            .collect();
        ExperimentOutcome {
            name: self.name().to_string(),
            metrics,
            notes: vec![format!("not completed: {error:#}")],
            ..ExperimentOutcome::default()
        }
    }
}

fn history_of<T>(flight: &Flight, f: impl FnOnce(&History) -> T) -> T {
    flight
        .session()
        .with(|t| f(t.history.as_ref().unwrap_or(&History::default())))
}

/// Flies one experiment and judges it; an error that stops the flight gives failing metrics with a note,
/// and a figure of what was flown until then ([`analysis::flown`]).
pub async fn run(flight: &Flight, kind: ExperimentKind, bar: &StepBar) -> ExperimentOutcome {
    let session = flight.session();
    let from = session.sim_time();
    let result = match kind {
        ExperimentKind::Hover => hover(flight, bar).await,
        ExperimentKind::Track => track(flight, bar).await,
        ExperimentKind::Attitude => attitude(flight, bar).await,
        ExperimentKind::Altitude => altitude(flight, bar).await,
    };
    result.unwrap_or_else(|e| {
        let mut outcome = kind.failed(&e);
        if let (Some(from), Some(to)) = (from, session.sim_time()) {
            outcome.figure = history_of(flight, |h| analysis::flown(h, kind.name(), [from, to]));
        }
        outcome
    })
}

async fn hover(flight: &Flight, bar: &StepBar) -> anyhow::Result<ExperimentOutcome> {
    let session = flight.session();
    bar.message("back over the mark");
    let notes = flight.hover_over_mark().await?;
    bar.message("settling");
    let start = session.sleep_sim(HOVER_SETTLE_S).await?;
    bar.message("hovering");
    let end = session.sleep_sim(MEASURE_S).await?;
    let mut outcome = history_of(flight, |h| {
        analysis::over_mark(h, "hover", [start, end], start - HOVER_SETTLE_S)
    });
    outcome.notes.extend(notes);
    Ok(outcome)
}

async fn track(flight: &Flight, bar: &StepBar) -> anyhow::Result<ExperimentOutcome> {
    let session = flight.session();
    bar.message("back over the mark");
    let notes = flight.hover_over_mark().await?;
    let begin = session.current_sim_time().await?;
    flight.set_mode(Mode::Track).await?;
    session
        .sim(SimCommand::Target {
            running: true,
            path: Some(TargetPathKind::Line),
            speed_m_s: Some(TRACK_SPEED_M_S),
        })
        .await?;
    bar.message("target moving, settling");
    let flown = async {
        let start = session.sleep_sim(TRACK_SETTLE_S).await?;
        bar.message("tracking");
        let end = session.sleep_sim(MEASURE_S).await?;
        anyhow::Ok([start, end])
    }
    .await;
    // Stop the target whatever happened, so later steps find it parked.
    let stopped = session
        .sim(SimCommand::Target {
            running: false,
            path: None,
            speed_m_s: None,
        })
        .await;
    let window = flown?;
    stopped?;
    flight.set_mode(Mode::Position).await?;
    let mut outcome = history_of(flight, |h| analysis::over_mark(h, "track", window, begin));
    outcome.notes.extend(notes);
    Ok(outcome)
}

async fn attitude(flight: &Flight, bar: &StepBar) -> anyhow::Result<ExperimentOutcome> {
    let session = flight.session();
    bar.message("airborne");
    let notes = flight.ensure_airborne().await?;
    flight.set_mode(Mode::Attitude).await?;
    // Hold the heading the firmware believes it has, so the hold starts without a yaw step.
    let yaw0 = session.with(|t| t.attitude.map_or(0.0, |a| a.yaw_rad));
    let level = Euler {
        yaw_rad: yaw0,
        ..Euler::default()
    };
    let mut segments = Vec::new();
    bar.message("level hold");
    let from = command_attitude(flight, level).await?;
    let to = session.sleep_sim(SETTLE_S + MEASURE_S).await?;
    segments.push(AttitudeSegment {
        step: false,
        from_s: from,
        judged_from_s: from + SETTLE_S,
        to_s: to,
        reference: level,
    });
    for [roll, pitch, yaw] in STEPS_DEG {
        bar.message(&format!(
            "step roll {roll:+.0}° pitch {pitch:+.0}° yaw {yaw:+.0}°"
        ));
        let reference = Euler {
            roll_rad: roll.to_radians(),
            pitch_rad: pitch.to_radians(),
            yaw_rad: yaw0 + yaw.to_radians(),
        };
        let from = command_attitude(flight, reference).await?;
        let to = session.sleep_sim(STEP_S).await?;
        segments.push(AttitudeSegment {
            step: true,
            from_s: from,
            judged_from_s: from + STEP_SETTLE_S,
            to_s: to,
            reference,
        });
    }
    let mut outcome = history_of(flight, |h| analysis::attitude(h, &segments));
    outcome.notes.extend(notes);
    Ok(outcome)
}

/// Sends an attitude setpoint and returns the simulated time at which the firmware's ATTITUDE_TARGET shows
/// it: the step is timed from there, so the way through the links (at `--speed max` a few wall-clock
/// milliseconds of a loaded machine are a large part of a simulated second) is not counted as the
/// controller's error. Resent once if it does not show within [`CONFIRM_S`]; if it never does, timed from
/// now, so the error shows.
async fn command_attitude(flight: &Flight, reference: Euler) -> anyhow::Result<f64> {
    let session = flight.session();
    let wanted = reference.degrees();
    let shown = |t: &Telemetry| {
        t.attitude_target.is_some_and(|target| {
            let shown = target.attitude.degrees();
            (0..3).all(|i| analysis::wrap_deg(shown[i] - wanted[i]).abs() < CONFIRM_TOLERANCE_DEG)
        })
    };
    for _ in 0..2 {
        flight.attitude(reference)?;
        if session.wait_sim(shown, CONFIRM_S).await? {
            break;
        }
    }
    session.current_sim_time().await
}

async fn altitude(flight: &Flight, bar: &StepBar) -> anyhow::Result<ExperimentOutcome> {
    let session = flight.session();
    bar.message("airborne");
    let notes = flight.ensure_airborne().await?;
    bar.message("manual (attitude mode)");
    flight.set_mode(Mode::Attitude).await?;
    let yaw = session.with(|t| t.attitude.map_or(0.0, |a| a.yaw_rad));
    flight.attitude(Euler {
        yaw_rad: yaw,
        ..Euler::default()
    })?;
    let manual_from = session.current_sim_time().await?;
    session.sleep_sim(MANUAL_S).await?;
    bar.message("altitude mode");
    flight.set_mode(Mode::Altitude).await?;
    let switched = session.current_sim_time().await?;
    let at_switch = session
        .with(|t| t.truth_altitude_m())
        .unwrap_or(crate::flight::TAKEOFF_HEIGHT_M);
    let start = session.sleep_sim(SETTLE_S).await?;
    bar.message("holding altitude");
    let end = session.sleep_sim(MEASURE_S).await?;
    let mut outcome = history_of(flight, |h| {
        analysis::altitude(
            h,
            manual_from,
            [start, end],
            (switched, at_switch),
            flight.style().setpoint_frame(),
        )
    });
    outcome.notes.push(format!(
        "switched from attitude to altitude mode at {switched:.1} s"
    ));
    outcome.notes.extend(notes);
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_experiment_measures_at_least_twenty_seconds() {
        for kind in ExperimentKind::ALL {
            assert!(kind.planned_s() >= MEASURE_S, "{kind:?}");
        }
        const { assert!(MEASURE_S >= 20.0) };
    }

    #[test]
    fn a_failed_experiment_has_failing_metrics_with_bounds() {
        let e = anyhow::anyhow!("take-off failed");
        let out = ExperimentKind::Attitude.failed(&e);
        assert_eq!(out.metrics.len(), 12);
        assert!(!out.pass());
        assert_eq!(out.metrics[4].metric, "yaw_error_max");
        assert_eq!(out.metrics[4].bound, analysis::YAW_BOUND_DEG);
        assert_eq!(out.metrics[0].bound, analysis::ROLL_PITCH_BOUND_DEG);
        assert!(out.notes[0].contains("take-off failed"));
    }

    #[test]
    fn attitude_steps_are_doublets() {
        let sum = STEPS_DEG.iter().fold([0.0; 3], |acc, s| {
            [acc[0] + s[0], acc[1] + s[1], acc[2] + s[2]]
        });
        assert_eq!(sum[0], 0.0);
        assert_eq!(sum[1], 0.0);
    }
}
