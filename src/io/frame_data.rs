//! What a frame reader returns ([`ReadFrame`], [`FrameData`]) and the checks every reader
//! makes before it allocates: a leaf under the format modules (`io::fits`, `io::png`,
//! `io::exr`, `io::npy`) and the dispatch in `io::read`.

use std::path::Path;

use crate::centroid::image::MAX_PIXELS;
use crate::error::{Error, Result};

/// Pixels of a frame read from a file.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameData {
    /// Unsigned 16-bit ADU.
    U16(Vec<u16>),
    /// Floating point.
    F32(Vec<f32>),
}

/// A frame read from a file, with what its header says about the detector.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadFrame {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// Pixels, row-major, row 0 first.
    pub data: FrameData,
    /// `GAIN` (e⁻/ADU), when the header has it.
    pub gain_e_per_adu: Option<f64>,
    /// `SATURATE` (ADU), when the header has it.
    pub saturate_adu: Option<f64>,
}

/// A format error naming `path`.
pub fn format_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Format {
        path: path.to_owned(),
        message: message.into(),
    }
}

/// The most bytes of decoded pixels a file may declare: 4096 × its own size, and never less
/// than 64 MiB. Deflate, the strongest coder these formats use on frames, packs at most
/// ~1032:1 (RFC 1951's 258-byte matches in 2-bit codes); cfitsio's Rice and HCompress stay
/// below that on any frame with noise. So a header that asks for more is lying about its
/// size (a fuzzed 1.7 kB EXR asked for 34 GB), and is refused before anything is allocated.
pub fn decoded_budget_bytes(path: &Path) -> u64 {
    let file = std::fs::metadata(path).map_or(0, |m| m.len());
    file.saturating_mul(4096).max(64 << 20)
}

/// Refuses a `width` × `height` image of `samples` of `bytes` each that the file `path`
/// cannot hold: more than [`MAX_PIXELS`] pixels, or more than [`decoded_budget_bytes`].
pub fn check_declared(
    path: &Path,
    width: usize,
    height: usize,
    samples: usize,
    bytes: usize,
) -> Result<()> {
    let need = (width as u64)
        .saturating_mul(height as u64)
        .saturating_mul(samples.max(1) as u64)
        .saturating_mul(bytes as u64);
    let budget = decoded_budget_bytes(path);
    if need > budget {
        return Err(format_err(
            path,
            format!(
                "the header declares {width} x {height} px ({samples} sample(s) of {bytes} \
                 bytes): {need} bytes, more than a file of this size can hold ({budget})"
            ),
        ));
    }
    Ok(())
}

/// Refuses an empty image or one above [`MAX_PIXELS`], naming the file.
pub fn check_size(path: &Path, width: usize, height: usize) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(format_err(
            path,
            format!("empty image ({width} x {height} px)"),
        ));
    }
    if width.checked_mul(height).is_none_or(|n| n > MAX_PIXELS) {
        return Err(format_err(
            path,
            format!("image of {width} x {height} px exceeds the limit of {MAX_PIXELS} pixels"),
        ));
    }
    Ok(())
}
