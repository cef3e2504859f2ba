//! What one frame render takes and gives, independent of the backend.

use crate::model::detector::Detector;
use crate::model::star::StarOnDetector;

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
    pub cosmic_rays: Vec<crate::model::sensor::CosmicRay>,
}
