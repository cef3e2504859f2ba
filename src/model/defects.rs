//! The sensor's defect and response settings ([`Defects`]): a leaf that the detector model
//! carries and the sensor pass (`model::sensor`, `shaders/sensor.wgsl`) reads.

/// The sensor's defect and response settings (physical units). All terms default to off.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Defects {
    /// Seed of the fixed patterns (a property of the sensor, not of the frame).
    pub sensor_seed: u64,
    /// Mean dark charge in this exposure at this temperature, e⁻ (part of the detector's
    /// uniform background; the rest of that background is sky).
    pub dark_e: f64,
    /// PRNU: σ of the pixel response, fraction.
    pub prnu_sigma: f64,
    /// DSNU: σ of ln(dark factor).
    pub dsnu_sigma: f64,
    /// Fraction of hot pixels.
    pub hot_fraction: f64,
    /// Dark-current multiple of a hot pixel.
    pub hot_factor: f64,
    /// Fraction of dead pixels.
    pub dead_fraction: f64,
    /// Fraction of dead columns.
    pub bad_column_fraction: f64,
    /// σ of the per-column bias offsets, ADU.
    pub column_offset_sigma_adu: f64,
    /// Fractional response loss at the frame's corners (quadratic vignetting).
    pub vignetting_corner: f64,
    /// Charge above full well spills along the column.
    pub blooming: bool,
    /// Cosmic-ray hits per cm² per s.
    pub cosmic_rate_per_cm2_s: f64,
    /// Exposure, s (for the cosmic-ray count).
    pub exposure_s: f64,
    /// Pixel pitch, µm.
    pub pixel_pitch_um: f64,
    /// Depth of the charge-collecting silicon, µm.
    pub depletion_depth_um: f64,
}

impl Default for Defects {
    fn default() -> Self {
        Self {
            sensor_seed: 1,
            dark_e: 0.0,
            prnu_sigma: 0.0,
            dsnu_sigma: 0.0,
            hot_fraction: 0.0,
            hot_factor: 1.0,
            dead_fraction: 0.0,
            bad_column_fraction: 0.0,
            column_offset_sigma_adu: 0.0,
            vignetting_corner: 0.0,
            blooming: false,
            cosmic_rate_per_cm2_s: 0.0,
            exposure_s: 0.0,
            pixel_pitch_um: 10.0,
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
            || self.hot_fraction > 0.0
            || self.dead_fraction > 0.0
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
            self.hot_fraction.to_bits(),
            self.hot_factor.to_bits(),
            self.dead_fraction.to_bits(),
            self.bad_column_fraction.to_bits(),
            self.column_offset_sigma_adu.to_bits(),
            self.vignetting_corner.to_bits(),
        ]
    }
}
