//! Background and noise maps: the frame is cut into square tiles; in each tile a κ-σ-clipped
//! median gives the level and 1.4826·MAD the noise σ (the MAD of a Gaussian is 0.6745σ); the
//! maps are interpolated bilinearly between tile centres (as SExtractor does, Bertin & Arnouts
//! 1996, A&AS 117, 393, without its mode estimator: a median is unbiased for the symmetric
//! read-noise-dominated skies of star sensors).
//!
//! The clipped statistics come from a histogram, not a sort: a 63-pixel subsample gives a rough
//! median m₀ and σ₀, then every pixel of the tile falls into one of [`HISTOGRAM_BINS`] bins
//! spanning m₀ ± 8σ₀ (bins of whole ADU for integer data, so the median interpolated inside its
//! bin is not rounded to an integer). Clipping, the median and the MAD then cost O(bins) each.
//! One pass over the pixels, no allocation per pixel.

use rayon::prelude::*;

use crate::centroid::image::{Image, Pixel};
use crate::error::{Error, Result};

/// Bins of a tile's histogram.
pub const HISTOGRAM_BINS: usize = 256;
/// σ per MAD for Gaussian noise: 1/Φ⁻¹(3/4).
pub const SIGMA_PER_MAD: f64 = 1.482_602_218_505_602;

/// Variance of a pixel of height `s` above a background of noise σ `noise`, ADU².
#[inline]
pub fn pixel_variance(s: f64, noise: f64, gain: Option<f64>) -> f64 {
    noise * noise + gain.map_or(0.0, |g| s.max(0.0) / g)
}

/// How the background is estimated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BackgroundParams {
    /// Tile side, px. Large against a star's footprint, small against the background's scale.
    pub tile_px: usize,
    /// Clipping half-width κ in σ.
    pub clip_sigma: f64,
    /// Clipping passes at most.
    pub max_iterations: u32,
}

impl Default for BackgroundParams {
    fn default() -> Self {
        Self {
            tile_px: 64,
            clip_sigma: 3.0,
            max_iterations: 10,
        }
    }
}

/// Background level and noise σ over the frame, ADU (or the frame's own unit).
#[derive(Clone, Debug)]
pub struct BackgroundMap {
    width: usize,
    height: usize,
    tiles_x: usize,
    tiles_y: usize,
    /// Tile-centre coordinate of each tile column / row, px.
    centre_x: Vec<f64>,
    centre_y: Vec<f64>,
    level: Vec<f32>,
    noise: Vec<f32>,
    /// Per column: the tile column at or left of it and the weight of the next one.
    column_tile: Vec<(u32, f32)>,
    /// The weights of `column_tile` alone (contiguous, for the vectorised rows).
    column_weight: Vec<f32>,
    /// The runs of columns of one tile column in `column_tile`: (first column, end, tile).
    column_runs: Vec<(usize, usize, usize)>,
}

/// Clipped median and σ of one tile.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TileStats {
    /// Median, ADU.
    pub level: f64,
    /// 1.4826·MAD, ADU.
    pub noise: f64,
}

impl BackgroundMap {
    /// A known, uniform background (for frames whose sky is known, e.g. noiseless renders).
    pub fn uniform(width: usize, height: usize, level: f64, noise: f64) -> Self {
        Self::with_columns(Self {
            width,
            height,
            tiles_x: 1,
            tiles_y: 1,
            centre_x: vec![0.0],
            centre_y: vec![0.0],
            level: vec![level as f32],
            noise: vec![noise as f32],
            column_tile: Vec::new(),
            column_weight: Vec::new(),
            column_runs: Vec::new(),
        })
    }

    fn with_columns(mut self) -> Self {
        self.column_tile = (0..self.width)
            .map(|x| {
                let (i, f) = locate(&self.centre_x, x as f64);
                (i as u32, f as f32)
            })
            .collect();
        self.column_weight = self.column_tile.iter().map(|c| c.1).collect();
        // The tile index rises with x: its runs, found once (a row's bisection for each run
        // was half of `row_into`'s time).
        self.column_runs.clear();
        let mut x = 0;
        while x < self.width {
            let i0 = self.column_tile[x].0;
            let end = x + self.column_tile[x..].partition_point(|c| c.0 == i0);
            self.column_runs.push((x, end, i0 as usize));
            x = end;
        }
        self
    }

    /// Estimates the maps of `img`. A frame without any finite pixel is an error.
    pub fn estimate<T: Pixel>(img: &Image<T>, p: &BackgroundParams) -> Result<Self> {
        let (w, h) = (img.width(), img.height());
        let tile = p.tile_px.max(8);
        let (tx, ty) = (w.div_ceil(tile), h.div_ceil(tile));
        // A row of tiles at a time, its image rows read in order (a tile at a time, each
        // subsample pixel was a cache miss: a third of the estimate).
        let bands: Vec<Vec<Option<TileStats>>> = (0..ty)
            .into_par_iter()
            .map_init(BandScratch::default, |s, j| {
                let (y0, y1) = (j * tile, ((j + 1) * tile).min(h));
                band_stats(img, tile, (y0, y1), p, s)
            })
            .collect();
        let stats: Vec<Option<TileStats>> = bands.concat();
        let valid: Vec<TileStats> = stats.iter().flatten().copied().collect();
        if valid.is_empty() {
            return Err(Error::Invalid {
                key: "frame".into(),
                message: format!("no finite pixel in the {w} x {h} frame"),
            });
        }
        // Tiles without finite pixels take the median of the valid tiles.
        let fill = |f: fn(&TileStats) -> f64| {
            let mut v: Vec<f64> = valid.iter().map(f).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let (fill_level, fill_noise) = (fill(|s| s.level), fill(|s| s.noise));
        let centre = |k: usize, n: usize| {
            let a = k * tile;
            (a + (a + tile).min(n) - 1) as f64 / 2.0
        };
        Ok(Self::with_columns(Self {
            width: w,
            height: h,
            tiles_x: tx,
            tiles_y: ty,
            centre_x: (0..tx).map(|k| centre(k, w)).collect(),
            centre_y: (0..ty).map(|k| centre(k, h)).collect(),
            level: stats
                .iter()
                .map(|s| s.map_or(fill_level, |s| s.level) as f32)
                .collect(),
            noise: stats
                .iter()
                .map(|s| s.map_or(fill_noise, |s| s.noise) as f32)
                .collect(),
            column_tile: Vec::new(),
            column_weight: Vec::new(),
            column_runs: Vec::new(),
        }))
    }

    /// Frame width, px.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Frame height, px.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Interpolated (level, noise σ) at pixel coordinates (x, y).
    pub fn at(&self, x: f64, y: f64) -> (f64, f64) {
        let (i0, fx) = locate(&self.centre_x, x);
        let (j0, fy) = locate(&self.centre_y, y);
        let (i1, j1) = (
            (i0 + 1).min(self.tiles_x - 1),
            (j0 + 1).min(self.tiles_y - 1),
        );
        let bilerp = |m: &[f32]| {
            let g = |i: usize, j: usize| f64::from(m[j * self.tiles_x + i]);
            (1.0 - fy) * ((1.0 - fx) * g(i0, j0) + fx * g(i1, j0))
                + fy * ((1.0 - fx) * g(i0, j1) + fx * g(i1, j1))
        };
        (bilerp(&self.level), bilerp(&self.noise))
    }

    /// Fills `level` and `noise` (each `width` long) with row `y` of the maps: per run of
    /// columns between two tile centres (`column_runs`), a linear ramp (no allocation,
    /// vectorisable; inlined, so compiled for the caller's features).
    #[inline]
    pub fn row_into(&self, y: usize, level: &mut [f32], noise: &mut [f32]) {
        let (j0, fy) = locate(&self.centre_y, y as f64);
        let j1 = (j0 + 1).min(self.tiles_y - 1);
        let fy = fy as f32;
        let tx = self.tiles_x;
        let at = |m: &[f32], i: usize| {
            let i = i.min(tx - 1);
            (1.0 - fy) * m[j0 * tx + i] + fy * m[j1 * tx + i]
        };
        for &(x, end, i0) in &self.column_runs {
            let (l0, l1) = (at(&self.level, i0), at(&self.level, i0 + 1));
            let (n0, n1) = (at(&self.noise, i0), at(&self.noise, i0 + 1));
            for ((l, n), &fx) in level[x..end]
                .iter_mut()
                .zip(&mut noise[x..end])
                .zip(&self.column_weight[x..end])
            {
                *l = l0 + fx * (l1 - l0);
                *n = n0 + fx * (n1 - n0);
            }
        }
    }

    /// Row `y` of `level + k·noise` at the tile columns, into `cols` (tiles_x + 1 values, the
    /// last repeated): the threshold of any pixel of the row is a convex combination of two
    /// neighbouring entries, so their minimum bounds it from below.
    pub fn threshold_columns(&self, y: usize, k: f64, cols: &mut Vec<f32>) {
        let (j0, fy) = locate(&self.centre_y, y as f64);
        let j1 = (j0 + 1).min(self.tiles_y - 1);
        let (fy, k, tx) = (fy as f32, k as f32, self.tiles_x);
        cols.clear();
        cols.extend((0..=tx).map(|i| {
            let i = i.min(tx - 1);
            let at = |j: usize| self.level[j * tx + i] + k * self.noise[j * tx + i];
            (1.0 - fy) * at(j0) + fy * at(j1)
        }));
    }

    /// The threshold of column `x` from [`Self::threshold_columns`].
    #[inline]
    pub fn threshold_at(&self, cols: &[f32], x: usize) -> f32 {
        let (i0, fx) = self.column_tile[x];
        let i0 = i0 as usize;
        cols[i0] + fx * (cols[i0 + 1] - cols[i0])
    }

    /// A lower bound of the threshold over columns `x0..x1` from [`Self::threshold_columns`].
    #[inline]
    pub fn threshold_floor(&self, cols: &[f32], x0: usize, x1: usize) -> f32 {
        let (a, b) = (
            self.column_tile[x0].0 as usize,
            self.column_tile[x1 - 1].0 as usize,
        );
        cols[a..=b + 1]
            .iter()
            .copied()
            .fold(f32::INFINITY, f32::min)
    }

    /// Median of the tiles' noise σ, ADU.
    pub fn median_noise(&self) -> f64 {
        let mut v: Vec<f32> = self.noise.clone();
        v.sort_by(f32::total_cmp);
        f64::from(v[v.len() / 2])
    }

    /// Median of the tiles' level, ADU.
    pub fn median_level(&self) -> f64 {
        let mut v: Vec<f32> = self.level.clone();
        v.sort_by(f32::total_cmp);
        f64::from(v[v.len() / 2])
    }
}

/// Index of the tile centre at or below `x` and the fraction towards the next (clamped at the
/// outer centres: the maps are flat beyond them).
fn locate(centres: &[f64], x: f64) -> (usize, f64) {
    let n = centres.len();
    // NaN (never produced by the pipeline's own positions) reads the first centre rather
    // than indexing before it.
    if n == 1 || x <= centres[0] || x.is_nan() {
        return (0, 0.0);
    }
    if x >= centres[n - 1] {
        return (n - 1, 0.0);
    }
    // The last centre at or below x (centres[0] < x < centres[n − 1] here): guessed from the
    // first spacing (the centres are evenly spaced but for the last, partial tile's), then
    // corrected, which gives the bisection's index without its unpredictable branches.
    let guess = ((x - centres[0]) / (centres[1] - centres[0])) as usize;
    let mut i = guess.min(n - 2);
    while i > 0 && centres[i] > x {
        i -= 1;
    }
    while centres[i + 1] <= x {
        i += 1;
    }
    (i, (x - centres[i]) / (centres[i + 1] - centres[i]))
}

/// Per-thread buffers of a row of tiles: per tile its subsample, four interleaved histograms,
/// the counts below and above their range, the range (origin, bin width) and where its
/// subsample walk stands (column, row within the tile); and the merged histogram and its
/// cumulative counts.
#[derive(Default)]
struct BandScratch {
    rough: Vec<Vec<f32>>,
    hist4: Vec<u32>,
    out: Vec<[u32; 2]>,
    range: Vec<Option<[f64; 4]>>,
    cursor: Vec<(usize, usize)>,
    hist: Vec<u32>,
    cum: Vec<f64>,
}

/// The clipped median and σ of each tile of the row of tiles covering rows `y0..y1` (`None`
/// for a tile without a finite pixel), tiles `tile` px wide.
///
/// Per tile: a rough median m₀ and MAD from about 63 pixels spread over it (the pixels k = 0,
/// step, 2·step, … in row-major order, step = ⌊n/63⌋: at most 64), then a histogram of its
/// pixels over m₀ ± 8σ₀ (every other row of a tile of 16 rows or more: 2048 samples of a 64-px
/// tile put the median's standard error at 1.25σ/√2048 = 0.03σ), clipped and read by
/// [`clipped_stats`].
/// The subsample walks the band's rows in order, every tile of a row in turn; the histograms
/// go a tile at a time over the band's rows (the band is in L2, a tile's histograms in L1).
fn band_stats<T: Pixel>(
    img: &Image<T>,
    tile: usize,
    (y0, y1): (usize, usize),
    p: &BackgroundParams,
    s: &mut BandScratch,
) -> Vec<Option<TileStats>> {
    let w = img.width();
    let tx = w.div_ceil(tile);
    let cols = |i: usize| (i * tile, ((i + 1) * tile).min(w));
    let bh = y1 - y0;
    s.rough.resize_with(tx, Vec::new);
    s.rough.iter_mut().for_each(Vec::clear);
    s.cursor.clear();
    s.cursor.resize(tx, (0, 0));
    // The subsamples, row by row.
    for y in 0..bh {
        let row = img.row(y0 + y);
        for i in 0..tx {
            let (x0, x1) = cols(i);
            let tw = x1 - x0;
            let step = (tw * bh / 63).max(1);
            let (mut x, mut yy) = s.cursor[i];
            while yy == y {
                let v = row[x0 + x].value();
                if v.is_finite() {
                    s.rough[i].push(v);
                }
                x += step;
                while x >= tw {
                    x -= tw;
                    yy += 1;
                }
            }
            s.cursor[i] = (x, yy);
        }
    }
    // Each tile's histogram range from its subsample.
    s.range.clear();
    for i in 0..tx {
        let (x0, x1) = cols(i);
        let rough = &mut s.rough[i];
        if rough.is_empty() {
            // The subsample may have missed the few finite pixels of a mostly-NaN tile.
            rough.extend(
                (y0..y1)
                    .flat_map(|y| img.row(y)[x0..x1].iter().map(|v| v.value()))
                    .filter(|v| v.is_finite())
                    .take(63),
            );
        }
        s.range.push(histogram_range::<T>(rough));
    }
    // The histograms.
    s.hist4.clear();
    s.hist4.resize(tx * 4 * HISTOGRAM_BINS, 0);
    s.out.clear();
    s.out.resize(tx, [0, 0]);
    let row_step = if bh >= 16 { 2 } else { 1 };
    // A tile at a time over the band's rows: its 4 KB of histograms stay in L1 (a row at a
    // time across all tiles kept 128 KB of them in use), and the band's rows (256 KB at
    // 2048 px) in L2. The same counts.
    for i in 0..tx {
        let Some([_, _, origin, delta]) = s.range[i] else {
            continue;
        };
        let (x0, x1) = cols(i);
        let hist = &mut s.hist4[i * 4 * HISTOGRAM_BINS..(i + 1) * 4 * HISTOGRAM_BINS];
        for y in (y0..y1).step_by(row_step) {
            T::histogram(
                &img.row(y)[x0..x1],
                HISTOGRAM_BINS,
                origin,
                delta,
                hist,
                &mut s.out[i],
            );
        }
    }
    (0..tx)
        .map(|i| {
            let [m0, sigma0, origin, delta] = s.range[i]?;
            let hist4 = &s.hist4[i * 4 * HISTOGRAM_BINS..(i + 1) * 4 * HISTOGRAM_BINS];
            Some(clipped_stats(
                hist4,
                s.out[i],
                (m0, sigma0),
                (origin, delta),
                p,
                &mut s.hist,
                &mut s.cum,
            ))
        })
        .collect()
}

/// The rough median and σ (1.4826·MAD) of a non-empty subsample (reordered).
fn rough_stats(rough: &mut [f32]) -> (f64, f64) {
    let mid = rough.len() / 2;
    let m0 = f64::from(*rough.select_nth_unstable_by(mid, f32::total_cmp).1);
    // The deviations in place (the subsample is not needed after).
    rough
        .iter_mut()
        .for_each(|v| *v = (f64::from(*v) - m0).abs() as f32);
    let d = f64::from(*rough.select_nth_unstable_by(mid, f32::total_cmp).1);
    (m0, SIGMA_PER_MAD * d)
}

/// A tile's rough median m₀ and σ₀ and its histogram's origin and bin width, from its
/// subsample: bins spanning m₀ ± 8σ₀ (σ₀/16 wide), whole multiples of the quantum for integer
/// data; `None` for an empty subsample.
fn histogram_range<T: Pixel>(rough: &mut [f32]) -> Option<[f64; 4]> {
    if rough.is_empty() {
        return None;
    }
    let (m0, sigma0) = rough_stats(rough);
    let half = (HISTOGRAM_BINS / 2) as f64;
    let mut delta = (8.0 * sigma0 / half).max(m0.abs() * 1e-6).max(1e-30);
    let origin = if T::QUANTUM > 0.0 {
        delta = T::QUANTUM * (delta / T::QUANTUM).ceil();
        (m0 / delta).round() * delta - half * delta - 0.5 * T::QUANTUM
    } else {
        m0 - half * delta
    };
    Some([m0, sigma0, origin, delta])
}

/// A tile's clipped median and σ from its four interleaved histograms `hist4`, the counts
/// below and above their range, its rough (m₀, σ₀) and the range (origin, bin width).
fn clipped_stats(
    hist4: &[u32],
    [below, above]: [u32; 2],
    (m0, sigma0): (f64, f64),
    (origin, delta): (f64, f64),
    p: &BackgroundParams,
    merged: &mut Vec<u32>,
    cum: &mut Vec<f64>,
) -> TileStats {
    let half = (HISTOGRAM_BINS / 2) as f64;
    merged.clear();
    merged.extend(
        (0..HISTOGRAM_BINS).map(|k| (0..4).map(|j| hist4[j * HISTOGRAM_BINS + k]).sum::<u32>()),
    );
    // Counts summed as integers (exact, so the same values as f64 sums below 2⁵³, without a
    // chain of dependent f64 additions).
    let total = (u64::from(below)
        + u64::from(above)
        + merged.iter().map(|&c| u64::from(c)).sum::<u64>()) as f64;
    // cum[k] = number of values below bin edge k (values below the range sit below edge 0).
    cum.clear();
    let mut running = u64::from(below);
    cum.push(running as f64);
    for &c in merged.iter() {
        running += u64::from(c);
        cum.push(running as f64);
    }
    let hist = Histogram {
        origin,
        delta,
        cum,
        total,
    };
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut stats = TileStats {
        level: m0,
        noise: sigma0,
    };
    for _ in 0..p.max_iterations.max(1) {
        let (f_lo, f_hi) = (hist.cdf(lo), hist.cdf(hi));
        let count = f_hi - f_lo;
        if count <= 0.0 {
            break;
        }
        let m = hist.quantile(f_lo + 0.5 * count);
        // MAD: the radius r holding half of the clipped values around m. W(r) = within(r) is
        // piecewise linear (the histogram's cdf is), with knots where m ± r crosses a bin edge
        // or a clip; bisect until [a, b] holds no knot, then solve the line exactly (~10
        // evaluations where 24 bisection steps took 24 and left an error of 1.5e-5 bins).
        //
        // A probe at r gives W(r) and the bins of m ± r from one division each side (the bin
        // test and the cdf share the quotient; the clipped side's cdf is f_lo or f_hi): the
        // same values as cdf((m + r).min(hi)) − cdf((m − r).max(lo)) and ⌊(m ± r − origin)/Δ⌋.
        let probe = |r: f64| {
            let (vp, vm) = (m + r, m - r);
            let (tp, tm) = ((vp - origin) / delta, (vm - origin) / delta);
            let up = if vp < hi { hist.cdf_of(vp, tp) } else { f_hi };
            let down = if vm > lo { hist.cdf_of(vm, tm) } else { f_lo };
            (up - down, (floor_cmp(tp), floor_cmp(tm)))
        };
        let one_line = |a: f64, b: f64, bins_a: (f64, f64), bins_b: (f64, f64)| {
            bins_a == bins_b && !(m + a < hi && hi < m + b) && !(m - b < lo && lo < m - a)
        };
        let target = 0.5 * count;
        let (mut a, mut b) = (0.0, half * delta * 2.0);
        let ((mut wa, mut bins_a), (mut wb, mut bins_b)) = (probe(a), probe(b));
        let mut mad = 0.5 * (a + b);
        for _ in 0..40 {
            if wb > wa && one_line(a, b, bins_a, bins_b) {
                mad = a + (target - wa) * (b - a) / (wb - wa);
                break;
            }
            let c = 0.5 * (a + b);
            let (wc, bins_c) = probe(c);
            if wc < target {
                (a, wa, bins_a) = (c, wc, bins_c);
            } else {
                (b, wb, bins_b) = (c, wc, bins_c);
            }
            mad = 0.5 * (a + b);
        }
        let next = TileStats {
            level: m,
            noise: SIGMA_PER_MAD * mad,
        };
        let converged = (next.level - stats.level).abs() <= 1e-3 * delta
            && (next.noise - stats.noise).abs() <= 1e-3 * delta;
        stats = next;
        if converged {
            break;
        }
        lo = stats.level - p.clip_sigma * stats.noise;
        hi = stats.level + p.clip_sigma * stats.noise;
    }
    stats
}

/// ⌊x⌋ for comparisons: equal to `f64::floor` except that it may give +0 for −0 (equal under
/// `==`). Inline, where `floor` is a call into libm on x86-64's baseline (no SSE4.1), and a
/// tile's MAD search takes two a probe.
#[inline(always)]
fn floor_cmp(x: f64) -> f64 {
    if x.abs() < 4.0e15 {
        // |x| < 2⁵²: the truncation is exact, and one below it where x is a negative
        // non-integer.
        let t = x as i64 as f64;
        if t > x {
            t - 1.0
        } else {
            t
        }
    } else {
        x.floor()
    }
}

/// A tile's histogram with values spread uniformly inside each bin.
struct Histogram<'a> {
    origin: f64,
    delta: f64,
    cum: &'a [f64],
    total: f64,
}

impl Histogram<'_> {
    /// Number of values below `v`.
    fn cdf(&self, v: f64) -> f64 {
        self.cdf_of(v, (v - self.origin) / self.delta)
    }

    /// [`Self::cdf`] of `v` given its position in bins, t = (v − origin)/Δ.
    #[inline]
    fn cdf_of(&self, v: f64, t: f64) -> f64 {
        if v == f64::INFINITY {
            return self.total;
        }
        if t < 0.0 {
            return 0.0;
        }
        let nb = self.cum.len() - 1;
        if t >= nb as f64 {
            return self.cum[nb];
        }
        let k = t as usize;
        self.cum[k] + (t - k as f64) * (self.cum[k + 1] - self.cum[k])
    }

    /// The value below which `c` values lie.
    fn quantile(&self, c: f64) -> f64 {
        let nb = self.cum.len() - 1;
        let k = self.cum.partition_point(|&x| x <= c).clamp(1, nb) - 1;
        let in_bin = self.cum[k + 1] - self.cum[k];
        let frac = if in_bin > 0.0 {
            ((c - self.cum[k]) / in_bin).clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.origin + (k as f64 + frac) * self.delta
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::rng::{draw, uniform_open01, Counter, Purpose};

    /// Gaussian noise of σ around `level`, keyed by pixel (Box–Muller on Philox words).
    fn gaussian_frame(w: usize, h: usize, level: f64, sigma: f64, seed: u64) -> Vec<f32> {
        (0..w * h)
            .map(|i| {
                let r = draw(seed, Counter::new(Purpose::Scene, i as u32).with_draw(7));
                let (u1, u2) = (uniform_open01(r[0]), uniform_open01(r[1]));
                let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                (level + sigma * z) as f32
            })
            .collect()
    }

    #[test]
    fn locate_finds_the_bisections_centre() {
        // Even spacing with a partial last tile, and uneven centres.
        for centres in [
            (0..33)
                .map(|k| 32.0 + 64.0 * f64::from(k))
                .chain([2100.5])
                .collect::<Vec<f64>>(),
            vec![3.0, 4.0, 10.0, 10.5, 40.0, 41.0],
            vec![5.0, 9.0],
        ] {
            let n = centres.len();
            let mut x = centres[0] - 3.0;
            while x < centres[n - 1] + 3.0 {
                let (i, f) = locate(&centres, x);
                let want = if x <= centres[0] {
                    (0, 0.0)
                } else if x >= centres[n - 1] {
                    (n - 1, 0.0)
                } else {
                    let i = centres.partition_point(|&c| c <= x) - 1;
                    (i, (x - centres[i]) / (centres[i + 1] - centres[i]))
                };
                assert_eq!((i, f.to_bits()), (want.0, want.1.to_bits()), "x {x}");
                x += 0.25;
            }
        }
    }

    /// Whether `f` equals `f64::floor` under `==` on ±0, halves, integers and their
    /// neighbours, and values past 2⁵².
    fn floors_alike(f: impl Fn(f64) -> f64) -> bool {
        let mut xs = vec![
            0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 2.5e15, -2.5e15, 4.1e15, -4.1e15, 1e300,
        ];
        for i in -2000..2000 {
            let x = f64::from(i) * 0.37;
            xs.extend([
                x,
                x.next_up(),
                x.next_down(),
                f64::from(i),
                f64::from(i).next_down(),
            ]);
        }
        xs.into_iter().all(|x| f(x) == x.floor())
    }

    #[test]
    fn floor_cmp_is_floor_under_equality() {
        assert!(floors_alike(floor_cmp));
        // Must fail: plain truncation (wrong for negative non-integers).
        assert!(!floors_alike(|x| x as i64 as f64));
    }

    #[test]
    fn gaussian_sky_gives_its_level_and_sigma() {
        let (w, h) = (256, 256);
        let data = gaussian_frame(w, h, 200.0, 3.0, 1);
        let img = Image::new(w, h, &data).unwrap();
        let map = BackgroundMap::estimate(&img, &BackgroundParams::default()).unwrap();
        // 4096 pixels a tile: the median's standard error is 1.2533σ/√4096 = 0.059 ADU and
        // the MAD-σ's about 1.65σ/√(2·4096)… ≈ 0.055 ADU; 5 standard errors bound each tile.
        for j in 0..4 {
            for i in 0..4 {
                let (l, s) = map.at(32.0 + 64.0 * i as f64, 32.0 + 64.0 * j as f64);
                assert!((l - 200.0).abs() < 0.3, "tile ({i},{j}) level {l}");
                assert!((s - 3.0).abs() < 0.3, "tile ({i},{j}) sigma {s}");
            }
        }
    }

    #[test]
    fn stars_and_nan_do_not_bias_the_level() {
        let (w, h) = (64, 64);
        let mut data = gaussian_frame(w, h, 100.0, 2.0, 2);
        // 5 % of the tile covered by bright pixels, 5 % NaN.
        for k in 0..205 {
            data[k * 19 % 4096] = 5000.0;
            data[(k * 19 + 7) % 4096] = f32::NAN;
        }
        let img = Image::new(w, h, &data).unwrap();
        let map = BackgroundMap::estimate(&img, &BackgroundParams::default()).unwrap();
        let (l, s) = map.at(10.0, 10.0);
        // The clipped median moves by about σ·Φ⁻¹-shift of 5 % contamination ≈ 0.07σ.
        assert!((l - 100.0).abs() < 0.4, "level {l}");
        assert!((s - 2.0).abs() < 0.3, "sigma {s}");
    }

    #[test]
    fn integer_data_median_is_interpolated_not_rounded() {
        // Half the pixels 10, half 11: a sorted median says 10 or 11; the histogram's
        // interpolated median is the boundary 10.5.
        let data: Vec<u16> = (0..4096).map(|i| 10 + (i % 2) as u16).collect();
        let img = Image::new(64, 64, &data).unwrap();
        let map = BackgroundMap::estimate(&img, &BackgroundParams::default()).unwrap();
        let (l, _) = map.at(0.0, 0.0);
        assert!((l - 10.5).abs() < 1e-9, "level {l}");
    }

    #[test]
    fn maps_interpolate_between_tile_centres_and_reject_all_nan() {
        let mut data = vec![0.0f32; 128 * 64];
        for y in 0..64 {
            for x in 64..128 {
                data[y * 128 + x] = 10.0;
            }
        }
        let img = Image::new(128, 64, &data).unwrap();
        let map = BackgroundMap::estimate(&img, &BackgroundParams::default()).unwrap();
        // Tile centres at x = 31.5 and 95.5: halfway between is 63.5. A constant tile's
        // median sits mid-bin: bins are 1e-6 of the level wide (1e-5 ADU here).
        assert!((map.at(63.5, 30.0).0 - 5.0).abs() < 1e-4);
        assert!((map.at(0.0, 30.0).0).abs() < 1e-4);
        let (mut l, mut s) = (vec![0.0; 128], vec![0.0; 128]);
        map.row_into(5, &mut l, &mut s);
        assert!((l[95] - 9.921875).abs() < 1e-4, "{}", l[95]);
        let nan = vec![f32::NAN; 16];
        let e = BackgroundMap::estimate(&Image::new(4, 4, &nan).unwrap(), &Default::default());
        assert!(e.unwrap_err().to_string().contains("no finite pixel"));
    }
}
