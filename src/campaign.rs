//! The thermal-drift calibration campaign in simulation (DESIGN.md §2; the seed paper's
//! purpose). Per temperature T of the sweep:
//!
//! 1. the thermal model gives the fixture's deformation m(T), the flange's s(T) relative to it
//!    and the boresight's b(T) relative to the flange ([`crate::decouple::thermal`]);
//! 2. the rig of the configuration is built with those rotations (prism A = m, prism B = m⊗s,
//!    boresight b, replacing `[autocollimator]`'s) and the star sensor's detector at T, and
//!    every frame is drawn by [`render_views`], the code behind `render --view all`: the
//!    collimator, the camera, the PSF atlas, motion, injected errors and the whole
//!    `[autocollimator]` table apply as they do there;
//! 3. the **star-sensor frames** (each pinhole turned by (m⊗s⊗b)⁻¹) are centroided (Gaussian
//!    fit) and Wahba's problem against the pinholes' directions at the reference temperature
//!    gives the total rotation ("raw"); the **autocollimator and X-CCD frames** are centroided
//!    and read back through eq. 1–4 and 5–7 in their rigorous forms
//!    ([`crate::decouple::prism_tilt`], [`crate::decouple::prism_roll`]) against the zero, the
//!    same frames at the reference temperature, which holds the prisms' mounting tilts
//!    ([`crate::decouple::prism_rotation`]). The frames are drawn by the mirror reflection of
//!    `optics::autocollimator` (vectors) and read by the paper's equations: two independent
//!    forms, so an axis swap or a factor of two on either side shows against the truth;
////! 4. the decoupling core gives s = A⁻¹⊗B ("decoupled", the flange's drift free of the
//!    fixture, which is the paper's "flange − mounting"), and what the calibration is for:
//!    **s⊗b = A⁻¹⊗raw**, the sensor's own drift with the fixture removed, and **b = B⁻¹⊗raw**,
//!    the boresight relative to its flange. (The paper's eq. 9 subtracts s from the star-map
//!    attitude, which leaves m⊗b: the fixture stays in. An erratum.)
//!
//! Then per axis and range (below / above the reference temperature) a least-squares line
//! through the angles gives each rate and its standard error, beside the simulated truth (s's
//! configured rates; s⊗b's and b's fitted through their true angles), the raw star-sensor
//! rates (m⊗s⊗b: fixture included), the fixture's (prism A) and the flange's (prism B).

use std::time::Instant;

use serde::Serialize;

use crate::attitude::wahba::{q_method, Observation};
use crate::centroid::image::Image;
use crate::centroid::matching::{match_stars, TruthPoint};
use crate::centroid::CentroidReport;
use crate::centroid::{centroid_frame, CentroidParams, Method};
use crate::config::Config;
use crate::decouple::thermal::Rates;
use crate::decouple::thermal::{ThermalModel, ARCSEC_PER_RAD};
use crate::decouple::{
    angles, decoupled, prism_roll, prism_rotation, prism_tilt, rotation, to_measurement_frame,
    Variant,
};
use crate::error::{Error, Result};
use crate::frame::RenderOptions;
use crate::io::atlas_cache::AtlasCache;
use crate::optics::geometry::Camera;
use crate::render::{build_atlas_cached, Renderer};
use crate::rig::Rig;
use crate::scene;
use crate::truth::TruthStar;
use crate::views::ViewFrame;
use crate::views::{render_views, View};
use glam::DQuat;

/// What the campaign runs. The rig itself (collimator, camera, detector, PSF, motion,
/// injected errors, the autocollimator and the X-CCD) is the configuration's.
#[derive(Clone, Debug, PartialEq)]
pub struct CampaignParams {
    /// Temperatures, °C.
    pub temps_c: Vec<f64>,
    /// The thermal model.
    pub thermal: ThermalModel,
    /// M, mechanical → measurement frame (eq. 8), rows: the decoupled angles and their truth
    /// are reported in the measurement frame.
    pub measurement_matrix: [[f64; 3]; 3],
    /// Star-sensor frames averaged at each temperature (the star frame's roll about the
    /// boresight is ~20× noisier than its cross-boresight angles; averaging N frames divides
    /// every raw angle's noise by √N).
    pub star_frames_per_temperature: u32,
    /// Where the star sensor's PSF atlas is cached (`Off`: built each run).
    pub atlas_cache: AtlasCache,
    /// What the rig does that its measurement does not know of (the error budget's effects,
    /// `crate::budget`); the default is the ideal rig.
    pub errors: RigErrors,
}

/// The rig's errors in one campaign, as values (drawn by `crate::budget` from its effects),
/// each applied where its physics acts, so that the frames and the centroider carry it:
///
/// - the **star path** (plate drift, the window's wedge, air turbulence) turns every pinhole's
///   collimated beam in the laboratory frame before the sensor's own rotation m⊗s⊗b;
/// - the **return path** (the autocollimator's and X-CCD's line of sight drifting, their
///   repeatability, turbulence) turns both prisms' returns: a line of sight turned by a reads
///   every face as turned by a⁻¹ (prism A drawn as a⁻¹⊗m, prism B as a⁻¹⊗m⊗s);
/// - **thermal lag**: the fixture and the sensor are drawn at their own temperatures, while
///   the sweep's rates are fitted against the set temperatures, and the truth stays the
///   steady state at the set temperature (what a calibration is meant to find);
/// - the **plate as drilled**: each pinhole drawn off its design place, while its reference
///   direction is the design's; the collimator's focal length drifting scales every
///   pinhole's off-axis angle;
/// - the **source**: each star frame's flux scaled (PWM flicker against the exposure, drift);
/// - the **reading's** constants known only to a tolerance: the X-CCD's scales k_x, k_y, the
///   autocollimator's focal length, and the measurement matrix M of eq. 8.
///
/// Empty per-temperature lists mean none; a list's entry `i` belongs to `temps_c[i]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RigErrors {
    /// Per temperature, per star frame: the star path's rotation vector, rad.
    pub star_path_rad: Vec<Vec<[f64; 3]>>,
    /// Per temperature: the return path's rotation vector (the line of sight's turn), rad.
    pub return_path_rad: Vec<[f64; 3]>,
    /// The same at the zero (the reference-temperature reading).
    pub zero_return_path_rad: [f64; 3],
    /// Per temperature: the fixture's and the sensor's temperatures per axis of their
    /// deformation (X, Y, Z), °C.
    pub body_temps_c: Vec<([f64; 3], [f64; 3])>,
    /// Per temperature: the collimator's angular scale against the nominal (its focal
    /// length drifting: a pinhole's off-axis angle times f/(f + δf)); empty: 1.
    pub plate_scale: Vec<f64>,
    /// Per temperature, per star frame: the source's flux factor (PWM flicker against the
    /// exposure, drift); empty: 1.
    pub star_flux_scale: Vec<Vec<f64>>,
    /// Per pinhole (star id): how it is drawn against its design.
    pub pinholes: std::collections::HashMap<u32, PinholeError>,
    /// Per prism (A, B): the reading's cross-coupling C (the faces' pyramidal and
    /// orthogonality errors): a prism turned by r reads as turned by (I + C)·r, rotation
    /// vectors.
    pub prism_coupling: [[[f64; 3]; 3]; 2],
    /// Relative errors of the X-CCD's k_x and k_y as the reading assumes them (0: exact).
    pub reader_k_error: (f64, f64),
    /// The X-CCD's orientation error the reading does not know of: its spot coordinates are
    /// read turned by this, rad (0: exact).
    pub reader_x_ccd_rotation_rad: f64,
    /// Relative error of the collimator focal length the reading assumes (0: exact).
    pub reader_focal_error: f64,
    /// The measurement matrix the reading assumes (None: the true one).
    pub reader_measurement_matrix: Option<[[f64; 3]; 3]>,
}

/// One pinhole drawn against its design: moved, brighter or fainter, its angle off the axis
/// scaled (its colour's lateral colour), its spot widened (defocus).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeError {
    /// Offset on the star sensor, px (as drilled).
    pub offset_px: (f64, f64),
    /// Flux factor (its diameter as drilled, squared).
    pub flux_factor: f64,
    /// Off-axis angle factor (lateral colour at its wavelength).
    pub angular_scale: f64,
    /// Blur added in quadrature to its PSF σ (Gaussian PSF stars), px.
    pub extra_sigma_px: f64,
}

impl Default for PinholeError {
    fn default() -> Self {
        Self {
            offset_px: (0.0, 0.0),
            flux_factor: 1.0,
            angular_scale: 1.0,
            extra_sigma_px: 0.0,
        }
    }
}

impl RigErrors {
    fn star_path(&self, it: usize, j: usize) -> DQuat {
        self.star_path_rad
            .get(it)
            .and_then(|v| v.get(j))
            .map_or(DQuat::IDENTITY, |r| rotation(*r))
    }

    /// (angular scale, flux factor) of star frame `j` at temperature `it`.
    fn star_scales(&self, it: usize, j: usize) -> (f64, f64) {
        (
            self.plate_scale.get(it).copied().unwrap_or(1.0),
            self.star_flux_scale
                .get(it)
                .and_then(|v| v.get(j))
                .copied()
                .unwrap_or(1.0),
        )
    }

    fn return_path(&self, it: usize) -> DQuat {
        self.return_path_rad
            .get(it)
            .map_or(DQuat::IDENTITY, |r| rotation(*r))
    }
}

/// `stars` (their directions in the laboratory frame as the camera images them) each first
/// drawn as its `pinholes` entry says, its off-axis angle scaled by `scale` (about the
/// collimator's axis, the boresight X) and its flux by `flux`, then turned by `q`.
fn moved_pinholes(
    cam: &Camera,
    stars: &[TruthStar],
    q: DQuat,
    (scale, flux): (f64, f64),
    pinholes: &std::collections::HashMap<u32, PinholeError>,
) -> Vec<TruthStar> {
    let mut out = stars.to_vec();
    for s in out.iter_mut() {
        let p = pinholes.get(&s.id).copied().unwrap_or_default();
        s.x_px += p.offset_px.0;
        s.y_px += p.offset_px.1;
        s.electrons_e *= flux * p.flux_factor;
        if let Some(sky) = s.sky.as_mut() {
            for b in sky.band_electrons_e.iter_mut() {
                *b *= flux * p.flux_factor;
            }
        }
        s.sigma_px = s.sigma_px.hypot(p.extra_sigma_px);
        let scale = scale * p.angular_scale;
        if q != DQuat::IDENTITY || scale != 1.0 {
            let u = glam::DVec3::from_array(cam.unit_vector(s.x_px, s.y_px));
            // tan θ scales as the angle does to first order: f/(f + δf) ≈ 1 − δf/f.
            let u = glam::DVec3::new(u.x, u.y * scale, u.z * scale).normalize();
            let d = q * u;
            if let Some((x, y)) = cam.project(d.to_array()) {
                s.x_px = x;
                s.y_px = y;
            }
        }
    }
    out
}

impl Default for CampaignParams {
    fn default() -> Self {
        Self {
            temps_c: (0..18).map(|i| -25.0 + 5.0 * f64::from(i)).collect(),
            thermal: ThermalModel::default(),
            measurement_matrix: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            // Our choice: 16 frames keep 18 temperatures at 2048² under a minute on lavapipe
            // and bring the roll's rate error to ~0.001–0.004 ″/°C (BENCHMARKS.md).
            star_frames_per_temperature: 16,
            atlas_cache: AtlasCache::Off,
            errors: RigErrors::default(),
        }
    }
}

/// Parses `lo:hi:step` (inclusive) into temperatures; the key names the flag in errors.
pub fn parse_temps(s: &str) -> Result<Vec<f64>> {
    let bad = |m: &str| Error::Invalid {
        key: "--temps".into(),
        message: format!("`{s}`: {m} (expected lo:hi:step, e.g. -25:60:5)"),
    };
    let v: Vec<f64> = s
        .split(':')
        .map(|p| p.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| bad("not three numbers"))?;
    let [lo, hi, step] = v[..] else {
        return Err(bad("not three numbers"));
    };
    let ok = lo.is_finite() && hi.is_finite() && step > 0.0 && hi >= lo;
    if !(ok && (-100.0..=150.0).contains(&lo) && hi <= 150.0) {
        return Err(bad("needs lo ≤ hi within −100…150 °C and step > 0"));
    }
    let n = ((hi - lo) / step + 1e-9).floor() as usize + 1;
    if n > 1000 {
        return Err(bad("more than 1000 temperatures"));
    }
    Ok((0..n).map(|i| lo + step * i as f64).collect())
}

/// One temperature's measurements and truths, ″ (rotation-vector components about X, Y, Z).
#[derive(Clone, Debug, Serialize)]
pub struct TemperatureRow {
    /// Temperature, °C.
    pub temperature_c: f64,
    /// Stars used in the attitude.
    pub stars: usize,
    /// Reference stars not matched (or flagged) in this frame.
    pub unmatched_stars: usize,
    /// The star frame's sky noise σ (background, read and dark-current noise), ADU.
    pub sky_noise_adu: f64,
    /// Total rotation from the star frame (m⊗s⊗b, measured).
    pub raw_arcsec: [f64; 3],
    /// Prism A (m, measured).
    pub prism_a_arcsec: [f64; 3],
    /// Prism B (m⊗s, measured).
    pub prism_b_arcsec: [f64; 3],
    /// s = A⁻¹⊗B (measured).
    pub decoupled_arcsec: [f64; 3],
    /// True s.
    pub truth_arcsec: [f64; 3],
    /// True m⊗s⊗b.
    pub truth_total_arcsec: [f64; 3],
    /// s⊗b = A⁻¹⊗raw (measured): the sensor's own drift, fixture removed.
    pub sensor_own_arcsec: [f64; 3],
    /// True s⊗b.
    pub truth_sensor_own_arcsec: [f64; 3],
    /// b = B⁻¹⊗raw (measured): the boresight relative to its flange.
    pub boresight_arcsec: [f64; 3],
    /// True b.
    pub truth_boresight_arcsec: [f64; 3],
    /// Largest |measured − true| of the prism angles, ″.
    pub prism_error_arcsec: f64,
}

/// One fitted rate (JSON contract keys first).
#[derive(Clone, Debug, Serialize)]
pub struct RateRow {
    /// `-25..20` style.
    pub range: String,
    /// `x`, `y`, `z`.
    pub axis: &'static str,
    /// The simulated truth: s's rate, ″/°C.
    pub truth_arcsec_per_c: f64,
    /// From the star frames (m⊗s⊗b).
    pub raw_arcsec_per_c: f64,
    /// From the prisms (A⁻¹⊗B).
    pub decoupled_arcsec_per_c: f64,
    /// Standard error of the decoupled rate.
    pub stderr_arcsec_per_c: f64,
    /// Standard error of the raw rate.
    pub raw_stderr_arcsec_per_c: f64,
    /// The fixture's (prism A, m) rate.
    pub fixture_arcsec_per_c: f64,
    /// The flange's (prism B, m⊗s) rate.
    pub flange_arcsec_per_c: f64,
    /// The sensor's own drift, s⊗b = A⁻¹⊗raw.
    pub sensor_own_arcsec_per_c: f64,
    /// Its standard error.
    pub sensor_own_stderr_arcsec_per_c: f64,
    /// The simulated truth of s⊗b's rate (fitted through its true angles).
    pub truth_sensor_own_arcsec_per_c: f64,
    /// The boresight relative to its flange, b = B⁻¹⊗raw.
    pub boresight_arcsec_per_c: f64,
    /// Its standard error.
    pub boresight_stderr_arcsec_per_c: f64,
    /// The simulated truth of b's rate (fitted through its true angles).
    pub truth_boresight_arcsec_per_c: f64,
}

/// The campaign's report.
#[derive(Clone, Debug, Serialize)]
pub struct CampaignReport {
    /// Fitted rates.
    pub rates: Vec<RateRow>,
    /// Per temperature.
    pub temperatures: Vec<TemperatureRow>,
    /// Wall time, s.
    pub elapsed_s: f64,
    /// Renderer.
    pub adapter: String,
}

fn arcsec(v: [f64; 3]) -> [f64; 3] {
    v.map(|x| x * ARCSEC_PER_RAD)
}

/// Least-squares slope of y on x and its standard error.
pub fn fit_line(x: &[f64], y: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    if x.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let slope = sxy / sxx;
    if x.len() < 3 {
        return (slope, f64::NAN);
    }
    let rss: f64 = x
        .iter()
        .zip(y)
        .map(|(a, b)| (b - my - slope * (a - mx)).powi(2))
        .sum();
    (slope, (rss / (n - 2.0) / sxx).sqrt())
}

/// The campaign's own settings for what it reads off the return views: the centroid
/// method for a reticle's image, and how far a return may move from the zero's between two
/// temperatures, px. The Gaussian fit: a cross-hair is symmetric about its centre, so the
/// least-squares fit of a symmetric model is stationary there, and the fit converges to
/// 1e-6 px; on a noiseless 2.2 px cross-hair it lands within 0.004 px of the centre at any
/// pixel phase (the windowed IWC, whose square window cuts the arms unevenly, within 0.006 px).
const RETURN_METHOD: Method = Method::Gauss;
const RETURN_SEARCH_PX: f64 = 24.0;

/// What the error-measurement path reads for one prism: its tilts (β, γ) from the
/// autocollimator frame (eq. 1–4, rigorous) and its rotation α about X from the X-CCD frame
/// (eq. 5–7, rigorous), rad, and where the two returns were found, px.
#[derive(Clone, Copy, Debug)]
struct PrismReading {
    tilt_rad: (f64, f64),
    roll_rad: f64,
    autocollimator_px: (f64, f64),
    x_ccd_px: (f64, f64),
}

/// Centroids `frame` as a user would: `method`, the rig detector's gain and saturation.
fn centroid_view(frame: &ViewFrame, method: Method, rig: &Rig) -> Result<CentroidReport> {
    let f = &frame.frame;
    let img = Image::new(f.width_px as usize, f.height_px as usize, &f.adu)?;
    let mut cp = CentroidParams {
        method,
        ..Default::default()
    };
    cp.detect.gain_e_per_adu = Some(rig.detector.gain_e_per_adu);
    // A return is one source, and a cross-hair is no Gaussian: the blend test would try (and
    // reject) a pair and a trail fit on every return, 85 % of a campaign's time.
    cp.detect.split_pairs = method != RETURN_METHOD || frame.view == View::StarSensor;
    cp.detect.saturation_adu = Some(f64::from((1u32 << rig.detector.bit_depth) - 1));
    centroid_frame(&img, &cp, None)
}

/// The measured centres of the detections in `frame` (centroided as a user would: the
/// campaign's return method, the CCD's gain), brightest first.
fn centroids(frame: &ViewFrame, method: Method, rig: &Rig) -> Result<Vec<(f64, f64, f64)>> {
    let mut v: Vec<(f64, f64, f64)> = centroid_view(frame, method, rig)?
        .stars
        .iter()
        .filter(|c| c.flags == 0)
        .map(|c| (c.x, c.y, c.flux))
        .collect();
    v.sort_by(|a, b| b.2.total_cmp(&a.2));
    Ok(v)
}

/// The brightest detection within [`RETURN_SEARCH_PX`] of `near`.
fn spot_near(
    found: &[(f64, f64, f64)],
    near: (f64, f64),
    what: &str,
    frame: u32,
) -> Result<(f64, f64)> {
    found
        .iter()
        .find(|c| (c.0 - near.0).hypot(c.1 - near.1) <= RETURN_SEARCH_PX)
        .map(|c| (c.0, c.1))
        .ok_or_else(|| Error::Invalid {
            key: "campaign".into(),
            message: format!(
                "no return found in the {what} frame {frame} within {RETURN_SEARCH_PX} px of ({:.1}, {:.1}) px: \
                 is the return too faint, off the CCD, or lost in the noise? ([autocollimator])",
                near.0, near.1
            ),
        })
}

/// Renders the autocollimator and X-CCD views of `rig` (frame `frame`) and reads prisms A and
/// B off them. `near` are where to look for each prism's returns (autocollimator, X-CCD).
fn read_prisms(
    renderer: &mut Renderer,
    rig: &Rig,
    frame: u32,
    near: [((f64, f64), (f64, f64)); 2],
    errors: &RigErrors,
) -> Result<[PrismReading; 2]> {
    let views = render_views(
        renderer,
        rig,
        &[],
        &[View::Autocollimator, View::XCcd],
        frame,
        &RenderOptions::default(),
        None,
    )?;
    let ac = &rig.autocollimator;
    // The reading's constants, as the rig knows them (`errors`: to a tolerance): the focal
    // length of eq. 1–4, and k_x, k_y of eq. 5–7, calibrated on their own (k = pitch/f by
    // design, its error its own).
    let f_true_mm = rig.geometry.collimator.focal_length_mm;
    let f_mm = f_true_mm * (1.0 + errors.reader_focal_error);
    let pitch_mm = ac.pixel_pitch_um * 1e-3;
    let k = pitch_mm / f_true_mm;
    let (kx, ky) = (
        k * (1.0 + errors.reader_k_error.0),
        k * (1.0 + errors.reader_k_error.1),
    );
    let (cx, cy) = (
        0.5 * (f64::from(ac.width_px) - 1.0),
        0.5 * (f64::from(ac.height_px) - 1.0),
    );
    let acf = centroids(&views[0], RETURN_METHOD, rig)?;
    let xcf = centroids(&views[1], RETURN_METHOD, rig)?;
    let read = |n: ((f64, f64), (f64, f64))| -> Result<PrismReading> {
        let a = spot_near(&acf, n.0, "autocollimator", frame)?;
        let x = spot_near(&xcf, n.1, "X-CCD", frame)?;
        Ok(PrismReading {
            tilt_rad: prism_tilt(
                (a.0 - cx) * pitch_mm,
                (a.1 - cy) * pitch_mm,
                f_mm,
                Variant::Rigorous,
            ),
            roll_rad: {
                // The X-CCD's orientation as the reading assumes it (`errors`: off by ψ).
                let (sn, cs) = errors.reader_x_ccd_rotation_rad.sin_cos();
                let (u, v) = (x.0 - cx, x.1 - cy);
                let (u, v) = if sn == 0.0 {
                    (u, v)
                } else {
                    (cs * u - sn * v, sn * u + cs * v)
                };
                prism_roll(u, v, kx, ky, f_mm, Variant::Rigorous)
            },
            autocollimator_px: a,
            x_ccd_px: x,
        })
    };
    Ok([read(near[0])?, read(near[1])?])
}

/// The rig of `cfg` with the thermal model's rotations (prism A = m, prism B = m⊗s,
/// boresight b: they replace `[autocollimator]`'s rotations) at the bodies' temperatures
/// `(fixture, sensor)`, per axis: m follows the fixture's, s, b and the detector the sensor's.
///
/// `returns`: `None` for the star sensor's rig (its detector at the sensor's temperature; its
/// view reads prism B's rotation as the flange's); for the return views' rig, the return
/// path's turn a and the reading's errors: the prisms are drawn as a⁻¹⊗(I + C_A)m and
/// a⁻¹⊗(I + C_B)(m⊗s), and the autocollimator's and the X-CCD's CCDs stay at the configured
/// temperature (they sit outside the thermal chamber, at the collimator's focus).
fn rig_at(
    cfg: &Config,
    th: &ThermalModel,
    (t_fixture, t_sensor): ([f64; 3], [f64; 3]),
    returns: Option<(DQuat, &RigErrors)>,
) -> Result<(Rig, [DQuat; 3])> {
    let tr = th.t_ref_c;
    let per_axis = |r: &Rates, t: [f64; 3]| [0, 1, 2].map(|k| r.angles_rad(t[k], tr)[k]);
    let (m, s, b) = (
        rotation(per_axis(&th.fixture, t_fixture)),
        rotation(per_axis(&th.flange, t_sensor)),
        rotation(per_axis(&th.boresight, t_sensor)),
    );
    let mut c = cfg.clone();
    let (a_inv, coupling) = match returns {
        None => {
            c.detector.temperature_c = t_sensor[0];
            (DQuat::IDENTITY, [[[0.0; 3]; 3]; 2])
        }
        Some((a, e)) => (a.inverse(), e.prism_coupling),
    };
    let read = |q: DQuat, k: usize| {
        if coupling[k] == [[0.0; 3]; 3] {
            return q;
        }
        let r = angles(q);
        let cr = [0, 1, 2].map(|i| r[i] + (0..3).map(|j| coupling[k][i][j] * r[j]).sum::<f64>());
        rotation(cr)
    };
    c.autocollimator.prism_a_arcsec = arcsec(angles(a_inv * read(m, 0)));
    c.autocollimator.prism_b_arcsec = arcsec(angles(a_inv * read(m * s, 1)));
    c.autocollimator.boresight_arcsec = arcsec(angles(b));
    Ok((c.rig()?, [m, s, b]))
}

/// Runs the campaign on the rig of `cfg` (its scene's stars at the reference temperature):
/// every frame is drawn by [`render_views`], as `render --view all` draws it (the collimator,
/// the camera, the PSF atlas, motion, injected errors and `[autocollimator]` all apply), and
/// every angle comes from the centroider's measurements on those frames. `progress(done,
/// total)` is called after each temperature.
pub fn run(
    renderer: &mut Renderer,
    cfg: &Config,
    p: &CampaignParams,
    mut progress: impl FnMut(usize, usize),
) -> Result<CampaignReport> {
    let t0 = Instant::now();
    cfg.validate()?;
    let th = &p.thermal;
    let e = &p.errors;
    let tr = th.t_ref_c;
    let (base, _) = rig_at(
        cfg,
        th,
        ([tr; 3], [tr; 3]),
        Some((rotation(e.zero_return_path_rad), e)),
    )?;
    let stars = scene::build(&base.scene)?;
    let (atlas, _) = build_atlas_cached(&base, renderer, &p.atlas_cache)?;
    let cam = base.geometry.camera;
    // Reference directions: single-star pinholes only (merged ones sit between two stars).
    let reference: std::collections::HashMap<u32, [f64; 3]> = stars
        .iter()
        .filter(|s| s.sky.as_ref().is_none_or(|k| k.merged_hip.is_empty()))
        .map(|s| (s.id, cam.unit_vector(s.x_px, s.y_px)))
        .collect();
    let n_temps = p.temps_c.len() as u32;
    // The zero of the error-measurement path: its frames at the reference temperature (frame
    // index n_temps, after the sweep's), where m = s = b = 0; a rig zeroes its autocollimator
    // there. Which detection is which prism is told by the returns' nominal places (the zero
    // frame's truth rows: labelling only, never a measurement); later frames look near the
    // zero's measured returns.
    let zero_views = render_views(
        renderer,
        &base,
        &[],
        &[View::Autocollimator, View::XCcd],
        n_temps,
        &RenderOptions::default(),
        None,
    )?;
    let nominal = |v: usize, id: u32| {
        let r = zero_views[v]
            .truth_stars
            .iter()
            .find(|s| s.id == id)
            .expect("a return for each prism");
        (r.x_px, r.y_px)
    };
    let near0 = [1, 2].map(|id| (nominal(0, id), nominal(1, id)));
    let zero = read_prisms(renderer, &base, n_temps, near0, e)?;
    let near = zero.map(|z| (z.autocollimator_px, z.x_ccd_px));
    let adapter = renderer.adapter();
    let mut rows = Vec::new();
    for (it, &t) in p.temps_c.iter().enumerate() {
        let frame = it as u32;
        // The bodies' own temperatures (thermal lag), else the set point.
        let bodies = e.body_temps_c.get(it).copied().unwrap_or(([t; 3], [t; 3]));
        let (rig, [m_drawn, s_drawn, _]) = rig_at(cfg, th, bodies, None)?;
        // The truth: the steady state at the set temperature.
        let (m, s, b) = (
            rotation(th.fixture.angles_rad(t, tr)),
            rotation(th.flange.angles_rad(t, tr)),
            rotation(th.boresight.angles_rad(t, tr)),
        );
        let total = m * s * b;
        // Star-sensor frames: the raw attitude is the mean of `star_frames_per_temperature`
        // frames (independent noise, frame indices it·N + j), as a rig averages exposures on
        // each temperature plateau.
        let n_frames = p.star_frames_per_temperature.max(1);
        let mut raws = Vec::with_capacity(n_frames as usize);
        let mut first = None;
        for j in 0..n_frames {
            let star_frame = frame * n_frames + j;
            let q = e.star_path(it, j as usize);
            let scales = e.star_scales(it, j as usize);
            let drawn = if q == DQuat::IDENTITY && scales == (1.0, 1.0) && e.pinholes.is_empty() {
                None
            } else {
                Some(moved_pinholes(&cam, &stars, q, scales, &e.pinholes))
            };
            let vf = render_views(
                renderer,
                &rig,
                drawn.as_deref().unwrap_or(&stars),
                &[View::StarSensor],
                star_frame,
                &RenderOptions::default(),
                atlas.as_ref(),
            )?
            .pop()
            .expect("the star-sensor view");
            let star_report = centroid_view(&vf, Method::Gauss, &rig)?;
            let found = star_report.stars;
            // The truth rows say where each reference star was drawn: matching only.
            let truth: Vec<(TruthPoint, [f64; 3])> = vf
                .truth_stars
                .iter()
                .filter_map(|t| {
                    reference.get(&t.id).map(|d| {
                        (
                            TruthPoint {
                                id: t.id,
                                x_px: t.x_px,
                                y_px: t.y_px,
                            },
                            *d,
                        )
                    })
                })
                .collect();
            let points: Vec<TruthPoint> = truth.iter().map(|t| t.0).collect();
            let obs: Vec<Observation> = match_stars(&points, &found, 2.0)
                .iter()
                .filter(|q| found[q.detection].flags == 0)
                .map(|q| {
                    let c = &found[q.detection];
                    Observation {
                        sensor: cam.unit_vector(c.x, c.y),
                        icrs: truth[q.truth].1,
                        sigma_rad: cam.sigma_rad(c),
                    }
                })
                .collect();
            let sol = q_method(&obs)?;
            raws.push(angles(sol.attitude.rotation().inverse()));
            if first.is_none() {
                first = Some((obs.len(), star_report.noise_adu));
            }
        }
        let (n_obs, sky_noise_adu) = first.expect("at least one star frame");
        let raw = [0, 1, 2].map(|a| raws.iter().map(|r| r[a]).sum::<f64>() / raws.len() as f64);
        // Prisms: the return views at this temperature, read against the zero.
        let (ret_rig, _) = rig_at(cfg, th, bodies, Some((e.return_path(it), e)))?;
        let now = read_prisms(renderer, &ret_rig, frame, near, e)?;
        let prism = |i: usize| {
            prism_rotation(
                now[i].tilt_rad,
                zero[i].tilt_rad,
                now[i].roll_rad - zero[i].roll_rad,
            )
        };
        let (pa, pb) = (prism(0), prism(1));
        // The reading's M (eq. 8) for what it measures, the true M for the truth.
        let mm = e.reader_measurement_matrix.unwrap_or(p.measurement_matrix);
        let mt = p.measurement_matrix;
        let dec = to_measurement_frame(mm, decoupled(pa, pb, Variant::Rigorous));
        // The reading's error against the prisms as drawn (lag included, the return path's
        // turn not: that is an error of the rig, not of the reading).
        let (ta, tb) = (angles(m_drawn), angles(m_drawn * s_drawn));
        let prism_error = (0..3)
            .map(|i| (pa[i] - ta[i]).abs().max((pb[i] - tb[i]).abs()))
            .fold(0.0, f64::max)
            * ARCSEC_PER_RAD;
        rows.push(TemperatureRow {
            temperature_c: t,
            stars: n_obs,
            unmatched_stars: reference.len() - n_obs,
            sky_noise_adu,
            raw_arcsec: arcsec(raw),
            prism_a_arcsec: arcsec(pa),
            prism_b_arcsec: arcsec(pb),
            decoupled_arcsec: arcsec(dec),
            truth_arcsec: arcsec(to_measurement_frame(mt, angles(s))),
            truth_total_arcsec: arcsec(angles(total)),
            sensor_own_arcsec: arcsec(to_measurement_frame(
                mm,
                angles(rotation(pa).inverse() * rotation(raw)),
            )),
            truth_sensor_own_arcsec: arcsec(to_measurement_frame(mt, angles(s * b))),
            boresight_arcsec: arcsec(to_measurement_frame(
                mm,
                angles(rotation(pb).inverse() * rotation(raw)),
            )),
            truth_boresight_arcsec: arcsec(to_measurement_frame(mt, angles(b))),
            prism_error_arcsec: prism_error,
        });
        progress(it + 1, p.temps_c.len());
    }
    let mut rates = Vec::new();
    let lo_t = p.temps_c.iter().copied().fold(f64::INFINITY, f64::min);
    let hi_t = p.temps_c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    for (range, low) in [
        (format!("{lo_t}..{tr}"), true),
        (format!("{tr}..{hi_t}"), false),
    ] {
        let sel: Vec<&TemperatureRow> = rows
            .iter()
            .filter(|r| {
                if low {
                    r.temperature_c <= tr
                } else {
                    r.temperature_c >= tr
                }
            })
            .collect();
        if sel.len() < 2 {
            continue;
        }
        let x: Vec<f64> = sel.iter().map(|r| r.temperature_c).collect();
        for (ai, axis) in ["x", "y", "z"].into_iter().enumerate() {
            let col = |f: fn(&TemperatureRow) -> [f64; 3]| -> Vec<f64> {
                sel.iter().map(|r| f(r)[ai]).collect()
            };
            let (dec, dec_se) = fit_line(&x, &col(|r| r.decoupled_arcsec));
            let (raw, raw_se) = fit_line(&x, &col(|r| r.raw_arcsec));
            let (fix, _) = fit_line(&x, &col(|r| r.prism_a_arcsec));
            let (flange, _) = fit_line(&x, &col(|r| r.prism_b_arcsec));
            let (own, own_se) = fit_line(&x, &col(|r| r.sensor_own_arcsec));
            let (own_truth, _) = fit_line(&x, &col(|r| r.truth_sensor_own_arcsec));
            let (bore, bore_se) = fit_line(&x, &col(|r| r.boresight_arcsec));
            let (bore_truth, _) = fit_line(&x, &col(|r| r.truth_boresight_arcsec));
            // The truth: s's configured rates, in the measurement frame (eq. 8).
            let m = p.measurement_matrix;
            let (lo_r, hi_r) = (
                to_measurement_frame(m, th.flange.low),
                to_measurement_frame(m, th.flange.high),
            );
            let truth = if low { lo_r[ai] } else { hi_r[ai] };
            rates.push(RateRow {
                range: range.clone(),
                axis,
                truth_arcsec_per_c: truth,
                raw_arcsec_per_c: raw,
                decoupled_arcsec_per_c: dec,
                stderr_arcsec_per_c: dec_se,
                raw_stderr_arcsec_per_c: raw_se,
                fixture_arcsec_per_c: fix,
                flange_arcsec_per_c: flange,
                sensor_own_arcsec_per_c: own,
                sensor_own_stderr_arcsec_per_c: own_se,
                truth_sensor_own_arcsec_per_c: own_truth,
                boresight_arcsec_per_c: bore,
                boresight_stderr_arcsec_per_c: bore_se,
                truth_boresight_arcsec_per_c: bore_truth,
            });
        }
    }
    Ok(CampaignReport {
        rates,
        temperatures: rows,
        elapsed_s: t0.elapsed().as_secs_f64(),
        adapter,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temperatures_parse_and_bad_ones_name_the_flag() {
        assert_eq!(parse_temps("-25:60:5").unwrap().len(), 18);
        assert_eq!(parse_temps("20:20:1").unwrap(), vec![20.0]);
        for bad in ["a:b:c", "10:0:1", "0:10:0", "1:2", "-500:0:1"] {
            let e = parse_temps(bad).unwrap_err().to_string();
            assert!(e.contains("--temps"), "{bad}: {e}");
        }
    }

    #[test]
    fn line_fit_recovers_slope_and_its_error() {
        let x: Vec<f64> = (0..10).map(f64::from).collect();
        let y: Vec<f64> = x.iter().map(|v| 3.0 + 0.5 * v).collect();
        let (s, e) = fit_line(&x, &y);
        assert!((s - 0.5).abs() < 1e-12 && e < 1e-12);
        let y2: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, v)| 0.5 * v + if i % 2 == 0 { 0.1 } else { -0.1 })
            .collect();
        let (_, e2) = fit_line(&x, &y2);
        assert!(e2 > 1e-3);
    }
}
