//! Writers of a frame's files: FITS, 16-bit PNG, EXR and truth (CSV, JSON), each atomic, their
//! readers, and the PSF atlas's cache file. No wgpu here.

pub mod atlas_cache;
pub mod atomic;
pub mod exr;
pub mod fits;
pub mod frame_data;
pub mod npy;
pub mod plot;
pub mod png;
pub mod preview;
pub mod read;
pub mod truth;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::frame::RenderedFrame;
use crate::io::fits::FitsMeta;
use crate::truth::TruthStar;

/// A file format a batch writes per frame (truth CSV and JSON are always written).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// FITS (cfitsio), 16-bit.
    Fits,
    /// 16-bit grey PNG.
    Png16,
    /// The noiseless expected image, OpenEXR f32.
    Exr,
    /// NumPy `.npy`, a (height, width) `<u2` array (`io::npy`).
    Npy,
    /// An 8-bit asinh-stretched PNG for people (`io::preview`); a batch also tiles the first
    /// 64 of each view into `contact-sheet-<view>-shard-I-of-N.png`.
    Preview,
}

/// Files of one frame.
#[derive(Clone, Debug)]
pub struct FramePaths {
    /// `frame_NNNN.fits`.
    pub fits: PathBuf,
    /// `frame_NNNN.png`.
    pub png: PathBuf,
    /// `frame_NNNN_expected.exr`.
    pub exr: PathBuf,
    /// `frame_NNNN_truth.csv`.
    pub truth_csv: PathBuf,
    /// `frame_NNNN_truth.json`.
    pub truth_json: PathBuf,
}

impl FramePaths {
    /// The paths of frame `frame` under `dir`.
    pub fn new(dir: &Path, frame: u32) -> Self {
        let p = |suffix: &str| dir.join(format!("frame_{frame:04}{suffix}"));
        Self {
            fits: p(".fits"),
            png: p(".png"),
            exr: p("_expected.exr"),
            truth_csv: p("_truth.csv"),
            truth_json: p("_truth.json"),
        }
    }
}

/// Writes every file of a rendered frame.
pub fn write_frame(
    dir: &Path,
    out: &RenderedFrame,
    stars: &[TruthStar],
    meta: &FitsMeta,
) -> Result<FramePaths> {
    write_frame_with(dir, out, stars, meta, None)
}

/// Writes every file of a rendered frame, with a view's own truth in its truth JSON.
pub fn write_frame_with(
    dir: &Path,
    out: &RenderedFrame,
    stars: &[TruthStar],
    meta: &FitsMeta,
    view: Option<&serde_json::Value>,
) -> Result<FramePaths> {
    write_frame_formats(
        dir,
        out,
        stars,
        meta,
        view,
        &[Format::Fits, Format::Png16, Format::Exr],
    )?;
    Ok(FramePaths::new(dir, meta.frame))
}

/// Writes the frame's files of `formats` and its truth (CSV, JSON), each atomically; returns
/// the paths written, in order.
pub fn write_frame_formats(
    dir: &Path,
    out: &RenderedFrame,
    stars: &[TruthStar],
    meta: &FitsMeta,
    view: Option<&serde_json::Value>,
    formats: &[Format],
) -> Result<Vec<PathBuf>> {
    let paths = FramePaths::new(dir, meta.frame);
    let (w, h) = (out.width_px, out.height_px);
    let mut written = Vec::new();
    for f in formats {
        match f {
            Format::Fits => {
                fits::write_fits(&paths.fits, w, h, &out.adu, meta)?;
                written.push(paths.fits.clone());
            }
            Format::Png16 => {
                png::write_png16(&paths.png, w, h, &out.adu)?;
                written.push(paths.png.clone());
            }
            Format::Npy => {
                let p = dir.join(format!("frame_{:04}.npy", meta.frame));
                npy::write_npy(&p, w, h, &out.adu)?;
                written.push(p);
            }
            Format::Preview => {
                let p = dir.join(format!("frame_{:04}_preview.png", meta.frame));
                preview::write_preview(&p, w, h, &out.adu)?;
                written.push(p);
            }
            Format::Exr => {
                let expected = out.expected_e.as_ref().ok_or_else(|| Error::Invalid {
                    key: "expected_e".into(),
                    message: "the frame was rendered without its expected image".into(),
                })?;
                exr::write_exr(&paths.exr, w, h, expected)?;
                written.push(paths.exr.clone());
            }
        }
    }
    let rows = truth::truth_rows(stars, w, h);
    truth::write_truth_csv(&paths.truth_csv, &rows)?;
    let extras = truth::TruthExtras {
        cosmic_rays: &out.cosmic_rays,
        view,
    };
    truth::write_truth_json(
        &paths.truth_json,
        &rows,
        meta.frame,
        meta.seed,
        w,
        h,
        extras,
    )?;
    written.push(paths.truth_csv);
    written.push(paths.truth_json);
    Ok(written)
}
