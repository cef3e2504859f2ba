//! `[optics.collimator]`, `[optics.bands]`, `[optics.psf]`: the collimator's optical model
//! (its pupil, its wavefront over the field, its distortion), the spectral bands of a
//! polychromatic PSF and the PSF grid. The focal length is `rig.collimator_focal_length_mm`.

use serde::{Deserialize, Serialize};

use crate::error::{check_range, Error, Range, Result};
use crate::optics::collimator::CollimatorOptics;
use crate::optics::distortion::Distortion;
use crate::optics::field::{self, FieldNode, FieldTable};
use crate::optics::psf;
use crate::optics::psf::{Grid, System};
use crate::optics::pupil::Aperture;
use crate::optics::zernike::Wavefront;

/// The collimator.
///
/// **The stop** (DESIGN.md §1, corrected): the sensor's entrance pupil sits at the collimator's
/// exit pupil, `exit_pupil_distance_mm` out, and each field's beam is that pupil's width
/// (`stop_diameter_mm`): ~F/11.2, not the F/4.84 of the largest element. `aperture_mm` is that
/// element's clear aperture, which must hold every field's footprint, the stop plus its
/// walk-off 2·d·tan θ at the field's corner (100 + 2·400·tan 8.46° = 219 mm ≤ 232).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CollimatorOpticsConfig {
    /// Clear aperture of the largest element, mm (the paper's 232): checked against each
    /// field's beam footprint (vignetting).
    pub aperture_mm: f64,
    /// Diameter of the stop, mm: each field's beam (the paper's sensor entrance pupil, 100 mm,
    /// which the exit pupil must exceed). The Zernike terms are normalised over it.
    pub stop_diameter_mm: f64,
    /// Distance of the exit pupil (the stop) from the collimator, mm (the paper's 400).
    pub exit_pupil_distance_mm: f64,
    /// Central obscuration diameter over the stop (0: none; the paper's is refractive).
    pub obscuration_ratio: f64,
    /// Spider vanes (0: none).
    pub spider_count: u32,
    /// Vane width, mm.
    pub spider_width_mm: f64,
    /// First vane's angle from +x, deg.
    pub spider_angle_deg: f64,
    /// Wavelength of the wavefront coefficients, nm (the paper's 632.8).
    pub reference_wavelength_nm: f64,
    /// Wavefront at field nodes on +y; empty: the default table (`optics::field::default_table`).
    pub wavefront: Vec<FieldWavefrontConfig>,
    /// Brown–Conrady distortion of plate position against f·tan θ.
    pub distortion: Distortion,
}

/// One field node of the wavefront table.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FieldWavefrontConfig {
    /// Field angle, deg.
    pub field_deg: f64,
    /// Zernike terms as [[Noll j, waves], …].
    pub zernike_noll_waves: Vec<[f64; 2]>,
}

impl Default for CollimatorOpticsConfig {
    fn default() -> Self {
        Self {
            aperture_mm: 232.0,
            stop_diameter_mm: 100.0,
            exit_pupil_distance_mm: 400.0,
            obscuration_ratio: 0.0,
            spider_count: 0,
            spider_width_mm: 0.0,
            spider_angle_deg: 0.0,
            reference_wavelength_nm: 632.8,
            wavefront: Vec::new(),
            // Ours (the paper gives no figure): k1 = −0.005 puts −18.7 µm (−0.011 %) of barrel
            // distortion at the 8.5° corner of the field.
            distortion: Distortion {
                k1: -0.005,
                ..Distortion::default()
            },
        }
    }
}

/// Spectral bands of the polychromatic PSF.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BandsConfig {
    /// Shortest wavelength, nm.
    pub min_nm: f64,
    /// Longest wavelength, nm.
    pub max_nm: f64,
    /// Number of equal-width bands, sampled at their centres.
    pub count: usize,
    /// Relative photon weight of each band. Empty (the default): the electrons of the
    /// reference spectrum (a black body of B−V 0.65) through the sensor's QE for the report's
    /// "poly" MTF, and each star's own colour in the PSF atlas (`[optics.atlas]
    /// colour_temperatures_k`). Given: every star's PSF and the report use these.
    pub weights: Vec<f64>,
}

impl Default for BandsConfig {
    fn default() -> Self {
        Self {
            min_nm: 400.0,
            max_nm: 1100.0,
            count: 16,
            weights: Vec::new(),
        }
    }
}

/// The PSF grid of the report.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PsfGridConfig {
    /// FFT side, samples (power of two, 64…4096).
    pub grid_n: usize,
    /// Focal-plane step, µm (0: Nyquist at the shortest band, λ_min·F#/2).
    pub step_um: f64,
    /// Field points of `optics report`, deg on +y.
    pub report_field_deg: Vec<f64>,
}

impl Default for PsfGridConfig {
    fn default() -> Self {
        Self {
            grid_n: 512,
            step_um: 0.0,
            report_field_deg: vec![0.0, 0.8, 1.6, 4.5, 6.0, 8.5],
        }
    }
}

/// Checks the optics tables and builds the model (`focal_length_mm` from `[rig]`).
pub fn collimator_optics(
    c: &CollimatorOpticsConfig,
    b: &BandsConfig,
    g: &PsfGridConfig,
    focal_length_mm: f64,
    field_deg: f64,
) -> Result<CollimatorOptics> {
    check_range(
        "optics.collimator.aperture_mm",
        c.aperture_mm,
        Range::open_min(0.0, 1e4),
    )?;
    check_range(
        "optics.collimator.stop_diameter_mm",
        c.stop_diameter_mm,
        Range::open_min(0.0, c.aperture_mm),
    )?;
    check_range(
        "optics.collimator.exit_pupil_distance_mm",
        c.exit_pupil_distance_mm,
        Range::closed(0.0, 1e4),
    )?;
    // Vignetting: the corner field's footprint on the largest element.
    let corner = ((0.5 * field_deg).to_radians().tan() * std::f64::consts::SQRT_2).atan();
    let footprint = c.stop_diameter_mm + 2.0 * c.exit_pupil_distance_mm * corner.tan();
    if footprint > c.aperture_mm {
        return Err(Error::Invalid {
            key: "optics.collimator.aperture_mm".into(),
            message: format!(
                "the {:.2}° corner field's beam is {footprint:.1} mm wide on the largest element \
                 (stop {} mm + 2 × {} mm × tan {:.2}°): more than its {} mm clear aperture \
                 (the field would be vignetted)",
                corner.to_degrees(),
                c.stop_diameter_mm,
                c.exit_pupil_distance_mm,
                corner.to_degrees(),
                c.aperture_mm
            ),
        });
    }
    check_range(
        "optics.collimator.obscuration_ratio",
        c.obscuration_ratio,
        Range::closed(0.0, 0.9),
    )?;
    check_range(
        "optics.collimator.spider_count",
        f64::from(c.spider_count),
        Range::closed(0.0, 12.0),
    )?;
    check_range(
        "optics.collimator.spider_width_mm",
        c.spider_width_mm,
        Range::closed(0.0, 0.2 * c.aperture_mm),
    )?;
    check_range(
        "optics.collimator.spider_angle_deg",
        c.spider_angle_deg,
        Range::closed(-360.0, 360.0),
    )?;
    check_range(
        "optics.collimator.reference_wavelength_nm",
        c.reference_wavelength_nm,
        Range::closed(200.0, 2000.0),
    )?;
    for (k, v) in [
        ("k1", c.distortion.k1),
        ("k2", c.distortion.k2),
        ("k3", c.distortion.k3),
        ("p1", c.distortion.p1),
        ("p2", c.distortion.p2),
    ] {
        check_range(
            &format!("optics.collimator.distortion.{k}"),
            v,
            Range::closed(-10.0, 10.0),
        )?;
    }
    let table = if c.wavefront.is_empty() {
        field::default_table()
    } else {
        let mut nodes = Vec::new();
        for (i, node) in c.wavefront.iter().enumerate() {
            let key = format!("optics.collimator.wavefront[{i}]");
            check_range(
                &format!("{key}.field_deg"),
                node.field_deg,
                Range::closed(0.0, 45.0),
            )?;
            let terms = parse_terms(
                &node.zernike_noll_waves,
                &format!("{key}.zernike_noll_waves"),
            )?;
            nodes.push(FieldNode {
                field_deg: node.field_deg,
                wavefront: Wavefront { terms },
            });
        }
        FieldTable::new(
            c.reference_wavelength_nm,
            nodes,
            "optics.collimator.wavefront",
        )?
    };
    check_range(
        "optics.bands.min_nm",
        b.min_nm,
        Range::closed(200.0, 2000.0),
    )?;
    check_range(
        "optics.bands.max_nm",
        b.max_nm,
        Range::closed(b.min_nm, 2000.0),
    )?;
    check_range(
        "optics.bands.count",
        b.count as f64,
        Range::closed(1.0, 256.0),
    )?;
    let mut bands = psf::flat_bands(b.min_nm, b.max_nm, b.count);
    if !b.weights.is_empty() {
        if b.weights.len() != b.count {
            return Err(Error::Invalid {
                key: "optics.bands.weights".into(),
                message: format!("has {} weights for {} bands", b.weights.len(), b.count),
            });
        }
        for (i, (band, &w)) in bands.iter_mut().zip(&b.weights).enumerate() {
            check_range(
                &format!("optics.bands.weights[{i}]"),
                w,
                Range::closed(0.0, 1e12),
            )?;
            band.weight = w;
        }
        if b.weights.iter().sum::<f64>() <= 0.0 {
            return Err(Error::Invalid {
                key: "optics.bands.weights".into(),
                message: "all weights are zero".into(),
            });
        }
    }
    let system = System {
        focal_length_mm,
        aperture: Aperture {
            diameter_mm: c.stop_diameter_mm,
            obscuration_ratio: c.obscuration_ratio,
            spider_count: c.spider_count,
            spider_width_mm: c.spider_width_mm,
            spider_angle_deg: c.spider_angle_deg,
        },
        reference_wavelength_nm: c.reference_wavelength_nm,
    };
    let step_um = if g.step_um == 0.0 {
        0.5 * b.min_nm * 1e-3 * system.f_number()
    } else {
        check_range("optics.psf.step_um", g.step_um, Range::open_min(0.0, 1e3))?;
        g.step_um
    };
    let grid = Grid {
        n: g.grid_n,
        step_um,
    };
    grid.check(&system, b.min_nm)?;
    for (i, &h) in g.report_field_deg.iter().enumerate() {
        check_range(
            &format!("optics.psf.report_field_deg[{i}]"),
            h,
            Range::closed(0.0, table.max_field_deg()),
        )?;
    }
    Ok(CollimatorOptics {
        clear_aperture_mm: c.aperture_mm,
        exit_pupil_distance_mm: c.exit_pupil_distance_mm,
        sensor_nyquist_lp_per_mm_at_plate: 0.0,
        system,
        table,
        distortion: c.distortion,
        bands,
        grid,
        report_field_deg: g.report_field_deg.clone(),
    })
}

/// Which PSF the star pass draws.
#[derive(
    Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum PsfModel {
    /// A circular Gaussian of each star's σ (`optics.psf_sigma_px`).
    #[default]
    Gaussian,
    /// The diffraction PSF atlas (`[optics.atlas]`).
    Atlas,
}

/// The PSF atlas of the star sensor looking through the collimator (`optics::atlas`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct AtlasConfig {
    /// Field nodes across the frame's width (≥ 2).
    pub nodes_x: usize,
    /// Field nodes across its height (≥ 2).
    pub nodes_y: usize,
    /// Atlas samples per pixel (4…8).
    pub oversample: usize,
    /// Footprint side, px.
    pub footprint_px: usize,
    /// FFT side of the fine grid (64…1024).
    pub grid_n: usize,
    /// The sensor lens's own wavefront as [[Noll j, waves], …] (waves at 632.8 nm).
    pub sensor_zernike_noll_waves: Vec<[f64; 2]>,
    /// Deliberate defocus, Z4 waves (star sensors spread a star over 3×3 to 5×5 px).
    pub defocus_waves: f64,
    /// Distance of the sensor's pupil from the collimator's exit pupil, mm.
    pub pupil_offset_mm: f64,
    /// Whether the collimator's wavefront is seen (false: the sensor lens alone).
    pub through_collimator: bool,
    /// Whether the star plate's pinhole (`rig.pinhole_diameter_um`, seen at d·f_s/f_c) is
    /// convolved in.
    pub pinhole: bool,
    /// The atlas's colours: black bodies of these temperatures, K (1000–100000, ascending,
    /// 1–15 of them), each weighting the bands by its electrons through the sensor's QE, and
    /// the reference spectrum (B−V 0.65) besides, which draws the stars that have no spectrum
    /// of their own (random and list scenes) from one colour. A star
    /// is drawn with the blend of the two colours around the rms wavelength of its own
    /// detected photons, so a red and a blue star get different PSFs. Our choice of default:
    /// an M star (3000 K: 777 nm through the default QE) to the blue limit of a hot black body
    /// (100000 K, nearly Rayleigh–Jeans: 600 nm), which the rig's pinholes need (a white LED
    /// behind a long-pass filter: 604–621 nm on the default plate, bluer than any star); a star
    /// beyond either end takes the end's PSF. Ignored when `[optics.bands] weights` are given: those
    /// weights are then the one colour of every star.
    pub colour_temperatures_k: Vec<f64>,
}

impl Default for AtlasConfig {
    fn default() -> Self {
        Self {
            nodes_x: 9,
            nodes_y: 9,
            oversample: 4,
            footprint_px: 12,
            grid_n: 256,
            sensor_zernike_noll_waves: Vec::new(),
            defocus_waves: 0.0,
            pupil_offset_mm: 0.0,
            through_collimator: true,
            pinhole: true,
            colour_temperatures_k: vec![3000.0, 4500.0, 6500.0, 12000.0, 100000.0],
        }
    }
}

pub(super) fn parse_terms(list: &[[f64; 2]], key: &str) -> Result<Vec<(usize, f64)>> {
    let mut terms = Vec::new();
    for (t, &[j, a]) in list.iter().enumerate() {
        let tkey = format!("{key}[{t}]");
        if j.fract() != 0.0 || !j.is_finite() || j < 1.0 {
            return Err(Error::Invalid {
                key: tkey,
                message: format!("the Noll index {j} is not a positive integer"),
            });
        }
        field::check_noll(&tkey, j as usize)?;
        check_range(&tkey, a, Range::closed(-100.0, 100.0))?;
        terms.push((j as usize, a));
    }
    Ok(terms)
}
