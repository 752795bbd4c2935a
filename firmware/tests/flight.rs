//! Flights of the firmware core against a small test-only simulator: `vehicle_model`'s plant and sensor
//! suite, their samples mapped to MAVLink by `protocol::mapping` and handed to [`Firmware::handle`] in
//! lockstep, the HIL_ACTUATOR_CONTROLS answer applied to the plant, and the plant's battery read every
//! 200 ms into BATTERY_STATUS from component 51, as hil-server sends it. No sockets, no wall clock: the
//! test's wall time advances with the simulated time unless a stall is staged.

use firmware::testing::{GCS, SIM, actuator_answers, gcs_ack, iris_x, statustexts};
use firmware::{Firmware, FlightMode, Landed, Outgoing, Route};
use mavlink::MavHeader;
use mavlink::dialects::common::{
    MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MavBatteryChargeState, MavCmd, MavFrame, MavMessage,
    MavMissionResult, MavMissionType, MavModeFlag, MavResult, SET_ATTITUDE_TARGET_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::UnitQuaternion;
use protocol::mapping;
use vehicle_model::sensors::SensorSuite;
use vehicle_model::target::{GroundTarget, TargetPath};
use vehicle_model::{Environment, MotorCommands, Vehicle};

const IMU_RATE_HZ: f64 = 250.0;
const DT_S: f64 = 1.0 / IMU_RATE_HZ;
/// The plant's integration step, s.
const PHYSICS_STEP_S: f64 = 0.001;
/// Simulated interval of the battery reading, µs (hil-server's).
const BATTERY_INTERVAL_US: u64 = 200_000;

/// The test-only simulator with the firmware in the loop.
struct Bench {
    vehicle: Vehicle,
    sensors: SensorSuite,
    target: GroundTarget,
    environment: Environment,
    firmware: Firmware,
    motors: MotorCommands,
    wall_s: f64,
    /// Send DISTANCE_SENSOR (false: the rangefinder stalls).
    range_on: bool,
    /// Send the camera's messages (false: the camera stalls).
    camera_on: bool,
    /// Send LANDING_TARGET besides VISION_POSITION_ESTIMATE.
    landing_target_on: bool,
    /// Every STATUSTEXT the firmware sent, in order.
    statustexts: Vec<String>,
    /// Every message the firmware sent toward the ground station since the last [`Bench::take_gcs`].
    gcs: Vec<MavMessage>,
    /// The plant's battery readings sent to the firmware, in order.
    battery_sent: Vec<vehicle_model::battery::BatteryReading>,
}

impl Bench {
    fn new(seed: u64) -> Bench {
        Bench::for_airframe(iris_x(), seed)
    }

    /// The shipped airframe with its GPS switched on (HIL_GPS at 10 Hz).
    fn with_gps(seed: u64) -> Bench {
        let mut airframe = iris_x();
        airframe.sensors.gps.enabled = true;
        Bench::for_airframe(airframe, seed)
    }

    fn for_airframe(airframe: vehicle_model::Airframe, seed: u64) -> Bench {
        let environment = Environment::default();
        let firmware = firmware::testing::firmware();
        Bench {
            sensors: SensorSuite::new(&airframe.sensors, IMU_RATE_HZ, seed),
            vehicle: Vehicle::new(airframe, environment.clone(), seed),
            target: GroundTarget::new(TargetPath::default()),
            environment,
            firmware,
            motors: [0.0; 4],
            wall_s: 0.0,
            range_on: true,
            camera_on: true,
            landing_target_on: true,
            statustexts: Vec::new(),
            gcs: Vec::new(),
            battery_sent: Vec::new(),
        }
    }

    fn time_s(&self) -> f64 {
        self.vehicle.time_s()
    }

    fn height_m(&self) -> f64 {
        -self.vehicle.truth().state.pos_ned_m.z
    }

    /// Hands one message to the firmware and files what comes back; returns it too.
    fn deliver(&mut self, origin: Route, from: &MavHeader, message: &MavMessage) -> Vec<Outgoing> {
        let out = self.firmware.handle(origin, from, message, self.wall_s);
        self.file(&out);
        out
    }

    fn file(&mut self, out: &[Outgoing]) {
        self.statustexts.extend(statustexts(out));
        let to_gcs = out.iter().filter(|o| o.route != Route::Sim);
        self.gcs.extend(to_gcs.map(|o| o.message.clone()));
    }

    /// One lockstep cycle: HIL_SENSOR (answered by exactly one HIL_ACTUATOR_CONTROLS echoing its time),
    /// then the rangefinder and camera samples that are due, then the plant advances one IMU period.
    fn step(&mut self) {
        let truth = self.vehicle.truth();
        let frame = self.sensors.sample(&truth, &self.environment, &self.target);
        let time_usec = mapping::time_usec(truth.time_s);
        let hil_sensor = mapping::hil_sensor(
            time_usec,
            &frame.imu,
            frame.mag.as_ref(),
            frame.baro.as_ref(),
            0,
            false,
        );
        let out = self.deliver(Route::Sim, &SIM, &hil_sensor);
        let answers = actuator_answers(&out);
        assert_eq!(
            answers.len(),
            1,
            "exactly one HIL_ACTUATOR_CONTROLS per primary HIL_SENSOR"
        );
        let (route, answer) = &answers[0];
        assert_eq!(*route, Route::Sim);
        let controls = mapping::read_actuator_controls(answer);
        assert_eq!(
            controls.time_usec, time_usec,
            "HIL_ACTUATOR_CONTROLS echoes time_usec"
        );
        assert!(controls.lockstep);
        assert_eq!(controls.clamped, 0, "outputs bounded and finite");
        assert_eq!(controls.armed, self.firmware.armed());
        if !controls.armed {
            assert_eq!(controls.motors, [0.0; 4], "zeros while disarmed");
        }
        self.motors = controls.motors;
        if let Some(gps) = &frame.gps {
            let message = mapping::hil_gps(time_usec, gps);
            self.deliver(Route::Sim, &SIM, &message);
        }
        if let Some(range) = frame.range.filter(|_| self.range_on) {
            let message = mapping::distance_sensor((time_usec / 1000) as u32, &range);
            self.deliver(Route::Sim, &SIM, &message);
        }
        if let Some(camera) = frame.camera.filter(|_| self.camera_on)
            && let Some(mark) = camera.mark
        {
            // Both camera messages, as hil-server sends them.
            let capture_usec = mapping::time_usec(camera.capture_time_s);
            if self.landing_target_on {
                let message = mapping::landing_target(capture_usec, &mark);
                self.deliver(Route::Sim, &SIM, &message);
            }
            let message = mapping::vision_position_estimate(capture_usec, &mark);
            self.deliver(Route::Sim, &SIM, &message);
        }
        if time_usec.is_multiple_of(BATTERY_INTERVAL_US) {
            let battery = self.vehicle.battery();
            let undefined = MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_UNDEFINED;
            self.deliver(
                Route::Sim,
                &SIM,
                &mapping::battery_status(&battery, undefined),
            );
            self.battery_sent.push(battery);
        }
        self.vehicle.advance(DT_S, &self.motors, PHYSICS_STEP_S);
        self.wall_s += DT_S;
    }

    fn run(&mut self, seconds: f64) {
        let steps = (seconds * IMU_RATE_HZ).round() as usize;
        for _ in 0..steps {
            self.step();
        }
    }

    /// Runs until `done` holds (checked every cycle) or `seconds` pass; returns whether it held.
    fn run_until(&mut self, seconds: f64, done: impl Fn(&Bench) -> bool) -> bool {
        let steps = (seconds * IMU_RATE_HZ).round() as usize;
        for _ in 0..steps {
            if done(self) {
                return true;
            }
            self.step();
        }
        done(self)
    }

    /// Sends a COMMAND_LONG from the ground station and returns the result of its single COMMAND_ACK.
    fn command(&mut self, command: MavCmd, params: [f32; 7]) -> MavResult {
        let message = mapping::command_long(1, 1, command, params);
        let out = self.deliver(Route::Gcs, &GCS, &message);
        gcs_ack(&out, command)
    }

    fn arm(&mut self) -> MavResult {
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    }

    fn set_mode(&mut self, mode: FlightMode) -> MavResult {
        let (main, sub) = mode.px4_main_sub();
        let base = f32::from(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits());
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [base, f32::from(main), f32::from(sub), 0.0, 0.0, 0.0, 0.0],
        )
    }

    fn takeoff(&mut self, param7: f32) -> MavResult {
        let nan = f32::NAN;
        self.command(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, nan, nan, nan, param7],
        )
    }

    /// Retries arming once per simulated second, as ground stations do, until accepted.
    fn arm_when_ready(&mut self) {
        for _ in 0..20 {
            if self.arm() == MavResult::MAV_RESULT_ACCEPTED {
                return;
            }
            self.run(1.0);
        }
        panic!("never ready to arm: {:?}", self.statustexts);
    }

    /// Armed, took off to the default height and holding in position mode.
    fn airborne(seed: u64) -> Bench {
        let mut bench = Bench::new(seed);
        bench.arm_when_ready();
        assert_eq!(bench.takeoff(f32::NAN), MavResult::MAV_RESULT_ACCEPTED);
        assert!(
            bench.run_until(15.0, |b| b.firmware.mode() == FlightMode::Position),
            "take-off never finished: {:?}",
            bench.statustexts
        );
        bench
    }

    fn said(&self, fragment: &str) -> bool {
        self.statustexts.iter().any(|t| t.contains(fragment))
    }

    /// Largest deviation over `seconds` of flight from the given truth position (horizontal, vertical), m.
    fn hold_error(&mut self, seconds: f64, north: f64, east: f64, height: f64) -> (f64, f64) {
        let mut worst = (0.0f64, 0.0f64);
        for _ in 0..(seconds * IMU_RATE_HZ).round() as usize {
            self.step();
            let pos = self.vehicle.truth().state.pos_ned_m;
            worst.0 = worst.0.max((pos.x - north).hypot(pos.y - east));
            worst.1 = worst.1.max((-pos.z - height).abs());
        }
        worst
    }

    fn landed_and_disarmed(&self) -> bool {
        !self.firmware.armed() && self.vehicle.truth().on_ground
    }

    /// The latest HEARTBEAT sent toward the ground station.
    fn last_heartbeat(&self) -> mavlink::dialects::common::HEARTBEAT_DATA {
        self.gcs
            .iter()
            .rev()
            .find_map(|m| match m {
                MavMessage::HEARTBEAT(hb) => Some(hb.clone()),
                _ => None,
            })
            .expect("a HEARTBEAT")
    }
}

#[test]
fn arm_is_refused_until_the_estimator_is_ready_then_accepted() {
    let mut bench = Bench::new(1);
    assert_eq!(
        bench.arm(),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        "no sensor data yet"
    );
    assert!(bench.said("arming refused"), "{:?}", bench.statustexts);
    bench.step();
    assert_eq!(
        bench.arm(),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        "estimator not settled after one sample"
    );
    let refusals = bench.statustexts.len();
    bench.arm_when_ready();
    assert!(bench.firmware.armed());
    assert!(bench.statustexts.len() > refusals && bench.said("armed"));
    // Armed on the floor without a take-off: the motors idle, the vehicle stays down.
    bench.run(2.0);
    assert!(bench.vehicle.truth().on_ground);
    assert_eq!(bench.firmware.landed(), Landed::OnGround);
    let heartbeat = bench.last_heartbeat();
    assert!(
        heartbeat
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
}

/// A long hover drains the pack: the firmware's BATTERY_STATUS is the plant's reading as it heard it
/// (voltage, current, charge), the charge falls as the current says, and the firmware holds its height by
/// commanding more as the voltage falls (its supply compensation).
#[test]
fn a_long_hover_drains_the_pack_and_the_firmwares_battery_follows_the_plants() {
    let mut bench = Bench::airborne(5);
    bench.run(3.0);
    let mean_command = |bench: &mut Bench, seconds: f64| {
        let steps = (seconds * IMU_RATE_HZ).round() as usize;
        let mut sum = 0.0;
        for _ in 0..steps {
            bench.step();
            sum += bench.motors.iter().sum::<f64>() / 4.0;
        }
        sum / steps as f64
    };
    let early_command = mean_command(&mut bench, 5.0);
    let early = *bench.battery_sent.last().expect("battery readings sent");
    bench.run(170.0);
    let (horizontal, vertical) = bench.hold_error(5.0, 0.0, 0.0, 1.5);
    let late_command = mean_command(&mut bench, 5.0);
    bench.gcs.clear();
    bench.run(1.1);
    let late = *bench.battery_sent.last().expect("battery readings sent");
    // Three minutes at some 56 A: about 2.8 Ah of the 10 Ah pack.
    let drawn = late.consumed_mah - early.consumed_mah;
    assert!((2_500.0..3_200.0).contains(&drawn), "{early:?} → {late:?}");
    assert!(
        late.voltage_v < early.voltage_v - 0.3,
        "{early:?} → {late:?}"
    );
    assert!(
        late_command > early_command * 1.02,
        "command {early_command:.4} → {late_command:.4} for the same thrust"
    );
    assert!(
        horizontal < 0.1 && vertical < 0.05,
        "hover {horizontal:.3} m, height {vertical:.3} m"
    );
    // The firmware reports what it heard last (within the 200 ms since).
    let reported = bench
        .gcs
        .iter()
        .rev()
        .find_map(|m| match m {
            MavMessage::BATTERY_STATUS(b) => Some(mapping::read_battery_status(b)),
            _ => None,
        })
        .expect("BATTERY_STATUS to the ground station");
    let heard = bench
        .battery_sent
        .iter()
        .rev()
        .find(|b| (b.consumed_mah - reported.consumed_mah).abs() < 1.0)
        .unwrap_or_else(|| panic!("{reported:?} is no reading sent"));
    assert_eq!(reported.cells, 4);
    assert!(
        (reported.voltage_v - heard.voltage_v).abs() < 0.004,
        "{reported:?} {heard:?}"
    );
    assert!(
        (reported.current_a - heard.current_a).abs() < 0.01,
        "{reported:?} {heard:?}"
    );
    assert!(
        (reported.remaining - heard.remaining).abs() <= 0.005,
        "{reported:?} {heard:?}"
    );
    let status = bench
        .gcs
        .iter()
        .rev()
        .find_map(|m| match m {
            MavMessage::SYS_STATUS(s) => Some(s.clone()),
            _ => None,
        })
        .expect("SYS_STATUS");
    assert_eq!(
        status.voltage_battery,
        mapping::millivolts(reported.voltage_v)
    );
    assert!(status.battery_remaining < 75, "{status:?}");
}

#[test]
fn takeoff_with_nan_climbs_to_the_default_height_and_holds() {
    let mut bench = Bench::airborne(2);
    assert!(bench.said("takeoff done"), "{:?}", bench.statustexts);
    assert_eq!(bench.firmware.landed(), Landed::InAir);
    bench.run(3.0);
    let (horizontal, vertical) = bench.hold_error(10.0, 0.0, 0.0, 1.5);
    // The paper's bounds: hover within 10 cm, altitude within 5 cm.
    assert!(horizontal < 0.1, "hover error {horizontal:.3} m");
    assert!(vertical < 0.05, "height error {vertical:.3} m");
    assert_eq!(
        bench.last_heartbeat().custom_mode,
        FlightMode::Position.custom_mode()
    );
}

/// The home altitude the firmware reports (HOME_POSITION on REQUEST_MESSAGE 242), m AMSL.
fn home_altitude_m(bench: &mut Bench) -> f64 {
    let result = bench.command(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    bench
        .gcs
        .iter()
        .rev()
        .find_map(|m| match m {
            MavMessage::HOME_POSITION(home) => Some(f64::from(home.altitude) / 1000.0),
            _ => None,
        })
        .expect("HOME_POSITION")
}

#[test]
fn takeoff_to_an_amsl_altitude() {
    let mut bench = Bench::new(3);
    bench.arm_when_ready();
    let home = home_altitude_m(&mut bench);
    assert!(
        (home - Environment::default().home.alt_msl_m).abs() < 1.0,
        "home {home} m"
    );
    assert_eq!(
        bench.takeoff((home + 2.0) as f32),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(bench.run_until(15.0, |b| b.firmware.mode() == FlightMode::Position));
    bench.run(3.0);
    let (_, vertical) = bench.hold_error(3.0, 0.0, 0.0, 2.0);
    assert!(vertical < 0.1, "height error {vertical:.3} m at 2 m");
}

#[test]
fn takeoff_below_home_flies_the_minimum_height_and_says_so() {
    let mut bench = Bench::new(4);
    bench.arm_when_ready();
    // MAVSDK's generic path: param7 = 2.0 meaning 2 m, which PX4 reads as 2 m AMSL, far below home.
    assert_eq!(bench.takeoff(2.0), MavResult::MAV_RESULT_ACCEPTED);
    assert!(bench.said("min height"), "{:?}", bench.statustexts);
    assert!(bench.run_until(15.0, |b| b.firmware.mode() == FlightMode::Position));
    bench.run(3.0);
    let minimum = firmware::CommanderConfig::default().min_takeoff_height_m;
    let (_, vertical) = bench.hold_error(2.0, 0.0, 0.0, minimum);
    assert!(
        vertical < 0.1,
        "height error {vertical:.3} m at the minimum height"
    );
}

#[test]
fn land_descends_and_disarms_on_touchdown() {
    let mut bench = Bench::airborne(5);
    bench.run(2.0);
    let nan = f32::NAN;
    let result = bench.command(
        MavCmd::MAV_CMD_NAV_LAND,
        [0.0, 0.0, 0.0, nan, nan, nan, nan],
    );
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(bench.firmware.landed(), Landed::Landing);
    assert!(
        bench.run_until(20.0, Bench::landed_and_disarmed),
        "{:?}",
        bench.statustexts
    );
    assert!(bench.said("landed: disarmed"));
    let pos = bench.vehicle.truth().state.pos_ned_m;
    assert!(
        pos.x.hypot(pos.y) < 0.15,
        "landed {:.3} m from the mark",
        pos.x.hypot(pos.y)
    );
    bench.run(1.0);
    assert!(bench.vehicle.truth().on_ground && !bench.firmware.armed());
}

#[test]
fn rangefinder_stall_lands_then_disarms() {
    let mut bench = Bench::airborne(6);
    bench.run(2.0);
    bench.range_on = false;
    assert!(bench.run_until(2.0, |b| b.firmware.failsafe().is_some()));
    assert!(
        bench.said("failsafe: rangefinder stale: landing"),
        "{:?}",
        bench.statustexts
    );
    assert_eq!(bench.firmware.mode(), FlightMode::Land);
    // Mode changes other than land are refused during the failsafe.
    assert_eq!(
        bench.set_mode(FlightMode::Position),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert!(
        bench.run_until(30.0, Bench::landed_and_disarmed),
        "{:?}",
        bench.statustexts
    );
    assert!(bench.said("landed: disarmed"));
}

#[test]
fn camera_stall_lands_then_disarms() {
    let mut bench = Bench::airborne(7);
    bench.run(2.0);
    bench.camera_on = false;
    assert!(bench.run_until(2.0, |b| b.firmware.failsafe().is_some()));
    assert!(
        bench.said("failsafe: camera mark lost: landing"),
        "{:?}",
        bench.statustexts
    );
    assert!(
        bench.run_until(20.0, Bench::landed_and_disarmed),
        "{:?}",
        bench.statustexts
    );
}

#[test]
fn hil_sensor_stall_on_the_wall_clock_lands_then_disarms() {
    let mut bench = Bench::airborne(8);
    bench.run(1.0);
    // The simulator stops sending (lockstep: its clock stops too); the wall clock goes on.
    bench.wall_s += 1.5;
    let out = bench.firmware.idle(bench.wall_s);
    bench.file(&out);
    assert!(
        bench.firmware.failsafe().is_none(),
        "1.5 s is within the 2 s timeout"
    );
    bench.wall_s += 1.0;
    let out = bench.firmware.idle(bench.wall_s);
    bench.file(&out);
    assert!(
        bench.said("failsafe: no HIL_SENSOR for 2.5 s: landing"),
        "{:?}",
        bench.statustexts
    );
    assert_eq!(bench.firmware.mode(), FlightMode::Land);
    // The simulator comes back: the landing goes on and ends disarmed.
    assert!(
        bench.run_until(20.0, Bench::landed_and_disarmed),
        "{:?}",
        bench.statustexts
    );
}

#[test]
fn position_setpoint_moves_the_vehicle_in_the_mark_frame() {
    let mut bench = Bench::airborne(9);
    let setpoint = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        x: 0.3,
        y: -0.2,
        z: -1.2,
        type_mask: mavlink::dialects::common::PositionTargetTypemask::from_bits_retain(
            0b1111_1111_1000,
        ),
        target_system: 1,
        target_component: 1,
        coordinate_frame: mavlink::dialects::common::MavFrame::MAV_FRAME_LOCAL_NED,
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
    });
    let out = bench.deliver(Route::Gcs, &GCS, &setpoint);
    assert!(out.is_empty(), "setpoints are not acknowledged");
    bench.run(6.0);
    // The mark is parked at the origin, so the mark frame is the truth frame here.
    let (horizontal, vertical) = bench.hold_error(3.0, 0.3, -0.2, 1.2);
    assert!(
        horizontal < 0.1 && vertical < 0.1,
        "error {horizontal:.3} m / {vertical:.3} m"
    );
}

#[test]
fn attitude_mode_flies_the_commanded_attitude_and_holds_the_altitude() {
    let mut bench = Bench::airborne(10);
    assert_eq!(
        bench.set_mode(FlightMode::Attitude),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let roll = 3f64.to_radians();
    let q = UnitQuaternion::from_euler_angles(roll, 0.0, 0.0);
    let command = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        thrust: 0.9, // not used: the vertical loop holds the altitude
        target_system: 1,
        target_component: 1,
        ..SET_ATTITUDE_TARGET_DATA::DEFAULT
    });
    bench.deliver(Route::Gcs, &GCS, &command);
    bench.run(0.3);
    // Over the next second the vehicle flies the command; after that it accelerates sideways and the
    // estimator's accelerometer tilt correction (vehicle_model::estimate) starts to pull its roll estimate.
    let mut worst_roll = 0.0f64;
    let mut worst_estimate = 0.0f64;
    let mut worst_height = 0.0f64;
    for _ in 0..IMU_RATE_HZ as usize {
        bench.step();
        let (r, _, _) = bench.vehicle.truth().euler_rad();
        let (estimated, _, _) = bench.firmware.nav_state().att_frd_to_ned.euler_angles();
        worst_roll = worst_roll.max((r - roll).abs());
        worst_estimate = worst_estimate.max((estimated - roll).abs());
        worst_height = worst_height.max((bench.height_m() - 1.5).abs());
    }
    // The paper's attitude bound (the estimator itself is off by a few tenths of a degree in hover).
    assert!(
        worst_roll < 2f64.to_radians(),
        "roll error {:.2}°",
        worst_roll.to_degrees()
    );
    assert!(
        worst_estimate < 0.5f64.to_radians(),
        "estimated roll error {:.2}°",
        worst_estimate.to_degrees()
    );
    assert!(
        worst_height < 0.15,
        "height error {worst_height:.3} m while tilted"
    );
    assert_eq!(
        bench.last_heartbeat().custom_mode,
        FlightMode::Attitude.custom_mode()
    );
}

#[test]
fn track_mode_follows_the_moving_mark() {
    let mut bench = Bench::airborne(11);
    assert_eq!(
        bench.set_mode(FlightMode::Track),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let now = bench.time_s();
    bench.target.set_path(
        TargetPath::Line {
            start_ned_m: [0.0; 3],
            heading_deg: 45.0,
            speed_m_s: 0.3,
        },
        now,
    );
    bench.target.start(now);
    bench.run(5.0);
    let mut worst = 0.0f64;
    for _ in 0..(5.0 * IMU_RATE_HZ) as usize {
        bench.step();
        let mark = bench.target.position_ned_m(bench.time_s());
        let pos = bench.vehicle.truth().state.pos_ned_m;
        worst = worst.max((pos.x - mark.x).hypot(pos.y - mark.y));
    }
    assert!(worst < 0.15, "tracking error {worst:.3} m");
    assert_eq!(
        bench.last_heartbeat().custom_mode,
        FlightMode::Track.custom_mode()
    );
}

#[test]
fn every_mode_change_is_acknowledged_and_shown_in_the_heartbeat() {
    let mut bench = Bench::airborne(12);
    for mode in [
        FlightMode::Altitude,
        FlightMode::Position,
        FlightMode::Track,
        FlightMode::Attitude,
        FlightMode::Land,
    ] {
        assert_eq!(
            bench.set_mode(mode),
            MavResult::MAV_RESULT_ACCEPTED,
            "{mode:?}"
        );
        bench.run(1.1);
        assert_eq!(
            bench.last_heartbeat().custom_mode,
            mode.custom_mode(),
            "{mode:?}"
        );
    }
    // PX4 modes this firmware does not fly are denied with a reason.
    let base = f32::from(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits());
    let offboard = bench.command(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [base, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(offboard, MavResult::MAV_RESULT_DENIED);
    assert!(bench.said("not flown here"));
    assert!(bench.run_until(20.0, Bench::landed_and_disarmed));
}

#[test]
fn vision_position_estimate_alone_gives_the_position() {
    let mut bench = Bench::new(13);
    bench.landing_target_on = false;
    bench.arm_when_ready();
    assert_eq!(bench.takeoff(f32::NAN), MavResult::MAV_RESULT_ACCEPTED);
    assert!(bench.run_until(15.0, |b| b.firmware.mode() == FlightMode::Position));
    bench.run(3.0);
    let (horizontal, vertical) = bench.hold_error(5.0, 0.0, 0.0, 1.5);
    assert!(
        horizontal < 0.1 && vertical < 0.05,
        "error {horizontal:.3} m / {vertical:.3} m"
    );
}

/// A mission item at `north_m`, `east_m` from `home` (latitude, longitude in degrees), `height_m` above it.
fn mission_item(
    seq: u16,
    command: MavCmd,
    home: (f64, f64),
    (north_m, east_m): (f64, f64),
    height_m: f32,
) -> MISSION_ITEM_INT_DATA {
    let radius = mapping::EARTH_RADIUS_M;
    let lat = home.0 + (north_m / radius).to_degrees();
    let lon = home.1 + (east_m / (radius * home.0.to_radians().cos())).to_degrees();
    MISSION_ITEM_INT_DATA {
        seq,
        command,
        target_system: 1,
        target_component: 1,
        #[allow(deprecated)] // What MISSION_ITEM_INT carries from ground stations.
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z: height_m,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        ..MISSION_ITEM_INT_DATA::default()
    }
}

#[test]
fn a_mission_of_take_off_waypoints_and_land_is_flown_in_auto_mission() {
    let mut bench = Bench::with_gps(21);
    bench.run(3.0);
    let home = bench
        .gcs
        .iter()
        .rev()
        .find_map(|m| match m {
            MavMessage::HOME_POSITION(h) => {
                Some((f64::from(h.latitude) * 1e-7, f64::from(h.longitude) * 1e-7))
            }
            _ => None,
        })
        .expect("HOME_POSITION with GPS");
    let items = [
        mission_item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, home, (0.0, 0.0), 2.0),
        mission_item(1, MavCmd::MAV_CMD_NAV_WAYPOINT, home, (0.5, 0.0), 2.0),
        mission_item(2, MavCmd::MAV_CMD_NAV_WAYPOINT, home, (0.5, 0.5), 2.5),
        mission_item(3, MavCmd::MAV_CMD_NAV_LAND, home, (0.0, 0.0), 0.0),
    ];
    // Upload: MISSION_COUNT, then each item as it is asked for, then the ACK.
    let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: items.len() as u16,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    });
    let mut out = bench.deliver(Route::Gcs, &GCS, &count);
    for item in &items {
        let asked = out.iter().find_map(|o| match &o.message {
            MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
            _ => None,
        });
        assert_eq!(asked, Some(item.seq), "{out:?}");
        out = bench.deliver(
            Route::Gcs,
            &GCS,
            &MavMessage::MISSION_ITEM_INT(item.clone()),
        );
    }
    let accepted = out.iter().any(|o| {
        matches!(&o.message, MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED)
    });
    assert!(accepted, "{out:?}");

    assert_eq!(
        bench.set_mode(FlightMode::Mission),
        MavResult::MAV_RESULT_ACCEPTED
    );
    bench.arm_when_ready();
    let mut highest = 0.0f64;
    let mut reached = Vec::new();
    let mut largest_off_path = 0.0f64;
    for _ in 0..(60.0 * IMU_RATE_HZ) as usize {
        bench.step();
        highest = highest.max(bench.height_m());
        let truth = bench.vehicle.truth().state.pos_ned_m;
        largest_off_path = largest_off_path.max(truth.x - 0.5).max(truth.y - 0.5);
        for message in std::mem::take(&mut bench.gcs) {
            if let MavMessage::MISSION_ITEM_REACHED(r) = message {
                reached.push(r.seq);
            }
        }
        if reached.len() == items.len() && !bench.firmware.armed() {
            break;
        }
    }
    println!(
        "mission: items reached {reached:?}, highest {highest:.2} m, largest overshoot past the waypoints {largest_off_path:.3} m, \
         landed at {:?}",
        bench.vehicle.truth().state.pos_ned_m
    );
    assert_eq!(reached, [0, 1, 2, 3], "{:?}", bench.statustexts);
    assert!(!bench.firmware.armed(), "disarmed after the landing");
    assert!(bench.said("mission complete"), "{:?}", bench.statustexts);
    assert!((2.3..2.8).contains(&highest), "highest {highest} m");
    let landed = bench.vehicle.truth().state.pos_ned_m;
    assert!(landed.xy().norm() < 0.25, "landed at {landed:?}, not home");
    assert!(largest_off_path < 0.2, "overshoot {largest_off_path} m");
}
