//! The centroid-accuracy benchmark (`starplate bench centroid`), on frames made by the
//! renderer (GPU or CPU reference):
//!
//! - **accuracy**: a grid of isolated stars at Philox-random sub-pixel phases, one frame per
//!   SNR, every method; per-axis RMS error over the matched stars beside the Cramér–Rao bound
//!   averaged over the same phases ([`crate::centroid::crlb`]). SNR = N/√(N + 4π(σ² + 1/12)·v)
//!   with v the per-pixel variance of sky, read noise and ADC rounding.
//! - **S-curve**: noiseless stars stepped through a pixel in x, the systematic error of CoG and
//!   IWC vs phase for several PSF widths, and its amplitude (largest |error|).
//! - **completeness** and false positives vs magnitude on a random field, and detections on a
//!   star-free frame against the Gaussian false-alarm expectation.
//! - **throughput**: detection + IWC on a 2048×2048 frame with 1,000 stars.

use std::time::Instant;

use serde::Serialize;

use crate::benchmark::median;
use crate::centroid::crlb::{crlb_position, flux_of_snr, CrlbInput};
use crate::centroid::detect::DetectionFilter;
use crate::centroid::filter::{
    detection_probability, normal_tail, MatchedFilter, DEFAULT_FILTER_SIGMA_PX,
};
use crate::centroid::fit::GaussianPsf;
use crate::centroid::image::Image;
use crate::centroid::matching::{match_stars, stats, truth_points};
use crate::centroid::{centroid_frame, CentroidParams, Method};
use crate::error::Result;
use crate::frame::{FrameSpec, RenderOptions};
use crate::model::defects::Defects;
use crate::model::detector::Detector;
use crate::model::rng::{draw, uniform_open01, Counter, Purpose};
use crate::model::star::StarOnDetector;
use crate::render::Renderer;

/// What the benchmark runs.
#[derive(Clone, Debug)]
pub struct BenchParams {
    /// SNRs of the accuracy frames.
    pub snrs: Vec<f64>,
    /// PSF σ of the accuracy frames, px.
    pub accuracy_sigmas_px: Vec<f64>,
    /// PSF σ of the S-curves, px.
    pub scurve_sigmas_px: Vec<f64>,
    /// Stars per side of an accuracy grid (side² stars a frame).
    pub grid_side: usize,
    /// Phase steps across one pixel for the S-curve.
    pub scurve_steps: usize,
    /// Frame side of the completeness and throughput frames, px.
    pub field_px: u32,
    /// Stars of the completeness and throughput frame.
    pub field_stars: usize,
    /// Timed runs of the throughput measurement.
    pub throughput_runs: usize,
    /// SNRs of the detection frames (completeness against SNR).
    pub detection_snrs: Vec<f64>,
    /// PSF σ of the detection frames, px.
    pub detection_sigmas_px: Vec<f64>,
    /// Seed of the star phases and of the noise.
    pub seed: u64,
}

impl Default for BenchParams {
    fn default() -> Self {
        Self {
            snrs: vec![10.0, 20.0, 50.0, 100.0, 300.0, 1000.0],
            accuracy_sigmas_px: vec![1.0],
            scurve_sigmas_px: vec![0.5, 0.8, 1.2],
            grid_side: 32,
            scurve_steps: 40,
            field_px: 2048,
            field_stars: 1000,
            throughput_runs: 7,
            detection_snrs: vec![3.0, 5.0, 7.0, 10.0, 15.0, 20.0],
            // σ = 0.5 px: sharp stars (FWHM 1.2 px), which a minimum-area rule would lose.
            detection_sigmas_px: vec![0.5, 1.0],
            seed: 20261214,
        }
    }
}

/// The benchmark's detector: sky 10 e⁻/px, read noise 8 e⁻, 4 e⁻/ADU, 16-bit, so that the
/// peak of an SNR-1000 star (≈1.5e5 e⁻ at σ = 1 px) neither saturates nor fills the well.
pub fn bench_detector() -> Detector {
    Detector {
        defects: Defects::default(),
        sky_e: 10.0,
        dark_e: 0.0,
        exposure_s: 1.0,
        pixel_pitch_um: 10.0,
        gain_e_per_adu: 4.0,
        bias_adu: 200.0,
        read_noise_e: 8.0,
        full_well_e: 1e6,
        bit_depth: 16,
        shot_noise: true,
        read_noise: true,
    }
}

/// Per-pixel variance of the sky, read noise and ADC rounding, e⁻².
pub fn sky_variance_e2(d: &Detector) -> f64 {
    d.background_e() + d.read_noise_e.powi(2) + d.gain_e_per_adu.powi(2) / 12.0
}

/// One accuracy point (keys are the JSON contract).
#[derive(Clone, Debug, Serialize)]
pub struct AccuracyRow {
    /// Method.
    pub method: Method,
    /// PSF σ, px.
    pub psf_sigma_px: f64,
    /// SNR.
    pub snr: f64,
    /// Per-axis RMS error, px.
    pub rms_px: f64,
    /// Per-axis Cramér–Rao bound, px.
    pub crlb_px: f64,
    /// rms_px / crlb_px.
    pub ratio: f64,
    /// Stars matched.
    pub matched: usize,
    /// Matched / placed.
    pub completeness: f64,
}

/// One S-curve (keys `method`, `psf_sigma_px`, `amplitude_px` are the contract).
#[derive(Clone, Debug, Serialize)]
pub struct ScurveRow {
    /// Method.
    pub method: Method,
    /// PSF σ, px.
    pub psf_sigma_px: f64,
    /// Largest |x error| over the phases, px.
    pub amplitude_px: f64,
    /// (phase, x error) pairs, px.
    pub points: Vec<(f64, f64)>,
}

/// One magnitude bin of the completeness frame.
#[derive(Clone, Debug, Serialize)]
pub struct CompletenessRow {
    /// Bin start, mag.
    pub mag_lo: f64,
    /// Bin end, mag.
    pub mag_hi: f64,
    /// Truth stars in the bin.
    pub truth: usize,
    /// Of those, matched.
    pub matched: usize,
    /// matched / truth.
    pub completeness: f64,
    /// Unmatched detections whose instrumental magnitude falls in the bin.
    pub false_positives: usize,
}

/// Detections on a frame without stars.
#[derive(Clone, Debug, Serialize)]
pub struct NoiseFrameRow {
    /// Pixels.
    pub pixels: usize,
    /// Detection threshold, σ.
    pub threshold_sigma: f64,
    /// Detections of the default detection (matched filter and second stage).
    pub detections: usize,
    /// Detections of raw thresholding at the same k (minimum area 2 px), for comparison.
    pub detections_raw: usize,
    /// The threshold's bound: pixels·Q(k) (every false component holds a pixel above k).
    pub bound: f64,
}

/// Throughput (keys are the contract, plus the step split).
#[derive(Clone, Debug, Serialize)]
pub struct ThroughputRow {
    /// Method.
    pub method: Method,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Stars placed.
    pub stars: usize,
    /// Median wall time of detection + centroids, ms.
    pub ms_per_frame: f64,
    /// Median of the background step, ms.
    pub background_ms: f64,
    /// Median of the detection step, ms.
    pub detect_ms: f64,
    /// Median of the centroid step, ms.
    pub measure_ms: f64,
    /// Rayon threads.
    pub threads: usize,
}

/// Completeness at one SNR and PSF width (the `detection` table; keys are the contract).
///
/// SNR is the background-limited optimum of a PSF-weighted measurement of a Gaussian star,
/// F/√(F + 4π(σ² + 1/12)·v) with v the pixel variance of sky, read noise and ADC rounding
/// (`centroid::crlb::flux_of_snr`): the SNR a matched filter attains, the same for every method.
#[derive(Clone, Debug, Serialize)]
pub struct DetectionRow {
    /// PSF σ, px.
    pub psf_sigma_px: f64,
    /// SNR of each star.
    pub snr: f64,
    /// Stars placed (one a 24-px cell, random sub-pixel phases).
    pub stars: usize,
    /// Of those, matched within 2 px by the default detection (IWC).
    pub matched: usize,
    /// matched / stars.
    pub completeness: f64,
    /// Its binomial standard error.
    pub completeness_stderr: f64,
    /// The matched-filter theory of the threshold (`filter::detection_probability`), averaged
    /// over the stars' phases.
    pub theory_completeness: f64,
    /// Detections per megapixel on the star-free frame at the same threshold.
    pub false_alarms_per_mpix: f64,
    /// The threshold's bound on them, 10⁶·Q(k).
    pub false_alarms_bound_per_mpix: f64,
}

/// One method's throughput on the throughput frame (the `throughput_methods` table).
#[derive(Clone, Debug, Serialize)]
pub struct MethodThroughputRow {
    /// Method.
    pub method: Method,
    /// Median wall time of detection + centroids, ms.
    pub ms_per_frame: f64,
    /// Median of the centroid step per measured star, µs.
    pub us_per_star: f64,
    /// The same with the pair fits off (`detect.split_pairs = false`): the single-star fits
    /// alone, i.e. the cost of an isolated star (the fitting methods; null for the moments).
    pub us_per_star_without_pair_fits: Option<f64>,
    /// Stars measured.
    pub stars_measured: usize,
    /// Rayon threads.
    pub threads: usize,
}

/// The whole report.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// Renderer's adapter.
    pub adapter: String,
    /// Accuracy points.
    pub accuracy: Vec<AccuracyRow>,
    /// S-curves.
    pub scurve: Vec<ScurveRow>,
    /// Completeness bins.
    pub completeness: Vec<CompletenessRow>,
    /// Star-free frame.
    pub noise_frame: NoiseFrameRow,
    /// Throughput.
    pub throughput: ThroughputRow,
    /// Every method's throughput on the same frame (the PSF fit with σ = 1 px given; the
    /// others estimate it).
    pub throughput_methods: Vec<MethodThroughputRow>,
    /// Completeness against SNR, and false alarms.
    pub detection: Vec<DetectionRow>,
}

/// A `grid_side`² grid of stars of `flux` e⁻ and σ `sigma`, one a cell of [`SPACING_PX`], each at
/// its own random sub-pixel phase (draw `draw` of the seed).
fn grid_stars(bp: &BenchParams, flux: f64, sigma: f64, draw: u32) -> Vec<StarOnDetector> {
    let n = bp.grid_side;
    (0..n * n)
        .map(|i| {
            let [px, py] = phase_draw(bp.seed, i, draw);
            StarOnDetector {
                x_px: SPACING_PX * ((i % n) as f64 + 0.5) + px,
                y_px: SPACING_PX * ((i / n) as f64 + 0.5) + py,
                electrons_e: flux,
                sigma_px: sigma,
                colour_nm: None,
            }
        })
        .collect()
}

/// Completeness against SNR at PSF σ `sigma`: a grid of stars of one SNR a frame.
fn detection(
    r: &mut Renderer,
    bp: &BenchParams,
    sigma: f64,
    false_alarms_per_mpix: f64,
    out: &mut Vec<DetectionRow>,
) -> Result<()> {
    let det = bench_detector();
    let n = bp.grid_side;
    let side = (n as f64 * SPACING_PX) as u32;
    let var = sky_variance_e2(&det);
    for (k, &snr) in bp.detection_snrs.iter().enumerate() {
        let flux = flux_of_snr(snr, var, sigma);
        let stars = grid_stars(bp, flux, sigma, 100 + k as u32);
        let frame = 3000 + 100 * (sigma * 10.0).round() as u32 + k as u32;
        let adu = render_adu(r, side, side, &stars, det, bp.seed, frame)?;
        let img = Image::new(side as usize, side as usize, &adu)?;
        let p = params(Method::Iwc, None, &det);
        let rep = centroid_frame(&img, &p, None)?;
        let matched = match_stars(&truth_points(&stars), &rep.stars, 2.0).len();
        let c = matched as f64 / stars.len() as f64;
        let filter = MatchedFilter::gaussian(DEFAULT_FILTER_SIGMA_PX);
        let g = det.gain_e_per_adu;
        let theory = stars
            .iter()
            .map(|s| {
                let phase = [s.x_px - s.x_px.round(), s.y_px - s.y_px.round()];
                let k = p.detect.threshold_sigma;
                detection_probability(&filter, flux / g, sigma, phase, var.sqrt() / g, Some(g), k)
            })
            .sum::<f64>()
            / stars.len() as f64;
        out.push(DetectionRow {
            psf_sigma_px: sigma,
            snr,
            stars: stars.len(),
            matched,
            completeness: c,
            completeness_stderr: (c * (1.0 - c) / stars.len() as f64).sqrt(),
            theory_completeness: theory,
            false_alarms_per_mpix,
            false_alarms_bound_per_mpix: 1e6 * normal_tail(p.detect.threshold_sigma),
        });
    }
    Ok(())
}

fn phase_draw(seed: u64, i: usize, d: u32) -> [f64; 2] {
    let r = draw(
        seed,
        Counter::new(Purpose::Scene, i as u32)
            .with_frame(d)
            .with_draw(11),
    );
    [uniform_open01(r[0]) - 0.5, uniform_open01(r[1]) - 0.5]
}

const SPACING_PX: f64 = 24.0;

fn render_adu(
    r: &mut Renderer,
    w: u32,
    h: u32,
    stars: &[StarOnDetector],
    det: Detector,
    seed: u64,
    frame: u32,
) -> Result<Vec<u16>> {
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: w,
        height_px: h,
        stars,
        detector: det,
        seed,
        frame,
    };
    Ok(r.render(&spec, &RenderOptions::default())?.adu)
}

fn params(method: Method, sigma: Option<f64>, det: &Detector) -> CentroidParams {
    let mut p = CentroidParams {
        method,
        psf_sigma_px: sigma,
        ..Default::default()
    };
    p.detect.gain_e_per_adu = Some(det.gain_e_per_adu);
    p.detect.saturation_adu = Some(f64::from((1u32 << det.bit_depth) - 1));
    p
}

/// Accuracy vs SNR for every method at PSF σ `sigma`.
fn accuracy(
    r: &mut Renderer,
    bp: &BenchParams,
    sigma: f64,
    out: &mut Vec<AccuracyRow>,
) -> Result<()> {
    let det = bench_detector();
    let n = bp.grid_side;
    let side = (n as f64 * SPACING_PX) as u32;
    let var = sky_variance_e2(&det);
    let psf = GaussianPsf { sigma_px: sigma };
    for (k, &snr) in bp.snrs.iter().enumerate() {
        let flux = flux_of_snr(snr, var, sigma);
        let stars = grid_stars(bp, flux, sigma, k as u32);
        let adu = render_adu(r, side, side, &stars, det, bp.seed, 1000 + k as u32)?;
        let img = Image::new(side as usize, side as usize, &adu)?;
        // The bound at each star's own phase, averaged in variance.
        let crlb_var: f64 = stars
            .iter()
            .map(|s| {
                let c = CrlbInput {
                    phase_x_px: s.x_px - s.x_px.round(),
                    phase_y_px: s.y_px - s.y_px.round(),
                    flux_e: flux,
                    background_e: det.background_e(),
                    read_noise_e: det.read_noise_e,
                    gain_e_per_adu: det.gain_e_per_adu,
                    fit_background: true,
                };
                let (bx, by) = crlb_position(&psf, &c, (5.0 * sigma).ceil() as i64 + 2);
                0.5 * (bx * bx + by * by)
            })
            .sum::<f64>()
            / stars.len() as f64;
        let truth = truth_points(&stars);
        for method in Method::ALL {
            let rep = centroid_frame(&img, &params(method, Some(sigma), &det), None)?;
            let pairs = match_stars(&truth, &rep.stars, 2.0);
            let st = stats(&pairs, truth.len(), rep.stars.len());
            let rms = (0.5 * (st.rms_x_px.powi(2) + st.rms_y_px.powi(2))).sqrt();
            let crlb = crlb_var.sqrt();
            out.push(AccuracyRow {
                method,
                psf_sigma_px: sigma,
                snr,
                rms_px: rms,
                crlb_px: crlb,
                ratio: rms / crlb,
                matched: st.matched,
                completeness: st.completeness,
            });
        }
    }
    Ok(())
}

/// S-curves of CoG and IWC at PSF σ `sigma` on the noiseless expected image of an SNR-100
/// star, thresholded as its noisy frame would be (known sky σ).
fn scurve(r: &mut Renderer, bp: &BenchParams, sigma: f64, out: &mut Vec<ScurveRow>) -> Result<()> {
    let det = bench_detector();
    let var = sky_variance_e2(&det);
    let flux = flux_of_snr(100.0, var, sigma);
    let m = bp.scurve_steps.max(2);
    let phases: Vec<f64> = (0..m).map(|i| -0.5 + i as f64 / m as f64).collect();
    let stars: Vec<StarOnDetector> = phases
        .iter()
        .enumerate()
        .map(|(i, &p)| StarOnDetector {
            x_px: SPACING_PX * (i as f64 + 0.5) + p,
            y_px: SPACING_PX * 0.5,
            electrons_e: flux,
            sigma_px: sigma,
            colour_nm: None,
        })
        .collect();
    let (w, h) = ((SPACING_PX as usize * m) as u32, SPACING_PX as u32);
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: w,
        height_px: h,
        stars: &stars,
        detector: det,
        seed: bp.seed,
        frame: 0,
    };
    let opts = RenderOptions {
        want_expected: true,
        poison: false,
    };
    let expected = r.render(&spec, &opts)?.expected_e.unwrap_or_default();
    let img = Image::new(w as usize, h as usize, &expected)?;
    for method in [Method::Cog, Method::Iwc] {
        let mut p = params(method, Some(sigma), &det);
        p.known_background = Some((0.0, var.sqrt()));
        p.detect.gain_e_per_adu = Some(1.0);
        let rep = centroid_frame(&img, &p, None)?;
        let truth = truth_points(&stars);
        let pairs = match_stars(&truth, &rep.stars, 2.0);
        let points: Vec<(f64, f64)> = pairs.iter().map(|q| (phases[q.truth], q.dx_px)).collect();
        out.push(ScurveRow {
            method,
            psf_sigma_px: sigma,
            amplitude_px: points.iter().map(|p| p.1.abs()).fold(0.0, f64::max),
            points,
        });
    }
    Ok(())
}

/// Runs the whole benchmark.
pub fn run(r: &mut Renderer, bp: &BenchParams) -> Result<BenchReport> {
    let mut acc = Vec::new();
    for &s in &bp.accuracy_sigmas_px {
        accuracy(r, bp, s, &mut acc)?;
    }
    let mut sc = Vec::new();
    for &s in &bp.scurve_sigmas_px {
        scurve(r, bp, s, &mut sc)?;
    }
    // The field: uniform positions, magnitudes uniform in 6–12.5 (equal counts per bin),
    // zero point 1.2e8 e⁻/s and 0.1 s as in the default scene, σ = 1 px.
    let det = bench_detector();
    let (side, zp_e) = (bp.field_px, 1.2e8 * 0.1);
    let (m0, m1) = (6.0, 12.5);
    let mags: Vec<f64> = (0..bp.field_stars)
        .map(|i| m0 + (m1 - m0) * (phase_draw(bp.seed, i, 9000)[0] + 0.5))
        .collect();
    let stars: Vec<StarOnDetector> = (0..bp.field_stars)
        .map(|i| {
            let [u, v] = phase_draw(bp.seed, i, 9001);
            StarOnDetector {
                x_px: (u + 0.5) * f64::from(side) - 0.5,
                y_px: (v + 0.5) * f64::from(side) - 0.5,
                electrons_e: zp_e * 10f64.powf(-0.4 * mags[i]),
                sigma_px: 1.0,
                colour_nm: None,
            }
        })
        .collect();
    let adu = render_adu(r, side, side, &stars, det, bp.seed, 5000)?;
    let img = Image::new(side as usize, side as usize, &adu)?;
    let p = params(Method::Iwc, None, &det);
    let rep = centroid_frame(&img, &p, None)?;
    let truth = truth_points(&stars);
    let pairs = match_stars(&truth, &rep.stars, 2.0);
    let mut matched_det = vec![false; rep.stars.len()];
    let mut matched_truth = vec![false; truth.len()];
    for q in &pairs {
        matched_det[q.detection] = true;
        matched_truth[q.truth] = true;
    }
    let mut completeness = Vec::new();
    let mut lo = m0;
    while lo < m1 - 1e-9 {
        let hi = lo + 0.5;
        let in_bin: Vec<usize> = (0..truth.len())
            .filter(|&i| mags[i] >= lo && mags[i] < hi)
            .collect();
        let matched = in_bin.iter().filter(|&&i| matched_truth[i]).count();
        let fp = rep
            .stars
            .iter()
            .enumerate()
            .filter(|(d, _)| !matched_det[*d])
            .filter(|(_, c)| {
                let m = -2.5 * (c.flux * det.gain_e_per_adu / zp_e).log10();
                m >= lo && m < hi
            })
            .count();
        completeness.push(CompletenessRow {
            mag_lo: lo,
            mag_hi: hi,
            truth: in_bin.len(),
            matched,
            completeness: matched as f64 / in_bin.len().max(1) as f64,
            false_positives: fp,
        });
        lo = hi;
    }
    // Throughput on the same frame: detection + IWC, PSF width unknown (estimated per star).
    let mut times = Vec::new();
    for _ in 0..bp.throughput_runs.max(1) {
        let t = Instant::now();
        let rr = centroid_frame(&img, &p, None)?;
        times.push((t.elapsed().as_secs_f64() * 1e3, rr.timings));
    }
    let throughput = ThroughputRow {
        method: Method::Iwc,
        width: side,
        height: side,
        stars: bp.field_stars,
        ms_per_frame: median(times.iter().map(|t| t.0).collect()),
        background_ms: median(times.iter().map(|t| t.1.background_ms).collect()),
        detect_ms: median(times.iter().map(|t| t.1.detect_ms).collect()),
        measure_ms: median(times.iter().map(|t| t.1.measure_ms).collect()),
        threads: rayon::current_num_threads(),
    };
    // Every method on the same frame: the centroid step per measured star.
    let mut throughput_methods = Vec::new();
    for method in Method::ALL {
        let q = params(method, (method == Method::Psf).then_some(1.0), &det);
        let timed = |q: &CentroidParams| -> Result<(f64, f64, usize)> {
            let mut runs = Vec::new();
            for _ in 0..bp.throughput_runs.clamp(1, 3) {
                let t = Instant::now();
                let rr = centroid_frame(&img, q, None)?;
                runs.push((
                    t.elapsed().as_secs_f64() * 1e3,
                    rr.timings.measure_ms * 1e3 / rr.stars.len().max(1) as f64,
                    rr.stars.len(),
                ));
            }
            Ok((
                median(runs.iter().map(|t| t.0).collect()),
                median(runs.iter().map(|t| t.1).collect()),
                runs[0].2,
            ))
        };
        let (ms_per_frame, us_per_star, measured) = timed(&q)?;
        let fits = matches!(method, Method::Gauss | Method::Psf);
        let without = if fits {
            let mut single = q;
            single.detect.split_pairs = false;
            Some(timed(&single)?.1)
        } else {
            None
        };
        throughput_methods.push(MethodThroughputRow {
            method,
            ms_per_frame,
            us_per_star,
            us_per_star_without_pair_fits: without,
            stars_measured: measured,
            threads: rayon::current_num_threads(),
        });
    }
    // A star-free frame.
    let noise = render_adu(r, side, side, &[], det, bp.seed, 7000)?;
    let img = Image::new(side as usize, side as usize, &noise)?;
    let count = |filter: DetectionFilter| -> Result<usize> {
        let mut q = params(Method::Cog, None, &det);
        q.detect.filter = filter;
        Ok(centroid_frame(&img, &q, None)?.stars.len())
    };
    let pixels = (side as usize).pow(2);
    let k = CentroidParams::default().detect.threshold_sigma;
    let noise_frame = NoiseFrameRow {
        pixels,
        threshold_sigma: k,
        detections: count(DetectionFilter::Matched)?,
        detections_raw: count(DetectionFilter::Raw)?,
        bound: pixels as f64 * normal_tail(k),
    };
    let false_alarms_per_mpix = noise_frame.detections as f64 / pixels as f64 * 1e6;
    let mut detections = Vec::new();
    for &s in &bp.detection_sigmas_px {
        detection(r, bp, s, false_alarms_per_mpix, &mut detections)?;
    }
    Ok(BenchReport {
        adapter: r.adapter(),
        accuracy: acc,
        scurve: sc,
        completeness,
        noise_frame,
        throughput,
        throughput_methods,
        detection: detections,
    })
}

/// The report as a markdown document.
pub fn markdown(rep: &BenchReport) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "# starplate bench centroid\n\nRenderer: {}\n\n",
        rep.adapter
    ));
    s.push_str("## Accuracy vs SNR (per-axis RMS, px)\n\n| method | σ px | SNR | rms px | CRLB px | ratio | completeness |\n|---|---|---|---|---|---|---|\n");
    for a in &rep.accuracy {
        s.push_str(&format!(
            "| {} | {} | {} | {:.5} | {:.5} | {:.3} | {:.3} |\n",
            a.method.name(),
            a.psf_sigma_px,
            a.snr,
            a.rms_px,
            a.crlb_px,
            a.ratio,
            a.completeness
        ));
    }
    s.push_str("\n## S-curve amplitude (noiseless, SNR-100 flux, px)\n\n| method | σ px | amplitude px |\n|---|---|---|\n");
    for c in &rep.scurve {
        s.push_str(&format!(
            "| {} | {} | {:.5} |\n",
            c.method.name(),
            c.psf_sigma_px,
            c.amplitude_px
        ));
    }
    s.push_str("\n## Completeness vs magnitude (IWC, σ = 1 px)\n\n| mag | truth | matched | completeness | false positives |\n|---|---|---|---|---|\n");
    for c in &rep.completeness {
        s.push_str(&format!(
            "| {:.1}–{:.1} | {} | {} | {:.3} | {} |\n",
            c.mag_lo, c.mag_hi, c.truth, c.matched, c.completeness, c.false_positives
        ));
    }
    let n = &rep.noise_frame;
    s.push_str(&format!(
        "\nStar-free frame ({} px, {}σ): {} detections (matched filter), {} by raw thresholding (min area 2); the threshold's bound pixels·Q(k) = {:.2}.\n",
        n.pixels, n.threshold_sigma, n.detections, n.detections_raw, n.bound
    ));
    let t = &rep.throughput;
    s.push_str(&format!(
        "\n## Throughput\n\n{} x {} px, {} stars, {}: {:.2} ms per frame (background {:.2}, detection {:.2}, centroids {:.2}; {} threads)\n",
        t.width, t.height, t.stars, t.method.name(), t.ms_per_frame, t.background_ms, t.detect_ms, t.measure_ms, t.threads
    ));
    s.push_str(
        "\n| method | ms per frame | µs per star | without pair fits | stars | threads |\n|---|---|---|---|---|---|\n",
    );
    for m in &rep.throughput_methods {
        s.push_str(&format!(
            "| {} | {:.2} | {:.1} | {} | {} | {} |\n",
            m.method.name(),
            m.ms_per_frame,
            m.us_per_star,
            m.us_per_star_without_pair_fits
                .map_or("—".into(), |u| format!("{u:.1}")),
            m.stars_measured,
            m.threads
        ));
    }
    s.push_str("\n## Detection: completeness against SNR (default detection, IWC)\n\n| σ px | SNR | stars | matched | completeness | ± | theory | false alarms / Mpx | bound |\n|---|---|---|---|---|---|---|---|---|\n");
    for d in &rep.detection {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} |\n",
            d.psf_sigma_px,
            d.snr,
            d.stars,
            d.matched,
            d.completeness,
            d.completeness_stderr,
            d.theory_completeness,
            d.false_alarms_per_mpix,
            d.false_alarms_bound_per_mpix
        ));
    }
    s
}
