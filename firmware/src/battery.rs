//! The battery the firmware reports (BATTERY_STATUS, SYS_STATUS): a charge count from the current its motor
//! commands draw, the resting voltage from the charge left, the sag under load from the internal
//! resistance. The simulator has no battery of its own yet, so this is the firmware's estimate, as PX4 SITL's
//! `battery_simulator` is PX4's; the parameters carry PX4's names (`BAT1_*`).

use vehicle_model::MotorCommands;

/// Battery and power-draw parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryConfig {
    /// Cells in series (BAT1_N_CELLS).
    pub cells: u8,
    /// Resting voltage of a full cell, V (BAT1_V_CHARGED).
    pub full_cell_v: f64,
    /// Resting voltage of an empty cell, V (BAT1_V_EMPTY).
    pub empty_cell_v: f64,
    /// Capacity, mAh (BAT1_CAPACITY).
    pub capacity_mah: f64,
    /// Pack internal resistance, Ω (BAT1_R_INTERNAL).
    pub internal_resistance_ohm: f64,
    /// Current one motor draws at full command, A; it scales with the command cubed (rotor power ∝ ω³).
    pub motor_max_current_a: f64,
    /// Current of the avionics, A.
    pub idle_current_a: f64,
}

impl Default for BatteryConfig {
    /// A 4S 5000 mAh pack (PX4's SITL battery voltages); about 10 A at an Iris hover.
    fn default() -> Self {
        Self {
            cells: 4,
            full_cell_v: 4.05,
            empty_cell_v: 3.5,
            capacity_mah: 5000.0,
            internal_resistance_ohm: 0.02,
            motor_max_current_a: 7.0,
            idle_current_a: 0.3,
        }
    }
}

/// The battery's state as reported.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BatteryState {
    /// Charge drawn since start, mAh.
    pub consumed_mah: f64,
    /// Present current, A.
    pub current_a: f64,
}

impl BatteryState {
    /// One control period: the current the motor commands draw for `dt_s`.
    pub fn update(&mut self, config: &BatteryConfig, motors: &MotorCommands, dt_s: f64) {
        let motor_a: f64 = motors
            .iter()
            .map(|u| config.motor_max_current_a * u.clamp(0.0, 1.0).powi(3))
            .sum();
        self.current_a = config.idle_current_a + motor_a;
        self.consumed_mah += self.current_a * dt_s / 3.6;
    }

    /// Fraction of the capacity left, 0..1.
    pub fn remaining(&self, config: &BatteryConfig) -> f64 {
        (1.0 - self.consumed_mah / config.capacity_mah).clamp(0.0, 1.0)
    }

    /// Terminal voltage: the resting voltage, linear in the charge left between empty and full, less the
    /// sag under the present current, V.
    pub fn voltage_v(&self, config: &BatteryConfig) -> f64 {
        let cell = config.empty_cell_v
            + self.remaining(config) * (config.full_cell_v - config.empty_cell_v);
        f64::from(config.cells) * cell - config.internal_resistance_ohm * self.current_a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_at_rest_sags_under_load_and_drains() {
        let config = BatteryConfig::default();
        let mut battery = BatteryState::default();
        battery.update(&config, &[0.0; 4], 0.004);
        assert!((battery.voltage_v(&config) - (16.2 - 0.02 * 0.3)).abs() < 1e-3);
        let hover = [0.72; 4];
        battery.update(&config, &hover, 0.004);
        assert!(
            (9.0..12.0).contains(&battery.current_a),
            "{} A at hover",
            battery.current_a
        );
        let loaded = battery.voltage_v(&config);
        assert!(loaded < 16.2 - 0.15, "sag: {loaded} V");
        // Ten minutes of hover: about a third of 5000 mAh.
        for _ in 0..150_000 {
            battery.update(&config, &hover, 0.004);
        }
        let remaining = battery.remaining(&config);
        assert!((0.55..0.75).contains(&remaining), "{remaining}");
        assert!(battery.voltage_v(&config) < loaded);
    }
}
