//! Wahba's problem: the rotation A minimising Σ wᵢ |bᵢ − A rᵢ|², bᵢ the measured unit vectors
//! in the sensor frame, rᵢ the catalogue's in ICRS.
//!
//! - **q-method** (Davenport 1968; Markley & Crassidis, *Fundamentals of Spacecraft Attitude
//!   Determination and Control*, 2014, §5.5): with B = Σ wᵢ bᵢ rᵢᵀ, σ = tr B, S = B + Bᵀ and
//!   z = (B₂₃ − B₃₂, B₃₁ − B₁₃, B₁₂ − B₂₁), the optimal quaternion is the eigenvector of the
//!   largest eigenvalue of K = [[σ, zᵀ], [z, S − σI]]. That eigenvector is in the
//!   scalar-first *Shuster* convention (A = (q₀² − |q|²)I + 2qqᵀ − 2q₀[q×]); we build A from it
//!   and convert A to our Hamilton `q_sensor_from_icrs` ([`crate::sky::pointing`]), so no
//!   convention leaks out.
//! - **SVD** (Markley 1988): B = U Σ Vᵀ, A = U diag(1, 1, det U det V) Vᵀ; the cross-check.
//! - **Covariance** of the attitude error angles (sensor frame, rad²), QUEST measurement model
//!   (Shuster & Oh, J. Guid. Control 4, 70, 1981): P = [Σ (1/σᵢ²)(I − bᵢbᵢᵀ)]⁻¹, with
//!   wᵢ = 1/σᵢ².

use nalgebra::{Matrix3, Matrix4, SymmetricEigen, Vector3};

use crate::error::{Error, Result};
use crate::sky::pointing::Attitude;

/// One observation: a measured sensor-frame unit vector, its catalogue ICRS unit vector, and
/// the measurement's 1σ angular uncertainty (rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Measured direction in the sensor frame.
    pub sensor: [f64; 3],
    /// Catalogue direction in ICRS.
    pub icrs: [f64; 3],
    /// 1σ angular error, rad.
    pub sigma_rad: f64,
}

/// A solution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solution {
    /// The attitude (`q_sensor_from_icrs`).
    pub attitude: Attitude,
    /// Covariance of the error angles about the sensor axes X, Y, Z, rad².
    pub covariance: [[f64; 3]; 3],
    /// Loss Σ wᵢ|bᵢ − A rᵢ|² / 2 at the solution.
    pub loss: f64,
}

fn b_matrix(obs: &[Observation]) -> Result<Matrix3<f64>> {
    if obs.len() < 2 {
        return Err(Error::Invalid {
            key: "observations".into(),
            message: format!("{} star(s): an attitude needs at least two", obs.len()),
        });
    }
    // Weights normalised to sum 1: K's entries are O(1), which keeps the eigenvector's
    // rounding at ~1e-16 / (eigenvalue gap).
    let total: f64 = obs.iter().map(|o| 1.0 / (o.sigma_rad * o.sigma_rad)).sum();
    let mut b = Matrix3::zeros();
    for o in obs {
        let w = 1.0 / (o.sigma_rad * o.sigma_rad) / total;
        b += w * Vector3::from(o.sensor) * Vector3::from(o.icrs).transpose();
    }
    Ok(b)
}

fn solution(a: Matrix3<f64>, obs: &[Observation]) -> Result<Solution> {
    let m = glam::DMat3::from_cols_array(&[
        a[(0, 0)],
        a[(1, 0)],
        a[(2, 0)],
        a[(0, 1)],
        a[(1, 1)],
        a[(2, 1)],
        a[(0, 2)],
        a[(1, 2)],
        a[(2, 2)],
    ]);
    let q = glam::DQuat::from_mat3(&m);
    let attitude = Attitude::from_quaternion([q.w, q.x, q.y, q.z]);
    let mut f = Matrix3::zeros();
    let mut loss = 0.0;
    for o in obs {
        let w = 1.0 / (o.sigma_rad * o.sigma_rad);
        let b = Vector3::from(o.sensor);
        f += w * (Matrix3::identity() - b * b.transpose());
        loss += 0.5 * w * (b - a * Vector3::from(o.icrs)).norm_squared();
    }
    // Collinear stars leave the rotation about their direction unobserved: F is singular.
    let ev = SymmetricEigen::new(f).eigenvalues;
    let (lo, hi) = (ev.min(), ev.max());
    let p = f
        .try_inverse()
        .filter(|_| lo > 1e-10 * hi)
        .ok_or_else(|| Error::Invalid {
            key: "observations".into(),
            message: "the stars are collinear: the attitude is not observable".into(),
        })?;
    let mut covariance = [[0.0; 3]; 3];
    for (i, row) in covariance.iter_mut().enumerate() {
        for (j, c) in row.iter_mut().enumerate() {
            *c = p[(i, j)];
        }
    }
    Ok(Solution {
        attitude,
        covariance,
        loss,
    })
}

/// Davenport's q-method.
pub fn q_method(obs: &[Observation]) -> Result<Solution> {
    let b = b_matrix(obs)?;
    let s = b + b.transpose();
    let sigma = b.trace();
    let z = Vector3::new(
        b[(1, 2)] - b[(2, 1)],
        b[(2, 0)] - b[(0, 2)],
        b[(0, 1)] - b[(1, 0)],
    );
    let mut k = Matrix4::zeros();
    k[(0, 0)] = sigma;
    for i in 0..3 {
        k[(0, i + 1)] = z[i];
        k[(i + 1, 0)] = z[i];
        for j in 0..3 {
            k[(i + 1, j + 1)] = s[(i, j)] - if i == j { sigma } else { 0.0 };
        }
    }
    let e = SymmetricEigen::new(k);
    let imax = (0..4)
        .max_by(|&i, &j| e.eigenvalues[i].total_cmp(&e.eigenvalues[j]))
        .unwrap_or(0);
    let v = e.eigenvectors.column(imax);
    // Shuster's scalar-first quaternion → A.
    let (q0, q) = (v[0], Vector3::new(v[1], v[2], v[3]));
    let qx = Matrix3::new(0.0, -q[2], q[1], q[2], 0.0, -q[0], -q[1], q[0], 0.0);
    let a = (q0 * q0 - q.norm_squared()) * Matrix3::identity() + 2.0 * q * q.transpose()
        - 2.0 * q0 * qx;
    solution(a, obs)
}

/// The SVD solution (cross-check).
pub fn svd(obs: &[Observation]) -> Result<Solution> {
    let b = b_matrix(obs)?;
    let d = b.svd(true, true);
    let (u, vt) = (d.u.unwrap_or_default(), d.v_t.unwrap_or_default());
    let sign = (u.determinant() * vt.determinant()).signum();
    let a = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, sign)) * vt;
    solution(a, obs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::rng::{draw, uniform_open01, Counter, Purpose};
    use crate::sky::pointing::unit_vector;

    fn angle_between(a: &Attitude, b: &Attitude) -> f64 {
        a.angle_to(b)
    }

    /// `n` stars in a field of ±`half` rad in tan θ (or over the whole sphere when `half` is
    /// 0), observed with noise.
    fn problem(seed: u64, n: u32, noise_rad: f64, half: f64) -> (Attitude, Vec<Observation>) {
        let r = draw(seed, Counter::new(Purpose::Scene, 0).with_draw(70));
        let truth = Attitude::from_ra_dec_roll(
            uniform_open01(r[0]) * std::f64::consts::TAU,
            (2.0 * uniform_open01(r[1]) - 1.0).asin(),
            uniform_open01(r[2]) * std::f64::consts::TAU,
        );
        let obs = (0..n)
            .map(|i| {
                let r = draw(seed, Counter::new(Purpose::Scene, i + 1).with_draw(71));
                let u = |k: usize| uniform_open01(r[k]) - 0.5;
                let icrs = if half > 0.0 {
                    truth.unproject(2.0 * half * u(0), 2.0 * half * u(1))
                } else {
                    unit_vector(std::f64::consts::TAU * u(0), (2.0 * u(1)).asin())
                };
                let mut s = truth.to_sensor(icrs);
                s[0] += noise_rad * u(2);
                s[1] += noise_rad * u(3);
                s[2] -= noise_rad * u(2);
                let n = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
                Observation {
                    sensor: [s[0] / n, s[1] / n, s[2] / n],
                    icrs,
                    sigma_rad: 1e-5,
                }
            })
            .collect();
        (truth, obs)
    }

    #[test]
    fn q_method_and_svd_agree_on_random_problems() {
        // Vectors over the whole sphere: a well-conditioned problem, where two exact solvers
        // agree to rounding (1e-12 rad is ~5000 ulps of a unit quaternion).
        for seed in 0..50 {
            let (_, obs) = problem(seed, 3 + (seed % 20) as u32, 1e-4, 0.0);
            let (a, b) = (q_method(&obs).unwrap(), svd(&obs).unwrap());
            let d = angle_between(&a.attitude, &b.attitude);
            assert!(d < 1e-12, "seed {seed}: {d} rad");
        }
        // A star tracker's ±6° field: the roll about the boresight is constrained only by the
        // field's width, and rounding grows as 1/(spread²) ≈ 1/0.01 × a few stars: both solvers
        // then agree to ~1e-11 rad (2e-6″), still far below any centroid error.
        for seed in 0..50 {
            let (_, obs) = problem(seed, 3 + (seed % 20) as u32, 1e-4, 0.105);
            let (a, b) = (q_method(&obs).unwrap(), svd(&obs).unwrap());
            let d = angle_between(&a.attitude, &b.attitude);
            assert!(d < 1e-10, "narrow field, seed {seed}: {d} rad");
        }
    }

    #[test]
    fn noiseless_vectors_give_the_attitude_and_bad_sets_are_errors() {
        let (truth, obs) = problem(99, 10, 0.0, 0.105);
        let s = q_method(&obs).unwrap();
        // Narrow field: rounding of the roll, ~1e-11 rad (see above).
        assert!(angle_between(&s.attitude, &truth) < 1e-10);
        assert!(s.loss < 1e-12);
        // Self-test: a truth rotated by 1″ is told apart.
        let (ra, dec, roll) = truth.ra_dec_roll();
        let off = Attitude::from_ra_dec_roll(ra, dec, roll + 4.85e-6);
        assert!(angle_between(&s.attitude, &off) > 4e-6);
        assert!(q_method(&obs[..1]).is_err());
        let same = vec![obs[0]; 5];
        assert!(
            q_method(&same).is_err(),
            "one direction five times is collinear"
        );
        let _ = unit_vector(0.0, 0.0);
    }
}
