//! The sensor's response and defects, CPU twin of `shaders/sensor.wgsl` (f64): the step between
//! the star pass (expected signal electrons) and the detector pass (Poisson, read noise, ADC).
//!
//! Per pixel p of a frame, with g(p) the response and d(p) the dark factor of the fixed pattern:
//!
//!   λ(p) = g(p)·(s(p) + sky) + dark·d(p) + cosmic(p)
//!
//! where s is the star signal, sky the uniform background and dark the mean dark charge at
//! the detector's temperature (all e⁻ per exposure).
//! - g = vignetting · PRNU, 0 for a dead pixel or a pixel of a bad (dead) column. Vignetting
//!   falls quadratically with the distance r from the frame centre: 1 − v·(r/r_corner)².
//!   PRNU = max(0, 1 + σ_PRNU·z).
//! - d = exp(σ_DSNU·z' − σ_DSNU²/2) (log-normal, mean 1), times `hot_pixel_factor` for a hot pixel.
//! - g and d are stored as f16 (both backends read the same rounded values).
//! - Cosmic-ray charge goes straight into the well (no response, none in a dead pixel).
//! - Blooming (optional) walks each column from row 0 down. A pixel whose own charge λ is
//!   above full well keeps the full well and sends half of λ − FW upward, filling the nearest
//!   pixels above that have room, and half down the column; charge carried down from above
//!   (and not held by a pixel's room) goes on down. Charge that runs off either end of the
//!   column (or of a band, on the GPU) is lost, and reported by the CPU twin. Charge is conserved
//!   otherwise, exactly, because the walk only moves it.
//!
//! The pass writes r(p) = λ(p) − B ≥ 0 for the detector pass, where B = sky·min g + dark·min d
//! (over live pixels) is a uniform lower bound: the detector draws Poisson(B) from its table and
//! Poisson(r) by a short inversion (their sum is Poisson(λ)). Dead pixels are written as −1
//! (no charge). The fixed patterns are keyed by the sensor seed only (Philox, purposes
//! `FixedPattern` and `Column`): the same sensor gives the same map in every frame.

use std::sync::{Arc, Mutex};

use half::f16;
use rayon::prelude::*;

pub use crate::model::defects::Defects;
use crate::model::detector::Detector;
use crate::model::poisson::{poisson_inversion, poisson_ptrs, PTRS_MIN_MEAN_E};
use crate::model::rng::{draw, normals, uniform_open01, Counter, Purpose};

/// Electron–hole pairs a minimum-ionising particle frees per µm of silicon (3.6 eV a pair,
/// ~290 eV/µm most probable loss: ~80; e.g. Janesick, *Scientific Charge-Coupled Devices*, 2001).
pub const MIP_E_PER_UM: f64 = 80.0;
/// Longest projected cosmic-ray track, px (grazing incidence is cut off here).
pub const MAX_TRACK_PX: f64 = 512.0;

/// A fixed pattern: per pixel g and d as f16 (low half g, high half d), per column a bias
/// offset (ADU), and the live-pixel minima of g and d.
#[derive(Debug)]
pub struct FixedPattern {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Per pixel, row-major: `g | d << 16`, both f16.
    pub packed: Vec<u32>,
    /// Per column bias offset, ADU.
    pub column_offset_adu: Vec<f32>,
    /// Smallest g of a live pixel (1 if none).
    pub gain_min: f64,
    /// Smallest d of a live pixel (1 if none).
    pub dark_min: f64,
    /// The 99th percentiles of g and d over live pixels (every 64th sampled): with the minima
    /// they size the ladder of background tables (`model::detector::set_background`), a
    /// choice of speed alone.
    pub gain_dark_p99: (f64, f64),
    /// The largest g and the largest d of any live pixel (each; not of one pixel): they bound
    /// every pixel's charge for [`bloom_free_edges`].
    pub gain_dark_max: (f64, f64),
    /// Hot pixels (global index).
    pub hot: Vec<u32>,
    /// Dead pixels, dead columns included (global index).
    pub dead: Vec<u32>,
}

impl FixedPattern {
    /// g and d of global pixel `p`.
    pub fn at(&self, p: usize) -> (f64, f64) {
        unpack(self.packed[p])
    }
}

/// The (g, d) of a packed word.
pub fn unpack(w: u32) -> (f64, f64) {
    (
        f16::from_bits(w as u16).to_f64(),
        f16::from_bits((w >> 16) as u16).to_f64(),
    )
}

fn pack(g: f64, d: f64) -> u32 {
    u32::from(f16::from_f64(g).to_bits()) | (u32::from(f16::from_f64(d).to_bits()) << 16)
}

/// Generates the fixed pattern of a `width` × `height` sensor (cached: the last one is kept).
pub fn fixed_pattern(d: &Defects, width: u32, height: u32) -> Arc<FixedPattern> {
    type Cache = Mutex<Option<([u64; 9], u32, u32, Arc<FixedPattern>)>>;
    static CACHE: Cache = Mutex::new(None);
    let key = d.pattern_key();
    if let Ok(c) = CACHE.lock() {
        if let Some((k, w, h, p)) = c.as_ref() {
            if *k == key && *w == width && *h == height {
                return p.clone();
            }
        }
    }
    let p = Arc::new(generate(d, width, height));
    if let Ok(mut c) = CACHE.lock() {
        *c = Some((key, width, height, p.clone()));
    }
    p
}

fn generate(d: &Defects, width: u32, height: u32) -> FixedPattern {
    let seed = d.sensor_seed;
    let columns: Vec<(bool, f32)> = (0..width)
        .map(|c| {
            let w = draw(seed, Counter::new(Purpose::Column, c));
            let bad = uniform_open01(w[0]) < d.bad_column_fraction;
            (
                bad,
                (d.column_offset_sigma_adu * normals(w[1], w[2]).0) as f32,
            )
        })
        .collect();
    let (cx, cy) = (
        0.5 * (f64::from(width) - 1.0),
        0.5 * (f64::from(height) - 1.0),
    );
    let r2_corner = (cx * cx + cy * cy).max(1e-300);
    let packed: Vec<u32> = (0..width as usize * height as usize)
        .into_par_iter()
        .map(|p| {
            let (col, row) = ((p % width as usize) as u32, (p / width as usize) as u32);
            let w = draw(seed, Counter::new(Purpose::FixedPattern, p as u32));
            let dead = columns[col as usize].0 || uniform_open01(w[3]) < d.dead_pixel_fraction;
            if dead {
                return 0;
            }
            let (z1, z2) = normals(w[0], w[1]);
            let (x, y) = (f64::from(col) - cx, f64::from(row) - cy);
            let vignetting = 1.0 - d.vignetting_corner * (x * x + y * y) / r2_corner;
            let g = (vignetting * (1.0 + d.prnu_sigma * z1)).max(0.0);
            let mut dark = (d.dsnu_sigma * z2 - 0.5 * d.dsnu_sigma * d.dsnu_sigma).exp();
            if uniform_open01(w[2]) < d.hot_pixel_fraction {
                dark *= d.hot_pixel_factor;
            }
            // A live pixel keeps g > 0 so that g = 0 means dead alone.
            pack(g.max(f16::MIN_POSITIVE.to_f64()), dark)
        })
        .collect();
    let (mut gain_min, mut dark_min) = (f64::INFINITY, f64::INFINITY);
    let mut gain_dark_max = (0.0f64, 0.0f64);
    let (mut hot, mut dead) = (Vec::new(), Vec::new());
    for (i, &w) in packed.iter().enumerate() {
        let (g, dk) = unpack(w);
        if g == 0.0 {
            dead.push(i as u32);
            continue;
        }
        gain_min = gain_min.min(g);
        dark_min = dark_min.min(dk);
        gain_dark_max = (gain_dark_max.0.max(g), gain_dark_max.1.max(dk));
        if d.hot_pixel_factor > 1.0 && dk > 0.5 * d.hot_pixel_factor {
            hot.push(i as u32);
        }
    }
    let p99 = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() * 99 / 100).copied().unwrap_or(1.0)
    };
    let live: Vec<(f64, f64)> = packed
        .iter()
        .step_by(64)
        .map(|&w| unpack(w))
        .filter(|gd| gd.0 > 0.0)
        .collect();
    let gain_dark_p99 = (
        p99(live.iter().map(|gd| gd.0).collect()),
        p99(live.iter().map(|gd| gd.1).collect()),
    );
    FixedPattern {
        gain_dark_p99,
        gain_dark_max,
        width,
        height,
        packed,
        column_offset_adu: columns.iter().map(|c| c.1).collect(),
        gain_min: if gain_min.is_finite() { gain_min } else { 1.0 },
        dark_min: if dark_min.is_finite() { dark_min } else { 1.0 },
        hot,
        dead,
    }
}

/// One cosmic-ray hit of a frame: its projected track and charge.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CosmicRay {
    /// Track start, px (DESIGN.md §4).
    pub x0_px: f64,
    /// Track start, px.
    pub y0_px: f64,
    /// Track end, px.
    pub x1_px: f64,
    /// Track end, px.
    pub y1_px: f64,
    /// Charge deposited, e⁻ (before any falls outside the frame).
    pub electrons_e: f64,
}

/// Mean number of hits in one frame.
pub fn cosmic_mean(det: &Detector, width: u32, height: u32) -> f64 {
    let area_cm2 = f64::from(width) * f64::from(height) * (det.pixel_pitch_um * 1e-4).powi(2);
    det.defects.cosmic_rate_per_cm2_s * area_cm2 * det.exposure_s
}

/// The cosmic-ray hits of frame `frame` under noise seed `seed`. Count ~ Poisson(rate × area ×
/// exposure); positions uniform; directions isotropic over the upper hemisphere, so that
/// cos²θ is uniform (flux through a plane ∝ cos θ); projected length depth·tan θ / pitch;
/// charge 80 e⁻/µm of path, depth / cos θ.
pub fn cosmic_rays(
    det: &Detector,
    width: u32,
    height: u32,
    seed: u64,
    frame: u32,
) -> Vec<CosmicRay> {
    let (d, pitch_um) = (&det.defects, det.pixel_pitch_um);
    let mean = cosmic_mean(det, width, height);
    if mean <= 0.0 {
        return Vec::new();
    }
    let c = |index, k| {
        draw(
            seed,
            Counter::new(Purpose::Cosmic, index)
                .with_frame(frame)
                .with_draw(k),
        )
    };
    let w = c(u32::MAX, 0);
    let n = if mean < PTRS_MIN_MEAN_E {
        poisson_inversion(mean, uniform_open01(w[0]))
    } else {
        let mut words = [0u32; 4];
        poisson_ptrs(mean, |a| {
            if a % 2 == 0 {
                words = c(u32::MAX, 1 + a / 2);
                (words[0], words[1])
            } else {
                (words[2], words[3])
            }
        })
    } as u32;
    (0..n)
        .map(|i| {
            let w = c(i, 0);
            let x0 = uniform_open01(w[0]) * f64::from(width) - 0.5;
            let y0 = uniform_open01(w[1]) * f64::from(height) - 0.5;
            let phi = std::f64::consts::TAU * uniform_open01(w[2]);
            let cos_t = uniform_open01(w[3]).sqrt();
            let tan_t = (1.0 - cos_t * cos_t).sqrt() / cos_t;
            let len = (d.depletion_depth_um * tan_t / pitch_um).min(MAX_TRACK_PX);
            CosmicRay {
                x0_px: x0,
                y0_px: y0,
                x1_px: x0 + len * phi.cos(),
                y1_px: y0 + len * phi.sin(),
                electrons_e: MIP_E_PER_UM * d.depletion_depth_um / cos_t,
            }
        })
        .collect()
}

/// The hits' charge per pixel (global index, e⁻), sorted by (column, row), each pixel once:
/// the track is cut into steps of ≤ 0.1 px, each step's charge going to the pixel it falls in.
pub fn deposits(rays: &[CosmicRay], width: u32, height: u32) -> Vec<(u32, f64)> {
    let mut v: Vec<(u32, u32, f64)> = Vec::new();
    for r in rays {
        let len = (r.x1_px - r.x0_px).hypot(r.y1_px - r.y0_px);
        let steps = ((len / 0.1).ceil() as usize).max(1);
        let q = r.electrons_e / steps as f64;
        for s in 0..steps {
            let t = (s as f64 + 0.5) / steps as f64;
            let x = (r.x0_px + t * (r.x1_px - r.x0_px) + 0.5).floor();
            let y = (r.y0_px + t * (r.y1_px - r.y0_px) + 0.5).floor();
            if x >= 0.0 && y >= 0.0 && x < f64::from(width) && y < f64::from(height) {
                v.push((x as u32, y as u32, q));
            }
        }
    }
    v.sort_by_key(|a| (a.0, a.1));
    let mut out: Vec<(u32, f64)> = Vec::new();
    let mut last = None;
    for (x, y, q) in v {
        let p = y * width + x;
        if last == Some(p) {
            if let Some(e) = out.last_mut() {
                e.1 += q;
            }
        } else {
            out.push((p, q));
            last = Some(p);
        }
    }
    out
}

/// The sensor pass of a whole frame on the CPU, for the detector twin: on return `signal`
/// holds r (see [`apply`]); returns (the detector's background B, the column offsets, the
/// frame's cosmic rays, and the spread of the background's excess, `SensorBand::spread_e`).
pub fn frame_cpu(
    det: &Detector,
    width: u32,
    height: u32,
    seed: u64,
    frame: u32,
    signal: &mut [f64],
) -> (f64, Vec<f32>, Vec<CosmicRay>, f64) {
    let d = &det.defects;
    if !d.has_sensor_pass() {
        return (det.background_e(), Vec::new(), Vec::new(), 0.0);
    }
    let pattern = fixed_pattern(d, width, height);
    let rays = cosmic_rays(det, width, height, seed, frame);
    let deps = deposits(&rays, width, height);
    let band = SensorBand::of_frame(det, &pattern, width, 0, height);
    apply(&band, &pattern, &deps, signal);
    (
        band.base_e,
        pattern.column_offset_adu.clone(),
        rays,
        band.spread_e,
    )
}

/// What the sensor pass needs for one band.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorBand {
    /// Frame width, px.
    pub width: u32,
    /// First row of the band.
    pub row0: u32,
    /// Rows of the band.
    pub rows: u32,
    /// Uniform sky background, e⁻.
    pub sky_e: f64,
    /// Mean dark charge, e⁻.
    pub dark_e: f64,
    /// The lower bound B the pass subtracts (the detector's background).
    pub base_e: f64,
    /// The spread of the background pixels' excess r over B (99 % of them below it; f32):
    /// sky·(g₉₉ − min g) + dark·(d₉₉ − min d).
    pub spread_e: f64,
    /// Full well, e⁻.
    pub full_well_e: f64,
    /// Blooming on.
    pub blooming: bool,
}

impl SensorBand {
    /// The band `row0..row0 + rows` of `det`'s frame. The detector's uniform background is
    /// sky + mean dark; B = sky·min g + dark·min d, with every term rounded to f32 as the GPU
    /// sees them.
    pub fn of_frame(
        det: &Detector,
        pattern: &FixedPattern,
        width: u32,
        row0: u32,
        rows: u32,
    ) -> Self {
        let r = |v: f64| f64::from(v as f32);
        let dark_e = r(det.dark_e);
        let sky_e = r(det.sky_e);
        Self {
            width,
            row0,
            rows,
            sky_e,
            dark_e,
            base_e: r(sky_e * pattern.gain_min + dark_e * pattern.dark_min),
            spread_e: r(
                sky_e * (pattern.gain_dark_p99.0 - pattern.gain_min).max(0.0)
                    + dark_e * (pattern.gain_dark_p99.1 - pattern.dark_min).max(0.0),
            ),
            full_well_e: r(det.full_well_e),
            blooming: det.defects.blooming,
        }
    }
}

/// The sensor pass over one band (`signal`: the band's star signal, row-major), in place: on
/// return `signal` holds r = λ − B (or −1 for a dead pixel). `deposits` are the frame's (global
/// index, each pixel once). Returns the charge lost off the band's ends by blooming.
///
/// In the GPU's order: the response per pixel (r = max(λ − B, 0) before cosmic rays), the
/// deposits added to live pixels, then the blooming walk down every column on λ = r + B. The GPU
/// walks only the columns holding a pixel above full well, from the first such row; elsewhere
/// the walk changes nothing, so the two agree.
pub fn apply(
    b: &SensorBand,
    pattern: &FixedPattern,
    deposits: &[(u32, f64)],
    signal: &mut [f64],
) -> f64 {
    let (w, rows) = (b.width as usize, b.rows as usize);
    assert_eq!(signal.len(), w * rows, "band size mismatch");
    let band_start = b.row0 as usize * w;
    let patch = &pattern.packed[band_start..band_start + w * rows];
    signal
        .par_iter_mut()
        .zip(patch.par_iter())
        .for_each(|(s, &word)| {
            let (g, d) = unpack(word);
            *s = if g == 0.0 {
                -1.0
            } else {
                (g * (*s + b.sky_e) + b.dark_e * d - b.base_e).max(0.0)
            };
        });
    for &(p, e) in deposits {
        let p = p as usize;
        if p >= band_start && p < band_start + w * rows && signal[p - band_start] >= 0.0 {
            signal[p - band_start] += e;
        }
    }
    if !b.blooming {
        return 0.0;
    }
    let fw = b.full_well_e;
    let columns: Vec<(Vec<f64>, f64)> = (0..w)
        .into_par_iter()
        .map(|c| {
            let mut out: Vec<f64> = (0..rows).map(|i| signal[i * w + c]).collect();
            let mut lost = 0.0;
            let mut carry = 0.0;
            for i in 0..rows {
                if out[i] < 0.0 {
                    continue;
                }
                let lambda = out[i] + b.base_e;
                let mut q = lambda + carry;
                carry = 0.0;
                if q > fw {
                    // The pixel's own excess splits; charge carried from above goes on down.
                    let own = (lambda - fw).max(0.0);
                    carry = q - fw - 0.5 * own;
                    q = fw;
                    let mut up = 0.5 * own;
                    let mut j = i;
                    while up > 0.0 && j > 0 {
                        j -= 1;
                        if out[j] < 0.0 {
                            continue;
                        }
                        let room = fw - (out[j] + b.base_e);
                        if room >= up {
                            out[j] += up;
                            up = 0.0;
                        } else if room > 0.0 {
                            out[j] += room;
                            up -= room;
                        }
                    }
                    lost += up;
                }
                out[i] = (q - b.base_e).max(0.0);
            }
            (out, lost + carry)
        })
        .collect();
    let mut lost = 0.0;
    for (c, (col, l)) in columns.into_iter().enumerate() {
        lost += l;
        for (i, v) in col.into_iter().enumerate() {
            signal[i * w + c] = v;
        }
    }
    lost
}

/// A source of charge for [`bloom_free_edges`]: a star's box [x0, y0, x1, y1] (inclusive), its
/// electrons, and for a Gaussian star its centre column and 1/(σ√2) (its columns' shares of
/// the flux); `None`: any column may hold all of it (the atlas PSF).
#[derive(Clone, Copy, Debug)]
pub struct ChargeSource {
    /// Box, px, inclusive.
    pub box_px: [i64; 4],
    /// Electrons.
    pub electrons_e: f64,
    /// (x, 1/(σ√2)) of a Gaussian star.
    pub gaussian: Option<(f64, f64)>,
}

/// Rows a bloom may reach, for splitting a frame into bands of rows: `allowed[e]` (e in
/// 0..=height) is false where a band ending above row e could cut a bloom in two, so that the
/// GPU, which walks each band's columns on their own, gives the whole frame's walk (the CPU
/// twin's, [`apply`]) exactly.
///
/// The bound, on segments of 16 rows of one column: a pixel's λ is at most
/// U = B + Q + D, B the segment's largest g·sky + dark·d, Q the electrons of every source
/// touching the segment times its share of the column (a Gaussian's erf difference, else 1)
/// times the largest g, D the segment's cosmic-ray deposits. A segment with U ≤ full well
/// cannot saturate. From one that can, at most its whole charge C = Q + D + 16·B leaves it, up
/// and down its column; a segment it crosses absorbs at least full well − U at each live pixel
/// (one that can saturate absorbs nothing and adds its own C), so the bloom ends where the
/// absorption adds up to C. No band may end inside that run of rows. Each source's run is
/// bounded as if it had the column's room to itself; where two runs meet, their segments are
/// forbidden edges already. The GPU's walk is f32, so the bound keeps a relative margin of
/// 1e-4 on full well (U must stay below fw·(1 − 1e-4) to count as unsaturating, and each
/// segment's room is taken 1e-4 smaller).
pub fn bloom_free_edges(
    band: &SensorBand,
    pattern: &FixedPattern,
    sources: &[ChargeSource],
    deposits: &[(u32, f64)],
    width: u32,
    height: u32,
) -> Vec<bool> {
    const T: usize = 16;
    let (w, h) = (width as usize, height as usize);
    let ty = h.div_ceil(T);
    let g_max = pattern.gain_dark_max.0;
    let fw = band.full_well_e;
    // Per segment (tile row tr, column c) at tr·w + c: background bound and live pixels.
    let seg: Vec<(f64, u32)> = (0..ty)
        .into_par_iter()
        .flat_map_iter(|tr| {
            let mut b = vec![(0.0f64, 0u32); w];
            for r in tr * T..((tr + 1) * T).min(h) {
                for (c, v) in b.iter_mut().enumerate() {
                    let (g, d) = unpack(pattern.packed[r * w + c]);
                    if g > 0.0 {
                        *v = (v.0.max(g * band.sky_e + band.dark_e * d), v.1 + 1);
                    }
                }
            }
            b
        })
        .collect();
    let mut q = vec![0.0f64; ty * w];
    for s in sources {
        let clip = |v: i64, n: usize| (v.max(0) as usize).min(n - 1);
        let (x0, x1) = (clip(s.box_px[0], w), clip(s.box_px[2], w));
        let (y0, y1) = (clip(s.box_px[1], h) / T, clip(s.box_px[3], h) / T);
        for c in x0..=x1 {
            let share = match s.gaussian {
                Some((x, k)) => {
                    let at = |e: f64| libm::erf((e - x) * k);
                    (0.5 * (at(c as f64 + 0.5) - at(c as f64 - 0.5))).clamp(0.0, 1.0)
                }
                None => 1.0,
            };
            for tr in y0..=y1 {
                q[tr * w + c] += g_max * s.electrons_e.max(0.0) * share;
            }
        }
    }
    for &(p, e) in deposits {
        let (c, r) = (p as usize % w, p as usize / w);
        q[(r / T) * w + c] += e.max(0.0);
    }
    let fw = fw * (1.0 - 1e-4);
    let cap = |i: usize| seg[i].0 + q[i];
    let charge = |i: usize| q[i] + T as f64 * seg[i].0;
    let room = |i: usize| f64::from(seg[i].1) * ((fw - cap(i)) * (1.0 - 1e-4)).max(0.0);
    // forbidden[e] for e in 1..h: rows e − 1 and e may share a bloom.
    let mut forbidden = vec![false; h + 1];
    for c in 0..w {
        for tr in 0..ty {
            let i = tr * w + c;
            if cap(i) <= fw || seg[i].1 == 0 {
                continue;
            }
            // The last tile row the bloom may reach in direction `dir`.
            let reach = |dir: i64| -> usize {
                let mut left = charge(i);
                let mut t = tr as i64;
                loop {
                    let next = t + dir;
                    if next < 0 || next >= ty as i64 {
                        return t as usize;
                    }
                    t = next;
                    let k = t as usize * w + c;
                    if cap(k) > fw {
                        left += charge(k);
                    } else {
                        left -= room(k);
                    }
                    if left <= 0.0 {
                        return t as usize;
                    }
                }
            };
            let top = reach(-1) * T;
            let bottom = ((reach(1) + 1) * T).min(h) - 1;
            for f in &mut forbidden[top + 1..=bottom] {
                *f = true;
            }
        }
    }
    forbidden.iter().map(|f| !f).collect()
}
