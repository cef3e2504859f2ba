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
use crate::inject;
use crate::inject::InjectConfig;
use crate::io::fits::{FitsMeta, Wcs};
use crate::optics::atlas::Atlas;
use crate::optics::autocollimator::{reticle_image, returns, PrismReturn, Reticle, ReturnCcd};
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

/// The rotations every view is drawn from, as the truth records them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Rotations {
    /// What the three products are.
    pub convention: &'static str,
    /// Prism A (the fixture's deformation m) about X, Y, Z, arcsec.
    pub prism_a_arcsec: [f64; 3],
    /// Prism B (the flange, m⊗s), arcsec.
    pub prism_b_arcsec: [f64; 3],
    /// The boresight relative to the flange (b), arcsec.
    pub boresight_arcsec: [f64; 3],
}

/// A view's own truth, beside its star rows: the truth JSON's `view` object.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ViewTruth {
    /// The view's name.
    pub view: &'static str,
    /// Its noise seed (the rig's plus the view's offset).
    pub noise_seed: u64,
    /// The rotations.
    pub rotations: Rotations,
    /// The collimator's focal length, mm.
    pub collimator_focal_length_mm: f64,
    /// The view's pixel pitch, µm.
    pub pixel_pitch_um: f64,
    /// The autocollimator's reticle.
    pub reticle: Reticle,
    /// The injected errors' settings (the star-sensor view, when any is active).
    pub inject: Option<InjectConfig>,
    /// The prisms' returns (the return views).
    pub returns: Vec<PrismReturn>,
    /// What drew the stars: `{"model": "gaussian"}` (each star row's σ), or the atlas's
    /// `[optics.atlas]` and `[optics.bands]` tables.
    pub psf: serde_json::Value,
}

impl ViewTruth {
    /// As the truth JSON holds it.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a view's truth serialises")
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
    pub truth: ViewTruth,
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

/// The celestial WCS of the star-sensor view of a `sky` scene (None for other scenes):
/// [`Wcs::of_sky_scene`]. The view's rotations m⊗s⊗b turn the sensor relative to the rig; the
/// WCS describes the sky as planned, without them.
pub fn star_sensor_wcs(rig: &Rig) -> Option<Wcs> {
    let sky = rig.scene.sky()?;
    Some(Wcs::of_sky_scene(sky, rig.width_px(), rig.height_px()))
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
        epoch_jyear: (view == View::StarSensor)
            .then(|| rig.scene.sky().map(|s| s.epoch_jyear))
            .flatten(),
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
    let rotations = Rotations {
        convention: "rotation-vector components about X, Y, Z; prism A = m, prism B = m*s, star sensor = m*s*b",
        prism_a_arcsec: ac.prism_a_arcsec,
        prism_b_arcsec: ac.prism_b_arcsec,
        boresight_arcsec: ac.boresight_arcsec,
    };
    let mut out = Vec::new();
    for &view in views {
        let seed = rig.seed.wrapping_add(view.seed_offset());
        let (w, h, truth_stars, on_detector, detector, returns) = match view {
            View::StarSensor => {
                let moved =
                    scene::for_frame(&rig.scene, rig.seed, &turned_stars(rig, stars), frame);
                // Injected errors: the truth keeps the stars, the frame shows `drawn`.
                let cam = &rig.geometry.camera;
                let (truth, drawn) =
                    inject::apply(&rig.inject, &rig.scene, cam, rig.seed, &moved, frame);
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
                let sigma = ac.return_sigma_um(f_mm) / ac.pixel_pitch_um;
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
                    .flat_map(|p| reticle_image(ac, f_mm, p.x_px, p.y_px))
                    .collect();
                let mut det = rig.detector;
                // Its own CCD: its own fixed pattern, its pitch for the cosmic-ray area.
                det.defects.sensor_seed = det.defects.sensor_seed.wrapping_add(view.seed_offset());
                det.pixel_pitch_um = ac.pixel_pitch_um;
                (ac.width_px, ac.height_px, rows, on, det, r)
            }
        };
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
        let star_sensor = view == View::StarSensor;
        let truth = ViewTruth {
            view: view.name(),
            noise_seed: seed,
            rotations: rotations.clone(),
            collimator_focal_length_mm: f_mm,
            pixel_pitch_um: if star_sensor {
                rig.sensor_pixel_pitch_um
            } else {
                ac.pixel_pitch_um
            },
            reticle: ac.reticle,
            inject: (star_sensor && rig.inject.is_active()).then(|| rig.inject.clone()),
            returns,
            psf: match (&rig.atlas_record, atlas) {
                (Some(record), Some(_)) if star_sensor => record.clone(),
                _ => serde_json::json!({ "model": "gaussian" }),
            },
        };
        out.push(ViewFrame {
            view,
            frame: rendered,
            truth_stars,
            truth,
        });
    }
    Ok(out)
}
