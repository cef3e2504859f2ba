//! The campaign on the GPU: the decoupled drift rates against the simulated truth, the prism
//! angles from the autocollimator and X-CCD frames, and a campaign without deformation.

mod common;

use starplate::campaign::{run, CampaignParams};
use starplate::config::Config;
use starplate::decouple::thermal::{Rates, ThermalModel};
use starplate::render::Renderer;

fn renderer() -> Option<Renderer> {
    common::gpu().map(|g| Renderer::Gpu(Box::new(g)))
}

#[test]
fn decoupled_rates_match_the_truth_and_prisms_are_recovered() {
    let Some(mut r) = renderer() else { return };
    let p = CampaignParams {
        temps_c: vec![-25.0, -5.0, 20.0, 40.0, 60.0],
        star_frames_per_temperature: 4,
        ..Default::default()
    };
    let rep = run(&mut r, &Config::default_scene(), &p, |_, _| {}).unwrap();
    assert_eq!(rep.rates.len(), 6);
    for x in &rep.rates {
        // Target: within 0.005 ″/°C (measured ~1e-4 with 18 temperatures, BENCHMARKS.md).
        assert!(
            (x.decoupled_arcsec_per_c - x.truth_arcsec_per_c).abs() < 0.005,
            "{x:?}"
        );
        // The fixture's rate is Table 2's mounting row; the raw star-sensor rate includes it,
        // so raw − fixture ≈ the sensor's own drift s⊗b about the well-measured cross axes.
        if x.axis != "x" {
            let d = x.raw_arcsec_per_c - x.fixture_arcsec_per_c - x.truth_sensor_own_arcsec_per_c;
            assert!(d.abs() < 0.01, "{x:?}");
        }
    }
    for t in &rep.temperatures {
        // Each prism angle is half a return's angle, read against the zero's: the Gaussian fit
        // of the default cross-hair (2e5 e⁻, σ 2.2 px) has a position σ of ~0.017 px (its
        // reported error), so an angle's σ ≈ 0.5 · 1.01″/px · 0.017 · √2 ≈ 0.012″; the largest
        // of six stays under 4σ.
        assert!(t.prism_error_arcsec < 0.05, "{t:?}");
        assert!(t.stars >= 20);
    }
    // Dark current doubles every 6 °C: at 60 °C it adds ~100 e⁻ a pixel in 0.1 s, raising the
    // sky noise from √(10 + 64 + 3) ≈ 8.8 e⁻ to √(111 + 64 + 3) ≈ 13.3 e⁻ (1.47 → 2.2 ADU).
    let (cold, hot) = (&rep.temperatures[0], &rep.temperatures[4]);
    assert!(
        hot.sky_noise_adu > 1.3 * cold.sky_noise_adu,
        "{} vs {}",
        hot.sky_noise_adu,
        cold.sky_noise_adu
    );
}

#[test]
fn the_sensors_own_drift_and_its_boresight_are_recovered_with_and_without_b() {
    let Some(mut r) = renderer() else { return };
    let temps: Vec<f64> = (0..10).map(|i| -25.0 + 9.5 * f64::from(i)).collect();
    // The default thermal model has b ≠ 0 (s⊗b is Table 2's "ideal" row, Y-sign erratum).
    let p = CampaignParams {
        temps_c: temps.clone(),
        star_frames_per_temperature: 8,
        ..Default::default()
    };
    let rep = run(&mut r, &Config::default_scene(), &p, |_, _| {}).unwrap();
    for x in &rep.rates {
        // About X (the boresight roll) a star frame measures the attitude ~20× worse than
        // across it (tests/attitude.rs): there each rate is held to 4 of its standard errors.
        let tol = |se: f64| {
            if x.axis == "x" {
                4.0 * se + 1e-3
            } else {
                0.005
            }
        };
        let own = x.sensor_own_arcsec_per_c - x.truth_sensor_own_arcsec_per_c;
        let bore = x.boresight_arcsec_per_c - x.truth_boresight_arcsec_per_c;
        assert!(
            own.abs() < tol(x.sensor_own_stderr_arcsec_per_c),
            "s⊗b: {x:?}"
        );
        assert!(
            bore.abs() < tol(x.boresight_stderr_arcsec_per_c),
            "b: {x:?}"
        );
        // s⊗b is not s: b is seen (0.0047–0.0129 ″/°C across the boresight).
        if x.axis != "x" {
            assert!(
                (x.truth_sensor_own_arcsec_per_c - x.truth_arcsec_per_c).abs() > 0.004,
                "{x:?}"
            );
            assert!(
                (x.sensor_own_arcsec_per_c - x.decoupled_arcsec_per_c).abs() > 0.002,
                "{x:?}"
            );
        }
    }
    // With b = 0, s⊗b is s: its truth equals s's, and the estimate follows.
    let no_b = CampaignParams {
        temps_c: temps,
        star_frames_per_temperature: 4,
        thermal: ThermalModel {
            boresight: Rates::ZERO,
            ..ThermalModel::default()
        },
        ..Default::default()
    };
    let rep = run(&mut r, &Config::default_scene(), &no_b, |_, _| {}).unwrap();
    for x in &rep.rates {
        assert!(
            (x.truth_sensor_own_arcsec_per_c - x.truth_arcsec_per_c).abs() < 1e-6,
            "{x:?}"
        );
        assert!(x.truth_boresight_arcsec_per_c.abs() < 1e-9, "{x:?}");
        if x.axis != "x" {
            assert!(
                (x.sensor_own_arcsec_per_c - x.truth_arcsec_per_c).abs() < 0.005,
                "{x:?}"
            );
            assert!(x.boresight_arcsec_per_c.abs() < 0.005, "{x:?}");
        }
    }
}

#[test]
fn a_campaign_without_deformation_reports_no_drift() {
    let Some(mut r) = renderer() else { return };
    let p = CampaignParams {
        temps_c: vec![-20.0, 0.0, 20.0, 40.0, 60.0],
        star_frames_per_temperature: 4,
        thermal: ThermalModel {
            t_ref_c: 20.0,
            fixture: Rates::ZERO,
            flange: Rates::ZERO,
            boresight: Rates::ZERO,
        },
        ..Default::default()
    };
    let rep = run(&mut r, &Config::default_scene(), &p, |_, _| {}).unwrap();
    // The truth is zero at every temperature, so each axis's per-frame scatter σ is the RMS
    // of its five angles (5 degrees of freedom). A range's slope through its three
    // temperatures (−20, 0, 20 or 20, 40, 60 °C: Σ(T − T̄)² = 800 °C²) then has the standard
    // error σ/√800; zero within 4 of them, plus 1e-5 ″/°C for a scatter that is all
    // quantisation. (The fit's own standard error has 1 degree of freedom: |t| > 4 happens
    // 16 % of the time by chance, which is why it is not the yardstick here.)
    let rms = |f: &dyn Fn(&starplate::campaign::TemperatureRow) -> [f64; 3], k: usize| {
        let n = rep.temperatures.len() as f64;
        (rep.temperatures
            .iter()
            .map(|t| f(t)[k].powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    };
    for x in &rep.rates {
        let k = ["x", "y", "z"].iter().position(|a| *a == x.axis).unwrap();
        let raw_se = rms(&|t| t.raw_arcsec, k) / 800f64.sqrt();
        let dec_se = rms(&|t| t.decoupled_arcsec, k) / 800f64.sqrt();
        assert!(
            x.decoupled_arcsec_per_c.abs() < 4.0 * dec_se + 1e-5,
            "{x:?}: decoupled, standard error {dec_se}"
        );
        assert!(
            x.raw_arcsec_per_c.abs() < 4.0 * raw_se + 1e-4,
            "{x:?}: raw, standard error {raw_se}"
        );
        // The decoupled rate's yardstick is small: a 0.01 ″/°C drift would stand out.
        assert!(4.0 * dec_se < 0.002, "{dec_se}");
    }
}

#[test]
fn a_noiseless_campaign_recovers_the_configured_rotations() {
    let Some(mut r) = renderer() else { return };
    let mut cfg = Config::default_scene();
    cfg.detector.shot_noise = false;
    cfg.detector.read_noise = false;
    // A boresight drift the prisms cannot see, and a measurement frame with X and Y swapped.
    let thermal = ThermalModel {
        boresight: Rates {
            low: [0.01, -0.02, 0.03],
            high: [-0.01, 0.02, -0.03],
        },
        ..ThermalModel::default()
    };
    let p = CampaignParams {
        temps_c: vec![-25.0, 20.0, 60.0],
        star_frames_per_temperature: 2,
        thermal,
        measurement_matrix: [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        ..Default::default()
    };
    let rep = run(&mut r, &cfg, &p, |_, _| {}).unwrap();
    const ARCSEC: f64 = 1.0;
    for t in &rep.temperatures {
        // Prism angles from noiseless return frames: the Gaussian fit of a cross-hair lands
        // within 0.004 px of its centre at any pixel phase (campaign::RETURN_METHOD), at the
        // reading and at the zero: 0.5 · 1.01″/px · 2 · 0.004 px ≈ 0.004″; s, a difference
        // of two prisms, twice that.
        assert!(t.prism_error_arcsec < 5e-3 * ARCSEC, "{t:?}");
        for i in 0..3 {
            assert!(
                (t.decoupled_arcsec[i] - t.truth_arcsec[i]).abs() < 1e-2 * ARCSEC,
                "{t:?}"
            );
        }
        // The star frames see the whole m⊗s⊗b, boresight included (to the roll's precision).
        for i in 1..3 {
            assert!(
                (t.raw_arcsec[i] - t.truth_total_arcsec[i]).abs() < 0.05,
                "{t:?}"
            );
        }
    }
}

#[test]
fn the_campaign_draws_and_reads_the_configured_error_measurement_path() {
    let Some(mut r) = renderer() else { return };
    // Not the defaults: another CCD (7.4 µm pixels, 640 × 480), a pinhole reticle, a smaller
    // prism face and other mounting tilts. Were any of them hard-coded on either side (the
    // frames or the reading), the angles would miss by the ratio (7.4/5.5) or the spots would
    // not be found.
    let mut cfg = Config::default_scene();
    cfg.detector.shot_noise = false;
    cfg.detector.read_noise = false;
    let ac = &mut cfg.autocollimator;
    ac.pixel_pitch_um = 7.4;
    ac.width_px = 640;
    ac.height_px = 480;
    ac.reticle = starplate::optics::autocollimator::Reticle::Pinhole;
    ac.prism_aperture_mm = 15.0;
    ac.prism_a_offset_arcsec = [-40.0, 30.0];
    ac.prism_b_offset_arcsec = [50.0, -20.0];
    // Configured rotations are replaced by the thermal model's.
    ac.prism_a_arcsec = [100.0, 100.0, 100.0];
    let p = CampaignParams {
        temps_c: vec![-25.0, 60.0],
        star_frames_per_temperature: 1,
        ..Default::default()
    };
    let rep = run(&mut r, &cfg, &p, |_, _| {}).unwrap();
    for t in &rep.temperatures {
        // A pinhole of σ = 0.42·650 nm·1122.5 mm/15 mm = 20.4 µm (2.8 px) is fitted within
        // ~0.002 px; 0.5 · 1.36″/px · 2 · 0.002 ≈ 0.003″.
        assert!(t.prism_error_arcsec < 5e-3, "{t:?}");
        // The rotations are the thermal model's (several arcsec at −25 °C), not the 100″.
        assert!(t.prism_a_arcsec.iter().all(|a| a.abs() < 10.0), "{t:?}");
    }
}
