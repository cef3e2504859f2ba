//! `starplate centroid FRAME`: detect and measure the stars of a frame, and with `--truth`
//! match them to the renderer's truth.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use serde::Serialize;
use starplate::centroid::detect::DetectionFilter;
use starplate::centroid::fit::PsfModel;
use starplate::centroid::image::{Image, Pixel};
use starplate::centroid::matching::{match_stars, stats, visible_truth, MatchStats, TruthPoint};
use starplate::centroid::sampled_psf::SampledPsf;
use starplate::centroid::{
    centroid_frame, Centroid, CentroidParams, CentroidReport, CentroidTimings, Method,
};
use starplate::io::read::{read_frame, FrameData};
use starplate::io::truth::read_truth_csv;
use starplate::truth::Placement;

/// Arguments of `centroid`.
#[derive(Args, Debug)]
pub struct CentroidArgs {
    /// The frame: FITS (any 2-D integer or float image, tile-compressed too), PNG (8/16-bit
    /// grey), EXR or NPY (2-D u16 or float).
    pub frame: PathBuf,
    /// cog | iwc | gauss | psf.
    #[arg(long, default_value = "iwc", value_parser = parse_method)]
    pub method: Method,
    /// Truth CSV (`frame_NNNN_truth.csv`) to match against.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// PSF σ, px (the IWC window and the `psf` model; estimated per star when absent).
    #[arg(long)]
    pub psf_sigma: Option<f64>,
    /// PSF image for `--method psf` (FITS, PNG or EXR; its centre is the PSF's origin).
    #[arg(long)]
    pub psf: Option<PathBuf>,
    /// Samples per detector pixel of the `--psf` image.
    #[arg(long, default_value_t = 1.0)]
    pub psf_oversample: f64,
    /// Gain, e⁻/ADU (default: the FITS `GAIN` card; without one, background noise only).
    #[arg(long)]
    pub gain: Option<f64>,
    /// Saturation level, ADU (default: the FITS `SATURATE` card, or the PNG's maximum).
    #[arg(long)]
    pub saturation: Option<f64>,
    /// Detection: `matched` (the frame convolved with the PSF's matched filter, thresholded
    /// in σ of the filtered noise, hot pixels and cosmic rays rejected) or `raw` (raw pixels
    /// above the background σ, components of `--min-area`).
    #[arg(long, default_value = "matched", value_parser = parse_detect)]
    pub detect: DetectionFilter,
    /// Detection threshold, σ of the thresholded image's noise.
    #[arg(long, default_value_t = 5.0)]
    pub threshold_sigma: f64,
    /// Smallest detection of `--detect raw`, px.
    #[arg(long, default_value_t = 2)]
    pub min_area: usize,
    /// The sharpest star kept, σ px: sharper sources are hot pixels or cosmic rays.
    #[arg(long, default_value_t = 0.5)]
    pub min_star_sigma: f64,
    /// Background tile side, px.
    #[arg(long, default_value_t = 64)]
    pub tile: usize,
    /// Matching gate, px.
    #[arg(long, default_value_t = 2.0)]
    pub gate: f64,
}

fn parse_detect(s: &str) -> Result<DetectionFilter, String> {
    match s {
        "matched" => Ok(DetectionFilter::Matched),
        "raw" => Ok(DetectionFilter::Raw),
        _ => Err(format!("unknown detection `{s}` (matched, raw)")),
    }
}

fn parse_method(s: &str) -> Result<Method, String> {
    s.parse().map_err(|e: starplate::Error| e.to_string())
}

#[derive(Serialize)]
struct Output<'a> {
    frame: String,
    method: Method,
    width: usize,
    height: usize,
    background_adu: f64,
    noise_adu: f64,
    rejected_point_like: usize,
    timings: CentroidTimings,
    stars: &'a [Centroid],
    #[serde(rename = "match", skip_serializing_if = "Option::is_none")]
    matched: Option<MatchStats>,
}

fn run_on<T: Pixel>(
    w: usize,
    h: usize,
    d: &[T],
    p: &CentroidParams,
    psf: Option<&SampledPsf>,
) -> Result<CentroidReport> {
    let psf = psf.map(|m| m as &dyn PsfModel);
    Ok(centroid_frame(&Image::new(w, h, d)?, p, psf)?)
}

/// The `--psf` image as a pixel-integrated model.
fn load_psf(path: &std::path::Path, oversample: f64) -> Result<SampledPsf> {
    let f = read_frame(path).context("reading the PSF")?;
    let v: Vec<f32> = match f.data {
        FrameData::U16(d) => d.into_iter().map(f32::from).collect(),
        FrameData::F32(d) => d,
    };
    SampledPsf::new("--psf", f.width, f.height, &v, oversample)
        .with_context(|| format!("PSF {}", path.display()))
}

/// Runs `centroid`.
pub fn run(a: &CentroidArgs) -> Result<()> {
    let frame = read_frame(&a.frame)?;
    let mut p = CentroidParams {
        method: a.method,
        psf_sigma_px: a.psf_sigma,
        ..Default::default()
    };
    p.background.tile_px = a.tile;
    p.detect.threshold_sigma = a.threshold_sigma;
    p.detect.min_area_px = a.min_area.max(1);
    p.detect.filter = a.detect;
    p.detect.min_star_sigma_px = a.min_star_sigma;
    anyhow::ensure!(
        a.min_star_sigma.is_finite() && (0.1..=64.0).contains(&a.min_star_sigma),
        "`--min-star-sigma` = {} must be within 0.1–64 px",
        a.min_star_sigma
    );
    p.detect.gain_e_per_adu = a.gain.or(frame.gain_e_per_adu);
    p.detect.saturation_adu = a.saturation.or(frame.saturate_adu);
    for (key, v) in [("--threshold-sigma", a.threshold_sigma), ("--gate", a.gate)] {
        anyhow::ensure!(v.is_finite() && v > 0.0, "`{key}` = {v} must be positive");
    }
    if let Some(g) = p.detect.gain_e_per_adu {
        anyhow::ensure!(g.is_finite() && g > 0.0, "`--gain` = {g} must be positive");
    }
    let psf = match &a.psf {
        None => None,
        Some(path) => {
            anyhow::ensure!(
                a.method == Method::Psf,
                "`--psf` is the model of `--method psf`, not of `{}`",
                a.method.name()
            );
            let m = load_psf(path, a.psf_oversample)?;
            p.psf_sigma_px = p.psf_sigma_px.or(Some(m.sigma_px().clamp(0.1, 64.0)));
            Some(m)
        }
    };
    let (w, h) = (frame.width, frame.height);
    let report = match &frame.data {
        FrameData::U16(d) => run_on(w, h, d, &p, psf.as_ref()),
        FrameData::F32(d) => run_on(w, h, d, &p, psf.as_ref()),
    }
    .with_context(|| format!("centroiding {}", a.frame.display()))?;
    let matched = match &a.truth {
        None => None,
        Some(t) => {
            let rows = read_truth_csv(t).context("reading the truth")?;
            let truth = visible_truth(
                rows.iter().map(|r| {
                    (
                        TruthPoint {
                            id: r.id,
                            x_px: r.x_px,
                            y_px: r.y_px,
                        },
                        r.placement == Placement::Outside,
                    )
                }),
                w,
                h,
            );
            let pairs = match_stars(&truth, &report.stars, a.gate);
            Some(stats(&pairs, truth.len(), report.stars.len()))
        }
    };
    if a.json {
        let out = Output {
            frame: a.frame.display().to_string(),
            method: a.method,
            width: w,
            height: h,
            background_adu: report.background_adu,
            noise_adu: report.noise_adu,
            rejected_point_like: report.rejected_point_like,
            timings: report.timings,
            stars: &report.stars,
            matched,
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "{}: {} x {} px, background {:.2} ADU, noise {:.3} ADU, {} stars ({}, {:.1} ms)",
        a.frame.display(),
        w,
        h,
        report.background_adu,
        report.noise_adu,
        report.stars.len(),
        a.method.name(),
        report.timings.total_ms()
    );
    println!(
        "{:>10} {:>10} {:>12} {:>9} {:>7} {:>8} {:>8} {:>5}",
        "x", "y", "flux", "snr", "fwhm", "sx", "sy", "flags"
    );
    for s in &report.stars {
        println!(
            "{:>10.4} {:>10.4} {:>12.1} {:>9.1} {:>7.3} {:>8.4} {:>8.4} {:>5}",
            s.x, s.y, s.flux, s.snr, s.fwhm_px, s.sigma_x_px, s.sigma_y_px, s.flags
        );
    }
    if let Some(m) = matched {
        println!(
            "match (gate {} px): {} of {} truth stars (completeness {:.4}), {} false positives; \
             rms x {:.5} px, y {:.5} px; bias x {:+.5} px, y {:+.5} px",
            a.gate,
            m.matched,
            m.truth_count,
            m.completeness,
            m.false_positives,
            m.rms_x_px,
            m.rms_y_px,
            m.bias_x_px,
            m.bias_y_px
        );
    }
    Ok(())
}
