//! The simulated vehicle: an airframe, its state, its environment, stepped by RK4.
//!
//! [`Vehicle::step`] is one fixed RK4 step (allocation-free): the battery delivers the rotors' present
//! power (its terminal voltage sets the speed each command aims at, [`crate::battery`]), the gusts advance
//! once, then the rigid body is integrated with the wind held for the step, rotors on their exact first-order solution, ground
//! contact as described in [`crate::dynamics`]. [`Vehicle::advance`] splits a longer interval into equal
//! substeps. A [`Hold`] is a hand holding the vehicle: pose fixed, at rest, rotors still running. The hand
//! takes [`HAND_MOVE_S`] to carry the vehicle into a new hold, at constant velocity and body rate, so the
//! gyro and the accelerometer see the motion as they would in the paper's manual perturbations.

use nalgebra::{UnitQuaternion, Vector3};

use crate::airframe::Airframe;
use crate::battery::{Battery, BatteryReading};
use crate::dynamics;
use crate::environment::{Environment, Gusts, WindConfig};
use crate::rotor;
use crate::state::{MotorCommands, RigidBodyState, Truth};

/// A kinematic hold: the vehicle is held at this pose, at rest (the paper's manual perturbations).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    /// Held position of the CoG, NED, m (never below the floor: z is clamped to ≤ 0).
    pub pos_ned_m: Vector3<f64>,
    /// Held attitude, FRD → NED.
    pub att_frd_to_ned: UnitQuaternion<f64>,
}

/// Time the hand takes to carry the vehicle into a new hold, s.
pub const HAND_MOVE_S: f64 = 0.25;

/// The hand's move into a hold: from this pose, starting at this time.
#[derive(Debug, Clone, Copy, PartialEq)]
struct HandMove {
    from: Hold,
    start_s: f64,
}

/// The stepped plant.
#[derive(Debug, Clone)]
pub struct Vehicle {
    airframe: Airframe,
    environment: Environment,
    gusts: Gusts,
    state: RigidBodyState,
    time_s: f64,
    hold: Option<Hold>,
    hand: Option<HandMove>,
    wind_ned_m_s: Vector3<f64>,
    accel_ned_m_s2: Vector3<f64>,
    ang_accel_frd_rad_s2: Vector3<f64>,
    on_ground: bool,
    battery: Battery,
}

impl Vehicle {
    /// A vehicle landed at the origin, level, facing north, rotors at rest, its pack full, time 0; `seed`
    /// drives the gusts.
    pub fn new(airframe: Airframe, environment: Environment, seed: u64) -> Vehicle {
        let wind_ned_m_s = environment.wind.mean_ned_m_s;
        let battery = Battery::full(&airframe.battery);
        let mut vehicle = Vehicle {
            airframe,
            environment,
            gusts: Gusts::new(seed),
            state: RigidBodyState::default(),
            time_s: 0.0,
            hold: None,
            hand: None,
            wind_ned_m_s,
            accel_ned_m_s2: Vector3::zeros(),
            ang_accel_frd_rad_s2: Vector3::zeros(),
            on_ground: true,
            battery,
        };
        vehicle.refresh_truth();
        vehicle
    }

    /// One RK4 step of `dt_s` with the commands held (clamped to `[0, 1]`, non-finite → 0). No allocation.
    pub fn step(&mut self, dt_s: f64, commands: &MotorCommands) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let shaft_power_w: f64 = self
            .state
            .rotor_speed_rad_s
            .iter()
            .map(|&speed| rotor::shaft_power_w(&self.airframe, speed))
            .sum();
        self.battery
            .draw(&self.airframe.battery, shaft_power_w, dt_s);
        let supply = self.battery.supply_fraction(&self.airframe.battery);
        let targets = commands.map(|u| rotor::speed_target_rad_s(&self.airframe.motor, u, supply));
        self.wind_ned_m_s = self.gusts.update(&self.environment.wind, dt_s);
        self.state = match self.hold {
            Some(hold) => {
                let rotor_speed_rad_s = std::array::from_fn(|i| {
                    rotor::speed_after(
                        &self.airframe.motor,
                        self.state.rotor_speed_rad_s[i],
                        targets[i],
                        dt_s,
                    )
                });
                held_state(
                    &hold,
                    self.hand.as_ref(),
                    self.time_s + dt_s,
                    rotor_speed_rad_s,
                )
            }
            None => dynamics::step_with_contact(
                &self.airframe,
                &self.environment,
                &self.state,
                &self.wind_ned_m_s,
                &targets,
                dt_s,
            ),
        };
        self.time_s += dt_s;
        self.refresh_truth();
    }

    /// Advances `duration_s` in ⌈duration / max_step⌉ equal RK4 substeps with the commands held.
    pub fn advance(&mut self, duration_s: f64, commands: &MotorCommands, max_step_s: f64) {
        if !(duration_s.is_finite()
            && duration_s > 0.0
            && max_step_s.is_finite()
            && max_step_s > 0.0)
        {
            return;
        }
        let steps = (duration_s / max_step_s).ceil().max(1.0);
        let dt = duration_s / steps;
        for _ in 0..steps as u64 {
            self.step(dt, commands);
        }
    }

    /// Ground truth now.
    pub fn truth(&self) -> Truth {
        Truth {
            time_s: self.time_s,
            state: self.state,
            accel_ned_m_s2: self.accel_ned_m_s2,
            ang_accel_frd_rad_s2: self.ang_accel_frd_rad_s2,
            wind_ned_m_s: self.wind_ned_m_s,
            on_ground: self.on_ground,
        }
    }

    /// The battery as a battery monitor reads it (its working point at the latest step).
    pub fn battery(&self) -> BatteryReading {
        self.battery.reading(&self.airframe.battery)
    }

    /// Simulated time since creation or reset, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The airframe.
    pub fn airframe(&self) -> &Airframe {
        &self.airframe
    }

    /// The environment (with the wind last set).
    pub fn environment(&self) -> &Environment {
        &self.environment
    }

    /// Sets the wind; non-finite mean components read as 0. The gust state carries on (a σ of 0 stills it).
    pub fn set_wind(&mut self, wind: WindConfig) {
        let mean = wind
            .mean_ned_m_s
            .map(|x| if x.is_finite() { x } else { 0.0 });
        self.environment.wind = WindConfig {
            mean_ned_m_s: mean,
            ..wind
        };
        self.wind_ned_m_s = mean + self.gusts.gust_ned_m_s();
        self.refresh_truth();
    }

    /// Teleports the vehicle (tests, displacement). z is clamped to the floor, rotor speeds to `[0, max]`.
    /// Does not end a hold: while held, the hold's pose wins.
    pub fn set_state(&mut self, state: RigidBodyState) {
        let mut state = state;
        state.pos_ned_m.z = state.pos_ned_m.z.min(0.0);
        state.rotor_speed_rad_s = state.rotor_speed_rad_s.map(|w| {
            if w.is_finite() {
                w.clamp(0.0, self.airframe.motor.max_speed_rad_s)
            } else {
                0.0
            }
        });
        self.state = match self.hold {
            Some(hold) => held_state(
                &hold,
                self.hand.as_ref(),
                self.time_s,
                state.rotor_speed_rad_s,
            ),
            None => state,
        };
        self.refresh_truth();
    }

    /// Back to the state of [`Vehicle::new`]: landed at the origin, rotors at rest, pack full, time 0, no
    /// hold, gusts restarted from the seed. The wind last set with [`Vehicle::set_wind`] is kept. (A
    /// teleport with [`Vehicle::set_state`] keeps the pack's charge.)
    pub fn reset(&mut self) {
        self.gusts.reset();
        self.battery = Battery::full(&self.airframe.battery);
        self.state = RigidBodyState::default();
        self.time_s = 0.0;
        self.hold = None;
        self.wind_ned_m_s = self.environment.wind.mean_ned_m_s;
        self.refresh_truth();
    }

    /// Holds the vehicle at a pose (`Some`) or releases it (`None`); released, it continues at rest from the
    /// held pose. The hold's z is clamped to the floor.
    /// The hand carries it from its current pose into the hold in [`HAND_MOVE_S`].
    pub fn set_hold(&mut self, hold: Option<Hold>) {
        let here = Hold {
            pos_ned_m: self.state.pos_ned_m,
            att_frd_to_ned: self.state.att_frd_to_ned,
        };
        self.hold = hold.map(|h| Hold {
            pos_ned_m: Vector3::new(h.pos_ned_m.x, h.pos_ned_m.y, h.pos_ned_m.z.min(0.0)),
            ..h
        });
        self.hand = self.hold.map(|_| HandMove {
            from: here,
            start_s: self.time_s,
        });
        self.state = match self.hold {
            Some(hold) => held_state(
                &hold,
                self.hand.as_ref(),
                self.time_s,
                self.state.rotor_speed_rad_s,
            ),
            // Released: at rest where the hand let go.
            None => RigidBodyState {
                vel_ned_m_s: Vector3::zeros(),
                rate_frd_rad_s: Vector3::zeros(),
                ..self.state
            },
        };
        self.refresh_truth();
    }

    /// The current hold, if any.
    pub fn hold(&self) -> Option<Hold> {
        self.hold
    }

    /// Recomputes the derived truth (accelerations, ground flag) at the current state and commands: one
    /// free derivative (one air density) serves both the contact check and the accelerations.
    fn refresh_truth(&mut self) {
        let free = self
            .hold
            .is_none()
            .then(|| {
                dynamics::derivative(
                    &self.airframe,
                    &self.environment,
                    &self.state,
                    &self.wind_ned_m_s,
                )
            })
            .filter(|d| !dynamics::rests_given(&self.state, d));
        match free {
            Some(d) => {
                self.accel_ned_m_s2 = d.accel_ned_m_s2;
                self.ang_accel_frd_rad_s2 = d.ang_accel_frd_rad_s2;
                self.on_ground = false;
            }
            // Held, or resting on the floor: at rest.
            None => {
                self.accel_ned_m_s2 = Vector3::zeros();
                self.ang_accel_frd_rad_s2 = Vector3::zeros();
                self.on_ground = self.state.pos_ned_m.z >= 0.0;
            }
        }
    }
}

/// The state in the hand at `time_s`: on its way into the hold (constant velocity and body rate) during
/// the move, then at the hold's pose at rest; rotors at the given speeds.
fn held_state(
    hold: &Hold,
    hand: Option<&HandMove>,
    time_s: f64,
    rotor_speed_rad_s: [f64; crate::ROTOR_COUNT],
) -> RigidBodyState {
    let at_rest = RigidBodyState {
        pos_ned_m: hold.pos_ned_m,
        vel_ned_m_s: Vector3::zeros(),
        att_frd_to_ned: hold.att_frd_to_ned,
        rate_frd_rad_s: Vector3::zeros(),
        rotor_speed_rad_s,
    };
    let Some(hand) = hand else {
        return at_rest;
    };
    let fraction = (time_s - hand.start_s) / HAND_MOVE_S;
    if !(0.0..1.0).contains(&fraction) {
        return at_rest;
    }
    let displacement_ned_m = hold.pos_ned_m - hand.from.pos_ned_m;
    // Body-frame rotation from the start pose to the hold: turned through at a constant body rate.
    let turn_frd = (hand.from.att_frd_to_ned.inverse() * hold.att_frd_to_ned).scaled_axis();
    RigidBodyState {
        pos_ned_m: hand.from.pos_ned_m + displacement_ned_m * fraction,
        vel_ned_m_s: displacement_ned_m / HAND_MOVE_S,
        att_frd_to_ned: hand.from.att_frd_to_ned
            * UnitQuaternion::from_scaled_axis(turn_frd * fraction),
        rate_frd_rad_s: turn_frd / HAND_MOVE_S,
        rotor_speed_rad_s,
    }
}

#[cfg(test)]
mod step_accuracy;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::airframe::fixtures;
    use crate::battery::BatteryConfig;
    use crate::state::ROTOR_COUNT;

    const DT: f64 = 1e-3;

    /// The airframe on a supply that never sags or drains: the physics tests' plant.
    fn ideal_supply(mut airframe: Airframe) -> Airframe {
        airframe.battery = BatteryConfig::ideal();
        airframe
    }

    fn airborne(airframe: &Airframe, environment: &Environment, speed_rad_s: f64) -> Vehicle {
        let mut vehicle = Vehicle::new(airframe.clone(), environment.clone(), 1);
        vehicle.set_state(RigidBodyState {
            pos_ned_m: Vector3::new(0.0, 0.0, -10.0),
            rotor_speed_rad_s: [speed_rad_s; ROTOR_COUNT],
            ..RigidBodyState::default()
        });
        vehicle
    }

    /// Must-show 1: holding the hover command from the hover state keeps the vehicle within 1 mm for 10 s.
    #[test]
    fn hover_command_holds_position() {
        let env = Environment::default();
        for airframe in [fixtures::iris_x(), fixtures::paper_plus()].map(ideal_supply) {
            let g = env.gravity_m_s2;
            let mut vehicle = airborne(&airframe, &env, airframe.hover_speed_rad_s(g));
            let u = [airframe.hover_command(g); ROTOR_COUNT];
            let start = vehicle.truth().state.pos_ned_m;
            for _ in 0..10_000 {
                vehicle.step(DT, &u);
                let drift = (vehicle.truth().state.pos_ned_m - start).norm();
                assert!(
                    drift < 1e-3,
                    "{}: drifted {drift} m at {} s",
                    airframe.name,
                    vehicle.time_s()
                );
            }
            assert!((vehicle.time_s() - 10.0).abs() < 1e-9);
            let (roll, pitch, _) = vehicle.truth().euler_rad();
            assert!(roll.abs() < 1e-9 && pitch.abs() < 1e-9);
        }
    }

    /// Must-show 2: a command step reaches 63.2 % of the speed step at one time constant, up and down.
    #[test]
    fn motor_step_reaches_63_percent_at_one_time_constant() {
        let env = Environment::default();
        for airframe in [fixtures::iris_x(), fixtures::paper_plus()].map(ideal_supply) {
            let motor = airframe.motor;
            let (low, high) = (0.3, 0.8);
            let (w_low, w_high) = (motor.gain_rad_s * low, motor.gain_rad_s * high);
            // Up: from steady at `low` to `high`, measured after T_up.
            let mut vehicle = airborne(&airframe, &env, w_low);
            vehicle.advance(motor.time_constant_up_s, &[high; ROTOR_COUNT], DT);
            for w in vehicle.truth().state.rotor_speed_rad_s {
                let fraction = (w - w_low) / (w_high - w_low);
                assert!(
                    (fraction - 0.632).abs() < 0.02 * 0.632,
                    "{}: up {fraction}",
                    airframe.name
                );
            }
            // Down: from steady at `high` to `low`, measured after T_down.
            let mut vehicle = airborne(&airframe, &env, w_high);
            vehicle.advance(motor.time_constant_down_s, &[low; ROTOR_COUNT], DT);
            for w in vehicle.truth().state.rotor_speed_rad_s {
                let fraction = (w_high - w) / (w_high - w_low);
                assert!(
                    (fraction - 0.632).abs() < 0.02 * 0.632,
                    "{}: down {fraction}",
                    airframe.name
                );
            }
        }
    }

    /// Must-show 3: free fall follows ½·g·t² until contact; contact stops it and z never passes the floor.
    #[test]
    fn free_fall_then_contact() {
        let mut airframe = ideal_supply(fixtures::iris_x());
        airframe.aero.drag_area_frd_m2 = Vector3::zeros();
        let env = Environment::default();
        let g = env.gravity_m_s2;
        let mut vehicle = airborne(&airframe, &env, 0.0);
        let z0 = -20.0;
        vehicle.set_state(RigidBodyState {
            pos_ned_m: Vector3::new(0.0, 0.0, z0),
            ..RigidBodyState::default()
        });
        let fall_time = (2.0 * -z0 / g).sqrt();
        let mut landed_at = None;
        for _ in 0..4000 {
            vehicle.step(DT, &[0.0; ROTOR_COUNT]);
            let truth = vehicle.truth();
            let z = truth.state.pos_ned_m.z;
            assert!(z <= 0.0, "below the floor: {z}");
            let t = truth.time_s;
            if t < fall_time - DT {
                let expected = z0 + 0.5 * g * t * t;
                assert!(
                    (z - expected).abs() <= 1e-6 * expected.abs(),
                    "t {t}: z {z} vs {expected}"
                );
                assert_eq!(truth.accel_ned_m_s2, Vector3::new(0.0, 0.0, g));
                // Free fall: the accelerometer reads nothing.
                assert!(truth.specific_force_frd_m_s2(g).norm() < 1e-12);
            } else if truth.on_ground {
                landed_at.get_or_insert(t);
                assert_eq!(z, 0.0);
                assert_eq!(truth.state.vel_ned_m_s, Vector3::zeros());
                assert_eq!(truth.accel_ned_m_s2, Vector3::zeros());
            }
        }
        let landed_at = landed_at.expect("landed");
        assert!(
            landed_at <= fall_time + DT,
            "landed at {landed_at}, expected {fall_time}"
        );
        let rest = vehicle.truth().specific_force_frd_m_s2(g);
        assert!((rest - Vector3::new(0.0, 0.0, -g)).norm() < 1e-12, "{rest}");
    }

    /// Conserved quantities of a torque-free body: world angular momentum R·(I·ω + h_r) and ½·ωᵀ·I·ω.
    fn momentum_and_energy(vehicle: &Vehicle) -> (Vector3<f64>, f64) {
        let s = vehicle.truth().state;
        let inertia = vehicle.airframe().inertia_diag_kg_m2;
        let h_r = rotor::angular_momentum_frd(vehicle.airframe(), &s.rotor_speed_rad_s);
        let body = inertia.component_mul(&s.rate_frd_rad_s) + h_r;
        let energy = 0.5
            * s.rate_frd_rad_s
                .dot(&inertia.component_mul(&s.rate_frd_rad_s));
        (s.att_frd_to_ned.transform_vector(&body), energy)
    }

    fn torque_free(airframe: &mut Airframe) -> Environment {
        airframe.inertia_diag_kg_m2 = Vector3::new(0.01, 0.02, 0.03);
        airframe.aero.drag_area_frd_m2 = Vector3::zeros();
        airframe.aero.flapping_coeff_rad_per_m_s = 0.0;
        airframe.thrust_coeff_n_per_rad2_s2 = 0.0;
        airframe.drag_coeff_nm_per_rad2_s2 = 0.0;
        Environment {
            gravity_m_s2: 0.0,
            ..Environment::default()
        }
    }

    /// Must-show 4: torque-free tumbling about the intermediate axis conserves world angular momentum and
    /// rotational energy to 1e-7 relative over 10 s at 1 kHz.
    #[test]
    fn torque_free_tumble_conserves_momentum_and_energy() {
        let mut airframe = ideal_supply(fixtures::iris_x());
        let env = torque_free(&mut airframe);
        let mut vehicle = airborne(&airframe, &env, 0.0);
        let mut state = vehicle.truth().state;
        state.rate_frd_rad_s = Vector3::new(1e-3, 2.0, 1e-3);
        vehicle.set_state(state);
        let (l0, e0) = momentum_and_energy(&vehicle);
        let mut flipped = false;
        for _ in 0..10_000 {
            vehicle.step(DT, &[0.0; ROTOR_COUNT]);
            let (l, e) = momentum_and_energy(&vehicle);
            assert!(
                (l - l0).norm() <= 1e-7 * l0.norm(),
                "L {l} vs {l0} at {}",
                vehicle.time_s()
            );
            assert!((e - e0).abs() <= 1e-7 * e0, "E {e} vs {e0}");
            flipped |= vehicle.truth().state.rate_frd_rad_s.y < 0.0;
        }
        assert!(flipped, "the intermediate-axis spin should have tumbled");
    }

    /// With rotors spinning at constant speed, I·ω + h_r (world) is what is conserved: the −ω × h_r term.
    #[test]
    fn spinning_rotors_conserve_total_angular_momentum() {
        let mut airframe = ideal_supply(fixtures::iris_x());
        let env = torque_free(&mut airframe);
        let u = [0.6, 0.6, 0.0, 0.0];
        let mut vehicle = airborne(&airframe, &env, 0.0);
        let mut state = vehicle.truth().state;
        state.rotor_speed_rad_s = u.map(|u| rotor::speed_target_rad_s(&airframe.motor, u, 1.0));
        state.rate_frd_rad_s = Vector3::new(0.7, -0.4, 0.3);
        vehicle.set_state(state);
        let (l0, e0) = momentum_and_energy(&vehicle);
        for _ in 0..10_000 {
            vehicle.step(DT, &u);
        }
        let (l, e) = momentum_and_energy(&vehicle);
        assert!((l - l0).norm() <= 1e-7 * l0.norm(), "L {l} vs {l0}");
        assert!((e - e0).abs() <= 1e-7 * e0, "E {e} vs {e0}");
        // And the rotors did change the motion compared with the same body without them.
        let mut bare = airborne(&airframe, &env, 0.0);
        bare.set_state(RigidBodyState {
            rotor_speed_rad_s: [0.0; ROTOR_COUNT],
            ..state
        });
        bare.advance(10.0, &[0.0; ROTOR_COUNT], DT);
        let diff = bare.truth().state.rate_frd_rad_s - vehicle.truth().state.rate_frd_rad_s;
        assert!(diff.norm() > 0.01);
    }

    /// Must-show 6: terminal velocity in free fall is √(2·m·g / (ρ·C·A)) within 1 % (ρ at the height reached).
    #[test]
    fn terminal_velocity() {
        let airframe = ideal_supply(fixtures::iris_x());
        let env = Environment::default();
        let g = env.gravity_m_s2;
        let mut vehicle = airborne(&airframe, &env, 0.0);
        vehicle.set_state(RigidBodyState {
            pos_ned_m: Vector3::new(0.0, 0.0, -3000.0),
            ..RigidBodyState::default()
        });
        vehicle.advance(30.0, &[0.0; ROTOR_COUNT], DT);
        let truth = vehicle.truth();
        assert!(!truth.on_ground);
        let rho = env.air_density_kg_m3(-truth.state.pos_ned_m.z);
        let expected =
            (2.0 * airframe.mass_kg * g / (rho * airframe.aero.drag_area_frd_m2.z)).sqrt();
        let v = truth.state.vel_ned_m_s.z;
        assert!(
            (v - expected).abs() < 0.01 * expected,
            "v {v} vs {expected}"
        );
    }

    #[test]
    fn starts_landed_and_lifts_off_only_when_thrust_wins() {
        let airframe = ideal_supply(fixtures::iris_x());
        let env = Environment::default();
        let g = env.gravity_m_s2;
        let mut vehicle = Vehicle::new(airframe.clone(), env, 3);
        let t = vehicle.truth();
        assert!(t.on_ground && t.state == RigidBodyState::default());
        assert!((t.specific_force_frd_m_s2(g) - Vector3::new(0.0, 0.0, -g)).norm() < 1e-12);
        // 95 % of hover thrust, with a roll and yaw torque: the ground holds it, level and still.
        let u_h = airframe.hover_command(g);
        let below = [u_h * 0.97, u_h * 0.975, u_h * 0.98, u_h * 0.97];
        vehicle.advance(2.0, &below, DT);
        let t = vehicle.truth();
        assert!(t.on_ground);
        assert_eq!(t.state.pos_ned_m, Vector3::zeros());
        assert_eq!(t.state.rate_frd_rad_s, Vector3::zeros());
        assert_eq!(t.state.att_frd_to_ned, UnitQuaternion::identity());
        // 10 % above hover: it climbs.
        vehicle.advance(1.0, &[u_h * 1.05; ROTOR_COUNT], DT);
        let t = vehicle.truth();
        assert!(
            !t.on_ground && t.state.pos_ned_m.z < -0.1 && t.state.vel_ned_m_s.z < 0.0,
            "{t:?}"
        );
        // Motors off: falls back, lands, never below the floor.
        for _ in 0..3000 {
            vehicle.step(DT, &[0.0; ROTOR_COUNT]);
            assert!(vehicle.truth().state.pos_ned_m.z <= 0.0);
        }
        assert!(vehicle.truth().on_ground);
    }

    #[test]
    fn hold_keeps_the_pose_and_reads_at_rest_then_releases_at_rest() {
        let airframe = ideal_supply(fixtures::iris_x());
        let env = Environment::default();
        let g = env.gravity_m_s2;
        let mut vehicle = airborne(&airframe, &env, airframe.hover_speed_rad_s(g));
        let hold = Hold {
            pos_ned_m: Vector3::new(1.0, 2.0, -3.0),
            att_frd_to_ned: UnitQuaternion::from_euler_angles(0.2, -0.1, 1.0),
        };
        let start = vehicle.truth().state.att_frd_to_ned;
        vehicle.set_hold(Some(hold));
        assert_eq!(vehicle.hold(), Some(hold));
        // The hand's move: integrating the body rate it shows reaches the held attitude.
        let mut integrated = start;
        for _ in 0..(HAND_MOVE_S / DT).round() as usize {
            integrated *=
                UnitQuaternion::from_scaled_axis(vehicle.truth().state.rate_frd_rad_s * DT);
            vehicle.step(DT, &[1.0, 0.2, 0.2, 1.0]);
        }
        assert!(integrated.angle_to(&hold.att_frd_to_ned) < 1e-9);
        vehicle.advance(0.5, &[1.0, 0.2, 0.2, 1.0], DT);
        let t = vehicle.truth();
        assert_eq!(t.state.pos_ned_m, hold.pos_ned_m);
        assert_eq!(t.state.att_frd_to_ned, hold.att_frd_to_ned);
        assert_eq!(t.state.vel_ned_m_s, Vector3::zeros());
        // Rotors kept their dynamic on the commands.
        assert!(t.state.rotor_speed_rad_s[0] > 1000.0 && t.state.rotor_speed_rad_s[1] < 300.0);
        // The accelerometer sees a vehicle at rest in the held pose.
        let expected = hold
            .att_frd_to_ned
            .inverse_transform_vector(&Vector3::new(0.0, 0.0, -g));
        assert!((t.specific_force_frd_m_s2(g) - expected).norm() < 1e-12);
        // Released: continues from the held pose at rest.
        vehicle.set_hold(None);
        let t = vehicle.truth();
        assert_eq!(
            (t.state.pos_ned_m, t.state.vel_ned_m_s),
            (hold.pos_ned_m, Vector3::zeros())
        );
        vehicle.step(DT, &[0.0; ROTOR_COUNT]);
        assert!(vehicle.truth().state.vel_ned_m_s.norm() < 0.1);
        // A hold below the floor is lifted to it.
        vehicle.set_hold(Some(Hold {
            pos_ned_m: Vector3::new(0.0, 0.0, 2.0),
            ..hold
        }));
        vehicle.advance(2.0 * HAND_MOVE_S, &[0.0; ROTOR_COUNT], DT);
        assert_eq!(vehicle.truth().state.pos_ned_m.z, 0.0);
    }

    #[test]
    fn same_seed_same_gusty_flight_and_reset_restarts_it() {
        let airframe = ideal_supply(fixtures::iris_x());
        let env = Environment {
            wind: WindConfig {
                mean_ned_m_s: Vector3::new(3.0, 1.0, 0.0),
                gust_sigma_m_s: 1.0,
                gust_time_constant_s: 1.0,
            },
            ..Environment::default()
        };
        let u = [airframe.hover_command(env.gravity_m_s2) * 1.02; ROTOR_COUNT];
        let run = |vehicle: &mut Vehicle| {
            vehicle.advance(3.0, &u, DT);
            vehicle.truth()
        };
        let mut a = Vehicle::new(airframe.clone(), env.clone(), 42);
        let mut b = Vehicle::new(airframe.clone(), env.clone(), 42);
        let first = run(&mut a);
        assert_eq!(first, run(&mut b));
        assert_ne!(
            first,
            run(&mut Vehicle::new(airframe.clone(), env.clone(), 43))
        );
        assert!(
            first.state.vel_ned_m_s.xy().norm() > 0.1,
            "the wind pushes it"
        );
        a.reset();
        assert_eq!(a.time_s(), 0.0);
        assert!(a.truth().on_ground);
        assert_eq!(run(&mut a), first);
        // Steady air after set_wind: the wind is exactly the mean.
        a.set_wind(WindConfig {
            gust_sigma_m_s: 0.0,
            ..WindConfig::CALM
        });
        a.step(DT, &u);
        assert_eq!(a.truth().wind_ned_m_s, Vector3::zeros());
    }

    #[test]
    fn advance_uses_equal_substeps_and_bad_input_is_harmless() {
        let airframe = ideal_supply(fixtures::iris_x());
        let env = Environment::default();
        let u = [0.75; ROTOR_COUNT];
        let mut a = airborne(&airframe, &env, 800.0);
        let mut b = a.clone();
        a.advance(0.01, &u, 0.004); // 3 steps of 1/300 s
        for _ in 0..3 {
            b.step(0.01 / 3.0, &u);
        }
        assert_eq!(a.truth(), b.truth());
        let before = a.truth();
        a.step(f64::NAN, &u);
        a.advance(-1.0, &u, DT);
        assert_eq!(a.truth(), before);
        // Non-finite commands are motors off, out-of-range ones are clamped.
        let mut c = b.clone();
        b.step(DT, &[f64::NAN, -3.0, 2.0, f64::INFINITY]);
        c.step(DT, &[0.0, 0.0, 1.0, 0.0]);
        assert_eq!(b.truth(), c.truth());
    }

    /// The calibration target, flown: an ideal in-test controller (velocity PI → thrust vector → attitude
    /// PD with rigid-body cancellation → mixer inverse) holds 5 m/s north in still air; the vehicle settles
    /// near 0.2 rad nose-down.
    #[test]
    fn iris_flies_5_m_s_at_about_0_2_rad_pitch() {
        let airframe = ideal_supply(fixtures::iris_x());
        let env = Environment::default();
        let g = env.gravity_m_s2;
        let mut vehicle = airborne(&airframe, &env, airframe.hover_speed_rad_s(g));
        let inertia = airframe.inertia_diag_kg_m2;
        let mixer_inv = airframe.mixer().try_inverse().expect("invertible mixer");
        let v_ref = Vector3::new(5.0, 0.0, 0.0);
        let mut integral = Vector3::zeros();
        let mut pitch_sum = 0.0;
        let n_avg = 5000;
        for k in 0..40_000 {
            let s = vehicle.truth().state;
            let err = v_ref - s.vel_ned_m_s;
            integral += err * DT;
            let accel = 2.0 * err + 1.0 * integral;
            let force = airframe.mass_kg * (accel - Vector3::new(0.0, 0.0, g));
            let z_body = -force.normalize();
            let x_body = Vector3::x()
                .cross(&z_body)
                .cross(&z_body)
                .map(|c| -c)
                .normalize();
            let y_body = z_body.cross(&x_body);
            let desired =
                UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(
                    nalgebra::Matrix3::from_columns(&[x_body, y_body, z_body]),
                ));
            let q_err = s.att_frd_to_ned.inverse() * desired;
            let e = q_err.quaternion().vector() * (2.0 * q_err.w.signum());
            let w = s.rate_frd_rad_s;
            let torque = inertia.component_mul(&(400.0 * e - 40.0 * w))
                + w.cross(&inertia.component_mul(&w));
            let thrust = force.dot(&-s.att_frd_to_ned.transform_vector(&Vector3::z()));
            let w2 = mixer_inv * nalgebra::Vector4::new(thrust, torque.x, torque.y, torque.z);
            let u = std::array::from_fn(|i| w2[i].max(0.0).sqrt() / airframe.motor.gain_rad_s);
            vehicle.step(DT, &u);
            if k >= 40_000 - n_avg {
                pitch_sum += vehicle.truth().euler_rad().1;
            }
        }
        let t = vehicle.truth();
        assert!(
            (t.state.vel_ned_m_s - v_ref).norm() < 0.05,
            "not steady: {}",
            t.state.vel_ned_m_s
        );
        let pitch = pitch_sum / n_avg as f64;
        assert!((pitch + 0.2).abs() < 0.03, "flown trim pitch {pitch} rad");
    }

    /// The battery in the loop: the rotors reach V/V_nominal of the speed K gives. A fresh pack sagging
    /// under the hover current is still above its nominal voltage: the hover command (K's) spins the rotors
    /// faster than hover and the vehicle climbs; full command reaches the motor's speed limit or K·V/V_nominal,
    /// whichever is lower.
    #[test]
    fn the_rotor_speed_follows_the_sagging_pack() {
        let airframe = fixtures::iris_x();
        let env = Environment::default();
        let g = env.gravity_m_s2;
        let hover = airframe.hover_speed_rad_s(g);
        let mut vehicle = airborne(&airframe, &env, hover);
        vehicle.advance(2.0, &[airframe.hover_command(g); ROTOR_COUNT], DT);
        let fraction = airframe
            .battery
            .supply_fraction(vehicle.battery().voltage_v);
        assert!((1.0..1.1).contains(&fraction), "{:?}", vehicle.battery());
        for w in vehicle.truth().state.rotor_speed_rad_s {
            assert!(
                (w - hover * fraction).abs() < 0.5,
                "{w} rad/s at {fraction}"
            );
        }
        assert!(vehicle.truth().state.vel_ned_m_s.z < -0.5, "it climbs");
        vehicle.advance(0.5, &[1.0; ROTOR_COUNT], DT);
        let sagged = airframe
            .battery
            .supply_fraction(vehicle.battery().voltage_v);
        assert!(sagged < fraction, "more sag at full power: {sagged}");
        for w in vehicle.truth().state.rotor_speed_rad_s {
            let top = (airframe.motor.gain_rad_s * sagged).min(airframe.motor.max_speed_rad_s);
            assert!((w - top).abs() < 1.0, "{w} rad/s against {top}");
        }
        // A reset recharges the pack; a teleport does not.
        let drawn = vehicle.battery().consumed_mah;
        assert!(drawn > 30.0, "{drawn} mAh in 2.5 s");
        vehicle.set_state(RigidBodyState::default());
        assert_eq!(vehicle.battery().consumed_mah, drawn);
        vehicle.reset();
        assert_eq!(vehicle.battery().consumed_mah, 0.0);
        assert_eq!(vehicle.battery().voltage_v, airframe.battery.full_v());
    }
}
