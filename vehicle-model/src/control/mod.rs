//! The paper's controllers as pure math: a cascade of PIDs with feedforward, linearised by feedback.
//!
//! Layout (the paper's Figure 3, backstepping order):
//! - [`position`]: a_d = acc_ref + PID(p_ref − p, v_ref − v); f = m·(a_d − g·e_z) → thrust U₁ = |f| and the
//!   desired attitude (body z along −f, heading from the yaw reference).
//! - [`attitude`]: α_d = PID(attitude error on SO(3), rate error) → τ = I·α_d + ω×(I·ω) + ω×h_r − M̂_flap.
//! - [`actuator`]: invert the airframe's mixer for ω², saturate with thrust and roll/pitch before yaw,
//!   compensate the first-order motor lag: u = (T·ω̇_d + ω_d)/K.
//! - [`pid`]: the PID with feedforward every layer uses; [`gains`]: the TOML gain file.
//!
//! Every step is allocation-free. Mass, inertia, rotor inertia, mixer and motor constants come from the
//! airframe file given to [`Cascade::new`]; the gains are kinematic (m → m/s², rad → rad/s²).

pub mod actuator;
pub mod attitude;
pub mod gains;
pub mod pid;
pub mod position;

use nalgebra::{UnitQuaternion, Vector3};

pub use actuator::ActuatorController;
pub use attitude::AttitudeController;
pub use gains::{ActuatorGains, AttitudeGains, Gains, GainsError, PidGains, PositionGains};
pub use pid::Pid;
pub use position::PositionController;

use crate::{Airframe, MotorCommands};

/// What the controllers know of the vehicle: the estimator's output (or the truth, in tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavState {
    /// Position in NED, m (horizontally relative to the camera's mark when flying on the camera).
    pub pos_ned_m: Vector3<f64>,
    /// Velocity in NED, m/s (relative to the mark when flying on the camera).
    pub vel_ned_m_s: Vector3<f64>,
    /// Attitude, body FRD → NED.
    pub att_frd_to_ned: UnitQuaternion<f64>,
    /// Body rate, FRD, rad/s.
    pub rate_frd_rad_s: Vector3<f64>,
}

impl NavState {
    /// The controller's view of a rigid-body state (the truth, for tests and for ideal-state runs).
    pub fn from_state(state: &crate::RigidBodyState) -> Self {
        Self {
            pos_ned_m: state.pos_ned_m,
            vel_ned_m_s: state.vel_ned_m_s,
            att_frd_to_ned: state.att_frd_to_ned,
            rate_frd_rad_s: state.rate_frd_rad_s,
        }
    }
}

/// Reference for the position layer, with its derivatives as feedforward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionSetpoint {
    /// Position reference, NED, m.
    pub pos_ned_m: Vector3<f64>,
    /// Velocity reference (feedforward and derivative reference), NED, m/s.
    pub vel_ned_m_s: Vector3<f64>,
    /// Acceleration reference (feedforward), NED, m/s².
    pub acc_ned_m_s2: Vector3<f64>,
    /// Heading reference, rad (0 = north, positive clockwise seen from above).
    pub yaw_rad: f64,
}

impl PositionSetpoint {
    /// Hold still at a position with a heading.
    pub fn hold(pos_ned_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Self {
            pos_ned_m,
            vel_ned_m_s: Vector3::zeros(),
            acc_ned_m_s2: Vector3::zeros(),
            yaw_rad,
        }
    }
}

/// Reference for the attitude layer: what the position layer produces (or a direct attitude command).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSetpoint {
    /// Desired attitude, body FRD → NED.
    pub att_frd_to_ned: UnitQuaternion<f64>,
    /// Desired body rate (feedforward and derivative reference), in the desired body frame, rad/s.
    pub rate_frd_rad_s: Vector3<f64>,
    /// Collective thrust U₁, N.
    pub thrust_n: f64,
}

/// Output of the attitude layer: collective thrust and body torques for the mixer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueThrust {
    /// Collective thrust U₁, N.
    pub thrust_n: f64,
    /// Body torque, FRD, N·m.
    pub torque_frd_nm: Vector3<f64>,
}

/// The full cascade: position → attitude → actuator. Each layer can also be driven on its own.
#[derive(Debug, Clone, PartialEq)]
pub struct Cascade {
    position: PositionController,
    attitude: AttitudeController,
    actuator: ActuatorController,
}

impl Cascade {
    /// A cascade for this airframe (as the controller believes it to be) with these gains.
    pub fn new(airframe: &Airframe, gains: &Gains, gravity_m_s2: f64) -> Self {
        let actuator = ActuatorController::new(airframe, &gains.actuator);
        Self {
            position: PositionController::new(
                airframe.mass_kg,
                actuator.max_thrust_n(),
                &gains.position,
                gravity_m_s2,
            ),
            attitude: AttitudeController::new(airframe, &gains.attitude),
            actuator,
        }
    }

    /// Position layer: the attitude and thrust that produce the reference's acceleration.
    pub fn position(
        &mut self,
        nav: &NavState,
        setpoint: &PositionSetpoint,
        dt_s: f64,
    ) -> AttitudeSetpoint {
        self.position.update(nav, setpoint, dt_s)
    }

    /// Attitude layer: body torques (with the rigid-body, gyroscopic and flapping terms cancelled).
    pub fn attitude(
        &mut self,
        nav: &NavState,
        setpoint: &AttitudeSetpoint,
        dt_s: f64,
    ) -> TorqueThrust {
        let rotor_speeds = self.actuator.rotor_speed_estimate_rad_s();
        self.attitude.update(nav, setpoint, rotor_speeds, dt_s)
    }

    /// Actuator layer: motor commands in output order, each in `[0, 1]`.
    pub fn actuator(&mut self, torque_thrust: &TorqueThrust, dt_s: f64) -> MotorCommands {
        self.actuator.update(torque_thrust, dt_s)
    }

    /// Tells the actuator layer the supply's voltage over the pack's nominal voltage (see
    /// [`ActuatorController::set_supply_fraction`]).
    pub fn set_supply_fraction(&mut self, supply_fraction: f64) {
        self.actuator.set_supply_fraction(supply_fraction);
    }

    /// Tells the actuator layer the rotors' speeds (e.g. at rest after disarm, or spinning after a teleport).
    pub fn set_rotor_speed_estimate(&mut self, rotor_speed_rad_s: [f64; crate::ROTOR_COUNT]) {
        self.actuator.set_rotor_speed_estimate(rotor_speed_rad_s);
    }

    /// New gains in flight, every layer's state kept (integrators within their new limits): what a
    /// ground station's PARAM_SET does to a flying vehicle.
    pub fn set_gains(&mut self, gains: &Gains) {
        self.position.set_gains(&gains.position);
        self.attitude.set_gains(&gains.attitude);
        self.actuator.set_gains(&gains.actuator);
    }

    /// Empties every integrator and filter; the rotors are assumed at rest.
    pub fn reset(&mut self) {
        self.position.reset();
        self.attitude.reset();
        self.actuator.reset();
    }
}

#[cfg(test)]
mod flight_tests;
#[cfg(test)]
pub(crate) mod harness;

#[cfg(test)]
mod tests {
    use nalgebra::{UnitQuaternion, Vector3};

    use super::harness::{DT_S, Flight, LIGHT_GUSTS, Stats};
    use super::*;
    use crate::airframe::fixtures;

    /// Step response of one signal: overshoot beyond the step, and the time after which it stays within
    /// `band` of the final value (sim time).
    struct StepResponse {
        overshoot: f64,
        settled_after_s: f64,
        final_error: f64,
    }

    fn step_response(samples: &[(f64, f64)], from: f64, to: f64, band: f64) -> StepResponse {
        let direction = (to - from).signum();
        let overshoot = samples
            .iter()
            .map(|(_, x)| (x - to) * direction)
            .fold(0.0, f64::max);
        let settled_after_s = samples
            .iter()
            .rev()
            .find(|(_, x)| (x - to).abs() > band)
            .map_or(0.0, |(t, _)| *t);
        StepResponse {
            overshoot,
            settled_after_s,
            final_error: samples.last().map_or(f64::NAN, |(_, x)| x - to),
        }
    }

    #[test]
    fn attitude_layer_steps_roll_and_yaw_on_the_model() {
        let airframe = fixtures::iris_x();
        let weight = airframe.mass_kg * crate::environment::STANDARD_GRAVITY_M_S2;
        let mut flight = Flight::new(&airframe, &airframe, 1);
        flight.start_hover(Vector3::new(0.0, 0.0, -10.0));
        let roll_step = 10f64.to_radians();
        let yaw_step = 20f64.to_radians();
        let mut roll = Vec::new();
        let mut yaw = Vec::new();
        let mut pitch_cross = Stats::default();
        for (phase, setpoint) in [
            UnitQuaternion::from_euler_angles(roll_step, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_step),
        ]
        .iter()
        .enumerate()
        {
            let start = flight.vehicle.time_s();
            let sp = AttitudeSetpoint {
                att_frd_to_ned: *setpoint,
                rate_frd_rad_s: Vector3::zeros(),
                thrust_n: weight / (setpoint * Vector3::z()).z,
            };
            while flight.vehicle.time_s() < start + 2.0 {
                let nav = NavState::from_state(&flight.vehicle.truth().state);
                let tt = flight.cascade.attitude(&nav, &sp, DT_S);
                let commands = flight.cascade.actuator(&tt, DT_S);
                flight.vehicle.advance(DT_S, &commands, 0.001);
                let (r, p, y) = flight.vehicle.truth().euler_rad();
                let t = flight.vehicle.time_s() - start;
                pitch_cross.add(p.to_degrees());
                if phase == 0 {
                    roll.push((t, r.to_degrees()));
                } else {
                    yaw.push((t, y.to_degrees()));
                }
            }
        }
        let roll = step_response(&roll, 0.0, 10.0, 0.2);
        let yaw = step_response(&yaw, 0.0, 20.0, 0.4);
        println!(
            "attitude step 10° roll: overshoot {:.3}°, within 0.2° after {:.3} s, final error {:.4}°",
            roll.overshoot, roll.settled_after_s, roll.final_error
        );
        println!(
            "attitude step 20° yaw: overshoot {:.3}°, within 0.4° after {:.3} s, final error {:.4}°",
            yaw.overshoot, yaw.settled_after_s, yaw.final_error
        );
        println!("pitch cross-coupling: max {:.4}°", pitch_cross.max());
        assert!(roll.overshoot < 1.0 && roll.settled_after_s < 0.5 && roll.final_error.abs() < 0.1);
        assert!(yaw.overshoot < 2.0 && yaw.settled_after_s < 1.5 && yaw.final_error.abs() < 0.2);
        assert!(pitch_cross.max() < 1.0);
    }

    #[test]
    fn altitude_and_position_steps_on_the_model() {
        let airframe = fixtures::iris_x();
        let mut flight = Flight::new(&airframe, &airframe, 2);
        flight.start_hover(Vector3::new(0.0, 0.0, -1.0));
        let up = PositionSetpoint::hold(Vector3::new(0.0, 0.0, -2.0), 0.0);
        let mut height = Vec::new();
        let start = flight.vehicle.time_s();
        while flight.vehicle.time_s() < start + 5.0 {
            flight.tick(&up);
            height.push((
                flight.vehicle.time_s() - start,
                -flight.vehicle.truth().state.pos_ned_m.z,
            ));
        }
        let altitude = step_response(&height, 1.0, 2.0, 0.02);
        println!(
            "altitude step 1 m: overshoot {:.4} m, within 2 cm after {:.3} s, final error {:.5} m",
            altitude.overshoot, altitude.settled_after_s, altitude.final_error
        );
        assert!(altitude.overshoot < 0.1 && altitude.settled_after_s < 3.0);
        assert!(altitude.final_error.abs() < 0.01);

        let north = PositionSetpoint::hold(Vector3::new(1.0, 0.0, -2.0), 0.0);
        let mut position = Vec::new();
        let mut max_tilt = 0.0f64;
        let start = flight.vehicle.time_s();
        while flight.vehicle.time_s() < start + 6.0 {
            flight.tick(&north);
            let truth = flight.vehicle.truth();
            position.push((flight.vehicle.time_s() - start, truth.state.pos_ned_m.x));
            max_tilt = max_tilt.max((truth.state.att_frd_to_ned * Vector3::z()).z.acos());
        }
        let step = step_response(&position, 0.0, 1.0, 0.02);
        println!(
            "position step 1 m north: overshoot {:.4} m, within 2 cm after {:.3} s, final error {:.5} m, max tilt {:.1}°",
            step.overshoot,
            step.settled_after_s,
            step.final_error,
            max_tilt.to_degrees()
        );
        assert!(
            step.overshoot < 0.1 && step.settled_after_s < 5.0 && step.final_error.abs() < 0.01
        );
    }

    #[test]
    fn cascade_on_the_true_state_holds_the_paper_bounds_in_gusts() {
        for airframe in [fixtures::iris_x(), fixtures::paper_plus()] {
            let mut flight = Flight::new(&airframe, &airframe, 3);
            flight.vehicle.set_wind(LIGHT_GUSTS);
            flight.start_hover(Vector3::new(0.0, 0.0, -1.0));
            let hold = PositionSetpoint::hold(Vector3::new(0.0, 0.0, -1.0), 0.0);
            let report = flight.fly(25.0, 5.0, |_| hold);
            println!(
                "cascade on the truth, {}, light gusts, 20 s hover:{report}",
                airframe.name
            );
            report.assert_paper_bounds();
        }
    }

    #[test]
    fn non_finite_demand_stops_the_motors() {
        let airframe = fixtures::iris_x();
        let mut cascade = Cascade::new(&airframe, &Gains::default(), 9.81);
        let nav = NavState::from_state(&crate::RigidBodyState::default());
        let mut setpoint = PositionSetpoint::hold(Vector3::new(0.0, 0.0, -1.0), 0.0);
        setpoint.pos_ned_m.x = f64::NAN;
        let attitude = cascade.position(&nav, &setpoint, DT_S);
        let torque_thrust = cascade.attitude(&nav, &attitude, DT_S);
        assert_eq!(cascade.actuator(&torque_thrust, DT_S), [0.0; 4]);
        // No state was poisoned: the next finite input flies again.
        setpoint.pos_ned_m.x = 0.0;
        let attitude = cascade.position(&nav, &setpoint, DT_S);
        let torque_thrust = cascade.attitude(&nav, &attitude, DT_S);
        assert!(
            cascade
                .actuator(&torque_thrust, DT_S)
                .iter()
                .all(|u| *u > 0.0)
        );
    }

    #[test]
    fn allocation_keeps_thrust_and_roll_pitch_before_yaw() {
        let airframe = fixtures::iris_x();
        let actuator = ActuatorController::new(&airframe, &Gains::default().actuator);
        let mixer = airframe.mixer();
        let weight = airframe.mass_kg * 9.81;
        let hover = airframe.hover_speed_rad_s(9.81);
        // Feasible demand: exact inversion.
        let demand = TorqueThrust {
            thrust_n: weight,
            torque_frd_nm: Vector3::new(0.1, -0.05, 0.02),
        };
        let w = actuator.allocate(&demand);
        let back = mixer * w;
        assert!((back - nalgebra::Vector4::new(weight, 0.1, -0.05, 0.02)).norm() < 1e-9);
        let level = actuator.allocate(&TorqueThrust {
            thrust_n: weight,
            torque_frd_nm: Vector3::zeros(),
        });
        assert!(level.iter().all(|w| (w.sqrt() - hover).abs() < 1e-6));
        // Far too much yaw: thrust and roll kept exactly, yaw cut to what fits.
        let w = actuator.allocate(&TorqueThrust {
            thrust_n: weight,
            torque_frd_nm: Vector3::new(0.3, 0.0, 5.0),
        });
        let back = mixer * w;
        assert!(
            (back[0] - weight).abs() < 1e-9 && (back[1] - 0.3).abs() < 1e-9 && back[2].abs() < 1e-9
        );
        assert!(back[3] > 0.0 && back[3] < 5.0);
        let top = airframe.motor.max_speed_rad_s.powi(2);
        let low = airframe.motor.min_speed_rad_s.powi(2);
        assert!(w.iter().all(|&x| (low - 1e-9..=top + 1e-9).contains(&x)));
        // Roll beyond authority: scaled, direction kept, within the speed limits.
        let w = actuator.allocate(&TorqueThrust {
            thrust_n: weight,
            torque_frd_nm: Vector3::new(20.0, 0.0, 0.0),
        });
        let back = mixer * w;
        assert!(back[1] > 1.0 && back[1] < 20.0 && back[2].abs() < 1e-9 && back[3].abs() < 1e-9);
        assert!(w.iter().all(|&x| (low - 1e-9..=top + 1e-9).contains(&x)));
    }

    #[test]
    fn lag_compensation_leads_a_speed_step_and_holds_steady_state() {
        let airframe = fixtures::iris_x();
        let mut actuator = ActuatorController::new(&airframe, &Gains::default().actuator);
        let hover = airframe.hover_speed_rad_s(9.81);
        actuator.set_rotor_speed_estimate([hover; 4]);
        let weight = airframe.mass_kg * 9.81;
        let demand = |thrust_n| TorqueThrust {
            thrust_n,
            torque_frd_nm: Vector3::zeros(),
        };
        let steady = actuator.update(&demand(weight), DT_S);
        assert!(
            steady
                .iter()
                .all(|u| (u - hover / airframe.motor.gain_rad_s).abs() < 1e-9)
        );
        // +20 % thrust: the first command overshoots the new steady command (lead), then decays to it.
        let target_speed = (1.2f64).sqrt() * hover;
        let first = actuator.update(&demand(1.2 * weight), DT_S)[0];
        assert!(first > target_speed / airframe.motor.gain_rad_s + 0.05);
        let mut last = first;
        for _ in 0..250 {
            last = actuator.update(&demand(1.2 * weight), DT_S)[0];
        }
        assert!((last - target_speed / airframe.motor.gain_rad_s).abs() < 1e-6);
        // The motor model has followed to the new speed.
        assert!((actuator.rotor_speed_estimate_rad_s()[0] - target_speed).abs() < 0.5);
    }
}
