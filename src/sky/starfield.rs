//! A `sky` scene: the Hipparcos field of a pointing, drilled into the star plate, lit by the
//! rig (or by the stars themselves), seen by the star sensor.
//!
//! Geometry ([`crate::optics::geometry`]): a pinhole at plate (x, y) mm leaves the collimator
//! along the beam of its distorted field angle and lands on the pixel the star sensor's camera
//! (principal point, rotation, distortion) gives that direction. The sensor looks straight down
//! the collimator. The field is the collimator's, clipped to the detector's. Electrons: the
//! spectrum at the sensor (rig or star) × collimator, window and lens transmission × QE × pupil
//! area × exposure, in `sensor.bands` bands.

use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::optics::geometry::RigGeometry;
use crate::sky::catalog::Catalog;
use crate::sky::field_query::{query, FieldParams};
use crate::sky::photometry::{
    bands, electrons_per_band, interp, rms_wavelength_nm, teff_from_bv, StarSpectrum,
};
use crate::sky::plate::{make_plate, synthetic_stars, PlateParams, SyntheticPlate};
use crate::sky::pointing::Attitude;
use crate::sky::source_chain::RigParams;
use crate::truth::{SkyTruth, TruthStar};

/// Which source sets a sky scene's electrons.
#[derive(
    Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum SkySource {
    /// The rig: LED → sphere → band-pass → ND → pinhole → collimator (what the sensor on the
    /// rig sees).
    #[default]
    Rig,
    /// The star's own black body (what the sensor would see in orbit, through the same optics).
    Sky,
}

/// Everything a `sky` scene is made from (built by `config::build` from `[pointing]`,
/// `[plate]`, `[sensor]` and `[rig]`).
#[derive(Clone, Debug, PartialEq)]
pub struct SkySpec {
    /// The sensor's pointing.
    pub attitude: Attitude,
    /// The collimator and the star sensor's camera.
    pub geometry: RigGeometry,
    /// The collimator's full field, deg.
    pub collimator_field_deg: f64,
    /// Faintest Johnson V on the plate.
    pub v_limit: f64,
    /// Epoch of the positions, Julian years.
    pub epoch_jyear: f64,
    /// A synthetic plate instead of the catalogue's field.
    pub synthetic: Option<SyntheticPlate>,
    /// How the plate is drilled.
    pub plate: PlateParams,
    /// Whether the pinholes sit where the collimator's distortion sends beams to their stars.
    pub plate_precompensated: bool,
    /// Whose light.
    pub source: SkySource,
    /// The rig's source chain (its `qe` is the sensor's).
    pub rig: RigParams,
    /// Spectral bands over 400–1100 nm.
    pub bands: usize,
    /// The sensor's entrance pupil, mm.
    pub aperture_diameter_mm: f64,
    /// Transmission of the sensor's lens (the rig's light carries its own losses before the
    /// sensor in `rig`; a star in orbit has none).
    pub transmission: f64,
    /// The sensor's principal point offset from the frame's centre, px.
    pub principal_offset_px: [f64; 2],
}

/// What the star sensor's frame adds to a sky scene: its size, the Gaussian PSF's σ and the
/// exposure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SkyFrame {
    /// Frame width, px.
    pub width_px: u32,
    /// Frame height, px.
    pub height_px: u32,
    /// Gaussian σ of every star, px.
    pub psf_sigma_px: f64,
    /// Exposure, s.
    pub exposure_s: f64,
}

/// The stars of a `sky` scene on `frame` (electrons before the frame's source jitter); an
/// unreadable `csv` plate is an error naming its file and line.
pub fn build(sky: &SkySpec, scene: &SkyFrame) -> Result<Vec<TruthStar>> {
    let cat = Catalog::shared();
    let att = sky.attitude;
    let geo = sky.geometry;
    let (w, h) = (f64::from(scene.width_px), f64::from(scene.height_px));
    // The frame's extent in rig tangents: its edges (every 1/8) through the camera. Stars
    // outside the frame are dropped below.
    let (mut tx, mut ty): (f64, f64) = (0.0, 0.0);
    for k in 0..=8 {
        let f = f64::from(k) / 8.0;
        for (x, y) in [
            (-0.5 + f * w, -0.5),
            (-0.5 + f * w, h - 0.5),
            (-0.5, -0.5 + f * h),
            (w - 0.5, -0.5 + f * h),
        ] {
            let u = geo.camera.unit_vector(x, y);
            tx = tx.max((u[1] / u[0]).abs());
            ty = ty.max((u[2] / u[0]).abs());
        }
    }
    let half_c = (sky.collimator_field_deg / 2.0).to_radians();
    let (hx, hy) = (half_c.min(tx.atan()), half_c.min(ty.atan()));
    // The catalogue is queried with a margin: the collimator's distortion bends beams (by
    // ~1e-4 rad at the default's corners), so stars just outside the box may land on the
    // frame. (Synthetic plates are laid out over the box itself.)
    let (ex, ey) = (hx.tan(), hy.tan());
    let bend = [(ex, 0.0), (0.0, ey), (ex, ey)]
        .iter()
        .filter_map(|&(x, y)| {
            let (a, b) = geo.collimator.distortion.undistort(x, y, "").ok()?;
            Some((a - x).abs().max((b - y).abs()))
        })
        .fold(0.0, f64::max);
    let margin = 1e-3 + 1.5 * bend;
    let stars = match &sky.synthetic {
        None => query(
            cat,
            &att,
            &FieldParams {
                half_width_x_rad: half_c.min(hx + margin),
                half_width_y_rad: half_c.min(hy + margin),
                v_limit: sky.v_limit,
                epoch_jyear: sky.epoch_jyear,
            },
        ),
        Some(kind) => synthetic_stars(kind, &att, sky.plate.focal_length_mm, hx, hy)?,
    };
    let mut plate = make_plate(&stars, &sky.plate);
    // Each pinhole's direction at the epoch, from its plate position as drilled for the
    // planned attitude (x_mm = f·tan_x, y_mm = −f·tan_y), before any precompensation.
    let f_mm = sky.plate.focal_length_mm;
    let radec_deg: Vec<(f64, f64)> = plate
        .pinholes
        .iter()
        .map(|ph| {
            let u = att.unproject(ph.x_mm / f_mm, -ph.y_mm / f_mm);
            let ra = u[1].atan2(u[0]).to_degrees().rem_euclid(360.0);
            let dec = u[2].clamp(-1.0, 1.0).asin().to_degrees();
            (ra, dec)
        })
        .collect();
    if sky.plate_precompensated {
        for ph in plate.pinholes.iter_mut() {
            (ph.x_mm, ph.y_mm) = geo.collimator.precompensate(ph.x_mm, ph.y_mm);
        }
    }
    let (rig, qe) = (&sky.rig, &sky.rig.qe);
    let band_edges = bands(sky.bands);
    let area_m2 = std::f64::consts::PI * (0.5e-3 * sky.aperture_diameter_mm).powi(2);
    let t = sky.transmission;
    let throughput = |l: f64| t * interp(qe, l);
    let exposure = scene.exposure_s;
    let on_frame = |x: f64, y: f64| (-0.5..w - 0.5).contains(&x) && (-0.5..h - 0.5).contains(&y);
    let mut out = Vec::with_capacity(plate.pinholes.len());
    // Pinholes outside the collimator's field (a CSV may hold any finite position) cannot
    // reach the sensor; the distortion is only checked, and invertible, inside it.
    let reach = 1.1 * half_c.tan() * std::f64::consts::SQRT_2 * sky.plate.focal_length_mm;
    for (ph, &(ra_deg, dec_deg)) in plate.pinholes.iter().zip(&radec_deg) {
        if ph.x_mm.hypot(ph.y_mm) > reach {
            continue;
        }
        let Some(((x_px, y_px), dir)) = geo.plate_to_pixel(ph.x_mm, ph.y_mm)? else {
            continue;
        };
        if !on_frame(x_px, y_px) {
            continue;
        }
        out.push({
            let teff = teff_from_bv(ph.b_v);
            let star = StarSpectrum::new(ph.v_mag, teff);
            let star_bands =
                electrons_per_band(|l| star.at(l), throughput, area_m2, exposure, &band_edges);
            let star_e: f64 = star_bands.iter().sum();
            let (tx, ty) = (dir[1] / dir[0], dir[2] / dir[0]);
            let (report, band_e, rms_nm) = match sky.source {
                SkySource::Rig => {
                    let (rep, spec) = rig.star(ph.v_mag, teff);
                    let rms = rms_wavelength_nm(&spec, throughput);
                    let b = electrons_per_band(spec, throughput, area_m2, exposure, &band_edges);
                    (Some(rep), b, rms)
                }
                SkySource::Sky => (
                    None,
                    star_bands,
                    rms_wavelength_nm(|l| star.at(l), throughput),
                ),
            };
            let electrons: f64 = band_e.iter().sum();
            let id = out.len() as u32 + 1;
            TruthStar {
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
                    rms_wavelength_nm: rms_nm,
                    merged_hip: ph.merged_hip.clone(),
                    ra_deg,
                    dec_deg,
                    epoch_jyear: sky.epoch_jyear,
                })),
                ..TruthStar::new(
                    id,
                    x_px,
                    y_px,
                    Some(ph.v_mag),
                    electrons,
                    scene.psf_sigma_px,
                )
            }
        });
    }
    Ok(out)
}

/// The stars of frame `frame` under noise seed `seed`: a rig scene's electrons scaled by the
/// source's seeded jitter (a sky source's unchanged).
pub fn for_frame(sky: &SkySpec, seed: u64, stars: &[TruthStar], frame: u32) -> Vec<TruthStar> {
    if sky.source != SkySource::Rig {
        return stars.to_vec();
    }
    let j = sky.rig.jitter(seed, frame);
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
