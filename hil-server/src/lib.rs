//! # hil-server
//!
//! The hardware-in-the-loop simulator: it simulates the airframe and its sensors (vehicle-model) for
//! flight firmware over MAVLink (protocol) — real PX4 in SITL over TCP 4560 (lockstep) or HITL over
//! serial (real time), or the bench's reference firmware over UDP — routes ground-station traffic,
//! takes sim-control commands, and records everything to MCAP. It contains no physics and no control
//! math: it schedules them and moves messages.
//!
//! ## Layout
//! The modules are private; what the binary, the tests and the benchmarks use is re-exported here.
//! - `config`: flags and `--config FILE.toml` (same keys), validated into [`Config`] and [`Settings`];
//!   [`ClockMode`] (lockstep or real time); the run's metadata records (version, commit, seed, airframe
//!   and gains files).
//! - `clock`: [`Speed`], the pacer mapping simulated time to wall deadlines, the alarm, send-jitter stats
//!   ([`JitterSnapshot`]).
//! - `sim`: the simulation — vehicle, sensor suite and ground target on the simulated clock (IMU at
//!   `--imu-hz`, magnetometer ~100 Hz, barometer ~50 Hz, ultrasonic 10 Hz, camera 25 Hz, GPS when enabled;
//!   physics substeps ≤ [`PHYSICS_MAX_STEP_S`]), holds and perturbations, and a reset of any step that is
//!   not finite.
//! - `router`: which frames go to the firmware, to the ground stations, or to the simulator itself.
//! - `control`: sim-control commands carried out, and the COMMAND_ACK result of each.
//! - `failure`: MAV_CMD_INJECT_FAILURE realised on the sensor samples and the motor commands.
//! - `link_fault`: latency and loss added on the firmware link (sim control LINK_FAULT), at the server's
//!   send and receive edge, counted apart from the link's own losses.
//! - `publish`: the simulator's own telemetry to ground stations (truth, motors received, statistics).
//! - `record`: the MCAP recorder and the live view's publisher: its queue and thread, its channels
//!   ([`Topic`]) with Foxglove's well-known schemas or schemas derived from the record types, the run's
//!   metadata, and the writing of each record, once, to the file and to the live viewers.
//! - `scene`: the 3D scene of the run (frame tree and entities: the airframe from its file, rotors
//!   turning, thrust, the ground target, the trail, the hand's hold), stepped by the recorder.
//! - `live`: the Foxglove WebSocket server (`--foxglove`) on a runtime of its own; slow viewers lose
//!   messages, never loop time.
//! - `budget`: the serial link budget check ([`LinkBudget`]).
//! - `stepper`: the lockstep and real-time rules as a pure state machine (freewheel start, one IMU period
//!   per answer, timeouts and resends, duplicate and stale answers, reconnects, real-time pacing), events
//!   in, actions and deadlines out, tested without sockets.
//! - `server`: [`run`], the loop that drives the stepper: links, sending, routing, sim control,
//!   publishing, recording (one hand-over point to the recorder); the firmware link's peer policy
//!   ([`FIRMWARE_PEERS`]); the last guard against non-finite steps; yielding at any speed.
//! - `summary`: the exit [`ServerSummary`].
//!
//! The binary (`src/main.rs`) parses the command line, opens the links, checks the serial budget and
//! calls [`run`] with SIGINT/SIGTERM as the shutdown future; tests pass links opened on port 0 or made with
//! `protocol::Link::pair()` and a future of their own.
//!
//! ## Sim control
//! COMMAND_LONG to system 1, component 51 ([`protocol::ids::SIM_COMPONENT_ID`]), from a ground-station
//! link only (from the firmware link: DENIED, except MAV_CMD_INJECT_FAILURE, which [`failure`] realises
//! from either side: a firmware passes on what a ground station asked of it). Each is answered with
//! COMMAND_ACK for the same command: ACCEPTED, DENIED (a parameter outside the range the model supports,
//! `vehicle_model::limits` — the STATUSTEXT names the parameter and the range — or an action impossible now)
//! or UNSUPPORTED (not a simulator command, also one whose id the common dialect lacks: read from the raw
//! payload); every refusal comes with a STATUSTEXT saying why. COMMAND_INT to component 51 is answered
//! COMMAND_LONG_ONLY. SET_MESSAGE_INTERVAL (511) sets the truth's interval (param1 115) and how often the
//! firmware's HIL_ACTUATOR_CONTROLS are forwarded to ground stations (param1 93; never by default).
//!
//! | id | MAV_CMD | command | param1 | param2 | param3 | param4 |
//! |---|---|---|---|---|---|---|
//! | 31010 | `MAV_CMD_USER_1` | HOLD_ATTITUDE: hold the vehicle where it is, attitude offset from the current one (a hand tilting it) | roll offset deg | pitch offset deg | yaw offset deg | duration s (0 = until released) |
//! | 31011 | `MAV_CMD_USER_2` | DISPLACE: move it by an offset, keeping attitude (refused below the floor) | north m | east m | up m | hold s (0 = teleport, then free) |
//! | 31012 | `MAV_CMD_USER_3` | RELEASE: end any hold | — | — | — | — |
//! | 31013 | `MAV_CMD_USER_4` | RESET: vehicle landed at the origin, at rest; the clock goes on | — | — | — | — |
//! | 31014 | `MAV_CMD_USER_5` | PAUSE: freeze simulated time (lockstep only: the firmware waits; refused in real time) | 1 = pause, 0 = resume | — | — | — |
//! | 31000 | `MAV_CMD_WAYPOINT_USER_1` | WIND: mean wind and gusts | north m/s | east m/s | down m/s | gust σ m/s |
//! | 31001 | `MAV_CMD_WAYPOINT_USER_2` | TARGET: start or stop the ground target, optionally a new path from where it stands | 1 = start, 0 = stop | path: 0 parked, 1 line, 2 circle, NaN = keep | speed m/s, NaN = keep | — |
//! | 31002 | `MAV_CMD_WAYPOINT_USER_3` | LINK_FAULT: latency and loss on the firmware link until set again (`link_fault`; a lost HIL_SENSOR or answer is resent after the answer timeout, as any loss) | latency ms (0–10 000) | loss fraction (0–1) | 0 both ways, 1 to the firmware, 2 from it | — |
//!
//! Line paths use the configured `target-heading-deg`, circles `target-radius-m` around `target-at`.
//!
//! ## What else the firmware gets
//! HIL_SENSOR every IMU period (mag and baro bits only on fresh samples, bit 31 after a reset or
//! teleport), DISTANCE_SENSOR at the rangefinder rate, LANDING_TARGET for each camera sighting of the mark
//! relative to the image (PX4's form: angles and size, no position; stamped with the capture time; also as
//! VISION_POSITION_ESTIMATE with `--vision-position`), HIL_GPS (10 Hz, on unless `--indoor`), BATTERY_STATUS
//! (5 Hz, the plant's pack as a power module reads it: per-cell voltages, current, charge drawn and left;
//! from component 51, which PX4's MAVLink receiver takes as an external battery; the pack is full again on
//! a fresh clock, not on RESET), HEARTBEAT from
//! component 51 (every cycle until the firmware first answers, then 1 Hz), and HIL_STATE_QUATERNION at the
//! interval the firmware asks for with SET_MESSAGE_INTERVAL (PX4 asks for 5000 µs). The home (GPS,
//! barometer, World Magnetic Model field) is PX4's default unless `--home` or `PX4_HOME_LAT/LON/ALT` move it.
//! Each message field by field against PX4's handlers: the repository's `docs/px4-contract.md`.
//!
//! ## What the ground stations get
//! All non-HIL firmware traffic, unchanged (HIL_ACTUATOR_CONTROLS only at the interval a ground station sets
//! with SET_MESSAGE_INTERVAL 93 to component 51: none by default), leaving with the server's next own
//! frames (the truth, every 20 ms simulated unless a ground station sets another interval, and the 1 Hz
//! heartbeat: one datagram per truth period, not one per cycle, at max speed); and from component 51 what
//! [`publish`] lists: HEARTBEAT, truth (HIL_STATE_QUATERNION, DEBUG_VECT `truth_pos` / `target_pos`),
//! SERVO_OUTPUT_RAW of the motor commands applied, the camera's sightings (the LANDING_TARGET the firmware
//! gets: a ground station flying a firmware without a camera, PX4, plays the off-board vision computer with
//! them), NAMED_VALUE_FLOAT statistics, SYSTEM_TIME, and every server report as STATUSTEXT.
//! Ground-station traffic not addressed to component 51 goes to the firmware.

mod budget;
mod clock;
mod config;
mod control;
mod failure;
mod link_fault;
mod live;
mod publish;
mod record;
mod router;
mod scene;
mod server;
mod sim;
mod stepper;
mod summary;

pub use budget::{BudgetItem, LinkBudget, OverBudget};
pub use clock::{JitterSnapshot, MAX_SPEED, MIN_SPEED, Speed, SpeedError};
pub use config::{
    BUILD_COMMIT, Cli, ClockMode, Config, ConfigError, Settings, TargetKind, TargetSetup,
    shell_words,
};
pub use failure::Failures;
pub use link_fault::LinkFaultCounts;
pub use record::{
    Direction as FrameDirection, RecordError, RecordSummary, Topic, ZSTD_LEVEL, link_topic,
};
pub use router::HIL_STATE_QUATERNION_ID;
pub use server::{FIRMWARE_PEERS, ServerError, run};
pub use sim::PHYSICS_MAX_STEP_S;
pub use summary::{Faults, LinkSummary, ServerSummary};

#[cfg(test)]
mod test_support {
    use std::path::{Path, PathBuf};

    use vehicle_model::Airframe;

    use crate::config::{Config, DEFAULT_AIRFRAME};

    /// The data of every message on `topic` in the MCAP recording at `path`, in order.
    fn recorded(path: &Path, topic: &str) -> Vec<Vec<u8>> {
        let bytes = std::fs::read(path).expect("read the recording back");
        mcap::MessageStream::new(&bytes)
            .expect("an MCAP stream")
            .map(|m| m.expect("a message"))
            .filter(|m| m.channel.topic == topic)
            .map(|m| m.data.to_vec())
            .collect()
    }

    /// The first message on `topic` in the MCAP recording at `path`, as text.
    pub fn first_recorded_text(path: &Path, topic: &str) -> String {
        let first = recorded(path, topic).into_iter().next();
        String::from_utf8(first.unwrap_or_else(|| panic!("no {topic} message"))).expect("utf-8")
    }

    /// The shipped Iris-like airframe with the default settings.
    pub fn iris_config() -> Config {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(DEFAULT_AIRFRAME);
        Config::new(Airframe::load(&path).expect("fixtures/airframes/iris-x.toml loads"))
    }

    /// Waits until every thread of this process named `name` shows `expected` through `read` (given the
    /// thread's `/proc/<tid>`; Linux), for at most 10 s: threads of tests running alongside may have just
    /// started. Otherwise the values seen.
    pub fn own_threads_come_to(
        name: &str,
        expected: &str,
        read: impl Fn(&Path) -> Option<String>,
    ) -> Result<(), String> {
        let mut seen = Vec::new();
        for _ in 0..1000 {
            seen = own_threads_named(name)
                .iter()
                .filter_map(|thread| read(thread))
                .collect();
            if !seen.is_empty() && seen.iter().all(|value| value == expected) {
                return Ok(());
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        Err(format!("{name} threads: {seen:?}, expected {expected:?}"))
    }

    /// The `/proc` directories (`/proc/<tid>`) of this process's threads named `name` (Linux).
    fn own_threads_named(name: &str) -> Vec<PathBuf> {
        std::fs::read_dir("/proc/self/task")
            .expect("/proc/self/task")
            .filter_map(|task| {
                let task = task.ok()?;
                let comm = std::fs::read_to_string(task.path().join("comm")).ok()?;
                (comm.trim_end() == name).then(|| Path::new("/proc").join(task.file_name()))
            })
            .collect()
    }
}
