//! What a run came to: returned by [`crate::run`], printed by the binary at exit and written as JSON with
//! `--summary-json FILE` (read back with `serde_json::from_str::<ServerSummary>`).

use std::fmt;

use protocol::stats::LinkStatsSnapshot;
use serde::{Deserialize, Serialize};

use crate::clock::JitterSnapshot;
use crate::link_fault::LinkFaultCounts;
use crate::record::RecordSummary;

/// Faults counted during a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Faults {
    /// Lockstep answers that did not come within the answer timeout (each followed by a resend).
    pub answer_timeouts: u64,
    /// Answers to an older HIL_SENSOR than the one awaited (ignored).
    pub stale_answers: u64,
    /// Answers repeating the `time_usec` of the one already applied (ignored; not in [`Faults::total`]): PX4
    /// sends HIL_ACTUATOR_CONTROLS each time its outputs are published, so a mixer that runs twice in one
    /// step answers twice with that step's time, and any firmware answers a resent HIL_SENSOR again — the
    /// timeout that caused the resend is the fault, counted once.
    pub duplicate_answers: u64,
    /// Answers carrying a `time_usec` the server never sent (ignored).
    pub unexpected_answers: u64,
    /// Times the firmware was lost: disconnected, or silent for a second.
    pub firmware_lost: u64,
    /// Firmware reconnections (each a reset vehicle and a fresh clock).
    pub reconnects: u64,
    /// Times the real-time clock fell more than a second behind and was re-anchored.
    pub clock_slips: u64,
    /// Sim-control commands refused (DENIED, UNSUPPORTED, COMMAND_LONG_ONLY).
    pub refused_commands: u64,
    /// CRC failures on all links.
    pub crc_errors: u64,
    /// Frames missing from sequence numbers on all links.
    pub seq_lost: u64,
    /// Non-finite or out-of-range motor values clamped.
    pub clamped_controls: u64,
    /// Peers the links held, refused or dropped (a second firmware, a full peer table, a ground station
    /// that stopped reading).
    pub peers_refused: u64,
    /// Steps whose state or sensors were not finite: nothing of them was sent, the vehicle was reset.
    pub non_finite: u64,
    /// Frames the links could not deliver (no peer yet, queue full, write failed); not in [`Faults::total`],
    /// since a listener with nobody connected yet drops every frame by design.
    pub frames_unsent: u64,
}

impl Faults {
    /// Sum of the fault counters (all but `duplicate_answers` and `frames_unsent`, which are not faults).
    pub fn total(&self) -> u64 {
        self.answer_timeouts
            + self.stale_answers
            + self.unexpected_answers
            + self.firmware_lost
            + self.reconnects
            + self.clock_slips
            + self.refused_commands
            + self.crc_errors
            + self.seq_lost
            + self.clamped_controls
            + self.peers_refused
            + self.non_finite
    }
}

/// One link's traffic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkSummary {
    /// `firmware`, `gcs0`, `gcs1`, …
    pub name: String,
    /// The address it was opened with.
    pub address: String,
    /// Frames the server received on it.
    pub frames_in: u64,
    /// Frames the server queued on it.
    pub frames_out: u64,
    /// The link's own counters.
    pub stats: LinkStatsSnapshot,
}

/// The exit summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServerSummary {
    /// Simulated time over all clocks of the run (a fresh clock after a reconnect adds on), s.
    pub sim_time_s: f64,
    /// Wall time of the run, s.
    pub wall_time_s: f64,
    /// IMU periods simulated.
    pub cycles: u64,
    /// Lockstep answers applied.
    pub lockstep_answers: u64,
    /// Answers to an older HIL_SENSOR before lockstep started, ignored: freewheel sends ahead of the
    /// firmware's first answer, and a firmware answering in turn answers those too. Not faults.
    #[serde(default)]
    pub freewheel_answers: u64,
    /// Faults.
    pub faults: Faults,
    /// Lateness of paced HIL_SENSOR sends.
    pub jitter: JitterSnapshot,
    /// Per-link traffic, the firmware link first.
    pub links: Vec<LinkSummary>,
    /// What sim control's LINK_FAULT did on the firmware link (not in the links' own losses).
    #[serde(default)]
    pub link_faults: LinkFaultCounts,
    /// The recording, when there was one.
    pub record: Option<RecordSummary>,
}

impl fmt::Display for ServerSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "simulated {:.3} s in {:.3} s wall ({:.2}× real time), {} cycles, {} lockstep answers \
             ({} freewheel answers ignored)",
            self.sim_time_s,
            self.wall_time_s,
            if self.wall_time_s > 0.0 {
                self.sim_time_s / self.wall_time_s
            } else {
                0.0
            },
            self.cycles,
            self.lockstep_answers,
            self.freewheel_answers
        )?;
        for link in &self.links {
            writeln!(
                f,
                "{:<9} {:<28} frames in {:>8}, out {:>8}; {}",
                link.name, link.address, link.frames_in, link.frames_out, link.stats
            )?;
        }
        let x = &self.faults;
        writeln!(
            f,
            "faults: {} (answer timeouts {}, stale {}, unexpected {}, firmware lost {}, reconnects {}, \
             clock slips {}, refused commands {}, CRC errors {}, seq lost {}, clamped {}, peers refused {}, \
             non-finite {}); {} repeated answers; {} frames not delivered (no peer yet, or queue full)",
            x.total(),
            x.answer_timeouts,
            x.stale_answers,
            x.unexpected_answers,
            x.firmware_lost,
            x.reconnects,
            x.clock_slips,
            x.refused_commands,
            x.crc_errors,
            x.seq_lost,
            x.clamped_controls,
            x.peers_refused,
            x.non_finite,
            x.duplicate_answers,
            x.frames_unsent
        )?;
        let l = &self.link_faults;
        if *l != LinkFaultCounts::default() {
            writeln!(
                f,
                "link faults (sim control LINK_FAULT, not in the losses above): to the firmware {} dropped, \
                 {} delayed; from it {} dropped, {} delayed",
                l.dropped_to_firmware,
                l.delayed_to_firmware,
                l.dropped_from_firmware,
                l.delayed_from_firmware
            )?;
        }
        if self.jitter.samples > 0 {
            writeln!(
                f,
                "send jitter over {} paced sends: p50 {} µs, p99 {} µs, max {} µs, {} later than half a \
                 period",
                self.jitter.samples,
                self.jitter.p50_us,
                self.jitter.p99_us,
                self.jitter.max_us,
                self.jitter.over_half_period
            )?;
        }
        if let Some(record) = &self.record {
            let to = if record.path.as_os_str().is_empty() {
                String::new()
            } else {
                format!(" to {} ({} bytes)", record.path.display(), record.bytes)
            };
            let live = record
                .live
                .map_or(String::new(), |address| format!(", live on ws://{address}"));
            write!(
                f,
                "recorded {} messages on {} channels{to}{live}, {} records dropped (recorder behind)",
                record.messages,
                record.channels.len(),
                record.dropped
            )?;
            if let Some(error) = &record.error {
                write!(f, " — recording FAILED: {error}")?;
            }
            writeln!(f)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    #[test]
    fn the_json_summary_reads_back_as_it_was_written() {
        let summary = ServerSummary {
            sim_time_s: 9.62,
            wall_time_s: 2.434,
            cycles: 2405,
            lockstep_answers: 1408,
            freewheel_answers: 2,
            faults: Faults {
                answer_timeouts: 1,
                crc_errors: 2,
                frames_unsent: 2039,
                ..Faults::default()
            },
            jitter: JitterSnapshot {
                samples: 250,
                p50_us: 20,
                p99_us: 110,
                max_us: 118,
                over_half_period: 3,
            },
            links: vec![LinkSummary {
                name: "firmware".into(),
                address: "udpin:127.0.0.1:53746".into(),
                frames_in: 1995,
                frames_out: 3512,
                stats: LinkStatsSnapshot {
                    bytes_in: 80311,
                    bytes_skipped: 96,
                    crc_errors: 2,
                    ..LinkStatsSnapshot::default()
                },
            }],
            link_faults: LinkFaultCounts {
                dropped_to_firmware: 41,
                delayed_from_firmware: 7,
                ..LinkFaultCounts::default()
            },
            record: Some(RecordSummary {
                path: "run.mcap".into(),
                live: Some("127.0.0.1:8765".parse().unwrap()),
                bytes: 1517718,
                messages: 28930,
                channels: BTreeMap::from([("/truth/state".to_string(), 2405)]),
                dropped: 0,
                error: None,
            }),
        };
        let json = serde_json::to_string(&summary).unwrap();
        assert_eq!(
            serde_json::from_str::<ServerSummary>(&json).unwrap(),
            summary
        );
        let text = summary.to_string();
        assert!(
            text.contains(
                "link faults (sim control LINK_FAULT, not in the losses above): to the firmware 41 \
                 dropped, 0 delayed; from it 0 dropped, 7 delayed\n"
            ),
            "{text}"
        );
        assert!(
            text.contains(
                "firmware  udpin:127.0.0.1:53746        frames in     1995, out     3512; bytes in 80311 \
                 (skipped 96); CRC errors 2, seq lost 0, unknown ids 0, decode errors 0; \
                 peers refused 0 (0 frames)\n"
            ),
            "{text}"
        );
        assert!(
            text.contains(
                "recorded 28930 messages on 1 channels to run.mcap (1517718 bytes), live on \
                 ws://127.0.0.1:8765, 0 records dropped"
            ),
            "{text}"
        );
    }
}
