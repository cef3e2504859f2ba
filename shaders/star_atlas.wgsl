// star_atlas.wgsl: the star pass through the PSF atlas. Expected electrons per pixel from a
// list of stars, each drawn with the atlas PSF of its field (bilinear between the four nearest
// field nodes) and its colour (linear between the two colours around its rms wavelength),
// integrated exactly over each pixel from the nodes' summed-area tables.
// CPU twin: src/optics/atlas.rs `render_expected`. Pipelines: gpu::StarAtlasPipeline, label
// "starplate.star_atlas", entry points `stamp` then `main` (or `accumulate` for later chunks).
//
// `stamp`, one invocation a star: the star's pixel values over the 4x4-pixel blocks its
// footprint touches, written block by block (4 vec4 rows a block) at `stamp_at`. The
// node-weighted table integral F is evaluated once at each pixel corner (walking the rows and
// keeping the previous row's corners), and a pixel is (F(x1,y1) − F(x0,y1)) − (F(x1,y0) −
// F(x0,y0)). Outside the footprint the edges clamp to the table's border, so both brackets are
// exactly 0.
// `main` (and `accumulate`), common/tile_pass.wgsl appended by the host as to star.wgsl: one
// 4x4 workgroup per active 16x16 tile (one some star touches; the host clears the band first),
// each invocation a 4x4 pixel block,
// gathering the stars binned to its tile and adding their stamps' block (4 reads a star).
// Evaluating F once per corner and star instead of once per corner, block and star halves the
// table lookups, and no lane of `main` idles through another block's lookups (BENCHMARKS.md).
// The table is stored as quads: entry (x, y) of a node's side × side quads holds its
// summed-area table's four samples (x, y), (x+1, y), (x, y+1), (x+1, y+1), so that a bilinear
// lookup is one 16-byte read (lavapipe pays per access, not per byte).
// Bindings: 0 params (uniform), 1 stars, 2 tiles (CSR offsets, entries, active tiles), 3 quads,
// 4 expected_e, 5 stamps.

struct AtlasParams {
    width_px: u32,
    height_px: u32,
    band_row0: u32,
    band_rows: u32,
    tiles_x: u32,
    // Index of the first CSR entry in `tiles` (the offsets come first).
    entries_at: u32,
    // Selects the host's entry point (`accumulate` for a nonzero value); unread here.
    accumulate: u32,
    nodes_x: u32,
    // Table samples a side.
    side: u32,
    // Table samples per px.
    oversample: f32,
    // Coordinate of the table's index-0 edge, px from the star.
    origin_px: f32,
    star_count: u32,
    // Index in `tiles` of the band's first active tile (after the entries), and their count.
    active_at: u32,
    active_count: u32,
    // Nodes a colour: colour c + 1's tables start this many nodes after colour c's.
    colour_stride: u32,
    _pad: u32,
}

struct AtlasStar {
    box_x0: i32,
    box_y0: i32,
    box_x1: i32,
    box_y1: i32,
    dx_px: f32,
    dy_px: f32,
    electrons_e: f32,
    // Lower-left field node of the star's colour c, c·colour_stride + j·nodes_x + i, and the
    // fractions towards i + 1 and j + 1.
    node: u32,
    fx: f32,
    fy: f32,
    // Where the star's stamp starts in `stamps` (vec4 rows).
    stamp_at: u32,
    // Fraction towards colour c + 1 (0: colour c alone, and its tables only are read).
    fc: f32,
}

@group(0) @binding(0) var<uniform> params: AtlasParams;
@group(0) @binding(1) var<storage, read> stars: array<AtlasStar>;
@group(0) @binding(2) var<storage, read> tiles: array<u32>;
@group(0) @binding(3) var<storage, read> quads: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> expected_e: array<f32>;
@group(0) @binding(5) var<storage, read_write> stamps: array<vec4<f32>>;

const TILE: u32 = 16u;
const BLOCK: u32 = 4u;
// Corners a stamp row can have: a footprint of at most 64 px touches 65 columns, which with
// their offset in the first block span at most 17 blocks (68 px, 69 corners). The host checks.
const MAX_STAMP_CORNERS: u32 = 69u;

// ∫ of a node's PSF over [0, tx) x [0, ty) (table units): the SAT, bilinearly, from the quad
// of the cell holding (tx, ty).
fn integral(base: u32, tx_in: f32, ty_in: f32) -> f32 {
    let s = f32(params.side);
    let tx = clamp(tx_in, 0.0, s);
    let ty = clamp(ty_in, 0.0, s);
    let x0 = min(u32(floor(tx)), params.side - 1u);
    let y0 = min(u32(floor(ty)), params.side - 1u);
    let ax = tx - f32(x0);
    let ay = ty - f32(y0);
    let q = quads[base + y0 * params.side + x0];
    return (1.0 - ay) * ((1.0 - ax) * q.x + ax * q.y) + ay * ((1.0 - ax) * q.z + ax * q.w);
}

// The star's blocks, [first block column, first block row, blocks across, blocks down].
fn stamp_blocks(s: AtlasStar) -> vec4<u32> {
    let b0 = vec2<u32>(u32(s.box_x0), u32(s.box_y0)) / BLOCK;
    let b1 = vec2<u32>(u32(s.box_x1), u32(s.box_y1)) / BLOCK;
    return vec4<u32>(b0, b1 - b0 + 1u);
}

// The node- and colour-weighted integral F at the pixel corner (col − ½, row − ½): the four
// field nodes of colour c weighted by w, and when the star blends (fc > 0) those of colour
// c + 1 (`next` more in the table) weighted by w2.
fn corner(s: AtlasStar, w: vec4<f32>, w2: vec4<f32>, bases: vec4<u32>, next: u32, col: i32, row: i32) -> f32 {
    let ex = (f32(col - s.box_x0) - 0.5 - s.dx_px - params.origin_px) * params.oversample;
    let ey = (f32(row - s.box_y0) - 0.5 - s.dy_px - params.origin_px) * params.oversample;
    var f = w.x * integral(bases.x, ex, ey) + w.y * integral(bases.y, ex, ey)
        + w.z * integral(bases.z, ex, ey) + w.w * integral(bases.w, ex, ey);
    if (s.fc > 0.0) {
        let b = bases + vec4<u32>(next);
        f += w2.x * integral(b.x, ex, ey) + w2.y * integral(b.y, ex, ey)
            + w2.z * integral(b.z, ex, ey) + w2.w * integral(b.w, ex, ey);
    }
    return f;
}

@compute @workgroup_size(64, 1, 1)
fn stamp(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = gid.y * nwg.x * 64u + gid.x;
    if (i >= params.star_count) {
        return;
    }
    let s = stars[i];
    let blocks = stamp_blocks(s);
    let col0 = i32(blocks.x * BLOCK);
    let row0 = i32(blocks.y * BLOCK);
    let cols = blocks.z * BLOCK;
    let rows = blocks.w * BLOCK;
    let wf = vec4<f32>((1.0 - s.fx) * (1.0 - s.fy), s.fx * (1.0 - s.fy), (1.0 - s.fx) * s.fy, s.fx * s.fy);
    let w = (1.0 - s.fc) * wf;
    let w2 = s.fc * wf;
    let table = params.side * params.side;
    let next = params.colour_stride * table;
    let bases = vec4<u32>(s.node, s.node + 1u, s.node + params.nodes_x, s.node + params.nodes_x + 1u) * table;
    // The corners of the row above the current pixel row.
    var above: array<f32, MAX_STAMP_CORNERS>;
    for (var c = 0u; c <= cols; c = c + 1u) {
        above[c] = corner(s, w, w2, bases, next, col0 + i32(c), row0);
    }
    for (var r = 0u; r < rows; r = r + 1u) {
        var left = corner(s, w, w2, bases, next, col0, row0 + i32(r) + 1);
        var v: vec4<f32>;
        for (var c = 0u; c < cols; c = c + 1u) {
            let right = corner(s, w, w2, bases, next, col0 + i32(c) + 1, row0 + i32(r) + 1);
            v[c % BLOCK] = s.electrons_e * ((right - left) - (above[c + 1u] - above[c]));
            above[c] = left;
            left = right;
            if (c % BLOCK == BLOCK - 1u) {
                stamps[s.stamp_at + ((r / BLOCK) * blocks.z + c / BLOCK) * BLOCK + r % BLOCK] = v;
            }
        }
        above[cols] = left;
    }
}

// Word i of `tiles` (common/tile_pass.wgsl's tile lookup).
fn tile_word(i: u32) -> u32 {
    return tiles[i];
}

// The sums of block `lid` of tile `tile` over the tile's stars' stamps, in star order.
fn render_block(tile: u32, lid: vec3<u32>) -> Block {
    var b = block_of(tile, lid);
    let block = vec2<u32>(b.col0, b.row0) / BLOCK;
    let end = tiles[tile + 1u];
    for (var entry = tiles[tile]; entry < end; entry = entry + 1u) {
        let s = stars[tiles[params.entries_at + entry]];
        let blocks = stamp_blocks(s);
        // A block outside the star's stamp gets exactly 0 from it: skip it (a block before
        // the stamp's first wraps to a large d).
        let d = block - blocks.xy;
        if (d.x >= blocks.z || d.y >= blocks.w) {
            continue;
        }
        let at = s.stamp_at + (d.y * blocks.z + d.x) * BLOCK;
        b.acc[0] = b.acc[0] + stamps[at];
        b.acc[1] = b.acc[1] + stamps[at + 1u];
        b.acc[2] = b.acc[2] + stamps[at + 2u];
        b.acc[3] = b.acc[3] + stamps[at + 3u];
    }
    return b;
}
