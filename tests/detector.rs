//! Detector pass: noise statistics against theory on both backends, Poisson shape (χ²),
//! determinism, GPU ↔ CPU agreement, clipping and saturation.

mod common;

use common::{gpu, noiseless_detector, random_stars};
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::gpu::{GpuContext, GpuRenderer};
use starplate::model::detector::Detector;
use starplate::model::star::StarOnDetector;
use starplate::render::render_cpu;

const POISONED: RenderOptions = RenderOptions {
    want_expected: false,
    poison: true,
};

fn flat(w: u32, h: u32, det: Detector, seed: u64, frame: u32) -> FrameSpec<'static> {
    FrameSpec {
        psf_atlas: None,
        width_px: w,
        height_px: h,
        stars: &[],
        detector: det,
        seed,
        frame,
    }
}

/// Mean, variance and the standard errors of both, from the sample itself
/// (SE(var) = √((m₄ − s⁴)/N), valid for large N).
fn moments(v: &[u16]) -> (f64, f64, f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
    let (mut m2, mut m4) = (0.0, 0.0);
    for &x in v {
        let d = f64::from(x) - mean;
        m2 += d * d;
        m4 += d * d * d * d;
    }
    let (var, m4) = (m2 / (n - 1.0), m4 / n);
    (mean, var, (var / n).sqrt(), ((m4 - var * var) / n).sqrt())
}

/// Shot + read noise through gain, bias and rounding: mean λ/g + bias; variance
/// (λ + σ_r²)/g² + 1/12 (Sheppard's correction for rounding; exact to e^(−2π²σ²) with σ ≥ 3
/// ADU here). Each within 4 standard errors over 2^20 pixels.
fn check_statistics(mut render: impl FnMut(&FrameSpec) -> Vec<u16>, label: &str) {
    for lambda in [0.1, 1.0, 5.0, 9.9, 10.1, 30.0, 100.0, 1e3, 1e4, 1e5] {
        let gain = if lambda >= 1e4 { 4.0 } else { 1.0 };
        let det = Detector {
            defects: starplate::model::sensor::Defects::default(),
            sky_e: lambda,
            dark_e: 0.0,
            exposure_s: 1.0,
            pixel_pitch_um: 10.0,
            gain_e_per_adu: gain,
            bias_adu: 100.0,
            read_noise_e: 3.0,
            full_well_e: 1e7,
            bit_depth: 16,
            shot_noise: true,
            read_noise: true,
        };
        let seed = 1000 + lambda as u64;
        let adu = render(&flat(1024, 1024, det, seed, 0));
        let (mean, var, se_mean, se_var) = moments(&adu);
        let want_mean = lambda / gain + 100.0;
        let want_var = (lambda + 9.0) / (gain * gain) + 1.0 / 12.0;
        assert!(
            (mean - want_mean).abs() <= 4.0 * se_mean,
            "{label} seed {seed} λ={lambda}: mean {mean} vs {want_mean} (SE {se_mean})"
        );
        assert!(
            (var - want_var).abs() <= 4.0 * se_var,
            "{label} seed {seed} λ={lambda}: variance {var} vs {want_var} (SE {se_var})"
        );
    }
}

#[test]
fn cpu_noise_statistics_match_theory() {
    check_statistics(|s| render_cpu(s, &RenderOptions::default()).adu, "cpu");
}

#[test]
fn gpu_noise_statistics_match_theory() {
    let Some(mut g) = gpu() else { return };
    check_statistics(|s| g.render(s, &POISONED).unwrap().adu, "gpu");
}

fn ln_pmf(k: u32, lambda: f64) -> f64 {
    -lambda + f64::from(k) * lambda.ln() - libm::lgamma(f64::from(k) + 1.0)
}

/// Pearson χ² of integer samples against Poisson(λ), bins with ≥ 20 expected counts (tails
/// merged); returns (χ², degrees of freedom).
fn chi_square(samples: &[u16], lambda: f64) -> (f64, f64) {
    let n = samples.len() as f64;
    let kmax = (lambda + 12.0 * lambda.sqrt() + 20.0) as usize;
    let mut hist = vec![0f64; kmax + 1];
    for &s in samples {
        hist[(s as usize).min(kmax)] += 1.0;
    }
    let mut expect: Vec<f64> = (0..=kmax as u32)
        .map(|k| n * ln_pmf(k, lambda).exp())
        .collect();
    let tail: f64 = n - expect[..kmax].iter().sum::<f64>();
    expect[kmax] = tail.max(0.0);
    let (mut chi2, mut bins, mut acc_o, mut acc_e) = (0.0, 0.0, 0.0, 0.0);
    for (o, e) in hist.iter().zip(&expect) {
        acc_o += o;
        acc_e += e;
        if acc_e >= 20.0 {
            chi2 += (acc_o - acc_e).powi(2) / acc_e;
            bins += 1.0;
            (acc_o, acc_e) = (0.0, 0.0);
        }
    }
    if acc_e > 0.0 {
        chi2 += (acc_o - acc_e).powi(2) / acc_e.max(1e-300);
        bins += 1.0;
    }
    (chi2, bins - 1.0)
}

/// χ² critical value at z = 4 (p ≈ 3e-5), Wilson–Hilferty approximation.
fn chi2_critical(dof: f64) -> f64 {
    let a = 2.0 / (9.0 * dof);
    dof * (1.0 - a + 4.0 * a.sqrt()).powi(3)
}

fn shot_only(lambda: f64) -> Detector {
    Detector {
        sky_e: lambda,
        shot_noise: true,
        ..noiseless_detector()
    }
}

fn check_poisson_shape(mut render: impl FnMut(&FrameSpec) -> Vec<u16>, label: &str) {
    // λ = 3 and 9.5 exercise inversion, 10, 25 and 400 PTRS.
    for lambda in [3.0, 9.5, 10.0, 25.0, 400.0] {
        let adu = render(&flat(512, 512, shot_only(lambda), 7, 3));
        let (chi2, dof) = chi_square(&adu, lambda);
        assert!(
            chi2 <= chi2_critical(dof),
            "{label} λ={lambda}: χ² = {chi2:.1} with {dof} dof"
        );
        // Self-test: the same samples must fail against a 3 % different mean, or the check
        // has no power.
        let (wrong, wdof) = chi_square(&adu, lambda * 1.03);
        assert!(
            wrong > chi2_critical(wdof),
            "{label} λ={lambda}: χ² test cannot tell λ from 1.03 λ ({wrong:.1})"
        );
    }
}

#[test]
fn cpu_shot_noise_is_poisson_shaped() {
    check_poisson_shape(|s| render_cpu(s, &RenderOptions::default()).adu, "cpu");
}

#[test]
fn gpu_shot_noise_is_poisson_shaped() {
    let Some(mut g) = gpu() else { return };
    check_poisson_shape(|s| g.render(s, &POISONED).unwrap().adu, "gpu");
}

fn scene_spec(stars: &[StarOnDetector], seed: u64, frame: u32) -> FrameSpec<'_> {
    let det = starplate::config::Config::default().detector();
    FrameSpec {
        psf_atlas: None,
        width_px: 96,
        height_px: 80,
        stars,
        detector: det,
        seed,
        frame,
    }
}

#[test]
fn frames_are_deterministic_and_independent_of_history() {
    let Some(mut g) = gpu() else { return };
    let stars = random_stars(3, 60, 96, 80);
    let a = g.render(&scene_spec(&stars, 5, 4), &POISONED).unwrap().adu;
    for f in 0..4 {
        g.render(&scene_spec(&stars, 9, f), &POISONED).unwrap();
    }
    let b = g.render(&scene_spec(&stars, 5, 4), &POISONED).unwrap().adu;
    assert_eq!(a, b, "frame 4 changed after rendering other frames");
    let mut fresh: GpuRenderer = gpu().unwrap();
    fresh.set_max_band_bytes(16 * 4 * 96);
    let c = fresh
        .render(&scene_spec(&stars, 5, 4), &POISONED)
        .unwrap()
        .adu;
    assert_eq!(
        a, c,
        "a fresh device with 16-row bands must give the same bytes"
    );
    let d = g.render(&scene_spec(&stars, 6, 4), &POISONED).unwrap().adu;
    let e = g.render(&scene_spec(&stars, 5, 5), &POISONED).unwrap().adu;
    assert!(
        a != d && a != e,
        "seed and frame index must change the noise"
    );
    let cpu1 = render_cpu(&scene_spec(&stars, 5, 4), &RenderOptions::default()).adu;
    assert_eq!(
        cpu1,
        render_cpu(&scene_spec(&stars, 5, 4), &RenderOptions::default()).adu
    );
}

#[test]
fn the_u64_and_32_bit_philox_shaders_give_the_same_bytes() {
    let Some(g) = gpu() else { return };
    if !g.ctx.caps.int64 {
        eprintln!("adapter without SHADER_INT64: only the 32-bit variant exists here");
        return;
    }
    let mut wide = g;
    let ctx = GpuContext::with_int64(wide.ctx.backend(), false).unwrap();
    assert!(!ctx.caps.int64);
    let mut narrow = GpuRenderer::new(ctx).unwrap();
    let stars = random_stars(4, 200, 96, 80);
    for (seed, frame) in [(5, 4), (6, 0)] {
        let a = wide
            .render(&scene_spec(&stars, seed, frame), &POISONED)
            .unwrap()
            .adu;
        let b = narrow
            .render(&scene_spec(&stars, seed, frame), &POISONED)
            .unwrap()
            .adu;
        assert_eq!(a, b, "seed {seed} frame {frame}");
    }
}

#[test]
fn gpu_and_cpu_draw_the_same_noise() {
    // Same Philox words on both; f32 vs f64 only flips a comparison when a uniform lands
    // within ~1e-7 of a threshold, so almost every pixel must agree exactly and the rest by
    // at most a few counts.
    let Some(mut g) = gpu() else { return };
    let stars = random_stars(8, 400, 256, 256);
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: 256,
        height_px: 256,
        ..scene_spec(&stars, 11, 2)
    };
    // The scene's background has the host's Poisson tables; a zero background has none, so
    // that frame runs the shader variant without them (the stars' whole means inverted).
    assert!(starplate::model::detector::background_cdf(spec.detector.background_e()).is_some());
    assert!(starplate::model::detector::background_cdf(0.0).is_none());
    let mut no_tables = spec.clone();
    no_tables.detector.sky_e = 0.0;
    no_tables.detector.dark_e = 0.0;
    for spec in [&no_tables, &spec] {
        let gpu_adu = g.render(spec, &POISONED).unwrap().adu;
        let cpu_adu = render_cpu(spec, &RenderOptions::default()).adu;
        let differ = gpu_adu.iter().zip(&cpu_adu).filter(|(a, b)| a != b).count();
        let frac = differ as f64 / gpu_adu.len() as f64;
        eprintln!("GPU vs CPU: {differ} of {} pixels differ", gpu_adu.len());
        assert!(frac <= 1e-3, "{differ} pixels differ ({frac:.2e})");
    }
    let gpu_adu = g.render(&spec, &POISONED).unwrap().adu;
    // And a different seed on one side must disagree nearly everywhere (self-test).
    let other = render_cpu(
        &FrameSpec {
            psf_atlas: None,
            seed: 12,
            ..spec.clone()
        },
        &RenderOptions::default(),
    )
    .adu;
    let differ_other = gpu_adu.iter().zip(&other).filter(|(a, b)| a != b).count();
    assert!(differ_other as f64 > 0.5 * gpu_adu.len() as f64);
}

#[test]
fn full_well_clips_and_adc_saturates_on_the_gpu() {
    let Some(mut g) = gpu() else { return };
    let d = Detector {
        sky_e: 2e5,
        full_well_e: 1e5,
        gain_e_per_adu: 4.0,
        bias_adu: 10.0,
        ..noiseless_detector()
    };
    let adu = g.render(&flat(33, 7, d, 1, 0), &POISONED).unwrap().adu;
    assert!(
        adu.iter().all(|&a| a == 25_010),
        "full well: {:?}",
        &adu[..4]
    );
    let d8 = Detector { bit_depth: 8, ..d };
    let adu = g.render(&flat(33, 7, d8, 1, 0), &POISONED).unwrap().adu;
    assert!(
        adu.iter().all(|&a| a == 255),
        "8-bit ADC must saturate at 255"
    );
    // Rounding: 10.5 e⁻ at gain 1 → 11 (half up), 10.49 → 10.
    for (bg, want) in [(10.5, 11u16), (10.49, 10)] {
        let d = Detector {
            sky_e: bg,
            ..noiseless_detector()
        };
        let adu = g.render(&flat(5, 3, d, 1, 0), &POISONED).unwrap().adu;
        assert!(adu.iter().all(|&a| a == want), "{bg} e⁻ gave {:?}", adu);
    }
}

#[test]
fn frames_from_the_direct_star_pass_equal_frames_through_the_band_buffer() {
    // Without an expected image, a one-band, one-chunk frame of a width divisible by 4 has
    // its star pass write the detector's signal texture directly; the texture's other texels
    // are kept zero between frames (the tiles an earlier frame wrote and this one does not
    // are zeroed, gpu::renderer). With the expected image asked for, the same frame goes
    // through the band's buffer and its copy. Both must give the same bytes in every order
    // of frames: after a fresh texture, after a frame of other stars (the zeroing), after a
    // buffered frame (a full clear) and after a frame of another size (a full clear).
    let Some(mut direct) = gpu() else { return };
    let mut buffered = gpu().expect("a second renderer on the same adapter");
    let with_expected = RenderOptions {
        want_expected: true,
        poison: true,
    };
    let many = random_stars(31, 300, 256, 192);
    let few = random_stars(32, 40, 256, 192);
    let wide = random_stars(33, 200, 260, 192);
    fn frame(stars: &[StarOnDetector], w: u32, seed: u64) -> FrameSpec<'_> {
        FrameSpec {
            psf_atlas: None,
            width_px: w,
            height_px: 192,
            ..scene_spec(stars, seed, 3)
        }
    }
    let cases: [(&[StarOnDetector], u32, bool); 7] = [
        (&many, 256, false),
        (&few, 256, false),
        (&many, 256, false),
        (&few, 256, true),
        (&few, 256, false),
        (&wide, 260, false),
        (&many, 256, false),
    ];
    let mut last = Vec::new();
    for (i, &(stars, w, through_buffer)) in cases.iter().enumerate() {
        let spec = frame(stars, w, 40 + i as u64);
        let opts = if through_buffer {
            with_expected
        } else {
            POISONED
        };
        let got = direct.render(&spec, &opts).unwrap().adu;
        let want = buffered.render(&spec, &with_expected).unwrap().adu;
        assert_eq!(got, want, "case {i}");
        // Self-test: the frames differ from case to case (stale signal would show).
        assert_ne!(got, last, "case {i}");
        last = got;
    }
}
