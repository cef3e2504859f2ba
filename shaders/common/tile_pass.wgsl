// common/tile_pass.wgsl: the tile pass shared by star.wgsl and star_atlas.wgsl, appended by the
// host after either (`gpu::shaders::star`, `gpu::shaders::star_atlas`). It uses the shader's
// `params` (width_px, height_px, band_row0, band_rows, tiles_x, active_at, active_count),
// `expected_e`, TILE and BLOCK, its `tile_word(i)` (word i of the buffer holding the CSR
// offsets and the active tiles) and its `render_block(tile, lid)`, which sums the stars of a
// block started by `block_of`.
// One 4x4 workgroup per active tile (one some star touches; the host clears the band first,
// so an empty tile is exact zeros without a workgroup: the empty tiles' stores were a large
// share of lavapipe's pass, BENCHMARKS.md "Shader design figures"), each invocation a 4x4
// pixel block. Entry points:
// `main` for the first chunk of stars (overwrites its tiles), `accumulate` for later chunks;
// `main_quads` for a frame's only chunk into the detector's signal texture instead (the host
// keeps the texture's other texels zero, with `zero_quads` over the tiles the last frame
// wrote and this one does not; gpu::renderer).

// The tile of this workgroup's slot in the band's active list, or NO_TILE past its end.
const NO_TILE: u32 = 0xffffffffu;
fn active_tile(wg: vec3<u32>, nwg: vec3<u32>) -> u32 {
    let k = wg.y * nwg.x + wg.x;
    if (k >= params.active_count) {
        return NO_TILE;
    }
    return tile_word(params.active_at + k);
}

// The 4x4 block of invocation `lid` of a tile: its first column and row, and its sums.
struct Block {
    col0: u32,
    row0: u32,
    acc: array<vec4<f32>, 4>,
}

// Block `lid` of tile `tile`, its sums zero.
fn block_of(tile: u32, lid: vec3<u32>) -> Block {
    let tile_row = tile / params.tiles_x;
    let tile_col = tile - tile_row * params.tiles_x;
    var b: Block;
    b.col0 = tile_col * TILE + lid.x * BLOCK;
    b.row0 = tile_row * TILE + lid.y * BLOCK;
    return b;
}

// Stores the block into the band: added to what is there with `accumulate` (a literal at
// each call: lavapipe runs both sides of a uniform branch, so a run-time flag made the
// overwriting pass pay for the read-modify-write, BENCHMARKS.md), else overwriting.
fn store_block(b: Block, accumulate: bool) {
    let band_end = min(params.band_row0 + params.band_rows, params.height_px);
    for (var r = 0u; r < BLOCK; r = r + 1u) {
        let row = b.row0 + r;
        for (var c = 0u; c < BLOCK; c = c + 1u) {
            let col = b.col0 + c;
            if (col < params.width_px && row < band_end) {
                let idx = (row - params.band_row0) * params.width_px + col;
                if (accumulate) {
                    expected_e[idx] = expected_e[idx] + b.acc[r][c];
                } else {
                    expected_e[idx] = b.acc[r][c];
                }
            }
        }
    }
}

// The detector's texture of the band's signal (gpu::detector: QUAD_TEXTURE_WIDTH texels a row,
// four pixels a texel), which `main_quads` writes instead of the band's buffer where the host
// allows it (gpu::renderer: one chunk, a width that is a multiple of 4, so that each block row
// is one texel).
const QUAD_TEXTURE_WIDTH: u32 = 1024u;
@group(0) @binding(7) var signal_quads_out: texture_storage_2d<rgba32float, write>;

// Stores the block into `signal_quads_out`, a texel a row.
fn store_block_quads(b: Block) {
    let band_end = min(params.band_row0 + params.band_rows, params.height_px);
    for (var r = 0u; r < BLOCK; r = r + 1u) {
        let row = b.row0 + r;
        if (b.col0 < params.width_px && row < band_end) {
            let q = ((row - params.band_row0) * params.width_px + b.col0) / 4u;
            textureStore(signal_quads_out, vec2<u32>(q % QUAD_TEXTURE_WIDTH, q / QUAD_TEXTURE_WIDTH), b.acc[r]);
        }
    }
}

fn tile_pass(wg: vec3<u32>, nwg: vec3<u32>, lid: vec3<u32>, accumulate: bool) {
    let tile = active_tile(wg, nwg);
    if (tile == NO_TILE) {
        return;
    }
    store_block(render_block(tile, lid), accumulate);
}

// The first chunk of stars: overwrites its tiles.
@compute @workgroup_size(4, 4, 1)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    tile_pass(wg, nwg, lid, false);
}

// Later chunks: add to the tiles.
@compute @workgroup_size(4, 4, 1)
fn accumulate(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    tile_pass(wg, nwg, lid, true);
}

// The only chunk, into the detector's signal texture.
@compute @workgroup_size(4, 4, 1)
fn main_quads(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let tile = active_tile(wg, nwg);
    if (tile == NO_TILE) {
        return;
    }
    store_block_quads(render_block(tile, lid));
}

// Zeros over the listed tiles of the detector's signal texture: the tiles an earlier frame
// wrote that this one does not (gpu::renderer keeps the texture's other texels zero). Not
// `main_quads` with a flag, as `tile_pass` takes one: this entry point binds only the params,
// the tile list and the texture, and naga counts the resources of a branch a literal rules
// out as used.
@compute @workgroup_size(4, 4, 1)
fn zero_quads(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let tile = active_tile(wg, nwg);
    if (tile == NO_TILE) {
        return;
    }
    store_block_quads(block_of(tile, lid));
}
