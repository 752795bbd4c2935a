//! Test harness: the cascade (on the truth, or on the estimator fed by the sensor suite) flying the plant.
//!
//! One tick is the HIL cycle: sensors sampled on the truth at 250 Hz, estimator fed, controller at 250 Hz,
//! physics `advance(1/250, commands, 0.001)`.

use std::fmt;

use nalgebra::Vector3;

use super::{AttitudeSetpoint, Cascade, Gains, NavState, PositionSetpoint};
use crate::battery::BatteryConfig;
use crate::environment::WindConfig;
use crate::estimate::{Estimator, EstimatorConfig};
use crate::sensors::SensorSuite;
use crate::target::{GroundTarget, TargetPath};
use crate::vehicle::Vehicle;
use crate::{Airframe, Environment, RigidBodyState, Truth};

/// Control and IMU rate, Hz.
pub(crate) const RATE_HZ: f64 = 250.0;
/// Control period, s.
pub(crate) const DT_S: f64 = 1.0 / RATE_HZ;
/// Largest physics substep, s.
const PHYSICS_STEP_S: f64 = 0.001;

/// Light gusts: a 0.28 m/s mean wind from the south-west plus 0.3 m/s σ gusts (2 s correlation).
pub(crate) const LIGHT_GUSTS: WindConfig = WindConfig {
    mean_ned_m_s: Vector3::new(0.2, 0.2, 0.0),
    gust_sigma_m_s: 0.3,
    gust_time_constant_s: 2.0,
};

/// Maximum and RMS of an error signal.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Stats {
    max: f64,
    sum_sq: f64,
    count: usize,
}

impl Stats {
    pub fn add(&mut self, error: f64) {
        self.max = self.max.max(error.abs());
        self.sum_sq += error * error;
        self.count += 1;
    }

    pub fn max(&self) -> f64 {
        self.max
    }

    pub fn rms(&self) -> f64 {
        (self.sum_sq / self.count.max(1) as f64).sqrt()
    }
}

/// Errors of one flight against the paper's bounds (from the truth).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Report {
    /// Roll, pitch, yaw of the truth against the attitude setpoint, degrees.
    pub roll_deg: Stats,
    pub pitch_deg: Stats,
    pub yaw_deg: Stats,
    /// Height against its setpoint, m.
    pub altitude_m: Stats,
    /// Horizontal distance from the setpoint over the mark, m.
    pub horizontal_m: Stats,
    /// Estimate against truth (only when flying on the estimator): attitude angle (deg), horizontal position
    /// relative to the mark (m), horizontal velocity (m/s), height (m).
    pub est_attitude_deg: Stats,
    pub est_position_m: Stats,
    pub est_velocity_m_s: Stats,
    pub est_height_m: Stats,
}

impl Report {
    /// Panics unless within the paper's bounds: roll/pitch < 2°, yaw < 5°, altitude < 5 cm, horizontal < 10 cm.
    pub fn assert_paper_bounds(&self) {
        assert!(self.roll_deg.max() < 2.0, "roll {}", self);
        assert!(self.pitch_deg.max() < 2.0, "pitch {}", self);
        assert!(self.yaw_deg.max() < 5.0, "yaw {}", self);
        assert!(self.altitude_m.max() < 0.05, "altitude {}", self);
        assert!(self.horizontal_m.max() < 0.10, "horizontal {}", self);
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let row = |f: &mut fmt::Formatter<'_>, name: &str, s: &Stats, unit: &str| {
            writeln!(
                f,
                "  {name:<22} max {:>8.4} {unit:<3} rms {:>8.4} {unit}",
                s.max(),
                s.rms()
            )
        };
        writeln!(f)?;
        row(f, "roll error", &self.roll_deg, "deg")?;
        row(f, "pitch error", &self.pitch_deg, "deg")?;
        row(f, "yaw error", &self.yaw_deg, "deg")?;
        row(f, "altitude error", &self.altitude_m, "m")?;
        row(f, "horizontal error", &self.horizontal_m, "m")?;
        if self.est_attitude_deg.count > 0 {
            row(f, "estimate attitude err", &self.est_attitude_deg, "deg")?;
            row(f, "estimate position err", &self.est_position_m, "m")?;
            row(f, "estimate velocity err", &self.est_velocity_m_s, "m/s")?;
            row(f, "estimate height err", &self.est_height_m, "m")?;
        }
        Ok(())
    }
}

/// The sensor suite and the estimator riding on it.
pub(crate) struct Sensing {
    pub suite: SensorSuite,
    pub estimator: Estimator,
}

/// A vehicle, its controller and (optionally) its sensing, flying over a ground target's mark.
pub(crate) struct Flight {
    pub vehicle: Vehicle,
    pub cascade: Cascade,
    pub target: GroundTarget,
    pub sensing: Option<Sensing>,
    /// Fly on the estimate (true) or on the truth (false).
    pub on_estimate: bool,
    /// The pack as the controller's airframe has it: the plant's battery voltage over its nominal voltage
    /// is the supply fraction the actuator layer compensates.
    pub controller_battery: BatteryConfig,
}

impl Flight {
    /// The plant flies `truth_airframe`; the controller believes `controller_airframe`.
    pub fn new(truth_airframe: &Airframe, controller_airframe: &Airframe, seed: u64) -> Self {
        let environment = Environment::default();
        let cascade = Cascade::new(
            controller_airframe,
            &Gains::default(),
            environment.gravity_m_s2,
        );
        Self {
            vehicle: Vehicle::new(truth_airframe.clone(), environment, seed),
            cascade,
            target: GroundTarget::new(TargetPath::default()),
            sensing: None,
            on_estimate: false,
            controller_battery: controller_airframe.battery.clone(),
        }
    }

    /// Adds the sensor suite (the truth airframe's `[sensors]`) and the estimator (the controller's airframe).
    pub fn with_sensing(
        mut self,
        controller_airframe: &Airframe,
        config: &EstimatorConfig,
        seed: u64,
    ) -> Self {
        let sensors = &self.vehicle.airframe().sensors;
        self.sensing = Some(Sensing {
            suite: SensorSuite::new(sensors, RATE_HZ, seed),
            estimator: Estimator::new(controller_airframe, config),
        });
        self
    }

    /// Teleports the vehicle to a hover at `pos_ned_m`, level, rotors at the hover speed.
    pub fn start_hover(&mut self, pos_ned_m: Vector3<f64>) {
        let airframe = self.vehicle.airframe();
        let hover = airframe.hover_speed_rad_s(self.vehicle.environment().gravity_m_s2);
        let state = RigidBodyState {
            pos_ned_m,
            rotor_speed_rad_s: [hover; crate::ROTOR_COUNT],
            ..RigidBodyState::default()
        };
        self.vehicle.set_state(state);
        self.cascade
            .set_rotor_speed_estimate(state.rotor_speed_rad_s);
    }

    /// The truth as the controller's frame sees it: horizontally relative to the mark.
    pub fn truth_nav(&self, truth: &Truth) -> NavState {
        let t = truth.time_s;
        let mark = self.target.position_ned_m(t);
        let mark_vel = self.target.velocity_ned_m_s(t);
        let mut nav = NavState::from_state(&truth.state);
        nav.pos_ned_m -= Vector3::new(mark.x, mark.y, 0.0);
        nav.vel_ned_m_s -= Vector3::new(mark_vel.x, mark_vel.y, 0.0);
        nav
    }

    /// Samples the sensors on the truth and feeds the estimator (when sensing).
    fn sense(&mut self, truth: &Truth) {
        let Some(sensing) = &mut self.sensing else {
            return;
        };
        let frame = sensing
            .suite
            .sample(truth, self.vehicle.environment(), &self.target);
        // The harness's land detector is the truth's ground contact.
        sensing.estimator.set_airborne(!truth.on_ground);
        sensing.estimator.on_sensor_frame(&frame);
    }

    /// Motors off for `duration_s` while the sensors and the estimator run (landed, before arming).
    pub fn idle(&mut self, duration_s: f64) {
        let end_s = self.vehicle.time_s() + duration_s;
        while self.vehicle.time_s() < end_s - 0.5 * DT_S {
            let truth = self.vehicle.truth();
            self.sense(&truth);
            self.vehicle
                .advance(DT_S, &[0.0; crate::ROTOR_COUNT], PHYSICS_STEP_S);
        }
    }

    /// One HIL cycle toward `setpoint` (in the controller's frame); returns the attitude setpoint used.
    pub fn tick(&mut self, setpoint: &PositionSetpoint) -> AttitudeSetpoint {
        let truth = self.vehicle.truth();
        self.sense(&truth);
        let nav = match (&self.sensing, self.on_estimate) {
            (Some(sensing), true) => sensing.estimator.nav_state(),
            _ => self.truth_nav(&truth),
        };
        let attitude = self.cascade.position(&nav, setpoint, DT_S);
        let torque_thrust = self.cascade.attitude(&nav, &attitude, DT_S);
        self.cascade.set_supply_fraction(
            self.controller_battery
                .supply_fraction(self.vehicle.battery().voltage_v),
        );
        let commands = self.cascade.actuator(&torque_thrust, DT_S);
        self.vehicle.advance(DT_S, &commands, PHYSICS_STEP_S);
        attitude
    }

    /// Flies `duration_s` with `setpoint(t)`; errors from `measure_from_s` (absolute sim time) on.
    pub fn fly(
        &mut self,
        duration_s: f64,
        measure_from_s: f64,
        mut setpoint: impl FnMut(f64) -> PositionSetpoint,
    ) -> Report {
        let mut report = Report::default();
        let end_s = self.vehicle.time_s() + duration_s;
        while self.vehicle.time_s() < end_s - 0.5 * DT_S {
            let sp = setpoint(self.vehicle.time_s());
            let attitude = self.tick(&sp);
            let truth = self.vehicle.truth();
            if truth.time_s < measure_from_s {
                continue;
            }
            let (roll_sp, pitch_sp, yaw_sp) = attitude.att_frd_to_ned.euler_angles();
            let (roll, pitch, yaw) = truth.euler_rad();
            report.roll_deg.add(wrap_deg(roll - roll_sp));
            report.pitch_deg.add(wrap_deg(pitch - pitch_sp));
            report.yaw_deg.add(wrap_deg(yaw - yaw_sp));
            let nav = self.truth_nav(&truth);
            report.altitude_m.add(nav.pos_ned_m.z - sp.pos_ned_m.z);
            report
                .horizontal_m
                .add((nav.pos_ned_m - sp.pos_ned_m).xy().norm());
            if let (Some(sensing), true) = (&self.sensing, self.on_estimate) {
                let estimate = sensing.estimator.nav_state();
                let angle = estimate
                    .att_frd_to_ned
                    .angle_to(&truth.state.att_frd_to_ned);
                report.est_attitude_deg.add(angle.to_degrees());
                report
                    .est_position_m
                    .add((estimate.pos_ned_m - nav.pos_ned_m).xy().norm());
                report
                    .est_velocity_m_s
                    .add((estimate.vel_ned_m_s - nav.vel_ned_m_s).xy().norm());
                report
                    .est_height_m
                    .add(estimate.pos_ned_m.z - nav.pos_ned_m.z);
            }
        }
        report
    }
}

fn wrap_deg(angle_rad: f64) -> f64 {
    crate::estimate::wrap_pi(angle_rad).to_degrees()
}
