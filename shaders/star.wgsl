// star.wgsl: the star pass. Expected electrons per pixel from a list of stars with a circular
// Gaussian PSF, integrated exactly over each pixel's area (products of erf differences).
// CPU twin: src/model/star.rs. Pipeline: gpu::StarPipeline, label "starplate.star".
//
// Units: pixels (0-based, pixel i covers [i-1/2, i+1/2), DESIGN.md section 4) and electrons.
// Work: one workgroup per 16x16 tile that some star touches (the host's list of active tiles;
// the band is cleared first, so an empty tile is exact zeros without a workgroup: on lavapipe
// the empty tiles' stores had cost more than the stars, BENCHMARKS.md), gathering the stars
// binned to that tile (CSR lists built on the CPU in star order). Each workgroup writes only
// its own tile, so no atomics are needed and each pixel sums its stars in star order, as the
// CPU twin does. The tile pass itself (active tiles, block stores, the `main` and
// `accumulate` entry points) is common/tile_pass.wgsl, which the host appends.
// Each invocation renders a 4x4 pixel block from 4 column and 4 row factors (separability),
// computed from 5 shared pixel edges each. Sharing factors across invocations through
// workgroup memory needs barriers, which cost lavapipe many times the whole pass
// (BENCHMARKS.md "Shader design figures").
// Bindings: 0 params (uniform), 1 stars, 2 tile_offsets (the CSR offsets, then from
// params.active_at the band's active tiles), 3 tile_stars, 4 expected_e (band); 7 the
// detector's signal texture (`main_quads`; common/tile_pass.wgsl).

struct StarParams {
    width_px: u32,
    height_px: u32,
    band_row0: u32,
    band_rows: u32,
    tiles_x: u32,
    // Selects the host's entry point (`accumulate` for a nonzero value); unread here.
    accumulate: u32,
    active_at: u32,
    active_count: u32,
}

struct Star {
    box_x0: i32,
    box_y0: i32,
    box_x1: i32,
    box_y1: i32,
    dx_px: f32,
    dy_px: f32,
    electrons_e: f32,
    inv_sigma_sqrt2_per_px: f32,
}

@group(0) @binding(0) var<uniform> params: StarParams;
// Read as two vec4 words a star (`star_at`): lavapipe pays per storage access, and a struct
// load is one access a member.
@group(0) @binding(1) var<storage, read> stars: array<vec4<u32>>;

// Star `i` of `stars` (the host's `GpuStar`, 32 bytes: four i32 then four f32).
fn star_at(i: u32) -> Star {
    let a = stars[2u * i];
    let b = bitcast<vec4<f32>>(stars[2u * i + 1u]);
    let box = bitcast<vec4<i32>>(a);
    return Star(box.x, box.y, box.z, box.w, b.x, b.y, b.z, b.w);
}
@group(0) @binding(2) var<storage, read> tile_offsets: array<u32>;
@group(0) @binding(3) var<storage, read> tile_stars: array<u32>;
@group(0) @binding(4) var<storage, read_write> expected_e: array<f32>;

const TILE: u32 = 16u;
// erfc(x) for x >= 0 with fractional error < 1.2e-7 (Numerical Recipes, Press et al., 2nd ed.,
// section 6.2, Chebyshev fit "erfcc"). Relative accuracy in the tail keeps faint wings exact.
fn erfc_pos(x: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.5 * x);
    let poly = -1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 +
        t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 +
        t * (-0.82215223 + t * 0.17087277))))))));
    return t * exp(-x * x + poly);
}

// (erf(b) - erf(a)) / 2 for a <= b, given ea = erfc(|a|) and eb = erfc(|b|): erfc of
// non-negative arguments only, so that neither tail loses its digits to cancellation.
fn half_erf_diff(a: f32, b: f32, ea: f32, eb: f32) -> f32 {
    if (a >= 0.0) {
        return 0.5 * (ea - eb);
    }
    if (b <= 0.0) {
        return 0.5 * (eb - ea);
    }
    return 0.5 * (2.0 - ea - eb);
}

// Shares of a unit 1-D Gaussian centred at `d` (px from the box origin) in the four pixels
// i0 .. i0 + 3 (indices relative to the box origin), zero for pixels outside [0, last]. The
// five pixel edges are shared, so five erfc evaluations serve four pixels.
fn pixel_fractions4(i0: i32, last: i32, d: f32, inv_s: f32) -> vec4<f32> {
    var t: array<f32, 5>;
    var e: array<f32, 5>;
    for (var k = 0; k < 5; k = k + 1) {
        t[k] = (f32(i0 + k) - 0.5 - d) * inv_s;
        e[k] = erfc_pos(abs(t[k]));
    }
    var f = vec4<f32>(0.0);
    for (var k = 0; k < 4; k = k + 1) {
        let i = i0 + k;
        if (i >= 0 && i <= last) {
            f[k] = half_erf_diff(t[k], t[k + 1], e[k], e[k + 1]);
        }
    }
    return f;
}

// Each invocation renders a 4x4 block of its tile: a 16x16 tile is a 4x4 workgroup.
const BLOCK: u32 = 4u;

// Word i of `tile_offsets` (common/tile_pass.wgsl's tile lookup).
fn tile_word(i: u32) -> u32 {
    return tile_offsets[i];
}

// The sums of block `lid` of tile `tile` over the tile's stars, in star order.
fn render_block(tile: u32, lid: vec3<u32>) -> Block {
    var b = block_of(tile, lid);
    let end = tile_offsets[tile + 1u];
    for (var entry = tile_offsets[tile]; entry < end; entry = entry + 1u) {
        let s = star_at(tile_stars[entry]);
        let fx = pixel_fractions4(i32(b.col0) - s.box_x0, s.box_x1 - s.box_x0, s.dx_px, s.inv_sigma_sqrt2_per_px);
        let fy = s.electrons_e * pixel_fractions4(i32(b.row0) - s.box_y0, s.box_y1 - s.box_y0, s.dy_px, s.inv_sigma_sqrt2_per_px);
        for (var r = 0; r < 4; r = r + 1) {
            b.acc[r] = b.acc[r] + fy[r] * fx;
        }
    }
    return b;
}
