//! Centroids to sensor-frame unit vectors, and their matching to the plate's stars.
//!
//! A centroid (x, y) px of a frame W × H, principal point ((W − 1)/2, (H − 1)/2) unless given,
//! focal length f and pitch p, is the direction s ∝ (1, (x − c_x)·p/f, (y − c_y)·p/f) in the
//! sensor frame of [`crate::sky::attitude`] (X boresight, Y right, Z down), after removing the
//! lens's radial distortion: the image point is the ideal one scaled by 1 + k₁r² + k₂r⁴
//! (Brown–Conrady, r the ideal normalised radius), inverted here by fixed-point iteration.
//! The renderer has no distortion yet (the optics issue brings it), so k₁ = k₂ = 0 by
//! default. A centroid's 1σ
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
    /// Radial distortion k₁ (per normalised radius²).
    pub k1: f64,
    /// Radial distortion k₂ (per normalised radius⁴).
    pub k2: f64,
}

impl Camera {
    /// A camera with its principal point on the centre of a `w` × `h` frame.
    pub fn centred(focal_length_mm: f64, pixel_pitch_um: f64, w: u32, h: u32) -> Self {
        Self {
            focal_px: focal_length_mm * 1000.0 / pixel_pitch_um,
            cx_px: 0.5 * (f64::from(w) - 1.0),
            cy_px: 0.5 * (f64::from(h) - 1.0),
            k1: 0.0,
            k2: 0.0,
        }
    }

    fn distortion(&self, r2: f64) -> f64 {
        1.0 + self.k1 * r2 + self.k2 * r2 * r2
    }

    /// The unit vector of pixel position (x, y) (distortion removed).
    pub fn unit_vector(&self, x_px: f64, y_px: f64) -> [f64; 3] {
        let (dy, dz) = (
            (x_px - self.cx_px) / self.focal_px,
            (y_px - self.cy_px) / self.focal_px,
        );
        // Ideal (ty, tz) with (ty, tz)·D(ty² + tz²) = (dy, dz): fixed point, converging for
        // |k₁|r² ≪ 1 (star-tracker lenses: < 1 %); 20 steps reach 1e-16.
        let (mut ty, mut tz) = (dy, dz);
        if self.k1 != 0.0 || self.k2 != 0.0 {
            for _ in 0..20 {
                let d = self.distortion(ty * ty + tz * tz);
                ty = dy / d;
                tz = dz / d;
            }
        }
        let n = (1.0 + ty * ty + tz * tz).sqrt();
        [1.0 / n, ty / n, tz / n]
    }

    /// The pixel position of a sensor-frame direction (distortion applied), `None` behind the
    /// sensor.
    pub fn project(&self, s: [f64; 3]) -> Option<(f64, f64)> {
        (s[0] > 1e-12).then(|| {
            let (ty, tz) = (s[1] / s[0], s[2] / s[0]);
            let d = self.distortion(ty * ty + tz * tz);
            (
                self.cx_px + self.focal_px * ty * d,
                self.cy_px + self.focal_px * tz * d,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_and_inverse_distortion_round_trip() {
        let mut cam = Camera::centred(53.6, 5.5, 2048, 2048);
        for (k1, k2) in [(0.0, 0.0), (-0.05, 0.01), (0.08, -0.02)] {
            cam.k1 = k1;
            cam.k2 = k2;
            for (x, y) in [(1023.5, 1023.5), (10.0, 2000.0), (1900.3, 77.7)] {
                let (px, py) = cam.project(cam.unit_vector(x, y)).unwrap();
                assert!(
                    (px - x).abs() < 1e-9 && (py - y).abs() < 1e-9,
                    "k {k1} {k2}: ({x}, {y}) → ({px}, {py})"
                );
            }
        }
        // Self-test: with distortion on, ignoring it misplaces a corner star by pixels.
        cam.k1 = -0.05;
        let s = cam.unit_vector(10.0, 10.0);
        let plain = Camera::centred(53.6, 5.5, 2048, 2048).project(s).unwrap();
        assert!((plain.0 - 10.0).abs() > 1.0, "{plain:?}");
    }
}
