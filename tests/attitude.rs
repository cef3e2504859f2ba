//! Closed loop: the default sky scene (Orion's belt through the rig) rendered on the GPU,
//! centroided, turned into star vectors, matched to the catalogue and solved for attitude,
//! which must come back as the pointing the plate was drilled for.

mod common;

use starplate::attitude::vectors::Camera;
use starplate::attitude::wahba::{q_method, svd, Observation};
use starplate::centroid::image::Image;
use starplate::centroid::matching::{match_stars, TruthPoint};
use starplate::centroid::{centroid_frame, CentroidParams, Method};
use starplate::config::Config;
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::sky::catalog::Catalog;
use starplate::sky::pointing::Attitude;

const ARCSEC: f64 = std::f64::consts::PI / 180.0 / 3600.0;

#[test]
fn attitude_from_a_rendered_sky_frame_is_the_plates_pointing() {
    let Some(mut gpu) = common::gpu() else { return };
    let cfg = Config::default_scene();
    let stars = starplate::scene::build(&cfg.scene_spec()).unwrap();
    let on_det: Vec<_> = stars.iter().map(|s| s.on_detector()).collect();
    let (w, h) = (cfg.frame.width_px, cfg.frame.height_px);
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: w,
        height_px: h,
        stars: &on_det,
        detector: cfg.detector(),
        seed: 5,
        frame: 0,
    };
    let adu = gpu.render(&spec, &RenderOptions::default()).unwrap().adu;
    let img = Image::new(w as usize, h as usize, &adu).unwrap();
    let mut p = CentroidParams {
        method: Method::Gauss,
        ..Default::default()
    };
    p.detect.gain_e_per_adu = Some(cfg.detector.gain_e_per_adu);
    p.detect.saturation_adu = Some(f64::from((1u32 << cfg.detector.bit_depth) - 1));
    let found = centroid_frame(&img, &p, None).unwrap().stars;
    // Truth pinholes that stand for one catalogue star (merged ones sit between two).
    let single: Vec<usize> = (0..stars.len())
        .filter(|&i| {
            stars[i]
                .sky
                .as_ref()
                .is_some_and(|k| k.merged_hip.is_empty())
        })
        .collect();
    let truth: Vec<TruthPoint> = single
        .iter()
        .map(|&i| TruthPoint {
            id: i as u32,
            x_px: stars[i].x_px,
            y_px: stars[i].y_px,
        })
        .collect();
    let pairs = match_stars(&truth, &found, 2.0);
    let cam = Camera::centred(cfg.sensor.focal_length_mm, cfg.sensor.pixel_pitch_um, w, h);
    let cat = Catalog::embedded();
    let obs: Vec<Observation> = pairs
        .iter()
        .filter(|q| found[q.detection].flags == 0)
        .map(|q| {
            let c = &found[q.detection];
            let hip = stars[single[q.truth]].sky.as_ref().unwrap().hip;
            Observation {
                sensor: cam.unit_vector(c.x, c.y),
                icrs: cat
                    .by_hip(hip)
                    .unwrap()
                    .unit_vector(cfg.pointing.epoch_jyear),
                sigma_rad: cam.sigma_rad(c),
            }
        })
        .collect();
    assert!(obs.len() >= 20, "{} stars", obs.len());
    let sol = q_method(&obs).unwrap();
    let truth_att = Attitude::from_ra_dec_roll(
        cfg.pointing.ra_deg.to_radians(),
        cfg.pointing.dec_deg.to_radians(),
        cfg.pointing.roll_deg.to_radians(),
    );
    // The error rotation in the sensor frame: small angles about X (roll), Y and Z (cross).
    let e = |a: &Attitude| -> [f64; 3] {
        let d = a.rotation() * truth_att.rotation().inverse();
        let s = if d.w < 0.0 { -2.0 } else { 2.0 };
        [s * d.x, s * d.y, s * d.z]
    };
    let err = e(&sol.attitude);
    let (sx, sy, sz) = (
        sol.covariance[0][0].sqrt(),
        sol.covariance[1][1].sqrt(),
        sol.covariance[2][2].sqrt(),
    );
    eprintln!(
        "{} stars; error roll {:.3}″ cross {:.3}″ {:.3}″; 1σ {:.3}″ {:.3}″ {:.3}″",
        obs.len(),
        err[0] / ARCSEC,
        err[1] / ARCSEC,
        err[2] / ARCSEC,
        sx / ARCSEC,
        sy / ARCSEC,
        sz / ARCSEC
    );
    // Targets: cross-boresight ≤ 1″ and roll ≤ 10″ (1σ), and the error within 5σ of the
    // solver's own covariance (the centroid σ's are the fit's, checked against the CRLB).
    assert!(
        sy < 1.0 * ARCSEC && sz < 1.0 * ARCSEC && sx < 10.0 * ARCSEC,
        "1σ {sx} {sy} {sz}"
    );
    assert!(
        err[0].abs() < 5.0 * sx + 0.2 * ARCSEC,
        "roll error {}″",
        err[0] / ARCSEC
    );
    assert!(
        err[1].abs() < 5.0 * sy + 0.05 * ARCSEC,
        "cross error {}″",
        err[1] / ARCSEC
    );
    assert!(
        err[2].abs() < 5.0 * sz + 0.05 * ARCSEC,
        "cross error {}″",
        err[2] / ARCSEC
    );
    // The SVD solver agrees (narrow field: ~1e-11 rad).
    let b = svd(&obs).unwrap();
    let d = e(&b.attitude);
    assert!(
        (0..3).all(|i| (d[i] - err[i]).abs() < 1e-9),
        "{d:?} vs {err:?}"
    );
}
