//! Motion smear and the rolling shutter: a star moving during its exposure becomes a line of
//! sub-stars (host side; both backends render the same list, so there is no shader twin).
//!
//! Geometry (DESIGN.md §4 rig axes, `sky::pointing`): the sensor frame S has +X the boresight,
//! +Y right, +Z down. A pixel (x, y) is the direction s of the configuration's camera
//! ([`Camera::unit_vector`]: principal point, the detector's rotation about the boresight, the
//! lens's distortion), and a direction goes back to its pixel through [`Camera::project`]. For
//! the ideal centred camera that is s ∝ (1, (x − c_x)/f, (y − c_y)/f), f the focal length in
//! pixels and (c_x, c_y) the frame's centre.
//!
//! The sensor turns at a constant body rate ω (rad/s, components in S). A fixed direction then
//! has, in S, s(t) = R(−ω t) s(0): the rotation by the angle |ω|·t about −ω̂, exactly (Rodrigues),
//! not its small-angle expansion.
//!
//! Time: t = 0 is the middle of row 0's exposure, and the truth positions (the scene's x, y)
//! are the stars' positions then. Row r's exposure is centred on r·t_row (t_row = 0: a global
//! shutter) and lasts T. A star is recorded at offset τ ∈ [−T/2, T/2] of its row's window at
//! the time t solving t = τ + y(t)·t_row (a fixed point; it contracts when the star crosses
//! fewer than one row per row time, which is checked). The exposure is cut into K equal steps
//! of τ, each a sub-star of flux/K at the midpoint's position, with K chosen so that successive
//! sub-stars lie ≤ [`MAX_STEP_PX`] apart: a Gaussian of σ ≥ 0.5 px sampled every 0.25 px differs
//! from the continuous line by < 1e-6 of its peak.
//!
//! Approximation, stated: the whole PSF of a sub-star is recorded at the time of its centre's
//! row; its other rows (±3σ) are read within ±3σ·t_row of it, so the error is that row spread
//! times the star's speed (for 1 mrad/s, f = 1800 px, t_row = 20 µs, σ = 1 px: 1e-4 px).

use glam::{DQuat, DVec3};

use crate::model::star::StarOnDetector;
use crate::optics::geometry::Camera;

/// Largest distance between successive sub-stars, px.
pub const MAX_STEP_PX: f64 = 0.25;
/// Most sub-stars one star is cut into (a longer trail is sampled more coarsely).
pub const MAX_SUBSTARS: usize = 16_384;

/// The sensor's motion during one exposure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    /// Body rate about S's X, Y, Z, rad/s.
    pub rate_rad_per_s: [f64; 3],
    /// Exposure of one row, s.
    pub exposure_s: f64,
    /// Delay between the exposures of consecutive rows, s (0: global shutter).
    pub row_time_s: f64,
    /// The star sensor's camera (pixel ↔ direction in S).
    pub camera: Camera,
}

impl Motion {
    /// Moves nothing: no rate and no rolling shutter.
    pub fn is_still(&self) -> bool {
        self.rate_rad_per_s.iter().all(|w| *w == 0.0) && self.row_time_s == 0.0
    }

    /// The direction of pixel (x, y) in S (unit).
    pub fn direction(&self, x_px: f64, y_px: f64) -> DVec3 {
        DVec3::from_array(self.camera.unit_vector(x_px, y_px))
    }

    /// Where the star at (x, y) at t = 0 is at time t, px (`None` once it is behind the sensor).
    pub fn position_at(&self, x_px: f64, y_px: f64, t_s: f64) -> Option<(f64, f64)> {
        let w = DVec3::from_array(self.rate_rad_per_s);
        let angle = w.length() * t_s;
        let s = if angle == 0.0 {
            self.direction(x_px, y_px)
        } else {
            DQuat::from_axis_angle(-w.normalize(), angle) * self.direction(x_px, y_px)
        };
        if s.x <= 1e-9 {
            return None;
        }
        self.camera.project(s.to_array())
    }

    /// The time at which the star is recorded at offset `tau_s` of its row's window: the fixed
    /// point of t = τ + y(t)·t_row. `None` if it does not converge (the star outruns the
    /// rolling shutter) or the star leaves the sensor's hemisphere.
    pub fn record_time(&self, x_px: f64, y_px: f64, tau_s: f64) -> Option<f64> {
        if self.row_time_s == 0.0 {
            return Some(tau_s);
        }
        let mut t = tau_s + y_px * self.row_time_s;
        for _ in 0..200 {
            let (_, y) = self.position_at(x_px, y_px, t)?;
            let next = tau_s + y * self.row_time_s;
            if (next - t).abs() <= 1e-15 * (1.0 + t.abs()) {
                return Some(next);
            }
            t = next;
        }
        None
    }

    /// The sub-stars of `star` (flux shared equally). A star that moves less than
    /// [`MAX_STEP_PX`] stays one star, at its recorded position.
    pub fn smear(&self, star: &StarOnDetector) -> Vec<StarOnDetector> {
        let half = 0.5 * self.exposure_s;
        let at = |tau: f64| {
            self.record_time(star.x_px, star.y_px, tau)
                .and_then(|t| self.position_at(star.x_px, star.y_px, t))
        };
        let (Some(a), Some(m), Some(b)) = (at(-half), at(0.0), at(half)) else {
            return Vec::new();
        };
        // Path length through the midpoint (the trails are arcs of small curvature).
        let path = (m.0 - a.0).hypot(m.1 - a.1) + (b.0 - m.0).hypot(b.1 - m.1);
        let k = ((path / MAX_STEP_PX).ceil() as usize).clamp(1, MAX_SUBSTARS);
        let e = star.electrons_e / k as f64;
        (0..k)
            .filter_map(|i| {
                let tau = -half + self.exposure_s * (i as f64 + 0.5) / k as f64;
                at(tau).map(|(x, y)| StarOnDetector {
                    x_px: x,
                    y_px: y,
                    electrons_e: e,
                    sigma_px: star.sigma_px,
                    colour_nm: None,
                })
            })
            .collect()
    }

    /// Every star of a frame smeared (the input unchanged when the sensor is still).
    pub fn apply(&self, stars: &[StarOnDetector]) -> Vec<StarOnDetector> {
        if self.is_still() {
            return stars.to_vec();
        }
        stars.iter().flat_map(|s| self.smear(s)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motion(rate: [f64; 3], row_time_s: f64) -> Motion {
        Motion {
            rate_rad_per_s: rate,
            exposure_s: 0.1,
            row_time_s,
            camera: Camera::centred(2.0, 1.0, 1025, 1025),
        }
    }

    #[test]
    fn a_turn_about_z_moves_the_centre_star_along_the_columns_by_f_tan_wt() {
        // s(t) = R(−ωt) s(0): turning the sensor about +Z (the image's down) by θ rotates the
        // star about +Z by −θ, so its Y (the column) falls by f·tan θ.
        let m = motion([0.0, 0.0, 0.01], 0.0);
        let (x, y) = m.position_at(512.0, 512.0, 0.05).unwrap();
        let want = 512.0 - 2000.0 * (0.01f64 * 0.05).tan();
        assert!(
            (x - want).abs() < 1e-9 && (y - 512.0).abs() < 1e-9,
            "{x} {y}"
        );
        let subs = m.smear(&StarOnDetector {
            x_px: 512.0,
            y_px: 512.0,
            electrons_e: 1e4,
            sigma_px: 1.0,
            colour_nm: None,
        });
        let len = subs.last().unwrap().x_px - subs[0].x_px;
        // Midpoints: the first and last sub-stars are half a step inside the ends.
        let k = subs.len() as f64;
        let full = 2.0 * 2000.0 * (0.01f64 * 0.05).tan();
        let inner = 2.0 * 2000.0 * (0.01f64 * 0.05 * (k - 1.0) / k).tan();
        assert!((len.abs() - inner).abs() < 1e-9, "{len} {k}");
        assert!(full / k <= MAX_STEP_PX);
        let total: f64 = subs.iter().map(|s| s.electrons_e).sum();
        assert!((total - 1e4).abs() < 1e-9);
    }

    #[test]
    fn a_roll_about_the_boresight_moves_a_star_along_its_circle() {
        let m = motion([0.02, 0.0, 0.0], 0.0);
        let (x, y) = m.position_at(512.0 + 300.0, 512.0, 0.05).unwrap();
        let r = (x - 512.0).hypot(y - 512.0);
        assert!((r - 300.0).abs() < 1e-9);
        // R(−ωt) about +X turns +Y towards −Z: the star goes up the image.
        let angle = (-(y - 512.0)).atan2(x - 512.0);
        assert!((angle - 0.001).abs() < 1e-12, "{angle}");
    }

    #[test]
    fn a_rolling_shutter_stretches_a_trail_along_the_rows_by_one_over_one_minus_v_t_row() {
        // Turning about +Y tilts the boresight towards −Z: the star moves down the rows at
        // v ≈ f·ω px/s (a centre star).
        let t_row = 1e-3;
        let m = motion([0.0, 0.005, 0.0], t_row);
        let v = 2000.0 * 0.005;
        let y0 = 512.0;
        let t = m.record_time(512.0, y0, 0.0).unwrap();
        // t = y(t)·t_row, y(t) ≈ y0 + v t: t = y0 t_row / (1 − v t_row).
        let want_t = y0 * t_row / (1.0 - v * t_row);
        assert!((t - want_t).abs() < 1e-4 * want_t, "{t} {want_t}");
        let a = m.position_at(512.0, y0, m.record_time(512.0, y0, -0.05).unwrap());
        let b = m.position_at(512.0, y0, m.record_time(512.0, y0, 0.05).unwrap());
        let len = b.unwrap().1 - a.unwrap().1;
        let want = v * 0.1 / (1.0 - v * t_row);
        assert!((len - want).abs() < 1e-4 * want, "{len} {want}");
        // Self-test: a global shutter gives v·T.
        let g = motion([0.0, 0.005, 0.0], 0.0);
        let len_g =
            g.position_at(512.0, y0, 0.05).unwrap().1 - g.position_at(512.0, y0, -0.05).unwrap().1;
        assert!((len_g - v * 0.1).abs() < 1e-4 * v * 0.1 && (len - len_g).abs() > 1e-3);
    }

    /// With the configuration's camera: a roll about the boresight turns a star about the
    /// principal point (here 40 px right of the frame's centre), not the centre, and through a
    /// rotated detector its circle stays a circle; with a barrel lens the trail follows the
    /// lens (each sub-star is the camera's projection of the turned direction).
    #[test]
    fn trails_go_through_the_camera() {
        let mut m = motion([0.02, 0.0, 0.0], 0.0);
        m.camera.cx_px += 40.0;
        m.camera.rotation_rad = 0.4;
        let (cx, cy) = (m.camera.cx_px, m.camera.cy_px);
        // 0.1 rad of roll.
        let (x, y) = m.position_at(cx + 300.0, cy, 5.0).unwrap();
        assert!(((x - cx).hypot(y - cy) - 300.0).abs() < 1e-9, "{x} {y}");
        // Self-test: the centred camera turns the same pixel about the frame's centre, 40 px
        // away, and puts it 0.1 · 40 = 4 px elsewhere.
        let centred = motion([0.02, 0.0, 0.0], 0.0);
        let (x0, y0) = centred.position_at(cx + 300.0, cy, 5.0).unwrap();
        assert!(((x0 - x).hypot(y0 - y) - 4.0).abs() < 0.1, "{x0} {y0}");
        m.camera.distortion.k1 = -0.05;
        let s0 = m.direction(cx + 400.0, cy + 250.0);
        let turned = DQuat::from_axis_angle(-DVec3::X, 0.02 * 0.05) * s0;
        let want = m.camera.project(turned.to_array()).unwrap();
        let got = m.position_at(cx + 400.0, cy + 250.0, 0.05).unwrap();
        assert!((got.0 - want.0).abs() < 1e-9 && (got.1 - want.1).abs() < 1e-9);
        // The pixel's own direction round-trips through the distorted camera.
        let back = m.position_at(cx + 400.0, cy + 250.0, 0.0).unwrap();
        assert!((back.0 - cx - 400.0).abs() < 1e-9 && (back.1 - cy - 250.0).abs() < 1e-9);
    }

    #[test]
    fn a_still_sensor_keeps_its_stars() {
        let m = motion([0.0; 3], 0.0);
        let s = StarOnDetector {
            x_px: 3.0,
            y_px: 4.0,
            electrons_e: 5.0,
            sigma_px: 1.0,
            colour_nm: None,
        };
        assert_eq!(m.apply(&[s]), vec![s]);
    }
}
