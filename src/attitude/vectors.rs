//! Centroids to sensor-frame unit vectors, and their matching to the plate's stars.
//!
//! A centroid (x, y) px of a frame W × H, principal point ((W − 1)/2, (H − 1)/2) unless given,
//! focal length f and pitch p, is the direction s ∝ (1, (x − c_x)·p/f, (y − c_y)·p/f) in the
//! sensor frame of [`crate::sky::pointing`] (X boresight, Y right, Z down), after removing the
//! detector's rotation and the lens's Brown–Conrady distortion ([`Camera`], defined with the
//! rest of the rig's geometry in [`crate::optics::geometry`]). A centroid's 1σ
//! position error σ_px becomes σ_px·p/f rad (the bound at the field's centre; at 6° off axis
//! the true angular scale is cos² 6° = 0.989 of it).

pub use crate::optics::geometry::Camera;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_and_inverse_distortion_round_trip() {
        let mut cam = Camera::centred(53.6, 5.5, 2048, 2048);
        for (k1, k2) in [(0.0, 0.0), (-0.05, 0.01), (0.08, -0.02)] {
            cam.distortion.k1 = k1;
            cam.distortion.k2 = k2;
            for (x, y) in [(1023.5, 1023.5), (10.0, 2000.0), (1900.3, 77.7)] {
                let (px, py) = cam.project(cam.unit_vector(x, y)).unwrap();
                assert!(
                    (px - x).abs() < 1e-9 && (py - y).abs() < 1e-9,
                    "k {k1} {k2}: ({x}, {y}) → ({px}, {py})"
                );
            }
        }
        // Self-test: with distortion on, ignoring it misplaces a corner star by pixels.
        cam.distortion.k1 = -0.05;
        let s = cam.unit_vector(10.0, 10.0);
        let plain = Camera::centred(53.6, 5.5, 2048, 2048).project(s).unwrap();
        assert!((plain.0 - 10.0).abs() > 1.0, "{plain:?}");
    }
}
