//! The channels of an open recording and the writing of each record to its channel (on the recording
//! thread): each record is encoded once, into the file and to the live viewers subscribed to its channel.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::{Arc, mpsc};
use std::time::Instant;

use foxglove::{Encode, PartialMetadata, RawChannel, Schema};
use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, Message};
use mcap::records::{MessageHeader, Metadata};
use mcap::{WriteOptions, Writer};
use nalgebra::UnitQuaternion;
use serde::Serialize;
use vehicle_model::sensors::SensorFrame;
use vehicle_model::{Hold, Truth};

use super::format::{
    BaroJson, CameraJson, DecodedJson, GpsJson, ImuJson, MagJson, MotorJson, RangeJson,
    SimControlJson, TruthState, log, pose_in_ned,
};
use super::topic::{Direction, Topic, decoded_topic, link_topic};
use super::{
    DRAIN_PERIOD, FLUSH_INTERVAL, Item, Outputs, QUEUE_ITEMS, RecordError, RecordSummary,
    ZSTD_LEVEL,
};
use crate::clock::unix_ns;
use crate::config::Config;
use crate::live::LiveServer;
use crate::scene::Scene;

/// A registered channel: its id in the file, its live twin, and its running sequence number.
struct Channel {
    file_id: u16,
    live: Option<Arc<RawChannel>>,
    topic: String,
    sequence: u32,
}

/// Where records go: the file (until it fails or is finished) and the live server.
struct Sinks {
    file: Option<Writer<BufWriter<File>>>,
    live: Option<LiveServer>,
}

impl Sinks {
    /// Whether a record of `channel` has anywhere to go: the file, or a viewer subscribed to it.
    fn want(&self, channel: &Channel) -> bool {
        self.file.is_some() || channel.live.as_ref().is_some_and(|live| live.has_sinks())
    }

    /// Hands `data`, a message of `channel` at `log_ns`, to the file and the live viewers.
    fn emit(&mut self, channel: &mut Channel, log_ns: u64, data: &[u8]) -> mcap::McapResult<()> {
        channel.sequence += 1;
        if let Some(live) = &channel.live {
            live.log_with_meta(data, PartialMetadata::with_log_time(log_ns));
        }
        match self.file.as_mut() {
            Some(file) => {
                let header = MessageHeader {
                    channel_id: channel.file_id,
                    sequence: channel.sequence,
                    log_time: log_ns,
                    publish_time: unix_ns(),
                };
                file.write_to_known_channel(&header, data)
            }
            None => Ok(()),
        }
    }
}

/// An open recording: its sinks, its channels, the scene, and the file's first error.
pub(super) struct WriterState {
    sinks: Sinks,
    path: Option<PathBuf>,
    links: Vec<String>,
    statics: Vec<Channel>,
    raw: HashMap<(usize, Direction), Channel>,
    decoded: HashMap<(usize, Direction, &'static str), Channel>,
    scene: Scene,
    /// The encoding of the record being written (reused: no allocation per record).
    buffer: Vec<u8>,
    error: Option<String>,
    last_flush: Instant,
}

impl WriterState {
    /// Creates the file of `outputs` and starts its live server, registers every [`Topic`] and the raw
    /// channels of `links`, and writes the metadata records of `config`.
    pub(super) fn new(
        config: &Config,
        outputs: &Outputs,
        links: &[String],
    ) -> Result<Self, RecordError> {
        let file = match &outputs.file {
            Some(path) => {
                let fail = |e: &dyn std::error::Error| RecordError::File {
                    path: path.clone(),
                    message: super::cause(e),
                };
                let file = File::create(path).map_err(|e| fail(&e))?;
                let options = WriteOptions::new()
                    .compression(Some(mcap::Compression::Zstd))
                    .compression_level(ZSTD_LEVEL)
                    .compression_threads(0)
                    .profile("hil-bench")
                    .library(concat!("hil-server ", env!("CARGO_PKG_VERSION")));
                Some(options.create(BufWriter::new(file)).map_err(|e| fail(&e))?)
            }
            None => None,
        };
        let live = outputs.live.map(LiveServer::start).transpose()?;
        let mut state = WriterState {
            sinks: Sinks { file, live },
            path: outputs.file.clone(),
            links: links.to_vec(),
            statics: Vec::new(),
            raw: HashMap::new(),
            decoded: HashMap::new(),
            scene: Scene::new(&config.airframe, config.environment.gravity_m_s2),
            buffer: Vec::with_capacity(1024),
            error: None,
            last_flush: Instant::now(),
        };
        state.register(config).map_err(|e| RecordError::File {
            path: outputs.file.clone().unwrap_or_default(),
            message: e,
        })?;
        Ok(state)
    }

    /// The channels and the metadata records.
    fn register(&mut self, config: &Config) -> Result<(), String> {
        for topic in Topic::ALL {
            let (schema, encoding) = topic.schema();
            let channel =
                self.add_channel(topic.name(), encoding, Some(schema), BTreeMap::new())?;
            self.statics.push(channel);
        }
        for (link, name) in self.links.clone().iter().enumerate() {
            for direction in [Direction::Rx, Direction::Tx] {
                let topic = link_topic(name, direction);
                let metadata = BTreeMap::from([
                    (
                        "format".to_owned(),
                        "MAVLink v1/v2 frame bytes, common dialect".to_owned(),
                    ),
                    ("link".to_owned(), name.clone()),
                ]);
                let channel = self.add_channel(&topic, "mavlink", None, metadata)?;
                self.raw.insert((link, direction), channel);
            }
        }
        if let Some(file) = self.sinks.file.as_mut() {
            for (name, metadata) in &config.metadata {
                file.write_metadata(&Metadata {
                    name: name.clone(),
                    metadata: metadata.clone(),
                })
                .map_err(|e| super::cause(&e))?;
            }
        }
        Ok(())
    }

    /// Registers a channel in the file and on the live server.
    fn add_channel(
        &mut self,
        topic: &str,
        encoding: &str,
        schema: Option<Schema>,
        metadata: BTreeMap<String, String>,
    ) -> Result<Channel, String> {
        let live = match &self.sinks.live {
            Some(live) => Some(
                live.channel(topic, encoding, schema.clone(), metadata.clone())
                    .map_err(|e| format!("live channel {topic}: {e}"))?,
            ),
            None => None,
        };
        let file_id = match self.sinks.file.as_mut() {
            Some(file) => {
                let schema_id = match &schema {
                    Some(schema) => file
                        .add_schema(&schema.name, &schema.encoding, &schema.data)
                        .map_err(|e| super::cause(&e))?,
                    None => 0,
                };
                file.add_channel(schema_id, topic, encoding, &metadata)
                    .map_err(|e| super::cause(&e))?
            }
            None => 0,
        };
        Ok(Channel {
            file_id,
            live,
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
                if let Some(file) = self.sinks.file.as_mut()
                    && let Err(e) = file.flush()
                {
                    self.fail(super::cause(&e));
                }
            }
            if emptied {
                std::thread::sleep(DRAIN_PERIOD);
            }
        }
    }

    /// Stops writing the file after its first error (the live view goes on).
    fn fail(&mut self, message: String) {
        if self.error.is_none() {
            let path = self.path.clone().unwrap_or_default();
            tracing::error!(path = %path.display(), "recording failed: {message}; the run goes on unrecorded");
            self.error = Some(message);
            // Dropping the writer tries to finish the file once more, ignoring the error.
            self.sinks.file = None;
        }
    }

    fn write_item(&mut self, item: Item) -> mcap::McapResult<()> {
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
                hold,
            } => self.write_truth(log_ns, &truth, &target_ned_m, hold.as_ref()),
            Item::Sensors { log_ns, frame } => self.write_sensors(log_ns, &frame),
            Item::Motors { log_ns, record } => {
                self.write_json(Topic::Motors, log_ns, &MotorJson::of(&record))
            }
            Item::Event {
                log_ns,
                level,
                text,
            } => {
                let topic = Topic::Events;
                if !self.sinks.want(&self.statics[topic as usize]) {
                    return Ok(());
                }
                self.write_protobuf(topic, log_ns, &log(log_ns, level, &text))
            }
            Item::SimControl { log_ns, record } => {
                self.write_json(Topic::SimControl, log_ns, &SimControlJson::of(&record))
            }
        }
    }

    /// `/truth`, `/truth/state`, `/target`, and every scene period `/tf` and `/scene`.
    fn write_truth(
        &mut self,
        log_ns: u64,
        truth: &Truth,
        target_ned_m: &nalgebra::Vector3<f64>,
        hold: Option<&Hold>,
    ) -> mcap::McapResult<()> {
        let state = &truth.state;
        if self.sinks.want(&self.statics[Topic::Truth as usize]) {
            let pose = pose_in_ned(log_ns, &state.pos_ned_m, &state.att_frd_to_ned);
            self.write_protobuf(Topic::Truth, log_ns, &pose)?;
        }
        self.write_json(Topic::TruthState, log_ns, &TruthState::of(truth))?;
        if self.sinks.want(&self.statics[Topic::Target as usize]) {
            let target = pose_in_ned(log_ns, target_ned_m, &UnitQuaternion::identity());
            self.write_protobuf(Topic::Target, log_ns, &target)?;
        }
        // The scene steps with every truth (its rotors turn), whoever looks.
        if let Some(frame) = self.scene.step(log_ns, truth, target_ned_m, hold) {
            if let Some(live) = &self.sinks.live {
                live.broadcast_time(log_ns);
            }
            self.write_protobuf(Topic::Transforms, log_ns, &frame.transforms)?;
            self.write_protobuf(Topic::Scene, log_ns, &frame.update)?;
        }
        Ok(())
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
        if self.sinks.want(channel) {
            self.sinks.emit(channel, log_ns, raw)?;
        }
        let Some(message) = decoded else {
            return Ok(());
        };
        let name = message.message_name();
        let key = (link, direction, name);
        if !self.decoded.contains_key(&key) {
            let topic = decoded_topic(&self.links[link], direction, name);
            let channel = self
                .add_channel(&topic, "json", None, BTreeMap::new())
                .map_err(|e| mcap::McapError::Io(std::io::Error::other(e)))?;
            self.decoded.insert(key, channel);
        }
        let channel = self.decoded.get_mut(&key).expect("inserted above");
        if !self.sinks.want(channel) {
            return Ok(());
        }
        encode_json(&mut self.buffer, &DecodedJson::new(&header, message));
        self.sinks.emit(channel, log_ns, &self.buffer)
    }

    /// Writes `record` as JSON to `topic`'s channel, if anyone wants it.
    fn write_json(
        &mut self,
        topic: Topic,
        log_ns: u64,
        record: &impl Serialize,
    ) -> mcap::McapResult<()> {
        self.write_encoded(topic, log_ns, |buffer| encode_json(buffer, record))
    }

    /// Writes a Foxglove message to `topic`'s channel, if anyone wants it.
    fn write_protobuf(
        &mut self,
        topic: Topic,
        log_ns: u64,
        message: &impl Encode,
    ) -> mcap::McapResult<()> {
        self.write_encoded(topic, log_ns, |buffer| {
            buffer.clear();
            if let Err(e) = message.encode(buffer) {
                // A Vec grows as needed: prost cannot run out of room in it.
                unreachable!("protobuf encoding into a Vec failed: {e}");
            }
        })
    }

    /// Writes what `encode` puts into the buffer to `topic`'s channel; encodes nothing when nobody wants it.
    fn write_encoded(
        &mut self,
        topic: Topic,
        log_ns: u64,
        encode: impl FnOnce(&mut Vec<u8>),
    ) -> mcap::McapResult<()> {
        let channel = &mut self.statics[topic as usize];
        if !self.sinks.want(channel) {
            return Ok(());
        }
        encode(&mut self.buffer);
        self.sinks.emit(channel, log_ns, &self.buffer)
    }

    fn write_sensors(&mut self, log_ns: u64, frame: &SensorFrame) -> mcap::McapResult<()> {
        self.write_json(Topic::Imu, log_ns, &ImuJson::of(&frame.imu))?;
        if let Some(mag) = &frame.mag {
            self.write_json(Topic::Mag, log_ns, &MagJson::of(mag))?;
        }
        if let Some(baro) = &frame.baro {
            self.write_json(Topic::Baro, log_ns, &BaroJson::of(baro))?;
        }
        if let Some(range) = &frame.range {
            self.write_json(Topic::Range, log_ns, &RangeJson::of(range))?;
        }
        if let Some(camera) = &frame.camera {
            self.write_json(Topic::Camera, log_ns, &CameraJson::of(camera))?;
        }
        if let Some(gps) = &frame.gps {
            self.write_json(Topic::Gps, log_ns, &GpsJson::of(gps))?;
        }
        Ok(())
    }

    /// Finishes the file (summary, footer), stops the live server, and counts what was written.
    pub(super) fn finish(&mut self) -> RecordSummary {
        if let Some(mut file) = self.sinks.file.take()
            && let Err(e) = file.finish()
        {
            self.fail(super::cause(&e));
        }
        let live = self.sinks.live.take().map(|live| {
            let address = live.address();
            live.stop();
            address
        });
        let mut channels = BTreeMap::new();
        for channel in self
            .statics
            .iter()
            .chain(self.raw.values())
            .chain(self.decoded.values())
        {
            channels.insert(channel.topic.clone(), u64::from(channel.sequence));
        }
        let path = self.path.clone().unwrap_or_default();
        RecordSummary {
            bytes: std::fs::metadata(&path).map_or(0, |m| m.len()),
            path,
            live,
            messages: channels.values().sum(),
            channels,
            dropped: 0,
            error: self.error.clone(),
        }
    }
}

/// Serialises `record` into `buffer` (emptied first).
fn encode_json(buffer: &mut Vec<u8>, record: &impl Serialize) {
    buffer.clear();
    if let Err(error) = serde_json::to_writer(&mut *buffer, record) {
        // A received message with text that is not UTF-8 (a stray sender's bytes) has no JSON form: its
        // raw frame is recorded all the same, and here what kept it from JSON.
        buffer.clear();
        let note = serde_json::json!({ "unserialisable": error.to_string() });
        serde_json::to_writer(&mut *buffer, &note).expect("a map of one string serialises");
    }
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::common::{HEARTBEAT_DATA, HIL_SENSOR_DATA};
    use nalgebra::Vector3;
    use protocol::frame::Frame;
    use vehicle_model::Truth;

    use foxglove::Decode;
    use foxglove::messages::{FrameTransforms, Log, PoseInFrame};

    use super::*;
    use crate::record::{Level, MotorRecord, SimControlRecord, WhenBehind};
    use crate::test_support::first_recorded_text;

    /// A Foxglove message read back from its protobuf bytes.
    fn decoded<T: Decode>(data: &[u8]) -> T {
        T::decode(data).unwrap_or_else(|e| panic!("not a {}: {e}", std::any::type_name::<T>()))
    }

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
            crate::record::to_file(&path, &["firmware".into()], WhenBehind::Drop).expect("create");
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
        let recorder = crate::record::to_file(&path, &[], WhenBehind::Drop).expect("create");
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
        // As f64, the f32 0.3 would read 0.30000001192092896.
        let text = first_recorded_text(&path, "/motors");
        assert!(text.contains(r#""motors":[0.3,0.55,0.7,1.0]"#), "{text}");
    }

    #[test]
    fn every_static_and_link_channel_is_present_and_counted() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        let recorder =
            crate::record::to_file(&path, &["firmware".into(), "gcs0".into()], WhenBehind::Drop)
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
        let events: Vec<Log> = mcap::MessageStream::new(&bytes)
            .expect("stream")
            .map(|m| m.expect("message"))
            .filter(|m| m.channel.topic == "/events")
            .map(|m| decoded(&m.data))
            .collect();
        assert_eq!(events[0].message, "something happened");
        assert_eq!(events[0].level, 3);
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
        let mut config = crate::test_support::iris_config();
        config.metadata = crate::config::RunMetadata::from([(
            "run".to_owned(),
            BTreeMap::from([("seed".to_owned(), "0".to_owned())]),
        )]);
        let outputs = crate::record::Outputs {
            file: Some(path.clone()),
            live: None,
        };
        let links = ["firmware".to_owned(), "gcs0".to_owned()];
        let recorder = crate::record::Recorder::start(&config, &outputs, &links, WhenBehind::Wait)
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
        recorder.truth(1_500_000_000, &truth, &v(3.0, 4.0, 0.0), None);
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
                result: mavlink::dialects::common::MavResult::MAV_RESULT_ACCEPTED,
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
        // The scene's entities are the scene module's to test; here its channel's first message counts.
        let messages = mcap::MessageStream::new(&bytes)
            .expect("stream")
            .map(|m| m.expect("message"))
            .filter(|m| m.channel.message_encoding != "mavlink")
            .map(|m| {
                let data = match m.channel.topic.as_str() {
                    "/truth" | "/target" => format!("{:?}", decoded::<PoseInFrame>(&m.data)),
                    "/tf" => format!("{:?}", decoded::<FrameTransforms>(&m.data)),
                    "/events" => format!("{:?}", decoded::<Log>(&m.data)),
                    "/scene" => format!("{} bytes", m.data.len()),
                    _ => String::from_utf8_lossy(&m.data).into_owned(),
                };
                format!("{} {} {} {data}", m.channel.topic, m.sequence, m.log_time)
            })
            .chain(file.metadata_indexes.iter().map(|index| {
                let record = mcap::read::metadata(&bytes, index).expect("metadata");
                format!("metadata {} {:?}", record.name, record.metadata)
            }))
            .collect();
        (channels, messages)
    }

    /// The channels (id, topic, encoding, schema name and encoding, metadata), the messages (JSON as
    /// written, protobuf decoded) and the metadata records of [`one_of_everything`], one a line, as
    /// `fixtures/golden/recording.txt` has them: the recording's format as a reader sees it. A deliberate
    /// change of the format changes that file with it (`HIL_UPDATE_GOLDEN=1` rewrites it from what is seen).
    #[test]
    fn what_a_reader_sees_is_the_recordings_format() {
        let (channels, messages) = one_of_everything();
        let golden = include_str!("../../../fixtures/golden/recording.txt");
        let seen: Vec<&str> = channels
            .iter()
            .chain(&messages)
            .map(String::as_str)
            .collect();
        if std::env::var_os("HIL_UPDATE_GOLDEN").is_some() {
            let path = concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../fixtures/golden/recording.txt"
            );
            std::fs::write(path, seen.join("\n") + "\n").expect("golden file written");
            return;
        }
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
