//! FITS output through cfitsio (the `fitsio` crate): a u16 primary image with the detector and
//! provenance in its header.

use std::path::Path;

use fitsio::hdu::HduInfo;
use fitsio::images::{ImageDescription, ImageType};
use fitsio::FitsFile;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;
use crate::io::frame_data::{check_declared, check_size, format_err, FrameData, ReadFrame};
use crate::sky::starfield::SkySpec;

/// Tile compression of FITS frames (cfitsio's; the image then sits in a compressed
/// extension after an empty primary HDU, which astropy, ds9 and cfitsio read transparently).
#[derive(
    Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum FitsCompression {
    /// Uncompressed primary image.
    #[default]
    None,
    /// Rice (lossless for integers; ~2× on noisy frames).
    Rice,
    /// GZIP of each tile (lossless).
    Gzip,
    /// H-compress, lossless (scale 0).
    Hcompress,
}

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
    /// Tile compression of the file.
    pub compression: FitsCompression,
    /// The epoch of a sky frame's star positions, Julian years: written as `MJD-OBS` and
    /// `DATE-OBS` (FITS 4.0 §8.4: the time of the observation, which fixes where proper motion
    /// has taken each star).
    pub epoch_jyear: Option<f64>,
}

/// Modified Julian Date of Julian epoch `jyear` (TT): J2000.0 = MJD 51544.5, 365.25 days a
/// Julian year (IAU 1976; Lieske 1979, A&A 73, 282).
pub fn mjd_of_jyear(jyear: f64) -> f64 {
    51544.5 + (jyear - 2000.0) * 365.25
}

/// ISO-8601 `YYYY-MM-DDThh:mm:ss.sss` of MJD `mjd` (proleptic Gregorian calendar; the
/// civil-from-days algorithm of Hinnant, "chrono-compatible low-level date algorithms").
pub fn iso_of_mjd(mjd: f64) -> String {
    let ms_total = (mjd * 86_400_000.0).round() as i64;
    let days = ms_total.div_euclid(86_400_000);
    let ms = ms_total.rem_euclid(86_400_000);
    // MJD 0 = 1858-11-17; days from 1970-01-01 = days − 40587.
    let z = days - 40_587 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    let (h, rest) = (ms / 3_600_000, ms % 3_600_000);
    let (mi, rest) = (rest / 60_000, rest % 60_000);
    let (s, milli) = (rest / 1000, rest % 1000);
    format!("{y:04}-{m:02}-{d:02}T{h:02}:{mi:02}:{s:02}.{milli:03}")
}

/// A FITS celestial WCS, gnomonic (`RA---TAN`, `DEC--TAN`; Calabretta & Greisen 2002, A&A 395,
/// 1077): pixel p (1-based) → intermediate (x, y) = CD·(p − CRPIX), degrees, which are the
/// standard coordinates ξ (east) and η (north) of the tangent plane at CRVAL. With [`Sip`]
/// terms (`RA---TAN-SIP`; Shupe et al. 2005, ADASS XIV, 491) the offsets u = p − CRPIX are
/// first moved by the distortion polynomials: (x, y) = CD·(u + A(u, v), v + B(u, v)).
#[derive(Clone, Debug, PartialEq)]
pub struct Wcs {
    /// Reference pixel, 1-based.
    pub crpix: [f64; 2],
    /// Boresight (RA, Dec), deg.
    pub crval_deg: [f64; 2],
    /// Rows: ∂(ξ, η)/∂(column, row), deg/px.
    pub cd: [[f64; 2]; 2],
    /// The distortion polynomials, if the optics have any.
    pub sip: Option<Sip>,
}

/// SIP forward polynomials: A(u, v) = Σ a_pq·u^p·v^q over 2 ≤ p + q ≤ order, B likewise.
#[derive(Clone, Debug, PartialEq)]
pub struct Sip {
    /// Highest total degree.
    pub order: usize,
    /// ((p, q), a_pq), px^(1 − p − q).
    pub a: Vec<((usize, usize), f64)>,
    /// ((p, q), b_pq).
    pub b: Vec<((usize, usize), f64)>,
    /// The fit's worst residual on its grid, px (written as `SIPRESID`).
    pub residual_px: f64,
}

impl Sip {
    /// (A(u, v), B(u, v)), px.
    pub fn eval(&self, u: f64, v: f64) -> (f64, f64) {
        let f = |c: &[((usize, usize), f64)]| -> f64 {
            c.iter()
                .map(|&((p, q), k)| k * u.powi(p as i32) * v.powi(q as i32))
                .sum()
        };
        (f(&self.a), f(&self.b))
    }
}

/// SIP's order for the rig's optics: the first term left out of a Brown–Conrady inverse of
/// order 5 is ~3k²r⁴ of k r² (k ≤ 0.05, r ≤ 0.15 normalised), under 1e-6 px on 2048 px.
/// Stronger lenses fit worse: each header states its fit's worst residual (`SIPRESID`).
pub const SIP_ORDER: usize = 5;

impl Wcs {
    /// The celestial WCS of a `w` × `h` star-sensor frame of the sky scene `sky`: the
    /// pointing (quaternion or RA, Dec, roll) on the frame's centre. The rig's optics (the
    /// collimator's distortion unless the plate precompensates it, the sensor's principal
    /// point, rotation and distortion) go into CRPIX, CD and SIP terms
    /// ([`Wcs::with_distortion`]): a pixel's sky position is the catalogue position of the
    /// star whose pinhole lands there.
    pub fn of_sky_scene(sky: &SkySpec, w: u32, h: u32) -> Self {
        let (ra, dec, roll) = sky.attitude.ra_dec_roll();
        let geo = sky.geometry;
        let f_px = geo.camera.focal_px;
        let (cx, cy) = (0.5 * (f64::from(w) - 1.0), 0.5 * (f64::from(h) - 1.0));
        let plain = Self::for_sensor(f_px, cx, cy, ra, dec, roll);
        let precompensated = sky.plate_precompensated;
        let collimator_bends = !precompensated && !geo.collimator.distortion.is_none();
        let offset = sky.principal_offset_px != [0.0, 0.0];
        if geo.camera.is_ideal() && !collimator_bends && !offset {
            return plain;
        }
        // The ideal offset of what pixel (x, y) sees: its star's intended tangents × f/p.
        let f_c = geo.collimator.focal_length_mm;
        let ideal = |x: f64, y: f64| {
            let s = geo.camera.unit_vector(x, y);
            let (tx, ty) = if collimator_bends {
                let (px, py) = geo.collimator.plate_of_direction(s).unwrap_or((0.0, 0.0));
                (px / f_c, -py / f_c)
            } else {
                (s[1] / s[0], s[2] / s[0])
            };
            (f_px * tx, f_px * ty)
        };
        let (mut wcs, _) = plain.with_distortion(ideal, w, h);
        if geo.camera.distortion.is_none() && !collimator_bends {
            wcs.sip = None; // rotation and offset alone are affine: CRPIX and CD hold them
        }
        wcs
    }
}

impl Wcs {
    /// The WCS of a sensor of focal length `focal_px` (px) with its principal point at
    /// (cx, cy) (0-based) pointed at (RA, Dec, roll) (rad; `sky::pointing`'s convention: image
    /// +x is the sensor's +Y, right = −east·cos φ + north·sin φ, and +y its +Z, down = −up).
    /// A pixel offset (dx, dy) is the tangent-plane point t_y·right + t_z·down with
    /// (t_y, t_z) = (dx, dy)/f, so ξ = −(dx cos φ + dy sin φ)/f and η = (dx sin φ − dy cos φ)/f.
    /// Exact for an ideal camera; [`Wcs::with_distortion`] adds the real optics.
    pub fn for_sensor(focal_px: f64, cx: f64, cy: f64, ra: f64, dec: f64, roll: f64) -> Self {
        let k = 180.0 / std::f64::consts::PI / focal_px;
        let (s, c) = roll.sin_cos();
        Self {
            crpix: [cx + 1.0, cy + 1.0],
            crval_deg: [ra.to_degrees().rem_euclid(360.0), dec.to_degrees()],
            cd: [[-c * k, -s * k], [s * k, -c * k]],
            sip: None,
        }
    }

    /// This WCS for optics whose pixel (x, y) (0-based) shows the point that the plain
    /// WCS puts at `ideal(x, y)` + CRPIX − 1: the ideal pixel offset of what the real pixel
    /// sees. The affine part goes into CRPIX and CD (the reference pixel moves to where the
    /// ideal offset is zero, CD takes the Jacobian there), the rest into SIP polynomials of
    /// [`SIP_ORDER`], fitted by least squares on a 33 × 33 grid over the `w` × `h` frame.
    /// Returns the worst residual of the fit on the grid, px.
    pub fn with_distortion(
        &self,
        ideal: impl Fn(f64, f64) -> (f64, f64),
        w: u32,
        h: u32,
    ) -> (Self, f64) {
        use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
        let jac = |x: f64, y: f64| {
            let e = 1e-3;
            let (a, b) = (ideal(x + e, y), ideal(x - e, y));
            let (c, d) = (ideal(x, y + e), ideal(x, y - e));
            Matrix2::new(
                (a.0 - b.0) / (2.0 * e),
                (c.0 - d.0) / (2.0 * e),
                (a.1 - b.1) / (2.0 * e),
                (c.1 - d.1) / (2.0 * e),
            )
        };
        // The reference pixel: ideal(p0) = 0, by Newton from the plain CRPIX.
        let mut p0 = Vector2::new(self.crpix[0] - 1.0, self.crpix[1] - 1.0);
        for _ in 0..50 {
            let r = ideal(p0.x, p0.y);
            let step = jac(p0.x, p0.y)
                .try_inverse()
                .map_or(Vector2::zeros(), |j| j * Vector2::new(r.0, r.1));
            p0 -= step;
            if step.norm() < 1e-12 {
                break;
            }
        }
        let m = jac(p0.x, p0.y);
        let m_inv = m.try_inverse().unwrap_or_else(Matrix2::identity);
        // S(q) = M⁻¹·ideal(p0 + q) − q: no constant or linear part at q = 0.
        let terms: Vec<(usize, usize)> = (2..=SIP_ORDER)
            .flat_map(|n| (0..=n).map(move |q| (n - q, q)))
            .collect();
        let scale = 0.5 * f64::from(w.max(h));
        let n = 33;
        let mut rows = Vec::new();
        let mut sa = Vec::new();
        let mut sb = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let x = -0.5 + f64::from(w) * i as f64 / (n - 1) as f64;
                let y = -0.5 + f64::from(h) * j as f64 / (n - 1) as f64;
                let q = Vector2::new(x - p0.x, y - p0.y);
                let id = ideal(x, y);
                let s = m_inv * Vector2::new(id.0, id.1) - q;
                let (zu, zv) = (q.x / scale, q.y / scale);
                rows.extend(
                    terms
                        .iter()
                        .map(|&(p, qq)| zu.powi(p as i32) * zv.powi(qq as i32)),
                );
                sa.push(s.x);
                sb.push(s.y);
            }
        }
        let design = DMatrix::from_row_slice(n * n, terms.len(), &rows);
        let svd = design.clone().svd(true, true);
        let solve = |t: &[f64]| -> DVector<f64> {
            svd.solve(&DVector::from_column_slice(t), 1e-14)
                .unwrap_or_else(|_| DVector::zeros(terms.len()))
        };
        let (ca, cb) = (solve(&sa), solve(&sb));
        let fa = &design * &ca;
        let fb = &design * &cb;
        let worst = (0..n * n)
            .map(|k| (fa[k] - sa[k]).hypot(fb[k] - sb[k]))
            .fold(0.0, f64::max);
        let coef = |c: &DVector<f64>| -> Vec<((usize, usize), f64)> {
            terms
                .iter()
                .zip(c.iter())
                .map(|(&(p, q), &k)| ((p, q), k / scale.powi((p + q) as i32)))
                .collect()
        };
        let cd = Matrix2::new(self.cd[0][0], self.cd[0][1], self.cd[1][0], self.cd[1][1]) * m;
        (
            Self {
                crpix: [p0.x + 1.0, p0.y + 1.0],
                crval_deg: self.crval_deg,
                cd: [[cd[(0, 0)], cd[(0, 1)]], [cd[(1, 0)], cd[(1, 1)]]],
                sip: Some(Sip {
                    order: SIP_ORDER,
                    a: coef(&ca),
                    b: coef(&cb),
                    residual_px: worst,
                }),
            },
            worst,
        )
    }
}

/// FITS header cards hold at most 68 characters of string value.
fn card(s: &str) -> String {
    s.chars().take(68).collect()
}

/// The value of a header card.
#[derive(Clone, Debug, PartialEq)]
pub enum CardValue {
    /// A real number.
    Float(f64),
    /// An integer.
    Int(i64),
    /// A string (at most 68 characters).
    Str(String),
}

/// One header card: key, value and comment.
#[derive(Clone, Debug, PartialEq)]
pub struct Card {
    /// The keyword (at most 8 characters).
    pub key: String,
    /// Its value.
    pub value: CardValue,
    /// Its comment.
    pub comment: String,
}

/// The header cards of a frame, in the order [`write_fits`] writes them (after the image's own
/// SIMPLE/BITPIX/NAXIS cards): the detector, the provenance, the pixel convention and, for a
/// star-sensor frame of the sky, the celestial WCS. The Python module's `Frame.header` is this.
pub fn header_cards(meta: &FitsMeta) -> Vec<Card> {
    let mut cards = Vec::new();
    let mut push = |key: &str, value: CardValue, comment: &str| {
        cards.push(Card {
            key: key.to_owned(),
            value,
            comment: comment.to_owned(),
        })
    };
    use CardValue::{Float, Int, Str};
    push("EXPTIME", Float(meta.exposure_s), "exposure time [s]");
    push(
        "GAIN",
        Float(meta.gain_e_per_adu),
        "conversion gain [e-/ADU]",
    );
    push("RDNOISE", Float(meta.read_noise_e), "read noise [e-]");
    push("BIAS", Float(meta.bias_adu), "bias [ADU]");
    push(
        "SATURATE",
        Float(meta.saturate_adu),
        "saturation level [ADU]",
    );
    push(
        "SEED",
        Str(meta.seed.to_string()),
        "noise seed (Philox4x32-10 key)",
    );
    push(
        "FRAMEIDX",
        Int(i64::from(meta.frame)),
        "frame index (RNG counter word)",
    );
    push(
        "BACKEND",
        Str(card(&meta.backend)),
        "starplate render backend",
    );
    push("ADAPTER", Str(card(&meta.adapter)), "GPU adapter");
    push(
        "CREATOR",
        Str(format!("starplate {}", env!("CARGO_PKG_VERSION"))),
        "software",
    );
    push(
        "PIXOFFS",
        Float(1.0),
        "FITS pixel = starplate 0-based pixel + PIXOFFS",
    );
    push(
        "PIXCONV",
        Str("0-based, pixel i covers [i-0.5,i+0.5)".into()),
        "truth convention",
    );
    if let Some(w) = &meta.wcs {
        push("WCSAXES", Int(2), "celestial WCS");
        let (ct1, ct2) = if w.sip.is_some() {
            ("RA---TAN-SIP", "DEC--TAN-SIP")
        } else {
            ("RA---TAN", "DEC--TAN")
        };
        for (k, v, c) in [
            ("CTYPE1", ct1, "gnomonic"),
            ("CTYPE2", ct2, "gnomonic"),
            ("CUNIT1", "deg", ""),
            ("CUNIT2", "deg", ""),
            ("RADESYS", "ICRS", "reference frame"),
        ] {
            push(k, Str(v.into()), c);
        }
        for (k, v, c) in [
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
        ] {
            push(k, Float(v), c);
        }
        if let Some(jyear) = meta.epoch_jyear {
            let mjd = mjd_of_jyear(jyear);
            push(
                "MJD-OBS",
                Float(mjd),
                "epoch of the star positions [MJD, TT]",
            );
            push(
                "DATE-OBS",
                Str(iso_of_mjd(mjd)),
                "epoch of the star positions (TT)",
            );
            push(
                "TIMESYS",
                Str("TT".into()),
                "time scale of MJD-OBS, DATE-OBS",
            );
        }
        if let Some(sip) = &w.sip {
            push(
                "SIPRESID",
                Float(sip.residual_px),
                "worst SIP fit residual on a 33x33 grid [px]",
            );
            for (name, terms) in [("A", &sip.a), ("B", &sip.b)] {
                push(
                    &format!("{name}_ORDER"),
                    Int(sip.order as i64),
                    "SIP polynomial order",
                );
                for &((p, q), k) in terms.iter() {
                    push(&format!("{name}_{p}_{q}"), Float(k), "");
                }
            }
        }
    }
    cards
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
        use FitsCompression as C;
        // cfitsio's extended file name asks for tile compression (one row a tile); the
        // image then goes into a compressed extension behind an empty primary HDU.
        let spec = match meta.compression {
            C::None => None,
            C::Rice => Some("[compress R]"),
            C::Gzip => Some("[compress G]"),
            C::Hcompress => Some("[compress H]"),
        };
        let (mut f, hdu) = match spec {
            None => {
                let mut f = FitsFile::create(tmp)
                    .with_custom_primary(&desc)
                    .open()
                    .map_err(err)?;
                let hdu = f.primary_hdu().map_err(err)?;
                (f, hdu)
            }
            Some(spec) => {
                let mut f = FitsFile::create(format!("{}{spec}", tmp.display()))
                    .open()
                    .map_err(err)?;
                let hdu = f.create_image("FRAME", &desc).map_err(err)?;
                (f, hdu)
            }
        };
        hdu.write_image(&mut f, adu).map_err(err)?;
        for c in header_cards(meta) {
            match c.value {
                CardValue::Float(v) => hdu.write_key(&mut f, &c.key, (v, c.comment.as_str())),
                CardValue::Int(v) => hdu.write_key(&mut f, &c.key, (v, c.comment.as_str())),
                CardValue::Str(v) => hdu.write_key(&mut f, &c.key, (v, c.comment.as_str())),
            }
            .map_err(err)?;
        }
        Ok(())
    })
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

#[cfg(test)]
mod time_tests {
    use super::{iso_of_mjd, mjd_of_jyear};

    #[test]
    fn epochs_become_the_calendar_dates_of_their_definitions() {
        // J2000.0 is 2000 January 1.5 TT (MJD 51544.5); MJD 0 is 1858 November 17.0.
        assert_eq!(mjd_of_jyear(2000.0), 51544.5);
        assert_eq!(iso_of_mjd(51544.5), "2000-01-01T12:00:00.000");
        assert_eq!(iso_of_mjd(0.0), "1858-11-17T00:00:00.000");
        // Hipparcos' epoch J1991.25 = JD 2448349.0625 (ESA 1997, vol. 1 §1.2.3).
        assert!((mjd_of_jyear(1991.25) - (2_448_349.062_5 - 2_400_000.5)).abs() < 1e-9);
        assert_eq!(iso_of_mjd(mjd_of_jyear(1991.25)), "1991-04-02T13:30:00.000");
        // A leap day and the turn of a century that is not a leap year.
        assert_eq!(iso_of_mjd(51603.0), "2000-02-29T00:00:00.000");
        // MJD 15078 is 1900-02-28 and the next day is March 1st (Python datetime agrees).
        assert_eq!(iso_of_mjd(15078.0), "1900-02-28T00:00:00.000");
        assert_eq!(iso_of_mjd(15079.0), "1900-03-01T00:00:00.000");
    }
}
