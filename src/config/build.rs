//! The one place a configuration becomes domain values: the collimator and the star sensor's
//! camera, the detector with its defects, the motion, the scene's recipe and, all of them
//! together, the [`Rig`] of one frame configuration. Nothing below `config` reads a
//! [`Config`]; it takes what is built here.
//!
//! Every builder assumes a validated configuration ([`Config::validate`]); [`Config::rig`] also
//! checks the atlas it builds.

use crate::error::{check_range, Error, Range, Result};
use crate::gpu::shaders::FFT_SIZES;
use crate::model::detector::Detector;
use crate::model::motion::Motion;
use crate::optics::atlas::{circular, AtlasColour, AtlasSpec};
use crate::optics::collimator::CollimatorOptics;
use crate::optics::geometry::{Camera, Collimator, RigGeometry};
use crate::optics::psf::Band;
use crate::optics::zernike::Wavefront;
use crate::rig::Rig;
use crate::scene::{ListStar, Photometry, SceneSpec, Stars};
use crate::sky::photometry::{
    band_weights, black_body, interp, reference_spectrum, rms_wavelength_nm, zero_point_e_per_s,
};
use crate::sky::plate::PlateParams;
use crate::sky::starfield::SkySpec;

use super::optics::{self as optics_config, parse_terms};
use super::{Config, PsfModel, SceneKind};

impl Config {
    /// The collimator (`rig.collimator_focal_length_mm`, `optics.collimator.distortion`).
    pub fn collimator(&self) -> Collimator {
        Collimator {
            focal_length_mm: self.rig.collimator_focal_length_mm,
            distortion: self.optics.collimator.distortion,
        }
    }

    /// The star sensor's camera (`[sensor]` and the frame's size).
    pub fn camera(&self) -> Camera {
        let s = &self.sensor;
        let mut c = Camera::centred(
            s.focal_length_mm,
            s.pixel_pitch_um,
            self.frame.width_px,
            self.frame.height_px,
        );
        c.cx_px += s.principal_offset_px[0];
        c.cy_px += s.principal_offset_px[1];
        c.rotation_rad = s.rotation_deg.to_radians();
        c.distortion = s.distortion;
        c
    }

    /// The whole chain: plate → beam → pixel.
    pub fn geometry(&self) -> RigGeometry {
        RigGeometry {
            collimator: self.collimator(),
            camera: self.camera(),
        }
    }

    /// The sensor's motion during an exposure (`model::motion`): the `[motion]` table, the
    /// exposure, and the `[sensor]`'s camera.
    pub fn motion(&self) -> Motion {
        Motion {
            rate_rad_per_s: self.motion.attitude_rate_rad_per_s,
            exposure_s: self.detector.exposure_s,
            row_time_s: self.motion.row_time_s,
            camera: self.camera(),
        }
    }

    /// The detector model.
    pub fn detector(&self) -> Detector {
        let d = &self.detector;
        Detector {
            defects: self.defects,
            sky_e: d.background_e_per_s * d.exposure_s,
            dark_e: d.dark_current_at_temperature_e_per_s() * d.exposure_s,
            exposure_s: d.exposure_s,
            pixel_pitch_um: self.sensor.pixel_pitch_um,
            gain_e_per_adu: d.gain_e_per_adu,
            bias_adu: d.bias_adu,
            read_noise_e: d.read_noise_e,
            full_well_e: d.full_well_e,
            bit_depth: d.bit_depth,
            shot_noise: d.shot_noise,
            read_noise: d.read_noise,
        }
    }

    /// Magnitude → electrons of `random` and `list` stars (`[photometry]`, the exposure).
    pub fn scene_photometry(&self) -> Photometry {
        Photometry {
            zero_point_e_per_s: self.photometry.zero_point_e_per_s.unwrap_or_else(|| {
                let s = &self.sensor;
                zero_point_e_per_s(&s.qe(), s.optics_transmission, s.aperture_diameter_mm)
            }),
            exposure_s: self.detector.exposure_s,
        }
    }

    /// The recipe of a `sky` scene (`[pointing]`, `[plate]`, `[sensor]`, `[rig]`).
    pub fn sky_spec(&self) -> SkySpec {
        let (p, s, r) = (&self.pointing, &self.sensor, &self.rig);
        SkySpec {
            attitude: p.attitude(),
            geometry: self.geometry(),
            collimator_field_deg: r.collimator_field_deg,
            v_limit: p.v_limit,
            epoch_jyear: p.epoch_jyear,
            synthetic: self.plate.synthetic(),
            plate: PlateParams {
                focal_length_mm: r.collimator_focal_length_mm,
                pinhole_diameter_um: r.pinhole_diameter_um,
                min_separation_mm: r.min_separation_mm,
                merge: true,
            },
            plate_precompensated: r.plate_precompensated,
            source: p.source,
            rig: r.params(s.qe()),
            bands: s.bands,
            aperture_diameter_mm: s.aperture_diameter_mm,
            // The rig's losses before the sensor are in `rig` (once); the lens's apply to all.
            transmission: s.optics_transmission,
            principal_offset_px: s.principal_offset_px,
        }
    }

    /// The scene's recipe (`[scene]`, and for a `sky` scene [`Self::sky_spec`]).
    pub fn scene_spec(&self) -> SceneSpec {
        let s = &self.scene;
        let stars = match s.kind {
            SceneKind::Random => Stars::Random {
                seed: s.seed,
                count: s.star_count,
                mag_min: s.mag_min,
                mag_max: s.mag_max,
                log_count_slope_per_mag: s.log_count_slope_per_mag,
            },
            SceneKind::List => Stars::List(
                s.stars
                    .iter()
                    .map(|e| ListStar {
                        x_px: e.x_px,
                        y_px: e.y_px,
                        mag: e.mag,
                        electrons_e: e.electrons_e,
                        sigma_px: e.sigma_px,
                    })
                    .collect(),
            ),
            SceneKind::Sky => Stars::Sky(Box::new(self.sky_spec())),
        };
        SceneSpec {
            width_px: self.frame.width_px,
            height_px: self.frame.height_px,
            psf_sigma_px: self.optics.psf_sigma_px,
            photometry: self.scene_photometry(),
            stars,
        }
    }

    /// The rig of this frame configuration, built once: every domain value a frame's views
    /// need. The atlas's spec is checked here.
    pub fn rig(&self) -> Result<Rig> {
        let atlas = self.atlas_spec()?;
        let atlas_record = (self.optics.psf_model == PsfModel::Atlas).then(|| {
            serde_json::json!({ "model": "atlas", "atlas": self.optics.atlas, "bands": self.optics.bands })
        });
        Ok(Rig {
            seed: self.render.seed,
            exposure_s: self.detector.exposure_s,
            geometry: self.geometry(),
            detector: self.detector(),
            motion: self.motion(),
            scene: self.scene_spec(),
            inject: self.inject.clone(),
            autocollimator: self.autocollimator.clone(),
            sensor_pixel_pitch_um: self.sensor.pixel_pitch_um,
            fits_compression: self.batch.fits_compression,
            atlas,
            atlas_record,
        })
    }
}

impl Config {
    /// The atlas's colours and the reference spectrum's rms wavelength (`[optics.atlas]
    /// colour_temperatures_k`; one colour of the configured weights when `[optics.bands]
    /// weights` are given).
    fn atlas_colours(&self, bands: &[Band]) -> Result<(Vec<AtlasColour>, f64)> {
        let b = &self.optics.bands;
        if !b.weights.is_empty() {
            let total: f64 = b.weights.iter().sum();
            let ms: f64 = bands
                .iter()
                .zip(&b.weights)
                .map(|(band, w)| w * band.wavelength_nm.powi(2))
                .sum::<f64>()
                / total;
            let colour = AtlasColour {
                label: "optics.bands.weights".into(),
                rms_wavelength_nm: ms.sqrt(),
                weights: b.weights.iter().map(|w| w / total).collect(),
            };
            let rms = colour.rms_wavelength_nm;
            return Ok((vec![colour], rms));
        }
        let t = &self.optics.atlas.colour_temperatures_k;
        check_range(
            "optics.atlas.colour_temperatures_k",
            t.len() as f64,
            Range::closed(1.0, 15.0),
        )?;
        for (i, &k) in t.iter().enumerate() {
            check_range(
                &format!("optics.atlas.colour_temperatures_k[{i}]"),
                k,
                Range::closed(1000.0, 100_000.0),
            )?;
            if i > 0 && k <= t[i - 1] {
                return Err(Error::Invalid {
                    key: format!("optics.atlas.colour_temperatures_k[{i}]"),
                    message: format!("{k} K does not exceed {} K: list them ascending", t[i - 1]),
                });
            }
        }
        let qe = self.sensor_qe_fn();
        let colour = |label: String, spectrum: &dyn Fn(f64) -> f64| AtlasColour {
            label,
            rms_wavelength_nm: rms_wavelength_nm(spectrum, &qe),
            weights: band_weights(spectrum, &qe, b.min_nm, b.max_nm, b.count),
        };
        let mut colours: Vec<AtlasColour> = t
            .iter()
            .map(|&k| colour(format!("black body {k} K"), &black_body(k)))
            .collect();
        // The reference spectrum is a colour of its own: stars without a spectrum (random and
        // list scenes) are then drawn from one colour's tables, exactly, at no blending cost.
        let reference = colour(
            "the reference spectrum (B−V 0.65)".into(),
            &reference_spectrum(),
        );
        let reference_nm = reference.rms_wavelength_nm;
        if colours
            .iter()
            .all(|c| (c.rms_wavelength_nm - reference_nm).abs() > 1e-9)
        {
            colours.push(reference);
        }
        colours.sort_by(|a, b| a.rms_wavelength_nm.total_cmp(&b.rms_wavelength_nm));
        Ok((colours, reference_nm))
    }

    /// The atlas this configuration asks for (`None` for the Gaussian PSF), checked.
    pub fn atlas_spec(&self) -> Result<Option<AtlasSpec>> {
        if self.optics.psf_model != PsfModel::Atlas {
            return Ok(None);
        }
        let a = &self.optics.atlas;
        check_range(
            "optics.atlas.nodes_x",
            a.nodes_x as f64,
            Range::closed(2.0, 64.0),
        )?;
        check_range(
            "optics.atlas.nodes_y",
            a.nodes_y as f64,
            Range::closed(2.0, 64.0),
        )?;
        check_range(
            "optics.atlas.oversample",
            a.oversample as f64,
            Range::closed(4.0, 8.0),
        )?;
        check_range(
            "optics.atlas.footprint_px",
            a.footprint_px as f64,
            Range::closed(2.0, 64.0),
        )?;
        if !FFT_SIZES.contains(&(a.grid_n as u32)) {
            return Err(Error::Invalid {
                key: "optics.atlas.grid_n".into(),
                message: format!("{} is not one of {:?}", a.grid_n, FFT_SIZES),
            });
        }
        check_range(
            "optics.atlas.defocus_waves",
            a.defocus_waves,
            Range::closed(-50.0, 50.0),
        )?;
        check_range(
            "optics.atlas.pupil_offset_mm",
            a.pupil_offset_mm,
            Range::closed(-1e4, 1e4),
        )?;
        let mut own = parse_terms(
            &a.sensor_zernike_noll_waves,
            "optics.atlas.sensor_zernike_noll_waves",
        )?;
        if a.defocus_waves != 0.0 {
            own.push((4, a.defocus_waves));
        }
        let c = self.collimator_optics()?;
        if self.sensor.aperture_diameter_mm > c.system.aperture.diameter_mm {
            return Err(Error::Invalid {
                key: "sensor.aperture_diameter_mm".into(),
                message: format!(
                    "the sensor's {} mm pupil is wider than the collimator's {} mm beam",
                    self.sensor.aperture_diameter_mm, c.system.aperture.diameter_mm
                ),
            });
        }
        let (colours, reference_colour_nm) = self.atlas_colours(&c.bands)?;
        let spec = AtlasSpec {
            sensor: circular(
                self.sensor.focal_length_mm,
                self.sensor.aperture_diameter_mm,
            ),
            sensor_wavefront: Wavefront { terms: own },
            collimator: a
                .through_collimator
                .then(|| (c.table.clone(), c.system.aperture.diameter_mm)),
            pupil_offset_mm: a.pupil_offset_mm,
            bands: c.bands.clone(),
            colours,
            reference_colour_nm,
            pixel_pitch_um: self.sensor.pixel_pitch_um,
            rotation_rad: self.sensor.rotation_deg.to_radians(),
            width_px: self.frame.width_px,
            height_px: self.frame.height_px,
            nodes: [a.nodes_x, a.nodes_y],
            oversample: a.oversample,
            footprint_px: a.footprint_px,
            grid_n: a.grid_n,
            pinhole_um: if a.pinhole {
                self.rig.pinhole_diameter_um * self.sensor.focal_length_mm
                    / self.rig.collimator_focal_length_mm
            } else {
                0.0
            },
        };
        spec.fine_grid()?;
        // The corner nodes see the widest sub-aperture offset.
        spec.view(0, 0)?;
        spec.view(a.nodes_x - 1, a.nodes_y - 1)?;
        Ok(Some(spec))
    }
}

impl Config {
    /// The sensor's quantum efficiency as a function of λ, nm.
    pub fn sensor_qe_fn(&self) -> impl Fn(f64) -> f64 {
        let qe = self.sensor.qe();
        move |l| interp(&qe, l)
    }

    /// The collimator's optics (checked).
    pub fn collimator_optics(&self) -> Result<CollimatorOptics> {
        let mut c = optics_config::collimator_optics(
            &self.optics.collimator,
            &self.optics.bands,
            &self.optics.psf,
            self.rig.collimator_focal_length_mm,
            self.rig.collimator_field_deg,
        )?;
        // Without configured weights, the bands are weighted by the electrons of the reference
        // spectrum (a black body of B−V 0.65) through the sensor's QE: the report's "poly".
        if self.optics.bands.weights.is_empty() {
            let b = &self.optics.bands;
            let w = band_weights(
                reference_spectrum(),
                self.sensor_qe_fn(),
                b.min_nm,
                b.max_nm,
                b.count,
            );
            for (band, w) in c.bands.iter_mut().zip(w) {
                band.weight = w;
            }
        }
        // The sensor's Nyquist, 1/(2p) on its focal plane, is ν_s·f_s rad⁻¹, ν_s·f_s/f_c on
        // the plate.
        let s = &self.sensor;
        c.sensor_nyquist_lp_per_mm_at_plate = 1.0 / (2.0 * s.pixel_pitch_um * 1e-3)
            * s.focal_length_mm
            / self.rig.collimator_focal_length_mm;
        Ok(c)
    }
}
