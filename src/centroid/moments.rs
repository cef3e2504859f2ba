//! The moment-based centroids: thresholded centre of gravity (CoG) and the iterative
//! intensity-weighted centroid (IWC), with their propagated position uncertainties.
//!
//! **CoG** weights each of the source's above-threshold pixels by its height above the local
//! background: x̂ = Σ wᵢxᵢ / Σ wᵢ. Its uncertainty propagates each pixel's variance vᵢ:
//! Var x̂ = Σ (xᵢ − x̂)² vᵢ / (Σ wᵢ)².
//!
//! **IWC** weights every pixel of a box around the current centre c by a Gaussian window
//! g(r) = exp(−|r − c|²/2σ_w²) times its height above the background, and moves c to
//! c + k·(m − c), where m is the weighted mean. For a Gaussian PSF of width σ_p the weighted
//! mean of a window centred at c is (σ_w²·x₀ + σ_p²·c)/(σ_w² + σ_p²), so k = (σ_w² + σ_p²)/σ_w²
//! makes the step exact; k changes only the speed, not the fixed point, which is the point
//! where the windowed mean is the window's centre (the star's centre for a symmetric PSF,
//! up to pixelisation: the S-curve). σ_p² = σ² + 1/12 includes the pixel's own width.
//! This is SExtractor's windowed position (Bertin, SExtractor manual v2.13, §"Windowed
//! positional parameters", factor 2 for a matched window) with the factor generalised.

pub use crate::centroid::background::pixel_variance;
use crate::centroid::background::BackgroundMap;
use crate::centroid::detect::{Source, FLAG_EDGE, FLAG_NOT_CONVERGED};
use crate::centroid::image::{Image, Pixel};

/// A moment-based position with its uncertainty.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MomentEstimate {
    /// Column, px.
    pub x_px: f64,
    /// Row, px.
    pub y_px: f64,
    /// Σ of heights above the background used, ADU.
    pub sum_adu: f64,
    /// Pixels used.
    pub pixels: usize,
    /// Propagated σ of x, px.
    pub sigma_x_px: f64,
    /// Propagated σ of y, px.
    pub sigma_y_px: f64,
    /// RMS width from the second moments (pixel width removed), px.
    pub width_px: f64,
    /// `FLAG_*` bits this step adds.
    pub flags: u32,
}

/// Thresholded centre of gravity of `src`.
pub fn cog<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    src: &Source,
    gain: Option<f64>,
) -> MomentEstimate {
    let w = img.width();
    // The maps vary over tiles (tens of px): their value at the peak serves the whole source.
    let (level, noise) = bg.at(src.peak_x as f64, src.peak_y as f64);
    let (mut s0, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for &i in &src.pixels {
        let (x, y) = ((i as usize % w) as f64, (i as usize / w) as f64);
        let s = f64::from(img.at_index(i as usize)) - level;
        s0 += s;
        sx += s * x;
        sy += s * y;
    }
    let (cx, cy) = (sx / s0, sy / s0);
    let (mut vx, mut vy, mut mxx, mut myy) = (0.0, 0.0, 0.0, 0.0);
    for &i in &src.pixels {
        let (x, y) = ((i as usize % w) as f64, (i as usize / w) as f64);
        let s = f64::from(img.at_index(i as usize)) - level;
        let v = pixel_variance(s, noise, gain);
        vx += (x - cx).powi(2) * v;
        vy += (y - cy).powi(2) * v;
        mxx += s * (x - cx).powi(2);
        myy += s * (y - cy).powi(2);
    }
    let var = ((mxx + myy) / (2.0 * s0) - 1.0 / 12.0).max(0.0);
    MomentEstimate {
        x_px: cx,
        y_px: cy,
        sum_adu: s0,
        pixels: src.pixels.len(),
        sigma_x_px: vx.sqrt() / s0,
        sigma_y_px: vy.sqrt() / s0,
        width_px: var.sqrt(),
        flags: 0,
    }
}

/// How the IWC iterates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IwcParams {
    /// Window σ, px (matched to the PSF for the best precision).
    pub window_sigma_px: f64,
    /// PSF σ assumed for the step factor, px.
    pub psf_sigma_px: f64,
    /// Stop when a step moves less than this, px.
    pub tolerance_px: f64,
    /// Iterations at most.
    pub max_iterations: u32,
}

/// What [`WindowInput::sums`] sums: a step's first three sums,
const STEP: u8 = 0;
/// those and the second moment,
const WIDTH: u8 = 1;
/// or everything (the uncertainties and the count too).
const FULL: u8 = 2;

/// The sums of one IWC window.
#[derive(Clone, Copy, Default)]
struct WindowSums {
    s0: f64,
    sx: f64,
    sy: f64,
    n: usize,
    vx: f64,
    vy: f64,
    m2: f64,
}

/// What an IWC window is taken with: the image, its background, the pixels left out.
struct WindowInput<'a, T: Pixel> {
    img: &'a Image<'a, T>,
    level: f64,
    noise: f64,
    gain: Option<f64>,
    exclude: &'a [u32],
    /// Half-side, px.
    r: i64,
    /// 1/(2σ_w²).
    inv_two_sw2: f64,
    /// exp(−2/(2σ_w²)) = exp(−1/σ_w²): the ratio of successive steps of the window's
    /// one-pixel ratios ([`gaussian_weights`]).
    q: f64,
}

thread_local! {
    /// Each thread's IWC buffers (a star's windows are small; allocating them a call cost
    /// more than the sums).
    static SCRATCH: std::cell::RefCell<WindowScratch> = std::cell::RefCell::default();
}

/// A thread's IWC buffers, reused from call to call (each `iwc` starts by dropping the box):
/// the window's column and row weights, the box of heights (its bounds [x0, x1, y0, y1], its
/// pixels' variances, whether they are filled, the count of the pixels kept) and the column
/// sums.
#[derive(Default)]
struct WindowScratch {
    gx: Vec<f64>,
    gy: Vec<f64>,
    bounds: Option<[i64; 4]>,
    heights: Vec<f64>,
    variances: Vec<f64>,
    variances_ready: bool,
    valid: usize,
    col: Vec<f64>,
    col_dy: Vec<f64>,
    col_v: Vec<f64>,
    col_v_dy2: Vec<f64>,
    col_dy2: Vec<f64>,
}

/// `v` as `n` zeros.
fn zeroed(v: &mut Vec<f64>, n: usize) {
    v.clear();
    v.resize(n, 0.0);
}

/// out[i] = exp(−a·(v₀ + i − c)²) for the pixels v₀ = `lo`..=`hi`, by a recurrence from the
/// pixel `mid` (the one nearest c, clamped into the range), where it is exact: the ratio of
/// neighbours g(v + 1)/g(v) = exp(−a(2(v − c) + 1)) changes by the constant factor
/// q = exp(−2a) a pixel, so the range costs three exp instead of one a pixel. The ratio after
/// j steps carries ~j rounding errors (its products and qʲ's), the value after j steps their
/// sum, ~j²/2 ulp: with r = max(⌈3σ_w⌉, 2) steps at most each side, ≲ 2e-14 relative at
/// σ_w ≤ 3 px (r = 9) and ≲ 6e-13 at the widest window, 24 px (r = 72). The ratios are
/// exp(−a·t), t ≥ 0, times powers of q < 1: never above 1, so nothing overflows.
fn gaussian_weights(lo: i64, hi: i64, mid: i64, c: f64, a: f64, q: f64, out: &mut Vec<f64>) {
    let n = (hi - lo + 1) as usize;
    zeroed(out, n);
    let m = mid.clamp(lo, hi);
    let u = m as f64 - c;
    let k = (m - lo) as usize;
    out[k] = (-a * u * u).exp();
    // Rightwards: g(m + j + 1) = g(m + j)·exp(−a(2(u + j) + 1)).
    let mut ratio = (-a * (2.0 * u + 1.0)).exp();
    for i in k + 1..n {
        out[i] = out[i - 1] * ratio;
        ratio *= q;
    }
    // Leftwards: g(m − j − 1) = g(m − j)·exp(−a(1 − 2(u − j))).
    let mut ratio = (-a * (1.0 - 2.0 * u)).exp();
    for i in (0..k).rev() {
        out[i] = out[i + 1] * ratio;
        ratio *= q;
    }
}

impl<T: Pixel> WindowInput<'_, T> {
    /// The window's sums around c (`None`: the window misses the frame) and whether it is cut
    /// by the frame's edge. `MODE` [`STEP`] sums only Σgs, Σgs·dx, Σgs·dy (what a step needs);
    /// [`WIDTH`] also the second moment; [`FULL`] also the pixel count and the propagated
    /// variances; each sum by the same operations in the same order in every mode (the same
    /// bits).
    ///
    /// The window is separable, g = gₓ(x)·g_y(y): the box's columns are summed with g_y
    /// first, then the columns with gₓ, so a pixel costs two multiply–adds.
    fn sums<const MODE: u8>(
        &self,
        (cx, cy): (f64, f64),
        scratch: &mut WindowScratch,
    ) -> Option<(WindowSums, bool)> {
        let img = self.img;
        let (w, h) = (img.width() as i64, img.height() as i64);
        let r = self.r;
        let (ix, iy) = (cx.round() as i64, cy.round() as i64);
        let (x0, x1, y0, y1) = (
            (ix - r).max(0),
            (ix + r).min(w - 1),
            (iy - r).max(0),
            (iy + r).min(h - 1),
        );
        if x0 > x1 || y0 > y1 {
            return None;
        }
        let edge = ix - r < 0 || iy - r < 0 || ix + r >= w || iy + r >= h;
        let nx = (x1 - x0 + 1) as usize;
        let bounds = [x0, x1, y0, y1];
        if scratch.bounds != Some(bounds) {
            self.fill_box(bounds, scratch);
        }
        if MODE == FULL {
            self.variances(scratch);
        }
        let WindowScratch {
            gx,
            gy,
            heights,
            variances,
            valid,
            col,
            col_dy,
            col_v,
            col_v_dy2,
            col_dy2,
            ..
        } = scratch;
        gaussian_weights(x0, x1, ix, cx, self.inv_two_sw2, self.q, gx);
        gaussian_weights(y0, y1, iy, cy, self.inv_two_sw2, self.q, gy);
        // Columns first: col[i] = Σ_y g_y·s, col_dy[i] = Σ_y g_y·dy·s (independent sums, one a
        // column, so the rows' additions do not wait on each other), then the columns with gₓ.
        zeroed(col, nx);
        zeroed(col_dy, nx);
        for (j, line) in heights.chunks_exact(nx).enumerate() {
            let g = gy[j];
            let gd = g * ((y0 + j as i64) as f64 - cy);
            for ((c, cd), &s) in col.iter_mut().zip(col_dy.iter_mut()).zip(line) {
                *c += g * s;
                *cd += gd * s;
            }
        }
        let mut t = WindowSums::default();
        for (i, ((&c, &cd), &g)) in col.iter().zip(col_dy.iter()).zip(&gx[..nx]).enumerate() {
            let dx = (x0 + i as i64) as f64 - cx;
            t.s0 += g * c;
            t.sx += g * dx * c;
            t.sy += g * cd;
        }
        if MODE == WIDTH {
            // The second moment alone, summed as `FULL` sums it (the same bits).
            zeroed(col_dy2, nx);
            for (j, line) in heights.chunks_exact(nx).enumerate() {
                let g = gy[j];
                let dy = (y0 + j as i64) as f64 - cy;
                let gdy2 = g * dy * dy;
                for (c, &s) in col_dy2.iter_mut().zip(line) {
                    *c += gdy2 * s;
                }
            }
            for i in 0..nx {
                let (g, dx) = (gx[i], (x0 + i as i64) as f64 - cx);
                t.m2 += g * (dx * dx) * col[i] + g * col_dy2[i];
            }
        }
        if MODE == FULL {
            // The same by columns: Σ_y g_y²·v, Σ_y g_y²·dy²·v and Σ_y g_y·dy²·s.
            for c in [&mut *col_v, &mut *col_v_dy2, &mut *col_dy2] {
                zeroed(c, nx);
            }
            for (j, (line, vline)) in heights
                .chunks_exact(nx)
                .zip(variances.chunks_exact(nx))
                .enumerate()
            {
                let g = gy[j];
                let dy = (y0 + j as i64) as f64 - cy;
                let (g2, g2dy2, gdy2) = (g * g, g * g * dy * dy, g * dy * dy);
                for (i, (&s, &v)) in line.iter().zip(vline).enumerate() {
                    col_v[i] += g2 * v;
                    col_v_dy2[i] += g2dy2 * v;
                    col_dy2[i] += gdy2 * s;
                }
            }
            for i in 0..nx {
                let (g, dx) = (gx[i], (x0 + i as i64) as f64 - cx);
                let (g2, dx2) = (g * g, dx * dx);
                t.vx += g2 * dx2 * col_v[i];
                t.vy += g2 * col_v_dy2[i];
                t.m2 += g * dx2 * col[i] + g * col_dy2[i];
            }
            t.n = *valid;
        }
        Some((t, edge))
    }

    /// The heights above the level of the box [x0, x1] × [y0, y1], row-major, with the
    /// missing pixels (NaN, ±∞) and the excluded ones as 0 (which leaves them out of the
    /// sums), their variances 0 (the others' filled by [`Self::variances`] when needed) and the
    /// count of the others. The box is kept while the window's bounds are (a step rarely moves
    /// its centre pixel).
    fn fill_box(&self, [x0, x1, y0, y1]: [i64; 4], scratch: &mut WindowScratch) {
        let w = self.img.width() as i64;
        let nx = (x1 - x0 + 1) as usize;
        let n = nx * (y1 - y0 + 1) as usize;
        scratch.heights.resize(n, 0.0);
        scratch.variances.resize(n, 0.0);
        let mut valid = 0;
        for (j, y) in (y0..=y1).enumerate() {
            let row = &self.img.row(y as usize)[x0 as usize..=x1 as usize];
            let heights = &mut scratch.heights[j * nx..(j + 1) * nx];
            let variances = &mut scratch.variances[j * nx..(j + 1) * nx];
            // A kept pixel's variance is NaN until `variances` fills it in; the others' are 0.
            for ((h, var), v) in heights.iter_mut().zip(variances.iter_mut()).zip(row) {
                let raw = f64::from(v.value());
                // Branch-free: NaN and ±∞ (|raw| not below ∞) count as zero.
                let kept = raw.abs() < f64::INFINITY;
                *h = if kept { raw - self.level } else { 0.0 };
                *var = if kept { f64::NAN } else { 0.0 };
                valid += usize::from(kept);
            }
            // The excluded pixels of this row (the list is sorted by flat index).
            let first = (y * w + x0) as u32;
            let lo = self.exclude.partition_point(|&e| e < first);
            let hi = lo + self.exclude[lo..].partition_point(|&e| e < first + nx as u32);
            for &e in &self.exclude[lo..hi] {
                let i = (e - first) as usize;
                if variances[i] != 0.0 {
                    valid -= 1;
                }
                heights[i] = 0.0;
                variances[i] = 0.0;
            }
        }
        scratch.valid = valid;
        scratch.bounds = Some([x0, x1, y0, y1]);
        scratch.variances_ready = false;
    }

    /// The variances of the box's pixels kept (0 for the others), once a box.
    fn variances(&self, scratch: &mut WindowScratch) {
        if scratch.variances_ready {
            return;
        }
        // `pixel_variance`, with the gain's reciprocal taken once (a division a pixel cost
        // as much as the rest of the sums).
        let (n2, inv_gain) = (self.noise * self.noise, self.gain.map_or(0.0, |g| 1.0 / g));
        for (v, &h) in scratch.variances.iter_mut().zip(&scratch.heights) {
            if v.is_nan() {
                *v = n2 + h.max(0.0) * inv_gain;
            }
        }
        scratch.variances_ready = true;
    }
}

/// Iterative intensity-weighted centroid starting from (x, y). `exclude` (sorted flat pixel
/// indices) are the pixels of the other sources of a blend, left out of the window.
pub fn iwc<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    start: (f64, f64),
    p: &IwcParams,
    gain: Option<f64>,
    exclude: &[u32],
) -> MomentEstimate {
    SCRATCH.with_borrow_mut(|scratch| iwc_with(img, bg, start, p, gain, exclude, false, scratch))
}

/// [`iwc`] for its position and width alone (a pass that only sizes another's window): the
/// same `x_px`, `y_px` and `width_px`, bit for bit, without the sums of the uncertainties
/// (the flux is kept; the count is 0 and the uncertainties are NaN).
pub fn iwc_width<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    start: (f64, f64),
    p: &IwcParams,
    gain: Option<f64>,
    exclude: &[u32],
) -> MomentEstimate {
    SCRATCH.with_borrow_mut(|scratch| iwc_with(img, bg, start, p, gain, exclude, true, scratch))
}

/// [`iwc`] with the thread's buffers (whose box it drops first: it may hold another call's);
/// `width_only`: [`iwc_width`]'s sums for the estimate returned.
#[expect(
    clippy::too_many_arguments,
    reason = "the pass, its frame and the thread's buffers"
)]
fn iwc_with<T: Pixel>(
    img: &Image<T>,
    bg: &BackgroundMap,
    start: (f64, f64),
    p: &IwcParams,
    gain: Option<f64>,
    exclude: &[u32],
    width_only: bool,
    scratch: &mut WindowScratch,
) -> MomentEstimate {
    scratch.bounds = None;
    let sw2 = p.window_sigma_px * p.window_sigma_px;
    let sp2 = p.psf_sigma_px * p.psf_sigma_px + 1.0 / 12.0;
    let k = (sw2 + sp2) / sw2;
    let (mut cx, mut cy) = start;
    // One background value for the window (the maps vary over tens of px).
    let (level, noise) = bg.at(cx, cy);
    let input = WindowInput {
        img,
        level,
        noise,
        gain,
        exclude,
        r: (3.0 * p.window_sigma_px).ceil().max(2.0) as i64,
        inv_two_sw2: 1.0 / (2.0 * sw2),
        q: (-1.0 / sw2).exp(),
    };
    let mut flags = FLAG_NOT_CONVERGED;
    let mut est = MomentEstimate {
        x_px: cx,
        y_px: cy,
        sum_adu: 0.0,
        pixels: 0,
        sigma_x_px: f64::NAN,
        sigma_y_px: f64::NAN,
        width_px: f64::NAN,
        flags: 0,
    };
    // The estimate of the window around c, from its complete sums.
    let complete = |c: (f64, f64), scratch: &mut WindowScratch| -> MomentEstimate {
        let sums = if width_only {
            input.sums::<WIDTH>(c, scratch)
        } else {
            input.sums::<FULL>(c, scratch)
        };
        let (t, _) = sums.expect("a window that held a step holds its sums");
        let (mx, my) = (t.sx / t.s0, t.sy / t.s0);
        // The step's derivative with respect to each pixel value is k·g·(x − c)/Σgs.
        MomentEstimate {
            x_px: c.0 + k * mx,
            y_px: c.1 + k * my,
            // The flux from the windowed sum: Σg·s = F·σ_w²/(σ_w² + σ_p²) for a Gaussian, so
            // F = k·Σg·s. Weighted by the window (Σg = 2πσ_w², 14 px at σ_w = 1.5 px) it feels
            // an error of the background 9× less than the box's plain sum (121 px), which
            // read an SNR-10 star's flux 8 % low on the benchmark's crowded frames.
            sum_adu: k * t.s0,
            pixels: t.n,
            sigma_x_px: if width_only {
                f64::NAN
            } else {
                k * t.vx.sqrt() / t.s0
            },
            sigma_y_px: if width_only {
                f64::NAN
            } else {
                k * t.vy.sqrt() / t.s0
            },
            // Windowed second moment: σ_m² = σ_w²σ_p²/(σ_w² + σ_p²) → σ_p² = σ_w²σ_m²/(σ_w² − σ_m²).
            width_px: {
                let sm2 = t.m2 / (2.0 * t.s0);
                if sm2 < sw2 {
                    (sw2 * sm2 / (sw2 - sm2) - 1.0 / 12.0).max(0.0).sqrt()
                } else {
                    f64::NAN
                }
            },
            flags: 0,
        }
    };
    // Each step needs only the window's first three sums; the uncertainties, the count and
    // the width are summed (to the same bits) only for the iterate returned: the one whose
    // step converges, the last, or the one before a window that holds no flux.
    let mut previous: Option<(f64, f64)> = None;
    for it in 0..p.max_iterations {
        let Some((t, edge)) = input.sums::<STEP>((cx, cy), scratch) else {
            if let Some(c) = previous {
                est = complete(c, scratch);
            }
            break;
        };
        if edge {
            flags |= FLAG_EDGE;
        }
        if t.s0.is_nan() || t.s0 <= 0.0 {
            if let Some(c) = previous {
                est = complete(c, scratch);
            }
            break;
        }
        let (mx, my) = (t.sx / t.s0, t.sy / t.s0);
        let step = (k * mx).hypot(k * my);
        if step < p.tolerance_px || it + 1 == p.max_iterations {
            est = complete((cx, cy), scratch);
            if step < p.tolerance_px {
                flags &= !FLAG_NOT_CONVERGED;
            }
            break;
        }
        previous = Some((cx, cy));
        cx += k * mx;
        cy += k * my;
    }
    est.flags = flags;
    est
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sums of one window pixel by pixel in f64, as the definition reads: the twin of
    /// [`WindowInput::sums`] (which sums by columns, with weights from a recurrence).
    fn direct<T: Pixel>(input: &WindowInput<T>, (cx, cy): (f64, f64)) -> WindowSums {
        let img = input.img;
        let (w, h) = (img.width() as i64, img.height() as i64);
        let (ix, iy) = (cx.round() as i64, cy.round() as i64);
        let r = input.r;
        let mut t = WindowSums::default();
        for y in (iy - r).max(0)..=(iy + r).min(h - 1) {
            for x in (ix - r).max(0)..=(ix + r).min(w - 1) {
                let raw = f64::from(img.get(x as usize, y as usize));
                if !raw.is_finite() || input.exclude.contains(&((y * w + x) as u32)) {
                    continue;
                }
                let s = raw - input.level;
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let g = (-(dx * dx + dy * dy) * input.inv_two_sw2).exp();
                t.s0 += g * s;
                t.sx += g * s * dx;
                t.sy += g * s * dy;
                t.n += 1;
                let v = pixel_variance(s, input.noise, input.gain) * g * g;
                t.vx += v * dx * dx;
                t.vy += v * dy * dy;
                t.m2 += g * s * (dx * dx + dy * dy);
            }
        }
        t
    }

    /// The largest relative error of `weights` against exp over window widths 0.75–4.5 px,
    /// whole windows and windows cut on either side.
    fn worst_weight_error(weights: impl Fn(i64, i64, i64, f64, f64, f64, &mut Vec<f64>)) -> f64 {
        let mut out = Vec::new();
        let mut worst = 0f64;
        for &sw in &[0.75f64, 1.5, 2.25, 3.0, 4.5] {
            let a = 1.0 / (2.0 * sw * sw);
            let q = (-2.0 * a).exp();
            let r = (3.0 * sw).ceil() as i64;
            for k in 0..40 {
                let c = 50.0 + k as f64 * 0.037 - 0.7;
                let m = c.round() as i64;
                for (lo, hi) in [
                    (m - r, m + r),
                    (m - 1, m + r),
                    (m - r, m + 2),
                    (m + 1, m + r),
                ] {
                    weights(lo, hi, m, c, a, q, &mut out);
                    assert_eq!(out.len(), (hi - lo + 1) as usize);
                    for (i, &g) in out.iter().enumerate() {
                        let d = (lo + i as i64) as f64 - c;
                        let e = (-a * d * d).exp();
                        worst = worst.max((g - e).abs() / e);
                    }
                }
            }
        }
        worst
    }

    #[test]
    fn the_weights_recurrence_matches_exp() {
        // ~j²/2 ulp after j steps, j ≤ ⌈3 · 4.5⌉ = 14: 14²/2 · 1.1e-16 ≈ 1.1e-14 (and q's own
        // error j times): 2e-14.
        let worst = worst_weight_error(gaussian_weights);
        assert!(worst < 2e-14, "relative error {worst:e}");
        // Must fail: the ratio's factor a factor of two off (q = exp(−a)).
        let wrong = worst_weight_error(|lo, hi, m, c, a, _q, out| {
            gaussian_weights(lo, hi, m, c, a, (-a).exp(), out)
        });
        assert!(wrong > 1e-3, "{wrong:e}");
    }

    #[test]
    fn the_thread_local_box_never_serves_another_call() {
        // Two frames with a star at the same place but of other heights, and a second call
        // with the same window bounds: it must read its own frame, as on a fresh thread.
        let (w, h) = (32usize, 32usize);
        let frame = |amp: f64| -> Vec<f32> {
            (0..w * h)
                .map(|i| {
                    let (dx, dy) = ((i % w) as f64 - 15.3, (i / w) as f64 - 16.1);
                    (100.0 + amp * (-(dx * dx + dy * dy) / 2.0).exp()) as f32
                })
                .collect()
        };
        let (a, b) = (frame(800.0), frame(300.0));
        let bg = BackgroundMap::uniform(w, h, 100.0, 2.0);
        let p = IwcParams {
            window_sigma_px: 1.5,
            psf_sigma_px: 1.0,
            tolerance_px: 1e-6,
            max_iterations: 60,
        };
        let run = |d: &[f32], exclude: &[u32]| {
            let img = Image::new(w, h, d).unwrap();
            iwc(&img, &bg, (15.0, 16.0), &p, Some(4.0), exclude)
        };
        let bits = |e: &MomentEstimate| {
            [
                e.x_px,
                e.y_px,
                e.sum_adu,
                e.sigma_x_px,
                e.sigma_y_px,
                e.width_px,
            ]
            .map(f64::to_bits)
        };
        let ea = run(&a, &[]);
        let eb = run(&b, &[]);
        let excl = [(16 * w + 15) as u32];
        let ec = run(&b, &excl);
        let fresh =
            std::thread::scope(|sc| sc.spawn(|| (run(&b, &[]), run(&b, &excl))).join().unwrap());
        assert_eq!(bits(&eb), bits(&fresh.0));
        assert_eq!(bits(&ec), bits(&fresh.1));
        assert_eq!(eb.pixels, fresh.0.pixels);
        assert_eq!(ec.pixels + 1, eb.pixels);
        // Must fail: the frames' estimates differ (a stale box would have given `a`'s).
        assert!((ea.sum_adu - eb.sum_adu).abs() > 100.0);
    }

    /// The width pass gives the full pass's position and width bit for bit, on stars of
    /// several widths and phases, near the frame's edge, with an excluded pixel and a missing
    /// one, and a window too small for its star (width NaN in both).
    #[test]
    fn the_width_pass_gives_the_full_passs_position_and_width() {
        let (w, h) = (40usize, 36usize);
        let mut cases = 0;
        for (k, &(cx, cy, s, amp)) in [
            (20.3, 14.6, 1.0, 500.0),
            (11.7, 20.2, 2.2, 900.0),
            (1.2, 30.9, 1.4, 300.0),
            (30.5, 8.5, 0.6, 2000.0),
            (25.0, 25.0, 6.0, 4000.0),
        ]
        .iter()
        .enumerate()
        {
            let mut px: Vec<f32> = (0..w * h)
                .map(|i| {
                    let (dx, dy) = ((i % w) as f64 - cx, (i / w) as f64 - cy);
                    let r2 = dx * dx + dy * dy;
                    // The last source is a ring of radius 3 px: wider than its window.
                    let shape = if s > 5.0 {
                        (-(r2.sqrt() - 3.0).powi(2) / 0.5).exp()
                    } else {
                        (-r2 / (2.0 * s * s)).exp()
                    };
                    (100.0 + amp * shape + 2.0 * ((i * 7 + k) % 5) as f64) as f32
                })
                .collect();
            px[(cy as usize + 1) * w + cx as usize] = f32::NAN;
            let img = Image::new(w, h, &px).unwrap();
            let bg = BackgroundMap::uniform(w, h, 100.0, 2.0);
            let exclude = [(cy as usize * w + cx as usize + 1) as u32];
            // The ring is far wider than a 1.5-px window: its width is NaN.
            let p = IwcParams {
                window_sigma_px: if s > 5.0 { 1.5 } else { 1.5 * s.max(1.0) },
                psf_sigma_px: s,
                tolerance_px: 1e-3,
                max_iterations: 60,
            };
            let start = (cx.round() + 0.4, cy.round() - 0.3);
            let full = iwc(&img, &bg, start, &p, Some(4.0), &exclude);
            let part = iwc_width(&img, &bg, start, &p, Some(4.0), &exclude);
            let bits = |e: &MomentEstimate| [e.x_px, e.y_px, e.width_px].map(f64::to_bits);
            assert_eq!(bits(&full), bits(&part), "star {k}: {full:?} / {part:?}");
            assert_eq!(full.flags, part.flags, "star {k}");
            assert!(full.sigma_x_px.is_finite() && part.sigma_x_px.is_nan());
            cases += usize::from(full.width_px.is_finite());
            // Self-test: the comparator sees a change at rounding level (a window 1e-12 px
            // wider), where the width is finite.
            let wider = IwcParams {
                window_sigma_px: p.window_sigma_px + 1e-12,
                ..p
            };
            let other = iwc(&img, &bg, start, &wider, Some(4.0), &exclude);
            if full.width_px.is_finite() {
                assert_ne!(bits(&full), bits(&other), "star {k}");
            }
        }
        assert_eq!(cases, 4, "one star's width is NaN, four are finite");
    }

    #[test]
    fn the_column_sums_match_the_per_pixel_sums() {
        // A 40 × 30 frame: a star, a NaN, an infinity, a background of 100.
        let (w, h) = (40usize, 30usize);
        let mut px = vec![0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = (x as f64 - 20.3, y as f64 - 14.6);
                px[y * w + x] = (100.0
                    + 500.0 * (-(dx * dx + dy * dy) / 3.0).exp()
                    + 3.0 * ((x * 7 + y * 13) % 5) as f64) as f32;
            }
        }
        px[15 * w + 21] = f32::NAN;
        px[12 * w + 18] = f32::INFINITY;
        let img = Image::new(w, h, &px).unwrap();
        let exclude: Vec<u32> = vec![
            (13 * w + 22) as u32,
            (16 * w + 19) as u32,
            (17 * w + 23) as u32,
        ];
        let mut scratch = WindowScratch::default();
        for (gain, excl) in [(Some(4.0), &exclude[..]), (None, &[][..])] {
            for &sw in &[1.5, 2.2] {
                let sw2: f64 = sw * sw;
                let input = WindowInput {
                    img: &img,
                    level: 100.0,
                    noise: 2.5,
                    gain,
                    exclude: excl,
                    r: (3.0 * sw).ceil() as i64,
                    inv_two_sw2: 1.0 / (2.0 * sw2),
                    q: (-1.0 / sw2).exp(),
                };
                // Centres inside, and near the corner (the window cut by two edges).
                for c in [
                    (20.3, 14.6),
                    (19.6, 15.4),
                    (21.2, 13.9),
                    (1.2, 0.7),
                    (38.6, 28.9),
                ] {
                    scratch.bounds = None;
                    let (t, edge) = input.sums::<FULL>(c, &mut scratch).unwrap();
                    let (s, _) = input.sums::<STEP>(c, &mut scratch).unwrap();
                    let d = direct(&input, c);
                    assert_eq!(edge, c.0 < 10.0 || c.0 > 30.0);
                    assert_eq!(t.n, d.n, "count at {c:?}");
                    for (name, a, b) in [
                        ("s0", t.s0, d.s0),
                        ("sx", t.sx, d.sx),
                        ("sy", t.sy, d.sy),
                        ("vx", t.vx, d.vx),
                        ("vy", t.vy, d.vy),
                        ("m2", t.m2, d.m2),
                        ("s0 (steps)", s.s0, d.s0),
                        ("sx (steps)", s.sx, d.sx),
                        ("sy (steps)", s.sy, d.sy),
                    ] {
                        // Sums of ~100 terms of either sign in another order, weights within
                        // 2e-14: 1e-12 of the sum of the terms' magnitudes is ample.
                        let scale = d.s0.abs() * 10.0 + d.vx.abs() + d.vy.abs() + 1.0;
                        assert!(
                            (a - b).abs() <= 1e-12 * scale,
                            "{name} at {c:?}: {a} vs {b}"
                        );
                    }
                }
            }
        }
        // Must fail: the per-pixel sums without the exclusions differ.
        let input = WindowInput {
            img: &img,
            level: 100.0,
            noise: 2.5,
            gain: Some(4.0),
            exclude: &exclude,
            r: 5,
            inv_two_sw2: 1.0 / 4.5,
            q: (-1.0 / 2.25f64).exp(),
        };
        scratch.bounds = None;
        let (t, _) = input.sums::<FULL>((20.3, 14.6), &mut scratch).unwrap();
        let d = direct(
            &WindowInput {
                exclude: &[],
                ..input
            },
            (20.3, 14.6),
        );
        assert!((t.s0 - d.s0).abs() > 1.0 && t.n != d.n);
    }
}
