//! Tiny frames drawn with the f64 star model: known answers for the whole centroider.

use super::*;
use crate::model::rng::{draw, uniform_open01, Counter, Purpose};
use crate::model::star::{render_expected, StarOnDetector};

/// A noiseless f32 frame: `level` plus the stars.
fn frame(w: u32, h: u32, stars: &[StarOnDetector], level: f64) -> Vec<f32> {
    render_expected(w, h, stars)
        .into_iter()
        .map(|v| (v + level) as f32)
        .collect()
}

fn star(x: f64, y: f64, e: f64, s: f64) -> StarOnDetector {
    StarOnDetector {
        x_px: x,
        y_px: y,
        electrons_e: e,
        sigma_px: s,
        colour_nm: None,
    }
}

/// Noiseless frames have no noise to estimate: give the sky (level 100, σ 1) explicitly.
fn noiseless(method: Method, sigma: Option<f64>) -> CentroidParams {
    CentroidParams {
        method,
        psf_sigma_px: sigma,
        known_background: Some((100.0, 1.0)),
        ..Default::default()
    }
}

/// Stars on a 24-px grid at Philox-random sub-pixel phases.
fn grid(n: usize, flux: f64, sigma: f64, seed: u64) -> Vec<StarOnDetector> {
    (0..n * n)
        .map(|i| {
            let r = draw(seed, Counter::new(Purpose::Scene, i as u32).with_draw(3));
            let (gx, gy) = ((i % n) as f64, (i / n) as f64);
            star(
                12.0 + 24.0 * gx + uniform_open01(r[0]) - 0.5,
                12.0 + 24.0 * gy + uniform_open01(r[1]) - 0.5,
                flux,
                sigma,
            )
        })
        .collect()
}

fn nearest(stars: &[Centroid], x: f64, y: f64) -> &Centroid {
    stars
        .iter()
        .min_by(|a, b| {
            (a.x - x)
                .hypot(a.y - y)
                .total_cmp(&(b.x - x).hypot(b.y - y))
        })
        .expect("a star")
}

#[test]
fn fits_recover_noiseless_stars_at_random_phases() {
    let truth = grid(5, 2e4, 1.0, 11);
    let d = frame(120, 120, &truth, 100.0);
    let img = Image::new(120, 120, &d).unwrap();
    for (method, sigma) in [
        (Method::Gauss, None),
        (Method::Gauss, Some(1.0)),
        (Method::Psf, Some(1.0)),
    ] {
        let r = centroid_frame(&img, &noiseless(method, sigma), None).unwrap();
        assert_eq!(r.stars.len(), truth.len(), "{method:?}");
        for t in &truth {
            let c = nearest(&r.stars, t.x_px, t.y_px);
            // The model is the renderer's own: the fit is exact up to LM's tolerance (1e-7 px).
            assert!(
                (c.x - t.x_px).abs() < 1e-3 && (c.y - t.y_px).abs() < 1e-3,
                "{method:?}: star at ({}, {}) measured ({}, {})",
                t.x_px,
                t.y_px,
                c.x,
                c.y
            );
            assert!(
                (c.flux / t.electrons_e - 1.0).abs() < 1e-4,
                "flux {}",
                c.flux
            );
            assert_eq!(c.flags, 0);
        }
    }
}

#[test]
fn moment_methods_are_close_and_cog_is_worse_than_iwc() {
    let truth = grid(5, 2e4, 1.2, 12);
    let d = frame(120, 120, &truth, 100.0);
    let img = Image::new(120, 120, &d).unwrap();
    let worst = |m: Method| {
        let r = centroid_frame(&img, &noiseless(m, Some(1.2)), None).unwrap();
        truth
            .iter()
            .map(|t| {
                let c = nearest(&r.stars, t.x_px, t.y_px);
                (c.x - t.x_px).abs().max((c.y - t.y_px).abs())
            })
            .fold(0.0, f64::max)
    };
    let (cog, iwc) = (worst(Method::Cog), worst(Method::Iwc));
    // σ = 1.2: the matched-window IWC's S-curve is ~e^(−2π²σ²/2)-small (< 1e-3 px); the
    // thresholded CoG loses the tails beyond ~3.4σ asymmetrically: a few 1e-3 px.
    assert!(iwc < 1e-3, "iwc worst {iwc}");
    assert!(cog < 0.05 && cog > iwc, "cog worst {cog}, iwc {iwc}");
}

#[test]
fn two_stars_three_sigma_apart_are_both_found() {
    let s = 1.0;
    let truth = [star(20.0, 20.3, 1e4, s), star(23.0, 20.3, 1e4, s)];
    let d = frame(44, 40, &truth, 100.0);
    let img = Image::new(44, 40, &d).unwrap();
    for method in [Method::Iwc, Method::Gauss] {
        let r = centroid_frame(&img, &noiseless(method, Some(s)), None).unwrap();
        assert_eq!(r.stars.len(), 2, "{method:?}: {:?}", r.stars);
        for t in &truth {
            let c = nearest(&r.stars, t.x_px, t.y_px);
            assert!(c.flags & detect::FLAG_BLENDED != 0);
            // The joint fit separates them exactly; the windowed IWC is pulled by the
            // neighbour's wing (its Gaussian window still sees e^(−4.5)-weighted flux).
            let tol = if method == Method::Gauss { 1e-3 } else { 0.2 };
            assert!((c.x - t.x_px).abs() < tol, "{method:?} {c:?}");
        }
    }
}

#[test]
fn edge_and_saturated_stars_are_flagged() {
    let truth = [star(0.2, 15.0, 1e4, 1.0), star(20.0, 15.0, 1e6, 1.0)];
    let mut d = frame(40, 30, &truth, 100.0);
    d.iter_mut().for_each(|v| *v = v.min(30000.0));
    let img = Image::new(40, 30, &d).unwrap();
    let mut p = noiseless(Method::Gauss, None);
    p.detect.saturation_adu = Some(30000.0);
    let r = centroid_frame(&img, &p, None).unwrap();
    assert_eq!(
        r.stars.len(),
        2,
        "{:?} rejected {}",
        r.stars,
        r.rejected_point_like
    );
    let (e, s) = (nearest(&r.stars, 0.2, 15.0), nearest(&r.stars, 20.0, 15.0));
    assert!(e.flags & detect::FLAG_EDGE != 0, "{e:?}");
    assert!(s.flags & detect::FLAG_SATURATED != 0, "{s:?}");
    // The fit leaves the clipped core out and still finds the centre from the wings.
    assert!(
        (s.x - 20.0).abs() < 1e-3 && (s.y - 15.0).abs() < 1e-3,
        "{s:?}"
    );
}

#[test]
fn degenerate_frames_give_errors_or_nothing() {
    // 1×1 and constant frames: no pixel stands above the sky.
    let one = [7u16];
    let r = centroid_frame(
        &Image::new(1, 1, &one).unwrap(),
        &CentroidParams::default(),
        None,
    );
    assert!(r.unwrap().stars.is_empty());
    let flat = vec![500u16; 64 * 64];
    let r = centroid_frame(
        &Image::new(64, 64, &flat).unwrap(),
        &CentroidParams::default(),
        None,
    );
    assert!(r.unwrap().stars.is_empty());
    // All NaN: a clear error.
    let nan = vec![f32::NAN; 32 * 32];
    let e = centroid_frame(
        &Image::new(32, 32, &nan).unwrap(),
        &CentroidParams::default(),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("no finite pixel"), "{e}");
    // A star with a NaN hole is still measured; the hole is skipped.
    let mut d = frame(40, 40, &[star(20.0, 20.0, 1e4, 1.0)], 100.0);
    d[20 * 40 + 22] = f32::NAN;
    let r = centroid_frame(
        &Image::new(40, 40, &d).unwrap(),
        &noiseless(Method::Gauss, None),
        None,
    )
    .unwrap();
    assert_eq!(r.stars.len(), 1);
    assert!((r.stars[0].x - 20.0).abs() < 1e-3);
    // PSF fit without a PSF: an error naming the key.
    let e = centroid_frame(
        &Image::new(40, 40, &d).unwrap(),
        &noiseless(Method::Psf, None),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("`method`"), "{e}");
}

#[test]
fn psf_fit_with_a_sampled_psf_image_recovers_noiseless_stars() {
    // The PSF as the optics will hand it over: an image oversampled 8× (here a Gaussian).
    let (sigma, os) = (1.0, 8.0);
    let n = (2.0 * (6.0 * sigma * os) + 1.0) as usize;
    let c = (n as f64 - 1.0) / 2.0;
    let img_psf: Vec<f32> = (0..n * n)
        .map(|k| {
            let (x, y) = (((k % n) as f64 - c) / os, ((k / n) as f64 - c) / os);
            (-(x * x + y * y) / (2.0 * sigma * sigma)).exp() as f32
        })
        .collect();
    let psf = sampled_psf::SampledPsf::new("psf", n, n, &img_psf, os).unwrap();
    let truth = grid(4, 2e4, sigma, 13);
    let d = frame(96, 96, &truth, 100.0);
    let img = Image::new(96, 96, &d).unwrap();
    let r = centroid_frame(&img, &noiseless(Method::Psf, None), Some(&psf)).unwrap();
    assert_eq!(r.stars.len(), truth.len());
    for t in &truth {
        let c = nearest(&r.stars, t.x_px, t.y_px);
        // The model differs from the rendered Gaussian by < 2e-3 of the peak (midpoint rule and
        // spline, sampled_psf tests); its antisymmetric part moves the centre by ~1e-3 px.
        assert!(
            (c.x - t.x_px).abs() < 3e-3 && (c.y - t.y_px).abs() < 3e-3,
            "star ({}, {}) measured ({}, {})",
            t.x_px,
            t.y_px,
            c.x,
            c.y
        );
        assert!(
            (c.flux / t.electrons_e - 1.0).abs() < 5e-3,
            "flux {}",
            c.flux
        );
    }
}

#[test]
fn estimates_closer_than_the_merge_distance_are_one_star_and_farther_ones_stay_two() {
    let c = |x: f64, y: f64, snr: f64| Centroid {
        x,
        y,
        flux: 1.0,
        background: 0.0,
        snr,
        fwhm_px: 2.0,
        sigma_x_px: 0.01,
        sigma_y_px: 0.01,
        area_px: 9,
        peak: 1.0,
        flags: 0,
    };
    // (10, 10) and (10.3, 10.2) are one star; the higher SNR stays, flagged. (12, 10) is
    // another star 2 px away; (12.3, 10.45) is 0.54 px from it: two stars.
    let out = merge_split(vec![
        c(10.0, 10.0, 50.0),
        c(12.0, 10.0, 40.0),
        c(10.3, 10.2, 80.0),
        c(12.3, 10.45, 30.0),
    ]);
    let got: Vec<(f64, u32)> = out.iter().map(|s| (s.x, s.flags)).collect();
    assert_eq!(
        got,
        vec![(12.0, 0), (10.3, detect::FLAG_SPLIT), (12.3, 0)],
        "merge at < {SPLIT_MERGE_PX} px only"
    );
    // A non-finite estimate merges with nothing (a −NaN sorts first and once swallowed all).
    let out = merge_split(vec![
        c(-f64::NAN, 10.0, 90.0),
        c(10.0, 10.0, 50.0),
        c(12.0, 10.0, 40.0),
    ]);
    assert_eq!(out.len(), 3);
    assert!(out.iter().all(|s| s.flags == 0));
}
