//! The run configuration: serde data with defaults, parsed from TOML with errors that name the
//! file, line, column and key, and [`Config::validate`], the one place ranges are checked.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{check_range, Error, Range, Result};
use crate::model::detector::Detector;

pub mod sky;
pub use sky::{
    PlateConfig, PlateKind, PointingConfig, RigConfig, SensorConfig, SkySource, ThermalConfig,
};

/// The embedded default scene (`assets/default_scene.toml`).
pub const DEFAULT_SCENE_TOML: &str = include_str!("../../assets/default_scene.toml");

/// Largest frame side accepted, px.
pub const MAX_SIDE_PX: u32 = 16384;
/// Most stars in one scene.
pub const MAX_STARS: usize = 200_000;
/// Largest PSF σ, px (bounds a star's footprint to 6σ = 384 px).
pub const MAX_SIGMA_PX: f64 = 64.0;

/// A whole run.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Frame geometry.
    pub frame: FrameConfig,
    /// Detector.
    pub detector: DetectorConfig,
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
}

/// Frame geometry.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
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

/// Detector v1.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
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

/// PSF model v1: a circular Gaussian.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OpticsConfig {
    /// Gaussian σ of every star without its own, px.
    pub psf_sigma_px: f64,
}

impl Default for OpticsConfig {
    fn default() -> Self {
        Self { psf_sigma_px: 1.0 }
    }
}

/// Photometry v1: electrons = zero point × 10^(−0.4·mag) × exposure.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PhotometryConfig {
    /// Electrons per second collected from a magnitude-0 star.
    ///
    /// Default 1.2e8 e⁻/s: V = 0 gives ≈ 1000 photons s⁻¹ cm⁻² Å⁻¹ at 550 nm (Bessell,
    /// Castelli & Plez 1998, A&A 333, 231); over an effective 3000 Å of the 400–1100 nm band
    /// with 50 % optics × QE that is 1.5e6 e⁻ s⁻¹ cm⁻², times a 100 mm pupil (78.5 cm²).
    /// The radiometry issue replaces this with spectra, filters and QE.
    pub zero_point_e_per_s: f64,
}

impl Default for PhotometryConfig {
    fn default() -> Self {
        Self {
            zero_point_e_per_s: 1.2e8,
        }
    }
}

/// How the scene's stars are made.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    /// Uniform positions, magnitudes from a power law.
    #[default]
    Random,
    /// The `[[scene.stars]]` list.
    List,
    /// A real sky field from the Hipparcos catalogue through the rig (`[pointing]`,
    /// `[sensor]`, `[rig]`).
    Sky,
}

/// The scene.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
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
            kind: SceneKind::Random,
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
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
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
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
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
    /// Parses TOML `text` (from `path`, for messages) and validates it.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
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
                message: inner.message().to_owned(),
            }
        })?;
        cfg.validate()?;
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

    /// Checks every value against its valid range.
    pub fn validate(&self) -> Result<()> {
        let side = Range::closed(1.0, f64::from(MAX_SIDE_PX));
        check_range("frame.width_px", f64::from(self.frame.width_px), side)?;
        check_range("frame.height_px", f64::from(self.frame.height_px), side)?;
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
        check_range(
            "photometry.zero_point_e_per_s",
            self.photometry.zero_point_e_per_s,
            Range::open_min(0.0, 1e15),
        )?;
        sky::validate(&self.pointing, &self.sensor, &self.rig)?;
        sky::validate_plate(&self.plate)?;
        self.thermal.validate()?;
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

    /// The detector model of this configuration.
    pub fn detector(&self) -> Detector {
        let d = &self.detector;
        Detector {
            background_e: (d.background_e_per_s + d.dark_current_at_temperature_e_per_s())
                * d.exposure_s,
            gain_e_per_adu: d.gain_e_per_adu,
            bias_adu: d.bias_adu,
            read_noise_e: d.read_noise_e,
            full_well_e: d.full_well_e,
            bit_depth: d.bit_depth,
            shot_noise: d.shot_noise,
            read_noise: d.read_noise,
        }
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
        let stars = crate::scene::build(&c).unwrap();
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
