//! Serial link budget: do the configured message rates fit the line?
//!
//! An 8N1 line carries baud/10 bytes per second in each direction. The bench sends HIL_SENSOR at the IMU
//! rate, DISTANCE_SENSOR at the rangefinder rate, LANDING_TARGET and VISION_POSITION_ESTIMATE at the
//! camera rate, HIL_GPS when enabled and HEARTBEAT (every cycle until the firmware first answers, so
//! counted at the IMU rate); the firmware answers with
//! HIL_ACTUATOR_CONTROLS, counted here at the IMU rate. Frame sizes are the MAVLink 2 worst case
//! (full payload with extensions, 12 bytes of framing). Either direction above [`LIMIT_FRACTION`] of the
//! line is refused (or, with `--allow-overbudget`, only warned about).

use std::fmt;

use mavlink::dialects::common::{
    DISTANCE_SENSOR_DATA, HEARTBEAT_DATA, HIL_ACTUATOR_CONTROLS_DATA, HIL_GPS_DATA,
    HIL_SENSOR_DATA, LANDING_TARGET_DATA, VISION_POSITION_ESTIMATE_DATA,
};

use crate::config::Config;

/// Share of the line the configured rates may use.
pub const LIMIT_FRACTION: f64 = 0.8;
/// MAVLink 2 framing: 10 header bytes and a 2-byte CRC (unsigned).
const MAVLINK2_OVERHEAD: usize = 12;

/// One message stream on the line.
#[derive(Debug, Clone, PartialEq)]
pub struct BudgetItem {
    /// Message name.
    pub message: &'static str,
    /// Messages per second.
    pub rate_hz: f64,
    /// Bytes per frame (worst case).
    pub frame_bytes: usize,
}

impl BudgetItem {
    fn new(message: &'static str, rate_hz: f64, payload_len: usize) -> Self {
        Self {
            message,
            rate_hz,
            frame_bytes: payload_len + MAVLINK2_OVERHEAD,
        }
    }

    /// Bytes per second of this stream.
    pub fn bytes_per_s(&self) -> f64 {
        self.rate_hz * self.frame_bytes as f64
    }
}

/// The streams of both directions of a serial firmware link, against its capacity.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkBudget {
    /// Line speed, baud (8N1: 10 bits per byte).
    pub baud: u32,
    /// Bench → firmware.
    pub outbound: Vec<BudgetItem>,
    /// Firmware → bench.
    pub inbound: Vec<BudgetItem>,
}

/// The configured rates do not fit the line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "serial link over budget: {0}\nlower --imu-hz (or the sensor rates in the airframe's [sensors]), \
     use a faster line, or pass --allow-overbudget to run anyway"
)]
pub struct OverBudget(pub LinkBudget);

fn total(items: &[BudgetItem]) -> f64 {
    items.iter().map(BudgetItem::bytes_per_s).sum()
}

impl LinkBudget {
    /// The streams `config` implies on a line of `baud`.
    pub fn new(config: &Config, baud: u32) -> Self {
        let sensors = &config.airframe.sensors;
        let imu_hz = f64::from(config.imu_rate_hz);
        let mut outbound = vec![
            BudgetItem::new("HIL_SENSOR", imu_hz, HIL_SENSOR_DATA::ENCODED_LEN),
            BudgetItem::new(
                "HEARTBEAT (until answered)",
                imu_hz,
                HEARTBEAT_DATA::ENCODED_LEN,
            ),
            BudgetItem::new(
                "DISTANCE_SENSOR",
                sensors.rangefinder.rate_hz,
                DISTANCE_SENSOR_DATA::ENCODED_LEN,
            ),
            BudgetItem::new(
                "LANDING_TARGET",
                sensors.camera.rate_hz,
                LANDING_TARGET_DATA::ENCODED_LEN,
            ),
            BudgetItem::new(
                "VISION_POSITION_ESTIMATE",
                sensors.camera.rate_hz,
                VISION_POSITION_ESTIMATE_DATA::ENCODED_LEN,
            ),
        ];
        if sensors.gps.enabled {
            outbound.push(BudgetItem::new(
                "HIL_GPS",
                sensors.gps.rate_hz,
                HIL_GPS_DATA::ENCODED_LEN,
            ));
        }
        let inbound = vec![BudgetItem::new(
            "HIL_ACTUATOR_CONTROLS",
            imu_hz,
            HIL_ACTUATOR_CONTROLS_DATA::ENCODED_LEN,
        )];
        Self {
            baud,
            outbound,
            inbound,
        }
    }

    /// What the line carries per direction, B/s.
    pub fn line_bytes_per_s(&self) -> f64 {
        f64::from(self.baud) / 10.0
    }

    /// Bench → firmware, B/s.
    pub fn outbound_bytes_per_s(&self) -> f64 {
        total(&self.outbound)
    }

    /// Firmware → bench, B/s.
    pub fn inbound_bytes_per_s(&self) -> f64 {
        total(&self.inbound)
    }

    /// True when both directions stay within [`LIMIT_FRACTION`] of the line.
    pub fn fits(&self) -> bool {
        let limit = LIMIT_FRACTION * self.line_bytes_per_s();
        self.outbound_bytes_per_s() <= limit && self.inbound_bytes_per_s() <= limit
    }

    /// `Ok` with the budget when it fits, [`OverBudget`] otherwise.
    pub fn check(self) -> Result<LinkBudget, OverBudget> {
        if self.fits() {
            Ok(self)
        } else {
            Err(OverBudget(self))
        }
    }
}

impl fmt::Display for LinkBudget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let line = self.line_bytes_per_s();
        write!(
            f,
            "{} baud 8N1 carries {:.0} B/s per direction, limit {:.0}% = {:.0} B/s",
            self.baud,
            line,
            LIMIT_FRACTION * 100.0,
            LIMIT_FRACTION * line
        )?;
        for (direction, items) in [
            ("bench → firmware", &self.outbound),
            ("firmware → bench", &self.inbound),
        ] {
            let sum = total(items);
            write!(
                f,
                "\n  {direction}: {sum:.0} B/s ({:.1}% of the line)",
                100.0 * sum / line
            )?;
            for item in items {
                write!(
                    f,
                    "\n    {:<26} {:>7.1} Hz × {:>3} B = {:>7.0} B/s",
                    item.message,
                    item.rate_hz,
                    item.frame_bytes,
                    item.bytes_per_s()
                )?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::iris_config;

    #[test]
    fn hil_sensor_frame_is_77_bytes() {
        let budget = LinkBudget::new(&iris_config(), 921_600);
        assert_eq!(budget.outbound[0].message, "HIL_SENSOR");
        assert_eq!(budget.outbound[0].frame_bytes, 77);
        assert_eq!(budget.line_bytes_per_s(), 92_160.0);
    }

    #[test]
    fn refuses_1khz_imu_on_921600_naming_the_numbers() {
        let mut config = iris_config();
        config.imu_rate_hz = 1000;
        let err = LinkBudget::new(&config, 921_600).check().unwrap_err();
        let text = err.to_string();
        assert!(err.0.outbound_bytes_per_s() > 0.8 * 92_160.0);
        for needle in [
            "921600 baud",
            "92160 B/s",
            "73728 B/s",
            "HIL_SENSOR",
            "1000.0 Hz",
            "77000 B/s",
            "--allow-overbudget",
        ] {
            assert!(text.contains(needle), "`{needle}` missing from:\n{text}");
        }
    }

    #[test]
    fn accepts_250hz_imu_on_921600() {
        let budget = LinkBudget::new(&iris_config(), 921_600)
            .check()
            .expect("250 Hz fits");
        let share = budget.outbound_bytes_per_s() / budget.line_bytes_per_s();
        assert!(share > 0.2 && share < 0.4, "{budget}");
    }
}
