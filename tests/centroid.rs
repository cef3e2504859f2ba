//! The centroider on the renderer's frames (GPU, lavapipe in CI): accuracy against the truth
//! within the Cramér–Rao bound, the false-alarm rate of star-free frames, and the readers of
//! the frames it consumes.

mod common;

use starplate::benchmark::centroid::{bench_detector, sky_variance_e2};
use starplate::centroid::crlb::{crlb_position, flux_of_snr, CrlbInput};
use starplate::centroid::fit::GaussianPsf;
use starplate::centroid::image::Image;
use starplate::centroid::matching::{match_stars, TruthPoint};
use starplate::centroid::{centroid_frame, CentroidParams, Method};
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::io::read::{read_frame, FrameData};
use starplate::model::rng::{draw, uniform_open01, Counter, Purpose};
use starplate::model::star::StarOnDetector;

/// A 16×16 grid of SNR-`snr` stars, σ = 1 px, at random phases, on a 384² frame.
fn grid(snr: f64, seed: u64) -> (Vec<StarOnDetector>, f64) {
    let flux = flux_of_snr(snr, sky_variance_e2(&bench_detector()), 1.0);
    let stars = (0..256)
        .map(|i| {
            let r = draw(
                seed,
                Counter {
                    index: i,
                    frame: 0,
                    purpose: Purpose::Scene,
                    draw: 21,
                },
            );
            StarOnDetector {
                x_px: 24.0 * f64::from(i % 16) + 12.0 + uniform_open01(r[0]) - 0.5,
                y_px: 24.0 * f64::from(i / 16) + 12.0 + uniform_open01(r[1]) - 0.5,
                electrons_e: flux,
                sigma_px: 1.0,
                colour_nm: None,
            }
        })
        .collect();
    (stars, flux)
}

fn truth(stars: &[StarOnDetector], shift_px: f64) -> Vec<TruthPoint> {
    stars
        .iter()
        .enumerate()
        .map(|(i, s)| TruthPoint {
            id: i as u32,
            x_px: s.x_px + shift_px,
            y_px: s.y_px,
        })
        .collect()
}

/// RMS of the matched errors over the mean CRLB, and the largest |error|/CRLB of a star.
fn accuracy_vs_bound(
    stars: &[StarOnDetector],
    flux: f64,
    measured: &[starplate::centroid::Centroid],
    shift_px: f64,
) -> (f64, f64, usize) {
    let det = bench_detector();
    let t = truth(stars, shift_px);
    let pairs = match_stars(&t, measured, 2.0);
    let mut worst: f64 = 0.0;
    let mut var_sum = 0.0;
    let mut sq_sum = 0.0;
    for p in &pairs {
        let s = &stars[p.truth];
        let c = CrlbInput {
            phase_x_px: s.x_px - s.x_px.round(),
            phase_y_px: s.y_px - s.y_px.round(),
            flux_e: flux,
            background_e: det.background_e(),
            read_noise_e: det.read_noise_e,
            gain_e_per_adu: det.gain_e_per_adu,
            fit_background: true,
        };
        let (bx, by) = crlb_position(&GaussianPsf { sigma_px: 1.0 }, &c, 8);
        worst = worst.max((p.dx_px / bx).abs()).max((p.dy_px / by).abs());
        var_sum += bx * bx + by * by;
        sq_sum += p.dx_px * p.dx_px + p.dy_px * p.dy_px;
    }
    ((sq_sum / var_sum).sqrt(), worst, pairs.len())
}

#[test]
fn centroids_of_gpu_frames_agree_with_the_truth_within_the_cramer_rao_bound() {
    let Some(mut gpu) = common::gpu() else { return };
    let det = bench_detector();
    let (stars, flux) = grid(100.0, 5);
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: 384,
        height_px: 384,
        stars: &stars,
        detector: det,
        seed: 77,
        frame: 0,
    };
    let adu = gpu.render(&spec, &RenderOptions::default()).unwrap().adu;
    let img = Image::new(384, 384, &adu).unwrap();
    let mut p = CentroidParams {
        method: Method::Gauss,
        ..Default::default()
    };
    p.detect.gain_e_per_adu = Some(det.gain_e_per_adu);
    let rep = centroid_frame(&img, &p, None).unwrap();
    let (ratio, worst, matched) = accuracy_vs_bound(&stars, flux, &rep.stars, 0.0);
    assert_eq!(matched, 256, "every SNR-100 star is found");
    // 512 per-axis errors: their RMS over the bound has a standard error of 1/√1024 ≈ 3 %;
    // an efficient fit sits at ≈1.02 (BENCHMARKS.md), so [0.85, 1.15] is a 5σ band. The worst
    // of 512 Gaussian deviates exceeds 5σ with probability 512·5.7e-7 = 3e-4.
    assert!((0.85..1.15).contains(&ratio), "rms / CRLB = {ratio}");
    assert!(worst < 5.0, "worst star at {worst} x its CRLB");
    // Self-test that must fail: truth shifted by 2 bounds (0.024 px) breaks the band.
    let (shifted, _, _) = accuracy_vs_bound(&stars, flux, &rep.stars, 0.024);
    assert!(shifted > 1.15, "a shifted truth still passes: {shifted}");
    // The fit's own uncertainty estimate agrees with the bound within the same band.
    let sig: f64 = rep.stars.iter().map(|c| c.sigma_x_px).sum::<f64>() / rep.stars.len() as f64;
    let (bx, _) = crlb_position(
        &GaussianPsf { sigma_px: 1.0 },
        &CrlbInput {
            phase_x_px: 0.0,
            phase_y_px: 0.0,
            flux_e: flux,
            background_e: det.background_e(),
            read_noise_e: det.read_noise_e,
            gain_e_per_adu: det.gain_e_per_adu,
            fit_background: true,
        },
        8,
    );
    assert!(
        (sig / bx - 1.0).abs() < 0.15,
        "reported σ {sig} vs bound {bx}"
    );
}

#[test]
fn every_method_finds_every_star_of_a_gpu_frame() {
    let Some(mut gpu) = common::gpu() else { return };
    let det = bench_detector();
    let (stars, flux) = grid(50.0, 6);
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: 384,
        height_px: 384,
        stars: &stars,
        detector: det,
        seed: 78,
        frame: 1,
    };
    let adu = gpu.render(&spec, &RenderOptions::default()).unwrap().adu;
    let img = Image::new(384, 384, &adu).unwrap();
    for (method, bound) in [(Method::Cog, 2.0), (Method::Iwc, 1.5), (Method::Psf, 1.15)] {
        let mut p = CentroidParams {
            method,
            psf_sigma_px: Some(1.0),
            ..Default::default()
        };
        p.detect.gain_e_per_adu = Some(det.gain_e_per_adu);
        let rep = centroid_frame(&img, &p, None).unwrap();
        let (ratio, _, matched) = accuracy_vs_bound(&stars, flux, &rep.stars, 0.0);
        assert_eq!(matched, 256, "{method:?}");
        // Targets of the issue (IWC ≤ 1.5, PSF fit as the Gaussian ≤ 1.15); CoG measured 1.49
        // at SNR 50 (BENCHMARKS.md), 2.0 leaves room for the 3 % standard error.
        assert!(ratio < bound, "{method:?}: rms / CRLB = {ratio}");
        assert_eq!(rep.stars.len(), 256, "{method:?}: false positives");
    }
}

/// Q(k) of a standard normal.
fn tail(k: f64) -> f64 {
    0.5 * libm::erfc(k / std::f64::consts::SQRT_2)
}

#[test]
fn star_free_gpu_frame_stays_within_the_false_alarm_rate() {
    let Some(mut gpu) = common::gpu() else { return };
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: 1024,
        height_px: 1024,
        stars: &[],
        detector: bench_detector(),
        seed: 79,
        frame: 2,
    };
    let adu = gpu.render(&spec, &RenderOptions::default()).unwrap().adu;
    let img = Image::new(1024, 1024, &adu).unwrap();
    let mut p = CentroidParams {
        method: Method::Cog,
        ..Default::default()
    };
    p.detect.min_area_px = 1;
    let n = centroid_frame(&img, &p, None).unwrap().stars.len() as f64;
    // Gaussian expectation of 5σ single pixels: 2^20·Q(5) = 0.30; Poisson allows 4 at
    // P = 3e-4. A threshold at 4σ by mistake would give 33, at 3σ 1400.
    let expected = 1024.0 * 1024.0 * tail(5.0);
    assert!(
        n <= expected + 4.0,
        "{n} detections, expected {expected:.2}"
    );
    // Self-test: the same frame at 3σ must exceed its own (much larger) expectation's floor.
    p.detect.threshold_sigma = 3.0;
    let n3 = centroid_frame(&img, &p, None).unwrap().stars.len() as f64;
    assert!(n3 > 0.3 * 1024.0 * 1024.0 * tail(3.0), "3σ gave only {n3}");
}

#[test]
fn fits_frames_made_elsewhere_are_read_with_their_type_and_header() {
    let dir = tempfile::tempdir().unwrap();
    // A float image and a signed 16-bit image, as other tools write them.
    let (w, h) = (7usize, 5usize);
    let vals: Vec<f32> = (0..w * h).map(|i| i as f32 * 0.5 - 3.0).collect();
    for (name, ty) in [
        ("f.fits", fitsio::images::ImageType::Float),
        ("s.fits", fitsio::images::ImageType::Short),
    ] {
        let p = dir.path().join(name);
        let desc = fitsio::images::ImageDescription {
            data_type: ty,
            dimensions: &[h, w],
        };
        let mut f = fitsio::FitsFile::create(&p)
            .with_custom_primary(&desc)
            .open()
            .unwrap();
        let hdu = f.primary_hdu().unwrap();
        hdu.write_image(&mut f, &vals).unwrap();
        hdu.write_key(&mut f, "GAIN", 2.5).unwrap();
        drop(f);
        let r = read_frame(&p).unwrap();
        assert_eq!((r.width, r.height), (w, h));
        assert_eq!(r.gain_e_per_adu, Some(2.5));
        let FrameData::F32(d) = r.data else {
            panic!("{name}: not f32")
        };
        if name == "f.fits" {
            assert_eq!(d, vals);
        } else {
            // Integer storage truncates the halves toward zero (cfitsio's conversion).
            assert_eq!(d[0], -3.0);
            assert_eq!(d[8], 1.0);
        }
    }
    // Garbage and a wrong extension are errors naming the file.
    let bad = dir.path().join("bad.fits");
    std::fs::write(&bad, b"SIMPLE  = not really a FITS file").unwrap();
    let e = read_frame(&bad).unwrap_err().to_string();
    assert!(e.contains("bad.fits"), "{e}");
    let e = read_frame(&dir.path().join("x.tif"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown frame format"), "{e}");
}

/// The centroider's inputs from a fuzzer's bytes (`fuzz/fuzz_targets/centroid.rs`).
fn fuzz_frame(data: &[u8]) -> (usize, usize, Vec<u16>, starplate::centroid::Method) {
    use starplate::centroid::Method;
    let (w, h) = (usize::from(data[0] % 64) + 1, usize::from(data[1] % 64) + 1);
    let body = &data[3..];
    let pixels: Vec<u16> = (0..w * h)
        .map(|i| {
            let k = (2 * i) % (body.len().max(2) - 1);
            u16::from_le_bytes([body[k % body.len()], body[(k + 1) % body.len()]])
        })
        .collect();
    let method = [Method::Cog, Method::Iwc, Method::Gauss][usize::from(data[2] % 3)];
    (w, h, pixels, method)
}

#[test]
fn fuzzer_findings_end_quickly() {
    // Each input made the centroider run past libFuzzer's 20 s timeout under ASan.
    // The second (2026-12-17, the CI's smoke run) is a 16×14 frame of flat 100 with a bright
    // saturated block, fitted by the separable Gaussian fit.
    let findings: [&[u8]; 2] = [
        &[
            0x13, 0xff, 0xe9, 0x00, 0x64, 0x00, 0x64, 0xff, 0xff, 0xff, 0xe9, 0x00, 0x64, 0x00,
            0x64, 0x00, 0x64, 0x00, 0x64, 0x00,
        ],
        &[
            0x0f, 0x0d, 0x02, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64,
            0x00, 0x64, 0x00, 0x64, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x40, 0x00,
            0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00,
            0x64, 0x00, 0x64, 0x00, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x64, 0x00,
            0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00,
            0x64, 0x00, 0x64, 0x00, 0x5d, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00,
            0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00,
            0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0xff,
            0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x18, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00,
            0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0xcf, 0xcf, 0xcf, 0xcf,
            0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf,
            0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0xcf, 0x64, 0x00,
            0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00, 0x64, 0x00,
            0x64, 0x00, 0x64, 0x00, 0x64, 0x00,
        ],
    ];
    for data in findings {
        let (w, h, px, method) = fuzz_frame(data);
        let img = starplate::centroid::image::Image::new(w, h, &px).unwrap();
        let p = starplate::centroid::CentroidParams {
            method,
            ..Default::default()
        };
        let t = std::time::Instant::now();
        let r = starplate::centroid::centroid_frame(&img, &p, None);
        // The fuzz target's own check: every centroid is finite.
        if let Ok(r) = &r {
            for s in &r.stars {
                assert!(
                    s.x.is_finite() && s.y.is_finite(),
                    "a non-finite centroid: {s:?}"
                );
            }
        }
        let n = r.map_or(0, |r| r.stars.len());
        eprintln!("{w}x{h} {method:?}: {n} stars in {:?}", t.elapsed());
        // 1.0 s here (160 sources, each a Gaussian fit of up to 1,200 χ² evaluations over a
        // window of up to 101² px): slow, bounded; under ASan 20× slower.
        assert!(t.elapsed().as_secs_f64() < 10.0, "{:?}", t.elapsed());
    }
}
