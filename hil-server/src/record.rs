//! MCAP recording (zstd chunks) on a thread of its own, so the simulation loop never waits for the disk.
//!
//! Channels (log time = simulated ns since the server started, monotonic across fresh clocks; publish
//! time = wall-clock ns since the UNIX epoch):
//!
//! | topic | encoding / schema | content |
//! |---|---|---|
//! | `/link/{link}/rx`, `/link/{link}/tx` | `mavlink`, no schema | raw frame bytes as received / sent (v1 or v2, signature included) |
//! | `/mavlink/{link}/{rx,tx}/{MESSAGE}` | `json`, no schema | `{"header": {…}, "message": {"type": "HEARTBEAT", …}}`: serde of `MavMessage`, one topic per message name; a forwarded frame's only under the link it arrived on; not for HIL_SENSOR, HIL_ACTUATOR_CONTROLS and the server's truth telemetry (see below) |
//! | `/truth` | `json`, `foxglove.PoseInFrame` | vehicle pose, frame `ned` (position NED m, orientation FRD → NED) |
//! | `/truth/state` | `json`, no schema | full ground truth: velocities, rates, rotor speeds, acceleration, wind |
//! | `/target` | `json`, `foxglove.PoseInFrame` | the ground target's mark, frame `ned` |
//! | `/sensors/{imu,mag,baro,range,camera,gps}` | `json`, no schema | each sample as the firmware got it |
//! | `/motors` | `json`, no schema | every HIL_ACTUATOR_CONTROLS received and what the server made of it |
//! | `/events` | `json`, `foxglove.Log` | the server's reports (connects, timeouts, link loss, resets) |
//! | `/sim_control` | `json`, no schema | each sim-control command, its origin, result and reason |
//!
//! HIL_SENSOR and HIL_ACTUATOR_CONTROLS, one each per IMU period, have no decoded `/mavlink/*` copy: their
//! content is in `/sensors/*` and `/motors`, and their frames in `/link/*`; nor have the HIL_STATE_QUATERNION,
//! DEBUG_VECT and SERVO_OUTPUT_RAW the server makes for ground stations from `/truth` and `/motors`. Link
//! names are `firmware`, `gcs0`, `gcs1`, …. Chunks are flushed at least every wall second, so a killed run
//! loses at most a second; a finished recording (SIGINT, SIGTERM, end of run) has its summary.
//!
//! The loop hands records to the thread through a queue of [`QUEUE_ITEMS`]; the thread drains it and
//! sleeps [`DRAIN_PERIOD`] when it is empty, so handing a record over never wakes it. When the recorder
//! falls a full queue behind, a lockstep loop waits for it ([`WhenBehind::Wait`]: the recording loses
//! nothing) and a real-time loop drops further records ([`WhenBehind::Drop`], counted in
//! [`RecordSummary::dropped`]): a slow disk costs records there, never unbounded memory or loop time.
//! Records are JSON written by `serde` from typed structs into one reused buffer, compressed with zstd
//! level 1, the chunk compression the design names (LZ4 would take ≈ 17 % fewer recorder instructions for
//! files ≈ 1.5× larger: BENCHMARKS.md, F11). Values are written at f32 precision — what HIL_SENSOR and
//! HIL_ACTUATOR_CONTROLS carry, ≈ 7 significant digits of truth — and times and GPS coordinates at f64.
//! The thread runs at nice [`RECORDER_NICE`], so the loop takes the core whenever it has work (F13).

use std::cell::Cell;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, Message};
use mcap::records::MessageHeader;
use mcap::{WriteOptions, Writer};
use nalgebra::{UnitQuaternion, Vector3};
use protocol::frame::Frame;
use serde::Serialize;
use vehicle_model::Truth;
use vehicle_model::sensors::SensorFrame;

/// Longest wall time between chunk flushes.
pub const FLUSH_INTERVAL: Duration = Duration::from_secs(1);

/// zstd level of the chunks: 1 compresses about as well as the default 3 on these records at a fraction of
/// the time.
pub const ZSTD_LEVEL: u32 = 1;

/// How long the recording thread sleeps once it has emptied the queue: [`QUEUE_ITEMS`] records last the
/// loop at its fastest several times this.
pub const DRAIN_PERIOD: Duration = Duration::from_millis(1);

/// Records the queue to the recording thread holds before the loop waits or drops ([`WhenBehind`]): about
/// 5 ms of wall time of a 250 Hz loop at 1000× real time (some 6 records per period), a few MiB at most.
pub const QUEUE_ITEMS: usize = 8192;

/// Nice value of the recording thread. Over a socket the recorder shares the server's core, and the loop
/// thread, woken by a frame, should take that core from it at once: at nice 10 it does (BENCHMARKS.md,
/// F13), yet a busy machine still gives the recorder a share, so a lockstep loop waiting for it moves on
/// (a thread at `SCHED_IDLE` could starve).
pub const RECORDER_NICE: i32 = 10;

/// Lowers the calling thread to [`RECORDER_NICE`] (a Unix nice value); a refusal (some sandboxes) only
/// costs loop time.
#[cfg(unix)]
fn lower_priority() {
    use thread_priority::{
        NormalThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    };
    // thread-priority maps its 0..=99 scale linearly onto nice 19..=-20.
    let scale = (99 * (19 - RECORDER_NICE) / 39) as u8;
    let applied = ThreadPriorityValue::try_from(scale)
        .map_err(|e| e.to_string())
        .and_then(|value| {
            thread_priority::set_thread_priority_and_policy(
                thread_priority::thread_native_id(),
                ThreadPriority::Crossplatform(value),
                ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other),
            )
            .map_err(|e| format!("{e:?}"))
        });
    if let Err(e) = applied {
        tracing::warn!(
            "recording thread keeps the loop's priority (nice {RECORDER_NICE} refused: {e})"
        );
    }
}

/// Direction of a frame on a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Received by the server.
    Rx,
    /// Sent by the server.
    Tx,
}

impl Direction {
    fn as_str(self) -> &'static str {
        match self {
            Direction::Rx => "rx",
            Direction::Tx => "tx",
        }
    }
}

/// Severity of an event (foxglove.Log levels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Normal operation worth a line.
    Info = 2,
    /// Something the user should look at.
    Warning = 3,
}

/// One HIL_ACTUATOR_CONTROLS as received, with the server's verdict.
#[derive(Debug, Clone, Serialize)]
pub struct MotorRecord {
    /// The message's `time_usec` (the HIL_SENSOR it answers, in lockstep).
    pub time_usec: u64,
    /// Motor commands, output order, after clamping to `[0, 1]` (f32, as the message carries them).
    pub motors: [f32; 4],
    /// Armed flag of the message's mode.
    pub armed: bool,
    /// Lockstep flag of the message.
    pub lockstep: bool,
    /// Values that were non-finite or out of range in this message.
    pub clamped: u32,
    /// `applied`, `stale` (an older HIL_SENSOR's answer), `duplicate` (answered already) or `unexpected`.
    pub verdict: &'static str,
}

/// One sim-control command and its outcome.
#[derive(Debug, Clone, Serialize)]
pub struct SimControlRecord {
    /// Link it came from.
    pub link: String,
    /// Sender system and component.
    pub from: (u8, u8),
    /// MAV_CMD id.
    pub command: u32,
    /// param1..param7.
    pub params: [f32; 7],
    /// MAV_RESULT name.
    pub result: String,
    /// What was done, or why not.
    pub detail: String,
}

/// What the recording came to.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RecordSummary {
    /// The file.
    pub path: PathBuf,
    /// Its size, bytes.
    pub bytes: u64,
    /// Messages written.
    pub messages: u64,
    /// Messages per topic.
    pub channels: BTreeMap<String, u64>,
    /// Records dropped because the recorder was [`QUEUE_ITEMS`] behind (not in `messages`).
    pub dropped: u64,
    /// The first write error, if recording failed part way.
    pub error: Option<String>,
}

/// The recording could not be started.
#[derive(Debug, thiserror::Error)]
#[error("cannot record to {}: {message}", path.display())]
pub struct RecordError {
    /// The file.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

#[allow(
    clippy::large_enum_variant,
    reason = "short-lived in a bounded queue; boxing would allocate per record"
)]
enum Item {
    Frame {
        log_ns: u64,
        link: usize,
        direction: Direction,
        header: MavHeader,
        raw: Arc<[u8]>,
        /// The message for its decoded topic; `None` when it has none.
        decoded: Option<Box<MavMessage>>,
    },
    Truth {
        log_ns: u64,
        truth: Truth,
        target_ned_m: Vector3<f64>,
    },
    Sensors {
        log_ns: u64,
        frame: SensorFrame,
    },
    Motors {
        log_ns: u64,
        record: MotorRecord,
    },
    Event {
        log_ns: u64,
        level: Level,
        text: String,
    },
    SimControl {
        log_ns: u64,
        record: SimControlRecord,
    },
}

/// Whether a frame's message gets a decoded `/mavlink/*` copy (not the two per-period HIL messages).
fn has_decoded_topic(message: &MavMessage) -> bool {
    !matches!(
        message,
        MavMessage::HIL_SENSOR(_) | MavMessage::HIL_ACTUATOR_CONTROLS(_)
    )
}

/// What handing a record over does when the recorder is [`QUEUE_ITEMS`] records behind the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WhenBehind {
    /// Wait until it has room (lockstep: simulated time waits, and the recording stays complete).
    Wait,
    /// Drop the record and count it in [`RecordSummary::dropped`] (real time: the loop cannot wait).
    Drop,
}

/// Handle to the recording thread. Dropping it without [`Recorder::finish`] still finishes the file.
pub struct Recorder {
    tx: Option<mpsc::SyncSender<Item>>,
    when_behind: WhenBehind,
    thread: Option<JoinHandle<RecordSummary>>,
    dropped: Cell<u64>,
}

impl Recorder {
    /// Creates `path` and starts the recording thread; `links` names the links (`firmware`, `gcs0`, …).
    pub fn create(
        path: &Path,
        links: &[String],
        when_behind: WhenBehind,
    ) -> Result<Recorder, RecordError> {
        Self::with_queue(path, links, when_behind, QUEUE_ITEMS)
    }

    /// [`Recorder::create`] with a queue of `queue_items` records.
    fn with_queue(
        path: &Path,
        links: &[String],
        when_behind: WhenBehind,
        queue_items: usize,
    ) -> Result<Recorder, RecordError> {
        let fail = |message: String| RecordError {
            path: path.to_owned(),
            message,
        };
        let file = File::create(path).map_err(|e| fail(cause(&e)))?;
        let options = WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(ZSTD_LEVEL)
            .compression_threads(0)
            .profile("hil-bench")
            .library(concat!("hil-server ", env!("CARGO_PKG_VERSION")));
        let writer = options
            .create(BufWriter::new(file))
            .map_err(|e| fail(cause(&e)))?;
        let mut state =
            WriterState::new(writer, path.to_owned(), links).map_err(|e| fail(cause(&e)))?;
        let (tx, rx) = mpsc::sync_channel(queue_items);
        let thread = std::thread::Builder::new()
            .name("mcap-recorder".into())
            .spawn(move || {
                #[cfg(unix)]
                lower_priority();
                state.run(rx);
                state.finish()
            })
            .map_err(|e| fail(e.to_string()))?;
        Ok(Recorder {
            tx: Some(tx),
            when_behind,
            thread: Some(thread),
            dropped: Cell::new(0),
        })
    }

    fn send(&self, item: Item) {
        let Some(tx) = &self.tx else { return };
        // A dead recorder has already reported its error; the run goes on.
        match self.when_behind {
            WhenBehind::Wait => {
                // Not a blocking `send`: that would wake the loop for every record the recorder takes,
                // two context switches per record. The recorder drains a batch while the loop sleeps.
                let mut item = item;
                while let Err(mpsc::TrySendError::Full(back)) = tx.try_send(item) {
                    item = back;
                    std::thread::sleep(DRAIN_PERIOD);
                }
            }
            WhenBehind::Drop => {
                if let Err(mpsc::TrySendError::Full(_)) = tx.try_send(item) {
                    self.dropped.set(self.dropped.get() + 1);
                }
            }
        }
    }

    /// A frame received or sent on link number `link`: its bytes, and with `decoded_copy` its
    /// `/mavlink/*` copy (the server records a forwarded frame's copy once, on the link it arrived on).
    pub fn frame(
        &self,
        log_ns: u64,
        link: usize,
        direction: Direction,
        frame: &Frame,
        decoded_copy: bool,
    ) {
        self.send(Item::Frame {
            log_ns,
            link,
            direction,
            header: frame.header,
            raw: frame.raw.clone(),
            decoded: frame
                .message
                .as_ref()
                .filter(|m| decoded_copy && has_decoded_topic(m))
                .map(|m| Box::new(m.clone())),
        });
    }

    /// Ground truth and the mark's position.
    pub fn truth(&self, log_ns: u64, truth: &Truth, target_ned_m: &Vector3<f64>) {
        self.send(Item::Truth {
            log_ns,
            truth: *truth,
            target_ned_m: *target_ned_m,
        });
    }

    /// The sensor samples of one IMU period.
    pub fn sensors(&self, log_ns: u64, frame: &SensorFrame) {
        self.send(Item::Sensors {
            log_ns,
            frame: *frame,
        });
    }

    /// A received motor command.
    pub fn motors(&self, log_ns: u64, record: &MotorRecord) {
        self.send(Item::Motors {
            log_ns,
            record: record.clone(),
        });
    }

    /// A server event.
    pub fn event(&self, log_ns: u64, level: Level, text: &str) {
        self.send(Item::Event {
            log_ns,
            level,
            text: text.to_owned(),
        });
    }

    /// A sim-control command.
    pub fn sim_control(&self, log_ns: u64, record: &SimControlRecord) {
        self.send(Item::SimControl {
            log_ns,
            record: record.clone(),
        });
    }

    /// Finishes the file (summary, footer) and returns what was written. Blocks until the thread is done.
    pub fn finish(mut self) -> RecordSummary {
        self.stop()
    }

    fn stop(&mut self) -> RecordSummary {
        self.tx = None;
        let mut summary = match self.thread.take().map(JoinHandle::join) {
            Some(Ok(summary)) => summary,
            Some(Err(_)) => RecordSummary {
                error: Some("the recording thread panicked".into()),
                ..RecordSummary::default()
            },
            None => RecordSummary::default(),
        };
        summary.dropped = self.dropped.get();
        if summary.dropped > 0 {
            tracing::warn!(
                path = %summary.path.display(),
                "recording dropped {} records: the recorder fell {QUEUE_ITEMS} records behind the loop",
                summary.dropped
            );
        }
        summary
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.thread.is_some() {
            self.stop();
        }
    }
}

fn split_ns(ns: u64) -> (u64, u64) {
    (ns / 1_000_000_000, ns % 1_000_000_000)
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// JSON Schema of foxglove.PoseInFrame.
const POSE_IN_FRAME_SCHEMA: &str = r#"{"title":"foxglove.PoseInFrame","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"frame_id":{"type":"string"},"pose":{"type":"object","properties":{"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}"#;
/// JSON Schema of foxglove.Log.
const LOG_SCHEMA: &str = r#"{"title":"foxglove.Log","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"level":{"type":"integer","enum":[0,1,2,3,4,5]},"message":{"type":"string"},"name":{"type":"string"},"file":{"type":"string"},"line":{"type":"integer","minimum":0}}}"#;

// ---- the JSON records, written by serde straight from these (field names are the recording's format) ----

/// foxglove `Time`.
#[derive(Serialize)]
struct Timestamp {
    sec: u64,
    nsec: u64,
}

impl Timestamp {
    fn of_ns(ns: u64) -> Timestamp {
        let (sec, nsec) = split_ns(ns);
        Timestamp { sec, nsec }
    }
}

/// foxglove `Vector3` / point.
#[derive(Serialize)]
struct Xyz {
    x: f32,
    y: f32,
    z: f32,
}

/// foxglove `Quaternion`.
#[derive(Serialize)]
struct Xyzw {
    x: f32,
    y: f32,
    z: f32,
    w: f32,
}

#[derive(Serialize)]
struct Pose {
    position: Xyz,
    orientation: Xyzw,
}

/// foxglove.PoseInFrame.
#[derive(Serialize)]
struct PoseInFrame {
    timestamp: Timestamp,
    frame_id: &'static str,
    pose: Pose,
}

fn pose_in_frame(log_ns: u64, pos: &Vector3<f64>, att: &UnitQuaternion<f64>) -> PoseInFrame {
    PoseInFrame {
        timestamp: Timestamp::of_ns(log_ns),
        frame_id: "ned",
        pose: Pose {
            position: Xyz {
                x: pos.x as f32,
                y: pos.y as f32,
                z: pos.z as f32,
            },
            orientation: Xyzw {
                x: att.i as f32,
                y: att.j as f32,
                z: att.k as f32,
                w: att.w as f32,
            },
        },
    }
}

/// `/truth/state`.
#[derive(Serialize)]
struct TruthState {
    time_s: f64,
    pos_ned_m: [f32; 3],
    vel_ned_m_s: [f32; 3],
    att_frd_to_ned_wxyz: [f32; 4],
    euler_rad: [f32; 3],
    rate_frd_rad_s: [f32; 3],
    rotor_speed_rad_s: [f32; 4],
    accel_ned_m_s2: [f32; 3],
    wind_ned_m_s: [f32; 3],
    on_ground: bool,
}

impl TruthState {
    fn of(truth: &Truth) -> TruthState {
        let s = &truth.state;
        let (roll, pitch, yaw) = truth.euler_rad();
        let q = &s.att_frd_to_ned;
        TruthState {
            time_s: truth.time_s,
            pos_ned_m: vec3(&s.pos_ned_m),
            vel_ned_m_s: vec3(&s.vel_ned_m_s),
            att_frd_to_ned_wxyz: [q.w, q.i, q.j, q.k].map(|v| v as f32),
            euler_rad: [roll, pitch, yaw].map(|v| v as f32),
            rate_frd_rad_s: vec3(&s.rate_frd_rad_s),
            rotor_speed_rad_s: s.rotor_speed_rad_s.map(|v| v as f32),
            accel_ned_m_s2: vec3(&truth.accel_ned_m_s2),
            wind_ned_m_s: vec3(&truth.wind_ned_m_s),
            on_ground: truth.on_ground,
        }
    }
}

/// `/sensors/imu`.
#[derive(Serialize)]
struct ImuJson {
    time_s: f64,
    accel_frd_m_s2: [f32; 3],
    gyro_frd_rad_s: [f32; 3],
}

/// `/sensors/mag`.
#[derive(Serialize)]
struct MagJson {
    time_s: f64,
    field_frd_gauss: [f32; 3],
}

/// `/sensors/baro`.
#[derive(Serialize)]
struct BaroJson {
    time_s: f64,
    pressure_hpa: f32,
    pressure_alt_m: f32,
    temperature_degc: f32,
}

/// `/sensors/range`.
#[derive(Serialize)]
struct RangeJson {
    time_s: f64,
    range_m: Option<f32>,
    min_range_m: f32,
    max_range_m: f32,
}

/// The mark in a `/sensors/camera` record.
#[derive(Serialize)]
struct MarkJson {
    angle_x_rad: f32,
    angle_y_rad: f32,
    distance_m: f32,
    rel_pos_ned_m: [f32; 3],
    pixel: [f32; 2],
}

/// `/sensors/camera`.
#[derive(Serialize)]
struct CameraJson {
    capture_time_s: f64,
    delivery_time_s: f64,
    mark: Option<MarkJson>,
}

/// `/sensors/gps`.
#[derive(Serialize)]
struct GpsJson {
    time_s: f64,
    lat_deg: f64,
    lon_deg: f64,
    alt_msl_m: f64,
    vel_ned_m_s: [f32; 3],
    eph_m: f32,
    epv_m: f32,
    satellites: u8,
}

/// `/events` (foxglove.Log).
#[derive(Serialize)]
struct LogJson<'a> {
    timestamp: Timestamp,
    level: u8,
    message: &'a str,
    name: &'static str,
    file: &'static str,
    line: u32,
}

/// The header of a decoded frame.
#[derive(Serialize)]
struct HeaderJson {
    system_id: u32,
    component_id: u8,
    sequence: u8,
}

/// `/mavlink/{link}/{direction}/{MESSAGE}`.
#[derive(Serialize)]
struct DecodedJson<'a> {
    header: HeaderJson,
    message: &'a MavMessage,
}

/// A registered channel and its running sequence number.
struct Channel {
    id: u16,
    topic: String,
    sequence: u32,
}

/// Static topics, registered at creation so every one is present even when empty.
const TRUTH: usize = 0;
const TRUTH_STATE: usize = 1;
const TARGET: usize = 2;
const IMU: usize = 3;
const MAG: usize = 4;
const BARO: usize = 5;
const RANGE: usize = 6;
const CAMERA: usize = 7;
const GPS: usize = 8;
const MOTORS: usize = 9;
const EVENTS: usize = 10;
const SIM_CONTROL: usize = 11;
/// (topic, schema name, schema) of the static channels, indexed by the constants above.
const STATIC_TOPICS: [(&str, Option<(&str, &str)>); 12] = [
    (
        "/truth",
        Some(("foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA)),
    ),
    ("/truth/state", None),
    (
        "/target",
        Some(("foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA)),
    ),
    ("/sensors/imu", None),
    ("/sensors/mag", None),
    ("/sensors/baro", None),
    ("/sensors/range", None),
    ("/sensors/camera", None),
    ("/sensors/gps", None),
    ("/motors", None),
    ("/events", Some(("foxglove.Log", LOG_SCHEMA))),
    ("/sim_control", None),
];

struct WriterState {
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
    fn new(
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
        for (topic, schema) in STATIC_TOPICS {
            let channel = state.add_channel(topic, "json", schema, BTreeMap::new())?;
            state.statics.push(channel);
        }
        for (link, name) in links.iter().enumerate() {
            for direction in [Direction::Rx, Direction::Tx] {
                let topic = format!("/link/{name}/{}", direction.as_str());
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
        schema: Option<(&str, &str)>,
        metadata: BTreeMap<String, String>,
    ) -> mcap::McapResult<Channel> {
        let writer = self.writer();
        let schema_id = match schema {
            Some((name, data)) => writer.add_schema(name, "jsonschema", data.as_bytes())?,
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
    fn run(&mut self, rx: mpsc::Receiver<Item>) {
        loop {
            let mut emptied = false;
            for _ in 0..QUEUE_ITEMS {
                match rx.try_recv() {
                    Ok(item) => {
                        if let Err(e) = self.write_item(item) {
                            self.fail(cause(&e));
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
                    self.fail(cause(&e));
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
                    pose_in_frame(log_ns, &truth.state.pos_ned_m, &truth.state.att_frd_to_ned);
                self.write_static(TRUTH, log_ns, &pose)?;
                self.write_static(TRUTH_STATE, log_ns, &TruthState::of(&truth))?;
                let target = pose_in_frame(log_ns, &target_ned_m, &UnitQuaternion::identity());
                self.write_static(TARGET, log_ns, &target)
            }
            Item::Sensors { log_ns, frame } => self.write_sensors(log_ns, &frame),
            Item::Motors { log_ns, record } => self.write_static(MOTORS, log_ns, &record),
            Item::Event {
                log_ns,
                level,
                text,
            } => {
                let log = LogJson {
                    timestamp: Timestamp::of_ns(log_ns),
                    level: level as u8,
                    message: &text,
                    name: "hil-server",
                    file: "",
                    line: 0,
                };
                self.write_static(EVENTS, log_ns, &log)
            }
            Item::SimControl { log_ns, record } => self.write_static(SIM_CONTROL, log_ns, &record),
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
            let topic = format!(
                "/mavlink/{}/{}/{name}",
                self.links[link],
                direction.as_str()
            );
            let channel = self.add_channel(&topic, "json", None, BTreeMap::new())?;
            self.decoded.insert(key, channel);
        }
        let record = DecodedJson {
            header: HeaderJson {
                system_id: header.system_id,
                component_id: header.component_id,
                sequence: header.sequence,
            },
            message,
        };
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
        index: usize,
        log_ns: u64,
        record: &impl Serialize,
    ) -> mcap::McapResult<()> {
        let header = next_header(&mut self.statics[index], log_ns);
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
        let imu = &frame.imu;
        self.write_static(
            IMU,
            log_ns,
            &ImuJson {
                time_s: imu.time_s,
                accel_frd_m_s2: vec3(&imu.accel_frd_m_s2),
                gyro_frd_rad_s: vec3(&imu.gyro_frd_rad_s),
            },
        )?;
        if let Some(mag) = &frame.mag {
            self.write_static(
                MAG,
                log_ns,
                &MagJson {
                    time_s: mag.time_s,
                    field_frd_gauss: vec3(&mag.field_frd_gauss),
                },
            )?;
        }
        if let Some(baro) = &frame.baro {
            self.write_static(
                BARO,
                log_ns,
                &BaroJson {
                    time_s: baro.time_s,
                    pressure_hpa: baro.pressure_hpa as f32,
                    pressure_alt_m: baro.pressure_alt_m as f32,
                    temperature_degc: baro.temperature_degc as f32,
                },
            )?;
        }
        if let Some(range) = &frame.range {
            self.write_static(
                RANGE,
                log_ns,
                &RangeJson {
                    time_s: range.time_s,
                    range_m: range.range_m.map(|r| r as f32),
                    min_range_m: range.min_range_m as f32,
                    max_range_m: range.max_range_m as f32,
                },
            )?;
        }
        if let Some(camera) = &frame.camera {
            let mark = camera.mark.map(|m| MarkJson {
                angle_x_rad: m.angle_x_rad as f32,
                angle_y_rad: m.angle_y_rad as f32,
                distance_m: m.distance_m as f32,
                rel_pos_ned_m: vec3(&m.rel_pos_ned_m),
                pixel: [m.pixel.0 as f32, m.pixel.1 as f32],
            });
            self.write_static(
                CAMERA,
                log_ns,
                &CameraJson {
                    capture_time_s: camera.capture_time_s,
                    delivery_time_s: camera.delivery_time_s,
                    mark,
                },
            )?;
        }
        if let Some(gps) = &frame.gps {
            self.write_static(
                GPS,
                log_ns,
                &GpsJson {
                    time_s: gps.time_s,
                    lat_deg: gps.lat_deg,
                    lon_deg: gps.lon_deg,
                    alt_msl_m: gps.alt_msl_m,
                    vel_ned_m_s: vec3(&gps.vel_ned_m_s),
                    eph_m: gps.eph_m as f32,
                    epv_m: gps.epv_m as f32,
                    satellites: gps.satellites,
                },
            )?;
        }
        Ok(())
    }

    fn finish(&mut self) -> RecordSummary {
        if let Some(mut writer) = self.writer.take()
            && let Err(e) = writer.finish()
        {
            self.fail(cause(&e));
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

/// A vector at the recording's f32 precision.
fn vec3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// An error and every cause under it, each said once: the mcap writer's "I/O error from writing, or
/// reading a compression stream" with what the system said ("No space left on device").
fn cause(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut next = error.source();
    while let Some(inner) = next {
        let said = inner.to_string();
        if !text.contains(&said) {
            text.push_str(": ");
            text.push_str(&said);
        }
        next = inner.source();
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{HEARTBEAT_DATA, HIL_SENSOR_DATA};
    use serde_json::Value;

    #[test]
    fn the_queue_is_bounded_in_memory() {
        // What the queue itself holds; frames add their raw bytes (at most 280) and decoded messages.
        let bytes = QUEUE_ITEMS * std::mem::size_of::<Item>();
        assert!(bytes <= 4 << 20, "{bytes} bytes");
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

    /// Records `sent` events through a one-record queue.
    fn through_a_tiny_queue(when_behind: WhenBehind, sent: u64) -> RecordSummary {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        let recorder =
            Recorder::with_queue(&path, &["firmware".into()], when_behind, 1).expect("create");
        for i in 0..sent {
            recorder.event(i, Level::Info, "one of many");
        }
        let summary = recorder.finish();
        assert_eq!(summary.error, None);
        summary
    }

    #[test]
    fn a_realtime_recorder_behind_drops_and_counts_records_instead_of_queueing_them() {
        let sent = 20_000;
        let summary = through_a_tiny_queue(WhenBehind::Drop, sent);
        assert!(
            summary.dropped > 0,
            "a one-record queue keeps up with a tight loop?"
        );
        assert_eq!(summary.channels["/events"] + summary.dropped, sent);
    }

    #[test]
    fn a_lockstep_recorder_behind_makes_the_loop_wait_and_loses_nothing() {
        let sent = 5_000;
        let summary = through_a_tiny_queue(WhenBehind::Wait, sent);
        assert_eq!(summary.dropped, 0);
        assert_eq!(summary.channels["/events"], sent);
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn the_recording_thread_runs_below_the_loops_priority() {
        let dir = tempfile::tempdir().expect("temp dir");
        let recorder =
            Recorder::create(&dir.path().join("run.mcap"), &[], WhenBehind::Drop).expect("create");
        let checked = crate::test_support::own_threads_come_to(
            "mcap-recorder",
            &RECORDER_NICE.to_string(),
            |thread| {
                // "tid (comm) state …": nice is the 19th field.
                let stat = std::fs::read_to_string(thread.join("stat")).ok()?;
                let after_comm = &stat[stat.rfind(')')? + 2..];
                after_comm.split(' ').nth(16).map(str::to_owned)
            },
        );
        recorder.finish();
        checked.unwrap();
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
    fn a_received_text_that_is_not_utf8_is_recorded_without_failing_the_recording() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        let recorder = Recorder::create(&path, &["gcs0".into()], WhenBehind::Wait).expect("create");
        let text = mavlink::dialects::common::STATUSTEXT_DATA {
            text: [0xFF; 50].into(),
            ..Default::default()
        };
        let frame = Frame::encode(MavHeader::default(), &MavMessage::STATUSTEXT(text));
        recorder.frame(1, 0, Direction::Rx, &frame, true);
        let summary = recorder.finish();
        assert_eq!(summary.error, None);
        assert_eq!(summary.channels["/mavlink/gcs0/rx/STATUSTEXT"], 1);
        let bytes = std::fs::read(&path).expect("read back");
        let decoded = mcap::MessageStream::new(&bytes)
            .expect("stream")
            .map(|m| m.expect("message"))
            .find(|m| m.channel.topic == "/mavlink/gcs0/rx/STATUSTEXT")
            .expect("the decoded copy");
        let text = String::from_utf8(decoded.data.to_vec()).expect("utf-8");
        assert!(text.contains("unserialisable"), "{text}");
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn a_full_disk_is_said_as_such() {
        // /dev/full opens and refuses every write with ENOSPC: at the first write, whenever it comes.
        let error = match Recorder::create(Path::new("/dev/full"), &[], WhenBehind::Drop) {
            Err(error) => error.to_string(),
            Ok(recorder) => {
                recorder.event(1, Level::Info, "lost");
                recorder.finish().error.expect("the writes failed")
            }
        };
        assert!(error.contains("No space left on device"), "{error}");
    }

    #[test]
    fn every_static_and_link_channel_is_present_and_counted() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        let recorder =
            Recorder::create(&path, &["firmware".into(), "gcs0".into()], WhenBehind::Drop)
                .expect("create");
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        let frame = Frame::encode(header, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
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
        for (topic, _) in STATIC_TOPICS {
            assert!(topics.contains(&topic), "{topic} missing");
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
}
