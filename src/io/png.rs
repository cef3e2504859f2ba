//! 16-bit greyscale PNG output and 8- or 16-bit grey PNG input (the `image` crate), row 0 at
//! the top.

use std::io::BufWriter;
use std::path::Path;

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;
use crate::io::frame_data::{check_size, decoded_budget_bytes, format_err, FrameData, ReadFrame};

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

/// A grey PNG (8-bit values kept as they are, 16-bit as ADU).
pub fn read_png(path: &Path) -> Result<ReadFrame> {
    let e = |e: image::ImageError| format_err(path, e.to_string());
    let mut reader = image::ImageReader::open(path)
        .map_err(|source| Error::Io {
            path: path.to_owned(),
            source,
        })?
        .with_guessed_format()
        .map_err(|source| Error::Io {
            path: path.to_owned(),
            source,
        })?;
    // The decoder's buffer plus the 16-bit grey copy: at most twice the budget.
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(decoded_budget_bytes(path));
    reader.limits(limits);
    let img = reader.decode().map_err(e)?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    check_size(path, width, height)?;
    let sixteen = matches!(
        img.color(),
        image::ColorType::L16
            | image::ColorType::La16
            | image::ColorType::Rgb16
            | image::ColorType::Rgba16
    );
    let grey = img.into_luma16();
    let mut data = grey.into_raw();
    if !sixteen {
        // 8-bit images widen to 16 bits by ×257; undo that to keep their values.
        data.iter_mut().for_each(|v| *v /= 257);
    }
    Ok(ReadFrame {
        width,
        height,
        data: FrameData::U16(data),
        gain_e_per_adu: None,
        saturate_adu: Some(if sixteen { 65535.0 } else { 255.0 }),
    })
}
