//! Typical samples and frames: what one lockstep cycle carries, for the codec benchmarks, the ping-pong floor
//! (same datagram sizes as the loop) and the echo firmware.

use nalgebra::Vector3;
use protocol::common::MavMessage;
use protocol::frame::Frame;
use protocol::ids::{AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::mapping;
use protocol::MavHeader;
use vehicle_model::MotorCommands;
use vehicle_model::sensors::{BaroSample, ImuSample, MagSample};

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
    let request = Frame::encode(simulator_header(0), &hil_sensor(4000)).raw.len();
    let answer = Frame::encode(firmware_header(0), &actuator_controls(4000, &HOVER_COMMANDS))
        .raw
        .len();
    (request, answer)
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
}
