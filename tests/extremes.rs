//! Extreme but valid inputs give valid frames on the GPU (issue #9's numerical guards, first
//! part): magnitudes −1.5 and 16, exposures 10 µs and 60 s, 200,000 stars, an 8192 × 8192 frame.
//! "Valid": the render succeeds, every pixel was written (buffers are poisoned first), codes stay
//! within the ADC's range, the expected image is finite, and the physics is where it must be.

mod common;

use starplate::config::Config;
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::model::star::StarOnDetector;

const POISONED_EXPECTED: RenderOptions = RenderOptions {
    want_expected: true,
    poison: true,
};

fn star(x: f64, y: f64, e: f64) -> StarOnDetector {
    StarOnDetector {
        x_px: x,
        y_px: y,
        electrons_e: e,
        sigma_px: 1.0,
        colour_nm: None,
    }
}

#[test]
fn extreme_magnitudes_and_exposures_render_valid_frames() {
    let Some(mut g) = common::gpu() else { return };
    let mut cfg = Config::default();
    for (exposure, bright_mag, faint_mag) in [(1e-5, -1.5, 16.0), (60.0, -1.5, 16.0)] {
        cfg.detector.exposure_s = exposure;
        cfg.validate().unwrap();
        let e = |m: f64| cfg.scene_photometry().electrons_of_mag(m);
        let stars = [
            star(100.0, 100.0, e(bright_mag)),
            star(300.0, 300.0, e(faint_mag)),
        ];
        let spec = FrameSpec {
            psf_atlas: None,
            width_px: 512,
            height_px: 512,
            stars: &stars,
            detector: cfg.detector(),
            seed: 1,
            frame: 0,
        };
        let out = g.render(&spec, &POISONED_EXPECTED).unwrap();
        let max = (1u32 << cfg.detector.bit_depth) - 1;
        assert!(
            out.adu.iter().all(|&a| u32::from(a) <= max),
            "a code above the ADC's range"
        );
        let exp = out.expected_e.unwrap();
        assert!(
            exp.iter().all(|v| v.is_finite() && *v >= 0.0),
            "non-finite expected electrons"
        );
        // The bright star's core: saturated at 60 s (1.2e8 × 10^0.6 × 60 e⁻), and still far
        // above the sky at 10 µs (≈ 480 e⁻ in 0.15 of its flux ≈ 70 e⁻ ≈ 12 ADU over bias).
        let core = out.adu[100 * 512 + 100];
        let sky_mean = out.adu[..512 * 50]
            .iter()
            .map(|&a| f64::from(a))
            .sum::<f64>()
            / (512.0 * 50.0);
        if exposure > 1.0 {
            assert_eq!(u32::from(core), max, "60 s: the V = −1.5 core saturates");
            // Sky: (100 + 10 dark) e⁻/s × 60 s / 6 e⁻/ADU + bias 200 = 1300 ADU; the mean of
            // 25,600 pixels of σ ≈ 13.5 ADU has a standard error of 0.08 ADU.
            assert!((sky_mean - 1300.0).abs() < 0.5, "60 s sky {sky_mean}");
        } else {
            assert!(
                f64::from(core) > sky_mean + 8.0,
                "10 µs core {core} vs sky {sky_mean}"
            );
            assert!((sky_mean - 200.0).abs() < 0.5, "10 µs sky {sky_mean}");
        }
    }
}

#[test]
fn two_hundred_thousand_stars_and_an_8192_frame_render() {
    let Some(mut g) = common::gpu() else { return };
    let det = Config::default().detector();
    // 200,000 stars over 2048²: ~5 per 100 px², blended everywhere.
    let stars = common::random_stars(3, 200_000, 2048, 2048);
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: 2048,
        height_px: 2048,
        stars: &stars,
        detector: det,
        seed: 2,
        frame: 0,
    };
    let out = g.render(&spec, &POISONED_EXPECTED).unwrap();
    let exp = out.expected_e.unwrap();
    assert!(exp.iter().all(|v| v.is_finite()));
    // Flux: the expected image holds the stars' in-frame electrons (f32 sum of 4M pixels:
    // 1e-4 relative covers the accumulated rounding).
    let want: f64 = stars
        .iter()
        .map(|s| s.electrons_e * starplate::model::star::fraction_in_frame(s, 2048, 2048))
        .sum();
    let got: f64 = exp.iter().map(|&v| f64::from(v)).sum();
    assert!((got / want - 1.0).abs() < 1e-4, "{got} vs {want}");
    // 8192 × 8192 with a few stars: the renderer splits it into bands; the corners are sky.
    let few = [
        star(0.0, 0.0, 1e5),
        star(8191.0, 8191.0, 1e5),
        star(4096.0, 4096.0, 1e5),
    ];
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: 8192,
        height_px: 8192,
        stars: &few,
        detector: det,
        seed: 2,
        frame: 1,
    };
    let out = g
        .render(
            &spec,
            &RenderOptions {
                want_expected: false,
                poison: true,
            },
        )
        .unwrap();
    assert_eq!(out.adu.len(), 8192 * 8192);
    let max = (1u32 << 14) - 1;
    assert!(out
        .adu
        .iter()
        .all(|&a| u32::from(a) <= max && a != u16::MAX));
    assert!(out.adu[4096 * 8192 + 4096] > out.adu[4096 * 8192 + 4000] + 100);
}

#[test]
fn nan_and_infinity_are_refused_with_the_field_named_never_rendered() {
    use starplate::render::Renderer;
    let cfg = Config::default();
    let good = [star(10.0, 10.0, 1e4)];
    let cases: [(StarOnDetector, &str); 4] = [
        (star(f64::NAN, 10.0, 1e4), "stars[1].x_px"),
        (star(10.0, f64::INFINITY, 1e4), "stars[1].y_px"),
        (star(10.0, 10.0, f64::NAN), "stars[1].electrons_e"),
        (
            StarOnDetector {
                sigma_px: 0.0,
                ..star(10.0, 10.0, 1e4)
            },
            "stars[1].sigma_px",
        ),
    ];
    let mut renderers = vec![Renderer::Cpu];
    if let Some(g) = common::gpu() {
        renderers.push(Renderer::Gpu(Box::new(g)));
    }
    for r in renderers.iter_mut() {
        for (bad, key) in &cases {
            let stars = [good[0], *bad];
            let spec = FrameSpec {
                psf_atlas: None,
                width_px: 32,
                height_px: 32,
                stars: &stars,
                detector: cfg.detector(),
                seed: 1,
                frame: 0,
            };
            let e = r.render(&spec, &POISONED_EXPECTED).unwrap_err().to_string();
            assert!(e.contains(key), "{}: {e}", r.backend_name());
        }
        let mut det = cfg.detector();
        det.gain_e_per_adu = f64::NAN;
        let spec = FrameSpec {
            psf_atlas: None,
            width_px: 32,
            height_px: 32,
            stars: &good,
            detector: det,
            seed: 1,
            frame: 0,
        };
        let e = r.render(&spec, &POISONED_EXPECTED).unwrap_err().to_string();
        assert!(e.contains("detector.gain_e_per_adu"), "{e}");
        // Self-test: the good star alone renders.
        let ok = FrameSpec {
            psf_atlas: None,
            detector: cfg.detector(),
            ..spec
        };
        assert!(r.render(&ok, &POISONED_EXPECTED).is_ok());
    }
}
