//! erfc(z) for z ≥ 0 from the caller's e^(−z²), for the fits' edge tables.
//!
//! The edge tables ([`crate::centroid::fit`]) need erfc and the Gaussian's density at every
//! pixel edge, and already hold the density (by a recurrence, four exp a table). libm's erfc
//! computes its own e^(−z²) (two exp beyond 0.84) and was a third of the stamp fit's time. Here
//! erfc(z) = e^(−z²) · erfcx(z), with the scaled function erfcx, which is smooth and bounded
//! (1 at 0, ~1/(z√π) beyond), read from a table:
//!
//! - z < [`Z_TABLE`]: quintic Hermite interpolation between nodes h = 1/64 apart, from
//!   erfcx and its first two derivatives at both nodes. The derivatives are exact in erfcx
//!   itself: erfcx′ = 2z·erfcx − 2/√π and erfcx″ = 2·erfcx + 2z·erfcx′ (from d erfc/dz =
//!   −(2/√π)e^(−z²), DLMF 7.2.1 and 7.10.1). The interpolation error is ≤ max|erfcx⁽⁶⁾|/6!
//!   · (h/2)⁶; erfcx's Taylor series Σ(−z)ⁿ/Γ(n/2 + 1) puts erfcx⁽⁶⁾(0) at 6!/3! = 120 and it
//!   falls beyond, so ≤ 4e-14 relative (erfcx ≥ 0.070 on the table, its value at z = 8). The nodes are
//!   libm::erfc(z)·e^(z²), exact at z = i/64 up to their two roundings.
//! - beyond: the asymptotic series erfcx(z) = (1/(z√π)) Σ (−1)ⁿ (2n − 1)!!/(2z²)ⁿ (DLMF
//!   7.12.1), 20 terms: the first omitted is 39!!/(2·8²)²⁰ ≈ 2e-19 of the sum at z = 8.
//!
//! Tested against libm::erfc to 1e-13 relative over [0, 26] (`tests` below).

use std::f64::consts::PI;
use std::sync::OnceLock;

/// Where the table ends and the asymptotic series takes over.
pub const Z_TABLE: f64 = 8.0;

/// Nodes a unit of z.
const NODES_PER_UNIT: usize = 64;

/// Terms of the asymptotic series.
const SERIES_TERMS: usize = 20;

/// 2/√π.
const TWO_OVER_SQRT_PI: f64 = std::f64::consts::FRAC_2_SQRT_PI;

/// Per node: erfcx, h·erfcx′, h²·erfcx″.
fn nodes() -> impl Iterator<Item = [f64; 3]> {
    let h = 1.0 / NODES_PER_UNIT as f64;
    (0..=(Z_TABLE as usize) * NODES_PER_UNIT).map(move |i| {
        let z = i as f64 * h;
        let f = libm::erfc(z) * (z * z).exp();
        let d = 2.0 * z * f - TWO_OVER_SQRT_PI;
        let s = 2.0 * f + 2.0 * z * d;
        [f, h * d, h * h * s]
    })
}

/// Per interval [zᵢ, zᵢ₊₁], the quintic Hermite interpolant's coefficients in t = (z − zᵢ)/h,
/// constant term first: c₀ = f₀, c₁ = d₀, c₂ = s₀/2 and, with Δ = f₁ − f₀ − d₀ − s₀/2,
/// D = d₁ − d₀ − s₀, S = s₁ − s₀ (d, s the derivatives scaled by h, h²), the solution of
/// p(1) = f₁, p′(1) = d₁, p″(1) = s₁: c₃ = 10Δ − 4D + S/2, c₄ = −15Δ + 7D − S,
/// c₅ = 6Δ − 3D + S/2. Evaluated by Horner's rule (five multiply-adds).
fn table() -> &'static [[f64; 6]] {
    static TABLE: OnceLock<Vec<[f64; 6]>> = OnceLock::new();
    TABLE.get_or_init(|| {
        let n: Vec<[f64; 3]> = nodes().collect();
        n.windows(2)
            .map(|w| {
                let ([f0, d0, s0], [f1, d1, s1]) = (w[0], w[1]);
                let delta = f1 - f0 - d0 - 0.5 * s0;
                let dd = d1 - d0 - s0;
                let ss = s1 - s0;
                [
                    f0,
                    d0,
                    0.5 * s0,
                    10.0 * delta - 4.0 * dd + 0.5 * ss,
                    -15.0 * delta + 7.0 * dd - ss,
                    6.0 * delta - 3.0 * dd + 0.5 * ss,
                ]
            })
            .collect()
    })
}

/// erfcx(z) = e^(z²)·erfc(z) for z ≥ 0 (module doc); NaN for NaN.
pub fn erfcx(z: f64) -> f64 {
    if z.is_nan() {
        return z;
    }
    debug_assert!(z >= 0.0, "erfcx is tabulated for z ≥ 0");
    if z >= Z_TABLE {
        // The asymptotic series, summed from its smallest term.
        let x = 0.5 / (z * z);
        let mut terms = [0.0; SERIES_TERMS];
        let mut t = 1.0;
        for (n, term) in terms.iter_mut().enumerate() {
            *term = t;
            t *= -((2 * n + 1) as f64) * x;
        }
        return terms.iter().rev().sum::<f64>() / (z * PI.sqrt());
    }
    let u = z * NODES_PER_UNIT as f64;
    let i = u as usize;
    let t = u - i as f64;
    let c = &table()[i];
    ((((c[5] * t + c[4]) * t + c[3]) * t + c[2]) * t + c[1]) * t + c[0]
}

/// erfc(z) for z ≥ 0 given `exp_mz2` = e^(−z²), which the caller has (module doc).
pub fn erfc_given_gauss(z: f64, exp_mz2: f64) -> f64 {
    if exp_mz2 == 0.0 {
        return 0.0;
    }
    exp_mz2 * erfcx(z)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The largest relative error of `f` against libm::erfc on a dense grid over [0, 26]
    /// (erfc(26) = 5.7e-296, still normal), off the nodes.
    fn worst(f: impl Fn(f64) -> f64) -> f64 {
        (0..200_000)
            .map(|k| {
                let z = 26.0 * (k as f64 + 0.37) / 200_000.0;
                let want = libm::erfc(z);
                ((f(z) - want) / want).abs()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn erfc_from_the_table_and_the_series_is_libms_within_1e_13() {
        let err = worst(|z| erfc_given_gauss(z, (-z * z).exp()));
        eprintln!("largest relative error {err:e}");
        // e^(−z²) itself rounds with relative error ~z²·ε (6.8e-14 at z = 26, where z² is
        // inexact); the table and the series add ≤ 4e-14.
        assert!(err < 1e-13, "{err:e}");
        assert_eq!(erfc_given_gauss(40.0, 0.0), 0.0);
        assert!(erfcx(f64::NAN).is_nan());
        assert!((erfcx(0.0) - 1.0).abs() < 1e-16);
        // Self-tests, each of which must fail: a cubic (no second derivatives) instead of
        // the quintic, and the series cut to 5 terms.
        let cubic = |z: f64| {
            let u = z * NODES_PER_UNIT as f64;
            let i = u as usize;
            let t = u - i as f64;
            let n: Vec<[f64; 3]> = nodes().skip(i).take(2).collect();
            let ([f0, d0, _], [f1, d1, _]) = (n[0], n[1]);
            let (t2, t3) = (t * t, t * t * t);
            let v = f0 * (1.0 - 3.0 * t2 + 2.0 * t3)
                + d0 * (t - 2.0 * t2 + t3)
                + f1 * (3.0 * t2 - 2.0 * t3)
                + d1 * (t3 - t2);
            v * (-z * z).exp()
        };
        let cubic_err = (0..1000)
            .map(|k| {
                let z = 7.9 * (k as f64 + 0.37) / 1000.0;
                ((cubic(z) - libm::erfc(z)) / libm::erfc(z)).abs()
            })
            .fold(0.0, f64::max);
        assert!(cubic_err > 1e-11, "{cubic_err:e}");
        let short = |z: f64| {
            let x = 0.5 / (z * z);
            let s: f64 = (0..5)
                .scan(1.0, |t, n| {
                    let v = *t;
                    *t *= -((2 * n + 1) as f64) * x;
                    Some(v)
                })
                .sum();
            s / (z * PI.sqrt()) * (-z * z).exp()
        };
        assert!(((short(8.5) - libm::erfc(8.5)) / libm::erfc(8.5)).abs() > 1e-10);
    }
}
