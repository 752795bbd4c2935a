//! Real-time HIL over a pty pair standing in for a USB serial line: 250 Hz with the link's bandwidth model
//! at 921600 baud (within the budget check), answered by a scripted board on the pty's master side.

#![cfg(unix)]

mod common;

use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use common::{iris_config, start};
use hil_server::ClockMode;
use hil_server::LinkBudget;
use mavlink::dialects::common::MavMessage;
use protocol::address::Address;
use protocol::frame::{Frame, FrameEncoder, FrameParser};
use protocol::link::{Link, LinkOptions};
use protocol::mapping;
use protocol::stats::LinkStats;
use serialport::{SerialPort, TTYPort};

const BAUD: u32 = 921_600;
const PERIOD_US: u64 = 4000;
/// HIL_SENSORs the board takes before it stops (two simulated seconds).
const SENSORS: usize = 500;

/// What the scripted board saw.
struct BoardLog {
    sensor_times: Vec<u64>,
    stats: Arc<LinkStats>,
}

/// A HITL board on the pty's master: reads the bench's frames, answers each HIL_SENSOR with motor outputs;
/// after [`SENSORS`] it hands over what it saw on `log` and goes on reading (not answering) until `stopped`,
/// so the bench's frames never back up in the pty while the server is being stopped.
fn board(mut master: TTYPort, log: mpsc::Sender<BoardLog>, stopped: &AtomicBool) {
    master
        .set_timeout(Duration::from_millis(100))
        .expect("timeout");
    let stats = Arc::new(LinkStats::new());
    let mut parser = FrameParser::new(stats.clone());
    let mut encoder = FrameEncoder::new(1, 1);
    let mut frames: Vec<Frame> = Vec::new();
    let mut sensor_times = Vec::new();
    let mut buf = [0u8; 4096];
    let mut idle_reads = 0;
    while sensor_times.len() < SENSORS {
        let n = match master.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => 0,
            Err(e) => panic!("pty read: {e}"),
        };
        idle_reads = if n == 0 { idle_reads + 1 } else { 0 };
        assert!(idle_reads < 200, "the bench stopped sending");
        parser.push(&buf[..n], &mut frames);
        for frame in frames.drain(..) {
            if let Some(MavMessage::HIL_SENSOR(sensor)) = frame.message {
                sensor_times.push(sensor.time_usec);
                let answer =
                    mapping::hil_actuator_controls(sensor.time_usec, &[0.2; 4], true, false);
                master
                    .write_all(&encoder.encode(&answer).raw)
                    .expect("pty write");
            }
        }
    }
    log.send(BoardLog {
        sensor_times,
        stats,
    })
    .expect("the test waits for the log");
    while !stopped.load(Ordering::Relaxed) {
        let _ = master.read(&mut buf);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn realtime_hil_over_a_pty_at_250_hz() {
    let mut config = iris_config();
    config.mode = ClockMode::Realtime;
    let budget = LinkBudget::new(&config, BAUD)
        .check()
        .expect("250 Hz fits 921600 baud");
    assert!(budget.outbound_bytes_per_s() < budget.line_bytes_per_s());

    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = slave.name().expect("pty slave path");
    drop(slave);
    let address: Address = format!("serial:{path}:{BAUD}")
        .parse()
        .expect("serial address");
    let options = LinkOptions {
        bandwidth_model: true,
        ..LinkOptions::default()
    };
    let link = Link::open(&address, &options).await.expect("pty opens");
    let server = start(config, link, Vec::new());
    let (log_tx, log_rx) = mpsc::channel();
    let stopped = Arc::new(AtomicBool::new(false));
    let board_stopped = Arc::clone(&stopped);
    let board = std::thread::spawn(move || board(master, log_tx, &board_stopped));
    let log = tokio::task::spawn_blocking(move || log_rx.recv().expect("the board's log"))
        .await
        .expect("waiting for the board");
    let summary = server.stop().await;
    stopped.store(true, Ordering::Relaxed);
    board.join().expect("board thread");

    // From the last fresh clock on, every HIL_SENSOR arrived, one period after the other.
    let start = log
        .sensor_times
        .iter()
        .rposition(|&t| t == PERIOD_US)
        .expect("a fresh clock");
    let run = &log.sensor_times[start..];
    assert!(
        run.len() > SENSORS / 2,
        "{} sensors after the fresh clock",
        run.len()
    );
    for pair in run.windows(2) {
        assert_eq!(
            pair[1],
            pair[0] + PERIOD_US,
            "HIL_SENSOR lost or repeated on the line"
        );
    }
    let board_stats = log.stats.snapshot();
    assert_eq!(board_stats.crc_errors, 0);
    assert_eq!(board_stats.seq_lost, 0);
    assert_eq!(board_stats.bytes_skipped, 0);

    let firmware = &summary.links[0];
    assert!(
        firmware.frames_in > 0,
        "the board's outputs reached the bench"
    );
    assert_eq!(firmware.stats.crc_errors, 0);
    assert_eq!(summary.faults.frames_unsent, 0);
    assert_eq!(summary.lockstep_answers, 0, "real time has no lockstep");
    assert!(
        summary.jitter.samples >= run.len() as u64,
        "every HIL_SENSOR was paced"
    );
}
