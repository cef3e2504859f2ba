//! Binning stars into the star passes' 16×16-pixel tiles (the CPU side of `gpu::star` and,
//! with [`atlas_chunks`], of `gpu::star_atlas`).
//!
//! Each tile gets the list of stars whose footprint touches it, in star order, stored as CSR
//! (`offsets[t]..offsets[t + 1]` index into `entries`). The work of the star pass is then
//! proportional to Σ over stars of the tiles they touch, not to pixels × stars. When the lists
//! would exceed what one storage binding may hold, the stars are cut into consecutive chunks,
//! rendered one after another with accumulation, so the summation order stays star order.

use crate::error::{Error, Result};
use crate::model::star::StarOnDetector;
use crate::optics::atlas;
use crate::optics::atlas::Atlas;
use crate::types::{AtlasStar, GpuStar, TILE_PX};

/// Tile lists for one chunk of stars.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TileBins {
    /// Tiles per row.
    pub tiles_x: u32,
    /// Tile rows.
    pub tiles_y: u32,
    /// CSR offsets, `tiles_x * tiles_y + 1` of them.
    pub offsets: Vec<u32>,
    /// Star indices (into the chunk's star slice), tile after tile.
    pub entries: Vec<u32>,
    /// The tiles with at least one entry, in tile order: the star passes dispatch one
    /// workgroup for each of these only (an empty tile is the band's cleared zeros).
    pub active: Vec<u32>,
}

impl TileBins {
    /// The range of `active` whose tiles lie in frame rows `row0 .. row0 + rows` (`row0` a
    /// multiple of `TILE_PX`, as bands are).
    pub fn active_in_rows(&self, row0: u32, rows: u32) -> std::ops::Range<usize> {
        let first_tile = row0 / TILE_PX * self.tiles_x;
        let end_tile = (row0 + rows).div_ceil(TILE_PX) * self.tiles_x;
        let a = self.active.partition_point(|&t| t < first_tile);
        let b = self.active.partition_point(|&t| t < end_tile);
        a..b
    }
}

/// Tile-index range `[t0, t1]` covered by pixel range `[p0, p1]`.
fn tile_span(p0: i32, p1: i32) -> (u32, u32) {
    (p0 as u32 / TILE_PX, p1 as u32 / TILE_PX)
}

/// Tiles a (frame-clipped) star touches.
pub fn tiles_touched(s: &GpuStar) -> u64 {
    let (tx0, tx1) = tile_span(s.box_x0, s.box_x1);
    let (ty0, ty1) = tile_span(s.box_y0, s.box_y1);
    u64::from(tx1 - tx0 + 1) * u64::from(ty1 - ty0 + 1)
}

/// Bins `stars` (already clipped to a `width` × `height` frame) into tiles.
pub fn bin_stars(stars: &[GpuStar], width: u32, height: u32) -> TileBins {
    let tiles_x = width.div_ceil(TILE_PX);
    let tiles_y = height.div_ceil(TILE_PX);
    let n_tiles = (tiles_x * tiles_y) as usize;
    let mut counts = vec![0u32; n_tiles + 1];
    let for_each_tile = |s: &GpuStar, f: &mut dyn FnMut(usize)| {
        let (tx0, tx1) = tile_span(s.box_x0, s.box_x1);
        let (ty0, ty1) = tile_span(s.box_y0, s.box_y1);
        for ty in ty0..=ty1 {
            for tx in tx0..=tx1 {
                f((ty * tiles_x + tx) as usize);
            }
        }
    };
    for s in stars {
        for_each_tile(s, &mut |t| counts[t + 1] += 1);
    }
    for t in 0..n_tiles {
        counts[t + 1] += counts[t];
    }
    let offsets = counts;
    let mut cursor = offsets.clone();
    let mut entries = vec![0u32; offsets[n_tiles] as usize];
    for (i, s) in stars.iter().enumerate() {
        for_each_tile(s, &mut |t| {
            entries[cursor[t] as usize] = i as u32;
            cursor[t] += 1;
        });
    }
    let active = (0..n_tiles)
        .filter(|&t| offsets[t + 1] > offsets[t])
        .map(|t| t as u32)
        .collect();
    TileBins {
        tiles_x,
        tiles_y,
        offsets,
        entries,
        active,
    }
}

/// Cuts `stars` into consecutive chunks whose tile lists hold at most `max_entries` entries
/// each (a single star over the limit gets a chunk of its own; its footprint is bounded by the
/// validated maximum σ, so its list always fits a binding).
pub fn chunk_stars(stars: &[GpuStar], max_entries: u64) -> Vec<std::ops::Range<usize>> {
    let mut chunks = Vec::new();
    let (mut start, mut load) = (0, 0u64);
    for (i, s) in stars.iter().enumerate() {
        let n = tiles_touched(s);
        if load + n > max_entries && i > start {
            chunks.push(start..i);
            (start, load) = (i, 0);
        }
        load += n;
    }
    if start < stars.len() || chunks.is_empty() {
        chunks.push(start..stars.len());
    }
    chunks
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

/// Pixels a side of an invocation's block (`BLOCK` of `star.wgsl` and `star_atlas.wgsl`, which
/// `common/tile_pass.wgsl` shares; checked by `tests/shaders.rs`).
pub const BLOCK: i64 = 4;
/// Corners a stamp row may have (`MAX_STAMP_CORNERS` in the shader).
pub const MAX_STAMP_CORNERS: i64 = 69;

/// The stars of a frame as the pass takes them (footprints from the atlas), in chunks whose
/// stamps and tile lists each fit a binding of `max_binding_bytes`.
pub fn atlas_chunks(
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
    let offsets = u64::from(w.div_ceil(TILE_PX) * h.div_ceil(TILE_PX)) + 1;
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
        let tile = i64::from(TILE_PX);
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
        let (colour, fc) = atlas.colour_weights(s.colour_nm);
        out.push(AtlasStar {
            box_x0: b[0] as i32,
            box_y0: b[1] as i32,
            box_x1: b[2] as i32,
            box_y1: b[3] as i32,
            dx_px: (s.x_px - b[0] as f64) as f32,
            dy_px: (s.y_px - b[1] as f64) as f32,
            electrons_e: s.electrons_e as f32,
            node: (colour * atlas.nodes_per_colour() + nw.j * atlas.nodes[0] + nw.i) as u32,
            fx: nw.fx as f32,
            fy: nw.fy as f32,
            stamp_at: stamp_rows as u32,
            fc: fc as f32,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn star(x0: i32, y0: i32, x1: i32, y1: i32) -> GpuStar {
        GpuStar {
            box_x0: x0,
            box_y0: y0,
            box_x1: x1,
            box_y1: y1,
            ..Default::default()
        }
    }

    #[test]
    fn bins_in_star_order_across_tile_borders() {
        // 40×20 frame: 3×2 tiles. Star 0 spans tiles (0,0),(1,0); star 1 sits in tile (1,0) and
        // (1,1); star 2 only in (2,1).
        let stars = [
            star(10, 2, 20, 8),
            star(17, 10, 18, 17),
            star(35, 18, 39, 19),
        ];
        let b = bin_stars(&stars, 40, 20);
        assert_eq!((b.tiles_x, b.tiles_y), (3, 2));
        let list = |t: usize| &b.entries[b.offsets[t] as usize..b.offsets[t + 1] as usize];
        assert_eq!(list(0), &[0]);
        assert_eq!(list(1), &[0, 1]);
        assert_eq!(list(2), &[] as &[u32]);
        assert_eq!(list(4), &[1]);
        assert_eq!(list(5), &[2]);
        // Tile 3, (0,1), is empty too: the active list skips both empty tiles.
        assert_eq!(b.active, vec![0, 1, 4, 5]);
        assert_eq!(b.active_in_rows(0, 16), 0..2);
        assert_eq!(b.active_in_rows(16, 4), 2..4);
        assert_eq!(b.active_in_rows(0, 20), 0..4);
    }

    #[test]
    fn chunks_respect_the_entry_limit_and_cover_all_stars() {
        let stars = vec![star(0, 0, 40, 40); 10]; // 9 tiles each
        let chunks = chunk_stars(&stars, 20);
        assert_eq!(chunks, vec![0..2, 2..4, 4..6, 6..8, 8..10]);
        assert_eq!(chunk_stars(&[], 20), vec![0..0]);
    }
}
