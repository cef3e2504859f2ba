//! The rig designer's question, "can this rig calibrate this sensor?": a Monte Carlo error
//! budget of the thermal-drift calibration. Each trial draws every error of the rig from its distribution (`[budget]`,
//! `config::budget`) and runs a whole campaign through the real path (`campaign::run`: GPU
//! frames, the centroider, Wahba, the decoupling core), with the errors applied where their
//! physics acts (`campaign::RigErrors`). A trial's calibration error is, per range, axis and
//! quantity (s⊗b, the sensor's own drift; b, the boresight relative to its flange), the fitted
//! rate minus the simulated truth's.
//!
//! Per trial the draws are keyed by `[budget] seed` and the trial's index (`model::rng`,
//! purpose `Budget`), and so is the frames' noise seed: every scenario of a trial (all effects,
//! none, each alone, all but each) sees the same draws and the same noise (common random
//! numbers), so an effect's own contribution to a trial is `alone − none`, free of the
//! frames' noise to first order. Trials are independent: shards split them as `batch` splits
//! frames, each trial is one file, and a merge reads the files of every shard.
//!
//! The sensitivity table runs 2 + 2E campaigns per trial (E effects), so it runs on the first
//! `sensitivity_trials` trials only; the budget's distribution uses every trial.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::batch::Shard;
use crate::campaign::{run as run_campaign, CampaignParams, PinholeError, RateRow, RigErrors};
use crate::config::budget::BudgetConfig;
use crate::config::Config;
use crate::decouple::rotation;
use crate::decouple::thermal::ARCSEC_PER_RAD;
use crate::error::{Error, Result};
use crate::io::atlas_cache::AtlasCache;
use crate::io::atomic::write_bytes_atomic;
use crate::model::rng;
use crate::model::rng::{draw, normals, Counter, Purpose};
use crate::render::Renderer;
use crate::rig::Rig;
use crate::scene;
use crate::truth::TruthStar;

/// The calibration this budget is held against: the seed paper's claim, ″/°C.
pub const CLAIM_ARCSEC_PER_C: f64 = 0.02;

/// One effect class of `[budget]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Effect {
    /// `[budget.rig_thermal]`.
    RigThermal,
    /// `[budget.air_path]`.
    AirPath,
    /// `[budget.instrument]`.
    Instrument,
    /// `[budget.process]`.
    Process,
    /// `[budget.plate]`.
    Plate,
    /// `[budget.source]`.
    Source,
    /// `[budget.chromatic]`.
    Chromatic,
}

impl Effect {
    /// Every effect, in the table's order.
    pub const ALL: [Effect; 7] = [
        Effect::RigThermal,
        Effect::AirPath,
        Effect::Instrument,
        Effect::Process,
        Effect::Plate,
        Effect::Source,
        Effect::Chromatic,
    ];

    /// The `[budget]` sub-table's name.
    pub fn name(self) -> &'static str {
        match self {
            Effect::RigThermal => "rig_thermal",
            Effect::AirPath => "air_path",
            Effect::Instrument => "instrument",
            Effect::Process => "process",
            Effect::Plate => "plate",
            Effect::Source => "source",
            Effect::Chromatic => "chromatic",
        }
    }

    fn enabled(self, b: &BudgetConfig) -> bool {
        match self {
            Effect::RigThermal => b.rig_thermal.enabled,
            Effect::AirPath => b.air_path.enabled,
            Effect::Instrument => b.instrument.enabled,
            Effect::Process => b.process.enabled,
            Effect::Plate => b.plate.enabled,
            Effect::Source => b.source.enabled,
            Effect::Chromatic => b.chromatic.enabled,
        }
    }

    fn index(self) -> usize {
        Effect::ALL.iter().position(|e| *e == self).expect("listed")
    }
}

/// Which effects a campaign applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Scenario {
    on: [bool; 7],
}

impl Scenario {
    /// The effects for which `f` holds.
    pub fn of(f: impl Fn(Effect) -> bool) -> Self {
        Self {
            on: Effect::ALL.map(f),
        }
    }

    /// Every effect.
    pub fn all() -> Self {
        Self::of(|_| true)
    }

    /// Whether `e` is on.
    pub fn is_on(self, e: Effect) -> bool {
        self.on[e.index()]
    }
}

/// What the budget runs.
#[derive(Clone, Debug)]
pub struct BudgetParams {
    /// The sweep's temperatures, °C (with `[budget.process] cycles` > 0: run up and down).
    pub temps_c: Vec<f64>,
    /// Monte Carlo trials.
    pub trials: u32,
    /// Trials (the first ones) that also run the sensitivity scenarios.
    pub sensitivity_trials: u32,
    /// Star-sensor frames averaged per temperature.
    pub star_frames_per_temperature: u32,
    /// Which trials this process runs.
    pub shard: Shard,
    /// The star sensor's atlas cache.
    pub atlas_cache: AtlasCache,
}

/// One rate's calibration error in one campaign, ″/°C.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RateError {
    /// `-25..20` style.
    pub range: String,
    /// `x`, `y`, `z`.
    pub axis: String,
    /// `sensor_own` (s⊗b) or `boresight` (b).
    pub quantity: String,
    /// Fitted rate − the truth's.
    #[serde(deserialize_with = "null_as_nan")]
    pub error_arcsec_per_c: f64,
    /// The campaign's own standard error of the fitted rate (from its line's residuals; NaN,
    /// written null, for a range of two temperatures).
    #[serde(deserialize_with = "null_as_nan")]
    pub stderr_arcsec_per_c: f64,
}

/// JSON writes a NaN as null; read it back as NaN.
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// One campaign of a trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioResult {
    /// `all`, `none`, `alone:EFFECT` or `without:EFFECT`.
    pub scenario: String,
    /// Its errors.
    pub errors: Vec<RateError>,
}

/// One trial, as its file holds it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialResult {
    /// Which budget it belongs to: a hash of the configuration and the parameters.
    pub key: String,
    /// The trial's index.
    pub trial: u32,
    /// Its campaigns.
    pub scenarios: Vec<ScenarioResult>,
    /// Its wall time, s.
    pub elapsed_s: f64,
    /// The renderer that drew its frames (GPU adapter or the CPU reference).
    pub adapter: String,
}

/// One row of the budget's distribution (contract keys).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BudgetRate {
    /// `-25..20` style.
    pub range: String,
    /// `x`, `y`, `z`.
    pub axis: String,
    /// `sensor_own` or `boresight`.
    pub quantity: String,
    /// Mean error over trials, ″/°C.
    pub mean_error_arcsec_per_c: f64,
    /// Its standard deviation (n − 1), ″/°C.
    pub sigma_arcsec_per_c: f64,
    /// The 95th percentile of |error|, ″/°C.
    pub p95_abs_arcsec_per_c: f64,
}

/// One row of the sensitivity table. Each figure is the largest over ranges, axes and
/// quantities of an RMS over the sensitivity trials (a bias counts: RMS² = mean² + σ²).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Sensitivity {
    /// The `[budget]` sub-table.
    pub effect: String,
    /// RMS error with this effect alone (and the frames' noise), ″/°C.
    pub sigma_alone_arcsec_per_c: f64,
    /// RMS error with every other effect, ″/°C.
    pub sigma_without_arcsec_per_c: f64,
    /// RMS of (alone − none): the effect's own contribution, the noise common to both
    /// removed, ″/°C.
    pub contribution_arcsec_per_c: f64,
}

/// The budget's report (`budget --json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BudgetReport {
    /// Trials summarised.
    pub trials: usize,
    /// The distribution per range, axis and quantity (all enabled effects).
    pub rates: Vec<BudgetRate>,
    /// Each effect alone, and all but it.
    pub sensitivity: Vec<Sensitivity>,
    /// The RMS error with no effect (noise only), the sensitivity's floor, ″/°C.
    pub noise_only_sigma_arcsec_per_c: Option<f64>,
    /// Every p95 |error| within the claim, 0.02 ″/°C.
    pub meets_0_02: bool,
    /// The effect of the largest contribution (None without a sensitivity table).
    pub dominant_effect: Option<String>,
    /// Wall time of the trials summarised (their sum), s.
    pub elapsed_s: f64,
}

/// Four normal draws of trial `trial`: frame word `frame`, draw `d`.
fn gauss4(seed: u64, trial: u32, frame: u32, d: u32) -> [f64; 4] {
    let w = draw(
        seed,
        Counter::new(Purpose::Budget, trial)
            .with_frame(frame)
            .with_draw(d),
    );
    let (a, b) = normals(w[0], w[1]);
    let (c, e) = normals(w[2], w[3]);
    [a, b, c, e]
}

/// The draw numbers of `gauss4`, one per use.
mod draws {
    pub const RIG_COEFFICIENTS: u32 = 0;
    pub const LAB_WANDER: u32 = 1;
    pub const STAR_TURBULENCE: u32 = 2;
    pub const RETURN_TURBULENCE: u32 = 3;
    pub const INSTRUMENT: u32 = 4;
    pub const REPEATABILITY: u32 = 5;
    pub const PINHOLE: u32 = 6;
    pub const NOISE_SEED: u32 = 7;
    pub const PWM_PHASE: u32 = 8;
}

/// The frames' noise seed of trial `trial`.
pub fn trial_noise_seed(seed: u64, trial: u32) -> u64 {
    let w = draw(
        seed,
        Counter::new(Purpose::Budget, trial).with_draw(draws::NOISE_SEED),
    );
    (u64::from(w[0]) << 32) | u64::from(w[1])
}

/// The sweep the budget runs: `temps` once, or `cycles` times up and down.
pub fn sweep(temps: &[f64], b: &BudgetConfig) -> Vec<f64> {
    let cycles = if b.process.enabled {
        b.process.cycles
    } else {
        0
    };
    if cycles == 0 {
        return temps.to_vec();
    }
    let mut up = temps.to_vec();
    up.sort_by(f64::total_cmp);
    let mut out = Vec::new();
    for _ in 0..cycles {
        out.extend(&up);
        out.extend(up.iter().rev());
    }
    out
}

/// First-order lags from a soak at `t_ref`: each body's temperature per axis at the end of
/// each plateau (`[budget.process]`), (fixture, sensor), °C.
pub fn lagged_temperatures(
    temps: &[f64],
    t_ref: f64,
    b: &BudgetConfig,
) -> Vec<([f64; 3], [f64; 3])> {
    let p = &b.process;
    let kf = p.fixture_tau_min.map(|tau| (-p.dwell_min / tau).exp());
    let ks = p.sensor_tau_min.map(|tau| (-p.dwell_min / tau).exp());
    let (mut tf, mut ts) = ([t_ref; 3], [t_ref; 3]);
    temps
        .iter()
        .map(|&t| {
            for a in 0..3 {
                tf[a] = t + (tf[a] - t) * kf[a];
                ts[a] = t + (ts[a] - t) * ks[a];
            }
            (tf, ts)
        })
        .collect()
}

/// 3 × 3 rows times rows.
fn mat_mul(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// Everything the budget needs to know of the rig to draw its errors.
#[derive(Clone, Debug)]
pub struct RigFacts {
    /// The collimator's focal length, mm.
    pub collimator_focal_mm: f64,
    /// The star sensor's focal length over its pixel pitch, px.
    pub sensor_focal_px: f64,
    /// The pinholes: (star id, the rms wavelength of its detected light, nm; NaN unknown).
    pub pinholes: Vec<(u32, f64)>,
    /// The star sensor's focal length, mm.
    pub sensor_focal_mm: f64,
    /// The star sensor's f-number.
    pub sensor_f_number: f64,
    /// The star sensor's pixel pitch, µm.
    pub sensor_pitch_um: f64,
    /// The pinholes' design diameter, µm.
    pub pinhole_diameter_um: f64,
    /// The reference temperature, °C.
    pub t_ref_c: f64,
    /// M (eq. 8), rows.
    pub measurement_matrix: [[f64; 3]; 3],
    /// The star sensor's exposure, s.
    pub exposure_s: f64,
    /// The source's PWM duty (`[rig] pwm_duty`).
    pub pwm_duty: f64,
}

/// The on-time within [t0, t0 + t] of a square wave of period `p` on for `duty·p` at the
/// start of each period.
pub fn pwm_on_time(t0: f64, t: f64, p: f64, duty: f64) -> f64 {
    let on = |x: f64| (x / p).floor() * duty * p + (x.rem_euclid(p)).min(duty * p);
    on(t0 + t) - on(t0)
}

/// Trial `trial`'s errors for the effects `on` of `b` (those `b` enables), over `temps` with
/// `frames` star frames each. The draws do not depend on `on`: an effect switched off is
/// drawn and not applied.
pub fn draw_errors(
    b: &BudgetConfig,
    facts: &RigFacts,
    temps: &[f64],
    frames: u32,
    trial: u32,
    on: Scenario,
) -> RigErrors {
    let on = Scenario::of(|e| on.is_on(e) && e.enabled(b));
    let seed = b.seed;
    let n = temps.len();
    let zero_word = n as u32;
    let rad = |arcsec: f64| arcsec / ARCSEC_PER_RAD;
    let mut e = RigErrors {
        star_path_rad: vec![vec![[0.0; 3]; frames as usize]; n],
        return_path_rad: vec![[0.0; 3]; n],
        ..RigErrors::default()
    };
    let add = |v: &mut [f64; 3], d: [f64; 3]| {
        for k in 0..3 {
            v[k] += d[k];
        }
    };
    let t_ref = facts.t_ref_c;
    // The laboratory's temperature per plateau and at the zero (rig thermal, air path).
    let r = &b.rig_thermal;
    let lab = |word: u32, t: f64| {
        let g = gauss4(seed, trial, word, draws::LAB_WANDER)[0];
        r.rig_temp_c + r.coupling * (t - t_ref) + r.wander_c * g
    };
    let lab_zero = lab(zero_word, t_ref);
    if on.is_on(Effect::RigThermal) {
        let c0 = gauss4(seed, trial, 0, draws::RIG_COEFFICIENTS);
        let c1 = gauss4(seed, trial, 1, draws::RIG_COEFFICIENTS);
        let (plate_u, plate_v) = (
            c0[0] * r.plate_lateral_um_per_c,
            c0[1] * r.plate_lateral_um_per_c,
        );
        let plate_rot = rad(c0[2] * r.plate_rotation_arcsec_per_c);
        let ac = [
            rad(c1[1] * r.x_ccd_arcsec_per_c),
            rad(c0[3] * r.autocollimator_arcsec_per_c),
            rad(c1[0] * r.autocollimator_arcsec_per_c),
        ];
        let focal_ppm = c1[2] * r.collimator_focal_ppm_per_c;
        e.plate_scale = vec![1.0; n];
        let f_um = facts.collimator_focal_mm * 1e3;
        for (i, &t) in temps.iter().enumerate() {
            let dt = lab(i as u32, t) - lab_zero;
            // A pinhole moved by δ along the plate's u (Y) turns its beam about Z by −δ/f,
            // one moved along v (Z) about Y by +δ/f; the plate turned about the optical axis
            // turns every beam about X.
            let plate = [plate_rot * dt, plate_v * dt / f_um, -plate_u * dt / f_um];
            for v in e.star_path_rad[i].iter_mut() {
                add(v, plate);
            }
            add(&mut e.return_path_rad[i], ac.map(|a| a * dt));
            e.plate_scale[i] = 1.0 / (1.0 + focal_ppm * 1e-6 * dt);
        }
    }
    if on.is_on(Effect::AirPath) {
        let a = &b.air_path;
        let wedge = [0.0, rad(a.wedge_arcsec[0]), rad(a.wedge_arcsec[1])];
        for (i, &t) in temps.iter().enumerate() {
            let sigma = rad(a.turbulence_arcsec_per_c) * (t - lab(i as u32, t)).abs();
            for (j, v) in e.star_path_rad[i].iter_mut().enumerate() {
                let word = (i as u32) * frames + j as u32;
                let g = gauss4(seed, trial, word, draws::STAR_TURBULENCE);
                add(v, [0.0, sigma * g[0], sigma * g[1]]);
                add(v, wedge);
            }
            let g = gauss4(seed, trial, i as u32, draws::RETURN_TURBULENCE);
            add(
                &mut e.return_path_rad[i],
                [0.0, sigma * g[0] + wedge[1], sigma * g[1] + wedge[2]],
            );
        }
        let sigma0 = rad(a.turbulence_arcsec_per_c) * (t_ref - lab_zero).abs();
        let g = gauss4(seed, trial, zero_word, draws::RETURN_TURBULENCE);
        add(
            &mut e.zero_return_path_rad,
            [0.0, sigma0 * g[0] + wedge[1], sigma0 * g[1] + wedge[2]],
        );
    }
    if on.is_on(Effect::Instrument) {
        let ins = &b.instrument;
        let g0 = gauss4(seed, trial, 0, draws::INSTRUMENT);
        let g1 = gauss4(seed, trial, 1, draws::INSTRUMENT);
        e.reader_k_error = (ins.k_tolerance * g0[0], ins.k_tolerance * g0[1]);
        e.reader_focal_error = ins.focal_tolerance * g0[2];
        let d = rotation([g0[3], g1[0], g1[1]].map(|g| rad(ins.measurement_matrix_arcsec * g)));
        let dm = glam::DMat3::from_quat(d).transpose().to_cols_array_2d(); // rows
        e.reader_measurement_matrix = Some(mat_mul(dm, facts.measurement_matrix));
        let repeat = |word: u32| {
            let g = gauss4(seed, trial, word, draws::REPEATABILITY);
            [
                rad(ins.x_ccd_repeatability_arcsec * g[0]),
                rad(ins.autocollimator_repeatability_arcsec * g[1]),
                rad(ins.autocollimator_repeatability_arcsec * g[2]),
            ]
        };
        for i in 0..n {
            add(&mut e.return_path_rad[i], repeat(i as u32));
        }
        add(&mut e.zero_return_path_rad, repeat(zero_word));
        e.reader_x_ccd_rotation_rad = rad(ins.x_ccd_orientation_arcsec * g1[2]);
        // Each prism's faces: pyramidal error (tilts into the roll) and orthogonality (one
        // tilt into the other), rad.
        for (k, c) in e.prism_coupling.iter_mut().enumerate() {
            let g = gauss4(seed, trial, 2 + k as u32, draws::INSTRUMENT);
            let (pyr, orth) = (
                rad(ins.prism_pyramidal_arcsec),
                rad(ins.prism_orthogonality_arcsec),
            );
            c[0][1] = pyr * g[0];
            c[0][2] = pyr * g[1];
            c[1][2] = orth * g[2];
            c[2][1] = orth * g[3];
        }
    }
    if on.is_on(Effect::Process) {
        e.body_temps_c = lagged_temperatures(temps, t_ref, b);
    }
    if on.is_on(Effect::Source) {
        let src = &b.source;
        let period = 1.0 / src.pwm_frequency_hz;
        let sign = if gauss4(seed, trial, 0, draws::PWM_PHASE)[0] < 0.0 {
            -1.0
        } else {
            1.0
        };
        e.star_flux_scale = (0..n)
            .map(|i| {
                let along = if n > 1 {
                    i as f64 / (n - 1) as f64
                } else {
                    0.5
                };
                let drift = 1.0 + sign * src.drift * (along - 0.5);
                (0..frames)
                    .map(|j| {
                        let word = (i as u32) * frames + j + 1;
                        let w = draw(
                            seed,
                            Counter::new(Purpose::Budget, trial)
                                .with_frame(word)
                                .with_draw(draws::PWM_PHASE),
                        );
                        let t0 = rng::uniform_open01(w[0]) * period;
                        let flicker = pwm_on_time(t0, facts.exposure_s, period, facts.pwm_duty)
                            / (facts.pwm_duty * facts.exposure_s);
                        drift * flicker
                    })
                    .collect()
            })
            .collect();
    }
    // Per pinhole: the plate as drilled, the colour's lateral colour and focal shift, the
    // window's pressure defocus (blurs add in quadrature).
    let defocus_sigma_px =
        |dz_um: f64| dz_um.abs() / (4.0 * facts.sensor_f_number) / facts.sensor_pitch_um;
    let any = [Effect::Plate, Effect::Chromatic, Effect::AirPath]
        .into_iter()
        .any(|x| on.is_on(x));
    if any {
        // δ µm on the plate is δ/f_collimator rad, f_sensor/pitch px per rad on the sensor.
        let px_per_um = facts.sensor_focal_px / (facts.collimator_focal_mm * 1e3);
        let c = &b.chromatic;
        let magnification2 = (facts.sensor_focal_mm / facts.collimator_focal_mm).powi(2);
        for &(id, lambda_nm) in &facts.pinholes {
            let mut p = PinholeError::default();
            let mut blur2 = 0.0;
            if on.is_on(Effect::Plate) {
                let g = gauss4(seed, trial, id, draws::PINHOLE);
                let pl = &b.plate;
                p.offset_px = (
                    pl.pinhole_position_um * px_per_um * g[0],
                    pl.pinhole_position_um * px_per_um * g[1],
                );
                let d = facts.pinhole_diameter_um;
                p.flux_factor = ((d + pl.pinhole_diameter_um * g[2]).max(0.0) / d).powi(2);
            }
            if on.is_on(Effect::Chromatic) && lambda_nm.is_finite() {
                let dl = lambda_nm - c.reference_nm;
                p.angular_scale = 1.0
                    + (c.collimator_lateral_ppm_per_nm + c.sensor_lateral_ppm_per_nm) * 1e-6 * dl;
                let dz = c.collimator_focal_shift_um_per_nm * dl * magnification2
                    + c.sensor_focal_shift_um_per_nm * dl;
                blur2 += defocus_sigma_px(dz).powi(2);
            }
            if on.is_on(Effect::AirPath) {
                blur2 += defocus_sigma_px(b.air_path.pressure_defocus_um).powi(2);
            }
            p.extra_sigma_px = blur2.sqrt();
            e.pinholes.insert(id, p);
        }
    }
    e
}

/// What the budget's draws need to know of `cfg`'s rig and its scene's `stars`.
pub fn rig_facts(cfg: &Config, rig: &Rig, stars: &[TruthStar]) -> RigFacts {
    RigFacts {
        collimator_focal_mm: rig.geometry.collimator.focal_length_mm,
        sensor_focal_px: rig.geometry.camera.focal_px,
        pinholes: stars
            .iter()
            .map(|s| {
                let lambda = s.sky.as_ref().map_or(f64::NAN, |k| k.rms_wavelength_nm);
                (s.id, lambda)
            })
            .collect(),
        sensor_focal_mm: cfg.sensor.focal_length_mm,
        sensor_f_number: cfg.sensor.focal_length_mm / cfg.sensor.aperture_diameter_mm,
        sensor_pitch_um: cfg.sensor.pixel_pitch_um,
        pinhole_diameter_um: cfg.rig.pinhole_diameter_um,
        t_ref_c: cfg.thermal.t_ref_c,
        measurement_matrix: cfg.thermal.measurement_matrix,
        exposure_s: cfg.detector.exposure_s,
        pwm_duty: cfg.rig.pwm_duty,
    }
}

/// The errors of one campaign's rates against their truths.
fn rate_errors(rates: &[RateRow]) -> Vec<RateError> {
    let mut out = Vec::new();
    for r in rates {
        out.push(RateError {
            range: r.range.clone(),
            axis: r.axis.into(),
            quantity: "sensor_own".into(),
            error_arcsec_per_c: r.sensor_own_arcsec_per_c - r.truth_sensor_own_arcsec_per_c,
            stderr_arcsec_per_c: r.sensor_own_stderr_arcsec_per_c,
        });
        out.push(RateError {
            range: r.range.clone(),
            axis: r.axis.into(),
            quantity: "boresight".into(),
            error_arcsec_per_c: r.boresight_arcsec_per_c - r.truth_boresight_arcsec_per_c,
            stderr_arcsec_per_c: r.boresight_stderr_arcsec_per_c,
        });
    }
    out
}

/// The budget's identity: the configuration (a plate file by its contents), the parameters
/// that shape a trial, and the build ([`crate::BUILD_ID`]: the code). Not the renderer: shards
/// on different machines merge (each trial records its adapter; a GPU's f32 frames and the
/// CPU's f64 ones differ in their last bits, so "bit for bit" holds on one backend).
pub fn budget_key(cfg: &Config, p: &BudgetParams) -> Result<String> {
    let toml = toml::to_string(cfg).map_err(|e| Error::Invalid {
        key: "budget".into(),
        message: format!("the configuration does not serialise: {e}"),
    })?;
    let mut h = Sha256::new();
    h.update(crate::BUILD_ID.as_bytes());
    h.update(toml.as_bytes());
    // A plate read from a file: its contents, not only its path.
    if let Some(path) = &cfg.plate.csv_path {
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.clone(),
            source,
        })?;
        h.update(&bytes);
    }
    h.update(format!(
        "{:?}|{}|{}",
        p.temps_c, p.sensitivity_trials, p.star_frames_per_temperature
    ));
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

fn trial_path(out: &Path, trial: u32) -> PathBuf {
    out.join("trials").join(format!("trial-{trial:06}.json"))
}

/// Reads a trial file; None if it is missing, unreadable or of another budget.
fn read_trial(path: &Path, key: &str) -> Option<TrialResult> {
    let text = std::fs::read_to_string(path).ok()?;
    let t: TrialResult = serde_json::from_str(&text).ok()?;
    (t.key == key).then_some(t)
}

/// Runs this shard's trials of the budget of `cfg` into `out/trials/` (a trial whose file
/// already holds this budget's result is kept, not rerun). `progress(done, total)` after each.
pub fn run(
    renderer: &mut Renderer,
    cfg: &Config,
    p: &BudgetParams,
    out: &Path,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<TrialResult>> {
    cfg.validate()?;
    if p.trials == 0 {
        return Err(Error::Invalid {
            key: "--trials".into(),
            message: "0: expected at least one trial".into(),
        });
    }
    if p.star_frames_per_temperature == 0 {
        return Err(Error::Invalid {
            key: "--frames-per-temp".into(),
            message: "0: expected at least one star frame a temperature".into(),
        });
    }
    let b = &cfg.budget;
    let key = budget_key(cfg, p)?;
    let temps = sweep(&p.temps_c, b);
    let rig = cfg.rig()?;
    let stars = scene::build(&rig.scene)?;
    let thermal = cfg.thermal.model();
    let facts = rig_facts(cfg, &rig, &stars);
    let enabled: Vec<Effect> = Effect::ALL.into_iter().filter(|e| e.enabled(b)).collect();
    let mine: Vec<u32> = (0..p.trials)
        .filter(|t| t % p.shard.count == p.shard.index)
        .collect();
    std::fs::create_dir_all(out.join("trials")).map_err(|source| Error::Io {
        path: out.join("trials"),
        source,
    })?;
    let mut results = Vec::new();
    for (done, &trial) in mine.iter().enumerate() {
        let path = trial_path(out, trial);
        if let Some(t) = read_trial(&path, &key) {
            results.push(t);
            progress(done + 1, mine.len());
            continue;
        }
        let t0 = Instant::now();
        let mut scenarios = vec![("all".to_string(), Scenario::of(|e| enabled.contains(&e)))];
        if trial < p.sensitivity_trials {
            scenarios.push(("none".into(), Scenario::of(|_| false)));
            for &k in &enabled {
                scenarios.push((format!("alone:{}", k.name()), Scenario::of(|e| e == k)));
                scenarios.push((
                    format!("without:{}", k.name()),
                    Scenario::of(|e| e != k && enabled.contains(&e)),
                ));
            }
        }
        let mut c = cfg.clone();
        c.render.seed = trial_noise_seed(b.seed, trial);
        // Scenarios that switch on the same effects (with one effect enabled, `alone` is
        // `all` and `without` is `none`) run once.
        let mut rows: Vec<ScenarioResult> = Vec::new();
        let mut ran: Vec<(Scenario, usize)> = Vec::new();
        for (name, on) in scenarios {
            if let Some(&(_, i)) = ran.iter().find(|(s, _)| *s == on) {
                let errors = rows[i].errors.clone();
                rows.push(ScenarioResult {
                    scenario: name,
                    errors,
                });
                continue;
            }
            ran.push((on, rows.len()));
            let params = CampaignParams {
                temps_c: temps.clone(),
                thermal,
                measurement_matrix: cfg.thermal.measurement_matrix,
                star_frames_per_temperature: p.star_frames_per_temperature,
                atlas_cache: p.atlas_cache.clone(),
                errors: draw_errors(b, &facts, &temps, p.star_frames_per_temperature, trial, on),
            };
            let rep = run_campaign(renderer, &c, &params, |_, _| {})?;
            rows.push(ScenarioResult {
                scenario: name,
                errors: rate_errors(&rep.rates),
            });
        }
        let t = TrialResult {
            key: key.clone(),
            trial,
            scenarios: rows,
            elapsed_s: t0.elapsed().as_secs_f64(),
            adapter: renderer.adapter(),
        };
        let json = serde_json::to_string_pretty(&t).map_err(|e| Error::Invalid {
            key: "budget".into(),
            message: format!("a trial does not serialise: {e}"),
        })?;
        write_bytes_atomic(&path, json.as_bytes())?;
        results.push(t);
        progress(done + 1, mine.len());
    }
    Ok(results)
}

/// Reads every trial file under `dirs`' `trials/` folders (the shards' output folders, or
/// one folder they share): one budget's, each trial once. `expected`: the trial count the
/// run was asked for (trials 0…N−1 must all be there; files of higher trials, left by a
/// larger run, are left out); without it, the trials present must be 0…K−1 with no gap. The
/// same trial in two folders must hold the same result.
pub fn read_trials(dirs: &[PathBuf], expected: Option<u32>) -> Result<Vec<TrialResult>> {
    let mut all: std::collections::BTreeMap<u32, (TrialResult, PathBuf)> = Default::default();
    let mut key: Option<String> = None;
    for d in dirs {
        let folder = d.join("trials");
        let entries = std::fs::read_dir(&folder).map_err(|source| Error::Io {
            path: folder.clone(),
            source,
        })?;
        let mut paths: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        paths.sort();
        for path in paths {
            let text = std::fs::read_to_string(&path).map_err(|source| Error::Io {
                path: path.clone(),
                source,
            })?;
            let t: TrialResult = serde_json::from_str(&text).map_err(|e| Error::Invalid {
                key: path.display().to_string(),
                message: format!("not a budget trial: {e}"),
            })?;
            match &key {
                Some(k) if *k != t.key => {
                    return Err(Error::Invalid {
                        key: path.display().to_string(),
                        message: "a trial of another budget (configuration, parameters or \
                                  code differ)"
                            .into(),
                    })
                }
                None => key = Some(t.key.clone()),
                _ => {}
            }
            if expected.is_some_and(|n| t.trial >= n) {
                continue;
            }
            if let Some((other, at)) = all.get(&t.trial) {
                let same = other.scenarios == t.scenarios;
                if !same {
                    return Err(Error::Invalid {
                        key: path.display().to_string(),
                        message: format!(
                            "trial {} differs from the same trial in {} (another renderer?)",
                            t.trial,
                            at.display()
                        ),
                    });
                }
                continue;
            }
            all.insert(t.trial, (t, path));
        }
    }
    if all.is_empty() {
        return Err(Error::Invalid {
            key: "budget merge".into(),
            message: "no trial files found".into(),
        });
    }
    let want = expected.unwrap_or_else(|| all.keys().next_back().map_or(0, |k| k + 1));
    if let Some(missing) = (0..want).find(|k| !all.contains_key(k)) {
        return Err(Error::Invalid {
            key: "budget merge".into(),
            message: format!(
                "trial {missing} of 0…{} is missing (a shard not run, or not finished?)",
                want - 1
            ),
        });
    }
    Ok(all.into_values().map(|(t, _)| t).collect())
}

/// The `q`-quantile (linear between order statistics) of `v`.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.iter().any(|x| x.is_nan()) {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        return f64::NAN;
    }
    let h = q * (s.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    s[lo] + (h - lo as f64) * (s[hi] - s[lo])
}

fn mean_sigma(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, f64::NAN);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// One scenario's errors over the trials that ran it: per (range, axis, quantity), the list.
fn errors_of(trials: &[TrialResult], scenario: &str) -> Vec<((String, String, String), Vec<f64>)> {
    let mut out: Vec<((String, String, String), Vec<f64>)> = Vec::new();
    for t in trials {
        let Some(s) = t.scenarios.iter().find(|s| s.scenario == scenario) else {
            continue;
        };
        for e in &s.errors {
            let k = (e.range.clone(), e.axis.clone(), e.quantity.clone());
            match out.iter_mut().find(|(key, _)| *key == k) {
                Some((_, v)) => v.push(e.error_arcsec_per_c),
                None => out.push((k, vec![e.error_arcsec_per_c])),
            }
        }
    }
    out
}

/// The largest RMS over keys of `scenario`'s errors (minus `minus`'s, trial by trial).
fn worst_rms(trials: &[TrialResult], scenario: &str, minus: Option<&str>) -> Option<f64> {
    let a = errors_of(trials, scenario);
    if a.is_empty() {
        return None;
    }
    let b = minus.map(|m| errors_of(trials, m));
    let mut worst = 0.0f64;
    for (k, v) in &a {
        let d: Vec<f64> = match &b {
            Some(b) => {
                let w = &b.iter().find(|(kb, _)| kb == k)?.1;
                v.iter().zip(w).map(|(x, y)| x - y).collect()
            }
            None => v.clone(),
        };
        let r = rms(&d);
        // A NaN (a rate that could not be fitted) poisons the figure instead of vanishing.
        worst = if r.is_nan() || worst.is_nan() {
            f64::NAN
        } else {
            worst.max(r)
        };
    }
    Some(worst)
}

/// The report of `trials` (every trial's `all`; the sensitivity from those that ran it).
pub fn summarise(trials: &[TrialResult]) -> BudgetReport {
    let rates: Vec<BudgetRate> = errors_of(trials, "all")
        .into_iter()
        .map(|((range, axis, quantity), v)| {
            let (m, s) = mean_sigma(&v);
            let abs: Vec<f64> = v.iter().map(|x| x.abs()).collect();
            BudgetRate {
                range,
                axis,
                quantity,
                mean_error_arcsec_per_c: m,
                sigma_arcsec_per_c: s,
                p95_abs_arcsec_per_c: quantile(&abs, 0.95),
            }
        })
        .collect();
    let mut sensitivity = Vec::new();
    for e in Effect::ALL {
        let alone = format!("alone:{}", e.name());
        let without = format!("without:{}", e.name());
        let (Some(a), Some(w), Some(c)) = (
            worst_rms(trials, &alone, None),
            worst_rms(trials, &without, None),
            worst_rms(trials, &alone, Some("none")),
        ) else {
            continue;
        };
        sensitivity.push(Sensitivity {
            effect: e.name().into(),
            sigma_alone_arcsec_per_c: a,
            sigma_without_arcsec_per_c: w,
            contribution_arcsec_per_c: c,
        });
    }
    // Largest first; a NaN contribution last (it names no dominant effect).
    let rank = |s: &Sensitivity| {
        let c = s.contribution_arcsec_per_c;
        if c.is_nan() {
            f64::NEG_INFINITY
        } else {
            c
        }
    };
    sensitivity.sort_by(|a, b| rank(b).total_cmp(&rank(a)));
    BudgetReport {
        trials: trials.len(),
        meets_0_02: !rates.is_empty()
            && rates
                .iter()
                .all(|r| r.p95_abs_arcsec_per_c <= CLAIM_ARCSEC_PER_C),
        rates,
        dominant_effect: sensitivity
            .first()
            .filter(|s| s.contribution_arcsec_per_c.is_finite())
            .map(|s| s.effect.clone()),
        sensitivity,
        noise_only_sigma_arcsec_per_c: worst_rms(trials, "none", None),
        elapsed_s: trials.iter().map(|t| t.elapsed_s).sum(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decouple::angles;

    fn facts() -> RigFacts {
        RigFacts {
            collimator_focal_mm: 1122.5,
            sensor_focal_px: 50_000.0 / 5.5,
            pinholes: vec![(1, 550.0), (2, 700.0), (3, f64::NAN)],
            sensor_focal_mm: 50.0,
            sensor_f_number: 50.0 / 30.0,
            sensor_pitch_um: 5.5,
            pinhole_diameter_um: 25.0,
            t_ref_c: 20.0,
            measurement_matrix: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            exposure_s: 0.1005,
            pwm_duty: 0.5,
        }
    }

    #[test]
    fn pwm_on_time_counts_the_cycles_an_exposure_spans() {
        // 1 ms period, half on: 100.5 cycles hold 50.25 ms on if they start at an edge,
        // 50.0 or 50.5 ms depending on where the half cycle falls.
        let p = 1e-3;
        assert!((pwm_on_time(0.0, 0.1005, p, 0.5) - 0.0505).abs() < 1e-12);
        assert!((pwm_on_time(0.5e-3, 0.1005, p, 0.5) - 0.0500).abs() < 1e-12);
        assert!((pwm_on_time(0.25e-3, 0.1, p, 0.5) - 0.05).abs() < 1e-12);
        let e = draw_errors(
            &BudgetConfig::default(),
            &facts(),
            &[0.0, 20.0, 40.0],
            4,
            0,
            Scenario::of(|e| e == Effect::Source),
        );
        // Flicker within ±0.5 % (half a period of 100.5), the drift ±1 % at the ends.
        for (i, row) in e.star_flux_scale.iter().enumerate() {
            for f in row {
                let drift = [0.01, 0.0, 0.01][i];
                assert!((f - 1.0).abs() <= drift + 0.0050001, "{i}: {f}");
            }
        }
        assert!(e.star_flux_scale[0] != e.star_flux_scale[1]);
    }

    #[test]
    fn lag_follows_its_first_order_formula() {
        let mut b = BudgetConfig::default();
        b.process.dwell_min = 60.0;
        b.process.fixture_tau_min = [60.0, 60.0, 120.0];
        b.process.sensor_tau_min = [30.0; 3];
        let l = lagged_temperatures(&[30.0, 40.0], 20.0, &b);
        let e1 = (-1.0f64).exp();
        let f1 = 30.0 - 10.0 * e1;
        assert!((l[0].0[0] - f1).abs() < 1e-12);
        assert!((l[1].0[1] - (40.0 + (f1 - 40.0) * e1)).abs() < 1e-12);
        assert!((l[0].1[2] - (30.0 - 10.0 * e1 * e1)).abs() < 1e-12);
        // Per axis: τ = 120 min lags further.
        assert!((l[0].0[2] - (30.0 - 10.0 * (-0.5f64).exp())).abs() < 1e-12);
    }

    #[test]
    fn a_switched_off_effect_changes_no_other_draw() {
        let b = BudgetConfig::default();
        let temps = [-5.0, 20.0, 45.0];
        let all = draw_errors(&b, &facts(), &temps, 2, 3, Scenario::of(|_| true));
        let no_air = draw_errors(
            &b,
            &facts(),
            &temps,
            2,
            3,
            Scenario::of(|e| e != Effect::AirPath),
        );
        let air_only = draw_errors(
            &b,
            &facts(),
            &temps,
            2,
            3,
            Scenario::of(|e| e == Effect::AirPath),
        );
        // Paths add: all = (all but air) + (air alone).
        for i in 0..3 {
            for j in 0..2 {
                for k in 0..3 {
                    let sum = no_air.star_path_rad[i][j][k] + air_only.star_path_rad[i][j][k];
                    assert!((all.star_path_rad[i][j][k] - sum).abs() < 1e-18);
                }
            }
        }
        for (id, p) in &all.pinholes {
            let (q, a) = (no_air.pinholes[id], air_only.pinholes[id]);
            assert_eq!((p.offset_px, p.flux_factor), (q.offset_px, q.flux_factor));
            assert_eq!(a.offset_px, (0.0, 0.0));
            let blur2 = q.extra_sigma_px.powi(2) + a.extra_sigma_px.powi(2);
            assert!((p.extra_sigma_px.powi(2) - blur2).abs() < 1e-15);
        }
        // Another trial draws other errors.
        let other = draw_errors(&b, &facts(), &temps, 2, 4, Scenario::of(|_| true));
        assert_ne!(other.pinholes[&1].offset_px, all.pinholes[&1].offset_px);
    }

    #[test]
    fn plate_drift_turns_the_beam_by_shift_over_focal_length() {
        let mut b = BudgetConfig::default();
        b.rig_thermal.coupling = 1.0;
        b.rig_thermal.wander_c = 0.0;
        let only = Scenario::of(|e| e == Effect::RigThermal);
        let e = draw_errors(&b, &facts(), &[30.0], 1, 0, only);
        let c0 = gauss4(b.seed, 0, 0, draws::RIG_COEFFICIENTS);
        // 10 °C of rig: δ = c·σ·10 µm, over 1122.5 mm.
        let du = c0[0] * b.rig_thermal.plate_lateral_um_per_c * 10.0;
        let dv = c0[1] * b.rig_thermal.plate_lateral_um_per_c * 10.0;
        let rot = c0[2] * b.rig_thermal.plate_rotation_arcsec_per_c * 10.0 / ARCSEC_PER_RAD;
        assert!((e.star_path_rad[0][0][1] - dv / 1_122_500.0).abs() < 1e-15);
        assert!((e.star_path_rad[0][0][0] - rot).abs() < 1e-15);
        // The autocollimator's and the X-CCD's turn on the return path only.
        let c1 = gauss4(b.seed, 0, 1, draws::RIG_COEFFICIENTS);
        let ac = [c1[1] * 0.05, c0[3] * 0.05, c1[0] * 0.05].map(|a| a * 10.0 / ARCSEC_PER_RAD);
        for (got, want) in e.return_path_rad[0].iter().zip(ac) {
            assert!((got - want).abs() < 1e-15);
        }
        let expect = -du / 1_122_500.0;
        assert!(
            (e.star_path_rad[0][0][2] - expect).abs() < 1e-15,
            "{:?}",
            e.star_path_rad
        );
        // Twice the coefficient's σ, twice the turn.
        b.rig_thermal.plate_lateral_um_per_c *= 2.0;
        let e2 = draw_errors(&b, &facts(), &[30.0], 1, 0, only);
        assert!((e2.star_path_rad[0][0][2] - 2.0 * expect).abs() < 1e-15);
    }

    /// Each remaining effect's formula, on its own draws: the collimator's scale
    /// 1/(1 + c·ΔT), the reading's tolerances, the wedge's constant turn and turbulence
    /// vanishing where the chamber is at the laboratory's temperature, and the pinholes'
    /// scatter in px = σ_µm · f_sensor_px / f_collimator_µm.
    #[test]
    fn each_effect_does_what_its_formula_says() {
        let mut b = BudgetConfig::default();
        b.rig_thermal.coupling = 1.0;
        b.rig_thermal.wander_c = 0.0;
        let only = |x: Effect| Scenario::of(move |e| e == x);
        let e = draw_errors(&b, &facts(), &[30.0], 1, 0, only(Effect::RigThermal));
        let c1 = gauss4(b.seed, 0, 1, draws::RIG_COEFFICIENTS);
        let want = 1.0 / (1.0 + c1[2] * 10.0 * 1e-6 * 10.0);
        assert!((e.plate_scale[0] - want).abs() < 1e-15 && want != 1.0);
        // The reading: k errors and f at their σ, M' a rotation of M by ~30″.
        let e = draw_errors(&b, &facts(), &[30.0], 1, 0, only(Effect::Instrument));
        let g0 = gauss4(b.seed, 0, 0, draws::INSTRUMENT);
        assert_eq!(e.reader_k_error, (0.002 * g0[0], 0.002 * g0[1]));
        assert_eq!(e.reader_focal_error, 0.001 * g0[2]);
        let g1 = gauss4(b.seed, 0, 1, draws::INSTRUMENT);
        assert_eq!(e.reader_x_ccd_rotation_rad, 60.0 * g1[2] / ARCSEC_PER_RAD);
        let m = e.reader_measurement_matrix.unwrap();
        let mq = glam::DMat3::from_cols_array_2d(&m).transpose();
        assert!((mq * mq.transpose() - glam::DMat3::IDENTITY).abs_diff_eq(glam::DMat3::ZERO, 1e-12));
        let turn = angles(glam::DQuat::from_mat3(&mq));
        let turn_arcsec = glam::DVec3::from_array(turn).length() * ARCSEC_PER_RAD;
        assert!(turn_arcsec > 1.0 && turn_arcsec < 200.0, "{turn_arcsec}");
        // The wedge alone where the chamber is at the lab's 20 °C: no turbulence.
        b.rig_thermal.coupling = 0.0;
        let e = draw_errors(&b, &facts(), &[20.0, 45.0], 3, 0, only(Effect::AirPath));
        let wedge = 4.5 / ARCSEC_PER_RAD;
        for v in &e.star_path_rad[0] {
            assert!((v[1] - wedge).abs() < 1e-15 && v[2] == 0.0);
        }
        // The window's pressure defocus blurs every pinhole by 5 µm/(4N)/pitch.
        let want = 5.0 / (4.0 * 50.0 / 30.0) / 5.5;
        assert!(e
            .pinholes
            .values()
            .all(|p| (p.extra_sigma_px - want).abs() < 1e-12));
        // At 45 °C: σ = 0.002 × 25 = 0.05″ per axis.
        let spread: Vec<f64> = e.star_path_rad[1].iter().map(|v| v[2]).collect();
        assert!(spread.iter().all(|z| z.abs() < 6.0 * 0.05 / ARCSEC_PER_RAD));
        assert!(spread.iter().any(|z| *z != 0.0));
        // The pinholes' scatter over 4,000 of them.
        let mut f = facts();
        f.pinholes = (0..4000).map(|i| (i, 632.8)).collect();
        let e = draw_errors(&b, &f, &[20.0], 1, 0, only(Effect::Plate));
        let want = 1.0 * f.sensor_focal_px / 1_122_500.0;
        let sd = |g: &dyn Fn(&PinholeError) -> f64| {
            (e.pinholes.values().map(|p| g(p).powi(2)).sum::<f64>() / 4000.0).sqrt()
        };
        let s = sd(&|p| p.offset_px.0);
        assert!((s / want - 1.0).abs() < 0.05, "{s} px against {want}");
        // Diameter 25 ± 0.5 µm: flux (d/d₀)², σ ≈ 2 × 0.5/25 = 4 %.
        let s = sd(&|p| p.flux_factor - 1.0);
        assert!((s / 0.04 - 1.0).abs() < 0.05, "flux σ {s}");
        // Colour: a 700 nm pinhole's angle scaled by 1 + 0.45e-6 × 67.2, its blur from the
        // collimator's 0.8 µm/nm × (50/1122.5)² and the lens's 0.015 µm/nm over f/1.67.
        let e = draw_errors(&b, &facts(), &[20.0], 1, 0, only(Effect::Chromatic));
        let p = e.pinholes[&2];
        assert!((p.angular_scale - (1.0 + 0.45e-6 * 67.2)).abs() < 1e-12);
        let dz = 67.2 * (0.8 * (50.0f64 / 1122.5).powi(2) + 0.015);
        let want = dz / (4.0 * 50.0 / 30.0) / 5.5;
        assert!(
            (p.extra_sigma_px - want).abs() < 1e-12,
            "{} against {want}",
            p.extra_sigma_px
        );
        assert_eq!(
            e.pinholes[&3],
            PinholeError::default(),
            "no colour, no chromatic error"
        );
        // The reading's prism coupling: pyramidal into the roll row, orthogonality across.
        let e = draw_errors(&b, &facts(), &[20.0], 1, 0, only(Effect::Instrument));
        for c in e.prism_coupling {
            assert!(c[0][1] != 0.0 && c[1][2] != 0.0 && c[0][0] == 0.0 && c[1][0] == 0.0);
            assert!(c[0][1].abs() < 6.0 * 10.0 / ARCSEC_PER_RAD);
        }
    }

    #[test]
    fn quantile_interpolates_and_cycles_run_up_and_down() {
        let v = [3.0, 1.0, 2.0, 4.0, 5.0];
        assert_eq!(quantile(&v, 0.5), 3.0);
        assert!((quantile(&v, 0.95) - 4.8).abs() < 1e-12);
        let mut b = BudgetConfig::default();
        b.process.cycles = 2;
        assert_eq!(
            sweep(&[0.0, 10.0], &b),
            vec![0.0, 10.0, 10.0, 0.0, 0.0, 10.0, 10.0, 0.0]
        );
        b.process.enabled = false;
        assert_eq!(sweep(&[0.0, 10.0], &b), vec![0.0, 10.0]);
    }
}
