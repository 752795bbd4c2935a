//! Messages the simulator sends as its own component (system 1, component 51), in standard messages any
//! MAVLink tool shows without plugins (HEARTBEAT and the HIL messages come from `protocol::mapping`):
//!
//! | message | rate | content |
//! |---|---|---|
//! | HEARTBEAT | 1 Hz wall | MAV_TYPE_GENERIC, MAV_AUTOPILOT_INVALID, mavlink_version 3 |
//! | HIL_STATE_QUATERNION | 50 Hz sim | ground truth |
//! | DEBUG_VECT `truth_pos` | 50 Hz sim | truth NED position, m |
//! | DEBUG_VECT `target_pos` | 50 Hz sim | mark NED position, m |
//! | SERVO_OUTPUT_RAW | 50 Hz sim | port 0, servo1..4 = 1000 + 1000·u of the motor commands received |
//! | NAMED_VALUE_FLOAT | 1 Hz wall | `sim_time` s, `rtf`, `fw_crc_err`, `fw_lost`, `clamped`, `jitter_us` |
//! | SYSTEM_TIME | 1 Hz wall | time_boot_ms = simulated ms |
//! | COMMAND_ACK, STATUSTEXT | on demand | sim-control answers, event reports |
//!
//! The four truth messages share one interval, 20 ms simulated unless a ground station sends the
//! simulator SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION (param2 µs simulated, 0 the default, −1 off).

use mavlink::dialects::common::{
    DEBUG_VECT_DATA, MavMessage, NAMED_VALUE_FLOAT_DATA, SERVO_OUTPUT_RAW_DATA, SYSTEM_TIME_DATA,
};
use nalgebra::Vector3;
use vehicle_model::MotorCommands;

/// A DEBUG_VECT named `name` (≤ 10 bytes) carrying a vector.
pub fn debug_vect(name: &str, time_usec: u64, v: &Vector3<f64>) -> MavMessage {
    MavMessage::DEBUG_VECT(DEBUG_VECT_DATA {
        time_usec,
        x: v.x as f32,
        y: v.y as f32,
        z: v.z as f32,
        name: name.into(),
    })
}

/// SERVO_OUTPUT_RAW on port 0: servo i = 1000 + 1000·u_i of the motor commands (µs PWM).
pub fn servo_output_raw(time_usec: u64, motors: &MotorCommands) -> MavMessage {
    let pwm = motors.map(|u| {
        let u = if u.is_finite() {
            u.clamp(0.0, 1.0)
        } else {
            0.0
        };
        1000 + (1000.0 * u).round() as u16
    });
    MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
        // The field is 32 bits of microseconds: it wraps after 71 minutes, as MAVLink defines it.
        time_usec: time_usec as u32,
        servo1_raw: pwm[0],
        servo2_raw: pwm[1],
        servo3_raw: pwm[2],
        servo4_raw: pwm[3],
        port: 0,
        ..SERVO_OUTPUT_RAW_DATA::default()
    })
}

/// A NAMED_VALUE_FLOAT (`name` ≤ 10 bytes).
pub fn named_value(time_boot_ms: u32, name: &str, value: f64) -> MavMessage {
    MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
        time_boot_ms,
        value: value as f32,
        name: name.into(),
    })
}

/// SYSTEM_TIME: wall time since the UNIX epoch and simulated milliseconds as the boot time.
pub fn system_time(time_unix_usec: u64, time_boot_ms: u32) -> MavMessage {
    MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
        time_unix_usec,
        time_boot_ms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn servo_outputs_are_pwm_of_the_commands() {
        let MavMessage::SERVO_OUTPUT_RAW(s) = servo_output_raw(5, &[0.0, 0.5, 1.0, f64::NAN])
        else {
            panic!()
        };
        assert_eq!(
            [s.servo1_raw, s.servo2_raw, s.servo3_raw, s.servo4_raw],
            [1000, 1500, 2000, 1000]
        );
    }
}
