//! The battery: a LiPo pack feeding the motors, from the airframe file's optional `[battery]` table.
//!
//! Power: each rotor takes the shaft power its drag torque asks, P = d·ω³ (the airframe's
//! `drag_coeff_nm_per_rad2_s2`, [`crate::rotor::shaft_power_w`]); the pack delivers P / η (η the motors'
//! and ESCs' efficiency, `efficiency`) plus the avionics' current. Terminal voltage V = V_oc(SoC) − I·R
//! with the open-circuit voltage interpolated on the cell curve over the state of charge; for a given
//! electrical power the current solves V·I_motors = P / η (the upper root of the quadratic: the pack's
//! working point; beyond the power it can give, its maximum-power point V = V_oc / 2). The charge is
//! counted down by the current; the state of charge stops at 0 (the model does not simulate
//! over-discharge: an empty pack keeps its empty voltage).
//!
//! Voltage drives the motors: the speed a command aims at scales with V / V_nominal (V_nominal = 3.7 V per
//! cell, the voltage motor data are quoted at and where the airframe's motor gain K holds;
//! [`crate::rotor::speed_target_rad_s`], which also keeps it within the motor's speed limit), so a sagging
//! or draining pack needs more command for the same thrust and lowers the top speed, and a fresh pack
//! reaches the limit before command 1.
//!
//! ```toml
//! [battery]               # optional; every key optional, defaults: a 4S 10 Ah LiPo (BatteryConfig::default)
//! cells = 4
//! capacity_mah = 10000.0
//! internal_resistance_ohm = 0.02     # the pack's
//! efficiency = 0.8                   # shaft power / electrical power of motors and ESCs
//! avionics_current_a = 0.5
//! open_circuit_cell_v = [[0.0, 3.27], [0.5, 3.82], [1.0, 4.2]]   # [state of charge 0..1, V], rising
//! ```

use serde::Deserialize;

use crate::limits::{Range, number};

/// A LiPo cell's nominal voltage, V: motor and propeller data (and so the airframe's motor gain) are quoted
/// at it.
pub const NOMINAL_CELL_V: f64 = 3.7;

/// The pack and what draws from it, as the airframe file gives them.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BatteryConfig {
    /// Cells in series.
    pub cells: u32,
    /// Capacity, mAh.
    pub capacity_mah: f64,
    /// Internal resistance of the whole pack (cells, wiring, connectors), Ω.
    pub internal_resistance_ohm: f64,
    /// η: shaft power of the rotors over the electrical power the motors and ESCs take, 0 < η ≤ 1.
    pub efficiency: f64,
    /// Current of everything but the motors (flight controller, receiver, camera), A.
    pub avionics_current_a: f64,
    /// Open-circuit voltage of one cell over the state of charge: `[soc, V]` pairs, soc from 0 to 1
    /// rising, voltage not falling.
    pub open_circuit_cell_v: Vec<[f64; 2]>,
}

impl Default for BatteryConfig {
    /// A 4S 10 000 mAh LiPo (a resting cell's usual curve, 3.27 V empty to 4.2 V full; 5 mΩ per cell),
    /// motors and ESCs at 80 %, 0.5 A of avionics: sized for the Iris-like quad, whose Gazebo moment
    /// constant makes it take about 700 W of shaft power at hover (`fixtures/airframes/README.md`).
    fn default() -> Self {
        Self {
            cells: 4,
            capacity_mah: 10_000.0,
            internal_resistance_ohm: 0.02,
            efficiency: 0.8,
            avionics_current_a: 0.5,
            open_circuit_cell_v: vec![
                [0.0, 3.27],
                [0.05, 3.61],
                [0.1, 3.69],
                [0.2, 3.73],
                [0.3, 3.77],
                [0.4, 3.79],
                [0.5, 3.82],
                [0.6, 3.87],
                [0.7, 3.92],
                [0.8, 3.98],
                [0.9, 4.06],
                [1.0, 4.2],
            ],
        }
    }
}

/// Why a `[battery]` table was refused: the key (`battery.…`) and the reason.
#[derive(Debug, Clone, PartialEq)]
pub struct BatteryConfigError {
    /// Dotted path of the offending key, e.g. `battery.capacity_mah`.
    pub field: String,
    /// What is wrong with its value.
    pub reason: String,
}

/// Cells in series: MAVLink's BATTERY_STATUS carries at most 10 cell voltages in `voltages`.
pub const CELLS: Range = Range::new(1.0, 10.0, "cells");
const CAPACITY_MAH: Range = Range::new(1.0, 1e6, "mAh");
const RESISTANCE_OHM: Range = Range::new(0.0, 10.0, "Ohm");
const EFFICIENCY: Range = Range::new(0.01, 1.0, "");
const AVIONICS_CURRENT_A: Range = Range::new(0.0, 100.0, "A");
const CELL_V: Range = Range::new(0.5, 5.0, "V");

impl BatteryConfig {
    /// A supply that never sags or drains: no resistance, a flat curve at the nominal voltage, so the
    /// motors get exactly the gain K (tests of the ideal plant).
    pub fn ideal() -> Self {
        Self {
            internal_resistance_ohm: 0.0,
            open_circuit_cell_v: vec![[0.0, NOMINAL_CELL_V], [1.0, NOMINAL_CELL_V]],
            ..Self::default()
        }
    }

    /// Checks every value (finite, within the ranges above; the curve from soc 0 to 1, rising, its
    /// voltage not falling). The error names the key, e.g. `battery.open_circuit_cell_v[2]`.
    pub fn validate(&self) -> Result<(), BatteryConfigError> {
        let fail = |key: String, reason: String| BatteryConfigError {
            field: format!("battery.{key}"),
            reason,
        };
        let within = |key: &str, value: f64, range: &Range| {
            if range.contains(value) {
                Ok(())
            } else {
                Err(fail(
                    key.to_owned(),
                    format!("must be within {range}, got {}", number(value)),
                ))
            }
        };
        within("cells", f64::from(self.cells), &CELLS)?;
        within("capacity_mah", self.capacity_mah, &CAPACITY_MAH)?;
        within(
            "internal_resistance_ohm",
            self.internal_resistance_ohm,
            &RESISTANCE_OHM,
        )?;
        within("efficiency", self.efficiency, &EFFICIENCY)?;
        within(
            "avionics_current_a",
            self.avionics_current_a,
            &AVIONICS_CURRENT_A,
        )?;
        let curve = &self.open_circuit_cell_v;
        if curve.len() < 2 {
            return Err(fail(
                "open_circuit_cell_v".into(),
                format!(
                    "needs at least 2 [soc, V] points (soc 0 and 1), got {}",
                    curve.len()
                ),
            ));
        }
        for (i, &[soc, volts]) in curve.iter().enumerate() {
            let key = format!("open_circuit_cell_v[{i}]");
            if !(soc.is_finite() && (0.0..=1.0).contains(&soc)) {
                return Err(fail(
                    key,
                    format!("state of charge must be within 0..=1, got {}", number(soc)),
                ));
            }
            within(&key, volts, &CELL_V)?;
            if let Some(&[previous_soc, previous_volts]) = i.checked_sub(1).map(|j| &curve[j]) {
                if soc <= previous_soc {
                    return Err(fail(
                        key,
                        format!("state of charge must rise, got {soc} after {previous_soc}"),
                    ));
                }
                if volts < previous_volts {
                    return Err(fail(
                        key,
                        format!(
                            "voltage must not fall as the charge rises, got {volts} V after {previous_volts} V"
                        ),
                    ));
                }
            }
        }
        let (first, last) = (curve[0][0], curve[curve.len() - 1][0]);
        if first != 0.0 || last != 1.0 {
            return Err(fail(
                "open_circuit_cell_v".into(),
                format!("must run from state of charge 0 to 1, got {first} to {last}"),
            ));
        }
        Ok(())
    }

    /// Open-circuit voltage of the pack at a state of charge (clamped to 0..1), V.
    pub fn open_circuit_v(&self, state_of_charge: f64) -> f64 {
        let soc = state_of_charge.clamp(0.0, 1.0);
        let curve = &self.open_circuit_cell_v;
        let cell_v = curve
            .windows(2)
            .find(|pair| soc <= pair[1][0])
            .map(|pair| {
                let ([s0, v0], [s1, v1]) = (pair[0], pair[1]);
                v0 + (v1 - v0) * (soc - s0) / (s1 - s0)
            })
            .unwrap_or(curve[curve.len() - 1][1]);
        f64::from(self.cells) * cell_v
    }

    /// V_full: the open-circuit voltage of a full pack, V.
    pub fn full_v(&self) -> f64 {
        self.open_circuit_v(1.0)
    }

    /// V_nominal: [`NOMINAL_CELL_V`] per cell, the voltage at which the motor gain K holds, V.
    pub fn nominal_v(&self) -> f64 {
        f64::from(self.cells) * NOMINAL_CELL_V
    }

    /// A terminal voltage (V) over V_nominal: the fraction of the motor gain K a command gets.
    pub fn supply_fraction(&self, voltage_v: f64) -> f64 {
        voltage_v / self.nominal_v()
    }
}

/// The pack as a battery monitor (a power module) reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryReading {
    /// Cells in series.
    pub cells: u32,
    /// Terminal voltage under the present load, V.
    pub voltage_v: f64,
    /// Current drawn, A.
    pub current_a: f64,
    /// Charge drawn since the pack was full, mAh.
    pub consumed_mah: f64,
    /// State of charge, 0..1.
    pub remaining: f64,
}

/// The pack's state: charge drawn, and the working point of the latest draw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Battery {
    consumed_mah: f64,
    voltage_v: f64,
    current_a: f64,
}

impl Battery {
    /// A full pack at rest.
    pub fn full(config: &BatteryConfig) -> Battery {
        Battery {
            consumed_mah: 0.0,
            voltage_v: config.full_v(),
            current_a: 0.0,
        }
    }

    /// State of charge, 0..1.
    pub fn state_of_charge(&self, config: &BatteryConfig) -> f64 {
        (1.0 - self.consumed_mah / config.capacity_mah).clamp(0.0, 1.0)
    }

    /// Draws what the rotors' shaft power (W) and the avionics ask for `dt_s`: sets the working point
    /// (terminal voltage, current) at the present charge, then counts the charge down.
    pub fn draw(&mut self, config: &BatteryConfig, shaft_power_w: f64, dt_s: f64) {
        let motors_w = if shaft_power_w.is_finite() {
            shaft_power_w.max(0.0) / config.efficiency
        } else {
            0.0
        };
        let r = config.internal_resistance_ohm;
        // Terminal voltage with the avionics alone; the motors' power then solves V² − a·V + R·P = 0.
        let a = config.open_circuit_v(self.state_of_charge(config)) - r * config.avionics_current_a;
        let discriminant = a * a - 4.0 * r * motors_w;
        self.voltage_v = (a + discriminant.max(0.0).sqrt()) / 2.0;
        self.current_a = config.avionics_current_a
            + if self.voltage_v > 0.0 {
                motors_w / self.voltage_v
            } else {
                0.0
            };
        if dt_s.is_finite() && dt_s > 0.0 {
            self.consumed_mah += self.current_a * dt_s / 3.6;
        }
    }

    /// The present terminal voltage over V_nominal ([`BatteryConfig::supply_fraction`]).
    pub fn supply_fraction(&self, config: &BatteryConfig) -> f64 {
        config.supply_fraction(self.voltage_v)
    }

    /// What a battery monitor reads now.
    pub fn reading(&self, config: &BatteryConfig) -> BatteryReading {
        BatteryReading {
            cells: config.cells,
            voltage_v: self.voltage_v,
            current_a: self.current_a,
            consumed_mah: self.consumed_mah,
            remaining: self.state_of_charge(config),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::airframe::fixtures;
    use crate::rotor;

    const G: f64 = 9.80665;

    /// Shaft power of the Iris-like quad's four rotors at hover, W.
    fn hover_shaft_power_w() -> f64 {
        let iris = fixtures::iris_x();
        let hover = iris.hover_speed_rad_s(G);
        4.0 * rotor::shaft_power_w(&iris, hover)
    }

    #[test]
    fn hover_current_sags_the_voltage_by_the_internal_resistance() {
        let config = BatteryConfig::default();
        let mut battery = Battery::full(&config);
        assert_eq!(battery.reading(&config).voltage_v, 16.8);
        let shaft_w = hover_shaft_power_w();
        assert!((690.0..710.0).contains(&shaft_w), "{shaft_w} W at hover");
        battery.draw(&config, shaft_w, 0.004);
        let reading = battery.reading(&config);
        // The working point: V·I = P/η + V·I_avionics, V = V_oc − R·I.
        let electrical_w = shaft_w / config.efficiency + reading.voltage_v * 0.5;
        assert!((reading.voltage_v * reading.current_a - electrical_w).abs() < 1e-9);
        assert!(
            (reading.voltage_v - (16.8 - 0.02 * reading.current_a)).abs() < 1e-12,
            "{reading:?}"
        );
        assert!(
            (50.0..60.0).contains(&reading.current_a),
            "{} A at hover",
            reading.current_a
        );
        // Resting again: no sag.
        battery.draw(&config, 0.0, 0.004);
        let rest = battery.reading(&config);
        assert!(
            (rest.voltage_v - (config.open_circuit_v(rest.remaining) - 0.02 * 0.5)).abs() < 1e-6
        );
    }

    #[test]
    fn charge_is_counted_down_by_the_current_and_the_voltage_follows_the_curve() {
        let config = BatteryConfig::default();
        let mut battery = Battery::full(&config);
        let shaft_w = hover_shaft_power_w();
        battery.draw(&config, shaft_w, 0.004);
        let first = battery.reading(&config);
        // Five minutes of hover at 4 ms steps.
        let mut drawn_as = first.current_a * 0.004;
        for _ in 1..75_000 {
            battery.draw(&config, shaft_w, 0.004);
            drawn_as += battery.reading(&config).current_a * 0.004;
        }
        let later = battery.reading(&config);
        assert!((later.consumed_mah - drawn_as / 3.6).abs() < 1e-6);
        assert!(
            (later.remaining - (1.0 - later.consumed_mah / 10_000.0)).abs() < 1e-12,
            "{later:?}"
        );
        assert!((0.45..0.6).contains(&later.remaining), "{later:?}");
        assert!(
            later.voltage_v < first.voltage_v - 0.5,
            "{first:?} → {later:?}"
        );
        assert!(
            later.current_a > first.current_a,
            "same power at a lower voltage"
        );
        // Drained: the charge stops at 0, the empty voltage stays.
        for _ in 0..200_000 {
            battery.draw(&config, shaft_w, 0.004);
        }
        let empty = battery.reading(&config);
        assert_eq!(empty.remaining, 0.0);
        assert!(empty.voltage_v.is_finite() && empty.voltage_v < 4.0 * 3.27);
    }

    #[test]
    fn the_curve_is_interpolated_and_a_power_beyond_the_pack_meets_its_maximum_power_point() {
        let config = BatteryConfig::default();
        assert!((config.open_circuit_v(0.55) - 4.0 * 3.845).abs() < 1e-12);
        assert_eq!(config.open_circuit_v(-1.0), 4.0 * 3.27);
        assert_eq!(config.full_v(), 16.8);
        let mut battery = Battery::full(&config);
        battery.draw(&config, 1e9, 0.004);
        let reading = battery.reading(&config);
        assert!((reading.voltage_v - (16.8 - 0.02 * 0.5) / 2.0).abs() < 1e-9);
        let mut ideal = Battery::full(&BatteryConfig::ideal());
        ideal.draw(&BatteryConfig::ideal(), 700.0, 3600.0);
        assert_eq!(ideal.supply_fraction(&BatteryConfig::ideal()), 1.0);
    }

    #[test]
    fn bad_values_name_their_key() {
        let refused = |config: BatteryConfig| config.validate().expect_err("refused");
        let e = refused(BatteryConfig {
            cells: 0,
            ..BatteryConfig::default()
        });
        assert_eq!(e.field, "battery.cells");
        assert_eq!(e.reason, "must be within 1..=10 cells, got 0");
        let e = refused(BatteryConfig {
            efficiency: 1.5,
            ..BatteryConfig::default()
        });
        assert_eq!(e.field, "battery.efficiency");
        let e = refused(BatteryConfig {
            capacity_mah: f64::NAN,
            ..BatteryConfig::default()
        });
        assert_eq!(e.field, "battery.capacity_mah");
        let e = refused(BatteryConfig {
            open_circuit_cell_v: vec![[0.0, 3.3], [0.5, 3.2], [1.0, 4.2]],
            ..BatteryConfig::default()
        });
        assert_eq!(e.field, "battery.open_circuit_cell_v[1]");
        assert!(e.reason.contains("must not fall"), "{}", e.reason);
        let e = refused(BatteryConfig {
            open_circuit_cell_v: vec![[0.0, 3.3], [0.8, 4.2]],
            ..BatteryConfig::default()
        });
        assert_eq!(e.field, "battery.open_circuit_cell_v");
        let e = refused(BatteryConfig {
            open_circuit_cell_v: vec![[0.0, 3.3], [0.0, 4.2], [1.0, 4.2]],
            ..BatteryConfig::default()
        });
        assert_eq!(e.field, "battery.open_circuit_cell_v[1]");
        assert!(BatteryConfig::default().validate().is_ok());
        assert!(BatteryConfig::ideal().validate().is_ok());
    }
}
