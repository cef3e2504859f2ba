//! Truth files: every star of the scene with its position (DESIGN.md §4 pixel convention),
//! electrons, PSF width and where it lies relative to the frame. CSV and JSON.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::atomic::write_bytes_atomic;
use crate::model::sensor::CosmicRay;
use crate::truth::InjectedKind;
use crate::truth::{electrons_in_frame, placement, Placement, TruthStar};

/// One row of the truth table.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TruthRow {
    /// Star id.
    pub id: u32,
    /// Column, px (0-based; pixel i covers [i − ½, i + ½)).
    pub x_px: f64,
    /// Row, px.
    pub y_px: f64,
    /// Magnitude, if given.
    pub mag: Option<f64>,
    /// Expected electrons of the whole star.
    pub electrons_e: f64,
    /// Expected electrons landing on the frame.
    pub electrons_in_frame_e: f64,
    /// PSF σ, px.
    pub sigma_px: f64,
    /// inside / partial / outside.
    pub placement: Placement,
    /// HIP number (sky scenes; empty otherwise, as are the columns below).
    #[serde(default)]
    pub hip: Option<u32>,
    /// Catalogue Johnson V.
    #[serde(default)]
    pub v_mag: Option<f64>,
    /// B−V.
    #[serde(default)]
    pub b_v: Option<f64>,
    /// Black-body temperature, K.
    #[serde(default)]
    pub teff_k: Option<f64>,
    /// Plate x, mm (right, seen from the collimator).
    #[serde(default)]
    pub plate_x_mm: Option<f64>,
    /// Plate y, mm (up).
    #[serde(default)]
    pub plate_y_mm: Option<f64>,
    /// Field angle along the image's x, deg.
    #[serde(default)]
    pub field_x_deg: Option<f64>,
    /// Field angle along the image's y (down), deg.
    #[serde(default)]
    pub field_y_deg: Option<f64>,
    /// Band-pass filter of the rig.
    #[serde(default)]
    pub filter: Option<String>,
    /// ND optical density.
    #[serde(default)]
    pub nd_od: Option<f64>,
    /// V magnitude the sensor sees.
    #[serde(default)]
    pub simulated_v_mag: Option<f64>,
    /// ND quantisation error, mag.
    #[serde(default)]
    pub quantisation_error_mag: Option<f64>,
    /// ND non-flatness error, mag.
    #[serde(default)]
    pub nonflat_error_mag: Option<f64>,
    /// Colour error, mag.
    #[serde(default)]
    pub colour_error_mag: Option<f64>,
    /// Electrons the star itself would give.
    #[serde(default)]
    pub star_electrons_e: Option<f64>,
    /// Electrons per band over 400–1100 nm, `;`-separated.
    #[serde(default)]
    pub band_electrons_e: Option<String>,
    /// HIP numbers merged into this pinhole, `;`-separated.
    #[serde(default)]
    pub merged_hip: Option<String>,
    /// Injected error (`[inject]`): perturbed, missing or false; empty when none.
    #[serde(default)]
    pub injected: Option<InjectedKind>,
    /// Where the frame shows the star, px (a missing star: its nominal place).
    #[serde(default)]
    pub rendered_x_px: Option<f64>,
    /// Where the frame shows the star, row, px.
    #[serde(default)]
    pub rendered_y_px: Option<f64>,
    /// Electrons the frame shows of the star.
    #[serde(default)]
    pub rendered_electrons_e: Option<f64>,
    /// The rms wavelength of the star's detected photons, nm: the colour of its atlas PSF
    /// (sky scenes; empty for others, which the atlas draws in its reference spectrum).
    #[serde(default)]
    pub rms_wavelength_nm: Option<f64>,
    /// Right ascension (ICRS) at `epoch_jyear`, deg (sky scenes; `SkyTruth::ra_deg`).
    #[serde(default)]
    pub ra_deg: Option<f64>,
    /// Declination (ICRS) at `epoch_jyear`, deg.
    #[serde(default)]
    pub dec_deg: Option<f64>,
    /// The epoch of `ra_deg`, `dec_deg`, Julian years.
    #[serde(default)]
    pub epoch_jyear: Option<f64>,
}

/// The truth rows of `stars` on a `width` × `height` frame.
pub fn truth_rows(stars: &[TruthStar], width: u32, height: u32) -> Vec<TruthRow> {
    stars
        .iter()
        .map(|s| {
            let d = s.on_detector();
            let k = s.sky.as_deref();
            TruthRow {
                id: s.id,
                x_px: s.x_px,
                y_px: s.y_px,
                mag: s.mag,
                electrons_e: s.electrons_e,
                electrons_in_frame_e: electrons_in_frame(&d, width, height),
                sigma_px: s.sigma_px,
                placement: placement(&d, width, height),
                hip: k.map(|k| k.hip),
                v_mag: k.map(|k| k.v_mag),
                b_v: k.map(|k| k.b_v),
                teff_k: k.map(|k| k.teff_k),
                plate_x_mm: k.map(|k| k.plate_x_mm),
                plate_y_mm: k.map(|k| k.plate_y_mm),
                field_x_deg: k.map(|k| k.field_x_deg),
                field_y_deg: k.map(|k| k.field_y_deg),
                filter: k.map(|k| k.filter.clone()),
                nd_od: k.map(|k| k.nd_od),
                simulated_v_mag: k.map(|k| k.simulated_v_mag),
                quantisation_error_mag: k.map(|k| k.quantisation_error_mag),
                nonflat_error_mag: k.map(|k| k.nonflat_error_mag),
                colour_error_mag: k.map(|k| k.colour_error_mag),
                star_electrons_e: k.map(|k| k.star_electrons_e),
                band_electrons_e: k.map(|k| {
                    k.band_electrons_e
                        .iter()
                        .map(|e| format!("{e:.6e}"))
                        .collect::<Vec<_>>()
                        .join(";")
                }),
                merged_hip: k.map(|k| k.merged_hip.clone()),
                injected: s.injected.map(|i| i.kind),
                rendered_x_px: s.injected.map(|i| i.rendered_x_px),
                rendered_y_px: s.injected.map(|i| i.rendered_y_px),
                rendered_electrons_e: s.injected.map(|i| i.rendered_electrons_e),
                rms_wavelength_nm: k.map(|k| k.rms_wavelength_nm),
                ra_deg: k.map(|k| k.ra_deg),
                dec_deg: k.map(|k| k.dec_deg),
                epoch_jyear: k.map(|k| k.epoch_jyear),
            }
        })
        .collect()
}

/// The JSON truth document.
#[derive(Serialize)]
struct TruthDoc<'a> {
    frame: u32,
    seed: u64,
    width_px: u32,
    height_px: u32,
    pixel_convention: &'static str,
    stars: &'a [TruthRow],
    /// The frame's cosmic-ray hits (track ends in px, charge in e⁻).
    cosmic_rays: &'a [CosmicRay],
    /// The view's own truth (prism tilts and return spots of the error-measurement path).
    #[serde(skip_serializing_if = "Option::is_none")]
    view: Option<&'a serde_json::Value>,
}

/// What a truth JSON holds beside its star rows.
#[derive(Clone, Copy, Debug, Default)]
pub struct TruthExtras<'a> {
    /// The frame's cosmic-ray hits.
    pub cosmic_rays: &'a [CosmicRay],
    /// The view's truth, if the frame is one of the error-measurement path's.
    pub view: Option<&'a serde_json::Value>,
}

/// The pixel convention, as written into every truth file.
pub const PIXEL_CONVENTION: &str =
    "0-based; pixel (i, j) covers [i-1/2, i+1/2) x [j-1/2, j+1/2); x is the column, y the row";

/// The truth CSV's columns, in its order (the header [`write_truth_csv`] writes).
pub fn truth_columns(row: &TruthRow) -> Vec<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let bytes = w
        .serialize(row)
        .ok()
        .and_then(|()| w.into_inner().ok())
        .unwrap_or_default();
    let text = String::from_utf8_lossy(&bytes);
    text.lines()
        .next()
        .unwrap_or_default()
        .split(',')
        .map(str::to_owned)
        .collect()
}

/// Writes `rows` as CSV to `path`, atomically.
pub fn write_truth_csv(path: &Path, rows: &[TruthRow]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r).map_err(|e| Error::Format {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
    }
    let bytes = w.into_inner().map_err(|e| Error::Format {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    write_bytes_atomic(path, &bytes)
}

/// Reads a truth CSV written by [`write_truth_csv`]; a malformed row is an error naming its
/// line.
pub fn read_truth_csv(path: &Path) -> Result<Vec<TruthRow>> {
    let mut r = csv::Reader::from_path(path).map_err(|e| Error::Format {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    r.deserialize()
        .map(|row| {
            row.map_err(|e| {
                let line = e.position().map_or(0, |p| p.line());
                Error::Format {
                    path: path.to_owned(),
                    message: format!("line {line}: {e}"),
                }
            })
        })
        .collect()
}

/// Writes `rows` as JSON to `path`, atomically.
pub fn write_truth_json(
    path: &Path,
    rows: &[TruthRow],
    frame: u32,
    seed: u64,
    width: u32,
    height: u32,
    extras: TruthExtras,
) -> Result<()> {
    let doc = TruthDoc {
        frame,
        seed,
        width_px: width,
        height_px: height,
        pixel_convention: PIXEL_CONVENTION,
        stars: rows,
        cosmic_rays: extras.cosmic_rays,
        view: extras.view,
    };
    // Compact, not pretty-printed: 29 % fewer bytes to format, checksum and write in a batch
    // (~180 KB for 300 stars instead of 253 KB); `jq .` indents it for reading.
    let bytes = serde_json::to_vec(&doc).map_err(|e| Error::Format {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    write_bytes_atomic(path, &bytes)
}
