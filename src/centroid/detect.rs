//! Detection: pixels above `level + k·σ` of the background map, grouped into 8-connected
//! components of at least `min_area_px` pixels, each split into one source per significant
//! peak.
//!
//! Thresholding runs over row bands in parallel and yields runs (row, first, last column);
//! runs are joined into components by union–find over overlapping runs of adjacent rows
//! (8-connectivity: columns may be off by one). Each component is then split by steepest
//! ascent: every pixel climbs to its highest neighbour, the peaks it reaches name basins, and
//! a basin whose peak stands less than the deblending contrast above its highest saddle towards
//! a brighter basin is merged into that basin. The contrast is the larger of
//! `deblend_sigma` × the pixel's noise and `deblend_fraction` × the peak's height (so noise on
//! a bright star's flank never splits it).

use rayon::prelude::*;

use crate::centroid::background::BackgroundMap;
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

/// How sources are detected.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectParams {
    /// Detection threshold above the background, in background σ.
    pub threshold_sigma: f64,
    /// Smallest component, px.
    pub min_area_px: usize,
    /// Deblending contrast in the noise σ of the peak pixel.
    pub deblend_sigma: f64,
    /// Deblending contrast as a fraction of the peak's height above the background.
    pub deblend_fraction: f64,
    /// Saturation level, ADU (pixels at or above it are flagged and left out of fits).
    pub saturation_adu: Option<f64>,
    /// Conversion gain, e⁻/ADU, for the shot noise of source pixels (None: background σ only).
    pub gain_e_per_adu: Option<f64>,
}

impl Default for DetectParams {
    fn default() -> Self {
        Self {
            threshold_sigma: 5.0,
            min_area_px: 2,
            deblend_sigma: 5.0,
            deblend_fraction: 0.05,
            saturation_adu: None,
            gain_e_per_adu: None,
        }
    }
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
}

/// Finds the sources of `img` over the background `bg`.
pub fn detect<T: Pixel>(img: &Image<T>, bg: &BackgroundMap, p: &DetectParams) -> Vec<Source> {
    let runs = threshold_runs(img, bg, p.threshold_sigma);
    let components = connect(&runs);
    let mut out: Vec<Source> = components
        .par_iter()
        .enumerate()
        .filter(|(_, c)| {
            c.iter().map(|&r| runs[r].x1 - runs[r].x0 + 1).sum::<u32>() as usize >= p.min_area_px
        })
        .flat_map_iter(|(ci, c)| split(img, bg, p, &runs, c, ci))
        .collect();
    // Deterministic order: by component (row-major first pixel), then peak.
    out.sort_by_key(|s| (s.component, s.peak_y, s.peak_x));
    out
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
                let mut start: Option<usize> = None;
                let mut x = 0;
                while x < w {
                    // Skip 32-px blocks whose brightest pixel is below the block's lowest
                    // threshold (most of a star field): one vectorised max per block.
                    if start.is_none() && x + 32 <= w {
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
                    let above = v.is_finite() && v > bg.threshold_at(&cols, x);
                    match (above, start) {
                        (true, None) => start = Some(x),
                        (false, Some(s)) => {
                            runs.push(Run {
                                y: y as u32,
                                x0: s as u32,
                                x1: x as u32 - 1,
                            });
                            start = None;
                        }
                        _ => {}
                    }
                    x += 1;
                }
                if let Some(s) = start {
                    runs.push(Run {
                        y: y as u32,
                        x0: s as u32,
                        x1: w as u32 - 1,
                    });
                }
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

/// Splits one component into sources (one per significant peak).
fn split<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    p: &DetectParams,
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
    // Local grid: value above background, NaN outside the component.
    let mut v = vec![f64::NAN; bw * bh];
    let mut flags = 0;
    for &r in comp {
        let r = runs[r];
        let y = r.y as usize;
        for x in r.x0 as usize..=r.x1 as usize {
            let raw = f64::from(img.get(x, y));
            if p.saturation_adu.is_some_and(|s| raw >= s) {
                flags |= FLAG_SATURATED;
            }
            v[(y - by0) * bw + x - bx0] = raw - bg.at(x as f64, y as f64).0;
        }
    }
    if bx0 == 0 || by0 == 0 || bx1 == w - 1 || by1 == h - 1 {
        flags |= FLAG_EDGE;
    }
    // Steepest ascent: each pixel's parent is its highest neighbour, ties broken by index.
    let key = |i: usize| (v[i], i);
    let higher = |a: (f64, usize), b: (f64, usize)| a.0 > b.0 || (a.0 == b.0 && a.1 > b.1);
    let n = bw * bh;
    let mut up = vec![usize::MAX; n];
    let mut peaks = Vec::new();
    for i in 0..n {
        if v[i].is_nan() {
            continue;
        }
        let (x, y) = (i % bw, i / bw);
        let mut best = i;
        for (dx, dy) in NEIGHBOURS {
            let (nx, ny) = (x as i64 + dx, y as i64 + dy);
            if nx < 0 || ny < 0 || nx >= bw as i64 || ny >= bh as i64 {
                continue;
            }
            let j = ny as usize * bw + nx as usize;
            if !v[j].is_nan() && higher(key(j), key(best)) {
                best = j;
            }
        }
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
    let owner = merge_basins(&v, bw, bh, &basin, &peaks, bx0, by0, bg, p);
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
    if sources.len() > 1 {
        sources.iter_mut().for_each(|s| s.flags |= FLAG_BLENDED);
    }
    sources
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
/// neighbours (lowest peak first).
#[expect(clippy::too_many_arguments, reason = "one private step of `split`")]
fn merge_basins(
    v: &[f64],
    bw: usize,
    bh: usize,
    basin: &[usize],
    peaks: &[usize],
    bx0: usize,
    by0: usize,
    bg: &BackgroundMap,
    p: &DetectParams,
) -> Vec<usize> {
    let k = peaks.len();
    let mut owner: Vec<usize> = (0..k).collect();
    if k == 1 {
        return owner;
    }
    // saddle[a][b]: highest min(v_i, v_j) over neighbouring pixels i ∈ a, j ∈ b.
    let mut saddle = vec![f64::NEG_INFINITY; k * k];
    for i in 0..bw * bh {
        if v[i].is_nan() {
            continue;
        }
        let (x, y) = (i % bw, i / bw);
        for (dx, dy) in [(1i64, 0i64), (-1, 1), (0, 1), (1, 1)] {
            let (nx, ny) = (x as i64 + dx, y as i64 + dy);
            if nx < 0 || nx >= bw as i64 || ny >= bh as i64 {
                continue;
            }
            let j = ny as usize * bw + nx as usize;
            let (a, b) = (basin[i], basin[j]);
            if v[j].is_nan() || a == b {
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
        let Some(c) = target else { continue };
        let pk = peaks[b];
        let height = v[pk];
        let (px, py) = ((bx0 + pk % bw) as f64, (by0 + pk / bw) as f64);
        let sigma_bg = bg.at(px, py).1;
        let shot = p.gain_e_per_adu.map_or(0.0, |g| height.max(0.0) / g);
        let noise = (sigma_bg * sigma_bg + shot).sqrt();
        let contrast = (p.deblend_sigma * noise).max(p.deblend_fraction * height);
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
        let p = DetectParams::default();
        let s = detect(&img, &bg, &p);
        assert_eq!(s.len(), 2, "{s:?}");
        assert_eq!(s[0].pixels.len(), 2);
        assert_eq!(s[1].pixels.len(), 3);
        let one = DetectParams {
            min_area_px: 1,
            ..p
        };
        assert_eq!(detect(&img, &bg, &one).len(), 3);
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
            ..Default::default()
        };
        let s = detect(&img, &bg, &p);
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
        let s = detect(&img, &bg, &DetectParams::default());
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
        let s = detect(&img, &bg, &DetectParams::default());
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].flags, 0);
        assert_eq!(s[0].pixels.len(), 5);
    }

    #[test]
    fn runs_join_across_rows_only_when_adjacent() {
        // Two blobs in the same columns, separated by an empty row, stay apart.
        let d = frame(6, 6, &[(2, 0, 9.0), (3, 0, 9.0), (2, 2, 9.0), (3, 2, 9.0)]);
        let img = Image::new(6, 6, &d).unwrap();
        let bg = BackgroundMap::uniform(6, 6, 0.0, 1.0);
        assert_eq!(detect(&img, &bg, &DetectParams::default()).len(), 2);
    }
}
