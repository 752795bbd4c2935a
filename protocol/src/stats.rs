//! Per-link counters: lock-free, shared between the link's tasks and whoever reports them.

use std::sync::atomic::{AtomicU64, Ordering};

use std::fmt;

use serde::{Deserialize, Serialize};

/// Live counters of one link (atomic, `Send + Sync`; share it in an `Arc`).
///
/// The frame parser counts what arrives, the link's writer counts what leaves, and the application adds
/// what only it can judge (clamped actuator values). Read them all at once with [`LinkStats::snapshot`].
#[derive(Debug, Default)]
pub struct LinkStats {
    frames_in: AtomicU64,
    frames_out: AtomicU64,
    bytes_in: AtomicU64,
    bytes_out: AtomicU64,
    crc_errors: AtomicU64,
    bytes_skipped: AtomicU64,
    seq_lost: AtomicU64,
    unknown_msg_ids: AtomicU64,
    signed_frames: AtomicU64,
    decode_errors: AtomicU64,
    clamped_controls: AtomicU64,
    frames_unsent: AtomicU64,
    peers_refused: AtomicU64,
    frames_refused: AtomicU64,
}

/// A copy of every counter of a [`LinkStats`] at one moment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkStatsSnapshot {
    /// Frames received whole (signed frames the parser dropped are not included); those of senders the link
    /// does not serve are in `frames_refused` too, and only the others are handed to the application.
    pub frames_in: u64,
    /// Frames written to the wire (once per frame, however many peers it went to).
    pub frames_out: u64,
    /// Bytes received, all of them (frames, garbage and partial frames alike).
    pub bytes_in: u64,
    /// Bytes written to the wire (once per frame, however many peers it went to).
    pub bytes_out: u64,
    /// Complete frames of a known message whose CRC did not match.
    pub crc_errors: u64,
    /// Received bytes thrown away while resynchronising (not part of any well-formed frame).
    pub bytes_skipped: u64,
    /// Frames missing from the sequence numbers, counted per (system id, component id).
    pub seq_lost: u64,
    /// Frames with a message id the common dialect does not know (passed on with `message: None`).
    pub unknown_msg_ids: u64,
    /// Signed frames seen (this bench cannot verify signatures, so the parser drops them by default).
    pub signed_frames: u64,
    /// Frames with a good CRC whose payload would not decode (bad enum value, unsupported incompat flag).
    pub decode_errors: u64,
    /// Actuator values that were non-finite or out of range and were clamped (counted by the application).
    pub clamped_controls: u64,
    /// Frames the link could not deliver: queue full, no peer connected yet, or a write failed.
    pub frames_unsent: u64,
    /// Times the link turned a peer away or held it instead of serving it (its [`crate::link::PeerPolicy`]:
    /// a second firmware while the first is alive, a full peer table) or dropped one that stopped reading:
    /// a TCP connection when it is accepted or dropped, a UDP sender with the frame that would have made
    /// it a peer.
    pub peers_refused: u64,
    /// Frames from senders the link does not serve (held or refused), counted and dropped, never delivered.
    pub frames_refused: u64,
}

/// The receive side's health in one line, as the exit summaries print it: `bytes in N (skipped N); CRC
/// errors N, seq lost N, unknown ids N, decode errors N`.
impl fmt::Display for LinkStatsSnapshot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "bytes in {} (skipped {}); CRC errors {}, seq lost {}, unknown ids {}, decode errors {}; peers \
             refused {} ({} frames)",
            self.bytes_in,
            self.bytes_skipped,
            self.crc_errors,
            self.seq_lost,
            self.unknown_msg_ids,
            self.decode_errors,
            self.peers_refused,
            self.frames_refused
        )
    }
}

fn add(counter: &AtomicU64, n: u64) {
    counter.fetch_add(n, Ordering::Relaxed);
}

impl LinkStats {
    /// Fresh counters, all zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// All counters at once (each read atomically; the set is not one transaction).
    pub fn snapshot(&self) -> LinkStatsSnapshot {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        LinkStatsSnapshot {
            frames_in: get(&self.frames_in),
            frames_out: get(&self.frames_out),
            bytes_in: get(&self.bytes_in),
            bytes_out: get(&self.bytes_out),
            crc_errors: get(&self.crc_errors),
            bytes_skipped: get(&self.bytes_skipped),
            seq_lost: get(&self.seq_lost),
            unknown_msg_ids: get(&self.unknown_msg_ids),
            signed_frames: get(&self.signed_frames),
            decode_errors: get(&self.decode_errors),
            clamped_controls: get(&self.clamped_controls),
            frames_unsent: get(&self.frames_unsent),
            peers_refused: get(&self.peers_refused),
            frames_refused: get(&self.frames_refused),
        }
    }

    /// Adds actuator values the application clamped (see [`crate::mapping::ActuatorControls::clamped`]).
    pub fn add_clamped_controls(&self, n: u64) {
        add(&self.clamped_controls, n);
    }

    pub(crate) fn add_bytes_in(&self, n: usize) {
        add(&self.bytes_in, n as u64);
    }
    pub(crate) fn add_frame_in(&self) {
        add(&self.frames_in, 1);
    }
    pub(crate) fn add_frame_out(&self, bytes: usize) {
        self.add_frames_out(1, bytes);
    }
    pub(crate) fn add_frames_out(&self, frames: usize, bytes: usize) {
        add(&self.frames_out, frames as u64);
        add(&self.bytes_out, bytes as u64);
    }
    pub(crate) fn add_frames_unsent(&self, frames: usize) {
        add(&self.frames_unsent, frames as u64);
    }
    pub(crate) fn add_crc_error(&self) {
        add(&self.crc_errors, 1);
    }
    pub(crate) fn add_bytes_skipped(&self, n: usize) {
        add(&self.bytes_skipped, n as u64);
    }
    pub(crate) fn add_seq_lost(&self, n: u64) {
        add(&self.seq_lost, n);
    }
    pub(crate) fn add_unknown_msg_id(&self) {
        add(&self.unknown_msg_ids, 1);
    }
    pub(crate) fn add_signed_frame(&self) {
        add(&self.signed_frames, 1);
    }
    pub(crate) fn add_decode_error(&self) {
        add(&self.decode_errors, 1);
    }
    pub(crate) fn add_frame_unsent(&self) {
        add(&self.frames_unsent, 1);
    }
    pub(crate) fn add_peer_refused(&self) {
        add(&self.peers_refused, 1);
    }
    pub(crate) fn add_frame_refused(&self) {
        add(&self.frames_refused, 1);
    }
}
