//! Shared test helpers: the GPU under test (a missing adapter fails under CI=true), random
//! scenes, and the image comparator with its own must-fail self-test.
#![allow(dead_code, reason = "each test binary uses a different subset")]

use starplate::gpu::{GpuBackend, GpuContext, GpuRenderer};
use starplate::model::detector::Detector;
use starplate::model::rng::{draw, uniform_open01, Counter, Purpose};
use starplate::model::star::StarOnDetector;

/// The GPU renderer on the adapter the tests use (`STARPLATE_TEST_BACKEND`: vulkan by
/// default, lavapipe in CI). Without an adapter: a failure under CI=true, else a skip notice.
pub fn gpu() -> Option<GpuRenderer> {
    let backend = match std::env::var("STARPLATE_TEST_BACKEND").as_deref() {
        Ok("gl") => GpuBackend::Gl,
        Ok("auto") => GpuBackend::Auto,
        _ => GpuBackend::Vulkan,
    };
    match GpuContext::new(backend).and_then(GpuRenderer::new) {
        Ok(g) => {
            eprintln!("GPU under test: {}", g.ctx.describe());
            Some(g)
        }
        Err(e) if std::env::var("CI").as_deref() == Ok("true") => {
            panic!("CI=true and no GPU adapter: {e} (install mesa-vulkan-drivers)")
        }
        Err(e) => {
            eprintln!("SKIPPING GPU test, no adapter: {e}");
            None
        }
    }
}

/// A detector with every noise term off and gain 1: ADU = round(e + bias).
pub fn noiseless_detector() -> Detector {
    Detector {
        defects: starplate::model::sensor::Defects::default(),
        sky_e: 0.0,
        dark_e: 0.0,
        exposure_s: 1.0,
        pixel_pitch_um: 10.0,
        gain_e_per_adu: 1.0,
        bias_adu: 0.0,
        read_noise_e: 0.0,
        full_well_e: 1e7,
        bit_depth: 16,
        shot_noise: false,
        read_noise: false,
    }
}

/// `n` random stars over a `w` × `h` frame (and up to 10 px beyond its edges), σ 0.5–3 px,
/// 1e2–1e6 e⁻, from `seed`.
pub fn random_stars(seed: u64, n: u32, w: u32, h: u32) -> Vec<StarOnDetector> {
    (0..n)
        .map(|i| {
            let r = draw(
                seed,
                Counter {
                    index: i,
                    frame: 0,
                    purpose: Purpose::Scene,
                    draw: 7,
                },
            );
            let u = |k: usize| uniform_open01(r[k]);
            StarOnDetector {
                x_px: u(0) * (f64::from(w) + 20.0) - 10.5,
                y_px: u(1) * (f64::from(h) + 20.0) - 10.5,
                electrons_e: 10f64.powf(2.0 + 4.0 * u(2)),
                sigma_px: 0.5 + 2.5 * u(3),
                colour_nm: None,
            }
        })
        .collect()
}

/// Where and by how much two images differ most.
#[derive(Debug)]
pub struct Mismatch {
    pub index: usize,
    pub x: usize,
    pub y: usize,
    pub expected: f64,
    pub actual: f64,
    pub limit: f64,
}

/// Max |actual − expected| ≤ `tol_of_peak` × peak(expected), and no NaN. Returns the worst
/// pixel on failure.
pub fn compare_images(
    width: usize,
    expected: &[f64],
    actual: &[f32],
    tol_of_peak: f64,
) -> Result<f64, Mismatch> {
    assert_eq!(expected.len(), actual.len(), "image sizes differ");
    let peak = expected.iter().fold(0f64, |m, &v| m.max(v.abs()));
    let limit = tol_of_peak * peak.max(f64::MIN_POSITIVE);
    let mut worst = (0usize, 0f64);
    for (i, (&e, &a)) in expected.iter().zip(actual).enumerate() {
        let d = (f64::from(a) - e).abs();
        if d.is_nan() || d > worst.1 {
            worst = (i, if d.is_nan() { f64::INFINITY } else { d });
        }
    }
    if worst.1 > limit {
        let i = worst.0;
        return Err(Mismatch {
            index: i,
            x: i % width,
            y: i / width,
            expected: expected[i],
            actual: f64::from(actual[i]),
            limit,
        });
    }
    Ok(worst.1 / peak.max(f64::MIN_POSITIVE))
}
