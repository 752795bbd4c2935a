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

use mavlink::dialects::common::{
    COMMAND_ACK_DATA, DEBUG_VECT_DATA, MavCmd, MavMessage, MavResult, MavSeverity,
    NAMED_VALUE_FLOAT_DATA, SERVO_OUTPUT_RAW_DATA, STATUSTEXT_DATA, SYSTEM_TIME_DATA,
};
use nalgebra::Vector3;
use vehicle_model::MotorCommands;

/// Bytes of text one STATUSTEXT carries.
const STATUSTEXT_LEN: usize = 50;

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

/// COMMAND_ACK for `command` to the sender.
pub fn command_ack(
    command: MavCmd,
    result: MavResult,
    target_system: u8,
    target_component: u8,
) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system,
        target_component,
    })
}

/// `text` as STATUSTEXT messages: one when it fits 50 bytes (id 0), else 50-byte chunks sharing `id`
/// (≠ 0) with `chunk_seq` 0, 1, …; the last chunk is shorter than 50 bytes (an empty terminator when the
/// text fills its chunks exactly), which is how receivers know the text is complete.
pub fn statustext(severity: MavSeverity, text: &str, id: u16) -> Vec<MavMessage> {
    let message = |bytes: &[u8], id: u16, chunk_seq: u8| {
        let mut data = [0u8; STATUSTEXT_LEN];
        data[..bytes.len()].copy_from_slice(bytes);
        MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity,
            text: data.into(),
            id,
            chunk_seq,
        })
    };
    let bytes = text.as_bytes();
    if bytes.len() <= STATUSTEXT_LEN {
        return vec![message(bytes, 0, 0)];
    }
    let id = id.max(1);
    let mut chunks: Vec<&[u8]> = bytes.chunks(STATUSTEXT_LEN).collect();
    if bytes.len().is_multiple_of(STATUSTEXT_LEN) {
        chunks.push(&[]);
    }
    chunks
        .into_iter()
        .enumerate()
        .map(|(seq, chunk)| message(chunk, id, seq.min(usize::from(u8::MAX)) as u8))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text_of(message: &MavMessage) -> (Vec<u8>, u16, u8) {
        match message {
            MavMessage::STATUSTEXT(d) => {
                let bytes: [u8; 50] = d.text.into();
                let len = bytes.iter().position(|&b| b == 0).unwrap_or(50);
                (bytes[..len].to_vec(), d.id, d.chunk_seq)
            }
            other => panic!("not a STATUSTEXT: {other:?}"),
        }
    }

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

    #[test]
    fn short_statustext_is_one_message() {
        let out = statustext(MavSeverity::MAV_SEVERITY_INFO, "hello", 7);
        assert_eq!(out.len(), 1);
        assert_eq!(text_of(&out[0]), (b"hello".to_vec(), 0, 0));
    }

    #[test]
    fn long_statustext_is_chunked_and_reassembles() {
        let text = format!("{}é{}", "a".repeat(49), "b".repeat(60));
        let out = statustext(MavSeverity::MAV_SEVERITY_WARNING, &text, 3);
        let parts: Vec<_> = out.iter().map(text_of).collect();
        assert_eq!(parts.len(), 3);
        assert!(parts.iter().all(|(_, id, _)| *id == 3));
        assert_eq!(parts.iter().map(|p| p.2).collect::<Vec<_>>(), [0, 1, 2]);
        assert!(parts[..2].iter().all(|p| p.0.len() == 50));
        let joined: Vec<u8> = parts.iter().flat_map(|p| p.0.clone()).collect();
        assert_eq!(String::from_utf8(joined).expect("utf-8"), text);

        let exact = "x".repeat(100);
        let out = statustext(MavSeverity::MAV_SEVERITY_WARNING, &exact, 4);
        assert_eq!(
            out.len(),
            3,
            "an empty chunk terminates a text that fills its chunks"
        );
        assert!(text_of(&out[2]).0.is_empty());
    }
}
