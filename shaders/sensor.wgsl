// sensor.wgsl: the sensor's response and defects, fused into the detector pass.
// CPU twin: src/model/sensor.rs (the model is stated there). Appended by the host to
// detector.wgsl (`gpu::shaders::detector`), whose bindings it uses; pipeline
// gpu::DetectorPipeline, label "starplate.detector".
//
// Why fused: on lavapipe a separate pass over the frame costs a whole band's read-modify-write
// (BENCHMARKS.md), more than the sensor terms' budget over the plain detector pass. The detector
// reads each pixel's star signal anyway; with SENSOR it also reads the pixel's fixed-pattern
// word and digitises r = max(g (s + sky) + dark d - B, 0) (B the background it draws from its
// table), or no charge for a dead pixel (g = 0). Only sparse work runs as passes of its own:
// - `deposit` (before the detector's main pass), one invocation per cosmic-ray deposit (each
//   pixel at most once): s += e / g on a live pixel, so that g (s + sky) gains exactly e.
// - The detector's `ptrs` pass lists, instead of digitising, every pair holding a pixel above
//   full well when blooming is on (every such pixel is a PTRS pixel: full well >= 30 e-); each
//   listed column gets its first and last such row (`mark`).
// - `bloom_columns`, one invocation per listed column: the blooming walk of the CPU twin, from
//   the column's first pixel above full well until the last one has passed and nothing is
//   carried. A pixel it changes is stored in place as -(r + 2) (final; below any signal) and
//   its pair is listed once for the detector's `redo` pass, which digitises it again: every
//   draw is keyed by its pair, so a pair digitised twice gets the same noise.
// sensor_words (binding 4, read as u32 pairs): the column offsets (f32 bits, `width` words,
// padded to a pair), then from pair params.pattern0 the band's pattern (g | d << 16 as f16, a
// word a pixel, padded to a pair), then the deposits (band pixel, e bits), a pair each.
// expected_e is read as pairs too (an 8-byte load a pixel pair).
// lists (binding 3): the PTRS list (count, pairs) at 0; at params.bloom0 the bloom list (count,
// `width` columns, per column band_rows - first row, per column last row + 1); at params.redo0
// the redo list (count, up to params.redo_cap pairs; a longer count means redo every pair).

// Two non-negative finite f16 (low half g, high half d) to f32, exactly: the f16 exponent and
// mantissa shifted into an f32's and rescaled by 2^(127 - 15) (subnormals come out right too).
fn unpack_gd(w: u32) -> vec2<f32> {
    let bits = vec2<u32>(w & 0x7fffu, (w >> 16u) & 0x7fffu) << vec2<u32>(13u);
    return bitcast<vec2<f32>>(bits) * 5.192296858534828e33;
}

// A stored signal at or below this is a final excess r, stored as -(r + 2).
const FINAL_BELOW_E: f32 = -1.5;

fn signal_at(p: u32) -> f32 {
    return expected_e[p >> 1u][p & 1u];
}

fn set_signal(p: u32, v: f32) {
    expected_e[p >> 1u][p & 1u] = v;
}

// Word `k` of sensor_words (which is read as pairs).
fn word(k: u32) -> u32 {
    return sensor_words[k >> 1u][k & 1u];
}

// The excess r >= 0 over the background of a pixel of stored signal v and pattern word gd, or
// -1 for a dead pixel.
fn excess_of(v: f32, gd_word: u32) -> f32 {
    // Branch-free (selects): lavapipe runs both sides of a branch anyway.
    let gd = unpack_gd(gd_word);
    let r = max(gd.x * (v + params.sky_e) + params.dark_e * gd.y - params.background_e, 0.0);
    return select(select(r, -v - 2.0, v <= FINAL_BELOW_E), -1.0, gd.x == 0.0);
}

// The excess of band pixel p (see `excess_of`).
fn excess(p: u32) -> f32 {
    if (!SENSOR) {
        return signal_at(p);
    }
    return excess_of(signal_at(p), word(2u * params.pattern0 + p));
}

// Lists column c of the band (once: only the first atomicMax sees 0) and widens its rows to i.
fn mark(c: u32, i: u32) {
    let b = params.bloom0;
    let w = params.width_px;
    let old = atomicMax(&lists[b + 1u + w + c], params.band_rows - i);
    atomicMax(&lists[b + 1u + 2u * w + c], i + 1u);
    if (old == 0u) {
        let k = atomicAdd(&lists[b], 1u);
        atomicStore(&lists[b + 1u + k], c);
    }
}

@compute @workgroup_size(64, 1, 1)
fn deposit(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    if (k >= params.n_deposits) {
        return;
    }
    let d = sensor_words[params.pattern0 + (params.band_pixels + 1u) / 2u + k];
    let p = d.x;
    let g = unpack_gd(word(2u * params.pattern0 + p)).x;
    if (g > 0.0) {
        set_signal(p, signal_at(p) + bitcast<f32>(d.y) / g);
    }
}

// Stores the final excess r of band pixel p and lists its pair for `redo` the first time.
fn store_final(p: u32, r: f32) {
    if (signal_at(p) > FINAL_BELOW_E) {
        let k = atomicAdd(&lists[params.redo0], 1u);
        if (k < params.redo_cap) {
            atomicStore(&lists[params.redo0 + 1u + k], p / 2u);
        }
    }
    set_signal(p, -(r + 2.0));
}

// The walk of one listed column (grid-stride over the list; its length is only known here).
@compute @workgroup_size(64, 1, 1)
fn bloom_columns(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let w = params.width_px;
    let b = params.bloom0;
    let fw = params.full_well_e;
    let base = params.background_e;
    let n = atomicLoad(&lists[b]);
    for (var k = gid.x; k < n; k = k + nwg.x * 64u) {
        let c = atomicLoad(&lists[b + 1u + k]);
        let first = params.band_rows - atomicLoad(&lists[b + 1u + w + c]);
        let last = atomicLoad(&lists[b + 1u + 2u * w + c]) - 1u;
        var carry = 0.0;
        for (var i = first; i < params.band_rows; i = i + 1u) {
            if (i > last && carry == 0.0) {
                break;
            }
            let p = i * w + c;
            let r = excess(p);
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
                    let rj = excess(pj);
                    if (rj < 0.0) {
                        continue;
                    }
                    let room = fw - (rj + base);
                    if (room >= up) {
                        store_final(pj, rj + up);
                        up = 0.0;
                    } else if (room > 0.0) {
                        store_final(pj, rj + room);
                        up = up - room;
                    }
                }
            }
            let r_new = max(q - base, 0.0);
            if (r_new != r) {
                store_final(p, r_new);
            }
        }
    }
}
