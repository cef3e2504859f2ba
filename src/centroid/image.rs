//! The centroider's view of a frame: a borrowed row-major grid of `u16` or `f32` pixels in the
//! DESIGN.md §4 convention (pixel (i, j) is column i, row j, covering [i − ½, i + ½) ×
//! [j − ½, j + ½)). Non-finite pixels (NaN, ±∞) are treated as missing everywhere.

use crate::error::{Error, Result};

/// Frames larger than this many pixels are refused (2^30: a 32k × 32k frame of f32 is 4 GiB).
pub const MAX_PIXELS: usize = 1 << 30;

/// A pixel type the centroider reads.
pub trait Pixel: Copy + Send + Sync + 'static {
    /// The step between representable values (1 for integer ADU, 0 for floats): the background
    /// estimator bins integer data on whole values.
    const QUANTUM: f64;
    /// The value as f32.
    fn value(self) -> f32;

    /// Adds `row` to four interleaved histograms of `bins` bins each (`hist` holds 4·bins),
    /// bin = ⌊(v − origin)/delta⌋, and counts the values below and above the range. Four
    /// histograms break the store-to-load chain of consecutive pixels landing in one bin
    /// (the sky's few central bins), which otherwise costs ~5× (BENCHMARKS.md).
    fn histogram(
        row: &[Self],
        bins: usize,
        origin: f64,
        delta: f64,
        hist: &mut [u32],
        out: &mut [u32; 2],
    ) {
        histogram_f32(row, bins, origin, delta, hist, out);
    }
}

/// [`Pixel::histogram`] in f32 arithmetic, for any pixel type (NaN fails every test and is
/// skipped).
fn histogram_f32<T: Pixel>(
    row: &[T],
    bins: usize,
    origin: f64,
    delta: f64,
    hist: &mut [u32],
    out: &mut [u32; 2],
) {
    let (org, inv) = (origin as f32, (1.0 / delta) as f32);
    for (j, v) in row.iter().enumerate() {
        let t = (v.value() - org) * inv;
        if t >= 0.0 && t < bins as f32 {
            hist[(j & 3) * bins + t as usize] += 1;
        } else if t < 0.0 {
            out[0] += 1;
        } else if t >= bins as f32 {
            out[1] += 1;
        }
    }
}

impl Pixel for u16 {
    const QUANTUM: f64 = 1.0;
    #[inline]
    fn value(self) -> f32 {
        f32::from(self)
    }

    fn histogram(
        row: &[Self],
        bins: usize,
        origin: f64,
        delta: f64,
        hist: &mut [u32],
        out: &mut [u32; 2],
    ) {
        // Whole-ADU bins whose edges sit at half-integers: the bin is an integer difference.
        let first = origin + 0.5;
        if delta != 1.0 || first.fract() != 0.0 || first.abs() > 1e9 {
            histogram_f32(row, bins, origin, delta, hist, out);
            return;
        }
        let first = first as i64;
        if bins == 256 && hist.len() == 4 * 256 {
            // The background's 256 bins as four fixed arrays: a bin index below 256 needs no
            // bounds check, and the four are picked by position in the chunk, not by j & 3.
            let (h01, h23) = hist.split_at_mut(512);
            let (h0, h1) = h01.split_at_mut(256);
            let (h2, h3) = h23.split_at_mut(256);
            let h: [&mut [u32; 256]; 4] = [
                h0.try_into().expect("256 bins"),
                h1.try_into().expect("256 bins"),
                h2.try_into().expect("256 bins"),
                h3.try_into().expect("256 bins"),
            ];
            let mut count = |h: &mut [u32; 256], v: u16| {
                let k = i64::from(v) - first;
                if (k as u64) < 256 {
                    h[k as usize] += 1;
                } else if k < 0 {
                    out[0] += 1;
                } else {
                    out[1] += 1;
                }
            };
            let [h0, h1, h2, h3] = h;
            let mut quads = row.chunks_exact(4);
            for q in &mut quads {
                count(h0, q[0]);
                count(h1, q[1]);
                count(h2, q[2]);
                count(h3, q[3]);
            }
            for (j, &v) in quads.remainder().iter().enumerate() {
                let hj: &mut [u32; 256] = match j {
                    0 => h0,
                    1 => h1,
                    _ => h2,
                };
                count(hj, v);
            }
            return;
        }
        for (j, &v) in row.iter().enumerate() {
            let k = i64::from(v) - first;
            if (k as u64) < bins as u64 {
                hist[(j & 3) * bins + k as usize] += 1;
            } else if k < 0 {
                out[0] += 1;
            } else {
                out[1] += 1;
            }
        }
    }
}

impl Pixel for f32 {
    const QUANTUM: f64 = 0.0;
    #[inline]
    fn value(self) -> f32 {
        self
    }
}

/// A borrowed `width` × `height` frame, row-major, row 0 first.
#[derive(Clone, Copy, Debug)]
pub struct Image<'a, T> {
    width: usize,
    height: usize,
    data: &'a [T],
}

impl<'a, T: Pixel> Image<'a, T> {
    /// Wraps `data`; an empty frame, a length that is not `width·height`, or a frame over
    /// [`MAX_PIXELS`] is an error naming the frame's size.
    pub fn new(width: usize, height: usize, data: &'a [T]) -> Result<Self> {
        let invalid = |message: String| Error::Invalid {
            key: "frame".into(),
            message,
        };
        if width == 0 || height == 0 {
            return Err(invalid(format!("empty frame ({width} x {height} px)")));
        }
        let n = width
            .checked_mul(height)
            .filter(|&n| n <= MAX_PIXELS)
            .ok_or_else(|| {
                invalid(format!(
                    "frame of {width} x {height} px exceeds the limit of {MAX_PIXELS} pixels"
                ))
            })?;
        if data.len() != n {
            return Err(invalid(format!(
                "{} pixels given for a {width} x {height} frame",
                data.len()
            )));
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Width, px.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, px.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row `y`.
    #[inline]
    pub fn row(&self, y: usize) -> &'a [T] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    /// Pixel (x, y) as f32 (NaN stays NaN).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x].value()
    }

    /// The pixel at flat index `i` = y·width + x (a source's pixel list's), as f32: the same
    /// as `get(i % width, i / width)` without the division.
    #[inline]
    pub fn at_index(&self, i: usize) -> f32 {
        self.data[i].value()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_shapes_are_errors_naming_the_size() {
        let e = Image::<u16>::new(0, 5, &[]).unwrap_err().to_string();
        assert!(e.contains("empty frame (0 x 5 px)"), "{e}");
        let e = Image::new(2, 2, &[1u16, 2, 3]).unwrap_err().to_string();
        assert!(e.contains("3 pixels given for a 2 x 2 frame"), "{e}");
        let e = Image::<f32>::new(1 << 20, 1 << 11, &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("exceeds the limit"), "{e}");
        let img = Image::new(2, 1, &[1.0f32, 2.0]).unwrap();
        assert_eq!(img.get(1, 0), 2.0);
    }

    /// The u16 fast path (four fixed 256-bin arrays) counts exactly what the general f32 path
    /// counts, bin by bin and out of range, for rows of every length mod 4; a histogram that
    /// put one value in the wrong bin must fail.
    #[test]
    fn u16_histogram_matches_the_general_one() {
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u16
        };
        for len in [61usize, 62, 63, 64, 1, 2, 3] {
            let row: Vec<u16> = (0..len).map(|_| 900 + next() % 300).collect();
            // Bins [1000 − ½ + k) of one ADU: values below 1000 and above 1255 fall outside.
            let origin = 999.5;
            let (mut a, mut b) = (vec![0u32; 4 * 256], vec![0u32; 4 * 256]);
            let (mut oa, mut ob) = ([0u32; 2], [0u32; 2]);
            <u16 as Pixel>::histogram(&row, 256, origin, 1.0, &mut a, &mut oa);
            histogram_f32(&row, 256, origin, 1.0, &mut b, &mut ob);
            let merge = |h: &[u32]| -> Vec<u32> {
                (0..256)
                    .map(|k| (0..4).map(|j| h[j * 256 + k]).sum())
                    .collect()
            };
            assert_eq!(merge(&a), merge(&b), "len {len}");
            assert_eq!(oa, ob, "len {len}");
            assert_eq!(a, b, "len {len}: the same sub-histogram per position");
            let mut wrong = merge(&b);
            if let Some(k) = wrong.iter().position(|&c| c > 0) {
                wrong[k] -= 1;
                wrong[(k + 1) % 256] += 1;
                assert_ne!(merge(&a), wrong, "self-test");
            }
        }
    }
}
