//! `StarPipeline`, label `starplate.star`: runs `shaders/star.wgsl`. CPU twin: `model::star`.

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::pipeline::{uniform, Binding, Stage};
use crate::gpu::shaders;
use crate::types::StarParams;

/// The star pass.
pub struct StarPipeline {
    stage: Stage,
}

/// Buffers of one star-pass dispatch, in binding order after the uniform.
pub struct StarBuffers<'a> {
    /// `GpuStar` array.
    pub stars: &'a wgpu::Buffer,
    /// CSR tile offsets.
    pub tile_offsets: &'a wgpu::Buffer,
    /// CSR tile entries.
    pub tile_stars: &'a wgpu::Buffer,
    /// The band's expected-electron image (f32).
    pub expected_e: &'a wgpu::Buffer,
}

impl StarPipeline {
    /// Compiles the stage.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let stage = Stage::new(
            ctx,
            &shaders::star(),
            &[
                Uniform,
                StorageRead,
                StorageRead,
                StorageRead,
                StorageReadWrite,
            ],
        )?;
        Ok(Self { stage })
    }

    /// Records the pass over one band: one workgroup per tile of the band.
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        params: &StarParams,
        b: &StarBuffers,
    ) {
        let u = uniform(ctx, "starplate.star.params", params);
        let bg = self.stage.bind(
            ctx,
            &[&u, b.stars, b.tile_offsets, b.tile_stars, b.expected_e],
        );
        let tile_rows = params.band_rows.div_ceil(crate::types::TILE_PX);
        self.stage
            .dispatch(encoder, &bg, [params.tiles_x, tile_rows, 1]);
    }
}
