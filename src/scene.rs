//! The scene: which stars fall where on the detector, with how many electrons. v1 works in
//! detector pixels (the geometry of the collimator and the catalogue come with later stages).

use serde::{Deserialize, Serialize};

use crate::config::{Config, SceneKind};
use crate::model::rng::{draw, uniform_open01, Counter, Purpose};
use crate::model::star::{footprint, footprint_unclipped, fraction_in_frame, StarOnDetector};

/// A star with everything the truth files record.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TruthStar {
    /// 1-based star id, stable for a given configuration.
    pub id: u32,
    /// Column of the centre, px (0-based, DESIGN.md §4).
    pub x_px: f64,
    /// Row of the centre, px.
    pub y_px: f64,
    /// Magnitude, when the star was given one.
    pub mag: Option<f64>,
    /// Expected electrons of the whole star.
    pub electrons_e: f64,
    /// Gaussian PSF σ, px.
    pub sigma_px: f64,
    /// Catalogue, plate and rig truth of a `sky` scene's star.
    pub sky: Option<Box<crate::sky::scene::SkyTruth>>,
    /// What an injected error (`[inject]`) drew instead of this star, if any.
    pub injected: Option<crate::inject::Injected>,
}

impl TruthStar {
    /// The star-pass input.
    pub fn on_detector(&self) -> StarOnDetector {
        StarOnDetector {
            x_px: self.x_px,
            y_px: self.y_px,
            electrons_e: self.electrons_e,
            sigma_px: self.sigma_px,
        }
    }
}

/// Where a star lies relative to the frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Placement {
    /// Its whole ±6σ footprint is on the frame.
    Inside,
    /// Part of its footprint is on the frame.
    Partial,
    /// None of it is.
    Outside,
}

/// Where `s` lies on a `width` × `height` frame.
pub fn placement(s: &StarOnDetector, width: u32, height: u32) -> Placement {
    match footprint(s, width, height) {
        None => Placement::Outside,
        Some(c) if c == footprint_unclipped(s) => Placement::Inside,
        Some(_) => Placement::Partial,
    }
}

/// Electrons of a star of magnitude `mag`.
pub fn electrons_of_mag(cfg: &Config, mag: f64) -> f64 {
    cfg.photometry.zero_point_e_per_s * 10f64.powf(-0.4 * mag) * cfg.detector.exposure_s
}

/// Magnitude of quantile `u` of a density ∝ 10^(slope·m) on [m0, m1].
fn power_law_mag(u: f64, m0: f64, m1: f64, slope: f64) -> f64 {
    if slope.abs() < 1e-12 || m1 <= m0 {
        return m0 + u * (m1 - m0);
    }
    let (a, b) = (10f64.powf(slope * m0), 10f64.powf(slope * m1));
    (a + u * (b - a)).log10() / slope
}

/// The stars of a validated configuration (a `sky` scene's `csv` plate may fail to read).
pub fn build(cfg: &Config) -> crate::error::Result<Vec<TruthStar>> {
    let s = &cfg.scene;
    let sigma = cfg.optics.psf_sigma_px;
    Ok(match s.kind {
        SceneKind::Random => (0..s.star_count as u32)
            .map(|i| {
                let w = draw(
                    s.seed,
                    Counter {
                        index: i,
                        frame: 0,
                        purpose: Purpose::Scene,
                        draw: 0,
                    },
                );
                // Uniform over the frame's area [−½, W − ½) × [−½, H − ½).
                let x = uniform_open01(w[0]) * f64::from(cfg.frame.width_px) - 0.5;
                let y = uniform_open01(w[1]) * f64::from(cfg.frame.height_px) - 0.5;
                let mag = power_law_mag(
                    uniform_open01(w[2]),
                    s.mag_min,
                    s.mag_max,
                    s.log_count_slope_per_mag,
                );
                TruthStar {
                    id: i + 1,
                    x_px: x,
                    y_px: y,
                    mag: Some(mag),
                    electrons_e: electrons_of_mag(cfg, mag),
                    sigma_px: sigma,
                    sky: None,
                    injected: None,
                }
            })
            .collect(),
        SceneKind::List => s
            .stars
            .iter()
            .enumerate()
            .map(|(i, e)| TruthStar {
                id: i as u32 + 1,
                x_px: e.x_px,
                y_px: e.y_px,
                mag: e.mag,
                electrons_e: e
                    .electrons_e
                    .unwrap_or_else(|| electrons_of_mag(cfg, e.mag.unwrap_or(0.0))),
                sigma_px: e.sigma_px.unwrap_or(sigma),
                sky: None,
                injected: None,
            })
            .collect(),
        SceneKind::Sky => crate::sky::scene::build(cfg)?,
    })
}

/// The flux of `s` that lands on the frame, e⁻ (untruncated Gaussian).
pub fn electrons_in_frame(s: &StarOnDetector, width: u32, height: u32) -> f64 {
    s.electrons_e * fraction_in_frame(s, width, height)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn power_law_quantiles_span_the_range_and_favour_faint_stars() {
        assert!((power_law_mag(0.0, 2.0, 8.5, 0.5) - 2.0).abs() < 1e-12);
        assert!((power_law_mag(1.0, 2.0, 8.5, 0.5) - 8.5).abs() < 1e-12);
        // With 0.5 dex/mag, half the stars lie within ~0.6 mag of the faint end.
        assert!(power_law_mag(0.5, 2.0, 8.5, 0.5) > 7.8);
    }

    #[test]
    fn random_scene_is_reproducible_and_seed_dependent() {
        let mut cfg = Config::default();
        let a = build(&cfg).unwrap();
        assert_eq!(a, build(&cfg).unwrap());
        cfg.scene.seed = 2;
        assert_ne!(a, build(&cfg).unwrap());
        assert_eq!(a.len(), 300);
    }
}
