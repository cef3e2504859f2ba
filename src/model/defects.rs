//! The sensor's defect and response settings ([`Defects`], the `[defects]` table): a leaf that
//! the detector model carries and the sensor pass (`model::sensor`, `shaders/sensor.wgsl`)
//! reads. The configuration deserialises this type itself, so there is one struct per concept;
//! the frame's dark charge, exposure and pixel pitch, which come from other tables, live on
//! [`crate::model::detector::Detector`].

use serde::{Deserialize, Serialize};

/// The sensor's defects and response (`model::sensor` states the model). Every term is off by
/// default.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Defects {
    /// Seed of the fixed patterns: one sensor, the same map in every frame.
    pub sensor_seed: u64,
    /// PRNU: σ of the pixel response, fraction.
    pub prnu_sigma: f64,
    /// DSNU: σ of ln(dark current) across pixels.
    pub dsnu_sigma: f64,
    /// Fraction of hot pixels.
    pub hot_pixel_fraction: f64,
    /// Dark current of a hot pixel, in multiples of the mean.
    pub hot_pixel_factor: f64,
    /// Fraction of dead pixels.
    pub dead_pixel_fraction: f64,
    /// Fraction of dead columns.
    pub bad_column_fraction: f64,
    /// σ of the per-column bias offsets, ADU.
    pub column_offset_sigma_adu: f64,
    /// Fractional response loss at the frame's corners (quadratic vignetting / flat field).
    pub vignetting_corner: f64,
    /// Charge above full well spills along its column.
    pub blooming: bool,
    /// ADC integral nonlinearity at mid-scale, ADU.
    pub adc_inl_adu: f64,
    /// Cosmic-ray hits per cm² per s (sea-level muons: ~0.017, i.e. ~1 cm⁻² min⁻¹).
    pub cosmic_rate_per_cm2_s: f64,
    /// Depth of the charge-collecting silicon, µm.
    pub depletion_depth_um: f64,
}

impl Default for Defects {
    fn default() -> Self {
        Self {
            sensor_seed: 1,
            prnu_sigma: 0.0,
            dsnu_sigma: 0.0,
            hot_pixel_fraction: 0.0,
            // Assumption: a hot pixel's dark current ~50× the mean, a typical order for
            // silicon sensors' outliers (only used when hot_pixel_fraction > 0).
            hot_pixel_factor: 50.0,
            dead_pixel_fraction: 0.0,
            bad_column_fraction: 0.0,
            column_offset_sigma_adu: 0.0,
            vignetting_corner: 0.0,
            blooming: false,
            adc_inl_adu: 0.0,
            cosmic_rate_per_cm2_s: 0.0,
            depletion_depth_um: 10.0,
        }
    }
}

impl Defects {
    /// The fixed pattern is not trivial (g = 1, d = 1, no column offsets).
    pub fn has_pattern(&self) -> bool {
        self.column_offset_sigma_adu > 0.0
            || self.prnu_sigma > 0.0
            || self.dsnu_sigma > 0.0
            || self.hot_pixel_fraction > 0.0
            || self.dead_pixel_fraction > 0.0
            || self.bad_column_fraction > 0.0
            || self.vignetting_corner > 0.0
    }

    /// The sensor pass has work (else the detector pass reads the star signal directly).
    pub fn has_sensor_pass(&self) -> bool {
        self.has_pattern() || self.blooming || self.cosmic_rate_per_cm2_s > 0.0
    }

    /// Every input of the fixed pattern, bit for bit (the cache key).
    pub(crate) fn pattern_key(&self) -> [u64; 9] {
        [
            self.sensor_seed,
            self.prnu_sigma.to_bits(),
            self.dsnu_sigma.to_bits(),
            self.hot_pixel_fraction.to_bits(),
            self.hot_pixel_factor.to_bits(),
            self.dead_pixel_fraction.to_bits(),
            self.bad_column_fraction.to_bits(),
            self.column_offset_sigma_adu.to_bits(),
            self.vignetting_corner.to_bits(),
        ]
    }
}
