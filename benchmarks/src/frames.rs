//! Typical samples and frames: what one lockstep cycle carries, for the codec benchmarks, the ping-pong floor
//! (same datagram sizes as the loop) and the echo firmware.

use std::sync::Arc;

use nalgebra::{UnitQuaternion, Vector3};
use protocol::MavHeader;
use protocol::common::MavMessage;
use protocol::frame::{Frame, FrameEncoder, FrameParser};
use protocol::ids::{AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::mapping;
use protocol::stats::LinkStats;
use vehicle_model::environment::{STANDARD_GRAVITY_M_S2, WindConfig};
use vehicle_model::sensors::{BaroSample, ImuSample, MagSample};
use vehicle_model::{Airframe, Environment, MotorCommands, RigidBodyState, Vehicle};

/// A hovering vehicle's IMU sample at `time_s` (noise-like decimals so no field truncates).
pub fn imu(time_s: f64) -> ImuSample {
    ImuSample {
        time_s,
        accel_frd_m_s2: Vector3::new(0.0123, -0.0456, -9.8066),
        gyro_frd_rad_s: Vector3::new(0.00123, -0.00234, 0.000345),
    }
}

/// A magnetometer sample (Zürich-like field in gauss).
pub fn mag(time_s: f64) -> MagSample {
    MagSample {
        time_s,
        field_frd_gauss: Vector3::new(0.2153, 0.0142, 0.4213),
    }
}

/// A barometer sample 1.5 m above a 488 m home.
pub fn baro(time_s: f64) -> BaroSample {
    BaroSample {
        time_s,
        pressure_hpa: 955.34,
        pressure_alt_m: 489.5,
        temperature_degc: 11.8,
    }
}

/// HIL_SENSOR with IMU, magnetometer and barometer (the largest a cycle sends), primary sensor id 0.
pub fn hil_sensor(time_usec: u64) -> MavMessage {
    let t = mapping::time_s(time_usec);
    mapping::hil_sensor(time_usec, &imu(t), Some(&mag(t)), Some(&baro(t)), 0, false)
}

/// Near-hover motor commands.
pub const HOVER_COMMANDS: MotorCommands = [0.62, 0.63, 0.61, 0.64];

/// HIL_ACTUATOR_CONTROLS answering the HIL_SENSOR of `time_usec` (armed, lockstep).
pub fn actuator_controls(time_usec: u64, motors: &MotorCommands) -> MavMessage {
    mapping::hil_actuator_controls(time_usec, motors, true, true)
}

/// The simulator's header (system 1, component 51).
pub fn simulator_header(sequence: u8) -> MavHeader {
    MavHeader {
        system_id: u32::from(SIM_SYSTEM_ID),
        component_id: SIM_COMPONENT_ID,
        sequence,
    }
}

/// The firmware's header (system 1, component 1).
pub fn firmware_header(sequence: u8) -> MavHeader {
    MavHeader {
        system_id: u32::from(SIM_SYSTEM_ID),
        component_id: AUTOPILOT_COMPONENT_ID,
        sequence,
    }
}

/// Wire sizes of one cycle's request (HIL_SENSOR) and answer (HIL_ACTUATOR_CONTROLS), bytes.
pub fn cycle_sizes() -> (usize, usize) {
    let request = Frame::encode(simulator_header(0), &hil_sensor(4000))
        .raw
        .len();
    let answer = Frame::encode(
        firmware_header(0),
        &actuator_controls(4000, &HOVER_COMMANDS),
    )
    .raw
    .len();
    (request, answer)
}

/// HIL_SENSOR encoded as the server sends it and decoded as the firmware reads it, over and over: the
/// figure compared with pymavlink's `hil_sensor_encode().pack()` + `parse_char()`.
pub struct RoundTrip {
    encoder: FrameEncoder,
    parser: FrameParser,
    out: Vec<Frame>,
    imu: ImuSample,
    mag: MagSample,
    baro: BaroSample,
}

impl Default for RoundTrip {
    fn default() -> Self {
        Self::new()
    }
}

impl RoundTrip {
    /// Encoder, parser and samples ready.
    pub fn new() -> RoundTrip {
        RoundTrip {
            encoder: FrameEncoder::new(SIM_SYSTEM_ID, SIM_COMPONENT_ID),
            parser: FrameParser::new(Arc::new(LinkStats::new())),
            out: Vec::with_capacity(1),
            imu: imu(1.0),
            mag: mag(1.0),
            baro: baro(1.0),
        }
    }

    /// Samples → HIL_SENSOR → frame bytes → frame → HIL_SENSOR → samples, for `time_usec`.
    pub fn run(&mut self, time_usec: u64) -> ImuSample {
        let message = mapping::hil_sensor(
            time_usec,
            &self.imu,
            Some(&self.mag),
            Some(&self.baro),
            0,
            false,
        );
        let frame = self.encoder.encode(&message);
        self.parser.push(&frame.raw, &mut self.out);
        match self.out.pop().and_then(|f| f.message) {
            Some(MavMessage::HIL_SENSOR(data)) => mapping::read_hil_sensor(&data).0,
            _ => unreachable!("the parser returns the HIL_SENSOR frame just encoded"),
        }
    }
}

/// A vehicle in forward flight at 10 m, tilted and turning, in a gusty wind, and its near-hover commands:
/// every term of the model active (the physics figure's state).
pub fn flying_vehicle(airframe: Airframe) -> (Vehicle, MotorCommands) {
    let hover = airframe.hover_command(STANDARD_GRAVITY_M_S2);
    let hover_speed = airframe.hover_speed_rad_s(STANDARD_GRAVITY_M_S2);
    let mut vehicle = Vehicle::new(airframe, Environment::default(), 1);
    vehicle.set_wind(WindConfig {
        mean_ned_m_s: Vector3::new(2.0, -1.0, 0.0),
        gust_sigma_m_s: 0.5,
        ..WindConfig::CALM
    });
    vehicle.set_state(RigidBodyState {
        pos_ned_m: Vector3::new(0.0, 0.0, -10.0),
        vel_ned_m_s: Vector3::new(3.0, 0.5, -0.2),
        att_frd_to_ned: UnitQuaternion::from_euler_angles(0.05, -0.1, 0.3),
        rate_frd_rad_s: Vector3::new(0.1, -0.05, 0.2),
        rotor_speed_rad_s: [hover_speed; 4],
    });
    (
        vehicle,
        [hover + 0.01, hover - 0.01, hover + 0.005, hover - 0.005],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycle_frames_have_their_mavlink2_sizes() {
        // HIL_SENSOR: 65-byte payload less id 0 and the two zero high bytes of `fields_updated`, + 12;
        // HIL_ACTUATOR_CONTROLS: 81 + 12 (`mode` is never 0).
        assert_eq!(cycle_sizes(), (74, 93));
    }

    #[test]
    fn round_trip_returns_the_samples_it_encoded() {
        let imu = RoundTrip::new().run(1_000_000);
        assert_eq!(imu.time_s, 1.0);
        assert!((imu.accel_frd_m_s2.z + 9.8066).abs() < 1e-5);
    }
}
