//! The run configuration: serde data with defaults, parsed from TOML with errors that name the
//! file, line, column and key, and [`Config::validate`], the one place ranges are checked.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{check_range, Error, Range, Result};
use crate::text::edit_distance;

pub mod batch_plan;
pub mod budget;
pub mod build;
pub mod check;
pub mod optics;
pub mod reference;
pub mod sky;
pub use crate::io::fits::FitsCompression;
pub use crate::io::Format;
pub use crate::model::defects::Defects;
pub use crate::optics::autocollimator::{AutocollimatorConfig, Reticle};
pub use crate::optics::collimator::CollimatorOptics;
pub use optics::{
    AtlasConfig, BandsConfig, CollimatorOpticsConfig, FieldWavefrontConfig, PsfGridConfig, PsfModel,
};
pub use sky::{
    PlateConfig, PlateKind, PointingConfig, ReferencePlane, RigConfig, SensorConfig, SkySource,
    ThermalConfig,
};

/// The embedded default scene (`assets/default_scene.toml`).
pub const DEFAULT_SCENE_TOML: &str = include_str!("../../assets/default_scene.toml");

/// Largest frame side accepted, px.
pub const MAX_SIDE_PX: u32 = 16384;
/// Most stars in one scene.
pub const MAX_STARS: usize = 200_000;
/// Largest PSF σ, px (bounds a star's footprint to 6σ = 384 px).
pub const MAX_SIGMA_PX: f64 = 64.0;
/// Most frames of one batch job (its plan validates each frame's configuration up front).
pub const MAX_BATCH_FRAMES: u32 = 10_000_000;

/// A whole run.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// A sensor preset (`assets/presets/NAME.toml`) whose values stand in for every key this
    /// file leaves out: [`PRESETS`].
    pub preset: Option<String>,
    /// Frame geometry.
    pub frame: FrameConfig,
    /// Detector.
    pub detector: DetectorConfig,
    /// The sensor's defects and response (all off by default).
    pub defects: Defects,
    /// The sensor's motion during the exposure.
    pub motion: MotionConfig,
    /// The error-measurement path: the autocollimator and X-CCD views, and the prism tilts.
    pub autocollimator: AutocollimatorConfig,
    /// A batch job (`starplate batch`): how many frames and what varies between them.
    pub batch: BatchConfig,
    /// PSF.
    pub optics: OpticsConfig,
    /// Magnitude → electrons.
    pub photometry: PhotometryConfig,
    /// Which stars.
    pub scene: SceneConfig,
    /// Pointing of a `sky` scene.
    pub pointing: PointingConfig,
    /// The plate of a `sky` scene (the Hipparcos field, or synthetic).
    pub plate: PlateConfig,
    /// The star sensor's optics (a `sky` scene).
    pub sensor: SensorConfig,
    /// The rig's source chain and collimator (a `sky` scene).
    pub rig: RigConfig,
    /// The campaign's thermal model.
    pub thermal: ThermalConfig,
    /// Seeds and frame count.
    pub render: RenderConfig,
    /// Errors drawn into the star sensor's frames for algorithm tests (`crate::inject`).
    pub inject: crate::inject::InjectConfig,
    /// The error budget's effects (`starplate budget`).
    pub budget: budget::BudgetConfig,
}

/// Frame geometry.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FrameConfig {
    /// Columns, px.
    pub width_px: u32,
    /// Rows, px.
    pub height_px: u32,
}

impl Default for FrameConfig {
    fn default() -> Self {
        Self {
            width_px: 2048,
            height_px: 2048,
        }
    }
}

/// The detector: exposure, gain, noise, bias, ADC, full well, background and dark current.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorConfig {
    /// Exposure time, s.
    pub exposure_s: f64,
    /// Conversion gain, e⁻/ADU.
    pub gain_e_per_adu: f64,
    /// Read noise σ, e⁻.
    pub read_noise_e: f64,
    /// Bias, ADU.
    pub bias_adu: f64,
    /// ADC bits.
    pub bit_depth: u32,
    /// Full-well capacity, e⁻.
    pub full_well_e: f64,
    /// Uniform background, e⁻ per pixel per second.
    pub background_e_per_s: f64,
    /// Dark current at `dark_reference_c`, e⁻ per pixel per second.
    pub dark_current_e_per_s: f64,
    /// Temperature of `dark_current_e_per_s`, °C.
    pub dark_reference_c: f64,
    /// The dark current doubles every this many °C.
    pub dark_doubling_c: f64,
    /// The detector's temperature, °C (the campaign sets it per step).
    pub temperature_c: f64,
    /// Poisson shot noise on.
    pub shot_noise: bool,
    /// Gaussian read noise on.
    pub read_noise: bool,
}

impl DetectorConfig {
    /// Dark current at `temperature_c`: I₀·2^((T − T₀)/ΔT), e⁻ per pixel per second.
    pub fn dark_current_at_temperature_e_per_s(&self) -> f64 {
        self.dark_current_e_per_s
            * 2f64.powf((self.temperature_c - self.dark_reference_c) / self.dark_doubling_c)
    }
}

impl Default for DetectorConfig {
    fn default() -> Self {
        // A 14-bit CCD whose ADC saturates near full well: 16383 ADU × 6 e⁻/ADU ≈ 98 ke⁻.
        Self {
            exposure_s: 0.1,
            gain_e_per_adu: 6.0,
            read_noise_e: 8.0,
            bias_adu: 200.0,
            bit_depth: 14,
            full_well_e: 1.0e5,
            background_e_per_s: 100.0,
            // A CMOS star tracker's ~10 e⁻/s at 20 °C, doubling every 6 °C (typical of
            // silicon sensors; our assumption until the detector presets land).
            dark_current_e_per_s: 10.0,
            dark_reference_c: 20.0,
            dark_doubling_c: 6.0,
            temperature_c: 20.0,
            shot_noise: true,
            read_noise: true,
        }
    }
}

/// serde's "unknown field `x`, expected one of `a`, `b`" with the nearest expected name (by edit
/// distance, if within a third of its length) suggested.
fn did_you_mean(message: &str) -> String {
    let Some(rest) = message.strip_prefix("unknown field `") else {
        return message.to_owned();
    };
    let Some((unknown, expected)) = rest.split_once('`') else {
        return message.to_owned();
    };
    let best = expected
        .split('`')
        .skip(1)
        .step_by(2)
        .map(|c| (edit_distance(unknown, c), c))
        .min();
    match best {
        Some((d, c)) if d <= (c.len() / 3).max(1) => format!("{message} (did you mean `{c}`?)"),
        _ => message.to_owned(),
    }
}

/// How a batch points the star sensor from frame to frame.
#[derive(
    Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum AttitudeMode {
    /// The configured pointing in every frame.
    #[default]
    Fixed,
    /// Uniform over the sphere, roll uniform (a `sky` scene seen directly).
    Random,
}

/// One frame's explicit values in a batch (they replace the drawn ones).
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FrameOverride {
    /// The frame index.
    pub frame: u32,
    /// Exposure, s.
    pub exposure_s: Option<f64>,
    /// Detector temperature, °C.
    pub temperature_c: Option<f64>,
    /// Boresight right ascension, deg.
    pub ra_deg: Option<f64>,
    /// Boresight declination, deg.
    pub dec_deg: Option<f64>,
    /// Roll, deg.
    pub roll_deg: Option<f64>,
}

/// `[batch]`: N frames whose parameters derive only from (seed, frame index).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BatchConfig {
    /// Frames in the job.
    pub frames: u32,
    /// The job's seed (parameters and noise).
    pub seed: u64,
    /// Views rendered per frame: star-sensor, autocollimator, x-ccd.
    pub views: Vec<crate::views::View>,
    /// Files per frame and view, beside the truth.
    pub formats: Vec<Format>,
    /// Tile compression of the FITS files (`render` uses it too).
    pub fits_compression: FitsCompression,
    /// Exposure drawn uniformly from [lo, hi] per frame, s (absent: the detector's).
    pub exposure_s: Option<[f64; 2]>,
    /// Detector temperature drawn uniformly from [lo, hi] per frame, °C.
    pub temperature_c: Option<[f64; 2]>,
    /// Faintest magnitude of a `random` scene drawn from [lo, hi] per frame.
    pub mag_max: Option<[f64; 2]>,
    /// The pointing from frame to frame.
    pub attitude: AttitudeMode,
    /// Explicit values for listed frames.
    pub overrides: Vec<FrameOverride>,
}

impl Default for BatchConfig {
    fn default() -> Self {
        Self {
            frames: 10,
            seed: 1,
            views: vec![crate::views::View::StarSensor],
            formats: vec![Format::Fits],
            fits_compression: FitsCompression::None,
            exposure_s: None,
            temperature_c: None,
            mag_max: None,
            attitude: AttitudeMode::Fixed,
            overrides: Vec::new(),
        }
    }
}

/// The sensor's motion during an exposure.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MotionConfig {
    /// Attitude rate about the sensor's X (boresight), Y, Z axes, rad/s.
    pub attitude_rate_rad_per_s: [f64; 3],
    /// Rolling shutter: the delay between the exposures of consecutive rows, s (0: global).
    pub row_time_s: f64,
}

/// The PSF the star pass draws (a circular Gaussian), and the collimator's optical model
/// (`optics report`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct OpticsConfig {
    /// Gaussian σ of every star without its own, px.
    pub psf_sigma_px: f64,
    /// The collimator's pupil, wavefront and distortion.
    pub collimator: CollimatorOpticsConfig,
    /// Spectral bands of a polychromatic PSF.
    pub bands: BandsConfig,
    /// The PSF grid.
    pub psf: PsfGridConfig,
    /// `gaussian` (each star's σ) or `atlas` (the diffraction PSF of `[optics.atlas]`).
    pub psf_model: PsfModel,
    /// The PSF atlas.
    pub atlas: AtlasConfig,
}

impl Default for OpticsConfig {
    fn default() -> Self {
        Self {
            psf_sigma_px: 1.0,
            collimator: CollimatorOpticsConfig::default(),
            bands: BandsConfig::default(),
            psf: PsfGridConfig::default(),
            psf_model: PsfModel::default(),
            atlas: AtlasConfig::default(),
        }
    }
}

/// The reference spectrum's photon spectrum (unit scale: only its shape is used): a black body
/// of B−V = `sky::photometry::REFERENCE_B_V`.
pub fn reference_spectrum() -> impl Fn(f64) -> f64 {
    black_body(crate::sky::photometry::teff_from_bv(
        crate::sky::photometry::REFERENCE_B_V,
    ))
}

/// A black body's photon spectrum of temperature `teff_k` (unit scale).
pub fn black_body(teff_k: f64) -> impl Fn(f64) -> f64 {
    move |l| crate::sky::photometry::planck_photons_per_nm(l, teff_k)
}

impl Config {
    /// The sensor's quantum efficiency as a function of λ, nm.
    pub fn sensor_qe_fn(&self) -> impl Fn(f64) -> f64 {
        let qe = self.sensor.qe();
        move |l| crate::sky::photometry::interp(&qe, l)
    }

    /// The collimator's optics (checked).
    pub fn collimator_optics(&self) -> Result<CollimatorOptics> {
        let mut c = optics::collimator_optics(
            &self.optics.collimator,
            &self.optics.bands,
            &self.optics.psf,
            self.rig.collimator_focal_length_mm,
            self.rig.collimator_field_deg,
        )?;
        // Without configured weights, the bands are weighted by the electrons of the reference
        // spectrum (a black body of B−V 0.65) through the sensor's QE: the report's "poly".
        if self.optics.bands.weights.is_empty() {
            let b = &self.optics.bands;
            let w = crate::sky::photometry::band_weights(
                reference_spectrum(),
                self.sensor_qe_fn(),
                b.min_nm,
                b.max_nm,
                b.count,
            );
            for (band, w) in c.bands.iter_mut().zip(w) {
                band.weight = w;
            }
        }
        // The sensor's Nyquist, 1/(2p) on its focal plane, is ν_s·f_s rad⁻¹, ν_s·f_s/f_c on
        // the plate.
        let s = &self.sensor;
        c.sensor_nyquist_lp_per_mm_at_plate = 1.0 / (2.0 * s.pixel_pitch_um * 1e-3)
            * s.focal_length_mm
            / self.rig.collimator_focal_length_mm;
        Ok(c)
    }
}

/// Photometry of `random` and `list` stars: electrons = zero point × 10^(−0.4·mag) × exposure.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PhotometryConfig {
    /// Electrons per second collected from a magnitude-0 star. Absent (the default): derived
    /// from the star sensor (`[sensor]`: its pupil, lens transmission and QE) for the reference
    /// spectrum, a V = 0 black body of B−V = 0.65 (a solar-type star;
    /// `sky::photometry::zero_point_e_per_s`), so that a list or random star of V = m gives
    /// the electrons of a `sky`-source star of that spectrum and V. (It was a fixed 1.2e8 e⁻/s,
    /// which assumed a 100 mm pupil: 11.5× the default 30 mm sensor's.)
    pub zero_point_e_per_s: Option<f64>,
}

/// How the scene's stars are made.
#[derive(
    Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    /// Uniform positions, magnitudes from a power law.
    Random,
    /// The `[[scene.stars]]` list.
    List,
    /// A real sky field from the Hipparcos catalogue through the rig (`[pointing]`,
    /// `[sensor]`, `[rig]`): the default, as `assets/default_scene.toml` says.
    #[default]
    Sky,
}

impl SceneKind {
    /// The name the configuration gives it: `random`, `list` or `sky`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Random => "random",
            Self::List => "list",
            Self::Sky => "sky",
        }
    }
}

/// The scene.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// `random`, `list` or `sky`.
    pub kind: SceneKind,
    /// Seed of the random scene (independent of the noise seed).
    pub seed: u64,
    /// Stars of a random scene.
    pub star_count: usize,
    /// Brightest magnitude of a random scene.
    pub mag_min: f64,
    /// Faintest magnitude of a random scene.
    pub mag_max: f64,
    /// d log10 N / d mag of a random scene (≈ 0.5 for field stars at V 4–9, e.g. Allen's
    /// Astrophysical Quantities, star counts table).
    pub log_count_slope_per_mag: f64,
    /// Stars of a `list` scene.
    pub stars: Vec<StarEntry>,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            kind: SceneKind::Sky,
            seed: 1,
            star_count: 300,
            mag_min: 2.0,
            mag_max: 8.5,
            log_count_slope_per_mag: 0.5,
            stars: Vec::new(),
        }
    }
}

/// One star of a `list` scene: position and either a magnitude or electrons.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StarEntry {
    /// Column, px (0-based, DESIGN.md §4).
    pub x_px: f64,
    /// Row, px.
    pub y_px: f64,
    /// Magnitude (through `photometry.zero_point_e_per_s`).
    pub mag: Option<f64>,
    /// Expected electrons, instead of a magnitude.
    pub electrons_e: Option<f64>,
    /// Own PSF σ, px (default `optics.psf_sigma_px`).
    pub sigma_px: Option<f64>,
}

/// Seeds and frame count.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RenderConfig {
    /// Noise seed.
    pub seed: u64,
    /// Frames to render (frame i uses counter word i: frames are independent).
    pub frames: u32,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            seed: 42,
            frames: 1,
        }
    }
}

/// The sensor presets: name and TOML. The figures are our assumptions, stated in each file.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "ccd-13um",
        include_str!("../../assets/presets/ccd-13um.toml"),
    ),
    (
        "cmos-5.5um",
        include_str!("../../assets/presets/cmos-5.5um.toml"),
    ),
];

/// Merges `top` into `base`, table by table; `top`'s values win.
fn merge(base: &mut toml::Table, top: toml::Table) {
    for (k, v) in top {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => merge(b, t),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// 1-based line and column of byte `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before
        .rfind('\n')
        .map_or(before.len(), |i| before.len() - i - 1)
        + 1;
    (line, column)
}

impl Config {
    /// Parses TOML `text` (from `path`, for messages) and validates it. Every key is
    /// optional; an error names the file, line, column and key.
    ///
    /// ```
    /// use starplate::config::Config;
    /// use std::path::Path;
    ///
    /// let cfg = Config::from_toml("[detector]\nexposure_s = 0.2\n", Path::new("a.toml"))?;
    /// assert_eq!(cfg.detector.exposure_s, 0.2);
    /// let e = Config::from_toml("[detector]\nexposure = 0.2\n", Path::new("b.toml"));
    /// let message = e.unwrap_err().to_string();
    /// assert!(message.starts_with("b.toml:2:1") && message.contains("did you mean `exposure_s`?"));
    /// # Ok::<(), starplate::error::Error>(())
    /// ```
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let cfg = Self::parse_with_preset(text, path)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parses TOML `text` and merges its preset under it, without validating.
    fn parse_with_preset(text: &str, path: &Path) -> Result<Self> {
        let cfg = Self::parse_toml(text, path)?;
        let Some(name) = cfg.preset.clone() else {
            return Ok(cfg);
        };
        let preset = PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| Error::Invalid {
                key: "preset".into(),
                message: format!(
                    "unknown preset `{name}` (presets: {})",
                    PRESETS.iter().map(|p| p.0).collect::<Vec<_>>().join(", ")
                ),
            })?;
        // The preset's tables under this file's: every key given here wins.
        let invalid = |e: String| Error::Invalid {
            key: "preset".into(),
            message: format!("preset `{name}`: {e}"),
        };
        let mut merged: toml::Table =
            toml::from_str(preset.1).map_err(|e| invalid(e.to_string()))?;
        let mine: toml::Table = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        merge(&mut merged, mine);
        let text = toml::to_string(&merged).map_err(|e| invalid(e.to_string()))?;
        Self::parse_toml(&text, path)
    }

    fn parse_toml(text: &str, path: &Path) -> Result<Self> {
        let de = toml::Deserializer::new(text);
        let cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            let inner = e.into_inner();
            let (line, column) = inner.span().map_or((1, 1), |s| line_column(text, s.start));
            Error::Config {
                path: path.to_owned(),
                line,
                column,
                key: (key != "." && !key.is_empty()).then_some(key),
                message: did_you_mean(inner.message()),
            }
        })?;
        Ok(cfg)
    }

    /// Reads and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// The embedded default scene.
    pub fn default_scene() -> Self {
        Self::from_toml(DEFAULT_SCENE_TOML, Path::new("assets/default_scene.toml"))
            .expect("the embedded default scene is valid (tested)")
    }

    /// The full default configuration as TOML: the commented default scene
    /// (`assets/default_scene.toml`), then every table it leaves out, at its defaults.
    pub fn default_toml() -> String {
        let written: toml::Table =
            toml::from_str(DEFAULT_SCENE_TOML).expect("the embedded default scene parses");
        let all: toml::Table = toml::Table::try_from(Self::default_scene())
            .expect("a configuration serialises as a TOML table");
        let mut rest = toml::Table::new();
        for (k, v) in all {
            if !written.contains_key(&k) && v.as_table().is_none_or(|t| !t.is_empty()) {
                rest.insert(k, v);
            }
        }
        let rest = toml::to_string(&rest).expect("a TOML table serialises");
        format!(
            "{DEFAULT_SCENE_TOML}\n# Every other table, at its defaults (see README and the source\n\
             # docs of src/config for units and meanings).\n\n{rest}"
        )
    }

    /// What a valid configuration may still get wrong: tables and keys that its scene's kind
    /// ignores, set to other than their defaults (`starplate validate` prints these as
    /// warnings). A `random` or `list` scene ignores `[pointing]`, `[plate]`, `[sensor]` and
    /// `[rig]`; a `sky` scene ignores the random scene's keys and `[[scene.stars]]`; only a
    /// `list` scene reads `[[scene.stars]]`.
    pub fn warnings(&self) -> Vec<String> {
        let kind = self.scene.kind;
        let mut out = Vec::new();
        let mut ignored = |what: &str, set: bool| {
            if set {
                out.push(format!(
                    "warning: {what} is set but ignored: `scene.kind` = \"{}\" does not read it",
                    kind.name()
                ));
            }
        };
        if kind != SceneKind::Sky {
            ignored("[pointing]", self.pointing != PointingConfig::default());
            ignored("[plate]", self.plate != PlateConfig::default());
            ignored("[sensor]", self.sensor != SensorConfig::default());
            ignored("[rig]", self.rig != RigConfig::default());
        }
        let d = SceneConfig::default();
        let s = &self.scene;
        if kind != SceneKind::Random {
            for (key, set) in [
                ("`scene.star_count`", s.star_count != d.star_count),
                ("`scene.mag_min`", s.mag_min != d.mag_min),
                ("`scene.mag_max`", s.mag_max != d.mag_max),
                (
                    "`scene.log_count_slope_per_mag`",
                    s.log_count_slope_per_mag != d.log_count_slope_per_mag,
                ),
            ] {
                ignored(key, set);
            }
        }
        if kind != SceneKind::List {
            ignored("`[[scene.stars]]`", !s.stars.is_empty());
        }
        out
    }

    /// Checks every value against its valid range: the first error, if any.
    pub fn validate(&self) -> Result<()> {
        match self.validation_errors().into_iter().next() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Every validation error, one per independent part: the frame and detector, the defects,
    /// the optical chain (sensor and rig → collimator → geometry → atlas, each step needing
    /// the ones before it), the plate, the thermal model, the injected errors, the scene. The
    /// parts that need a valid frame and detector are skipped when those fail.
    pub fn validation_errors(&self) -> Vec<Error> {
        let mut errors = Vec::new();
        let mut keep = |r: Result<()>| {
            if let Err(e) = r {
                errors.push(e);
            }
        };
        let frame = self.validate_frame();
        let frame_ok = frame.is_ok();
        keep(frame);
        let basics = self.validate_basics();
        let basics_ok = basics.is_ok();
        keep(basics);
        keep(self.validate_defects());
        keep(self.validate_batch());
        keep(self.validate_autocollimator());
        keep(self.validate_motion());
        keep((|| {
            sky::validate(&self.pointing, &self.sensor, &self.rig)?;
            self.collimator_optics()?;
            if frame_ok {
                self.validate_geometry()?;
                self.atlas_spec()?;
            }
            Ok(())
        })());
        keep(sky::validate_plate(&self.plate));
        keep(self.thermal.validate());
        keep(self.inject.validate());
        keep(self.budget.validate());
        if frame_ok && basics_ok {
            keep(self.validate_scene());
        }
        errors
    }

    /// The frame's size.
    fn validate_frame(&self) -> Result<()> {
        let side = Range::closed(1.0, f64::from(MAX_SIDE_PX));
        check_range("frame.width_px", f64::from(self.frame.width_px), side)?;
        check_range("frame.height_px", f64::from(self.frame.height_px), side)
    }

    /// The detector, the Gaussian PSF and the photometry.
    fn validate_basics(&self) -> Result<()> {
        let d = &self.detector;
        check_range(
            "detector.exposure_s",
            d.exposure_s,
            Range::closed(1e-6, 3600.0),
        )?;
        check_range(
            "detector.gain_e_per_adu",
            d.gain_e_per_adu,
            Range::open_min(0.0, 1e4),
        )?;
        check_range(
            "detector.read_noise_e",
            d.read_noise_e,
            Range::closed(0.0, 1e4),
        )?;
        check_range("detector.bias_adu", d.bias_adu, Range::closed(0.0, 65535.0))?;
        check_range(
            "detector.bit_depth",
            f64::from(d.bit_depth),
            Range::closed(1.0, 16.0),
        )?;
        // f32 holds integers exactly up to 2^24; a full well below that keeps counts exact.
        check_range(
            "detector.full_well_e",
            d.full_well_e,
            Range::open_min(0.0, 1.6e7),
        )?;
        check_range(
            "detector.background_e_per_s",
            d.background_e_per_s,
            Range::closed(0.0, 1e9),
        )?;
        check_range(
            "detector.dark_current_e_per_s",
            d.dark_current_e_per_s,
            Range::closed(0.0, 1e7),
        )?;
        check_range(
            "detector.dark_reference_c",
            d.dark_reference_c,
            Range::closed(-150.0, 150.0),
        )?;
        check_range(
            "detector.dark_doubling_c",
            d.dark_doubling_c,
            Range::open_min(0.0, 100.0),
        )?;
        check_range(
            "detector.temperature_c",
            d.temperature_c,
            Range::closed(-150.0, 150.0),
        )?;
        check_range(
            "detector.background_e",
            (d.background_e_per_s + d.dark_current_at_temperature_e_per_s()) * d.exposure_s,
            Range::closed(0.0, 1.6e7),
        )?;
        check_range(
            "optics.psf_sigma_px",
            self.optics.psf_sigma_px,
            Range::open_min(0.0, MAX_SIGMA_PX),
        )?;
        if let Some(zp) = self.photometry.zero_point_e_per_s {
            check_range(
                "photometry.zero_point_e_per_s",
                zp,
                Range::open_min(0.0, 1e15),
            )?;
        }
        Ok(())
    }

    /// The scene, its star list and the render settings.
    fn validate_scene(&self) -> Result<()> {
        let s = &self.scene;
        check_range(
            "scene.star_count",
            s.star_count as f64,
            Range::closed(0.0, MAX_STARS as f64),
        )?;
        check_range("scene.mag_min", s.mag_min, Range::closed(-2.0, 30.0))?;
        check_range("scene.mag_max", s.mag_max, Range::closed(s.mag_min, 30.0))?;
        check_range(
            "scene.log_count_slope_per_mag",
            s.log_count_slope_per_mag,
            Range::closed(-2.0, 2.0),
        )?;
        check_range(
            "scene.stars",
            s.stars.len() as f64,
            Range::closed(0.0, MAX_STARS as f64),
        )?;
        for (i, star) in s.stars.iter().enumerate() {
            self.validate_star(i, star)?;
        }
        check_range(
            "render.frames",
            f64::from(self.render.frames),
            Range::closed(1.0, 1e7),
        )?;
        Ok(())
    }

    /// Both distortions one-to-one where they are used: the collimator's over its field
    /// (5 % margin), the sensor's over the frame (`optics::geometry`).
    fn validate_geometry(&self) -> Result<()> {
        // Both distortions map ideal tangents to the distorted side (the plate, the pixels):
        // every point of the plate's field and of the frame must have an inverse.
        let half = (0.5 * self.rig.collimator_field_deg).to_radians().tan() * 1.05;
        self.optics.collimator.distortion.check_distorted_box(
            half,
            half,
            "optics.collimator.distortion",
        )?;
        let cam = self.camera();
        let (hx, hy) = cam.frame_half_tangents(self.frame.width_px, self.frame.height_px);
        self.sensor
            .distortion
            .check_distorted_box(hx, hy, "sensor.distortion")
    }

    fn validate_defects(&self) -> Result<()> {
        let d = &self.defects;
        let frac = Range::closed(0.0, 1.0);
        check_range("defects.prnu_sigma", d.prnu_sigma, Range::closed(0.0, 0.5))?;
        check_range("defects.dsnu_sigma", d.dsnu_sigma, Range::closed(0.0, 3.0))?;
        check_range("defects.hot_pixel_fraction", d.hot_pixel_fraction, frac)?;
        check_range(
            "defects.hot_pixel_factor",
            d.hot_pixel_factor,
            Range::closed(1.0, 1e4),
        )?;
        check_range("defects.dead_pixel_fraction", d.dead_pixel_fraction, frac)?;
        check_range("defects.bad_column_fraction", d.bad_column_fraction, frac)?;
        check_range(
            "defects.column_offset_sigma_adu",
            d.column_offset_sigma_adu,
            Range::closed(0.0, 1e3),
        )?;
        check_range(
            "defects.vignetting_corner",
            d.vignetting_corner,
            Range::closed(0.0, 0.99),
        )?;
        check_range(
            "defects.adc_inl_adu",
            d.adc_inl_adu,
            Range::closed(-1e3, 1e3),
        )?;
        check_range(
            "defects.cosmic_rate_per_cm2_s",
            d.cosmic_rate_per_cm2_s,
            Range::closed(0.0, 1e4),
        )?;
        check_range(
            "defects.depletion_depth_um",
            d.depletion_depth_um,
            Range::open_min(0.0, 1e3),
        )?;
        // The GPU lists pixels above full well through its PTRS pass (means ≥ 30 e⁻).
        if self.defects.blooming && self.detector.full_well_e < 100.0 {
            return Err(Error::Invalid {
                key: "defects.blooming".into(),
                message: format!(
                    "needs detector.full_well_e ≥ 100 e⁻ (it is {})",
                    self.detector.full_well_e
                ),
            });
        }
        Ok(())
    }

    /// `[batch]`: the frame count and the drawn ranges.
    fn validate_batch(&self) -> Result<()> {
        let b = &self.batch;
        check_range(
            "batch.frames",
            f64::from(b.frames),
            Range::closed(1.0, f64::from(MAX_BATCH_FRAMES)),
        )?;
        for (k, r) in [
            ("exposure_s", b.exposure_s),
            ("temperature_c", b.temperature_c),
            ("mag_max", b.mag_max),
        ] {
            if let Some([lo, hi]) = r {
                if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                    return Err(Error::Invalid {
                        key: format!("batch.{k}"),
                        message: format!("[{lo}, {hi}] is not a finite range lo <= hi"),
                    });
                }
            }
        }
        Ok(())
    }

    /// `[autocollimator]`: the CCDs, the return and the rotations.
    fn validate_autocollimator(&self) -> Result<()> {
        let ac = &self.autocollimator;
        for (k, v) in [("width_px", ac.width_px), ("height_px", ac.height_px)] {
            if !(16..=16384).contains(&v) {
                return Err(Error::Invalid {
                    key: format!("autocollimator.{k}"),
                    message: format!("{v} is outside 16…16384"),
                });
            }
        }
        check_range(
            "autocollimator.pixel_pitch_um",
            ac.pixel_pitch_um,
            Range::open_min(0.0, 1e3),
        )?;
        check_range(
            "autocollimator.crosshair_half_length_px",
            ac.crosshair_half_length_px,
            Range::closed(0.0, 4096.0),
        )?;
        check_range(
            "autocollimator.return_electrons_e",
            ac.return_electrons_e,
            Range::closed(0.0, 1e12),
        )?;
        if let Some(sigma) = ac.psf_sigma_um {
            check_range(
                "autocollimator.psf_sigma_um",
                sigma,
                Range::open_min(0.0, 1e3),
            )?;
        }
        check_range(
            "autocollimator.prism_aperture_mm",
            ac.prism_aperture_mm,
            Range::open_min(0.0, 1e3),
        )?;
        let angles = [
            ("prism_a_arcsec", &ac.prism_a_arcsec[..]),
            ("prism_b_arcsec", &ac.prism_b_arcsec[..]),
            ("boresight_arcsec", &ac.boresight_arcsec[..]),
            ("prism_a_offset_arcsec", &ac.prism_a_offset_arcsec[..]),
            ("prism_b_offset_arcsec", &ac.prism_b_offset_arcsec[..]),
        ];
        for (k, v) in angles {
            for (i, a) in v.iter().enumerate() {
                // 3600″: the returns of a 12° collimator stay within its field far beyond this.
                check_range(
                    &format!("autocollimator.{k}[{i}]"),
                    *a,
                    Range::closed(-3600.0, 3600.0),
                )?;
            }
        }
        check_range(
            "autocollimator.xccd_separation_px",
            ac.xccd_separation_px,
            Range::closed(0.0, 16384.0),
        )
    }

    /// `[motion]`: the rates, the row time, and whether the rolling shutter can follow them.
    fn validate_motion(&self) -> Result<()> {
        for (i, w) in self.motion.attitude_rate_rad_per_s.iter().enumerate() {
            check_range(
                &format!("motion.attitude_rate_rad_per_s[{i}]"),
                *w,
                Range::closed(-1.0, 1.0),
            )?;
        }
        check_range(
            "motion.row_time_s",
            self.motion.row_time_s,
            Range::closed(0.0, 1.0),
        )?;
        // The rolling shutter's fixed point t = τ + y(t)·t_row contracts only while a star
        // crosses fewer rows than one per row time; the fastest star is at the frame's corner,
        // where a turn moves it at up to f·|ω|·(1 + (r/f)²) px/s.
        // (r is the farthest corner from the principal point; a lens's distortion changes the
        // local scale by a few per cent at most, inside the factor 2 of the 0.5 limit.)
        let m = self.motion();
        let w = m.rate_rad_per_s.iter().map(|x| x * x).sum::<f64>().sqrt();
        let c = &m.camera;
        let (fw, fh) = (
            f64::from(self.frame.width_px),
            f64::from(self.frame.height_px),
        );
        let r = (c.cx_px + 0.5)
            .max(fw - 0.5 - c.cx_px)
            .hypot((c.cy_px + 0.5).max(fh - 0.5 - c.cy_px));
        let f = c.focal_px;
        let rows_per_row_time = f * w * (1.0 + (r / f).powi(2) + r / f) * m.row_time_s;
        if rows_per_row_time >= 0.5 {
            return Err(Error::Invalid {
                key: "motion.row_time_s".into(),
                message: format!(
                    "stars would cross {rows_per_row_time:.2} rows per row time (at most 0.5): \
                     the rolling shutter could not catch them"
                ),
            });
        }
        Ok(())
    }

    fn validate_star(&self, i: usize, star: &StarEntry) -> Result<()> {
        let key = |k: &str| format!("scene.stars[{i}].{k}");
        let pos = Range::closed(-1e6, 1e6);
        check_range(&key("x_px"), star.x_px, pos)?;
        check_range(&key("y_px"), star.y_px, pos)?;
        match (star.mag, star.electrons_e) {
            (Some(m), None) => check_range(&key("mag"), m, Range::closed(-30.0, 40.0))?,
            (None, Some(e)) => check_range(&key("electrons_e"), e, Range::closed(0.0, 1e12))?,
            _ => {
                return Err(Error::Invalid {
                    key: format!("scene.stars[{i}]"),
                    message: "give exactly one of `mag` and `electrons_e`".into(),
                })
            }
        }
        if let Some(sig) = star.sigma_px {
            check_range(&key("sigma_px"), sig, Range::open_min(0.0, MAX_SIGMA_PX))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dark_current_doubles_every_doubling_interval() {
        let mut d = DetectorConfig::default();
        let base = d.dark_current_at_temperature_e_per_s();
        d.temperature_c += d.dark_doubling_c;
        assert!((d.dark_current_at_temperature_e_per_s() / base - 2.0).abs() < 1e-12);
        d.temperature_c = d.dark_reference_c - 2.0 * d.dark_doubling_c;
        assert!((d.dark_current_at_temperature_e_per_s() / base - 0.25).abs() < 1e-12);
    }

    #[test]
    fn a_rolling_shutter_too_slow_for_the_motion_is_refused_by_key() {
        let mut c = Config::default();
        c.motion.attitude_rate_rad_per_s = [0.0, 0.01, 0.0];
        c.motion.row_time_s = 1e-5;
        c.validate().unwrap();
        c.motion.row_time_s = 1e-2;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("motion.row_time_s"), "{e}");
    }

    #[test]
    fn an_unknown_key_gets_the_nearest_name_suggested() {
        let e = Config::from_toml("[detector]\nexposure_sec = 0.1\n", Path::new("j.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("did you mean `exposure_s`?") && e.contains("j.toml:2"),
            "{e}"
        );
        let e = Config::from_toml("[detector]\nzzzzzz = 1\n", Path::new("j.toml"))
            .unwrap_err()
            .to_string();
        assert!(!e.contains("did you mean"), "{e}");
        assert_eq!(edit_distance("kitten", "sitting"), 3);
    }

    #[test]
    fn the_printed_default_config_reads_back_as_the_default() {
        let text = Config::default_toml();
        let back = Config::from_toml(&text, Path::new("default.toml")).unwrap();
        assert_eq!(back, Config::default_scene());
        for table in [
            "[defects]",
            "[motion]",
            "[batch]",
            "[autocollimator]",
            "[thermal]",
        ] {
            assert!(text.contains(table), "{table} missing");
        }
    }

    #[test]
    fn line_and_column_are_one_based() {
        assert_eq!(line_column("ab\ncd", 0), (1, 1));
        assert_eq!(line_column("ab\ncd", 4), (2, 2));
    }

    #[test]
    fn default_scene_is_the_sky_through_the_rig_with_the_documented_defaults() {
        let c = Config::default_scene();
        assert_eq!(c.scene.kind, SceneKind::Sky);
        // The TOML says its values are the defaults: keep them so.
        assert_eq!(c.pointing, PointingConfig::default());
        assert_eq!(c.sensor, SensorConfig::default());
        assert_eq!(c.rig, RigConfig::default());
        assert_eq!(c.detector, DetectorConfig::default());
        assert_eq!(c.autocollimator, AutocollimatorConfig::default());
        let stars = crate::scene::build(&c.scene_spec()).unwrap();
        // Orion's belt at V ≤ 6.5 in 12° × 12°: ~80 pinholes, a few of them merged pairs.
        assert!((40..=200).contains(&stars.len()), "{}", stars.len());
        assert!(stars
            .iter()
            .any(|s| s.sky.as_ref().is_some_and(|k| !k.merged_hip.is_empty())));
        for s in &stars {
            assert!(
                s.x_px > -0.5 && s.x_px < 2047.5 && s.y_px > -0.5 && s.y_px < 2047.5,
                "{s:?}"
            );
        }
    }
}
