//! Property tests of the frame parser: a stream of valid frames mixed with garbage, truncated frames,
//! corrupt CRCs and bogus lengths never panics, counts each fault in the right counter and recovers every
//! valid frame the corruption did not overlap — in any chunking.
//!
//! The long mode runs a million cases (or `PROTOCOL_PROPTEST_CASES`):
//! `cargo test -p protocol --release --test parser_props -- --ignored`.
//!
//! What "did not overlap" means here: garbage holds no start byte, and a corrupted frame holds none after its
//! own (a start byte inside a fault would begin a candidate the fault's author did not intend); truncation
//! keeps the header whole, so the message id stays known and its CRC is checked. A truncated or
//! mis-lengthed frame still claims bytes that follow it; the rare case (1 in 65 536) where those bytes
//! happen to complete a correct CRC is discarded, as no parser could tell it from a real frame.
//!
//! A frame with an unknown message id cannot be checked, so the parser believes it only where the next frame
//! visibly starts (a start byte follows it); followed by garbage or by the stream's end it is a false start and
//! its bytes are skipped. Such a rejected frame must hold no start byte after its first, for the same reason
//! as a fault.

use std::collections::HashMap;
use std::sync::Arc;

use mavlink::{MAVLinkV1MessageRaw, MavHeader, Message};
use proptest::prelude::*;
use protocol::common::{
    COMMAND_LONG_DATA, HIL_ACTUATOR_CONTROLS_DATA, HIL_SENSOR_DATA, HilActuatorControlsFlags,
    HilSensorUpdatedFlags, MavCmd, MavMessage, MavModeFlag,
};
use protocol::frame::{IFLAG_SIGNED, SIGNATURE_LEN, STX_V1, STX_V2};
use protocol::mapping::{self, HeartbeatKind};
use protocol::{Frame, FrameParser, LinkStats};

/// Two senders, like the simulator and a ground station.
const SOURCES: [(u32, u8); 2] = [(1, 51), (255, 190)];

/// Enough start-byte-free bytes at the end to complete any pending candidate (longest unsigned frame: 269).
const TAIL: usize = 300;

#[derive(Debug, Clone)]
enum Valid {
    Message(MavMessage),
    V1Heartbeat,
    Signed(MavMessage, [u8; SIGNATURE_LEN]),
    UnknownId(u32, Vec<u8>),
    BadEnum,
}

#[derive(Debug, Clone)]
enum Fault {
    CorruptCrc(MavMessage, u8),
    Truncated(MavMessage, usize),
    BogusLength(MavMessage, u8),
}

#[derive(Debug, Clone)]
enum Piece {
    Valid(usize, Valid),
    Fault(usize, Fault),
    Garbage(Vec<u8>),
}

fn message() -> impl Strategy<Value = MavMessage> {
    let f = || -1000.0f32..1000.0;
    prop_oneof![
        Just(mapping::heartbeat(HeartbeatKind::Simulator)),
        (any::<u64>(), f(), f(), f(), f(), 0u32..0x2000, any::<u8>()).prop_map(
            |(t, a, b, c, d, fields, id)| {
                MavMessage::HIL_SENSOR(HIL_SENSOR_DATA {
                    time_usec: t,
                    xacc: a,
                    zacc: b,
                    ygyro: c,
                    abs_pressure: d,
                    fields_updated: HilSensorUpdatedFlags::from_bits_retain(fields),
                    id,
                    ..HIL_SENSOR_DATA::DEFAULT
                })
            }
        ),
        (
            any::<u64>(),
            prop::array::uniform4(0.0f32..1.0),
            any::<bool>()
        )
            .prop_map(|(t, m, armed)| {
                let mut controls = [0.0; 16];
                controls[..4].copy_from_slice(&m);
                MavMessage::HIL_ACTUATOR_CONTROLS(HIL_ACTUATOR_CONTROLS_DATA {
                    time_usec: t,
                    controls,
                    mode: if armed {
                        MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                    } else {
                        MavModeFlag::empty()
                    },
                    flags: HilActuatorControlsFlags::HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP,
                })
            }),
        (f(), f(), 0u8..3).prop_map(|(p1, p2, which)| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p1,
                param2: p2,
                command: [
                    MavCmd::MAV_CMD_USER_1,
                    MavCmd::MAV_CMD_USER_3,
                    MavCmd::MAV_CMD_WAYPOINT_USER_2,
                ][usize::from(which)],
                target_system: 1,
                target_component: 51,
                ..COMMAND_LONG_DATA::DEFAULT
            })
        }),
    ]
}

fn no_stx() -> impl Strategy<Value = u8> {
    any::<u8>().prop_map(|b| {
        if b == STX_V1 || b == STX_V2 {
            b & 0x0F
        } else {
            b
        }
    })
}

fn unknown_id() -> impl Strategy<Value = u32> {
    (0u32..0x00FF_FFFF).prop_filter("not in the common dialect", |id| {
        MavMessage::default_message_from_id(*id).is_none()
            && id.to_le_bytes()[..3]
                .iter()
                .all(|b| *b != STX_V1 && *b != STX_V2)
    })
}

fn piece() -> impl Strategy<Value = Piece> {
    let source = 0usize..SOURCES.len();
    prop_oneof![
        4 => (source.clone(), message()).prop_map(|(s, m)| Piece::Valid(s, Valid::Message(m))),
        1 => source.clone().prop_map(|s| Piece::Valid(s, Valid::V1Heartbeat)),
        1 => (source.clone(), message(), any::<[u8; SIGNATURE_LEN]>())
            .prop_map(|(s, m, sig)| Piece::Valid(s, Valid::Signed(m, sig))),
        1 => (source.clone(), unknown_id(), prop::collection::vec(any::<u8>(), 1..40))
            .prop_map(|(s, id, payload)| Piece::Valid(s, Valid::UnknownId(id, payload))),
        1 => source.clone().prop_map(|s| Piece::Valid(s, Valid::BadEnum)),
        2 => (source.clone(), message(), 1u8..=255).prop_map(|(s, m, x)| Piece::Fault(s, Fault::CorruptCrc(m, x))),
        2 => (source.clone(), message(), any::<prop::sample::Index>())
            .prop_map(|(s, m, i)| Piece::Fault(s, Fault::Truncated(m, i.index(1 << 16)))),
        2 => (source.clone(), message(), no_stx()).prop_map(|(s, m, l)| Piece::Fault(s, Fault::BogusLength(m, l))),
        3 => prop::collection::vec(no_stx(), 1..40).prop_map(Piece::Garbage),
    ]
}

/// Replaces start bytes after the first with harmless ones (a fault must not forge a new frame start).
fn sanitise(bytes: &mut [u8]) {
    for b in &mut bytes[1..] {
        if *b == STX_V1 || *b == STX_V2 {
            *b &= 0x0F;
        }
    }
}

fn set_crc(raw: &mut [u8], msg_id: u32) {
    let end = raw.len();
    let crc = mavlink::calculate_crc(&raw[1..end - 2], MavMessage::extra_crc(msg_id));
    raw[end - 2..].copy_from_slice(&crc.to_le_bytes());
}

fn crc_ok(raw: &[u8], msg_id: u32) -> bool {
    let end = raw.len();
    mavlink::calculate_crc(&raw[1..end - 2], MavMessage::extra_crc(msg_id)).to_le_bytes()
        == raw[end - 2..]
}

/// What the parser must make of the stream.
#[derive(Debug, Default)]
struct Expected {
    delivered: Vec<Vec<u8>>,
    accepted_bytes: usize,
    crc_errors: u64,
    unknown: u64,
    signed: u64,
    decode_errors: u64,
    seq_lost: u64,
    /// (offset, msg id) of faults whose claimed length runs past their bytes.
    overhanging: Vec<(usize, u32)>,
    /// A rejected unknown-id frame holds a start byte after its first (the case is discarded).
    forged_start: bool,
}

/// True when the piece's bytes begin with a start byte (every frame, valid or faulty, does).
fn starts_a_frame(piece: Option<&Piece>) -> bool {
    matches!(piece, Some(Piece::Valid(..) | Piece::Fault(..)))
}

fn build(pieces: &[Piece]) -> (Vec<u8>, Expected) {
    let mut stream = Vec::new();
    let mut expected = Expected::default();
    let mut next_seq = [0u8; SOURCES.len()];
    let mut last_accepted: HashMap<usize, u8> = HashMap::new();
    for (index, piece) in pieces.iter().enumerate() {
        let mut header_of = |s: usize| {
            let (system_id, component_id) = SOURCES[s];
            let header = MavHeader {
                system_id,
                component_id,
                sequence: next_seq[s],
            };
            next_seq[s] = next_seq[s].wrapping_add(1);
            header
        };
        match piece {
            Piece::Garbage(bytes) => stream.extend(bytes),
            Piece::Valid(s, valid) => {
                let header = header_of(*s);
                let heartbeat = mapping::heartbeat(HeartbeatKind::GroundStation);
                let (raw, delivered) = match valid {
                    Valid::Message(m) => (Frame::encode(header, m).raw.to_vec(), true),
                    Valid::V1Heartbeat => {
                        let mut raw = MAVLinkV1MessageRaw::new();
                        raw.serialize_message(header, &heartbeat);
                        (raw.raw_bytes().to_vec(), true)
                    }
                    Valid::Signed(m, signature) => {
                        let mut raw = Frame::encode(header, m).raw.to_vec();
                        raw[2] |= IFLAG_SIGNED;
                        set_crc(&mut raw, m.message_id());
                        raw.extend(signature);
                        expected.signed += 1;
                        (raw, false)
                    }
                    Valid::UnknownId(id, payload) => {
                        let mut raw = vec![STX_V2, payload.len() as u8, 0, 0, header.sequence];
                        raw.extend([header.system_id as u8, header.component_id]);
                        raw.extend(&id.to_le_bytes()[..3]);
                        raw.extend(payload);
                        raw.extend([0x12, 0x34]); // cannot be checked without CRC_EXTRA
                        if !starts_a_frame(pieces.get(index + 1)) {
                            // A false start: skipped, as if it were garbage.
                            expected.forged_start |=
                                raw[1..].iter().any(|b| *b == STX_V1 || *b == STX_V2);
                            stream.extend(raw);
                            continue;
                        }
                        expected.unknown += 1;
                        (raw, true)
                    }
                    Valid::BadEnum => {
                        let mut raw = Frame::encode(header, &heartbeat).raw.to_vec();
                        raw[14] = 200; // HEARTBEAT.type: no such MAV_TYPE
                        set_crc(&mut raw, 0);
                        expected.decode_errors += 1;
                        (raw, true)
                    }
                };
                if let Some(last) = last_accepted.insert(*s, header.sequence) {
                    let lost = header.sequence.wrapping_sub(last).wrapping_sub(1);
                    if lost != u8::MAX {
                        expected.seq_lost += u64::from(lost);
                    }
                }
                expected.accepted_bytes += raw.len();
                if delivered {
                    expected.delivered.push(raw.clone());
                }
                stream.extend(raw);
            }
            Piece::Fault(s, fault) => {
                let header = header_of(*s);
                expected.crc_errors += 1;
                let offset = stream.len();
                let (mut raw, msg_id) = match fault {
                    Fault::CorruptCrc(m, _) | Fault::Truncated(m, _) | Fault::BogusLength(m, _) => {
                        (Frame::encode(header, m).raw.to_vec(), m.message_id())
                    }
                };
                match fault {
                    Fault::CorruptCrc(_, flip) => {
                        sanitise(&mut raw);
                        let end = raw.len();
                        raw[end - 1] ^= flip;
                        sanitise(&mut raw);
                        if crc_ok(&raw, msg_id) {
                            raw[end - 2] ^= 0x01;
                            sanitise(&mut raw);
                            if crc_ok(&raw, msg_id) {
                                raw[end - 2] ^= 0x03;
                            }
                        }
                        assert!(!crc_ok(&raw, msg_id));
                    }
                    Fault::Truncated(_, cut) => {
                        let keep = 10 + cut % (raw.len() - 10); // whole header, at least one byte short
                        raw.truncate(keep);
                        sanitise(&mut raw);
                        expected.overhanging.push((offset, msg_id));
                    }
                    Fault::BogusLength(_, len) => {
                        let real = raw[1];
                        raw[1] = if *len == real {
                            len.wrapping_add(1) & 0x7F
                        } else {
                            *len
                        };
                        sanitise(&mut raw);
                        expected.overhanging.push((offset, msg_id));
                    }
                }
                stream.extend(raw);
            }
        }
    }
    stream.extend(std::iter::repeat_n(0x55, TAIL));
    (stream, expected)
}

/// True when a fault's claimed frame happens to carry a correct CRC over the bytes that follow it.
fn accidental_frame(stream: &[u8], offset: usize, msg_id: u32) -> bool {
    let total = 12 + usize::from(stream[offset + 1]);
    offset + total <= stream.len() && crc_ok(&stream[offset..offset + total], msg_id)
}

fn check_stream(pieces: &[Piece], chunks: &[usize]) -> Result<(), TestCaseError> {
    let (stream, expected) = build(pieces);
    prop_assume!(!expected.forged_start);
    prop_assume!(
        !expected
            .overhanging
            .iter()
            .any(|(o, id)| accidental_frame(&stream, *o, *id))
    );
    let stats = Arc::new(LinkStats::new());
    let mut parser = FrameParser::new(stats.clone());
    let mut out = Vec::new();
    let mut rest = &stream[..];
    let mut sizes = chunks.iter().cycle();
    while !rest.is_empty() {
        let n = (*sizes.next().unwrap()).clamp(1, rest.len());
        parser.push(&rest[..n], &mut out);
        rest = &rest[n..];
    }
    let delivered: Vec<&[u8]> = out.iter().map(|f| &*f.raw).collect();
    let wanted: Vec<&[u8]> = expected.delivered.iter().map(Vec::as_slice).collect();
    prop_assert_eq!(
        delivered,
        wanted,
        "every valid frame, in order, byte for byte"
    );
    let s = stats.snapshot();
    prop_assert_eq!(s.bytes_in, stream.len() as u64);
    prop_assert_eq!(s.frames_in, expected.delivered.len() as u64);
    prop_assert_eq!(s.crc_errors, expected.crc_errors);
    prop_assert_eq!(s.unknown_msg_ids, expected.unknown);
    prop_assert_eq!(s.signed_frames, expected.signed);
    prop_assert_eq!(s.decode_errors, expected.decode_errors);
    prop_assert_eq!(s.seq_lost, expected.seq_lost);
    prop_assert_eq!(
        s.bytes_skipped,
        (stream.len() - expected.accepted_bytes) as u64
    );
    prop_assert_eq!(parser.pending(), 0);
    Ok(())
}

/// Pure noise, start bytes included: never panics, and every byte is accounted for.
fn check_noise(bytes: &[u8], chunks: &[usize]) -> Result<(), TestCaseError> {
    let stats = Arc::new(LinkStats::new());
    let mut parser = FrameParser::new(stats.clone());
    let mut out = Vec::new();
    let mut rest = bytes;
    let mut sizes = chunks.iter().cycle();
    while !rest.is_empty() {
        let n = (*sizes.next().unwrap()).clamp(1, rest.len());
        parser.push(&rest[..n], &mut out);
        rest = &rest[n..];
    }
    let s = stats.snapshot();
    let accepted: usize = out.iter().map(|f| f.raw.len()).sum();
    // Signed frames are consumed without being delivered, so they may account for the difference.
    prop_assert!(s.bytes_skipped as usize + accepted + parser.pending() <= bytes.len());
    if s.signed_frames == 0 {
        prop_assert_eq!(
            s.bytes_skipped as usize + accepted + parser.pending(),
            bytes.len()
        );
    }
    Ok(())
}

fn pieces() -> impl Strategy<Value = Vec<Piece>> {
    prop::collection::vec(piece(), 0..40)
}

fn chunks() -> impl Strategy<Value = Vec<usize>> {
    prop::collection::vec(1usize..300, 1..8)
}

fn noise() -> impl Strategy<Value = Vec<u8>> {
    // Start bytes are common here, so bogus lengths and false starts are everywhere.
    prop::collection::vec(
        prop_oneof![3 => any::<u8>(), 1 => Just(STX_V2), 1 => Just(STX_V1)],
        0..2000,
    )
}

fn long_cases() -> u32 {
    std::env::var("PROTOCOL_PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn valid_frames_survive_faults_and_every_fault_is_counted(pieces in pieces(), chunks in chunks()) {
        check_stream(&pieces, &chunks)?;
    }

    #[test]
    fn noise_never_panics_and_every_byte_is_accounted_for(bytes in noise(), chunks in chunks()) {
        check_noise(&bytes, &chunks)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: long_cases(), max_global_rejects: 1_000_000, ..ProptestConfig::default() })]

    #[test]
    #[ignore = "long mode: millions of cases; run with --ignored (ideally --release)"]
    fn long_valid_frames_survive_faults(pieces in pieces(), chunks in chunks()) {
        check_stream(&pieces, &chunks)?;
    }

    #[test]
    #[ignore = "long mode: millions of cases; run with --ignored (ideally --release)"]
    fn long_noise_never_panics(bytes in noise(), chunks in chunks()) {
        check_noise(&bytes, &chunks)?;
    }
}
