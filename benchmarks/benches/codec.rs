//! Codec micro-benchmarks: HIL_SENSOR as the server sends it (model samples → message → MAVLink 2 frame) and
//! as the firmware reads it (bytes → frame → message → model samples), and the round trip of both — the
//! figure compared with pymavlink's encode + decode.

use std::hint::black_box;
use std::sync::Arc;

use benchmarks::frames;
use protocol::MavMessage;
use protocol::frame::{Frame, FrameEncoder, FrameParser};
use protocol::ids::{SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::mapping;
use protocol::stats::LinkStats;

fn main() {
    divan::main();
}

/// Model samples → HIL_SENSOR → frame bytes.
#[divan::bench]
fn hil_sensor_encode(bencher: divan::Bencher) {
    let mut encoder = FrameEncoder::new(SIM_SYSTEM_ID, SIM_COMPONENT_ID);
    let (imu, mag, baro) = (frames::imu(1.0), frames::mag(1.0), frames::baro(1.0));
    bencher.bench_local(|| {
        let message = mapping::hil_sensor(
            black_box(1_000_000),
            &imu,
            Some(&mag),
            Some(&baro),
            0,
            false,
        );
        encoder.encode(&message)
    });
}

/// Frame bytes → HIL_SENSOR → model samples.
#[divan::bench]
fn hil_sensor_decode(bencher: divan::Bencher) {
    let raw = Frame::encode(frames::simulator_header(7), &frames::hil_sensor(1_000_000)).raw;
    let mut parser = FrameParser::new(Arc::new(LinkStats::new()));
    let mut out = Vec::with_capacity(1);
    bencher.bench_local(|| {
        parser.push(black_box(&raw), &mut out);
        let frame = out.pop().expect("one frame");
        match frame.message {
            Some(MavMessage::HIL_SENSOR(data)) => mapping::read_hil_sensor(&data),
            _ => unreachable!("a HIL_SENSOR frame"),
        }
    });
}

/// Encode then decode one HIL_SENSOR (the pymavlink comparison: `hil_sensor_encode().pack()` + `parse_char`).
#[divan::bench]
fn hil_sensor_round_trip(bencher: divan::Bencher) {
    let mut codec = frames::RoundTrip::new();
    bencher.bench_local(|| codec.run(black_box(1_000_000)));
}

/// HIL_ACTUATOR_CONTROLS decode as the server reads the answer.
#[divan::bench]
fn actuator_controls_decode(bencher: divan::Bencher) {
    let raw = Frame::encode(
        frames::firmware_header(3),
        &frames::actuator_controls(1_000_000, &frames::HOVER_COMMANDS),
    )
    .raw;
    let mut parser = FrameParser::new(Arc::new(LinkStats::new()));
    let mut out = Vec::with_capacity(1);
    bencher.bench_local(|| {
        parser.push(black_box(&raw), &mut out);
        match out.pop().and_then(|f| f.message) {
            Some(MavMessage::HIL_ACTUATOR_CONTROLS(data)) => mapping::read_actuator_controls(&data),
            _ => unreachable!("a HIL_ACTUATOR_CONTROLS frame"),
        }
    });
}
