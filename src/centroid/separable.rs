//! The general fit of [`fit::fit`] for models that are sums of pixel-integrated Gaussians of
//! one width over a flat background, on a stamp: [`FitModel::Gaussian`] with any number of stars
//! (a pair of `centroid::pair`, the joint fit of a blended component), [`FitModel::Trail`]
//! (its [`TRAIL_STEPS`] Gaussians along a segment) and [`FitModel::Psf`] of a Gaussian PSF
//! (its σ fixed, `PsfModel::gaussian_sigma_px`; [`FitModel::is_separable`]).
//!
//! Each Gaussian is separable, e(i, j) = eₓ(i)·e_y(j), so one evaluation computes each
//! component's 1-D shares at the stamp's w + 1 column edges and h + 1 row edges (one erfc and
//! one exp an edge, [`AxisTable`]) instead of 2·w·h erfc and exp a component at its pixels, and
//! an accepted trial's tables serve the next step. The iteration is [`fit::fit`]'s own
//! (`fit::levenberg_marquardt` over this module's `Objective`: the same damping schedule and
//! stopping rule, χ² with model variances refreshed once after the first convergence), so the
//! solution is the same to rounding; `tests` check it against [`fit::fit`] on noisy stamps.

use crate::centroid::fit::{
    levenberg_marquardt, AxisTable, FitModel, FitResult, NormalEquations, Objective, Stamp,
    TRAIL_STEPS,
};

/// The components' 1-D tables at the parameters they were last filled for.
struct Tables {
    at: Vec<f64>,
    x: Vec<AxisTable>,
    y: Vec<AxisTable>,
    /// Each component's flux.
    flux: Vec<f64>,
}

/// Components of a model: (cx, cy, flux) of the k-th Gaussian for the parameters `p`, and
/// their count.
fn components(model: &FitModel, p: &[f64]) -> Vec<(f64, f64, f64)> {
    match model {
        FitModel::Gaussian => p[2..].chunks(3).map(|s| (s[0], s[1], s[2])).collect(),
        FitModel::Trail => (0..TRAIL_STEPS)
            .map(|k| {
                let t = k as f64 / (TRAIL_STEPS - 1) as f64;
                (
                    p[2] + t * (p[5] - p[2]),
                    p[3] + t * (p[6] - p[3]),
                    p[4] / TRAIL_STEPS as f64,
                )
            })
            .collect(),
        FitModel::Psf(_) => p[1..].chunks(3).map(|s| (s[0], s[1], s[2])).collect(),
    }
}

/// The components' shared σ: the parameter p[1], or a Gaussian PSF's own.
fn width(model: &FitModel, p: &[f64]) -> f64 {
    match model {
        FitModel::Gaussian | FitModel::Trail => p[1],
        FitModel::Psf(m) => m
            .gaussian_sigma_px()
            .expect("the separable fit takes only a Gaussian PSF"),
    }
}

impl Tables {
    fn new(model: &FitModel, p: &[f64]) -> Self {
        let k = components(model, p).len();
        Self {
            at: Vec::new(),
            x: vec![AxisTable::default(); k],
            y: vec![AxisTable::default(); k],
            flux: vec![0.0; k],
        }
    }

    /// Fills the tables for `p` unless they hold it already.
    fn fill(&mut self, model: &FitModel, st: &Stamp, p: &[f64]) {
        if self.at == p {
            return;
        }
        let sigma = width(model, p);
        for (k, (cx, cy, f)) in components(model, p).into_iter().enumerate() {
            self.x[k].fill(st.x0, st.w, cx, sigma);
            self.y[k].fill(st.y0, st.h, cy, sigma);
            self.flux[k] = f;
        }
        self.at.clear();
        self.at.extend_from_slice(p);
    }

    /// The stars' part of the model (above the background) at stamp pixel (i, j).
    #[inline]
    fn star(&self, i: usize, j: usize) -> f64 {
        (0..self.flux.len())
            .map(|k| self.flux[k] * self.x[k].e[i] * self.y[k].e[j])
            .sum()
    }

    /// The model at stamp pixel (i, j) and its gradient into `g` (layout of `model`, the same
    /// terms as `FitModel::eval`).
    #[inline]
    fn eval(&self, model: &FitModel, p: &[f64], i: usize, j: usize, g: &mut [f64]) -> f64 {
        g.iter_mut().for_each(|v| *v = 0.0);
        g[0] = 1.0;
        let mut m = p[0];
        for k in 0..self.flux.len() {
            let (tx, ty, f) = (&self.x[k], &self.y[k], self.flux[k]);
            let (ex, dex, sx) = (tx.e[i], tx.de[i], tx.ds[i]);
            let (ey, dey, sy) = (ty.e[j], ty.de[j], ty.ds[j]);
            let e = ex * ey;
            m += f * e;
            let (gx, gy) = (-f * dex * ey, -f * ex * dey);
            match model {
                FitModel::Psf(_) => {
                    let s = 1 + 3 * k;
                    g[s] = gx;
                    g[s + 1] = gy;
                    g[s + 2] = e;
                    continue;
                }
                FitModel::Gaussian | FitModel::Trail => g[1] += f * (sx * ey + ex * sy),
            }
            match model {
                FitModel::Gaussian => {
                    let s = 2 + 3 * k;
                    g[s] = gx;
                    g[s + 1] = gy;
                    g[s + 2] = e;
                }
                FitModel::Trail => {
                    // The k-th centre is x₁ + t(x₂ − x₁): ∂/∂x₁ = (1 − t), ∂/∂x₂ = t.
                    let t = k as f64 / (TRAIL_STEPS - 1) as f64;
                    g[2] += (1.0 - t) * gx;
                    g[3] += (1.0 - t) * gy;
                    g[5] += t * gx;
                    g[6] += t * gy;
                    g[4] += e / TRAIL_STEPS as f64;
                }
                FitModel::Psf(_) => unreachable!("handled above"),
            }
        }
        m
    }
}

/// [`fit::fit`] of `model` ([`FitModel::Gaussian`] with any number of stars, [`FitModel::Trail`],
/// or a [`FitModel::Psf`] of a Gaussian PSF) to the stamp's pixels from `p0`, computed
/// separably (module doc);
/// `None` if the normal matrix is singular.
///
/// # Panics
/// For a [`FitModel::Psf`] that is not a Gaussian ([`FitModel::is_separable`]).
pub fn fit(
    model: &FitModel,
    st: &Stamp,
    p0: &[f64],
    gain: Option<f64>,
    bounds: (f64, f64, f64, f64),
) -> Option<FitResult> {
    fit_below(model, st, p0, gain, bounds, f64::INFINITY)
}

/// [`fit`] with each star's flux (a trail's whole flux) held below `max_flux`: a trial step
/// above it is refused as one outside `bounds` is.
///
/// # Panics
/// For a [`FitModel::Psf`] that is not a Gaussian ([`FitModel::is_separable`]).
pub fn fit_below(
    model: &FitModel,
    st: &Stamp,
    p0: &[f64],
    gain: Option<f64>,
    bounds: (f64, f64, f64, f64),
    max_flux: f64,
) -> Option<FitResult> {
    assert!(
        model.is_separable(),
        "the separable fit is for sums of Gaussians"
    );
    let n = p0.len();
    let npix = st.value.iter().filter(|v| !v.is_nan()).count();
    if npix <= n {
        return None;
    }
    let mut obj = TableObjective {
        model,
        st,
        gain,
        tables: Tables::new(model, p0),
        weights: vec![0.0; st.value.len()],
        g: vec![0.0; n],
    };
    levenberg_marquardt(
        &mut obj,
        p0,
        npix,
        gain,
        |t| model.valid(t, bounds) && fluxes_below(model, t, max_flux),
        |step, t| model.step_is_small(step, t),
    )
}

/// The separable fit's [`Objective`]: the model from the components' tables, filled for the
/// parameters asked for (an accepted trial's tables serve the next step).
struct TableObjective<'a, 'm> {
    model: &'a FitModel<'m>,
    st: &'a Stamp,
    gain: Option<f64>,
    tables: Tables,
    weights: Vec<f64>,
    /// The gradient at a pixel (scratch).
    g: Vec<f64>,
}

impl Objective for TableObjective<'_, '_> {
    fn reweight(&mut self, p: &[f64]) {
        let (st, gain) = (self.st, self.gain);
        self.tables.fill(self.model, st, p);
        for j in 0..st.h {
            for i in 0..st.w {
                let k = j * st.w + i;
                let star = self.tables.star(i, j);
                let var = st.noise[k].powi(2) + gain.map_or(0.0, |gn| star.max(0.0) / gn);
                self.weights[k] = 1.0 / var.max(1e-12);
            }
        }
    }

    fn chi2(&mut self, p: &[f64]) -> f64 {
        let st = self.st;
        self.tables.fill(self.model, st, p);
        let mut c = 0.0;
        for j in 0..st.h {
            for i in 0..st.w {
                let k = j * st.w + i;
                let v = st.value[k];
                if !v.is_nan() {
                    c += self.weights[k] * (v - p[0] - self.tables.star(i, j)).powi(2);
                }
            }
        }
        c
    }

    fn normal(&mut self, p: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (st, model, n) = (self.st, self.model, p.len());
        self.tables.fill(model, st, p);
        let (t, g) = (&self.tables, &mut self.g);
        let mut eq = NormalEquations::new(n);
        for j in 0..st.h {
            for i in 0..st.w {
                let k = j * st.w + i;
                let v = st.value[k];
                if v.is_nan() {
                    continue;
                }
                let r = v - t.eval(model, p, i, j, g);
                eq.add(self.weights[k], r, g);
            }
        }
        eq.finish()
    }
}

/// Whether every star's flux of `p` (`model`'s layout) is below `max_flux`.
fn fluxes_below(model: &FitModel, p: &[f64], max_flux: f64) -> bool {
    match model {
        FitModel::Trail => p[4] < max_flux,
        _ => p[model.star0()..].chunks(3).all(|s| s[2] < max_flux),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::centroid::fit::{self, gaussian_1d, GaussianPsf};
    use crate::model::rng::{draw, normals, uniform_open01, Counter, Purpose};

    /// A noisy stamp of `stars` Gaussians (cx, cy, flux) of width σ over background 50 (noise 3
    /// ADU, gain 2), with one pixel left out.
    fn noisy_stamp(k: u32, sigma: f64, stars: &[(f64, f64, f64)], n: usize) -> Stamp {
        let (b, noise, g) = (50.0, 3.0, 2.0);
        let mut st = Stamp {
            x0: 10,
            y0: 20,
            w: n,
            h: n,
            ..Default::default()
        };
        for j in 0..n {
            for i in 0..n {
                let (x, y) = ((st.x0 + i as i64) as f64, (st.y0 + j as i64) as f64);
                let m: f64 = stars
                    .iter()
                    .map(|&(cx, cy, f)| {
                        f * gaussian_1d(x - cx, sigma)[0] * gaussian_1d(y - cy, sigma)[0]
                    })
                    .sum();
                let r = draw(
                    5,
                    Counter::new(Purpose::Scene, k).with_draw(10 + (j * n + i) as u32),
                );
                let z = normals(r[0], r[1]).0;
                st.value.push(b + m + z * (noise * noise + m / g).sqrt());
                st.noise.push(noise);
            }
        }
        st.value[n + 2] = f64::NAN;
        st
    }

    fn bounds(st: &Stamp) -> (f64, f64, f64, f64) {
        (
            st.x0 as f64 - 2.0,
            (st.x0 + st.w as i64) as f64 + 1.0,
            st.y0 as f64 - 2.0,
            (st.y0 + st.h as i64) as f64 + 1.0,
        )
    }

    /// Whether the two fits agree: positions within 1e-6 px, fluxes and σ within 1e-6 of
    /// themselves, covariances within 1e-6 of √(Cᵢᵢ·Cⱼⱼ), χ² within 1e-8 of itself; the largest
    /// parameter difference, or what differs. The general fit stops at steps of 1e-7 px; the
    /// two compute the same terms in different orders (rounding ~1e-13), so they take the same
    /// steps and 10× the stopping rule holds.
    fn compare(fast: &FitResult, slow: &FitResult) -> Result<f64, String> {
        let n = slow.params.len();
        let mut worst = 0.0f64;
        for i in 0..n {
            let scale = slow.params[i].abs().max(1.0);
            let d = (fast.params[i] - slow.params[i]).abs() / scale;
            worst = worst.max(d);
            if d >= 1e-6 {
                return Err(format!("p[{i}]: {:?} vs {:?}", fast.params, slow.params));
            }
        }
        let c = &slow.covariance;
        for i in 0..n * n {
            let (r, q) = (i / n, i % n);
            let scale = (c[r * n + r] * c[q * n + q]).sqrt();
            if (fast.covariance[i] - c[i]).abs() > 1e-6 * scale {
                return Err(format!("cov {i}: {} vs {}", fast.covariance[i], c[i]));
            }
        }
        if (fast.chi2 - slow.chi2).abs() > 1e-8 * slow.chi2.max(1.0) {
            return Err(format!("χ² {} vs {}", fast.chi2, slow.chi2));
        }
        if (fast.dof, fast.converged) != (slow.dof, slow.converged) {
            return Err("dof or convergence differ".into());
        }
        Ok(worst)
    }

    fn assert_same(fast: &FitResult, slow: &FitResult, what: &str) -> f64 {
        compare(fast, slow).unwrap_or_else(|e| panic!("{what}: {e}"))
    }

    #[test]
    fn the_separable_pair_joint_trail_and_gaussian_psf_fits_find_the_general_fits_solution() {
        let mut worst = 0.0f64;
        for k in 0..24 {
            let r = draw(5, Counter::new(Purpose::Scene, k).with_draw(1));
            let u = |i: usize| uniform_open01(r[i]);
            let sigma = 0.7 + 1.0 * u(0);
            let f1 = 10f64.powf(3.0 + 1.5 * u(1));
            let (cx, cy) = (17.0 + u(2) - 0.5, 27.0 + u(3) - 0.5);
            let (dx, dy) = (2.0 * sigma, 1.2 * sigma * (u(1) - 0.5));
            let pair = [
                (cx - dx / 2.0, cy - dy / 2.0, f1),
                (cx + dx / 2.0, cy + dy / 2.0, f1 / 3.0),
            ];
            let st = noisy_stamp(k, sigma, &pair, 15);
            let b = bounds(&st);
            for gain in [Some(2.0), None] {
                // A pair (8 parameters), started off the truth.
                let p0 = [
                    51.0,
                    sigma * 1.1,
                    pair[0].0 + 0.3,
                    pair[0].1 - 0.2,
                    f1 * 0.9,
                    pair[1].0 - 0.2,
                    pair[1].1 + 0.1,
                    f1 / 3.0 * 1.2,
                ];
                let fast = fit(&FitModel::Gaussian, &st, &p0, gain, b).unwrap();
                let slow = fit::fit(&FitModel::Gaussian, &st.data(), &p0, gain, b).unwrap();
                worst = worst.max(assert_same(&fast, &slow, &format!("pair {k}")));
                // Three stars (a joint fit of 11 parameters): the pair and a third.
                let third = (cx + 3.0, cy - 3.5, 0.3 * f1);
                let st3 = noisy_stamp(k + 100, sigma, &[pair[0], pair[1], third], 15);
                let mut p3 = p0.to_vec();
                p3.extend([third.0 - 0.2, third.1 + 0.3, 1.2 * third.2]);
                let fast = fit(&FitModel::Gaussian, &st3, &p3, gain, b).unwrap();
                let slow = fit::fit(&FitModel::Gaussian, &st3.data(), &p3, gain, b).unwrap();
                worst = worst.max(assert_same(&fast, &slow, &format!("three {k}")));
                // The trail started on the pair's segment.
                let t0 = [
                    50.0,
                    sigma,
                    pair[0].0,
                    pair[0].1,
                    1.3 * f1,
                    pair[1].0,
                    pair[1].1,
                ];
                let fast = fit(&FitModel::Trail, &st, &t0, gain, b).unwrap();
                let slow = fit::fit(&FitModel::Trail, &st.data(), &t0, gain, b).unwrap();
                worst = worst.max(assert_same(&fast, &slow, &format!("trail {k}")));
                // A Gaussian PSF of given σ (10 % off the truth, as a user's guess would be):
                // the pair (7 parameters) and the brighter star alone (4).
                let psf = GaussianPsf {
                    sigma_px: 1.1 * sigma,
                };
                let model = FitModel::Psf(&psf);
                let q0: Vec<f64> = [&p0[..1], &p0[2..]].concat();
                let fast = fit(&model, &st, &q0, gain, b).unwrap();
                let slow = fit::fit(&model, &st.data(), &q0, gain, b).unwrap();
                worst = worst.max(assert_same(&fast, &slow, &format!("psf pair {k}")));
                let fast = fit(&model, &st, &q0[..4], gain, b).unwrap();
                let slow = fit::fit(&model, &st.data(), &q0[..4], gain, b).unwrap();
                worst = worst.max(assert_same(&fast, &slow, &format!("psf one {k}")));
            }
        }
        eprintln!("largest difference {worst:e} (px, or relative)");
        // Self-test: the stamp one column off (a wrong origin) moves the solution by 1 px, which
        // the comparison must see.
        let st = noisy_stamp(0, 1.0, &[(15.0, 25.0, 3000.0), (17.5, 25.5, 1000.0)], 13);
        let p0 = [50.0, 1.0, 15.2, 25.1, 2800.0, 17.3, 25.4, 1100.0];
        let slow = fit::fit(
            &FitModel::Gaussian,
            &st.data(),
            &p0,
            Some(2.0),
            (0.0, 99.0, 0.0, 99.0),
        )
        .unwrap();
        let mut shifted = st.clone();
        shifted.x0 += 1;
        let fast = fit(
            &FitModel::Gaussian,
            &shifted,
            &p0,
            Some(2.0),
            (0.0, 99.0, 0.0, 99.0),
        )
        .unwrap();
        assert!((fast.params[2] - slow.params[2] - 1.0).abs() < 1e-3);
        assert!(compare(&fast, &slow).is_err());
    }

    #[test]
    fn a_flux_cap_holds_a_star_fitting_light_on_masked_pixels() {
        // A star of 600 at the stamp's centre and a neighbour of 20,000 at its corner pixel
        // (12, 12) whose core, the 4×4 block 9..13 × 9..13 (the stamp's edge cuts it), is
        // masked, as another component's pixels are: only its wings are seen.
        let (x0, y0) = (10.0, 20.0);
        let mut st = noisy_stamp(
            7,
            1.0,
            &[
                (x0 + 6.0, y0 + 6.0, 600.0),
                (x0 + 11.0, y0 + 11.0, 20_000.0),
            ],
            13,
        );
        for j in 9..13 {
            for i in 9..13 {
                st.value[j * 13 + i] = f64::NAN;
            }
        }
        // A pair started with its second star on the masked block.
        let p0 = [
            50.0,
            1.0,
            x0 + 6.0,
            y0 + 6.0,
            500.0,
            x0 + 10.5,
            y0 + 10.5,
            100.0,
        ];
        let b = bounds(&st);
        let cap = 1200.0;
        let free = fit(&FitModel::Gaussian, &st, &p0, Some(2.0), b).unwrap();
        let held = fit_below(&FitModel::Gaussian, &st, &p0, Some(2.0), b, cap).unwrap();
        // Unbounded, the second star takes the neighbour's light (the test's premise: the cap
        // is what binds), held it stays below the cap, and the first star is fitted either way.
        assert!(free.params[7] > 2.0 * cap, "{:?}", free.params);
        assert!(held.params[7] < cap, "{:?}", held.params);
        for r in [&free, &held] {
            assert!((r.params[2] - (x0 + 6.0)).abs() < 0.2, "{:?}", r.params);
            assert!((r.params[4] - 600.0).abs() < 150.0, "{:?}", r.params);
        }
    }
}
