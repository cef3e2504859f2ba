//! [`Config::validate`]: every table's values against their valid ranges, each checked once,
//! with an error that names the key. The builders (`build.rs`) assume a validated
//! configuration; the optical chain's checks that need the built values (the collimator's
//! tables, the atlas's sampling) run in its builders, which validation calls.

use crate::error::{check_range, Error, Range, Result};

use super::{sky, Config, StarEntry, MAX_BATCH_FRAMES, MAX_SIDE_PX, MAX_SIGMA_PX, MAX_STARS};

impl Config {
    /// Checks every value against its valid range: the first error, if any.
    pub fn validate(&self) -> Result<()> {
        match self.validation_errors().into_iter().next() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Every validation error, one per independent part: the frame and detector, the defects,
    /// the optical chain (sensor and rig → collimator → geometry → atlas, each step needing
    /// the ones before it), the plate, the thermal model, the injected errors, the scene. The
    /// parts that need a valid frame and detector are skipped when those fail.
    pub fn validation_errors(&self) -> Vec<Error> {
        let mut errors = Vec::new();
        let mut keep = |r: Result<()>| {
            if let Err(e) = r {
                errors.push(e);
            }
        };
        let frame = self.validate_frame();
        let frame_ok = frame.is_ok();
        keep(frame);
        let basics = self.validate_basics();
        let basics_ok = basics.is_ok();
        keep(basics);
        keep(self.validate_defects());
        keep(self.validate_batch());
        keep(self.validate_autocollimator());
        keep(self.validate_motion());
        keep((|| {
            sky::validate(&self.pointing, &self.sensor, &self.rig)?;
            self.collimator_optics()?;
            if frame_ok {
                self.validate_geometry()?;
                self.atlas_spec()?;
            }
            Ok(())
        })());
        keep(sky::validate_plate(&self.plate));
        keep(self.thermal.validate());
        keep(self.validate_inject());
        keep(self.budget.validate());
        if frame_ok && basics_ok {
            keep(self.validate_scene());
        }
        errors
    }

    /// The frame's size.
    fn validate_frame(&self) -> Result<()> {
        let side = Range::closed(1.0, f64::from(MAX_SIDE_PX));
        check_range("frame.width_px", f64::from(self.frame.width_px), side)?;
        check_range("frame.height_px", f64::from(self.frame.height_px), side)
    }

    /// The detector, the Gaussian PSF and the photometry.
    fn validate_basics(&self) -> Result<()> {
        let d = &self.detector;
        check_range(
            "detector.exposure_s",
            d.exposure_s,
            Range::closed(1e-6, 3600.0),
        )?;
        check_range(
            "detector.gain_e_per_adu",
            d.gain_e_per_adu,
            Range::open_min(0.0, 1e4),
        )?;
        check_range(
            "detector.read_noise_e",
            d.read_noise_e,
            Range::closed(0.0, 1e4),
        )?;
        check_range("detector.bias_adu", d.bias_adu, Range::closed(0.0, 65535.0))?;
        check_range(
            "detector.bit_depth",
            f64::from(d.bit_depth),
            Range::closed(1.0, 16.0),
        )?;
        // f32 holds integers exactly up to 2^24; a full well below that keeps counts exact.
        check_range(
            "detector.full_well_e",
            d.full_well_e,
            Range::open_min(0.0, 1.6e7),
        )?;
        check_range(
            "detector.background_e_per_s",
            d.background_e_per_s,
            Range::closed(0.0, 1e9),
        )?;
        check_range(
            "detector.dark_current_e_per_s",
            d.dark_current_e_per_s,
            Range::closed(0.0, 1e7),
        )?;
        check_range(
            "detector.dark_reference_c",
            d.dark_reference_c,
            Range::closed(-150.0, 150.0),
        )?;
        check_range(
            "detector.dark_doubling_c",
            d.dark_doubling_c,
            Range::open_min(0.0, 100.0),
        )?;
        check_range(
            "detector.temperature_c",
            d.temperature_c,
            Range::closed(-150.0, 150.0),
        )?;
        check_range(
            "detector.background_e",
            (d.background_e_per_s + d.dark_current_at_temperature_e_per_s()) * d.exposure_s,
            Range::closed(0.0, 1.6e7),
        )?;
        check_range(
            "optics.psf_sigma_px",
            self.optics.psf_sigma_px,
            Range::open_min(0.0, MAX_SIGMA_PX),
        )?;
        if let Some(zp) = self.photometry.zero_point_e_per_s {
            check_range(
                "photometry.zero_point_e_per_s",
                zp,
                Range::open_min(0.0, 1e15),
            )?;
        }
        Ok(())
    }

    /// The scene, its star list and the render settings.
    fn validate_scene(&self) -> Result<()> {
        let s = &self.scene;
        check_range(
            "scene.star_count",
            s.star_count as f64,
            Range::closed(0.0, MAX_STARS as f64),
        )?;
        check_range("scene.mag_min", s.mag_min, Range::closed(-2.0, 30.0))?;
        check_range("scene.mag_max", s.mag_max, Range::closed(s.mag_min, 30.0))?;
        check_range(
            "scene.log_count_slope_per_mag",
            s.log_count_slope_per_mag,
            Range::closed(-2.0, 2.0),
        )?;
        check_range(
            "scene.stars",
            s.stars.len() as f64,
            Range::closed(0.0, MAX_STARS as f64),
        )?;
        for (i, star) in s.stars.iter().enumerate() {
            self.validate_star(i, star)?;
        }
        check_range(
            "render.frames",
            f64::from(self.render.frames),
            Range::closed(1.0, 1e7),
        )?;
        Ok(())
    }

    /// Both distortions one-to-one where they are used: the collimator's over its field
    /// (5 % margin), the sensor's over the frame (`optics::geometry`).
    fn validate_geometry(&self) -> Result<()> {
        // Both distortions map ideal tangents to the distorted side (the plate, the pixels):
        // every point of the plate's field and of the frame must have an inverse.
        let half = (0.5 * self.rig.collimator_field_deg).to_radians().tan() * 1.05;
        self.optics.collimator.distortion.check_distorted_box(
            half,
            half,
            "optics.collimator.distortion",
        )?;
        let cam = self.camera();
        let (hx, hy) = cam.frame_half_tangents(self.frame.width_px, self.frame.height_px);
        self.sensor
            .distortion
            .check_distorted_box(hx, hy, "sensor.distortion")
    }

    fn validate_defects(&self) -> Result<()> {
        let d = &self.defects;
        let frac = Range::closed(0.0, 1.0);
        check_range("defects.prnu_sigma", d.prnu_sigma, Range::closed(0.0, 0.5))?;
        check_range("defects.dsnu_sigma", d.dsnu_sigma, Range::closed(0.0, 3.0))?;
        check_range("defects.hot_pixel_fraction", d.hot_pixel_fraction, frac)?;
        check_range(
            "defects.hot_pixel_factor",
            d.hot_pixel_factor,
            Range::closed(1.0, 1e4),
        )?;
        check_range("defects.dead_pixel_fraction", d.dead_pixel_fraction, frac)?;
        check_range("defects.bad_column_fraction", d.bad_column_fraction, frac)?;
        check_range(
            "defects.column_offset_sigma_adu",
            d.column_offset_sigma_adu,
            Range::closed(0.0, 1e3),
        )?;
        check_range(
            "defects.vignetting_corner",
            d.vignetting_corner,
            Range::closed(0.0, 0.99),
        )?;
        check_range(
            "defects.adc_inl_adu",
            d.adc_inl_adu,
            Range::closed(-1e3, 1e3),
        )?;
        check_range(
            "defects.cosmic_rate_per_cm2_s",
            d.cosmic_rate_per_cm2_s,
            Range::closed(0.0, 1e4),
        )?;
        check_range(
            "defects.depletion_depth_um",
            d.depletion_depth_um,
            Range::open_min(0.0, 1e3),
        )?;
        // The GPU lists pixels above full well through its PTRS pass (means ≥ 30 e⁻).
        if self.defects.blooming && self.detector.full_well_e < 100.0 {
            return Err(Error::Invalid {
                key: "defects.blooming".into(),
                message: format!(
                    "needs detector.full_well_e ≥ 100 e⁻ (it is {})",
                    self.detector.full_well_e
                ),
            });
        }
        Ok(())
    }

    /// `[batch]`: the frame count and the drawn ranges.
    fn validate_batch(&self) -> Result<()> {
        let b = &self.batch;
        check_range(
            "batch.frames",
            f64::from(b.frames),
            Range::closed(1.0, f64::from(MAX_BATCH_FRAMES)),
        )?;
        for (k, r) in [
            ("exposure_s", b.exposure_s),
            ("temperature_c", b.temperature_c),
            ("mag_max", b.mag_max),
        ] {
            if let Some([lo, hi]) = r {
                if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                    return Err(Error::Invalid {
                        key: format!("batch.{k}"),
                        message: format!("[{lo}, {hi}] is not a finite range lo <= hi"),
                    });
                }
            }
        }
        Ok(())
    }

    /// `[autocollimator]`: the CCDs, the return and the rotations.
    fn validate_autocollimator(&self) -> Result<()> {
        let ac = &self.autocollimator;
        for (k, v) in [("width_px", ac.width_px), ("height_px", ac.height_px)] {
            if !(16..=16384).contains(&v) {
                return Err(Error::Invalid {
                    key: format!("autocollimator.{k}"),
                    message: format!("{v} is outside 16…16384"),
                });
            }
        }
        check_range(
            "autocollimator.pixel_pitch_um",
            ac.pixel_pitch_um,
            Range::open_min(0.0, 1e3),
        )?;
        check_range(
            "autocollimator.crosshair_half_length_px",
            ac.crosshair_half_length_px,
            Range::closed(0.0, 4096.0),
        )?;
        check_range(
            "autocollimator.return_electrons_e",
            ac.return_electrons_e,
            Range::closed(0.0, 1e12),
        )?;
        if let Some(sigma) = ac.psf_sigma_um {
            check_range(
                "autocollimator.psf_sigma_um",
                sigma,
                Range::open_min(0.0, 1e3),
            )?;
        }
        check_range(
            "autocollimator.prism_aperture_mm",
            ac.prism_aperture_mm,
            Range::open_min(0.0, 1e3),
        )?;
        let angles = [
            ("prism_a_arcsec", &ac.prism_a_arcsec[..]),
            ("prism_b_arcsec", &ac.prism_b_arcsec[..]),
            ("boresight_arcsec", &ac.boresight_arcsec[..]),
            ("prism_a_offset_arcsec", &ac.prism_a_offset_arcsec[..]),
            ("prism_b_offset_arcsec", &ac.prism_b_offset_arcsec[..]),
        ];
        for (k, v) in angles {
            for (i, a) in v.iter().enumerate() {
                // 3600″: the returns of a 12° collimator stay within its field far beyond this.
                check_range(
                    &format!("autocollimator.{k}[{i}]"),
                    *a,
                    Range::closed(-3600.0, 3600.0),
                )?;
            }
        }
        check_range(
            "autocollimator.xccd_separation_px",
            ac.xccd_separation_px,
            Range::closed(0.0, 16384.0),
        )
    }

    /// `[motion]`: the rates, the row time, and whether the rolling shutter can follow them.
    fn validate_motion(&self) -> Result<()> {
        for (i, w) in self.motion.attitude_rate_rad_per_s.iter().enumerate() {
            check_range(
                &format!("motion.attitude_rate_rad_per_s[{i}]"),
                *w,
                Range::closed(-1.0, 1.0),
            )?;
        }
        check_range(
            "motion.row_time_s",
            self.motion.row_time_s,
            Range::closed(0.0, 1.0),
        )?;
        // The rolling shutter's fixed point t = τ + y(t)·t_row contracts only while a star
        // crosses fewer rows than one per row time; the fastest star is at the frame's corner,
        // where a turn moves it at up to f·|ω|·(1 + (r/f)²) px/s.
        // (r is the farthest corner from the principal point; a lens's distortion changes the
        // local scale by a few per cent at most, inside the factor 2 of the 0.5 limit.)
        let m = self.motion();
        let w = m.rate_rad_per_s.iter().map(|x| x * x).sum::<f64>().sqrt();
        let c = &m.camera;
        let (fw, fh) = (
            f64::from(self.frame.width_px),
            f64::from(self.frame.height_px),
        );
        let r = (c.cx_px + 0.5)
            .max(fw - 0.5 - c.cx_px)
            .hypot((c.cy_px + 0.5).max(fh - 0.5 - c.cy_px));
        let f = c.focal_px;
        let rows_per_row_time = f * w * (1.0 + (r / f).powi(2) + r / f) * m.row_time_s;
        if rows_per_row_time >= 0.5 {
            return Err(Error::Invalid {
                key: "motion.row_time_s".into(),
                message: format!(
                    "stars would cross {rows_per_row_time:.2} rows per row time (at most 0.5): \
                     the rolling shutter could not catch them"
                ),
            });
        }
        Ok(())
    }

    fn validate_star(&self, i: usize, star: &StarEntry) -> Result<()> {
        let key = |k: &str| format!("scene.stars[{i}].{k}");
        let pos = Range::closed(-1e6, 1e6);
        check_range(&key("x_px"), star.x_px, pos)?;
        check_range(&key("y_px"), star.y_px, pos)?;
        match (star.mag, star.electrons_e) {
            (Some(m), None) => check_range(&key("mag"), m, Range::closed(-30.0, 40.0))?,
            (None, Some(e)) => check_range(&key("electrons_e"), e, Range::closed(0.0, 1e12))?,
            _ => {
                return Err(Error::Invalid {
                    key: format!("scene.stars[{i}]"),
                    message: "give exactly one of `mag` and `electrons_e`".into(),
                })
            }
        }
        if let Some(sig) = star.sigma_px {
            check_range(&key("sigma_px"), sig, Range::open_min(0.0, MAX_SIGMA_PX))?;
        }
        Ok(())
    }

    /// `[inject]`: every key's range.
    fn validate_inject(&self) -> Result<()> {
        let i = &self.inject;
        check_range(
            "inject.false_stars",
            f64::from(i.false_stars),
            Range::closed(0.0, 10_000.0),
        )?;
        check_range(
            "inject.false_star_mag[0]",
            i.false_star_mag[0],
            Range::closed(-2.0, 30.0),
        )?;
        check_range(
            "inject.false_star_mag[1]",
            i.false_star_mag[1],
            Range::closed(i.false_star_mag[0], 30.0),
        )?;
        check_range(
            "inject.false_star_sigma_factor",
            i.false_star_sigma_factor,
            Range::closed(0.1, 20.0),
        )?;
        check_range(
            "inject.missing_probability",
            i.missing_probability,
            Range::closed(0.0, 1.0),
        )?;
        check_range(
            "inject.centroid_sigma_px",
            i.centroid_sigma_px,
            Range::closed(0.0, 100.0),
        )?;
        check_range(
            "inject.brightness_sigma",
            i.brightness_sigma,
            Range::closed(0.0, 10.0),
        )?;
        check_range(
            "inject.focal_length_error",
            i.focal_length_error,
            Range::closed(-0.5, 0.5),
        )
    }
}
