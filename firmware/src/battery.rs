//! The battery the firmware reports (BATTERY_STATUS, SYS_STATUS) and flies on: what its battery monitor
//! says. In HIL that is the simulator's BATTERY_STATUS on the simulator link, taken as PX4's MAVLink
//! receiver takes it — from the own system and a component other than the autopilot's (the simulator is
//! component 51) — and read as PX4 reads it ([`protocol::mapping::read_battery_status`]: the pack is the
//! sum of the cell voltages). The charge state comes from the charge left against PX4's thresholds
//! (`BAT_LOW_THR`, `BAT_CRIT_THR`, `BAT_EMERGEN_THR`). Until a monitor is heard the battery is unknown:
//! SYS_STATUS says so (voltage u16::MAX, current and remaining −1) and no BATTERY_STATUS is sent.
//!
//! The heard voltage over the full pack of the firmware's airframe file (its `[battery]`, as PX4 is told
//! `BAT1_N_CELLS` × `BAT1_V_CHARGED`) is the supply fraction the actuator layer compensates (PX4's
//! `MC_BAT_SCALE_EN`), so the vehicle keeps its thrust as the pack sags and drains.

use mavlink::dialects::common::MavBatteryChargeState;

/// The charge left (0..1) below which the battery is low, critical, an emergency (PX4's `BAT_LOW_THR`,
/// `BAT_CRIT_THR`, `BAT_EMERGEN_THR`, their defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryThresholds {
    /// Below this the charge state is LOW.
    pub low: f64,
    /// Below this, CRITICAL.
    pub critical: f64,
    /// Below this, EMERGENCY.
    pub emergency: f64,
}

impl Default for BatteryThresholds {
    /// PX4's defaults: 15 %, 7 %, 5 %.
    fn default() -> Self {
        Self {
            low: 0.15,
            critical: 0.07,
            emergency: 0.05,
        }
    }
}

impl BatteryThresholds {
    /// The charge state of a battery with `remaining` (0..1) left, the lowest threshold first (as PX4).
    pub fn charge_state(&self, remaining: f64) -> MavBatteryChargeState {
        if remaining < self.emergency {
            MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_EMERGENCY
        } else if remaining < self.critical {
            MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL
        } else if remaining < self.low {
            MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW
        } else {
            MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn charge_states_follow_px4s_thresholds() {
        let thresholds = BatteryThresholds::default();
        let states = [0.9, 0.15, 0.1, 0.06, 0.01].map(|r| thresholds.charge_state(r));
        assert_eq!(
            states,
            [
                MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
                MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
                MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW,
                MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL,
                MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_EMERGENCY,
            ]
        );
    }
}
