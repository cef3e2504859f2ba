//! The shape both star passes share (Gaussian: `gpu::star`; atlas: `gpu::star_atlas`), so the
//! renderer draws a band the same way whichever PSF the frame uses. Each pass owns its device
//! buffers (reused across frames, grown as needed) and keeps a one-chunk frame's stars resident
//! for all its bands.

use crate::error::Result;
use crate::frame::FrameSpec;
use crate::gpu::context::GpuContext;
use crate::gpu::plan::{Band, FramePlan};

/// A star pass.
pub trait StarPass {
    /// Uploads what every band of the frame reads: the atlas's table, and the stars with
    /// their tile lists when they are one chunk (more chunks are uploaded band by band).
    fn prepare(&mut self, ctx: &GpuContext, spec: &FrameSpec, plan: &FramePlan) -> Result<()>;

    /// Records chunk `chunk` of the frame's stars over `band` into `encoder`, into the band's
    /// image `expected_e` (the caller cleared it before the first chunk; later chunks add).
    fn encode_band(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        plan: &FramePlan,
        band: &Band,
        chunk: usize,
        expected_e: &wgpu::Buffer,
    ) -> Result<()>;
}
