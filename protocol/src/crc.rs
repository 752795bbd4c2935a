//! The MAVLink checksum: CRC-16/MCRF4XX (the X.25 CRC of the MAVLink spec; reflected polynomial `0x8408`,
//! initial value `0xFFFF`, no final XOR) over the frame after its start byte, followed by the message's
//! CRC_EXTRA byte.
//!
//! Computed slicing-by-8: eight constant 256-entry tables ([`TABLES`]) fold eight bytes per step with one
//! dependent lookup chain, instead of one table step (or eight shift steps) per byte. A 74-byte HIL_SENSOR
//! frame takes nine such steps and a byte-wise tail. Same result as `mavlink::calculate_crc` for every input.

/// Initial value of the CRC register.
pub const INIT: u16 = 0xFFFF;

/// The reflected CRC-16/CCITT polynomial used by CRC-16/MCRF4XX.
const POLY_REFLECTED: u16 = 0x8408;

/// `TABLES[k][b]`: the CRC register contribution of byte `b` followed by `k` zero bytes (register 0 at the
/// start). `TABLES[0]` is the classic byte-wise table.
pub const TABLES: [[u16; 256]; 8] = tables();

const fn tables() -> [[u16; 256]; 8] {
    let mut t = [[0u16; 256]; 8];
    let mut b = 0;
    while b < 256 {
        let mut crc = b as u16;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ POLY_REFLECTED
            } else {
                crc >> 1
            };
            bit += 1;
        }
        t[0][b] = crc;
        b += 1;
    }
    let mut k = 1;
    while k < 8 {
        let mut b = 0;
        while b < 256 {
            let prev = t[k - 1][b];
            t[k][b] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            b += 1;
        }
        k += 1;
    }
    t
}

/// Folds one byte into the CRC register.
#[inline]
const fn byte(crc: u16, b: u8) -> u16 {
    (crc >> 8) ^ TABLES[0][((crc ^ b as u16) & 0xFF) as usize]
}

/// Folds `data` into the CRC register `crc` (start from [`INIT`]), eight bytes per step.
pub fn accumulate(mut crc: u16, data: &[u8]) -> u16 {
    let mut blocks = data.chunks_exact(8);
    for block in &mut blocks {
        let b: [u8; 8] = block.try_into().expect("chunks_exact(8) yields 8 bytes");
        let low = u16::from_le_bytes([b[0], b[1]]) ^ crc;
        let [c0, c1] = low.to_le_bytes();
        crc = TABLES[7][usize::from(c0)]
            ^ TABLES[6][usize::from(c1)]
            ^ TABLES[5][usize::from(b[2])]
            ^ TABLES[4][usize::from(b[3])]
            ^ TABLES[3][usize::from(b[4])]
            ^ TABLES[2][usize::from(b[5])]
            ^ TABLES[1][usize::from(b[6])]
            ^ TABLES[0][usize::from(b[7])];
    }
    for &b in blocks.remainder() {
        crc = byte(crc, b);
    }
    crc
}

/// The MAVLink checksum of `data` (a frame from its length byte to the end of the payload) with the
/// message's `crc_extra`; what `mavlink::calculate_crc` returns, written little-endian after the payload.
pub fn calculate(data: &[u8], crc_extra: u8) -> u16 {
    byte(accumulate(INIT, data), crc_extra)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_mavlink_crate_for_every_length_and_several_extras() {
        // Bytes that are not a repeating pattern of period 8, so each table slot is exercised.
        let data: Vec<u8> = (0..300u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for extra in [0u8, 1, 50, 103, 108, 137, 255] {
            for len in 0..data.len() {
                assert_eq!(
                    calculate(&data[..len], extra),
                    mavlink::calculate_crc(&data[..len], extra),
                    "length {len}, crc_extra {extra}"
                );
            }
        }
    }

    #[test]
    fn the_standard_check_value() {
        // CRC-16/MCRF4XX of "123456789" is 0x6F91 (the catalogue's check value).
        assert_eq!(accumulate(INIT, b"123456789"), 0x6F91);
    }

    #[test]
    fn frames_encoded_with_it_are_the_mavlink_crates_bytes() {
        use mavlink::dialects::common::{HEARTBEAT_DATA, HIL_SENSOR_DATA, MavMessage};
        use mavlink::{MAVLinkV2MessageRaw, MavHeader};

        let messages = [
            MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                mavlink_version: 3,
                ..HEARTBEAT_DATA::DEFAULT
            }),
            MavMessage::HIL_SENSOR(HIL_SENSOR_DATA {
                time_usec: 123_456,
                xacc: 0.25,
                zacc: -9.81,
                abs_pressure: 1013.25,
                ..HIL_SENSOR_DATA::DEFAULT
            }),
            MavMessage::HIL_SENSOR(HIL_SENSOR_DATA::DEFAULT),
        ];
        for system_id in [1, 255, 70_000] {
            let header = MavHeader {
                system_id,
                component_id: 51,
                sequence: 9,
            };
            for message in &messages {
                let mut raw = MAVLinkV2MessageRaw::new();
                raw.serialize_message(header, message);
                let frame = crate::frame::Frame::encode(header, message);
                assert_eq!(
                    *frame.raw,
                    *raw.raw_bytes(),
                    "system {system_id}: {message:?}"
                );
            }
        }
    }

    #[test]
    fn accumulating_in_pieces_is_the_same_as_at_once() {
        let data: Vec<u8> = (0..=255u8).collect();
        let whole = accumulate(INIT, &data);
        for split in [0, 1, 7, 8, 9, 100, 255, 256] {
            let (a, b) = data.split_at(split);
            assert_eq!(
                accumulate(accumulate(INIT, a), b),
                whole,
                "split at {split}"
            );
        }
    }
}
