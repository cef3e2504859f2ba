//! The error-measurement path's optics (DESIGN.md §1–2): where the autocollimator CCD and the
//! X-CCD at the collimator's focus see each prism's return, and the reticle's image there.
//!
//! **The CCDs' axes** are the star sensor's (DESIGN.md §4): columns along the rig's +Y, rows
//! along its +Z (down), the frame's centre on the collimator's axis. A return beam travelling
//! back into the collimator along t focuses where a star-plate pinhole would send its beam out
//! along −t, and the CCD shows it at (f·t_Y/t_X, f·t_Z/t_X)/pitch from its centre: where the
//! star sensor would see that pinhole, scaled by f/pitch.
//!
//! - **Autocollimator**: the collimated beam arrives travelling −X and leaves the prism's face
//!   (normal n = R·X̂, R its rotation composed with its nominal mounting tilt) as the mirror
//!   image t = d − 2(d·n)n. A tilt β about Y turns n in the X–Z plane, so the return moves along
//!   the **rows**, by −f·tan 2β (up for β > 0); a tilt γ about Z moves it along the columns,
//!   by +f·tan 2γ. The paper's eq. 1–4 pair β (about Y) with Δy: an erratum (or a naming of
//!   the angles by their spot's axis), kept as `decouple::Variant::PaperLiteral`.
//! - **X-CCD**: a prism rotated by α about X puts its spot tan(2α)/k_y rows from the centre
//!   (eq. 5–7 inverted, rigorous form), k = pitch/f rad/px; A's spot sits half the configured
//!   separation left of the centre, B's right. This is the paper's model, not a derivation: a
//!   plane face turned about the beam's own axis (X) returns the beam unchanged, so a real
//!   X-CCD needs an arrangement the paper does not describe (a face inclined to X, a roof
//!   prism); the spot at tan(2α)/k stands for it.
//!
//! The reticle is a pinhole (one Gaussian of the return's σ), a cross-hair (two lines of
//! sub-stars 0.25 px apart), or both.

use serde::{Deserialize, Serialize};

use crate::decouple;
use crate::decouple::thermal::ARCSEC_PER_RAD;
use crate::model::motion::MAX_STEP_PX;
use crate::model::star::StarOnDetector;

/// The autocollimator's reticle, as its return images it.
#[derive(
    Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Reticle {
    /// A pinhole: one spot a return.
    Pinhole,
    /// A cross-hair: two lines through the spot.
    #[default]
    Crosshair,
    /// Both, the flux shared equally.
    Both,
}

/// The error-measurement path (DESIGN.md §1–2): the autocollimator CCD and the X-CCD at the
/// collimator's focus, the prisms' tilts they see, and the boresight's, for `render --view`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct AutocollimatorConfig {
    /// Width of the autocollimator CCD and of the X-CCD, px.
    pub width_px: u32,
    /// Their height, px.
    pub height_px: u32,
    /// Their pixel pitch, µm.
    pub pixel_pitch_um: f64,
    /// The reticle.
    pub reticle: Reticle,
    /// Half-length of each cross-hair arm, px.
    pub crosshair_half_length_px: f64,
    /// Electrons of one return (the whole reticle's image).
    pub return_electrons_e: f64,
    /// Gaussian σ of the return's PSF, µm. Absent (the default): the prism face's diffraction,
    /// [`AutocollimatorConfig::return_sigma_um`].
    pub psf_sigma_um: Option<f64>,
    /// Clear aperture of each prism's face, mm (our assumption: a 25 mm prism). The returned beam
    /// is cut to it, so its spot is that aperture's Airy pattern through the collimator.
    pub prism_aperture_mm: f64,
    /// Prism A's rotation (the fixture's deformation m) about X, Y, Z, arcsec.
    pub prism_a_arcsec: [f64; 3],
    /// Prism B's rotation (the flange, m⊗s) about X, Y, Z, arcsec.
    pub prism_b_arcsec: [f64; 3],
    /// The boresight's rotation relative to the flange (b) about X, Y, Z, arcsec: the star
    /// sensor sees m⊗s⊗b.
    pub boresight_arcsec: [f64; 3],
    /// Prism A's nominal mounting tilt about Y and Z, arcsec (keeps the two returns apart).
    pub prism_a_offset_arcsec: [f64; 2],
    /// Prism B's nominal mounting tilt about Y and Z, arcsec.
    pub prism_b_offset_arcsec: [f64; 2],
    /// Distance between prism A's and B's spots along the X-CCD's columns, px.
    pub xccd_separation_px: f64,
}

impl Default for AutocollimatorConfig {
    fn default() -> Self {
        Self {
            width_px: 512,
            height_px: 512,
            pixel_pitch_um: 5.5,
            reticle: Reticle::Crosshair,
            crosshair_half_length_px: 16.0,
            return_electrons_e: 2e5,
            psf_sigma_um: None,
            prism_aperture_mm: 25.0,
            prism_a_arcsec: [0.0; 3],
            prism_b_arcsec: [0.0; 3],
            boresight_arcsec: [0.0; 3],
            prism_a_offset_arcsec: [-60.0, 0.0],
            prism_b_offset_arcsec: [60.0, 0.0],
            xccd_separation_px: 128.0,
        }
    }
}

/// One return of the error-measurement path, as its truth records it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PrismReturn {
    /// "A" (mounting surface) or "B" (flange).
    pub prism: &'static str,
    /// The prism's rotation about X, Y, Z (without its mounting tilt), arcsec.
    pub rotation_arcsec: [f64; 3],
    /// The mounting tilt about Y and Z, arcsec.
    pub offset_arcsec: [f64; 2],
    /// The return's centre, px (DESIGN.md §4).
    pub x_px: f64,
    /// Row of the centre, px.
    pub y_px: f64,
}

/// The wavelength at which a return's diffraction spot is taken, nm: the collimator's band
/// centre (the paper's §2.2, 650 nm).
pub const RETURN_WAVELENGTH_NM: f64 = 650.0;

impl AutocollimatorConfig {
    /// The return's Gaussian σ, µm: `psf_sigma_um` if given, else the prism face's diffraction
    /// through a collimator of focal length `f_mm`. The Airy pattern of a circular aperture a
    /// at focal length f is best fitted by a Gaussian of σ = 0.42·λ·f/a (Zhang, Zerubia &
    /// Olivo-Marin 2007, Appl. Opt. 46, 1819: σ = 0.21·λ/NA, NA = a/2f): 12.3 µm for the default
    /// 25 mm face at 650 nm behind f = 1122.5 mm (2.2 px of 5.5 µm). The collimator's own
    /// aberrations over the face's sub-aperture, passed twice, are left out.
    pub fn return_sigma_um(&self, f_mm: f64) -> f64 {
        self.psf_sigma_um
            .unwrap_or_else(|| 0.42 * RETURN_WAVELENGTH_NM * 1e-3 * f_mm / self.prism_aperture_mm)
    }
}

/// Where a prism's return lands, mm from the CCD's centre along its columns (rig Y) and rows
/// (rig Z), for a prism turned by `rotation` (a rotation vector, rad; its mounting tilt
/// included) behind a collimator of focal length `f_mm`: the mirror image of the arriving beam
/// (see the module's doc), computed as vectors.
pub fn return_offset_mm(rotation: [f64; 3], f_mm: f64) -> (f64, f64) {
    let n = decouple::rotation(rotation) * glam::DVec3::X;
    let d = -glam::DVec3::X;
    let t = d - 2.0 * d.dot(n) * n;
    (f_mm * t.y / t.x, f_mm * t.z / t.x)
}

/// Which CCD of the error-measurement path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReturnCcd {
    /// The autocollimator CCD: tilts about Y and Z.
    Autocollimator,
    /// The X-CCD: rotations about X.
    XCcd,
}

fn rad(arcsec: [f64; 3]) -> [f64; 3] {
    arcsec.map(|a| a / ARCSEC_PER_RAD)
}

/// The returns of prisms A and B on `ccd`, seen through a collimator of focal length `f_mm`:
/// their centres, px.
pub fn returns(ac: &AutocollimatorConfig, f_mm: f64, ccd: ReturnCcd) -> Vec<PrismReturn> {
    let pitch_mm = ac.pixel_pitch_um * 1e-3;
    let k = pitch_mm / f_mm;
    let (cx, cy) = (
        0.5 * (f64::from(ac.width_px) - 1.0),
        0.5 * (f64::from(ac.height_px) - 1.0),
    );
    let prisms = [
        ("A", ac.prism_a_arcsec, ac.prism_a_offset_arcsec, -0.5),
        ("B", ac.prism_b_arcsec, ac.prism_b_offset_arcsec, 0.5),
    ];
    prisms
        .iter()
        .map(|&(name, r, off, side)| {
            let a = rad(r);
            let (x, y) = match ccd {
                ReturnCcd::XCcd => (
                    cx + side * ac.xccd_separation_px,
                    cy + (2.0 * a[0]).tan() / k,
                ),
                ReturnCcd::Autocollimator => {
                    // The prism's rotation, then its nominal mounting tilt (about Y and Z).
                    let mount =
                        decouple::rotation([0.0, off[0] / ARCSEC_PER_RAD, off[1] / ARCSEC_PER_RAD]);
                    let turned = decouple::angles(decouple::rotation(a) * mount);
                    let (dy, dz) = return_offset_mm(turned, f_mm);
                    (cx + dy / pitch_mm, cy + dz / pitch_mm)
                }
            };
            PrismReturn {
                prism: name,
                rotation_arcsec: r,
                offset_arcsec: off,
                x_px: x,
                y_px: y,
            }
        })
        .collect()
}

/// The reticle's image centred on (x, y): sub-stars of total `electrons_e`.
pub fn reticle_image(ac: &AutocollimatorConfig, f_mm: f64, x: f64, y: f64) -> Vec<StarOnDetector> {
    let sigma = ac.return_sigma_um(f_mm) / ac.pixel_pitch_um;
    let star = |x_px, y_px, electrons_e| StarOnDetector {
        x_px,
        y_px,
        electrons_e,
        sigma_px: sigma,
        colour_nm: None,
    };
    let (pin, cross) = match ac.reticle {
        Reticle::Pinhole => (1.0, 0.0),
        Reticle::Crosshair => (0.0, 1.0),
        Reticle::Both => (0.5, 0.5),
    };
    let mut v = Vec::new();
    if pin > 0.0 {
        v.push(star(x, y, pin * ac.return_electrons_e));
    }
    if cross > 0.0 {
        // Each arm: n sub-stars at the midpoints of n equal steps over [−L, L].
        let l = ac.crosshair_half_length_px;
        let n = ((2.0 * l / MAX_STEP_PX).ceil() as usize).max(1);
        let e = cross * ac.return_electrons_e / (2 * n) as f64;
        for i in 0..n {
            let t = -l + 2.0 * l * (i as f64 + 0.5) / n as f64;
            v.push(star(x + t, y, e));
            v.push(star(x, y + t, e));
        }
    }
    v
}
