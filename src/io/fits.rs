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
    /// The celestial WCS of a star-sensor frame of the sky, if it has one.
    pub wcs: Option<Wcs>,
}

/// A FITS celestial WCS, gnomonic (`RA---TAN`, `DEC--TAN`; Calabretta & Greisen 2002, A&A 395,
/// 1077): pixel p (1-based) → intermediate (x, y) = CD·(p − CRPIX), degrees, which are the
/// standard coordinates ξ (east) and η (north) of the tangent plane at CRVAL.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wcs {
    /// Reference pixel, 1-based (the principal point + 1).
    pub crpix: [f64; 2],
    /// Boresight (RA, Dec), deg.
    pub crval_deg: [f64; 2],
    /// Rows: ∂(ξ, η)/∂(column, row), deg/px.
    pub cd: [[f64; 2]; 2],
}

impl Wcs {
    /// The WCS of a sensor of focal length `focal_px` (px) with its principal point at
    /// (cx, cy) (0-based) pointed at (RA, Dec, roll) (rad; `sky::attitude`'s convention: image
    /// +x is the sensor's +Y, right = −east·cos φ + north·sin φ, and +y its +Z, down = −up).
    /// A pixel offset (dx, dy) is the tangent-plane point t_y·right + t_z·down with
    /// (t_y, t_z) = (dx, dy)/f, so ξ = −(dx cos φ + dy sin φ)/f and η = (dx sin φ − dy cos φ)/f.
    /// Exact for the renderer's pinhole camera (it has no distortion yet; SIP terms come with it).
    pub fn for_sensor(focal_px: f64, cx: f64, cy: f64, ra: f64, dec: f64, roll: f64) -> Self {
        let k = 180.0 / std::f64::consts::PI / focal_px;
        let (s, c) = roll.sin_cos();
        Self {
            crpix: [cx + 1.0, cy + 1.0],
            crval_deg: [ra.to_degrees().rem_euclid(360.0), dec.to_degrees()],
            cd: [[-c * k, -s * k], [s * k, -c * k]],
        }
    }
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
        if let Some(w) = &meta.wcs {
            let keys_f: [(&str, f64, &str); 8] = [
                (
                    "CRPIX1",
                    w.crpix[0],
                    "reference pixel (1-based): principal point",
                ),
                ("CRPIX2", w.crpix[1], "reference pixel (1-based)"),
                ("CRVAL1", w.crval_deg[0], "boresight RA [deg]"),
                ("CRVAL2", w.crval_deg[1], "boresight Dec [deg]"),
                ("CD1_1", w.cd[0][0], "d(xi)/d(column) [deg/px]"),
                ("CD1_2", w.cd[0][1], "d(xi)/d(row) [deg/px]"),
                ("CD2_1", w.cd[1][0], "d(eta)/d(column) [deg/px]"),
                ("CD2_2", w.cd[1][1], "d(eta)/d(row) [deg/px]"),
            ];
            hdu.write_key(&mut f, "WCSAXES", (2i64, "celestial WCS"))
                .map_err(err)?;
            for (k, v, c) in [
                ("CTYPE1", "RA---TAN", "gnomonic"),
                ("CTYPE2", "DEC--TAN", "gnomonic"),
                ("CUNIT1", "deg", ""),
                ("CUNIT2", "deg", ""),
                ("RADESYS", "ICRS", "reference frame"),
            ] {
                hdu.write_key(&mut f, k, (v, c)).map_err(err)?;
            }
            for (k, v, c) in keys_f {
                hdu.write_key(&mut f, k, (v, c)).map_err(err)?;
            }
        }
        Ok(())
    })
}
