//! A `sky` scene: the Hipparcos field of a pointing, drilled into the star plate, lit by the
//! rig (or by the stars themselves), seen by the star sensor.
//!
//! Geometry: a pinhole at plate (x, y) mm is seen at tan θ = (x/f_c, −y/f_c) and lands at
//! detector pixel ((W − 1)/2 + F·tan θ_x, (H − 1)/2 + F·tan θ_y), F = f_s/pitch (sensor frame
//! of [`crate::sky::attitude`]: image x right, y down; the rig's sensor looks straight down the
//! collimator, boresight on the frame's centre). The field is the collimator's, clipped to the
//! detector's. Electrons: the spectrum at the sensor (rig or star) × collimator, window and
//! lens transmission × QE × pupil area × exposure, in `sensor.bands` bands.

use serde::Serialize;

use crate::config::{Config, SkySource};
use crate::scene::TruthStar;
use crate::sky::catalog::Catalog;
use crate::sky::field::{query, FieldParams};
use crate::sky::photometry::{bands, electrons_per_band, interp, teff_from_bv, StarSpectrum};
use crate::sky::plate::{make_plate, synthetic_stars, PlateParams};

/// What the truth files record of a sky star.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SkyTruth {
    /// HIP number (the brightest, for merged pinholes).
    pub hip: u32,
    /// Catalogue Johnson V (combined for merged pinholes).
    pub v_mag: f64,
    /// B−V.
    pub b_v: f64,
    /// Black-body temperature, K.
    pub teff_k: f64,
    /// Plate x, mm.
    pub plate_x_mm: f64,
    /// Plate y, mm.
    pub plate_y_mm: f64,
    /// Field angle along the image's x, deg.
    pub field_x_deg: f64,
    /// Field angle along the image's y (down), deg.
    pub field_y_deg: f64,
    /// Band-pass filter (rig).
    pub filter: String,
    /// ND optical density (rig; 0 for the sky source).
    pub nd_od: f64,
    /// V magnitude the sensor sees (rig chain), or the catalogue V (sky).
    pub simulated_v_mag: f64,
    /// ND quantisation error, mag.
    pub quantisation_error_mag: f64,
    /// ND non-flatness error, mag.
    pub nonflat_error_mag: f64,
    /// Colour error of LED × band-pass against the star, mag.
    pub colour_error_mag: f64,
    /// Electrons the star itself would give through the same optics.
    pub star_electrons_e: f64,
    /// Electrons per band (the polychromatic PSF's weights), before the frame's jitter.
    pub band_electrons_e: Vec<f64>,
    /// HIP numbers merged into this pinhole, `;`-separated.
    pub merged_hip: String,
}

/// The stars of a validated `sky` configuration (electrons before the frame's source jitter);
/// an unreadable `csv` plate is an error naming its file and line.
pub fn build(cfg: &Config) -> crate::error::Result<Vec<TruthStar>> {
    let (p, s, r) = (&cfg.pointing, &cfg.sensor, &cfg.rig);
    let cat = Catalog::shared();
    let att = p.attitude();
    let f_px = s.focal_length_mm * 1000.0 / s.pixel_pitch_um;
    let (w, h) = (
        f64::from(cfg.frame.width_px),
        f64::from(cfg.frame.height_px),
    );
    let half_c = (r.collimator_field_deg / 2.0).to_radians();
    let (hx, hy) = (
        half_c.min((0.5 * w / f_px).atan()),
        half_c.min((0.5 * h / f_px).atan()),
    );
    let stars = match cfg.plate.synthetic() {
        None => query(
            cat,
            &att,
            &FieldParams {
                half_width_x_rad: hx,
                half_width_y_rad: hy,
                v_limit: p.v_limit,
                epoch_jyear: p.epoch_jyear,
            },
        ),
        Some(kind) => synthetic_stars(&kind, &att, r.collimator_focal_length_mm, hx, hy)?,
    };
    let plate = make_plate(
        &stars,
        &PlateParams {
            focal_length_mm: r.collimator_focal_length_mm,
            pinhole_diameter_um: r.pinhole_diameter_um,
            min_separation_mm: r.min_separation_mm,
            merge: true,
        },
    );
    let qe = s.qe();
    let rig = r.params(qe.clone());
    let band_edges = bands(s.bands);
    let area_m2 = std::f64::consts::PI * (0.5e-3 * s.aperture_diameter_mm).powi(2);
    let t = r.collimator_transmission * r.window_transmission * s.optics_transmission;
    let throughput = |l: f64| t * interp(&qe, l);
    let exposure = cfg.detector.exposure_s;
    Ok(plate
        .pinholes
        .iter()
        .enumerate()
        .map(|(i, ph)| {
            let teff = teff_from_bv(ph.b_v);
            let star = StarSpectrum::new(ph.v_mag, teff);
            let star_bands =
                electrons_per_band(|l| star.at(l), throughput, area_m2, exposure, &band_edges);
            let star_e: f64 = star_bands.iter().sum();
            let (tx, ty) = (
                ph.x_mm / r.collimator_focal_length_mm,
                -ph.y_mm / r.collimator_focal_length_mm,
            );
            let (report, band_e) = match p.source {
                SkySource::Rig => {
                    let (rep, spec) = rig.star(ph.v_mag, teff);
                    let b = electrons_per_band(spec, throughput, area_m2, exposure, &band_edges);
                    (Some(rep), b)
                }
                SkySource::Sky => (None, star_bands),
            };
            let electrons: f64 = band_e.iter().sum();
            TruthStar {
                id: i as u32 + 1,
                x_px: 0.5 * (w - 1.0) + f_px * tx,
                y_px: 0.5 * (h - 1.0) + f_px * ty,
                mag: Some(ph.v_mag),
                electrons_e: electrons,
                sigma_px: cfg.optics.psf_sigma_px,
                sky: Some(Box::new(SkyTruth {
                    hip: ph.hip,
                    v_mag: ph.v_mag,
                    b_v: ph.b_v,
                    teff_k: teff,
                    plate_x_mm: ph.x_mm,
                    plate_y_mm: ph.y_mm,
                    field_x_deg: tx.atan().to_degrees(),
                    field_y_deg: ty.atan().to_degrees(),
                    filter: report.as_ref().map_or("none".into(), |r| r.filter.clone()),
                    nd_od: report.as_ref().map_or(0.0, |r| r.nd_od),
                    simulated_v_mag: report.as_ref().map_or(ph.v_mag, |r| r.simulated_v_mag),
                    quantisation_error_mag: report
                        .as_ref()
                        .map_or(0.0, |r| r.quantisation_error_mag),
                    nonflat_error_mag: report.as_ref().map_or(0.0, |r| r.nonflat_error_mag),
                    colour_error_mag: report.as_ref().map_or(0.0, |r| r.colour_error_mag),
                    star_electrons_e: star_e,
                    band_electrons_e: band_e,
                    merged_hip: ph.merged_hip.clone(),
                })),
            }
        })
        .collect())
}

/// The stars of frame `frame`: a rig scene's electrons scaled by the source's seeded jitter.
pub fn for_frame(cfg: &Config, stars: &[TruthStar], frame: u32) -> Vec<TruthStar> {
    if cfg.scene.kind != crate::config::SceneKind::Sky || cfg.pointing.source != SkySource::Rig {
        return stars.to_vec();
    }
    let j = cfg
        .rig
        .params(cfg.sensor.qe())
        .jitter(cfg.render.seed, frame);
    stars
        .iter()
        .map(|s| {
            let mut s = s.clone();
            s.electrons_e *= j;
            if let Some(k) = s.sky.as_mut() {
                k.band_electrons_e.iter_mut().for_each(|e| *e *= j);
            }
            s
        })
        .collect()
}
