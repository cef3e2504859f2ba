//! The collimator's optical model as the rest of the optics uses it (built and checked by
//! `config::optics::collimator_optics` from `[optics.collimator]`, `[optics.bands]` and
//! `[optics.psf]`): its focal length and pupil, its wavefront over the field, its distortion,
//! the polychromatic PSF's bands and grid, and the report's field points.

use crate::optics::distortion::Distortion;
use crate::optics::field::FieldTable;
use crate::optics::psf::{Band, Grid, System};

/// The collimator's optics as the model uses them.
#[derive(Clone, Debug)]
pub struct CollimatorOptics {
    /// Focal length and pupil.
    pub system: System,
    /// Wavefront over the field.
    pub table: FieldTable,
    /// Distortion.
    pub distortion: Distortion,
    /// Bands of the polychromatic PSF.
    pub bands: Vec<Band>,
    /// PSF grid.
    pub grid: Grid,
    /// Field points of the report, deg.
    pub report_field_deg: Vec<f64>,
}
