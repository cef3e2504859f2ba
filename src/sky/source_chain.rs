//! The rig's source chain: LED → integrating sphere → band-pass filter (the star's colour) →
//! ND filter (its magnitude) → star-plate pinhole → collimator → sensor.
//!
//! The sphere makes the pinholes a uniform, Lambertian source whose brightness scales the
//! LED's spectrum; we fold LED power, sphere throughput and pinhole area into one number, the
//! **reference magnitude**: the V magnitude a pinhole shows with a clear filter, no ND and
//! 100 % PWM, measured at the sensor (behind the collimator and the window) or at the plate
//! (`rig.reference_measured_at`; then [`RigParams::transmission_to_sensor`], collimator ×
//! window, is applied once). For each star the chain then
//!
//! 1. picks, from a stock of band-pass filters, the one whose LED × filter spectrum has the
//!    sensor colour (blue-to-red electron ratio, 400–600 nm vs 600–1100 nm, through the
//!    sensor's QE) closest to the star's black body: the residual is the **colour error**, mag;
//! 2. sets the ND from **instrumental magnitudes**, so that the pinhole gives the sensor the
//!    electrons the star would: OD = 0.4·(m_inst,star − m_inst,src), m_inst = −2.5·log10 ∫ N·QE dλ
//!    over 400–1100 nm of the star's spectrum and of the filtered source at the sensor (the
//!    lens's flat transmission cancels). Setting it from Johnson V instead, a G star (V 5,
//!    B−V 0.65) behind the default chain got 22 % fewer electrons than the real star. The OD is
//!    quantised to the stock's step (default 0.1): the **quantisation error** is
//!    (OD_q − OD)/0.4 mag, instrumental;
//! 3. applies the ND's spectral non-flatness, OD(λ) = OD_q·(1 + k·(λ − 550 nm)/1000 nm): the
//!    **non-flatness error** is the instrumental magnitude change it causes;
//! 4. scales by the PWM duty cycle, and per frame by a seeded multiplicative jitter of
//!    the source's instability (default 2 % rms, the paper's figure).

use crate::model::rng::{draw, normals, Counter, Purpose};
use crate::sky::photometry::{
    instrumental_mag, integrate_nm, interp, v_band_average, StarSpectrum, DEFAULT_QE,
    V0_PHOTON_FLUX_550,
};

/// A band-pass filter of the stock: a smooth edge or window, transmission 0–1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BandPass {
    /// No filter.
    Clear,
    /// Long-pass with a logistic edge at `cut_nm` (10–90 % over ~4.4·`width_nm`).
    LongPass {
        /// Half-transmission wavelength, nm.
        cut_nm: f64,
        /// Edge scale, nm.
        width_nm: f64,
    },
    /// Short-pass, the mirror of the long-pass.
    ShortPass {
        /// Half-transmission wavelength, nm.
        cut_nm: f64,
        /// Edge scale, nm.
        width_nm: f64,
    },
}

impl BandPass {
    /// Transmission at `l` nm (the filter's peak transmission, 0.9, included).
    pub fn at(&self, l: f64) -> f64 {
        match *self {
            Self::Clear => 1.0,
            Self::LongPass { cut_nm, width_nm } => 0.9 / (1.0 + (-(l - cut_nm) / width_nm).exp()),
            Self::ShortPass { cut_nm, width_nm } => 0.9 / (1.0 + ((l - cut_nm) / width_nm).exp()),
        }
    }

    /// A short name for reports.
    pub fn name(&self) -> String {
        match *self {
            Self::Clear => "clear".into(),
            Self::LongPass { cut_nm, .. } => format!("LP{cut_nm:.0}"),
            Self::ShortPass { cut_nm, .. } => format!("SP{cut_nm:.0}"),
        }
    }
}

/// The rig's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct RigParams {
    /// LED relative photon spectrum, (nm, value).
    pub led: Vec<(f64, f64)>,
    /// V magnitude of a pinhole with a clear filter, no ND, 100 % PWM.
    pub reference_v_mag: f64,
    /// PWM duty cycle, (0, 1].
    pub pwm_duty: f64,
    /// The ND stock's OD step.
    pub nd_step_od: f64,
    /// The largest OD available.
    pub nd_max_od: f64,
    /// ND non-flatness k: OD(λ) = OD·(1 + k·(λ − 550)/1000).
    pub nd_slope_per_1000nm: f64,
    /// Band-pass filter stock.
    pub filters: Vec<BandPass>,
    /// Source instability, relative rms per frame.
    pub instability: f64,
    /// The sensor's QE, (nm, QE), for the colour match and the instrumental magnitudes.
    pub qe: Vec<(f64, f64)>,
    /// What the source's light passes between where `reference_v_mag` is defined and the
    /// sensor: 1 when it is measured at the sensor, collimator × window when at the plate.
    pub transmission_to_sensor: f64,
}

/// A white phosphor LED (our default, a typical cool-white shape): a blue die line at 450 nm
/// (σ 10 nm) and the phosphor's broad band at 560 nm (σ 55 nm), in photon units, sampled
/// every 10 nm over 400–1100 nm.
pub fn white_led() -> Vec<(f64, f64)> {
    (0..=70)
        .map(|i| {
            let l = 400.0 + 10.0 * f64::from(i);
            let g = |c: f64, s: f64| (-0.5 * ((l - c) / s).powi(2)).exp();
            (l, 0.45 * g(450.0, 10.0) + g(560.0, 55.0))
        })
        .collect()
}

impl Default for RigParams {
    fn default() -> Self {
        let lp = |c| BandPass::LongPass {
            cut_nm: c,
            width_nm: 12.0,
        };
        let sp = |c| BandPass::ShortPass {
            cut_nm: c,
            width_nm: 12.0,
        };
        Self {
            led: white_led(),
            reference_v_mag: -1.0,
            pwm_duty: 1.0,
            nd_step_od: 0.1,
            nd_max_od: 8.0,
            nd_slope_per_1000nm: -0.1,
            filters: vec![
                BandPass::Clear,
                lp(470.0),
                lp(500.0),
                lp(530.0),
                lp(560.0),
                lp(590.0),
                sp(520.0),
                sp(560.0),
                sp(600.0),
            ],
            instability: 0.02,
            qe: DEFAULT_QE.to_vec(),
            transmission_to_sensor: 1.0,
        }
    }
}

/// What the chain did for one star.
#[derive(Clone, Debug, PartialEq)]
pub struct RigStar {
    /// Band-pass filter chosen.
    pub filter: String,
    /// ND optical density used (quantised).
    pub nd_od: f64,
    /// V magnitude the sensor sees (before the per-frame jitter).
    pub simulated_v_mag: f64,
    /// OD quantisation error, mag.
    pub quantisation_error_mag: f64,
    /// ND non-flatness error, mag.
    pub nonflat_error_mag: f64,
    /// Colour error (rig − star, blue-to-red sensor colour), mag.
    pub colour_error_mag: f64,
    /// The star was brighter than the unattenuated source could make it.
    pub too_bright: bool,
}

fn sensor_colour(qe_table: &[(f64, f64)], spectrum: &dyn Fn(f64) -> f64) -> f64 {
    let qe = |l: f64| interp(qe_table, l);
    let blue = integrate_nm(400.0, 600.0, |l| spectrum(l) * qe(l));
    let red = integrate_nm(600.0, 1100.0, |l| spectrum(l) * qe(l));
    -2.5 * (blue / red).log10()
}

impl RigParams {
    /// LED photon flux density (photons s⁻¹ m⁻² nm⁻¹ at the sensor) with a clear filter, no
    /// ND, full duty: the LED shape scaled to `reference_v_mag`, times the transmission from
    /// where that is defined to the sensor.
    fn source(&self) -> impl Fn(f64) -> f64 + '_ {
        let unit = v_band_average(|l| interp(&self.led, l));
        let scale = V0_PHOTON_FLUX_550 * 10f64.powf(-0.4 * self.reference_v_mag) / unit
            * self.transmission_to_sensor;
        move |l| scale * interp(&self.led, l)
    }

    /// The chain for a star of V `v_mag` and temperature `teff_k`; returns the report and the
    /// photon spectrum at the sensor (photons s⁻¹ m⁻² nm⁻¹).
    pub fn star(&self, v_mag: f64, teff_k: f64) -> (RigStar, impl Fn(f64) -> f64 + '_) {
        let src = self.source();
        let star = StarSpectrum::new(v_mag, teff_k);
        let c_star = sensor_colour(&self.qe, &|l| star.at(l));
        let (filter, c_rig) = self
            .filters
            .iter()
            .map(|f| (*f, sensor_colour(&self.qe, &|l| src(l) * f.at(l))))
            .min_by(|a, b| (a.1 - c_star).abs().total_cmp(&(b.1 - c_star).abs()))
            .unwrap_or((BandPass::Clear, sensor_colour(&self.qe, &|l| src(l))));
        let duty = self.pwm_duty;
        let slope = self.nd_slope_per_1000nm;
        let through = move |l: f64, od: f64, k: f64| {
            src(l) * filter.at(l) * duty * 10f64.powf(-od * (1.0 + k * (l - 550.0) / 1000.0))
        };
        // The ND from the sensor's own band: the pinhole's electrons equal the star's.
        let m_star = instrumental_mag(|l| star.at(l), &self.qe);
        let m_src = instrumental_mag(|l| through(l, 0.0, 0.0), &self.qe);
        let od = 0.4 * (m_star - m_src);
        let too_bright = od < 0.0;
        let od_q = ((od / self.nd_step_od).round() * self.nd_step_od).clamp(0.0, self.nd_max_od);
        let m_flat = m_src + od_q / 0.4;
        let m_sim = instrumental_mag(|l| through(l, od_q, slope), &self.qe);
        let v_sim =
            -2.5 * (v_band_average(|l| through(l, od_q, slope)) / V0_PHOTON_FLUX_550).log10();
        let report = RigStar {
            filter: filter.name(),
            nd_od: od_q,
            simulated_v_mag: v_sim,
            quantisation_error_mag: m_flat - m_star,
            nonflat_error_mag: m_sim - m_flat,
            colour_error_mag: c_rig - c_star,
            too_bright,
        };
        let spectrum = move |l: f64| through(l, od_q, slope);
        (report, spectrum)
    }

    /// The source's multiplicative factor in frame `frame` (1 + instability·N(0, 1), Box–Muller
    /// on the Philox words of (seed, frame, source purpose)).
    pub fn jitter(&self, seed: u64, frame: u32) -> f64 {
        let r = draw(seed, Counter::new(Purpose::Source, 0).with_frame(frame));
        let (z, _) = normals(r[0], r[1]);
        (1.0 + self.instability * z).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sky::photometry::teff_from_bv;

    #[test]
    fn nd_quantisation_and_flatness_errors_are_bounded_and_reported() {
        let rig = RigParams {
            nd_slope_per_1000nm: 0.0,
            ..Default::default()
        };
        for v in [2.0, 3.33, 5.07, 6.49] {
            let teff = teff_from_bv(0.6);
            let (r, spectrum) = rig.star(v, teff);
            // A 0.1 OD step is 0.25 mag: quantisation within ±0.125 mag.
            assert!(r.quantisation_error_mag.abs() <= 0.125 + 1e-9, "{r:?}");
            // The pinhole's electrons are the star's, up to the reported quantisation.
            let star = StarSpectrum::new(v, teff);
            let m_star = instrumental_mag(|l| star.at(l), &rig.qe);
            let m_pin = instrumental_mag(&spectrum, &rig.qe);
            assert!(
                (m_pin - m_star - r.quantisation_error_mag).abs() < 1e-9,
                "{r:?}"
            );
            assert!(r.nonflat_error_mag.abs() < 1e-12, "{r:?}");
        }
        // A sloped ND changes the V-band attenuation: the report says by how much.
        let (r, _) = RigParams::default().star(5.0, teff_from_bv(0.6));
        assert!(
            r.nonflat_error_mag.abs() > 1e-4 && r.nonflat_error_mag.abs() < 0.05,
            "{r:?}"
        );
    }

    #[test]
    fn the_nd_reproduces_the_stars_electrons_not_its_johnson_v() {
        // A G star (V 5, B−V 0.65) through a fine ND stock: the pinhole gives the sensor the
        // star's electrons (the old V-matched ND gave 22 % fewer: the LED has no near
        // infrared, where the sensor still counts).
        let rig = RigParams {
            nd_step_od: 1e-9,
            nd_slope_per_1000nm: 0.0,
            ..Default::default()
        };
        let teff = teff_from_bv(0.65);
        let (r, spectrum) = rig.star(5.0, teff);
        let star = StarSpectrum::new(5.0, teff);
        let e = |f: &dyn Fn(f64) -> f64| integrate_nm(400.0, 1100.0, |l| f(l) * interp(&rig.qe, l));
        let ratio = e(&spectrum) / e(&|l| star.at(l));
        assert!((ratio - 1.0).abs() < 1e-6, "{ratio} {r:?}");
        // …while its Johnson V is not the star's: the ND does not match V.
        assert!((r.simulated_v_mag - 5.0).abs() > 0.05, "{r:?}");
    }

    #[test]
    fn the_chosen_filter_beats_clear_and_redder_stars_cut_more_blue() {
        let rig = RigParams::default();
        let clear = RigParams {
            filters: vec![BandPass::Clear],
            ..Default::default()
        };
        let cut = |f: &str| {
            f.strip_prefix("LP")
                .and_then(|c| c.parse::<f64>().ok())
                .unwrap_or(0.0)
        };
        let mut last_cut = 0.0;
        for bv in [-0.1, 0.3, 0.8, 1.5] {
            let (r, _) = rig.star(4.0, teff_from_bv(bv));
            let (c, _) = clear.star(4.0, teff_from_bv(bv));
            assert!(
                r.colour_error_mag.abs() <= c.colour_error_mag.abs() + 1e-12,
                "{r:?} vs {c:?}"
            );
            // The white LED is bluer, in the sensor's 400–600 / 600–1100 nm colour, than even
            // hot black bodies (it has no near-infrared): redder stars need longer cut-ons.
            assert!(cut(&r.filter) >= last_cut, "B−V {bv}: {r:?}");
            last_cut = cut(&r.filter);
        }
    }

    #[test]
    fn jitter_is_seeded_with_the_stated_spread() {
        let rig = RigParams::default();
        assert_eq!(rig.jitter(1, 5), rig.jitter(1, 5));
        let n = 4000;
        let v: Vec<f64> = (0..n).map(|f| rig.jitter(9, f)).collect();
        let mean = v.iter().sum::<f64>() / f64::from(n);
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / f64::from(n)).sqrt();
        // 4000 draws: the sd's standard error is 0.02/√8000 = 2.2e-4; 5σ is 1.1e-3.
        assert!((sd - 0.02).abs() < 1.2e-3, "sd {sd}");
        assert!(
            (mean - 1.0).abs() < 5.0 * 0.02 / f64::from(n).sqrt(),
            "mean {mean}"
        );
    }
}
