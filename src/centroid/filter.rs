//! The matched filter of detection and its noise: the significance image
//! S = (r ⊗ K) / σ(r ⊗ K), where r is the frame minus the background level and K the PSF's
//! expected pixel values for a star at a pixel's centre (a pixel-integrated Gaussian of the
//! expected width, separable: K = k ⊗ k).
//!
//! For white pixel noise of σₙ the filtered noise is σₙ·‖K‖₂ = σₙ·Σkᵢ², so S has unit variance
//! wherever the noise map is right and a threshold of `k` on S is a threshold at k standard
//! deviations of the filtered noise, whatever the PSF width: a pixel of pure noise exceeds it
//! with probability Q(k) = P(Z > k). For a star of flux F the filtered value at the pixel
//! (a, b) is F·(Σᵢ k_{i−a} pᵢ)(Σⱼ k_{j−b} pⱼ), p the star's pixel shares; when the PSF is the
//! filter's (matched), S at the star's pixel is the sky-limited PSF-fit SNR F·‖P‖₂/σₙ (North,
//! 1943; for astronomical detection e.g. Irwin, MNRAS 214, 575, 1985; SExtractor's FILTER step,
//! Bertin & Arnouts 1996, which however thresholds the filtered image at the unfiltered σ).
//!
//! Edges: pixels outside the frame count as zero and leave the kernel's norm too, so S keeps unit
//! variance up to the border. Missing pixels (NaN, ±∞) count as zero. A pixel far below the sky
//! (a dead pixel or column reads 0 ADU, hundreds of σ down) would drag the filtered image of a
//! star beside it under the threshold; r is therefore clipped from below at
//! −[`NEGATIVE_CLIP_SIGMA`]·σₙ, which changes pure noise with probability Q(5) ≈ 3e-7 a pixel.

use crate::centroid::background::BackgroundMap;
use crate::centroid::fit::gaussian_1d;
use crate::centroid::image::{Image, Pixel};

/// The filter's σ when the PSF's is not known, px: FWHM 2.35 px, a well-sampled star camera's
/// PSF (an assumption; SExtractor's default `default.conv` is a 3×3 kernel of FWHM 2 px). For a
/// Gaussian PSF of σ the filter keeps 2σσ_f/(σ² + σ_f²) of the matched SNR: 0.8 at σ = 0.5 or
/// 2 px.
pub const DEFAULT_FILTER_SIGMA_PX: f64 = 1.0;

/// Residuals below −this·σₙ are clipped (see the module's doc).
pub const NEGATIVE_CLIP_SIGMA: f32 = 5.0;

/// A separable matched filter: `taps` (2R + 1, summing to 1) along each axis.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchedFilter {
    sigma_px: f64,
    taps: Vec<f32>,
}

impl MatchedFilter {
    /// The pixel-integrated Gaussian of width `sigma_px` (0.1–64 px), truncated at R = ⌈2σ⌉ px
    /// (at least 1): at σ = 1 px the taps beyond hold 1.2 % of the 1-D weight and 3e-4 of its
    /// squared norm, so the truncated filter keeps all but ~1.4e-4 of the matched SNR, while the
    /// noise normalisation, from the taps kept, stays exact. 5 taps instead of ⌈3σ⌉'s 7 cut the
    /// detection step 35 → 29–31 ms (2048², two threads, interleaved on 2026-12-17).
    pub fn gaussian(sigma_px: f64) -> Self {
        let r = (2.0 * sigma_px).ceil().max(1.0) as i64;
        let raw: Vec<f64> = (-r..=r)
            .map(|i| gaussian_1d(i as f64, sigma_px)[0])
            .collect();
        let sum: f64 = raw.iter().sum();
        Self {
            sigma_px,
            taps: raw.iter().map(|v| (v / sum) as f32).collect(),
        }
    }

    /// The filter's σ, px.
    pub fn sigma_px(&self) -> f64 {
        self.sigma_px
    }

    /// Half-width R, px.
    pub fn radius(&self) -> usize {
        self.taps.len() / 2
    }

    /// The 1-D taps k₋R … k_R.
    pub fn taps(&self) -> &[f32] {
        &self.taps
    }

    /// Σ k² over the taps that land inside `0..n` for each position of `0..n`, square-rooted:
    /// the 1-D factor of the filtered noise.
    fn norms(&self, n: usize) -> Vec<f32> {
        let r = self.radius() as i64;
        (0..n as i64)
            .map(|p| {
                let s: f64 = self
                    .taps
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| {
                        let q = p + *i as i64 - r;
                        q >= 0 && q < n as i64
                    })
                    .map(|(_, &k)| f64::from(k).powi(2))
                    .sum();
                s.sqrt() as f32
            })
            .collect()
    }

    /// The per-column and per-row noise factors of a `width` × `height` frame, for
    /// [`Self::for_each_row`] (computed once a frame).
    pub fn edge_norms(&self, width: usize, height: usize) -> EdgeNorms {
        EdgeNorms {
            x: self.norms(width),
            y: self.norms(height),
        }
    }

    /// Calls `each(y, s)` with the significance row `s` of every row `y` of `y0..y1`, in order.
    ///
    /// On x86-64 CPUs with AVX2 the same loops run compiled for AVX2 (8 lanes instead of SSE2's
    /// 4), chosen at run time; without FMA, so each lane's multiplies and adds round as the
    /// SSE2 build's do and the two give the same bits.
    pub fn for_each_row<T: Pixel>(
        &self,
        img: &Image<T>,
        bg: &BackgroundMap,
        norms: &EdgeNorms,
        y0: usize,
        y1: usize,
        each: impl FnMut(usize, &[f32]),
    ) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            unsafe { self.for_each_row_avx2(img, bg, norms, y0, y1, each) };
            return;
        }
        self.rows(img, bg, norms, y0, y1, each);
    }

    /// [`Self::rows`] compiled for AVX2.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn for_each_row_avx2<T: Pixel>(
        &self,
        img: &Image<T>,
        bg: &BackgroundMap,
        norms: &EdgeNorms,
        y0: usize,
        y1: usize,
        each: impl FnMut(usize, &[f32]),
    ) {
        self.rows(img, bg, norms, y0, y1, each);
    }

    /// The body of [`Self::for_each_row`]: every loop over a row indexes slices of one length,
    /// so that each vectorises. The rows filtered horizontally and their noise rows live in a
    /// ring of 2R + 1 (row y in slot y mod 2R + 1): each output row needs the 2R + 1 around it,
    /// and the ring (80 KB for a 2048-px row at R = 2) stays in the core's cache where a band's
    /// rows did not.
    #[inline(always)]
    fn rows<T: Pixel>(
        &self,
        img: &Image<T>,
        bg: &BackgroundMap,
        norms: &EdgeNorms,
        y0: usize,
        y1: usize,
        mut each: impl FnMut(usize, &[f32]),
    ) {
        let (w, h) = (img.width(), img.height());
        let r = self.radius();
        let n = self.taps.len();
        let mut hor = vec![0f32; n * w];
        let mut noise_ring = vec![0f32; n * w];
        let mut level = vec![0f32; w];
        // `pad` holds a row's residuals with R zeros each side.
        let mut pad = vec![0f32; w + 2 * r];
        let mut s = vec![0f32; w];
        let mut next = y0.saturating_sub(r);
        for y in y0..y1 {
            // Horizontal pass of the rows up to y + R not yet filtered.
            while next < (y + r + 1).min(h) {
                let slot = next % n;
                let noise = &mut noise_ring[slot * w..(slot + 1) * w];
                bg.row_into(next, &mut level, noise);
                let (src, level, noise) = (&img.row(next)[..w], &level[..w], &noise[..w]);
                let inner = &mut pad[r..r + w];
                for x in 0..w {
                    let d = src[x].value() - level[x];
                    // Branch-free: NaN and ±∞ (|d| not below ∞) count as zero.
                    inner[x] = if d.abs() < f32::INFINITY {
                        d.max(-NEGATIVE_CLIP_SIGMA * noise[x])
                    } else {
                        0.0
                    };
                }
                let out = &mut hor[slot * w..(slot + 1) * w];
                let taps: Vec<&[f32]> = (0..n).map(|i| &pad[i..i + w]).collect();
                weighted_sum(&self.taps, &taps, out);
                next += 1;
            }
            // Vertical pass (the rows inside the frame) and the noise normalisation.
            let (j0, j1) = (r.saturating_sub(y), n.min(h + r - y));
            let src: Vec<&[f32]> = (j0..j1)
                .map(|j| {
                    let slot = (y + j - r) % n;
                    &hor[slot * w..(slot + 1) * w]
                })
                .collect();
            weighted_sum(&self.taps[j0..j1], &src, &mut s);
            let slot = y % n;
            let (noise, nx, fy) = (
                &noise_ring[slot * w..(slot + 1) * w],
                &norms.x[..w],
                norms.y[y],
            );
            for x in 0..w {
                s[x] /= noise[x] * nx[x] * fy;
            }
            each(y, &s);
        }
    }
}

/// out[x] = Σᵢ kᵢ·rowsᵢ[x], accumulated from 0 in the order of i (the same roundings as adding
/// one term at a time over the whole row), in one pass: for the common tap counts the terms
/// are summed in registers, one store a pixel instead of one read-modify-write a tap.
#[inline(always)]
fn weighted_sum(k: &[f32], rows: &[&[f32]], out: &mut [f32]) {
    match (k.len(), rows.len()) {
        (3, 3) => weighted_sum_n::<3>(k, rows, out),
        (5, 5) => weighted_sum_n::<5>(k, rows, out),
        (7, 7) => weighted_sum_n::<7>(k, rows, out),
        (9, 9) => weighted_sum_n::<9>(k, rows, out),
        _ => {
            out.fill(0.0);
            for (&k, row) in k.iter().zip(rows) {
                let row = &row[..out.len()];
                for (o, &v) in out.iter_mut().zip(row) {
                    *o += k * v;
                }
            }
        }
    }
}

#[inline(always)]
fn weighted_sum_n<const N: usize>(k: &[f32], rows: &[&[f32]], out: &mut [f32]) {
    let w = out.len();
    let k: [f32; N] = k.try_into().expect("N taps");
    let rows: [&[f32]; N] = std::array::from_fn(|i| &rows[i][..w]);
    for x in 0..w {
        let mut acc = 0.0f32;
        for i in 0..N {
            acc += k[i] * rows[i][x];
        }
        out[x] = acc;
    }
}

/// The noise factors √(Σ k²) of the taps inside the frame, per column and per row.
#[derive(Clone, Debug)]
pub struct EdgeNorms {
    x: Vec<f32>,
    y: Vec<f32>,
}

impl MatchedFilter {
    /// The significance over the `bw` × `bh` box at (`bx0`, `by0`), row-major, in f64: the
    /// sums of [`Self::for_each_row`] with the background's level and noise at the box's centre
    /// (over the whole frame of a uniform background: the row passes' f64 twin, in the tests).
    #[expect(clippy::too_many_arguments, reason = "a box and the frame's norms")]
    pub fn window<T: Pixel>(
        &self,
        img: &Image<T>,
        bg: &BackgroundMap,
        norms: &EdgeNorms,
        bx0: usize,
        by0: usize,
        bw: usize,
        bh: usize,
    ) -> Vec<f64> {
        let (w, h) = (img.width() as i64, img.height() as i64);
        let r = self.radius() as i64;
        let taps: Vec<f64> = self.taps.iter().map(|&t| f64::from(t)).collect();
        let (nx, ny) = (&norms.x, &norms.y);
        // Residuals over the box and its margins (zero outside the frame).
        let (ew, eh) = (bw + 2 * r as usize, bh + 2 * r as usize);
        let (ex0, ey0) = (bx0 as i64 - r, by0 as i64 - r);
        let mut res = vec![0.0f64; ew * eh];
        let (l, n) = bg.at(
            bx0 as f64 + 0.5 * (bw as f64 - 1.0),
            by0 as f64 + 0.5 * (bh as f64 - 1.0),
        );
        for j in 0..eh {
            let y = ey0 + j as i64;
            if y < 0 || y >= h {
                continue;
            }
            for i in 0..ew {
                let x = ex0 + i as i64;
                if x < 0 || x >= w {
                    continue;
                }
                let d = f64::from(img.get(x as usize, y as usize)) - l;
                res[j * ew + i] = if d.is_finite() {
                    d.max(-f64::from(NEGATIVE_CLIP_SIGMA) * n)
                } else {
                    0.0
                };
            }
        }
        // Horizontal, then vertical, then the noise.
        let mut hor = vec![0.0f64; bw * eh];
        for j in 0..eh {
            for i in 0..bw {
                hor[j * bw + i] = taps
                    .iter()
                    .enumerate()
                    .map(|(t, k)| k * res[j * ew + i + t])
                    .sum();
            }
        }
        let mut out = vec![0.0f64; bw * bh];
        for j in 0..bh {
            for i in 0..bw {
                let f: f64 = taps
                    .iter()
                    .enumerate()
                    .map(|(t, k)| k * hor[(j + t) * bw + i])
                    .sum();
                let (x, y) = (bx0 + i, by0 + j);
                out[j * bw + i] = f / (n * f64::from(nx[x]) * f64::from(ny[y]));
            }
        }
        out
    }
}

/// The whole significance image (row-major), for tests and diagnostics.
pub fn significance_map<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    filter: &MatchedFilter,
) -> Vec<f32> {
    let w = img.width();
    let mut out = vec![0f32; w * img.height()];
    let norms = filter.edge_norms(w, img.height());
    filter.for_each_row(img, bg, &norms, 0, img.height(), |y, s| {
        out[y * w..(y + 1) * w].copy_from_slice(s)
    });
    out
}

/// Q(k) = P(Z > k) of a standard normal.
pub fn normal_tail(k: f64) -> f64 {
    0.5 * libm::erfc(k / std::f64::consts::SQRT_2)
}

/// The probability that the filtered image exceeds the threshold `k` at one of the two best of
/// the 3×3 pixels around a Gaussian star of `flux_adu` and width `psf_sigma_px` at sub-pixel
/// phase `phase_px` (offsets from its pixel's centre), over a sky of noise `sky_sigma_adu`;
/// `gain` (e⁻/ADU) adds the star's own shot noise to the filtered noise.
///
/// The filtered values at pixels (a, b) and (a′, b′) are jointly Gaussian, with means
/// F·Aₐ·B_b and covariance σₙ²·Cₐₐ′·D_bb′ + (F/g)·A⁽²⁾ₐₐ′·B⁽²⁾_bb′, where along x
/// Aₐ = Σᵢ k_{i−a} pᵢ, Cₐₐ′ = Σᵢ k_{i−a} k_{i−a′} and A⁽²⁾ₐₐ′ = Σᵢ k_{i−a} k_{i−a′} pᵢ (pᵢ the star's
/// pixel-integrated shares), and the same along y. The two pixels most likely to exceed the
/// threshold k·σₙ·Σk² give P(X₁ > t₁ ∪ X₂ > t₂) = 1 − Φ₂(−z₁, −z₂; ρ) exactly (the bivariate
/// normal by quadrature); the seven others, less likely and correlated with them, add a
/// little more, so this is a close lower bound of the star's detection probability.
pub fn detection_probability(
    filter: &MatchedFilter,
    flux_adu: f64,
    psf_sigma_px: f64,
    phase_px: [f64; 2],
    sky_sigma_adu: f64,
    gain: Option<f64>,
    k: f64,
) -> f64 {
    let taps: Vec<f64> = filter.taps.iter().map(|&t| f64::from(t)).collect();
    let r = filter.radius() as i64;
    let norm2: f64 = taps.iter().map(|t| t * t).sum();
    let tap = |i: i64| -> f64 {
        let j = i + r;
        if j < 0 || j >= taps.len() as i64 {
            0.0
        } else {
            taps[j as usize]
        }
    };
    // Per axis: A[a], C[a][a′], A2[a][a′] for a, a′ ∈ {−1, 0, 1}.
    struct Axis {
        a: [f64; 3],
        c: [[f64; 3]; 3],
        a2: [[f64; 3]; 3],
    }
    let axis = |phase: f64| -> Axis {
        let mut ax = Axis {
            a: [0.0; 3],
            c: [[0.0; 3]; 3],
            a2: [[0.0; 3]; 3],
        };
        for i in -(r + 2)..=(r + 2) {
            let p = gaussian_1d(i as f64 - phase, psf_sigma_px)[0];
            for a in 0..3 {
                let ka = tap(i - (a as i64 - 1));
                ax.a[a] += ka * p;
                for b in 0..3 {
                    let kb = tap(i - (b as i64 - 1));
                    ax.c[a][b] += ka * kb;
                    ax.a2[a][b] += ka * kb * p;
                }
            }
        }
        ax
    };
    let (ax, ay) = (axis(phase_px[0]), axis(phase_px[1]));
    let shot = gain.map_or(0.0, |g| flux_adu / g);
    let cov = |(a, b): (usize, usize), (c, d): (usize, usize)| {
        sky_sigma_adu.powi(2) * ax.c[a][c] * ay.c[b][d] + shot * ax.a2[a][c] * ay.a2[b][d]
    };
    let thr = k * sky_sigma_adu * norm2;
    let mut z: Vec<(f64, (usize, usize))> = (0..9)
        .map(|i| {
            let px = (i % 3, i / 3);
            let mean = flux_adu * ax.a[px.0] * ay.a[px.1];
            ((mean - thr) / cov(px, px).sqrt(), px)
        })
        .collect();
    z.sort_by(|a, b| b.0.total_cmp(&a.0));
    let ((z1, p1), (z2, p2)) = (z[0], z[1]);
    let rho = cov(p1, p2) / (cov(p1, p1) * cov(p2, p2)).sqrt();
    1.0 - bivariate_normal_cdf(-z1, -z2, rho)
}

/// Φ₂(h, k; ρ) = P(X ≤ h, Y ≤ k) of two standard normals of correlation ρ (|ρ| < 1), as
/// ∫_{−∞}^{h} φ(x)·Φ((k − ρx)/√(1 − ρ²)) dx by Simpson's rule over [−9, h] (400 intervals:
/// the integrand is smooth on the scale of 1, the error ≪ 1e-6).
pub fn bivariate_normal_cdf(h: f64, k: f64, rho: f64) -> f64 {
    let lo = -9.0f64;
    if h <= lo {
        return 0.0;
    }
    let s = (1.0 - rho * rho).max(1e-12).sqrt();
    let f = |x: f64| {
        (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
            * (1.0 - normal_tail((k - rho * x) / s))
    };
    let n = 400;
    let dx = (h - lo) / n as f64;
    let mut sum = f(lo) + f(h);
    for i in 1..n {
        sum += f(lo + i as f64 * dx) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    sum * dx / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::rng::{draw, normals, Counter, Purpose};
    use crate::model::star::{render_expected, StarOnDetector};

    fn noise_frame(w: usize, h: usize, sigma: f32, seed: u64) -> Vec<f32> {
        (0..w * h)
            .map(|i| {
                let r = draw(seed, Counter::new(Purpose::Scene, i as u32).with_draw(5));
                100.0 + sigma * normals(r[0], r[1]).0 as f32
            })
            .collect()
    }

    /// The row passes (f32, in registers for 3–9 taps, compiled for AVX2 where the CPU has it)
    /// against the f64 window twin over the whole frame, for every tap count the sums
    /// specialise and one they do not, with missing pixels and a dead one; and the dispatched
    /// path against the baseline build's, bit for bit.
    #[test]
    fn the_row_passes_match_the_f64_twin_and_the_baseline_build() {
        let (w, h) = (97, 61);
        let mut d = noise_frame(w, h, 3.0, 11);
        // A bright star, two missing pixels and a dead one (clipped from below).
        d[30 * w + 40] += 4000.0;
        d[30 * w + 41] += 1500.0;
        d[5 * w + 7] = f32::NAN;
        d[50 * w + 90] = f32::INFINITY;
        d[20 * w + 60] = 0.0;
        let img = Image::new(w, h, &d).unwrap();
        let bg = BackgroundMap::uniform(w, h, 100.0, 3.0);
        for sigma in [0.5, 1.0, 1.5, 2.0, 2.5] {
            let f = MatchedFilter::gaussian(sigma);
            let norms = f.edge_norms(w, h);
            let fast = significance_map(&img, &bg, &f);
            let twin = f.window(&img, &bg, &norms, 0, 0, w, h);
            let mut baseline = vec![0f32; w * h];
            f.rows(&img, &bg, &norms, 0, h, |y, s| {
                baseline[y * w..(y + 1) * w].copy_from_slice(s)
            });
            assert!(
                fast.iter()
                    .zip(&baseline)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "σ {sigma}: the dispatched build differs from the baseline's"
            );
            // f32 rounding: each pass sums n terms of |kᵢ·rᵢ| ≤ max|r| (the taps sum to 1), an
            // error ≤ n·2⁻²⁴·max|r| a pass, two passes, over the filtered noise σ·Σk² (at
            // least its interior value's square, the edges' being larger).
            let n = f.taps().len() as f64;
            let max_r = 5400.0;
            let n2: f64 = f.taps().iter().map(|&t| f64::from(t).powi(2)).sum();
            let tol = 2.0 * n * 2f64.powi(-24) * max_r / (3.0 * n2);
            let worst = fast
                .iter()
                .zip(&twin)
                .map(|(a, b)| (f64::from(*a) - b).abs())
                .fold(0.0, f64::max);
            assert!(worst <= tol, "σ {sigma}: {worst} > {tol}");
            // Self-test: the twin one row off is far outside the tolerance.
            let off = fast[w..]
                .iter()
                .zip(&twin)
                .map(|(a, b)| (f64::from(*a) - b).abs())
                .fold(0.0, f64::max);
            assert!(off > 100.0 * tol, "σ {sigma}: {off}");
        }
    }

    #[test]
    fn the_significance_of_white_noise_has_unit_variance_for_every_width_and_at_the_edges() {
        let (w, h) = (256, 256);
        let d = noise_frame(w, h, 3.0, 7);
        let img = Image::new(w, h, &d).unwrap();
        let bg = BackgroundMap::uniform(w, h, 100.0, 3.0);
        for sigma in [0.5, 1.0, 2.5] {
            let f = MatchedFilter::gaussian(sigma);
            let s = significance_map(&img, &bg, &f);
            // Interior and a 2-px border ring separately: the edge norm must hold there too.
            let stats = |sel: &dyn Fn(usize, usize) -> bool| {
                let v: Vec<f64> = (0..w * h)
                    .filter(|&i| sel(i % w, i / w))
                    .map(|i| f64::from(s[i]))
                    .collect();
                let n = v.len() as f64;
                let m = v.iter().sum::<f64>() / n;
                (m, v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n, n)
            };
            let (m, var, n) = stats(&|x, y| x >= 8 && y >= 8 && x < w - 8 && y < h - 8);
            // Correlated samples: the effective count is n/(4πσ_f²) at most (the area of the
            // autocorrelation); the variance's standard error is ≈ √(2/n_eff) ≤ 0.045 at
            // σ_f = 2.5 px; 5 of them.
            let n_eff = n / (4.0 * std::f64::consts::PI * sigma * sigma).max(1.0);
            let tol = 5.0 * (2.0 / n_eff).sqrt();
            assert!((var - 1.0).abs() < tol, "σ_f {sigma}: var {var} ± {tol}");
            assert!(m.abs() < 5.0 / n_eff.sqrt(), "σ_f {sigma}: mean {m}");
            let (_, var_edge, n_edge) = stats(&|x, y| x < 2 || y < 2 || x >= w - 2 || y >= h - 2);
            let n_eff = n_edge / (2.0 * sigma).max(1.0);
            let tol = 5.0 * (2.0 / n_eff).sqrt();
            assert!(
                (var_edge - 1.0).abs() < tol,
                "σ_f {sigma}: edge var {var_edge} ± {tol}"
            );
        }
        // Self-test: normalising by the kernel's L1 norm (1) instead of ‖K‖₂ = Σk² would be
        // far off: Σk² ≈ 1/(2√π·σ_eff) with σ_eff² = σ² + 1/12 (the pixel's width), 0.271,
        // raised 2.5 % by the truncation at ⌈2σ⌉ and renormalisation (0.278).
        let f = MatchedFilter::gaussian(1.0);
        let n2: f64 = f.taps().iter().map(|&t| f64::from(t).powi(2)).sum();
        let want = 1.0 / (2.0 * (std::f64::consts::PI * (1.0 + 1.0 / 12.0)).sqrt());
        assert!((n2 / want - 1.0).abs() < 0.03, "{n2} vs {want}");
    }

    #[test]
    fn the_bivariate_normal_has_its_known_values() {
        // Φ₂(0, 0; ρ) = 1/4 + asin(ρ)/(2π) (Sheppard); independence multiplies; ρ → 1 is
        // the minimum of the marginals.
        for rho in [-0.5, 0.0, 0.3, 0.78, 0.95] {
            let want = 0.25 + f64::asin(rho) / std::f64::consts::TAU;
            let got = bivariate_normal_cdf(0.0, 0.0, rho);
            assert!((got - want).abs() < 1e-6, "ρ {rho}: {got} vs {want}");
        }
        let (a, b) = (1.0 - normal_tail(0.7), 1.0 - normal_tail(-1.2));
        assert!((bivariate_normal_cdf(0.7, -1.2, 0.0) - a * b).abs() < 1e-6);
        assert!((bivariate_normal_cdf(0.7, -1.2, 0.999999) - b).abs() < 1e-3);
        // Self-test: the sign of ρ matters.
        assert!((bivariate_normal_cdf(0.0, 0.0, -0.5) - 0.25 - 1.0 / 12.0).abs() > 0.1);
    }

    #[test]
    fn a_centred_matched_star_has_the_significance_of_its_psf_fit_snr() {
        // Noiseless star of F at a pixel centre, σ = σ_f: S = F‖P‖₂/σₙ with ‖P‖₂² = Σ p².
        let (w, h, f_adu, sigma) = (41, 41, 500.0, 1.3);
        let stars = [StarOnDetector {
            x_px: 20.0,
            y_px: 20.0,
            electrons_e: f_adu,
            sigma_px: sigma,
            colour_nm: None,
        }];
        let d: Vec<f32> = render_expected(w as u32, h as u32, &stars)
            .into_iter()
            .map(|v| v as f32)
            .collect();
        let img = Image::new(w, h, &d).unwrap();
        let bg = BackgroundMap::uniform(w, h, 0.0, 2.0);
        let s = significance_map(&img, &bg, &MatchedFilter::gaussian(sigma));
        let p2: f64 = (-20i64..=20)
            .map(|i| gaussian_1d(i as f64, sigma)[0].powi(2))
            .sum::<f64>()
            .powi(2);
        let want = f_adu * p2.sqrt() / 2.0;
        let got = f64::from(s[20 * w + 20]);
        // f32 sums of ~50 terms: relative error ~1e-6; truncation at 3σ: < 1e-4.
        assert!((got / want - 1.0).abs() < 2e-4, "{got} vs {want}");
        // The theory at k = S: the centre pixel has probability ½; its neighbours, at
        // ≈ 0.78·S ≈ 50σ below the threshold here, add nothing.
        let pr = detection_probability(
            &MatchedFilter::gaussian(sigma),
            f_adu,
            sigma,
            [0.0, 0.0],
            2.0,
            None,
            got,
        );
        assert!((pr - 0.5).abs() < 1e-3, "{pr}");
        // Self-test: a filter twice too wide loses SNR (2σσ_f/(σ²+σ_f²) = 0.8).
        let s2 = significance_map(&img, &bg, &MatchedFilter::gaussian(2.0 * sigma));
        assert!(f64::from(s2[20 * w + 20]) < 0.85 * want);
    }
}
