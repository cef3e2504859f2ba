//! The rig of one frame configuration, as domain values: the geometry (collimator and star
//! sensor camera), the detector, the motion, the scene's recipe, the injected errors, the
//! error-measurement path and the PSF atlas's spec. `config::build` makes it, once per frame
//! configuration (a batch frame, a campaign temperature); the views, the renderer's atlas and
//! the writers read it. Nothing here reads the configuration.

use crate::inject::InjectConfig;
use crate::io::fits::FitsCompression;
use crate::model::detector::Detector;
use crate::model::motion::Motion;
use crate::optics::atlas::AtlasSpec;
use crate::optics::autocollimator::AutocollimatorConfig;
use crate::optics::geometry::RigGeometry;
use crate::scene::SceneSpec;

/// Everything one frame configuration's views are drawn from.
#[derive(Clone, Debug)]
pub struct Rig {
    /// The noise seed (views add their own offsets).
    pub seed: u64,
    /// The exposure, s.
    pub exposure_s: f64,
    /// The collimator and the star sensor's camera.
    pub geometry: RigGeometry,
    /// The star sensor's detector (the return views copy it onto their own CCDs).
    pub detector: Detector,
    /// The star sensor's motion during the exposure.
    pub motion: Motion,
    /// How the scene's stars are made.
    pub scene: SceneSpec,
    /// The errors drawn into the star sensor's frames.
    pub inject: InjectConfig,
    /// The autocollimator, the X-CCD and the rotations they see.
    pub autocollimator: AutocollimatorConfig,
    /// The star sensor's pixel pitch, µm.
    pub sensor_pixel_pitch_um: f64,
    /// Tile compression of the FITS files.
    pub fits_compression: FitsCompression,
    /// The PSF atlas's spec (`None`: the Gaussian PSF).
    pub atlas: Option<AtlasSpec>,
    /// The `[optics.atlas]` and `[optics.bands]` tables as the truth JSON records them, when
    /// the atlas is asked for.
    pub atlas_record: Option<serde_json::Value>,
}

impl Rig {
    /// The star sensor frame's width, px.
    pub fn width_px(&self) -> u32 {
        self.scene.width_px
    }

    /// The star sensor frame's height, px.
    pub fn height_px(&self) -> u32 {
        self.scene.height_px
    }
}
