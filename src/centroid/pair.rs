//! Blends that no saddle separates: two stars closer than the detection's deblending can see
//! (two equal Gaussians of width σ have a dip between them only beyond 2σ, and a dip shallower
//! than the deblending contrast is no split) come out of detection as one source. Its single
//! fit then leaves a χ² well above its degrees of freedom; for such a source a pair of stars of
//! the same PSF is fitted, and kept when it is better by a likelihood-ratio test and each of its
//! stars is significant on its own.
//!
//! The test: for nested least-squares models with Gaussian errors, Δχ² between the single star
//! and the pair is asymptotically χ² with as many degrees of freedom as the pair adds (3: the
//! second star's x, y and flux; Wilks 1938, Ann. Math. Statist. 9, 60). A threshold of 25 keeps
//! a single star with probability 1 − 1.6·10⁻⁵ where its model is right. Where the model is not
//! (a bright star of a non-Gaussian PSF fitted by a Gaussian), Δχ² grows with the SNR for a
//! single star too, so the pair must also explain the stamp (its own χ² excess small, or a
//! small share of the single star's: [`PAIR_MAX_EXCESS_SHARE`]), be separated by at least one
//! PSF σ (a concentric core-and-halo pair is a PSF's shape, not two stars), and its fainter
//! star must hold at least [`PAIR_MIN_FLUX_SNR`] of its own σ.

use crate::centroid::fit::{self, FitModel, FitResult, Stamp};
use crate::centroid::separable;

/// The single fit's χ² excess over its degrees of freedom, in units of its standard deviation
/// √(2·dof), above which a pair is tried. Below it the single star explains the stamp to
/// within the noise; the pair fits cost ~10× a single one, and only sources that trigger pay.
pub const PAIR_TRIGGER_SIGMA: f64 = 4.0;

/// Δχ² by which the pair must beat the single star (3 more parameters; see the module doc).
pub const PAIR_DELTA_CHI2: f64 = 25.0;

/// Each star of a kept pair has a flux of at least this many of its own σ.
pub const PAIR_MIN_FLUX_SNR: f64 = 5.0;

/// A kept pair's stars are at least this many PSF σ apart.
pub const PAIR_MIN_SEPARATION_SIGMA: f64 = 1.0;

/// A kept pair explains the stamp: its own χ² excess is below the trigger, or below this share
/// of the single star's. Two stars of the PSF leave the noise's χ²; an extended or misshapen
/// source (a reticle's cross, a bright star of a PSF the model lacks) leaves most of its excess
/// to any pair, however much the pair lowers it.
pub const PAIR_MAX_EXCESS_SHARE: f64 = 0.2;

/// Δχ² by which the pair must beat a trail (one star smeared along a segment, the motion a
/// pair mimics: [`FitModel::Trail`]), which has one parameter fewer. 9 is 3σ for one degree
/// of freedom.
pub const PAIR_OVER_TRAIL_CHI2: f64 = 9.0;

/// A pair's star is held below this multiple of the single fit's flux, and its rival trail
/// below this multiple of the larger of that flux and the pair's total (the trail starts at
/// the pair's total, and a start above its own cap could take no step). Sums of Gaussians only
/// (the separable fits, a Gaussian PSF's too); a sampled PSF's pair is fitted by the general
/// fit without it. The pair splits the light the single star fitted on the same pixels, so each star's flux is
/// below the single's within its noise; one far above it has put its light on pixels the stamp
/// leaves out (a neighbour's, masked), where nothing bounds it: on the throughput frame three
/// such starts crawled 200 iterations (flux 700 → 13,000, χ² falling 3e-5 an iteration), 40 %
/// of the frame's pair-fit time. An assumption with a factor of two's margin over the physics.
pub const PAIR_MAX_FLUX_SHARE: f64 = 2.0;

/// χ² − dof in units of √(2·dof).
fn excess_sigma(r: &FitResult) -> f64 {
    let dof = r.dof.max(1) as f64;
    (r.chi2 - dof) / (2.0 * dof).sqrt()
}

/// Whether the single fit `single` (of `dof` degrees of freedom) leaves enough χ² to try a pair.
pub fn worth_a_pair(single: &FitResult) -> bool {
    excess_sigma(single) > PAIR_TRIGGER_SIGMA
}

/// The stamp's second moments of the positive signal above `b` about (cx, cy), within `r` px:
/// (the major axis' unit vector, its variance − the minor axis' variance).
fn elongation(st: &Stamp, b: f64, cx: f64, cy: f64, r: f64) -> ([f64; 2], f64) {
    let (mut s, mut xx, mut yy, mut xy) = (0.0, 0.0, 0.0, 0.0);
    for j in 0..st.h {
        for i in 0..st.w {
            let v = st.value[j * st.w + i];
            let (dx, dy) = (
                (st.x0 + i as i64) as f64 - cx,
                (st.y0 + j as i64) as f64 - cy,
            );
            if v.is_nan() || dx.hypot(dy) > r {
                continue;
            }
            let w = (v - b).max(0.0);
            s += w;
            xx += w * dx * dx;
            yy += w * dy * dy;
            xy += w * dx * dy;
        }
    }
    if s <= 0.0 {
        return ([1.0, 0.0], 0.0);
    }
    let (xx, yy, xy) = (xx / s, yy / s, xy / s);
    // Eigen-decomposition of the 2×2 moment matrix.
    let half_diff = 0.5 * (xx - yy);
    let root = half_diff.hypot(xy);
    let angle = 0.5 * xy.atan2(half_diff);
    ([angle.cos(), angle.sin()], 2.0 * root)
}

/// A pair fitted to `st` where the single fit `single` (parameters in `model`'s layout) left
/// too much χ² ([`worth_a_pair`]), if it passes the tests of the module doc: its parameters
/// (`model`'s layout with two stars). `sigma_px` is the PSF's (fitted or given) σ.
pub fn fit_pair(
    model: &FitModel,
    st: &Stamp,
    single: &FitResult,
    sigma_px: f64,
    gain: Option<f64>,
    bounds: (f64, f64, f64, f64),
) -> Option<FitResult> {
    let s0 = model.star0();
    let (b, cx, cy, flux) = (
        single.params[0],
        single.params[s0],
        single.params[s0 + 1],
        single.params[s0 + 2],
    );
    if flux.is_nan() || flux <= 0.0 {
        return None;
    }
    let (u, excess) = elongation(st, b, cx, cy, 3.0 * sigma_px + 1.0);
    // A sum of Gaussians (a Gaussian PSF's too) is fitted separably (the same solution at a
    // fraction of the cost); any other given PSF by the general fit.
    let data = st.data();
    let fit_model = |model: &FitModel, p0: &[f64], max_flux: f64| {
        if model.is_separable() {
            separable::fit_below(model, st, p0, gain, bounds, max_flux)
        } else {
            fit::fit(model, &data, p0, gain, bounds)
        }
    };
    // Starts along the major axis: an equal pair (variance excess d²/4), and a 4:1 pair with
    // its faint star on either side (excess 0.16 d²).
    let equal_half = excess.max((0.5 * sigma_px).powi(2)).sqrt();
    let d_unequal = (excess / 0.16).max(sigma_px.powi(2)).sqrt();
    let starts: [(f64, f64, f64); 3] = [
        (0.5, equal_half, -equal_half),
        (0.8, 0.2 * d_unequal, -0.8 * d_unequal),
        (0.8, -0.2 * d_unequal, 0.8 * d_unequal),
    ];
    let mut best: Option<FitResult> = None;
    for (share, a1, a2) in starts {
        let mut p0 = vec![b];
        if let FitModel::Gaussian = model {
            // The pair's stars are narrower than the single star that fitted both.
            p0.push(
                (single.params[1].powi(2) - 0.5 * excess)
                    .max((0.6 * sigma_px).powi(2))
                    .sqrt(),
            );
        }
        p0.extend([cx + a1 * u[0], cy + a1 * u[1], share * flux]);
        p0.extend([cx + a2 * u[0], cy + a2 * u[1], (1.0 - share) * flux]);
        if let Some(r) = fit_model(model, &p0, PAIR_MAX_FLUX_SHARE * flux) {
            if r.chi2.is_finite() && best.as_ref().is_none_or(|b| r.chi2 < b.chi2) {
                best = Some(r);
            }
        }
    }
    let pair = best?;
    let n = pair.params.len();
    let p = &pair.params;
    let sigma = match model {
        FitModel::Gaussian | FitModel::Trail => p[1],
        FitModel::Psf(m) => m.sigma_px(),
    };
    let (j1, j2) = (s0, s0 + 3);
    let separation = (p[j1] - p[j2]).hypot(p[j1 + 1] - p[j2 + 1]);
    let significant = |j: usize| {
        let var = pair.covariance[(j + 2) * n + j + 2];
        var > 0.0 && p[j + 2] >= PAIR_MIN_FLUX_SNR * var.sqrt()
    };
    let inside = |j: usize| {
        let (x, y) = (p[j], p[j + 1]);
        x >= st.x0 as f64 - 0.5
            && x <= (st.x0 + st.w as i64) as f64 - 0.5
            && y >= st.y0 as f64 - 0.5
            && y <= (st.y0 + st.h as i64) as f64 - 0.5
    };
    let explained =
        excess_sigma(&pair) <= PAIR_TRIGGER_SIGMA.max(PAIR_MAX_EXCESS_SHARE * excess_sigma(single));
    let keep = single.chi2 - pair.chi2 > PAIR_DELTA_CHI2
        && explained
        && sigma > 0.0
        && separation >= PAIR_MIN_SEPARATION_SIGMA * sigma
        && significant(j1)
        && significant(j2)
        && inside(j1)
        && inside(j2);
    if !keep {
        return None;
    }
    // The rival: one star smeared along a line (motion), which a pair mimics. Started on the
    // segment whose second moment the pair's has (a pair d apart ↔ a trail √3·d long).
    let (mx, my) = (0.5 * (p[j1] + p[j2]), 0.5 * (p[j1 + 1] + p[j2 + 1]));
    let (hx, hy) = (
        0.5 * 3f64.sqrt() * (p[j1] - p[j2]),
        0.5 * 3f64.sqrt() * (p[j1 + 1] - p[j2 + 1]),
    );
    let t0 = [
        p[0],
        sigma,
        mx + hx,
        my + hy,
        p[j1 + 2] + p[j2 + 2],
        mx - hx,
        my - hy,
    ];
    let trail = fit_model(&FitModel::Trail, &t0, PAIR_MAX_FLUX_SHARE * flux.max(t0[4]));
    let beats_trail = trail
        .as_ref()
        .is_none_or(|t| !t.chi2.is_finite() || pair.chi2 + PAIR_OVER_TRAIL_CHI2 < t.chi2);
    beats_trail.then_some(pair)
}
