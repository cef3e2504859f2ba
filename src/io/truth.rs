//! Truth files: every star of the scene with its position (DESIGN.md §4 pixel convention),
//! electrons, PSF width and where it lies relative to the frame. CSV and JSON.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::atomic::write_bytes_atomic;
use crate::scene::{electrons_in_frame, placement, Placement, TruthStar};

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
}

/// The truth rows of `stars` on a `width` × `height` frame.
pub fn truth_rows(stars: &[TruthStar], width: u32, height: u32) -> Vec<TruthRow> {
    stars
        .iter()
        .map(|s| {
            let d = s.on_detector();
            TruthRow {
                id: s.id,
                x_px: s.x_px,
                y_px: s.y_px,
                mag: s.mag,
                electrons_e: s.electrons_e,
                electrons_in_frame_e: electrons_in_frame(&d, width, height),
                sigma_px: s.sigma_px,
                placement: placement(&d, width, height),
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
}

/// The pixel convention, as written into every truth file.
pub const PIXEL_CONVENTION: &str =
    "0-based; pixel (i, j) covers [i-1/2, i+1/2) x [j-1/2, j+1/2); x is the column, y the row";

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
) -> Result<()> {
    let doc = TruthDoc {
        frame,
        seed,
        width_px: width,
        height_px: height,
        pixel_convention: PIXEL_CONVENTION,
        stars: rows,
    };
    let bytes = serde_json::to_vec_pretty(&doc).map_err(|e| Error::Format {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    write_bytes_atomic(path, &bytes)
}
