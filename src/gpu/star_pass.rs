//! The shape both star passes share (Gaussian: `gpu::star`; atlas: `gpu::star_atlas`), so the
//! renderer draws a band the same way whichever PSF the frame uses. Each pass owns its device
//! buffers (reused across frames, grown as needed) and keeps a one-chunk frame's stars resident
//! for all its bands.

use crate::error::{Error, Result};
use crate::frame::FrameSpec;
use crate::gpu::context::GpuContext;
use crate::gpu::plan::{Band, FramePlan};

/// Where a star pass writes a band.
#[derive(Clone, Copy)]
pub enum BandTarget<'a> {
    /// The band's f32 image (the caller cleared it before the first chunk; later chunks add).
    Buffer(&'a wgpu::Buffer),
    /// The detector's signal texture (`gpu::detector`: four pixels a texel), whose texels
    /// outside the band's active tiles the caller keeps zero: the frame's only chunk, a width
    /// that is a multiple of 4.
    Quads(&'a wgpu::TextureView),
}

/// The error of a direct write on an adapter without it (the renderer asks first).
pub fn no_quads() -> Error {
    Error::Gpu {
        frame: 0,
        message: "this adapter cannot write the signal texture from the star pass".into(),
    }
}

/// A star pass.
pub trait StarPass {
    /// Uploads what every band of the frame reads: the atlas's table, and the stars with
    /// their tile lists when they are one chunk (more chunks are uploaded band by band).
    fn prepare(&mut self, ctx: &GpuContext, spec: &FrameSpec, plan: &FramePlan) -> Result<()>;

    /// Records chunk `chunk` of the frame's stars over `band` into `encoder`, into `target`.
    fn encode_band(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        plan: &FramePlan,
        band: &Band,
        chunk: usize,
        target: BandTarget,
    ) -> Result<()>;
}
