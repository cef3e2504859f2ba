//! The only code that uses wgpu: device creation, one struct per pipeline, buffers, readback.
//! Each pipeline has a CPU twin in [`crate::model`] with the same inputs.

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
