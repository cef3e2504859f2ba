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
}

impl Pixel for u16 {
    const QUANTUM: f64 = 1.0;
    #[inline]
    fn value(self) -> f32 {
        f32::from(self)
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
        let e = Image::<f32>::new(1 << 20, 1 << 11, &[]).unwrap_err().to_string();
        assert!(e.contains("exceeds the limit"), "{e}");
        let img = Image::new(2, 1, &[1.0f32, 2.0]).unwrap();
        assert_eq!(img.get(1, 0), 2.0);
    }
}
