//! The truth a frame is drawn from, as the truth files record it: each star's place and
//! electrons ([`TruthStar`]), a sky star's catalogue, plate and rig record ([`SkyTruth`]), what
//! an injected error drew instead ([`Injected`]), and where a star lies on the frame
//! ([`Placement`]). A leaf: the scene, the injection, the views and the writers all use it.

use serde::{Deserialize, Serialize};

use crate::model::star::{footprint, footprint_unclipped, fraction_in_frame, StarOnDetector};

/// A star with everything the truth files record.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TruthStar {
    /// 1-based star id, stable for a given configuration.
    pub id: u32,
    /// Column of the centre, px (0-based, DESIGN.md §4).
    pub x_px: f64,
    /// Row of the centre, px.
    pub y_px: f64,
    /// Magnitude, when the star was given one.
    pub mag: Option<f64>,
    /// Expected electrons of the whole star.
    pub electrons_e: f64,
    /// Gaussian PSF σ, px.
    pub sigma_px: f64,
    /// Catalogue, plate and rig truth of a `sky` scene's star.
    pub sky: Option<Box<SkyTruth>>,
    /// What an injected error (`[inject]`) drew instead of this star, if any.
    pub injected: Option<Injected>,
}

impl TruthStar {
    /// A star with no sky record and nothing injected.
    pub fn new(
        id: u32,
        x_px: f64,
        y_px: f64,
        mag: Option<f64>,
        electrons_e: f64,
        sigma_px: f64,
    ) -> Self {
        Self {
            id,
            x_px,
            y_px,
            mag,
            electrons_e,
            sigma_px,
            sky: None,
            injected: None,
        }
    }

    /// The star-pass input.
    pub fn on_detector(&self) -> StarOnDetector {
        StarOnDetector {
            x_px: self.x_px,
            y_px: self.y_px,
            electrons_e: self.electrons_e,
            sigma_px: self.sigma_px,
            colour_nm: self.sky.as_ref().map(|k| k.rms_wavelength_nm),
        }
    }
}

/// Where a star lies relative to the frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Placement {
    /// Its whole ±6σ footprint is on the frame.
    Inside,
    /// Part of its footprint is on the frame.
    Partial,
    /// None of it is.
    Outside,
}

/// Where `s` lies on a `width` × `height` frame.
pub fn placement(s: &StarOnDetector, width: u32, height: u32) -> Placement {
    match footprint(s, width, height) {
        None => Placement::Outside,
        Some(c) if c == footprint_unclipped(s) => Placement::Inside,
        Some(_) => Placement::Partial,
    }
}

/// What the truth files record of a sky star.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SkyTruth {
    /// HIP number (the brightest, for merged pinholes).
    pub hip: u32,
    /// Catalogue Johnson V (combined for merged pinholes).
    pub v_mag: f64,
    /// B−V.
    pub b_v: f64,
    /// Black-body temperature, K.
    pub teff_k: f64,
    /// Plate x, mm.
    pub plate_x_mm: f64,
    /// Plate y, mm.
    pub plate_y_mm: f64,
    /// The beam's field angle along the rig's Y (image x with an unrotated sensor), deg: the
    /// collimator's distortion included.
    pub field_x_deg: f64,
    /// The beam's field angle along the rig's Z (down), deg.
    pub field_y_deg: f64,
    /// Band-pass filter (rig).
    pub filter: String,
    /// ND optical density (rig; 0 for the sky source).
    pub nd_od: f64,
    /// V magnitude the sensor sees (rig chain), or the catalogue V (sky).
    pub simulated_v_mag: f64,
    /// ND quantisation error, mag.
    pub quantisation_error_mag: f64,
    /// ND non-flatness error, mag.
    pub nonflat_error_mag: f64,
    /// Colour error of LED × band-pass against the star, mag.
    pub colour_error_mag: f64,
    /// Electrons the star itself would give through the same optics.
    pub star_electrons_e: f64,
    /// Electrons per band (the polychromatic PSF's weights), before the frame's jitter.
    pub band_electrons_e: Vec<f64>,
    /// The rms wavelength of the electrons the pinhole (rig) or star (sky) gives over
    /// 400–1100 nm, nm: the colour the PSF atlas draws it in
    /// (`sky::photometry::rms_wavelength_nm`).
    pub rms_wavelength_nm: f64,
    /// HIP numbers merged into this pinhole, `;`-separated.
    pub merged_hip: String,
    /// Right ascension (ICRS) of the direction the pinhole stands for at `epoch_jyear`, deg:
    /// the planned attitude's inverse gnomonic projection of its plate position (before any
    /// precompensation), so proper motion to the epoch is included and a merged pinhole gets
    /// its flux-weighted direction. The frame's WCS maps it onto (`x_px`, `y_px`) in an ideal
    /// rig (no rotations m, s, b, no injected errors).
    pub ra_deg: f64,
    /// Declination (ICRS) at `epoch_jyear`, deg.
    pub dec_deg: f64,
    /// The epoch of the positions, Julian years (`pointing.epoch_jyear`).
    pub epoch_jyear: f64,
}

/// What an injected error did to a truth star.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum InjectedKind {
    /// Drawn, moved or scaled (or at another focal length).
    Perturbed,
    /// Not drawn.
    Missing,
    /// Drawn, not a real star.
    False,
}

/// What the frame shows of a truth star.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Injected {
    /// What happened.
    pub kind: InjectedKind,
    /// Where it was drawn, px (missing: its nominal place, with no electrons).
    pub rendered_x_px: f64,
    /// Where it was drawn, row, px.
    pub rendered_y_px: f64,
    /// Electrons drawn (0 when missing).
    pub rendered_electrons_e: f64,
}

/// The flux of `s` that lands on the frame, e⁻ (untruncated Gaussian).
pub fn electrons_in_frame(s: &StarOnDetector, width: u32, height: u32) -> f64 {
    s.electrons_e * fraction_in_frame(s, width, height)
}
