//! The error-measurement path's optics (DESIGN.md §1–2): where the autocollimator CCD and the
//! X-CCD at the collimator's focus see each prism's return, and the reticle's image there.
//!
//! - **Autocollimator**: a prism tilted by β about Y and γ about Z (its rotation plus its
//!   nominal mounting tilt) returns the reticle's image displaced by f·tan 2β along the columns
//!   and f·tan 2γ along the rows from the frame's centre (eq. 1–4 inverted; f the collimator's
//!   focal length, image x ↔ Δy, image y ↔ Δz, as in the campaign).
//! - **X-CCD**: a prism rotated by α about X puts its spot tan(2α)/k_y rows from the centre
//!   (eq. 5–7 inverted, rigorous form), k = pitch/f rad/px; A's spot sits half the configured
//!   separation left of the centre, B's right.
//!
//! The reticle is a pinhole (one Gaussian of the return's σ), a cross-hair (two lines of
//! sub-stars 0.25 px apart), or both.

use serde::{Deserialize, Serialize};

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
    /// Gaussian σ of the return's PSF, µm. Default: the collimator's MTF of 0.8 at 38 lp/mm read
    /// as a Gaussian, σ = √(−ln 0.8 / 2π²)/38 mm = 2.80 µm, passed twice (out and back):
    /// 2.80·√2 = 3.96 µm.
    pub psf_sigma_um: f64,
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
            psf_sigma_um: 3.96,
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
                    let beta = a[1] + off[0] / ARCSEC_PER_RAD;
                    let gamma = a[2] + off[1] / ARCSEC_PER_RAD;
                    (
                        cx + f_mm * (2.0 * beta).tan() / pitch_mm,
                        cy + f_mm * (2.0 * gamma).tan() / pitch_mm,
                    )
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
pub fn reticle_image(ac: &AutocollimatorConfig, x: f64, y: f64) -> Vec<StarOnDetector> {
    let sigma = ac.psf_sigma_um / ac.pixel_pitch_um;
    let star = |x_px, y_px, electrons_e| StarOnDetector {
        x_px,
        y_px,
        electrons_e,
        sigma_px: sigma,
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
