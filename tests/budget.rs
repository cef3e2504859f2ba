//! The error budget (issue #24) through the real path: GPU frames, the centroider, the
//! decoupling core. Small campaigns (a 1024² star sensor, five temperatures, one star frame
//! each) keep it to about a minute on lavapipe.

mod common;

use starplate::batch::Shard;
use starplate::budget::{
    draw_errors, rig_facts, run, summarise, BudgetParams, Scenario, TrialResult,
};
use starplate::campaign::fit_line;
use starplate::config::budget::BudgetConfig;
use starplate::config::Config;
use starplate::decouple::thermal::ARCSEC_PER_RAD;
use starplate::io::atlas_cache::AtlasCache;
use starplate::render::Renderer;

const TEMPS: [f64; 5] = [-25.0, -5.0, 20.0, 40.0, 60.0];

fn renderer() -> Option<Renderer> {
    common::gpu().map(|g| Renderer::Gpu(Box::new(g)))
}

/// The default scene on a 1024² sensor, every effect off, then `f`.
fn config(f: impl FnOnce(&mut BudgetConfig)) -> Config {
    let mut c = Config::default_scene();
    c.frame.width_px = 1024;
    c.frame.height_px = 1024;
    let b = &mut c.budget;
    b.rig_thermal.enabled = false;
    b.air_path.enabled = false;
    b.instrument.enabled = false;
    b.process.enabled = false;
    b.plate.enabled = false;
    b.source.enabled = false;
    b.chromatic.enabled = false;
    f(b);
    c.validate().unwrap();
    c
}

fn params(trials: u32, sensitivity_trials: u32) -> BudgetParams {
    BudgetParams {
        temps_c: TEMPS.to_vec(),
        trials,
        sensitivity_trials,
        star_frames_per_temperature: 1,
        shard: Shard::ALL,
        atlas_cache: AtlasCache::Off,
    }
}

fn scenario<'a>(t: &'a TrialResult, name: &str) -> &'a starplate::budget::ScenarioResult {
    t.scenarios.iter().find(|s| s.scenario == name).unwrap()
}

/// One rate of a trial, as a prediction sees it.
struct Rate<'a> {
    /// 0, 1, 2 for X, Y, Z.
    axis: usize,
    /// The range below the reference temperature.
    low: bool,
    /// `sensor_own` or `boresight`.
    quantity: &'a str,
    /// The sweep's indices in its range, and their temperatures, °C.
    indices: Vec<usize>,
    temps_c: Vec<f64>,
}

/// Holds every rate error of trial `t` (all − none: the noise common to both removed) against
/// `predict`, within 3 % + `k_stderr` of the campaign's standard errors of that rate, printing
/// each. `temps` is the sweep the campaign ran. Returns the largest |prediction| (for the
/// test's "too small to test" guard) and each rate's (axis, measured error).
fn holds_against(
    t: &TrialResult,
    temps: &[f64],
    k_stderr: f64,
    predict: impl Fn(&Rate) -> f64,
) -> (f64, Vec<(usize, f64)>) {
    let mut worst = 0.0f64;
    let mut measured_all = Vec::new();
    for (all, none) in scenario(t, "all")
        .errors
        .iter()
        .zip(&scenario(t, "none").errors)
    {
        let axis = ["x", "y", "z"].iter().position(|a| *a == all.axis).unwrap();
        let low = all.range.ends_with("..20");
        let indices: Vec<usize> = (0..temps.len())
            .filter(|&i| {
                if low {
                    temps[i] <= 20.0
                } else {
                    temps[i] >= 20.0
                }
            })
            .collect();
        let rate = Rate {
            axis,
            low,
            quantity: &all.quantity,
            temps_c: indices.iter().map(|&i| temps[i]).collect(),
            indices,
        };
        let predicted = predict(&rate);
        let measured = all.error_arcsec_per_c - none.error_arcsec_per_c;
        eprintln!(
            "{} {} {}: measured {measured:.6}, predicted {predicted:.6}, stderr {:.5}",
            all.range, all.axis, all.quantity, all.stderr_arcsec_per_c
        );
        let tol = 0.03 * predicted.abs() + k_stderr * all.stderr_arcsec_per_c;
        assert!(
            (measured - predicted).abs() <= tol,
            "{} {} {}: measured {measured:.6} ″/°C, predicted {predicted:.6}",
            all.range,
            all.axis,
            all.quantity
        );
        worst = worst.max(predicted.abs());
        measured_all.push((axis, measured));
    }
    (worst, measured_all)
}

/// With every effect off, a trial is a campaign with its own noise: the spread of the rates
/// over trials must be the spread each campaign claims for itself (its line fit's standard
/// error), pooled over the 12 rates: Σ var over trials against Σ mean stderr². 12 trials give
/// 11 degrees of freedom per rate (the rates are correlated, so fewer in all than 132): the
/// ratio's 1σ is ~0.15–0.4, and 0.4…2.5 fails a factor of 2 in either σ (4 in variance).
/// Measured 0.77.
#[test]
fn with_every_effect_off_the_spread_is_the_campaigns_own_noise() {
    let Some(mut r) = renderer() else { return };
    let dir = tempfile::tempdir().unwrap();
    let trials = run(
        &mut r,
        &config(|_| {}),
        &params(12, 0),
        dir.path(),
        |_, _| {},
    )
    .unwrap();
    assert_eq!(trials.len(), 12);
    let rep = summarise(&trials);
    let (mut var, mut claimed) = (0.0, 0.0);
    for row in &rep.rates {
        var += row.sigma_arcsec_per_c.powi(2);
        let se2: Vec<f64> = trials
            .iter()
            .flat_map(|t| scenario(t, "all").errors.iter())
            .filter(|e| (&e.range, &e.axis, &e.quantity) == (&row.range, &row.axis, &row.quantity))
            .map(|e| e.stderr_arcsec_per_c.powi(2))
            .collect();
        claimed += se2.iter().sum::<f64>() / se2.len() as f64;
    }
    let ratio = var / claimed;
    eprintln!("budget variance / campaign stderr²: {ratio:.3} ({var:.3e} / {claimed:.3e})");
    assert!((0.4..2.5).contains(&ratio), "ratio {ratio}");
    // The trials are independent: every rate spreads (trials sharing one noise seed would
    // all give the same error, σ = 0).
    for row in &rep.rates {
        assert!(row.sigma_arcsec_per_c > 1e-4, "{row:?}");
    }
}

/// A plate drifting with the rig turns every pinhole's beam by p(T) = (v, −u)·δ(T)/f about
/// (Y, Z): the star frames (through the GPU, the centroider and Wahba) must move s⊗b and b by
/// −p, so each rate's error is −dp/dT, predicted from the drawn turn p(T) (whose δ/f from the
/// drawn shift `budget::tests` checks on every axis), not from the campaign's code. With the noise common to `all` and `none` removed, the rest is
/// the noise's decorrelation as the stars move (≤ 1 stderr of the campaign's rate: 1e-3
/// ″/°C across the boresight, 1e-2 about it); the drift's rates are 0.02–0.7 ″/°C, so 3 % +
/// 2 stderr holds them and fails a swapped axis, a sign or a factor of 2 (measured within
/// 0.6 % on Y). Twice the input σ gives twice the error (the effect is linear).
#[test]
fn a_drifting_plate_moves_the_rates_by_its_own_turn_and_scales_with_its_input() {
    let Some(mut r) = renderer() else { return };
    let mut contributions = Vec::new();
    for scale in [1.0, 2.0] {
        let cfg = config(|b| {
            let t = &mut b.rig_thermal;
            t.enabled = true;
            t.coupling = 0.05;
            t.wander_c = 0.0;
            t.plate_lateral_um_per_c = 50.0 * scale;
            t.plate_rotation_arcsec_per_c = 0.0;
            t.autocollimator_arcsec_per_c = 0.0;
            t.x_ccd_arcsec_per_c = 0.0;
            t.collimator_focal_ppm_per_c = 0.0;
        });
        let dir = tempfile::tempdir().unwrap();
        let trials = run(&mut r, &cfg, &params(1, 1), dir.path(), |_, _| {}).unwrap();
        let t = &trials[0];
        // The prediction, from the drawn errors.
        let rig = cfg.rig().unwrap();
        let facts = rig_facts(&cfg, &rig, &[]);
        let e = draw_errors(&cfg.budget, &facts, &TEMPS, 1, 0, Scenario::all());
        assert!(e.return_path_rad.iter().all(|r| *r == [0.0; 3]) && e.body_temps_c.is_empty());
        let (worst, measured) = holds_against(t, &TEMPS, 2.0, |r| {
            let p: Vec<f64> = r
                .indices
                .iter()
                .map(|&i| e.star_path_rad[i][0][r.axis] * ARCSEC_PER_RAD)
                .collect();
            -fit_line(&r.temps_c, &p).0
        });
        contributions.extend(measured.iter().filter(|m| m.0 == 2).map(|m| m.1));
        assert!(worst > 0.05, "the drift is too small to test: {worst}");
    }
    // 1× and 2× (each range, each quantity): twice the input, twice the error.
    let n = contributions.len() / 2;
    for i in 0..n {
        let (one, two) = (contributions[i], contributions[n + i]);
        assert!(
            (two - 2.0 * one).abs() <= 0.03 * two.abs() + 2e-3,
            "{one} → {two}"
        );
    }
}

/// The autocollimator and the X-CCD drifting with the rig turn their line of sight by a(T):
/// they read every prism face as turned by a⁻¹, so A and B both move by −a (s = A⁻¹⊗B keeps
/// none of it: common mode) and s⊗b = A⁻¹⊗raw and b = B⁻¹⊗raw move by +a. Predicted from the
/// drawn turn, not from the campaign's code: +da/dT, within 3 % + 2 standard errors; the sign
/// is the opposite of the star path's, so a reading through the wrong path fails. (1.5 ″/°C
/// with 5 % coupling keeps the returns within the campaign's 24 px search: a tilt moves a
/// return by 2θ·f.)
#[test]
fn a_drifting_autocollimator_moves_the_rates_by_its_own_turn() {
    let Some(mut r) = renderer() else { return };
    let cfg = config(|b| {
        let t = &mut b.rig_thermal;
        t.enabled = true;
        t.coupling = 0.05;
        t.wander_c = 0.0;
        t.plate_lateral_um_per_c = 0.0;
        t.plate_rotation_arcsec_per_c = 0.0;
        t.collimator_focal_ppm_per_c = 0.0;
        t.autocollimator_arcsec_per_c = 1.5;
        t.x_ccd_arcsec_per_c = 1.5;
    });
    let dir = tempfile::tempdir().unwrap();
    let trials = run(&mut r, &cfg, &params(1, 1), dir.path(), |_, _| {}).unwrap();
    let t = &trials[0];
    let rig = cfg.rig().unwrap();
    let facts = rig_facts(&cfg, &rig, &[]);
    let e = draw_errors(&cfg.budget, &facts, &TEMPS, 1, 0, Scenario::all());
    assert!(e.star_path_rad.iter().flatten().all(|p| *p == [0.0; 3]));
    let (worst, _) = holds_against(t, &TEMPS, 2.0, |r| {
        let a: Vec<f64> = r
            .indices
            .iter()
            .map(|&i| e.return_path_rad[i][r.axis] * ARCSEC_PER_RAD)
            .collect();
        fit_line(&r.temps_c, &a).0
    });
    assert!(worst > 0.02, "the drift is too small to test: {worst}");
}

/// Thermal lag over a heating-and-cooling cycle: the sensor is drawn at its lagged
/// temperatures (per axis), the rates are fitted against the set ones, so each rate's error
/// is the slope of the thermal model's angle at the lagged temperature minus its slope at the
/// set temperature: predicted from `[thermal]` and the first-order lag alone, against what the
/// frames, the centroider and the decoupling core measure (within 3 % + 2 standard errors).
/// Short plateaus (30 min against τ = 20–60 min) make the lag large (35–60 % of each step).
#[test]
fn thermal_lag_biases_the_rates_as_the_lagged_thermal_model_predicts() {
    let Some(mut r) = renderer() else { return };
    let cfg = config(|b| {
        let p = &mut b.process;
        p.enabled = true;
        p.dwell_min = 30.0;
        p.fixture_tau_min = [20.0, 30.0, 40.0];
        p.sensor_tau_min = [30.0, 45.0, 60.0];
        p.cycles = 1;
    });
    let dir = tempfile::tempdir().unwrap();
    let trials = run(&mut r, &cfg, &params(1, 1), dir.path(), |_, _| {}).unwrap();
    let t = &trials[0];
    let temps = starplate::budget::sweep(&TEMPS, &cfg.budget);
    assert_eq!(temps.len(), 10, "up and down");
    let lag = starplate::budget::lagged_temperatures(&temps, 20.0, &cfg.budget);
    let th = cfg.thermal.model();
    let (worst, _) = holds_against(t, &temps, 2.0, |r| {
        let k = r.axis;
        // s⊗b ≈ s + b to first order (the angles are < 10″: second order < 1e-9 ″).
        let angle = |t: f64| {
            let b = th.boresight.angles_rad(t, 20.0)[k];
            let s = th.flange.angles_rad(t, 20.0)[k];
            ARCSEC_PER_RAD * if r.quantity == "boresight" { b } else { s + b }
        };
        let lagged: Vec<f64> = r.indices.iter().map(|&i| angle(lag[i].1[k])).collect();
        let set: Vec<f64> = r.temps_c.iter().map(|&t| angle(t)).collect();
        fit_line(&r.temps_c, &lagged).0 - fit_line(&r.temps_c, &set).0
    });
    assert!(worst > 0.005, "the lag is too small to test: {worst}");
}

/// The reading's constants off (k_x, k_y and the collimator's f the reading assumes): eq. 5–7
/// read a roll change as (1 + ε_y) of itself (α = ½·atan(k_y·y); k calibrated on its own, so
/// f's error stays out of it), eq. 1–4 a tilt change as 1/(1 + ε_f). So A and B read as scaled, and s⊗b = A⁻¹⊗raw, b =
/// B⁻¹⊗raw err by −(scale − 1) times the fixture's (m) and the flange's (m⊗s) own rates, from
/// `[thermal]` alone. Across the frames the reading's noise cancels in all − none but for its
/// ε-scaled part (< 0.1 of a standard error).
#[test]
fn the_readings_constants_scale_the_prisms_as_eq_1_to_7_predict() {
    let Some(mut r) = renderer() else { return };
    let cfg = config(|b| {
        let i = &mut b.instrument;
        i.enabled = true;
        i.k_tolerance = 0.1;
        i.focal_tolerance = 0.05;
        i.measurement_matrix_arcsec = 0.0;
        i.autocollimator_repeatability_arcsec = 0.0;
        i.x_ccd_repeatability_arcsec = 0.0;
        i.x_ccd_orientation_arcsec = 0.0;
        i.prism_pyramidal_arcsec = 0.0;
        i.prism_orthogonality_arcsec = 0.0;
    });
    let dir = tempfile::tempdir().unwrap();
    let trials = run(&mut r, &cfg, &params(1, 1), dir.path(), |_, _| {}).unwrap();
    let t = &trials[0];
    let rig = cfg.rig().unwrap();
    let e = draw_errors(
        &cfg.budget,
        &rig_facts(&cfg, &rig, &[]),
        &TEMPS,
        1,
        0,
        Scenario::all(),
    );
    let (ey, ef) = (e.reader_k_error.1, e.reader_focal_error);
    assert!(
        ey.abs() > 0.01 && ef.abs() > 0.005,
        "draws too small to test: {ey} {ef}"
    );
    let scale = [1.0 + ey, 1.0 / (1.0 + ef), 1.0 / (1.0 + ef)];
    let th = cfg.thermal.model();
    let (worst, _) = holds_against(t, &TEMPS, 0.1, |r| {
        let k = r.axis;
        let pick =
            |x: &starplate::decouple::thermal::Rates| if r.low { x.low[k] } else { x.high[k] };
        let prism_rate = if r.quantity == "boresight" {
            pick(&th.fixture) + pick(&th.flange)
        } else {
            pick(&th.fixture)
        };
        -(scale[k] - 1.0) * prism_rate
    });
    assert!(worst > 0.002, "too small to test: {worst}");
}

/// An error put in by hand far above the rest (the X-CCD drifting 2 ″/°C about the boresight,
/// ~40× the default) is named first, and the next effect's contribution is far below it.
#[test]
fn an_error_put_in_by_hand_is_named_first() {
    let Some(mut r) = renderer() else { return };
    let cfg = config(|b| {
        *b = BudgetConfig::default();
        b.rig_thermal.x_ccd_arcsec_per_c = 2.0;
        b.rig_thermal.coupling = 0.2;
    });
    let dir = tempfile::tempdir().unwrap();
    let trials = run(&mut r, &cfg, &params(1, 1), dir.path(), |_, _| {}).unwrap();
    let rep = summarise(&trials);
    eprintln!("{:#?}", rep.sensitivity);
    assert_eq!(rep.sensitivity.len(), 7);
    assert_eq!(rep.dominant_effect.as_deref(), Some("rig_thermal"));
    let s = &rep.sensitivity;
    assert!(
        s[0].contribution_arcsec_per_c > 5.0 * s[1].contribution_arcsec_per_c,
        "{s:?}"
    );
    // With it, this rig fails the claim; the verdict says so.
    assert!(!rep.meets_0_02);
}

/// Shards run disjoint trials into one folder; their merge equals the unsharded budget.
#[test]
fn shards_merge_to_the_unsharded_result_exactly() {
    let Some(mut r) = renderer() else { return };
    let cfg = config(|b| {
        b.process.enabled = true;
        b.plate.enabled = true;
    });
    let whole = tempfile::tempdir().unwrap();
    let one = run(&mut r, &cfg, &params(3, 1), whole.path(), |_, _| {}).unwrap();
    let parts = tempfile::tempdir().unwrap();
    for i in 0..2 {
        let p = BudgetParams {
            shard: Shard { index: i, count: 2 },
            ..params(3, 1)
        };
        let got = run(&mut r, &cfg, &p, parts.path(), |_, _| {}).unwrap();
        assert_eq!(got.len(), if i == 0 { 2 } else { 1 });
    }
    let merged = starplate::budget::read_trials(&[parts.path().to_path_buf()], Some(3)).unwrap();
    let strip = |v: &[TrialResult]| -> Vec<TrialResult> {
        v.iter()
            .map(|t| TrialResult {
                elapsed_s: 0.0,
                ..t.clone()
            })
            .collect()
    };
    assert_eq!(strip(&merged), strip(&one));
    let a = summarise(&strip(&merged));
    assert_eq!(a.trials, 3);
    assert_eq!(a.sensitivity.len(), 2);
    // A rerun finds its trials' files and keeps them (resumable), bit for bit.
    let again = run(&mut r, &cfg, &params(3, 1), whole.path(), |_, _| {}).unwrap();
    assert_eq!(again, one);
    // A trial of another budget in the folder is refused by the merge.
    let other = config(|b| b.plate.enabled = true);
    let stray = tempfile::tempdir().unwrap();
    run(&mut r, &other, &params(1, 0), stray.path(), |_, _| {}).unwrap();
    let both = [parts.path().to_path_buf(), stray.path().to_path_buf()];
    let err = starplate::budget::read_trials(&both, None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("another budget"), "{err}");
    // A missing trial (a shard not run) is named; asking for fewer trials leaves the rest out.
    let folder = [parts.path().to_path_buf()];
    let err = starplate::budget::read_trials(&folder, Some(4))
        .unwrap_err()
        .to_string();
    assert!(err.contains("trial 3 of 0…3 is missing"), "{err}");
    assert_eq!(
        starplate::budget::read_trials(&folder, Some(2))
            .unwrap()
            .len(),
        2
    );
    std::fs::remove_file(parts.path().join("trials/trial-000001.json")).unwrap();
    let err = starplate::budget::read_trials(&folder, None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("trial 1 of 0…2 is missing"), "{err}");
    // The same trial with another result in a second folder is refused.
    let copy = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(copy.path().join("trials")).unwrap();
    let mut t0 = one[0].clone();
    t0.scenarios[0].errors[0].error_arcsec_per_c += 1e-9;
    std::fs::write(
        copy.path().join("trials/trial-000000.json"),
        serde_json::to_string(&t0).unwrap(),
    )
    .unwrap();
    let two = [whole.path().to_path_buf(), copy.path().to_path_buf()];
    let err = starplate::budget::read_trials(&two, None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("differs from the same trial"), "{err}");
}
