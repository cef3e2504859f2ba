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

use crate::centroid::erfc::erfc_given_gauss;
use crate::centroid::linalg::{cholesky, cholesky_solve, spd_inverse};
use crate::model::star::half_erf_diff;

/// A pixel-integrated PSF of unit flux.
pub trait PsfModel: Sync {
    /// Share of the flux of a star at the origin that falls in the pixel centred at (dx, dy),
    /// and its derivatives with respect to dx and dy.
    fn pixel(&self, dx: f64, dy: f64) -> [f64; 3];
    /// The σ of a Gaussian of similar width, px (for windows and fit boxes).
    fn sigma_px(&self) -> f64;
    /// σ, px, where the PSF is exactly a pixel-integrated circular Gaussian (then sums of it
    /// are fitted separably, `centroid::separable`); `None` for any other PSF.
    fn gaussian_sigma_px(&self) -> Option<f64> {
        None
    }
}

/// The renderer's PSF: a circular Gaussian of width σ, integrated over the pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaussianPsf {
    /// σ, px.
    pub sigma_px: f64,
}

const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

/// √(2π).
const SQRT_2PI: f64 = 2.506_628_274_631_000_5;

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

    fn gaussian_sigma_px(&self) -> Option<f64> {
        Some(self.sigma_px)
    }
}

/// What is fitted: the model's parameters and their layout.
pub enum FitModel<'a> {
    /// p = [b, σ, x₁, y₁, F₁, x₂, …]: Gaussians of one shared free width.
    Gaussian,
    /// p = [b, x₁, y₁, F₁, …]: the given PSF.
    Psf(&'a dyn PsfModel),
    /// p = [b, σ, x₁, y₁, F, x₂, y₂]: one star smeared evenly along the segment from (x₁, y₁)
    /// to (x₂, y₂) (a trail), as [`TRAIL_STEPS`] Gaussians of width σ and flux F/steps (the
    /// renderer's own smear, `model::motion`). The rival of a pair in `centroid::pair`.
    Trail,
}

/// Gaussians a [`FitModel::Trail`] is drawn with.
pub const TRAIL_STEPS: usize = 9;

impl FitModel<'_> {
    /// Whether the model is a sum of pixel-integrated Gaussians of one width (the free-width
    /// Gaussians, the trail, or a given PSF that is a Gaussian), which `centroid::separable`
    /// fits.
    pub fn is_separable(&self) -> bool {
        match self {
            Self::Gaussian | Self::Trail => true,
            Self::Psf(m) => m.gaussian_sigma_px().is_some(),
        }
    }

    /// Index of the first star parameter.
    pub fn star0(&self) -> usize {
        match self {
            Self::Gaussian | Self::Trail => 2,
            Self::Psf(_) => 1,
        }
    }

    /// Whether `step` (to `trial`) moved every position by under 1e-7 px and every flux by
    /// under 1e-9 of itself.
    pub(super) fn step_is_small(&self, step: &[f64], trial: &[f64]) -> bool {
        let flux_ok = |d: f64, t: f64| d.abs() < 1e-9 * t.abs().max(1.0);
        if let Self::Trail = self {
            return flux_ok(step[4], trial[4])
                && [2, 3, 5, 6].iter().all(|&i| step[i].abs() < 1e-7);
        }
        let s0 = self.star0();
        step[s0..]
            .chunks(3)
            .zip(trial[s0..].chunks(3))
            .all(|(d, t)| d[0].abs() < 1e-7 && d[1].abs() < 1e-7 && flux_ok(d[2], t[2]))
    }

    /// [`FitModel::Trail`]'s value and gradient.
    fn eval_trail(p: &[f64], x: f64, y: f64, g: &mut [f64]) -> f64 {
        let (sigma, x1, y1, f, x2, y2) = (p[1], p[2], p[3], p[4], p[5], p[6]);
        let share = 1.0 / TRAIL_STEPS as f64;
        let mut m = p[0];
        for k in 0..TRAIL_STEPS {
            let t = k as f64 / (TRAIL_STEPS - 1) as f64;
            let (cx, cy) = (x1 + t * (x2 - x1), y1 + t * (y2 - y1));
            let [ex, dex, sx] = gaussian_1d(x - cx, sigma);
            let [ey, dey, sy] = gaussian_1d(y - cy, sigma);
            let e = share * ex * ey;
            m += f * e;
            g[1] += f * share * (sx * ey + ex * sy);
            // ∂m/∂cx = −f·share·dex·ey; cx depends on x₁ by (1 − t), on x₂ by t.
            let (gx, gy) = (-f * share * dex * ey, -f * share * ex * dey);
            g[2] += (1.0 - t) * gx;
            g[3] += (1.0 - t) * gy;
            g[5] += t * gx;
            g[6] += t * gy;
            g[4] += e;
        }
        m
    }

    /// Model value at pixel (x, y) and its gradient into `g`.
    fn eval(&self, p: &[f64], x: f64, y: f64, g: &mut [f64]) -> f64 {
        g.iter_mut().for_each(|v| *v = 0.0);
        g[0] = 1.0;
        if let Self::Trail = self {
            return Self::eval_trail(p, x, y, g);
        }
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
                Self::Trail => unreachable!("a trail is evaluated by eval_trail"),
            }
        }
        m
    }

    pub(super) fn valid(&self, p: &[f64], bounds: (f64, f64, f64, f64)) -> bool {
        let s0 = self.star0();
        if let Self::Gaussian | Self::Trail = self {
            if !(p[1] > 0.1 && p[1] < 64.0) {
                return false;
            }
        }
        let inside =
            |x: f64, y: f64| x >= bounds.0 && x <= bounds.1 && y >= bounds.2 && y <= bounds.3;
        if let Self::Trail = self {
            return p.iter().all(|v| v.is_finite())
                && p[4] > 0.0
                && inside(p[2], p[3])
                && inside(p[5], p[6]);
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

/// What [`levenberg_marquardt`] minimises: χ² with model variances, over some pixels. The
/// general fit ([`fit`]) evaluates the model pixel by pixel; `centroid::separable` evaluates
/// sums of Gaussians from 1-D tables. Both share the iteration, so their solutions agree to
/// rounding.
pub(super) trait Objective {
    /// Refreshes the weights 1/(σₙ² + model/gain) from the model at `p`.
    fn reweight(&mut self, p: &[f64]);
    /// χ² at `p` with the current weights.
    fn chi2(&mut self, p: &[f64]) -> f64;
    /// The normal equations JᵀWJ (n × n, row-major) and JᵀW·r at `p`.
    fn normal(&mut self, p: &[f64]) -> (Vec<f64>, Vec<f64>);
}

/// The normal equations JᵀWJ and JᵀW·r summed a pixel at a time, for [`Objective::normal`]:
/// the lower triangle accumulated, mirrored once at the end.
pub(super) struct NormalEquations {
    n: usize,
    a: Vec<f64>,
    b: Vec<f64>,
}

impl NormalEquations {
    /// Zero equations in `n` parameters.
    pub(super) fn new(n: usize) -> Self {
        Self {
            n,
            a: vec![0.0; n * n],
            b: vec![0.0; n],
        }
    }

    /// Adds a pixel of weight `w`, residual `r` and model gradient `g`.
    #[inline]
    pub(super) fn add(&mut self, w: f64, r: f64, g: &[f64]) {
        let n = self.n;
        for (j, (&gj, bj)) in g[..n].iter().zip(&mut self.b).enumerate() {
            let wg = w * gj;
            *bj += wg * r;
            for (a, &gk) in self.a[j * n..=j * n + j].iter_mut().zip(&g[..=j]) {
                *a += wg * gk;
            }
        }
    }

    /// (JᵀWJ row-major, JᵀW·r).
    pub(super) fn finish(mut self) -> (Vec<f64>, Vec<f64>) {
        let n = self.n;
        for j in 0..n {
            for k in 0..j {
                self.a[k * n + j] = self.a[j * n + k];
            }
        }
        (self.a, self.b)
    }
}

/// Levenberg–Marquardt from `p0` over `npix` pixels: two passes (the weights refreshed from
/// the model before each), each of up to 100 steps with the damping λ ×10 on a refused trial
/// (singular, not `valid`, or raising χ²) and ×0.1 on an accepted one, a pass ending when no
/// trial lowers χ², when `small(step, trial)` or when χ² falls by less than 1e-12 of itself;
/// then the covariance (JᵀWJ)⁻¹ at the solution, scaled by χ²/dof without a gain. `None` if
/// the normal matrix is singular there.
pub(super) fn levenberg_marquardt(
    obj: &mut impl Objective,
    p0: &[f64],
    npix: usize,
    gain: Option<f64>,
    valid: impl Fn(&[f64]) -> bool,
    small: impl Fn(&[f64], &[f64]) -> bool,
) -> Option<FitResult> {
    let n = p0.len();
    let mut p = p0.to_vec();
    let mut converged = false;
    for _pass in 0..2 {
        obj.reweight(&p);
        let mut c = obj.chi2(&p);
        let mut lambda = 1e-3;
        converged = false;
        for _ in 0..100 {
            let (a, b) = obj.normal(&p);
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
                if valid(&trial) {
                    let ct = obj.chi2(&trial);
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
            let is_small = small(&step, &trial);
            p = trial;
            let dc = c - ct;
            c = ct;
            if is_small || dc < 1e-12 * c.max(1.0) {
                converged = true;
                break;
            }
        }
    }
    obj.reweight(&p);
    let c = obj.chi2(&p);
    let (a, _) = obj.normal(&p);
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

/// The general fit's [`Objective`]: `model` evaluated at each pixel of `data`.
struct PixelObjective<'a, 'm> {
    model: &'a FitModel<'m>,
    data: &'a FitData,
    gain: Option<f64>,
    weights: Vec<f64>,
    /// The gradient at a pixel (scratch).
    g: Vec<f64>,
}

impl Objective for PixelObjective<'_, '_> {
    fn reweight(&mut self, p: &[f64]) {
        let (model, data, gain) = (self.model, self.data, self.gain);
        for (i, wi) in self.weights.iter_mut().enumerate() {
            let m = model.eval(p, data.x[i], data.y[i], &mut self.g);
            let var = data.noise[i].powi(2) + gain.map_or(0.0, |gn| (m - p[0]).max(0.0) / gn);
            *wi = 1.0 / var.max(1e-12);
        }
    }

    fn chi2(&mut self, p: &[f64]) -> f64 {
        let (model, data) = (self.model, self.data);
        (0..data.x.len())
            .map(|i| {
                self.weights[i]
                    * (data.value[i] - model.eval(p, data.x[i], data.y[i], &mut self.g)).powi(2)
            })
            .sum()
    }

    fn normal(&mut self, p: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (model, data, n) = (self.model, self.data, p.len());
        let g = &mut self.g;
        let mut eq = NormalEquations::new(n);
        for (i, &wi) in self.weights.iter().enumerate() {
            let r = data.value[i] - model.eval(p, data.x[i], data.y[i], g);
            eq.add(wi, r, g);
        }
        eq.finish()
    }
}

/// Fits `model` to `data` from `p0`; `None` if the normal matrix is singular.
pub fn fit(
    model: &FitModel,
    data: &FitData,
    p0: &[f64],
    gain: Option<f64>,
    bounds: (f64, f64, f64, f64),
) -> Option<FitResult> {
    let (n, npix) = (p0.len(), data.x.len());
    if npix <= n {
        return None;
    }
    let mut obj = PixelObjective {
        model,
        data,
        gain,
        weights: vec![0.0; npix],
        g: vec![0.0; n],
    };
    levenberg_marquardt(
        &mut obj,
        p0,
        npix,
        gain,
        |t| model.valid(t, bounds),
        |step, t| model.step_is_small(step, t),
    )
}

/// One star's pixels on a rectangle: columns `x0..x0 + w`, rows `y0..y0 + h`; a value of NaN
/// marks a pixel left out (missing, saturated, masked, or outside the union of boxes).
#[derive(Clone, Debug, Default)]
pub struct Stamp {
    /// First column.
    pub x0: i64,
    /// First row.
    pub y0: i64,
    /// Columns.
    pub w: usize,
    /// Rows.
    pub h: usize,
    /// Values, ADU, row-major (NaN: left out).
    pub value: Vec<f64>,
    /// Background noise σ at each pixel, ADU.
    pub noise: Vec<f64>,
}

impl Stamp {
    /// Its pixels that are not left out, as the general fit's data.
    pub fn data(&self) -> FitData {
        let mut d = FitData::default();
        for j in 0..self.h {
            for i in 0..self.w {
                let k = j * self.w + i;
                if !self.value[k].is_nan() {
                    d.x.push((self.x0 + i as i64) as f64);
                    d.y.push((self.y0 + j as i64) as f64);
                    d.value.push(self.value[k]);
                    d.noise.push(self.noise[k]);
                }
            }
        }
        d
    }
}

/// One axis of the separable Gaussian on a stamp: per pixel the share e, its derivative with
/// respect to the star's position (−∂e/∂d) and with respect to σ; from the Φ and φ of the
/// pixels' w + 1 edges (each edge shared by two pixels: half the erfc and exp calls of
/// [`gaussian_1d`]).
#[derive(Clone, Debug, Default)]
pub(super) struct AxisTable {
    /// Each pixel's share.
    pub(super) e: Vec<f64>,
    /// ∂e/∂d, d = pixel − star.
    pub(super) de: Vec<f64>,
    /// ∂e/∂σ.
    pub(super) ds: Vec<f64>,
    /// ∂²e/∂c², ∂²e/∂c∂σ, ∂²e/∂σ² (c the star's coordinate), for Newton's Hessian.
    ecc: Vec<f64>,
    ecs: Vec<f64>,
    ess: Vec<f64>,
    /// The Gaussian's density at the edges (scratch).
    phi: Vec<f64>,
}

impl AxisTable {
    pub(super) fn fill(&mut self, first: i64, n: usize, centre: f64, sigma: f64) {
        let s = 1.0 / (sigma * std::f64::consts::SQRT_2);
        let s2 = sigma * sigma;
        let u0 = first as f64 - 0.5 - centre;
        // φ at the n + 1 edges u₀ + k by the recurrence exp(−(u ± 1)²/2σ²) = exp(−u²/2σ²)·
        // exp((∓2u − 1)/2σ²), whose factor itself steps by exp(−1/σ²): four exp a table
        // instead of n + 1, outward from the edge nearest the star so that every factor is ≤ 1
        // (no overflow; the tails underflow to 0 as they should). The factor q is itself a
        // product of k powers of exp(−1/σ²) after k steps, so φ at M steps from the nearest edge
        // carries a relative error ≤ (M²/2 + 2M)ε: ~3e-13 for a 70-px blend stamp, ~1e-14 for
        // a star's 11-px one (erfc, `centroid::erfc`, inherits it).
        self.phi.clear();
        self.phi.resize(n + 1, 0.0);
        let k0 = ((-u0).round().max(0.0) as usize).min(n);
        let uk0 = u0 + k0 as f64;
        let (inv2s2, rho) = (0.5 / s2, (-1.0 / s2).exp());
        self.phi[k0] = INV_SQRT_2PI / sigma * (-uk0 * uk0 * inv2s2).exp();
        let mut q = (-(2.0 * uk0 + 1.0) * inv2s2).exp();
        for k in k0..n {
            self.phi[k + 1] = self.phi[k] * q;
            q *= rho;
        }
        let mut q = ((2.0 * uk0 - 1.0) * inv2s2).exp();
        for k in (1..=k0).rev() {
            self.phi[k - 1] = self.phi[k] * q;
            q *= rho;
        }
        // Per edge u: erfc(|u|·s), from φ(u)'s e^(−u²/2σ²) (`centroid::erfc`), and φ(u); a
        // pixel's share from its two edges by the cancellation-free forms of `half_erf_diff`
        // (one erfc an edge).
        let erfc = |u: f64, p: f64| erfc_given_gauss(u.abs() * s, p * sigma * SQRT_2PI);
        self.e.clear();
        self.de.clear();
        self.ds.clear();
        self.ecc.clear();
        self.ecs.clear();
        self.ess.clear();
        let mut ua = u0;
        let (mut ea, mut pa) = (erfc(ua, self.phi[0]), self.phi[0]);
        for k in 0..n {
            let ub = ua + 1.0;
            let pb = self.phi[k + 1];
            let eb = erfc(ub, pb);
            let e = if ua >= 0.0 {
                0.5 * (ea - eb)
            } else if ub <= 0.0 {
                0.5 * (eb - ea)
            } else {
                0.5 * (2.0 - ea - eb)
            };
            let ds = (ua * pa - ub * pb) / sigma;
            self.e.push(e);
            self.de.push(pb - pa);
            self.ds.push(ds);
            // With a, b the edges' offsets from the star and p the Gaussian's density there:
            // e = Φ(b/σ) − Φ(a/σ), ∂e/∂c = pa − pb, ∂²e/∂c² = (a·pa − b·pb)/σ²,
            // ∂²e/∂c∂σ = (pa(a² − σ²) − pb(b² − σ²))/σ³, ∂²e/∂σ² = (a³pa − b³pb)/σ⁴ − 2(∂e/∂σ)/σ.
            self.ecc.push(ds / sigma);
            self.ecs
                .push((pa * (ua * ua - s2) - pb * (ub * ub - s2)) / (s2 * sigma));
            self.ess
                .push((ua.powi(3) * pa - ub.powi(3) * pb) / (s2 * s2) - 2.0 * ds / sigma);
            (ua, ea, pa) = (ub, eb, pb);
        }
    }
}

/// The fit of [`fit`] for one pixel-integrated Gaussian of free width over a flat background,
/// p = [b, σ, x, y, F], on a stamp: the same objective (χ² with model variances, refreshed once
/// after the first convergence), so the same solution (within 2e-7 px on the tests' stamps), at
/// a fraction of the cost: the model is separable, so each evaluation computes 2(w + 1) edge
/// terms (one erfc and one exp each) instead of 2·w·h pixel terms, an accepted trial's tables
/// serve the next step, the 5×5 equations live on the stack, and the steps are Newton's with
/// the exact Hessian where it is positive definite (Levenberg–Marquardt-damped, Gauss–Newton's
/// otherwise), stopping below 1e-5 px.
pub fn fit_gaussian_stamp(
    st: &Stamp,
    p0: &[f64; 5],
    gain: Option<f64>,
    bounds: (f64, f64, f64, f64),
) -> Option<FitResult> {
    const N: usize = 5;
    let npix = st.value.iter().filter(|v| !v.is_nan()).count();
    if npix <= N {
        return None;
    }
    let (mut tx, mut ty) = (AxisTable::default(), AxisTable::default());
    // The tables of the parameters they were last filled for (an accepted trial's are the
    // next step's: half the fills).
    let mut filled: Option<[f64; N]> = None;
    let mut tables = |p: &[f64; N], tx: &mut AxisTable, ty: &mut AxisTable| {
        if filled == Some(*p) {
            return;
        }
        tx.fill(st.x0, st.w, p[2], p[1]);
        ty.fill(st.y0, st.h, p[3], p[1]);
        filled = Some(*p);
    };
    let valid = |p: &[f64; N]| {
        p.iter().all(|v| v.is_finite())
            && p[1] > 0.1
            && p[1] < 64.0
            && p[4] > 0.0
            && p[2] >= bounds.0
            && p[2] <= bounds.1
            && p[3] >= bounds.2
            && p[3] <= bounds.3
    };
    // The pixels with those left out as 0 of weight 0, so that every pass runs branch-free
    // over whole rows.
    let values: Vec<f64> = st
        .value
        .iter()
        .map(|&v| if v.is_nan() { 0.0 } else { v })
        .collect();
    let mut weights = vec![0.0; st.value.len()];
    // The weights at `p` and χ² under them, in one pass over the stamp.
    let reweight_chi2 = |p: &[f64; N], tx: &AxisTable, ty: &AxisTable, w: &mut [f64]| -> f64 {
        let mut c = 0.0;
        for j in 0..st.h {
            for i in 0..st.w {
                let k = j * st.w + i;
                let star = p[4] * tx.e[i] * ty.e[j];
                let var = st.noise[k].powi(2) + gain.map_or(0.0, |g| star.max(0.0) / g);
                w[k] = if st.value[k].is_nan() {
                    0.0
                } else {
                    1.0 / var.max(1e-12)
                };
                c += w[k] * (values[k] - p[0] - star).powi(2);
            }
        }
        c
    };
    let chi2 = |p: &[f64; N], tx: &AxisTable, ty: &AxisTable, w: &[f64]| -> f64 {
        let mut c = 0.0;
        for j in 0..st.h {
            let fy = p[4] * ty.e[j];
            let (row, wrow) = (
                &values[j * st.w..(j + 1) * st.w],
                &w[j * st.w..(j + 1) * st.w],
            );
            for i in 0..st.w {
                c += wrow[i] * (row[i] - p[0] - fy * tx.e[i]).powi(2);
            }
        }
        c
    };
    // The Gauss–Newton matrix JᵀWJ, the gradient JᵀWr and, with `newton`, the residual term
    // Σ w·r·∇²m that makes the Hessian exact (noise-level residuals make Gauss–Newton converge
    // only linearly, ×0.3–0.4 a step for a faint star; Newton's steps converge quadratically).
    //
    // By separability: every term of J and ∇²m at pixel (i, j) is a column term (e, ∂e/∂σ,
    // ∂e/∂d, the second derivatives) of i times a row term of j, so each sum over the stamp is
    // Σⱼ (row term)·Σᵢ w·(column terms), or Σᵢ w·r·(column term) for the gradient and ∇²m: 17
    // multiply-adds a pixel (10 products with w, 7 with w·r) where the terms' products are
    // formed once a row, against ~60 a pixel for J, JᵀWJ and Σ w·r·∇²m pixel by pixel.
    let normal_with = |p: &[f64; N], tx: &AxisTable, ty: &AxisTable, w: &[f64], newton: bool| {
        let (mut a, mut b) = ([[0.0f64; N]; N], [0.0f64; N]);
        let mut hr = [[0.0f64; N]; N];
        let f = p[4];
        for j in 0..st.h {
            let (y, t, e) = (ty.e[j], ty.ds[j], ty.de[j]);
            let fy = f * y;
            // Σᵢ w·q for the column terms q ∈ {1, x, s, d} and their products (x = e, s =
            // ∂e/∂σ, d = ∂e/∂d of the column), and Σᵢ w·r·q with q ∈ {1, x, s, d, ∂²e/∂σ²,
            // ∂²e/∂c∂σ, ∂²e/∂c²}.
            let [mut w1, mut wx, mut ws, mut wd] = [0.0f64; 4];
            let [mut wss, mut wsx, mut wxx, mut wds, mut wdx, mut wdd] = [0.0f64; 6];
            let [mut r1, mut rx, mut rs, mut rd, mut rss, mut rcs, mut rcc] = [0.0f64; 7];
            let (row, wrow) = (
                &values[j * st.w..(j + 1) * st.w],
                &w[j * st.w..(j + 1) * st.w],
            );
            for i in 0..st.w {
                let (x, s, d) = (tx.e[i], tx.ds[i], tx.de[i]);
                let wi = wrow[i];
                let wr = wi * (row[i] - p[0] - fy * x);
                let (wxi, wsi, wdi) = (wi * x, wi * s, wi * d);
                w1 += wi;
                wx += wxi;
                ws += wsi;
                wd += wdi;
                wss += wsi * s;
                wsx += wsi * x;
                wxx += wxi * x;
                wds += wdi * s;
                wdx += wdi * x;
                wdd += wdi * d;
                r1 += wr;
                rx += wr * x;
                rs += wr * s;
                rd += wr * d;
                if newton {
                    rss += wr * tx.ess[i];
                    rcs += wr * tx.ecs[i];
                    rcc += wr * tx.ecc[i];
                }
            }
            // J's columns at (i, j): [1, f(s·y + x·t), −f·d·y, −f·x·e, x·y] (t, e the row's
            // ∂e/∂σ and ∂e/∂d).
            let ff = f * f;
            a[0][0] += w1;
            a[1][0] += f * (ws * y + wx * t);
            a[1][1] += ff * (wss * y * y + 2.0 * wsx * y * t + wxx * t * t);
            a[2][0] -= f * wd * y;
            a[2][1] -= ff * (wds * y * y + wdx * y * t);
            a[2][2] += ff * wdd * y * y;
            a[3][0] -= f * wx * e;
            a[3][1] -= ff * (wsx * e * y + wxx * e * t);
            a[3][2] += ff * wdx * y * e;
            a[3][3] += ff * wxx * e * e;
            a[4][0] += wx * y;
            a[4][1] += f * (wsx * y * y + wxx * y * t);
            a[4][2] -= f * wdx * y * y;
            a[4][3] -= f * wxx * y * e;
            a[4][4] += wxx * y * y;
            b[0] += r1;
            b[1] += f * (rs * y + rx * t);
            b[2] -= f * rd * y;
            b[3] -= f * rx * e;
            b[4] += rx * y;
            if newton {
                // ∇²m over [b, σ, x, y, F] (b enters linearly, F bilinearly); ∂e/∂c = −d.
                let (yss, ycs, ycc) = (ty.ess[j], ty.ecs[j], ty.ecc[j]);
                hr[1][1] += f * (rss * y + 2.0 * rs * t + rx * yss);
                hr[2][1] += f * (rcs * y - rd * t);
                hr[3][1] += f * (rx * ycs - rs * e);
                hr[4][1] += rs * y + rx * t;
                hr[2][2] += f * rcc * y;
                hr[3][2] += f * rd * e;
                hr[4][2] -= rd * y;
                hr[3][3] += f * rx * ycc;
                hr[4][3] -= rx * e;
            }
        }
        let mut h = a;
        for r_ in 0..N {
            for c_ in 0..=r_ {
                h[r_][c_] -= hr[r_][c_];
            }
        }
        for r_ in 0..N {
            for c_ in 0..r_ {
                a[c_][r_] = a[r_][c_];
                h[c_][r_] = h[r_][c_];
            }
        }
        (a, b, h)
    };
    let normal = |p: &[f64; N], tx: &AxisTable, ty: &AxisTable, w: &[f64]| {
        let (a, b, _) = normal_with(p, tx, ty, w, false);
        (a, b)
    };
    let flat = |a: &[[f64; N]; N]| -> [f64; N * N] {
        let mut m = [0.0; N * N];
        for r_ in 0..N {
            m[r_ * N..(r_ + 1) * N].copy_from_slice(&a[r_]);
        }
        m
    };
    let mut p = *p0;
    let mut converged = false;
    for pass in 0..2 {
        tables(&p, &mut tx, &mut ty);
        let mut c = reweight_chi2(&p, &tx, &ty, &mut weights);
        // The second pass starts at the first's minimum: Gauss–Newton steps at once.
        let mut lambda = if pass == 0 { 1e-3 } else { 1e-6 };
        converged = false;
        for _ in 0..100 {
            tables(&p, &mut tx, &mut ty);
            let (a, b, hess) = normal_with(&p, &tx, &ty, &weights, true);
            let mut accepted = None;
            for _ in 0..12 {
                // Newton's Hessian where it is positive definite (near the minimum), else
                // Gauss–Newton's, damped alike.
                let damp = |m: &[[f64; N]; N]| {
                    let mut d = flat(m);
                    for j in 0..N {
                        d[j * N + j] *= 1.0 + lambda;
                    }
                    cholesky5(&d)
                };
                let Some(l) = damp(&hess).or_else(|| damp(&a)) else {
                    lambda *= 10.0;
                    continue;
                };
                let step = cholesky5_solve(&l, b);
                let mut trial = p;
                trial.iter_mut().zip(&step).for_each(|(t, d)| *t += d);
                if valid(&trial) {
                    tables(&trial, &mut tx, &mut ty);
                    let ct = chi2(&trial, &tx, &ty, &weights);
                    if ct <= c {
                        accepted = Some((trial, step, ct));
                        lambda = (lambda * 0.1).max(1e-12);
                        break;
                    }
                }
                lambda *= 10.0;
            }
            let Some((trial, step, ct)) = accepted else {
                converged = true;
                break;
            };
            // Steps below 1e-5 px: the next would be ~1e-10 px (Gauss–Newton converges
            // quadratically near the minimum), far inside the general fit's 1e-7.
            let small = step[2].abs() < 1e-5
                && step[3].abs() < 1e-5
                && step[4].abs() < 1e-7 * trial[4].abs().max(1.0);
            p = trial;
            let dc = c - ct;
            c = ct;
            if small || dc < 1e-12 * c.max(1.0) {
                converged = true;
                break;
            }
        }
    }
    tables(&p, &mut tx, &mut ty);
    let c = reweight_chi2(&p, &tx, &ty, &mut weights);
    let (a, _) = normal(&p, &tx, &ty, &weights);
    let mut covariance = spd_inverse(&flat(&a), N)?;
    let dof = npix - N;
    if gain.is_none() {
        let scale = c / dof as f64;
        covariance.iter_mut().for_each(|v| *v *= scale);
    }
    Some(FitResult {
        params: p.to_vec(),
        covariance,
        chi2: c,
        dof,
        converged,
    })
}

/// Cholesky factor of a 5×5 SPD matrix (row-major), on the stack.
fn cholesky5(a: &[f64; 25]) -> Option<[f64; 25]> {
    let mut l = [0.0; 25];
    for i in 0..5 {
        for j in 0..=i {
            let mut s = a[i * 5 + j];
            for k in 0..j {
                s -= l[i * 5 + k] * l[j * 5 + k];
            }
            if i == j {
                if s.is_nan() || s <= 0.0 || !s.is_finite() {
                    return None;
                }
                l[i * 5 + i] = s.sqrt();
            } else {
                l[i * 5 + j] = s / l[j * 5 + j];
            }
        }
    }
    Some(l)
}

/// Solves L·Lᵀ·x = b for the factor of [`cholesky5`].
fn cholesky5_solve(l: &[f64; 25], mut b: [f64; 5]) -> [f64; 5] {
    for i in 0..5 {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * 5 + k] * b[k];
        }
        b[i] = s / l[i * 5 + i];
    }
    for i in (0..5).rev() {
        let mut s = b[i];
        for k in i + 1..5 {
            s -= l[k * 5 + i] * b[k];
        }
        b[i] = s / l[i * 5 + i];
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The trail's gradient is its value's derivative (central differences), for every
    /// parameter, at pixels on and off the segment.
    #[test]
    fn the_trail_models_gradient_is_its_derivative() {
        let p = [10.0, 1.3, 4.2, 5.1, 900.0, 7.9, 3.4];
        let mut g = [0.0; 7];
        let mut scratch = [0.0; 7];
        for (x, y) in [(4.0, 5.0), (6.0, 4.0), (8.0, 3.0), (3.0, 8.0)] {
            FitModel::Trail.eval(&p, x, y, &mut g);
            for i in 0..7 {
                let h = 1e-6 * p[i].abs().max(1.0);
                let (mut a, mut b) = (p, p);
                a[i] += h;
                b[i] -= h;
                let d = (FitModel::Trail.eval(&a, x, y, &mut scratch)
                    - FitModel::Trail.eval(&b, x, y, &mut scratch))
                    / (2.0 * h);
                assert!(
                    (d - g[i]).abs() <= 1e-6 * d.abs().max(1e-3),
                    "p[{i}] at ({x}, {y}): {d} vs {}",
                    g[i]
                );
            }
        }
        // The trail is the sum of its steps: its flux integrates to F over a wide stamp.
        let total: f64 = (-10..25)
            .flat_map(|y| (-10..25).map(move |x| (x, y)))
            .map(|(x, y)| FitModel::Trail.eval(&p, f64::from(x), f64::from(y), &mut g) - p[0])
            .sum();
        assert!((total - p[4]).abs() < 1e-6 * p[4]);
    }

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

    /// A noisy stamp of a Gaussian star: (stamp, truth [b, σ, x, y, F], start).
    fn noisy_stamp(k: u32) -> (Stamp, [f64; 5], [f64; 5]) {
        use crate::model::rng::{draw, normals, uniform_open01, Counter, Purpose};
        let r = draw(3, Counter::new(Purpose::Scene, k).with_draw(1));
        let sigma = 0.6 + 1.6 * uniform_open01(r[0]);
        let flux = 10f64.powf(2.5 + 2.5 * uniform_open01(r[1]));
        let (cx, cy) = (
            20.0 + uniform_open01(r[2]) - 0.5,
            30.0 + uniform_open01(r[3]) - 0.5,
        );
        let (b, noise, g) = (50.0, 3.0, 2.0);
        let half = (3.0 * sigma + 1.5).ceil() as i64;
        let (x0, y0) = (cx.round() as i64 - half, cy.round() as i64 - half);
        let n = (2 * half + 1) as usize;
        let mut st = Stamp {
            x0,
            y0,
            w: n,
            h: n,
            ..Default::default()
        };
        for j in 0..n {
            for i in 0..n {
                let (x, y) = ((x0 + i as i64) as f64, (y0 + j as i64) as f64);
                let m = flux * gaussian_1d(x - cx, sigma)[0] * gaussian_1d(y - cy, sigma)[0];
                let w = draw(
                    3,
                    Counter::new(Purpose::Scene, k).with_draw(10 + (j * n + i) as u32),
                );
                let z = normals(w[0], w[1]).0;
                st.value.push(b + m + z * (noise * noise + m / g).sqrt());
                st.noise.push(noise);
            }
        }
        // One pixel left out, as a masked hot pixel would be.
        st.value[n + 1] = f64::NAN;
        let start = [b + 1.0, sigma * 1.2, cx + 0.2, cy - 0.15, flux * 1.1];
        (st, [b, sigma, cx, cy, flux], start)
    }

    #[test]
    fn the_separable_fit_finds_the_general_fits_solution() {
        let mut worst = 0.0f64;
        for k in 0..40 {
            let (st, _, p0) = noisy_stamp(k);
            let bounds = (
                st.x0 as f64 - 2.0,
                (st.x0 + st.w as i64) as f64 + 1.0,
                st.y0 as f64 - 2.0,
                (st.y0 + st.h as i64) as f64 + 1.0,
            );
            for gain in [Some(2.0), None] {
                let fast = fit_gaussian_stamp(&st, &p0, gain, bounds).unwrap();
                let slow = fit(&FitModel::Gaussian, &st.data(), &p0, gain, bounds).unwrap();
                for i in 0..5 {
                    let d = (fast.params[i] - slow.params[i]).abs();
                    let scale = if i == 4 { slow.params[4] } else { 1.0 };
                    worst = worst.max(d / scale);
                    assert!(
                        d < 1e-6 * scale,
                        "stamp {k} gain {gain:?} p[{i}]: {fast:?} vs {slow:?}"
                    );
                }
                // Covariances relative to √(Cᵢᵢ·Cⱼⱼ) (off-diagonal terms can be ~0).
                let c = &slow.covariance;
                for i in 0..25 {
                    let (r, q) = (i / 5, i % 5);
                    let scale = (c[r * 5 + r] * c[q * 5 + q]).sqrt();
                    let d = (fast.covariance[i] - c[i]).abs();
                    assert!(
                        d <= 1e-6 * scale,
                        "cov {i}: {} vs {}",
                        fast.covariance[i],
                        c[i]
                    );
                }
            }
        }
        eprintln!("largest difference {worst:e} (px, or relative for the flux)");
        // Self-test: a stamp one column off (a wrong origin) moves the solution by 1 px.
        let (mut st, _, p0) = noisy_stamp(0);
        let slow = fit(
            &FitModel::Gaussian,
            &st.data(),
            &p0,
            Some(2.0),
            (0.0, 99.0, 0.0, 99.0),
        )
        .unwrap();
        st.x0 += 1;
        let fast = fit_gaussian_stamp(&st, &p0, Some(2.0), (0.0, 99.0, 0.0, 99.0)).unwrap();
        assert!((fast.params[2] - slow.params[2] - 1.0).abs() < 1e-3);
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
