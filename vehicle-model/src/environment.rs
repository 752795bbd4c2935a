//! The world around the vehicle: gravity, the ISA atmosphere, the Earth's magnetic field at home ([`geomag`],
//! the World Magnetic Model), and wind.

pub mod geomag;

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;

/// A point on the Earth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoPoint {
    /// Latitude, degrees north.
    pub lat_deg: f64,
    /// Longitude, degrees east.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
}

impl GeoPoint {
    /// PX4's default SITL home (Zurich): 47.397742 N, 8.545594 E, 488 m.
    pub const PX4_DEFAULT_HOME: GeoPoint = GeoPoint {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_msl_m: 488.0,
    };
}

/// Everything outside the airframe that the plant and the sensors depend on.
#[derive(Debug, Clone, PartialEq)]
pub struct Environment {
    /// Gravitational acceleration, m/s² (acts along +z NED).
    pub gravity_m_s2: f64,
    /// Home: the NED origin (floor at z = 0) on the Earth.
    pub home: GeoPoint,
    /// Earth's magnetic field at home in NED, gauss.
    pub mag_field_ned_gauss: Vector3<f64>,
    /// Wind.
    pub wind: WindConfig,
}

/// Wind: a constant mean plus first-order (Gauss–Markov) gusts, per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindConfig {
    /// Mean wind velocity in NED, m/s (the velocity of the air, not where it comes from).
    pub mean_ned_m_s: Vector3<f64>,
    /// Gust standard deviation per axis, m/s (0 = steady air).
    pub gust_sigma_m_s: f64,
    /// Gust correlation time, s.
    pub gust_time_constant_s: f64,
}

impl WindConfig {
    /// Still air.
    pub const CALM: WindConfig = WindConfig {
        mean_ned_m_s: Vector3::new(0.0, 0.0, 0.0),
        gust_sigma_m_s: 0.0,
        gust_time_constant_s: 2.0,
    };
}

impl Default for Environment {
    /// PX4's default home, standard gravity, the World Magnetic Model field there, still air.
    fn default() -> Self {
        Self::at(GeoPoint::PX4_DEFAULT_HOME)
    }
}

impl Environment {
    /// Standard gravity, still air, and the World Magnetic Model's field at `home`.
    pub fn at(home: GeoPoint) -> Self {
        Self {
            gravity_m_s2: STANDARD_GRAVITY_M_S2,
            home,
            mag_field_ned_gauss: geomag::field_ned_gauss(&home),
            wind: WindConfig::CALM,
        }
    }

    /// Air density at a height above home, kg/m³ (ISA).
    pub fn air_density_kg_m3(&self, height_above_home_m: f64) -> f64 {
        isa_density_kg_m3(self.home.alt_msl_m + height_above_home_m)
    }
}

/// The gust part of the wind: per axis a first-order Gauss–Markov process with standard deviation σ and
/// correlation time τ, g[k+1] = φ·g[k] + σ·√(1 − φ²)·n[k], φ = e^(−Δt/τ), n standard normal. Exact
/// discretisation: the variance stays σ² for any step. Seeded, so the same seed gives the same gusts.
#[derive(Debug, Clone)]
pub struct Gusts {
    seed: u64,
    rng: Pcg64,
    gust_ned_m_s: Vector3<f64>,
}

impl Gusts {
    /// Calm gusts (zero) with the random stream from `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            rng: Pcg64::seed_from_u64(seed),
            gust_ned_m_s: Vector3::zeros(),
        }
    }

    /// Back to the state of [`Gusts::new`] with the same seed.
    pub fn reset(&mut self) {
        *self = Self::new(self.seed);
    }

    /// Current gust velocity (without the mean), NED, m/s.
    pub fn gust_ned_m_s(&self) -> Vector3<f64> {
        self.gust_ned_m_s
    }

    /// Advances the gusts by `dt_s` and returns the wind (mean + gust), NED, m/s. σ = 0 means steady air.
    pub fn update(&mut self, wind: &WindConfig, dt_s: f64) -> Vector3<f64> {
        let sigma = wind.gust_sigma_m_s;
        if !(sigma.is_finite() && sigma > 0.0) {
            self.gust_ned_m_s = Vector3::zeros();
        } else {
            let tau = wind.gust_time_constant_s;
            let phi = if tau.is_finite() && tau > 0.0 {
                (-dt_s / tau).exp()
            } else {
                0.0
            };
            let drive = sigma * (1.0 - phi * phi).sqrt();
            for axis in 0..3 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                self.gust_ned_m_s[axis] = phi * self.gust_ned_m_s[axis] + drive * n;
            }
        }
        wind.mean_ned_m_s + self.gust_ned_m_s
    }
}

/// Standard gravity, m/s².
pub const STANDARD_GRAVITY_M_S2: f64 = 9.80665;

const ISA_SEA_LEVEL_PRESSURE_PA: f64 = 101_325.0;
const ISA_SEA_LEVEL_TEMPERATURE_K: f64 = 288.15;
const ISA_LAPSE_RATE_K_PER_M: f64 = 0.0065;
const AIR_GAS_CONSTANT_J_PER_KG_K: f64 = 287.052_87;
/// Exponent g₀/(L·R) of the ISA troposphere's pressure law.
const ISA_PRESSURE_EXPONENT: f64 =
    STANDARD_GRAVITY_M_S2 / (ISA_LAPSE_RATE_K_PER_M * AIR_GAS_CONSTANT_J_PER_KG_K);

/// The ISA layers above the troposphere, to 84.852 km: base altitude m, base temperature K, temperature
/// gradient K/m (positive: warmer going up).
const ISA_UPPER_LAYERS: [(f64, f64, f64); 6] = [
    (11_000.0, 216.65, 0.0),
    (20_000.0, 216.65, 0.001),
    (32_000.0, 228.65, 0.0028),
    (47_000.0, 270.65, 0.0),
    (51_000.0, 270.65, -0.0028),
    (71_000.0, 214.65, -0.002),
];
/// Top of the ISA layers; above it the model keeps the top's temperature (pressure falls exponentially).
const ISA_TOP_M: f64 = 84_852.0;

/// Altitudes above mean sea level the atmosphere model covers, m: the ISA layers from 5 km below sea
/// level to 84.852 km, isothermal above it up to 1000 km. Outside, the values at the nearer bound (so
/// every altitude gives a finite, positive pressure and temperature).
pub const ISA_ALTITUDE_RANGE_M: (f64, f64) = (-5_000.0, 1_000_000.0);

/// An altitude brought into [`ISA_ALTITUDE_RANGE_M`].
fn isa_clamp(alt_msl_m: f64) -> f64 {
    let (low, high) = ISA_ALTITUDE_RANGE_M;
    if alt_msl_m.is_nan() {
        return low;
    }
    alt_msl_m.clamp(low, high)
}

/// The layer an altitude above the troposphere is in: base altitude, base temperature, gradient and base
/// pressure (the pressures at the bases follow from the layers below).
fn isa_upper_layer(alt_msl_m: f64) -> (f64, f64, f64, f64) {
    let mut base_pa = isa_troposphere_pressure_pa(ISA_UPPER_LAYERS[0].0);
    let layers = ISA_UPPER_LAYERS
        .iter()
        .copied()
        .chain(std::iter::once((ISA_TOP_M, 186.946, 0.0)));
    let mut layer = (0.0, 0.0, 0.0, 0.0);
    for (base_m, base_k, gradient) in layers {
        if base_m > alt_msl_m {
            break;
        }
        if layer.1 > 0.0 {
            base_pa = layer_pressure_pa(layer, base_m);
        }
        layer = (base_m, base_k, gradient, base_pa);
    }
    layer
}

/// Pressure at `alt_msl_m` within `layer` (base altitude, temperature, gradient, pressure), Pa.
fn layer_pressure_pa(
    (base_m, base_k, gradient, base_pa): (f64, f64, f64, f64),
    alt_msl_m: f64,
) -> f64 {
    let rise_m = alt_msl_m - base_m;
    if gradient == 0.0 {
        base_pa * (-STANDARD_GRAVITY_M_S2 * rise_m / (AIR_GAS_CONSTANT_J_PER_KG_K * base_k)).exp()
    } else {
        let exponent = -STANDARD_GRAVITY_M_S2 / (gradient * AIR_GAS_CONSTANT_J_PER_KG_K);
        base_pa * ((base_k + gradient * rise_m) / base_k).powf(exponent)
    }
}

fn isa_troposphere_temperature_k(alt_msl_m: f64) -> f64 {
    ISA_SEA_LEVEL_TEMPERATURE_K - ISA_LAPSE_RATE_K_PER_M * alt_msl_m
}

fn isa_troposphere_pressure_pa(alt_msl_m: f64) -> f64 {
    ISA_SEA_LEVEL_PRESSURE_PA
        * (isa_troposphere_temperature_k(alt_msl_m) / ISA_SEA_LEVEL_TEMPERATURE_K)
            .powf(ISA_PRESSURE_EXPONENT)
}

/// ISA temperature at an altitude above mean sea level, K (over [`ISA_ALTITUDE_RANGE_M`]).
pub fn isa_temperature_k(alt_msl_m: f64) -> f64 {
    let alt = isa_clamp(alt_msl_m);
    if alt < ISA_UPPER_LAYERS[0].0 {
        return isa_troposphere_temperature_k(alt);
    }
    let (base_m, base_k, gradient, _) = isa_upper_layer(alt);
    base_k + gradient * (alt - base_m)
}

/// ISA static pressure at an altitude above mean sea level, Pa (over [`ISA_ALTITUDE_RANGE_M`]; always
/// positive).
pub fn isa_pressure_pa(alt_msl_m: f64) -> f64 {
    let alt = isa_clamp(alt_msl_m);
    if alt < ISA_UPPER_LAYERS[0].0 {
        return isa_troposphere_pressure_pa(alt);
    }
    layer_pressure_pa(isa_upper_layer(alt), alt)
}

/// ISA air density at an altitude above mean sea level, kg/m³.
pub fn isa_density_kg_m3(alt_msl_m: f64) -> f64 {
    isa_pressure_pa(alt_msl_m) / (AIR_GAS_CONSTANT_J_PER_KG_K * isa_temperature_k(alt_msl_m))
}

/// Altitude above mean sea level that the ISA assigns to a static pressure, m (inverse of
/// [`isa_pressure_pa`]; a pressure beyond the range's, zero or negative included, gives the bound's
/// altitude).
pub fn isa_altitude_m(pressure_pa: f64) -> f64 {
    let (low, high) = ISA_ALTITUDE_RANGE_M;
    if pressure_pa.is_nan() || pressure_pa <= isa_pressure_pa(high) {
        return high;
    }
    if pressure_pa >= isa_pressure_pa(low) {
        return low;
    }
    if pressure_pa > isa_pressure_pa(ISA_UPPER_LAYERS[0].0) {
        return ISA_SEA_LEVEL_TEMPERATURE_K / ISA_LAPSE_RATE_K_PER_M
            * (1.0 - (pressure_pa / ISA_SEA_LEVEL_PRESSURE_PA).powf(1.0 / ISA_PRESSURE_EXPONENT));
    }
    // Above the troposphere: the layer whose base pressure is the first at or below this one's, going down.
    let mut bases = ISA_UPPER_LAYERS
        .iter()
        .map(|l| l.0)
        .chain(std::iter::once(ISA_TOP_M));
    let base_m = bases
        .rfind(|&base| isa_pressure_pa(base) >= pressure_pa)
        .unwrap_or(ISA_UPPER_LAYERS[0].0);
    let (base_m, base_k, gradient, base_pa) = isa_upper_layer(base_m);
    if gradient == 0.0 {
        base_m
            - AIR_GAS_CONSTANT_J_PER_KG_K * base_k / STANDARD_GRAVITY_M_S2
                * (pressure_pa / base_pa).ln()
    } else {
        let exponent = -gradient * AIR_GAS_CONSTANT_J_PER_KG_K / STANDARD_GRAVITY_M_S2;
        base_m + base_k / gradient * ((pressure_pa / base_pa).powf(exponent) - 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isa_sea_level_and_round_trip() {
        assert!((isa_pressure_pa(0.0) - 101_325.0).abs() < 1e-9);
        assert!((isa_density_kg_m3(0.0) - 1.225).abs() < 1e-3);
        // Tabulated ISA: 1000 m → 89 874.6 Pa.
        assert!((isa_pressure_pa(1000.0) - 89_874.6).abs() < 1.0);
        for alt in [-100.0, 0.0, 488.0, 3000.0] {
            assert!((isa_altitude_m(isa_pressure_pa(alt)) - alt).abs() < 1e-6);
        }
    }

    #[test]
    fn the_atmosphere_stays_physical_over_its_range_and_beyond() {
        // Tabulated ISA (US Standard Atmosphere 1976, geopotential): pressure and temperature.
        for (alt, pa, k) in [
            (11_000.0, 22_632.1, 216.65),
            (20_000.0, 5_474.89, 216.65),
            (32_000.0, 868.019, 228.65),
            (47_000.0, 110.906, 270.65),
            (71_000.0, 3.956_42, 214.65),
            (84_852.0, 0.373_384, 186.946),
        ] {
            let p = isa_pressure_pa(alt);
            assert!(
                (p - pa).abs() / pa < 1e-4,
                "{alt} m: {p} Pa, tabulated {pa}"
            );
            assert!((isa_temperature_k(alt) - k).abs() < 1e-3, "{alt} m");
        }
        let mut previous = f64::INFINITY;
        for alt in (-6_000..=1_200_000).step_by(2_500).map(f64::from) {
            let (p, t) = (isa_pressure_pa(alt), isa_temperature_k(alt));
            assert!(p > 0.0 && p.is_finite() && p <= previous, "{alt} m: {p} Pa");
            assert!((186.0..=330.0).contains(&t), "{alt} m: {t} K");
            let (low, high) = ISA_ALTITUDE_RANGE_M;
            let back = isa_altitude_m(p);
            assert!(
                (back - alt.clamp(low, high)).abs() < 1e-3 * (1.0 + alt.abs()),
                "{alt} m: {back}"
            );
            previous = p;
        }
        assert_eq!(
            isa_altitude_m(-3.0),
            ISA_ALTITUDE_RANGE_M.1,
            "no pressure: the top"
        );
        assert!(isa_pressure_pa(f64::NAN).is_finite());
        assert!(isa_density_kg_m3(40_000.0) > 0.0);
    }

    #[test]
    fn gusts_are_seeded_and_have_the_configured_spread() {
        let wind = WindConfig {
            mean_ned_m_s: Vector3::new(2.0, -1.0, 0.0),
            gust_sigma_m_s: 1.5,
            gust_time_constant_s: 0.5,
        };
        let dt = 0.01;
        let mut a = Gusts::new(7);
        let mut b = Gusts::new(7);
        let (mut sum, mut sum_sq, n) = (Vector3::zeros(), Vector3::zeros(), 200_000);
        for _ in 0..n {
            let wa = a.update(&wind, dt);
            assert_eq!(wa, b.update(&wind, dt));
            let g = wa - wind.mean_ned_m_s;
            sum += g;
            sum_sq += g.component_mul(&g);
        }
        for axis in 0..3 {
            let mean = sum[axis] / n as f64;
            let sd = (sum_sq[axis] / n as f64 - mean * mean).sqrt();
            // 2000 s of a 0.5 s process: ~2000 independent samples, σ estimate good to a few %.
            assert!((sd - 1.5).abs() < 0.15, "axis {axis}: σ {sd}");
        }
        a.reset();
        let mut c = Gusts::new(7);
        assert_eq!(a.update(&wind, dt), c.update(&wind, dt));
        assert_ne!(
            Gusts::new(8).update(&wind, dt),
            Gusts::new(7).update(&wind, dt)
        );
        // Steady air: exactly the mean.
        assert_eq!(a.update(&WindConfig::CALM, dt), Vector3::zeros());
    }
}
