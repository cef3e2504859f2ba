//! The run configuration: serde data with defaults, parsed from TOML with errors that name the
//! file, line, column and key, and [`Config::validate`], the one place ranges are checked.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::text::edit_distance;

pub mod batch_plan;
pub mod budget;
pub mod build;
pub mod check;
pub mod optics;
pub mod reference;
pub mod sky;
mod validate;
use crate::inject::InjectConfig;
pub use crate::io::fits::FitsCompression;
pub use crate::io::Format;
pub use crate::model::defects::Defects;
pub use crate::optics::autocollimator::{AutocollimatorConfig, Reticle};
pub use crate::optics::collimator::CollimatorOptics;
use crate::views::View;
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
    pub inject: InjectConfig,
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
    pub views: Vec<View>,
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
            views: vec![View::StarSensor],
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene;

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
        let stars = scene::build(&c.scene_spec()).unwrap();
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
