// sensor.wgsl: the sensor's response and defects, between the star and detector passes.
// CPU twin: src/model/sensor.rs (the model is stated there). Pipeline: gpu::SensorPipeline,
// label "starplate.sensor".
//
// One invocation per column walks the band's rows in order (blooming moves charge along a
// column, so a column is one sequential walk). Per pixel: lambda = g (s + sky) + dark d +
// cosmic, with g and d from the fixed pattern (two f16 per pixel); the output, in place, is
// r = lambda - base (the detector adds Poisson(base) from its table), or -1 for a dead pixel.
// Bindings: 0 params (uniform), 1 signal (band, f32, in place), 2 pattern (band, g | d << 16 as
// f16), 3 cosmic: width + 1 column offsets into the (row, bitcast e) pairs that follow them.

struct SensorParams {
    width_px: u32,
    band_rows: u32,
    flags: u32,
    _pad0: u32,
    sky_e: f32,
    dark_e: f32,
    base_e: f32,
    full_well_e: f32,
}

@group(0) @binding(0) var<uniform> params: SensorParams;
@group(0) @binding(1) var<storage, read_write> signal: array<f32>;
@group(0) @binding(2) var<storage, read> pattern: array<u32>;
@group(0) @binding(3) var<storage, read> cosmic: array<u32>;

const FLAG_BLOOMING: u32 = 1u;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let w = params.width_px;
    if (c >= w) {
        return;
    }
    let fw = params.full_well_e;
    let base = params.base_e;
    let blooming = (params.flags & FLAG_BLOOMING) != 0u;
    // This column's cosmic-ray deposits, in row order.
    var next = cosmic[c];
    let end = cosmic[c + 1u];
    var carry = 0.0;
    for (var i = 0u; i < params.band_rows; i = i + 1u) {
        let p = i * w + c;
        var deposit = 0.0;
        if (next < end && cosmic[w + 1u + 2u * next] == i) {
            deposit = bitcast<f32>(cosmic[w + 2u + 2u * next]);
            next = next + 1u;
        }
        let gd = unpack2x16float(pattern[p]);
        if (gd.x == 0.0) {
            signal[p] = -1.0;
            continue;
        }
        let lambda = gd.x * (signal[p] + params.sky_e) + params.dark_e * gd.y + deposit;
        var q = lambda + carry;
        carry = 0.0;
        if (blooming && q > fw) {
            // The pixel's own excess splits; charge carried from above goes on down.
            let own = max(lambda - fw, 0.0);
            carry = q - fw - 0.5 * own;
            q = fw;
            var up = 0.5 * own;
            var j = i;
            while (up > 0.0 && j > 0u) {
                j = j - 1u;
                let pj = j * w + c;
                let r = signal[pj];
                if (r < 0.0) {
                    continue;
                }
                let room = fw - (r + base);
                if (room >= up) {
                    signal[pj] = r + up;
                    up = 0.0;
                } else if (room > 0.0) {
                    signal[pj] = r + room;
                    up = up - room;
                }
            }
        }
        signal[p] = max(q - base, 0.0);
    }
}
