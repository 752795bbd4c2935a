//! Actuator layer: mixer inversion with prioritised saturation, then first-order motor lag compensation.

use nalgebra::{Matrix4, Vector4};

use super::TorqueThrust;
use super::gains::ActuatorGains;
use crate::airframe::MotorParams;
use crate::{Airframe, MotorCommands, ROTOR_COUNT, rotor};

/// ω² = A⁻¹·[U₁, τ_x, τ_y, τ_z], saturated, ω_d = √ω², u = (T·ω̇_d + ω_d)/(K·s) clamped to `[0, 1]`, s the
/// supply's voltage over the pack's nominal voltage ([`ActuatorController::set_supply_fraction`], 1 until
/// told: the compensation of a sagging and draining battery PX4 makes with `MC_BAT_SCALE_EN`).
///
/// Saturation keeps every ω² within [Ω_min², Ω_top²] (Ω_top = min(Ω_max, K·s): the speed command 1 holds) in
/// priority order: roll and pitch torque first (scaled down only if no collective thrust fits them), then the
/// collective thrust (shifted as little as possible), then yaw torque (scaled down to what is left).
/// ω̇_d is the derivative of ω_d through a first-order filter; T is the motor's time constant up or down.
/// The layer also runs the motor model on its own commands: that rotor-speed estimate feeds the attitude
/// layer's gyroscopic and flapping terms.
#[derive(Debug, Clone, PartialEq)]
pub struct ActuatorController {
    /// A⁻¹: ω² per unit of [U₁, τ_x, τ_y, τ_z].
    mixer_inverse: Matrix4<f64>,
    min_speed_sq: f64,
    top_speed_sq: f64,
    max_thrust_n: f64,
    motor: MotorParams,
    gains: ActuatorGains,
    /// ω_d through the derivative filter.
    filtered_speed_rad_s: [f64; ROTOR_COUNT],
    /// The motor model run on the commands sent.
    speed_estimate_rad_s: [f64; ROTOR_COUNT],
    /// s: the supply's voltage over the pack's nominal voltage.
    supply_fraction: f64,
}

impl ActuatorController {
    /// An actuator layer for this airframe's mixer and motors.
    pub fn new(airframe: &Airframe, gains: &ActuatorGains) -> Self {
        let mixer = airframe.mixer();
        // A valid airframe's mixer is invertible; the pseudo-inverse only differs for a degenerate one.
        let mixer_inverse = mixer.try_inverse().unwrap_or_else(|| {
            mixer
                .pseudo_inverse(1e-12)
                .unwrap_or_else(|_| Matrix4::zeros())
        });
        let motor = &airframe.motor;
        let top_speed = motor.max_speed_rad_s.min(motor.gain_rad_s);
        let top_speed_sq = top_speed * top_speed;
        Self {
            mixer_inverse,
            min_speed_sq: motor.min_speed_rad_s.powi(2),
            top_speed_sq,
            max_thrust_n: mixer.row(0).sum() * top_speed_sq,
            motor: *motor,
            gains: *gains,
            filtered_speed_rad_s: [0.0; ROTOR_COUNT],
            speed_estimate_rad_s: [0.0; ROTOR_COUNT],
            supply_fraction: 1.0,
        }
    }

    /// The supply's terminal voltage over the pack's nominal voltage (where the motor gain K holds), from
    /// a battery monitor: commands are scaled up by its inverse and the top speed down by it.
    /// A value that is not finite or outside 0.1..=1.5 is ignored (no monitor, or a broken one).
    pub fn set_supply_fraction(&mut self, supply_fraction: f64) {
        if !(supply_fraction.is_finite() && (0.1..=1.5).contains(&supply_fraction)) {
            return;
        }
        self.supply_fraction = supply_fraction;
        let top_speed = self
            .motor
            .max_speed_rad_s
            .min(self.motor.gain_rad_s * supply_fraction);
        self.top_speed_sq = top_speed * top_speed;
    }

    /// New gains in flight (the filter and the motor model keep their state).
    pub fn set_gains(&mut self, gains: &ActuatorGains) {
        self.gains = *gains;
    }

    /// Collective thrust with every rotor at its top speed, N.
    pub fn max_thrust_n(&self) -> f64 {
        self.max_thrust_n
    }

    /// The motor model's rotor speeds under the commands sent so far, rad/s, output order.
    pub fn rotor_speed_estimate_rad_s(&self) -> &[f64; ROTOR_COUNT] {
        &self.speed_estimate_rad_s
    }

    /// Overrides the rotor-speed estimate (and the derivative filter's state) with known speeds.
    pub fn set_rotor_speed_estimate(&mut self, rotor_speed_rad_s: [f64; ROTOR_COUNT]) {
        self.speed_estimate_rad_s = rotor_speed_rad_s;
        self.filtered_speed_rad_s = rotor_speed_rad_s;
    }

    /// The saturated squared rotor speeds for a thrust and torque demand, output order, (rad/s)².
    pub fn allocate(&self, demand: &TorqueThrust) -> Vector4<f64> {
        let m = &self.mixer_inverse;
        let thrust_col = m.column(0).map(|c| c.max(1e-12));
        let tau = &demand.torque_frd_nm;
        let roll_pitch = m.column(1) * tau.x + m.column(2) * tau.y;
        let yaw = m.column(3) * tau.z;
        let (low, high) = (self.min_speed_sq, self.top_speed_sq);

        // Largest roll/pitch scale k ≤ 1 for which some thrust t fits: for all i, j
        // (low − k·rpᵢ)/cᵢ ≤ (high − k·rpⱼ)/cⱼ.
        let mut scale = 1.0f64;
        for i in 0..ROTOR_COUNT {
            for j in 0..ROTOR_COUNT {
                let coef = roll_pitch[j] / thrust_col[j] - roll_pitch[i] / thrust_col[i];
                let room = high / thrust_col[j] - low / thrust_col[i];
                if coef > 0.0 {
                    scale = scale.min(room / coef);
                }
            }
        }
        let roll_pitch = roll_pitch * scale.max(0.0);
        let (mut thrust_low, mut thrust_high) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..ROTOR_COUNT {
            thrust_low = thrust_low.max((low - roll_pitch[i]) / thrust_col[i]);
            thrust_high = thrust_high.min((high - roll_pitch[i]) / thrust_col[i]);
        }
        let thrust = demand.thrust_n.max(thrust_low).min(thrust_high);
        let base = thrust_col * thrust + roll_pitch;

        // Yaw gets what is left.
        let mut yaw_scale = 1.0f64;
        for i in 0..ROTOR_COUNT {
            if yaw[i] > 0.0 {
                yaw_scale = yaw_scale.min((high - base[i]) / yaw[i]);
            } else if yaw[i] < 0.0 {
                yaw_scale = yaw_scale.min((low - base[i]) / yaw[i]);
            }
        }
        (base + yaw * yaw_scale.max(0.0)).map(|w| w.clamp(low, high))
    }

    /// One step: motor commands for the demand, output order, each in `[0, 1]`.
    pub fn update(&mut self, demand: &TorqueThrust, dt_s: f64) -> MotorCommands {
        let speed_sq = self.allocate(demand);
        let mut commands = [0.0; ROTOR_COUNT];
        for (i, command) in commands.iter_mut().enumerate() {
            let speed = speed_sq[i].sqrt();
            // A non-finite demand (a broken estimate upstream) stops the motor and leaves the filter alone.
            if speed.is_finite() {
                let rate = (speed - self.filtered_speed_rad_s[i])
                    / (self.gains.derivative_filter_s + dt_s);
                self.filtered_speed_rad_s[i] += dt_s * rate;
                let lag = if rate >= 0.0 {
                    self.motor.time_constant_up_s
                } else {
                    self.motor.time_constant_down_s
                };
                let u = (self.gains.lag_compensation * lag * rate + speed)
                    / (self.motor.gain_rad_s * self.supply_fraction);
                *command = rotor::sanitize_command(u);
            }
            // The plant's own motor model, run on the command sent.
            let target = rotor::speed_target_rad_s(&self.motor, *command, self.supply_fraction);
            self.speed_estimate_rad_s[i] =
                rotor::speed_after(&self.motor, self.speed_estimate_rad_s[i], target, dt_s);
        }
        commands
    }

    /// Rotors assumed at rest, filters emptied.
    pub fn reset(&mut self) {
        self.set_rotor_speed_estimate([0.0; ROTOR_COUNT]);
    }
}
