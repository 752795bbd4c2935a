//! A recorded run read back with the `mcap` crate: every channel present, every count matching the
//! summary, the decoded and Foxglove-schema channels readable as JSON, the per-period HIL messages raw only.

mod common;

use std::collections::BTreeMap;

use common::{Peer, iris_config, px4_steps, start};
use foxglove::Decode;
use foxglove::messages::{FrameTransforms, Log, PoseInFrame};
use hil_server::Speed;
use hil_server::{FrameDirection, Topic, link_topic};
use mavlink::MessageData;
use mavlink::dialects::common::{
    HIL_ACTUATOR_CONTROLS_DATA, HIL_SENSOR_DATA, HIL_STATE_QUATERNION_DATA, MavCmd, MavResult,
};
use protocol::link::Link;
use serde_json::Value;

const PERIOD_US: u64 = 4000;
const HIL_SENSOR_ID: u32 = HIL_SENSOR_DATA::ID;
const HIL_ACTUATOR_CONTROLS_ID: u32 = HIL_ACTUATOR_CONTROLS_DATA::ID;

/// The message id of a raw MAVLink 1 or 2 frame.
fn msg_id(frame: &[u8]) -> u32 {
    match frame[0] {
        0xFD => u32::from_le_bytes([frame[7], frame[8], frame[9], 0]),
        _ => u32::from(frame[5]),
    }
}

#[tokio::test]
async fn recording_has_every_channel_and_matches_the_summary() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("run.mcap");
    let mut config = iris_config();
    config.speed = Speed::Max;
    config.record = Some(path.clone());
    let (server_end, firmware_end) = Link::pair();
    let (gcs_server_end, gcs_end) = Link::pair();
    let server = start(config, server_end, vec![gcs_server_end]);
    let mut firmware = Peer::firmware(firmware_end);
    let mut gcs = Peer::gcs(gcs_end);

    firmware.heartbeat();
    firmware.command(
        0,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [115.0, 5000.0, 0.0, 0.0],
    );
    let first = firmware.next_sensor().await.time_usec;
    let mut last = px4_steps(&mut firmware, first, PERIOD_US, 100).await;
    gcs.command(51, MavCmd::MAV_CMD_WAYPOINT_USER_1, [1.0, 0.0, 0.0, 0.0]);
    assert_eq!(gcs.next_ack().await.result, MavResult::MAV_RESULT_ACCEPTED);
    gcs.command(51, MavCmd::MAV_CMD_USER_5, [3.0, 0.0, 0.0, 0.0]);
    assert_eq!(gcs.next_ack().await.result, MavResult::MAV_RESULT_DENIED);
    last = px4_steps(&mut firmware, last, PERIOD_US, 50).await;
    assert!(last > first);
    let summary = server.stop().await;
    let record = summary.record.clone().expect("recorded");
    assert_eq!(record.error, None);
    assert_eq!(record.path, path);

    let bytes = std::fs::read(&path).expect("read the recording");
    assert_eq!(record.bytes, bytes.len() as u64);
    let mcap_summary = mcap::Summary::read(&bytes)
        .expect("valid MCAP")
        .expect("finished file has a summary");
    let topics: Vec<String> = mcap_summary
        .channels
        .values()
        .map(|c| c.topic.clone())
        .collect();
    for topic in Topic::ALL.map(|t| t.name().to_string()).into_iter().chain(
        ["firmware", "gcs0"]
            .iter()
            .flat_map(|l| [FrameDirection::Rx, FrameDirection::Tx].map(|d| link_topic(l, d))),
    ) {
        assert!(topics.contains(&topic), "{topic} missing from {topics:?}");
    }
    let chunks = mcap_summary.chunk_indexes.len();
    assert!(chunks >= 1);
    assert!(
        mcap_summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd"),
        "zstd chunks"
    );
    let schemas: Vec<&str> = mcap_summary
        .schemas
        .values()
        .map(|s| s.name.as_str())
        .collect();
    assert!(
        [
            "foxglove.PoseInFrame",
            "foxglove.Log",
            "foxglove.FrameTransforms",
            "foxglove.SceneUpdate"
        ]
        .iter()
        .all(|name| schemas.contains(name)),
        "{schemas:?}"
    );

    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut samples: BTreeMap<String, Value> = BTreeMap::new();
    // The first message of each protobuf channel.
    let mut protobuf: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    // Raw frames per (topic, message id).
    let mut raw_ids: BTreeMap<(String, u32), u64> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).expect("message stream") {
        let message = message.expect("message");
        let topic = message.channel.topic.clone();
        *counts.entry(topic.clone()).or_default() += 1;
        if message.channel.message_encoding == "mavlink" {
            *raw_ids.entry((topic, msg_id(&message.data))).or_default() += 1;
        } else if message.channel.message_encoding == "json" && !samples.contains_key(&topic) {
            samples.insert(topic, serde_json::from_slice(&message.data).expect("JSON"));
        } else if message.channel.message_encoding == "protobuf" {
            protobuf
                .entry(topic)
                .or_insert_with(|| message.data.to_vec());
        }
    }
    let raw = |topic: &str, id: u32| raw_ids.get(&(topic.to_owned(), id)).copied().unwrap_or(0);
    // Every channel's count is the summary's (channels with no message count 0 in the summary).
    for (topic, count) in &record.channels {
        assert_eq!(counts.get(topic).copied().unwrap_or(0), *count, "{topic}");
    }
    assert_eq!(counts.values().sum::<u64>(), record.messages);

    let firmware_link = &summary.links[0];
    let gcs_link = &summary.links[1];
    assert_eq!(counts["/link/firmware/tx"], firmware_link.frames_out);
    assert_eq!(counts["/link/firmware/rx"], firmware_link.frames_in);
    assert_eq!(counts["/link/gcs0/tx"], gcs_link.frames_out);
    assert_eq!(counts["/link/gcs0/rx"], gcs_link.frames_in);
    assert_eq!(counts["/truth"], summary.cycles);
    assert_eq!(counts["/sensors/imu"], summary.cycles);
    // HIL_SENSOR and HIL_ACTUATOR_CONTROLS are raw only: their content is in /sensors/* and /motors.
    assert!(
        !counts
            .keys()
            .any(|t| t.ends_with("/HIL_SENSOR") || t.ends_with("/HIL_ACTUATOR_CONTROLS")),
        "{counts:?}"
    );
    assert_eq!(
        counts["/motors"],
        raw("/link/firmware/rx", HIL_ACTUATOR_CONTROLS_ID)
    );
    assert_eq!(
        raw("/link/firmware/tx", HIL_SENSOR_ID),
        summary.cycles + summary.faults.answer_timeouts
    );
    assert_eq!(
        counts["/sim_control"], 3,
        "the firmware's interval request and two GCS commands"
    );
    let decoded_tx: u64 = counts
        .iter()
        .filter(|(t, _)| t.starts_with("/mavlink/firmware/tx/"))
        .map(|(_, c)| c)
        .sum();
    assert_eq!(
        decoded_tx + raw("/link/firmware/tx", HIL_SENSOR_ID),
        firmware_link.frames_out,
        "every frame the server sent but HIL_SENSOR decodes"
    );
    assert!(counts.contains_key("/mavlink/firmware/tx/HIL_STATE_QUATERNION"));
    // The truth telemetry the server makes for ground stations is raw only: its content is /truth and
    // /motors.
    assert!(raw("/link/gcs0/tx", HIL_STATE_QUATERNION_DATA::ID) > 0);
    for name in ["HIL_STATE_QUATERNION", "SERVO_OUTPUT_RAW", "DEBUG_VECT"] {
        let topic = format!("/mavlink/gcs0/tx/{name}");
        assert!(!counts.contains_key(&topic), "{topic} decoded");
    }

    let heartbeat = &samples["/mavlink/firmware/tx/HEARTBEAT"];
    assert_eq!(heartbeat["message"]["type"], "HEARTBEAT");
    assert_eq!(heartbeat["header"]["component_id"], 51);
    let pose = PoseInFrame::decode(&protobuf["/truth"][..]).expect("a foxglove.PoseInFrame");
    assert_eq!(pose.frame_id, "ned");
    let w = pose
        .pose
        .and_then(|p| p.orientation)
        .expect("orientation")
        .w;
    assert!(w.abs() <= 1.0, "{w}");
    let event = Log::decode(&protobuf["/events"][..]).expect("a foxglove.Log");
    assert!(!event.message.is_empty());
    let tf = FrameTransforms::decode(&protobuf["/tf"][..]).expect("foxglove.FrameTransforms");
    assert_eq!(
        tf.transforms.len(),
        6,
        "world→ned, ned→base_link, four rotors"
    );
    assert_eq!(samples["/sim_control"]["link"], "firmware");
    assert!(samples["/sim_control"]["result_code"].is_number());
    assert!(samples["/motors"]["verdict"].is_string());
    assert!(samples["/motors"]["verdict_code"].is_number());
}
