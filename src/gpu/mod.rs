//! The only code that uses wgpu: device creation, one struct per pipeline, buffers, readback.
//! Each pipeline has a CPU twin in f64 with the same inputs: the frame's passes (`star`,
//! `star_atlas`'s star pass, `detector`, the sensor terms) in [`crate::model`] (the atlas star
//! pass's is `optics::atlas::render_expected`), the PSF stages (`psf`: pupils, FFTs, the
//! polychromatic sums) in [`crate::optics::psf`] and `optics::atlas` (see `model`'s list).

pub mod context;
pub mod detector;
pub mod pipeline;
pub mod plan;
pub mod psf;
pub mod renderer;
pub mod shaders;
pub mod star;
pub mod star_atlas;
pub mod star_pass;

pub use context::{GpuBackend, GpuContext};
pub use renderer::GpuRenderer;
