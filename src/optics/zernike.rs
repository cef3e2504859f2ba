//! Zernike polynomials in Noll's ordering and normalisation (R. J. Noll, "Zernike polynomials
//! and atmospheric turbulence", JOSA 66(3) 207, 1976): over the unit disk every term except
//! piston has unit RMS, so a wavefront's RMS is the root sum of squares of its coefficients
//! from j = 2 on.
//!
//! Pupil coordinates: ρ ∈ [0, 1] is the radius over the aperture's radius, θ the angle from +u
//! (the detector's +x) towards +v (+y). For m ≠ 0 an even j carries cos(mθ), an odd j sin(mθ).

/// Largest Noll index accepted (radial order 10).
pub const MAX_NOLL: usize = 66;

/// Radial order n and signed azimuthal order m of Noll index `j` (1-based): m > 0 for a cos
/// term, m < 0 for a sin term, 0 for a rotationally symmetric one.
pub fn noll_to_nm(j: usize) -> (u32, i32) {
    assert!(
        (1..=MAX_NOLL).contains(&j),
        "Noll index {j} outside 1..={MAX_NOLL}"
    );
    let mut n = 0usize;
    while (n + 1) * (n + 2) / 2 < j {
        n += 1;
    }
    let k = j - n * (n + 1) / 2 - 1; // position within order n, 0..=n
    let m_abs = if n.is_multiple_of(2) {
        2 * k.div_ceil(2)
    } else {
        2 * (k / 2) + 1
    };
    let m = if m_abs == 0 {
        0
    } else if j.is_multiple_of(2) {
        m_abs as i32
    } else {
        -(m_abs as i32)
    };
    (n as u32, m)
}

/// Coefficients c_k of the radial polynomial R_n^|m|(ρ) = Σ_k c_k·ρ^(n−2k), k = 0…(n−|m|)/2.
pub fn radial_coefficients(n: u32, m: i32) -> Vec<f64> {
    let (n, m) = (n as i64, m.unsigned_abs() as i64);
    let fact = |x: i64| (1..=x).map(|v| v as f64).product::<f64>();
    (0..=(n - m) / 2)
        .map(|k| {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            sign * fact(n - k) / (fact(k) * fact((n + m) / 2 - k) * fact((n - m) / 2 - k))
        })
        .collect()
}

/// Noll's normalisation: √(n+1) for m = 0, √(2(n+1)) otherwise.
pub fn normalisation(n: u32, m: i32) -> f64 {
    let n1 = f64::from(n + 1);
    if m == 0 {
        n1.sqrt()
    } else {
        (2.0 * n1).sqrt()
    }
}

/// One Zernike term ready to evaluate: orders, normalisation and radial coefficients.
#[derive(Clone, Debug, PartialEq)]
pub struct Term {
    /// Noll index.
    pub j: usize,
    /// Radial order.
    pub n: u32,
    /// Signed azimuthal order (negative: sin).
    pub m: i32,
    /// Noll normalisation times the radial coefficients, highest power first.
    pub radial: Vec<f64>,
}

impl Term {
    /// Term of Noll index `j`.
    pub fn new(j: usize) -> Self {
        let (n, m) = noll_to_nm(j);
        let norm = normalisation(n, m);
        Self {
            j,
            n,
            m,
            radial: radial_coefficients(n, m)
                .into_iter()
                .map(|c| c * norm)
                .collect(),
        }
    }

    /// Z_j(ρ, θ) (unit RMS over the unit disk).
    pub fn eval(&self, rho: f64, theta: f64) -> f64 {
        let r = self.radial_at(rho);
        match self.m.cmp(&0) {
            std::cmp::Ordering::Equal => r,
            std::cmp::Ordering::Greater => r * (f64::from(self.m) * theta).cos(),
            std::cmp::Ordering::Less => r * (f64::from(-self.m) * theta).sin(),
        }
    }

    /// The normalised radial part at ρ.
    pub fn radial_at(&self, rho: f64) -> f64 {
        // Σ c_k ρ^(n−2k): Horner in ρ², times ρ^|m|.
        let rho2 = rho * rho;
        let mut acc = 0.0;
        for &c in &self.radial {
            acc = acc * rho2 + c;
        }
        acc * rho.powi(self.m.abs())
    }
}

/// A wavefront as Zernike coefficients (waves at the reference wavelength), Noll-indexed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Wavefront {
    /// (Noll index, coefficient in waves).
    pub terms: Vec<(usize, f64)>,
}

impl Wavefront {
    /// RMS over the unit disk, piston excluded, waves (orthonormality of Noll's terms).
    pub fn rms_waves(&self) -> f64 {
        let mut sum = vec![0.0; MAX_NOLL + 1];
        for &(j, a) in &self.terms {
            sum[j] += a;
        }
        sum.iter().skip(2).map(|a| a * a).sum::<f64>().sqrt()
    }

    /// The same wavefront in the pupil rotated by `angle_rad` (a pattern at θ moves to
    /// θ + angle): each (cos mθ, sin mθ) pair mixes by cos(m·angle), sin(m·angle).
    pub fn rotated(&self, angle_rad: f64) -> Self {
        let mut out: Vec<(usize, f64)> = Vec::new();
        let mut add = |j: usize, a: f64| match out.iter_mut().find(|(k, _)| *k == j) {
            Some((_, v)) => *v += a,
            None => out.push((j, a)),
        };
        for &(j, a) in &self.terms {
            let (n, m) = noll_to_nm(j);
            if m == 0 {
                add(j, a);
                continue;
            }
            let partner = partner_index(j, n, m);
            let (s, c) = (f64::from(m.abs()) * angle_rad).sin_cos();
            // W(θ − α): cos m(θ−α) = cos mθ cos mα + sin mθ sin mα;
            //           sin m(θ−α) = sin mθ cos mα − cos mθ sin mα.
            if m > 0 {
                add(j, a * c);
                add(partner, a * s);
            } else {
                add(j, a * c);
                add(partner, -a * s);
            }
        }
        out.sort_by_key(|(j, _)| *j);
        Self { terms: out }
    }

    /// Evaluates the wavefront at (ρ, θ), waves.
    pub fn eval(&self, rho: f64, theta: f64) -> f64 {
        self.terms
            .iter()
            .map(|&(j, a)| a * Term::new(j).eval(rho, theta))
            .sum()
    }

    /// Evaluable terms (each term built once).
    pub fn compiled(&self) -> Vec<(Term, f64)> {
        self.terms
            .iter()
            .filter(|(_, a)| *a != 0.0)
            .map(|&(j, a)| (Term::new(j), a))
            .collect()
    }
}

/// The Noll index with the same n and |m| and the other parity (cos ↔ sin).
fn partner_index(j: usize, n: u32, m: i32) -> usize {
    let lo = (n as usize) * (n as usize + 1) / 2 + 1;
    let hi = (n as usize + 1) * (n as usize + 2) / 2;
    (lo..=hi)
        .find(|&k| k != j && noll_to_nm(k).1 == -m)
        .expect("every m ≠ 0 Zernike term has a partner")
}

/// Evaluates compiled terms at (ρ, θ), waves.
pub fn eval_compiled(terms: &[(Term, f64)], rho: f64, theta: f64) -> f64 {
    terms.iter().map(|(t, a)| a * t.eval(rho, theta)).sum()
}

/// Compiled terms evaluated in Cartesian form, for the pupil's many samples: with z = x + iy,
/// ρ^|m|·cos(mθ) = Re z^|m| and ρ^|m|·sin(|m|θ) = Im z^|m|, and the rest of each radial
/// polynomial is a polynomial in ρ² = x² + y² (`Term::radial`, Horner in ρ²). Terms of the same
/// m are summed into one polynomial. The same values as [`eval_compiled`] (to rounding: ~1e-15
/// relative, `cartesian_form_matches_the_polar_one`) without atan2, hypot or sin/cos.
#[derive(Clone, Debug, Default)]
pub struct Cartesian {
    /// (m, coefficients of the polynomial in ρ², highest power first).
    by_m: Vec<(i32, Vec<f64>)>,
    /// Largest |m|.
    max_m: usize,
}

impl Cartesian {
    /// From compiled terms (coefficients in waves).
    pub fn new(terms: &[(Term, f64)]) -> Self {
        let mut by_m: Vec<(i32, Vec<f64>)> = Vec::new();
        for (t, a) in terms {
            let poly: Vec<f64> = t.radial.iter().map(|c| a * c).collect();
            match by_m.iter_mut().find(|(m, _)| *m == t.m) {
                // Align the two by their constant terms (the ends of highest-first lists).
                Some((_, p)) => {
                    if p.len() < poly.len() {
                        let pad = poly.len() - p.len();
                        p.splice(0..0, std::iter::repeat_n(0.0, pad));
                    }
                    let off = p.len() - poly.len();
                    p[off..].iter_mut().zip(&poly).for_each(|(p, c)| *p += c);
                }
                None => by_m.push((t.m, poly)),
            }
        }
        by_m.sort_by_key(|(m, _)| *m);
        let max_m = by_m
            .iter()
            .map(|(m, _)| m.unsigned_abs() as usize)
            .max()
            .unwrap_or(0);
        Self { by_m, max_m }
    }

    /// Whether there is nothing to evaluate.
    pub fn is_empty(&self) -> bool {
        self.by_m.is_empty()
    }

    /// W at normalised pupil coordinates (x, y), waves; a point beyond the unit circle is
    /// moved radially onto it (ρ clamped to 1, as the polar form clamps it).
    pub fn eval(&self, x: f64, y: f64) -> f64 {
        let mut r2 = x * x + y * y;
        let (mut x, mut y) = (x, y);
        if r2 > 1.0 {
            let s = 1.0 / r2.sqrt();
            x *= s;
            y *= s;
            r2 = 1.0;
        }
        // z^k for k = 0…max_m (|m| ≤ 10: radial order ≤ 10, `MAX_NOLL`).
        let mut pw = [(1.0, 0.0); 11];
        for k in 1..=self.max_m {
            let (a, b) = pw[k - 1];
            pw[k] = (a * x - b * y, a * y + b * x);
        }
        let mut w = 0.0;
        for (m, poly) in &self.by_m {
            let mut acc = 0.0;
            for &c in poly {
                acc = acc * r2 + c;
            }
            w += match m.cmp(&0) {
                std::cmp::Ordering::Equal => acc,
                std::cmp::Ordering::Greater => acc * pw[*m as usize].0,
                std::cmp::Ordering::Less => acc * pw[m.unsigned_abs() as usize].1,
            };
        }
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optics::gauss_legendre;

    #[test]
    fn noll_table_matches_noll_1976() {
        let expect = [
            (1, 0, 0),
            (2, 1, 1),
            (3, 1, -1),
            (4, 2, 0),
            (5, 2, -2),
            (6, 2, 2),
            (7, 3, -1),
            (8, 3, 1),
            (9, 3, -3),
            (10, 3, 3),
            (11, 4, 0),
            (12, 4, 2),
            (13, 4, -2),
            (14, 4, 4),
            (15, 4, -4),
            (22, 6, 0),
        ];
        for (j, n, m) in expect {
            assert_eq!(noll_to_nm(j), (n, m), "j = {j}");
        }
    }

    /// ∫ Z_i Z_j dA / π = δ_ij on a polar grid fine enough to integrate degree-20 polynomials
    /// to ~1e-10 (Gauss–Legendre in ρ, uniform in θ is exact for trigonometric degree < N).
    #[test]
    fn terms_are_orthonormal_over_the_unit_disk() {
        let (nodes, weights) = gauss_legendre(24);
        let n_theta = 64;
        let terms: Vec<Term> = (1..=28).map(Term::new).collect();
        let mut gram = vec![vec![0.0; terms.len()]; terms.len()];
        for (x, w) in nodes.iter().zip(&weights) {
            let rho = 0.5 * (x + 1.0);
            for t in 0..n_theta {
                let theta = std::f64::consts::TAU * t as f64 / n_theta as f64;
                let dw =
                    0.5 * w * rho * std::f64::consts::TAU / n_theta as f64 / std::f64::consts::PI;
                let z: Vec<f64> = terms.iter().map(|t| t.eval(rho, theta)).collect();
                for i in 0..z.len() {
                    for j in 0..z.len() {
                        gram[i][j] += dw * z[i] * z[j];
                    }
                }
            }
        }
        for (i, row) in gram.iter().enumerate() {
            for (j, g) in row.iter().enumerate() {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((g - want).abs() < 1e-9, "⟨Z{} Z{}⟩ = {g}", i + 1, j + 1);
            }
        }
    }

    #[test]
    fn rotation_moves_the_pattern() {
        let w = Wavefront {
            terms: vec![(6, 0.1), (8, 0.05), (9, 0.02), (11, 0.03)],
        };
        let alpha = 0.7;
        let r = w.rotated(alpha);
        for (rho, th) in [(0.3, 0.2), (0.9, 2.0), (1.0, -1.1)] {
            let a = w.eval(rho, th);
            let b = r.eval(rho, th + alpha);
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        assert!((r.rms_waves() - w.rms_waves()).abs() < 1e-12);
        // Self-test of the comparison: the wrong sense of rotation fails.
        let wrong = w.rotated(-alpha);
        assert!((w.eval(0.9, 2.0) - wrong.eval(0.9, 2.0 + alpha)).abs() > 1e-3);
    }

    /// Every Noll term (1…66), and a sum with repeated m, in Cartesian form against the polar
    /// one at points inside, on and beyond the unit circle: equal to 1e-12 waves (the polar
    /// form's own rounding at radial order 10 is ~1e-14; a sign, an axis or a power wrong would
    /// differ by O(1)).
    #[test]
    fn cartesian_form_matches_the_polar_one() {
        let pts = [
            (0.0, 0.0),
            (0.3, -0.2),
            (-0.71, 0.7),
            (0.999, 0.01),
            (1.2, -0.9),
            (-0.05, -0.6),
        ];
        let polar = |terms: &[(Term, f64)], x: f64, y: f64| {
            eval_compiled(terms, x.hypot(y).min(1.0), y.atan2(x))
        };
        for j in 1..=MAX_NOLL {
            let terms = vec![(Term::new(j), 0.7)];
            let c = Cartesian::new(&terms);
            for &(x, y) in &pts {
                let (a, b) = (c.eval(x, y), polar(&terms, x, y));
                assert!((a - b).abs() < 1e-12, "Z{j} at ({x}, {y}): {a} vs {b}");
            }
        }
        let w = Wavefront {
            terms: vec![
                (4, 0.5),
                (11, -0.2),
                (22, 0.1),
                (6, 0.3),
                (12, 0.05),
                (7, -0.4),
            ],
        }
        .compiled();
        let c = Cartesian::new(&w);
        for &(x, y) in &pts {
            assert!((c.eval(x, y) - polar(&w, x, y)).abs() < 1e-12);
        }
        // Self-test of the comparison: x and y swapped moves the astigmatism and the coma.
        assert!((c.eval(0.3, -0.2) - polar(&w, -0.2, 0.3)).abs() > 1e-3);
    }
}
