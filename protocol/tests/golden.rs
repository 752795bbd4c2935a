//! Golden frames from an independent encoder (pymavlink, `fixtures/golden/generate.py`): our encoder must
//! reproduce them byte for byte, and our parser must read every field back.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{UnitQuaternion, Vector3};
use protocol::common::MavMessage;
use protocol::mapping::{self, HeartbeatKind, OpticalFlow};
use protocol::sim_control::SimCommand;
use protocol::{Frame, FrameParser, LinkStats, MavHeader};
use serde_json::Value;
use vehicle_model::sensors::{
    BaroSample, GpsSample, ImuSample, MagSample, MarkObservation, RangeSample,
};
use vehicle_model::{Environment, RigidBodyState, Truth};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn golden_path() -> PathBuf {
    repo_root().join("fixtures/golden/frames.json")
}

fn header(system_id: u32, component_id: u8, sequence: u8) -> MavHeader {
    MavHeader {
        system_id,
        component_id,
        sequence,
    }
}

fn mark() -> MarkObservation {
    MarkObservation {
        angle_x_rad: 0.05,
        angle_y_rad: -0.1,
        size_rad: 0.13,
        distance_m: 1.5,
        rel_pos_ned_m: Vector3::new(0.3, -0.2, 1.45),
        pixel: (320.0, 240.0),
    }
}

/// The same quantities generate.py starts from, in model units, through our mapping.
fn expected(name: &str) -> (MavHeader, MavMessage) {
    let sim = |seq| header(1, 51, seq);
    match name {
        "HEARTBEAT" => (sim(0), mapping::heartbeat(HeartbeatKind::Simulator)),
        "HIL_SENSOR" => {
            let imu = ImuSample {
                time_s: 1.234567,
                accel_frd_m_s2: Vector3::new(0.125, -0.25, -9.80665),
                gyro_frd_rad_s: Vector3::new(0.01, -0.02, 0.03),
            };
            let mag = MagSample {
                time_s: 1.234567,
                field_frd_gauss: Vector3::new(0.2156, 0.0113, 0.4294),
            };
            let baro = BaroSample {
                time_s: 1.234567,
                pressure_hpa: 955.4321,
                pressure_alt_m: 488.25,
                temperature_degc: 11.8,
            };
            (
                sim(1),
                mapping::hil_sensor(1_234_567, &imu, Some(&mag), Some(&baro), 1, false),
            )
        }
        "HIL_SENSOR_TRUNCATED" => {
            let imu = ImuSample {
                time_s: 0.004,
                accel_frd_m_s2: Vector3::new(0.0, 0.0, -9.80665),
                gyro_frd_rad_s: Vector3::zeros(),
            };
            (
                sim(2),
                mapping::hil_sensor(4000, &imu, None, None, 0, false),
            )
        }
        "HIL_GPS" => {
            let gps = GpsSample {
                time_s: 2.0,
                lat_deg: 47.397742,
                lon_deg: 8.545594,
                alt_msl_m: 489.5,
                vel_ned_m_s: Vector3::new(1.5, -2.0, 0.25),
                eph_m: 0.3,
                epv_m: 0.5,
                satellites: 10,
            };
            (sim(3), mapping::hil_gps(2_000_000, &gps))
        }
        "DISTANCE_SENSOR" => {
            let range = RangeSample {
                time_s: 1.5,
                range_m: Some(1.234),
                min_range_m: 0.02,
                max_range_m: 4.0,
                noise_sigma_m: 0.01,
            };
            (sim(4), mapping::distance_sensor(1500, &range))
        }
        "LANDING_TARGET" => (sim(5), mapping::landing_target(3_000_000, &mark())),
        "VISION_POSITION_ESTIMATE" => (
            sim(6),
            mapping::vision_position_estimate(3_000_000, &mark()),
        ),
        "HIL_OPTICAL_FLOW" => {
            let flow = OpticalFlow {
                integration_time_us: 40_000,
                integrated_xy_rad: (0.01, -0.02),
                integrated_gyro_frd_rad: Vector3::new(0.001, 0.002, -0.003),
                time_delta_distance_us: 1000,
                distance_m: Some(1.2),
                temperature_degc: 25.5,
                sensor_id: 0,
                quality: 200,
            };
            (sim(7), mapping::hil_optical_flow(3_500_000, &flow))
        }
        "HIL_STATE_QUATERNION" => {
            let truth = Truth {
                time_s: 5.0,
                state: RigidBodyState {
                    pos_ned_m: Vector3::new(10.0, -5.0, -2.0),
                    vel_ned_m_s: Vector3::new(1.0, -0.5, 0.2),
                    att_frd_to_ned: UnitQuaternion::from_axis_angle(
                        &Vector3::z_axis(),
                        std::f64::consts::FRAC_PI_2,
                    ),
                    rate_frd_rad_s: Vector3::new(0.1, -0.2, 0.3),
                    rotor_speed_rad_s: [0.0; 4],
                },
                accel_ned_m_s2: Vector3::new(1.0, 0.0, 0.0),
                ang_accel_frd_rad_s2: Vector3::zeros(),
                wind_ned_m_s: Vector3::new(0.5, 0.0, 0.0),
                on_ground: false,
            };
            (
                sim(8),
                mapping::hil_state_quaternion(5_000_000, &truth, &Environment::default()),
            )
        }
        "HIL_ACTUATOR_CONTROLS" => (
            header(1, 1, 9),
            mapping::hil_actuator_controls(1_234_567, &[0.5, 0.25, 0.75, 0.125], true, true),
        ),
        "COMMAND_LONG_HOLD_ATTITUDE" => (
            header(255, 190, 10),
            SimCommand::HoldAttitude {
                roll_offset_deg: 10.0,
                pitch_offset_deg: -5.0,
                yaw_offset_deg: 0.0,
                duration_s: 2.5,
            }
            .to_command_long(1, 51),
        ),
        "COMMAND_LONG_TARGET" => (
            header(255, 190, 11),
            SimCommand::Target {
                running: true,
                path: None,
                speed_m_s: Some(1.5),
            }
            .to_command_long(1, 51),
        ),
        other => panic!("golden frame {other} has no expectation here"),
    }
}

/// The typed bit masks (serde shows them as flag names, pymavlink as numbers).
fn bits(message: &MavMessage, field: &str) -> u64 {
    match (message, field) {
        (MavMessage::HEARTBEAT(d), "base_mode") => d.base_mode.bits().into(),
        (MavMessage::HIL_SENSOR(d), "fields_updated") => d.fields_updated.bits().into(),
        (MavMessage::HIL_ACTUATOR_CONTROLS(d), "mode") => d.mode.bits().into(),
        (MavMessage::HIL_ACTUATOR_CONTROLS(d), "flags") => d.flags.bits(),
        (MavMessage::LANDING_TARGET(d), "position_valid") => d.position_valid.bits().into(),
        _ => panic!("no bit mask {field} in {message:?}"),
    }
}

/// One decoded field against pymavlink's reading of it.
fn same_value(ours: &Value, theirs: &Value) -> bool {
    match (ours, theirs) {
        (Value::Null, Value::Null) => true,
        (Value::Number(a), Value::Number(b)) => match (a.as_i64(), b.as_i64()) {
            (Some(a), Some(b)) => a == b,
            // Floats are f32 on the wire: compare at that precision (serde prints f32 shortest).
            _ => a.as_f64().map(|a| a as f32) == b.as_f64().map(|b| b as f32),
        },
        (Value::Object(enum_value), Value::String(name)) => {
            enum_value.get("type") == Some(&Value::String(name.clone()))
        }
        (Value::Array(a), Value::Array(b)) => {
            a.len() == b.len() && a.iter().zip(b).all(|(a, b)| same_value(a, b))
        }
        _ => false,
    }
}

fn golden() -> Value {
    let text = std::fs::read_to_string(golden_path()).expect("fixtures/golden/frames.json");
    serde_json::from_str(&text).expect("frames.json is JSON")
}

fn hex(text: &str) -> Vec<u8> {
    (0..text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&text[i..i + 2], 16).unwrap())
        .collect()
}

#[test]
fn golden_frames_round_trip_byte_exact_and_field_for_field() {
    let document = golden();
    let frames = document["frames"].as_array().unwrap();
    assert!(frames.len() >= 12, "expected the full golden set");
    for golden in frames {
        let name = golden["name"].as_str().unwrap();
        let bytes = hex(golden["hex"].as_str().unwrap());
        let (header, message) = expected(name);

        // Encode: byte for byte what pymavlink wrote, truncation included.
        let encoded = Frame::encode(header, &message);
        assert_eq!(
            *encoded.raw, *bytes,
            "{name}: our encoding differs from pymavlink's"
        );

        // Decode: one frame, nothing counted as a fault, the fields pymavlink read.
        let stats = Arc::new(LinkStats::new());
        let mut parser = FrameParser::new(stats.clone());
        let mut out = Vec::new();
        parser.push(&bytes, &mut out);
        assert_eq!(out.len(), 1, "{name}");
        let frame = &out[0];
        assert_eq!(frame.header, header, "{name}");
        assert_eq!(
            u64::from(frame.msg_id),
            golden["msg_id"].as_u64().unwrap(),
            "{name}"
        );
        assert_eq!(*frame.raw, *bytes, "{name}");
        let snapshot = stats.snapshot();
        assert_eq!(
            (
                snapshot.frames_in,
                snapshot.crc_errors,
                snapshot.bytes_skipped,
                snapshot.decode_errors
            ),
            (1, 0, 0, 0),
            "{name}"
        );
        let decoded = frame.message.as_ref().expect("known message decodes");
        let ours = serde_json::to_value(decoded).unwrap();
        assert_eq!(
            ours,
            serde_json::to_value(&message).unwrap(),
            "{name}: decoded ≠ encoded"
        );
        for (field, theirs) in golden["fields"].as_object().unwrap() {
            if let Some(bits_value) = theirs.get("bits") {
                assert_eq!(
                    bits(decoded, field),
                    bits_value.as_u64().unwrap(),
                    "{name}.{field}"
                );
                continue;
            }
            let rust_field = if field == "type" {
                "mavtype"
            } else {
                field.as_str()
            };
            let value = ours
                .get(rust_field)
                .unwrap_or_else(|| panic!("{name}: no field {rust_field}"));
            assert!(
                same_value(value, theirs),
                "{name}.{field}: ours {value}, pymavlink {theirs}"
            );
        }
    }
}

#[test]
fn truncated_golden_frame_is_shorter_and_zero_filled_on_receive() {
    let document = golden();
    let golden = document["frames"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["name"] == "HIL_SENSOR_TRUNCATED")
        .unwrap();
    let bytes = hex(golden["hex"].as_str().unwrap());
    // HIL_SENSOR's payload is 65 bytes; with fields_updated 0x3F and id 0 the last four bytes are zero: cut.
    assert_eq!(bytes[1], 61, "payload length on the wire");
    assert_eq!(bytes.len(), 12 + 61);
    let mut out = Vec::new();
    FrameParser::new(Arc::new(LinkStats::new())).push(&bytes, &mut out);
    let Some(MavMessage::HIL_SENSOR(data)) = &out[0].message else {
        panic!("HIL_SENSOR expected")
    };
    assert_eq!(data.fields_updated.bits(), 0x3F);
    assert_eq!(data.id, 0);
    assert_eq!((data.abs_pressure, data.xmag), (0.0, 0.0));
    assert_eq!(out[0].payload().len(), 61);
}

#[test]
fn golden_file_matches_a_fresh_pymavlink_run() {
    let python = repo_root().join(".venv/bin/python");
    if !python.exists() {
        println!(
            "NOTICE: {} missing, golden frames not regenerated (run scripts/python-env.sh first); \
             the committed fixtures/golden/frames.json was still checked by the other tests",
            python.display()
        );
        return;
    }
    let out = std::env::temp_dir().join(format!("golden-frames-{}.json", std::process::id()));
    let status = std::process::Command::new(&python)
        .arg(repo_root().join("fixtures/golden/generate.py"))
        .arg(&out)
        .status()
        .expect("run generate.py");
    assert!(status.success(), "generate.py failed");
    let fresh = std::fs::read_to_string(&out).unwrap();
    std::fs::remove_file(&out).ok();
    let committed = std::fs::read_to_string(golden_path()).unwrap();
    assert_eq!(
        fresh, committed,
        "fixtures/golden/frames.json is stale: rerun generate.py and commit it"
    );
}
