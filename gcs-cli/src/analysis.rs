//! The paper's experiments judged on the simulator's truth: error series, max and RMS against the bounds, and
//! the reference-against-actual figures. Pure functions of a recorded [`History`].

use serde::Serialize;

use crate::telemetry::{Euler, History, Series};

/// The paper's bound on pitch and roll error, degrees.
pub const ROLL_PITCH_BOUND_DEG: f64 = 2.0;
/// The paper's bound on yaw error, degrees.
pub const YAW_BOUND_DEG: f64 = 5.0;
/// The paper's bound on altitude-hold error, cm.
pub const ALTITUDE_BOUND_CM: f64 = 5.0;
/// The paper's bound on hovering and tracking error, cm.
pub const POSITION_BOUND_CM: f64 = 10.0;

/// One judged number of an experiment (one entry of `summary.json`'s `experiments`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metric {
    /// Experiment name (`attitude`, `altitude`, `hover`, `track`).
    pub name: String,
    /// What is measured, e.g. `pitch_error_max`.
    pub metric: String,
    /// Measured value.
    pub value: f64,
    /// The paper's bound.
    pub bound: f64,
    /// Unit of `value` and `bound`.
    pub unit: String,
    /// `value <= bound` (and the value was measured at all).
    pub pass: bool,
    /// Samples the value was computed from.
    pub samples: usize,
    /// Judged window of simulated time, s.
    pub window_s: [f64; 2],
}

/// One plotted quantity: reference against actual over simulated time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    /// Quantity, e.g. `pitch`.
    pub title: String,
    /// Unit on the y axis.
    pub unit: String,
    /// Reference (setpoint) samples (t s, value).
    pub reference: Vec<(f64, f64)>,
    /// Actual (truth) samples (t s, value).
    pub actual: Vec<(f64, f64)>,
    /// The judged (scoring) windows, shaded.
    pub judged_s: Vec<[f64; 2]>,
    /// The bound the actual is judged against, drawn.
    pub bound: Option<Bound>,
    /// The legend's name of the actual series (`None`: `actual (truth)`).
    pub actual_label: Option<String>,
    /// Notes drawn at the top of the panel (a check's expected direction at each perturbation).
    pub marks: Vec<Mark>,
}

/// A note drawn at the top of a panel from a time on.
#[derive(Debug, Clone, PartialEq)]
pub struct Mark {
    /// Where it starts, simulated s.
    pub t_s: f64,
    /// What it says.
    pub text: String,
    /// Drawn green when true, red when false.
    pub pass: bool,
}

/// A bound drawn on a panel, in the panel's unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bound {
    /// The actual within this much of the reference, either way.
    AroundReference(f64),
    /// The actual at most this.
    Below(f64),
}

/// A figure: several panels stacked, written as `<name>.png` and `<name>.svg`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Figure {
    /// File stem.
    pub name: String,
    /// Caption.
    pub title: String,
    /// Panels, top to bottom.
    pub panels: Vec<Panel>,
}

/// An experiment's outcome: its metrics and its figure.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExperimentOutcome {
    /// Experiment name.
    pub name: String,
    /// Judged metrics.
    pub metrics: Vec<Metric>,
    /// Reference against actual.
    pub figure: Figure,
    /// Anything the reader should know (a fallback reference, a failed step).
    pub notes: Vec<String>,
    /// Each step's response (the attitude experiment's steps).
    pub step_responses: Vec<StepResponse>,
}

/// Band around the new reference a step must stay in to have settled, as a fraction of the step.
pub const SETTLING_BAND: f64 = 0.05;

/// How one axis answered a step of its reference: rise time (10 % to 90 % of the step), overshoot (past the
/// new reference, % of the step) and settling time (from the step until it stays within [`SETTLING_BAND`] of
/// the new reference). `None`: not reached within the step's segment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepResponse {
    /// The stepped axis (`roll`, `pitch`, `yaw`).
    pub axis: String,
    /// Reference before the step, degrees.
    pub from_deg: f64,
    /// Reference after the step, degrees.
    pub to_deg: f64,
    /// Simulated time of the step, s.
    pub at_s: f64,
    /// 10 % to 90 % of the step, s.
    pub rise_time_s: Option<f64>,
    /// Largest excursion past the new reference, % of the step (0 when it never went past).
    pub overshoot_pct: Option<f64>,
    /// From the step until the error stays within [`SETTLING_BAND`] of the step, s.
    pub settling_time_s: Option<f64>,
}

impl StepResponse {
    /// The response of `actual` (t s, value) to a step from `from` to `to` at `at_s`; `None` for a step of
    /// less than 0.1 (no step on this axis).
    pub fn of(
        axis: &str,
        from: f64,
        to: f64,
        at_s: f64,
        actual: &[(f64, f64)],
    ) -> Option<StepResponse> {
        let size = to - from;
        if size.abs() < 0.1 {
            return None;
        }
        // Progress towards the new reference: 0 at the old one, 1 at the new.
        let progress: Vec<(f64, f64)> = actual
            .iter()
            .filter(|(t, _)| *t >= at_s)
            .map(|(t, v)| (*t, (v - from) / size))
            .collect();
        let first = |level: f64| progress.iter().find(|(_, p)| *p >= level).map(|(t, _)| *t);
        let rise_time_s = first(0.1).zip(first(0.9)).map(|(a, b)| b - a);
        let overshoot_pct = progress
            .iter()
            .map(|(_, p)| p)
            .copied()
            .reduce(f64::max)
            .map(|peak| (peak - 1.0).max(0.0) * 100.0);
        let last_outside = progress
            .iter()
            .rposition(|(_, p)| (p - 1.0).abs() > SETTLING_BAND);
        let settling_time_s = match last_outside {
            None => progress.first().map(|_| 0.0),
            Some(i) => progress.get(i + 1).map(|(t, _)| t - at_s),
        };
        Some(StepResponse {
            axis: axis.to_string(),
            from_deg: from,
            to_deg: to,
            at_s,
            rise_time_s,
            overshoot_pct,
            settling_time_s,
        })
    }
}

impl ExperimentOutcome {
    /// All metrics passed (and there was at least one).
    pub fn pass(&self) -> bool {
        !self.metrics.is_empty() && self.metrics.iter().all(|m| m.pass)
    }
}

/// Maximum and RMS of the absolute error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    /// Largest |error|.
    pub max: f64,
    /// Root mean square of the error.
    pub rms: f64,
    /// Number of samples.
    pub samples: usize,
}

impl ErrorStats {
    /// Statistics of `errors`; `None` when empty.
    pub fn of(errors: &[f64]) -> Option<ErrorStats> {
        if errors.is_empty() {
            return None;
        }
        let max = errors.iter().fold(0.0_f64, |m, e| m.max(e.abs()));
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        Some(ErrorStats {
            max,
            rms,
            samples: errors.len(),
        })
    }
}

/// The two metrics (`<quantity>_error_max`, `<quantity>_error_rms`) of one error series. An empty series gives
/// failing metrics with a NaN value, so a flight that produced no data cannot pass.
pub fn error_metrics(
    experiment: &str,
    quantity: &str,
    errors: &[f64],
    bound: f64,
    unit: &str,
    window_s: [f64; 2],
) -> Vec<Metric> {
    let stats = ErrorStats::of(errors);
    let make = |kind: &str, value: Option<f64>| Metric {
        name: experiment.to_string(),
        metric: format!("{quantity}_error_{kind}"),
        value: value.unwrap_or(f64::NAN),
        bound,
        unit: unit.to_string(),
        pass: value.is_some_and(|v| v <= bound),
        samples: stats.map_or(0, |s| s.samples),
        window_s,
    };
    vec![
        make("max", stats.map(|s| s.max)),
        make("rms", stats.map(|s| s.rms)),
    ]
}

/// Wraps an angle difference into (−180°, 180°].
pub fn wrap_deg(angle: f64) -> f64 {
    let a = (angle + 180.0).rem_euclid(360.0) - 180.0;
    if a == -180.0 { 180.0 } else { a }
}

/// One constant attitude setpoint held over `[from_s, to_s)`, judged from `judged_from_s` (after settling).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSegment {
    /// A step (judged as `<axis>_step_error_*`) rather than the long hold (`<axis>_error_*`).
    pub step: bool,
    /// Start, simulated s.
    pub from_s: f64,
    /// Start of the judged part, simulated s.
    pub judged_from_s: f64,
    /// End, simulated s.
    pub to_s: f64,
    /// Commanded attitude.
    pub reference: Euler,
}

/// Attitude hold and steps: truth attitude against the commanded one, judged after each segment settled; the
/// hold gives `<axis>_error_{max,rms}`, the steps `<axis>_step_error_{max,rms}` (same bounds).
pub fn attitude(history: &History, segments: &[AttitudeSegment]) -> ExperimentOutcome {
    let axes = [
        ("roll", ROLL_PITCH_BOUND_DEG),
        ("pitch", ROLL_PITCH_BOUND_DEG),
        ("yaw", YAW_BOUND_DEG),
    ];
    // Errors per axis: [hold, steps].
    let mut errors: [[Vec<f64>; 2]; 3] = Default::default();
    let mut windows: [Option<[f64; 2]>; 2] = [None, None];
    let mut panels: Vec<Panel> = axes
        .iter()
        .map(|(axis, _)| Panel {
            title: axis.to_string(),
            unit: "deg".to_string(),
            ..Panel::default()
        })
        .collect();
    let mut step_responses = Vec::new();
    let mut previous: Option<[f64; 3]> = None;
    for segment in segments {
        let kind = usize::from(segment.step);
        let judged = [segment.judged_from_s, segment.to_s];
        windows[kind] =
            Some(windows[kind].map_or(judged, |w| [w[0].min(judged[0]), w[1].max(judged[1])]));
        let reference = segment.reference.degrees();
        let plotted_from: Vec<usize> = panels.iter().map(|p| p.actual.len()).collect();
        for (i, panel) in panels.iter_mut().enumerate() {
            panel.reference.push((segment.from_s, reference[i]));
            panel.reference.push((segment.to_s, reference[i]));
            panel.judged_s.push(judged);
        }
        for (t, actual) in history.truth_attitude.window(segment.from_s, segment.to_s) {
            let actual = actual.degrees();
            for i in 0..3 {
                // Plot yaw unwrapped around its reference so a ±180° crossing draws no spike.
                let error = wrap_deg(actual[i] - reference[i]);
                panels[i].actual.push((*t, reference[i] + error));
                if *t >= segment.judged_from_s {
                    errors[i][kind].push(error);
                }
            }
        }
        if let Some(before) = previous.filter(|_| segment.step) {
            for (i, (axis, _)) in axes.iter().enumerate() {
                // The old reference unwrapped around the new one, as the actual is plotted.
                let from = reference[i] + wrap_deg(before[i] - reference[i]);
                let actual = &panels[i].actual[plotted_from[i]..];
                step_responses.extend(StepResponse::of(
                    axis,
                    from,
                    reference[i],
                    segment.from_s,
                    actual,
                ));
            }
        }
        previous = Some(reference);
    }
    for (panel, (_, bound)) in panels.iter_mut().zip(&axes) {
        panel.bound = Some(Bound::AroundReference(*bound));
    }
    let mut metrics: Vec<Metric> = Vec::new();
    for (kind, window) in windows.iter().enumerate() {
        let Some(window) = window else { continue };
        for ((axis, bound), e) in axes.iter().zip(&errors) {
            let quantity = if kind == 0 {
                axis.to_string()
            } else {
                format!("{axis}_step")
            };
            metrics.extend(error_metrics(
                "attitude", &quantity, &e[kind], *bound, "deg", *window,
            ));
        }
    }
    ExperimentOutcome {
        name: "attitude".to_string(),
        metrics,
        figure: Figure {
            name: "attitude".to_string(),
            title: "Attitude hold and steps (attitude mode): setpoint vs truth".to_string(),
            panels,
        },
        notes: Vec::new(),
        step_responses,
    }
}

/// What an altitude setpoint is measured from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetpointFrame {
    /// The floor, as the truth's altitude is (the reference firmware: its height is the rangefinder's).
    Floor,
    /// The firmware's own origin, somewhere unknown to the judge (PX4: its EKF's, which follows the GPS):
    /// only the setpoint's changes since the switch count.
    Own,
}

/// Altitude hold: truth altitude against the firmware's altitude setpoint (POSITION_TARGET_LOCAL_NED z), or
/// against `at_switch_m` (the true altitude at the mode switch, `switch_s`) where the firmware publishes no
/// finite setpoint. A setpoint in the firmware's `Own` frame is taken as `at_switch_m` plus its change since
/// its first finite value after the switch. `plot_from_s` shows the lead-in (the manual phase) before `window`.
pub fn altitude(
    history: &History,
    plot_from_s: f64,
    window: [f64; 2],
    (switch_s, at_switch_m): (f64, f64),
    frame: SetpointFrame,
) -> ExperimentOutcome {
    let fallback_m = at_switch_m;
    // PX4 sends NaN for a position it does not hold (its z in attitude mode, and while the altitude mode
    // brakes the climb): only finite setpoints count.
    let finite_altitude = |p: &[f64; 3]| Some(-p[2]).filter(|z| z.is_finite());
    let published = history
        .position_target_ned_m
        .window(window[0], window[1])
        .iter()
        .any(|(_, p)| finite_altitude(p).is_some());
    let setpoint_at = |t: f64| {
        history
            .position_target_ned_m
            .at(t)
            .and_then(|p| finite_altitude(&p))
    };
    let first_after_switch = history
        .position_target_ned_m
        .window(switch_s, window[1])
        .iter()
        .find_map(|(_, p)| finite_altitude(p));
    let offset_m = match (frame, first_after_switch) {
        (SetpointFrame::Own, Some(setpoint)) => at_switch_m - setpoint,
        _ => 0.0,
    };
    let reference_at = |t: f64| -> f64 {
        if published {
            setpoint_at(t).map_or(fallback_m, |setpoint| setpoint + offset_m)
        } else {
            fallback_m
        }
    };
    let mut panel = Panel {
        title: "altitude".to_string(),
        unit: "m".to_string(),
        judged_s: vec![window],
        bound: Some(Bound::AroundReference(ALTITUDE_BOUND_CM / 100.0)),
        ..Panel::default()
    };
    let mut errors = Vec::new();
    for (t, p) in history.truth_pos_ned_m.window(plot_from_s, window[1]) {
        let actual = -p[2];
        let reference = reference_at(*t);
        panel.actual.push((*t, actual));
        panel.reference.push((*t, reference));
        if *t >= window[0] {
            errors.push((actual - reference) * 100.0);
        }
    }
    let mut notes = Vec::new();
    if !published {
        notes.push(format!(
            "the firmware published no POSITION_TARGET_LOCAL_NED: reference is the altitude at the switch, {fallback_m:.3} m"
        ));
    }
    ExperimentOutcome {
        name: "altitude".to_string(),
        metrics: error_metrics(
            "altitude",
            "altitude",
            &errors,
            ALTITUDE_BOUND_CM,
            "cm",
            window,
        ),
        figure: Figure {
            name: "altitude".to_string(),
            title: "Altitude hold after the switch from attitude to altitude mode".to_string(),
            panels: vec![panel],
        },
        notes,
        step_responses: Vec::new(),
    }
}

/// Hovering over (`name` = `hover`) or tracking (`track`) the mark: horizontal distance between the truth
/// position and the mark's, judged over `window`.
pub fn over_mark(
    history: &History,
    name: &str,
    window: [f64; 2],
    plot_from_s: f64,
) -> ExperimentOutcome {
    // Each component within the bound is necessary for the distance to be.
    let mut north = Panel {
        title: "north".to_string(),
        unit: "m".to_string(),
        judged_s: vec![window],
        bound: Some(Bound::AroundReference(POSITION_BOUND_CM / 100.0)),
        ..Panel::default()
    };
    let mut east = Panel {
        title: "east".to_string(),
        ..north.clone()
    };
    let mut distance = Panel {
        title: "distance from the mark".to_string(),
        unit: "cm".to_string(),
        bound: Some(Bound::Below(POSITION_BOUND_CM)),
        ..north.clone()
    };
    let mut errors = Vec::new();
    for (t, p) in history.truth_pos_ned_m.window(plot_from_s, window[1]) {
        let Some(mark) = nearest(&history.target_pos_ned_m, *t) else {
            continue;
        };
        let error_cm = (p[0] - mark[0]).hypot(p[1] - mark[1]) * 100.0;
        north.actual.push((*t, p[0]));
        north.reference.push((*t, mark[0]));
        east.actual.push((*t, p[1]));
        east.reference.push((*t, mark[1]));
        distance.actual.push((*t, error_cm));
        distance.reference.push((*t, 0.0));
        if *t >= window[0] {
            errors.push(error_cm);
        }
    }
    let (title, quantity) = if name == "track" {
        (
            "Tracking the mark moving at 0.3 m/s: mark vs truth",
            "track",
        )
    } else {
        ("Hovering over the mark: mark vs truth", "hover")
    };
    ExperimentOutcome {
        name: name.to_string(),
        metrics: error_metrics(name, quantity, &errors, POSITION_BOUND_CM, "cm", window),
        figure: Figure {
            name: name.to_string(),
            title: title.to_string(),
            panels: vec![north, east, distance],
        },
        notes: Vec::new(),
        step_responses: Vec::new(),
    }
}

/// What was flown from `from_s` to `to_s` by an experiment that stopped before it could be judged: the
/// truth's altitude, its distance from the mark (against the position bound) and its roll and pitch, so a
/// failed run still shows what the vehicle did.
pub fn flown(history: &History, name: &str, [from_s, to_s]: [f64; 2]) -> Figure {
    let panel = |title: &str, unit: &str| Panel {
        title: title.to_string(),
        unit: unit.to_string(),
        ..Panel::default()
    };
    let mut altitude = panel("altitude", "m");
    let mut distance = Panel {
        bound: Some(Bound::Below(POSITION_BOUND_CM)),
        ..panel("distance from the mark", "cm")
    };
    let mut roll = panel("roll", "deg");
    let mut pitch = panel("pitch", "deg");
    for (t, p) in history.truth_pos_ned_m.window(from_s, to_s) {
        altitude.actual.push((*t, -p[2]));
        if let Some(mark) = nearest(&history.target_pos_ned_m, *t) {
            distance
                .actual
                .push((*t, (p[0] - mark[0]).hypot(p[1] - mark[1]) * 100.0));
            distance.reference.push((*t, 0.0));
        }
    }
    for (t, e) in history.truth_attitude.window(from_s, to_s) {
        let [r, p, _] = e.degrees();
        roll.actual.push((*t, r));
        pitch.actual.push((*t, p));
    }
    Figure {
        name: name.to_string(),
        title: format!("{name}: not completed, what was flown until it stopped"),
        panels: vec![altitude, distance, roll, pitch],
    }
}

/// The mark sample at `t` (latest at or before, else the first after).
fn nearest(series: &Series<[f64; 3]>, t: f64) -> Option<[f64; 3]> {
    series
        .at(t)
        .or_else(|| series.all().first().map(|(_, v)| *v))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn euler_deg(roll: f64, pitch: f64, yaw: f64) -> Euler {
        Euler {
            roll_rad: roll.to_radians(),
            pitch_rad: pitch.to_radians(),
            yaw_rad: yaw.to_radians(),
        }
    }

    #[test]
    fn stats_are_max_abs_and_rms() {
        let s = ErrorStats::of(&[3.0, -4.0]).unwrap();
        assert_eq!(s.max, 4.0);
        assert!((s.rms - (12.5_f64).sqrt()).abs() < 1e-12);
        assert!(ErrorStats::of(&[]).is_none());
    }

    #[test]
    fn empty_series_fails_with_nan() {
        let m = error_metrics("hover", "hover", &[], 10.0, "cm", [0.0, 1.0]);
        assert_eq!(m.len(), 2);
        assert!(
            m.iter()
                .all(|m| !m.pass && m.value.is_nan() && m.samples == 0)
        );
    }

    #[test]
    fn wrap_keeps_differences_short() {
        assert_eq!(wrap_deg(350.0), -10.0);
        assert_eq!(wrap_deg(-190.0), 170.0);
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
    }

    #[test]
    fn attitude_errors_skip_settling_and_wrap_yaw() {
        let mut h = History::default();
        for i in 0..100 {
            let t = f64::from(i) * 0.1;
            // 1° pitch error throughout; a big transient in the first 0.5 s; yaw near ±180°.
            let pitch = if t < 0.5 { 30.0 } else { 1.0 };
            h.truth_attitude.push(t, euler_deg(0.0, pitch, -179.0));
        }
        let seg = AttitudeSegment {
            step: false,
            from_s: 0.0,
            judged_from_s: 0.5,
            to_s: 10.0,
            reference: euler_deg(0.0, 0.0, 179.0),
        };
        let out = attitude(&h, &[seg]);
        let get = |m: &str| out.metrics.iter().find(|x| x.metric == m).unwrap().clone();
        assert!((get("pitch_error_max").value - 1.0).abs() < 1e-9);
        assert!((get("yaw_error_max").value - 2.0).abs() < 1e-6);
        assert_eq!(get("pitch_error_max").samples, 95);
        assert!(out.pass());
        assert_eq!(out.figure.panels.len(), 3);
        let seg_bad = AttitudeSegment {
            reference: euler_deg(0.0, -2.5, 179.0),
            ..seg
        };
        assert!(!attitude(&h, &[seg_bad]).pass());
        let step = AttitudeSegment {
            step: true,
            from_s: 5.0,
            judged_from_s: 6.0,
            ..seg
        };
        let hold = AttitudeSegment { to_s: 5.0, ..seg };
        let out = attitude(&h, &[hold, step]);
        assert_eq!(out.metrics.len(), 12);
        assert!(out.step_responses.is_empty(), "the same reference: no step");
        assert_eq!(out.figure.panels[1].judged_s, vec![[0.5, 5.0], [6.0, 10.0]]);
        assert_eq!(
            out.figure.panels[2].bound,
            Some(Bound::AroundReference(YAW_BOUND_DEG))
        );
        assert!(
            out.metrics
                .iter()
                .any(|m| m.metric == "pitch_step_error_max")
        );
    }

    /// A second-order response to a 4° step at 1 s: x(t) = 4 (1 − e^(−ζωt) (cos ω_d t + ζω/ω_d sin ω_d t)).
    fn second_order(zeta: f64, omega: f64) -> Vec<(f64, f64)> {
        let omega_d = omega * (1.0 - zeta * zeta).sqrt();
        (0..=4000)
            .map(|i| {
                let t = f64::from(i) * 0.001;
                let x = 1.0
                    - (-zeta * omega * t).exp()
                        * ((omega_d * t).cos() + zeta * omega / omega_d * (omega_d * t).sin());
                (1.0 + t, 4.0 * x)
            })
            .collect()
    }

    #[test]
    fn step_response_has_rise_time_overshoot_and_settling_time() {
        let (zeta, omega) = (0.5, 10.0);
        let r = StepResponse::of("roll", 0.0, 4.0, 1.0, &second_order(zeta, omega)).unwrap();
        // Overshoot of a second-order system: e^(−πζ/√(1−ζ²)) = 16.3 %.
        let expected = (-std::f64::consts::PI * zeta / (1.0 - zeta * zeta).sqrt()).exp() * 100.0;
        assert!((r.overshoot_pct.unwrap() - expected).abs() < 0.1, "{r:?}");
        // Rise time 10–90 % of ζ = 0.5, ω = 10: about 0.164 s; settling (5 %) about 0.53 s.
        assert!((r.rise_time_s.unwrap() - 0.164).abs() < 0.01, "{r:?}");
        assert!((r.settling_time_s.unwrap() - 0.53).abs() < 0.05, "{r:?}");
        assert_eq!((r.from_deg, r.to_deg, r.at_s), (0.0, 4.0, 1.0));
        // A step down is measured the same way.
        let down: Vec<(f64, f64)> = second_order(zeta, omega)
            .into_iter()
            .map(|(t, v)| (t, 4.0 - v))
            .collect();
        let d = StepResponse::of("roll", 4.0, 0.0, 1.0, &down).unwrap();
        assert!((d.overshoot_pct.unwrap() - expected).abs() < 0.1, "{d:?}");
        // Never reaching 90 %: no rise time, no settling.
        let slow: Vec<(f64, f64)> = (0..100).map(|i| (f64::from(i) * 0.01, 2.0)).collect();
        let s = StepResponse::of("pitch", 0.0, 4.0, 0.0, &slow).unwrap();
        assert_eq!((s.rise_time_s, s.settling_time_s), (None, None));
        assert_eq!(s.overshoot_pct, Some(0.0));
        assert!(StepResponse::of("yaw", 10.0, 10.05, 0.0, &slow).is_none());
    }

    #[test]
    fn attitude_steps_have_their_responses() {
        let mut h = History::default();
        let response = second_order(0.5, 10.0);
        for i in 0..1000 {
            let t = f64::from(i) * 0.005;
            let roll = if t < 1.0 {
                0.0
            } else {
                response
                    .iter()
                    .find(|(at, _)| *at >= t)
                    .map_or(4.0, |(_, v)| *v)
            };
            h.truth_attitude.push(t, euler_deg(roll, 0.0, 0.0));
        }
        let hold = AttitudeSegment {
            step: false,
            from_s: 0.0,
            judged_from_s: 0.5,
            to_s: 1.0,
            reference: euler_deg(0.0, 0.0, 0.0),
        };
        let step = AttitudeSegment {
            step: true,
            from_s: 1.0,
            judged_from_s: 2.0,
            to_s: 5.0,
            reference: euler_deg(4.0, 0.0, 0.0),
        };
        let out = attitude(&h, &[hold, step]);
        assert_eq!(out.step_responses.len(), 1, "{:?}", out.step_responses);
        let r = &out.step_responses[0];
        assert_eq!(r.axis, "roll");
        assert!((r.overshoot_pct.unwrap() - 16.3).abs() < 0.5, "{r:?}");
    }

    #[test]
    fn altitude_uses_published_setpoint_or_fallback() {
        let mut h = History::default();
        for i in 0..50 {
            let t = f64::from(i) * 0.1;
            h.truth_pos_ned_m.push(t, [0.0, 0.0, -1.52]);
        }
        let out = altitude(&h, 0.0, [1.0, 5.0], (1.0, 1.5), SetpointFrame::Floor);
        assert!(
            (out.metrics[0].value - 2.0).abs() < 1e-6,
            "{:?}",
            out.metrics
        );
        assert_eq!(out.notes.len(), 1);
        for i in 0..50 {
            h.position_target_ned_m
                .push(f64::from(i) * 0.1, [0.0, 0.0, -1.6]);
        }
        let out = altitude(&h, 0.0, [1.0, 5.0], (1.0, 1.5), SetpointFrame::Floor);
        assert!((out.metrics[0].value - 8.0).abs() < 1e-6);
        assert!(!out.pass());
        assert!(out.notes.is_empty());
        // In the firmware's own frame only the setpoint's change counts: held, the reference is the
        // altitude at the switch (1.5 m, 2 cm off); a setpoint 10 cm higher from 3 s on moves it up.
        let out = altitude(&h, 0.0, [1.0, 5.0], (1.0, 1.5), SetpointFrame::Own);
        assert!(
            (out.metrics[0].value - 2.0).abs() < 1e-6,
            "{:?}",
            out.metrics
        );
        h.position_target_ned_m = Series::default();
        for i in 0..50 {
            let up = if i < 30 { 1.6 } else { 1.7 };
            h.position_target_ned_m
                .push(f64::from(i) * 0.1, [0.0, 0.0, -up]);
        }
        let out = altitude(&h, 0.0, [1.0, 5.0], (1.0, 1.5), SetpointFrame::Own);
        assert!(
            (out.metrics[0].value - 8.0).abs() < 1e-6,
            "{:?}",
            out.metrics
        );
        // PX4's NaN altitude at the switch (attitude mode) and while braking: the first finite setpoint
        // after the switch is the base, the NaN gaps fall back to the altitude at the switch.
        h.position_target_ned_m = Series::default();
        for i in 0..50 {
            let z = if i <= 12 { f64::NAN } else { -1.6 };
            h.position_target_ned_m
                .push(f64::from(i) * 0.1, [f64::NAN, f64::NAN, z]);
        }
        let out = altitude(&h, 0.0, [1.0, 5.0], (1.0, 1.5), SetpointFrame::Own);
        let rms = &out.metrics[1];
        assert!(
            (out.metrics[0].value - 2.0).abs() < 1e-6 && rms.value.is_finite(),
            "{:?}",
            out.metrics
        );
    }

    #[test]
    fn what_was_flown_is_plotted_for_a_stopped_experiment() {
        let mut h = History::default();
        for i in 0..100 {
            let t = f64::from(i) * 0.1;
            h.target_pos_ned_m.push(t, [0.0, 0.0, 0.0]);
            h.truth_pos_ned_m.push(t, [0.03, 0.04, -1.5]);
            h.truth_attitude.push(t, euler_deg(1.0, -2.0, 0.0));
        }
        let f = flown(&h, "hover", [2.0, 5.0]);
        assert_eq!(f.name, "hover");
        assert_eq!(f.panels.len(), 4);
        assert!(f.panels.iter().all(|p| p.actual.len() == 30));
        assert!((f.panels[1].actual[0].1 - 5.0).abs() < 1e-9);
        assert_eq!(f.panels[1].bound, Some(Bound::Below(POSITION_BOUND_CM)));
        assert!((f.panels[3].actual[0].1 + 2.0).abs() < 1e-9);
    }

    #[test]
    fn over_mark_measures_horizontal_distance() {
        let mut h = History::default();
        for i in 0..100 {
            let t = f64::from(i) * 0.1;
            h.target_pos_ned_m.push(t, [0.3 * t, 0.0, 0.0]);
            h.truth_pos_ned_m.push(t, [0.3 * t - 0.03, 0.04, -1.5]);
        }
        let out = over_mark(&h, "track", [2.0, 10.0], 0.0);
        assert!((out.metrics[0].value - 5.0).abs() < 1e-6);
        assert!(out.pass());
        assert_eq!(out.metrics[0].metric, "track_error_max");
        assert_eq!(out.figure.panels[0].actual.len(), 100);
    }
}
