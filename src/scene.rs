//! The scene: which stars fall where on the detector, with how many electrons, from a
//! [`SceneSpec`] that the configuration builds (`config::build`): a random field, a list, or
//! the sky through the rig ([`crate::sky::starfield`]).

use crate::error::Result;
use crate::model::rng::{draw, uniform_open01, Counter, Purpose};
use crate::sky::starfield;
use crate::sky::starfield::{SkyFrame, SkySpec};
use crate::truth::TruthStar;

/// Magnitude → electrons of the `random` and `list` scenes: zero point × 10^(−0.4·mag) ×
/// exposure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Photometry {
    /// Electrons per second collected from a magnitude-0 star.
    pub zero_point_e_per_s: f64,
    /// Exposure, s.
    pub exposure_s: f64,
}

impl Photometry {
    /// Electrons of a star of magnitude `mag`.
    pub fn electrons_of_mag(&self, mag: f64) -> f64 {
        self.zero_point_e_per_s * 10f64.powf(-0.4 * mag) * self.exposure_s
    }
}

/// One star of a `list` scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ListStar {
    /// Column, px (0-based, DESIGN.md §4).
    pub x_px: f64,
    /// Row, px.
    pub y_px: f64,
    /// Its magnitude, if given one.
    pub mag: Option<f64>,
    /// Its electrons, if given them instead of a magnitude.
    pub electrons_e: Option<f64>,
    /// Its own PSF σ, px (else the scene's).
    pub sigma_px: Option<f64>,
}

/// Where a scene's stars come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Stars {
    /// Uniform positions over the frame, magnitudes from a power law.
    Random {
        /// Seed of the positions and magnitudes.
        seed: u64,
        /// Stars.
        count: usize,
        /// Brightest magnitude.
        mag_min: f64,
        /// Faintest magnitude.
        mag_max: f64,
        /// d log10 N / d mag.
        log_count_slope_per_mag: f64,
    },
    /// A list.
    List(Vec<ListStar>),
    /// A sky field through the rig.
    Sky(Box<SkySpec>),
}

/// Everything that makes a scene's stars.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneSpec {
    /// Frame width, px.
    pub width_px: u32,
    /// Frame height, px.
    pub height_px: u32,
    /// Gaussian σ of every star without its own, px.
    pub psf_sigma_px: f64,
    /// Magnitude → electrons of random and list stars.
    pub photometry: Photometry,
    /// The stars.
    pub stars: Stars,
}

impl SceneSpec {
    /// The sky scene's recipe, if this is one.
    pub fn sky(&self) -> Option<&SkySpec> {
        match &self.stars {
            Stars::Sky(s) => Some(s),
            _ => None,
        }
    }
}

/// Magnitude of quantile `u` of a density ∝ 10^(slope·m) on [m0, m1].
fn power_law_mag(u: f64, m0: f64, m1: f64, slope: f64) -> f64 {
    if slope.abs() < 1e-12 || m1 <= m0 {
        return m0 + u * (m1 - m0);
    }
    let (a, b) = (10f64.powf(slope * m0), 10f64.powf(slope * m1));
    (a + u * (b - a)).log10() / slope
}

/// The stars of a scene (a `sky` scene's `csv` plate may fail to read).
pub fn build(spec: &SceneSpec) -> Result<Vec<TruthStar>> {
    let sigma = spec.psf_sigma_px;
    let ph = spec.photometry;
    Ok(match &spec.stars {
        &Stars::Random {
            seed,
            count,
            mag_min,
            mag_max,
            log_count_slope_per_mag,
        } => (0..count as u32)
            .map(|i| {
                let w = draw(seed, Counter::new(Purpose::Scene, i));
                // Uniform over the frame's area [−½, W − ½) × [−½, H − ½).
                let x = uniform_open01(w[0]) * f64::from(spec.width_px) - 0.5;
                let y = uniform_open01(w[1]) * f64::from(spec.height_px) - 0.5;
                let mag = power_law_mag(
                    uniform_open01(w[2]),
                    mag_min,
                    mag_max,
                    log_count_slope_per_mag,
                );
                TruthStar::new(i + 1, x, y, Some(mag), ph.electrons_of_mag(mag), sigma)
            })
            .collect(),
        Stars::List(list) => list
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let electrons = e
                    .electrons_e
                    .unwrap_or_else(|| ph.electrons_of_mag(e.mag.unwrap_or(0.0)));
                let sigma = e.sigma_px.unwrap_or(sigma);
                TruthStar::new(i as u32 + 1, e.x_px, e.y_px, e.mag, electrons, sigma)
            })
            .collect(),
        Stars::Sky(sky) => {
            let frame = SkyFrame {
                width_px: spec.width_px,
                height_px: spec.height_px,
                psf_sigma_px: sigma,
                exposure_s: ph.exposure_s,
            };
            starfield::build(sky, &frame)?
        }
    })
}

/// The stars of frame `frame` under noise seed `seed`: a rig scene's electrons scaled by the
/// source's seeded jitter; other scenes' stars unchanged.
pub fn for_frame(spec: &SceneSpec, seed: u64, stars: &[TruthStar], frame: u32) -> Vec<TruthStar> {
    match spec.sky() {
        Some(sky) => starfield::for_frame(sky, seed, stars, frame),
        None => stars.to_vec(),
    }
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

    fn random(seed: u64) -> SceneSpec {
        SceneSpec {
            width_px: 2048,
            height_px: 2048,
            psf_sigma_px: 1.0,
            photometry: Photometry {
                zero_point_e_per_s: 1.2e8,
                exposure_s: 0.1,
            },
            stars: Stars::Random {
                seed,
                count: 300,
                mag_min: 2.0,
                mag_max: 8.5,
                log_count_slope_per_mag: 0.5,
            },
        }
    }

    #[test]
    fn random_scene_is_reproducible_and_seed_dependent() {
        let a = build(&random(1)).unwrap();
        assert_eq!(a, build(&random(1)).unwrap());
        assert_ne!(a, build(&random(2)).unwrap());
        assert_eq!(a.len(), 300);
    }
}
