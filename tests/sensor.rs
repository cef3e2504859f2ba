//! The sensor model (`model::sensor`, `shaders/sensor.wgsl`): GPU against its CPU twin with
//! every defect on; fixed patterns keyed by the sensor seed; blooming conserves charge; the
//! dark-current temperature law in frames; the cosmic-ray rate.

mod common;

use common::{gpu, noiseless_detector, random_stars};
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::model::detector::Detector;
use starplate::model::sensor::{self, Defects, FixedPattern, SensorBand};
use starplate::model::star::StarOnDetector;
use starplate::render::render_cpu;

const POISONED: RenderOptions = RenderOptions {
    want_expected: true,
    poison: true,
};

/// Every defect on, at rates high enough to show in a small frame.
fn all_defects() -> Defects {
    Defects {
        sensor_seed: 7,
        prnu_sigma: 0.02,
        dsnu_sigma: 0.4,
        hot_pixel_fraction: 0.01,
        hot_pixel_factor: 40.0,
        dead_pixel_fraction: 0.005,
        bad_column_fraction: 0.02,
        column_offset_sigma_adu: 3.0,
        vignetting_corner: 0.2,
        blooming: true,
        adc_inl_adu: 4.0,
        cosmic_rate_per_cm2_s: 2e4,
        depletion_depth_um: 15.0,
    }
}

/// The default configuration's detector (its noise, gain and ADC) with every defect: its
/// 11 e⁻ background as sky 7 e⁻ and dark 4 e⁻, a 1 s exposure and 10 µm pixels (~400 cosmic
/// rays in 160 × 128 px).
fn noisy_with_every_defect() -> Detector {
    Detector {
        defects: all_defects(),
        sky_e: 7.0,
        dark_e: 4.0,
        exposure_s: 1.0,
        pixel_pitch_um: 10.0,
        ..starplate::config::Config::default().detector()
    }
}

fn spec<'a>(stars: &'a [StarOnDetector], det: Detector, seed: u64, frame: u32) -> FrameSpec<'a> {
    FrameSpec {
        psf_atlas: None,
        width_px: 160,
        height_px: 128,
        stars,
        detector: det,
        seed,
        frame,
    }
}

/// A noiseless detector with `defects`, `full_well_e`, sky 6 e⁻ and dark 4 e⁻.
fn noiseless_with(defects: Defects, full_well_e: f64) -> Detector {
    Detector {
        sky_e: 6.0,
        dark_e: 4.0,
        bias_adu: 100.0,
        full_well_e,
        defects,
        ..noiseless_detector()
    }
}

#[test]
fn frames_read_back_in_place_equal_frames_read_back_through_staging() {
    // On a CPU adapter the renderer maps the detector's own buffers (`GpuContext::
    // map_storage`); elsewhere, or when not allowed, it copies them to staging buffers first.
    // Both readbacks of the same frames must give the same bytes: a plain frame with and
    // without its expected image, and a frame with every defect (its expected image copied
    // out before the sensor terms change the band in place).
    let Some(mut mapped) = gpu() else { return };
    // lavapipe (a CPU adapter through Vulkan) maps storage buffers; llvmpipe through wgpu's
    // GL backend cannot, and then both renderers stage.
    let lavapipe = mapped.ctx.info.device_type == wgpu::DeviceType::Cpu
        && mapped.ctx.info.backend == wgpu::Backend::Vulkan;
    assert!(
        mapped.ctx.map_storage || !lavapipe,
        "lavapipe reads back in place"
    );
    let ctx = starplate::gpu::GpuContext::with_options(mapped.ctx.backend(), true, false).unwrap();
    assert!(!ctx.map_storage);
    let mut staged = starplate::gpu::GpuRenderer::new(ctx).unwrap();
    let stars = random_stars(23, 60, 160, 128);
    let plain = Detector {
        defects: Defects::default(),
        ..noisy_with_every_defect()
    };
    for (det, want_expected) in [
        (plain, true),
        (plain, false),
        (noisy_with_every_defect(), true),
    ] {
        let s = spec(&stars, det, 4, 2);
        let opts = RenderOptions {
            want_expected,
            poison: true,
        };
        let (a, b) = (
            mapped.render(&s, &opts).unwrap(),
            staged.render(&s, &opts).unwrap(),
        );
        assert_eq!(a.adu, b.adu, "frames (expected image: {want_expected})");
        assert_eq!(a.expected_e.is_some(), want_expected);
        assert_eq!(a.expected_e, b.expected_e, "expected images");
        // Self-test: a different seed must not read back the same frame.
        let other = staged.render(&spec(&stars, det, 5, 2), &opts).unwrap();
        assert_ne!(a.adu, other.adu);
    }
}

#[test]
fn gpu_sensor_pass_matches_the_cpu_twin_noiseless() {
    let Some(mut g) = gpu() else { return };
    let stars = random_stars(21, 80, 160, 128);
    // A low full well blooms many star cores (the GPU walks only the listed columns, from
    // their first pixel above full well; the CPU twin walks every column from row 0).
    let low = noiseless_with(all_defects(), 4e3);
    let s = spec(&stars, low, 3, 1);
    let (a, c) = (g.render(&s, &POISONED).unwrap(), render_cpu(&s, &POISONED));
    let unbloomed = render_cpu(
        &spec(
            &stars,
            noiseless_with(
                Defects {
                    blooming: false,
                    ..all_defects()
                },
                4e3,
            ),
            3,
            1,
        ),
        &POISONED,
    );
    let bloomed = c
        .adu
        .iter()
        .zip(&unbloomed.adu)
        .filter(|(x, y)| x != y)
        .count();
    let differ = a.adu.iter().zip(&c.adu).filter(|(x, y)| x != y).count();
    let worst = a
        .adu
        .iter()
        .zip(&c.adu)
        .map(|(x, y)| (i32::from(*x) - i32::from(*y)).abs())
        .max()
        .unwrap();
    eprintln!(
        "blooming: {bloomed} pixels changed by it; GPU vs CPU {differ} differ, worst {worst}"
    );
    assert!(bloomed > 100, "the case must bloom: {bloomed}");
    assert!(
        worst <= 1 && differ * 1000 <= a.adu.len(),
        "{differ} differ, worst {worst}"
    );

    let det = noiseless_with(all_defects(), 2e5);
    let s = spec(&stars, det, 3, 1);
    let a = g.render(&s, &POISONED).unwrap();
    let c = render_cpu(&s, &POISONED);
    assert!(!c.cosmic_rays.is_empty(), "the test needs cosmic rays");
    assert_eq!(a.cosmic_rays, c.cosmic_rays);
    // Noiseless: ADU = round(lambda + offsets). f16 maps are shared, so the backends differ by
    // f32 rounding of lambda (~1e-7 relative of ~2e5 e-: < 0.05 ADU) and the blooming walk's f32
    // sums; a rounding tie can flip one code.
    let worst = a
        .adu
        .iter()
        .zip(&c.adu)
        .map(|(x, y)| (i32::from(*x) - i32::from(*y)).abs())
        .max()
        .unwrap();
    let differ = a.adu.iter().zip(&c.adu).filter(|(x, y)| x != y).count();
    eprintln!("sensor pass GPU vs CPU: {differ} codes differ, worst {worst}");
    assert!(
        worst <= 1 && differ * 1000 <= a.adu.len(),
        "{differ} differ, worst {worst}"
    );
    // The expected image stays the noiseless star signal on both.
    let (ea, ec) = (a.expected_e.unwrap(), c.expected_e.unwrap());
    assert!(ea
        .iter()
        .zip(&ec)
        .all(|(x, y)| (x - y).abs() <= 1e-3 * y.abs().max(1.0)));
    // Self-test: another sensor seed must change the frame.
    let other = render_cpu(
        &spec(
            &stars,
            noiseless_with(
                Defects {
                    sensor_seed: 8,
                    ..all_defects()
                },
                2e5,
            ),
            3,
            1,
        ),
        &POISONED,
    );
    assert!(other.adu.iter().zip(&c.adu).filter(|(x, y)| x != y).count() > a.adu.len() / 4);
}

#[test]
fn gpu_and_cpu_draw_the_same_noise_with_every_defect() {
    let Some(mut g) = gpu() else { return };
    let stars = random_stars(22, 120, 160, 128);
    let det = noisy_with_every_defect();
    let s = spec(&stars, det, 5, 2);
    let a = g.render(&s, &POISONED).unwrap().adu;
    let c = render_cpu(&s, &POISONED).adu;
    let differ = a.iter().zip(&c).filter(|(x, y)| x != y).count();
    eprintln!("noisy, every defect: {differ} of {} codes differ", a.len());
    // As in tests/detector.rs: the same words; f32 and f64 flip a comparison rarely.
    assert!(differ * 500 <= a.len(), "{differ} differ");
}

/// A background of 30 e⁻ and more puts every pixel pair on the PTRS list, and without a
/// table (a mean past ~30 e⁻ has none) the main pass must not invert it pixel by pixel. An
/// odd count of pairs a band (161 × 17 px: 1,369 pairs), every defect with blooming: GPU and
/// CPU twin agree as above (the pass that takes two pairs an invocation once listed a pair
/// past the band's end there, which overran the list into the bloom list's count).
#[test]
fn a_bright_background_with_an_odd_pair_count_matches_the_cpu_twin() {
    let Some(mut g) = gpu() else { return };
    let (w, h) = (161u32, 17u32);
    assert_eq!((w * h).div_ceil(2) % 2, 1, "an odd count of pairs");
    let stars = random_stars(24, 30, w, h);
    for sky_e in [45.0, 120.0] {
        // A low full well: star cores bloom (the bloom list is the one the overrun hit).
        let det = Detector {
            sky_e,
            full_well_e: 4e3,
            ..noisy_with_every_defect()
        };
        let s = FrameSpec {
            width_px: w,
            height_px: h,
            ..spec(&stars, det, 7, 1)
        };
        let a = g.render(&s, &POISONED).unwrap().adu;
        let c = render_cpu(&s, &POISONED).adu;
        let differ = a.iter().zip(&c).filter(|(x, y)| x != y).count();
        eprintln!("sky {sky_e}: {differ} of {} codes differ", a.len());
        // At most one code: f32 and f64 flip a comparison rarely (0 of 2,737 measured at both
        // skies), and the overrun this test guards against left two pairs undigitised.
        assert!(differ <= 1, "sky {sky_e}: {differ} of {} differ", a.len());
        // Self-test: another seed differs in most codes.
        let other = FrameSpec {
            seed: 8,
            ..s.clone()
        };
        let other = render_cpu(&other, &POISONED).adu;
        assert!(a.iter().zip(&other).filter(|(x, y)| x != y).count() * 2 > a.len());
    }
}

/// Frames wider than `MAX_UNIFORM_COLUMNS` read their column offsets from storage instead of
/// the uniform block: a 4,100 × 24 frame with every defect, noiseless and noisy, against the
/// CPU twin as in the tests above (and the column offsets visibly there: the self-test of
/// the same frame without them differs in most codes).
#[test]
fn frames_wider_than_the_uniform_column_block_keep_their_column_offsets() {
    let Some(mut g) = gpu() else { return };
    let (w, h) = (starplate::gpu::shaders::MAX_UNIFORM_COLUMNS + 4, 24);
    let stars = random_stars(23, 60, w, h);
    let noisy = noisy_with_every_defect();
    for det in [noiseless_with(all_defects(), 1e5), noisy] {
        let s = FrameSpec {
            width_px: w,
            height_px: h,
            ..spec(&stars, det, 6, 1)
        };
        let a = g.render(&s, &POISONED).unwrap().adu;
        let c = render_cpu(&s, &POISONED).adu;
        let differ = a.iter().zip(&c).filter(|(x, y)| x != y).count();
        assert!(differ * 500 <= a.len(), "{differ} of {} differ", a.len());
        let flat = Detector {
            defects: Defects {
                column_offset_sigma_adu: 0.0,
                bad_column_fraction: 0.0,
                ..det.defects
            },
            ..det
        };
        let without = render_cpu(
            &FrameSpec {
                detector: flat,
                ..s
            },
            &POISONED,
        )
        .adu;
        let changed = without.iter().zip(&a).filter(|(x, y)| x != y).count();
        assert!(
            changed * 2 > a.len(),
            "only {changed} codes carry column offsets"
        );
    }
}

#[test]
fn bands_of_16_rows_give_the_same_frame_with_every_defect_but_blooming() {
    // The GPU's blooming walk stops at a band's edge (a band is one binding; frames taller than
    // one binding are rare), so it is off here; every other term must not see the bands.
    let Some(mut g) = gpu() else { return };
    let stars = random_stars(23, 120, 160, 128);
    let det = Detector {
        defects: Defects {
            blooming: false,
            ..all_defects()
        },
        ..noisy_with_every_defect()
    };
    let s = spec(&stars, det, 5, 3);
    let whole = g.render(&s, &POISONED).unwrap();
    let mut banded = gpu().unwrap();
    banded.set_max_band_bytes(16 * 4 * 160);
    let parts = banded.render(&s, &POISONED).unwrap();
    assert!(!whole.cosmic_rays.is_empty(), "the test needs cosmic rays");
    assert_eq!(whole.adu, parts.adu, "16-row bands changed the frame");
    let c = render_cpu(&s, &POISONED).adu;
    let differ = c.iter().zip(&parts.adu).filter(|(x, y)| x != y).count();
    assert!(differ * 500 <= c.len(), "{differ} differ from the CPU twin");
}

/// Frames taller than one binding are drawn in bands, and the GPU walks each band's columns on
/// their own; with blooming the bands end only where no bloom can cross
/// (`sensor::bloom_free_edges`), so banding does not change the frame. A 160 × 256 frame in
/// bands of at most 96 rows, with a bright star (1e5 e⁻ against a 4e3 e⁻ full well) at row 94
/// whose bloom runs across row 96, the first nominal edge (the self-test: rows on both sides
/// differ from the frame without blooming), among faint stars. The frame equals the one-band
/// frame exactly and the CPU twin's whole-column walk as closely as that does; a bloom longer
/// than the frame leaves no edge at all and is refused by key.
#[test]
fn blooming_bands_end_where_no_bloom_crosses() {
    let Some(mut g) = gpu() else { return };
    let (w, h) = (160, 256);
    let mut stars: Vec<StarOnDetector> = random_stars(24, 40, w, h)
        .into_iter()
        .map(|s| StarOnDetector {
            electrons_e: s.electrons_e.min(1.5e3),
            ..s
        })
        .collect();
    let bright = StarOnDetector {
        x_px: 70.3,
        y_px: 94.4,
        electrons_e: 1e5,
        sigma_px: 1.0,
        colour_nm: None,
    };
    stars.push(bright);
    let defects = Defects {
        cosmic_rate_per_cm2_s: 2e3,
        ..all_defects()
    };
    let det = noiseless_with(defects, 4e3);
    fn frame(stars: &[StarOnDetector], det: Detector) -> FrameSpec<'_> {
        FrameSpec {
            width_px: 160,
            height_px: 256,
            ..spec(stars, det, 7, 1)
        }
    }
    let s = frame(&stars, det);
    let whole = g.render(&s, &POISONED).unwrap();
    let c = render_cpu(&s, &POISONED);
    let flat = render_cpu(
        &frame(
            &stars,
            noiseless_with(
                Defects {
                    blooming: false,
                    ..defects
                },
                4e3,
            ),
        ),
        &POISONED,
    );
    for row in [90usize, 92, 97, 99] {
        let i = row * w as usize + 70;
        assert_ne!(c.adu[i], flat.adu[i], "row {row} is not bloomed");
    }
    let mut banded = gpu().unwrap();
    banded.set_max_band_bytes(104 * 4 * u64::from(w));
    assert_eq!(banded.band_rows(w, h), 96);
    let parts = banded.render(&s, &POISONED).unwrap();
    assert!(!whole.cosmic_rays.is_empty(), "the test needs cosmic rays");
    let moved = whole
        .adu
        .iter()
        .zip(&parts.adu)
        .filter(|(x, y)| x != y)
        .count();
    assert_eq!(moved, 0, "bands changed {moved} codes of the bloomed frame");
    let differ = c.adu.iter().zip(&parts.adu).filter(|(x, y)| x != y).count();
    assert!(
        differ * 1000 <= c.adu.len(),
        "{differ} differ from the CPU twin"
    );
    // A bloom longer than the frame: no band edge is safe.
    let huge = [StarOnDetector {
        electrons_e: 1e8,
        ..bright
    }];
    let err = banded.render(&frame(&huge, det), &POISONED).unwrap_err();
    assert!(err.to_string().contains("defects.blooming"), "{err}");
}

fn pattern(seed: u64) -> std::sync::Arc<FixedPattern> {
    sensor::fixed_pattern(
        &Defects {
            sensor_seed: seed,
            ..all_defects()
        },
        160,
        128,
    )
}

#[test]
fn fixed_patterns_repeat_for_a_sensor_seed_and_differ_for_another() {
    let (a, b, c) = (pattern(7), pattern(8), pattern(7));
    assert_eq!(a.packed, c.packed);
    assert_eq!(a.hot, c.hot, "hot pixels stay in place");
    assert_ne!(a.packed, b.packed);
    assert_ne!(a.hot, b.hot);
    let n = 160.0 * 128.0;
    // Rates: hot 1 % of 20,480 (σ ≈ 14), dead 0.5 % plus 2 % of columns.
    let hot = a.hot.len() as f64;
    assert!(
        (hot - 0.01 * n).abs() < 5.0 * (0.01 * n).sqrt(),
        "hot {hot}"
    );
    let dead_cols = (0..160)
        .filter(|&c| (0..128).all(|r| a.at(r * 160 + c).0 == 0.0))
        .count();
    assert!((1..=10).contains(&dead_cols), "dead columns {dead_cols}");
    // PRNU: the response at the centre has σ ≈ 2 % (vignetting ~0 there).
    let centre: Vec<f64> = (54..74)
        .flat_map(|r| (70..90).map(move |c| r * 160 + c))
        .map(|p| a.at(p).0)
        .filter(|&g| g > 0.0)
        .collect();
    let m = centre.iter().sum::<f64>() / centre.len() as f64;
    let sd = (centre.iter().map(|g| (g - m).powi(2)).sum::<f64>() / centre.len() as f64).sqrt();
    assert!(
        (sd - 0.02).abs() < 0.004 && (m - 1.0).abs() < 0.01,
        "PRNU mean {m} sd {sd}"
    );
    // Frames: the same sensor seed, other frames: hot pixels stay hot.
    let stars: Vec<StarOnDetector> = Vec::new();
    let det = noiseless_with(
        Defects {
            cosmic_rate_per_cm2_s: 0.0,
            ..all_defects()
        },
        2e5,
    );
    let f1 = render_cpu(&spec(&stars, det, 1, 0), &POISONED).adu;
    let f2 = render_cpu(&spec(&stars, det, 9, 5), &POISONED).adu;
    assert_eq!(f1, f2, "noiseless frames of one sensor do not change");
    for &p in &a.hot {
        // Bias 100 + sky 6 g + dark 4 d; a hot pixel has d ≥ 40 × 0.2 (log-normal, 4σ).
        assert!(f1[p as usize] > 130, "hot pixel {p}: {}", f1[p as usize]);
    }
}

/// One column, noiseless: a star far above full well blooms; the column's charge is the
/// signal plus background (nothing lost while the spill stays inside the frame).
fn bloom_total(mut render: impl FnMut(&FrameSpec) -> Vec<u16>) -> (f64, f64, usize) {
    let stars = [StarOnDetector {
        x_px: 80.0,
        y_px: 64.0,
        electrons_e: 4e6,
        sigma_px: 1.0,
        colour_nm: None,
    }];
    let d = Defects {
        blooming: true,
        sensor_seed: 3,
        ..Defects::default()
    };
    // full well 2e4: the core holds ~1.6e6 e- in its column, ~80 pixels' worth.
    let det = Detector {
        sky_e: 0.0,
        dark_e: 0.0,
        bias_adu: 0.0,
        ..noiseless_with(d, 2e4)
    };
    let adu = render(&spec(&stars, det, 1, 0));
    let total: f64 = adu.iter().map(|&v| f64::from(v)).sum();
    let col: Vec<u16> = (0..128).map(|r| adu[r * 160 + 80]).collect();
    let saturated = col.iter().filter(|&&v| f64::from(v) >= 2e4 - 0.5).count();
    let expect = 4e6 * starplate::model::star::fraction_in_frame(&stars[0], 160, 128);
    (total, expect, saturated)
}

#[test]
fn blooming_conserves_charge_on_both_backends() {
    let (t, e, sat) = bloom_total(|s| render_cpu(s, &POISONED).adu);
    eprintln!("CPU: total {t}, expected {e}, {sat} saturated pixels in the column");
    // Rounding: each pixel's code rounds its charge, ±0.5 e- a pixel over 20,480 pixels at most,
    // but only the ~300 pixels with charge carry any: ±150 e- in 4e6.
    assert!(
        (t - e).abs() < 200.0 && sat > 40,
        "CPU total {t} vs {e}, {sat} saturated"
    );
    let Some(mut g) = gpu() else { return };
    let (t, e, sat) = bloom_total(|s| g.render(s, &POISONED).unwrap().adu);
    eprintln!("GPU: total {t}, expected {e}, {sat} saturated");
    assert!(
        (t - e).abs() < 200.0 && sat > 40,
        "GPU total {t} vs {e}, {sat} saturated"
    );
    // Self-test: without blooming the well clips and charge is lost.
    let d = Defects {
        blooming: false,
        vignetting_corner: 0.01,
        sensor_seed: 3,
        ..Defects::default()
    };
    let stars = [StarOnDetector {
        x_px: 80.0,
        y_px: 64.0,
        electrons_e: 4e6,
        sigma_px: 1.0,
        colour_nm: None,
    }];
    let det = Detector {
        sky_e: 0.0,
        dark_e: 0.0,
        bias_adu: 0.0,
        ..noiseless_with(d, 2e4)
    };
    let clipped: f64 = render_cpu(&spec(&stars, det, 1, 0), &POISONED)
        .adu
        .iter()
        .map(|&v| f64::from(v))
        .sum();
    assert!(clipped < 0.5 * e, "clipping must lose charge: {clipped}");
}

#[test]
fn blooming_loses_only_what_runs_off_the_column() {
    // The CPU twin reports the charge lost at the band's ends.
    let p = sensor::fixed_pattern(
        &Defects {
            vignetting_corner: 1e-9,
            sensor_seed: 11,
            ..Defects::default()
        },
        1,
        8,
    );
    let b = SensorBand {
        width: 1,
        row0: 0,
        rows: 8,
        sky_e: 0.0,
        dark_e: 0.0,
        base_e: 0.0,
        spread_e: 0.0,
        full_well_e: 10.0,
        blooming: true,
    };
    let mut s = vec![0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 0.0];
    let lost = sensor::apply(&b, &p, &[], &mut s);
    let kept: f64 = s.iter().sum();
    assert!(
        (kept + lost - 100.0).abs() < 1e-9,
        "kept {kept} lost {lost}"
    );
    assert!(
        (lost - 20.0).abs() < 1e-6 && s.iter().all(|&v| (v - 10.0).abs() < 1e-3 * 10.0),
        "{s:?}"
    );
}

#[test]
fn dark_current_follows_its_temperature_law_in_frames() {
    let mut cfg = starplate::config::Config::default();
    cfg.detector.background_e_per_s = 0.0;
    cfg.detector.exposure_s = 10.0;
    cfg.detector.read_noise = false;
    cfg.defects.dsnu_sigma = 0.3;
    let stars: Vec<StarOnDetector> = Vec::new();
    let mean_dark = |t: f64| {
        let mut c = cfg.clone();
        c.detector.temperature_c = t;
        let det = c.detector();
        let adu = render_cpu(&spec(&stars, det, 4, 0), &RenderOptions::default()).adu;
        let m = adu.iter().map(|&v| f64::from(v)).sum::<f64>() / adu.len() as f64;
        (m - det.bias_adu) * det.gain_e_per_adu
    };
    // 10 e-/s at 20 C doubling every 6 C: 100 e- at 20 C, 400 e- at 32 C, 25 e- at 8 C.
    for (t, want) in [(20.0, 100.0), (32.0, 400.0), (8.0, 25.0)] {
        let got = mean_dark(t);
        // Standard error of the mean over 20,480 pixels: sqrt(want (1 + 0.09)) / 143 < 0.2 e-;
        // gain quantisation ±6/sqrt(12) per pixel adds < 0.02; DSNU's log-normal has mean 1 but
        // a sample mean within ~0.3 % of it.
        assert!(
            (got - want).abs() < 0.01 * want + 0.5,
            "{t} C: {got} e- vs {want}"
        );
    }
}

#[test]
fn cosmic_ray_rate_matches_its_configured_value() {
    let d = Detector {
        defects: Defects {
            cosmic_rate_per_cm2_s: 5.0,
            ..Defects::default()
        },
        exposure_s: 2.0,
        pixel_pitch_um: 10.0,
        ..noiseless_detector()
    };
    // 1000 x 1000 px of 10 um = 1 cm2: 10 hits a frame on average.
    let mean = sensor::cosmic_mean(&d, 1000, 1000);
    assert!((mean - 10.0).abs() < 1e-9);
    let frames = 400;
    let n: usize = (0..frames)
        .map(|f| sensor::cosmic_rays(&d, 1000, 1000, 17, f).len())
        .sum();
    let rate = n as f64 / f64::from(frames) / 2.0;
    // 4000 expected hits: σ = 63, i.e. 1.6 % of the rate; 4σ.
    assert!(
        (rate - 5.0).abs() < 4.0 * 5.0 / 4000f64.sqrt(),
        "rate {rate} per cm2 per s"
    );
    // The deposits carry the hits' charge (all inside the frame for tracks away from edges).
    let rays = sensor::cosmic_rays(&d, 1000, 1000, 17, 3);
    let q: f64 = sensor::deposits(&rays, 1000, 1000)
        .iter()
        .map(|x| x.1)
        .sum();
    let want: f64 = rays.iter().map(|r| r.electrons_e).sum();
    assert!(q <= want * (1.0 + 1e-12) && q > 0.9 * want, "{q} of {want}");
    // Self-test: double the rate, double the count.
    let d2 = Detector {
        defects: Defects {
            cosmic_rate_per_cm2_s: 10.0,
            ..d.defects
        },
        ..d
    };
    let n2: usize = (0..frames)
        .map(|f| sensor::cosmic_rays(&d2, 1000, 1000, 17, f).len())
        .sum();
    assert!(n2 as f64 > 1.8 * n as f64);
}
