//! Configuration of the sky scene: the pointing, the star sensor and the rig's source chain.

use serde::{Deserialize, Serialize};

use crate::decouple::thermal::{Rates, ThermalModel};
use crate::error::Error;
use crate::error::{check_range, Range, Result};
use crate::optics::distortion::Distortion;
use crate::sky::photometry::DEFAULT_QE;
use crate::sky::plate::SyntheticPlate;
use crate::sky::pointing::Attitude;
use crate::sky::source_chain::RigParams;
pub use crate::sky::starfield::SkySource;

/// Where the rig's reference magnitude is measured.
#[derive(
    Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ReferencePlane {
    /// At the sensor's pupil, behind the collimator and the window.
    #[default]
    Sensor,
    /// At the star plate, before them.
    Plate,
}

/// Where a `sky` scene's plate comes from.
#[derive(
    Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum PlateKind {
    /// The Hipparcos field of the pointing.
    #[default]
    Sky,
    /// One star on the axis (`v_mag`, `b_v`).
    Single,
    /// `grid_n` × `grid_n` stars over the field.
    Grid,
    /// `count` stars uniform over the field, V from a power law.
    Random,
    /// A CSV of `x_mm`, `y_mm`, `v_mag` [, `b_v`, `hip`] (`csv_path`).
    Csv,
}

/// The plate of a `sky` scene.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PlateConfig {
    /// `sky`, `single`, `grid`, `random` or `csv`.
    pub kind: PlateKind,
    /// V of `single` and `grid` stars.
    pub v_mag: f64,
    /// B−V of synthetic stars (and of CSV rows without one).
    pub b_v: f64,
    /// Stars per side of a `grid`.
    pub grid_n: usize,
    /// Stars of a `random` plate.
    pub count: usize,
    /// Brightest V of a `random` plate.
    pub v_min: f64,
    /// Faintest V of a `random` plate.
    pub v_max: f64,
    /// d log10 N / dV of a `random` plate.
    pub log_count_slope_per_mag: f64,
    /// Seed of a `random` plate.
    pub seed: u64,
    /// The CSV of a `csv` plate.
    pub csv_path: Option<std::path::PathBuf>,
}

impl Default for PlateConfig {
    fn default() -> Self {
        Self {
            kind: PlateKind::Sky,
            v_mag: 4.0,
            b_v: 0.65,
            grid_n: 5,
            count: 100,
            v_min: 2.0,
            v_max: 6.5,
            log_count_slope_per_mag: 0.5,
            seed: 1,
            csv_path: None,
        }
    }
}

impl PlateConfig {
    /// The synthetic plate, `None` for `sky`.
    pub fn synthetic(&self) -> Option<SyntheticPlate> {
        Some(match self.kind {
            PlateKind::Sky => return None,
            PlateKind::Single => SyntheticPlate::Single {
                v_mag: self.v_mag,
                b_v: self.b_v,
            },
            PlateKind::Grid => SyntheticPlate::Grid {
                n: self.grid_n,
                v_mag: self.v_mag,
                b_v: self.b_v,
            },
            PlateKind::Random => SyntheticPlate::Random {
                count: self.count,
                v_min: self.v_min,
                v_max: self.v_max,
                slope: self.log_count_slope_per_mag,
                b_v: self.b_v,
                seed: self.seed,
            },
            PlateKind::Csv => SyntheticPlate::Csv(self.csv_path.clone().unwrap_or_default()),
        })
    }
}

/// The pointing of a `sky` scene.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PointingConfig {
    /// Boresight right ascension, deg.
    pub ra_deg: f64,
    /// Boresight declination, deg.
    pub dec_deg: f64,
    /// Roll: the image's up from north through east, deg.
    pub roll_deg: f64,
    /// Faintest Johnson V on the plate.
    pub v_limit: f64,
    /// Epoch of the positions, Julian years.
    pub epoch_jyear: f64,
    /// `rig` or `sky`.
    pub source: SkySource,
    /// The attitude as `q_sensor_from_icrs`, scalar first [q0, q1, q2, q3]; when given it
    /// replaces `ra_deg`, `dec_deg` and `roll_deg`.
    pub quaternion: Option<[f64; 4]>,
}

impl PointingConfig {
    /// The pointing as an attitude: the quaternion when given, else RA, Dec and roll.
    pub fn attitude(&self) -> Attitude {
        match self.quaternion {
            Some(q) => Attitude::from_quaternion(q),
            None => Attitude::from_ra_dec_roll(
                self.ra_deg.to_radians(),
                self.dec_deg.to_radians(),
                self.roll_deg.to_radians(),
            ),
        }
    }
}

impl Default for PointingConfig {
    /// Orion's belt (a field of bright, colourful stars with close pairs), V ≤ 6.5, J2026.9.
    fn default() -> Self {
        Self {
            ra_deg: 84.0,
            dec_deg: -1.0,
            roll_deg: 0.0,
            v_limit: 6.5,
            epoch_jyear: 2026.9,
            source: SkySource::Rig,
            quaternion: None,
        }
    }
}

/// The star sensor's optics.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Focal length, mm.
    pub focal_length_mm: f64,
    /// Pixel pitch, µm.
    pub pixel_pitch_um: f64,
    /// Entrance-pupil diameter, mm.
    pub aperture_diameter_mm: f64,
    /// Transmission of the sensor's lens.
    pub optics_transmission: f64,
    /// Spectral bands over 400–1100 nm (the polychromatic PSF's weights).
    pub bands: usize,
    /// Quantum efficiency as [[nm, QE], …] (default: a front-illuminated CCD,
    /// `sky::photometry::DEFAULT_QE`).
    pub qe_table: Option<Vec<[f64; 2]>>,
    /// Principal point minus the frame's centre ((W − 1)/2, (H − 1)/2), [column, row] px.
    pub principal_offset_px: [f64; 2],
    /// The detector's rotation about the boresight, deg (from +Y towards +Z).
    pub rotation_deg: f64,
    /// The lens's Brown–Conrady distortion (`optics::geometry`; zero: none).
    pub distortion: Distortion,
}

impl Default for SensorConfig {
    /// A 2048 × 2048, 5.5-µm CMOS star tracker whose 12.0° field matches the collimator's
    /// (f = 1024 px · 5.5 µm / tan 6° = 53.6 mm), f/1.8 (30 mm pupil), lens 85 % (our
    /// assumptions).
    fn default() -> Self {
        Self {
            focal_length_mm: 53.6,
            pixel_pitch_um: 5.5,
            aperture_diameter_mm: 30.0,
            optics_transmission: 0.85,
            bands: 10,
            qe_table: None,
            principal_offset_px: [0.0, 0.0],
            rotation_deg: 0.0,
            distortion: Distortion::default(),
        }
    }
}

/// The rig.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RigConfig {
    /// Collimator focal length, mm (the paper's 1122.5).
    pub collimator_focal_length_mm: f64,
    /// Collimator field, deg (square; the paper's 12).
    pub collimator_field_deg: f64,
    /// Collimator transmission (applied to the rig's light only when `reference_v_mag` is
    /// measured at the plate; a `sky` source, in orbit, sees no collimator).
    pub collimator_transmission: f64,
    /// Vacuum-tank window transmission (likewise).
    pub window_transmission: f64,
    /// V magnitude of a pinhole with a clear filter, no ND, 100 % PWM, where
    /// `reference_measured_at` says.
    pub reference_v_mag: f64,
    /// Where `reference_v_mag` is measured: `sensor` (behind the collimator and the window, so
    /// neither is applied again) or `plate` (both applied once).
    pub reference_measured_at: ReferencePlane,
    /// PWM duty cycle.
    pub pwm_duty: f64,
    /// ND stock step, OD.
    pub nd_step_od: f64,
    /// ND non-flatness: OD(λ) = OD·(1 + k·(λ − 550 nm)/1000 nm).
    pub nd_slope_per_1000nm: f64,
    /// Source instability, relative rms per frame (the paper's 2 %).
    pub instability: f64,
    /// Pinhole diameter, µm.
    pub pinhole_diameter_um: f64,
    /// Closest pinhole separation, mm (closer stars are merged).
    pub min_separation_mm: f64,
    /// Whether the plate maker moved each pinhole by the collimator's distortion
    /// (`optics.collimator.distortion`) so that its beam leaves along its star. false: the
    /// pinholes sit at f·tan θ and the distortion deflects the beams (the truth records it).
    pub plate_precompensated: bool,
    /// LED relative photon spectrum as [[nm, value], …] (default: `sky::source_chain::white_led`).
    pub led_table: Option<Vec<[f64; 2]>>,
}

impl Default for RigConfig {
    fn default() -> Self {
        let r = RigParams::default();
        Self {
            collimator_focal_length_mm: 1122.5,
            collimator_field_deg: 12.0,
            collimator_transmission: 0.9,
            window_transmission: 0.92,
            reference_v_mag: r.reference_v_mag,
            reference_measured_at: ReferencePlane::Sensor,
            pwm_duty: r.pwm_duty,
            nd_step_od: r.nd_step_od,
            nd_slope_per_1000nm: r.nd_slope_per_1000nm,
            instability: r.instability,
            pinhole_diameter_um: 25.0,
            min_separation_mm: 0.25,
            plate_precompensated: false,
            led_table: None,
        }
    }
}

/// A [[x, y], …] table as pairs.
pub fn table(t: &[[f64; 2]]) -> Vec<(f64, f64)> {
    t.iter().map(|p| (p[0], p[1])).collect()
}

impl SensorConfig {
    /// The QE table in use.
    pub fn qe(&self) -> Vec<(f64, f64)> {
        self.qe_table
            .as_deref()
            .map_or_else(|| DEFAULT_QE.to_vec(), table)
    }
}

impl RigConfig {
    /// The source chain's parameters, with the sensor's QE for the colour match.
    pub fn params(&self, qe: Vec<(f64, f64)>) -> RigParams {
        let d = RigParams::default();
        RigParams {
            led: self.led_table.as_deref().map_or(d.led.clone(), table),
            qe,
            reference_v_mag: self.reference_v_mag,
            transmission_to_sensor: match self.reference_measured_at {
                ReferencePlane::Sensor => 1.0,
                ReferencePlane::Plate => self.collimator_transmission * self.window_transmission,
            },
            pwm_duty: self.pwm_duty,
            nd_step_od: self.nd_step_od,
            nd_slope_per_1000nm: self.nd_slope_per_1000nm,
            instability: self.instability,
            ..d
        }
    }
}

/// Checks the plate section.
pub fn validate_plate(p: &PlateConfig) -> Result<()> {
    check_range("plate.v_mag", p.v_mag, Range::closed(-2.0, 20.0))?;
    check_range("plate.b_v", p.b_v, Range::closed(-0.5, 3.0))?;
    check_range("plate.grid_n", p.grid_n as f64, Range::closed(1.0, 400.0))?;
    check_range("plate.count", p.count as f64, Range::closed(0.0, 200_000.0))?;
    check_range("plate.v_min", p.v_min, Range::closed(-2.0, 20.0))?;
    check_range("plate.v_max", p.v_max, Range::closed(p.v_min, 20.0))?;
    check_range(
        "plate.log_count_slope_per_mag",
        p.log_count_slope_per_mag,
        Range::closed(-2.0, 2.0),
    )?;
    if p.kind == PlateKind::Csv && p.csv_path.is_none() {
        return Err(Error::Invalid {
            key: "plate.csv_path".into(),
            message: "a `csv` plate needs its file".into(),
        });
    }
    Ok(())
}

/// Checks the sky sections.
pub fn validate(p: &PointingConfig, s: &SensorConfig, r: &RigConfig) -> Result<()> {
    check_range("pointing.ra_deg", p.ra_deg, Range::closed(0.0, 360.0))?;
    check_range("pointing.dec_deg", p.dec_deg, Range::closed(-90.0, 90.0))?;
    check_range(
        "pointing.roll_deg",
        p.roll_deg,
        Range::closed(-360.0, 360.0),
    )?;
    check_range("pointing.v_limit", p.v_limit, Range::closed(-2.0, 8.5))?;
    check_range(
        "pointing.epoch_jyear",
        p.epoch_jyear,
        Range::closed(1900.0, 2100.0),
    )?;
    check_range(
        "sensor.focal_length_mm",
        s.focal_length_mm,
        Range::open_min(0.0, 1e4),
    )?;
    check_range(
        "sensor.pixel_pitch_um",
        s.pixel_pitch_um,
        Range::open_min(0.0, 1e3),
    )?;
    check_range(
        "sensor.aperture_diameter_mm",
        s.aperture_diameter_mm,
        Range::open_min(0.0, 1e3),
    )?;
    check_range(
        "sensor.optics_transmission",
        s.optics_transmission,
        Range::open_min(0.0, 1.0),
    )?;
    check_range("sensor.bands", s.bands as f64, Range::closed(1.0, 700.0))?;
    check_range(
        "sensor.rotation_deg",
        s.rotation_deg,
        Range::closed(-360.0, 360.0),
    )?;
    for (i, v) in s.principal_offset_px.iter().enumerate() {
        check_range(
            &format!("sensor.principal_offset_px[{i}]"),
            *v,
            Range::closed(-1e4, 1e4),
        )?;
    }
    let d = &s.distortion;
    for (k, v) in [
        ("k1", d.k1),
        ("k2", d.k2),
        ("k3", d.k3),
        ("p1", d.p1),
        ("p2", d.p2),
    ] {
        check_range(
            &format!("sensor.distortion.{k}"),
            v,
            Range::closed(-10.0, 10.0),
        )?;
    }
    check_range(
        "rig.collimator_focal_length_mm",
        r.collimator_focal_length_mm,
        Range::open_min(0.0, 1e5),
    )?;
    check_range(
        "rig.collimator_field_deg",
        r.collimator_field_deg,
        Range::open_min(0.0, 60.0),
    )?;
    check_range(
        "rig.collimator_transmission",
        r.collimator_transmission,
        Range::open_min(0.0, 1.0),
    )?;
    check_range(
        "rig.window_transmission",
        r.window_transmission,
        Range::open_min(0.0, 1.0),
    )?;
    check_range(
        "rig.reference_v_mag",
        r.reference_v_mag,
        Range::closed(-10.0, 10.0),
    )?;
    check_range("rig.pwm_duty", r.pwm_duty, Range::open_min(0.0, 1.0))?;
    check_range("rig.nd_step_od", r.nd_step_od, Range::open_min(0.0, 1.0))?;
    check_range(
        "rig.nd_slope_per_1000nm",
        r.nd_slope_per_1000nm,
        Range::closed(-1.0, 1.0),
    )?;
    check_range("rig.instability", r.instability, Range::closed(0.0, 0.5))?;
    check_range(
        "rig.pinhole_diameter_um",
        r.pinhole_diameter_um,
        Range::open_min(0.0, 1e4),
    )?;
    check_range(
        "rig.min_separation_mm",
        r.min_separation_mm,
        Range::closed(0.0, 100.0),
    )?;
    if let Some(q) = p.quaternion {
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        check_range("pointing.quaternion (norm)", n, Range::closed(1e-6, 1e6))?;
    }
    for (key, t, max) in [
        ("sensor.qe_table", &s.qe_table, 1.0),
        ("rig.led_table", &r.led_table, 1e30),
    ] {
        if let Some(t) = t {
            check_table(key, t, max)?;
        }
    }
    Ok(())
}

/// A spectral table: at least two rows, wavelengths increasing within 200–2000 nm, values in
/// [0, `max`].
fn check_table(key: &str, t: &[[f64; 2]], max: f64) -> Result<()> {
    let bad = |m: String| Error::Invalid {
        key: key.into(),
        message: m,
    };
    if t.len() < 2 {
        return Err(bad("needs at least two [nm, value] rows".into()));
    }
    for (i, p) in t.iter().enumerate() {
        check_range(
            &format!("{key}[{i}][0]"),
            p[0],
            Range::closed(200.0, 2000.0),
        )?;
        check_range(&format!("{key}[{i}][1]"), p[1], Range::closed(0.0, max))?;
        if i > 0 && p[0] <= t[i - 1][0] {
            return Err(bad(format!("row {i}: wavelengths must increase")));
        }
    }
    Ok(())
}

/// The campaign's thermal model (″/°C per axis X, Y, Z, below and above `t_ref_c`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ThermalConfig {
    /// Reference temperature, °C.
    pub t_ref_c: f64,
    /// Fixture deformation m below T_ref (default: Table 2 mounting, −25…20 °C).
    pub fixture_low: [f64; 3],
    /// … above T_ref (Table 2 mounting, 20…60 °C).
    pub fixture_high: [f64; 3],
    /// Flange relative to the fixture, s, below T_ref (Table 2 flange − mounting).
    pub flange_low: [f64; 3],
    /// … above T_ref.
    pub flange_high: [f64; 3],
    /// The sensor's boresight relative to its flange, b, below T_ref (default: Table 2's
    /// "ideal" row, its Y sign flipped, minus flange − mounting, so that s⊗b drifts at it).
    pub boresight_low: [f64; 3],
    /// … above T_ref.
    pub boresight_high: [f64; 3],
    /// M, mechanical → measurement frame (eq. 8), rows.
    pub measurement_matrix: [[f64; 3]; 3],
}

impl Default for ThermalConfig {
    fn default() -> Self {
        let t = ThermalModel::default();
        Self {
            t_ref_c: t.t_ref_c,
            fixture_low: t.fixture.low,
            fixture_high: t.fixture.high,
            flange_low: t.flange.low,
            flange_high: t.flange.high,
            boresight_low: t.boresight.low,
            boresight_high: t.boresight.high,
            measurement_matrix: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        }
    }
}

impl ThermalConfig {
    /// The model.
    pub fn model(&self) -> ThermalModel {
        ThermalModel {
            t_ref_c: self.t_ref_c,
            fixture: Rates {
                low: self.fixture_low,
                high: self.fixture_high,
            },
            flange: Rates {
                low: self.flange_low,
                high: self.flange_high,
            },
            boresight: Rates {
                low: self.boresight_low,
                high: self.boresight_high,
            },
        }
    }

    /// Checks the section.
    pub fn validate(&self) -> Result<()> {
        check_range(
            "thermal.t_ref_c",
            self.t_ref_c,
            Range::closed(-100.0, 150.0),
        )?;
        let rates = [
            ("fixture_low", self.fixture_low),
            ("fixture_high", self.fixture_high),
            ("flange_low", self.flange_low),
            ("flange_high", self.flange_high),
            ("boresight_low", self.boresight_low),
            ("boresight_high", self.boresight_high),
        ];
        for (k, v) in rates {
            for (i, r) in v.iter().enumerate() {
                check_range(
                    &format!("thermal.{k}[{i}]"),
                    *r,
                    Range::closed(-100.0, 100.0),
                )?;
            }
        }
        for (i, row) in self.measurement_matrix.iter().enumerate() {
            for (j, m) in row.iter().enumerate() {
                check_range(
                    &format!("thermal.measurement_matrix[{i}][{j}]"),
                    *m,
                    Range::closed(-10.0, 10.0),
                )?;
            }
        }
        Ok(())
    }
}
