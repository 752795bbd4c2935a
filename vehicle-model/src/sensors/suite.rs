//! All sensors together: sampled once per IMU period, each slower sensor on its own schedule.

use super::SensorFrame;
use super::baro::Baro;
use super::camera::Camera;
use super::config::SensorConfig;
use super::gps::Gps;
use super::imu::Imu;
use super::mag::Mag;
use super::noise::Schedule;
use super::rangefinder::Rangefinder;
use crate::environment::Environment;
use crate::state::Truth;
use crate::target::GroundTarget;

/// The vehicle's sensor suite. Call [`SensorSuite::sample`] once per IMU period with the truth at that
/// time: the IMU samples every call, the others when due on `truth.time_s` at their own rates (at most once
/// per call; a rate that does not divide the IMU rate is kept on average). Camera frames are delivered
/// `latency_s` after capture. Sampling does not allocate.
#[derive(Debug, Clone)]
pub struct SensorSuite {
    config: SensorConfig,
    imu_rate_hz: f64,
    seed: u64,
    tolerance_s: f64,
    imu: Imu,
    mag: (Mag, Schedule),
    baro: (Baro, Schedule),
    rangefinder: (Rangefinder, Schedule),
    camera: (Camera, Schedule),
    gps: Option<(Gps, Schedule)>,
}

impl SensorSuite {
    /// A suite sampled at `imu_rate_hz` (PX4 expects 250 Hz), its noise streams derived from `seed`.
    ///
    /// # Panics
    /// If `imu_rate_hz` is not a positive finite number. `config` should have passed
    /// [`SensorConfig::validate`].
    pub fn new(config: &SensorConfig, imu_rate_hz: f64, seed: u64) -> SensorSuite {
        assert!(
            imu_rate_hz.is_finite() && imu_rate_hz > 0.0,
            "IMU rate must be positive, got {imu_rate_hz} Hz"
        );
        let tick_s = 1.0 / imu_rate_hz;
        let schedule = |rate_hz| Schedule::new(rate_hz, tick_s);
        SensorSuite {
            config: config.clone(),
            imu_rate_hz,
            seed,
            tolerance_s: 0.25 * tick_s,
            imu: Imu::new(&config.imu, imu_rate_hz, seed),
            mag: (Mag::new(&config.mag, seed), schedule(config.mag.rate_hz)),
            baro: (Baro::new(&config.baro, seed), schedule(config.baro.rate_hz)),
            rangefinder: (
                Rangefinder::new(&config.rangefinder, seed),
                schedule(config.rangefinder.rate_hz),
            ),
            camera: (
                Camera::new(&config.camera, seed, tick_s),
                schedule(config.camera.rate_hz),
            ),
            gps: config
                .gps
                .enabled
                .then(|| (Gps::new(&config.gps, seed), schedule(config.gps.rate_hz))),
        }
    }

    /// Samples every sensor that is due at `truth.time_s`. The camera looks for the mark on `target` at
    /// the capture time; a camera sample appears in the frame once its delivery time has come.
    pub fn sample(
        &mut self,
        truth: &Truth,
        environment: &Environment,
        target: &GroundTarget,
    ) -> SensorFrame {
        let time_s = truth.time_s;
        let imu = self.imu.sample(truth, environment.gravity_m_s2);
        let mag = self
            .mag
            .1
            .due(time_s)
            .then(|| self.mag.0.sample(truth, environment));
        let baro = self
            .baro
            .1
            .due(time_s)
            .then(|| self.baro.0.sample(truth, environment));
        let range = self
            .rangefinder
            .1
            .due(time_s)
            .then(|| self.rangefinder.0.sample(truth));
        if self.camera.1.due(time_s) {
            self.camera.0.capture(truth, target.position_ned_m(time_s));
        }
        let camera = self.camera.0.deliver(time_s, self.tolerance_s);
        let gps = self.gps.as_mut().and_then(|(gps, schedule)| {
            schedule.due(time_s).then(|| gps.sample(truth, environment))
        });
        SensorFrame {
            imu,
            mag,
            baro,
            range,
            camera,
            gps,
        }
    }

    /// Back to the state [`SensorSuite::new`] made: same streams from the start, same turn-on biases,
    /// schedules restarted at the next call, camera frames in flight dropped.
    pub fn reset(&mut self) {
        *self = SensorSuite::new(&self.config, self.imu_rate_hz, self.seed);
    }

    /// The configuration this suite was built from.
    pub fn config(&self) -> &SensorConfig {
        &self.config
    }

    /// The rate [`SensorSuite::sample`] is meant to be called at, Hz.
    pub fn imu_rate_hz(&self) -> f64 {
        self.imu_rate_hz
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{UnitQuaternion, Vector3};

    use super::*;
    use crate::environment::{isa_pressure_pa, isa_temperature_k};
    use crate::sensors::config::MagConfig;
    use crate::sensors::testing::{attitude_deg, truth_at};
    use crate::target::TargetPath;

    const IMU_RATE_HZ: f64 = 250.0;

    /// Every noise and bias term off (written as an airframe's `[sensors]` table would be).
    fn exact_config() -> SensorConfig {
        toml::from_str(
            "[imu]
            gyro_noise_density_rad_s_sqrt_hz = 0.0
            gyro_bias_random_walk_rad_s2_sqrt_hz = 0.0
            gyro_turn_on_bias_sigma_rad_s = 0.0
            accel_noise_density_m_s2_sqrt_hz = 0.0
            accel_bias_random_walk_m_s3_sqrt_hz = 0.0
            accel_turn_on_bias_sigma_m_s2 = 0.0
            [mag]
            noise_sigma_gauss = 0.0
            [baro]
            noise_sigma_pa = 0.0
            [rangefinder]
            noise_sigma_m = 0.0
            [gps]
            horizontal_noise_sigma_m = 0.0
            vertical_noise_sigma_m = 0.0
            velocity_noise_sigma_m_s = 0.0",
        )
        .unwrap()
    }

    fn tick_time(k: u32) -> f64 {
        f64::from(k) / IMU_RATE_HZ
    }

    fn parked() -> GroundTarget {
        GroundTarget::new(TargetPath::default())
    }

    fn sigma(values: &[f64]) -> f64 {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    }

    fn assert_sigma(values: &[f64], expected: f64, what: &str) {
        let measured = sigma(values);
        assert!(
            (measured / expected - 1.0).abs() < 0.10,
            "{what}: measured σ {measured}, configured {expected}"
        );
    }

    #[test]
    fn rest_readings_on_the_ground_at_home() {
        let environment = Environment::default();
        let mut suite = SensorSuite::new(&exact_config(), IMU_RATE_HZ, 1);
        let truth = truth_at(0.0, Vector3::zeros(), UnitQuaternion::identity());
        let frame = suite.sample(&truth, &environment, &parked());
        let g = environment.gravity_m_s2;
        assert!((frame.imu.accel_frd_m_s2 - Vector3::new(0.0, 0.0, -g)).norm() < 1e-12);
        assert_eq!(frame.imu.gyro_frd_rad_s, Vector3::zeros());
        let mag = frame.mag.unwrap();
        assert!((mag.field_frd_gauss - environment.mag_field_ned_gauss).norm() < 1e-12);
        let baro = frame.baro.unwrap();
        let home_alt_m = environment.home.alt_msl_m;
        assert!((baro.pressure_hpa - isa_pressure_pa(home_alt_m) / 100.0).abs() < 1e-9);
        assert!((baro.pressure_alt_m - home_alt_m).abs() < 1e-6);
        assert!((baro.temperature_degc - (isa_temperature_k(home_alt_m) - 273.15)).abs() < 1e-9);
        // Landed: the rangefinder is below its minimum range, the camera has nothing yet.
        assert_eq!(frame.range.unwrap().range_m, None);
        let fix = frame.gps.expect("a GPS fix with the first IMU sample");
        let home = environment.home;
        assert_eq!(
            (fix.lat_deg, fix.lon_deg, fix.alt_msl_m),
            (home.lat_deg, home.lon_deg, home.alt_msl_m)
        );

        // Yawed 90° (facing east): north lies on body −y.
        let truth = truth_at(tick_time(1), Vector3::zeros(), attitude_deg(0.0, 0.0, 90.0));
        let frame = suite.sample(&truth, &environment, &parked());
        assert!((frame.imu.accel_frd_m_s2 - Vector3::new(0.0, 0.0, -g)).norm() < 1e-12);
        let expected = Vector3::new(
            environment.mag_field_ned_gauss.y,
            -environment.mag_field_ned_gauss.x,
            environment.mag_field_ned_gauss.z,
        );
        let mut frame = frame;
        for k in 2..10 {
            if frame.mag.is_some() {
                break;
            }
            let truth = truth_at(tick_time(k), Vector3::zeros(), attitude_deg(0.0, 0.0, 90.0));
            frame = suite.sample(&truth, &environment, &parked());
        }
        assert!((frame.mag.unwrap().field_frd_gauss - expected).norm() < 1e-12);
    }

    #[test]
    fn default_rest_readings_are_near_the_truth() {
        // With the default noise and biases the mean stays within a few turn-on-bias σ of the truth.
        let environment = Environment::default();
        let mut suite = SensorSuite::new(&SensorConfig::default(), IMU_RATE_HZ, 9);
        let mut accel_sum = Vector3::zeros();
        for k in 0..2500 {
            let truth = truth_at(tick_time(k), Vector3::zeros(), UnitQuaternion::identity());
            accel_sum += suite
                .sample(&truth, &environment, &parked())
                .imu
                .accel_frd_m_s2;
        }
        let mean = accel_sum / 2500.0;
        let g = environment.gravity_m_s2;
        assert!((mean - Vector3::new(0.0, 0.0, -g)).norm() < 0.5, "{mean}");
    }

    #[test]
    fn measured_noise_matches_the_configured_density() {
        let environment = Environment::default();
        let mut config = exact_config();
        let defaults = SensorConfig::default();
        config.imu.gyro_noise_density_rad_s_sqrt_hz = defaults.imu.gyro_noise_density_rad_s_sqrt_hz;
        config.imu.accel_noise_density_m_s2_sqrt_hz = defaults.imu.accel_noise_density_m_s2_sqrt_hz;
        config.mag = MagConfig::default();
        config.baro = defaults.baro.clone();
        let mut suite = SensorSuite::new(&config, IMU_RATE_HZ, 2);
        let truth_at_tick = |k| {
            truth_at(
                tick_time(k),
                Vector3::new(0.0, 0.0, -1.0),
                attitude_deg(3.0, -2.0, 45.0),
            )
        };
        let ticks = 25_000;
        let mut accel = [const { Vec::new() }; 3];
        let mut gyro = [const { Vec::new() }; 3];
        let mut mag = [const { Vec::new() }; 3];
        let mut baro = Vec::new();
        for k in 0..ticks {
            let frame = suite.sample(&truth_at_tick(k), &environment, &parked());
            for axis in 0..3 {
                accel[axis].push(frame.imu.accel_frd_m_s2[axis]);
                gyro[axis].push(frame.imu.gyro_frd_rad_s[axis]);
                if let Some(sample) = frame.mag {
                    mag[axis].push(sample.field_frd_gauss[axis]);
                }
            }
            if let Some(sample) = frame.baro {
                baro.push(sample.pressure_hpa * 100.0);
            }
        }
        let root_rate = IMU_RATE_HZ.sqrt();
        for axis in 0..3 {
            assert_sigma(
                &accel[axis],
                config.imu.accel_noise_density_m_s2_sqrt_hz * root_rate,
                "accel",
            );
            assert_sigma(
                &gyro[axis],
                config.imu.gyro_noise_density_rad_s_sqrt_hz * root_rate,
                "gyro",
            );
            assert_sigma(&mag[axis], config.mag.noise_sigma_gauss, "mag");
        }
        assert_eq!(mag[0].len(), 10_000);
        assert_eq!(baro.len(), 5_000);
        assert_sigma(&baro, config.baro.noise_sigma_pa, "baro");
    }

    #[test]
    fn bias_random_walk_grows_with_the_square_root_of_time() {
        // Many independent suites, noise off, walk on: after T the bias spread is rw·√T.
        let environment = Environment::default();
        let mut config = exact_config();
        config.imu.accel_bias_random_walk_m_s3_sqrt_hz = 0.01;
        let ticks = 250;
        let finals: Vec<f64> = (0..400u64)
            .map(|seed| {
                let mut suite = SensorSuite::new(&config, IMU_RATE_HZ, seed);
                let mut last = 0.0;
                for k in 0..=ticks {
                    let truth =
                        truth_at(tick_time(k), Vector3::zeros(), UnitQuaternion::identity());
                    last = suite
                        .sample(&truth, &environment, &parked())
                        .imu
                        .accel_frd_m_s2
                        .x;
                }
                last
            })
            .collect();
        let expected = 0.01 * (f64::from(ticks) / IMU_RATE_HZ).sqrt();
        let measured = sigma(&finals);
        assert!(
            (measured / expected - 1.0).abs() < 0.15,
            "{measured} vs {expected}"
        );
    }

    #[test]
    fn vibration_follows_the_rotor_speed() {
        let environment = Environment::default();
        let mut config = exact_config();
        config.imu.vibration_amplitude_frd_m_s2 = [0.3, 0.2, 0.5];
        let reference = config.imu.vibration_reference_speed_rad_s;
        let at_speed = |k, speed| {
            let mut truth = truth_at(
                tick_time(k),
                Vector3::new(0.0, 0.0, -1.0),
                UnitQuaternion::identity(),
            );
            truth.state.rotor_speed_rad_s = [speed; 4];
            truth
        };
        let g = Vector3::new(0.0, 0.0, -environment.gravity_m_s2);
        // At the reference speed: amplitude as configured, phase advancing ω/rate per tick.
        let mut suite = SensorSuite::new(&config, IMU_RATE_HZ, 4);
        for k in 0..500 {
            let vibration = suite
                .sample(&at_speed(k, reference), &environment, &parked())
                .imu
                .accel_frd_m_s2
                - g;
            let phase = (f64::from(k) * reference / IMU_RATE_HZ) % std::f64::consts::TAU;
            let expected = Vector3::new(0.3 * phase.sin(), 0.2 * phase.cos(), 0.5 * phase.sin());
            assert!(
                (vibration - expected).norm() < 1e-9,
                "tick {k}: {vibration} vs {expected}"
            );
        }
        // Half the speed: a quarter of the amplitude. Rotors at rest: none.
        let mut suite = SensorSuite::new(&config, IMU_RATE_HZ, 4);
        let peak = (0..500)
            .map(|k| {
                (suite
                    .sample(&at_speed(k, 0.5 * reference), &environment, &parked())
                    .imu
                    .accel_frd_m_s2
                    - g)
                    .y
                    .abs()
            })
            .fold(0.0, f64::max);
        assert!((peak - 0.25 * 0.2).abs() < 1e-9, "{peak}");
        let mut suite = SensorSuite::new(&config, IMU_RATE_HZ, 4);
        let rest = suite
            .sample(&at_speed(0, 0.0), &environment, &parked())
            .imu
            .accel_frd_m_s2;
        assert_eq!(rest, g);

        // A fixed frequency (the paper's 60 Hz) regardless of the rotor speed.
        config.imu.vibration_frequency_hz = Some(60.0);
        let mut suite = SensorSuite::new(&config, IMU_RATE_HZ, 4);
        for k in 0..100 {
            let vibration = suite
                .sample(&at_speed(k, reference), &environment, &parked())
                .imu
                .accel_frd_m_s2
                - g;
            let phase = std::f64::consts::TAU * 60.0 * f64::from(k) / IMU_RATE_HZ;
            assert!((vibration.x - 0.3 * phase.sin()).abs() < 1e-9);
        }
    }

    #[test]
    fn each_sensor_keeps_its_rate() {
        let environment = Environment::default();
        let config = SensorConfig::default();
        let mut suite = SensorSuite::new(&config, IMU_RATE_HZ, 3);
        let mut counts = [0usize; 5];
        for k in 0..2500 {
            let truth = truth_at(
                tick_time(k),
                Vector3::new(0.0, 0.0, -1.0),
                UnitQuaternion::identity(),
            );
            let frame = suite.sample(&truth, &environment, &parked());
            let seen = [
                frame.mag.is_some(),
                frame.baro.is_some(),
                frame.range.is_some(),
                frame.camera.is_some(),
                frame.gps.is_some(),
            ];
            for (count, seen) in counts.iter_mut().zip(seen) {
                *count += usize::from(seen);
            }
        }
        // 10 s: 100 Hz, 50 Hz, 10 Hz, 25 Hz (the first frame arrives after the 40 ms latency), 10 Hz.
        assert_eq!(counts, [1000, 500, 100, 249, 100]);
    }

    #[test]
    fn camera_delivers_exactly_latency_later_what_it_saw_at_capture() {
        let environment = Environment::default();
        let config = exact_config();
        let latency_s = config.camera.latency_s;
        let mut suite = SensorSuite::new(&config, IMU_RATE_HZ, 6);
        // The target drives north at 1 m/s under a hovering vehicle.
        let mut target = GroundTarget::new(TargetPath::Line {
            start_ned_m: [-0.3, 0.0, 0.0],
            heading_deg: 0.0,
            speed_m_s: 1.0,
        });
        target.start(0.0);
        let height_m = 1.5;
        let mut delivered = Vec::new();
        for k in 0..100 {
            let time_s = tick_time(k);
            let truth = truth_at(
                time_s,
                Vector3::new(0.0, 0.0, -height_m),
                UnitQuaternion::identity(),
            );
            if let Some(sample) = suite.sample(&truth, &environment, &target).camera {
                delivered.push((time_s, sample));
            }
        }
        assert_eq!(delivered.len(), 9);
        for (k, (time_s, sample)) in delivered.iter().enumerate() {
            assert!((sample.capture_time_s - k as f64 / 25.0).abs() < 1e-12);
            assert!((time_s - sample.capture_time_s - latency_s).abs() < 1e-12);
            assert!((sample.delivery_time_s - time_s).abs() < 1e-12);
            let seen = sample.mark.unwrap().rel_pos_ned_m;
            let at_capture = target.position_ned_m(sample.capture_time_s).x;
            let bound = 0.5 * height_m / 277.0;
            assert!(
                (seen.x - at_capture).abs() <= bound,
                "{k}: {} vs {at_capture}",
                seen.x
            );
        }
    }

    fn run(config: &SensorConfig, seed: u64, ticks: u32) -> Vec<SensorFrame> {
        let environment = Environment::default();
        let mut suite = SensorSuite::new(config, IMU_RATE_HZ, seed);
        let mut target = GroundTarget::new(TargetPath::Circle {
            centre_ned_m: [0.0; 3],
            radius_m: 0.3,
            speed_m_s: 0.5,
        });
        target.start(0.0);
        (0..ticks)
            .map(|k| {
                let t = tick_time(k);
                let mut truth = truth_at(
                    t,
                    Vector3::new(0.1 * t, 0.0, -1.0 - 0.1 * t),
                    attitude_deg(5.0 * t.sin(), 3.0, 20.0 * t),
                );
                truth.state.rate_frd_rad_s = Vector3::new(0.1, -0.2, 0.3) * t.cos();
                truth.state.rotor_speed_rad_s = [400.0, 410.0, 390.0, 405.0];
                suite.sample(&truth, &environment, &target)
            })
            .collect()
    }

    #[test]
    fn same_seed_same_streams_different_seed_different() {
        let mut config = SensorConfig::default();
        config.camera.centroid_noise_px = 0.5;
        let first = run(&config, 42, 1000);
        assert_eq!(first, run(&config, 42, 1000));
        let other = run(&config, 43, 1000);
        assert_ne!(first, other);
        let differs = |pick: &dyn Fn(&SensorFrame) -> Option<f64>| {
            first.iter().zip(&other).any(|(a, b)| pick(a) != pick(b))
        };
        assert!(differs(&|f| Some(f.imu.accel_frd_m_s2.x)));
        assert!(differs(&|f| f.mag.map(|m| m.field_frd_gauss.x)));
        assert!(differs(&|f| f.baro.map(|b| b.pressure_hpa)));
        assert!(differs(&|f| f.range.and_then(|r| r.range_m)));
        assert!(differs(&|f| f
            .camera
            .and_then(|c| c.mark)
            .map(|m| m.pixel.0 + 1000.0 * m.pixel.1)));
        assert!(differs(&|f| f.gps.map(|g| g.lat_deg)));
    }

    #[test]
    fn streams_do_not_depend_on_other_sensors() {
        let mut without_gps = SensorConfig::default();
        without_gps.gps.enabled = false;
        let mut noisier_mag = SensorConfig::default();
        noisier_mag.mag.noise_sigma_gauss = 0.05;
        let base = run(&SensorConfig::default(), 7, 500);
        for other in [run(&without_gps, 7, 500), run(&noisier_mag, 7, 500)] {
            for (a, b) in base.iter().zip(&other) {
                assert_eq!(a.imu, b.imu);
                assert_eq!(a.baro, b.baro);
                assert_eq!(a.range, b.range);
                assert_eq!(a.camera, b.camera);
            }
        }
    }

    #[test]
    fn reset_replays_the_same_streams() {
        let environment = Environment::default();
        let mut suite = SensorSuite::new(&SensorConfig::default(), IMU_RATE_HZ, 11);
        let frames = |suite: &mut SensorSuite| -> Vec<SensorFrame> {
            (0..200)
                .map(|k| {
                    let truth = truth_at(
                        tick_time(k),
                        Vector3::new(0.0, 0.0, -1.0),
                        UnitQuaternion::identity(),
                    );
                    suite.sample(&truth, &environment, &parked())
                })
                .collect()
        };
        let before = frames(&mut suite);
        suite.reset();
        assert_eq!(before, frames(&mut suite));
    }

    #[test]
    fn gps_reports_home_plus_the_offset() {
        let environment = Environment::default();
        let mut suite = SensorSuite::new(&exact_config(), IMU_RATE_HZ, 1);
        let mut truth = truth_at(
            0.0,
            Vector3::new(111.0, -50.0, -20.0),
            UnitQuaternion::identity(),
        );
        truth.state.vel_ned_m_s = Vector3::new(1.0, 2.0, -0.5);
        let fix = suite.sample(&truth, &environment, &parked()).gps.unwrap();
        let home = environment.home;
        // 111 m north ≈ 0.000997° of latitude; 50 m west at 47.4° N ≈ 0.0006635° of longitude.
        assert!(
            (fix.lat_deg - home.lat_deg - (111.0 / 6_378_137.0_f64).to_degrees()).abs() < 1e-12
        );
        assert!((fix.lat_deg - home.lat_deg - 0.000_997).abs() < 1e-6);
        let east_deg = fix.lon_deg - home.lon_deg;
        assert!((east_deg + 0.000_663_5).abs() < 1e-6, "{east_deg}");
        assert!((fix.alt_msl_m - (home.alt_msl_m + 20.0)).abs() < 1e-9);
        assert_eq!(fix.vel_ned_m_s, truth.state.vel_ned_m_s);
        assert_eq!(fix.satellites, 10);
    }

    #[test]
    fn the_gps_error_wanders_with_its_deviation_and_correlation_time() {
        let environment = Environment::default();
        let config = SensorConfig::default();
        let (sigma_m, tau_s) = (
            config.gps.horizontal_noise_sigma_m,
            config.gps.error_time_constant_s,
        );
        let mut suite = SensorSuite::new(&config, IMU_RATE_HZ, 5);
        let mut errors = Vec::new();
        // 40 correlation times of fixes at 10 Hz, the vehicle parked at the origin.
        for k in 0..(40.0 * tau_s * IMU_RATE_HZ) as u32 {
            let truth = truth_at(tick_time(k), Vector3::zeros(), UnitQuaternion::identity());
            if let Some(fix) = suite.sample(&truth, &environment, &parked()).gps {
                let north_m = (fix.lat_deg - environment.home.lat_deg).to_radians() * 6_378_137.0;
                errors.push(north_m);
            }
        }
        let n = errors.len() as f64;
        let deviation = (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
        assert!(
            (deviation - sigma_m).abs() < 0.35 * sigma_m,
            "σ {deviation:.3} m"
        );
        // Correlated: one fix to the next moves by about σ·√(2·dt/τ), far less than σ.
        let steps = errors
            .windows(2)
            .map(|w| (w[1] - w[0]).powi(2))
            .sum::<f64>()
            / (n - 1.0);
        let expected_step = sigma_m * (2.0 * 0.1 / tau_s).sqrt();
        assert!(
            (steps.sqrt() - expected_step).abs() < 0.2 * expected_step,
            "step {:.4} m, expected {expected_step:.4} m",
            steps.sqrt()
        );
    }
}
