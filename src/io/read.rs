//! Frame readers for the centroider: FITS (any 2-D integer or float image, through cfitsio),
//! 16- or 8-bit grey PNG, and EXR (the renderer's `Y` channel). Unsigned 16-bit data stay
//! u16; everything else is read as f32 (cfitsio applies BSCALE/BZERO). NumPy `.npy` too
//! ([`crate::io::npy`]). Each format's reader lives with its writer; this module only picks
//! one by the file's extension.
//!
//! ```
//! use starplate::io::read::{read_frame, FrameData};
//!
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("f.npy");
//! starplate::io::npy::write_npy(&path, 3, 2, &[1, 2, 3, 4, 5, 6])?;
//! let f = read_frame(&path)?;
//! assert_eq!((f.width, f.height), (3, 2));
//! assert_eq!(f.data, FrameData::U16(vec![1, 2, 3, 4, 5, 6]));
//! assert!(read_frame(&dir.path().join("f.jpeg")).is_err()); // named in the error
//! # Ok::<(), starplate::error::Error>(())
//! ```

use std::path::Path;

use crate::error::Result;
use crate::io::exr::read_exr_frame;
use crate::io::fits::read_fits;
use crate::io::frame_data::format_err;
pub use crate::io::frame_data::{FrameData, ReadFrame};
use crate::io::npy::read_npy_frame;
use crate::io::png::read_png;

/// Reads a frame, choosing the reader by the file's extension (`.fits`, `.fit`, `.fts`,
/// `.png`, `.exr`, `.npy`).
pub fn read_frame(path: &Path) -> Result<ReadFrame> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match ext.as_str() {
        "fits" | "fit" | "fts" => read_fits(path),
        "png" => read_png(path),
        "npy" => read_npy_frame(path),
        "exr" => read_exr_frame(path),
        _ => Err(format_err(
            path,
            format!("unknown frame format `.{ext}` (fits, fit, fts, png, exr, npy)"),
        )),
    }
}
