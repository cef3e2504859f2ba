//! Least-squares fits of pixel-integrated models: the 2-D Gaussian (free width) and a given
//! PSF (fixed shape), each for one star or jointly for the K stars of a blended component,
//! over a shared flat background.
//!
//! The fit is Levenberg–Marquardt (Marquardt 1963, with the diagonal scaling of the normal
//! matrix) on χ² = Σ (dᵢ − mᵢ)²/vᵢ with analytic Jacobians. The pixel variances vᵢ = σ_bg² +
//! (mᵢ − b)/g come from the model, not the data, and are refreshed once after the first
//! convergence (iteratively reweighted least squares, which approaches the Poisson–Gaussian
//! maximum-likelihood fit). The covariance is the inverse of JᵀV⁻¹J at the solution; without a
//! gain it is scaled by the reduced χ².

use crate::centroid::linalg::{cholesky, cholesky_solve, spd_inverse};
use crate::model::star::half_erf_diff;

/// A pixel-integrated PSF of unit flux.
pub trait PsfModel: Sync {
    /// Share of the flux of a star at the origin that falls in the pixel centred at (dx, dy),
    /// and its derivatives with respect to dx and dy.
    fn pixel(&self, dx: f64, dy: f64) -> [f64; 3];
    /// The σ of a Gaussian of similar width, px (for windows and fit boxes).
    fn sigma_px(&self) -> f64;
}

/// The renderer's PSF: a circular Gaussian of width σ, integrated over the pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaussianPsf {
    /// σ, px.
    pub sigma_px: f64,
}

const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

/// 1-D pixel share of a Gaussian at offset `d` (pixel centre − star), its derivative with
/// respect to `d` and with respect to σ.
#[inline]
pub fn gaussian_1d(d: f64, sigma: f64) -> [f64; 3] {
    let s = 1.0 / (sigma * std::f64::consts::SQRT_2);
    let (a, b) = (d - 0.5, d + 0.5);
    let e = half_erf_diff(a * s, b * s);
    let phi = |u: f64| INV_SQRT_2PI / sigma * (-0.5 * (u / sigma).powi(2)).exp();
    let (pa, pb) = (phi(a), phi(b));
    [e, pb - pa, (a * pa - b * pb) / sigma]
}

impl PsfModel for GaussianPsf {
    fn pixel(&self, dx: f64, dy: f64) -> [f64; 3] {
        let [ex, dex, _] = gaussian_1d(dx, self.sigma_px);
        let [ey, dey, _] = gaussian_1d(dy, self.sigma_px);
        [ex * ey, dex * ey, ex * dey]
    }

    fn sigma_px(&self) -> f64 {
        self.sigma_px
    }
}

/// What is fitted: the model's parameters and their layout.
pub enum FitModel<'a> {
    /// p = [b, σ, x₁, y₁, F₁, x₂, …]: Gaussians of one shared free width.
    Gaussian,
    /// p = [b, x₁, y₁, F₁, …]: the given PSF.
    Psf(&'a dyn PsfModel),
}

impl FitModel<'_> {
    /// Index of the first star parameter.
    pub fn star0(&self) -> usize {
        match self {
            Self::Gaussian => 2,
            Self::Psf(_) => 1,
        }
    }

    /// Model value at pixel (x, y) and its gradient into `g`.
    fn eval(&self, p: &[f64], x: f64, y: f64, g: &mut [f64]) -> f64 {
        g.iter_mut().for_each(|v| *v = 0.0);
        g[0] = 1.0;
        let s0 = self.star0();
        let mut m = p[0];
        for k in 0..(p.len() - s0) / 3 {
            let j = s0 + 3 * k;
            let (cx, cy, f) = (p[j], p[j + 1], p[j + 2]);
            match self {
                Self::Gaussian => {
                    let [ex, dex, sx] = gaussian_1d(x - cx, p[1]);
                    let [ey, dey, sy] = gaussian_1d(y - cy, p[1]);
                    m += f * ex * ey;
                    g[1] += f * (sx * ey + ex * sy);
                    g[j] = -f * dex * ey;
                    g[j + 1] = -f * ex * dey;
                    g[j + 2] = ex * ey;
                }
                Self::Psf(psf) => {
                    let [v, dvx, dvy] = psf.pixel(x - cx, y - cy);
                    m += f * v;
                    g[j] = -f * dvx;
                    g[j + 1] = -f * dvy;
                    g[j + 2] = v;
                }
            }
        }
        m
    }

    fn valid(&self, p: &[f64], bounds: (f64, f64, f64, f64)) -> bool {
        let s0 = self.star0();
        if let Self::Gaussian = self {
            if !(p[1] > 0.1 && p[1] < 64.0) {
                return false;
            }
        }
        p.iter().all(|v| v.is_finite())
            && p[s0..].chunks(3).all(|s| {
                s[2] > 0.0
                    && s[0] >= bounds.0
                    && s[0] <= bounds.1
                    && s[1] >= bounds.2
                    && s[1] <= bounds.3
            })
    }
}

/// Pixels of a fit: position, value, background noise σ (ADU).
#[derive(Clone, Debug, Default)]
pub struct FitData {
    /// Columns.
    pub x: Vec<f64>,
    /// Rows.
    pub y: Vec<f64>,
    /// Values, ADU.
    pub value: Vec<f64>,
    /// Background noise σ at each pixel, ADU.
    pub noise: Vec<f64>,
}

/// A converged (or best-effort) fit.
#[derive(Clone, Debug)]
pub struct FitResult {
    /// Parameters (layout of [`FitModel`]).
    pub params: Vec<f64>,
    /// Covariance, row-major n×n.
    pub covariance: Vec<f64>,
    /// χ² at the solution.
    pub chi2: f64,
    /// Degrees of freedom.
    pub dof: usize,
    /// Whether the steps shrank below the tolerance.
    pub converged: bool,
}

/// Fits `model` to `data` from `p0`; `None` if the normal matrix is singular.
pub fn fit(
    model: &FitModel,
    data: &FitData,
    p0: &[f64],
    gain: Option<f64>,
    bounds: (f64, f64, f64, f64),
) -> Option<FitResult> {
    let n = p0.len();
    let npix = data.x.len();
    if npix <= n {
        return None;
    }
    let mut p = p0.to_vec();
    let mut g = vec![0.0; n];
    let mut weights = vec![0.0; npix];
    let reweight = |p: &[f64], w: &mut [f64], g: &mut [f64]| {
        for (i, wi) in w.iter_mut().enumerate() {
            let m = model.eval(p, data.x[i], data.y[i], g);
            let var = data.noise[i].powi(2) + gain.map_or(0.0, |gn| (m - p[0]).max(0.0) / gn);
            *wi = 1.0 / var.max(1e-12);
        }
    };
    let chi2 = |p: &[f64], w: &[f64], g: &mut [f64]| -> f64 {
        (0..npix)
            .map(|i| w[i] * (data.value[i] - model.eval(p, data.x[i], data.y[i], g)).powi(2))
            .sum()
    };
    let normal = |p: &[f64], w: &[f64], g: &mut [f64]| {
        let (mut a, mut b) = (vec![0.0; n * n], vec![0.0; n]);
        for (i, &wi) in w.iter().enumerate() {
            let r = data.value[i] - model.eval(p, data.x[i], data.y[i], g);
            for j in 0..n {
                let wg = wi * g[j];
                b[j] += wg * r;
                for k in 0..=j {
                    a[j * n + k] += wg * g[k];
                }
            }
        }
        for j in 0..n {
            for k in 0..j {
                a[k * n + j] = a[j * n + k];
            }
        }
        (a, b)
    };
    let mut converged = false;
    for _pass in 0..2 {
        reweight(&p, &mut weights, &mut g);
        let mut c = chi2(&p, &weights, &mut g);
        let mut lambda = 1e-3;
        converged = false;
        for _ in 0..100 {
            let (a, b) = normal(&p, &weights, &mut g);
            let mut accepted = None;
            for _ in 0..12 {
                let mut damped = a.clone();
                for j in 0..n {
                    damped[j * n + j] *= 1.0 + lambda;
                }
                let Some(l) = cholesky(&damped, n) else {
                    lambda *= 10.0;
                    continue;
                };
                let mut step = b.clone();
                cholesky_solve(&l, n, &mut step);
                let trial: Vec<f64> = p.iter().zip(&step).map(|(a, b)| a + b).collect();
                if model.valid(&trial, bounds) {
                    let ct = chi2(&trial, &weights, &mut g);
                    if ct <= c {
                        accepted = Some((trial, step, ct));
                        lambda = (lambda * 0.1).max(1e-12);
                        break;
                    }
                }
                lambda *= 10.0;
            }
            let Some((trial, step, ct)) = accepted else {
                // No step lowers χ²: at the minimum to working precision.
                converged = true;
                break;
            };
            let s0 = model.star0();
            let small = step[s0..]
                .chunks(3)
                .zip(trial[s0..].chunks(3))
                .all(|(d, t)| {
                    d[0].abs() < 1e-7
                        && d[1].abs() < 1e-7
                        && d[2].abs() < 1e-9 * t[2].abs().max(1.0)
                });
            p = trial;
            let dc = c - ct;
            c = ct;
            if small || dc < 1e-12 * c.max(1.0) {
                converged = true;
                break;
            }
        }
    }
    reweight(&p, &mut weights, &mut g);
    let c = chi2(&p, &weights, &mut g);
    let (a, _) = normal(&p, &weights, &mut g);
    let mut covariance = spd_inverse(&a, n)?;
    let dof = npix - n;
    if gain.is_none() {
        let scale = c / dof as f64;
        covariance.iter_mut().for_each(|v| *v *= scale);
    }
    Some(FitResult {
        params: p,
        covariance,
        chi2: c,
        dof,
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_derivatives_match_finite_differences() {
        let (d, s, h) = (0.37, 0.9, 1e-6);
        let [_, dd, ds] = gaussian_1d(d, s);
        let fd = (gaussian_1d(d + h, s)[0] - gaussian_1d(d - h, s)[0]) / (2.0 * h);
        let fs = (gaussian_1d(d, s + h)[0] - gaussian_1d(d, s - h)[0]) / (2.0 * h);
        // Central differences: error O(h²·f''') ≈ 1e-12, plus rounding 1e-16/h = 1e-10.
        assert!((dd - fd).abs() < 1e-9, "{dd} vs {fd}");
        assert!((ds - fs).abs() < 1e-9, "{ds} vs {fs}");
        // A self-test that must fail: the wrong sign is far off.
        assert!((-dd - fd).abs() > 1e-3);
    }

    #[test]
    fn noiseless_single_gaussian_is_recovered() {
        let (cx, cy, f, s, b) = (5.3, 4.71, 1000.0, 1.1, 7.0);
        let mut d = FitData::default();
        for y in 0..10 {
            for x in 0..11 {
                let (xf, yf) = (f64::from(x), f64::from(y));
                d.x.push(xf);
                d.y.push(yf);
                d.value
                    .push(b + f * gaussian_1d(xf - cx, s)[0] * gaussian_1d(yf - cy, s)[0]);
                d.noise.push(1.0);
            }
        }
        let r = fit(
            &FitModel::Gaussian,
            &d,
            &[6.0, 1.5, 5.0, 5.0, 800.0],
            Some(1.0),
            (0.0, 10.0, 0.0, 9.0),
        )
        .unwrap();
        let p = &r.params;
        assert!(
            (p[2] - cx).abs() < 1e-6 && (p[3] - cy).abs() < 1e-6,
            "{p:?}"
        );
        assert!((p[1] - s).abs() < 1e-6 && (p[4] - f).abs() < 1e-4 && (p[0] - b).abs() < 1e-5);
        assert!(r.chi2 < 1e-10, "chi2 {}", r.chi2);
    }
}
