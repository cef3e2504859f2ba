//! The `[budget]` table: the effects of the error budget (`starplate budget`), each
//! switchable, each default with its source or marked as our assumption.
//!
//! Every magnitude is the standard deviation of a zero-mean normal draw per trial (a rig
//! designer knows a tolerance, not the sign of the error), except the thermal lags, which are
//! deterministic time constants, and the window's wedge, a fixed deviation. The draws are
//! keyed by the budget's seed and the trial (`model::rng`, purpose `Budget`), so a trial is
//! reproduced on its own, on any shard.

use serde::{Deserialize, Serialize};

use crate::error::{check_range, Range, Result};

/// The error budget's effects (`starplate budget`): every error of the rig a trial draws, by
/// class, each with its own switch.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BudgetConfig {
    /// Seed of the trials' draws (the frames' noise seed of trial k is derived from it too).
    pub seed: u64,
    /// The rig's own thermal stability, against the laboratory's temperature.
    pub rig_thermal: RigThermalEffect,
    /// The air path outside the tank's window and the window itself.
    pub air_path: AirPathEffect,
    /// The reading's constants and repeatability.
    pub instrument: InstrumentEffect,
    /// Thermal lag of the fixture and the sensor on each plateau.
    pub process: ProcessEffect,
    /// The star plate as drilled.
    pub plate: PlateEffect,
    /// The source: PWM flicker against the exposure, and its drift.
    pub source: SourceEffect,
    /// Colour: lateral colour and focal shift of the collimator and the sensor's lens.
    pub chromatic: ChromaticEffect,
}

/// Rig thermal stability. The rig (collimator, plate, autocollimator, X-CCD) sits in the
/// laboratory at `rig_temp_c`; per plateau its temperature is `rig_temp_c + coupling·(T −
/// T_ref) + wander·N(0, 1)` (the chamber's heat leaks to the bench; the laboratory's air
/// conditioning wanders), and each drift coefficient is drawn once per trial.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RigThermalEffect {
    /// Switch.
    pub enabled: bool,
    /// Laboratory temperature, °C (the 10–30 °C; 20 °C our assumption).
    pub rig_temp_c: f64,
    /// Rig °C per chamber °C (assumption: 2 %, a tank's insulation leaking to the bench).
    pub coupling: f64,
    /// σ of the laboratory's wander about that, per plateau, °C (assumption: a ±0.5 °C air
    /// conditioning band read as σ 0.25 °C).
    pub wander_c: f64,
    /// σ of the plate's lateral drift coefficient per in-plane axis, µm/°C (assumption: an
    /// aluminium mount's 23e-6/°C over a 20 mm lever, 0.46 µm/°C).
    pub plate_lateral_um_per_c: f64,
    /// σ of the plate's rotation about the optical axis, ″/°C (assumption).
    pub plate_rotation_arcsec_per_c: f64,
    /// σ of the autocollimator's line-of-sight drift per tilt axis (Y, Z), ″/°C (assumption).
    pub autocollimator_arcsec_per_c: f64,
    /// σ of the X-CCD's drift about X (the roll it reads), ″/°C (assumption).
    pub x_ccd_arcsec_per_c: f64,
    /// σ of the collimator's focal-length coefficient, ppm/°C (assumption: a steel-tubed
    /// refractor, ~10 ppm/°C); a longer focal length shrinks every pinhole's off-axis angle.
    pub collimator_focal_ppm_per_c: f64,
}

impl Default for RigThermalEffect {
    fn default() -> Self {
        Self {
            enabled: true,
            rig_temp_c: 20.0,
            coupling: 0.02,
            wander_c: 0.25,
            plate_lateral_um_per_c: 0.46,
            plate_rotation_arcsec_per_c: 0.5,
            autocollimator_arcsec_per_c: 0.05,
            x_ccd_arcsec_per_c: 0.05,
            collimator_focal_ppm_per_c: 10.0,
        }
    }
}

/// The air path and the window. The window's wedge deviates both the stars' and the
/// returns' beams by a fixed angle; the air outside it, heated or cooled by the tank's wall,
/// adds a random tip/tilt per frame whose rms grows with the chamber's distance from the
/// laboratory's temperature: σ = `turbulence_arcsec_per_c`·|T − T_lab| per axis Y, Z
/// (assumption: a linear convection model; no measurement of it is known to us).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct AirPathEffect {
    /// Switch.
    pub enabled: bool,
    /// The wedge's deviation about Y and Z, ″ (assumption: a 10″ fused-silica wedge deviates
    /// by (n − 1)·α = 0.45 × 10″ = 4.5″).
    pub wedge_arcsec: [f64; 2],
    /// Per-frame tip/tilt σ per axis and per °C of |T − T_lab|, ″/°C (assumption).
    pub turbulence_arcsec_per_c: f64,
    /// The window bowing under the atmosphere's pressure acts as a weak lens: the star
    /// sensor's image defocused by this much, µm (assumption); its blur, of rms Δz/(4N) per
    /// axis for a uniform disc of diameter Δz/N at f-number N, adds in quadrature to every
    /// star's σ (Gaussian PSF stars).
    pub pressure_defocus_um: f64,
}

impl Default for AirPathEffect {
    fn default() -> Self {
        Self {
            enabled: true,
            wedge_arcsec: [4.5, 0.0],
            turbulence_arcsec_per_c: 0.002,
            pressure_defocus_um: 5.0,
        }
    }
}

/// The reading's constants known only to a tolerance, and its repeatability.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct InstrumentEffect {
    /// Switch.
    pub enabled: bool,
    /// Relative σ of the X-CCD's k_x and k_y (each drawn; assumption: calibrated to 0.2 %).
    /// Eq. 5–7's rigorous roll reads k_y only (α = ½·atan(k_y·y)); k_x enters its literal form.
    pub k_tolerance: f64,
    /// Relative σ of the collimator focal length the reading uses (assumption: 1122.5 mm
    /// known to 0.1 %).
    pub focal_tolerance: f64,
    /// σ of each small rotation angle of the measurement matrix M (eq. 8), ″ (assumption:
    /// the reference cube measured to 30″).
    pub measurement_matrix_arcsec: f64,
    /// σ of one autocollimator reading per tilt axis, ″ (assumption: a photoelectric
    /// autocollimator's 0.05″ repeatability).
    pub autocollimator_repeatability_arcsec: f64,
    /// σ of one X-CCD roll reading, ″ (assumption).
    pub x_ccd_repeatability_arcsec: f64,
    /// σ of the X-CCD's orientation about its beam as the reading knows it, ″ (assumption:
    /// 1′): the spot's coordinates are read turned by it. The roll moves the spot along one
    /// axis only, so a turn ψ scales the roll's change by cos ψ: a second-order effect
    /// (1 − cos 1′ = 4e-8), which the budget shows as such.
    pub x_ccd_orientation_arcsec: f64,
    /// σ of each prism's pyramidal error, ″ (assumption: a 10″ prism): it couples the tilts
    /// into the roll reading, C[X][Y] and C[X][Z] = the error in rad.
    pub prism_pyramidal_arcsec: f64,
    /// σ of each prism's faces' orthogonality error, ″ (assumption: 5″): it couples the two
    /// tilts, C[Y][Z] and C[Z][Y].
    pub prism_orthogonality_arcsec: f64,
}

impl Default for InstrumentEffect {
    fn default() -> Self {
        Self {
            enabled: true,
            k_tolerance: 0.002,
            focal_tolerance: 0.001,
            measurement_matrix_arcsec: 30.0,
            autocollimator_repeatability_arcsec: 0.05,
            x_ccd_repeatability_arcsec: 0.1,
            x_ccd_orientation_arcsec: 60.0,
            prism_pyramidal_arcsec: 10.0,
            prism_orthogonality_arcsec: 5.0,
        }
    }
}

/// Thermal lag: the fixture and the sensor follow the chamber as first-order lags, from a
/// soak at T_ref, each plateau lasting `dwell_min` before its frames are taken:
/// T_body,i = T_i + (T_body,i−1 − T_i)·exp(−dwell/τ). With `cycles` > 0 the sweep runs
/// that many heating-and-cooling cycles (up, then down), so the branches differ.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessEffect {
    /// Switch.
    pub enabled: bool,
    /// The fixture's time constants for its deformation about X, Y, Z, min (assumption: the
    /// bracket's parts that bend it about each axis heat at their own pace).
    pub fixture_tau_min: [f64; 3],
    /// The sensor's (flange and boresight) time constants about X, Y, Z, min (assumption: a
    /// ~2 kg sensor on a conductive flange).
    pub sensor_tau_min: [f64; 3],
    /// Minutes on each plateau before the frames (assumption).
    pub dwell_min: f64,
    /// 0: the sweep once, as given (heating); n: n cycles of the sweep up then down.
    pub cycles: u32,
}

impl Default for ProcessEffect {
    fn default() -> Self {
        Self {
            enabled: true,
            fixture_tau_min: [30.0, 25.0, 35.0],
            sensor_tau_min: [40.0, 40.0, 45.0],
            dwell_min: 180.0,
            cycles: 0,
        }
    }
}

/// The star plate as drilled: each pinhole off its design place.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PlateEffect {
    /// Switch.
    pub enabled: bool,
    /// σ of each pinhole's position per axis, µm (assumption: a photolithographic mask's 1 µm).
    pub pinhole_position_um: f64,
    /// σ of each pinhole's diameter, µm (assumption: 0.5 µm on `[rig] pinhole_diameter_um`);
    /// its flux goes as the diameter squared.
    pub pinhole_diameter_um: f64,
}

impl Default for PlateEffect {
    fn default() -> Self {
        Self {
            enabled: true,
            pinhole_position_um: 1.0,
            pinhole_diameter_um: 0.5,
        }
    }
}

/// The source. The LED is driven by a PWM of `[rig] pwm_duty` at `pwm_frequency_hz`: an
/// exposure of T captures the on-time of the cycles it spans, which depends on the exposure's
/// start phase (drawn per frame, uniform): flux factor = on-time / (duty·T). And the paper's
/// 2 % instability read as a drift over the sweep instead of white noise per frame: a linear
/// ramp from −drift/2 to +drift/2 over the sweep, its sign drawn per trial. (`[rig]
/// instability`, the white noise per frame, stays as configured.)
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SourceEffect {
    /// Switch.
    pub enabled: bool,
    /// The PWM's frequency, Hz (assumption: a 1 kHz LED driver).
    pub pwm_frequency_hz: f64,
    /// The drift's total swing over the sweep, relative (the seed paper's 2 %).
    pub drift: f64,
}

/// Colour. Each pinhole's light (LED × its band-pass filter × the sensor's QE) has its own
/// rms wavelength λ (the truth's `rms_wavelength_nm`); against the reference λ₀:
///
/// - lateral colour (chromatic difference of magnification) scales its off-axis angle by
///   1 + (κ_collimator + κ_sensor)·(λ − λ₀);
/// - focal shift: the collimator's Δf_c = β_c·(λ − λ₀) puts the pinhole off its focus, a
///   defocus of Δf_c·(f_sensor/f_collimator)² at the sensor (longitudinal magnification), and
///   the sensor lens's own β_s·(λ − λ₀) adds; the blur's rms, |Δz|/(4N), adds in quadrature
///   to the star's σ (Gaussian PSF stars).
///
/// These are the optics' design, not draws: the same in every trial.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ChromaticEffect {
    /// Switch.
    pub enabled: bool,
    /// λ₀, nm (assumption: the HeNe line at which a collimator is usually aligned).
    pub reference_nm: f64,
    /// κ of the collimator, ppm/nm (assumption: 1e-4 of magnification across 400–1100 nm).
    pub collimator_lateral_ppm_per_nm: f64,
    /// κ of the sensor's lens, ppm/nm (assumption: 2e-4 across the band).
    pub sensor_lateral_ppm_per_nm: f64,
    /// β_c, the collimator's focal shift, µm/nm (assumption: an achromat's secondary
    /// spectrum, f/2000 across the band: 0.8 µm/nm).
    pub collimator_focal_shift_um_per_nm: f64,
    /// β_s, the sensor lens's focal shift, µm/nm (assumption: 10 µm across the band).
    pub sensor_focal_shift_um_per_nm: f64,
}

impl Default for ChromaticEffect {
    fn default() -> Self {
        Self {
            enabled: true,
            reference_nm: 632.8,
            collimator_lateral_ppm_per_nm: 0.15,
            sensor_lateral_ppm_per_nm: 0.3,
            collimator_focal_shift_um_per_nm: 0.8,
            sensor_focal_shift_um_per_nm: 0.015,
        }
    }
}

impl Default for SourceEffect {
    fn default() -> Self {
        Self {
            enabled: true,
            pwm_frequency_hz: 1000.0,
            drift: 0.02,
        }
    }
}

impl BudgetConfig {
    /// Checks the table; errors name the key.
    pub fn validate(&self) -> Result<()> {
        let nonneg = |key: &str, v: f64, max: f64| {
            check_range(&format!("budget.{key}"), v, Range::closed(0.0, max))
        };
        let r = &self.rig_thermal;
        check_range(
            "budget.rig_thermal.rig_temp_c",
            r.rig_temp_c,
            Range::closed(-50.0, 80.0),
        )?;
        check_range(
            "budget.rig_thermal.coupling",
            r.coupling,
            Range::closed(-1.0, 1.0),
        )?;
        nonneg("rig_thermal.wander_c", r.wander_c, 20.0)?;
        nonneg(
            "rig_thermal.plate_lateral_um_per_c",
            r.plate_lateral_um_per_c,
            1e4,
        )?;
        nonneg(
            "rig_thermal.plate_rotation_arcsec_per_c",
            r.plate_rotation_arcsec_per_c,
            1e4,
        )?;
        nonneg(
            "rig_thermal.autocollimator_arcsec_per_c",
            r.autocollimator_arcsec_per_c,
            1e4,
        )?;
        nonneg("rig_thermal.x_ccd_arcsec_per_c", r.x_ccd_arcsec_per_c, 1e4)?;
        nonneg(
            "rig_thermal.collimator_focal_ppm_per_c",
            r.collimator_focal_ppm_per_c,
            1e4,
        )?;
        check_range(
            "budget.source.pwm_frequency_hz",
            self.source.pwm_frequency_hz,
            Range::closed(1e-3, 1e9),
        )?;
        nonneg("source.drift", self.source.drift, 0.5)?;
        let a = &self.air_path;
        for (i, w) in a.wedge_arcsec.iter().enumerate() {
            check_range(
                &format!("budget.air_path.wedge_arcsec[{i}]"),
                *w,
                Range::closed(-3600.0, 3600.0),
            )?;
        }
        nonneg(
            "air_path.turbulence_arcsec_per_c",
            a.turbulence_arcsec_per_c,
            100.0,
        )?;
        let i = &self.instrument;
        nonneg("instrument.k_tolerance", i.k_tolerance, 0.5)?;
        nonneg("instrument.focal_tolerance", i.focal_tolerance, 0.5)?;
        nonneg(
            "instrument.measurement_matrix_arcsec",
            i.measurement_matrix_arcsec,
            3600.0,
        )?;
        nonneg(
            "instrument.autocollimator_repeatability_arcsec",
            i.autocollimator_repeatability_arcsec,
            100.0,
        )?;
        nonneg(
            "instrument.x_ccd_repeatability_arcsec",
            i.x_ccd_repeatability_arcsec,
            100.0,
        )?;
        let p = &self.process;
        let positive = Range::closed(1e-3, 1e6);
        for k in 0..3 {
            check_range(
                &format!("budget.process.fixture_tau_min[{k}]"),
                p.fixture_tau_min[k],
                positive,
            )?;
            check_range(
                &format!("budget.process.sensor_tau_min[{k}]"),
                p.sensor_tau_min[k],
                positive,
            )?;
        }
        nonneg("air_path.pressure_defocus_um", a.pressure_defocus_um, 1e4)?;
        nonneg(
            "instrument.x_ccd_orientation_arcsec",
            i.x_ccd_orientation_arcsec,
            3600.0 * 45.0,
        )?;
        nonneg(
            "instrument.prism_pyramidal_arcsec",
            i.prism_pyramidal_arcsec,
            3600.0,
        )?;
        nonneg(
            "instrument.prism_orthogonality_arcsec",
            i.prism_orthogonality_arcsec,
            3600.0,
        )?;
        nonneg(
            "plate.pinhole_diameter_um",
            self.plate.pinhole_diameter_um,
            1e3,
        )?;
        let c = &self.chromatic;
        check_range(
            "budget.chromatic.reference_nm",
            c.reference_nm,
            Range::closed(200.0, 2000.0),
        )?;
        for (k, v) in [
            (
                "collimator_lateral_ppm_per_nm",
                c.collimator_lateral_ppm_per_nm,
            ),
            ("sensor_lateral_ppm_per_nm", c.sensor_lateral_ppm_per_nm),
            (
                "collimator_focal_shift_um_per_nm",
                c.collimator_focal_shift_um_per_nm,
            ),
            (
                "sensor_focal_shift_um_per_nm",
                c.sensor_focal_shift_um_per_nm,
            ),
        ] {
            check_range(
                &format!("budget.chromatic.{k}"),
                v,
                Range::closed(-1e3, 1e3),
            )?;
        }
        check_range("budget.process.dwell_min", p.dwell_min, positive)?;
        check_range(
            "budget.process.cycles",
            f64::from(p.cycles),
            Range::closed(0.0, 20.0),
        )?;
        nonneg(
            "plate.pinhole_position_um",
            self.plate.pinhole_position_um,
            1e3,
        )
    }
}
