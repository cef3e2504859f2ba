//! The rig's three views from one truth (DESIGN.md §1–2): the star-sensor frame, the
//! autocollimator frame (both prisms' returns) and the X-CCD frame (their rotations about X).
//!
//! One set of rotations drives all three ([`crate::optics::autocollimator::AutocollimatorConfig`]): prism A
//! carries the fixture's deformation m, prism B the flange's m⊗s, and the star sensor sees
//! m⊗s⊗b, b being its boresight relative to its flange. Rotations are given as rotation-vector
//! components about X, Y, Z ([`crate::decouple::rotation`]); the same functions turn them back
//! into angles in the decoupling core, so the views and the campaign share one convention.
//!
//! - **Star sensor**: every star's direction s₀ (at the rotations' zero) becomes (m⊗s⊗b)⁻¹ s₀ in
//!   the sensor frame, then motion smear applies ([`crate::model::motion`]).
//! - **Autocollimator** and **X-CCD**: each prism's return and the reticle's image there, from
//!   [`crate::optics::autocollimator`].
//!
//! The truth of the two return views lists each return's centre as a star row (id 1: prism A,
//! id 2: prism B) and the rotations in the JSON.

use glam::DVec3;
use serde::Serialize;

use crate::decouple::rotation;
use crate::decouple::thermal::ARCSEC_PER_RAD;
use crate::error::Result;
use crate::frame::{FrameSpec, RenderOptions, RenderedFrame};
use crate::io::fits::{FitsMeta, Wcs};
use crate::optics::atlas::Atlas;
use crate::optics::autocollimator::{reticle_image, returns, ReturnCcd};
use crate::render::Renderer;
use crate::rig::Rig;
use crate::scene;
use crate::truth::TruthStar;

/// One of the rig's views.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum View {
    /// The star sensor's frame of the star plate.
    StarSensor,
    /// The autocollimator CCD: prism A's and B's returns (tilts about Y and Z).
    Autocollimator,
    /// The X-CCD: the prisms' rotations about X.
    XCcd,
}

impl View {
    /// Every view, in output order.
    pub const ALL: [View; 3] = [View::StarSensor, View::Autocollimator, View::XCcd];

    /// The view's name (its `--view` value and output sub-folder).
    pub fn name(self) -> &'static str {
        match self {
            View::StarSensor => "star-sensor",
            View::Autocollimator => "autocollimator",
            View::XCcd => "x-ccd",
        }
    }

    /// Offset of the view's noise seed (each view draws its own noise; DESIGN.md §4).
    fn seed_offset(self) -> u64 {
        match self {
            View::StarSensor => 0,
            View::Autocollimator => 0x5ca1_ab1e,
            View::XCcd => 0x0dd_ba11,
        }
    }
}

/// A rendered view with its truth.
#[derive(Clone, Debug)]
pub struct ViewFrame {
    /// Which view.
    pub view: View,
    /// The frame.
    pub frame: RenderedFrame,
    /// Star rows for the truth files (stars, or one row a return).
    pub truth_stars: Vec<TruthStar>,
    /// The view's own truth (rotations and returns), for the truth JSON.
    pub truth: serde_json::Value,
}

fn rad(arcsec: [f64; 3]) -> [f64; 3] {
    arcsec.map(|a| a / ARCSEC_PER_RAD)
}

/// The star-sensor view's stars: each star's direction turned by (m⊗s⊗b)⁻¹.
pub fn turned_stars(rig: &Rig, stars: &[TruthStar]) -> Vec<TruthStar> {
    let ac = &rig.autocollimator;
    let total = rotation(rad(ac.prism_b_arcsec)) * rotation(rad(ac.boresight_arcsec));
    if total.xyz().length() == 0.0 {
        return stars.to_vec();
    }
    let cam = rig.geometry.camera;
    let inv = total.inverse();
    let mut out = stars.to_vec();
    for s in out.iter_mut() {
        let d = inv * DVec3::from_array(cam.unit_vector(s.x_px, s.y_px));
        if let Some((x, y)) = cam.project(d.to_array()) {
            s.x_px = x;
            s.y_px = y;
        }
    }
    out
}

/// The celestial WCS of the star-sensor view of a `sky` scene (None for other scenes): the
/// pointing (quaternion or RA, Dec, roll) on the frame's centre. The view's rotations m⊗s⊗b
/// turn the sensor relative to the rig; the WCS describes the sky as planned, without them.
/// The rig's optics (the collimator's distortion unless the plate precompensates it, the
/// sensor's principal point, rotation and distortion) go into CRPIX, CD and SIP terms
/// ([`Wcs::with_distortion`]): a pixel's sky position is the catalogue position of the star
/// whose pinhole lands there.
pub fn star_sensor_wcs(rig: &Rig) -> Option<Wcs> {
    let sky = rig.scene.sky()?;
    let (ra, dec, roll) = sky.attitude.ra_dec_roll();
    let geo = sky.geometry;
    let (w, h) = (rig.width_px(), rig.height_px());
    let f_px = geo.camera.focal_px;
    let (cx, cy) = (0.5 * (f64::from(w) - 1.0), 0.5 * (f64::from(h) - 1.0));
    let plain = Wcs::for_sensor(f_px, cx, cy, ra, dec, roll);
    let precompensated = sky.plate_precompensated;
    let collimator_bends = !precompensated && !geo.collimator.distortion.is_none();
    let offset = sky.principal_offset_px != [0.0, 0.0];
    if geo.camera.is_ideal() && !collimator_bends && !offset {
        return Some(plain);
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
    Some(wcs)
}

/// The FITS header values of view `view` of frame `frame` of `rig`: the detector's, the
/// noise seed, the renderer, and the star-sensor view's WCS.
pub fn fits_meta(rig: &Rig, view: View, frame: u32, backend: String, adapter: String) -> FitsMeta {
    let d = &rig.detector;
    FitsMeta {
        exposure_s: rig.exposure_s,
        gain_e_per_adu: d.gain_e_per_adu,
        read_noise_e: d.read_noise_e,
        bias_adu: d.bias_adu,
        saturate_adu: f64::from((1u32 << d.bit_depth) - 1),
        seed: rig.seed,
        frame,
        backend,
        adapter,
        compression: rig.fits_compression,
        wcs: (view == View::StarSensor)
            .then(|| star_sensor_wcs(rig))
            .flatten(),
    }
}

/// Renders `views` of frame `frame` of `rig` from one truth: `stars` are the scene's stars at
/// the rotations' zero (`scene::build`); `opts` apply to every view; `atlas` (from
/// `render::build_atlas`) is the star sensor's PSF, if the rig asks for one.
pub fn render_views(
    renderer: &mut Renderer,
    rig: &Rig,
    stars: &[TruthStar],
    views: &[View],
    frame: u32,
    opts: &RenderOptions,
    atlas: Option<&Atlas>,
) -> Result<Vec<ViewFrame>> {
    let ac = &rig.autocollimator;
    let f_mm = rig.geometry.collimator.focal_length_mm;
    let rotations = serde_json::json!({
        "convention": "rotation-vector components about X, Y, Z; prism A = m, prism B = m*s, star sensor = m*s*b",
        "prism_a_arcsec": ac.prism_a_arcsec,
        "prism_b_arcsec": ac.prism_b_arcsec,
        "boresight_arcsec": ac.boresight_arcsec,
    });
    let mut out = Vec::new();
    for &view in views {
        let seed = rig.seed.wrapping_add(view.seed_offset());
        let (w, h, truth_stars, on_detector, mut detector, returns) = match view {
            View::StarSensor => {
                let moved =
                    scene::for_frame(&rig.scene, rig.seed, &turned_stars(rig, stars), frame);
                // Injected errors: the truth keeps the stars, the frame shows `drawn`.
                let cam = &rig.geometry.camera;
                let (truth, drawn) =
                    crate::inject::apply(&rig.inject, &rig.scene, cam, rig.seed, &moved, frame);
                let still: Vec<_> = drawn.iter().map(|s| s.on_detector()).collect();
                let on = rig.motion.apply(&still);
                let (w, h) = (rig.width_px(), rig.height_px());
                (w, h, truth, on, rig.detector, Vec::new())
            }
            View::Autocollimator | View::XCcd => {
                let ccd = if view == View::XCcd {
                    ReturnCcd::XCcd
                } else {
                    ReturnCcd::Autocollimator
                };
                let r = returns(ac, f_mm, ccd);
                let sigma = ac.psf_sigma_um / ac.pixel_pitch_um;
                let rows: Vec<TruthStar> = r
                    .iter()
                    .enumerate()
                    .map(|(i, p)| {
                        TruthStar::new(
                            i as u32 + 1,
                            p.x_px,
                            p.y_px,
                            None,
                            ac.return_electrons_e,
                            sigma,
                        )
                    })
                    .collect();
                let on: Vec<_> = r
                    .iter()
                    .flat_map(|p| reticle_image(ac, p.x_px, p.y_px))
                    .collect();
                let mut det = rig.detector;
                // Its own CCD: its own fixed pattern, its pitch for the cosmic-ray area.
                det.defects.sensor_seed = det.defects.sensor_seed.wrapping_add(view.seed_offset());
                det.defects.pixel_pitch_um = ac.pixel_pitch_um;
                (ac.width_px, ac.height_px, rows, on, det, r)
            }
        };
        detector.adc_inl_adu = detector.defects.adc_inl_adu;
        let spec = FrameSpec {
            // The atlas is the star sensor's PSF; the other views keep their Gaussian spots.
            psf_atlas: if view == View::StarSensor {
                atlas
            } else {
                None
            },
            width_px: w,
            height_px: h,
            stars: &on_detector,
            detector,
            seed,
            frame,
        };
        let rendered = renderer.render(&spec, opts)?;
        let truth = serde_json::json!({
            "view": view.name(),
            "noise_seed": seed,
            "rotations": rotations,
            "collimator_focal_length_mm": f_mm,
            "pixel_pitch_um": if view == View::StarSensor { rig.sensor_pixel_pitch_um } else { ac.pixel_pitch_um },
            "reticle": ac.reticle,
            "inject": if view == View::StarSensor && rig.inject.is_active() {
                serde_json::to_value(&rig.inject).unwrap_or_default()
            } else {
                serde_json::Value::Null
            },
            "returns": returns,
            // What drew the stars: each star's Gaussian σ (the star rows), or the atlas.
            "psf": match (&rig.atlas_record, atlas) {
                (Some(record), Some(_)) if view == View::StarSensor => record.clone(),
                _ => serde_json::json!({ "model": "gaussian" }),
            },
        });
        out.push(ViewFrame {
            view,
            frame: rendered,
            truth_stars,
            truth,
        });
    }
    Ok(out)
}
