//! The rig's three views from one truth (DESIGN.md §1–2): the star-sensor frame, the
//! autocollimator frame (both prisms' returns) and the X-CCD frame (their rotations about X).
//!
//! One set of rotations drives all three ([`crate::config::AutocollimatorConfig`]): prism A
//! carries the fixture's deformation m, prism B the flange's m⊗s, and the star sensor sees
//! m⊗s⊗b, b being its boresight relative to its flange. Rotations are given as rotation-vector
//! components about X, Y, Z ([`crate::decouple::rotation`]); the same functions turn them back
//! into angles in the decoupling core, so the views and the campaign share one convention.
//!
//! - **Star sensor**: every star's direction s₀ (at the rotations' zero) becomes (m⊗s⊗b)⁻¹ s₀ in
//!   the sensor frame, then motion smear applies ([`crate::model::motion`]).
//! - **Autocollimator**: a prism tilted by β about Y and γ about Z (its rotation plus its
//!   nominal mounting tilt) returns the reticle's image displaced by f·tan 2β along the columns
//!   and f·tan 2γ along the rows from the frame's centre (eq. 1–4 inverted; f the collimator's
//!   focal length, image x ↔ Δy, image y ↔ Δz, as in the campaign).
//! - **X-CCD**: a prism rotated by α about X puts its spot tan(2α)/k_y rows from the centre
//!   (eq. 5–7 inverted, rigorous form), k = pitch/f rad/px; A's spot sits half the configured
//!   separation left of the centre, B's right.
//!
//! The reticle is a pinhole (one Gaussian of the return's σ), a cross-hair (two lines of
//! sub-stars 0.25 px apart), or both. The truth of the two return views lists each return's
//! centre as a star row (id 1: prism A, id 2: prism B) and the rotations in the JSON.

use glam::DVec3;
use serde::Serialize;

use crate::attitude::vectors::Camera;
use crate::config::{Config, Reticle};
use crate::decouple::rotation;
use crate::decouple::thermal::ARCSEC_PER_RAD;
use crate::error::Result;
use crate::frame::{FrameSpec, RenderOptions, RenderedFrame};
use crate::model::motion::MAX_STEP_PX;
use crate::model::star::StarOnDetector;
use crate::render::Renderer;
use crate::scene::TruthStar;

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

/// The returns of prisms A and B on the autocollimator CCD (`View::Autocollimator`) or the
/// X-CCD (`View::XCcd`): their centres, px.
pub fn returns(cfg: &Config, view: View) -> Vec<PrismReturn> {
    let ac = &cfg.autocollimator;
    let f_mm = cfg.rig.collimator_focal_length_mm;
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
            let (x, y) = match view {
                View::XCcd => (
                    cx + side * ac.xccd_separation_px,
                    cy + (2.0 * a[0]).tan() / k,
                ),
                _ => {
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
pub fn reticle_image(cfg: &Config, x: f64, y: f64) -> Vec<StarOnDetector> {
    let ac = &cfg.autocollimator;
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

/// The star-sensor view's stars: each star's direction turned by (m⊗s⊗b)⁻¹.
pub fn turned_stars(cfg: &Config, stars: &[TruthStar]) -> Vec<TruthStar> {
    let ac = &cfg.autocollimator;
    let total = rotation(rad(ac.prism_b_arcsec)) * rotation(rad(ac.boresight_arcsec));
    if total.xyz().length() == 0.0 {
        return stars.to_vec();
    }
    let cam = Camera::from_config(cfg);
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
/// ([`crate::io::fits::Wcs::with_distortion`]): a pixel's sky position is the catalogue
/// position of the star whose pinhole lands there.
pub fn star_sensor_wcs(cfg: &Config) -> Option<crate::io::fits::Wcs> {
    if cfg.scene.kind != crate::config::SceneKind::Sky {
        return None;
    }
    let (ra, dec, roll) = cfg.pointing.attitude().ra_dec_roll();
    let geo = crate::optics::geometry::RigGeometry::from_config(cfg);
    let (w, h) = (cfg.frame.width_px, cfg.frame.height_px);
    let f_px = geo.camera.focal_px;
    let (cx, cy) = (0.5 * (f64::from(w) - 1.0), 0.5 * (f64::from(h) - 1.0));
    let plain = crate::io::fits::Wcs::for_sensor(f_px, cx, cy, ra, dec, roll);
    let precompensated = cfg.rig.plate_precompensated;
    let collimator_bends = !precompensated && !geo.collimator.distortion.is_none();
    let offset = cfg.sensor.principal_offset_px != [0.0, 0.0];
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

/// The FITS header values of view `view` of frame `frame` under `cfg`: the detector's, the
/// noise seed, the renderer, and the star-sensor view's WCS.
pub fn fits_meta(
    cfg: &Config,
    view: View,
    frame: u32,
    backend: String,
    adapter: String,
) -> crate::io::fits::FitsMeta {
    let d = &cfg.detector;
    crate::io::fits::FitsMeta {
        exposure_s: d.exposure_s,
        gain_e_per_adu: d.gain_e_per_adu,
        read_noise_e: d.read_noise_e,
        bias_adu: d.bias_adu,
        saturate_adu: f64::from((1u32 << d.bit_depth) - 1),
        seed: cfg.render.seed,
        frame,
        backend,
        adapter,
        compression: cfg.batch.fits_compression,
        wcs: (view == View::StarSensor)
            .then(|| star_sensor_wcs(cfg))
            .flatten(),
    }
}

/// Renders `views` of frame `frame` from one truth: `stars` are the scene's stars at the
/// rotations' zero (`scene::build`); `opts` apply to every view; `atlas` (from
/// `render::build_atlas`) is the star sensor's PSF, if the configuration asks for one.
pub fn render_views(
    renderer: &mut Renderer,
    cfg: &Config,
    stars: &[TruthStar],
    views: &[View],
    frame: u32,
    opts: &RenderOptions,
    atlas: Option<&crate::optics::atlas::Atlas>,
) -> Result<Vec<ViewFrame>> {
    let ac = &cfg.autocollimator;
    let rotations = serde_json::json!({
        "convention": "rotation-vector components about X, Y, Z; prism A = m, prism B = m*s, star sensor = m*s*b",
        "prism_a_arcsec": ac.prism_a_arcsec,
        "prism_b_arcsec": ac.prism_b_arcsec,
        "boresight_arcsec": ac.boresight_arcsec,
    });
    let mut out = Vec::new();
    for &view in views {
        let seed = cfg.render.seed.wrapping_add(view.seed_offset());
        let (w, h, truth_stars, on_detector, mut detector, returns) = match view {
            View::StarSensor => {
                let moved = crate::sky::scene::for_frame(cfg, &turned_stars(cfg, stars), frame);
                // Injected errors: the truth keeps the stars, the frame shows `drawn`.
                let (truth, drawn) = crate::inject::apply(cfg, &moved, frame);
                let still: Vec<_> = drawn.iter().map(|s| s.on_detector()).collect();
                let on = cfg.motion().apply(&still);
                let (w, h) = (cfg.frame.width_px, cfg.frame.height_px);
                (w, h, truth, on, cfg.detector(), Vec::new())
            }
            View::Autocollimator | View::XCcd => {
                let r = returns(cfg, view);
                let sigma = ac.psf_sigma_um / ac.pixel_pitch_um;
                let rows: Vec<TruthStar> = r
                    .iter()
                    .enumerate()
                    .map(|(i, p)| TruthStar {
                        id: i as u32 + 1,
                        x_px: p.x_px,
                        y_px: p.y_px,
                        mag: None,
                        electrons_e: ac.return_electrons_e,
                        sigma_px: sigma,
                        sky: None,
                        injected: None,
                    })
                    .collect();
                let on: Vec<_> = r
                    .iter()
                    .flat_map(|p| reticle_image(cfg, p.x_px, p.y_px))
                    .collect();
                let mut det = cfg.detector();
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
            "collimator_focal_length_mm": cfg.rig.collimator_focal_length_mm,
            "pixel_pitch_um": if view == View::StarSensor { cfg.sensor.pixel_pitch_um } else { ac.pixel_pitch_um },
            "reticle": ac.reticle,
            "inject": if view == View::StarSensor && cfg.inject.is_active() {
                serde_json::to_value(&cfg.inject).unwrap_or_default()
            } else {
                serde_json::Value::Null
            },
            "returns": returns,
            // What drew the stars: each star's Gaussian σ (the star rows), or the atlas.
            "psf": if view == View::StarSensor && atlas.is_some() {
                serde_json::json!({ "model": "atlas", "atlas": cfg.optics.atlas, "bands": cfg.optics.bands })
            } else {
                serde_json::json!({ "model": "gaussian" })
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
