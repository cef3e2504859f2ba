//! `starplate optics report`: the collimator against its specification, field point by field
//! point (on +y) — wavefront PV and RMS, Strehl, the optical MTF at 38 lp/mm (no detector
//! pixel, at the collimator's focal plane) through the stop, each field's beam (DESIGN.md §1:
//! ~F/11.2), and beside it the full-aperture reading (the 232 mm element, F/4.84, the only one
//! under which the paper's "MTF > 0.8" can hold) and the MTF at the star sensor's Nyquist
//! frequency mapped to the plate (what matters for the frames), the 80 % encircled-energy
//! radius and the distortion — as JSON, CSV and PNG plots. Each field lists the Zernike terms
//! (over the stop, at the reference wavelength) its MTF was computed from.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::error::Error;
use crate::error::Result;
use crate::io::atomic::write_bytes_atomic;
use crate::io::plot::{self, Chart, Series};
use crate::optics::collimator::CollimatorOptics;
use crate::optics::psf::{self, Axis, Band};
use crate::optics::pupil;
use crate::optics::zernike;
use crate::optics::zernike::Wavefront;

/// The spatial frequency the paper specifies the MTF at: its detector's Nyquist frequency,
/// 1/(2 × 13.16 µm), lp/mm.
pub const NYQUIST_38_PER_MM: f64 = 38.0;

/// Wavelengths reported one by one, nm.
pub const REPORT_WAVELENGTHS_NM: [f64; 3] = [400.0, 650.0, 1100.0];

/// Samples across the aperture for the wavefront's PV.
const PV_SAMPLES: usize = 400;

/// MTF at 38 lp/mm per wavelength: keys "400", "650", "1100" and "poly".
pub type MtfSet = BTreeMap<String, f64>;

/// One field point of the report.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct FieldReport {
    /// Field angle, deg (on +y).
    pub field_deg: f64,
    /// Wavefront peak-to-valley, waves at the reference wavelength (632.8 nm).
    pub wavefront_pv_waves: f64,
    /// Wavefront RMS (chief-ray referenced: tilt included), waves at the reference wavelength.
    pub wavefront_rms_waves: f64,
    /// Wavefront RMS with tilt removed, waves.
    pub wavefront_rms_untilted_waves: f64,
    /// Strehl ratio at the reference wavelength (tilt removed).
    pub strehl: f64,
    /// MTF at 38 lp/mm through the stop, frequency along x (sagittal for a field on +y).
    pub mtf38_sagittal: MtfSet,
    /// MTF at 38 lp/mm through the stop, frequency along y (tangential).
    pub mtf38_tangential: MtfSet,
    /// The same through the full clear aperture (the same Zernike terms over it), sagittal.
    pub mtf38_full_aperture_sagittal: MtfSet,
    /// The same through the full clear aperture, tangential.
    pub mtf38_full_aperture_tangential: MtfSet,
    /// MTF through the stop at the sensor's Nyquist frequency on the plate, sagittal.
    pub mtf_sensor_nyquist_sagittal: MtfSet,
    /// The same, tangential.
    pub mtf_sensor_nyquist_tangential: MtfSet,
    /// The sensor's Nyquist frequency mapped to the plate, ν_s·f_s/f_c, lp/mm.
    pub sensor_nyquist_lp_per_mm_at_plate: f64,
    /// The wavefront the MTFs were computed from: [Noll j, waves at the reference wavelength],
    /// over the stop.
    pub zernike_noll_waves: Vec<[f64; 2]>,
    /// Radius around the polychromatic PSF's centroid holding 80 % of its energy, µm.
    pub ee80_radius_um: f64,
    /// Distorted image height minus f·tan θ, µm.
    pub distortion_um: f64,
}

/// One of the paper's three collimator figures against the configured collimator.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PaperClaim {
    /// What the paper claims.
    pub claim: &'static str,
    /// Its figure.
    pub paper: f64,
    /// Ours (the worst field where the claim is "over the field").
    pub ours: f64,
    /// Whether ours meets it.
    pub met: bool,
    /// Why, in words and numbers.
    pub note: String,
}

/// The paper's wavefront RMS at 8.5°, waves.
pub const PAPER_RMS_WAVES: f64 = 0.1247;
/// The paper's wavefront PV at 8.5°, waves.
pub const PAPER_PV_WAVES: f64 = 0.7874;
/// The paper's MTF at 38 lp/mm over the field.
pub const PAPER_MTF38: f64 = 0.8;

/// The whole report.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Report {
    /// The paper's PV, RMS and MTF figures against this collimator, and why all three cannot
    /// hold at once.
    pub paper_claims: Vec<PaperClaim>,
    /// One entry per field point.
    pub fields: Vec<FieldReport>,
    /// Focal length, mm.
    pub focal_length_mm: f64,
    /// The stop's diameter, mm (each field's beam).
    pub stop_diameter_mm: f64,
    /// Working F-number, at the stop.
    pub f_number: f64,
    /// The diffraction limit at 38 lp/mm of the unobstructed stop, same keys as the MTFs.
    pub diffraction_mtf38: MtfSet,
    /// The largest element's clear aperture, mm.
    pub clear_aperture_mm: f64,
    /// F-number of the full clear aperture.
    pub full_aperture_f_number: f64,
    /// The diffraction limit at 38 lp/mm of the full clear aperture.
    pub diffraction_mtf38_full_aperture: MtfSet,
    /// The polychromatic bands, [nm, weight].
    pub bands: Vec<[f64; 2]>,
    /// PSF grid: side (samples) and step (µm).
    pub psf_grid_n: usize,
    /// PSF grid step, µm.
    pub psf_step_um: f64,
}

fn key(nm: f64) -> String {
    format!("{nm:.0}")
}

/// |Σ w_b·OTF_b| / Σ w_b at `freq` along `axis`.
fn poly_mtf(o: &CollimatorOptics, w: &Wavefront, bands: &[Band], freq: f64, axis: Axis) -> f64 {
    let total: f64 = bands.iter().map(|b| b.weight).sum();
    let sum: rustfft::num_complex::Complex64 = bands
        .iter()
        .map(|b| psf::otf(&o.system, w, b.wavelength_nm, freq, axis) * b.weight)
        .sum();
    sum.norm() / total
}

fn mtf_set(o: &CollimatorOptics, w: &Wavefront, freq: f64, axis: Axis) -> MtfSet {
    let mut m: MtfSet = REPORT_WAVELENGTHS_NM
        .iter()
        .map(|&nm| (key(nm), psf::mtf(&o.system, w, nm, freq, axis)))
        .collect();
    m.insert("poly".into(), poly_mtf(o, w, &o.bands, freq, axis));
    m
}

/// `o` with its stop opened to the full clear aperture (the same wavefront terms over it).
fn full_aperture(o: &CollimatorOptics) -> CollimatorOptics {
    let mut f = o.clone();
    f.system.aperture.diameter_mm = o.clear_aperture_mm;
    f
}

/// The diffraction limit of `o` at `freq`, per report wavelength and polychromatic.
fn diffraction_set(o: &CollimatorOptics, freq: f64) -> MtfSet {
    let mut d: MtfSet = REPORT_WAVELENGTHS_NM
        .iter()
        .map(|&nm| {
            (
                key(nm),
                psf::diffraction_mtf(freq, o.system.cutoff_per_mm(nm)),
            )
        })
        .collect();
    let total: f64 = o.bands.iter().map(|b| b.weight).sum();
    d.insert(
        "poly".into(),
        o.bands
            .iter()
            .map(|b| b.weight * psf::diffraction_mtf(freq, o.system.cutoff_per_mm(b.wavelength_nm)))
            .sum::<f64>()
            / total,
    );
    d
}

/// The paper's three figures against `fields` (the widest one for PV and RMS; the worst of
/// every field, sagittal and tangential, at 650 nm for the MTF).
fn claims(fields: &[FieldReport], stop: &MtfSet, full: &MtfSet) -> Vec<PaperClaim> {
    let Some(edge) = fields
        .iter()
        .max_by(|a, b| a.field_deg.total_cmp(&b.field_deg))
    else {
        return Vec::new();
    };
    let worst = |f: fn(&FieldReport) -> [&MtfSet; 2]| {
        fields
            .iter()
            .flat_map(|r| f(r).map(|s| s["650"]))
            .fold(f64::INFINITY, f64::min)
    };
    let mtf_stop = worst(|r| [&r.mtf38_sagittal, &r.mtf38_tangential]);
    let mtf_full = worst(|r| {
        [
            &r.mtf38_full_aperture_sagittal,
            &r.mtf38_full_aperture_tangential,
        ]
    });
    // Maréchal: a wavefront of RMS σ waves scales mid-frequency contrast by about
    // exp(−(2πσ)²), so MTF > 0.8 at the full aperture's limit allows at most this σ.
    let sigma_max = (full["650"] / PAPER_MTF38).ln().max(0.0).sqrt() / std::f64::consts::TAU;
    vec![
        PaperClaim {
            claim: "wavefront PV at the widest field <= 0.7874 waves",
            paper: PAPER_PV_WAVES,
            ours: edge.wavefront_pv_waves,
            met: edge.wavefront_pv_waves <= PAPER_PV_WAVES,
            note: format!("at {}°", edge.field_deg),
        },
        PaperClaim {
            claim: "wavefront RMS at the widest field <= 0.1247 waves (tilt removed)",
            paper: PAPER_RMS_WAVES,
            ours: edge.wavefront_rms_untilted_waves,
            met: edge.wavefront_rms_untilted_waves <= PAPER_RMS_WAVES + 5e-4,
            note: format!(
                "at {}°; with tilt (chief-ray referenced) {:.4} waves",
                edge.field_deg, edge.wavefront_rms_waves
            ),
        },
        PaperClaim {
            claim: "MTF at 38 lp/mm > 0.8 over the field (650 nm), through the stop",
            paper: PAPER_MTF38,
            ours: mtf_stop,
            met: mtf_stop > PAPER_MTF38,
            note: format!(
                "each field's beam is the stop, whose diffraction limit is {:.3}: no wavefront can reach 0.8",
                stop["650"]
            ),
        },
        PaperClaim {
            claim: "MTF at 38 lp/mm > 0.8 over the field (650 nm), at the full aperture",
            paper: PAPER_MTF38,
            ours: mtf_full,
            met: mtf_full > PAPER_MTF38,
            note: format!(
                "the full aperture's diffraction limit is {:.3}; by Maréchal's exp(−(2πσ)²) it \
                 stays above 0.8 only for σ ≤ {sigma_max:.3} waves of aberration, a third of the \
                 paper's 0.1247: PV, RMS and MTF cannot all hold, unless the RMS counted the \
                 chief ray's tilt (an image shift, not a blur)",
                full["650"]
            ),
        },
    ]
}

/// Computes the report (no files). Also returns each field's polychromatic PSF.
pub fn compute(o: &CollimatorOptics) -> Result<(Report, Vec<Vec<f64>>)> {
    let mut fields = Vec::new();
    let mut psfs = Vec::new();
    let full = full_aperture(o);
    let nyquist = o.sensor_nyquist_lp_per_mm_at_plate;
    for &h in &o.report_field_deg {
        let w = o.table.on_axis_y(h);
        let (pv, rms) = pupil::wavefront_stats(&o.system.aperture, &w, PV_SAMPLES);
        let untilted = Wavefront {
            terms: w.terms.iter().copied().filter(|t| t.0 > 3).collect(),
        };
        let (_, rms_untilted) = pupil::wavefront_stats(&o.system.aperture, &untilted, PV_SAMPLES);
        let poly = psf::polychromatic(&o.system, &w, &o.bands, o.grid)?;
        fields.push(FieldReport {
            field_deg: h,
            wavefront_pv_waves: pv,
            wavefront_rms_waves: rms,
            wavefront_rms_untilted_waves: rms_untilted,
            strehl: psf::strehl(&o.system, &w, o.system.reference_wavelength_nm),
            mtf38_sagittal: mtf_set(o, &w, NYQUIST_38_PER_MM, Axis::X),
            mtf38_tangential: mtf_set(o, &w, NYQUIST_38_PER_MM, Axis::Y),
            mtf38_full_aperture_sagittal: mtf_set(&full, &w, NYQUIST_38_PER_MM, Axis::X),
            mtf38_full_aperture_tangential: mtf_set(&full, &w, NYQUIST_38_PER_MM, Axis::Y),
            mtf_sensor_nyquist_sagittal: mtf_set(o, &w, nyquist, Axis::X),
            mtf_sensor_nyquist_tangential: mtf_set(o, &w, nyquist, Axis::Y),
            sensor_nyquist_lp_per_mm_at_plate: nyquist,
            zernike_noll_waves: w.terms.iter().map(|&(j, a)| [j as f64, a]).collect(),
            ee80_radius_um: psf::encircled_radius_um(&poly, o.grid, 0.8),
            distortion_um: o.distortion.radial_um(h, o.system.focal_length_mm),
        });
        psfs.push(poly);
    }
    let diffraction = diffraction_set(o, NYQUIST_38_PER_MM);
    let full_diffraction = diffraction_set(&full, NYQUIST_38_PER_MM);
    let paper_claims = claims(&fields, &diffraction, &full_diffraction);
    Ok((
        Report {
            paper_claims,
            fields,
            focal_length_mm: o.system.focal_length_mm,
            stop_diameter_mm: o.system.aperture.diameter_mm,
            f_number: o.system.f_number(),
            diffraction_mtf38: diffraction,
            clear_aperture_mm: o.clear_aperture_mm,
            full_aperture_f_number: full.system.f_number(),
            diffraction_mtf38_full_aperture: full_diffraction,
            bands: o
                .bands
                .iter()
                .map(|b| [b.wavelength_nm, b.weight])
                .collect(),
            psf_grid_n: o.grid.n,
            psf_step_um: o.grid.step_um,
        },
        psfs,
    ))
}

/// CSV: one row per field point.
pub fn csv(r: &Report) -> String {
    let mut out = String::from(
        "field_deg,wavefront_pv_waves,wavefront_rms_waves,wavefront_rms_untilted_waves,strehl",
    );
    let keys: Vec<String> = REPORT_WAVELENGTHS_NM
        .iter()
        .map(|&nm| key(nm))
        .chain(std::iter::once("poly".into()))
        .collect();
    for dir in ["sagittal", "tangential"] {
        for k in &keys {
            out.push_str(&format!(",mtf38_{dir}_{k}"));
        }
    }
    out.push_str(",ee80_radius_um,distortion_um\n");
    for f in &r.fields {
        out.push_str(&format!(
            "{},{:.6},{:.6},{:.6},{:.6}",
            f.field_deg,
            f.wavefront_pv_waves,
            f.wavefront_rms_waves,
            f.wavefront_rms_untilted_waves,
            f.strehl
        ));
        for set in [&f.mtf38_sagittal, &f.mtf38_tangential] {
            for k in &keys {
                out.push_str(&format!(",{:.6}", set[k]));
            }
        }
        out.push_str(&format!(
            ",{:.4},{:.4}\n",
            f.ee80_radius_um, f.distortion_um
        ));
    }
    out
}

/// Writes report.json, report.csv, mtf_sagittal.png, mtf_tangential.png and wavefront.png
/// into `dir`; returns the report.
pub fn write(o: &CollimatorOptics, dir: &Path) -> Result<Report> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Io {
        path: dir.to_owned(),
        source: e,
    })?;
    let (report, psfs) = compute(o)?;
    let json = serde_json::to_string_pretty(&report).expect("the report serialises");
    write_bytes_atomic(&dir.join("report.json"), json.as_bytes())?;
    write_bytes_atomic(&dir.join("report.csv"), csv(&report).as_bytes())?;
    let max_freq = 150.0;
    let limit = psf::polychromatic(&o.system, &Wavefront::default(), &o.bands, o.grid)?;
    for (axis, name) in [(Axis::X, "sagittal"), (Axis::Y, "tangential")] {
        let thin = |curve: Vec<(f64, f64)>| -> Vec<(f64, f64)> {
            curve
                .into_iter()
                .filter(|p| p.0 <= max_freq)
                .step_by(2)
                .collect()
        };
        let mut series: Vec<Series> = report
            .fields
            .iter()
            .zip(&psfs)
            .map(|(f, p)| Series {
                label: format!("{}°", f.field_deg),
                points: thin(psf::grid_mtf(p, o.grid, axis)),
                dashed: false,
            })
            .collect();
        series.push(Series {
            label: "diffraction limit".into(),
            points: thin(psf::grid_mtf(&limit, o.grid, axis)),
            dashed: true,
        });
        series.push(Series {
            label: "0.8 at 38 lp/mm".into(),
            points: vec![(0.0, 0.8), (max_freq, 0.8)],
            dashed: true,
        });
        plot::write_chart(
            &dir.join(format!("mtf_{name}.png")),
            &Chart {
                title: format!(
                    "Collimator polychromatic MTF, {name} (bands at {:.0}–{:.0} nm, F/{:.2})",
                    o.bands[0].wavelength_nm,
                    o.bands[o.bands.len() - 1].wavelength_nm,
                    o.system.f_number()
                ),
                x_label: "spatial frequency [lp/mm]".into(),
                y_label: "MTF".into(),
                log_x: false,
                log_y: false,
                series,
            },
        )?;
    }
    if let Some(&h) = o.report_field_deg.last() {
        let w = o.table.on_axis_y(h);
        let n = 128;
        let r = o.system.aperture.radius_mm();
        let step = 2.0 * r / n as f64;
        let terms = w.compiled();
        let values: Vec<f64> = (0..n * n)
            .map(|i| {
                let (row, col) = (i / n, i % n);
                let u = (col as f64 + 0.5) * step - r;
                let v = r - (row as f64 + 0.5) * step; // +v up in the picture
                if o.system.aperture.transmits(u, v) {
                    zernike::eval_compiled(&terms, u.hypot(v) / r, v.atan2(u))
                } else {
                    f64::NAN
                }
            })
            .collect();
        plot::write_map(
            &dir.join("wavefront.png"),
            &format!(
                "Wavefront at {h}° (waves at {} nm; pupil, +y up)",
                o.system.reference_wavelength_nm
            ),
            &values,
            n,
        )?;
    }
    Ok(report)
}
