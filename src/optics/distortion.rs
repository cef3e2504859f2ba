//! Brown–Conrady lens distortion (D. C. Brown, "Decentering distortion of lenses",
//! Photogrammetric Engineering 32(3), 1966) on normalised image coordinates x = X/f, y = Y/f
//! (the tangents of the field angle):
//!
//! x_d = x·(1 + k1·r² + k2·r⁴ + k3·r⁶) + 2·p1·x·y + p2·(r² + 2x²)
//! y_d = y·(1 + k1·r² + k2·r⁴ + k3·r⁶) + p1·(r² + 2y²) + 2·p2·x·y,   r² = x² + y².
//!
//! The inverse is Newton's method on the 2 × 2 Jacobian, to |Δ| ≤ 1e-15 in normalised units
//! (1e-12 px for any focal length under 1e3 px… any plausible lens), at most 50 steps.

use crate::error::{Error, Result};

/// Distortion coefficients (all zero: none).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(deny_unknown_fields, default)]
pub struct Distortion {
    /// Radial, r².
    pub k1: f64,
    /// Radial, r⁴.
    pub k2: f64,
    /// Radial, r⁶.
    pub k3: f64,
    /// Decentering (tangential), first.
    pub p1: f64,
    /// Decentering (tangential), second.
    pub p2: f64,
}

/// Convergence threshold of [`Distortion::undistort`] in normalised coordinates.
pub const INVERSE_TOLERANCE: f64 = 1e-15;

impl Distortion {
    /// Whether every coefficient is zero.
    pub fn is_none(&self) -> bool {
        *self == Self::default()
    }

    /// Ideal → distorted normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        (
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Jacobian ∂(x_d, y_d)/∂(x, y).
    fn jacobian(&self, x: f64, y: f64) -> [[f64; 2]; 2] {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d(radial)/d(r²)
        let dr = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        [
            [
                radial + 2.0 * x * x * dr + 2.0 * self.p1 * y + 6.0 * self.p2 * x,
                2.0 * x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
            ],
            [
                2.0 * x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
                radial + 2.0 * y * y * dr + 6.0 * self.p1 * y + 2.0 * self.p2 * x,
            ],
        ]
    }

    /// Distorted → ideal normalised coordinates (Newton; `key` names the coefficients in the
    /// error when the mapping folds over and no inverse is found).
    pub fn undistort(&self, xd: f64, yd: f64, key: &str) -> Result<(f64, f64)> {
        if self.is_none() {
            return Ok((xd, yd));
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            let j = self.jacobian(x, y);
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            if det.abs() < 1e-12 || !det.is_finite() {
                break;
            }
            let dx = (j[1][1] * ex - j[0][1] * ey) / det;
            let dy = (-j[1][0] * ex + j[0][0] * ey) / det;
            x -= dx;
            y -= dy;
            if dx.abs().max(dy.abs()) <= INVERSE_TOLERANCE * (1.0 + x.abs().max(y.abs())) {
                return Ok((x, y));
            }
        }
        Err(Error::Invalid {
            key: key.to_owned(),
            message: format!(
                "the distortion has no inverse at normalised ({xd:.6}, {yd:.6}): the mapping folds over inside the field"
            ),
        })
    }

    /// Checks that the mapping is one-to-one over the normalised box |x| ≤ `half_x`,
    /// |y| ≤ `half_y` (a 33 × 33 grid and its edges): the Jacobian stays positive and the
    /// inverse returns each point within [`INVERSE_TOLERANCE`]·10³. `key` names the
    /// coefficients in the error.
    pub fn check_over(&self, half_x: f64, half_y: f64, key: &str) -> Result<()> {
        if self.is_none() {
            return Ok(());
        }
        let n = 32;
        for i in 0..=n {
            for j in 0..=n {
                let x = half_x * (2.0 * i as f64 / n as f64 - 1.0);
                let y = half_y * (2.0 * j as f64 / n as f64 - 1.0);
                let jac = self.jacobian(x, y);
                let det = jac[0][0] * jac[1][1] - jac[0][1] * jac[1][0];
                let (xd, yd) = self.distort(x, y);
                let back = self.undistort(xd, yd, key)?;
                let err = (back.0 - x).hypot(back.1 - y);
                // NaN fails both (a non-finite Jacobian or inverse is a fold too).
                let fine = det > 0.0 && err <= 1e3 * INVERSE_TOLERANCE;
                if !fine {
                    return Err(Error::Invalid {
                        key: key.to_owned(),
                        message: format!(
                            "the distortion folds over inside the field (at normalised \
                             ({x:.4}, {y:.4}): Jacobian {det:.3e}, inverse off by {err:.1e})"
                        ),
                    });
                }
            }
        }
        Ok(())
    }

    /// Checks that every point of the *distorted* box |x_d| ≤ `half_x`, |y_d| ≤ `half_y` (a
    /// frame, a plate) has an inverse, and that the mapping is one-to-one over the ideal box
    /// holding those inverses (with a 2 % margin): [`Self::check_over`] on the preimage.
    pub fn check_distorted_box(&self, half_x: f64, half_y: f64, key: &str) -> Result<()> {
        if self.is_none() {
            return Ok(());
        }
        let n = 32;
        let (mut ix, mut iy): (f64, f64) = (0.0, 0.0);
        for i in 0..=n {
            for j in 0..=n {
                let xd = half_x * (2.0 * i as f64 / n as f64 - 1.0);
                let yd = half_y * (2.0 * j as f64 / n as f64 - 1.0);
                let (x, y) = self.undistort(xd, yd, key)?;
                ix = ix.max(x.abs());
                iy = iy.max(y.abs());
            }
        }
        self.check_over(1.02 * ix, 1.02 * iy, key)
    }

    /// Radial distortion at field angle `field_deg` on +y for focal length `f_mm`: the
    /// distorted image height minus f·tan θ, µm.
    pub fn radial_um(&self, field_deg: f64, f_mm: f64) -> f64 {
        let t = field_deg.to_radians().tan();
        let (_, yd) = self.distort(0.0, t);
        (yd - t) * f_mm * 1e3
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Forward then inverse returns every point of a 12° × 12° field within 1e-6 px on a
    /// 5.5 µm, f = 53.6 mm detector (9745 px per normalised unit), for strong coefficients.
    #[test]
    fn inverse_undoes_forward_within_a_micro_pixel() {
        let d = Distortion {
            k1: -0.08,
            k2: 0.02,
            k3: -0.004,
            p1: 3e-4,
            p2: -2e-4,
        };
        let px_per_unit = 53.6e3 / 5.5;
        let half = 6f64.to_radians().tan() * std::f64::consts::SQRT_2;
        let mut worst: f64 = 0.0;
        for i in 0..=40 {
            for j in 0..=40 {
                let x = -half + 2.0 * half * i as f64 / 40.0;
                let y = -half + 2.0 * half * j as f64 / 40.0;
                let (xd, yd) = d.distort(x, y);
                let (xi, yi) = d.undistort(xd, yd, "k").unwrap();
                worst = worst.max((xi - x).hypot(yi - y) * px_per_unit);
            }
        }
        assert!(worst < 1e-6, "worst {worst} px");
        // The comparison can fail: without the decentering terms in the inverse it does.
        let wrong = Distortion {
            p1: 0.0,
            p2: 0.0,
            ..d
        };
        let (xd, yd) = d.distort(0.1, 0.1);
        let (xi, yi) = wrong.undistort(xd, yd, "k").unwrap();
        assert!((xi - 0.1).hypot(yi - 0.1) * px_per_unit > 1e-3);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let d = Distortion {
            k1: 0.3,
            k2: -0.1,
            k3: 0.05,
            p1: 0.01,
            p2: -0.02,
        };
        let (x, y, h) = (0.13, -0.07, 1e-6);
        let j = d.jacobian(x, y);
        let fx = |x, y| d.distort(x, y);
        let (a, b) = (fx(x + h, y), fx(x - h, y));
        let (c, e) = (fx(x, y + h), fx(x, y - h));
        let num = [
            [(a.0 - b.0) / (2.0 * h), (c.0 - e.0) / (2.0 * h)],
            [(a.1 - b.1) / (2.0 * h), (c.1 - e.1) / (2.0 * h)],
        ];
        for r in 0..2 {
            for s in 0..2 {
                assert!((j[r][s] - num[r][s]).abs() < 1e-8, "J[{r}][{s}]");
            }
        }
    }

    #[test]
    fn folding_distortion_is_refused_by_name() {
        let d = Distortion {
            k1: -2.0,
            ..Default::default()
        };
        // r_d = r(1 − 2r²) peaks at r = 0.408, r_d = 0.272: beyond it there is no inverse.
        let e = d
            .undistort(0.3, 0.0, "optics.collimator.distortion")
            .unwrap_err();
        assert!(
            e.to_string().contains("optics.collimator.distortion"),
            "{e}"
        );
    }
}
