//! `StarPipeline`, label `starplate.star`: runs `shaders/star.wgsl`. CPU twin: `model::star`.

use crate::error::Result;
use crate::frame::FrameSpec;
use crate::gpu::context::GpuContext;
use crate::gpu::pipeline;
use crate::gpu::pipeline::{uniform, Binding, GrowBuffer, Stage};
use crate::gpu::plan::{Band, FramePlan, StarChunks};
use crate::gpu::shaders;
use crate::gpu::star_pass::{no_quads, BandTarget, StarPass};
use crate::tiling::TileBins;
use crate::types::{GpuStar, StarParams};

/// The star pass, with the buffers of the chunk it last uploaded.
pub struct StarPipeline {
    stage: Stage,
    /// Entry point `accumulate`: later chunks add to the band.
    accumulate: Stage,
    /// Entry points `main_quads` (the only chunk, into the detector's signal texture) and
    /// `zero_quads` (zeros over listed tiles of that texture), where the adapter allows
    /// (`GpuContext::signal_storage`).
    quads: Option<(Stage, Stage)>,
    zero_tiles: GrowBuffer,
    stars: GrowBuffer,
    tile_offsets: GrowBuffer,
    tile_stars: GrowBuffer,
}

/// Buffers of one star-pass dispatch, in binding order after the uniform.
pub struct StarBuffers<'a> {
    /// `GpuStar` array.
    pub stars: &'a wgpu::Buffer,
    /// CSR tile offsets, then the active tiles (`TileBins::active`).
    pub tile_offsets: &'a wgpu::Buffer,
    /// CSR tile entries.
    pub tile_stars: &'a wgpu::Buffer,
    /// Where the band goes.
    pub target: BandTarget<'a>,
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
        let quad_bindings = [
            (0, Uniform),
            (1, StorageRead),
            (2, StorageRead),
            (3, StorageRead),
            (7, StorageTextureRgba32Float),
        ];
        let zero_bindings = [
            (0, Uniform),
            (2, StorageRead),
            (7, StorageTextureRgba32Float),
        ];
        use wgpu::BufferUsages as U;
        Ok(Self {
            stage: Stage::new(ctx, &src, &bindings)?,
            quads: if ctx.signal_storage {
                Some((
                    Stage::with_bindings(ctx, &src, &quad_bindings, "main_quads")?,
                    Stage::with_bindings(ctx, &src, &zero_bindings, "zero_quads")?,
                ))
            } else {
                None
            },
            zero_tiles: GrowBuffer::new("starplate.star.zero_tiles", U::STORAGE | U::COPY_DST),
            accumulate: Stage::with_entry(ctx, &src, &bindings, "accumulate")?,
            stars: GrowBuffer::new("starplate.star.stars", U::STORAGE | U::COPY_DST),
            tile_offsets: GrowBuffer::new("starplate.star.tile_offsets", U::STORAGE | U::COPY_DST),
            tile_stars: GrowBuffer::new("starplate.star.tile_stars", U::STORAGE | U::COPY_DST),
        })
    }

    /// Uploads one chunk's stars and tile lists (the CSR offsets, then the active tiles:
    /// `StarParams::active_at`; the entries).
    fn upload(&mut self, ctx: &GpuContext, stars: &[GpuStar], bins: &TileBins) {
        let q = &ctx.queue;
        let b = self.stars.get(ctx, std::mem::size_of_val(stars) as u64);
        q.write_buffer(b, 0, bytemuck::cast_slice(stars));
        let words = bins.offsets.len() + bins.active.len();
        let b = self.tile_offsets.get(ctx, (words * 4) as u64);
        q.write_buffer(b, 0, bytemuck::cast_slice(&bins.offsets));
        if !bins.active.is_empty() {
            q.write_buffer(
                b,
                (bins.offsets.len() * 4) as u64,
                bytemuck::cast_slice(&bins.active),
            );
        }
        let b = self.tile_stars.get(ctx, (bins.entries.len() * 4) as u64);
        q.write_buffer(b, 0, bytemuck::cast_slice(&bins.entries));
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
        let u = uniform(ctx, "starplate.star.params", params);
        let mut resources: Vec<wgpu::BindingResource> = [&u, b.stars, b.tile_offsets, b.tile_stars]
            .iter()
            .map(|b| b.as_entire_binding())
            .collect();
        let stage = match b.target {
            BandTarget::Buffer(e) => {
                resources.push(e.as_entire_binding());
                if params.accumulate != 0 {
                    &self.accumulate
                } else {
                    &self.stage
                }
            }
            BandTarget::Quads(view) => {
                resources.push(wgpu::BindingResource::TextureView(view));
                &self.quads.as_ref().expect("checked by encode_band").0
            }
        };
        let bg = stage.bind_resources(ctx, resources);
        if params.active_count == 0 {
            return;
        }
        let groups = pipeline::fold_groups(
            params.active_count,
            ctx.limits.max_compute_workgroups_per_dimension,
        );
        stage.dispatch(encoder, &bg, groups);
    }
}

impl StarPipeline {
    /// Records zeros over `tiles` (frame tile indices, of a frame `width_px` × `height_px`
    /// with `tiles_x` tiles a row) of band `band` in the detector's signal texture `view`.
    pub fn zero_tiles(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        view: &wgpu::TextureView,
        tiles: &[u32],
        (width_px, height_px, tiles_x): (u32, u32, u32),
        band: &Band,
    ) {
        if tiles.is_empty() {
            return;
        }
        let list = self.zero_tiles.get(ctx, 4 * tiles.len() as u64).clone();
        ctx.queue
            .write_buffer(&list, 0, bytemuck::cast_slice(tiles));
        let params = StarParams {
            width_px,
            height_px,
            band_row0: band.row0,
            band_rows: band.rows,
            tiles_x,
            accumulate: 0,
            active_at: 0,
            active_count: tiles.len() as u32,
        };
        let u = uniform(ctx, "starplate.star.zero_params", &params);
        let Some((_, zero)) = &self.quads else {
            return;
        };
        let bg = zero.bind_resources(
            ctx,
            vec![
                u.as_entire_binding(),
                list.as_entire_binding(),
                wgpu::BindingResource::TextureView(view),
            ],
        );
        let groups = pipeline::fold_groups(
            params.active_count,
            ctx.limits.max_compute_workgroups_per_dimension,
        );
        zero.dispatch(encoder, &bg, groups);
    }
}

impl StarPass for StarPipeline {
    fn prepare(&mut self, ctx: &GpuContext, _spec: &FrameSpec, plan: &FramePlan) -> Result<()> {
        if let StarChunks::Gaussian {
            stars,
            chunks,
            bins,
        } = &plan.stars
        {
            if chunks.len() == 1 {
                self.upload(ctx, &stars[chunks[0].clone()], &bins[0]);
            }
        }
        Ok(())
    }

    fn encode_band(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        plan: &FramePlan,
        band: &Band,
        chunk: usize,
        target: BandTarget,
    ) -> Result<()> {
        let StarChunks::Gaussian {
            stars,
            chunks,
            bins,
        } = &plan.stars
        else {
            return Ok(());
        };
        if matches!(target, BandTarget::Quads(_)) && self.quads.is_none() {
            return Err(no_quads());
        }
        let bin = &bins[chunk];
        if chunks.len() > 1 {
            self.upload(ctx, &stars[chunks[chunk].clone()], bin);
        }
        let active = bin.active_in_rows(band.row0, band.rows);
        let params = StarParams {
            width_px: plan.width_px,
            height_px: plan.height_px,
            band_row0: band.row0,
            band_rows: band.rows,
            tiles_x: bin.tiles_x,
            accumulate: u32::from(chunk > 0),
            active_at: (bin.offsets.len() + active.start) as u32,
            active_count: active.len() as u32,
        };
        let (s, o, t) = (
            self.stars.get(ctx, 0).clone(),
            self.tile_offsets.get(ctx, 0).clone(),
            self.tile_stars.get(ctx, 0).clone(),
        );
        let buffers = StarBuffers {
            stars: &s,
            tile_offsets: &o,
            tile_stars: &t,
            target,
        };
        self.encode(ctx, encoder, &params, &buffers);
        Ok(())
    }
}
