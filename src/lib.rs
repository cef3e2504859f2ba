//! # starplate
//!
//! Synthetic star-sensor CCD frames for the ground rig that calibrates a star sensor's thermal
//! drift (Gao et al., Chinese Journal of Lasers 46(10) 1004004, 2019), rendered on the GPU with
//! wgpu + WGSL compute and checked against an f64 CPU reference.
//!
//! ## The pipeline
//! [`config`] parses and validates a run and builds the domain's values once per frame
//! configuration ([`rig::Rig`]: camera, collimator, detector, motion, the scene's recipe);
//! nothing below it reads the configuration. Then:
//!
//! scene ([`scene`], [`sky`]: stars on the detector, from a pointing through the star plate and
//! the rig's photometry) → injected errors ([`inject`], when asked) → motion ([`model::motion`]:
//! a moving star becomes sub-stars along its path) → **star pass** (a Gaussian PSF integrated exactly over each pixel,
//! `shaders/star.wgsl` ↔ [`model::star`]; or the diffraction PSF atlas, `shaders/star_atlas.wgsl`
//! ↔ [`optics::atlas`], whose PSFs `shaders/psf.wgsl` and `shaders/fft.wgsl` compute) → **sensor
//! terms** (response, defects, cosmic rays, blooming: `shaders/sensor.wgsl` ↔ [`model::sensor`])
//! → **detector pass** (background, Poisson shot noise, full well, read noise, gain, bias, ADC:
//! `shaders/detector.wgsl` ↔ [`model::detector`]) → readback → writers ([`io`]: FITS, PNG16,
//! EXR, NPY, truth CSV/JSON). [`render::Renderer`] picks the GPU ([`gpu`], which plans each
//! frame on the host first: [`gpu::plan`]) or the CPU reference; [`views`] draws the rig's
//! three views from one truth. Downstream, [`centroid`] measures the frames (CPU), [`attitude`]
//! solves Wahba's problem and [`decouple`] removes the fixture's deformation; [`benchmark`],
//! [`campaign`], [`batch`] and [`budget`] (the Monte Carlo error budget over campaigns) sit on
//! top. Imports flow one way, from the applications through
//! `config` to the domain (`tests/architecture.rs` checks it).
//!
//! ## Example: render a frame and centroid it
//! The CPU reference runs anywhere; [`render::BackendChoice::Auto`] takes a GPU when there is
//! one, with the same result within the tolerances `tests/` state.
//! ```
//! use starplate::config::Config;
//! use starplate::frame::{FrameSpec, RenderOptions};
//! use starplate::render::{BackendChoice, Renderer};
//!
//! let toml = "[frame]\nwidth_px = 128\nheight_px = 128\n\
//!             [scene]\nkind = \"random\"\nstar_count = 6\nmag_max = 6.0\n";
//! let cfg = Config::from_toml(toml, std::path::Path::new("example.toml"))?;
//! let stars = starplate::scene::build(&cfg.scene_spec())?;
//! let on_detector: Vec<_> = stars.iter().map(|s| s.on_detector()).collect();
//! let (mut renderer, _warning) = Renderer::open(BackendChoice::Cpu)?;
//! let spec = FrameSpec {
//!     psf_atlas: None,
//!     width_px: 128,
//!     height_px: 128,
//!     stars: &on_detector,
//!     detector: cfg.detector(),
//!     seed: cfg.render.seed,
//!     frame: 0,
//! };
//! let frame = renderer.render(&spec, &RenderOptions::default())?;
//! let image = starplate::centroid::image::Image::new(128, 128, &frame.adu)?;
//! let found = starplate::centroid::centroid_frame(&image, &Default::default(), None)?;
//! // Every detection sits on a star of the truth.
//! assert!(!found.stars.is_empty());
//! for c in &found.stars {
//!     assert!(stars.iter().any(|s| (s.x_px - c.x).hypot(s.y_px - c.y) < 0.5));
//! }
//! # Ok::<(), starplate::error::Error>(())
//! ```
//!
//! ## Conventions (DESIGN.md §4, tested in `tests/conventions.rs`)
//! | what | convention |
//! |---|---|
//! | pixel coordinates | 0-based; pixel (i, j) covers [i−½, i+½) × [j−½, j+½); x = column, y = row |
//! | FITS | 1-based: FITS pixel = starplate pixel + 1 (written as `PIXOFFS` in the header) |
//! | angles | radians in code, arcseconds in reports |
//! | sensor frame | +X boresight, +Y image right (columns), +Z image down (rows) |
//! | quaternions | scalar first, Hamilton; `q_sensor_from_icrs` maps ICRS components to sensor components |
//! | star plate | mm, as seen from the collimator: x right, y up; x = f·tan θ_x, y = −f·tan θ_y |
//! | units | in field names: `exposure_s`, `gain_e_per_adu`, `read_noise_e`, `sigma_px` |
//! | random draws | Philox4x32-10 keyed by the seed, counter (element, frame, purpose, draw) |
//! | image layout | row-major, row 0 first (FITS and PNG rows are written in that order) |

pub mod attitude;
pub mod batch;
pub mod benchmark;
pub mod budget;
pub mod campaign;
pub mod centroid;
pub mod config;
pub mod decouple;
pub mod error;
pub mod frame;
pub mod gpu;
pub mod inject;
pub mod io;
pub mod model;
pub mod optics;
pub mod render;
pub mod rig;
pub mod scene;
pub mod sky;
pub mod text;
pub mod tiling;
pub mod truth;
pub mod types;
pub mod views;

pub use error::{Error, Result};

/// This build's identity: the crate's version and a digest of its sources, shaders and assets
/// (`build.rs`). What is cached on disk (budget trials, PSF atlases) is keyed by it, so a
/// changed code never reuses a stale result.
pub const BUILD_ID: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    "+",
    env!("STARPLATE_SOURCE_DIGEST")
);
