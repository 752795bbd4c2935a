//! MCAP recording (zstd chunks) and the live Foxglove view, on a thread of its own, so the simulation loop
//! never waits for the disk or a viewer. Each record is encoded once and handed to both: the file
//! (`--record`) and the viewers subscribed to its channel (`--foxglove`, [`crate::live`]), which see the same
//! channels, schemas and messages.
//!
//! Channels (log time = simulated ns since the server started, monotonic across fresh clocks; publish
//! time = wall-clock ns since the UNIX epoch). Foxglove's well-known schemas are protobuf, as the SDK gives
//! them; the JSON channels carry a JSON Schema derived from their record type (`hil_bench.*`), enums also
//! as numbers for plotting (`verdict_code`, `result_code`):
//!
//! | topic | encoding / schema | content |
//! |---|---|---|
//! | `/link/{link}/rx`, `/link/{link}/tx` | `mavlink`, no schema | raw frame bytes as received / sent (v1 or v2, signature included) |
//! | `/mavlink/{link}/{rx,tx}/{MESSAGE}` | `json`, no schema | `{"header": {…}, "message": {"type": "HEARTBEAT", …}}`: serde of `MavMessage`, one topic per message name; a forwarded frame's only under the link it arrived on; not for HIL_SENSOR, HIL_ACTUATOR_CONTROLS and the server's truth telemetry (see below) |
//! | `/truth` | `protobuf`, `foxglove.PoseInFrame` | vehicle pose, frame `ned` (position NED m, orientation FRD → NED) |
//! | `/truth/state` | `json`, `hil_bench.TruthState` | full ground truth: velocities, rates, rotor speeds, acceleration, wind |
//! | `/target` | `protobuf`, `foxglove.PoseInFrame` | the ground target's mark, frame `ned` |
//! | `/tf` | `protobuf`, `foxglove.FrameTransforms` | `world` (z up) → `ned` → `base_link` → `rotor_N`, every [`crate::scene::SCENE_PERIOD_NS`] |
//! | `/scene` | `protobuf`, `foxglove.SceneUpdate` | the airframe, rotors, thrust, ground target, trail and hold ([`crate::scene`]) |
//! | `/sensors/{imu,mag,baro,range,camera,gps}` | `json`, `hil_bench.Imu`, … | each sample as the firmware got it |
//! | `/motors` | `json`, `hil_bench.MotorRecord` | every HIL_ACTUATOR_CONTROLS received and what the server made of it |
//! | `/events` | `protobuf`, `foxglove.Log` | the server's reports (connects, timeouts, link loss, resets) |
//! | `/sim_control` | `json`, `hil_bench.SimControlRecord` | each sim-control command, its origin, result and reason |
//!
//! The file opens with metadata records ([`crate::config::RunMetadata`]): `run` (version, commit, command
//! line, seed, mode, speed, IMU rate, wind, gusts), `airframe` (path, name and the file's text) and, with
//! `--gains`, `gains` (path and text).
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
//! Records are JSON written by `serde` from typed structs, or protobuf by the SDK's message types, into one
//! reused buffer (not at all when the file is off and no viewer subscribes to the channel), compressed with
//! zstd level 1, the chunk compression the design names (LZ4 would take ≈ 17 % fewer recorder instructions for
//! files ≈ 1.5× larger: BENCHMARKS.md, F11). Values are written at f32 precision — what HIL_SENSOR and
//! HIL_ACTUATOR_CONTROLS carry, ≈ 7 significant digits of truth — and times and GPS coordinates at f64
//! (the Foxglove messages: f64, as their schemas have it).
//! The thread runs at nice [`RECORDER_NICE`], so the loop takes the core whenever it has work (F13).
//!
//! Layout, by job: this module is the queue and the thread ([`Recorder`], [`Outputs`], [`WhenBehind`]);
//! `topic` names the channels ([`Topic`], [`Direction`], [`link_topic`]) and gives their schemas, the SDK's
//! or derived from the record types of `format` (the JSON and the Foxglove messages the channels carry, and
//! what the server hands over: [`MotorRecord`], [`SimControlRecord`], [`Level`]); `writer` registers the
//! channels in the file and on the live server, steps the scene and writes each record to its own.

pub(crate) mod format;
mod topic;
mod writer;

use std::cell::Cell;
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;
use std::time::Duration;

use mavlink::MavHeader;
use mavlink::dialects::common::MavMessage;
use nalgebra::Vector3;
use protocol::frame::Frame;
use serde::{Deserialize, Serialize};
use vehicle_model::sensors::SensorFrame;
use vehicle_model::{Hold, Truth};

use crate::config::{ClockMode, Config};
use crate::live::LiveError;

pub use format::{Level, MotorRecord, SimControlRecord};
pub use topic::{Direction, Topic, link_topic};
use writer::WriterState;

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
/// costs loop time. The live server's thread runs at it too.
#[cfg(unix)]
pub(crate) fn lower_priority() {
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

/// Elsewhere the recording threads keep the loop's priority.
#[cfg(not(unix))]
pub(crate) fn lower_priority() {}

/// What the recording came to.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RecordSummary {
    /// The file; empty when the run was only served live.
    pub path: PathBuf,
    /// Where the run was served live to Foxglove, if it was.
    #[serde(default)]
    pub live: Option<SocketAddr>,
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
pub enum RecordError {
    /// The file cannot be created or written.
    #[error("cannot record to {}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The live server cannot start.
    #[error(transparent)]
    Live(#[from] LiveError),
    /// The recording thread cannot start.
    #[error("cannot start the recording thread: {0}")]
    Thread(String),
}

/// Where a run's records go: an MCAP file, a live Foxglove server, or both.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outputs {
    /// The MCAP file.
    pub file: Option<PathBuf>,
    /// Where to serve Foxglove viewers.
    pub live: Option<SocketAddr>,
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
        hold: Option<Hold>,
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
    /// The recorder of a run of `config`, to its `record` file and its `foxglove` live view; `None` when it
    /// has neither. `links` names the links (`firmware`, `gcs0`, …). A lockstep loop waits for a recorder
    /// that is behind, a real-time one drops records ([`WhenBehind`]).
    pub fn for_run(config: &Config, links: &[String]) -> Result<Option<Recorder>, RecordError> {
        let outputs = Outputs {
            file: config.record.clone(),
            live: config.foxglove,
        };
        if outputs.file.is_none() && outputs.live.is_none() {
            return Ok(None);
        }
        let when_behind = match config.mode {
            ClockMode::Lockstep => WhenBehind::Wait,
            ClockMode::Realtime => WhenBehind::Drop,
        };
        Self::start(config, &outputs, links, when_behind).map(Some)
    }

    /// Creates the file, starts the live server and the recording thread, and writes the metadata of
    /// `config` (its airframe draws the scene).
    pub fn start(
        config: &Config,
        outputs: &Outputs,
        links: &[String],
        when_behind: WhenBehind,
    ) -> Result<Recorder, RecordError> {
        Self::with_queue(config, outputs, links, when_behind, QUEUE_ITEMS)
    }

    /// [`Recorder::start`] with a queue of `queue_items` records.
    fn with_queue(
        config: &Config,
        outputs: &Outputs,
        links: &[String],
        when_behind: WhenBehind,
        queue_items: usize,
    ) -> Result<Recorder, RecordError> {
        let (tx, rx) = mpsc::sync_channel(queue_items);
        let (started_tx, started_rx) = mpsc::sync_channel(1);
        let (config, outputs, links) = (config.clone(), outputs.clone(), links.to_vec());
        // The writer is made on its thread: the live server it may start must be stopped off async code,
        // where the thread ends.
        let thread = std::thread::Builder::new()
            .name("mcap-recorder".into())
            .spawn(move || {
                lower_priority();
                let mut state = match WriterState::new(&config, &outputs, &links) {
                    Ok(state) => {
                        let _ = started_tx.send(Ok(()));
                        state
                    }
                    Err(e) => {
                        let _ = started_tx.send(Err(e));
                        return RecordSummary::default();
                    }
                };
                state.run(rx);
                state.finish()
            })
            .map_err(|e| RecordError::Thread(cause(&e)))?;
        match started_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err(RecordError::Thread("it ended before it started".into())),
        }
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

    /// Ground truth, the mark's position and the hand's hold, if it holds the vehicle.
    pub fn truth(
        &self,
        log_ns: u64,
        truth: &Truth,
        target_ned_m: &Vector3<f64>,
        hold: Option<&Hold>,
    ) {
        self.send(Item::Truth {
            log_ns,
            truth: *truth,
            target_ned_m: *target_ned_m,
            hold: hold.copied(),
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

/// A recorder of the shipped Iris-like airframe's run to `path` only (tests).
#[cfg(test)]
pub(crate) fn to_file(
    path: &std::path::Path,
    links: &[String],
    when_behind: WhenBehind,
) -> Result<Recorder, RecordError> {
    let outputs = Outputs {
        file: Some(path.to_owned()),
        live: None,
    };
    Recorder::start(
        &crate::test_support::iris_config(),
        &outputs,
        links,
        when_behind,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::first_recorded_text;

    #[test]
    fn a_received_text_that_is_not_utf8_is_recorded_without_failing_the_recording() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        let recorder = to_file(&path, &["gcs0".into()], WhenBehind::Wait).expect("create");
        let text = mavlink::dialects::common::STATUSTEXT_DATA {
            text: [0xFF; 50].into(),
            ..Default::default()
        };
        let frame = Frame::encode(MavHeader::default(), &MavMessage::STATUSTEXT(text));
        recorder.frame(1, 0, Direction::Rx, &frame, true);
        let summary = recorder.finish();
        assert_eq!(summary.error, None);
        assert_eq!(summary.channels["/mavlink/gcs0/rx/STATUSTEXT"], 1);
        let text = first_recorded_text(&path, "/mavlink/gcs0/rx/STATUSTEXT");
        assert!(text.contains("unserialisable"), "{text}");
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn a_full_disk_is_said_as_such() {
        // /dev/full opens and refuses every write with ENOSPC: at the first write, whenever it comes.
        let error = match to_file(std::path::Path::new("/dev/full"), &[], WhenBehind::Drop) {
            Err(error) => error.to_string(),
            Ok(recorder) => {
                recorder.event(1, Level::Info, "lost");
                recorder.finish().error.expect("the writes failed")
            }
        };
        assert!(error.contains("No space left on device"), "{error}");
    }

    #[test]
    fn the_queue_is_bounded_in_memory() {
        // What the queue itself holds; frames add their raw bytes (at most 280) and decoded messages.
        let bytes = QUEUE_ITEMS * std::mem::size_of::<Item>();
        assert!(bytes <= 4 << 20, "{bytes} bytes");
    }

    /// Records `sent` events through a one-record queue.
    fn through_a_tiny_queue(when_behind: WhenBehind, sent: u64) -> RecordSummary {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("run.mcap");
        let outputs = Outputs {
            file: Some(path),
            live: None,
        };
        let config = crate::test_support::iris_config();
        let recorder =
            Recorder::with_queue(&config, &outputs, &["firmware".into()], when_behind, 1)
                .expect("create");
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
            to_file(&dir.path().join("run.mcap"), &[], WhenBehind::Drop).expect("create");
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
}
