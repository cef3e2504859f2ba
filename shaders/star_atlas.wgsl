// star_atlas.wgsl: the star pass through the PSF atlas. Expected electrons per pixel from a
// list of stars, each drawn with the atlas PSF of its field (bilinear between the four nearest
// field nodes), integrated exactly over each pixel from the nodes' summed-area tables.
// CPU twin: src/optics/atlas.rs `render_expected`. Pipeline: gpu::StarAtlasPipeline, label
// "starplate.star_atlas".
//
// Work as in star.wgsl: one 4x4 workgroup per 16x16 tile, each invocation a 4x4 pixel block,
// gathering the stars binned to its tile. A block's 5 x 5 pixel corners are shared: the
// node-weighted table integral F is evaluated there once (4 reads per node per corner), and a
// pixel is F(x1,y1) − F(x0,y1) − F(x1,y0) + F(x0,y0). Outside a star's footprint both edges
// clamp to the table's border and the difference is exactly 0.
// Bindings: 0 params (uniform), 1 stars, 2 tiles (CSR offsets, then entries), 3 sat, 4 expected_e.

struct AtlasParams {
    width_px: u32,
    height_px: u32,
    band_row0: u32,
    band_rows: u32,
    tiles_x: u32,
    // Index of the first CSR entry in `tiles` (the offsets come first).
    entries_at: u32,
    accumulate: u32,
    nodes_x: u32,
    // Table samples a side.
    side: u32,
    // Table samples per px.
    oversample: f32,
    // Coordinate of the table's index-0 edge, px from the star.
    origin_px: f32,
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
    // Lower-left field node, j·nodes_x + i, and the fractions towards i + 1 and j + 1.
    node: u32,
    fx: f32,
    fy: f32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: AtlasParams;
@group(0) @binding(1) var<storage, read> stars: array<AtlasStar>;
@group(0) @binding(2) var<storage, read> tiles: array<u32>;
@group(0) @binding(3) var<storage, read> sat: array<f32>;
@group(0) @binding(4) var<storage, read_write> expected_e: array<f32>;

const TILE: u32 = 16u;
const BLOCK: u32 = 4u;

// ∫ of a node's PSF over [0, tx) x [0, ty) (table units): the SAT, bilinearly.
fn integral(base: u32, tx_in: f32, ty_in: f32) -> f32 {
    let s = f32(params.side);
    let tx = clamp(tx_in, 0.0, s);
    let ty = clamp(ty_in, 0.0, s);
    let x0 = min(u32(floor(tx)), params.side - 1u);
    let y0 = min(u32(floor(ty)), params.side - 1u);
    let ax = tx - f32(x0);
    let ay = ty - f32(y0);
    let stride = params.side + 1u;
    let i = base + y0 * stride + x0;
    let a = sat[i];
    let b = sat[i + 1u];
    let c = sat[i + stride];
    let d = sat[i + stride + 1u];
    return (1.0 - ay) * ((1.0 - ax) * a + ax * b) + ay * ((1.0 - ax) * c + ax * d);
}

@compute @workgroup_size(4, 4, 1)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let tile_row = params.band_row0 / TILE + wg.y;
    let tile = tile_row * params.tiles_x + wg.x;
    let col0 = wg.x * TILE + lid.x * BLOCK;
    let row0 = tile_row * TILE + lid.y * BLOCK;
    let table = (params.side + 1u) * (params.side + 1u);
    var acc: array<vec4<f32>, 4>;
    let end = tiles[tile + 1u];
    for (var entry = tiles[tile]; entry < end; entry = entry + 1u) {
        let s = stars[tiles[params.entries_at + entry]];
        // A block that misses the star's footprint gets exactly 0 from it: skip it.
        if (i32(col0) > s.box_x1 || i32(col0 + BLOCK) <= s.box_x0 || i32(row0) > s.box_y1 || i32(row0 + BLOCK) <= s.box_y0) {
            continue;
        }
        // Table coordinates of the block's pixel edges (edge k of column col0 + k is col − ½).
        var ex: array<f32, 5>;
        var ey: array<f32, 5>;
        for (var k = 0; k < 5; k = k + 1) {
            ex[k] = (f32(i32(col0) - s.box_x0 + k) - 0.5 - s.dx_px - params.origin_px) * params.oversample;
            ey[k] = (f32(i32(row0) - s.box_y0 + k) - 0.5 - s.dy_px - params.origin_px) * params.oversample;
        }
        let w = array<f32, 4>((1.0 - s.fx) * (1.0 - s.fy), s.fx * (1.0 - s.fy), (1.0 - s.fx) * s.fy, s.fx * s.fy);
        let nodes = array<u32, 4>(s.node, s.node + 1u, s.node + params.nodes_x, s.node + params.nodes_x + 1u);
        var f: array<array<f32, 5>, 5>;
        for (var n = 0; n < 4; n = n + 1) {
            if (w[n] == 0.0) {
                continue;
            }
            let base = nodes[n] * table;
            for (var r = 0; r < 5; r = r + 1) {
                for (var c = 0; c < 5; c = c + 1) {
                    f[r][c] = f[r][c] + w[n] * integral(base, ex[c], ey[r]);
                }
            }
        }
        for (var r = 0; r < 4; r = r + 1) {
            let v = vec4<f32>(
                f[r + 1][1] - f[r][1] - f[r + 1][0] + f[r][0],
                f[r + 1][2] - f[r][2] - f[r + 1][1] + f[r][1],
                f[r + 1][3] - f[r][3] - f[r + 1][2] + f[r][2],
                f[r + 1][4] - f[r][4] - f[r + 1][3] + f[r][3],
            );
            acc[r] = acc[r] + s.electrons_e * v;
        }
    }

    let band_end = min(params.band_row0 + params.band_rows, params.height_px);
    for (var r = 0u; r < BLOCK; r = r + 1u) {
        let row = row0 + r;
        for (var c = 0u; c < BLOCK; c = c + 1u) {
            let col = col0 + c;
            if (col < params.width_px && row < band_end) {
                let idx = (row - params.band_row0) * params.width_px + col;
                if (params.accumulate != 0u) {
                    expected_e[idx] = expected_e[idx] + acc[r][c];
                } else {
                    expected_e[idx] = acc[r][c];
                }
            }
        }
    }
}
