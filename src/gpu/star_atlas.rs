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
    /// Padding.
    pub pad: u32,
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
    /// Padding.
    pub pad: [u32; 2],
}

/// The atlas star pass, with its uploaded table.
pub struct StarAtlasPipeline {
    stage: Stage,
    table: Option<(u64, wgpu::Buffer)>,
    stars: GrowBuffer,
    tiles: GrowBuffer,
}

/// A frame's stars prepared for the pass.
pub struct PreparedStars {
    /// Stars.
    pub stars: Vec<AtlasStar>,
    /// Their tile lists.
    pub bins: TileBins,
}

/// The stars of a frame as the pass takes them (footprints from the atlas).
pub fn prepare(atlas: &Atlas, stars: &[StarOnDetector], w: u32, h: u32) -> PreparedStars {
    let mut out = Vec::new();
    let mut boxes = Vec::new();
    for s in stars {
        let Some(b) = atlas::footprint(atlas, s, w, h) else {
            continue;
        };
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
            pad: [0; 2],
        });
        boxes.push(GpuStar {
            box_x0: b[0] as i32,
            box_y0: b[1] as i32,
            box_x1: b[2] as i32,
            box_y1: b[3] as i32,
            ..GpuStar::default()
        });
    }
    PreparedStars {
        stars: out,
        bins: bin_stars(&boxes, w, h),
    }
}

impl StarAtlasPipeline {
    /// Compiles the stage.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let stage = Stage::new(
            ctx,
            &shaders::star_atlas(),
            &[
                Uniform,
                StorageRead,
                StorageRead,
                StorageRead,
                StorageReadWrite,
            ],
        )?;
        use wgpu::BufferUsages as U;
        Ok(Self {
            stage,
            table: None,
            stars: GrowBuffer::new("starplate.star_atlas.stars", U::STORAGE | U::COPY_DST),
            tiles: GrowBuffer::new("starplate.star_atlas.tiles", U::STORAGE | U::COPY_DST),
        })
    }

    /// The atlas's table on the device (uploaded once per atlas).
    pub fn table(&mut self, ctx: &GpuContext, atlas: &Atlas) -> wgpu::Buffer {
        if self.table.as_ref().is_none_or(|(id, _)| *id != atlas.id) {
            let v: Vec<f32> = atlas.sat.iter().map(|&x| x as f32).collect();
            let b = crate::gpu::pipeline::buffer_init(
                ctx,
                "starplate.star_atlas.sat",
                wgpu::BufferUsages::STORAGE,
                bytemuck::cast_slice(&v),
            );
            self.table = Some((atlas.id, b));
        }
        self.table.as_ref().expect("set above").1.clone()
    }

    /// Uploads a frame's stars and tile lists: (stars, tiles) buffers and where the entries
    /// start; refuses lists larger than one binding.
    pub fn upload(
        &mut self,
        ctx: &GpuContext,
        p: &PreparedStars,
        max_binding_bytes: u64,
    ) -> Result<(wgpu::Buffer, wgpu::Buffer, u32)> {
        let mut tiles = p.bins.offsets.clone();
        let entries_at = tiles.len() as u32;
        tiles.extend_from_slice(&p.bins.entries);
        if (tiles.len() * 4) as u64 > max_binding_bytes {
            return Err(Error::Invalid {
                key: "scene".into(),
                message: format!(
                    "{} tile entries exceed one binding for the atlas star pass",
                    tiles.len()
                ),
            });
        }
        // Reused across frames; `GrowBuffer` keeps every binding at least 256 bytes.
        let q = &ctx.queue;
        let stars = self
            .stars
            .get(ctx, std::mem::size_of_val(p.stars.as_slice()) as u64)
            .clone();
        q.write_buffer(&stars, 0, bytemuck::cast_slice(&p.stars));
        let tiles_buf = self.tiles.get(ctx, (tiles.len() * 4) as u64).clone();
        q.write_buffer(&tiles_buf, 0, bytemuck::cast_slice(&tiles));
        Ok((stars, tiles_buf, entries_at))
    }

    /// Records the pass over one band.
    #[allow(clippy::too_many_arguments)]
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        params: &AtlasParams,
        stars: &wgpu::Buffer,
        tiles: &wgpu::Buffer,
        table: &wgpu::Buffer,
        expected_e: &wgpu::Buffer,
    ) {
        let u = uniform(ctx, "starplate.star_atlas.params", params);
        let bg = self.stage.bind(ctx, &[&u, stars, tiles, table, expected_e]);
        let tile_rows = params.band_rows.div_ceil(crate::types::TILE_PX);
        self.stage
            .dispatch(encoder, &bg, [params.tiles_x, tile_rows, 1]);
    }
}
