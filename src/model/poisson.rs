//! Poisson samplers shared by the detector's and the sensor's CPU twins (f64), each mirrored in
//! `shaders/detector.wgsl`: sequential inversion for small means, and Hörmann's PTRS
//! (transformed rejection with squeeze; W. Hörmann, "The transformed rejection method for
//! generating Poisson random variables", Insurance: Mathematics and Economics 12, 39–45, 1993)
//! for means of [`PTRS_MIN_MEAN_E`] and above.

use crate::model::rng::uniform_open01;

/// Mean below which the Poisson count is drawn by inversion (one uniform, ~λ steps); PTRS is
/// valid from 10 up and takes over at 30, where inversion's ~λ steps would cost more than
/// PTRS's extra draw (BENCHMARKS.md).
pub const PTRS_MIN_MEAN_E: f64 = 30.0;
/// PTRS attempts before giving up (never reached in practice: P < 1e-30).
pub const PTRS_MAX_ATTEMPTS: u32 = 32;

/// Poisson(λ) by inversion (sequential search from 0), for λ < 30.
pub fn poisson_inversion(lambda: f64, u: f64) -> f64 {
    let (mut k, mut p) = (0.0, (-lambda).exp());
    let mut cdf = p;
    while u > cdf && k < 200.0 {
        k += 1.0;
        p *= lambda / k;
        cdf += p;
    }
    k
}

/// Poisson(λ) by PTRS for λ ≥ 10; `uv` yields one (U, V) word pair per attempt.
pub fn poisson_ptrs(lambda: f64, mut uv: impl FnMut(u32) -> (u32, u32)) -> f64 {
    let b = 0.931 + 2.53 * lambda.sqrt();
    let a = -0.059 + 0.02483 * b;
    let inv_alpha = 1.1239 + 1.1328 / (b - 3.4);
    let v_r = 0.9277 - 3.6224 / (b - 2.0);
    for attempt in 0..PTRS_MAX_ATTEMPTS {
        let (wu, wv) = uv(attempt);
        let u = uniform_open01(wu) - 0.5;
        let v = uniform_open01(wv);
        let us = 0.5 - u.abs();
        let k = ((2.0 * a / us + b) * u + lambda + 0.43).floor();
        if us >= 0.07 && v <= v_r {
            return k;
        }
        if k < 0.0 || (us < 0.013 && v > us) {
            continue;
        }
        let log_pmf = -lambda + k * lambda.ln() - libm::lgamma(k + 1.0);
        if v.ln() + inv_alpha.ln() - (a / (us * us) + b).ln() <= log_pmf {
            return k;
        }
    }
    (lambda + 0.5).floor()
}
