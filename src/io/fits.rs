//! FITS output through cfitsio (the `fitsio` crate): a u16 primary image with the detector and
//! provenance in its header.

use std::path::Path;

use fitsio::images::{ImageDescription, ImageType};
use fitsio::FitsFile;

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;

/// Header values of a frame.
#[derive(Clone, Debug)]
pub struct FitsMeta {
    /// Exposure, s.
    pub exposure_s: f64,
    /// Gain, e⁻/ADU.
    pub gain_e_per_adu: f64,
    /// Read noise, e⁻.
    pub read_noise_e: f64,
    /// Bias, ADU.
    pub bias_adu: f64,
    /// Saturation level (the ADC's largest value), ADU.
    pub saturate_adu: f64,
    /// Noise seed.
    pub seed: u64,
    /// Frame index.
    pub frame: u32,
    /// Backend name.
    pub backend: String,
    /// Adapter description.
    pub adapter: String,
}

/// FITS header cards hold at most 68 characters of string value.
fn card(s: &str) -> String {
    s.chars().take(68).collect()
}

/// Writes a `width` × `height` u16 image (row-major, row 0 first) to `path`, atomically.
pub fn write_fits(
    path: &Path,
    width: u32,
    height: u32,
    adu: &[u16],
    meta: &FitsMeta,
) -> Result<()> {
    write_atomic(path, |tmp| {
        let err = |e: fitsio::errors::Error| Error::Format {
            path: path.to_owned(),
            message: e.to_string(),
        };
        let desc = ImageDescription {
            data_type: ImageType::UnsignedShort,
            dimensions: &[height as usize, width as usize],
        };
        let mut f = FitsFile::create(tmp)
            .with_custom_primary(&desc)
            .open()
            .map_err(err)?;
        let hdu = f.primary_hdu().map_err(err)?;
        hdu.write_image(&mut f, adu).map_err(err)?;
        hdu.write_key(&mut f, "EXPTIME", (meta.exposure_s, "exposure time [s]"))
            .map_err(err)?;
        hdu.write_key(
            &mut f,
            "GAIN",
            (meta.gain_e_per_adu, "conversion gain [e-/ADU]"),
        )
        .map_err(err)?;
        hdu.write_key(&mut f, "RDNOISE", (meta.read_noise_e, "read noise [e-]"))
            .map_err(err)?;
        hdu.write_key(&mut f, "BIAS", (meta.bias_adu, "bias [ADU]"))
            .map_err(err)?;
        hdu.write_key(
            &mut f,
            "SATURATE",
            (meta.saturate_adu, "saturation level [ADU]"),
        )
        .map_err(err)?;
        hdu.write_key(
            &mut f,
            "SEED",
            (meta.seed.to_string(), "noise seed (Philox4x32-10 key)"),
        )
        .map_err(err)?;
        hdu.write_key(
            &mut f,
            "FRAMEIDX",
            (i64::from(meta.frame), "frame index (RNG counter word)"),
        )
        .map_err(err)?;
        hdu.write_key(
            &mut f,
            "BACKEND",
            (card(&meta.backend), "starplate render backend"),
        )
        .map_err(err)?;
        hdu.write_key(&mut f, "ADAPTER", (card(&meta.adapter), "GPU adapter"))
            .map_err(err)?;
        hdu.write_key(
            &mut f,
            "CREATOR",
            (
                format!("starplate {}", env!("CARGO_PKG_VERSION")),
                "software",
            ),
        )
        .map_err(err)?;
        hdu.write_key(
            &mut f,
            "PIXOFFS",
            (1.0, "FITS pixel = starplate 0-based pixel + PIXOFFS"),
        )
        .map_err(err)?;
        hdu.write_key(
            &mut f,
            "PIXCONV",
            ("0-based, pixel i covers [i-0.5,i+0.5)", "truth convention"),
        )
        .map_err(err)?;
        Ok(())
    })
}
