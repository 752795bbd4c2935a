//! Periodic message streams on the simulated clock (the `time_usec` of the primary HIL_SENSOR).

/// One periodic stream: due once per interval of simulated time; ground stations may change the interval
/// (MAV_CMD_SET_MESSAGE_INTERVAL) or stop it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rate {
    /// The default interval, µs.
    default_us: u64,
    /// The interval in force, µs; `None` while the stream is stopped.
    interval_us: Option<u64>,
    /// Simulated time at which the stream is due next, µs; `None` before the first message.
    next_us: Option<u64>,
}

impl Rate {
    /// A stream at `hz` messages per second of simulated time.
    pub fn from_hz(hz: f64) -> Rate {
        let default_us = (1e6 / hz).round().max(1.0) as u64;
        Rate {
            default_us,
            interval_us: Some(default_us),
            next_us: None,
        }
    }

    /// Applies a MAV_CMD_SET_MESSAGE_INTERVAL request: `interval_us` > 0 sets it, 0 restores the default,
    /// −1 stops the stream. Returns `false` for values MAVLink does not define (below −1).
    pub fn set_interval(&mut self, interval_us: f32) -> bool {
        match interval_us {
            -1.0 => self.interval_us = None,
            0.0 => self.interval_us = Some(self.default_us),
            v if v > 0.0 && v.is_finite() => self.interval_us = Some((v as u64).max(1)),
            _ => return false,
        }
        self.next_us = None;
        true
    }

    /// Whether a message is due at simulated time `now_us`; when it is, the next one is scheduled one interval
    /// later (without drift while messages keep coming, restarting after a jump back in time or a long gap).
    pub fn due(&mut self, now_us: u64) -> bool {
        let Some(interval) = self.interval_us else {
            return false;
        };
        match self.next_us {
            Some(next) if now_us < next && next - now_us <= interval => false,
            Some(next) if now_us >= next && now_us - next < interval => {
                self.next_us = Some(next + interval);
                true
            }
            _ => {
                self.next_us = Some(now_us + interval);
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count_due(rate: &mut Rate, step_us: u64, steps: u64) -> usize {
        (0..steps).filter(|i| rate.due(i * step_us)).count()
    }

    #[test]
    fn fifty_hz_at_a_250_hz_loop() {
        let mut rate = Rate::from_hz(50.0);
        // 10 s of a 4 ms loop: 500 messages.
        assert_eq!(count_due(&mut rate, 4_000, 2_500), 500);
    }

    #[test]
    fn interval_not_a_multiple_of_the_loop_does_not_drift() {
        let mut rate = Rate::from_hz(30.0);
        // 10 s of a 4 ms loop: 300 messages, not 250 (every 9th tick would drift to 27.8 Hz).
        assert_eq!(count_due(&mut rate, 4_000, 2_500), 300);
    }

    #[test]
    fn set_interval_stop_default_and_invalid() {
        let mut rate = Rate::from_hz(1.0);
        assert!(rate.set_interval(-1.0));
        assert_eq!(count_due(&mut rate, 4_000, 1_000), 0);
        assert!(rate.set_interval(100_000.0));
        assert_eq!(count_due(&mut rate, 4_000, 250), 10);
        assert!(rate.set_interval(0.0));
        assert_eq!(count_due(&mut rate, 4_000, 1_000), 4, "back to 1 Hz");
        assert!(!rate.set_interval(-5.0));
        assert!(!rate.set_interval(f32::NAN));
    }

    #[test]
    fn restarts_after_time_jumps_back() {
        let mut rate = Rate::from_hz(1.0);
        assert!(rate.due(10_000_000));
        assert!(!rate.due(10_500_000));
        assert!(rate.due(0), "a jump back in time restarts the stream");
        assert!(!rate.due(500_000));
    }
}
