//! `StarAtlasPipeline`, label `starplate.star_atlas`: runs `shaders/star_atlas.wgsl`, the star
//! pass through the PSF atlas. CPU twin: `optics::atlas::render_expected`.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::context::GpuContext;
use crate::gpu::pipeline::{uniform, Binding, GrowBuffer, Stage};
use crate::gpu::shaders;
use crate::model::star::StarOnDetector;
use crate::optics::atlas::{self, Atlas};
use crate::tiling::{bin_stars, TileBins};
use crate::types::GpuStar;

/// `AtlasParams` of `star_atlas.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct AtlasParams {
    /// Frame width, px.
    pub width_px: u32,
    /// Frame height, px.
    pub height_px: u32,
    /// First row of the band.
    pub band_row0: u32,
    /// Rows of the band.
    pub band_rows: u32,
    /// Tiles per row.
    pub tiles_x: u32,
    /// Where the CSR entries start in the tiles buffer.
    pub entries_at: u32,
    /// Add to the band (1) or overwrite (0).
    pub accumulate: u32,
    /// Field nodes across x.
    pub nodes_x: u32,
    /// Table samples a side.
    pub side: u32,
    /// Table samples per px.
    pub oversample: f32,
    /// Table origin, px from the star.
    pub origin_px: f32,
    /// Stars in the list (the stamp pass's invocations).
    pub star_count: u32,
    /// Index in the tiles buffer of the band's first active tile (`TileBins::active`, stored
    /// after the CSR entries).
    pub active_at: u32,
    /// Active tiles in the band: the tile pass's workgroups.
    pub active_count: u32,
    /// Padding to 16 bytes.
    pub _pad: [u32; 2],
}

/// `AtlasStar` of `star_atlas.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct AtlasStar {
    /// Footprint, first column.
    pub box_x0: i32,
    /// Footprint, first row.
    pub box_y0: i32,
    /// Footprint, last column.
    pub box_x1: i32,
    /// Footprint, last row.
    pub box_y1: i32,
    /// x − box_x0, px.
    pub dx_px: f32,
    /// y − box_y0, px.
    pub dy_px: f32,
    /// Electrons.
    pub electrons_e: f32,
    /// Lower-left node.
    pub node: u32,
    /// Fraction towards node i + 1.
    pub fx: f32,
    /// Fraction towards node j + 1.
    pub fy: f32,
    /// Where the star's stamp starts, in vec4 rows of `stamps`.
    pub stamp_at: u32,
    /// Padding.
    pub pad: u32,
}

/// The atlas star pass (its `stamp`, `main` and `accumulate` entry points), with its uploaded
/// table.
pub struct StarAtlasPipeline {
    stage: Stage,
    /// Entry point `accumulate`: later chunks add to the band.
    accumulate: Stage,
    stamp: Stage,
    table: Option<(u64, wgpu::Buffer)>,
    stars: GrowBuffer,
    tiles: GrowBuffer,
    stamps: GrowBuffer,
}

/// A chunk of a frame's stars prepared for the pass.
pub struct PreparedStars {
    /// Stars.
    pub stars: Vec<AtlasStar>,
    /// Their tile lists.
    pub bins: TileBins,
    /// Bytes of their stamps (4 per pixel, 64 per 4×4 block each footprint touches).
    pub stamp_bytes: u64,
}

/// Pixels a side of a stamp's block (`BLOCK` in the shader).
const BLOCK: i64 = 4;
/// Corners a stamp row may have (`MAX_STAMP_CORNERS` in the shader).
const MAX_STAMP_CORNERS: i64 = 69;

/// The stars of a frame as the pass takes them (footprints from the atlas), in chunks whose
/// stamps and tile lists each fit a binding of `max_binding_bytes`.
pub fn prepare(
    atlas: &Atlas,
    stars: &[StarOnDetector],
    w: u32,
    h: u32,
    max_binding_bytes: u64,
) -> Result<Vec<PreparedStars>> {
    let mut chunks = Vec::new();
    let mut out = Vec::new();
    let mut boxes = Vec::new();
    let mut stamp_rows = 0u64;
    let mut entries = 0u64;
    let offsets =
        u64::from(w.div_ceil(crate::types::TILE_PX) * h.div_ceil(crate::types::TILE_PX)) + 1;
    for s in stars {
        let Some(b) = atlas::footprint(atlas, s, w, h) else {
            continue;
        };
        let blocks = [
            b[2] / BLOCK - b[0] / BLOCK + 1,
            b[3] / BLOCK - b[1] / BLOCK + 1,
        ];
        if blocks[0] * BLOCK + 1 > MAX_STAMP_CORNERS || blocks[1] * BLOCK + 1 > MAX_STAMP_CORNERS {
            return Err(Error::Invalid {
                key: "optics.atlas.footprint_px".into(),
                message: format!(
                    "a {:.0}-px footprint exceeds the atlas star pass's stamps (64 px at most)",
                    atlas.footprint_px()
                ),
            });
        }
        let rows = (blocks[0] * blocks[1] * BLOCK) as u64;
        // A chunk ends where its stamps, or its tile lists (the CSR offsets and an entry per
        // tile a box touches), would overflow a binding.
        let tile = i64::from(crate::types::TILE_PX);
        let tiles = ((b[2] / tile - b[0] / tile + 1) * (b[3] / tile - b[1] / tile + 1)) as u64;
        if !out.is_empty()
            && (16 * (stamp_rows + rows) > max_binding_bytes
                || 4 * (offsets + entries + tiles) > max_binding_bytes
                || std::mem::size_of::<AtlasStar>() as u64 * (out.len() as u64 + 1)
                    > max_binding_bytes)
        {
            chunks.push(PreparedStars {
                bins: bin_stars(&boxes, w, h),
                stars: std::mem::take(&mut out),
                stamp_bytes: 16 * stamp_rows,
            });
            boxes.clear();
            stamp_rows = 0;
            entries = 0;
        }
        entries += tiles;
        let nw = atlas.node_weights(s.x_px, s.y_px);
        out.push(AtlasStar {
            box_x0: b[0] as i32,
            box_y0: b[1] as i32,
            box_x1: b[2] as i32,
            box_y1: b[3] as i32,
            dx_px: (s.x_px - b[0] as f64) as f32,
            dy_px: (s.y_px - b[1] as f64) as f32,
            electrons_e: s.electrons_e as f32,
            node: (nw.j * atlas.nodes[0] + nw.i) as u32,
            fx: nw.fx as f32,
            fy: nw.fy as f32,
            stamp_at: stamp_rows as u32,
            pad: 0,
        });
        stamp_rows += rows;
        boxes.push(GpuStar {
            box_x0: b[0] as i32,
            box_y0: b[1] as i32,
            box_x1: b[2] as i32,
            box_y1: b[3] as i32,
            ..GpuStar::default()
        });
    }
    chunks.push(PreparedStars {
        bins: bin_stars(&boxes, w, h),
        stars: out,
        stamp_bytes: 16 * stamp_rows,
    });
    Ok(chunks)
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
            stamp,
            table: None,
            stars: GrowBuffer::new("starplate.star_atlas.stars", U::STORAGE | U::COPY_DST),
            tiles: GrowBuffer::new("starplate.star_atlas.tiles", U::STORAGE | U::COPY_DST),
            stamps: GrowBuffer::new("starplate.star_atlas.stamps", U::STORAGE),
        })
    }

    /// The atlas's table on the device as the shader's quads (uploaded once per atlas).
    /// Refuses a table larger than one binding, naming the keys that size it.
    pub fn table(&mut self, ctx: &GpuContext, atlas: &Atlas) -> Result<wgpu::Buffer> {
        if self.table.as_ref().is_none_or(|(id, _)| *id != atlas.id) {
            let bytes = (atlas.nodes[0] * atlas.nodes[1] * atlas.side * atlas.side * 16) as u64;
            let limit = ctx
                .limits
                .max_storage_buffer_binding_size
                .min(ctx.limits.max_buffer_size);
            if bytes > limit {
                return Err(Error::Invalid {
                    key: "optics.atlas".into(),
                    message: format!(
                        "the atlas's table ({bytes} bytes: nodes_x × nodes_y × (footprint_px × oversample)² × 16) exceeds the adapter's {limit}-byte binding"
                    ),
                });
            }
            let v = quads(atlas);
            let b = crate::gpu::pipeline::buffer_init(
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
    #[allow(clippy::too_many_arguments)]
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        params: &AtlasParams,
        up: &Uploaded,
        table: &wgpu::Buffer,
        expected_e: &wgpu::Buffer,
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
            let groups = crate::gpu::pipeline::fold_groups(
                up.star_count.div_ceil(64),
                ctx.limits.max_compute_workgroups_per_dimension,
            );
            self.stamp.dispatch(encoder, &bg, groups);
        }
        if params.active_count == 0 {
            return;
        }
        let stage = if params.accumulate != 0 {
            &self.accumulate
        } else {
            &self.stage
        };
        let bg = stage.bind(ctx, &[&u, &up.stars, &up.tiles, expected_e, &up.stamps]);
        let groups = crate::gpu::pipeline::fold_groups(
            params.active_count,
            ctx.limits.max_compute_workgroups_per_dimension,
        );
        stage.dispatch(encoder, &bg, groups);
    }
}

/// A chunk's buffers on the device.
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
