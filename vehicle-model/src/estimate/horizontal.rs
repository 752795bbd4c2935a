//! Horizontal position of the vehicle relative to the camera's mark, and the relative velocity: the 25 Hz
//! camera fused with the horizontal acceleration, the camera's latency compensated by replay.
//!
//! Every IMU step stores the filter state and the input that produced it in a fixed ring. A mark observation
//! captured at t_c (delivered later) is fused into the stored state at t_c, and the stored inputs are replayed
//! up to now, rewriting the ring so that later observations build on it.

use nalgebra::{Vector2, Vector3};

use super::axis::{AxisFilter, AxisNoise};

/// IMU steps kept for replay (0.5 s at 250 Hz): observations captured earlier than that are dropped.
const HISTORY_LEN: usize = 125;
/// Initial standard deviations: relative position (unknown until the first fix), velocity, bias.
const INITIAL_SIGMA: Vector3<f64> = Vector3::new(10.0, 0.5, 0.2);
/// Times closer than this are the same IMU instant, s.
pub(super) const TIME_TOLERANCE_S: f64 = 1e-6;
/// Variance of the zero-velocity observation fused while the vehicle rests on the floor, (m/s)².
const AT_REST_VELOCITY_VARIANCE: f64 = 1e-4;

/// The two horizontal axes (north, east) after one IMU step, and the input of that step.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Snapshot {
    time_s: f64,
    accel_ne_m_s2: Vector2<f64>,
    dt_s: f64,
    at_rest: bool,
    axes: [AxisFilter; 2],
}

/// Horizontal channel.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct HorizontalFilter {
    axes: [AxisFilter; 2],
    noise: AxisNoise,
    compensate_latency: bool,
    timeout_s: f64,
    /// Ring of snapshots, allocated once; `newest` indexes the latest of `len` valid ones.
    history: Box<[Snapshot]>,
    newest: usize,
    len: usize,
    last_mark_s: Option<f64>,
}

impl HorizontalFilter {
    pub fn new(noise: AxisNoise, compensate_latency: bool, timeout_s: f64) -> Self {
        let axes = [AxisFilter::new(0.0, INITIAL_SIGMA); 2];
        let empty = Snapshot {
            time_s: f64::NEG_INFINITY,
            accel_ne_m_s2: Vector2::zeros(),
            dt_s: 0.0,
            at_rest: false,
            axes,
        };
        Self {
            axes,
            noise,
            compensate_latency,
            timeout_s,
            history: vec![empty; HISTORY_LEN].into_boxed_slice(),
            newest: 0,
            len: 0,
            last_mark_s: None,
        }
    }

    /// Vehicle position relative to the mark, north and east, m.
    pub fn position_m(&self) -> Vector2<f64> {
        Vector2::new(self.axes[0].position(), self.axes[1].position())
    }

    /// Vehicle velocity relative to the mark, north and east, m/s.
    pub fn velocity_m_s(&self) -> Vector2<f64> {
        Vector2::new(self.axes[0].velocity(), self.axes[1].velocity())
    }

    /// Capture time of the last observation fused, s.
    pub fn last_mark_s(&self) -> Option<f64> {
        self.last_mark_s
    }

    /// True when an observation captured within the timeout before `now_s` was fused.
    pub fn position_ok(&self, now_s: f64) -> bool {
        self.last_mark_s
            .is_some_and(|t| now_s - t <= self.timeout_s)
    }

    /// Propagates one IMU step under the horizontal NED acceleration and records it. `at_rest`: the vehicle
    /// stands on the floor, so its velocity is known to be zero and is fused as such (without it, an
    /// unaided filter integrates the accelerometer's residual tilt error into metres of drift before
    /// take-off).
    pub fn predict(&mut self, time_s: f64, accel_ne_m_s2: Vector2<f64>, dt_s: f64, at_rest: bool) {
        step(&mut self.axes, accel_ne_m_s2, dt_s, at_rest, &self.noise);
        self.newest = (self.newest + 1) % HISTORY_LEN;
        self.len = (self.len + 1).min(HISTORY_LEN);
        self.history[self.newest] = Snapshot {
            time_s,
            accel_ne_m_s2,
            dt_s,
            at_rest,
            axes: self.axes,
        };
    }

    /// Fuses the vehicle's position relative to the mark (north, east) observed at `capture_time_s`.
    pub fn on_mark(&mut self, capture_time_s: f64, position_m: Vector2<f64>, variance_m2: f64) {
        let reacquired = !self.position_ok(capture_time_s);
        let fuse = |axes: &mut [AxisFilter; 2]| {
            for (axis, measured) in axes.iter_mut().zip(position_m.iter()) {
                if reacquired {
                    axis.reset_position(*measured, variance_m2);
                } else {
                    axis.update_position(*measured, variance_m2);
                }
            }
        };
        if !self.compensate_latency || self.len == 0 {
            fuse(&mut self.axes);
        } else {
            // The newest snapshot at or before the capture (ages counted back from the newest).
            let Some(age) = (0..self.len).find(|age| {
                self.history[(self.newest + HISTORY_LEN - age) % HISTORY_LEN].time_s
                    <= capture_time_s + TIME_TOLERANCE_S
            }) else {
                return;
            };
            let start = (self.newest + HISTORY_LEN - age) % HISTORY_LEN;
            let mut axes = self.history[start].axes;
            fuse(&mut axes);
            self.history[start].axes = axes;
            for step in 1..=age {
                let snapshot = &mut self.history[(start + step) % HISTORY_LEN];
                self::step(
                    &mut axes,
                    snapshot.accel_ne_m_s2,
                    snapshot.dt_s,
                    snapshot.at_rest,
                    &self.noise,
                );
                snapshot.axes = axes;
            }
            self.axes = axes;
        }
        self.last_mark_s = Some(
            self.last_mark_s
                .map_or(capture_time_s, |t| t.max(capture_time_s)),
        );
    }
}

/// One IMU step of both axes: propagated under the acceleration, and held still when at rest.
fn step(
    axes: &mut [AxisFilter; 2],
    accel_ne_m_s2: Vector2<f64>,
    dt_s: f64,
    at_rest: bool,
    noise: &AxisNoise,
) {
    for (axis, accel) in axes.iter_mut().zip(accel_ne_m_s2.iter()) {
        axis.predict(*accel, dt_s, noise);
        if at_rest {
            axis.update_velocity(0.0, AT_REST_VELOCITY_VARIANCE);
        }
    }
}
