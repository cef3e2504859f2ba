//! The error-decoupling core (DESIGN.md §2; the paper's eq. 1–9), with the errata DESIGN.md
//! lists: each equation exists as the geometrically consistent form ([`Variant::Rigorous`],
//! the default) and as the paper's literal form ([`Variant::PaperLiteral`]), for reproducing
//! the paper.
//!
//! **The three rotations** (per temperature, relative to the rig): m, the fixture's deformation
//! (what prism A on the mounting bracket shows); s, the sensor's flange relative to the fixture
//! (prism B shows m⊗s); b, the sensor's optical boresight relative to its flange. The star
//! image encodes the total m⊗s⊗b. What each function returns:
//!
//! | function | returns |
//! |---|---|
//! | [`prism_tilt`] on prism A's spot | m's tilts about Y, Z |
//! | [`prism_tilt`] on prism B's spot | (m⊗s)'s tilts about Y, Z |
//! | [`prism_roll`] | a prism's rotation about X (from the X-CCD) |
//! | [`decoupled`] (A, B) | s: rigorous m⁻¹⊗(m⊗s); literal B − A (angle by angle) |
//! | [`correct_attitude`] (q, δ) | eq. 9 for `q_sensor_from_icrs`: rigorous δq⊗q; literal [q0, q1 − δα, q2 − δβ, q3 − δγ] |
//!
//! Rotations are small-angle triples (α, β, γ) about X, Y, Z, rad; the rigorous forms turn
//! them into quaternions through the rotation vector (exact for any size).

pub mod table2;
pub mod thermal;

use glam::{DMat3, DQuat, DVec3};

use crate::sky::pointing::quat_scalar_first;

/// Which form of an equation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Variant {
    /// Geometrically consistent (the default).
    #[default]
    Rigorous,
    /// As printed in the paper (for reproducing it).
    PaperLiteral,
}

/// Eq. 1–4: a prism's tilts (β about Y, γ about Z) from its autocollimator return's offset
/// (Δy along the CCD's columns, rig +Y; Δz along its rows, rig +Z), mm, through focal length f
/// (`optics::autocollimator`'s axes). The return travels along t ∝ (1, Δy/f, Δz/f) and the
/// arriving beam along −X̂, so the face's normal is their bisector n ∝ X̂ + t̂. Rigorous: the
/// rotation without roll that takes X̂ to n, i.e. about X̂ × n = (0, −n_z, n_y) by acos n_x. A
/// tilt about one axis gives the paper's ½·atan(Δ/f) — but a tilt about Y moves the return
/// along Z: β = −½·atan(Δz/f), γ = ½·atan(Δy/f). Literal: the paper's pairing,
/// β = ½·atan(Δy/f), γ = ½·atan(Δz/f) (an erratum, or angles named by their spot's axis).
pub fn prism_tilt(dy_mm: f64, dz_mm: f64, f_mm: f64, v: Variant) -> (f64, f64) {
    match v {
        Variant::Rigorous => {
            let t = DVec3::new(1.0, dy_mm / f_mm, dz_mm / f_mm).normalize();
            let n = (DVec3::X + t).normalize();
            let axis = DVec3::new(0.0, -n.z, n.y);
            let s = axis.length();
            if s == 0.0 {
                return (0.0, 0.0);
            }
            let theta = s.atan2(n.x);
            (axis.y / s * theta, axis.z / s * theta)
        }
        Variant::PaperLiteral => (0.5 * (dy_mm / f_mm).atan(), 0.5 * (dz_mm / f_mm).atan()),
    }
}

/// Eq. 5–7: a prism's rotation about X from its X-CCD spot (x, y) px, k_x, k_y the CCD's
/// angular scales (rad/px). Rigorous: the spot's unit vector pairs k_x with x and k_y with y,
/// u ∝ (k_x·x, k_y·y, 1), and the prism turns by half the spot's angle about X:
/// α = ½·atan(k_y·y) (the norm cancels). Literal: the paper's
/// α = ½·atan(k_y·y / (f·√(1 + (k_x·x)² + (k_y·y)²))), which divides an angle by a length.
pub fn prism_roll(x_px: f64, y_px: f64, kx: f64, ky: f64, f_mm: f64, v: Variant) -> f64 {
    match v {
        Variant::Rigorous => 0.5 * (ky * y_px).atan(),
        Variant::PaperLiteral => {
            let n = (1.0 + (kx * x_px).powi(2) + (ky * y_px).powi(2)).sqrt();
            0.5 * (ky * y_px / (f_mm * n)).atan()
        }
    }
}

/// A prism's rotation relative to its zero from what the error-measurement path reads: its
/// tilts `(β, γ)` now and at the zero (each from [`prism_tilt`] on its autocollimator return;
/// the zero, read at the reference temperature, holds the nominal mounting tilt), and its
/// rotation `alpha_rad` about X from the X-CCD ([`prism_roll`], zero subtracted). The
/// autocollimator sees only the face's normal (2 degrees of freedom), so a is the rotation
/// with X component α that takes the zero's normal n₀ = R(0, β₀, γ₀)·X̂ onto
/// n = R(0, β, γ)·X̂; its Y and Z components are solved by Newton's method from the
/// small-angle guess (β − β₀, γ − γ₀), which is off by ~α·|mounting tilt| (3e-4″ for 1″ of
/// roll and 60″ of tilt).
pub fn prism_rotation(tilt_rad: (f64, f64), zero_tilt_rad: (f64, f64), alpha_rad: f64) -> [f64; 3] {
    let normal = |b: f64, g: f64| rotation([0.0, b, g]) * DVec3::X;
    let (n, n0) = (
        normal(tilt_rad.0, tilt_rad.1),
        normal(zero_tilt_rad.0, zero_tilt_rad.1),
    );
    let resid = |y: f64, z: f64| {
        let m = rotation([alpha_rad, y, z]) * n0 - n;
        (m.y, m.z)
    };
    let (mut y, mut z) = (tilt_rad.0 - zero_tilt_rad.0, tilt_rad.1 - zero_tilt_rad.1);
    for _ in 0..8 {
        let (fy, fz) = resid(y, z);
        if fy.hypot(fz) < 1e-16 {
            break;
        }
        // Numerical Jacobian: the residual is smooth and near-linear at these angles.
        let h = 1e-7;
        let (ay, az) = resid(y + h, z);
        let (by, bz) = resid(y, z + h);
        let (j11, j21, j12, j22) = ((ay - fy) / h, (az - fz) / h, (by - fy) / h, (bz - fz) / h);
        let det = j11 * j22 - j12 * j21;
        if det.abs() < 1e-30 {
            break;
        }
        y -= (j22 * fy - j12 * fz) / det;
        z -= (-j21 * fy + j11 * fz) / det;
    }
    [alpha_rad, y, z]
}

/// Eq. 8: angles into the star sensor's measurement frame through M (mechanical →
/// measurement).
pub fn to_measurement_frame(m: [[f64; 3]; 3], d: [f64; 3]) -> [f64; 3] {
    let m = DMat3::from_cols_array_2d(&m).transpose();
    (m * DVec3::from_array(d)).to_array()
}

/// The rotation of angles (α, β, γ) about X, Y, Z, as the rotation vector's quaternion.
pub fn rotation(angles: [f64; 3]) -> DQuat {
    let v = DVec3::from_array(angles);
    let a = v.length();
    if a == 0.0 {
        DQuat::IDENTITY
    } else {
        DQuat::from_axis_angle(v / a, a)
    }
}

/// The angles (rotation vector) of a rotation.
pub fn angles(q: DQuat) -> [f64; 3] {
    let q = if q.w < 0.0 { -q } else { q };
    let s = q.xyz().length();
    if s == 0.0 {
        return [0.0; 3];
    }
    let a = 2.0 * s.atan2(q.w);
    (q.xyz() / s * a).to_array()
}

/// s from prism A's angles (m) and prism B's (m⊗s).
pub fn decoupled(a: [f64; 3], b: [f64; 3], v: Variant) -> [f64; 3] {
    match v {
        Variant::Rigorous => angles(rotation(a).inverse() * rotation(b)),
        Variant::PaperLiteral => [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
    }
}

/// Eq. 9: the star-map attitude `q_sensor_from_icrs` (scalar first) corrected by the
/// decoupled angles δ, a rotation of the sensor relative to the rig.
///
/// A sensor turned by δ sees every direction turned by δ⁻¹ (`views::turned_stars`), so its
/// star map gives q = δq⁻¹⊗q₀, q₀ the attitude it would have had: the rigorous correction is
/// q' = δq⊗q (normalised), which returns q₀ exactly. The literal form is the paper's
/// [q0, q1 − δα, q2 − δβ, q3 − δγ] (not renormalised): a rotation δ moves the vector part by
/// δ/2, not δ, and for `q_sensor_from_icrs` in the opposite sense, so it misses q₀ by about
/// 3|δ| (`tests`).
pub fn correct_attitude(q: [f64; 4], d: [f64; 3], v: Variant) -> [f64; 4] {
    match v {
        Variant::Rigorous => {
            let r = (rotation(d) * quat_scalar_first(q)).normalize();
            [r.w, r.x, r.y, r.z]
        }
        Variant::PaperLiteral => [q[0], q[1] - d[0], q[2] - d[1], q[3] - d[2]],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ARCSEC: f64 = std::f64::consts::PI / 648_000.0;

    /// A mirror's return, computed here independently: the face's normal is X̂ turned by
    /// (β about Y, then γ about Z, as matrices), the beam arrives along −X̂, and the return's
    /// tangents times f are its offset on the CCD (columns ↔ Y, rows ↔ Z).
    fn mirror_spot(beta: f64, gamma: f64, f: f64) -> (f64, f64) {
        let ry = DMat3::from_cols_array(&[
            beta.cos(),
            0.0,
            -beta.sin(),
            0.0,
            1.0,
            0.0,
            beta.sin(),
            0.0,
            beta.cos(),
        ]);
        let rz = DMat3::from_cols_array(&[
            gamma.cos(),
            gamma.sin(),
            0.0,
            -gamma.sin(),
            gamma.cos(),
            0.0,
            0.0,
            0.0,
            1.0,
        ]);
        let n = rz * ry * DVec3::X;
        let d = -DVec3::X;
        let t = d - 2.0 * d.dot(n) * n;
        (f * t.y / t.x, f * t.z / t.x)
    }

    #[test]
    fn a_prisms_rotation_comes_back_from_its_returns_beside_its_mounting_tilt() {
        let f = 1122.5;
        // The reading of a face whose normal is n: its mirror return's offset, then eq. 1–4.
        let read = |n: DVec3| {
            let t = -DVec3::X + 2.0 * n.x * n;
            prism_tilt(f * t.y / t.x, f * t.z / t.x, f, Variant::Rigorous)
        };
        let mut worst_naive: f64 = 0.0;
        for (i, a) in [
            [1.5, -2.0, 0.7],
            [-3.0, 0.4, 2.5],
            [0.0, 1.0, -1.0],
            [2.0, 0.0, 0.0],
        ]
        .into_iter()
        .enumerate()
        {
            let a = a.map(|v| v * ARCSEC);
            let mount = rotation([
                0.0,
                [-60.0, 60.0, 100.0, -45.0][i] * ARCSEC,
                [0.0, 30.0, -80.0, 10.0][i] * ARCSEC,
            ]);
            let zero = read(mount * DVec3::X);
            let now = read(rotation(a) * mount * DVec3::X);
            let got = prism_rotation(now, zero, a[0]);
            for k in 0..3 {
                assert!((got[k] - a[k]).abs() < 1e-13, "{i}: {got:?} vs {a:?}");
            }
            let naive = [now.0 - zero.0, now.1 - zero.1];
            worst_naive = worst_naive.max((naive[0] - a[1]).abs().max((naive[1] - a[2]).abs()));
        }
        // The small-angle difference misses by α × tilt (~1e-4″): the solve is what removes it.
        assert!(worst_naive > 1e-10, "{worst_naive}");
    }

    #[test]
    fn tilts_come_back_from_their_mirror_returns_on_the_right_axes() {
        let f = 1122.5;
        // About Y alone: the return moves along Z (rows), up for β > 0.
        let (dy, dz) = mirror_spot(3.0 * ARCSEC, 0.0, f);
        assert!(dy.abs() < 1e-15 && (dz + f * (6.0 * ARCSEC).tan()).abs() < 1e-12);
        for (b, g) in [(3.0, 0.0), (0.0, -7.5), (40.0, -25.0), (-600.0, 300.0)] {
            let (dy, dz) = mirror_spot(b * ARCSEC, g * ARCSEC, f);
            let (beta, gamma) = prism_tilt(dy, dz, f, Variant::Rigorous);
            // Two tilts composed as matrices differ from the rotation without roll by O(θ³).
            let tol = 1e-12 + (b.hypot(g) * ARCSEC).powi(3);
            assert!(
                (beta - b * ARCSEC).abs() < tol && (gamma - g * ARCSEC).abs() < tol,
                "({b}, {g})″ → ({}, {})″",
                beta / ARCSEC,
                gamma / ARCSEC
            );
            // The paper's pairing reads the Y tilt off the Z axis: it must fail here.
            if b != 0.0 {
                let (lb, _) = prism_tilt(dy, dz, f, Variant::PaperLiteral);
                assert!(
                    (lb - b * ARCSEC).abs() > 0.5 * b.abs() * ARCSEC,
                    "({b}, {g})"
                );
            }
        }
    }

    #[test]
    fn noiseless_composition_recovers_the_flange_rotation() {
        // m, s arbitrary small rotations (tens of arcseconds); prisms see m and m⊗s.
        let m = [12.0 * ARCSEC, -30.0 * ARCSEC, 45.0 * ARCSEC];
        let s = [-8.0 * ARCSEC, 20.0 * ARCSEC, 5.0 * ARCSEC];
        let a = angles(rotation(m));
        let b = angles(rotation(m) * rotation(s));
        let d = decoupled(a, b, Variant::Rigorous);
        for i in 0..3 {
            assert!(
                (d[i] - s[i]).abs() < 1e-3 * ARCSEC,
                "{i}: {} vs {}",
                d[i] / ARCSEC,
                s[i] / ARCSEC
            );
        }
        // The literal difference ignores the composition: off by O(|m|·|s|) ≈ 1e-8 rad here.
        let l = decoupled(a, b, Variant::PaperLiteral);
        let err = (0..3).map(|i| (l[i] - s[i]).abs()).fold(0.0, f64::max);
        assert!(
            err > 1e-5 * ARCSEC && err < 0.01 * ARCSEC,
            "{}",
            err / ARCSEC
        );
    }

    /// The angle between two attitudes (scalar first), rad.
    fn apart(a: [f64; 4], b: [f64; 4]) -> f64 {
        let (a, b) = (quat_scalar_first(a), quat_scalar_first(b));
        let v = angles(a.inverse() * b);
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
    }

    #[test]
    fn eq9_removes_exactly_the_sensor_rotation_from_random_attitudes() {
        // A sensor turned by s relative to the rig shows q = s⁻¹⊗q₀; the rigorous correction
        // by s gives q₀ back, from any attitude (the identity alone could not tell the order
        // of the product, nor the sense of s).
        use crate::model::rng::{draw, uniform_open01, Counter, Purpose};
        for k in 0..200 {
            let w = draw(7, Counter::new(Purpose::Scene, k));
            let u = |i: usize| uniform_open01(w[i]);
            // A random attitude (uniform axis and angle) and a random s of up to 60″ an axis.
            let q0 = rotation([3.0 * (u(0) - 0.5), 3.0 * (u(1) - 0.5), 3.0 * (u(2) - 0.5)]);
            let q0 = [q0.w, q0.x, q0.y, q0.z];
            let s = [
                120.0 * (u(3) - 0.5) * ARCSEC,
                60.0 * (u(1) - 0.3) * ARCSEC,
                -45.0 * ARCSEC,
            ];
            let shown = rotation(s).inverse() * quat_scalar_first(q0);
            let shown = [shown.w, shown.x, shown.y, shown.z];
            let r = correct_attitude(shown, s, Variant::Rigorous);
            assert!(apart(r, q0) < 1e-12, "{k}: {}″", apart(r, q0) / ARCSEC);
            // Self-test: the old order (s⁻¹⊗q) leaves 2|s| (a sign error must show).
            let wrong = rotation(s).inverse() * quat_scalar_first(shown);
            let size = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
            let missed = apart([wrong.w, wrong.x, wrong.y, wrong.z], q0);
            assert!((missed / size - 2.0).abs() < 1e-3, "{k}: {missed}");
        }
    }

    #[test]
    fn the_issue_example_leaves_the_fixture_in() {
        // From the identity with b = 0, m = (3, −2, 1)″ and s = (−5, 4, 2)″: the star map shows
        // (m⊗s)⁻¹; corrected by s it shows m⁻¹, (−3, 2, −1)″ (eq. 9 removes s, not m).
        let (m, s) = (
            [3.0 * ARCSEC, -2.0 * ARCSEC, ARCSEC],
            [-5.0 * ARCSEC, 4.0 * ARCSEC, 2.0 * ARCSEC],
        );
        let shown = (rotation(m) * rotation(s)).inverse();
        let r = correct_attitude([shown.w, shown.x, shown.y, shown.z], s, Variant::Rigorous);
        let a = angles(quat_scalar_first(r)).map(|x| x / ARCSEC);
        for (got, want) in a.iter().zip([-3.0, 2.0, -1.0]) {
            assert!((got - want).abs() < 1e-6, "{a:?}");
        }
    }

    #[test]
    fn literal_eq9_misses_by_three_times_the_angle() {
        // From q = s⁻¹ (the identity seen by a sensor turned 10″ about Y): the rigorous form
        // gives the identity; the literal one moves the vector part by −δ where +δ/2 was
        // needed, landing 3δ = 30″ away (to O(δ³)).
        let d = [0.0, 10.0 * ARCSEC, 0.0];
        let shown = rotation(d).inverse();
        let q = [shown.w, shown.x, shown.y, shown.z];
        let r = correct_attitude(q, d, Variant::Rigorous);
        assert!(apart(r, [1.0, 0.0, 0.0, 0.0]) < 1e-15);
        let l = correct_attitude(q, d, Variant::PaperLiteral);
        let n = l.iter().map(|x| x * x).sum::<f64>().sqrt();
        let l = l.map(|x| x / n);
        let miss = apart(l, [1.0, 0.0, 0.0, 0.0]) / ARCSEC;
        assert!((miss - 30.0).abs() < 1e-6, "{miss}″");
    }

    #[test]
    fn literal_roll_divides_by_f_and_rigorous_does_not() {
        let (kx, ky, f) = (1e-5, 1e-5, 1122.5);
        let r = prism_roll(10.0, 20.0, kx, ky, f, Variant::Rigorous);
        assert!((r - 0.5 * (2e-4f64).atan()).abs() < 1e-18);
        let l = prism_roll(10.0, 20.0, kx, ky, f, Variant::PaperLiteral);
        assert!(
            (l * f / r - 1.0).abs() < 1e-6,
            "literal is the rigorous / f for small angles"
        );
        let m = to_measurement_frame(
            [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            [1.0, 2.0, 3.0],
        );
        assert_eq!(m, [2.0, 1.0, 3.0]);
    }
}
