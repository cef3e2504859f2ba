//! The thermal-drift calibration campaign in simulation (DESIGN.md §2; the seed paper's
//! purpose). Per temperature T of the sweep:
//!
//! 1. the thermal model gives the fixture's deformation m(T), the flange's s(T) relative to it
//!    and the boresight's b(T) relative to the flange ([`crate::decouple::thermal`]);
//! 2. the **star-sensor frame** is rendered with the sensor turned by the total m⊗s⊗b: each
//!    pinhole's direction in the sensor frame at the reference temperature, s₀, becomes
//!    (m⊗s⊗b)⁻¹ s₀; the frame is centroided (Gaussian fit) and Wahba's problem against the s₀
//!    gives the total rotation ("raw");
//! 3. the **autocollimator frames** of prisms A (sees m) and B (sees m⊗s) are rendered as the
//!    return spot where the prism's face reflects the beam (`optics::autocollimator`: a tilt
//!    about Y moves it along the rows, about Z along the columns; eq. 1–4 read it back), and the
//!    **X-CCD frames** as the spot at tan(2α)/k (eq. 5–7 inverted, rigorous form); all are
//!    centroided and turned back into prism angles;
//! 4. the decoupling core gives s = A⁻¹⊗B ("decoupled", the flange's drift free of the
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
use crate::centroid::{centroid_frame, CentroidParams, Method};
use crate::config::Config;
use crate::decouple::thermal::{ThermalModel, ARCSEC_PER_RAD};
use crate::decouple::{
    angles, decoupled, prism_roll, prism_tilt, rotation, to_measurement_frame, Variant,
};
use crate::error::{Error, Result};
use crate::frame::{FrameSpec, RenderOptions};
use crate::model::star::StarOnDetector;
use crate::optics::autocollimator::return_offset_mm;
use crate::render::Renderer;
use crate::truth::TruthStar;

/// What the campaign runs.
#[derive(Clone, Debug, PartialEq)]
pub struct CampaignParams {
    /// Temperatures, °C.
    pub temps_c: Vec<f64>,
    /// The thermal model.
    pub thermal: ThermalModel,
    /// Autocollimator and X-CCD focal length, mm (the collimator's: "through the same optics").
    pub ac_focal_length_mm: f64,
    /// Their pixel pitch, µm.
    pub ac_pixel_pitch_um: f64,
    /// Their frame side, px.
    pub ac_side_px: u32,
    /// M, mechanical → measurement frame (eq. 8), rows: the decoupled angles and their truth
    /// are reported in the measurement frame.
    pub measurement_matrix: [[f64; 3]; 3],
    /// Electrons of a return spot.
    pub spot_electrons_e: f64,
    /// σ of a return spot, px.
    pub spot_sigma_px: f64,
    /// Star-sensor frames averaged at each temperature (the star frame's roll about the
    /// boresight is ~20× noisier than its cross-boresight angles; averaging N frames divides
    /// every raw angle's noise by √N).
    pub star_frames_per_temperature: u32,
}

impl Default for CampaignParams {
    fn default() -> Self {
        Self {
            temps_c: (0..18).map(|i| -25.0 + 5.0 * f64::from(i)).collect(),
            thermal: ThermalModel::default(),
            ac_focal_length_mm: 1122.5,
            ac_pixel_pitch_um: 5.5,
            ac_side_px: 256,
            measurement_matrix: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            spot_electrons_e: 2e5,
            spot_sigma_px: 1.5,
            // Our choice: 16 frames keep 18 temperatures at 2048² under a minute on lavapipe
            // and bring the roll's rate error to ~0.001–0.004 ″/°C (BENCHMARKS.md).
            star_frames_per_temperature: 16,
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

struct Spot<'a> {
    renderer: &'a mut Renderer,
    cfg: &'a Config,
    p: &'a CampaignParams,
    seed: u64,
}

impl Spot<'_> {
    /// Renders one spot at (x, y) px of an autocollimator / X-CCD frame and measures it.
    fn measure(&mut self, x: f64, y: f64, frame: u32) -> Result<(f64, f64)> {
        let side = self.p.ac_side_px;
        let star = [StarOnDetector {
            x_px: x,
            y_px: y,
            electrons_e: self.p.spot_electrons_e,
            sigma_px: self.p.spot_sigma_px,
        }];
        let spec = FrameSpec {
            psf_atlas: None,
            width_px: side,
            height_px: side,
            stars: &star,
            detector: self.cfg.detector(),
            seed: self.seed,
            frame,
        };
        let adu = self.renderer.render(&spec, &RenderOptions::default())?.adu;
        let img = Image::new(side as usize, side as usize, &adu)?;
        let mut cp = CentroidParams {
            method: Method::Gauss,
            ..Default::default()
        };
        cp.detect.gain_e_per_adu = Some(self.cfg.detector.gain_e_per_adu);
        let found = centroid_frame(&img, &cp, None)?.stars;
        found
            .iter()
            .max_by(|a, b| a.flux.total_cmp(&b.flux))
            .map(|c| (c.x, c.y))
            .ok_or_else(|| Error::Invalid {
                key: "campaign".into(),
                message: format!("no return spot found in autocollimator frame {frame} (spot at {x:.1}, {y:.1} px)"),
            })
    }
}

/// Runs the campaign on the scene of `cfg` (its stars at the reference temperature).
/// `progress(done, total)` is called after each temperature.
pub fn run(
    renderer: &mut Renderer,
    cfg: &Config,
    p: &CampaignParams,
    mut progress: impl FnMut(usize, usize),
) -> Result<CampaignReport> {
    let t0 = Instant::now();
    let scene = cfg.scene_spec();
    let stars = crate::scene::build(&scene)?;
    let (w, h) = (cfg.frame.width_px, cfg.frame.height_px);
    let cam = cfg.camera();
    // Reference directions: single-star pinholes only (merged ones sit between two stars).
    let reference: Vec<(usize, [f64; 3])> = stars
        .iter()
        .enumerate()
        .filter(|(_, s)| s.sky.as_ref().is_none_or(|k| k.merged_hip.is_empty()))
        .map(|(i, s)| (i, cam.unit_vector(s.x_px, s.y_px)))
        .collect();
    let th = &p.thermal;
    let ac_c = 0.5 * (f64::from(p.ac_side_px) - 1.0);
    let pitch_mm = p.ac_pixel_pitch_um * 1e-3;
    let k = pitch_mm / p.ac_focal_length_mm;
    let adapter = renderer.adapter();
    let mut rows = Vec::new();
    for (it, &t) in p.temps_c.iter().enumerate() {
        let frame = it as u32;
        // The detector at the step's temperature: its dark current follows it.
        let mut at_t = cfg.clone();
        at_t.detector.temperature_c = t;
        let cfg = &at_t;
        let (m, s, b) = (
            rotation(th.fixture.angles_rad(t, th.t_ref_c)),
            rotation(th.flange.angles_rad(t, th.t_ref_c)),
            rotation(th.boresight.angles_rad(t, th.t_ref_c)),
        );
        let total = m * s * b;
        // Star-sensor frames: every pinhole turned by total⁻¹ in the sensor frame; the raw
        // attitude is the mean of `star_frames_per_temperature` frames (independent noise,
        // frame indices it·N + j), as a rig averages exposures on each temperature plateau.
        let n_frames = p.star_frames_per_temperature.max(1);
        let mut raws = Vec::with_capacity(n_frames as usize);
        let mut first = None;
        for j in 0..n_frames {
            let star_frame = frame * n_frames + j;
            let mut moved: Vec<TruthStar> =
                crate::scene::for_frame(&scene, cfg.render.seed, &stars, star_frame);
            let inv = total.inverse();
            for st in moved.iter_mut() {
                let d = inv * glam::DVec3::from_array(cam.unit_vector(st.x_px, st.y_px));
                if let Some((x, y)) = cam.project(d.to_array()) {
                    st.x_px = x;
                    st.y_px = y;
                }
            }
            let on_det: Vec<StarOnDetector> = moved.iter().map(|s| s.on_detector()).collect();
            let spec = FrameSpec {
                psf_atlas: None,
                width_px: w,
                height_px: h,
                stars: &on_det,
                detector: cfg.detector(),
                seed: cfg.render.seed,
                frame: star_frame,
            };
            let adu = renderer.render(&spec, &RenderOptions::default())?.adu;
            let img = Image::new(w as usize, h as usize, &adu)?;
            let mut cp = CentroidParams {
                method: Method::Gauss,
                ..Default::default()
            };
            cp.detect.gain_e_per_adu = Some(cfg.detector.gain_e_per_adu);
            cp.detect.saturation_adu = Some(f64::from((1u32 << cfg.detector.bit_depth) - 1));
            let star_report = centroid_frame(&img, &cp, None)?;
            let found = star_report.stars;
            let truth: Vec<TruthPoint> = reference
                .iter()
                .map(|&(i, _)| TruthPoint {
                    id: i as u32,
                    x_px: moved[i].x_px,
                    y_px: moved[i].y_px,
                })
                .collect();
            let obs: Vec<Observation> = match_stars(&truth, &found, 2.0)
                .iter()
                .filter(|q| found[q.detection].flags == 0)
                .map(|q| {
                    let c = &found[q.detection];
                    Observation {
                        sensor: cam.unit_vector(c.x, c.y),
                        icrs: reference[q.truth].1,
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
        // Prisms: autocollimator (tilts about Y, Z) and X-CCD (about X) spots.
        let mut spot = Spot {
            renderer,
            cfg,
            p,
            seed: cfg.render.seed ^ 0x5ca1ab1e,
        };
        let mut prism = |q: glam::DQuat, n: u32| -> Result<[f64; 3]> {
            let tru = angles(q);
            let (dy, dz) = return_offset_mm(tru, p.ac_focal_length_mm);
            let (x, y) = spot.measure(ac_c + dy / pitch_mm, ac_c + dz / pitch_mm, 4 * frame + n)?;
            let (beta, gamma) = prism_tilt(
                (x - ac_c) * pitch_mm,
                (y - ac_c) * pitch_mm,
                p.ac_focal_length_mm,
                Variant::Rigorous,
            );
            let y_ccd = (2.0 * tru[0]).tan() / k;
            let (xc, yc) = spot.measure(ac_c, ac_c + y_ccd, 4 * frame + n + 2)?;
            let alpha = prism_roll(
                xc - ac_c,
                yc - ac_c,
                k,
                k,
                p.ac_focal_length_mm,
                Variant::Rigorous,
            );
            Ok([alpha, beta, gamma])
        };
        let pa = prism(m, 0)?;
        let pb = prism(m * s, 1)?;
        let mm = p.measurement_matrix;
        let dec = to_measurement_frame(mm, decoupled(pa, pb, Variant::Rigorous));
        let (ta, tb) = (angles(m), angles(m * s));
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
            truth_arcsec: arcsec(to_measurement_frame(mm, angles(s))),
            truth_total_arcsec: arcsec(angles(total)),
            sensor_own_arcsec: arcsec(to_measurement_frame(
                mm,
                angles(rotation(pa).inverse() * rotation(raw)),
            )),
            truth_sensor_own_arcsec: arcsec(to_measurement_frame(mm, angles(s * b))),
            boresight_arcsec: arcsec(to_measurement_frame(
                mm,
                angles(rotation(pb).inverse() * rotation(raw)),
            )),
            truth_boresight_arcsec: arcsec(to_measurement_frame(mm, angles(b))),
            prism_error_arcsec: prism_error,
        });
        progress(it + 1, p.temps_c.len());
    }
    let mut rates = Vec::new();
    let tr = th.t_ref_c;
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
