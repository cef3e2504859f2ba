//! Error injection for algorithm tests (`[inject]`): what users of peer tools ask for to test
//! star identification and attitude solvers against imperfect frames. Each error changes what
//! the star sensor's frame *shows*; the truth keeps the nominal star and records what was drawn
//! instead (`injected`, `rendered_x_px`, `rendered_y_px`, `rendered_electrons_e`):
//!
//! - false stars (ghosts, reflections): `false_stars` a frame, uniform over the frame, V
//!   uniform in `false_star_mag`, PSF σ × `false_star_sigma_factor` (reflections are
//!   defocused; through the PSF atlas they take the atlas's PSF instead); truth rows of kind
//!   `false`, ids after the real stars';
//! - missing stars: each star is left out of the frame with probability `missing_probability`
//!   (kind `missing`: 0 electrons drawn at its nominal place);
//! - position and brightness errors: each drawn star moves by N(0, `centroid_sigma_px`²) per
//!   axis and its electrons scale by max(0, 1 + N(0, `brightness_sigma`²)) (kind `perturbed`);
//! - a wrong focal length: the frame is drawn with f·(1 + `focal_length_error`), i.e. every
//!   star's offset from the principal point scaled by 1 + e (exact for the camera of
//!   `optics::geometry`: its distortion acts on normalised coordinates before f), while the
//!   truth, the WCS and the headers keep the nominal f.
//!
//! Every draw comes from Philox keyed by the render seed, the frame and the star id
//! ([`Purpose::Inject`], [`Purpose::Ghost`]): a frame's errors are reproducible on their own.

use serde::{Deserialize, Serialize};

use crate::model::rng::{draw, normals, uniform_open01, Counter, Purpose};
use crate::optics::geometry::Camera;
use crate::scene::SceneSpec;
use crate::truth::{Injected, InjectedKind, TruthStar};

/// `[inject]`: the errors drawn into the star sensor's frames (all off by default).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct InjectConfig {
    /// False stars a frame.
    pub false_stars: u32,
    /// Their V range [lo, hi].
    pub false_star_mag: [f64; 2],
    /// Their PSF σ over the scene's.
    pub false_star_sigma_factor: f64,
    /// Probability that a star is left out of the frame.
    pub missing_probability: f64,
    /// Per-axis rms of a drawn star's position error, px.
    pub centroid_sigma_px: f64,
    /// Rms of a drawn star's relative brightness error.
    pub brightness_sigma: f64,
    /// Relative error of the focal length the frame is drawn with.
    pub focal_length_error: f64,
}

impl Default for InjectConfig {
    fn default() -> Self {
        Self {
            false_stars: 0,
            false_star_mag: [5.0, 7.0],
            false_star_sigma_factor: 1.5,
            missing_probability: 0.0,
            centroid_sigma_px: 0.0,
            brightness_sigma: 0.0,
            focal_length_error: 0.0,
        }
    }
}

impl InjectConfig {
    /// Whether any error is asked for.
    pub fn is_active(&self) -> bool {
        self.false_stars > 0
            || self.missing_probability > 0.0
            || self.centroid_sigma_px > 0.0
            || self.brightness_sigma > 0.0
            || self.focal_length_error != 0.0
    }
}

/// The truth (nominal stars, each with what was drawn of it, then the false stars) and the
/// stars to draw, for frame `frame` under noise seed `seed`, of a scene seen through `cam`.
/// Without active errors: the stars, twice.
pub fn apply(
    p: &InjectConfig,
    scene: &SceneSpec,
    cam: &Camera,
    seed: u64,
    stars: &[TruthStar],
    frame: u32,
) -> (Vec<TruthStar>, Vec<TruthStar>) {
    if !p.is_active() {
        return (stars.to_vec(), stars.to_vec());
    }
    let scale = 1.0 + p.focal_length_error;
    let mut truth = Vec::with_capacity(stars.len() + p.false_stars as usize);
    let mut drawn = Vec::with_capacity(stars.len() + p.false_stars as usize);
    for s in stars {
        let c = |d: u32| {
            Counter::new(Purpose::Inject, s.id)
                .with_frame(frame)
                .with_draw(d)
        };
        let (a, b) = (draw(seed, c(0)), draw(seed, c(1)));
        let (dx, dy) = normals(a[1], a[2]);
        let (dm, _) = normals(a[3], b[0]);
        let mut t = s.clone();
        let missing = uniform_open01(a[0]) < p.missing_probability;
        if missing {
            t.injected = Some(Injected {
                kind: InjectedKind::Missing,
                rendered_x_px: s.x_px,
                rendered_y_px: s.y_px,
                rendered_electrons_e: 0.0,
            });
        } else {
            let mut d = s.clone();
            d.x_px = cam.cx_px + scale * (s.x_px - cam.cx_px) + p.centroid_sigma_px * dx;
            d.y_px = cam.cy_px + scale * (s.y_px - cam.cy_px) + p.centroid_sigma_px * dy;
            d.electrons_e = s.electrons_e * (1.0 + p.brightness_sigma * dm).max(0.0);
            // Only a star the frame shows otherwise is marked.
            let changed = d.x_px != s.x_px || d.y_px != s.y_px || d.electrons_e != s.electrons_e;
            t.injected = changed.then_some(Injected {
                kind: InjectedKind::Perturbed,
                rendered_x_px: d.x_px,
                rendered_y_px: d.y_px,
                rendered_electrons_e: d.electrons_e,
            });
            drawn.push(d);
        }
        truth.push(t);
    }
    let first_id = stars.iter().map(|s| s.id).max().unwrap_or(0) + 1;
    let (w, h) = (f64::from(scene.width_px), f64::from(scene.height_px));
    for k in 0..p.false_stars {
        let u = draw(seed, Counter::new(Purpose::Ghost, k).with_frame(frame));
        let mag = p.false_star_mag[0]
            + (p.false_star_mag[1] - p.false_star_mag[0]) * uniform_open01(u[2]);
        let ghost = TruthStar::new(
            first_id + k,
            uniform_open01(u[0]) * w - 0.5,
            uniform_open01(u[1]) * h - 0.5,
            Some(mag),
            scene.photometry.electrons_of_mag(mag),
            scene.psf_sigma_px * p.false_star_sigma_factor,
        );
        let mut t = ghost.clone();
        t.injected = Some(Injected {
            kind: InjectedKind::False,
            rendered_x_px: ghost.x_px,
            rendered_y_px: ghost.y_px,
            rendered_electrons_e: ghost.electrons_e,
        });
        truth.push(t);
        drawn.push(ghost);
    }
    (truth, drawn)
}
