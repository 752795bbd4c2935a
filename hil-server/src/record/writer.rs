//! The channels of an open recording and the writing of each record to its channel (on the recording
//! thread).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, Message};
use mcap::Writer;
use mcap::records::MessageHeader;
use nalgebra::UnitQuaternion;
use serde::Serialize;
use vehicle_model::sensors::SensorFrame;

use super::format::{
    BaroJson, CameraJson, DecodedJson, GpsJson, ImuJson, LogJson, MagJson, PoseInFrame, RangeJson,
    TruthState,
};
use super::topic::{Direction, Schema, Topic, decoded_topic, link_topic};
use super::{DRAIN_PERIOD, FLUSH_INTERVAL, Item, QUEUE_ITEMS, RecordSummary};

/// A registered channel and its running sequence number.
struct Channel {
    id: u16,
    topic: String,
    sequence: u32,
}

/// An open recording: its writer, its channels, and the first error.
pub(super) struct WriterState {
    writer: Option<Writer<BufWriter<File>>>,
    path: PathBuf,
    links: Vec<String>,
    statics: Vec<Channel>,
    raw: HashMap<(usize, Direction), Channel>,
    decoded: HashMap<(usize, Direction, &'static str), Channel>,
    /// The JSON of the record being written (reused: no allocation per record).
    json: Vec<u8>,
    error: Option<String>,
    last_flush: Instant,
}

impl WriterState {
    /// Registers every [`Topic`] and the raw channels of `links` in a new file.
    pub(super) fn new(
        writer: Writer<BufWriter<File>>,
        path: PathBuf,
        links: &[String],
    ) -> mcap::McapResult<Self> {
        let mut state = WriterState {
            writer: Some(writer),
            path,
            links: links.to_vec(),
            statics: Vec::new(),
            raw: HashMap::new(),
            decoded: HashMap::new(),
            json: Vec::with_capacity(1024),
            error: None,
            last_flush: Instant::now(),
        };
        for topic in Topic::ALL {
            let channel =
                state.add_channel(topic.name(), "json", topic.schema(), BTreeMap::new())?;
            state.statics.push(channel);
        }
        for (link, name) in links.iter().enumerate() {
            for direction in [Direction::Rx, Direction::Tx] {
                let topic = link_topic(name, direction);
                let metadata = BTreeMap::from([
                    (
                        "format".to_owned(),
                        "MAVLink v1/v2 frame bytes, common dialect".to_owned(),
                    ),
                    ("link".to_owned(), name.clone()),
                ]);
                let channel = state.add_channel(&topic, "mavlink", None, metadata)?;
                state.raw.insert((link, direction), channel);
            }
        }
        Ok(state)
    }

    fn writer(&mut self) -> &mut Writer<BufWriter<File>> {
        self.writer.as_mut().expect("writer present until finish")
    }

    fn add_channel(
        &mut self,
        topic: &str,
        encoding: &str,
        schema: Option<Schema>,
        metadata: BTreeMap<String, String>,
    ) -> mcap::McapResult<Channel> {
        let writer = self.writer();
        let schema_id = match schema {
            Some(schema) => writer.add_schema(&schema.name, "jsonschema", &schema.json)?,
            None => 0,
        };
        let id = writer.add_channel(schema_id, topic, encoding, &metadata)?;
        Ok(Channel {
            id,
            topic: topic.to_owned(),
            sequence: 0,
        })
    }

    /// Drains the queue, then sleeps [`DRAIN_PERIOD`]: the loop's `try_send` never finds a recorder
    /// blocked in `recv` to wake, which cost a futex call per record. A recorder that is behind (the queue
    /// never empties) still flushes every [`FLUSH_INTERVAL`]: it looks up from the queue every
    /// [`QUEUE_ITEMS`] records. Returns once the queue is empty and every sender gone.
    pub(super) fn run(&mut self, rx: mpsc::Receiver<Item>) {
        loop {
            let mut emptied = false;
            for _ in 0..QUEUE_ITEMS {
                match rx.try_recv() {
                    Ok(item) => {
                        if let Err(e) = self.write_item(item) {
                            self.fail(super::cause(&e));
                        }
                    }
                    Err(mpsc::TryRecvError::Empty) => {
                        emptied = true;
                        break;
                    }
                    Err(mpsc::TryRecvError::Disconnected) => return,
                }
            }
            if self.last_flush.elapsed() >= FLUSH_INTERVAL {
                self.last_flush = Instant::now();
                if let Some(writer) = self.writer.as_mut()
                    && let Err(e) = writer.flush()
                {
                    self.fail(super::cause(&e));
                }
            }
            if emptied {
                std::thread::sleep(DRAIN_PERIOD);
            }
        }
    }

    fn fail(&mut self, message: String) {
        if self.error.is_none() {
            tracing::error!(path = %self.path.display(), "recording failed: {message}; the run goes on unrecorded");
            self.error = Some(message);
        }
    }

    fn write_item(&mut self, item: Item) -> mcap::McapResult<()> {
        if self.error.is_some() {
            return Ok(());
        }
        match item {
            Item::Frame {
                log_ns,
                link,
                direction,
                header,
                raw,
                decoded,
            } => self.write_frame(log_ns, link, direction, header, &raw, decoded.as_deref()),
            Item::Truth {
                log_ns,
                truth,
                target_ned_m,
            } => {
                let pose =
                    PoseInFrame::ned(log_ns, &truth.state.pos_ned_m, &truth.state.att_frd_to_ned);
                self.write_static(Topic::Truth, log_ns, &pose)?;
                self.write_static(Topic::TruthState, log_ns, &TruthState::of(&truth))?;
                let target = PoseInFrame::ned(log_ns, &target_ned_m, &UnitQuaternion::identity());
                self.write_static(Topic::Target, log_ns, &target)
            }
            Item::Sensors { log_ns, frame } => self.write_sensors(log_ns, &frame),
            Item::Motors { log_ns, record } => self.write_static(Topic::Motors, log_ns, &record),
            Item::Event {
                log_ns,
                level,
                text,
            } => self.write_static(Topic::Events, log_ns, &LogJson::new(log_ns, level, &text)),
            Item::SimControl { log_ns, record } => {
                self.write_static(Topic::SimControl, log_ns, &record)
            }
        }
    }

    fn write_frame(
        &mut self,
        log_ns: u64,
        link: usize,
        direction: Direction,
        header: MavHeader,
        raw: &[u8],
        decoded: Option<&MavMessage>,
    ) -> mcap::McapResult<()> {
        let Some(channel) = self.raw.get_mut(&(link, direction)) else {
            return Ok(());
        };
        let message_header = next_header(channel, log_ns);
        self.writer
            .as_mut()
            .expect("writer present until finish")
            .write_to_known_channel(&message_header, raw)?;
        let Some(message) = decoded else {
            return Ok(());
        };
        let name = message.message_name();
        let key = (link, direction, name);
        if !self.decoded.contains_key(&key) {
            let topic = decoded_topic(&self.links[link], direction, name);
            let channel = self.add_channel(&topic, "json", None, BTreeMap::new())?;
            self.decoded.insert(key, channel);
        }
        let record = DecodedJson::new(&header, message);
        let channel = self.decoded.get_mut(&key).expect("inserted above");
        let message_header = next_header(channel, log_ns);
        Self::write_json(
            self.writer.as_mut().expect("writer present until finish"),
            &mut self.json,
            &message_header,
            &record,
        )
    }

    fn write_static(
        &mut self,
        topic: Topic,
        log_ns: u64,
        record: &impl Serialize,
    ) -> mcap::McapResult<()> {
        let header = next_header(&mut self.statics[topic as usize], log_ns);
        Self::write_json(
            self.writer.as_mut().expect("writer present until finish"),
            &mut self.json,
            &header,
            record,
        )
    }

    /// Serialises `record` into the reused `json` buffer and writes it.
    fn write_json(
        writer: &mut Writer<BufWriter<File>>,
        json: &mut Vec<u8>,
        header: &MessageHeader,
        record: &impl Serialize,
    ) -> mcap::McapResult<()> {
        json.clear();
        if let Err(error) = serde_json::to_writer(&mut *json, record) {
            // A received message with text that is not UTF-8 (a stray sender's bytes) has no JSON form: its
            // raw frame is recorded all the same, and here what kept it from JSON.
            json.clear();
            let note = serde_json::json!({ "unserialisable": error.to_string() });
            serde_json::to_writer(&mut *json, &note).expect("a map of one string serialises");
        }
        writer.write_to_known_channel(header, json)
    }

    fn write_sensors(&mut self, log_ns: u64, frame: &SensorFrame) -> mcap::McapResult<()> {
        self.write_static(Topic::Imu, log_ns, &ImuJson::of(&frame.imu))?;
        if let Some(mag) = &frame.mag {
            self.write_static(Topic::Mag, log_ns, &MagJson::of(mag))?;
        }
        if let Some(baro) = &frame.baro {
            self.write_static(Topic::Baro, log_ns, &BaroJson::of(baro))?;
        }
        if let Some(range) = &frame.range {
            self.write_static(Topic::Range, log_ns, &RangeJson::of(range))?;
        }
        if let Some(camera) = &frame.camera {
            self.write_static(Topic::Camera, log_ns, &CameraJson::of(camera))?;
        }
        if let Some(gps) = &frame.gps {
            self.write_static(Topic::Gps, log_ns, &GpsJson::of(gps))?;
        }
        Ok(())
    }

    /// Finishes the file (summary, footer) and counts what was written.
    pub(super) fn finish(&mut self) -> RecordSummary {
        if let Some(mut writer) = self.writer.take()
            && let Err(e) = writer.finish()
        {
            self.fail(super::cause(&e));
        }
        let mut channels = BTreeMap::new();
        for channel in self
            .statics
            .iter()
            .chain(self.raw.values())
            .chain(self.decoded.values())
        {
            channels.insert(channel.topic.clone(), u64::from(channel.sequence));
        }
        RecordSummary {
            bytes: std::fs::metadata(&self.path).map_or(0, |m| m.len()),
            path: self.path.clone(),
            messages: channels.values().sum(),
            channels,
            dropped: 0,
            error: self.error.clone(),
        }
    }
}

fn next_header(channel: &mut Channel, log_ns: u64) -> MessageHeader {
    channel.sequence += 1;
    MessageHeader {
        channel_id: channel.id,
        sequence: channel.sequence,
        log_time: log_ns,
        publish_time: wall_ns(),
    }
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::common::{HEARTBEAT_DATA, HIL_SENSOR_DATA};
    use nalgebra::Vector3;
    use protocol::frame::Frame;
    use serde_json::Value;
    use vehicle_model::Truth;

    use super::*;
    use crate::record::{Level, MotorRecord, Recorder, SimControlRecord, WhenBehind};

    /// A HEARTBEAT frame from the autopilot (system 1, component 1) numbered `sequence`.
    fn heartbeat(sequence: u8) -> Frame {
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence,
        };
        Frame::encode(header, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()))
    }

    #[test]
    fn hil_sensor_frames_are_recorded_raw_only() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        let recorder =
            Recorder::create(&path, &["firmware".into()], WhenBehind::Drop).expect("create");
        let header = MavHeader {
            system_id: 1,
            component_id: 51,
            sequence: 0,
        };
        let sensor = MavMessage::HIL_SENSOR(HIL_SENSOR_DATA::default());
        recorder.frame(1, 0, Direction::Tx, &Frame::encode(header, &sensor), true);
        let summary = recorder.finish();
        assert_eq!(summary.channels["/link/firmware/tx"], 1);
        assert!(
            !summary.channels.keys().any(|t| t.starts_with("/mavlink/")),
            "{:?}",
            summary.channels
        );
    }

    #[test]
    fn motor_commands_are_recorded_at_the_precision_the_message_carries() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        let recorder = Recorder::create(&path, &[], WhenBehind::Drop).expect("create");
        recorder.motors(
            1,
            &MotorRecord {
                time_usec: 4000,
                motors: [0.3, 0.55, 0.7, 1.0],
                armed: true,
                lockstep: true,
                clamped: 0,
                verdict: "applied",
            },
        );
        recorder.finish();
        let bytes = std::fs::read(&path).expect("read back");
        let motors = mcap::MessageStream::new(&bytes)
            .expect("stream")
            .map(|m| m.expect("message"))
            .find(|m| m.channel.topic == "/motors")
            .expect("a /motors record");
        // As f64, the f32 0.3 would read 0.30000001192092896.
        let text = String::from_utf8(motors.data.to_vec()).expect("utf-8");
        assert!(text.contains(r#""motors":[0.3,0.55,0.7,1.0]"#), "{text}");
    }

    #[test]
    fn every_static_and_link_channel_is_present_and_counted() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        let recorder =
            Recorder::create(&path, &["firmware".into(), "gcs0".into()], WhenBehind::Drop)
                .expect("create");
        let frame = heartbeat(0);
        recorder.frame(1, 0, Direction::Rx, &frame, true);
        recorder.frame(2, 1, Direction::Tx, &frame, true);
        recorder.frame(3, 1, Direction::Tx, &frame, false);
        recorder.event(3, Level::Warning, "something happened");
        let summary = recorder.finish();
        assert_eq!(summary.error, None);
        assert!(summary.bytes > 0);
        assert_eq!(summary.channels["/link/firmware/rx"], 1);
        assert_eq!(summary.channels["/link/gcs0/tx"], 2);
        assert_eq!(summary.channels["/link/gcs0/rx"], 0);
        assert_eq!(summary.channels["/mavlink/firmware/rx/HEARTBEAT"], 1);
        assert_eq!(
            summary.channels["/mavlink/gcs0/tx/HEARTBEAT"], 1,
            "no decoded copy of a forwarded frame"
        );
        assert_eq!(summary.channels["/events"], 1);
        assert_eq!(summary.messages, 6);

        let bytes = std::fs::read(&path).expect("read back");
        let mcap_summary = mcap::Summary::read(&bytes)
            .expect("readable")
            .expect("has a summary");
        let topics: Vec<&str> = mcap_summary
            .channels
            .values()
            .map(|c| c.topic.as_str())
            .collect();
        for topic in Topic::ALL {
            assert!(topics.contains(&topic.name()), "{topic:?} missing");
        }
        let events: Vec<Value> = mcap::MessageStream::new(&bytes)
            .expect("stream")
            .map(|m| m.expect("message"))
            .filter(|m| m.channel.topic == "/events")
            .map(|m| serde_json::from_slice(&m.data).expect("json"))
            .collect();
        assert_eq!(events[0]["message"], "something happened");
        assert_eq!(events[0]["level"], 3);
    }

    /// One record of every kind, written and read back: the channels (topic, encoding, schema, metadata) and
    /// every message's JSON as a reader sees them.
    fn one_of_everything() -> (Vec<String>, Vec<String>) {
        use vehicle_model::RigidBodyState;
        use vehicle_model::sensors::{
            BaroSample, CameraSample, GpsSample, ImuSample, MagSample, MarkObservation, RangeSample,
        };
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        let recorder =
            Recorder::create(&path, &["firmware".into(), "gcs0".into()], WhenBehind::Wait)
                .expect("create");
        recorder.frame(1_500_000_000, 0, Direction::Rx, &heartbeat(7), true);
        let v = |x: f64, y: f64, z: f64| Vector3::new(x, y, z);
        let truth = Truth {
            time_s: 1.5,
            state: RigidBodyState {
                pos_ned_m: v(1.0, -2.0, -0.5),
                vel_ned_m_s: v(0.25, 0.5, -0.125),
                att_frd_to_ned: UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
                rate_frd_rad_s: v(0.01, 0.02, -0.03),
                rotor_speed_rad_s: [500.0, 501.5, 502.25, 503.0],
            },
            accel_ned_m_s2: v(0.0, 0.1, -0.2),
            ang_accel_frd_rad_s2: v(0.0, 0.0, 0.0),
            wind_ned_m_s: v(2.0, 0.0, 0.0),
            on_ground: false,
        };
        recorder.truth(1_500_000_000, &truth, &v(3.0, 4.0, 0.0));
        let frame = SensorFrame {
            imu: ImuSample {
                time_s: 1.5,
                accel_frd_m_s2: v(0.1, -0.2, -9.80665),
                gyro_frd_rad_s: v(0.001, 0.002, 0.003),
            },
            mag: Some(MagSample {
                time_s: 1.5,
                field_frd_gauss: v(0.2, 0.01, 0.4),
            }),
            baro: Some(BaroSample {
                time_s: 1.5,
                pressure_hpa: 1013.0,
                pressure_alt_m: 0.5,
                temperature_degc: 15.0,
            }),
            range: Some(RangeSample {
                time_s: 1.5,
                range_m: Some(0.5),
                min_range_m: 0.2,
                max_range_m: 4.0,
                noise_sigma_m: 0.01,
            }),
            camera: Some(CameraSample {
                capture_time_s: 1.46,
                delivery_time_s: 1.5,
                mark: Some(MarkObservation {
                    angle_x_rad: 0.05,
                    angle_y_rad: -0.05,
                    size_rad: 0.3,
                    distance_m: 0.6,
                    rel_pos_ned_m: v(0.03, -0.03, 0.5),
                    pixel: (330.0, 230.0),
                }),
            }),
            gps: Some(GpsSample {
                time_s: 1.5,
                lat_deg: 47.397742,
                lon_deg: 8.545594,
                alt_msl_m: 488.5,
                vel_ned_m_s: v(0.25, 0.5, -0.125),
                eph_m: 0.3,
                epv_m: 0.4,
                satellites: 10,
            }),
        };
        recorder.sensors(1_500_000_000, &frame);
        recorder.motors(
            1_500_000_000,
            &MotorRecord {
                time_usec: 1_500_000,
                motors: [0.5, 0.5, 0.25, 1.0],
                armed: true,
                lockstep: true,
                clamped: 1,
                verdict: "applied",
            },
        );
        recorder.event(1_500_000_001, Level::Warning, "firmware lost");
        recorder.sim_control(
            1_600_000_000,
            &SimControlRecord {
                link: "gcs0".into(),
                from: (255, 190),
                command: 31010,
                params: [0.0, 10.0, 0.0, 2.0, 0.0, 0.0, 0.0],
                result: "MAV_RESULT_ACCEPTED".into(),
                detail: "holding".into(),
            },
        );
        let summary = recorder.finish();
        assert_eq!(summary.error, None);
        let bytes = std::fs::read(&path).expect("read back");
        let file = mcap::Summary::read(&bytes)
            .expect("readable")
            .expect("summary");
        let mut channels: Vec<_> = file.channels.values().collect();
        channels.sort_by_key(|c| c.id);
        let channels = channels
            .iter()
            .map(|c| {
                let schema = c
                    .schema
                    .as_ref()
                    .map(|s| (s.name.as_str(), s.encoding.as_str()));
                format!(
                    "{} {} {} {schema:?} {:?}",
                    c.id, c.topic, c.message_encoding, c.metadata
                )
            })
            .collect();
        let messages = mcap::MessageStream::new(&bytes)
            .expect("stream")
            .map(|m| m.expect("message"))
            .filter(|m| m.channel.message_encoding == "json")
            .map(|m| {
                format!(
                    "{} {} {} {}",
                    m.channel.topic,
                    m.sequence,
                    m.log_time,
                    String::from_utf8_lossy(&m.data)
                )
            })
            .collect();
        (channels, messages)
    }

    /// The channels (id, topic, encoding, schema name and encoding, metadata) and the JSON messages of
    /// [`one_of_everything`], one a line, as `fixtures/golden/recording.txt` has them: the recording's format
    /// as a reader sees it. A deliberate change of the format changes that file with it.
    #[test]
    fn what_a_reader_sees_is_the_recordings_format() {
        let (channels, messages) = one_of_everything();
        let golden = include_str!("../../../fixtures/golden/recording.txt");
        let seen: Vec<&str> = channels
            .iter()
            .chain(&messages)
            .map(String::as_str)
            .collect();
        let expected: Vec<&str> = golden.lines().collect();
        for (line, (seen, expected)) in seen.iter().zip(&expected).enumerate() {
            assert_eq!(
                seen,
                expected,
                "fixtures/golden/recording.txt line {}",
                line + 1
            );
        }
        assert_eq!(seen.len(), expected.len(), "{seen:#?}");
    }
}
