//! A PSF given as an oversampled image (the optics' PSF atlas, or a PSF measured elsewhere),
//! made into a pixel-integrated model for the PSF fit.
//!
//! The image holds the PSF's density at sample centres spaced 1/`oversample` px, the PSF's
//! origin at the image centre. Integrating it over a detector pixel is a box filter of one
//! pixel's width: each sample contributes the fraction of its 1/os-wide cell inside the pixel
//! (midpoint rule, error O(1/os²) of the PSF's curvature). That table, sampled on the same grid
//! of offsets, is interpolated by Catmull–Rom splines (C¹, exact for quadratics) whose analytic
//! derivatives give the fit's Jacobian.

use crate::centroid::fit::PsfModel;
use crate::error::{Error, Result};

/// A pixel-integrated PSF from an oversampled image.
#[derive(Clone, Debug)]
pub struct SampledPsf {
    os: f64,
    w: usize,
    h: usize,
    /// Pixel-integrated share at offset ((i − cx)/os, (j − cy)/os), row-major.
    table: Vec<f64>,
    cx: f64,
    cy: f64,
    sigma_px: f64,
}

/// Weights of the samples of one axis inside a pixel window centred on sample `k`.
fn box_weights(os: f64) -> Vec<(i64, f64)> {
    // Sample m (offset m/os from the window centre) covers [m/os − 1/2os, m/os + 1/2os].
    let reach = (os / 2.0).ceil() as i64 + 1;
    (-reach..=reach)
        .filter_map(|m| {
            let (a, b) = ((m as f64 - 0.5) / os, (m as f64 + 0.5) / os);
            let overlap = (b.min(0.5) - a.max(-0.5)).max(0.0);
            (overlap > 0.0).then_some((m, overlap))
        })
        .collect()
}

/// One pass of the pixel box filter over a `w` × `h` grid along `step` ((1, 0): x, (0, 1):
/// y); samples beyond the grid are zero.
fn box_filter(
    src: &[f64],
    w: usize,
    h: usize,
    wts: &[(i64, f64)],
    os: f64,
    step: (i64, i64),
) -> Vec<f64> {
    let at = |x: i64, y: i64| {
        if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
            0.0
        } else {
            src[y as usize * w + x as usize]
        }
    };
    let mut out = vec![0.0; w * h];
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            out[y as usize * w + x as usize] = wts
                .iter()
                .map(|&(m, f)| f * os * at(x + m * step.0, y + m * step.1))
                .sum();
        }
    }
    out
}

impl SampledPsf {
    /// Builds the model from a `w` × `h` image sampled `oversample` times per detector pixel.
    /// The image is normalised to unit flux; an image with non-finite or negative-total values
    /// is an error naming `key`.
    pub fn new(key: &str, w: usize, h: usize, samples: &[f32], oversample: f64) -> Result<Self> {
        let invalid = |m: String| Error::Invalid {
            key: key.into(),
            message: m,
        };
        if !(1.0..=64.0).contains(&oversample) {
            return Err(invalid(format!(
                "oversampling {oversample} is outside [1, 64]"
            )));
        }
        if w < 4 || h < 4 || samples.len() != w * h {
            return Err(invalid(format!("a {w} x {h} PSF image is too small")));
        }
        if samples.iter().any(|v| !v.is_finite()) {
            return Err(invalid("the PSF image has non-finite samples".into()));
        }
        let total: f64 = samples.iter().map(|&v| f64::from(v)).sum();
        if total.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return Err(invalid(format!("the PSF image sums to {total}")));
        }
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        // Sample density → share per sample cell: samples sum to 1.
        let d: Vec<f64> = samples.iter().map(|&v| f64::from(v) / total).collect();
        let wts = box_weights(oversample);
        // Box filter along x, then y (weights are fractions of a cell: ×os each axis).
        let tx = box_filter(&d, w, h, &wts, oversample, (1, 0));
        let table = box_filter(&tx, w, h, &wts, oversample, (0, 1));
        let (mut mxx, mut myy) = (0.0, 0.0);
        for j in 0..h {
            for i in 0..w {
                let v = d[j * w + i];
                mxx += v * ((i as f64 - cx) / oversample).powi(2);
                myy += v * ((j as f64 - cy) / oversample).powi(2);
            }
        }
        Ok(Self {
            os: oversample,
            w,
            h,
            table,
            cx,
            cy,
            sigma_px: (0.5 * (mxx + myy)).sqrt(),
        })
    }

    fn t(&self, i: i64, j: i64) -> f64 {
        if i < 0 || j < 0 || i >= self.w as i64 || j >= self.h as i64 {
            0.0
        } else {
            self.table[j as usize * self.w + i as usize]
        }
    }
}

/// Catmull–Rom weights at fraction `t` and their derivatives.
#[inline]
fn catmull_rom(t: f64) -> ([f64; 4], [f64; 4]) {
    let (t2, t3) = (t * t, t * t * t);
    (
        [
            0.5 * (-t3 + 2.0 * t2 - t),
            0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
            0.5 * (-3.0 * t3 + 4.0 * t2 + t),
            0.5 * (t3 - t2),
        ],
        [
            0.5 * (-3.0 * t2 + 4.0 * t - 1.0),
            0.5 * (9.0 * t2 - 10.0 * t),
            0.5 * (-9.0 * t2 + 8.0 * t + 1.0),
            0.5 * (3.0 * t2 - 2.0 * t),
        ],
    )
}

impl PsfModel for SampledPsf {
    fn pixel(&self, dx: f64, dy: f64) -> [f64; 3] {
        let (u, v) = (self.cx + dx * self.os, self.cy + dy * self.os);
        let (i0, j0) = (u.floor(), v.floor());
        if i0 < -2.0 || j0 < -2.0 || i0 > self.w as f64 + 1.0 || j0 > self.h as f64 + 1.0 {
            return [0.0; 3];
        }
        let (wx, dwx) = catmull_rom(u - i0);
        let (wy, dwy) = catmull_rom(v - j0);
        let (i0, j0) = (i0 as i64 - 1, j0 as i64 - 1);
        let (mut val, mut gx, mut gy) = (0.0, 0.0, 0.0);
        for b in 0..4 {
            for a in 0..4 {
                let t = self.t(i0 + a as i64, j0 + b as i64);
                val += wx[a] * wy[b] * t;
                gx += dwx[a] * wy[b] * t;
                gy += wx[a] * dwy[b] * t;
            }
        }
        // d/d(dx) = os · d/du.
        [val, gx * self.os, gy * self.os]
    }

    fn sigma_px(&self) -> f64 {
        self.sigma_px
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::centroid::fit::GaussianPsf;

    /// A Gaussian of σ px sampled `os` times per pixel over ±6σ.
    fn gaussian_image(sigma: f64, os: f64) -> (usize, Vec<f32>) {
        let n = (2.0 * (6.0 * sigma * os).ceil() + 1.0) as usize;
        let c = (n as f64 - 1.0) / 2.0;
        let v = (0..n * n)
            .map(|k| {
                let (x, y) = (((k % n) as f64 - c) / os, ((k / n) as f64 - c) / os);
                (-(x * x + y * y) / (2.0 * sigma * sigma)).exp() as f32
            })
            .collect();
        (n, v)
    }

    #[test]
    fn a_sampled_gaussian_matches_the_analytic_pixel_integral() {
        let (sigma, os) = (1.0, 8.0);
        let (n, img) = gaussian_image(sigma, os);
        let s = SampledPsf::new("psf", n, n, &img, os).unwrap();
        let g = GaussianPsf { sigma_px: sigma };
        let peak = g.pixel(0.0, 0.0)[0];
        let mut worst: f64 = 0.0;
        for k in 0..200 {
            let (dx, dy) = ((k % 20) as f64 * 0.173 - 1.7, (k / 20) as f64 * 0.31 - 1.5);
            let (a, b) = (s.pixel(dx, dy), g.pixel(dx, dy));
            worst = worst
                .max((a[0] - b[0]).abs())
                .max(0.1 * (a[1] - b[1]).abs());
        }
        // Midpoint rule over 1/8-px cells: error ≈ (h²/24)·|∂²P/∂x² + ∂²P/∂y²| ≈
        // 2/(24·64σ²) = 1.3e-3 of the peak; Catmull–Rom on the table adds O(h³) terms
        // (measured total 2.4e-3). 4e-3 of the peak bounds both; the gradient is checked at a
        // tenth of its weight (it carries an extra 1/h in the spline's derivative).
        assert!(worst < 4e-3 * peak, "worst {worst} vs peak {peak}");
        assert!((s.sigma_px() - sigma).abs() < 1e-3, "{}", s.sigma_px());
        // Self-test: a Gaussian 5 % wider is told apart.
        let wide = GaussianPsf { sigma_px: 1.05 };
        assert!((s.pixel(0.0, 0.0)[0] - wide.pixel(0.0, 0.0)[0]).abs() > 4e-3 * peak);
    }

    #[test]
    fn bad_psf_images_are_errors() {
        assert!(SampledPsf::new("psf", 2, 2, &[1.0; 4], 4.0).is_err());
        assert!(SampledPsf::new("psf", 4, 4, &[0.0; 16], 4.0).is_err());
        assert!(SampledPsf::new("psf", 4, 4, &[f32::NAN; 16], 4.0).is_err());
        let e = SampledPsf::new("psf", 4, 4, &[1.0; 16], 0.5)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`psf`") && e.contains("oversampling"), "{e}");
    }
}
