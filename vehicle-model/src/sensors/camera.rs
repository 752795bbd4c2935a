//! Downward camera: projects the ground target's mark through a pinhole, quantises it to pixels, and
//! reconstructs the mark's position relative to the vehicle from the pixel and the height.
//!
//! Geometry. The camera sits at the centre of gravity, mounted as PX4 expects its default IR-LOCK sensor
//! (`LTEST_SENS_ROT` = 2): image x (columns) along body right, image y (rows) along body aft, optical axis
//! along body down ([`body_ray`], [`image_tangents`]). A mark whose ray has image tangents (tx, ty) lands at
//! column cx + fx·tx and row cy + fy·ty, with (cx, cy) the image centre and fx = (width/2)/tan(fov_x/2),
//! fy = (height/2)/tan(fov_y/2). Outside the field of view (or behind the camera) nothing is detected.
//!
//! Reconstruction (kept in the sample for the recording and tests; firmware gets only the angles). The
//! quantised pixel gives the ray in the body frame, rotated into NED with the true attitude, and scaled so
//! its down component is the height of the vehicle above the mark's plane, taken from the truth.

use nalgebra::Vector3;

use super::config::CameraConfig;
use super::noise::{Noise, Stream};
use super::{CameraSample, MarkObservation};
use crate::state::Truth;

/// The camera model with its latency line.
#[derive(Debug, Clone)]
pub(super) struct Camera {
    centre_px: (f64, f64),
    focal_px: (f64, f64),
    half_fov_tan: (f64, f64),
    latency_s: f64,
    centroid_noise_px: f64,
    mark_diameter_m: f64,
    noise: Noise,
    pending: LatencyLine,
}

/// The body-frame (FRD) ray of image tangents `[tan_x, tan_y]` (not normalised; its down component is 1).
pub fn body_ray(image_tangents: [f64; 2]) -> Vector3<f64> {
    let [tan_x, tan_y] = image_tangents;
    Vector3::new(-tan_y, tan_x, 1.0)
}

/// The image tangents `[tan_x, tan_y]` of a body-frame (FRD) direction; `None` behind the camera.
pub fn image_tangents(body_frd: &Vector3<f64>) -> Option<[f64; 2]> {
    (body_frd.z > 0.0).then(|| [body_frd.y / body_frd.z, -body_frd.x / body_frd.z])
}

impl Camera {
    pub(super) fn new(config: &CameraConfig, seed: u64, tick_s: f64) -> Self {
        let half_width = 0.5 * f64::from(config.width_px);
        let half_height = 0.5 * f64::from(config.height_px);
        let half_fov_tan = (
            (0.5 * config.fov_x_deg).to_radians().tan(),
            (0.5 * config.fov_y_deg).to_radians().tan(),
        );
        // Frames in flight: one per capture period (captures are at most one per tick), plus slack.
        let period_s = (1.0 / config.rate_hz).max(tick_s);
        let capacity = (config.latency_s / period_s).ceil() as usize + 2;
        Self {
            centre_px: (half_width, half_height),
            focal_px: (half_width / half_fov_tan.0, half_height / half_fov_tan.1),
            half_fov_tan,
            latency_s: config.latency_s,
            centroid_noise_px: config.centroid_noise_px,
            mark_diameter_m: config.mark_diameter_m,
            noise: Noise::new(seed, Stream::Camera),
            pending: LatencyLine::with_capacity(capacity),
        }
    }

    /// Takes a picture of the mark at `mark_ned_m` (the target's position at capture time) and queues it.
    pub(super) fn capture(&mut self, truth: &Truth, mark_ned_m: Vector3<f64>) {
        let noise = (
            self.noise.gaussian(self.centroid_noise_px),
            self.noise.gaussian(self.centroid_noise_px),
        );
        let mark = self.observe(truth, mark_ned_m, noise);
        self.pending.push(CameraSample {
            capture_time_s: truth.time_s,
            delivery_time_s: truth.time_s + self.latency_s,
            mark,
        });
    }

    /// The oldest queued sample whose delivery time has come by `time_s` (within `tolerance_s`).
    pub(super) fn deliver(&mut self, time_s: f64, tolerance_s: f64) -> Option<CameraSample> {
        self.pending.pop_due(time_s + tolerance_s)
    }

    fn observe(
        &self,
        truth: &Truth,
        mark_ned_m: Vector3<f64>,
        centroid_noise_px: (f64, f64),
    ) -> Option<MarkObservation> {
        let attitude = &truth.state.att_frd_to_ned;
        let offset_ned_m = mark_ned_m - truth.state.pos_ned_m;
        let height_m = offset_ned_m.z;
        let mark_frd_m = attitude.inverse_transform_vector(&offset_ned_m);
        if height_m <= 0.0 {
            return None;
        }
        let [tan_x, tan_y] = image_tangents(&mark_frd_m)?;
        if tan_x.abs() > self.half_fov_tan.0 || tan_y.abs() > self.half_fov_tan.1 {
            return None;
        }
        let (cx, cy) = self.centre_px;
        let (fx, fy) = self.focal_px;
        let column = (cx + fx * tan_x + centroid_noise_px.0)
            .round()
            .clamp(0.0, 2.0 * cx);
        let row = (cy + fy * tan_y + centroid_noise_px.1)
            .round()
            .clamp(0.0, 2.0 * cy);
        let seen = [(column - cx) / fx, (row - cy) / fy];
        let ray_ned = attitude.transform_vector(&body_ray(seen));
        if ray_ned.z <= 0.0 {
            return None;
        }
        let rel_pos_ned_m = ray_ned * (height_m / ray_ned.z);
        Some(MarkObservation {
            angle_x_rad: seen[0].atan(),
            angle_y_rad: seen[1].atan(),
            size_rad: 2.0 * (0.5 * self.mark_diameter_m / offset_ned_m.norm()).atan(),
            distance_m: rel_pos_ned_m.norm(),
            rel_pos_ned_m,
            pixel: (column, row),
        })
    }
}

/// A fixed-capacity FIFO of samples waiting for their delivery time; never allocates after creation.
#[derive(Debug, Clone)]
struct LatencyLine {
    slots: Vec<Option<CameraSample>>,
    head: usize,
    len: usize,
}

impl LatencyLine {
    fn with_capacity(capacity: usize) -> Self {
        Self {
            slots: vec![None; capacity.max(1)],
            head: 0,
            len: 0,
        }
    }

    /// Appends a sample; when full (never with the sizing above) the oldest is dropped.
    fn push(&mut self, sample: CameraSample) {
        let capacity = self.slots.len();
        if self.len == capacity {
            self.head = (self.head + 1) % capacity;
            self.len -= 1;
        }
        self.slots[(self.head + self.len) % capacity] = Some(sample);
        self.len += 1;
    }

    fn pop_due(&mut self, time_s: f64) -> Option<CameraSample> {
        let oldest = self.slots[self.head].filter(|_| self.len > 0)?;
        if oldest.delivery_time_s > time_s {
            return None;
        }
        self.slots[self.head] = None;
        self.head = (self.head + 1) % self.slots.len();
        self.len -= 1;
        Some(oldest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::testing::{attitude_deg, truth_at};

    fn camera() -> Camera {
        Camera::new(&CameraConfig::default(), 5, 1.0 / 250.0)
    }

    fn observe(
        camera: &Camera,
        vehicle: Vector3<f64>,
        angles_deg: (f64, f64, f64),
        mark: Vector3<f64>,
    ) -> Option<MarkObservation> {
        let (roll, pitch, yaw) = angles_deg;
        let truth = truth_at(0.0, vehicle, attitude_deg(roll, pitch, yaw));
        camera.observe(&truth, mark, (0.0, 0.0))
    }

    #[test]
    fn mark_directly_below_is_at_the_centre_pixel() {
        let camera = camera();
        let mark = observe(
            &camera,
            Vector3::new(1.0, 2.0, -1.5),
            (0.0, 0.0, 70.0),
            Vector3::new(1.0, 2.0, 0.0),
        )
        .unwrap();
        assert_eq!(mark.pixel, (120.0, 160.0));
        assert_eq!((mark.angle_x_rad, mark.angle_y_rad), (0.0, 0.0));
        assert!((mark.rel_pos_ned_m - Vector3::new(0.0, 0.0, 1.5)).norm() < 1e-12);
        assert!((mark.distance_m - 1.5).abs() < 1e-12);
    }

    #[test]
    fn offset_mark_is_reconstructed_within_quantisation() {
        let camera = camera();
        let height_m = 2.0;
        let vehicle = Vector3::new(0.0, 0.0, -height_m);
        // Level: the error per axis is at most half a pixel at the mark's distance, h·0.5/f.
        let (fx, fy) = camera.focal_px;
        for mark in [
            Vector3::new(0.5, -0.3, 0.0),
            Vector3::new(-0.9, 0.35, 0.0),
            Vector3::new(0.123, 0.456, 0.0),
        ] {
            let seen = observe(&camera, vehicle, (0.0, 0.0, 0.0), mark).unwrap();
            let error = seen.rel_pos_ned_m - (mark - vehicle);
            // North (body forward) is along image y, east (body right) along image x.
            assert!(error.x.abs() <= 0.5 * height_m / fy + 1e-12, "{error}");
            assert!(error.y.abs() <= 0.5 * height_m / fx + 1e-12, "{error}");
            assert!(error.z.abs() < 1e-12);
            assert_eq!(seen.pixel.0.fract(), 0.0);
            // Right is +angle_x (image x = body right), behind is +angle_y (image y = body aft).
            assert_eq!(seen.angle_x_rad > 0.0, mark.y > 0.0);
            assert_eq!(seen.angle_y_rad > 0.0, mark.x < 0.0);
            let expected_size = 2.0 * (0.1 / (mark - vehicle).norm()).atan();
            assert!((seen.size_rad - expected_size).abs() < 1e-12);
        }
        // Tilted and yawed: still within about a pixel's worth, and in NED.
        for (attitude, mark) in [
            ((8.0, -5.0, 30.0), Vector3::new(0.4, 0.2, 0.0)),
            ((-10.0, 6.0, -120.0), Vector3::new(-0.1, 0.2, -0.1)),
            ((0.0, 0.0, 90.0), Vector3::new(0.0, 0.7, 0.0)),
        ] {
            let seen = observe(&camera, vehicle, attitude, mark).unwrap();
            let error = seen.rel_pos_ned_m - (mark - vehicle);
            assert!(error.norm() <= 1.5 * height_m / fx, "{attitude:?}: {error}");
        }
        // Yawed 90° (facing east), a mark to the east is ahead: up the image (−y).
        let seen = observe(
            &camera,
            vehicle,
            (0.0, 0.0, 90.0),
            Vector3::new(0.0, 0.7, 0.0),
        )
        .unwrap();
        assert!(seen.angle_y_rad < -0.3 && seen.angle_x_rad.abs() < 1e-12);
    }

    #[test]
    fn no_detection_outside_the_field_of_view() {
        let camera = camera();
        let vehicle = Vector3::new(0.0, 0.0, -1.0);
        let level = (0.0, 0.0, 0.0);
        // Half-FOV tangents: tan 22.5° = 0.414 along image x (body right), tan 30° = 0.577 along image y
        // (body aft).
        assert!(observe(&camera, vehicle, level, Vector3::new(0.0, 0.41, 0.0)).is_some());
        assert!(observe(&camera, vehicle, level, Vector3::new(0.0, 0.42, 0.0)).is_none());
        assert!(observe(&camera, vehicle, level, Vector3::new(-0.57, 0.0, 0.0)).is_some());
        assert!(observe(&camera, vehicle, level, Vector3::new(-0.58, 0.0, 0.0)).is_none());
        // Tilting the vehicle swings the view: pitched up 35°, the mark below is out of the image.
        assert!(observe(&camera, vehicle, (0.0, 35.0, 0.0), Vector3::zeros()).is_none());
        assert!(observe(&camera, vehicle, (0.0, 25.0, 0.0), Vector3::zeros()).is_some());
        // Behind the camera (vehicle below the mark plane, or on it).
        assert!(
            observe(
                &camera,
                Vector3::new(0.0, 0.0, 0.5),
                level,
                Vector3::zeros()
            )
            .is_none()
        );
        assert!(observe(&camera, Vector3::zeros(), level, Vector3::zeros()).is_none());
        // Upside down, the mark is behind the optical axis.
        assert!(observe(&camera, vehicle, (180.0, 0.0, 0.0), Vector3::zeros()).is_none());
    }

    #[test]
    fn the_mounting_maps_body_directions_to_image_tangents_and_back() {
        for body in [Vector3::new(0.3, -0.2, 1.0), Vector3::new(-0.5, 0.4, 2.0)] {
            let tangents = image_tangents(&body).unwrap();
            assert!((body_ray(tangents) * body.z - body).norm() < 1e-12);
        }
        // Right of the vehicle is +x in the image, ahead is −y.
        assert_eq!(
            image_tangents(&Vector3::new(0.0, 1.0, 1.0)),
            Some([1.0, 0.0])
        );
        assert_eq!(
            image_tangents(&Vector3::new(1.0, 0.0, 1.0)),
            Some([0.0, -1.0])
        );
        assert_eq!(image_tangents(&Vector3::new(0.0, 0.0, -1.0)), None);
    }

    #[test]
    fn latency_line_is_fifo_and_bounded() {
        let sample = |t: f64| CameraSample {
            capture_time_s: t,
            delivery_time_s: t + 0.1,
            mark: None,
        };
        let mut line = LatencyLine::with_capacity(2);
        assert_eq!(line.pop_due(10.0), None);
        line.push(sample(0.0));
        line.push(sample(1.0));
        line.push(sample(2.0)); // full: drops the oldest
        assert_eq!(line.pop_due(0.5), None);
        assert_eq!(line.pop_due(1.1).map(|s| s.capture_time_s), Some(1.0));
        assert_eq!(line.pop_due(1.1), None);
        assert_eq!(line.pop_due(2.1).map(|s| s.capture_time_s), Some(2.0));
        assert_eq!(line.pop_due(9.0), None);
    }
}
