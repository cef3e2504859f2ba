//! # The centroider (CPU)
//!
//! A frame (u16 ADU or f32, [`image::Image`]) goes through four steps, each in its own module:
//!
//! 1. [`background`]: tiled κ-σ-clipped median and MAD maps of the sky, interpolated between
//!    tile centres;
//! 2. [`detect`]: the frame convolved with the PSF's matched filter ([`filter`]) and
//!    thresholded at k σ of the filtered noise, 8-connected components of a minimum area, split
//!    at significant saddles into sources, flagged for the frame edge, saturation and blending;
//!    a second stage on the raw pixels rejects hot pixels and cosmic-ray hits;
//! 3. a position per source by one of four [`Method`]s: thresholded centre of gravity and the
//!    iterative Gaussian-windowed centroid ([`moments`]), or a Levenberg–Marquardt fit of the
//!    pixel-integrated 2-D Gaussian or of a given PSF ([`fit`]), jointly over the sources of a
//!    blended component;
//! 4. truth matching and statistics ([`matching`]) and the Cramér–Rao bound ([`crlb`]).
//!
//! Positions follow DESIGN.md §4: 0-based, pixel (i, j) covers [i − ½, i + ½) × [j − ½, j + ½),
//! x is the column. Fluxes are in the frame's unit (ADU) above the background. Nothing here
//! uses the GPU; sources are measured in parallel (rayon).

pub mod background;
pub mod crlb;
pub mod detect;
pub mod erfc;
pub mod filter;
pub mod fit;
pub mod image;
pub mod linalg;
pub mod matching;
pub mod moments;
pub mod pair;
pub mod sampled_psf;
pub mod separable;

use std::str::FromStr;
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::error::{check_range, Error, Range, Result};
use background::{BackgroundMap, BackgroundParams};
use detect::{DetectParams, Source, FLAG_FIT_FAILED, FLAG_NOT_CONVERGED};
use fit::{FitModel, GaussianPsf, PsfModel};
use image::{Image, Pixel};
use moments::{cog, iwc, iwc_width, IwcParams, MomentEstimate};

/// FWHM per σ of a Gaussian: 2√(2 ln 2).
pub const FWHM_PER_SIGMA: f64 = 2.354_820_045_030_949;

/// A centroid method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Thresholded centre of gravity.
    Cog,
    /// Iterative Gaussian-windowed intensity-weighted centroid.
    Iwc,
    /// Levenberg–Marquardt fit of a pixel-integrated 2-D Gaussian (free width).
    Gauss,
    /// Fit of the given PSF model (fixed shape).
    Psf,
}

impl Method {
    /// All methods, in the order reports list them.
    pub const ALL: [Method; 4] = [Method::Cog, Method::Iwc, Method::Gauss, Method::Psf];

    /// The method's name as the CLI spells it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cog => "cog",
            Self::Iwc => "iwc",
            Self::Gauss => "gauss",
            Self::Psf => "psf",
        }
    }
}

impl FromStr for Method {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| Error::Invalid {
                key: "method".into(),
                message: format!("unknown centroid method `{s}` (cog, iwc, gauss, psf)"),
            })
    }
}

/// Everything the centroider is told.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CentroidParams {
    /// The method.
    pub method: Method,
    /// Background estimation.
    pub background: BackgroundParams,
    /// Detection (threshold, area, deblending, saturation, gain).
    pub detect: DetectParams,
    /// The PSF's σ, px, when known: the IWC window, the Gaussian fit's start and the PSF
    /// fit's model. Estimated per source when `None`.
    pub psf_sigma_px: Option<f64>,
    /// A known uniform sky (level, noise σ), ADU, instead of the estimated maps.
    pub known_background: Option<(f64, f64)>,
}

impl Default for CentroidParams {
    fn default() -> Self {
        Self {
            method: Method::Iwc,
            background: BackgroundParams::default(),
            detect: DetectParams::default(),
            psf_sigma_px: None,
            known_background: None,
        }
    }
}

/// One measured star.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Centroid {
    /// Column, px (DESIGN.md §4).
    pub x: f64,
    /// Row, px.
    pub y: f64,
    /// Flux above the local background, ADU.
    pub flux: f64,
    /// Local background, ADU.
    pub background: f64,
    /// Signal-to-noise ratio of the flux, one definition for every method ([`snr_of`]).
    pub snr: f64,
    /// Full width at half maximum, px (pixel width removed).
    pub fwhm_px: f64,
    /// Estimated 1σ uncertainty of x, px.
    pub sigma_x_px: f64,
    /// Estimated 1σ uncertainty of y, px.
    pub sigma_y_px: f64,
    /// Above-threshold pixels.
    pub area_px: usize,
    /// Height of the highest pixel above the background, ADU.
    pub peak: f64,
    /// `detect::FLAG_*` bits.
    pub flags: u32,
}

/// Wall time of each step, ms.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CentroidTimings {
    /// Background maps.
    pub background_ms: f64,
    /// Thresholding, components, deblending.
    pub detect_ms: f64,
    /// Centroids.
    pub measure_ms: f64,
}

impl CentroidTimings {
    /// Sum of the steps.
    pub fn total_ms(&self) -> f64 {
        self.background_ms + self.detect_ms + self.measure_ms
    }
}

/// The centroider's output for one frame.
#[derive(Clone, Debug)]
pub struct CentroidReport {
    /// Stars, in detection order (by component, then peak row and column).
    pub stars: Vec<Centroid>,
    /// Median background level, ADU.
    pub background_adu: f64,
    /// Median background noise σ, ADU.
    pub noise_adu: f64,
    /// Detections rejected as too sharp for a star (hot pixels, cosmic-ray hits).
    pub rejected_point_like: usize,
    /// Step timings.
    pub timings: CentroidTimings,
}

/// Detects and measures the stars of `img`. `psf` is the model of [`Method::Psf`] (a Gaussian
/// of `psf_sigma_px` when `None`).
pub fn centroid_frame<T: Pixel>(
    img: &Image<T>,
    p: &CentroidParams,
    psf: Option<&dyn PsfModel>,
) -> Result<CentroidReport> {
    if let Some(s) = p.psf_sigma_px {
        check_range("psf_sigma_px", s, Range::closed(0.1, 64.0))?;
    }
    let gauss_psf = p.psf_sigma_px.map(|s| GaussianPsf { sigma_px: s });
    let psf: Option<&dyn PsfModel> = psf.or(gauss_psf.as_ref().map(|g| g as &dyn PsfModel));
    if p.method == Method::Psf && psf.is_none() {
        return Err(Error::Invalid {
            key: "method".into(),
            message: "`psf` needs a PSF model: give the PSF σ (--psf-sigma)".into(),
        });
    }
    let t0 = Instant::now();
    let bg = match p.known_background {
        Some((level, noise)) => BackgroundMap::uniform(img.width(), img.height(), level, noise),
        None => BackgroundMap::estimate(img, &p.background)?,
    };
    let t1 = Instant::now();
    let mut dp = p.detect;
    dp.filter_sigma_px = dp.filter_sigma_px.or(psf.map(|m| m.sigma_px()));
    let detection = detect::detect(img, &bg, &dp);
    let sources = &detection.sources;
    let t2 = Instant::now();
    // Every estimate of a source that has any is finite; one whose every estimate failed (no
    // positive pixel left after masking, say) is dropped rather than reported at NaN.
    let mut stars = merge_split(measure(img, &bg, sources, &detection.masked, p, psf));
    stars.retain(|s| s.x.is_finite() && s.y.is_finite());
    let t3 = Instant::now();
    let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
    Ok(CentroidReport {
        stars,
        background_adu: bg.median_level(),
        noise_adu: bg.median_noise(),
        rejected_point_like: detection.rejected_point_like,
        timings: CentroidTimings {
            background_ms: ms(t0, t1),
            detect_ms: ms(t1, t2),
            measure_ms: ms(t2, t3),
        },
    })
}

/// Estimates closer than this, px, are one star. Two components of one star cut apart by
/// missing pixels both converge on it (the windows skip the gap), to within their noise
/// (≲ 0.1 px at the SNR that detects both halves); two real stars this close are not
/// resolved by any of the methods and give one estimate already.
pub const SPLIT_MERGE_PX: f64 = 0.5;

/// Merges each estimate into a higher-SNR one closer than [`SPLIT_MERGE_PX`] (kept, flagged
/// [`detect::FLAG_SPLIT`]); estimates with a non-finite position are never merged. Order is
/// kept.
fn merge_split(mut stars: Vec<Centroid>) -> Vec<Centroid> {
    let mut order: Vec<usize> = (0..stars.len())
        .filter(|&i| stars[i].x.is_finite() && stars[i].y.is_finite())
        .collect();
    order.sort_by(|&a, &b| stars[a].x.total_cmp(&stars[b].x));
    let mut dropped = vec![false; stars.len()];
    for (k, &i) in order.iter().enumerate() {
        for &j in &order[k + 1..] {
            if dropped[i] || stars[j].x - stars[i].x > SPLIT_MERGE_PX {
                break;
            }
            let (dx, dy) = (stars[j].x - stars[i].x, stars[j].y - stars[i].y);
            if dropped[j] || dx.hypot(dy) > SPLIT_MERGE_PX {
                continue;
            }
            let (keep, lose) = if stars[j].snr > stars[i].snr {
                (j, i)
            } else {
                (i, j)
            };
            dropped[lose] = true;
            stars[keep].flags |= detect::FLAG_SPLIT;
        }
    }
    let mut k = 0;
    stars.retain(|_| {
        k += 1;
        !dropped[k - 1]
    });
    stars
}

/// The window σ for a source: the given PSF σ, else the moment width of a first IWC pass
/// started with a window estimated from peak and flux (σ² ≈ S/(2πP) for a Gaussian).
fn window_sigma(src: &Source, c: &MomentEstimate, p: &CentroidParams) -> f64 {
    p.psf_sigma_px.unwrap_or_else(|| {
        (c.sum_adu / (std::f64::consts::TAU * src.peak_adu.max(1e-30)))
            .sqrt()
            .clamp(0.4, 16.0)
    })
}

/// The IWC window for a PSF of width σ: 1.5σ, at least 1.5 px. A matched window (σ_w = σ)
/// is best when the sky dominates the noise, a flat one (the CoG) when the star's own shot
/// noise does; 1.5σ measured within 2–14 % of the Cramér–Rao bound from SNR 20 to 1000 at
/// σ = 1 px, against 6–40 % for the matched window (BENCHMARKS.md). Below 1.5 px the product
/// of window and PSF is undersampled and the fixed point acquires an S-curve: 0.25 px at
/// σ = 0.5 px for a matched window, 0.009 px with the floor.
pub fn iwc_window_px(sigma_px: f64) -> f64 {
    (1.5 * sigma_px).max(1.5)
}

/// The step below which the first IWC pass of a source of unknown width stops, px. That pass
/// only measures the width for the second's window (and starts it): the windowed second
/// moment is stationary at the centroid, so a centre δ off changes it by ~δ²/σ² (1e-6 at
/// 1e-3 px), and the second pass converges to its own fixed point from there. Against 1e-6
/// for both passes: 28 % fewer iterations on the throughput frame; the returned positions
/// moved by a median 7e-9 px, 99 % within 1.5e-4 px (the second pass's own convergence error
/// where its fixed-point iteration is slow, its steps' stopping rule being 1e-6 px). A source
/// whose width pass finds no width (NaN: no second window to size) is returned by the full
/// pass at 1e-6, as before.
pub const WIDTH_PASS_TOLERANCE_PX: f64 = 1e-3;

fn iwc_of<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    src: &Source,
    c: &MomentEstimate,
    p: &CentroidParams,
    exclude: &[u32],
) -> MomentEstimate {
    let gain = p.detect.gain_e_per_adu;
    let s0 = window_sigma(src, c, p);
    let params = |s: f64, tolerance_px: f64| IwcParams {
        window_sigma_px: iwc_window_px(s),
        psf_sigma_px: s,
        tolerance_px,
        max_iterations: 60,
    };
    if p.psf_sigma_px.is_some() {
        return iwc(img, bg, (c.x_px, c.y_px), &params(s0, 1e-6), gain, exclude);
    }
    let start = (c.x_px, c.y_px);
    let width_pass = params(s0, WIDTH_PASS_TOLERANCE_PX);
    let first = iwc_width(img, bg, start, &width_pass, gain, exclude);
    if !first.width_px.is_finite() {
        // No width to size a second window: the first pass's full estimate, converged as
        // every returned estimate is, is the source's.
        return iwc(img, bg, start, &params(s0, 1e-6), gain, exclude);
    }
    let s1 = first.width_px.clamp(0.4, 16.0);
    iwc(
        img,
        bg,
        (first.x_px, first.y_px),
        &params(s1, 1e-6),
        gain,
        exclude,
    )
}

/// Every method's SNR, of its flux F (ADU) for a star of width σ (px) over a sky of noise σₙ
/// (ADU) and gain g (e⁻/ADU, shot noise off without one): the flux over its noise in the
/// PSF-weighted measurement, F/√(F/g + A·σₙ²) with the noise-equivalent area
/// A = 4π(σ² + 1/12) (King, PASP 95, 163, 1983; `crlb::snr_of_flux`, the SNR of the benchmark's
/// frames). One definition, so that one star has one SNR whichever method measured it (up to
/// their flux estimates: the CoG's counts only its above-threshold pixels); an aperture's own
/// noise (the IWC's box of 121 px at σ = 1 px) would report a third of it for a faint star.
/// A width that is not finite counts as 1 px.
pub fn snr_of(flux_adu: f64, sigma_px: f64, noise_adu: f64, gain: Option<f64>) -> f64 {
    let s = if sigma_px.is_finite() && sigma_px > 0.0 {
        sigma_px
    } else {
        1.0
    };
    let area = 4.0 * std::f64::consts::PI * (s * s + 1.0 / 12.0);
    let var = flux_adu.max(0.0) / gain.unwrap_or(f64::INFINITY) + area * noise_adu * noise_adu;
    flux_adu / var.sqrt()
}

fn moment_centroid(
    src: &Source,
    e: &MomentEstimate,
    bg: &BackgroundMap,
    gain: Option<f64>,
) -> Centroid {
    let (level, noise) = bg.at(e.x_px, e.y_px);
    Centroid {
        x: e.x_px,
        y: e.y_px,
        flux: e.sum_adu,
        background: level,
        snr: snr_of(e.sum_adu, e.width_px, noise, gain),
        fwhm_px: FWHM_PER_SIGMA * e.width_px,
        sigma_x_px: e.sigma_x_px,
        sigma_y_px: e.sigma_y_px,
        area_px: src.pixels.len(),
        peak: src.peak_adu,
        flags: src.flags | e.flags,
    }
}

/// Measures `sources`; `masked` (sorted flat indices: rejected hot pixels and cosmic-ray hits)
/// are left out of every window and fit as missing pixels.
fn measure<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    sources: &[Source],
    masked: &[u32],
    p: &CentroidParams,
    psf: Option<&dyn PsfModel>,
) -> Vec<Centroid> {
    let gain = p.detect.gain_e_per_adu;
    let cogs: Vec<MomentEstimate> = sources.par_iter().map(|s| cog(img, bg, s, gain)).collect();
    // The sources of each component (consecutive in detection order).
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (i, s) in sources.iter().enumerate() {
        if i > 0 && sources[i - 1].component == s.component {
            groups.last_mut().expect("a group exists").push(i);
        } else {
            groups.push(vec![i]);
        }
    }
    let mut group_of = vec![0; sources.len()];
    for (g, members) in groups.iter().enumerate() {
        members.iter().for_each(|&i| group_of[i] = g);
    }
    // A blended source's IWC leaves out the pixels of its neighbours.
    let exclusion = |i: usize| -> std::borrow::Cow<[u32]> {
        let g = &groups[group_of[i]];
        if g.len() == 1 {
            return std::borrow::Cow::Borrowed(masked);
        }
        let mut v: Vec<u32> = g
            .iter()
            .filter(|&&j| j != i)
            .flat_map(|&j| sources[j].pixels.iter().copied())
            .chain(masked.iter().copied())
            .collect();
        v.sort_unstable();
        std::borrow::Cow::Owned(v)
    };
    let iwcs = || -> Vec<Centroid> {
        (0..sources.len())
            .into_par_iter()
            .map(|i| {
                let e = iwc_of(img, bg, &sources[i], &cogs[i], p, &exclusion(i));
                moment_centroid(&sources[i], &e, bg, gain)
            })
            .collect()
    };
    match p.method {
        Method::Cog => sources
            .iter()
            .zip(&cogs)
            .map(|(s, c)| moment_centroid(s, c, bg, gain))
            .collect(),
        Method::Iwc => iwcs(),
        Method::Gauss | Method::Psf => {
            let starts = iwcs();
            let model = match (p.method, psf) {
                (Method::Psf, Some(m)) => FitModel::Psf(m),
                _ => FitModel::Gaussian,
            };
            let fitted: Vec<Vec<Centroid>> = groups
                .par_iter()
                .map(|g| fit_group(img, bg, g, &starts, masked, p, &model))
                .collect();
            fitted.into_iter().flatten().collect()
        }
    }
}

/// Most sources fitted jointly. A joint fit of n sources solves a (3n + 1)² system up to 1,200
/// times (2 passes × 100 steps × 12 dampings), so a blend of hundreds of peaks (a hostile or
/// absurdly crowded frame) could take minutes; a larger blend keeps its IWC estimates, with
/// `FLAG_FIT_FAILED`.
pub const MAX_JOINT_SOURCES: usize = 16;

/// Joint fit of the sources `group` (indices into `starts`), one centroid each.
fn fit_group<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    group: &[usize],
    starts: &[Centroid],
    masked: &[u32],
    p: &CentroidParams,
    model: &FitModel,
) -> Vec<Centroid> {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let gain = p.detect.gain_e_per_adu;
    let fail = |flag: u32| -> Vec<Centroid> {
        group
            .iter()
            .map(|&i| Centroid {
                flags: starts[i].flags | flag,
                ..starts[i]
            })
            .collect()
    };
    if group.len() > MAX_JOINT_SOURCES {
        // A joint fit costs (4n)³ per step: a blend this large keeps its IWC estimates, flagged.
        return fail(FLAG_FIT_FAILED);
    }
    let sigma0 = match model {
        FitModel::Psf(m) => m.sigma_px(),
        FitModel::Gaussian | FitModel::Trail => p.psf_sigma_px.unwrap_or_else(|| {
            let s = starts[group[0]].fwhm_px / FWHM_PER_SIGMA;
            if s.is_finite() {
                s.clamp(0.4, 16.0)
            } else {
                1.0
            }
        }),
    };
    let r = (3.0 * sigma0 + 1.5).ceil() as i64;
    let (mut x0, mut x1, mut y0, mut y1) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
    for &i in group {
        let (cx, cy) = (starts[i].x.round() as i64, starts[i].y.round() as i64);
        x0 = x0.min(cx - r);
        x1 = x1.max(cx + r);
        y0 = y0.min(cy - r);
        y1 = y1.max(cy + r);
    }
    let clipped = x0 < 0 || y0 < 0 || x1 >= w || y1 >= h;
    let (x0, x1, y0, y1) = (x0.max(0), x1.min(w - 1), y0.max(0), y1.min(h - 1));
    if x0 > x1 || y0 > y1 {
        return fail(FLAG_FIT_FAILED);
    }
    // Pixels of the union of the boxes around each source (box membership by distance), as a
    // stamp over the bounding box (NaN: left out).
    let mut stamp = fit::Stamp {
        x0,
        y0,
        w: (x1 - x0 + 1) as usize,
        h: (y1 - y0 + 1) as usize,
        ..Default::default()
    };
    // One noise σ for the stamp (the maps vary over tens of px, a stamp spans a few).
    let noise = bg.at(0.5 * (x0 + x1) as f64, 0.5 * (y0 + y1) as f64).1;
    for y in y0..=y1 {
        for x in x0..=x1 {
            let near = group.iter().any(|&i| {
                (x - starts[i].x.round() as i64).abs() <= r
                    && (y - starts[i].y.round() as i64).abs() <= r
            });
            let v = f64::from(img.get(x as usize, y as usize));
            let saturated = p.detect.saturation_adu.is_some_and(|s| v >= s);
            let hit = masked.binary_search(&((y * w + x) as u32)).is_ok();
            let keep = near && v.is_finite() && !saturated && !hit;
            stamp.value.push(if keep { v } else { f64::NAN });
            stamp.noise.push(noise);
        }
    }
    let b0 = starts[group[0]].background;
    let mut p0 = vec![b0];
    if let FitModel::Gaussian = model {
        p0.push(sigma0);
    }
    for &i in group {
        p0.extend([starts[i].x, starts[i].y, starts[i].flux.max(1e-3) * 1.1]);
    }
    let bounds = (
        x0 as f64 - 2.0,
        x1 as f64 + 2.0,
        y0 as f64 - 2.0,
        y1 as f64 + 2.0,
    );
    let res = match (model, <[f64; 5]>::try_from(p0.as_slice())) {
        // One star of the free-width Gaussian: the separable fit (the same solution).
        (FitModel::Gaussian, Ok(p5)) => fit::fit_gaussian_stamp(&stamp, &p5, gain, bounds),
        // Several (a blended component), or a Gaussian PSF of given σ: the separable general
        // fit.
        _ if model.is_separable() => separable::fit(model, &stamp, &p0, gain, bounds),
        _ => fit::fit(model, &stamp.data(), &p0, gain, bounds),
    };
    let Some(res) = res else {
        return fail(FLAG_FIT_FAILED);
    };
    let sigma_of = |res: &fit::FitResult| match model {
        FitModel::Gaussian | FitModel::Trail => res.params[1],
        FitModel::Psf(m) => m.sigma_px(),
    };
    // One source that is two stars no saddle separated: the pair, flagged blended.
    let (res, members, pair_flag) = match (group, p.detect.split_pairs) {
        ([i], true) if pair::worth_a_pair(&res) => {
            match pair::fit_pair(model, &stamp, &res, sigma_of(&res), gain, bounds) {
                Some(two) => (two, vec![*i, *i], detect::FLAG_BLENDED),
                None => (res, group.to_vec(), 0),
            }
        }
        _ => (res, group.to_vec(), 0),
    };
    let n = res.params.len();
    let s0 = model.star0();
    let edge = if clipped { detect::FLAG_EDGE } else { 0 };
    let conv = if res.converged { 0 } else { FLAG_NOT_CONVERGED };
    let sigma = sigma_of(&res);
    members
        .iter()
        .enumerate()
        .map(|(k, &i)| {
            let j = s0 + 3 * k;
            let var = |a: usize| res.covariance[a * n + a];
            let flux = res.params[j + 2];
            Centroid {
                x: res.params[j],
                y: res.params[j + 1],
                flux,
                background: res.params[0],
                snr: snr_of(flux, sigma, bg.at(res.params[j], res.params[j + 1]).1, gain),
                fwhm_px: FWHM_PER_SIGMA * sigma,
                sigma_x_px: var(j).sqrt(),
                sigma_y_px: var(j + 1).sqrt(),
                flags: (starts[i].flags & !FLAG_NOT_CONVERGED) | edge | conv | pair_flag,
                ..starts[i]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests;
