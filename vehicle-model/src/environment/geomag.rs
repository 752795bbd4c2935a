//! The Earth's main magnetic field from the World Magnetic Model (WMM2020, NOAA NCEI / BGS, public domain):
//! the spherical-harmonic synthesis of the model's report (degree 12), so the magnetometer agrees with the
//! declination, inclination and strength that PX4 looks up for the same place.
//!
//! The coefficients are `WMM2020.COF` as published (n, m, g, h in nT and their secular variation in nT/yr).
//! The field is evaluated at a fixed decimal year, [`WMM_EPOCH_YEAR`], so a run does not depend on the date.

use nalgebra::Vector3;

use super::GeoPoint;

/// Decimal year the field is evaluated at (inside WMM2020's validity, 2020.0–2025.0).
pub const WMM_EPOCH_YEAR: f64 = 2024.0;
/// Highest degree of the model.
const DEGREE: usize = 12;
/// The model's reference radius (mean Earth radius for geomagnetism), km.
const REFERENCE_RADIUS_KM: f64 = 6371.2;
/// WGS-84 semi-major axis, km.
const WGS84_A_KM: f64 = 6378.137;
/// WGS-84 flattening.
const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// nT per gauss.
const NT_PER_GAUSS: f64 = 1e5;

const COEFFICIENTS: &str = include_str!("WMM2020.COF");

/// Gauss coefficients at a decimal year: `g[n][m]`, `h[n][m]`, nT.
struct Coefficients {
    g: [[f64; DEGREE + 1]; DEGREE + 1],
    h: [[f64; DEGREE + 1]; DEGREE + 1],
}

impl Coefficients {
    /// Parses `WMM2020.COF` and applies the secular variation up to `year`.
    fn at_year(year: f64) -> Coefficients {
        let mut lines = COEFFICIENTS.lines();
        let epoch: f64 = lines
            .next()
            .and_then(|header| header.split_whitespace().next())
            .and_then(|word| word.parse().ok())
            .expect("WMM2020.COF starts with its epoch");
        let mut c = Coefficients {
            g: [[0.0; DEGREE + 1]; DEGREE + 1],
            h: [[0.0; DEGREE + 1]; DEGREE + 1],
        };
        for line in lines {
            let words: Vec<&str> = line.split_whitespace().collect();
            let [n, m, g, h, g_dot, h_dot] = words[..] else {
                break;
            };
            let number = |w: &str| -> f64 { w.parse().expect("a number in WMM2020.COF") };
            let (n, m) = (number(n) as usize, number(m) as usize);
            c.g[n][m] = number(g) + (year - epoch) * number(g_dot);
            c.h[n][m] = number(h) + (year - epoch) * number(h_dot);
        }
        c
    }
}

/// The main field at `point` in NED (north, east, down), gauss, at [`WMM_EPOCH_YEAR`].
pub fn field_ned_gauss(point: &GeoPoint) -> Vector3<f64> {
    field_ned_nt(point, WMM_EPOCH_YEAR) / NT_PER_GAUSS
}

/// The magnetic declination at `point` (the horizontal field's heading east of true north), rad.
pub fn declination_rad(point: &GeoPoint) -> f64 {
    let field = field_ned_gauss(point);
    field.y.atan2(field.x)
}

/// The main field at `point` in NED, nT, at decimal year `year`.
pub fn field_ned_nt(point: &GeoPoint, year: f64) -> Vector3<f64> {
    let c = Coefficients::at_year(year);
    let lat = point.lat_deg.to_radians();
    let lon = point.lon_deg.to_radians();
    let h_km = point.alt_msl_m / 1000.0;
    // Geodetic → geocentric spherical (the MSL altitude stands in for the ellipsoidal height: the geoid
    // undulation of tens of metres changes the field by well under 0.1 nT).
    let e2 = WGS84_F * (2.0 - WGS84_F);
    let prime_vertical = WGS84_A_KM / (1.0 - e2 * lat.sin().powi(2)).sqrt();
    let p = (prime_vertical + h_km) * lat.cos();
    let z = (prime_vertical * (1.0 - e2) + h_km) * lat.sin();
    let r = p.hypot(z);
    let lat_geocentric = z.atan2(p);
    let colatitude = std::f64::consts::FRAC_PI_2 - lat_geocentric;
    let (legendre, derivative) = schmidt_legendre(colatitude);
    let (sin_theta, ratio) = (colatitude.sin(), REFERENCE_RADIUS_KM / r);
    let (mut north, mut east, mut down) = (0.0, 0.0, 0.0);
    let mut scale = ratio * ratio;
    for n in 1..=DEGREE {
        scale *= ratio;
        for m in 0..=n {
            let (sin_m, cos_m) = (m as f64 * lon).sin_cos();
            let even = c.g[n][m] * cos_m + c.h[n][m] * sin_m;
            let odd = c.g[n][m] * sin_m - c.h[n][m] * cos_m;
            north += scale * even * derivative[n][m];
            east += scale * m as f64 * odd * legendre[n][m];
            down -= scale * (n as f64 + 1.0) * even * legendre[n][m];
        }
    }
    // Away from the poles; at a pole the east component's 1/sin θ limit is finite but this form is not.
    east /= sin_theta.max(1e-12);
    // Geocentric → geodetic axes: a rotation about east by the difference of the latitudes.
    let (sin_d, cos_d) = (lat_geocentric - lat).sin_cos();
    Vector3::new(
        north * cos_d - down * sin_d,
        east,
        north * sin_d + down * cos_d,
    )
}

/// Schmidt semi-normalised associated Legendre functions P(n, m)(cos θ) and their θ derivatives.
#[allow(clippy::type_complexity)]
fn schmidt_legendre(
    theta: f64,
) -> (
    [[f64; DEGREE + 1]; DEGREE + 1],
    [[f64; DEGREE + 1]; DEGREE + 1],
) {
    let (s, c) = theta.sin_cos();
    let mut p = [[0.0; DEGREE + 1]; DEGREE + 1];
    let mut dp = [[0.0; DEGREE + 1]; DEGREE + 1];
    p[0][0] = 1.0;
    for n in 1..=DEGREE {
        let nf = n as f64;
        // The sectoral term from the one below it.
        let k = if n == 1 {
            1.0
        } else {
            (1.0 - 1.0 / (2.0 * nf)).sqrt()
        };
        p[n][n] = k * s * p[n - 1][n - 1];
        dp[n][n] = k * (c * p[n - 1][n - 1] + s * dp[n - 1][n - 1]);
        for m in 0..n {
            let mf = m as f64;
            let a = (nf * nf - mf * mf).sqrt();
            let b = ((nf - 1.0).powi(2) - mf * mf).max(0.0).sqrt();
            let (p2, dp2) = if n >= 2 {
                (p[n - 2][m], dp[n - 2][m])
            } else {
                (0.0, 0.0)
            };
            p[n][m] = ((2.0 * nf - 1.0) * c * p[n - 1][m] - b * p2) / a;
            dp[n][m] = ((2.0 * nf - 1.0) * (c * dp[n - 1][m] - s * p[n - 1][m]) - b * dp2) / a;
        }
    }
    (p, dp)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(lat_deg: f64, lon_deg: f64, alt_msl_m: f64) -> GeoPoint {
        GeoPoint {
            lat_deg,
            lon_deg,
            alt_msl_m,
        }
    }

    #[test]
    fn matches_an_independent_implementation() {
        // An independent implementation (pygeomag, WMM_2020.COF) at 2020.0 and 0 km: (lat, lon) → X, Y, Z
        // in nT.
        let cases = [
            ((80.0, 0.0), [6570.39, -146.33, 54606.01]),
            ((0.0, 120.0), [39624.27, 109.88, -10932.46]),
            ((-80.0, 240.0), [5940.58, 15772.09, -52480.78]),
            ((47.397742, 8.545594), [21507.70, 1034.42, 43009.71]),
        ];
        for ((lat, lon), expected) in cases {
            let field = field_ned_nt(&at(lat, lon, 0.0), 2020.0);
            for (axis, want) in expected.iter().enumerate() {
                assert!(
                    (field[axis] - want).abs() < 0.5,
                    "({lat}, {lon}) axis {axis}: {:.1} nT, want {want}",
                    field[axis]
                );
            }
        }
    }

    #[test]
    fn zurich_has_its_known_declination_and_inclination() {
        let field = field_ned_gauss(&GeoPoint::PX4_DEFAULT_HOME);
        let horizontal = field.x.hypot(field.y);
        let declination_deg = field.y.atan2(field.x).to_degrees();
        let inclination_deg = field.z.atan2(horizontal).to_degrees();
        assert!((declination_deg - 3.2).abs() < 0.5, "{declination_deg}");
        assert!((inclination_deg - 63.3).abs() < 0.5, "{inclination_deg}");
        assert!((field.norm() - 0.48).abs() < 0.01, "{}", field.norm());
    }

    #[test]
    fn the_southern_hemisphere_field_points_up() {
        let sydney = field_ned_gauss(&at(-33.87, 151.21, 50.0));
        assert!(sydney.z < 0.0, "{sydney:?}");
        let declination_deg = sydney.y.atan2(sydney.x).to_degrees();
        assert!((declination_deg - 12.8).abs() < 1.0, "{declination_deg}");
    }
}
