//! MAVLink frames on the wire: [`Frame`], the encoder ([`Frame::encode`], [`FrameEncoder`]) and a byte-stream
//! parser ([`FrameParser`]) that counts every fault.
//!
//! The parser reads raw bytes itself instead of using the `mavlink` crate's reader, which drops CRC failures
//! silently. For each candidate frame it:
//! 1. finds a start byte (`0xFD` MAVLink 2, `0xFE` MAVLink 1), counting the bytes before it as skipped;
//! 2. waits until the whole frame is there (header, payload, CRC, and the 13-byte signature when incompat
//!    flag `0x01` is set);
//! 3. checks the CRC with the message's CRC_EXTRA (`MavMessage::extra_crc`); a mismatch counts a CRC error
//!    and resynchronises one byte further on, so a frame hidden behind a false start is still found;
//! 4. tracks sequence gaps per (system id, component id), for at most [`MAX_TRACKED_SENDERS`] of them (a
//!    stream of frames claiming ever new ids cannot grow the table);
//! 5. decodes the payload (truncated MAVLink 2 payloads are zero-filled by `MavMessage::parse`).
//!
//! A message id outside the common dialect has no CRC_EXTRA, so its CRC cannot be checked. Such a frame is
//! taken only where the next frame visibly starts: the byte after it is a start byte, or — on a datagram link
//! ([`FrameParser::datagrams`]) — the datagram ends there. Then it is counted in `unknown_msg_ids` and passed
//! on with `message: None` so routers can forward it; otherwise its start byte is a false start, skipped like
//! garbage. (On a stream link an unknown-id frame at the very end of the bytes received so far therefore waits
//! for the next byte.) This keeps a corrupted header, which almost always names an unknown id, from
//! swallowing the frames behind it. Frames with incompat flags this parser does not know are dropped and
//! counted as decode errors (the MAVLink 2 rule), or skipped as false starts if their id is unknown too.
//! Signed frames cannot be verified here: they are counted and dropped, as the MAVLink spec asks, unless
//! [`FrameParser::pass_signed`] lets them through for forwarding.
//!
//! On a datagram link frames never span datagrams: whatever is left incomplete at a datagram's end is skipped
//! there instead of waiting for the next datagram.

use std::collections::HashMap;
use std::sync::Arc;

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

use crate::stats::LinkStats;

/// MAVLink 1 start byte.
pub const STX_V1: u8 = 0xFE;
/// MAVLink 2 start byte.
pub const STX_V2: u8 = 0xFD;
/// MAVLink 2 incompat flag: the frame carries a 13-byte signature.
pub const IFLAG_SIGNED: u8 = 0x01;
/// MAVLink 2 incompat flag (rust-mavlink extension): the system id is 32 bits wide.
pub const IFLAG_SYSID32: u8 = 0x02;
/// Size of a MAVLink 2 signature.
pub const SIGNATURE_LEN: usize = 13;
/// Largest possible frame: MAVLink 2, 32-bit system id, 255-byte payload, signed.
pub const MAX_FRAME_LEN: usize = 1 + 12 + 255 + 2 + SIGNATURE_LEN;
/// Most (system id, component id) pairs a parser tracks sequence numbers for; frames of further senders
/// are passed on untracked. A link carries a handful; the bound keeps random headers from growing the table.
pub const MAX_TRACKED_SENDERS: usize = 64;

/// One MAVLink frame, as received or as built for sending.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Sender and sequence number.
    pub header: MavHeader,
    /// MAVLink 1 or 2.
    pub version: MavlinkVersion,
    /// Message id (24 bits in MAVLink 2).
    pub msg_id: u32,
    /// The frame's bytes exactly as on the wire, start byte to CRC (and signature, if signed); shared, so
    /// a frame sent on several links or recorded is not copied.
    pub raw: Arc<[u8]>,
    /// The decoded message; `None` for message ids the common dialect lacks, payloads that would not decode
    /// and unknown incompat flags (such frames are still passed on, so routers can forward them).
    pub message: Option<MavMessage>,
    /// True when the frame carries a signature (only ever seen with [`FrameParser::pass_signed`]).
    pub signed: bool,
}

impl Frame {
    /// Encodes a message as a MAVLink 2 frame, trailing zero bytes of the payload truncated.
    ///
    /// Header, payload (`Message::ser`) and CRC ([`crate::crc`]) are written into a stack buffer here, the
    /// same bytes as `mavlink::MAVLinkV2MessageRaw::serialize_message` gives (a system id above 255 sets
    /// [`IFLAG_SYSID32`]).
    pub fn encode(header: MavHeader, message: &MavMessage) -> Frame {
        let mut frame = Frame::encode_with(header, message.message_id(), |buf| {
            message.ser(MavlinkVersion::V2, buf)
        });
        frame.message = Some(message.clone());
        frame
    }

    /// Encodes a payload given as bytes (message `msg_id`'s fields in wire order) as a MAVLink 2 frame,
    /// trailing zero bytes truncated (one byte at least), for what the dialect's types cannot hold (a
    /// COMMAND_ACK for a command id `MavCmd` lacks). `message` is `None`; the CRC uses `msg_id`'s
    /// CRC_EXTRA, so the id must be one the dialect has.
    pub fn encode_raw(header: MavHeader, msg_id: u32, payload: &[u8]) -> Frame {
        Frame::encode_with(header, msg_id, |buf| {
            let len = payload.len().min(usize::from(u8::MAX));
            buf[..len].copy_from_slice(&payload[..len]);
            payload[..len]
                .iter()
                .rposition(|&b| b != 0)
                .map_or(1, |last| last + 1)
        })
    }

    /// Header, the payload `write_payload` puts in the buffer it is given (returning its length), CRC.
    fn encode_with(
        header: MavHeader,
        msg_id: u32,
        write_payload: impl FnOnce(&mut [u8]) -> usize,
    ) -> Frame {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let [id0, id1, id2, _] = msg_id.to_le_bytes();
        let header_len = match u8::try_from(header.system_id) {
            Ok(system_id) => {
                buf[..10].copy_from_slice(&[
                    STX_V2,
                    0,
                    0,
                    0,
                    header.sequence,
                    system_id,
                    header.component_id,
                    id0,
                    id1,
                    id2,
                ]);
                10
            }
            Err(_) => {
                let [s0, s1, s2, s3] = header.system_id.to_le_bytes();
                buf[..13].copy_from_slice(&[
                    STX_V2,
                    0,
                    IFLAG_SYSID32,
                    0,
                    header.sequence,
                    s0,
                    s1,
                    s2,
                    s3,
                    header.component_id,
                    id0,
                    id1,
                    id2,
                ]);
                13
            }
        };
        let payload_len = write_payload(&mut buf[header_len..header_len + usize::from(u8::MAX)]);
        buf[1] = u8::try_from(payload_len).expect("a MAVLink payload fits 255 bytes");
        let crc_at = header_len + payload_len;
        let crc = crate::crc::calculate(&buf[1..crc_at], MavMessage::extra_crc(msg_id));
        buf[crc_at..crc_at + 2].copy_from_slice(&crc.to_le_bytes());
        Frame {
            header,
            version: MavlinkVersion::V2,
            msg_id,
            raw: Arc::from(&buf[..crc_at + 2]),
            message: None,
            signed: false,
        }
    }

    /// The payload bytes as on the wire (MAVLink 2: possibly truncated).
    pub fn payload(&self) -> &[u8] {
        let (header_len, payload_len) = match self.version {
            MavlinkVersion::V1 => (6, usize::from(self.raw[1])),
            MavlinkVersion::V2 if self.raw[2] & IFLAG_SYSID32 != 0 => {
                (13, usize::from(self.raw[1]))
            }
            MavlinkVersion::V2 => (10, usize::from(self.raw[1])),
        };
        &self.raw[header_len..header_len + payload_len]
    }
}

/// Encodes messages of one component as MAVLink 2 frames with its own running sequence number.
#[derive(Debug, Clone)]
pub struct FrameEncoder {
    header: MavHeader,
}

impl FrameEncoder {
    /// An encoder for `system_id`/`component_id`, starting at sequence 0.
    pub fn new(system_id: u8, component_id: u8) -> Self {
        Self {
            header: MavHeader {
                system_id: u32::from(system_id),
                component_id,
                sequence: 0,
            },
        }
    }

    /// Encodes the next frame and advances the sequence number (wrapping at 255).
    pub fn encode(&mut self, message: &MavMessage) -> Frame {
        let frame = Frame::encode(self.header, message);
        self.header.sequence = self.header.sequence.wrapping_add(1);
        frame
    }

    /// Encodes the next frame from a raw payload ([`Frame::encode_raw`]) and advances the sequence number.
    pub fn encode_raw(&mut self, msg_id: u32, payload: &[u8]) -> Frame {
        let frame = Frame::encode_raw(self.header, msg_id, payload);
        self.header.sequence = self.header.sequence.wrapping_add(1);
        frame
    }
}

/// What the parser made of the bytes at the front of its buffer.
#[allow(
    clippy::large_enum_variant,
    reason = "short-lived; boxing would allocate per frame"
)]
enum Step {
    /// Not enough bytes yet.
    Incomplete,
    /// No frame starts here: skip the start byte and search again.
    Reject,
    /// A well-formed frame of this many bytes, to hand on (or not, if dropped by policy).
    Accept(usize, Option<Frame>),
}

/// Splits a byte stream into [`Frame`]s and counts every fault in its [`LinkStats`].
///
/// Feed it bytes as they arrive, in any chunking: partial frames are kept until the rest comes (except on a
/// datagram link, see [`FrameParser::datagrams`]).
#[derive(Debug)]
pub struct FrameParser {
    stats: Arc<LinkStats>,
    buffer: Vec<u8>,
    last_sequence: HashMap<(u32, u8), u8>,
    pass_signed: bool,
    datagrams: bool,
    track_sequences: bool,
}

impl FrameParser {
    /// A parser of a byte stream (TCP, serial) counting into `stats`.
    pub fn new(stats: Arc<LinkStats>) -> Self {
        Self {
            stats,
            buffer: Vec::with_capacity(2 * MAX_FRAME_LEN),
            last_sequence: HashMap::new(),
            pass_signed: false,
            datagrams: false,
            track_sequences: true,
        }
    }

    /// A parser of a datagram link (UDP) counting into `stats`: each [`FrameParser::push`] is one whole
    /// datagram, so no frame continues into the next one.
    pub fn datagrams(stats: Arc<LinkStats>) -> Self {
        Self {
            datagrams: true,
            ..Self::new(stats)
        }
    }

    /// Lets signed frames through (unverified, with [`Frame::signed`] set) instead of dropping them. They are
    /// counted in `signed_frames` either way.
    pub fn pass_signed(&mut self, pass: bool) {
        self.pass_signed = pass;
    }

    /// Whether sequence gaps are counted (on by default). Off for bytes from senders a link does not serve:
    /// their gaps are no loss of this link's.
    pub fn track_sequences(&mut self, track: bool) {
        self.track_sequences = track;
    }

    /// The counters this parser adds to.
    pub fn stats(&self) -> &Arc<LinkStats> {
        &self.stats
    }

    /// Bytes held back waiting for the rest of a frame.
    pub fn pending(&self) -> usize {
        self.buffer.len()
    }

    /// Parses `bytes` (appended to whatever was pending) and appends every complete frame to `out`.
    /// On a datagram link `bytes` is one datagram, and nothing stays pending afterwards.
    pub fn push(&mut self, bytes: &[u8], out: &mut Vec<Frame>) {
        self.stats.add_bytes_in(bytes.len());
        self.buffer.extend_from_slice(bytes);
        let mut pos = 0;
        let mut skipped = 0;
        while pos < self.buffer.len() {
            let Some(start) = self.buffer[pos..]
                .iter()
                .position(|b| *b == STX_V2 || *b == STX_V1)
            else {
                skipped += self.buffer.len() - pos;
                pos = self.buffer.len();
                break;
            };
            skipped += start;
            pos += start;
            match self.step(pos) {
                Step::Incomplete if !self.datagrams => break,
                Step::Incomplete | Step::Reject => {
                    skipped += 1;
                    pos += 1;
                }
                Step::Accept(len, frame) => {
                    pos += len;
                    if let Some(frame) = frame {
                        self.stats.add_frame_in();
                        out.push(frame);
                    }
                }
            }
        }
        self.stats.add_bytes_skipped(skipped);
        self.buffer.drain(..pos);
    }

    /// Looks at the candidate frame starting at `self.buffer[pos]` (a start byte).
    fn step(&mut self, pos: usize) -> Step {
        let data = &self.buffer[pos..];
        let v2 = data[0] == STX_V2;
        let min_header = if v2 { 10 } else { 6 };
        if data.len() < min_header {
            return Step::Incomplete;
        }
        let payload_len = usize::from(data[1]);
        let incompat = if v2 { data[2] } else { 0 };
        let header_len = if incompat & IFLAG_SYSID32 != 0 {
            13
        } else {
            min_header
        };
        let signed = incompat & IFLAG_SIGNED != 0;
        let crc_end = header_len + payload_len + 2;
        let total = crc_end + if signed { SIGNATURE_LEN } else { 0 };
        if data.len() < total {
            return Step::Incomplete;
        }
        let unknown_flags = incompat & !(IFLAG_SIGNED | IFLAG_SYSID32) != 0;
        let (header, msg_id) = if !v2 {
            let header = MavHeader {
                sequence: data[2],
                system_id: u32::from(data[3]),
                component_id: data[4],
            };
            (header, u32::from(data[5]))
        } else if incompat & IFLAG_SYSID32 != 0 {
            let header = MavHeader {
                sequence: data[4],
                system_id: u32::from_le_bytes([data[5], data[6], data[7], data[8]]),
                component_id: data[9],
            };
            (
                header,
                u32::from_le_bytes([data[10], data[11], data[12], 0]),
            )
        } else {
            let header = MavHeader {
                sequence: data[4],
                system_id: u32::from(data[5]),
                component_id: data[6],
            };
            (header, u32::from_le_bytes([data[7], data[8], data[9], 0]))
        };
        let known = MavMessage::default_message_from_id(msg_id).is_some();
        if known {
            let crc = crate::crc::calculate(&data[1..crc_end - 2], MavMessage::extra_crc(msg_id));
            if crc.to_le_bytes() != data[crc_end - 2..crc_end] {
                self.stats.add_crc_error();
                return Step::Reject;
            }
        } else {
            // Unverifiable: believe it only where the next frame visibly starts.
            let next_starts = match data.get(total) {
                Some(byte) => *byte == STX_V2 || *byte == STX_V1,
                None if self.datagrams => true,
                None => return Step::Incomplete,
            };
            if !next_starts || unknown_flags {
                return Step::Reject;
            }
        }
        if self.track_sequences {
            track_sequence(&mut self.last_sequence, &self.stats, header);
        }
        if signed {
            self.stats.add_signed_frame();
            if !self.pass_signed {
                return Step::Accept(total, None);
            }
        }
        let version = if v2 {
            MavlinkVersion::V2
        } else {
            MavlinkVersion::V1
        };
        if unknown_flags {
            // An incompat flag this parser does not know: MAVLink 2 says drop the frame.
            self.stats.add_decode_error();
            return Step::Accept(total, None);
        }
        let message = if known {
            let payload = &data[header_len..header_len + payload_len];
            match MavMessage::parse(version, msg_id, payload) {
                Ok(message) => Some(message),
                Err(error) => {
                    tracing::debug!(msg_id, %error, "payload does not decode");
                    self.stats.add_decode_error();
                    None
                }
            }
        } else {
            self.stats.add_unknown_msg_id();
            None
        };
        let frame = Frame {
            header,
            version,
            msg_id,
            raw: Arc::from(&data[..total]),
            message,
            signed,
        };
        Step::Accept(total, Some(frame))
    }
}

/// Counts the frames missing between the last sequence number seen from this sender and this one.
fn track_sequence(
    last_sequence: &mut HashMap<(u32, u8), u8>,
    stats: &LinkStats,
    header: MavHeader,
) {
    let key = (header.system_id, header.component_id);
    let Some(&last) = last_sequence.get(&key) else {
        if last_sequence.len() < MAX_TRACKED_SENDERS {
            last_sequence.insert(key, header.sequence);
        }
        return;
    };
    let lost = header.sequence.wrapping_sub(last).wrapping_sub(1);
    // A repeated number (255 "lost") is a duplicate and one from the last half-cycle behind arrived late
    // (reordered): neither is a loss, and neither moves the sender's position on.
    if lost < 128 {
        stats.add_seq_lost(u64::from(lost));
        last_sequence.insert(key, header.sequence);
    }
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::common::{COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd};
    use mavlink::{MAVLinkV1MessageRaw, MavlinkVersion};

    use super::*;

    fn header(sequence: u8) -> MavHeader {
        MavHeader {
            system_id: 1,
            component_id: 51,
            sequence,
        }
    }

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavlink_version: 3,
            ..HEARTBEAT_DATA::DEFAULT
        })
    }

    fn parse(bytes: &[u8]) -> (Vec<Frame>, crate::stats::LinkStatsSnapshot) {
        let stats = Arc::new(LinkStats::new());
        let mut parser = FrameParser::new(stats.clone());
        let mut out = Vec::new();
        parser.push(bytes, &mut out);
        (out, stats.snapshot())
    }

    #[test]
    fn encodes_mavlink2_and_parses_it_back_in_any_chunking() {
        let frame = Frame::encode(header(7), &heartbeat());
        assert_eq!(frame.raw[0], STX_V2);
        assert_eq!(
            frame.raw.len(),
            12 + 9,
            "a HEARTBEAT keeps its full 9-byte payload"
        );
        let mut stream = Vec::new();
        for seq in 0..3 {
            stream.extend(Frame::encode(header(seq), &heartbeat()).raw.to_vec());
        }
        let stats = Arc::new(LinkStats::new());
        let mut parser = FrameParser::new(stats.clone());
        let mut out = Vec::new();
        for byte in &stream {
            parser.push(std::slice::from_ref(byte), &mut out);
        }
        assert_eq!(out.len(), 3);
        assert_eq!(out[2].header, header(2));
        assert_eq!(out[0].message, Some(heartbeat()));
        assert_eq!(parser.pending(), 0);
        let s = stats.snapshot();
        assert_eq!(
            (s.frames_in, s.bytes_in, s.bytes_skipped, s.seq_lost),
            (3, stream.len() as u64, 0, 0)
        );
    }

    #[test]
    fn encoder_numbers_its_frames() {
        let mut encoder = FrameEncoder::new(1, 51);
        let seqs: Vec<u8> = (0..300)
            .map(|_| encoder.encode(&heartbeat()).header.sequence)
            .collect();
        assert_eq!(&seqs[..3], &[0, 1, 2]);
        assert_eq!(seqs[256], 0, "wraps at 255");
    }

    #[test]
    fn parses_mavlink1() {
        let mut raw = MAVLinkV1MessageRaw::new();
        raw.serialize_message(header(4), &heartbeat());
        let (out, stats) = parse(raw.raw_bytes());
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].version, MavlinkVersion::V1);
        assert_eq!(out[0].message, Some(heartbeat()));
        assert_eq!(out[0].payload().len(), 9);
        assert_eq!(stats.crc_errors, 0);
    }

    #[test]
    fn counts_crc_errors_and_skipped_bytes_and_recovers_the_next_frame() {
        let mut bad = Frame::encode(header(0), &heartbeat()).raw.to_vec();
        bad[10] ^= 0x01; // first payload byte: the CRC no longer matches
        assert!(
            !bad[1..].contains(&STX_V1) && !bad[1..].contains(&STX_V2),
            "no false start inside"
        );
        let good = Frame::encode(header(1), &heartbeat()).raw.to_vec();
        let stream = [b"noise".as_slice(), &bad, &good].concat();
        let (out, stats) = parse(&stream);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].header.sequence, 1);
        assert_eq!(stats.crc_errors, 1);
        assert_eq!(stats.bytes_skipped as usize, 5 + bad.len());
    }

    #[test]
    fn counts_sequence_gaps_per_sender() {
        let other = |seq| MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: seq,
        };
        let mut stream = Vec::new();
        for h in [
            header(0),
            other(10),
            header(1),
            header(5),
            other(11),
            other(10),
            header(4),
        ] {
            stream.extend(Frame::encode(h, &heartbeat()).raw.to_vec());
        }
        let (out, stats) = parse(&stream);
        assert_eq!(out.len(), 7);
        // header: 0, 1 → 5 (3 lost) → 4 (late, not a loss); other: 10, 11, 10 (late, not a loss).
        assert_eq!(stats.seq_lost, 3);
        let (_, stats) = parse(
            &[
                Frame::encode(header(9), &heartbeat()).raw.to_vec(),
                Frame::encode(header(9), &heartbeat()).raw.to_vec(),
            ]
            .concat(),
        );
        assert_eq!(stats.seq_lost, 0, "a duplicate is not a loss");
    }

    #[test]
    fn sequence_tracking_is_bounded_and_can_be_turned_off() {
        let senders = MAX_TRACKED_SENDERS + 10;
        let stream: Vec<u8> = [0u8, 5]
            .iter()
            .flat_map(|&seq| {
                (0..senders).flat_map(move |k| {
                    let h = MavHeader {
                        system_id: 1,
                        component_id: k as u8,
                        sequence: seq,
                    };
                    Frame::encode(h, &heartbeat()).raw.to_vec()
                })
            })
            .collect();
        let (out, stats) = parse(&stream);
        assert_eq!(out.len(), 2 * senders);
        assert_eq!(
            stats.seq_lost,
            4 * MAX_TRACKED_SENDERS as u64,
            "senders beyond the bound are passed on untracked"
        );
        let stats = Arc::new(LinkStats::new());
        let mut parser = FrameParser::new(stats.clone());
        parser.track_sequences(false);
        parser.push(&stream, &mut Vec::new());
        assert_eq!(stats.snapshot().seq_lost, 0);
    }

    /// A heartbeat frame relabelled as message 0x1234, which the common dialect lacks.
    fn unknown_id_frame(sequence: u8) -> Vec<u8> {
        let mut raw = Frame::encode(header(sequence), &heartbeat()).raw.to_vec();
        raw[7..10].copy_from_slice(&[0x34, 0x12, 0x00]);
        raw
    }

    fn parse_datagrams(datagrams: &[&[u8]]) -> (Vec<Frame>, crate::stats::LinkStatsSnapshot) {
        let stats = Arc::new(LinkStats::new());
        let mut parser = FrameParser::datagrams(stats.clone());
        let mut out = Vec::new();
        for datagram in datagrams {
            parser.push(datagram, &mut out);
        }
        assert_eq!(parser.pending(), 0, "nothing waits across datagrams");
        (out, stats.snapshot())
    }

    #[test]
    fn unknown_message_ids_are_passed_on_undecoded_where_the_next_frame_starts() {
        let raw = unknown_id_frame(0);
        let next = Frame::encode(header(1), &heartbeat()).raw.to_vec();
        let (out, stats) = parse(&[raw.as_slice(), &next].concat());
        assert_eq!(out.len(), 2);
        assert_eq!((out[0].msg_id, out[0].message.is_none()), (0x1234, true));
        assert_eq!(*out[0].raw, *raw);
        assert_eq!((stats.unknown_msg_ids, stats.crc_errors), (1, 0));
        let (out, stats) = parse_datagrams(&[&raw]);
        assert_eq!(
            (out.len(), stats.unknown_msg_ids),
            (1, 1),
            "a datagram's end is a frame boundary"
        );
    }

    #[test]
    fn an_unknown_id_frame_at_the_end_of_a_stream_waits_for_the_next_byte() {
        let stats = Arc::new(LinkStats::new());
        let mut parser = FrameParser::new(stats.clone());
        let mut out = Vec::new();
        let raw = unknown_id_frame(0);
        parser.push(&raw, &mut out);
        assert_eq!((out.len(), parser.pending()), (0, raw.len()));
        parser.push(&[STX_V2], &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(*out[0].raw, *raw);
    }

    #[test]
    fn a_corrupted_header_naming_an_unknown_id_does_not_swallow_the_frames_behind_it() {
        // A false start: 0xFD, a length of 41 and an id of 0x00ABCD (unknown), then real frames; the
        // claimed frame would end inside the third heartbeat.
        let false_start = [STX_V2, 41, 0, 0, 7, 1, 51, 0xCD, 0xAB, 0x00];
        let good: Vec<u8> = (0..3)
            .flat_map(|seq| Frame::encode(header(seq), &heartbeat()).raw.to_vec())
            .collect();
        let stream = [false_start.as_slice(), &good].concat();
        let (out, stats) = parse(&stream);
        assert_eq!(out.len(), 3);
        assert_eq!((stats.unknown_msg_ids, stats.bytes_skipped), (0, 10));
        let (out, stats) = parse_datagrams(&[&stream]);
        assert_eq!((out.len(), stats.bytes_skipped), (3, 10));
    }

    #[test]
    fn a_datagram_ending_inside_a_frame_leaves_nothing_for_the_next_one() {
        let good = Frame::encode(header(0), &heartbeat()).raw.to_vec();
        let cut = [good.as_slice(), &good[..6]].concat();
        let (out, stats) = parse_datagrams(&[&cut, &good]);
        assert_eq!(out.len(), 2);
        assert_eq!(stats.bytes_skipped, 6);
    }

    #[test]
    fn unknown_incompat_flags_drop_the_frame_as_a_decode_error() {
        let mut raw = Frame::encode(header(0), &heartbeat()).raw.to_vec();
        raw[2] = 0x80;
        let end = raw.len();
        let crc = mavlink::calculate_crc(&raw[1..end - 2], MavMessage::extra_crc(0));
        raw[end - 2..].copy_from_slice(&crc.to_le_bytes());
        let (out, stats) = parse(&raw);
        assert_eq!(
            (out.len(), stats.decode_errors, stats.bytes_skipped),
            (0, 1, 0)
        );
        let mut unknown = unknown_id_frame(0);
        unknown[2] = 0x80;
        let (out, stats) = parse_datagrams(&[&unknown]);
        assert_eq!((out.len(), stats.unknown_msg_ids), (0, 0));
        assert_eq!(stats.bytes_skipped as usize, unknown.len());
    }

    #[test]
    fn a_reordered_frame_is_not_counted_as_a_lap_of_losses() {
        let stream: Vec<u8> = [0u8, 1, 3, 2, 4]
            .iter()
            .flat_map(|&seq| Frame::encode(header(seq), &heartbeat()).raw.to_vec())
            .collect();
        let (out, stats) = parse(&stream);
        assert_eq!(out.len(), 5);
        assert_eq!(
            stats.seq_lost, 1,
            "the gap before 3, and nothing for 2 arriving late"
        );
    }

    #[test]
    fn signed_frames_are_counted_and_dropped_unless_passed() {
        let mut raw = Frame::encode(header(0), &heartbeat()).raw.to_vec();
        raw[2] |= IFLAG_SIGNED;
        let crc = mavlink::calculate_crc(&raw[1..raw.len() - 2], MavMessage::extra_crc(0));
        let end = raw.len();
        raw[end - 2..].copy_from_slice(&crc.to_le_bytes());
        raw.extend([7; SIGNATURE_LEN]);
        let next = Frame::encode(header(1), &heartbeat()).raw.to_vec();
        let stream = [raw.clone(), next].concat();
        let (out, stats) = parse(&stream);
        assert_eq!(
            out.len(),
            1,
            "the signed frame is dropped, the next one kept"
        );
        assert_eq!(
            (stats.signed_frames, stats.bytes_skipped, stats.seq_lost),
            (1, 0, 0)
        );

        let stats = Arc::new(LinkStats::new());
        let mut parser = FrameParser::new(stats.clone());
        parser.pass_signed(true);
        let mut out = Vec::new();
        parser.push(&raw, &mut out);
        assert!(out[0].signed);
        assert_eq!(out[0].raw.len(), 12 + 9 + SIGNATURE_LEN);
        assert_eq!(out[0].message, Some(heartbeat()));
    }

    #[test]
    fn bad_enum_values_count_as_decode_errors_and_still_pass() {
        let mut raw = Frame::encode(header(0), &heartbeat()).raw.to_vec();
        raw[14] = 200; // HEARTBEAT.type: no MAV_TYPE 200
        let crc = mavlink::calculate_crc(&raw[1..raw.len() - 2], MavMessage::extra_crc(0));
        let end = raw.len();
        raw[end - 2..].copy_from_slice(&crc.to_le_bytes());
        let (out, stats) = parse(&raw);
        assert_eq!(out.len(), 1);
        assert!(out[0].message.is_none());
        assert_eq!((stats.decode_errors, stats.crc_errors), (1, 0));
    }

    #[test]
    fn truncated_payloads_are_zero_filled() {
        let command = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_USER_3,
            target_system: 1,
            target_component: 51,
            ..COMMAND_LONG_DATA::DEFAULT
        });
        let frame = Frame::encode(header(0), &command);
        assert!(frame.payload().len() < COMMAND_LONG_DATA::ENCODED_LEN);
        let (out, _) = parse(&frame.raw);
        assert_eq!(out[0].message, Some(command));
    }

    #[test]
    fn partial_frames_wait_for_the_rest() {
        let raw = Frame::encode(header(0), &heartbeat()).raw.to_vec();
        let stats = Arc::new(LinkStats::new());
        let mut parser = FrameParser::new(stats.clone());
        let mut out = Vec::new();
        parser.push(&raw[..5], &mut out);
        assert!(out.is_empty());
        assert_eq!(parser.pending(), 5);
        parser.push(&raw[5..], &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(stats.snapshot().bytes_skipped, 0);
    }
}
