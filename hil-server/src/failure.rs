//! Failure injection as PX4 defines it (MAV_CMD_INJECT_FAILURE: param1 FAILURE_UNIT, param2 FAILURE_TYPE,
//! param3 instance, 0 = all), realised by the simulator on what it sends and simulates, so that it works in
//! HITL too, where PX4 cannot inject by itself.
//!
//! | unit | OFF (1) | STUCK (2) | WRONG (4) | INTERMITTENT (7) |
//! |---|---|---|---|---|
//! | SENSOR_MAG (2) | no magnetometer in HIL_SENSOR | the next field repeated | — | every other sample dropped |
//! | SENSOR_BARO (3) | no barometer in HIL_SENSOR | the next pressure repeated | — | every other sample dropped |
//! | SENSOR_GPS (4) | no HIL_GPS | the next fix repeated (its time advancing) | fixes 20 m north of the truth | every other fix dropped |
//! | SENSOR_VIO (6), the camera | no LANDING_TARGET / VISION_POSITION_ESTIMATE | — | — | every other image dropped |
//! | SENSOR_DISTANCE_SENSOR (7) | no DISTANCE_SENSOR | the next range repeated | — | every other sample dropped |
//! | SYSTEM_MOTOR (101), instance n = output n−1, 0 = all | the motor gets 0 | the command at injection held | — | — |
//!
//! FAILURE_TYPE_OK (0) ends the unit's failure (every instance of it). Every other combination — the IMU
//! (HIL_SENSOR drives lockstep and cannot stop), GARBAGE, SLOW, DELAYED, DRIFT, the units the bench does not
//! simulate — is refused as not realised (UNSUPPORTED).

use mavlink::dialects::common::COMMAND_LONG_DATA;
use vehicle_model::sensors::SensorFrame;
use vehicle_model::{MotorCommands, ROTOR_COUNT};

/// How far north a WRONG GPS puts its fixes, m.
pub const WRONG_GPS_NORTH_M: f64 = 20.0;
/// WGS-84 equatorial radius, m (the GPS model's flat-Earth scale).
const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// One unit's injected failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Fault {
    /// Working.
    #[default]
    None,
    /// Sends nothing (a motor: no thrust).
    Off,
    /// Repeats its first sample after the injection (a motor: its command at the injection).
    Stuck,
    /// Plainly off (GPS: 20 m north).
    Wrong,
    /// Every other sample dropped.
    Intermittent,
}

/// The simulated sensors failures apply to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sensor {
    Mag,
    Baro,
    Gps,
    Camera,
    Range,
}

impl Sensor {
    /// The sensor of a FAILURE_UNIT number, and the faults it realises.
    fn of_unit(unit: i32) -> Option<(Sensor, &'static [Fault])> {
        use Fault::{Intermittent, Off, Stuck, Wrong};
        Some(match unit {
            2 => (Sensor::Mag, &[Off, Stuck, Intermittent]),
            3 => (Sensor::Baro, &[Off, Stuck, Intermittent]),
            4 => (Sensor::Gps, &[Off, Stuck, Wrong, Intermittent]),
            6 => (Sensor::Camera, &[Off, Intermittent]),
            7 => (Sensor::Range, &[Off, Stuck, Intermittent]),
            _ => return None,
        })
    }
}

/// FAILURE_UNIT_SYSTEM_MOTOR.
const UNIT_MOTOR: i32 = 101;

/// The failures in force, and what the stuck ones repeat.
#[derive(Debug, Clone, Default)]
pub struct Failures {
    /// Per [`Sensor`], in declaration order.
    sensors: [Fault; 5],
    motors: [Fault; ROTOR_COUNT],
    /// The samples stuck sensors repeat (taken from the first one after the injection).
    stuck: Stuck,
    stuck_motors: MotorCommands,
    /// Samples seen per sensor, for INTERMITTENT.
    counts: [u64; 5],
}

#[derive(Debug, Clone, Default)]
struct Stuck {
    mag: Option<vehicle_model::sensors::MagSample>,
    baro: Option<vehicle_model::sensors::BaroSample>,
    gps: Option<vehicle_model::sensors::GpsSample>,
    range: Option<vehicle_model::sensors::RangeSample>,
}

/// The fault a FAILURE_TYPE number names (`None` for OK); `Err` for the types the simulator does not realise.
fn fault_of_type(kind: i32) -> Result<Fault, String> {
    match kind {
        0 => Ok(Fault::None),
        1 => Ok(Fault::Off),
        2 => Ok(Fault::Stuck),
        4 => Ok(Fault::Wrong),
        7 => Ok(Fault::Intermittent),
        other => Err(format!(
            "failure type {other} not realised by the simulator (0 OK, 1 OFF, 2 STUCK, 4 WRONG, 7 INTERMITTENT)"
        )),
    }
}

/// One sensor's sample through its fault. `retime` gives a stuck sample the time of the one it replaces.
fn through<T: Copy>(
    fault: Fault,
    count: &mut u64,
    stuck: &mut Option<T>,
    sample: Option<T>,
    retime: impl Fn(T, &T) -> T,
) -> Option<T> {
    let sample = sample?;
    *count += 1;
    match fault {
        Fault::None | Fault::Wrong => Some(sample),
        Fault::Off => None,
        Fault::Intermittent => count.is_multiple_of(2).then_some(sample),
        Fault::Stuck => Some(retime(*stuck.get_or_insert(sample), &sample)),
    }
}

impl Failures {
    /// MAV_CMD_INJECT_FAILURE: `Ok` with what was injected, `Err` with why the combination is not realised.
    /// `motors_now` are the commands a STUCK motor keeps.
    pub fn inject(
        &mut self,
        command: &COMMAND_LONG_DATA,
        motors_now: &MotorCommands,
    ) -> Result<String, String> {
        let unit = command.param1 as i32;
        let fault = fault_of_type(command.param2 as i32)?;
        if unit == UNIT_MOTOR {
            if matches!(fault, Fault::Wrong | Fault::Intermittent) {
                return Err(format!(
                    "{fault:?} of a motor not realised by the simulator"
                ));
            }
            let instance = command.param3;
            let outputs: Vec<usize> = if instance == 0.0 || fault == Fault::None {
                (0..ROTOR_COUNT).collect()
            } else if instance >= 1.0 && instance <= ROTOR_COUNT as f32 && instance.fract() == 0.0 {
                vec![instance as usize - 1]
            } else {
                return Err(format!(
                    "motor instance {instance}: 1..={ROTOR_COUNT}, or 0 for all"
                ));
            };
            for output in &outputs {
                self.motors[*output] = fault;
                self.stuck_motors[*output] = motors_now[*output];
            }
            return Ok(format!("{fault:?} on motor output(s) {outputs:?}"));
        }
        let Some((sensor, realised)) = Sensor::of_unit(unit) else {
            return Err(format!(
                "failure unit {unit} not realised by the simulator (2 mag, 3 baro, 4 GPS, 6 camera, 7 \
                 distance sensor, 101 motor)"
            ));
        };
        if fault != Fault::None && !realised.contains(&fault) {
            return Err(format!(
                "{fault:?} of the {sensor:?} not realised by the simulator"
            ));
        }
        self.sensors[sensor as usize] = fault;
        match sensor {
            Sensor::Mag => self.stuck.mag = None,
            Sensor::Baro => self.stuck.baro = None,
            Sensor::Gps => self.stuck.gps = None,
            Sensor::Range => self.stuck.range = None,
            Sensor::Camera => {}
        }
        Ok(format!("{fault:?} on the {sensor:?}"))
    }

    /// Whether any failure is in force.
    #[cfg(test)]
    pub fn any(&self) -> bool {
        self.sensors
            .iter()
            .chain(&self.motors)
            .any(|f| *f != Fault::None)
    }

    /// The sensor samples as the failed sensors deliver them.
    pub fn sensors(&mut self, frame: &mut SensorFrame) {
        let fault = |s: Sensor| self.sensors[s as usize];
        let (mag, baro, gps, camera, range) = (
            fault(Sensor::Mag),
            fault(Sensor::Baro),
            fault(Sensor::Gps),
            fault(Sensor::Camera),
            fault(Sensor::Range),
        );
        let [mag_n, baro_n, gps_n, camera_n, range_n] = &mut self.counts;
        frame.mag = through(mag, mag_n, &mut self.stuck.mag, frame.mag, |s, now| {
            vehicle_model::sensors::MagSample {
                time_s: now.time_s,
                ..s
            }
        });
        frame.baro = through(baro, baro_n, &mut self.stuck.baro, frame.baro, |s, now| {
            vehicle_model::sensors::BaroSample {
                time_s: now.time_s,
                ..s
            }
        });
        frame.gps = through(gps, gps_n, &mut self.stuck.gps, frame.gps, |s, now| {
            vehicle_model::sensors::GpsSample {
                time_s: now.time_s,
                ..s
            }
        });
        if gps == Fault::Wrong
            && let Some(fix) = &mut frame.gps
        {
            fix.lat_deg += (WRONG_GPS_NORTH_M / EARTH_RADIUS_M).to_degrees();
        }
        frame.range = through(
            range,
            range_n,
            &mut self.stuck.range,
            frame.range,
            |s, now| vehicle_model::sensors::RangeSample {
                time_s: now.time_s,
                ..s
            },
        );
        let mut no_stuck_image = None;
        frame.camera = through(
            camera,
            camera_n,
            &mut no_stuck_image,
            frame.camera,
            |s, _| s,
        );
    }

    /// The motor commands as the failed motors take them.
    pub fn motors(&self, commands: &MotorCommands) -> MotorCommands {
        std::array::from_fn(|i| match self.motors[i] {
            Fault::Off => 0.0,
            Fault::Stuck => self.stuck_motors[i],
            _ => commands[i],
        })
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;
    use vehicle_model::sensors::{GpsSample, ImuSample, RangeSample};

    use super::*;

    fn inject(
        failures: &mut Failures,
        unit: f32,
        kind: f32,
        instance: f32,
    ) -> Result<String, String> {
        let command = COMMAND_LONG_DATA {
            param1: unit,
            param2: kind,
            param3: instance,
            ..COMMAND_LONG_DATA::default()
        };
        failures.inject(&command, &[0.6, 0.6, 0.6, 0.6])
    }

    fn frame(time_s: f64) -> SensorFrame {
        SensorFrame {
            imu: ImuSample {
                time_s,
                accel_frd_m_s2: Vector3::zeros(),
                gyro_frd_rad_s: Vector3::zeros(),
            },
            mag: None,
            baro: None,
            range: Some(RangeSample {
                time_s,
                range_m: Some(time_s),
                min_range_m: 0.02,
                max_range_m: 4.0,
                noise_sigma_m: 0.01,
            }),
            camera: None,
            gps: Some(GpsSample {
                time_s,
                lat_deg: 47.0 + time_s * 1e-6,
                lon_deg: 8.0,
                alt_msl_m: 488.0,
                vel_ned_m_s: Vector3::zeros(),
                eph_m: 0.3,
                epv_m: 0.5,
                satellites: 10,
            }),
        }
    }

    #[test]
    fn gps_off_stuck_wrong_intermittent_and_ok_again() {
        let mut failures = Failures::default();
        let through = |failures: &mut Failures, t: f64| {
            let mut f = frame(t);
            failures.sensors(&mut f);
            f.gps
        };
        assert!(through(&mut failures, 1.0).is_some());
        inject(&mut failures, 4.0, 1.0, 0.0).expect("GPS off");
        assert!(failures.any());
        assert!(through(&mut failures, 2.0).is_none());
        inject(&mut failures, 4.0, 2.0, 0.0).expect("GPS stuck");
        let first = through(&mut failures, 3.0).expect("a fix");
        let later = through(&mut failures, 4.0).expect("a fix");
        assert_eq!(
            (later.lat_deg, later.time_s),
            (first.lat_deg, 4.0),
            "the same fix, a new time"
        );
        inject(&mut failures, 4.0, 4.0, 0.0).expect("GPS wrong");
        let wrong = through(&mut failures, 5.0).expect("a fix");
        let north_m =
            (wrong.lat_deg - frame(5.0).gps.unwrap().lat_deg).to_radians() * EARTH_RADIUS_M;
        assert!((north_m - WRONG_GPS_NORTH_M).abs() < 1e-6, "{north_m} m");
        inject(&mut failures, 4.0, 7.0, 0.0).expect("GPS intermittent");
        let kept = (0..10)
            .filter(|i| through(&mut failures, 6.0 + f64::from(*i)).is_some())
            .count();
        assert_eq!(kept, 5);
        inject(&mut failures, 4.0, 0.0, 0.0).expect("GPS ok");
        assert!(!failures.any());
        assert_eq!(
            through(&mut failures, 20.0).unwrap().lat_deg,
            frame(20.0).gps.unwrap().lat_deg
        );
    }

    #[test]
    fn motors_off_and_stuck_per_output_and_unrealised_combinations_refused() {
        let mut failures = Failures::default();
        inject(&mut failures, 101.0, 1.0, 2.0).expect("motor 2 off");
        assert_eq!(failures.motors(&[0.5; 4]), [0.5, 0.0, 0.5, 0.5]);
        inject(&mut failures, 101.0, 2.0, 3.0).expect("motor 3 stuck");
        assert_eq!(failures.motors(&[0.9; 4]), [0.9, 0.0, 0.6, 0.9]);
        inject(&mut failures, 101.0, 0.0, 0.0).expect("motors ok");
        assert_eq!(failures.motors(&[0.9; 4]), [0.9; 4]);
        for (unit, kind, instance) in [
            (0.0, 1.0, 0.0),   // gyro: HIL_SENSOR drives lockstep
            (4.0, 3.0, 0.0),   // GPS garbage
            (6.0, 2.0, 0.0),   // camera stuck
            (7.0, 4.0, 0.0),   // distance sensor wrong
            (101.0, 1.0, 5.0), // no fifth motor
            (105.0, 1.0, 0.0), // MAVLink signal
        ] {
            assert!(
                inject(&mut failures, unit, kind, instance).is_err(),
                "{unit} {kind} {instance}"
            );
        }
        let mut f = frame(1.0);
        inject(&mut failures, 7.0, 2.0, 0.0).expect("range stuck");
        failures.sensors(&mut f);
        let mut g = frame(2.0);
        failures.sensors(&mut g);
        assert_eq!(
            g.range.unwrap().range_m,
            Some(1.0),
            "the stuck range repeats"
        );
    }
}
