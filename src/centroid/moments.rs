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
        let s = f64::from(img.get(i as usize % w, i as usize / w)) - level;
        s0 += s;
        sx += s * x;
        sy += s * y;
    }
    let (cx, cy) = (sx / s0, sy / s0);
    let (mut vx, mut vy, mut mxx, mut myy) = (0.0, 0.0, 0.0, 0.0);
    for &i in &src.pixels {
        let (x, y) = ((i as usize % w) as f64, (i as usize / w) as f64);
        let s = f64::from(img.get(i as usize % w, i as usize / w)) - level;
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
    /// 2σ_w².
    two_sw2: f64,
}

impl<T: Pixel> WindowInput<'_, T> {
    /// The window's sums around c (`None`: the window misses the frame) and whether it is cut
    /// by the frame's edge. `FULL` false sums only Σgs, Σgs·dx, Σgs·dy (what a step needs);
    /// true also the pixel count, the propagated variances and the second moment, with the
    /// first three summed by the same operations in the same order (the same bits).
    fn sums<const FULL: bool>(
        &self,
        (cx, cy): (f64, f64),
        gx: &mut Vec<f64>,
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
        let mut t = WindowSums::default();
        // The window is separable: one exp per column and per row.
        gx.clear();
        gx.extend((x0..=x1).map(|x| (-(x as f64 - cx).powi(2) / self.two_sw2).exp()));
        for y in y0..=y1 {
            let dy = y as f64 - cy;
            let gy = (-(dy * dy) / self.two_sw2).exp();
            let row = &img.row(y as usize)[x0 as usize..=x1 as usize];
            for (i, v) in row.iter().enumerate() {
                let raw = f64::from(v.value());
                let x = x0 + i as i64;
                if !raw.is_finite()
                    || (!self.exclude.is_empty()
                        && self.exclude.binary_search(&((y * w + x) as u32)).is_ok())
                {
                    continue;
                }
                let s = raw - self.level;
                let dx = x as f64 - cx;
                let g = gx[i] * gy;
                t.s0 += g * s;
                t.sx += g * s * dx;
                t.sy += g * s * dy;
                if FULL {
                    t.n += 1;
                    let v = pixel_variance(s, self.noise, self.gain) * g * g;
                    t.vx += v * dx * dx;
                    t.vy += v * dy * dy;
                    t.m2 += g * s * (dx * dx + dy * dy);
                }
            }
        }
        Some((t, edge))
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
        two_sw2: 2.0 * sw2,
    };
    let mut flags = FLAG_NOT_CONVERGED;
    let mut gx: Vec<f64> = Vec::with_capacity(2 * input.r as usize + 1);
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
    let complete = |c: (f64, f64), gx: &mut Vec<f64>| -> MomentEstimate {
        let (t, _) = input
            .sums::<true>(c, gx)
            .expect("a window that held a step holds its sums");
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
            sigma_x_px: k * t.vx.sqrt() / t.s0,
            sigma_y_px: k * t.vy.sqrt() / t.s0,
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
        let Some((t, edge)) = input.sums::<false>((cx, cy), &mut gx) else {
            if let Some(c) = previous {
                est = complete(c, &mut gx);
            }
            break;
        };
        if edge {
            flags |= FLAG_EDGE;
        }
        if t.s0.is_nan() || t.s0 <= 0.0 {
            if let Some(c) = previous {
                est = complete(c, &mut gx);
            }
            break;
        }
        let (mx, my) = (t.sx / t.s0, t.sy / t.s0);
        let step = (k * mx).hypot(k * my);
        if step < p.tolerance_px || it + 1 == p.max_iterations {
            est = complete((cx, cy), &mut gx);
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
