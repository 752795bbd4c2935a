//! The commander's rules: take-off heights as PX4 reads MAV_CMD_NAV_TAKEOFF, the land detector, the
//! failsafe timeouts. Pure functions and small state, no flight math (that lives in `vehicle_model::control`).

/// Heights, speeds and timeouts of the commander.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommanderConfig {
    /// Take-off height when MAV_CMD_NAV_TAKEOFF's param7 is NaN (PX4's MIS_TAKEOFF_ALT), m above home.
    pub default_takeoff_height_m: f64,
    /// Lowest take-off height: a param7 altitude below home + this height flies to it, m.
    pub min_takeoff_height_m: f64,
    /// Highest height the firmware climbs to (the ultrasonic rangefinder's useful range), m above home.
    pub max_height_m: f64,
    /// Climb rate of the take-off ramp, m/s.
    pub takeoff_speed_m_s: f64,
    /// Descent rate of the landing ramp, m/s.
    pub land_speed_m_s: f64,
    /// A take-off is complete once the height is within this of its target, m.
    pub takeoff_tolerance_m: f64,
    /// How far the landing setpoint may lead the estimate downward, m.
    pub land_setpoint_lead_m: f64,
    /// Touchdown: vertical speed below this …, m/s.
    pub touchdown_speed_m_s: f64,
    /// … with the setpoint stuck at its full lead below the estimate, for this long (simulated time), s.
    pub touchdown_time_s: f64,
    /// A setpoint this far above the estimate makes an armed vehicle on the ground take off, m.
    pub liftoff_margin_m: f64,
    /// Failsafe: no primary HIL_SENSOR for this long (wall clock) while armed, s.
    pub sensor_timeout_wall_s: f64,
    /// Failsafe: no rangefinder or camera sample for this long (simulated time) while flying on it, s.
    pub aiding_timeout_s: f64,
    /// Horizontal speed between mission waypoints (PX4's MPC_XY_CRUISE), m/s.
    pub cruise_speed_m_s: f64,
    /// A mission waypoint is reached within this distance (PX4's NAV_ACC_RAD), m.
    pub acceptance_radius_m: f64,
}

impl Default for CommanderConfig {
    fn default() -> Self {
        Self {
            default_takeoff_height_m: 1.5,
            min_takeoff_height_m: 0.5,
            max_height_m: 3.5,
            takeoff_speed_m_s: 0.8,
            land_speed_m_s: 0.5,
            takeoff_tolerance_m: 0.1,
            land_setpoint_lead_m: 0.5,
            touchdown_speed_m_s: 0.15,
            touchdown_time_s: 1.0,
            liftoff_margin_m: 0.2,
            sensor_timeout_wall_s: 2.0,
            aiding_timeout_s: 0.5,
            cruise_speed_m_s: 0.5,
            acceptance_radius_m: 0.15,
        }
    }
}

/// A take-off height and, when the request was changed, the STATUSTEXT saying so.
#[derive(Debug, Clone, PartialEq)]
pub struct TakeoffHeight {
    /// Height above home to climb to, m.
    pub height_m: f64,
    /// Why the requested altitude was not used as given.
    pub notice: Option<String>,
}

impl CommanderConfig {
    /// The take-off height for MAV_CMD_NAV_TAKEOFF's param7 as PX4 reads it: an AMSL altitude, NaN for the
    /// default height; below home + the minimum height → the minimum height (MAVSDK's generic path sends a
    /// height such as 2.0 here, which PX4 also treats so); above the ceiling → the ceiling.
    pub fn takeoff_height(&self, param7_amsl_m: f32, home_alt_amsl_m: f64) -> TakeoffHeight {
        if param7_amsl_m.is_nan() {
            return TakeoffHeight {
                height_m: self.default_takeoff_height_m,
                notice: None,
            };
        }
        let requested = f64::from(param7_amsl_m);
        let height = requested - home_alt_amsl_m;
        if height.is_nan() || height < self.min_takeoff_height_m {
            TakeoffHeight {
                height_m: self.min_takeoff_height_m,
                notice: Some(format!(
                    "takeoff alt {requested:.1} m < home {home_alt_amsl_m:.1}+{:.1}: min height",
                    self.min_takeoff_height_m
                )),
            }
        } else if height > self.max_height_m {
            TakeoffHeight {
                height_m: self.max_height_m,
                notice: Some(format!(
                    "takeoff height {height:.1} m above ceiling: {:.1} m",
                    self.max_height_m
                )),
            }
        } else {
            TakeoffHeight {
                height_m: height,
                notice: None,
            }
        }
    }
}

/// Detects touchdown during a landing: the setpoint keeps leading the estimate downward by its full lead while
/// the vehicle no longer descends.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LandDetector {
    /// Simulated time the touchdown condition has held, s.
    held_s: f64,
}

impl LandDetector {
    /// One step: `lead_m` is how far the setpoint is below the estimate (NED z difference), `vel_down_m_s` the
    /// estimated vertical speed. Returns `true` once touchdown is detected.
    pub fn update(
        &mut self,
        config: &CommanderConfig,
        lead_m: f64,
        vel_down_m_s: f64,
        dt_s: f64,
    ) -> bool {
        let stuck = lead_m >= 0.9 * config.land_setpoint_lead_m;
        if stuck && vel_down_m_s.abs() < config.touchdown_speed_m_s {
            self.held_s += dt_s;
        } else {
            self.held_s = 0.0;
        }
        self.held_s >= config.touchdown_time_s
    }

    /// Forgets the condition (a new landing starts).
    pub fn reset(&mut self) {
        self.held_s = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOME: f64 = 488.0;

    #[test]
    fn nan_means_default_height() {
        let config = CommanderConfig::default();
        let t = config.takeoff_height(f32::NAN, HOME);
        assert_eq!(t.height_m, config.default_takeoff_height_m);
        assert!(t.notice.is_none());
    }

    #[test]
    fn amsl_altitude_above_home_is_flown() {
        let t = CommanderConfig::default().takeoff_height(490.0, HOME);
        assert!((t.height_m - 2.0).abs() < 1e-9);
        assert!(t.notice.is_none());
    }

    #[test]
    fn below_home_means_minimum_height_with_notice() {
        let config = CommanderConfig::default();
        // MAVSDK's generic path: param7 = 2.0 meaning "2 m", read as AMSL like PX4 does.
        let t = config.takeoff_height(2.0, HOME);
        assert_eq!(t.height_m, config.min_takeoff_height_m);
        let notice = t.notice.unwrap();
        assert!(
            notice.contains("min height") && notice.len() <= 50,
            "{notice}"
        );
    }

    #[test]
    fn above_the_ceiling_is_capped_with_notice() {
        let config = CommanderConfig::default();
        let t = config.takeoff_height(500.0, HOME);
        assert_eq!(t.height_m, config.max_height_m);
        assert!(t.notice.unwrap().len() <= 50);
    }

    #[test]
    fn touchdown_needs_a_stuck_setpoint_and_no_descent_for_the_whole_time() {
        let config = CommanderConfig::default();
        let mut detector = LandDetector::default();
        let dt = 0.004;
        // Descending normally: the setpoint leads a little, the vehicle moves at the land speed.
        for _ in 0..1000 {
            assert!(!detector.update(&config, 0.05, 0.5, dt));
        }
        // On the floor: the lead grows to its limit and the speed drops.
        let steps = (config.touchdown_time_s / dt).ceil() as usize;
        for _ in 0..steps - 1 {
            assert!(!detector.update(&config, 0.5, 0.01, dt));
        }
        assert!(detector.update(&config, 0.5, 0.01, dt));
        detector.reset();
        assert!(!detector.update(&config, 0.5, 0.01, dt));
    }
}
