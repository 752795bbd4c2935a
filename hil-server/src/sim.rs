//! The simulated world on its own clock: vehicle, sensor suite and ground target, stepped one IMU period
//! at a time, with the perturbations sim control applies (holds, displacement, reset, wind, target).
//!
//! Simulated time is `steps × period_us` in whole microseconds, so every HIL_SENSOR's `time_usec` is
//! exact; physics runs in substeps of at most [`PHYSICS_MAX_STEP_S`] within each period. All physics and
//! sensor models are vehicle-model's: this module only schedules them, passes the motor commands and the
//! sensor samples through the injected failures ([`crate::failure`]) and the motor commands through the
//! weak motors of [`Config::motor_thrust_factor`], reads the plant's battery as a power module does every
//! [`BATTERY_INTERVAL_US`] ([`Step::battery`]), and keeps the last guard: a step whose truth or sensors
//! are not finite is never handed on — the vehicle and its sensors are reset and sampled again, and the
//! step names what was not finite ([`Step::non_finite`]).

use nalgebra::{UnitQuaternion, Vector3};
use vehicle_model::battery::BatteryReading;
use vehicle_model::environment::WindConfig;
use vehicle_model::limits;
use vehicle_model::sensors::{SensorFrame, SensorSuite};
use vehicle_model::target::GroundTarget;
use vehicle_model::vehicle::{Hold, Vehicle};
use vehicle_model::{Environment, MotorCommands, RigidBodyState, Truth};

use crate::config::{Config, TargetKind, TargetSetup};
use crate::failure::Failures;

/// Longest physics substep, s: one RK4 step per 250 Hz IMU period (vehicle-model's step-accuracy test
/// bounds the error of a 4 ms step far inside one IMU sample's noise).
pub const PHYSICS_MAX_STEP_S: f64 = 0.004;

/// Simulated interval of the battery reading (BATTERY_STATUS to the firmware, 5 Hz).
pub const BATTERY_INTERVAL_US: u64 = 200_000;

/// What one IMU period produced.
#[derive(Debug, Clone, Copy)]
pub struct Step {
    /// Simulated time at the end of the period, µs (HIL_SENSOR's `time_usec`).
    pub time_usec: u64,
    /// Ground truth at that time.
    pub truth: Truth,
    /// The sensor samples due at that time.
    pub sensors: SensorFrame,
    /// The battery monitor's reading, when due (every [`BATTERY_INTERVAL_US`]).
    pub battery: Option<BatteryReading>,
    /// The state jumped since the previous step (fresh clock, reset, teleport): HIL_SENSOR's reset bit.
    pub reset: bool,
    /// A timed hold ended at this step.
    pub hold_released: bool,
    /// The hand's hold after this step, while it holds the vehicle.
    pub hold: Option<Hold>,
    /// What was not finite at this step (then the vehicle and its sensors were reset and `truth` and
    /// `sensors` are those of the reset vehicle).
    pub non_finite: Option<&'static str>,
}

/// The world the firmware flies in.
pub struct Simulation {
    vehicle: Vehicle,
    sensors: SensorSuite,
    target: GroundTarget,
    target_setup: TargetSetup,
    wind: WindConfig,
    period_us: u64,
    steps: u64,
    hold_until_usec: Option<u64>,
    paused: bool,
    jumped: bool,
    failures: Failures,
    /// The motor commands of the latest step (what a STUCK motor keeps).
    last_commands: MotorCommands,
    /// √ of each motor's thrust factor: the share of the commanded speed it reaches.
    motor_speed_factor: MotorCommands,
}

impl Simulation {
    /// The world of `config` at time 0: vehicle landed at the origin, target at its path's start.
    pub fn new(config: &Config) -> Simulation {
        let period_us = config.imu_period_us();
        let rate_hz = 1e6 / period_us as f64;
        let mut target = GroundTarget::new(config.target.path.clone());
        if config.target.running {
            target.start(0.0);
        }
        Simulation {
            vehicle: Vehicle::new(
                config.airframe.clone(),
                config.environment.clone(),
                config.seed,
            ),
            sensors: SensorSuite::new(&config.airframe.sensors, rate_hz, config.seed),
            target,
            target_setup: config.target.clone(),
            wind: config.environment.wind,
            period_us,
            steps: 0,
            hold_until_usec: None,
            paused: false,
            jumped: true,
            failures: Failures::default(),
            last_commands: [0.0; 4],
            motor_speed_factor: config.motor_thrust_factor.map(|f| f.clamp(0.0, 1.0).sqrt()),
        }
    }

    /// IMU period, µs.
    #[cfg(test)]
    pub fn period_us(&self) -> u64 {
        self.period_us
    }

    /// Simulated time, µs (saturating).
    pub fn time_usec(&self) -> u64 {
        self.steps.saturating_mul(self.period_us)
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.vehicle.time_s()
    }

    /// Ground truth now.
    #[cfg(test)]
    pub fn truth(&self) -> Truth {
        self.vehicle.truth()
    }

    /// Gravity, home, field and the current wind.
    pub fn environment(&self) -> &Environment {
        self.vehicle.environment()
    }

    /// The mark's position now, NED, m.
    pub fn target_position_ned_m(&self) -> Vector3<f64> {
        self.target.position_ned_m(self.vehicle.time_s())
    }

    /// Advances one IMU period with `commands` held, then samples the sensors.
    pub fn step(&mut self, commands: &MotorCommands) -> Step {
        self.last_commands = *commands;
        let failed = self.failures.motors(commands);
        let commands: MotorCommands =
            std::array::from_fn(|i| failed[i] * self.motor_speed_factor[i]);
        self.vehicle
            .advance(self.period_us as f64 * 1e-6, &commands, PHYSICS_MAX_STEP_S);
        self.steps += 1;
        let time_usec = self.time_usec();
        let hold_released = self.hold_until_usec.is_some_and(|until| time_usec >= until);
        if hold_released {
            self.release();
        }
        let mut truth = self.vehicle.truth();
        let mut sensors = self
            .sensors
            .sample(&truth, self.vehicle.environment(), &self.target);
        let non_finite = non_finite(&truth, &sensors, &self.target_position_ned_m());
        if non_finite.is_some() {
            self.reset_vehicle();
            self.sensors.reset();
            truth = self.vehicle.truth();
            sensors = self
                .sensors
                .sample(&truth, self.vehicle.environment(), &self.target);
        }
        self.failures.sensors(&mut sensors);
        let battery =
            (time_usec % BATTERY_INTERVAL_US < self.period_us).then(|| self.vehicle.battery());
        Step {
            time_usec,
            truth,
            sensors,
            battery,
            reset: std::mem::take(&mut self.jumped),
            hold_released,
            hold: self.vehicle.hold(),
            non_finite,
        }
    }

    /// A fresh clock: everything back to time 0 as in [`Simulation::new`] (the firmware restarted).
    pub fn restart(&mut self) {
        self.vehicle.reset();
        self.vehicle.set_wind(self.wind);
        self.sensors.reset();
        self.target = GroundTarget::new(self.target_setup.path.clone());
        if self.target_setup.running {
            self.target.start(0.0);
        }
        self.steps = 0;
        self.hold_until_usec = None;
        self.paused = false;
        self.jumped = true;
        self.failures = Failures::default();
    }

    /// MAV_CMD_INJECT_FAILURE ([`crate::failure`]): what was injected, or why it is not realised.
    pub fn inject_failure(
        &mut self,
        command: &mavlink::dialects::common::COMMAND_LONG_DATA,
    ) -> Result<String, String> {
        self.failures.inject(command, &self.last_commands)
    }

    /// True while paused (the server then stops stepping).
    pub fn is_paused(&self) -> bool {
        self.paused
    }

    /// Pauses or resumes.
    pub fn set_paused(&mut self, paused: bool) {
        self.paused = paused;
    }

    /// Holds the vehicle where it is, rotated by roll/pitch/yaw offsets (rad) from its current attitude,
    /// for `duration_s` (0 = until released). The paper's manual perturbation: a hand tilting the vehicle,
    /// which the firmware is meant to feel, so no HIL_SENSOR reset bit.
    pub fn hold_attitude(&mut self, offsets_rad: [f64; 3], duration_s: f64) {
        let truth = self.vehicle.truth();
        let (roll, pitch, yaw) = truth.euler_rad();
        let att = UnitQuaternion::from_euler_angles(
            roll + offsets_rad[0],
            pitch + offsets_rad[1],
            yaw + offsets_rad[2],
        );
        self.hold(truth.state.pos_ned_m, att, duration_s);
    }

    /// Moves the vehicle by `delta_ned_m`, keeping attitude; with `duration_s > 0` holds it there that
    /// long, otherwise lets it go at once (a teleport keeping its velocity). Refused below the floor.
    /// A jump in position: the next HIL_SENSOR carries the reset bit.
    pub fn displace(&mut self, delta_ned_m: Vector3<f64>, duration_s: f64) -> Result<(), String> {
        let truth = self.vehicle.truth();
        let pos = truth.state.pos_ned_m + delta_ned_m;
        if pos.z > 0.0 {
            return Err(format!(
                "would put the vehicle {:.2} m below the floor",
                pos.z
            ));
        }
        let height = &limits::HEIGHT_ABOVE_HOME_M;
        if !height.contains(-pos.z) {
            return Err(format!(
                "param3 (up m) would put the vehicle {} m above home; the model covers {height}",
                limits::number(-pos.z)
            ));
        }
        let horizontal = &limits::HORIZONTAL_OFFSET_M;
        for (param, direction, offset) in [(1, "north", pos.x), (2, "east", pos.y)] {
            if !horizontal.contains(offset) {
                return Err(format!(
                    "param{param} ({direction} m) would put the vehicle {} m {direction} of home; the \
                     model covers {horizontal}",
                    limits::number(offset)
                ));
            }
        }
        if duration_s > 0.0 {
            self.hold(pos, truth.state.att_frd_to_ned, duration_s);
        } else {
            self.release();
            self.vehicle.set_state(RigidBodyState {
                pos_ned_m: pos,
                ..truth.state
            });
        }
        self.jumped = true;
        Ok(())
    }

    fn hold(
        &mut self,
        pos_ned_m: Vector3<f64>,
        att_frd_to_ned: UnitQuaternion<f64>,
        duration_s: f64,
    ) {
        self.vehicle.set_hold(Some(Hold {
            pos_ned_m,
            att_frd_to_ned,
        }));
        self.hold_until_usec = (duration_s > 0.0).then(|| {
            self.time_usec()
                .saturating_add((duration_s * 1e6).round() as u64)
        });
    }

    /// Ends any hold; true if there was one.
    pub fn release(&mut self) -> bool {
        self.hold_until_usec = None;
        let held = self.vehicle.hold().is_some();
        self.vehicle.set_hold(None);
        held
    }

    /// The vehicle back to landed at the origin, at rest; the clock and the firmware's session go on.
    pub fn reset_vehicle(&mut self) {
        self.release();
        self.vehicle.set_state(RigidBodyState::default());
        self.jumped = true;
    }

    /// Sets the wind (also kept across fresh clocks).
    pub fn set_wind(&mut self, wind: WindConfig) {
        self.wind = wind;
        self.vehicle.set_wind(wind);
    }

    /// The wind last set.
    pub fn wind(&self) -> WindConfig {
        self.wind
    }

    /// Starts or stops the target, optionally switching to a path of `kind` from where it stands and
    /// changing its speed (m/s).
    pub fn set_target(&mut self, running: bool, kind: Option<TargetKind>, speed_m_s: Option<f64>) {
        let now = self.vehicle.time_s();
        let current = self.target.path().speed_m_s();
        let speed = speed_m_s.unwrap_or(if current == 0.0 {
            self.target_setup.speed_m_s
        } else {
            current
        });
        if let Some(kind) = kind {
            let here: [f64; 3] = self.target.position_ned_m(now).into();
            self.target
                .set_path(self.target_setup.path(kind, here, speed), now);
        } else if speed_m_s.is_some() {
            self.target.set_speed_m_s(speed, now);
        }
        if running {
            self.target.start(now);
        } else {
            self.target.stop(now);
        }
    }
}

/// The first quantity of a step that is not finite, by name; `None` when all are.
fn non_finite(
    truth: &Truth,
    sensors: &SensorFrame,
    target_ned_m: &Vector3<f64>,
) -> Option<&'static str> {
    let finite = |values: &[f64]| values.iter().all(|v| v.is_finite());
    let vector = |v: &Vector3<f64>| finite(v.as_slice());
    let s = &truth.state;
    let mut checks: Vec<(&'static str, bool)> = vec![
        ("truth position", vector(&s.pos_ned_m)),
        ("truth velocity", vector(&s.vel_ned_m_s)),
        ("truth attitude", finite(s.att_frd_to_ned.coords.as_slice())),
        ("truth body rate", vector(&s.rate_frd_rad_s)),
        ("rotor speeds", finite(&s.rotor_speed_rad_s)),
        ("truth acceleration", vector(&truth.accel_ned_m_s2)),
        (
            "truth angular acceleration",
            vector(&truth.ang_accel_frd_rad_s2),
        ),
        ("wind", vector(&truth.wind_ned_m_s)),
        ("target position", vector(target_ned_m)),
        ("accelerometer", vector(&sensors.imu.accel_frd_m_s2)),
        ("gyroscope", vector(&sensors.imu.gyro_frd_rad_s)),
    ];
    if let Some(mag) = &sensors.mag {
        checks.push(("magnetometer", vector(&mag.field_frd_gauss)));
    }
    if let Some(baro) = &sensors.baro {
        let values = [
            baro.pressure_hpa,
            baro.pressure_alt_m,
            baro.temperature_degc,
        ];
        checks.push(("barometer", finite(&values)));
    }
    if let Some(range) = sensors.range.and_then(|r| r.range_m) {
        checks.push(("rangefinder", range.is_finite()));
    }
    if let Some(mark) = sensors.camera.and_then(|c| c.mark) {
        let values = [mark.angle_x_rad, mark.angle_y_rad, mark.distance_m];
        let pixel = [mark.pixel.0, mark.pixel.1];
        checks.push((
            "camera",
            finite(&values) && finite(&pixel) && vector(&mark.rel_pos_ned_m),
        ));
    }
    if let Some(gps) = &sensors.gps {
        let values = [
            gps.lat_deg,
            gps.lon_deg,
            gps.alt_msl_m,
            gps.eph_m,
            gps.epv_m,
        ];
        checks.push(("GPS", finite(&values) && vector(&gps.vel_ned_m_s)));
    }
    checks
        .into_iter()
        .find_map(|(name, ok)| (!ok).then_some(name))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::test_support::iris_config;
    use vehicle_model::target::TargetPath;

    fn sim() -> Simulation {
        Simulation::new(&iris_config())
    }

    #[test]
    fn time_advances_by_whole_periods() {
        let mut sim = sim();
        assert_eq!(sim.time_usec(), 0);
        let first = sim.step(&[0.0; 4]);
        assert_eq!(first.time_usec, 4000);
        assert!(
            first.reset,
            "the first step after creation carries the reset bit"
        );
        let second = sim.step(&[0.0; 4]);
        assert_eq!(second.time_usec, 8000);
        assert!(!second.reset);
        assert!((second.truth.time_s - 0.008).abs() < 1e-12);
        assert_eq!(second.sensors.imu.time_s, second.truth.time_s);
    }

    /// The battery is read every 200 ms simulated, and drains under the motors.
    #[test]
    fn the_battery_is_read_at_its_interval_and_drains() {
        let mut sim = sim();
        let steps: Vec<Step> = (0..100).map(|_| sim.step(&[0.6; 4])).collect();
        let read: Vec<u64> = steps
            .iter()
            .filter_map(|s| s.battery.map(|_| s.time_usec))
            .collect();
        assert_eq!(read, [200_000, 400_000]);
        let first = steps[49].battery.expect("read at 200 ms");
        let second = steps[99].battery.expect("read at 400 ms");
        assert!(second.consumed_mah > first.consumed_mah && first.consumed_mah > 0.0);
        assert!(
            second.voltage_v < first.voltage_v + 1e-9,
            "{first:?} {second:?}"
        );
        sim.restart();
        assert_eq!(
            sim.vehicle.battery().consumed_mah,
            0.0,
            "a fresh clock, a full pack"
        );
    }

    #[test]
    fn restart_is_a_fresh_clock() {
        let mut sim = sim();
        for _ in 0..10 {
            sim.step(&[0.6; 4]);
        }
        sim.restart();
        assert_eq!(sim.time_usec(), 0);
        assert_eq!(sim.truth().state, RigidBodyState::default());
        assert!(sim.step(&[0.0; 4]).reset);
    }

    #[test]
    fn a_weak_motor_reaches_the_square_root_of_its_speed_and_so_its_thrust_factor() {
        let mut config = iris_config();
        config.motor_thrust_factor[2] = 0.25;
        let mut weak = Simulation::new(&config);
        for _ in 0..500 {
            weak.step(&[0.6; 4]);
        }
        let speeds = weak.truth().state.rotor_speed_rad_s;
        assert!((speeds[2] / speeds[0] - 0.5).abs() < 1e-3, "{speeds:?}");
        assert_eq!(speeds[0], speeds[1]);
    }

    /// Steps (motors off) until the hand has carried the vehicle into its hold: `HAND_MOVE_S` at the
    /// fastest IMU rate (1 kHz), so at least that long.
    pub(crate) fn step_through_the_hand_move(sim: &mut Simulation) {
        for _ in 0..=(vehicle_model::vehicle::HAND_MOVE_S * 1000.0).ceil() as usize {
            sim.step(&[0.0; 4]);
        }
    }

    #[test]
    fn timed_attitude_hold_releases_itself() {
        let mut sim = sim();
        sim.hold_attitude([0.2, 0.0, 0.0], 0.0);
        step_through_the_hand_move(&mut sim);
        let (roll, _, _) = sim.truth().euler_rad();
        assert!((roll - 0.2).abs() < 1e-9);
        assert!(sim.release());
        sim.step(&[0.0; 4]);
        sim.hold_attitude([0.2, 0.0, 0.0], 0.01);
        let steps: Vec<Step> = (0..4).map(|_| sim.step(&[0.0; 4])).collect();
        let released: Vec<bool> = steps.iter().map(|s| s.hold_released).collect();
        assert_eq!(released, [false, false, true, false]);
        assert!(
            steps.iter().all(|s| !s.reset),
            "a hand tilting the vehicle is no reset"
        );
        assert!(!sim.release(), "nothing left to release");
    }

    #[test]
    fn displacement_teleports_or_holds_and_refuses_the_floor() {
        let mut sim = sim();
        sim.displace(Vector3::new(1.0, 2.0, -3.0), 0.0)
            .expect("above the floor");
        assert_eq!(sim.truth().state.pos_ned_m, Vector3::new(1.0, 2.0, -3.0));
        assert!(sim.step(&[0.0; 4]).reset, "a teleport sets the reset bit");
        assert!(sim.displace(Vector3::new(0.0, 0.0, 5.0), 0.0).is_err());
        let too_high = sim.displace(Vector3::new(0.0, 0.0, -5e4), 0.0).unwrap_err();
        assert!(
            too_high.contains("param3") && too_high.contains("0..=10000 m"),
            "{too_high}"
        );
        let too_far = sim.displace(Vector3::new(0.0, 9e3, 0.0), 0.0);
        assert!(too_far.is_ok(), "{too_far:?}");
        let too_far = sim.displace(Vector3::new(0.0, 9e3, 0.0), 0.0).unwrap_err();
        assert!(too_far.contains("param2 (east m)"), "{too_far}");
        sim.displace(Vector3::new(0.0, -9e3, 0.0), 0.0)
            .expect("back");
        let before = sim.truth().state.pos_ned_m;
        sim.displace(Vector3::new(0.0, 0.0, 1.0), 2.0)
            .expect("still above");
        step_through_the_hand_move(&mut sim);
        assert_eq!(
            sim.truth().state.pos_ned_m,
            before + Vector3::new(0.0, 0.0, 1.0),
            "held there"
        );
        sim.reset_vehicle();
        assert_eq!(sim.truth().state.pos_ned_m, Vector3::zeros());
        assert!(sim.time_usec() > 0, "reset keeps the clock");
    }

    #[test]
    fn a_non_finite_state_is_never_handed_on_the_vehicle_is_reset_with_a_reason() {
        let mut sim = sim();
        for _ in 0..10 {
            sim.step(&[0.6; 4]);
        }
        assert_eq!(sim.step(&[0.6; 4]).non_finite, None);
        let before = sim.time_usec();
        sim.vehicle.set_state(RigidBodyState {
            vel_ned_m_s: Vector3::new(f64::NAN, 0.0, 0.0),
            ..sim.truth().state
        });
        let step = sim.step(&[0.6; 4]);
        assert_eq!(step.non_finite, Some("truth position"));
        assert!(step.reset, "the firmware is told with the reset bit");
        assert_eq!(
            step.truth.state.pos_ned_m,
            Vector3::zeros(),
            "landed at the origin"
        );
        assert_eq!(
            non_finite(&step.truth, &step.sensors, &sim.target_position_ned_m()),
            None
        );
        assert_eq!(
            step.time_usec,
            before + sim.period_us(),
            "the clock goes on"
        );
        assert_eq!(sim.step(&[0.6; 4]).non_finite, None);
    }

    #[test]
    fn target_commands_start_switch_and_stop() {
        let mut sim = sim();
        assert!(!sim.target.is_running());
        sim.set_target(true, Some(TargetKind::Line), Some(1.0));
        assert!(sim.target.is_running());
        for _ in 0..250 {
            sim.step(&[0.0; 4]);
        }
        let moved = sim.target_position_ned_m();
        assert!((moved.x - 1.0).abs() < 1e-6, "{moved}");
        sim.set_target(false, None, None);
        assert!(!sim.target.is_running());
        sim.step(&[0.0; 4]);
        assert_eq!(sim.target_position_ned_m(), moved);
        assert!(matches!(sim.target.path(), TargetPath::Line { .. }));
    }
}
