//! `DetectorPipeline`, label `starplate.detector`: runs `shaders/detector.wgsl`.
//! CPU twin: `model::detector`.

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::pipeline::{fold_groups, uniform, Binding, Stage};
use crate::gpu::shaders;
use crate::types::DetectorParams;

/// Invocations per detector workgroup (one pixel pair each).
const WORKGROUP: u32 = 64;

/// The detector pass.
pub struct DetectorPipeline {
    stage: Stage,
}

impl DetectorPipeline {
    /// Compiles the stage.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let stage = Stage::new(
            ctx,
            &shaders::detector(),
            &[Uniform, StorageRead, StorageReadWrite],
        )?;
        Ok(Self { stage })
    }

    /// Records the pass over one band: `expected_e` (f32 per pixel) → `frame_adu` (u16 pairs).
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        params: &DetectorParams,
        expected_e: &wgpu::Buffer,
        frame_adu: &wgpu::Buffer,
    ) {
        let u = uniform(ctx, "starplate.detector.params", params);
        let bg = self.stage.bind(ctx, &[&u, expected_e, frame_adu]);
        let pairs = params.band_pixels.div_ceil(2);
        let groups = fold_groups(
            pairs.div_ceil(WORKGROUP),
            ctx.limits.max_compute_workgroups_per_dimension,
        );
        self.stage.dispatch(encoder, &bg, groups);
    }
}
