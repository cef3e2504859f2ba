//! Detection by the matched filter on the renderer's frames (GPU, lavapipe in CI): completeness
//! against the theory of the threshold, false alarms of a star-free frame with the sensor's
//! hot pixels and cosmic rays, sharp stars that are never lost, and per-star numbers (SNR, σ)
//! that mean what they say.

mod common;

use starplate::benchmark::centroid::{bench_detector, sky_variance_e2};
use starplate::centroid::background::BackgroundMap;
use starplate::centroid::crlb::flux_of_snr;
use starplate::centroid::detect::{detect, DetectionFilter};
use starplate::centroid::filter::{detection_probability, normal_tail, MatchedFilter};
use starplate::centroid::image::Image;
use starplate::centroid::matching::{match_stars, truth_points};
use starplate::centroid::{centroid_frame, CentroidParams, Method};
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::gpu::GpuRenderer;
use starplate::model::detector::Detector;
use starplate::model::rng::{draw, uniform_open01, Counter, Purpose};
use starplate::model::sensor::{cosmic_rays, deposits, fixed_pattern};
use starplate::model::star::StarOnDetector;

const SIDE: usize = 32;
const SPACING_PX: f64 = 24.0;

/// A SIDE² grid of stars of `flux_e` and σ `sigma` at random phases (draw `d`).
fn grid(flux_e: f64, sigma: f64, d: u32) -> Vec<StarOnDetector> {
    (0..SIDE * SIDE)
        .map(|i| {
            let r = draw(5, Counter::new(Purpose::Scene, i as u32).with_draw(d));
            StarOnDetector {
                x_px: SPACING_PX * ((i % SIDE) as f64 + 0.5) + uniform_open01(r[0]) - 0.5,
                y_px: SPACING_PX * ((i / SIDE) as f64 + 0.5) + uniform_open01(r[1]) - 0.5,
                electrons_e: flux_e,
                sigma_px: sigma,
                colour_nm: None,
            }
        })
        .collect()
}

fn render(gpu: &mut GpuRenderer, stars: &[StarOnDetector], det: Detector, frame: u32) -> Vec<u16> {
    let side = (SIDE as f64 * SPACING_PX) as u32;
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: side,
        height_px: side,
        stars,
        detector: det,
        seed: 61,
        frame,
    };
    gpu.render(&spec, &RenderOptions::default()).unwrap().adu
}

fn params(det: &Detector) -> CentroidParams {
    let mut p = CentroidParams {
        method: Method::Iwc,
        ..Default::default()
    };
    p.detect.gain_e_per_adu = Some(det.gain_e_per_adu);
    p
}

/// (measured completeness, its standard error, the theory's mean) over `frames` frames.
fn completeness(
    gpu: &mut GpuRenderer,
    snr: f64,
    sigma: f64,
    frames: u32,
    p: &CentroidParams,
) -> (f64, f64, f64) {
    let det = bench_detector();
    let flux = flux_of_snr(snr, sky_variance_e2(&det), sigma);
    let filter = MatchedFilter::gaussian(1.0);
    let sky_adu = sky_variance_e2(&det).sqrt() / det.gain_e_per_adu;
    let (mut found, mut total, mut theory) = (0usize, 0usize, 0.0);
    for f in 0..frames {
        let stars = grid(flux, sigma, 40 + f);
        let adu = render(gpu, &stars, det, 100 + f);
        let side = SIDE * SPACING_PX as usize;
        let img = Image::new(side, side, &adu).unwrap();
        // Detection itself (what the theory describes): a source's peak within 2 px.
        let bg = BackgroundMap::estimate(&img, &p.background).unwrap();
        let found_now = detect(&img, &bg, &p.detect);
        found += stars
            .iter()
            .filter(|t| {
                found_now
                    .sources
                    .iter()
                    .any(|s| (s.peak_x as f64 - t.x_px).hypot(s.peak_y as f64 - t.y_px) <= 2.0)
            })
            .count();
        total += stars.len();
        theory += stars
            .iter()
            .map(|s| {
                let phase = [s.x_px - s.x_px.round(), s.y_px - s.y_px.round()];
                detection_probability(
                    &filter,
                    flux / det.gain_e_per_adu,
                    sigma,
                    phase,
                    sky_adu,
                    Some(det.gain_e_per_adu),
                    p.detect.threshold_sigma,
                )
            })
            .sum::<f64>();
    }
    let c = found as f64 / total as f64;
    let t = theory / total as f64;
    (c, (t * (1.0 - t) / total as f64).sqrt(), t)
}

#[test]
fn completeness_follows_the_matched_filter_theory_of_the_threshold() {
    let Some(mut gpu) = common::gpu() else { return };
    let det = bench_detector();
    let p = params(&det);
    // σ = 1 px (the filter's own width) and 0.5 px (sharp stars, filter 2× too wide).
    for (snr, sigma) in [(7.0, 1.0), (10.0, 1.0), (7.0, 0.5), (10.0, 0.5)] {
        let (c, se, t) = completeness(&mut gpu, snr, sigma, 3, &p);
        eprintln!("SNR {snr} σ {sigma}: completeness {c:.4} theory {t:.4} ± {se:.4}");
        // The theory is the best pixel's probability (a lower bound, see
        // `filter::detection_probability`); 4 standard errors of the binomial count.
        assert!(
            (c - t).abs() < 4.0 * se.max(1.0 / (3.0 * (SIDE * SIDE) as f64)),
            "SNR {snr} σ {sigma}: completeness {c} against the theory {t} ± {se}"
        );
    }
    // Self-test: raw thresholding (two pixels at 5σ) misses most SNR-7 stars; the comparison
    // must fail for it.
    let mut raw = p;
    raw.detect.filter = DetectionFilter::Raw;
    raw.detect.point_like_sigma = None;
    let (c, se, t) = completeness(&mut gpu, 7.0, 1.0, 1, &raw);
    assert!(t - c > 10.0 * se, "raw detection {c} vs theory {t}");
}

#[test]
fn hot_pixels_and_cosmic_rays_are_not_stars() {
    let Some(mut gpu) = common::gpu() else { return };
    // Hot pixels (0.1 %, 100× a dark charge of 4 e⁻: 396 e⁻ = 45σ of the sky; the second
    // stage's limit is ~11σ, `detect::POINT_LIKE_SHAPE_TOLERANCE`, and at 50× the faintest
    // of 600, 3σ down in their own shot noise, came within its noise) and cosmic rays
    // at 300 hits cm⁻² s⁻¹ for 1 s (60× a low orbit's rate, for counts: ~170 hits), 10 µm
    // pixels, on the benchmark's sky.
    let mut det = bench_detector();
    det.dark_e = 4.0;
    det.defects.hot_pixel_fraction = 1e-3;
    det.defects.hot_pixel_factor = 100.0;
    det.defects.cosmic_rate_per_cm2_s = 300.0;
    det.exposure_s = 1.0;
    det.pixel_pitch_um = 10.0;
    let side = SIDE * SPACING_PX as usize;
    let adu = render(&mut gpu, &[], det, 7);
    let img = Image::new(side, side, &adu).unwrap();
    let hot = fixed_pattern(&det.defects, side as u32, side as u32)
        .hot
        .clone();
    let rays = cosmic_rays(&det, side as u32, side as u32, 61, 7);
    assert!(
        hot.len() > 400 && rays.len() > 100,
        "{} hot, {} rays",
        hot.len(),
        rays.len()
    );
    // At 4σ of the filtered noise, so that pure noise gives false stars to count: at most one a
    // pixel above the threshold, N·Q(4) = 18.7 on 768² (each component holds ≥ 1 such pixel).
    let mut p = params(&det);
    p.detect.threshold_sigma = 4.0;
    p.detect.min_area_px = 1;
    let bound = (side * side) as f64 * normal_tail(4.0);
    let rep = centroid_frame(&img, &p, None).unwrap();
    let n = rep.stars.len() as f64;
    eprintln!(
        "{n} detections (bound {bound:.1}), {} rejected as point-like; {} hot, {} rays",
        rep.rejected_point_like,
        hot.len(),
        rays.len()
    );
    assert!(
        n <= bound + 4.0 * bound.sqrt(),
        "{n} false stars, the threshold allows {bound:.1}"
    );
    // No detection sits on a lone hot pixel (no other hot pixel and no cosmic-ray charge within
    // 2 px: a ray landing beside a hot pixel, ~2 a frame here, makes a three-pixel blob no
    // shape test tells from a star).
    let deps = deposits(&rays, side as u32, side as u32);
    let xy = |i: u32| ((i as usize % side) as i64, (i as usize / side) as i64);
    let lone: Vec<(i64, i64)> = hot
        .iter()
        .map(|&i| xy(i))
        .filter(|&(x, y)| {
            let near = |(a, b): (i64, i64)| (a - x).abs() <= 2 && (b - y).abs() <= 2;
            hot.iter().filter(|&&j| near(xy(j))).count() == 1
                && !deps.iter().any(|&(j, _)| near(xy(j)))
        })
        .collect();
    assert!(lone.len() > 500, "{} lone hot pixels", lone.len());
    for s in &rep.stars {
        let on_hot = lone
            .iter()
            .any(|&(x, y)| (s.x - x as f64).hypot(s.y - y as f64) < 1.5);
        assert!(!on_hot, "a hot pixel became a star: {s:?}");
    }
    // Self-test: without the second stage the defects are stars.
    p.detect.point_like_sigma = None;
    let all = centroid_frame(&img, &p, None).unwrap().stars.len() as f64;
    assert!(
        all > bound + 4.0 * bound.sqrt() + 300.0,
        "without the second stage only {all}"
    );
}

#[test]
fn sharp_stars_with_a_ten_sigma_peak_are_never_lost() {
    let Some(mut gpu) = common::gpu() else { return };
    // σ = 0.5 px (FWHM 1.2 px). At the worst phase (a pixel corner) the peak pixel holds
    // Φ(1)−Φ(0) … per axis: (0.477)² = 0.228 of the flux; a flux of 10σ/0.228 puts every
    // peak at ≥ 10σ of the sky (the star's shot noise adds to its σ, not to the sky's).
    let det = bench_detector();
    let sky_e = sky_variance_e2(&det).sqrt();
    let flux = 10.0 * sky_e / 0.2275;
    let stars = grid(flux, 0.5, 70);
    let adu = render(&mut gpu, &stars, det, 30);
    let side = SIDE * SPACING_PX as usize;
    let img = Image::new(side, side, &adu).unwrap();
    for sigma in [None, Some(0.5)] {
        let mut p = params(&det);
        p.psf_sigma_px = sigma;
        let rep = centroid_frame(&img, &p, None).unwrap();
        let matched = match_stars(&truth_points(&stars), &rep.stars, 1.0).len();
        assert_eq!(
            matched,
            stars.len(),
            "PSF σ {sigma:?}: {} stars lost ({} rejected as point-like)",
            stars.len() - matched,
            rep.rejected_point_like
        );
    }
    // Self-test: raw detection with its two-pixel area rule loses some of them.
    let mut raw = params(&det);
    raw.detect.filter = DetectionFilter::Raw;
    raw.detect.point_like_sigma = None;
    raw.detect.threshold_sigma = 10.0;
    let rep = centroid_frame(&img, &raw, None).unwrap();
    assert!(match_stars(&truth_points(&stars), &rep.stars, 1.0).len() < stars.len());
}

/// The largest |mean x error| over 8 bins of the true sub-pixel phase, and the largest
/// standard error of those means: the S-curve amplitude measured on noisy frames.
fn s_curve(
    stars: &[StarOnDetector],
    found: &[starplate::centroid::Centroid],
    shift: f64,
) -> (f64, f64) {
    let pairs = match_stars(&truth_points(stars), found, 1.0);
    let mut bins = vec![Vec::new(); 8];
    for p in &pairs {
        let x = stars[p.truth].x_px;
        let phase = x - x.round() + 0.5; // 0..1
        bins[((phase * 8.0) as usize).min(7)].push(p.dx_px - shift);
    }
    let (mut amp, mut se) = (0.0f64, 0.0f64);
    for b in &bins {
        let n = b.len() as f64;
        let mean = b.iter().sum::<f64>() / n;
        let var = b.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        amp = amp.max(mean.abs());
        se = se.max((var / n).sqrt());
    }
    (amp, se)
}

/// Issue #22 item 2: sharp stars (σ = 0.5 px, FWHM 1.2 px) found by the matched filter (whose
/// second stage masks hot pixels, and must not mask a sharp star's core) are centroided without
/// a bias beyond the S-curve `bench centroid` reports for their method: IWC 0.0091 px (its
/// noiseless amplitude at σ = 0.5, BENCHMARKS.md), the Gaussian fit of the pixel-integrated
/// model none. Measured per sub-pixel-phase bin on 2 × 1,024 stars at SNR 50, against those
/// amplitudes plus 4 standard errors of a bin's mean.
#[test]
fn sharp_stars_are_centroided_without_a_bias_beyond_the_s_curve() {
    let Some(mut gpu) = common::gpu() else { return };
    let det = bench_detector();
    let flux = flux_of_snr(50.0, sky_variance_e2(&det), 0.5);
    for (method, s_curve_px) in [(Method::Iwc, 0.0091), (Method::Gauss, 0.0)] {
        let (mut all_stars, mut all_found) = (Vec::new(), Vec::new());
        for f in 0..2 {
            let stars = grid(flux, 0.5, 80 + f);
            let adu = render(&mut gpu, &stars, det, 40 + f);
            let side = SIDE * SPACING_PX as usize;
            let img = Image::new(side, side, &adu).unwrap();
            let mut p = params(&det);
            p.method = method;
            let rep = centroid_frame(&img, &p, None).unwrap();
            // One list: offset the second frame's stars and estimates out of the first's way.
            let off = (f as f64) * 10_000.0;
            all_stars.extend(stars.iter().map(|s| StarOnDetector {
                y_px: s.y_px + off,
                ..*s
            }));
            all_found.extend(
                rep.stars
                    .iter()
                    .map(|c| starplate::centroid::Centroid { y: c.y + off, ..*c }),
            );
        }
        let (amp, se) = s_curve(&all_stars, &all_found, 0.0);
        let limit = s_curve_px + 4.0 * se;
        assert!(
            amp <= limit,
            "{method:?}: S-curve {amp:.5} px against {s_curve_px} + 4 SE = {limit:.5} px"
        );
        // Self-test: a bias of 2.5× the limit everywhere (0.03 px for the IWC, 0.004 px for the
        // fit, on these stars) fails the comparison.
        let (biased, _) = s_curve(&all_stars, &all_found, -2.5 * limit);
        assert!(
            biased > limit,
            "{method:?}: a bias of {:.4} px is not seen",
            2.5 * limit
        );
        eprintln!("{method:?}: S-curve {amp:.5} px (limit {limit:.5} px, bin SE {se:.5} px)");
    }
}

#[test]
fn every_method_reports_the_rendered_snr_and_an_uncertainty_that_matches_its_scatter() {
    let Some(mut gpu) = common::gpu() else { return };
    let det = bench_detector();
    let side = SIDE * SPACING_PX as usize;
    let sky_adu = sky_variance_e2(&det).sqrt() / det.gain_e_per_adu;
    for snr in [10.0, 30.0] {
        let flux = flux_of_snr(snr, sky_variance_e2(&det), 1.0);
        let frames: Vec<(Vec<StarOnDetector>, Vec<u16>)> = (0..2)
            .map(|f| {
                let stars = grid(flux, 1.0, 80 + f + snr as u32);
                let adu = render(&mut gpu, &stars, det, 200 + f + snr as u32);
                (stars, adu)
            })
            .collect();
        for (method, sigma) in [
            (Method::Iwc, None),
            (Method::Gauss, None),
            (Method::Psf, Some(1.0)),
        ] {
            let mut p = params(&det);
            p.method = method;
            p.psf_sigma_px = sigma;
            let (mut ratios, mut aperture, mut ex, mut sx) = (vec![], vec![], vec![], vec![]);
            for (stars, adu) in &frames {
                let img = Image::new(side, side, adu).unwrap();
                let rep = centroid_frame(&img, &p, None).unwrap();
                for q in match_stars(&truth_points(stars), &rep.stars, 2.0) {
                    let (c, t) = (&rep.stars[q.detection], &stars[q.truth]);
                    ratios.push(c.snr / snr);
                    // The old IWC figure: the flux over its 11×11 aperture's noise.
                    let g = det.gain_e_per_adu;
                    aperture.push(c.flux / (c.flux / g + 121.0 * sky_adu * sky_adu).sqrt() / snr);
                    ex.push(c.x - t.x_px);
                    sx.push(c.sigma_x_px);
                }
            }
            let median = |mut v: Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            let r = median(ratios);
            // 2,048 stars: the median's standard error is ≈ 1.25·(1/SNR)/√2048 < 0.3 %; the
            // fluxes are unbiased to < 1 % (a 4.5σ box, or the fit): 5 %.
            assert!(
                (r - 1.0).abs() < 0.05,
                "{method:?} SNR {snr}: reported/rendered {r}"
            );
            let a = median(aperture);
            assert!(
                a < 0.7,
                "self-test: the aperture SNR ({a}) must fail the comparison"
            );
            // Scatter against the reported σ (at SNR 30 the S-curve, ≤ 0.01 px, adds < 1 % to
            // the RMS of ~0.05 px); the RMS of 2,048 errors has a standard error of 1.6 %: 10 %.
            if snr == 30.0 {
                let n = ex.len() as f64;
                let rms = (ex.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
                let s = median(sx);
                eprintln!("{method:?}: rms {rms:.4} px, reported σ {s:.4} px, SNR ratio {r:.3}");
                assert!(
                    (rms / s - 1.0).abs() < 0.10,
                    "{method:?}: scatter {rms} against the reported σ {s}"
                );
            }
        }
    }
}
