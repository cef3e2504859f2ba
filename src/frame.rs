//! What one frame render takes and gives, independent of the backend.

use crate::error::{Error, Result};
use crate::model::detector::Detector;
use crate::model::sensor::CosmicRay;
use crate::model::star::StarOnDetector;
use crate::optics::atlas::Atlas;

/// Everything needed to render one frame.
#[derive(Clone, Debug)]
pub struct FrameSpec<'a> {
    /// Frame width, px.
    pub width_px: u32,
    /// Frame height, px.
    pub height_px: u32,
    /// Stars on the detector.
    pub stars: &'a [StarOnDetector],
    /// Detector settings.
    pub detector: Detector,
    /// Noise seed (the Philox key).
    pub seed: u64,
    /// Frame index (a counter word: frames are independent of each other).
    pub frame: u32,
    /// The PSF atlas every star is drawn with (`None`: each star's Gaussian σ).
    pub psf_atlas: Option<&'a Atlas>,
}

impl FrameSpec<'_> {
    /// Refuses what cannot be rendered, naming the field: an empty frame, a star with a
    /// non-finite position, negative or non-finite electrons or a non-positive σ, and a
    /// detector with a non-finite or out-of-range value. (A configuration is range-checked
    /// before it becomes a spec; this guards the library API.)
    pub fn check(&self) -> Result<()> {
        let bad = |key: String, message: String| Err(Error::Invalid { key, message });
        if self.width_px == 0 || self.height_px == 0 {
            return bad(
                "frame".into(),
                format!("{} x {} px is empty", self.width_px, self.height_px),
            );
        }
        for (i, s) in self.stars.iter().enumerate() {
            let fields = [
                ("x_px", s.x_px, s.x_px.is_finite()),
                ("y_px", s.y_px, s.y_px.is_finite()),
                (
                    "electrons_e",
                    s.electrons_e,
                    s.electrons_e.is_finite() && s.electrons_e >= 0.0,
                ),
                (
                    "sigma_px",
                    s.sigma_px,
                    s.sigma_px.is_finite() && s.sigma_px > 0.0,
                ),
            ];
            for (k, v, ok) in fields {
                if !ok {
                    return bad(format!("stars[{i}].{k}"), format!("{v} cannot be rendered"));
                }
            }
        }
        let d = &self.detector;
        let fields = [
            ("sky_e", d.sky_e, d.sky_e >= 0.0),
            ("dark_e", d.dark_e, d.dark_e >= 0.0),
            ("exposure_s", d.exposure_s, d.exposure_s >= 0.0),
            ("pixel_pitch_um", d.pixel_pitch_um, d.pixel_pitch_um > 0.0),
            ("gain_e_per_adu", d.gain_e_per_adu, d.gain_e_per_adu > 0.0),
            ("bias_adu", d.bias_adu, true),
            ("read_noise_e", d.read_noise_e, d.read_noise_e >= 0.0),
            ("full_well_e", d.full_well_e, d.full_well_e > 0.0),
            ("defects.adc_inl_adu", d.defects.adc_inl_adu, true),
        ];
        for (k, v, ok) in fields {
            if !(v.is_finite() && ok) {
                return bad(format!("detector.{k}"), format!("{v} cannot be rendered"));
            }
        }
        if !(1..=16).contains(&d.bit_depth) {
            return bad(
                "detector.bit_depth".into(),
                format!("{} is outside 1…16", d.bit_depth),
            );
        }
        Ok(())
    }
}

/// Options that change what a render returns, not what it computes.
#[derive(Clone, Copy, Debug, Default)]
pub struct RenderOptions {
    /// Also return the noiseless expected-electron image.
    pub want_expected: bool,
    /// Fill output buffers with NaN / 0xFFFF before each dispatch (tests: an unwritten pixel
    /// cannot pass for a written one).
    pub poison: bool,
}

/// Wall time of each stage of one frame, ms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimings {
    /// Star pass (including the upload of stars and tile lists).
    pub star_pass_ms: f64,
    /// Detector pass.
    pub detector_pass_ms: f64,
    /// Copy to the host.
    pub readback_ms: f64,
}

impl StageTimings {
    /// Sum of the stages.
    pub fn total_ms(&self) -> f64 {
        self.star_pass_ms + self.detector_pass_ms + self.readback_ms
    }
}

/// A rendered frame.
#[derive(Clone, Debug)]
pub struct RenderedFrame {
    /// Width, px.
    pub width_px: u32,
    /// Height, px.
    pub height_px: u32,
    /// Digital numbers, row-major.
    pub adu: Vec<u16>,
    /// Noiseless expected electrons per pixel (signal only, no background), if asked for.
    pub expected_e: Option<Vec<f32>>,
    /// Stage timings.
    pub timings: StageTimings,
    /// The frame's cosmic-ray hits (truth).
    pub cosmic_rays: Vec<CosmicRay>,
}
