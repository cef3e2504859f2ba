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
    /// Focal length and stop (each field's beam).
    pub system: System,
    /// Clear aperture of the largest element, mm (the full-aperture reading of the report).
    pub clear_aperture_mm: f64,
    /// Distance of the exit pupil from the collimator, mm.
    pub exit_pupil_distance_mm: f64,
    /// The star sensor's Nyquist frequency mapped to the plate, ν_s·f_s/f_c, lp/mm (0:
    /// unknown): the collimator's MTF that matters for the frames.
    pub sensor_nyquist_lp_per_mm_at_plate: f64,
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
