//! Star pass: GPU (lavapipe in CI) against the f64 CPU twin, and physics of the CPU model.

mod common;

use common::{compare_images, gpu, noiseless_detector, random_stars};
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::model::star::{render_expected, StarOnDetector};

fn spec<'a>(w: u32, h: u32, stars: &'a [StarOnDetector]) -> FrameSpec<'a> {
    FrameSpec {
        psf_atlas: None,
        width_px: w,
        height_px: h,
        stars,
        detector: noiseless_detector(),
        seed: 1,
        frame: 0,
    }
}

const POISONED: RenderOptions = RenderOptions {
    want_expected: true,
    poison: true,
};

/// Tolerance of GPU vs CPU: 1e-4 of the peak (the bound). What sets the real error:
/// f32 rounding of erfc (rel. 1.2e-7 by the Numerical Recipes fit) and of its arguments
/// (|t| ≤ 6/√2 with ulp 5e-7), a difference of two erfc ≤ 2 (abs. ≈ 5e-7 of one star's
/// electrons), and the f32 sum of ≤ a few hundred overlapping stars: ≤ ~1e-6 of the peak on
/// lavapipe (Mesa 22.3.6) vs f64 CPU, so 1e-4 leaves two orders of margin.
const TOL_OF_PEAK: f64 = 1e-4;

#[test]
fn gpu_matches_cpu_on_random_scenes() {
    let Some(mut g) = gpu() else { return };
    for (seed, n, w, h) in [
        (1u64, 300u32, 256u32, 192u32),
        (2, 2000, 300, 317),
        (3, 50, 33, 17),
        (4, 1, 16, 16),
    ] {
        let stars = random_stars(seed, n, w, h);
        let cpu = render_expected(w, h, &stars);
        let out = g.render(&spec(w, h, &stars), &POISONED).unwrap();
        let gpu_img = out.expected_e.unwrap();
        let rel = compare_images(w as usize, &cpu, &gpu_img, TOL_OF_PEAK).unwrap_or_else(|m| {
            panic!("seed {seed}, frame 0, {w}x{h}, {n} stars: worst pixel {m:?}")
        });
        let (sc, sg): (f64, f64) = (
            cpu.iter().sum(),
            gpu_img.iter().map(|&v| f64::from(v)).sum(),
        );
        // Flux: f32 accumulation of ≤ 1e5 pixels with pairwise-independent rounding, ≲ 1e-6.
        assert!(
            ((sg - sc) / sc).abs() <= 1e-5,
            "seed {seed}: total flux {sg} vs {sc}"
        );
        eprintln!("seed {seed}: max |GPU − CPU| = {rel:.2e} of peak");
    }
}

#[test]
fn comparator_self_test_catches_a_perturbed_pixel_and_nan() {
    let cpu = vec![0.0, 1.0, 2.0, 4.0];
    let mut img: Vec<f32> = cpu.iter().map(|&v| v as f32).collect();
    assert!(compare_images(2, &cpu, &img, TOL_OF_PEAK).is_ok());
    img[2] += (4.0 * 2.0 * TOL_OF_PEAK) as f32;
    let m = compare_images(2, &cpu, &img, TOL_OF_PEAK).unwrap_err();
    assert_eq!((m.x, m.y), (0, 1));
    img[2] = f32::NAN;
    assert!(
        compare_images(2, &cpu, &img, TOL_OF_PEAK).is_err(),
        "NaN must fail"
    );
}

#[test]
fn result_is_independent_of_star_order_and_band_splitting() {
    let Some(mut g) = gpu() else { return };
    let (w, h) = (200u32, 150u32);
    let stars = random_stars(9, 500, w, h);
    let base = g
        .render(&spec(w, h, &stars), &POISONED)
        .unwrap()
        .expected_e
        .unwrap();
    let mut reversed = stars.clone();
    reversed.reverse();
    let rev = g
        .render(&spec(w, h, &reversed), &POISONED)
        .unwrap()
        .expected_e
        .unwrap();
    let peak = base.iter().fold(0f32, |m, &v| m.max(v));
    for (a, b) in base.iter().zip(&rev) {
        // Reordering changes only the f32 summation order: ≤ (stars per pixel) ulp of the peak.
        assert!((a - b).abs() <= 1e-5 * peak, "order dependence: {a} vs {b}");
    }
    // Force 16-row bands and tiny star chunks: identical to the unsplit frame (same order).
    let cap = g.set_max_band_bytes(16 * 4 * u64::from(w));
    assert!(
        g.band_rows(w, h) == 16,
        "cap {cap} gave {} rows",
        g.band_rows(w, h)
    );
    let split = g
        .render(&spec(w, h, &stars), &POISONED)
        .unwrap()
        .expected_e
        .unwrap();
    for (i, (a, b)) in base.iter().zip(&split).enumerate() {
        assert!(
            (a - b).abs() <= 1e-5 * peak,
            "band split differs at pixel {i}: {a} vs {b}"
        );
    }
}

#[test]
fn many_star_chunks_accumulate_in_order() {
    let Some(mut g) = gpu() else { return };
    let (w, h) = (64u32, 64u32);
    let stars = random_stars(5, 400, w, h);
    let cpu = render_expected(w, h, &stars);
    // 1 KiB bindings hold 256 tile entries: the 400 stars need several chunks.
    g.set_max_band_bytes(1024);
    let out = g
        .render(&spec(w, h, &stars), &POISONED)
        .unwrap()
        .expected_e
        .unwrap();
    compare_images(w as usize, &cpu, &out, TOL_OF_PEAK)
        .unwrap_or_else(|m| panic!("chunked: {m:?}"));
}

#[test]
fn zero_stars_and_stars_wholly_outside_give_a_zero_frame() {
    let Some(mut g) = gpu() else { return };
    let outside = [
        StarOnDetector {
            x_px: -50.0,
            y_px: 10.0,
            electrons_e: 1e6,
            sigma_px: 1.0,
            colour_nm: None,
        },
        StarOnDetector {
            x_px: 10.0,
            y_px: 1e5,
            electrons_e: 1e6,
            sigma_px: 2.0,
            colour_nm: None,
        },
    ];
    for stars in [&[][..], &outside[..]] {
        let out = g
            .render(&spec(40, 30, stars), &POISONED)
            .unwrap()
            .expected_e
            .unwrap();
        assert!(
            out.iter().all(|&v| v == 0.0),
            "poisoned or non-zero pixel left"
        );
    }
}

#[test]
fn stars_on_the_edges_lose_exactly_their_outside_flux() {
    let Some(mut g) = gpu() else { return };
    let (w, h) = (50u32, 40u32);
    let stars = [
        StarOnDetector {
            x_px: -0.5,
            y_px: 20.0,
            electrons_e: 1e5,
            sigma_px: 1.3,
            colour_nm: None,
        }, // half off the left edge
        StarOnDetector {
            x_px: 49.5,
            y_px: 39.5,
            electrons_e: 1e5,
            sigma_px: 1.0,
            colour_nm: None,
        }, // quarter on, corner
        StarOnDetector {
            x_px: 25.0,
            y_px: -3.0,
            electrons_e: 1e5,
            sigma_px: 1.0,
            colour_nm: None,
        }, // mostly off the top
    ];
    for s in &stars {
        let out = g
            .render(&spec(w, h, std::slice::from_ref(s)), &POISONED)
            .unwrap()
            .expected_e
            .unwrap();
        let total: f64 = out.iter().map(|&v| f64::from(v)).sum();
        let want = starplate::truth::electrons_in_frame(s, w, h);
        assert!(
            (total - want).abs() <= 1e-5 * s.electrons_e,
            "star {s:?}: {total} on frame, want {want}"
        );
    }
}

#[test]
fn flux_is_conserved_for_stars_inside_the_frame() {
    // CPU model: Σ pixels = electrons within the 6σ truncation (3.9e-9).
    // σ ≤ 2.5 px keeps the ±6σ box (15 px) inside a 64-px frame for centres in [20, 44].
    for s in random_stars(11, 50, 64, 64).iter().map(|s| StarOnDetector {
        x_px: 20.0 + s.x_px.rem_euclid(24.0),
        y_px: 20.0 + s.y_px.rem_euclid(24.0),
        sigma_px: s.sigma_px.min(2.5),
        ..*s
    }) {
        let img = render_expected(64, 64, std::slice::from_ref(&s));
        let total: f64 = img.iter().sum();
        assert!((total / s.electrons_e - 1.0).abs() < 1e-8, "{s:?}: {total}");
    }
    // GPU: within f32 accumulation, 1e-5.
    let Some(mut g) = gpu() else { return };
    let stars: Vec<_> = (0..20)
        .map(|i| StarOnDetector {
            x_px: 30.0 + f64::from(i) * 0.37,
            y_px: 25.0 + f64::from(i) * 0.11,
            electrons_e: 5e4,
            sigma_px: 0.5 + 0.1 * f64::from(i),
            colour_nm: None,
        })
        .collect();
    for s in &stars {
        let out = g
            .render(&spec(64, 64, std::slice::from_ref(s)), &POISONED)
            .unwrap()
            .expected_e
            .unwrap();
        let total: f64 = out.iter().map(|&v| f64::from(v)).sum();
        assert!((total / s.electrons_e - 1.0).abs() < 1e-5, "{s:?}: {total}");
    }
}

/// Centre of gravity of an image.
fn centroid(w: usize, img: &[f64]) -> (f64, f64) {
    let (mut sx, mut sy, mut s) = (0.0, 0.0, 0.0);
    for (i, &v) in img.iter().enumerate() {
        sx += v * (i % w) as f64;
        sy += v * (i / w) as f64;
        s += v;
    }
    (sx / s, sy / s)
}

#[test]
fn noiseless_centroid_equals_truth_at_random_subpixel_phases() {
    // The centre of gravity of a pixel-integrated Gaussian is E[round(X)], X ~ N(x, σ²), whose
    // bias is −Σ_k (−1)^(k+1) sin(2πkx) e^(−2π²k²σ²)/(πk) (the S-curve, see the next test):
    // ≤ e^(−2π²σ²)/π = 2.6e-4 px for σ ≥ 0.6 px. With the 6σ truncation (≪ 1e-6 px) and f32
    // on the GPU (≈ 1e-6 px), the 1e-3 px bound holds at every phase for σ ≥ 0.6 px.
    let mut g = gpu();
    let (w, h) = (48u32, 48u32);
    for k in 0..40u32 {
        let r = starplate::model::rng::draw(
            77,
            starplate::model::rng::Counter {
                index: k,
                frame: 0,
                purpose: starplate::model::rng::Purpose::Scene,
                draw: 1,
            },
        );
        let u = |i: usize| starplate::model::rng::uniform_open01(r[i]);
        let s = StarOnDetector {
            x_px: 20.0 + u(0) * 8.0,
            y_px: 20.0 + u(1) * 8.0,
            electrons_e: 1e4,
            sigma_px: 0.6 + 1.4 * u(2),
            colour_nm: None,
        };
        let (cx, cy) = centroid(w as usize, &render_expected(w, h, &[s]));
        assert!(
            (cx - s.x_px).abs() < 1e-3 && (cy - s.y_px).abs() < 1e-3,
            "CPU {s:?}: ({cx}, {cy})"
        );
        if let Some(g) = g.as_mut() {
            let img: Vec<f64> = g
                .render(&spec(w, h, &[s]), &POISONED)
                .unwrap()
                .expected_e
                .unwrap()
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            let (gx, gy) = centroid(w as usize, &img);
            assert!(
                (gx - s.x_px).abs() < 1e-3 && (gy - s.y_px).abs() < 1e-3,
                "GPU {s:?}: ({gx}, {gy})"
            );
        }
    }
}

/// The analytic S-curve of the centre of gravity of a pixel-integrated Gaussian.
fn scurve_bias(x: f64, sigma: f64) -> f64 {
    use std::f64::consts::PI;
    -(1..=6)
        .map(|k| {
            let k = f64::from(k);
            let sign = if k as i32 % 2 == 1 { 1.0 } else { -1.0 };
            sign * (2.0 * PI * k * x).sin() * (-2.0 * PI * PI * k * k * sigma * sigma).exp()
                / (PI * k)
        })
        .sum::<f64>()
}

#[test]
fn undersampled_centroid_bias_follows_the_analytic_s_curve() {
    // σ = 0.35 px: the bias reaches 2.9e-2 px; the model must reproduce it to 1e-8 px (the
    // k ≤ 6 series is exact to e^(−2π²·49·σ²) ≈ 1e-52; the 6σ truncation, 2e-9 of the flux at ~6σ, moves it by ~1e-8 px at most).
    let sigma = 0.35;
    let mut peak: f64 = 0.0;
    for i in 0..16 {
        let x = 20.0 + f64::from(i) / 16.0;
        let img = render_expected(
            48,
            48,
            &[StarOnDetector {
                x_px: x,
                y_px: 24.0,
                electrons_e: 1.0,
                sigma_px: sigma,
                colour_nm: None,
            }],
        );
        let (cx, _) = centroid(48, &img);
        let want = scurve_bias(x, sigma);
        assert!(
            ((cx - x) - want).abs() < 1e-8,
            "phase {}: bias {} vs analytic {}",
            i,
            cx - x,
            want
        );
        peak = peak.max((cx - x).abs());
    }
    assert!(
        peak > 0.02,
        "the S-curve must be visible at σ = 0.35 px (peak {peak})"
    );
}
