//! Link faults on the firmware link (sim control LINK_FAULT, [`protocol::sim_control::SimCommand::LinkFault`]):
//! added latency and loss, towards the firmware, from it, or both, until cleared. Realised at the server's
//! send and receive edge: a frame to the firmware is dropped (with the set probability) or held for the
//! latency before it is queued on the link; a frame from it is dropped or held before the server sees it.
//! Dropped frames never count as received or sent (nor are they recorded), and are counted here,
//! apart from the link's own losses ([`LinkFaultCounts`], in the exit summary). Held frames keep their
//! order. The draws come from a generator seeded by the run's seed, so a run is repeatable.

use std::collections::VecDeque;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use tokio::time::Instant;

/// Which way a fault applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Frames the server sends to the firmware.
    ToFirmware,
    /// Frames the firmware sends to the server.
    FromFirmware,
}

/// The fault on one direction; the default is none.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Fault {
    /// Added to every frame that is not lost.
    pub latency: Duration,
    /// Probability that a frame is lost, 0..=1.
    pub loss: f64,
}

impl Fault {
    fn is_none(&self) -> bool {
        self.latency.is_zero() && self.loss <= 0.0
    }
}

/// What the faults did, per direction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkFaultCounts {
    /// Frames to the firmware dropped by the fault.
    pub dropped_to_firmware: u64,
    /// Frames from the firmware dropped by the fault.
    pub dropped_from_firmware: u64,
    /// Frames to the firmware held for the latency.
    pub delayed_to_firmware: u64,
    /// Frames from the firmware held for the latency.
    pub delayed_from_firmware: u64,
}

/// One direction: its fault and the frames it holds, with when each is due.
#[derive(Debug)]
struct DelayLine<T> {
    fault: Fault,
    held: VecDeque<(Instant, T)>,
}

impl<T> DelayLine<T> {
    fn new() -> Self {
        Self {
            fault: Fault::default(),
            held: VecDeque::new(),
        }
    }

    /// `Some(item)` to pass on now; `None` when dropped (`dropped` counts it) or held (`delayed`).
    fn admit(
        &mut self,
        now: Instant,
        item: T,
        rng: &mut Pcg64Mcg,
        dropped: &mut u64,
        delayed: &mut u64,
    ) -> Option<T> {
        if self.fault.loss > 0.0 && rng.random::<f64>() < self.fault.loss {
            *dropped += 1;
            return None;
        }
        if self.fault.latency.is_zero() && self.held.is_empty() {
            return Some(item);
        }
        // Never ahead of a frame held before it (the latency may have been lowered since).
        let due = self
            .held
            .back()
            .map_or(now + self.fault.latency, |&(last, _)| {
                last.max(now + self.fault.latency)
            });
        self.held.push_back((due, item));
        *delayed += 1;
        None
    }

    fn next_due(&self) -> Option<Instant> {
        self.held.front().map(|&(due, _)| due)
    }

    fn due(&mut self, now: Instant) -> Option<T> {
        match self.held.front() {
            Some(&(due, _)) if due <= now => self.held.pop_front().map(|(_, item)| item),
            _ => None,
        }
    }
}

/// The faults on the firmware link: `O` is what the server sends (a frame and how), `I` what it receives.
#[derive(Debug)]
pub struct LinkFault<O, I> {
    to_firmware: DelayLine<O>,
    from_firmware: DelayLine<I>,
    rng: Pcg64Mcg,
    counts: LinkFaultCounts,
}

impl<O, I> LinkFault<O, I> {
    /// No faults; losses drawn from a generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            to_firmware: DelayLine::new(),
            from_firmware: DelayLine::new(),
            rng: Pcg64Mcg::seed_from_u64(seed ^ 0x4c49_4e4b),
            counts: LinkFaultCounts::default(),
        }
    }

    /// Sets (or with [`Fault::default`] clears) the fault of one direction. Frames already held are still
    /// delivered when due.
    pub fn set(&mut self, direction: Direction, fault: Fault) {
        match direction {
            Direction::ToFirmware => self.to_firmware.fault = fault,
            Direction::FromFirmware => self.from_firmware.fault = fault,
        }
    }

    /// The fault of one direction.
    #[cfg(test)]
    pub fn fault(&self, direction: Direction) -> Fault {
        match direction {
            Direction::ToFirmware => self.to_firmware.fault,
            Direction::FromFirmware => self.from_firmware.fault,
        }
    }

    /// Whether any fault is set or any frame still held (then every frame must pass through here, so
    /// none overtakes one held).
    pub fn is_active(&self) -> bool {
        !(self.to_firmware.fault.is_none() && self.from_firmware.fault.is_none())
            || self.next_due().is_some()
    }

    /// A frame the server sends to the firmware: `Some` to send it now, `None` when dropped or held.
    pub fn outbound(&mut self, now: Instant, item: O) -> Option<O> {
        let c = &mut self.counts;
        self.to_firmware.admit(
            now,
            item,
            &mut self.rng,
            &mut c.dropped_to_firmware,
            &mut c.delayed_to_firmware,
        )
    }

    /// A frame from the firmware: `Some` to take it now, `None` when dropped or held.
    pub fn inbound(&mut self, now: Instant, item: I) -> Option<I> {
        let c = &mut self.counts;
        self.from_firmware.admit(
            now,
            item,
            &mut self.rng,
            &mut c.dropped_from_firmware,
            &mut c.delayed_from_firmware,
        )
    }

    /// The next held frame to the firmware that is due at `now`.
    pub fn due_outbound(&mut self, now: Instant) -> Option<O> {
        self.to_firmware.due(now)
    }

    /// The next held frame from the firmware that is due at `now`.
    pub fn due_inbound(&mut self, now: Instant) -> Option<I> {
        self.from_firmware.due(now)
    }

    /// When the next held frame is due, if any is held.
    pub fn next_due(&self) -> Option<Instant> {
        match (self.to_firmware.next_due(), self.from_firmware.next_due()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// What the faults did so far.
    pub fn counts(&self) -> LinkFaultCounts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_drops_about_its_fraction_and_counts_each_direction_apart() {
        let mut fault: LinkFault<u32, u32> = LinkFault::new(7);
        let now = Instant::now();
        assert!(!fault.is_active());
        fault.set(
            Direction::ToFirmware,
            Fault {
                latency: Duration::ZERO,
                loss: 0.2,
            },
        );
        assert!(fault.is_active());
        let passed = (0..10_000)
            .filter(|&i| fault.outbound(now, i).is_some())
            .count();
        let counts = fault.counts();
        assert_eq!(counts.dropped_to_firmware as usize, 10_000 - passed);
        assert!(
            (1_800..2_200).contains(&counts.dropped_to_firmware),
            "{counts:?}"
        );
        // The other direction is untouched.
        assert!((0..100).all(|i| fault.inbound(now, i) == Some(i)));
        assert_eq!(fault.counts().dropped_from_firmware, 0);
        fault.set(Direction::ToFirmware, Fault::default());
        assert!(!fault.is_active());
        assert!((0..100).all(|i| fault.outbound(now, i) == Some(i)));
    }

    #[test]
    fn latency_holds_frames_in_order_until_due() {
        let mut fault: LinkFault<u32, u32> = LinkFault::new(1);
        let start = Instant::now();
        let ms = Duration::from_millis;
        fault.set(
            Direction::FromFirmware,
            Fault {
                latency: ms(50),
                loss: 0.0,
            },
        );
        assert_eq!(fault.inbound(start, 1), None);
        assert_eq!(fault.inbound(start + ms(10), 2), None);
        assert_eq!(fault.next_due(), Some(start + ms(50)));
        assert_eq!(fault.due_inbound(start + ms(49)), None);
        assert_eq!(fault.due_inbound(start + ms(50)), Some(1));
        assert_eq!(fault.due_inbound(start + ms(50)), None);
        // Cleared: a new frame still waits behind the one held, then all pass at once.
        fault.set(Direction::FromFirmware, Fault::default());
        assert_eq!(fault.inbound(start + ms(20), 3), None);
        assert_eq!(fault.due_inbound(start + ms(60)), Some(2));
        assert_eq!(fault.due_inbound(start + ms(60)), Some(3));
        assert_eq!(fault.next_due(), None);
        assert_eq!(fault.inbound(start + ms(70), 4), Some(4));
        assert_eq!(fault.counts().delayed_from_firmware, 3);
    }
}
