//! Detection. By default ([`DetectionFilter::Matched`]) the frame minus its background is
//! convolved with the PSF's matched filter ([`crate::centroid::filter`]) and pixels whose
//! significance S exceeds `k` (σ of the *filtered* noise) are grouped into 8-connected
//! components; each component is split into one source per
//! significant peak of S; a second stage on the raw image then rejects sources too sharp for a
//! star (hot pixels, cosmic-ray hits: [`point_like`]). With [`DetectionFilter::Raw`] the raw
//! pixels are thresholded at `level + k·σ`, components of fewer than `min_area_px` pixels
//! dropped, and the rest split at significant saddles of the raw image
//! (the detection of starplate ≤ 0.8, for comparison).
//!
//! Thresholding runs over row bands in parallel and yields runs (row, first, last column);
//! runs are joined into components by union–find over overlapping runs of adjacent rows
//! (8-connectivity: columns may be off by one). Each component is then split by steepest
//! ascent: every pixel climbs to its highest neighbour, the peaks it reaches name basins, and
//! a basin whose peak stands less than the deblending contrast above its highest saddle towards
//! a brighter basin is merged into that basin. The contrast is the larger of
//! `deblend_sigma` × the peak's noise and `deblend_fraction` × the peak's height (so noise on
//! a bright star's flank never splits it).

use rayon::prelude::*;

use crate::centroid::background::{pixel_variance, BackgroundMap};
use crate::centroid::filter::{EdgeNorms, MatchedFilter, DEFAULT_FILTER_SIGMA_PX};
use crate::centroid::image::{Image, Pixel};

/// A source touches the frame's first or last row or column.
pub const FLAG_EDGE: u32 = 1;
/// A pixel of the source is at or above the saturation level.
pub const FLAG_SATURATED: u32 = 2;
/// The source was split from a component with other peaks.
pub const FLAG_BLENDED: u32 = 4;
/// An iterative centroid or fit did not converge; the position is the best one reached.
pub const FLAG_NOT_CONVERGED: u32 = 8;
/// The fit failed; the position is that of the method it started from.
pub const FLAG_FIT_FAILED: u32 = 16;
/// One star seen as several components (cut apart by missing pixels: a dead column, a row of
/// NaN); the estimates that landed on one position were merged into this one.
pub const FLAG_SPLIT: u32 = 32;

/// What detection thresholds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DetectionFilter {
    /// The background-subtracted frame convolved with the PSF's matched filter, thresholded in
    /// σ of the filtered noise.
    Matched,
    /// The raw frame, thresholded in σ of the pixel noise.
    Raw,
}

/// How sources are detected.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectParams {
    /// What is thresholded.
    pub filter: DetectionFilter,
    /// The matched filter's σ, px (None: the PSF σ the centroider is given, else
    /// [`crate::centroid::filter::DEFAULT_FILTER_SIGMA_PX`]).
    pub filter_sigma_px: Option<f64>,
    /// Detection threshold, in σ of the thresholded image's noise (filtered or raw).
    pub threshold_sigma: f64,
    /// Smallest component of raw thresholding, px (the matched filter keeps every component).
    pub min_area_px: usize,
    /// Deblending contrast in the noise σ of the peak.
    pub deblend_sigma: f64,
    /// Deblending contrast as a fraction of the peak's height above the background.
    pub deblend_fraction: f64,
    /// Saturation level, ADU (pixels at or above it are flagged and left out of fits).
    pub saturation_adu: Option<f64>,
    /// Conversion gain, e⁻/ADU, for the shot noise of source pixels (None: background σ only).
    pub gain_e_per_adu: Option<f64>,
    /// The sharpest star kept, σ px: a source sharper than a Gaussian of this width beyond
    /// the noise is a hot pixel or a cosmic-ray hit ([`point_like`]).
    pub min_star_sigma_px: f64,
    /// The second stage's allowance for noise, σ (None: no second stage).
    pub point_like_sigma: Option<f64>,
    /// Fit a pair of stars to a single source whose single fit leaves too much χ² (the fitting
    /// methods; `centroid::pair`), and keep it when the likelihood-ratio test says so.
    pub split_pairs: bool,
}

impl Default for DetectParams {
    fn default() -> Self {
        Self {
            filter: DetectionFilter::Matched,
            filter_sigma_px: None,
            threshold_sigma: 5.0,
            min_area_px: 2,
            deblend_sigma: 5.0,
            deblend_fraction: 0.05,
            saturation_adu: None,
            gain_e_per_adu: None,
            // Issue #22's sharp stars: FWHM 1.2 px.
            min_star_sigma_px: 0.5,
            // A real star at exactly the sharpest width fails one test with probability
            // Q(4) = 3e-5 (three neighbour tests and eight diagonal pairs: ≲ 3e-4, when
            // centred); z = 3 lost 2 of 1,024 such stars at a 10σ peak.
            point_like_sigma: Some(4.0),
            split_pairs: true,
        }
    }
}

/// The sources of a frame and what the second stage rejected.
#[derive(Clone, Debug, Default)]
pub struct Detection {
    /// The sources, by component (row-major first pixel), then peak.
    pub sources: Vec<Source>,
    /// Sources rejected as too sharp for a star (hot pixels, cosmic-ray hits).
    pub rejected_point_like: usize,
    /// Their pixels (flat indices, sorted): the measurement leaves them out, as missing, so
    /// that a hot pixel beside a star does not pull its centroid.
    pub masked: Vec<u32>,
}

/// One detected source: its pixels (flat indices into the frame) and summary.
#[derive(Clone, Debug)]
pub struct Source {
    /// Flat indices (y·width + x) of its pixels above the threshold.
    pub pixels: Vec<u32>,
    /// Column of its highest pixel.
    pub peak_x: usize,
    /// Row of its highest pixel.
    pub peak_y: usize,
    /// Height of the peak above the background, ADU.
    pub peak_adu: f64,
    /// Index of the component it came from (sources of one component are blended).
    pub component: usize,
    /// `FLAG_*` bits.
    pub flags: u32,
}

/// A horizontal run of above-threshold pixels.
#[derive(Clone, Copy, Debug)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
    /// The run's highest significance over its pixels that are not missing, and its first
    /// column (matched-filter runs; raw runs keep −∞ at `x0`).
    peak_s: f32,
    peak_x: u32,
}

/// Finds the sources of `img` over the background `bg`.
pub fn detect<T: Pixel>(img: &Image<T>, bg: &BackgroundMap, p: &DetectParams) -> Detection {
    let filter = match p.filter {
        DetectionFilter::Matched => {
            let f = MatchedFilter::gaussian(p.filter_sigma_px.unwrap_or(DEFAULT_FILTER_SIGMA_PX));
            let norms = f.edge_norms(img.width(), img.height());
            Some((f, norms))
        }
        DetectionFilter::Raw => None,
    };
    let runs = match &filter {
        Some((f, norms)) => filtered_runs(img, bg, f, norms, p.threshold_sigma),
        None => threshold_runs(img, bg, p.threshold_sigma),
    };
    let components = connect(&runs);
    // The area rule is raw thresholding's: the filter already sums the star's pixels, and an
    // excursion of S one pixel wide is as significant as its value (near the threshold most
    // are: 16 of 1,024 SNR-7 stars had one pixel above 5σ).
    let min_area = match p.filter {
        DetectionFilter::Matched => 1,
        DetectionFilter::Raw => p.min_area_px,
    };
    let mut out: Vec<Source> = components
        .par_iter()
        .enumerate()
        .filter(|(_, c)| {
            c.iter().map(|&r| runs[r].x1 - runs[r].x0 + 1).sum::<u32>() as usize >= min_area
        })
        .flat_map_iter(|(ci, c)| split(img, bg, p, filter.is_some(), &runs, c, ci))
        .collect();
    let (mut masked, mut rejected_point_like) = (Vec::new(), 0);
    if let Some(z) = p.point_like_sigma {
        let (keep, reject): (Vec<Source>, Vec<Source>) = out
            .into_par_iter()
            .partition(|s| !point_like(img, bg, p, z, s));
        out = keep;
        rejected_point_like = reject.len();
        masked = reject.into_iter().flat_map(|s| s.pixels).collect();
        masked.sort_unstable();
        masked.dedup();
    }
    // Deterministic order: by component (row-major first pixel), then peak.
    out.sort_by_key(|s| (s.component, s.peak_y, s.peak_x));
    Detection {
        rejected_point_like,
        sources: out,
        masked,
    }
}

/// The second stage's allowance for PSFs that are neither Gaussian nor separable (coma,
/// astigmatism, the atlas's diffraction PSFs), as a fraction of the peak (an assumption). A hot
/// pixel of height A fails the four-neighbour test when (2q − 0.05)·A > z·σ(statistic),
/// σ(statistic)² = 4σₙ² + 4q²(σₙ² + A/g): A ≳ 11σₙ at σ_min = 0.5 px, z = 4 and the benchmark's
/// sky (σₙ = 2.2 ADU, g = 4 e⁻/ADU). A hot pixel fainter
/// than that is kept: no test on one frame tells it reliably from a star of σ_min (their
/// best-fitting shapes differ by 0.43·A in the L2 norm, 4σ at the threshold).
pub const POINT_LIKE_SHAPE_TOLERANCE: f64 = 0.05;

/// The gain the second stage assumes for the shot noise of a frame given without one, e⁻/ADU
/// (an assumption: most star cameras' are 0.5–10; a frame in electrons has 1). Without any
/// shot noise a bright star's pixels, hundreds of ADU, would fail the tests on their own
/// Poisson scatter.
pub const POINT_LIKE_ASSUMED_GAIN_E_PER_ADU: f64 = 1.0;

/// The second stage: whether the source at its peak pixel P (height above the background) is
/// sharper than any star of σ ≥ `min_star_sigma_px` can be, beyond `z` σ of the noise. Two
/// tests, each true in expectation for every star whose PSF is a pixel-integrated Gaussian
/// (separable) or any radially decreasing one:
///
/// 1. *Spread along each axis.* The two neighbours of P along x sum to at least q·P, with
///    q = 2s₁/s₀ for the sharpest star centred on its pixel (s₀, s₁ its 1-D shares of the
///    central and the next pixel: q = 0.461 at σ = 0.5 px; any other phase or a wider star
///    gives more); the same along y, and so the four together to 2q·P (the most powerful
///    test against a hot pixel, which has neither). A cosmic-ray track along a row or a
///    column lacks one axis.
/// 2. *Diagonals.* A diagonal neighbour D is never brighter than the two side neighbours it
///    touches: for a separable PSF S = sₓ(1)s_y(0) ≥ D = sₓ(1)s_y(1) because the peak's row
///    is the brighter, and for a radially decreasing one the side pixel is the nearer to any
///    point of P. A track along a diagonal breaks it.
///
/// Noise: each test's statistic has variance Σ of its pixels' variances (background σ and shot
/// noise, at [`POINT_LIKE_ASSUMED_GAIN_E_PER_ADU`] without a gain), and the test fails only below −z of its σ and
/// [`POINT_LIKE_SHAPE_TOLERANCE`] of the peak. On the frame's border or beside a missing pixel
/// only the tests whose pixels exist are made; a source with a saturated pixel is kept.
pub fn point_like<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    p: &DetectParams,
    z: f64,
    src: &Source,
) -> bool {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let (x, y) = (src.peak_x as i64, src.peak_y as i64);
    // A saturated core is flat: its shape says nothing of the PSF's.
    if src.flags & FLAG_SATURATED != 0 {
        return false;
    }
    let (level, noise) = bg.at(x as f64, y as f64);
    // The 3×3 around the peak; None off the frame or missing.
    let mut v = [[None::<f64>; 3]; 3];
    for (j, row) in v.iter_mut().enumerate() {
        for (i, c) in row.iter_mut().enumerate() {
            let (px, py) = (x + i as i64 - 1, y + j as i64 - 1);
            if px >= 0 && py >= 0 && px < w && py < h {
                let val = f64::from(img.get(px as usize, py as usize)) - level;
                *c = val.is_finite().then_some(val);
            }
        }
    }
    let Some(peak) = v[1][1] else { return false };
    let gain = p
        .gain_e_per_adu
        .unwrap_or(POINT_LIKE_ASSUMED_GAIN_E_PER_ADU);
    let var = |s: f64| pixel_variance(s, noise, Some(gain));
    let s = 1.0 / (p.min_star_sigma_px * std::f64::consts::SQRT_2);
    let s0 = libm::erf(0.5 * s);
    let s1 = 0.5 * (libm::erf(1.5 * s) - s0);
    let q = 2.0 * s1 / s0;
    let fails =
        |stat: f64, variance: f64| stat < -z * variance.sqrt() - POINT_LIKE_SHAPE_TOLERANCE * peak;
    let axis = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => fails(a + b - q * peak, var(a) + var(b) + q * q * var(peak)),
        _ => false,
    };
    let (l, r, u, d) = (v[1][0], v[1][2], v[0][1], v[2][1]);
    if let (Some(l), Some(r), Some(u), Some(d)) = (l, r, u, d) {
        let both = fails(
            l + r + u + d - 2.0 * q * peak,
            var(l) + var(r) + var(u) + var(d) + 4.0 * q * q * var(peak),
        );
        if both {
            return true;
        }
    }
    if axis(l, r) || axis(u, d) {
        return true;
    }
    for (dy, dx) in [(0, 0), (0, 2), (2, 0), (2, 2)] {
        let Some(dg) = v[dy][dx] else { continue };
        for side in [v[dy][1], v[1][dx]].into_iter().flatten() {
            if fails(side - dg, var(side) + var(dg)) {
                return true;
            }
        }
    }
    false
}

/// Runs of pixels whose matched-filter significance exceeds `k`, row by row.
fn filtered_runs<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    f: &MatchedFilter,
    norms: &EdgeNorms,
    k: f64,
) -> Vec<Run> {
    let h = img.height();
    // Bands of 64 rows: the 2R margin rows each band filters twice cost 2R/64 (9 % at R = 3).
    const BAND: usize = 64;
    let k = k as f32;
    let bands: Vec<Vec<Run>> = (0..h.div_ceil(BAND))
        .into_par_iter()
        .map(|b| {
            let mut runs = Vec::new();
            f.for_each_row(img, bg, norms, b * BAND, ((b + 1) * BAND).min(h), |y, s| {
                above_runs(y, s, img.row(y), k, &mut runs);
            });
            runs
        })
        .collect();
    bands.concat()
}

/// Appends the runs of the columns of row `y` where `s` exceeds `k`, each with its highest
/// significance over the pixels of `raw` that are not missing. A star field's rows are mostly
/// below `k`: each block of [`RUN_BLOCK`] columns is tested at once (an or of comparisons,
/// which vectorises) and a block with a column above is read as a mask of its columns, whose
/// runs of ones and zeros are found by counting trailing bits; a block all below closes an open
/// run at its first column.
fn above_runs<T: Pixel>(y: usize, s: &[f32], raw: &[T], k: f32, runs: &mut Vec<Run>) {
    let mut row = RowRuns::new(y, runs);
    for (b, block) in s.chunks(RUN_BLOCK).enumerate() {
        let x0 = b * RUN_BLOCK;
        if !block.iter().fold(false, |a, &v| a | (v > k)) {
            if row.open() {
                row.step(x0, false);
            }
            continue;
        }
        let mask = block
            .iter()
            .enumerate()
            .fold(0u32, |m, (i, &v)| m | (u32::from(v > k) << i));
        let n = block.len();
        let mut i = 0;
        while i < n {
            // The bits from column i on (i < n ≤ 32); above n they are zero.
            let rest = mask >> i;
            if row.open() {
                // The run goes on over the ones.
                let ones = ((!rest).trailing_zeros() as usize).min(n - i);
                for (j, &v) in block.iter().enumerate().skip(i).take(ones) {
                    if raw[x0 + j].value().is_finite() {
                        row.peak(x0 + j, v);
                    }
                }
                i += ones;
                if i < n {
                    row.step(x0 + i, false);
                }
            } else {
                if rest == 0 {
                    break;
                }
                i += rest.trailing_zeros() as usize;
                row.step(x0 + i, true);
            }
        }
    }
    row.finish(s.len());
}

/// Columns [`above_runs`] tests at once.
const RUN_BLOCK: usize = 32;

/// The runs of one row, built column by column.
struct RowRuns<'a> {
    y: u32,
    start: Option<usize>,
    /// The open run's highest significance and its column.
    peak: (f32, u32),
    runs: &'a mut Vec<Run>,
}

impl<'a> RowRuns<'a> {
    fn new(y: usize, runs: &'a mut Vec<Run>) -> Self {
        Self {
            y: y as u32,
            start: None,
            peak: (f32::NEG_INFINITY, 0),
            runs,
        }
    }

    /// The open run's column `x` has significance `s` (the first of equal highs is kept).
    fn peak(&mut self, x: usize, s: f32) {
        if s > self.peak.0 {
            self.peak = (s, x as u32);
        }
    }

    /// Whether a run is open (its last column was above).
    fn open(&self) -> bool {
        self.start.is_some()
    }

    /// Column `x` is `above` or not.
    fn step(&mut self, x: usize, above: bool) {
        match (above, self.start) {
            (true, None) => {
                self.start = Some(x);
                self.peak = (f32::NEG_INFINITY, x as u32);
            }
            (false, Some(s)) => {
                self.runs.push(Run {
                    y: self.y,
                    x0: s as u32,
                    x1: x as u32 - 1,
                    peak_s: self.peak.0,
                    peak_x: self.peak.1,
                });
                self.start = None;
            }
            _ => {}
        }
    }

    /// Closes an open run at the row's end (`w` columns).
    fn finish(self, w: usize) {
        if let Some(s) = self.start {
            self.runs.push(Run {
                y: self.y,
                x0: s as u32,
                x1: w as u32 - 1,
                peak_s: self.peak.0,
                peak_x: self.peak.1,
            });
        }
    }
}

/// Runs of pixels above threshold, row by row.
fn threshold_runs<T: Pixel>(img: &Image<T>, bg: &BackgroundMap, k: f64) -> Vec<Run> {
    let (w, h) = (img.width(), img.height());
    const BAND: usize = 32;
    let bands: Vec<Vec<Run>> = (0..h.div_ceil(BAND))
        .into_par_iter()
        .map(|b| {
            let mut cols = Vec::new();
            let mut runs = Vec::new();
            for y in b * BAND..((b + 1) * BAND).min(h) {
                bg.threshold_columns(y, k, &mut cols);
                let row = img.row(y);
                let mut out = RowRuns::new(y, &mut runs);
                let mut x = 0;
                while x < w {
                    // Skip 32-px blocks whose brightest pixel is below the block's lowest
                    // threshold (most of a star field): one vectorised max per block.
                    if !out.open() && x + 32 <= w {
                        let max = row[x..x + 32]
                            .iter()
                            .fold(f32::NEG_INFINITY, |a, v| a.max(v.value()));
                        if max.partial_cmp(&bg.threshold_floor(&cols, x, x + 32))
                            != Some(std::cmp::Ordering::Greater)
                        {
                            x += 32;
                            continue;
                        }
                    }
                    // Missing pixels (NaN, ±∞) are never above threshold: a +∞ one would
                    // make its component's moments ∞/∞.
                    let v = row[x].value();
                    out.step(x, v.is_finite() && v > bg.threshold_at(&cols, x));
                    x += 1;
                }
                out.finish(w);
            }
            runs
        })
        .collect();
    bands.concat()
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        parent[i as usize] = parent[parent[i as usize] as usize];
        i = parent[i as usize];
    }
    i
}

/// Groups runs (sorted by row, then column) into 8-connected components, each a list of run
/// indices; components are ordered by their first run.
fn connect(runs: &[Run]) -> Vec<Vec<usize>> {
    let mut parent: Vec<u32> = (0..runs.len() as u32).collect();
    let (mut prev_start, mut cur_start) = (0usize, 0usize);
    for i in 0..runs.len() {
        if i > 0 && runs[i].y != runs[i - 1].y {
            prev_start = if runs[i].y == runs[i - 1].y + 1 {
                cur_start
            } else {
                i
            };
            cur_start = i;
        }
        let r = runs[i];
        for (j, &q) in runs.iter().enumerate().take(cur_start).skip(prev_start) {
            if q.x1 + 1 >= r.x0 && q.x0 <= r.x1 + 1 {
                let (a, b) = (find(&mut parent, i as u32), find(&mut parent, j as u32));
                if a != b {
                    parent[a.max(b) as usize] = a.min(b);
                }
            }
        }
    }
    let mut index = vec![usize::MAX; runs.len()];
    let mut comps: Vec<Vec<usize>> = Vec::new();
    for i in 0..runs.len() {
        let root = find(&mut parent, i as u32) as usize;
        if index[root] == usize::MAX {
            index[root] = comps.len();
            comps.push(Vec::new());
        }
        comps[index[root]].push(i);
    }
    comps
}

/// Splits one component into sources (one per significant peak); `matched`: the runs are the
/// matched filter's (their significance peaks place a lone source, and [`raw_core`] describes
/// each).
fn split<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    p: &DetectParams,
    matched: bool,
    runs: &[Run],
    comp: &[usize],
    ci: usize,
) -> Vec<Source> {
    let (w, h) = (img.width(), img.height());
    let (mut bx0, mut bx1, mut by0, mut by1) = (usize::MAX, 0, usize::MAX, 0);
    for &r in comp {
        let r = runs[r];
        bx0 = bx0.min(r.x0 as usize);
        bx1 = bx1.max(r.x1 as usize);
        by0 = by0.min(r.y as usize);
        by1 = by1.max(r.y as usize);
    }
    let (bw, bh) = (bx1 - bx0 + 1, by1 - by0 + 1);
    // Local grid: the height above the background, NaN outside the component, framed by a row
    // and a column of NaN each side so that every pixel has its eight neighbours without a
    // bounds test (the frame's NaN are skipped like the component's own). Peaks are split
    // on the raw image, not the filtered one: the filter widens a star to √(σ² + σ_f²) and
    // would merge pairs the raw image resolves.
    let pw = bw + 2;
    let mut flags = 0;
    // One background level for the component (the maps vary over tens of px).
    let level = bg.at(0.5 * (bx0 + bx1) as f64, 0.5 * (by0 + by1) as f64).0;
    let mut sources = GRID.with_borrow_mut(|vp| {
        vp.clear();
        vp.resize(pw * (bh + 2), f64::NAN);
        for &r in comp {
            let r = runs[r];
            let y = r.y as usize;
            let (x0, x1) = (r.x0 as usize, r.x1 as usize);
            let line = &mut vp[(y - by0 + 1) * pw + 1 + x0 - bx0..][..=x1 - x0];
            for (x, cell) in (x0..=x1).zip(line) {
                let raw = f64::from(img.get(x, y));
                if p.saturation_adu.is_some_and(|s| raw >= s) {
                    flags |= FLAG_SATURATED;
                }
                // A missing pixel (NaN, ±∞; only the filter's footprint can hold one) stays NaN.
                if raw.is_finite() {
                    *cell = raw - level;
                }
            }
        }
        match peaks_of(vp, pw, bw, bh) {
            Peaks::None => Vec::new(),
            Peaks::One(ip) => {
                // One basin (most components): its pixels are the component's, in row-major
                // order as the runs are.
                let mut pixels = Vec::new();
                for &r in comp {
                    let r = runs[r];
                    let y = r.y as usize;
                    let line = &vp[(y - by0 + 1) * pw + 1 + r.x0 as usize - bx0..];
                    pixels.extend(
                        (r.x0..=r.x1)
                            .zip(line)
                            .filter(|(_, v)| !v.is_nan())
                            .map(|(x, _)| y as u32 * w as u32 + x),
                    );
                }
                vec![Source {
                    pixels,
                    peak_x: bx0 + ip % pw - 1,
                    peak_y: by0 + ip / pw - 1,
                    peak_adu: vp[ip],
                    component: ci,
                    flags,
                }]
            }
            Peaks::Many => basins(vp, bg, p, (bx0, by0, bw, bh), w, ci, flags),
        }
    });
    if matched {
        if sources.len() == 1 {
            // A lone faint star's highest raw pixel may be noise beside it (its own peak is a few
            // σ); the significance's peak is the filter's estimate of where it is: the highest
            // of the runs' (the first of equal highs in row-major order), over the pixels
            // that are not missing.
            let mut best = (f32::NEG_INFINITY, 0, 0);
            for &r in comp {
                let r = runs[r];
                if r.peak_s > best.0 {
                    best = (r.peak_s, r.peak_x as usize, r.y as usize);
                }
            }
            if best.0 > f32::NEG_INFINITY {
                (sources[0].peak_x, sources[0].peak_y) = (best.1, best.2);
            }
        }
        sources
            .iter_mut()
            .for_each(|s| raw_core(img, bg, p.threshold_sigma, s));
        // A basin with no pixel above the background in the raw image (a split-off flank of
        // noise; the fuzzer found one) has nothing to measure.
        sources.retain(|s| s.peak_adu > 0.0);
    }
    // A source's pixels lie within 2 px of the component's box (`raw_core` moves its peak by
    // one pixel and may keep the 3×3 around it): a box at least 3 px inside the frame (its
    // pixels at least 1 px inside) has none on the border, and its pixels need no test.
    let inside = bx0 >= 3 && by0 >= 3 && bx1 + 4 <= w && by1 + 4 <= h;
    for s in sources.iter_mut().filter(|_| !inside) {
        let border = s.pixels.iter().any(|&i| {
            let (x, y) = (i as usize % w, i as usize / w);
            x == 0 || y == 0 || x == w - 1 || y == h - 1
        });
        if border {
            s.flags |= FLAG_EDGE;
        }
    }
    if sources.len() > 1 {
        sources.iter_mut().for_each(|s| s.flags |= FLAG_BLENDED);
    }
    sources
}

/// How many peaks (pixels above their eight neighbours, ties broken by index) the framed grid
/// `vp` of a `bw` × `bh` box holds (its rows `pw` = bw + 2 long).
enum Peaks {
    None,
    /// One, at this index of `vp`.
    One(usize),
    Many,
}

/// The steepest ascent's order, shared by [`peaks_of`] and [`basins`]: (value, index) `a`
/// above `b`, ties broken by the higher index (the framed grid's indices keep the grid's
/// order); NaN compares false both ways.
#[inline]
fn climbs(a: (f64, usize), b: (f64, usize)) -> bool {
    a.0 > b.0 || (a.0 == b.0 && a.1 > b.1)
}

fn peaks_of(vp: &[f64], pw: usize, bw: usize, bh: usize) -> Peaks {
    let offsets = NEIGHBOURS.map(|(dx, dy)| dy as isize * pw as isize + dx as isize);
    let mut found = None;
    for y in 1..=bh {
        for ip in y * pw + 1..y * pw + 1 + bw {
            let vi = vp[ip];
            if vi.is_nan() {
                continue;
            }
            let higher = offsets.iter().any(|&o| {
                let j = ip.wrapping_add_signed(o);
                climbs((vp[j], j), (vi, ip))
            });
            if !higher {
                if found.is_some() {
                    return Peaks::Many;
                }
                found = Some(ip);
            }
        }
    }
    found.map_or(Peaks::None, Peaks::One)
}

thread_local! {
    /// The framed grid of [`split`], kept between components of one thread.
    static GRID: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Splits a component of several peaks by steepest ascent: every pixel climbs to its highest
/// neighbour, the peaks name basins, and insignificant basins merge ([`merge_basins`]). `vp`
/// is the framed grid of [`split`] over the box (`bx0`, `by0`, `bw`, `bh`).
fn basins(
    vp: &[f64],
    bg: &BackgroundMap,
    p: &DetectParams,
    (bx0, by0, bw, bh): (usize, usize, usize, usize),
    w: usize,
    ci: usize,
    flags: u32,
) -> Vec<Source> {
    let n = bw * bh;
    let pw = bw + 2;
    let v: Vec<f64> = (0..bh)
        .flat_map(|y| vp[(y + 1) * pw + 1..][..bw].iter().copied())
        .collect();
    // Each pixel's parent is its highest neighbour, ties broken by index (the framed grid's
    // indices keep the grid's order, so the ties break alike).
    let offsets = NEIGHBOURS.map(|(dx, dy)| dy as isize * pw as isize + dx as isize);
    let mut up = vec![usize::MAX; n];
    let mut peaks = Vec::new();
    for i in 0..n {
        if v[i].is_nan() {
            continue;
        }
        let (x, y) = (i % bw, i / bw);
        let ip = (y + 1) * pw + x + 1;
        let (mut best, mut best_v) = (ip, vp[ip]);
        for o in offsets {
            let j = ip.wrapping_add_signed(o);
            let vj = vp[j];
            if climbs((vj, j), (best_v, best)) {
                (best, best_v) = (j, vj);
            }
        }
        let best = (best / pw - 1) * bw + best % pw - 1;
        up[i] = best;
        if best == i {
            peaks.push(i);
        }
    }
    let mut basin = vec![usize::MAX; n];
    for (b, &pk) in peaks.iter().enumerate() {
        basin[pk] = b;
    }
    for i in 0..n {
        if v[i].is_nan() || basin[i] != usize::MAX {
            continue;
        }
        let mut j = i;
        while basin[j] == usize::MAX {
            j = up[j];
        }
        let b = basin[j];
        let mut k = i;
        while basin[k] == usize::MAX {
            basin[k] = b;
            k = up[k];
        }
    }
    // The noise of a peak of height `height` at local pixel `pk`.
    let noise_of = |pk: usize, height: f64| -> f64 {
        let (px, py) = ((bx0 + pk % bw) as f64, (by0 + pk / bw) as f64);
        pixel_variance(height, bg.at(px, py).1, p.gain_e_per_adu).sqrt()
    };
    let owner = merge_basins(&v, bw, bh, &basin, &peaks, p, &noise_of);
    // One source per surviving basin.
    let mut sources: Vec<Source> = Vec::new();
    let mut slot = vec![usize::MAX; peaks.len()];
    for (b, &pk) in peaks.iter().enumerate() {
        if owner[b] == b {
            slot[b] = sources.len();
            sources.push(Source {
                pixels: Vec::new(),
                peak_x: bx0 + pk % bw,
                peak_y: by0 + pk / bw,
                peak_adu: v[pk],
                component: ci,
                flags,
            });
        }
    }
    for i in 0..n {
        if !v[i].is_nan() {
            let s = slot[owner[basin[i]]];
            let (x, y) = (bx0 + i % bw, by0 + i / bw);
            sources[s].pixels.push((y * w + x) as u32);
        }
    }
    sources
}

/// A matched-filter source's raw description: its peak becomes the highest raw pixel of the
/// 3×3 around the significance's peak, and its pixels those of its footprint whose height is
/// above `k`·σ (the thresholded set the CoG weighs, as in raw detection); a star found only by
/// the filter (no such pixel) keeps the pixels of that 3×3 above the background.
fn raw_core<T: Pixel>(img: &Image<T>, bg: &BackgroundMap, k: f64, s: &mut Source) {
    let (w, h) = (img.width(), img.height());
    let (cx, cy) = (s.peak_x, s.peak_y);
    // The maps vary over tens of px: their value at the peak serves the source (as in `cog`).
    let (level, noise) = bg.at(cx as f64, cy as f64);
    let height = |x: usize, y: usize| f64::from(img.get(x, y)) - level;
    // Ties (a saturated plateau) keep the significance's peak.
    let mut best = (height(cx, cy), cx, cy);
    if !best.0.is_finite() {
        best.0 = f64::NEG_INFINITY;
    }
    for y in cy.saturating_sub(1)..=(cy + 1).min(h - 1) {
        for x in cx.saturating_sub(1)..=(cx + 1).min(w - 1) {
            let v = height(x, y);
            if v.is_finite() && v > best.0 {
                best = (v, x, y);
            }
        }
    }
    if best.0.is_finite() {
        (s.peak_adu, s.peak_x, s.peak_y) = best;
    } else {
        s.peak_adu = 0.0;
    }
    let above = |i: u32| {
        let v = f64::from(img.at_index(i as usize)) - level;
        v.is_finite() && v > k * noise
    };
    s.pixels.retain(|&i| above(i));
    if s.pixels.is_empty() {
        let (px, py) = (s.peak_x, s.peak_y);
        let mut v = Vec::new();
        for y in py.saturating_sub(1)..=(py + 1).min(h - 1) {
            for x in px.saturating_sub(1)..=(px + 1).min(w - 1) {
                let hv = height(x, y);
                if (x, y) == (px, py) || (hv.is_finite() && hv > 0.0) {
                    v.push((y * w + x) as u32);
                }
            }
        }
        s.pixels = v;
    }
}

const NEIGHBOURS: [(i64, i64); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// For each basin, the basin it ends up in after insignificant peaks are merged into brighter
/// neighbours (lowest peak first); `noise_of(peak pixel, height)` is a peak's noise σ.
fn merge_basins(
    v: &[f64],
    bw: usize,
    bh: usize,
    basin: &[usize],
    peaks: &[usize],
    p: &DetectParams,
    noise_of: &dyn Fn(usize, f64) -> f64,
) -> Vec<usize> {
    let k = peaks.len();
    let mut owner: Vec<usize> = (0..k).collect();
    if k == 1 {
        return owner;
    }
    // saddle[a][b]: highest min(v_i, v_j) over neighbouring pixels i ∈ a, j ∈ b, and over
    // pixels one missing pixel apart in a line (a star cut by a NaN row or column, or by a
    // pixel outside the footprint, keeps its saddle across the gap).
    let mut saddle = vec![f64::NEG_INFINITY; k * k];
    let at = |x: i64, y: i64| -> Option<usize> {
        (x >= 0 && y >= 0 && x < bw as i64 && y < bh as i64).then(|| y as usize * bw + x as usize)
    };
    for i in 0..bw * bh {
        if v[i].is_nan() {
            continue;
        }
        let (x, y) = ((i % bw) as i64, (i / bw) as i64);
        for (dx, dy) in [(1i64, 0i64), (-1, 1), (0, 1), (1, 1)] {
            let Some(mut j) = at(x + dx, y + dy) else {
                continue;
            };
            if v[j].is_nan() {
                match at(x + 2 * dx, y + 2 * dy) {
                    Some(j2) if !v[j2].is_nan() => j = j2,
                    _ => continue,
                }
            }
            let (a, b) = (basin[i], basin[j]);
            if a == b {
                continue;
            }
            let s = v[i].min(v[j]);
            saddle[a * k + b] = saddle[a * k + b].max(s);
            saddle[b * k + a] = saddle[b * k + a].max(s);
        }
    }
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| {
        v[peaks[a]]
            .total_cmp(&v[peaks[b]])
            .then(peaks[a].cmp(&peaks[b]))
    });
    let rank: Vec<usize> = {
        let mut r = vec![0; k];
        for (i, &b) in order.iter().enumerate() {
            r[b] = i;
        }
        r
    };
    for &b in &order {
        // The brighter basin with the highest saddle to b.
        let target = (0..k)
            .filter(|&c| owner[c] == c && c != b && rank[c] > rank[b])
            .filter(|&c| saddle[b * k + c] > f64::NEG_INFINITY)
            .max_by(|&c, &d| saddle[b * k + c].total_cmp(&saddle[b * k + d]));
        let pk = peaks[b];
        let height = v[pk];
        let noise = noise_of(pk, height);
        let contrast = (p.deblend_sigma * noise).max(p.deblend_fraction * height);
        let Some(c) = target else {
            // No saddle to a brighter basin (cut off by missing pixels): an insignificant peak
            // (its height above the background, not a saddle, below the contrast) joins the
            // brightest basin.
            let top = *order.last().expect("k > 1");
            if top != b && height < contrast {
                owner[b] = top;
            }
            continue;
        };
        if height - saddle[b * k + c] < contrast {
            owner[b] = c;
            for x in 0..k {
                let s = saddle[b * k + x];
                saddle[c * k + x] = saddle[c * k + x].max(s);
                saddle[x * k + c] = saddle[x * k + c].max(s);
            }
        }
    }
    // Resolve chains (a → b → c).
    for b in 0..k {
        let mut c = b;
        while owner[c] != c {
            c = owner[c];
        }
        owner[b] = c;
    }
    owner
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Raw thresholding without the second stage: these frames are single pixels and steps.
    fn raw() -> DetectParams {
        DetectParams {
            filter: DetectionFilter::Raw,
            point_like_sigma: None,
            ..Default::default()
        }
    }

    fn found(img: &Image<f32>, bg: &BackgroundMap, p: &DetectParams) -> Vec<Source> {
        detect(img, bg, p).sources
    }

    fn frame(w: usize, h: usize, spots: &[(usize, usize, f32)]) -> Vec<f32> {
        let mut d = vec![0.0f32; w * h];
        for &(x, y, v) in spots {
            d[y * w + x] = v;
        }
        d
    }

    #[test]
    fn components_are_eight_connected_and_filtered_by_area() {
        // A diagonal pair (8-connected), a lone pixel, and an L of three.
        let d = frame(
            10,
            10,
            &[
                (1, 1, 9.0),
                (2, 2, 9.0),
                (6, 1, 9.0),
                (5, 6, 9.0),
                (5, 7, 9.0),
                (6, 7, 9.0),
            ],
        );
        let img = Image::new(10, 10, &d).unwrap();
        let bg = BackgroundMap::uniform(10, 10, 0.0, 1.0);
        let p = raw();
        let s = found(&img, &bg, &p);
        assert_eq!(s.len(), 2, "{s:?}");
        assert_eq!(s[0].pixels.len(), 2);
        assert_eq!(s[1].pixels.len(), 3);
        let one = DetectParams {
            min_area_px: 1,
            ..p
        };
        assert_eq!(found(&img, &bg, &one).len(), 3);
    }

    #[test]
    fn edge_and_saturation_flags() {
        let d = frame(
            8,
            8,
            &[(0, 3, 9.0), (0, 4, 9.0), (4, 4, 100.0), (4, 5, 50.0)],
        );
        let img = Image::new(8, 8, &d).unwrap();
        let bg = BackgroundMap::uniform(8, 8, 0.0, 1.0);
        let p = DetectParams {
            saturation_adu: Some(100.0),
            ..raw()
        };
        let s = found(&img, &bg, &p);
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].flags, FLAG_EDGE);
        assert_eq!(s[1].flags, FLAG_SATURATED);
    }

    #[test]
    fn a_saddle_splits_two_peaks_but_a_ripple_does_not() {
        // Row profile 50 30 10 30 50: two peaks 40 above the saddle → two sources.
        let row = [50.0, 30.0, 10.0, 30.0, 50.0];
        let spots: Vec<(usize, usize, f32)> = row
            .iter()
            .enumerate()
            .map(|(i, &v)| (i + 2, 3, v))
            .collect();
        let d = frame(10, 7, &spots);
        let img = Image::new(10, 7, &d).unwrap();
        let bg = BackgroundMap::uniform(10, 7, 0.0, 1.0);
        let s = found(&img, &bg, &raw());
        assert_eq!(s.len(), 2);
        assert!(s.iter().all(|s| s.flags & FLAG_BLENDED != 0));
        // 50 48 49 47 45: the 49 peak stands 1 (< 5σ) above its saddle → one source.
        let row = [50.0, 48.0, 49.0, 47.0, 45.0];
        let spots: Vec<(usize, usize, f32)> = row
            .iter()
            .enumerate()
            .map(|(i, &v)| (i + 2, 3, v))
            .collect();
        let d = frame(10, 7, &spots);
        let img = Image::new(10, 7, &d).unwrap();
        let s = found(&img, &bg, &raw());
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].flags, 0);
        assert_eq!(s[0].pixels.len(), 5);
    }

    /// The matched-filter runs are the map's (their extents against a column-by-column walk of
    /// the whole significance map) and each carries the highest significance of its columns
    /// whose pixel is not missing, at the first such column of equal highs: on a noisy frame
    /// with stars, a missing pixel at a star's significance peak and a flat block wider than
    /// the filter (its inner columns' significances are equal, across a scan block's edge).
    #[test]
    fn the_runs_carry_their_significance_peaks() {
        use crate::centroid::filter::significance_map;
        use crate::model::rng::{draw, normals, Counter, Purpose};
        let (w, h) = (120, 90);
        let mut d: Vec<f32> = (0..w * h)
            .map(|i| {
                let r = draw(3, Counter::new(Purpose::Scene, i as u32).with_draw(2));
                100.0 + 2.0 * normals(r[0], r[1]).0 as f32
            })
            .collect();
        for &(cx, cy, a) in &[(30.0, 20.0, 60.0f32), (80.4, 50.7, 25.0)] {
            for y in 0..h {
                for x in 0..w {
                    let r2 = (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2);
                    d[y * w + x] += a * (-r2 / 2.0).exp();
                }
            }
        }
        for y in 60..75 {
            d[y * w + 40..y * w + 70].fill(300.0);
        }
        let img = Image::new(w, h, &d).unwrap();
        let bg = BackgroundMap::uniform(w, h, 100.0, 2.0);
        let f = MatchedFilter::gaussian(1.0);
        let norms = f.edge_norms(w, h);
        let k = 5.0;
        let s = significance_map(&img, &bg, &f);
        // The first star's significance peak is made missing: the run must skip it.
        let top = (0..w * h)
            .filter(|&i| (i % w).abs_diff(30) < 4 && (i / w).abs_diff(20) < 4)
            .max_by(|&a, &b| s[a].total_cmp(&s[b]))
            .unwrap();
        let mut d2 = d.clone();
        d2[top] = f32::NAN;
        let img2 = Image::new(w, h, &d2).unwrap();
        let s2 = significance_map(&img2, &bg, &f);
        for (img, s) in [(&img, &s), (&img2, &s2)] {
            let runs = filtered_runs(img, &bg, &f, &norms, k);
            assert!(runs.len() >= 10, "{}", runs.len());
            let peaks = |runs: &[Run]| -> Vec<(f32, u32)> {
                runs.iter().map(|r| (r.peak_s, r.peak_x)).collect()
            };
            // Each run's highest significance over its columns not missing, the first of
            // equal highs (or, with `last`, the last).
            let highs = |last: bool| -> Vec<(f32, u32)> {
                runs.iter()
                    .map(|r| {
                        let mut best = (f32::NEG_INFINITY, r.x0);
                        for x in r.x0..=r.x1 {
                            let v = s[r.y as usize * w + x as usize];
                            let finite = img.get(x as usize, r.y as usize).is_finite();
                            if finite && (v > best.0 || (last && v == best.0)) {
                                best = (v, x);
                            }
                        }
                        best
                    })
                    .collect()
            };
            let want = highs(false);
            assert_eq!(peaks(&runs), want);
            // The runs themselves against a column-by-column walk of the map (the bit-mask
            // scan must find the same extents, across its blocks' boundaries too).
            let mut walked = Vec::new();
            for y in 0..h {
                let mut start = None;
                for x in 0..=w {
                    let above = x < w && s[y * w + x] > k as f32;
                    match (above, start) {
                        (true, None) => start = Some(x),
                        (false, Some(x0)) => {
                            walked.push((y as u32, x0 as u32, x as u32 - 1));
                            start = None;
                        }
                        _ => {}
                    }
                }
            }
            let extents: Vec<(u32, u32, u32)> = runs.iter().map(|r| (r.y, r.x0, r.x1)).collect();
            assert_eq!(extents, walked);
            // Self-test: the comparator tells the first of equal highs from the last (the
            // block's ties make them differ).
            let last = highs(true);
            assert_ne!(last, want);
        }
        // The missing pixel lies in a run, and the block's row holds equal highs.
        let runs = filtered_runs(&img2, &bg, &f, &norms, k);
        assert!(runs
            .iter()
            .any(|r| r.y as usize == top / w && (r.x0..=r.x1).contains(&((top % w) as u32))));
        let r = runs.iter().find(|r| r.y == 67).unwrap();
        let ties = (r.x0..=r.x1)
            .filter(|&x| s2[67 * w + x as usize] == r.peak_s)
            .count();
        assert!(ties >= 10, "{ties}");
    }

    #[test]
    fn runs_join_across_rows_only_when_adjacent() {
        // Two blobs in the same columns, separated by an empty row, stay apart.
        let d = frame(6, 6, &[(2, 0, 9.0), (3, 0, 9.0), (2, 2, 9.0), (3, 2, 9.0)]);
        let img = Image::new(6, 6, &d).unwrap();
        let bg = BackgroundMap::uniform(6, 6, 0.0, 1.0);
        assert_eq!(found(&img, &bg, &raw()).len(), 2);
    }
}
