//! `StarPipeline`, label `starplate.star`: runs `shaders/star.wgsl`. CPU twin: `model::star`.

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::pipeline::{uniform, Binding, Stage};
use crate::gpu::shaders;
use crate::types::StarParams;

/// The star pass.
pub struct StarPipeline {
    stage: Stage,
    /// Entry point `accumulate`: later chunks add to the band.
    accumulate: Stage,
}

/// Buffers of one star-pass dispatch, in binding order after the uniform.
pub struct StarBuffers<'a> {
    /// `GpuStar` array.
    pub stars: &'a wgpu::Buffer,
    /// CSR tile offsets, then the active tiles (`TileBins::active`).
    pub tile_offsets: &'a wgpu::Buffer,
    /// CSR tile entries.
    pub tile_stars: &'a wgpu::Buffer,
    /// The band's expected-electron image (f32).
    pub expected_e: &'a wgpu::Buffer,
}

impl StarPipeline {
    /// Compiles the two entry points.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let bindings = [
            Uniform,
            StorageRead,
            StorageRead,
            StorageRead,
            StorageReadWrite,
        ];
        let src = shaders::star();
        Ok(Self {
            stage: Stage::new(ctx, &src, &bindings)?,
            accumulate: Stage::with_entry(ctx, &src, &bindings, "accumulate")?,
        })
    }

    /// Records the pass over one band: one workgroup per active tile of the band
    /// (`params.active_count` of them; none records nothing).
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        params: &StarParams,
        b: &StarBuffers,
    ) {
        let stage = if params.accumulate != 0 {
            &self.accumulate
        } else {
            &self.stage
        };
        let u = uniform(ctx, "starplate.star.params", params);
        let bg = stage.bind(
            ctx,
            &[&u, b.stars, b.tile_offsets, b.tile_stars, b.expected_e],
        );
        if params.active_count == 0 {
            return;
        }
        let groups = crate::gpu::pipeline::fold_groups(
            params.active_count,
            ctx.limits.max_compute_workgroups_per_dimension,
        );
        stage.dispatch(encoder, &bg, groups);
    }
}
