//! Star pass, CPU twin of `shaders/star.wgsl`: expected electrons per pixel from stars with a
//! circular Gaussian PSF, integrated exactly over each pixel's area.
//!
//! Pixel convention (DESIGN.md §4): 0-based, pixel i covers [i − ½, i + ½), x is the column.
//! A pixel's share of a Gaussian of width σ centred at x is
//! ½·[erf((i + ½ − x)/(σ√2)) − erf((i − ½ − x)/(σ√2))], and the 2-D share is the product of the
//! column and row shares (the Gaussian is separable). Each star is truncated to the box of
//! pixels within [`FOOTPRINT_SIGMAS`]·σ of its centre; the flux lost outside is below 4e-9.

use rayon::prelude::*;

use crate::types::GpuStar;

/// Half-width of a star's footprint in σ. The 2-D Gaussian's weight outside a ±6σ square is
/// 1 − erf(6/√2)² ≈ 3.9e-9 of its flux, far below the 1e-5 flux tolerance of the tests.
pub const FOOTPRINT_SIGMAS: f64 = 6.0;

/// A star on the detector: what the star pass needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StarOnDetector {
    /// Column of the centre, px (0-based, DESIGN.md §4).
    pub x_px: f64,
    /// Row of the centre, px.
    pub y_px: f64,
    /// Expected electrons of the whole star in one exposure.
    pub electrons_e: f64,
    /// Gaussian PSF σ, px.
    pub sigma_px: f64,
    /// The rms wavelength of its detected photons, nm (`sky::photometry::rms_wavelength_nm`):
    /// the PSF atlas draws it with the PSF of that colour. `None`: the atlas's reference
    /// spectrum. The Gaussian PSF ignores it (σ is the star's own).
    pub colour_nm: Option<f64>,
}

/// A star's footprint, clipped to the frame: inclusive pixel index ranges.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Footprint {
    /// First column.
    pub x0: i64,
    /// First row.
    pub y0: i64,
    /// Last column.
    pub x1: i64,
    /// Last row.
    pub y1: i64,
}

/// The pixel that contains coordinate `p` (pixel i covers [i − ½, i + ½)).
fn pixel_of(p: f64) -> i64 {
    (p + 0.5).floor() as i64
}

/// The star's untruncated footprint box, before clipping.
pub fn footprint_unclipped(star: &StarOnDetector) -> Footprint {
    let h = FOOTPRINT_SIGMAS * star.sigma_px;
    Footprint {
        x0: pixel_of(star.x_px - h),
        y0: pixel_of(star.y_px - h),
        x1: pixel_of(star.x_px + h),
        y1: pixel_of(star.y_px + h),
    }
}

/// The star's footprint clipped to a `width` × `height` frame; `None` if it misses the frame.
pub fn footprint(star: &StarOnDetector, width: u32, height: u32) -> Option<Footprint> {
    let f = footprint_unclipped(star);
    let c = Footprint {
        x0: f.x0.max(0),
        y0: f.y0.max(0),
        x1: f.x1.min(i64::from(width) - 1),
        y1: f.y1.min(i64::from(height) - 1),
    };
    (c.x0 <= c.x1 && c.y0 <= c.y1).then_some(c)
}

/// (erf(b) − erf(a))/2 for a ≤ b, through erfc of non-negative arguments (no tail cancellation).
pub(crate) fn half_erf_diff(a: f64, b: f64) -> f64 {
    if a >= 0.0 {
        0.5 * (libm::erfc(a) - libm::erfc(b))
    } else if b <= 0.0 {
        0.5 * (libm::erfc(-b) - libm::erfc(-a))
    } else {
        0.5 * (2.0 - libm::erfc(-a) - libm::erfc(b))
    }
}

/// Share of a unit 1-D Gaussian (centre `c`, width `sigma`) falling in pixel `i`.
pub fn pixel_fraction(i: i64, c: f64, sigma: f64) -> f64 {
    let s = 1.0 / (sigma * std::f64::consts::SQRT_2);
    half_erf_diff((i as f64 - 0.5 - c) * s, (i as f64 + 0.5 - c) * s)
}

/// Share of the star's (untruncated) flux that lands inside the frame.
pub fn fraction_in_frame(star: &StarOnDetector, width: u32, height: u32) -> f64 {
    let s = 1.0 / (star.sigma_px * std::f64::consts::SQRT_2);
    let fx = half_erf_diff(
        (-0.5 - star.x_px) * s,
        (f64::from(width) - 0.5 - star.x_px) * s,
    );
    let fy = half_erf_diff(
        (-0.5 - star.y_px) * s,
        (f64::from(height) - 0.5 - star.y_px) * s,
    );
    fx * fy
}

/// The star as the GPU star pass takes it, or `None` if it misses the frame.
pub fn to_gpu(star: &StarOnDetector, width: u32, height: u32) -> Option<GpuStar> {
    let f = footprint(star, width, height)?;
    Some(GpuStar {
        box_x0: f.x0 as i32,
        box_y0: f.y0 as i32,
        box_x1: f.x1 as i32,
        box_y1: f.y1 as i32,
        dx_px: (star.x_px - f.x0 as f64) as f32,
        dy_px: (star.y_px - f.y0 as f64) as f32,
        electrons_e: star.electrons_e as f32,
        inv_sigma_sqrt2_per_px: (1.0 / (star.sigma_px * std::f64::consts::SQRT_2)) as f32,
    })
}

/// Rows per rayon task of [`render_expected`].
const ROWS_PER_TASK: usize = 32;

/// The expected-electron image (row-major, `width` × `height`), f64. Each pixel sums its stars
/// in star order, as the GPU does.
pub fn render_expected(width: u32, height: u32, stars: &[StarOnDetector]) -> Vec<f64> {
    let w = width as usize;
    let prints: Vec<Option<Footprint>> =
        stars.iter().map(|s| footprint(s, width, height)).collect();
    let mut image = vec![0.0; w * height as usize];
    image
        .par_chunks_mut(w * ROWS_PER_TASK)
        .enumerate()
        .for_each(|(task, chunk)| {
            let row0 = (task * ROWS_PER_TASK) as i64;
            let row1 = row0 + (chunk.len() / w) as i64 - 1;
            for (star, fp) in stars.iter().zip(&prints) {
                let Some(fp) = fp else { continue };
                if fp.y1 < row0 || fp.y0 > row1 {
                    continue;
                }
                let cols: Vec<f64> = (fp.x0..=fp.x1)
                    .map(|i| pixel_fraction(i, star.x_px, star.sigma_px))
                    .collect();
                for j in fp.y0.max(row0)..=fp.y1.min(row1) {
                    let fy = star.electrons_e * pixel_fraction(j, star.y_px, star.sigma_px);
                    let line = &mut chunk[(j - row0) as usize * w..][..w];
                    for (i, fx) in (fp.x0..=fp.x1).zip(&cols) {
                        line[i as usize] += fx * fy;
                    }
                }
            }
        });
    image
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_fractions_sum_to_one_and_centre_on_the_star() {
        // σ = 1.5 px: the pixelised mean's S-curve bias, e^(−2π²σ²)/π ≈ 1e-20 px, vanishes.
        let (c, s) = (3.3, 1.5);
        let total: f64 = (-20..30).map(|i| pixel_fraction(i, c, s)).sum();
        assert!((total - 1.0).abs() < 1e-14, "sum {total}");
        let mean: f64 = (-20..30).map(|i| i as f64 * pixel_fraction(i, c, s)).sum();
        assert!((mean - c).abs() < 1e-12, "mean {mean}");
    }

    #[test]
    fn star_at_integer_x_is_centred_on_that_pixel() {
        // DESIGN.md §4: x = 3.0 is the centre of column 3, so columns 2 and 4 get equal shares.
        let (l, r) = (pixel_fraction(2, 3.0, 1.0), pixel_fraction(4, 3.0, 1.0));
        assert!((l - r).abs() < 1e-15);
        assert!(pixel_fraction(3, 3.0, 1.0) > l);
    }

    #[test]
    fn footprint_clips_and_rejects() {
        let s = StarOnDetector {
            x_px: -0.4,
            y_px: 5.0,
            electrons_e: 1.0,
            sigma_px: 1.0,
            colour_nm: None,
        };
        let f = footprint(&s, 10, 10).unwrap();
        assert_eq!((f.x0, f.x1, f.y0, f.y1), (0, 6, 0, 9));
        let far = StarOnDetector { x_px: -7.0, ..s };
        assert!(footprint(&far, 10, 10).is_none());
    }

    #[test]
    fn fraction_in_frame_is_half_for_a_star_on_the_edge() {
        let s = StarOnDetector {
            x_px: -0.5,
            y_px: 50.0,
            electrons_e: 1.0,
            sigma_px: 1.5,
            colour_nm: None,
        };
        assert!((fraction_in_frame(&s, 100, 100) - 0.5).abs() < 1e-12);
    }
}
