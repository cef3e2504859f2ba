//! Frame readers for the centroider: FITS (any 2-D integer or float image, through cfitsio),
//! 16- or 8-bit grey PNG, and EXR (the renderer's `Y` channel). Unsigned 16-bit data stay
//! u16; everything else is read as f32 (cfitsio applies BSCALE/BZERO). NumPy `.npy` too
//! ([`crate::io::npy`]).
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

use fitsio::hdu::HduInfo;
use fitsio::images::ImageType;
use fitsio::FitsFile;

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

fn format_err(path: &Path, message: impl Into<String>) -> Error {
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
        "npy" => {
            let (width, height, data) = crate::io::npy::read_npy(path)?;
            check_size(path, width, height)?;
            Ok(ReadFrame {
                width,
                height,
                data,
                gain_e_per_adu: None,
                saturate_adu: None,
            })
        }
        "exr" => {
            let (w, h, v) = crate::io::exr::read_exr(path)?;
            check_size(path, w as usize, h as usize)?;
            Ok(ReadFrame {
                width: w as usize,
                height: h as usize,
                data: FrameData::F32(v),
                gain_e_per_adu: None,
                saturate_adu: None,
            })
        }
        _ => Err(format_err(
            path,
            format!("unknown frame format `.{ext}` (fits, fit, fts, png, exr, npy)"),
        )),
    }
}

/// The first HDU holding a 2-D image (or 3-D with one plane), read whole.
pub fn read_fits(path: &Path) -> Result<ReadFrame> {
    if !path.exists() {
        return Err(Error::Io {
            path: path.to_owned(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    let err = |e: fitsio::errors::Error| format_err(path, e.to_string());
    let mut f = FitsFile::open(path).map_err(err)?;
    let n = f.num_hdus().map_err(err)?;
    for i in 0..n {
        let hdu = f.hdu(i).map_err(err)?;
        let HduInfo::ImageInfo { shape, image_type } = &hdu.info else {
            continue;
        };
        let dims: Vec<usize> = shape.iter().copied().filter(|&d| d != 1).collect();
        if shape.is_empty() {
            continue;
        }
        if dims.len() != 2 {
            return Err(format_err(
                path,
                format!(
                    "HDU {i} is a {}-D image {shape:?}; a 2-D frame is needed",
                    shape.len()
                ),
            ));
        }
        let (height, width) = (dims[0], dims[1]);
        check_size(path, width, height)?;
        let u16_data = *image_type == ImageType::UnsignedShort;
        check_declared(path, width, height, 1, if u16_data { 2 } else { 4 })?;
        let data = if u16_data {
            FrameData::U16(hdu.read_image(&mut f).map_err(err)?)
        } else {
            FrameData::F32(hdu.read_image(&mut f).map_err(err)?)
        };
        let key = |f: &mut FitsFile, k: &str| hdu.read_key::<f64>(f, k).ok();
        return Ok(ReadFrame {
            width,
            height,
            data,
            gain_e_per_adu: key(&mut f, "GAIN").filter(|g| *g > 0.0 && g.is_finite()),
            saturate_adu: key(&mut f, "SATURATE").filter(|s| s.is_finite()),
        });
    }
    Err(format_err(path, "no image HDU in the file"))
}

fn read_png(path: &Path) -> Result<ReadFrame> {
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
