//! Centroids to sensor-frame unit vectors, and their matching to the plate's stars.
//!
//! A centroid (x, y) px of a frame W × H, principal point ((W − 1)/2, (H − 1)/2) unless given,
//! focal length f and pitch p, is the direction s ∝ (1, (x − c_x)·p/f, (y − c_y)·p/f) in the
//! sensor frame of [`crate::sky::attitude`] (X boresight, Y right, Z down). Distortion is the
//! identity until the optics model supplies one (its inverse goes here). A centroid's 1σ
//! position error σ_px becomes σ_px·p/f rad (the bound at the field's centre; at 6° off axis
//! the true angular scale is cos² 6° = 0.989 of it).

use crate::centroid::Centroid;

/// The sensor's geometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Focal length over pixel pitch, px.
    pub focal_px: f64,
    /// Principal point column, px.
    pub cx_px: f64,
    /// Principal point row, px.
    pub cy_px: f64,
}

impl Camera {
    /// A camera with its principal point on the centre of a `w` × `h` frame.
    pub fn centred(focal_length_mm: f64, pixel_pitch_um: f64, w: u32, h: u32) -> Self {
        Self {
            focal_px: focal_length_mm * 1000.0 / pixel_pitch_um,
            cx_px: 0.5 * (f64::from(w) - 1.0),
            cy_px: 0.5 * (f64::from(h) - 1.0),
        }
    }

    /// The unit vector of pixel position (x, y).
    pub fn unit_vector(&self, x_px: f64, y_px: f64) -> [f64; 3] {
        let (ty, tz) = (
            (x_px - self.cx_px) / self.focal_px,
            (y_px - self.cy_px) / self.focal_px,
        );
        let n = (1.0 + ty * ty + tz * tz).sqrt();
        [1.0 / n, ty / n, tz / n]
    }

    /// The pixel position of a sensor-frame direction, `None` behind the sensor.
    pub fn project(&self, s: [f64; 3]) -> Option<(f64, f64)> {
        (s[0] > 1e-12).then(|| {
            (
                self.cx_px + self.focal_px * s[1] / s[0],
                self.cy_px + self.focal_px * s[2] / s[0],
            )
        })
    }

    /// A centroid's angular 1σ, rad (its x and y σ averaged; a floor of 1e-3 px keeps
    /// noiseless fits finite).
    pub fn sigma_rad(&self, c: &Centroid) -> f64 {
        let s = 0.5 * (c.sigma_x_px + c.sigma_y_px);
        let s = if s.is_finite() { s.max(1e-3) } else { 1.0 };
        s / self.focal_px
    }
}
