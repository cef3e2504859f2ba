//! `StarAtlasPipeline`, label `starplate.star_atlas`: runs `shaders/star_atlas.wgsl`, the star
//! pass through the PSF atlas. CPU twin: `optics::atlas::render_expected`.

use crate::error::{Error, Result};
use crate::frame::FrameSpec;
use crate::gpu::context::GpuContext;
use crate::gpu::pipeline;
use crate::gpu::pipeline::{uniform, Binding, GrowBuffer, Stage};
use crate::gpu::plan::{Band, FramePlan, StarChunks};
use crate::gpu::shaders;
use crate::gpu::star_pass::{no_quads, BandTarget, StarPass};
use crate::optics::atlas::Atlas;
use crate::tiling::PreparedStars;
use crate::types::{AtlasParams, TILE_PX};

/// The atlas star pass (its `stamp`, `main` and `accumulate` entry points), with its uploaded
/// table.
pub struct StarAtlasPipeline {
    stage: Stage,
    /// Entry point `accumulate`: later chunks add to the band.
    accumulate: Stage,
    /// Entry point `main_quads`: the only chunk, into the detector's signal texture, where
    /// the adapter allows (`GpuContext::signal_storage`).
    quads: Option<Stage>,
    stamp: Stage,
    table: Option<(u64, wgpu::Buffer)>,
    stars: GrowBuffer,
    tiles: GrowBuffer,
    stamps: GrowBuffer,
    /// The frame being drawn: its parameters, table and (one chunk) resident stars.
    frame: Option<AtlasFrame>,
}

/// What [`StarPass::prepare`] keeps for a frame's bands.
struct AtlasFrame {
    params: AtlasParams,
    table: wgpu::Buffer,
    resident: Option<Uploaded>,
}

/// The summed-area tables as `star_atlas.wgsl` reads them: per node, side × side quads, quad
/// (x, y) holding the table's samples (x, y), (x+1, y), (x, y+1), (x+1, y+1) in f32, so that
/// each bilinear lookup is one 16-byte read.
pub fn quads(atlas: &Atlas) -> Vec<[f32; 4]> {
    let (side, stride) = (atlas.side, atlas.side + 1);
    let nodes = atlas.sat.len() / (stride * stride);
    let mut out = Vec::with_capacity(nodes * side * side);
    for t in atlas.sat.chunks_exact(stride * stride) {
        for y in 0..side {
            for x in 0..side {
                let at = |x: usize, y: usize| t[y * stride + x] as f32;
                out.push([at(x, y), at(x + 1, y), at(x, y + 1), at(x + 1, y + 1)]);
            }
        }
    }
    out
}

impl StarAtlasPipeline {
    /// Compiles the stage.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        // The shader's bindings 0 params, 1 stars, 2 tiles, 3 quads, 4 expected_e, 5 stamps:
        // `main` does not read the table, `stamp` neither the tiles nor the image.
        let src = shaders::star_atlas();
        let tile_bindings = [
            (0, Uniform),
            (1, StorageRead),
            (2, StorageRead),
            (4, StorageReadWrite),
            (5, StorageReadWrite),
        ];
        let stage = Stage::with_bindings(ctx, &src, &tile_bindings, "main")?;
        let accumulate = Stage::with_bindings(ctx, &src, &tile_bindings, "accumulate")?;
        let quad_bindings = [
            (0, Uniform),
            (1, StorageRead),
            (2, StorageRead),
            (5, StorageReadWrite),
            (7, StorageTextureRgba32Float),
        ];
        let quads = if ctx.signal_storage {
            Some(Stage::with_bindings(
                ctx,
                &src,
                &quad_bindings,
                "main_quads",
            )?)
        } else {
            None
        };
        let stamp = Stage::with_bindings(
            ctx,
            &src,
            &[
                (0, Uniform),
                (1, StorageRead),
                (3, StorageRead),
                (5, StorageReadWrite),
            ],
            "stamp",
        )?;
        use wgpu::BufferUsages as U;
        Ok(Self {
            stage,
            accumulate,
            quads,
            stamp,
            table: None,
            stars: GrowBuffer::new("starplate.star_atlas.stars", U::STORAGE | U::COPY_DST),
            tiles: GrowBuffer::new("starplate.star_atlas.tiles", U::STORAGE | U::COPY_DST),
            stamps: GrowBuffer::new("starplate.star_atlas.stamps", U::STORAGE),
            frame: None,
        })
    }

    /// The atlas's table on the device as the shader's quads (uploaded once per atlas).
    /// Refuses a table larger than one binding, naming the keys that size it.
    pub fn table(&mut self, ctx: &GpuContext, atlas: &Atlas) -> Result<wgpu::Buffer> {
        if self.table.as_ref().is_none_or(|(id, _)| *id != atlas.id) {
            let bytes = (atlas.sat.len() / ((atlas.side + 1) * (atlas.side + 1))
                * atlas.side
                * atlas.side
                * 16) as u64;
            let limit = ctx
                .limits
                .max_storage_buffer_binding_size
                .min(ctx.limits.max_buffer_size);
            if bytes > limit {
                return Err(Error::Invalid {
                    key: "optics.atlas".into(),
                    message: format!(
                        "the atlas's table ({bytes} bytes: colours × nodes_x × nodes_y × (footprint_px × oversample)² × 16) exceeds the adapter's {limit}-byte binding"
                    ),
                });
            }
            let v = quads(atlas);
            let b = pipeline::buffer_init(
                ctx,
                "starplate.star_atlas.quads",
                wgpu::BufferUsages::STORAGE,
                bytemuck::cast_slice(&v),
            );
            self.table = Some((atlas.id, b));
        }
        Ok(self.table.as_ref().expect("set above").1.clone())
    }

    /// Uploads a chunk's stars and tile lists, and sizes its stamps.
    pub fn upload(&mut self, ctx: &GpuContext, p: &PreparedStars) -> Uploaded {
        let mut tiles = p.bins.offsets.clone();
        let entries_at = tiles.len() as u32;
        tiles.extend_from_slice(&p.bins.entries);
        let active_at = tiles.len() as u32;
        tiles.extend_from_slice(&p.bins.active);
        // Reused across frames; `GrowBuffer` keeps every binding at least 256 bytes.
        let q = &ctx.queue;
        let stars = self
            .stars
            .get(ctx, std::mem::size_of_val(p.stars.as_slice()) as u64)
            .clone();
        q.write_buffer(&stars, 0, bytemuck::cast_slice(&p.stars));
        let tiles_buf = self.tiles.get(ctx, (tiles.len() * 4) as u64).clone();
        q.write_buffer(&tiles_buf, 0, bytemuck::cast_slice(&tiles));
        Uploaded {
            stars,
            tiles: tiles_buf,
            stamps: self.stamps.get(ctx, p.stamp_bytes).clone(),
            entries_at,
            active_at,
            star_count: p.stars.len() as u32,
        }
    }

    /// Records the pass over one band: the stamps first if `stamps` (once per uploaded
    /// chunk: they do not depend on the band), then the band's pixels, one workgroup per
    /// active tile (`params.active_at` counts from the chunk's active list; the caller has
    /// cleared the band).
    #[expect(
        clippy::too_many_arguments,
        reason = "the pass's buffers, its parameters and its stamp switch, each distinct; a struct would only rename them"
    )]
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        params: &AtlasParams,
        up: &Uploaded,
        table: &wgpu::Buffer,
        target: BandTarget,
        stamps: bool,
    ) {
        let params = AtlasParams {
            entries_at: up.entries_at,
            star_count: up.star_count,
            active_at: up.active_at + params.active_at,
            ..*params
        };
        let u = uniform(ctx, "starplate.star_atlas.params", &params);
        if stamps {
            let bg = self.stamp.bind(ctx, &[&u, &up.stars, table, &up.stamps]);
            let groups = pipeline::fold_groups(
                up.star_count.div_ceil(64),
                ctx.limits.max_compute_workgroups_per_dimension,
            );
            self.stamp.dispatch(encoder, &bg, groups);
        }
        if params.active_count == 0 {
            return;
        }
        // `main` and `accumulate` bind the image (4) before the stamps (5), `main_quads` the
        // texture (7) after them.
        let (stage, bg) = match target {
            BandTarget::Buffer(e) => {
                let stage = if params.accumulate != 0 {
                    &self.accumulate
                } else {
                    &self.stage
                };
                (
                    stage,
                    stage.bind(ctx, &[&u, &up.stars, &up.tiles, e, &up.stamps]),
                )
            }
            BandTarget::Quads(view) => {
                let mut r: Vec<wgpu::BindingResource> = [&u, &up.stars, &up.tiles, &up.stamps]
                    .iter()
                    .map(|b| b.as_entire_binding())
                    .collect();
                r.push(wgpu::BindingResource::TextureView(view));
                let quads = self.quads.as_ref().expect("checked by encode_band");
                (quads, quads.bind_resources(ctx, r))
            }
        };
        let groups = pipeline::fold_groups(
            params.active_count,
            ctx.limits.max_compute_workgroups_per_dimension,
        );
        stage.dispatch(encoder, &bg, groups);
    }
}

/// A chunk's buffers on the device.
#[derive(Clone)]
pub struct Uploaded {
    /// The stars.
    pub stars: wgpu::Buffer,
    /// Their tile lists: CSR offsets, then entries.
    pub tiles: wgpu::Buffer,
    /// Their stamps (written by the `stamp` entry point).
    pub stamps: wgpu::Buffer,
    /// Where the entries start.
    pub entries_at: u32,
    /// Where the active tiles start.
    pub active_at: u32,
    /// Stars in the chunk.
    pub star_count: u32,
}

impl StarPass for StarAtlasPipeline {
    fn prepare(&mut self, ctx: &GpuContext, spec: &FrameSpec, plan: &FramePlan) -> Result<()> {
        let (Some(atlas), StarChunks::Atlas(prepared)) = (spec.psf_atlas, &plan.stars) else {
            self.frame = None;
            return Ok(());
        };
        let table = self.table(ctx, atlas)?;
        // One chunk (the usual case) is uploaded and stamped once for every band.
        let resident = (prepared.len() == 1).then(|| self.upload(ctx, &prepared[0]));
        let params = AtlasParams {
            width_px: plan.width_px,
            height_px: plan.height_px,
            tiles_x: plan.width_px.div_ceil(TILE_PX),
            nodes_x: atlas.nodes[0] as u32,
            colour_stride: atlas.nodes_per_colour() as u32,
            side: atlas.side as u32,
            oversample: atlas.oversample as f32,
            origin_px: atlas.origin_px as f32,
            ..AtlasParams::default()
        };
        self.frame = Some(AtlasFrame {
            params,
            table,
            resident,
        });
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
        let StarChunks::Atlas(prepared) = &plan.stars else {
            return Ok(());
        };
        let Some(frame) = &self.frame else {
            return Err(Error::Invalid {
                key: "optics.atlas".into(),
                message: "the atlas star pass was not prepared for this frame".into(),
            });
        };
        if matches!(target, BandTarget::Quads(_)) && self.quads.is_none() {
            return Err(no_quads());
        }
        let c = &prepared[chunk];
        let active = c.bins.active_in_rows(band.row0, band.rows);
        let params = AtlasParams {
            band_row0: band.row0,
            band_rows: band.rows,
            accumulate: u32::from(chunk > 0),
            active_at: active.start as u32,
            active_count: active.len() as u32,
            ..frame.params
        };
        let table = frame.table.clone();
        // A resident chunk is stamped with the first band; a chunk uploaded for this band
        // is stamped now.
        let (up, stamps) = match frame.resident.clone() {
            Some(up) => (up, band.row0 == 0),
            None => (self.upload(ctx, c), true),
        };
        self.encode(ctx, encoder, &params, &up, &table, target, stamps);
        Ok(())
    }
}
