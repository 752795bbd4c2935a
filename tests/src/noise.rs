//! What a stray sender throws at a port: random bytes, and random frames whose CRC checks, from a seeded
//! RNG, and the senders that throw them over UDP (from many source ports) and TCP, counting what they sent.
//!
//! A random frame is a MAVLink 2 frame of a random message id of the common dialect, random payload bytes of
//! a random length, random system, component and sequence, and the right CRC; about one in a hundred is a
//! HEARTBEAT or HIL_ACTUATOR_CONTROLS with random fields (what a firmware sends, to try the firmware link's
//! takeover rule). For a ground-station port, frames that decode as a message addressed to this bench's
//! vehicle or simulator (target system 0 or 1) are drawn again: carrying commands to the vehicle is what a
//! ground-station link is for, and such a frame would be a command, not noise.

use std::io::Write;
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::sync::OnceLock;

use mavlink::dialects::common::{
    HEARTBEAT_DATA, HIL_ACTUATOR_CONTROLS_DATA, HilActuatorControlsFlags, MavAutopilot, MavMessage,
    MavModeFlag, MavState, MavType,
};
use mavlink::{MavlinkVersion, Message};
use protocol::frame::{Frame, STX_V1, STX_V2};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// Longest random datagram, bytes.
pub const MAX_GARBAGE_BYTES: usize = 512;

/// Random bytes, 1 to [`MAX_GARBAGE_BYTES`] of them, about one in sixteen a start byte (so the parser has
/// false starts to reject, not only bytes to skip).
pub fn garbage(rng: &mut impl Rng) -> Vec<u8> {
    let len = rng.random_range(1..=MAX_GARBAGE_BYTES);
    (0..len)
        .map(|_| match rng.random_range(0..16) {
            0 => STX_V2,
            1 if rng.random_bool(0.5) => STX_V1,
            _ => rng.random(),
        })
        .collect()
}

/// The message ids of the common dialect.
fn known_ids() -> &'static [u32] {
    static IDS: OnceLock<Vec<u32>> = OnceLock::new();
    IDS.get_or_init(|| {
        (0..=u32::from(u16::MAX))
            .filter(|&id| MavMessage::default_message_from_id(id).is_some())
            .collect()
    })
}

/// A random frame whose CRC checks (see the [module](self) documentation). With `to_vehicle` false, none
/// decodes as a message addressed to system 0 or 1.
pub fn valid_frame(rng: &mut impl Rng, to_vehicle: bool) -> Vec<u8> {
    loop {
        let bytes = if rng.random_range(0..100) == 0 {
            firmware_like(rng)
        } else {
            random_payload_frame(rng)
        };
        let addressed = || {
            let id = u32::from_le_bytes([bytes[7], bytes[8], bytes[9], 0]);
            MavMessage::parse(MavlinkVersion::V2, id, &bytes[10..bytes.len() - 2])
                .ok()
                .and_then(|m| m.target_system_id())
                .is_some_and(|system| system <= 1)
        };
        if to_vehicle || !addressed() {
            return bytes;
        }
    }
}

/// A frame of a random known id and random payload bytes.
fn random_payload_frame(rng: &mut impl Rng) -> Vec<u8> {
    let ids = known_ids();
    let id = ids[rng.random_range(0..ids.len())];
    let len: u8 = rng.random_range(1..=64);
    let [id0, id1, id2, _] = id.to_le_bytes();
    let mut bytes = vec![
        STX_V2,
        len,
        0,
        0,
        rng.random(),
        rng.random(),
        rng.random(),
        id0,
        id1,
        id2,
    ];
    bytes.extend((0..len).map(|_| rng.random::<u8>()));
    let crc = protocol::crc::calculate(&bytes[1..], MavMessage::extra_crc(id));
    bytes.extend(crc.to_le_bytes());
    bytes
}

/// A HEARTBEAT or HIL_ACTUATOR_CONTROLS with random fields, from a random sender.
fn firmware_like(rng: &mut impl Rng) -> Vec<u8> {
    let message = if rng.random_bool(0.5) {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: rng.random(),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::from_bits_truncate(rng.random()),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    } else {
        MavMessage::HIL_ACTUATOR_CONTROLS(HIL_ACTUATOR_CONTROLS_DATA {
            time_usec: rng.random_range(0..10_000_000),
            controls: std::array::from_fn(|_| rng.random()),
            mode: MavModeFlag::from_bits_truncate(rng.random()),
            flags: HilActuatorControlsFlags::from_bits_truncate(rng.random()),
        })
    };
    let header = mavlink::MavHeader {
        system_id: rng.random_range(1..=255),
        component_id: rng.random(),
        sequence: rng.random(),
    };
    Frame::encode(header, &message).raw.to_vec()
}

/// What a spray sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sprayed {
    /// Datagrams (UDP) or writes (TCP) of random bytes.
    pub garbage: u64,
    /// Random frames whose CRC checks.
    pub frames: u64,
    /// Bytes of both.
    pub bytes: u64,
}

impl Sprayed {
    /// The next piece of a spray, counted: a random frame when `frame` (towards the vehicle when
    /// `to_vehicle`), random garbage otherwise.
    fn next(&mut self, rng: &mut impl Rng, frame: bool, to_vehicle: bool) -> Vec<u8> {
        let bytes = if frame {
            self.frames += 1;
            valid_frame(rng, to_vehicle)
        } else {
            self.garbage += 1;
            garbage(rng)
        };
        self.bytes += bytes.len() as u64;
        bytes
    }
}

impl std::fmt::Display for Sprayed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} garbage datagrams or writes and {} valid-CRC frames, {} bytes",
            self.garbage, self.frames, self.bytes
        )
    }
}

/// Sends `garbage` datagrams of random bytes and `frames` datagrams of one random frame each to `target`,
/// interleaved, from `sources` sockets of their own in turn (distinct source ports). Send errors (ICMP
/// "port unreachable" from a socket that will not hear strangers) are ignored: what counts is what was
/// offered.
pub fn spray_udp(
    target: SocketAddr,
    sources: usize,
    garbage_datagrams: u64,
    frames: u64,
    to_vehicle: bool,
    seed: u64,
) -> Sprayed {
    let sockets: Vec<UdpSocket> = (0..sources)
        .map(|_| UdpSocket::bind("127.0.0.1:0").expect("bind a spray socket"))
        .collect();
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut sprayed = Sprayed::default();
    let total = garbage_datagrams + frames;
    for i in 0..total {
        let frame = i % 2 == 1 && sprayed.frames < frames || sprayed.garbage == garbage_datagrams;
        let bytes = sprayed.next(&mut rng, frame, to_vehicle);
        let _ = sockets[i as usize % sources].send_to(&bytes, target);
    }
    sprayed
}

/// Writes `garbage` chunks of random bytes and `frames` random frames, interleaved, on one TCP
/// connection to `target`, then closes it.
pub fn spray_tcp(
    target: SocketAddr,
    garbage_writes: u64,
    frames: u64,
    to_vehicle: bool,
    seed: u64,
) -> Sprayed {
    let mut stream = TcpStream::connect(target).expect("connect the spray");
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut sprayed = Sprayed::default();
    let mut pending = Vec::new();
    while sprayed.garbage < garbage_writes || sprayed.frames < frames {
        let frame =
            sprayed.frames < frames && (sprayed.garbage == garbage_writes || rng.random_bool(0.5));
        let bytes = sprayed.next(&mut rng, frame, to_vehicle);
        pending.extend(bytes);
        if pending.len() >= 16 << 10 {
            stream
                .write_all(&pending)
                .expect("the server reads its connections");
            pending.clear();
        }
    }
    stream
        .write_all(&pending)
        .expect("the server reads its connections");
    sprayed
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use protocol::FrameParser;
    use protocol::stats::LinkStats;

    use super::*;

    #[test]
    fn random_frames_pass_their_crc_and_spare_the_vehicle_when_asked() {
        let mut rng = Pcg64::seed_from_u64(1);
        let stats = Arc::new(LinkStats::new());
        let mut parser = FrameParser::datagrams(stats.clone());
        let mut frames = Vec::new();
        for _ in 0..5000 {
            parser.push(&valid_frame(&mut rng, false), &mut frames);
        }
        let counts = stats.snapshot();
        assert_eq!(
            (counts.crc_errors, counts.bytes_skipped),
            (0, 0),
            "{counts:?}"
        );
        assert_eq!(frames.len(), 5000);
        let addressed = frames
            .iter()
            .filter_map(|f| f.message.as_ref()?.target_system_id())
            .filter(|&system| system <= 1)
            .count();
        assert_eq!(addressed, 0);
        let firmware_like = frames
            .iter()
            .filter(|f| protocol::link::peers::speaks_like_a_firmware(f))
            .count();
        assert!(firmware_like > 0, "some frames speak like a firmware");
        assert!(garbage(&mut rng).len() <= MAX_GARBAGE_BYTES);
    }
}
