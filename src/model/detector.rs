//! The detector pass, CPU twin of `shaders/detector.wgsl`, in f64.
//!
//! Per pixel: λ = signal + background (e⁻); n ~ Poisson(λ); n ← min(n, full well);
//! e = n + σ_read·N(0, 1); ADU = clamp(round(e / gain + bias), 0, 2^bits − 1).
//!
//! Poisson sampling is exact in both regimes: inversion by sequential search for λ < 30, and
//! Hörmann's transformed rejection with squeeze (PTRS; W. Hörmann, "The transformed rejection
//! method for generating Poisson random variables", Insurance: Mathematics and Economics 12,
//! 1993) for λ ≥ 10. Draws are keyed by pixel pair (see [`crate::model::rng::Purpose`]) with
//! the same words as the GPU, so the two agree pixel for pixel except where f32 and f64 round
//! a comparison differently (rare; the tests bound how rare).

use rayon::prelude::*;

use crate::model::defects::Defects;
pub use crate::model::poisson::PTRS_MAX_ATTEMPTS;
use crate::model::poisson::{poisson_inversion, poisson_ptrs, PTRS_MIN_MEAN_E};
use crate::model::rng::{box_muller, draw, Counter, Purpose};
use crate::types::{
    DetectorParams, BACKGROUND_CDF_LEN, BACKGROUND_GUIDE_LEN, FLAG_READ_NOISE, FLAG_SHOT_NOISE,
    GUIDE_SEARCH, LADDER_GUIDE_LEN, MAX_BACKGROUND_TABLES,
};

/// The detector's settings, in physical units. [`Detector::params`] turns them into the GPU's
/// uniform block for one band.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detector {
    /// Sky (stray-light) background, e⁻ per pixel per exposure.
    pub sky_e: f64,
    /// Mean dark charge in this exposure at the detector's temperature, e⁻ per pixel.
    pub dark_e: f64,
    /// Exposure, s (the cosmic-ray count).
    pub exposure_s: f64,
    /// Pixel pitch, µm (the cosmic rays' area and track length).
    pub pixel_pitch_um: f64,
    /// Conversion gain, e⁻/ADU.
    pub gain_e_per_adu: f64,
    /// Bias, ADU.
    pub bias_adu: f64,
    /// Read noise σ, e⁻.
    pub read_noise_e: f64,
    /// Full-well capacity, e⁻.
    pub full_well_e: f64,
    /// ADC bits (1–16).
    pub bit_depth: u32,
    /// Poisson shot noise on.
    pub shot_noise: bool,
    /// Gaussian read noise on.
    pub read_noise: bool,
    /// The sensor's response and defects (`model::sensor`; `Defects::default()`: none),
    /// with the ADC's integral nonlinearity `adc_inl_adu`: a bow of that many ADU at
    /// mid-scale, 4·INL·x(1 − x) of the code fraction x.
    pub defects: Defects,
}

impl Detector {
    /// The uniform background B = sky + dark, e⁻ per pixel per exposure.
    pub fn background_e(&self) -> f64 {
        self.sky_e + self.dark_e
    }

    /// The uniform block of a band starting at global pixel `band_pixel0` (even).
    pub fn params(
        &self,
        seed: u64,
        frame: u32,
        width_px: u32,
        band_pixel0: u32,
        band_pixels: u32,
    ) -> DetectorParams {
        let mut flags = 0;
        if self.shot_noise {
            flags |= FLAG_SHOT_NOISE;
        }
        if self.read_noise {
            flags |= FLAG_READ_NOISE;
        }
        DetectorParams {
            band_pixel0,
            band_pixels,
            width_px,
            seed_lo: seed as u32,
            seed_hi: (seed >> 32) as u32,
            frame,
            flags,
            background_e: self.background_e() as f32,
            gain_e_per_adu: self.gain_e_per_adu as f32,
            bias_adu: self.bias_adu as f32,
            read_noise_e: self.read_noise_e as f32,
            full_well_e: self.full_well_e as f32,
            adc_max_adu: ((1u32 << self.bit_depth) - 1) as f32,
            adc_inl_adu: self.defects.adc_inl_adu as f32,
            inv_gain_adu_per_e: (1.0 / self.gain_e_per_adu) as f32,
            inv_adc_max: (1.0 / f64::from((1u32 << self.bit_depth) - 1)) as f32,
            tables: 1,
            ..Default::default()
        }
    }
}

/// Sets the background B that both twins draw from their tables, and the ladder of tables
/// B_j = B + j·δ (j < T ≤ [`MAX_BACKGROUND_TABLES`]) spanning `spread_e`, the spread of the
/// background pixels' excess over B (the sensor's fixed pattern; 0 without one: T = 1).
///
/// A pixel of excess s ≥ 0 draws Poisson(B_j) from table j = min(⌊s/δ⌋, T − 1) and
/// Poisson(s − j·δ) by inversion: the sum is Poisson(B + s) exactly, for any ladder. The
/// ladder only makes it faster: with one table, the sensor's residuals (~1–3 e⁻ under the
/// benchmark's PRNU, vignetting and DSNU) kept a group of GPU lanes searching while any one
/// of them was; with δ = spread/64 most residuals are a few hundredths of an electron and a
/// group's search mostly ends at once (BENCHMARKS.md). T stops where B_j's table would not
/// reach 1 (`background_cdf`).
pub fn set_background(p: &mut DetectorParams, background_e: f64, spread_e: f64) {
    p.background_e = background_e as f32;
    let b = f64::from(p.background_e);
    let (mut t, step) = if spread_e > 0.0 && spread_e.is_finite() {
        (
            MAX_BACKGROUND_TABLES as u32,
            (spread_e / MAX_BACKGROUND_TABLES as f64) as f32,
        )
    } else {
        (1, 0.0f32)
    };
    // A step too small to invert cleanly (an f32 reciprocal past 1e30) keeps one table.
    if step.is_nan() || step <= 1e-30 {
        t = 1;
    }
    while t > 1 && background_cdf(b + f64::from(t - 1) * f64::from(step)).is_none() {
        t -= 1;
    }
    p.tables = t;
    p.table_step_e = if t > 1 { step } else { 0.0 };
    p.inv_table_step = if t > 1 { 1.0 / step } else { 0.0 };
}

/// The ladder's tables, table j at j·[`BACKGROUND_CDF_LEN`] (`None`: B itself has no table).
pub fn background_tables(p: &DetectorParams) -> Option<Vec<f32>> {
    let b = f64::from(p.background_e);
    let mut v = background_cdf(b)?;
    for j in 1..p.tables.max(1) {
        v.extend(background_cdf(
            b + f64::from(j) * f64::from(p.table_step_e),
        )?);
    }
    Some(v)
}

/// The table j of a pixel of excess `s` and the rest s − j·δ it draws by inversion.
pub fn table_of(p: &DetectorParams, s: f64) -> (u32, f64) {
    let top = f64::from(p.tables.max(1) - 1);
    let j = (s * f64::from(p.inv_table_step)).floor().clamp(0.0, top);
    (j as u32, s - j * f64::from(p.table_step_e))
}

fn seed_of(p: &DetectorParams) -> u64 {
    u64::from(p.seed_lo) | (u64::from(p.seed_hi) << 32)
}

/// The Poisson CDF of mean `lambda` at k = 0…63 (f64, rounded to f32, padded with 2.0), or
/// `None` when the table would not reach 1 − 2⁻²⁴ (means above about 30) or the mean is zero. The
/// GPU searches it for the background's Poisson count; the CPU twin only asks whether it
/// exists (its inversion of the same mean is sequential, in f64).
pub fn background_cdf(lambda: f64) -> Option<Vec<f32>> {
    if lambda.is_nan() || lambda <= 0.0 {
        return None;
    }
    let mut v = Vec::with_capacity(BACKGROUND_CDF_LEN);
    let (mut p, mut c) = ((-lambda).exp(), 0.0);
    for k in 0..BACKGROUND_CDF_LEN {
        c += p;
        v.push(c as f32);
        p *= lambda / (k as f64 + 1.0);
    }
    // Every 23-bit uniform (at most 1 − 2⁻²⁴) must fall at or below some entry.
    if c < 1.0 - 1.0 / 16_777_216.0 {
        return None;
    }
    if let Some(last) = v.last_mut() {
        *last = 2.0;
    }
    Some(v)
}

/// The guide table of a background table `table` (C. Chen and H. Asau, "On generating random
/// variates from an empirical distribution", AIIE Transactions 6, 1974; L. Devroye,
/// *Non-Uniform Random Variate Generation*, 1986, §III.2.4), which the GPU's plain variant
/// searches instead of bisecting the table: one uniform gather a pixel where the bisection
/// made six (dependent), and lavapipe loads a gathered uniform lane by lane (BENCHMARKS.md).
///
/// The uniform of a pixel is u = (2m + 1)/2²² for its 21-bit word m (`uniform21`). Entry i
/// covers the words m with ⌊m/2⁹⌋ = i, i.e. u in [i/G, (i+1)/G), G = [`BACKGROUND_GUIDE_LEN`],
/// and holds, for k_i = the smallest k with table[k] ≥ i/G:
/// - bits 22–27: k_i. Every k < k_i has table[k] < i/G ≤ u, so the answer (the smallest k
///   with u ≤ table[k], [`table_lower_bound`]) is at least k_i;
/// - bits 0–21: T = ⌊table[k_i]·2²²⌋ when table[k_i] < (i+1)/G (a table value inside the
///   bucket), else 2²² − 1. Since 2m + 1 is an integer, u > table[k_i] ⟺ 2m + 1 > T, so with
///   one table value in the bucket the answer is k_i + [2m + 1 > T], and with none it is k_i;
/// - [`GUIDE_SEARCH`]: table[k_i + 1] < (i+1)/G too (two or more values inside, the tails
///   only): the search steps on from k_i through the table ([`guided_lower_bound`]).
///
/// Every comparison is exact (power-of-two fractions, integers below 2²⁴).
pub fn background_guide(table: &[f32]) -> Vec<u32> {
    guide_of(table, BACKGROUND_GUIDE_LEN)
}

/// The guides of a ladder of tables (`background_tables`, table j at j·64), one of
/// [`LADDER_GUIDE_LEN`] entries a table (table j's at j·64; 64 × 64 u32, the same 16 KiB of
/// uniforms), built as [`background_guide`]'s with buckets of 2¹⁵ words: the sensor
/// variant's search (a pixel's table from its excess). With 64 buckets more of them hold two
/// table values (~3 % of uniforms at 11 e⁻), but a search still gathers ~2 entries where the
/// bisection gathered six.
pub fn ladder_guides(tables: &[f32]) -> Vec<u32> {
    tables
        .chunks(BACKGROUND_CDF_LEN)
        .flat_map(|t| guide_of(t, LADDER_GUIDE_LEN))
        .collect()
}

/// The guide of `table` with `len` buckets (a power of two ≤ 2²¹).
fn guide_of(table: &[f32], len: usize) -> Vec<u32> {
    let g = len as f64;
    let mut k = 0usize;
    (0..len)
        .map(|i| {
            let (lo, hi) = (i as f64 / g, (i + 1) as f64 / g);
            while k + 1 < table.len() && f64::from(table[k]) < lo {
                k += 1;
            }
            let t = f64::from(table[k]);
            let threshold = if t < hi {
                (t * GUIDE_SCALE).floor() as u32
            } else {
                GUIDE_NONE
            };
            let search = k + 1 < table.len() && f64::from(table[k + 1]) < hi;
            threshold | (k as u32) << 22 | if search { GUIDE_SEARCH } else { 0 }
        })
        .collect()
}

/// 2²²: a 21-bit word m's uniform is (2m + 1)/2²².
const GUIDE_SCALE: f64 = 4_194_304.0;
/// A guide entry's threshold when no table value falls inside its bucket: 2²² − 1, which no
/// 2m + 1 exceeds.
const GUIDE_NONE: u32 = (1 << 22) - 1;

/// The count of `table`'s entries below `u`: the smallest k with u ≤ table[k] of a monotone
/// table, which the shader's guided search finds (and its 6-step bisection did before).
pub fn table_lower_bound(table: &[f32], u: f32) -> u32 {
    table.iter().filter(|&&c| u > c).count() as u32
}

/// The shader's guided search (`background_guided`, `shaders/detector.wgsl`), operation for
/// operation, for the 21-bit word `m` (its uniform `uniform21_f32(m)`) and a guide of any
/// power-of-two length (`background_guide`'s or one of `ladder_guides`).
pub fn guided_lower_bound(table: &[f32], guide: &[u32], m: u32) -> u32 {
    let shift = 21 - guide.len().trailing_zeros();
    let g = guide[(m >> shift) as usize];
    let mut k = (g >> 22) & 0x3F;
    if g & GUIDE_SEARCH != 0 {
        let u = uniform21_f32(m);
        while u > table[k as usize] {
            k += 1;
        }
    } else if 2 * m + 1 > g & GUIDE_NONE {
        k += 1;
    }
    k
}

/// A 21-bit word's uniform in f32, as the shader computes it (`uniform21`: exact).
pub fn uniform21_f32(m: u32) -> f32 {
    (m as f32 + 0.5) * (1.0 / 2_097_152.0)
}

/// A signal below this marks a dead pixel (the sensor pass writes −1): no charge.
pub const DEAD_BELOW_E: f64 = -0.5;

/// Shot noise of the `which`-th pixel (0 or 1) of global pair `pair`.
fn shot_noise(p: &DetectorParams, lambda: f64, u_inversion: f64, pair: u32, which: u32) -> f64 {
    if lambda <= 0.0 {
        return 0.0;
    }
    if lambda < PTRS_MIN_MEAN_E {
        return poisson_inversion(lambda, u_inversion);
    }
    let seed = seed_of(p);
    let purpose = if which == 0 {
        Purpose::Ptrs0
    } else {
        Purpose::Ptrs1
    };
    let mut words = [0u32; 4];
    poisson_ptrs(lambda, |attempt| {
        if attempt % 2 == 0 {
            let counter = Counter::new(purpose, pair)
                .with_frame(p.frame)
                .with_draw(attempt / 2);
            words = draw(seed, counter);
            (words[0], words[1])
        } else {
            (words[2], words[3])
        }
    })
}

/// One pixel: its signal, its inversion and residual uniform words, its read-noise deviate,
/// its column's bias offset.
struct PixelDraw {
    signal_e: f64,
    u_inversion: f64,
    u_residual: f64,
    z: f64,
    column_offset_adu: f64,
}

/// How the pair's counts are drawn: `ptrs` (some pixel of the pair has λ ≥ 30: PTRS above 30,
/// plain inversion below), `table` (the background is tabulated: Poisson(B) + Poisson(s)).
#[derive(Clone, Copy)]
struct PairMode {
    ptrs: bool,
    table: bool,
}

fn digitise_pixel(p: &DetectorParams, px: PixelDraw, pair: u32, which: u32, mode: PairMode) -> u16 {
    let b = f64::from(p.background_e);
    let lambda = px.signal_e.max(0.0) + b;
    let mut n = lambda;
    if p.flags & FLAG_SHOT_NOISE != 0 {
        n = if !mode.ptrs && mode.table {
            let (j, rest) = table_of(p, px.signal_e);
            let bj = b + f64::from(j) * f64::from(p.table_step_e);
            let mut k = poisson_inversion(bj, px.u_inversion);
            if rest > 0.0 {
                k += poisson_inversion(rest, px.u_residual);
            }
            k
        } else {
            shot_noise(p, lambda, px.u_inversion, pair, which)
        };
    }
    if px.signal_e < DEAD_BELOW_E {
        n = 0.0;
    }
    n = n.min(f64::from(p.full_well_e));
    let mut e = n;
    if p.flags & FLAG_READ_NOISE != 0 {
        e += f64::from(p.read_noise_e) * px.z;
    }
    let mut v = e / f64::from(p.gain_e_per_adu) + f64::from(p.bias_adu) + px.column_offset_adu;
    let max = f64::from(p.adc_max_adu);
    let x = (v / max).clamp(0.0, 1.0);
    v += 4.0 * f64::from(p.adc_inl_adu) * x * (1.0 - x);
    (v + 0.5).floor().clamp(0.0, max) as u16
}

/// A 21-bit field → uniform on (0, 1).
fn uniform21(k: u32) -> f64 {
    (f64::from(k) + 0.5) / 2_097_152.0
}

/// The pair draw's 128 bits as six 21-bit uniforms: the top 21 bits of words 0–3 (inversion
/// uniforms of pixels 0 and 1, then the Box–Muller pair), then the low 11 + 10 bits of words
/// 0 and 1 and of words 2 and 3 (the residual-inversion uniforms of pixels 0 and 1).
pub fn pair_uniforms(w: [u32; 4]) -> [f64; 6] {
    [
        uniform21(w[0] >> 11),
        uniform21(w[1] >> 11),
        uniform21(w[2] >> 11),
        uniform21(w[3] >> 11),
        uniform21((w[0] & 0x7FF) | ((w[1] & 0x3FF) << 11)),
        uniform21((w[2] & 0x7FF) | ((w[3] & 0x3FF) << 11)),
    ]
}

/// Digitises a band: `expected_e` holds the band's pixels (`p.band_pixels` of them, starting at
/// global pixel `p.band_pixel0`); `column_offset_adu` the frame's per-column bias offsets
/// (empty: none); returns one ADU code per pixel.
pub fn digitise(p: &DetectorParams, expected_e: &[f64], column_offset_adu: &[f32]) -> Vec<u16> {
    assert_eq!(
        expected_e.len(),
        p.band_pixels as usize,
        "band size mismatch"
    );
    assert!(
        p.band_pixel0.is_multiple_of(2),
        "bands start on a pixel pair"
    );
    let seed = seed_of(p);
    let table = background_cdf(f64::from(p.background_e)).is_some();
    let shot = p.flags & FLAG_SHOT_NOISE != 0;
    let b = f64::from(p.background_e);
    let col_off = |i: usize| -> f64 {
        let c = (p.band_pixel0 as usize + i) % p.width_px.max(1) as usize;
        column_offset_adu.get(c).map_or(0.0, |&v| f64::from(v))
    };
    let mut out = vec![0u16; expected_e.len()];
    out.par_chunks_mut(2)
        .zip(expected_e.par_chunks(2))
        .enumerate()
        .for_each(|(local, (o, e))| {
            let pair = p.band_pixel0 / 2 + local as u32;
            // One draw serves the pair: six 21-bit uniforms (`pair_uniforms`).
            let counter = Counter::new(Purpose::PixelPair, pair).with_frame(p.frame);
            let w = draw(seed, counter);
            let lambda_max = e.iter().fold(0.0f64, |m, &s| m.max(s.max(0.0) + b));
            let mode = PairMode {
                ptrs: shot && lambda_max >= PTRS_MIN_MEAN_E,
                table,
            };
            let u = pair_uniforms(w);
            let mut z = (0.0, 0.0);
            if p.flags & FLAG_READ_NOISE != 0 {
                z = box_muller(u[2], u[3]);
            }
            o[0] = digitise_pixel(
                p,
                PixelDraw {
                    signal_e: e[0],
                    u_inversion: u[0],
                    u_residual: u[4],
                    z: z.0,
                    column_offset_adu: col_off(2 * local),
                },
                pair,
                0,
                mode,
            );
            if e.len() > 1 {
                o[1] = digitise_pixel(
                    p,
                    PixelDraw {
                        signal_e: e[1],
                        u_inversion: u[1],
                        u_residual: u[5],
                        z: z.1,
                        column_offset_adu: col_off(2 * local + 1),
                    },
                    pair,
                    1,
                    mode,
                );
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet() -> Detector {
        Detector {
            defects: Defects::default(),
            sky_e: 0.0,
            dark_e: 0.0,
            exposure_s: 1.0,
            pixel_pitch_um: 10.0,
            gain_e_per_adu: 2.0,
            bias_adu: 100.0,
            read_noise_e: 0.0,
            full_well_e: 1000.0,
            bit_depth: 12,
            shot_noise: false,
            read_noise: false,
        }
    }

    #[test]
    fn the_ladder_guides_find_the_bisections_count_for_every_uniform() {
        // A sensor's ladder: the default detector's 11 e⁻ background and a 6 e⁻ spread, 64
        // tables; each table's 64-bucket guide against the bisection for all 2²¹ words.
        let mut p = Detector {
            sky_e: 7.0,
            dark_e: 4.0,
            ..quiet()
        }
        .params(1, 0, 4, 0, 4);
        set_background(&mut p, 11.0, 6.0);
        assert_eq!(p.tables as usize, MAX_BACKGROUND_TABLES);
        let tables = background_tables(&p).unwrap();
        let guides = ladder_guides(&tables);
        assert_eq!(guides.len(), MAX_BACKGROUND_TABLES * LADDER_GUIDE_LEN);
        for (t, guide) in tables
            .chunks(BACKGROUND_CDF_LEN)
            .zip(guides.chunks(LADDER_GUIDE_LEN))
        {
            for m in 0..1u32 << 21 {
                assert_eq!(
                    guided_lower_bound(t, guide, m),
                    table_lower_bound(t, uniform21_f32(m)),
                    "m {m}"
                );
            }
        }
        // Self-test: table 40's guide serving table 0 gets uniforms wrong.
        let (t0, g40) = (
            &tables[..BACKGROUND_CDF_LEN],
            &guides[40 * LADDER_GUIDE_LEN..][..LADDER_GUIDE_LEN],
        );
        let wrong = (0..1u32 << 21)
            .filter(|&m| guided_lower_bound(t0, g40, m) != table_lower_bound(t0, uniform21_f32(m)))
            .count();
        assert!(wrong > 0);
    }

    #[test]
    fn the_guided_search_finds_the_bisections_count_for_every_uniform() {
        // Means across the tables' range (the table stops existing near 30 e⁻), each searched
        // for all 2²¹ words the shader can draw: exactly the bisection's count, or the frames
        // would change.
        for lambda in [0.013, 0.4, 1.0, 2.7, 6.5, 11.0, 17.3, 24.0, 29.5] {
            let t = background_cdf(lambda).unwrap();
            let guide = background_guide(&t);
            assert_eq!(guide.len(), BACKGROUND_GUIDE_LEN);
            let searching = guide.iter().filter(|&&g| g & GUIDE_SEARCH != 0).count();
            assert!(searching < 16, "λ {lambda}: {searching} buckets search");
            let bisect = |m: u32| table_lower_bound(&t, uniform21_f32(m));
            for m in 0..1u32 << 21 {
                assert_eq!(
                    guided_lower_bound(&t, &guide, m),
                    bisect(m),
                    "λ {lambda}, m {m}"
                );
            }
            // Self-tests: a guide whose entries never search, or whose thresholds are two
            // higher (one would miss when no odd 2m + 1 lies between), gets uniforms wrong.
            let raised = |g: u32| match g & GUIDE_NONE {
                GUIDE_NONE => g,
                t => (g & !GUIDE_NONE) | (t + 2).min(GUIDE_NONE),
            };
            for broken in [
                guide.iter().map(|g| g & !GUIDE_SEARCH).collect::<Vec<_>>(),
                guide.iter().map(|&g| raised(g)).collect(),
            ] {
                let wrong = (0..1u32 << 21)
                    .filter(|&m| guided_lower_bound(&t, &broken, m) != bisect(m))
                    .count();
                assert!(
                    wrong > 0,
                    "λ {lambda}: a broken guide passed ({searching} searching)"
                );
            }
        }
    }

    #[test]
    fn noiseless_transfer_rounds_clips_and_saturates() {
        let d = quiet();
        let p = d.params(1, 0, 5, 0, 5);
        // 10 e⁻ / 2 + 100 = 105; 3 e⁻ → 101.5 rounds up to 102; full well clips 5000 e⁻ to 1000
        // e⁻ → 600; negative signal counts as none → bias.
        let out = digitise(&p, &[10.0, 3.0, 5000.0, -7.0, 0.0], &[]);
        assert_eq!(out, vec![105, 102, 600, 100, 100]);
        let hot = Detector {
            full_well_e: 1e6,
            bit_depth: 8,
            ..d
        };
        assert_eq!(
            digitise(&hot.params(1, 0, 1, 0, 1), &[1e5], &[]),
            vec![255],
            "ADC saturates at 2^8 − 1"
        );
    }

    /// The ladder of background tables draws Poisson(B + s) for every excess s: over 200,000
    /// pixels each, the counts' mean and variance equal B + s within 5σ of their sampling
    /// error (mean σ ≈ 0.007, variance σ ≈ 0.03 at λ ≈ 10). A ladder that drew from table j
    /// without adding j·δ to its mean would be off by j·δ (≥ 0.047 here, 7σ: the mutation was
    /// checked to fail), and the cases span table 1 (s = 0.05, δ = 3/64), a middle one and past
    /// the last.
    #[test]
    fn the_ladder_of_background_tables_draws_poisson_of_the_whole_mean() {
        let d = Detector {
            gain_e_per_adu: 1.0,
            bias_adu: 0.0,
            full_well_e: 1e6,
            bit_depth: 16,
            shot_noise: true,
            ..quiet()
        };
        let n = 200_000u32;
        let (b, spread) = (9.0, 3.0);
        for (k, s) in [0.05, 1.37, 2.9, 7.5].into_iter().enumerate() {
            let mut p = d.params(11 + k as u64, 0, n, 0, n);
            set_background(&mut p, b, spread);
            assert_eq!(p.tables as usize, MAX_BACKGROUND_TABLES);
            let (j, rest) = table_of(&p, s);
            let step = f64::from(p.table_step_e);
            assert!(
                rest >= 0.0 && (rest < step || j + 1 == p.tables),
                "{j} {rest}"
            );
            assert!((rest + f64::from(j) * step - s).abs() < 1e-12);
            if s > 0.1 {
                assert!(j > 0, "s = {s} stays in table 0");
            }
            let out = digitise(&p, &vec![s; n as usize], &[]);
            let m = out.iter().map(|&v| f64::from(v)).sum::<f64>() / f64::from(n);
            let var =
                out.iter().map(|&v| (f64::from(v) - m).powi(2)).sum::<f64>() / f64::from(n - 1);
            let lambda = f64::from(p.background_e) + s;
            let (sm, sv) = (
                (lambda / f64::from(n)).sqrt(),
                ((lambda + 2.0 * lambda * lambda) / f64::from(n)).sqrt(),
            );
            assert!(
                (m - lambda).abs() < 5.0 * sm,
                "s = {s}: mean {m}, want {lambda}"
            );
            assert!(
                (var - lambda).abs() < 5.0 * sv,
                "s = {s}: variance {var}, want {lambda}"
            );
        }
        // No spread: one table.
        let mut p = d.params(1, 0, 2, 0, 2);
        set_background(&mut p, b, 0.0);
        assert_eq!((p.tables, p.table_step_e), (1, 0.0));
        assert_eq!(table_of(&p, 2.5), (0, 2.5));
        // A background whose higher tables would not reach 1 keeps fewer of them.
        set_background(&mut p, 20.0, 30.0);
        assert!(p.tables > 1 && (p.tables as usize) < MAX_BACKGROUND_TABLES);
        assert!(background_tables(&p).is_some());
    }

    #[test]
    fn inversion_matches_the_cdf() {
        // u just below P(K ≤ 2) for λ = 1.5 gives 2, just above gives 3.
        let l: f64 = 1.5;
        let cdf2 = (-l).exp() * (1.0 + l + l * l / 2.0);
        assert_eq!(poisson_inversion(l, cdf2 - 1e-9), 2.0);
        assert_eq!(poisson_inversion(l, cdf2 + 1e-9), 3.0);
    }
}
