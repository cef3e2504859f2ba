//! The optics model against closed forms: the Airy pattern, the diffraction MTF, Maréchal's
//! Strehl approximation, the image shift of a tilt; and its invariants (unit sum).

use starplate::optics::psf::{self, Axis, Band, Grid, System};
use starplate::optics::pupil::Aperture;
use starplate::optics::zernike::Wavefront;

/// The paper's collimator: f = 1122.5 mm, D = 232 mm (F/4.84).
fn collimator() -> System {
    System {
        focal_length_mm: 1122.5,
        aperture: Aperture::circular(232.0),
        reference_wavelength_nm: 632.8,
    }
}

const LAMBDA_NM: f64 = 650.0;

/// A 1024² grid at λ·F#/6: 170 pupil samples across, wings folded in beyond ±85 λ·F#.
fn fine_grid(s: &System) -> Grid {
    Grid {
        n: 1024,
        step_um: LAMBDA_NM * 1e-3 * s.f_number() / 6.0,
    }
}

#[test]
fn unaberrated_psf_is_the_airy_pattern() {
    let s = collimator();
    let g = fine_grid(&s);
    let p = psf::monochromatic(&s, &Wavefront::default(), LAMBDA_NM, g).unwrap();
    let lf = LAMBDA_NM * 1e-3 * s.f_number();
    // Unit sum.
    let sum: f64 = p.iter().sum();
    assert!((sum - 1.0).abs() < 1e-12, "sum {sum}");
    // First dark ring at 1.2197·λ·F#: the zero of the field amplitude ±√I (its sign flips at
    // the ring), found as the root of the quadratic through three samples around it. Sample
    // step λF#/6; the amplitude is smooth there, so the root is good to ≪ 1 %.
    let n = g.n;
    let row = &p[(n / 2) * n..(n / 2 + 1) * n];
    let (k, _) = (n / 2 + 3..n / 2 + 12)
        .map(|k| (k, row[k]))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    // Samples k−1, k (still positive lobe if before the ring) and k+1; pick the bracket.
    let k0 = if row[k - 1] - row[k] > row[k + 1] - row[k] {
        k
    } else {
        k - 1
    };
    let amp = |i: usize| {
        if i <= k0 {
            row[i].sqrt()
        } else {
            -row[i].sqrt()
        }
    };
    let (y0, y1, y2) = (amp(k0 - 1), amp(k0), amp(k0 + 1));
    // Quadratic through t = −1, 0, 1: y = y1 + b t + c t², root nearest t ∈ [0, 1].
    let (b, c) = (0.5 * (y2 - y0), 0.5 * (y2 + y0) - y1);
    let disc = (b * b - 4.0 * c * y1).sqrt();
    let t = [(-b + disc) / (2.0 * c), (-b - disc) / (2.0 * c)]
        .into_iter()
        .find(|t| (-0.01..=1.01).contains(t))
        .expect("a root between the samples");
    let ring_um = g.coord_um(k0) + t * g.step_um;
    let want = 1.2197 * lf;
    assert!(
        (ring_um / want - 1.0).abs() < 0.01,
        "dark ring {ring_um} µm, Airy {want} µm"
    );
    // Encircled energy within 0.5 % of 1 − J0² − J1² at the first three dark rings and between
    // (each sample stands for its cell: a curvature error ∝ Δx²·∇²I, ~1 % inside 0.5 λF#).
    for r_lf in [1.0, 1.2197, 1.7, 2.2331, 3.2383, 5.0] {
        let got = psf::encircled_energy(&p, g, 0.0, 0.0, r_lf * lf);
        let want = psf::airy_encircled_energy(r_lf * lf, LAMBDA_NM, s.f_number());
        assert!(
            (got / want - 1.0).abs() < 0.005,
            "EE({r_lf} λF#) = {got}, Airy {want}"
        );
    }
}

/// The grid PSF's MTF and the exact autocorrelation both match (2/π)(acos x − x√(1−x²))
/// within 0.01 at ten frequencies.
#[test]
fn unaberrated_mtf_is_the_diffraction_mtf() {
    let s = collimator();
    let g = fine_grid(&s);
    let p = psf::monochromatic(&s, &Wavefront::default(), LAMBDA_NM, g).unwrap();
    let nu_c = s.cutoff_per_mm(LAMBDA_NM);
    for axis in [Axis::X, Axis::Y] {
        let curve = psf::grid_mtf(&p, g, axis);
        for k in (15..=150).step_by(15) {
            let (nu, m) = curve[k];
            let want = psf::diffraction_mtf(nu, nu_c);
            assert!(
                (m - want).abs() < 0.01,
                "{axis:?} grid MTF({nu:.1}) = {m}, want {want}"
            );
        }
    }
    for i in 1..=10 {
        let nu = nu_c * i as f64 / 11.0;
        let want = psf::diffraction_mtf(nu, nu_c);
        for axis in [Axis::X, Axis::Y] {
            let m = psf::mtf(&s, &Wavefront::default(), LAMBDA_NM, nu, axis);
            assert!(
                (m - want).abs() < 0.01,
                "{axis:?} MTF({nu:.1}) = {m}, want {want}"
            );
        }
    }
    // The design check DESIGN.md keeps: 0.848 at 38 lp/mm, 650 nm, F/4.84.
    let m38 = psf::mtf(&s, &Wavefront::default(), 650.0, 38.0, Axis::X);
    assert!((m38 - 0.8482).abs() < 1e-4, "MTF38 = {m38}");
}

/// Maréchal: S ≈ exp(−(2πσ)²) for small σ; within 2 % for σ = 0.03…0.06 waves of several
/// shapes. A large aberration breaks the approximation (self-test of the comparison).
#[test]
fn small_aberrations_follow_marechal() {
    let s = collimator();
    for (j, sigma) in [(4, 0.05), (6, 0.04), (8, 0.06), (11, 0.03), (9, 0.05)] {
        let w = Wavefront {
            terms: vec![(j, sigma)],
        };
        let st = psf::strehl(&s, &w, s.reference_wavelength_nm);
        let m = (-(std::f64::consts::TAU * sigma).powi(2)).exp();
        assert!(
            (st / m - 1.0).abs() < 0.02,
            "Z{j} σ {sigma}: Strehl {st}, Maréchal {m}"
        );
    }
    let w = Wavefront {
        terms: vec![(4, 0.25)],
    };
    let st = psf::strehl(&s, &w, s.reference_wavelength_nm);
    let m = (-(std::f64::consts::TAU * 0.25f64).powi(2)).exp();
    assert!(
        (st / m - 1.0).abs() > 0.02,
        "σ = 0.25 should break Maréchal: {st} vs {m}"
    );
}

/// Z2 = a waves at λ_ref tilts the wavefront by 4a·λ_ref/D and moves the image by
/// 4a·λ_ref·F# along +x, at any wavelength. Measured as the centroid within 20 λF# of the
/// predicted position (the Airy pattern is symmetric there, so a wrong shift δ shows as ≈ δ).
#[test]
fn tilt_moves_the_image_by_the_predicted_amount() {
    let s = collimator();
    for (j, a, lambda) in [(2, 0.5, 650.0), (3, -0.8, 900.0), (2, 1.5, 500.0)] {
        let g = Grid {
            n: 512,
            step_um: 0.25 * lambda * 1e-3 * s.f_number(),
        };
        let w = Wavefront {
            terms: vec![(j, a)],
        };
        let p = psf::monochromatic(&s, &w, lambda, g).unwrap();
        let shift = 4.0 * a * s.reference_wavelength_nm * 1e-3 * s.f_number();
        let (px, py) = if j == 2 { (shift, 0.0) } else { (0.0, shift) };
        let r = 20.0 * lambda * 1e-3 * s.f_number();
        let (mut e, mut ex, mut ey) = (0.0, 0.0, 0.0);
        for (row, line) in p.chunks(g.n).enumerate() {
            for (col, &v) in line.iter().enumerate() {
                let (x, y) = (g.coord_um(col), g.coord_um(row));
                if (x - px).hypot(y - py) <= r {
                    e += v;
                    ex += v * x;
                    ey += v * y;
                }
            }
        }
        let (cx, cy) = (ex / e, ey / e);
        assert!(
            (cx - px).abs() < 0.01 && (cy - py).abs() < 0.01,
            "Z{j} = {a}: centroid ({cx}, {cy}) µm, predicted ({px}, {py})"
        );
    }
}

#[test]
fn polychromatic_psf_sums_to_one_and_undersampling_is_refused() {
    let s = collimator();
    let bands = psf::flat_bands(400.0, 1100.0, 8);
    let g = Grid {
        n: 256,
        step_um: 0.5 * 0.4 * s.f_number(),
    };
    let w = Wavefront {
        terms: vec![(4, 0.1), (7, 0.05)],
    };
    let p = psf::polychromatic(&s, &w, &bands, g).unwrap();
    let sum: f64 = p.iter().sum();
    assert!((sum - 1.0).abs() < 1e-12, "sum {sum}");
    let coarse = Grid {
        n: 256,
        step_um: 1.1 * g.step_um,
    };
    let e = psf::polychromatic(
        &s,
        &w,
        &[Band {
            wavelength_nm: 400.0,
            weight: 1.0,
        }],
        coarse,
    )
    .unwrap_err();
    assert!(e.to_string().contains("optics.psf.step_um"), "{e}");
}
