//! 16-bit greyscale PNG output (the `image` crate), row 0 at the top.

use std::io::BufWriter;
use std::path::Path;

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;

/// Writes a `width` × `height` u16 image to `path` as a 16-bit PNG, atomically.
pub fn write_png16(path: &Path, width: u32, height: u32, adu: &[u16]) -> Result<()> {
    write_atomic(path, |tmp| {
        let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width, height, adu.to_vec())
            .ok_or_else(|| Error::Format {
                path: path.to_owned(),
                message: "image size mismatch".into(),
            })?;
        let file = std::fs::File::create(tmp).map_err(|source| Error::Io {
            path: tmp.to_owned(),
            source,
        })?;
        img.write_to(&mut BufWriter::new(file), image::ImageFormat::Png)
            .map_err(|e| Error::Format {
                path: path.to_owned(),
                message: e.to_string(),
            })
    })
}
