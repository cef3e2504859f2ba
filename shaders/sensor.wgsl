// sensor.wgsl: the sensor's response and defects, between the star and detector passes.
// CPU twin: src/model/sensor.rs (the model is stated there). Pipeline: gpu::SensorPipeline,
// label "starplate.sensor".
//
// Three entry points, in this order, over one band:
// - `response`, 16 pixels an invocation: lambda = g (s + sky) + dark d, with g and d from the
//   fixed pattern (two f16 per pixel); writes r = max(lambda - base, 0) in place (the detector
//   adds Poisson(base) from its table), or -1 for a dead pixel.
// - `deposit`, one invocation per cosmic-ray deposit (each pixel at most once, so no races):
//   r += e on a live pixel.
// - `bloom`, one invocation per *listed* column: the column walk of the blooming model. The
//   first two passes list each column holding a pixel above full well once, with its first and
//   last such row, so the walk runs only there (from the first such row, until the last one
//   has passed and nothing is carried). A column walk is sequential and cost ~150 ms a
//   2048^2 frame when every column walked every pixel (BENCHMARKS.md); star cores above full
//   well touch a few columns.
// Bindings: 0 params (uniform), 1 signal (band, f32, in place), 2 pattern (band, g | d << 16 as
// f16), 3 cosmic ((band pixel, bitcast e) pairs), 4 bloom (the list: its length, then `width`
// columns, then per column band_rows - first row and last row + 1, all zero-initialised).

struct SensorParams {
    width_px: u32,
    band_rows: u32,
    flags: u32,
    n_deposits: u32,
    sky_e: f32,
    dark_e: f32,
    base_e: f32,
    full_well_e: f32,
}

struct BloomList {
    count: atomic<u32>,
    words: array<atomic<u32>>,
}

@group(0) @binding(0) var<uniform> params: SensorParams;
@group(0) @binding(1) var<storage, read_write> signal: array<f32>;
@group(0) @binding(2) var<storage, read> pattern: array<u32>;
@group(0) @binding(3) var<storage, read> cosmic: array<u32>;
@group(0) @binding(4) var<storage, read_write> bloom: BloomList;

const FLAG_BLOOMING: u32 = 1u;

fn blooming() -> bool {
    return (params.flags & FLAG_BLOOMING) != 0u;
}

// Lists column c (once: only the first atomicMax sees 0) and widens its row range to row i.
fn mark(c: u32, i: u32) {
    let w = params.width_px;
    let old = atomicMax(&bloom.words[w + c], params.band_rows - i);
    atomicMax(&bloom.words[2u * w + c], i + 1u);
    if (old == 0u) {
        let k = atomicAdd(&bloom.count, 1u);
        atomicStore(&bloom.words[k], c);
    }
}

// Two non-negative finite f16 (low half g, high half d) to f32, exactly: the f16 exponent and
// mantissa shifted into an f32's and rescaled by 2^(127 - 15) (subnormals come out right too).
// The same values as unpack2x16float and, on lavapipe, the same speed.
fn unpack_gd(w: u32) -> vec2<f32> {
    let bits = vec2<u32>(w & 0x7fffu, (w >> 16u) & 0x7fffu) << vec2<u32>(13u);
    return bitcast<vec2<f32>>(bits) * 5.192296858534828e33;
}

// Each workgroup takes a block of 64 x RESPONSE_PIXELS pixels, lane i every 64th from i (so
// the lanes of one step touch 64 consecutive pixels): lavapipe's cost per workgroup made one
// pixel an invocation cost more than the work itself (BENCHMARKS.md).
const RESPONSE_PIXELS: u32 = 16u;

@compute @workgroup_size(64, 1, 1)
fn response(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let n = params.width_px * params.band_rows;
    let block = (wg.y * nwg.x + wg.x) * 64u * RESPONSE_PIXELS;
    for (var k = 0u; k < RESPONSE_PIXELS; k = k + 1u) {
        let p = block + k * 64u + li;
        if (p >= n) {
            return;
        }
        let gd = unpack_gd(pattern[p]);
        if (gd.x == 0.0) {
            signal[p] = -1.0;
            continue;
        }
        let lambda = gd.x * (signal[p] + params.sky_e) + params.dark_e * gd.y;
        signal[p] = max(lambda - params.base_e, 0.0);
        if (blooming() && lambda > params.full_well_e) {
            mark(p % params.width_px, p / params.width_px);
        }
    }
}

@compute @workgroup_size(64, 1, 1)
fn deposit(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    if (k >= params.n_deposits) {
        return;
    }
    let p = cosmic[2u * k];
    let r = signal[p];
    if (r < 0.0) {
        return;
    }
    let q = r + bitcast<f32>(cosmic[2u * k + 1u]);
    signal[p] = q;
    if (blooming() && q + params.base_e > params.full_well_e) {
        mark(p % params.width_px, p / params.width_px);
    }
}

// The walk of one listed column (grid-stride over the list; its length is only known here).
@compute @workgroup_size(64, 1, 1)
fn bloom_columns(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let w = params.width_px;
    let fw = params.full_well_e;
    let base = params.base_e;
    let n = atomicLoad(&bloom.count);
    for (var k = gid.x; k < n; k = k + nwg.x * 64u) {
        let c = atomicLoad(&bloom.words[k]);
        let first = params.band_rows - atomicLoad(&bloom.words[w + c]);
        let last = atomicLoad(&bloom.words[2u * w + c]) - 1u;
        var carry = 0.0;
        for (var i = first; i < params.band_rows; i = i + 1u) {
            if (i > last && carry == 0.0) {
                break;
            }
            let p = i * w + c;
            let r = signal[p];
            if (r < 0.0) {
                continue;
            }
            let lambda = r + base;
            var q = lambda + carry;
            carry = 0.0;
            if (q > fw) {
                // The pixel's own excess splits; charge carried from above goes on down.
                let own = max(lambda - fw, 0.0);
                carry = q - fw - 0.5 * own;
                q = fw;
                var up = 0.5 * own;
                var j = i;
                while (up > 0.0 && j > 0u) {
                    j = j - 1u;
                    let pj = j * w + c;
                    let rj = signal[pj];
                    if (rj < 0.0) {
                        continue;
                    }
                    let room = fw - (rj + base);
                    if (room >= up) {
                        signal[pj] = rj + up;
                        up = 0.0;
                    } else if (room > 0.0) {
                        signal[pj] = rj + room;
                        up = up - room;
                    }
                }
            }
            signal[p] = max(q - base, 0.0);
        }
    }
}
