// detector.wgsl: the detector pass. Expected electrons -> digital numbers (ADU).
// CPU twin: src/model/detector.rs. Pipeline: gpu::DetectorPipeline, label "starplate.detector".
// Prepended at load time: common/rng.wgsl (Philox4x32-10).
//
// Per pixel: lambda = signal + uniform background (e-); n ~ Poisson(lambda) (exact inversion for
// lambda < 30, exact transformed rejection PTRS above, Hoermann 1993); n = min(n, full well);
// e = n + read_noise * N(0,1); adu = clamp(round(e / gain + bias), 0, 2^bits - 1).
// Work: the codes of a pixel *pair* (global pixels 2p and 2p+1) pack into one u32, so that
// readback moves 2 bytes a pixel; `main` takes two pairs an invocation. Random draws are keyed
// by (seed; pair, frame, purpose, draw), independent of how the frame is split into bands.
// Entry points: `main` digitises every pair whose pixels both have lambda < 30 (inversion
// only) and appends the others to a list (their words placeholders); `ptrs` then digitises
// the listed pairs with PTRS (and `redo`, after the sensor's `deposit` and `bloom_columns`, the
// pairs a bloom changed).
// lavapipe runs both sides of every branch under a lane mask, so PTRS code in the main pass
// would cost every pixel (BENCHMARKS.md has the figures); the list holds only star cores (~1 %).
// Results do not depend on the list's order: every draw is keyed by its pixel pair.
// COLUMN_TERMS (a const the host prepends, `gpu::shaders::detector`): the column bias offsets
// and the ADC's nonlinearity are compiled in only when a frame has them, because lavapipe pays
// for code under a branch even when no lane takes it (BENCHMARKS.md).
// UNIFORM_COLUMNS (also the host's): the offsets are read from a uniform block (frames up to
// MAX_UNIFORM_COLUMNS wide) instead of storage; on lavapipe a storage gather a pixel costs far
// more than a uniform one. SENSOR: the sensor terms (sensor.wgsl).
// BACKGROUND_TABLES: the host has the background's Poisson tables (else the main pass inverts
// the whole mean sequentially); the variants are `gpu::shaders::DetectorVariant`.
// Bindings: 0 params (uniform), 1 expected_e (band, f32), 2 frame_adu (band, packed u16 pairs),
// 3 ptrs (the list's length, atomic, then band-local pair indices), 4 column_offset_adu (per
// column bias offsets of the fixed pattern, f32), 5 bg_cdf (uniform: Poisson CDF of the
// background mean, 64 entries, padded with 2.0, up to 64 tables of a ladder): pixels without
// signal (most of a frame) invert it by its guide (binding 9; with SENSOR, each ladder
// table's) instead of a ~lambda-step loop; 6 columns (uniform: the column
// offsets again, for UNIFORM_COLUMNS); 7 and 8 the band's signal and pattern as textures; 9
// the guide tables of the background's tables (uniform, `background_guided`, `ladder_guided`).

struct DetectorParams {
    band_pixel0: u32,
    band_pixels: u32,
    seed_lo: u32,
    seed_hi: u32,
    frame: u32,
    flags: u32,
    width_px: u32,
    band_rows: u32,
    background_e: f32,
    gain_e_per_adu: f32,
    bias_adu: f32,
    read_noise_e: f32,
    full_well_e: f32,
    adc_max_adu: f32,
    adc_inl_adu: f32,
    sky_e: f32,
    pattern0: u32,
    n_deposits: u32,
    bloom0: u32,
    redo0: u32,
    redo_cap: u32,
    // 1 / gain_e_per_adu and 1 / adc_max_adu (a multiply is cheaper than a divide a pixel).
    inv_gain_adu_per_e: f32,
    dark_e: f32,
    inv_adc_max: f32,
    // The ladder of background tables B + j·δ (model::detector::set_background).
    table_step_e: f32,
    inv_table_step: f32,
    tables: u32,
    _pad_t: u32,
}

@group(0) @binding(0) var<uniform> params: DetectorParams;
// The star signal (e-); the sensor's entry points write into it (sensor.wgsl).
@group(0) @binding(1) var<storage, read_write> expected_e: array<vec2<f32>>;
// Two pairs' words a vec2 (the main pass stores both at once; lavapipe pays per store);
// word p is frame_adu[p / 2][p % 2]. The host pads the buffer to whole vec2s.
@group(0) @binding(2) var<storage, read_write> frame_adu: array<vec2<u32>>;
// The PTRS list at 0 (its length, then band-local pair indices), and the sensor's lists.
@group(0) @binding(3) var<storage, read_write> lists: array<atomic<u32>>;
// Per column bias offset, ADU, as f32 bits (zeros without a fixed pattern), then with SENSOR
// the fixed pattern and the deposits (sensor.wgsl).
@group(0) @binding(4) var<storage, read> sensor_words: array<vec2<u32>>;

// The uniform copy of the column offsets: 16 KiB, the smallest uniform binding an adapter
// may offer.
const MAX_UNIFORM_COLUMNS: u32 = 4096u;
struct ColumnOffsets {
    v: array<vec4<f32>, 1024>,
}
@group(0) @binding(6) var<uniform> columns: ColumnOffsets;

// The main and PTRS passes read a band's signal and pattern as textures of pixel pairs,
// PAIR_TEXTURE_WIDTH pairs a row, two pairs a texel (gpu::detector copies them there):
// lavapipe vectorises `textureLoad`, where a storage load runs lane by lane (BENCHMARKS.md).
// The other entry points, which change the signal or read it after, use the buffers.
const PAIR_TEXTURE_WIDTH: u32 = 2048u;
const QUAD_TEXTURE_WIDTH: u32 = PAIR_TEXTURE_WIDTH / 2u;
@group(0) @binding(7) var signal_quads: texture_2d<f32>;
@group(0) @binding(8) var pattern_quads: texture_2d<u32>;

// The texel of band-local pairs 2q and 2q + 1.
fn quad_texel(quad: u32) -> vec2<u32> {
    return vec2<u32>(quad % QUAD_TEXTURE_WIDTH, quad / QUAD_TEXTURE_WIDTH);
}

fn column_offset_adu(c: u32) -> f32 {
    if (UNIFORM_COLUMNS) {
        return columns.v[c >> 2u][c & 3u];
    }
    return bitcast<f32>(sensor_words[c >> 1u][c & 1u]);
}
// A uniform block (storage bindings are limited to 4 a stage on downlevel adapters): up to 64
// tables of 64 f32 (16 KiB), as vec4 (uniform arrays have a 16-byte stride).
struct BackgroundCdf {
    v: array<vec4<f32>, 1024>,
}
@group(0) @binding(5) var<uniform> bg_cdf_block: BackgroundCdf;

fn bg_cdf(i: u32) -> f32 {
    return bg_cdf_block.v[i / 4u][i % 4u];
}

// The guide tables (model::detector::background_guide, which says why each step is exact):
// for the plain variant, table 0's, BACKGROUND_GUIDE_LEN u32, 16 KiB of uniforms; for the
// sensor variant, each ladder table's 64 (ladder_guided). Entry i,
// for the 21-bit words m with m >> 9 == i: bits 22-27 the smallest k with table[k] >= i/G,
// bits 0-21 the threshold T of the one table value inside the bucket (2^22 - 1 for none: the
// count is k + (2m + 1 > T)), GUIDE_SEARCH when two or more lie inside (the tails only).
const BACKGROUND_GUIDE_LEN: u32 = 4096u;
const GUIDE_SEARCH: u32 = 0x80000000u;
const GUIDE_THRESHOLD: u32 = 0x3FFFFFu;
struct BackgroundGuide {
    v: array<vec4<u32>, 1024>,
}
@group(0) @binding(9) var<uniform> bg_guide_block: BackgroundGuide;

fn bg_guide(i: u32) -> u32 {
    return bg_guide_block.v[i / 4u][i % 4u];
}

// Both pixels' counts of table 0 by its guide, from their 21-bit words `m` (uniforms `u`):
// the smallest k with u <= table[k], the count of entries below u, as the 6-step bisection
// this replaced (model::detector::guided_lower_bound mirrors this and is tested against that
// count for every word), from one uniform gather a pixel where the bisection made six; the step loop runs only while some lane's bucket holds two table
// values (a few buckets of the tails).
fn background_guided(m: vec2<u32>, u: vec2<f32>) -> vec2<f32> {
    return guided(vec2<u32>(0u), m >> vec2<u32>(9u), m, u);
}

// The sensor variant's: each pixel's table j of the ladder by its 64-bucket guide at j * 64
// (model::detector::ladder_guides; the same steps).
fn ladder_guided(j: vec2<u32>, m: vec2<u32>, u: vec2<f32>) -> vec2<f32> {
    let base = j * 64u;
    return guided(base, base + (m >> vec2<u32>(15u)), m, u);
}

// The guided search of both pixels: guide entries `entry`, their tables at `table0`.
fn guided(table0: vec2<u32>, entry: vec2<u32>, m: vec2<u32>, u: vec2<f32>) -> vec2<f32> {
    let g = vec2<u32>(bg_guide(entry.x), bg_guide(entry.y));
    var k = (g >> vec2<u32>(22u)) & vec2<u32>(0x3Fu);
    var go = (g & vec2<u32>(GUIDE_SEARCH)) != vec2<u32>(0u);
    let above = (2u * m + 1u) > (g & vec2<u32>(GUIDE_THRESHOLD));
    k = select(k, k + 1u, above & !go);
    loop {
        if (!any(go)) {
            break;
        }
        go = go & (u > vec2<f32>(bg_cdf(table0.x + k.x), bg_cdf(table0.y + k.y)));
        k = select(k, k + 1u, go);
    }
    return vec2<f32>(k);
}

const PURPOSE_PIXEL_PAIR: u32 = 1u;
const PURPOSE_PTRS0: u32 = 2u;
const FLAG_SHOT_NOISE: u32 = 1u;
const FLAG_READ_NOISE: u32 = 2u;
const FLAG_BLOOMING: u32 = 8u;
// Below this mean the Poisson count is drawn by inversion, above it by PTRS (valid for >= 10).
const PTRS_MIN_MEAN_E: f32 = 30.0;
// PTRS accepts about 9 attempts in 10; 32 rejections in a row have probability below 1e-30.
const PTRS_MAX_ATTEMPTS: u32 = 32u;
const TWO_PI: f32 = 6.283185307179586;

fn key() -> vec2<u32> {
    return vec2<u32>(params.seed_lo, params.seed_hi);
}

// Inversion by sequential search from k = 0; for lambda < 30 it ends within lambda + a few
// steps. The f32 CDF accumulates at most ~4e-6 of rounding over its <= 100 terms.
fn poisson_inversion(lambda: f32, u: f32) -> f32 {
    var k = 0.0;
    var p = exp(-lambda);
    var cdf = p;
    while (u > cdf && k < 200.0) {
        k = k + 1.0;
        p = p * lambda / k;
        cdf = cdf + p;
    }
    return k;
}

// d - (1 + d) ln(1 + d), by its Taylor series near 0 (no cancellation), else directly.
fn stirling_g(d: f32) -> f32 {
    if (abs(d) < 0.25) {
        return d * d * (-1.0 / 2.0 + d * (1.0 / 6.0 + d * (-1.0 / 12.0 + d * (1.0 / 20.0 +
            d * (-1.0 / 30.0 + d * (1.0 / 42.0 + d * (-1.0 / 56.0 + d * (1.0 / 72.0 - d / 90.0))))))));
    }
    return d - (1.0 + d) * log(1.0 + d);
}

// ln P(k; lambda) = -lambda + k ln(lambda) - ln(k!), written for f32: for k >= 10 Stirling's
// series is expanded around lambda so the large terms cancel analytically, not numerically.
fn log_poisson_pmf(k: f32, lambda: f32) -> f32 {
    if (k < 10.0) {
        var ln_fact = array<f32, 10>(0.0, 0.0, 0.6931471806, 1.7917594692, 3.1780538303,
            4.7874917428, 6.5792512120, 8.5251613611, 10.6046029027, 12.8018274801);
        return -lambda + k * log(lambda) - ln_fact[u32(k)];
    }
    let d = (k - lambda) / lambda;
    return lambda * stirling_g(d) - 0.5 * log(TWO_PI * k) - 1.0 / (12.0 * k) + 1.0 / (360.0 * k * k * k);
}

// Hoermann's PTRS ("The transformed rejection method for generating Poisson random variables",
// Insurance: Mathematics and Economics 12, 1993), exact for lambda >= 10.
fn poisson_ptrs(lambda: f32, pair: u32, which: u32) -> f32 {
    let b = 0.931 + 2.53 * sqrt(lambda);
    let a = -0.059 + 0.02483 * b;
    let inv_alpha = 1.1239 + 1.1328 / (b - 3.4);
    let v_r = 0.9277 - 3.6224 / (b - 2.0);
    var retry = vec4<u32>(0u);
    for (var attempt = 0u; attempt < PTRS_MAX_ATTEMPTS; attempt = attempt + 1u) {
        var w = retry.zw;
        if (attempt % 2u == 0u) {
            retry = philox4x32_10(vec4<u32>(pair, params.frame, PURPOSE_PTRS0 + which, attempt / 2u), key());
            w = retry.xy;
        }
        let u = uniform_open01(w.x) - 0.5;
        let v = uniform_open01(w.y);
        let us = 0.5 - abs(u);
        let k = floor((2.0 * a / us + b) * u + lambda + 0.43);
        if (us >= 0.07 && v <= v_r) {
            return k;
        }
        if (k < 0.0 || (us < 0.013 && v > us)) {
            continue;
        }
        if (log(v) + log(inv_alpha) - log(a / (us * us) + b) <= log_poisson_pmf(k, lambda)) {
            return k;
        }
    }
    return floor(lambda + 0.5);
}

// The Poisson count of a pixel; `with_ptrs` false: the caller guarantees lambda < 30.
fn shot_noise(lambda: f32, u_inversion: f32, pair: u32, which: u32, with_ptrs: bool) -> f32 {
    if (lambda <= 0.0) {
        return 0.0;
    }
    if (!with_ptrs || lambda < PTRS_MIN_MEAN_E) {
        return poisson_inversion(lambda, u_inversion);
    }
    return poisson_ptrs(lambda, pair, which);
}

// Inversion for both pixels of a pair in one loop: per component, the arithmetic of
// `poisson_inversion` (so the same counts); one loop instead of two costs lavapipe less.
fn poisson_inversion2(lambda: vec2<f32>, u: vec2<f32>) -> vec2<f32> {
    var k = vec2<f32>(0.0);
    var p = exp(-lambda);
    var cdf = p;
    loop {
        let go = (u > cdf) & (k < vec2<f32>(200.0));
        if (!any(go)) {
            break;
        }
        let k1 = k + 1.0;
        let p1 = p * lambda / k1;
        k = select(k, k1, go);
        p = select(p, p1, go);
        cdf = select(cdf, cdf + p1, go);
    }
    return k;
}

// The Poisson counts of a pair's two pixels of excesses `s`, in the main pass (lambda < 30).
// With BACKGROUND_TABLES: Poisson(background + s) = Poisson(B_j) + Poisson(s − j·δ), table j
// of the ladder (model::detector::set_background; j = 0, δ = 0 for one table) serving the
// first term and a short inversion over the rest of s (the star signal, or the sensor
// pass's excess over the background) the second, with the pair's residual words `u_res`.
// Without: the sequential inversion of the whole mean (compiled out where the tables exist:
// lavapipe runs code no lane takes).
fn shot_noise_pair(s: vec2<f32>, lambda: vec2<f32>, m_inv: vec2<u32>, u_inv: vec2<f32>, u_res: vec2<f32>, pair: u32) -> vec2<f32> {
    if (BACKGROUND_TABLES) {
        // Only a sensor's pattern makes a ladder (without one, T = 1 and j = 0): the plain
        // variant searches table 0 by its guide (the ladder's arithmetic and gathers cost
        // lavapipe time; BENCHMARKS.md).
        var rest = s;
        var n: vec2<f32>;
        if (SENSOR) {
            let top = f32(max(params.tables, 1u) - 1u);
            let j = clamp(floor(s * params.inv_table_step), vec2<f32>(0.0), vec2<f32>(top));
            rest = s - j * params.table_step_e;
            n = ladder_guided(vec2<u32>(j), m_inv, u_inv);
        } else {
            n = background_guided(m_inv, u_inv);
        }
        // A rest <= 0 (none, a dead pixel's -1) draws nothing: its inversion gives 0.
        return n + poisson_inversion2(max(rest, vec2<f32>(0.0)), u_res);
    }
    return vec2<f32>(
        shot_noise(lambda.x, u_inv.x, pair, 0u, false),
        shot_noise(lambda.y, u_inv.y, pair, 1u, false),
    );
}

fn lambda_of(signal_e: f32) -> f32 {
    return max(signal_e, 0.0) + params.background_e;
}

// A signal below DEAD_BELOW_E marks a dead pixel (the sensor pass writes -1): no charge.
const DEAD_BELOW_E: f32 = -0.5;

// A pixel's code from its signal `signal_e` (excess), Poisson count `n_shot` (used with shot
// noise) and read-noise deviate `z`.
fn digitise(signal_e: f32, n_shot: f32, z: f32, column: u32) -> u32 {
    var n = lambda_of(signal_e);
    if ((params.flags & FLAG_SHOT_NOISE) != 0u) {
        n = n_shot;
    }
    if (signal_e < DEAD_BELOW_E) {
        n = 0.0;
    }
    n = min(n, params.full_well_e);
    var e = n;
    if ((params.flags & FLAG_READ_NOISE) != 0u) {
        e = e + params.read_noise_e * z;
    }
    var v = e * params.inv_gain_adu_per_e + params.bias_adu;
    if (COLUMN_TERMS) {
        v = v + column_offset_adu(column);
        // Integral nonlinearity: a bow of adc_inl_adu at mid-scale, zero at both ends.
        let x = clamp(v * params.inv_adc_max, 0.0, 1.0);
        v = v + 4.0 * params.adc_inl_adu * x * (1.0 - x);
    }
    let adu = clamp(floor(v + 0.5), 0.0, params.adc_max_adu);
    return u32(adu);
}

// A 21-bit field -> f32 uniform on (0, 1), exact (22 significant bits).
fn uniform21(k: u32) -> f32 {
    return (f32(k) + 0.5) * (1.0 / 2097152.0);
}

// The pair's shared draw: one Philox call, its 128 bits cut into six 21-bit uniforms (the top
// 21 bits of each word, then the low 11 + 10 bits of words 0 and 1, and of words 2 and 3):
// `inv` the two pixels' inversion (or table) uniforms, `res` their residual-inversion
// uniforms, and one Box-Muller pair `z` for their read noise. PTRS draws its own streams.
struct PairDraw {
    inv: vec2<f32>,
    inv_bits: vec2<u32>,
    res: vec2<f32>,
    z: vec2<f32>,
}

fn pair_draw(pair: u32) -> PairDraw {
    var d = PairDraw(vec2<f32>(0.5), vec2<u32>(0u), vec2<f32>(0.5), vec2<f32>(0.0));
    var w = vec4<u32>(0u);
    if (params.flags != 0u) {
        w = philox4x32_10(vec4<u32>(pair, params.frame, PURPOSE_PIXEL_PAIR, 0u), key());
    }
    let top = w >> vec4<u32>(11u);
    d.inv_bits = top.xy;
    d.inv = vec2<f32>(uniform21(top.x), uniform21(top.y));
    d.res = vec2<f32>(
        uniform21((w.x & 0x7FFu) | ((w.y & 0x3FFu) << 11u)),
        uniform21((w.z & 0x7FFu) | ((w.w & 0x3FFu) << 11u)),
    );
    if ((params.flags & FLAG_READ_NOISE) != 0u) {
        let r = sqrt(-2.0 * log(uniform21(top.z)));
        let theta = TWO_PI * uniform21(top.w);
        d.z = vec2<f32>(r * cos(theta), r * sin(theta));
    }
    return d;
}

// The row of band pixel p without an integer division (lavapipe has no vector one): a float
// estimate, corrected by one step. Bands start on a row.
fn row_of(p: u32) -> u32 {
    let w = params.width_px;
    var row = u32(f32(p) / f32(w));
    if (row * w > p) {
        row = row - 1u;
    } else if ((row + 1u) * w <= p) {
        row = row + 1u;
    }
    return row;
}

// The excesses of pair `local_pair`'s two pixels (the second 0 past the band's end): one
// 8-byte load of the signal and one of the pattern a pair from the buffers or, `from_textures`,
// one 16-byte texel of each texture copy (lavapipe pays per access).
fn pair_excess_from(local_pair: u32, from_textures: bool) -> vec2<f32> {
    var v: vec2<f32>;
    var pat: vec2<u32>;
    if (from_textures) {
        let t = quad_texel(local_pair / 2u);
        let odd = (local_pair & 1u) != 0u;
        let v4 = textureLoad(signal_quads, t, 0);
        v = select(v4.xy, v4.zw, odd);
        if (SENSOR) {
            let p4 = textureLoad(pattern_quads, t, 0);
            pat = select(p4.xy, p4.zw, odd);
        }
    } else {
        v = expected_e[local_pair];
        if (SENSOR) {
            pat = sensor_words[params.pattern0 + local_pair];
        }
    }
    return excess_pair(local_pair, v, pat);
}

// The excesses of pair `local_pair`'s two pixels of signal `v` and pattern words `pat` (unread
// without SENSOR).
fn excess_pair(local_pair: u32, v: vec2<f32>, pat: vec2<u32>) -> vec2<f32> {
    var s = vec2<f32>(v.x, 0.0);
    if (SENSOR) {
        s.x = excess_of(v.x, pat.x);
        s.y = excess_of(v.y, pat.y);
    } else {
        s.y = v.y;
    }
    if (2u * local_pair + 1u >= params.band_pixels) {
        s.y = 0.0;
    }
    return s;
}

fn pair_excess(local_pair: u32) -> vec2<f32> {
    return pair_excess_from(local_pair, false);
}

// Both pixels of band-local pair `local_pair`, of excesses `s`, as one packed word.
fn digitise_pair(local_pair: u32, s: vec2<f32>, with_ptrs: bool) -> u32 {
    let pair = params.band_pixel0 / 2u + local_pair;
    let d = pair_draw(pair);
    let p0 = 2u * local_pair;
    let s0 = s.x;
    let s1 = s.y;
    var col0 = 0u;
    var col1 = 0u;
    if (COLUMN_TERMS) {
        let w = params.width_px;
        col0 = p0 - row_of(p0) * w;
        col1 = col0 + 1u;
        if (col1 == w) {
            col1 = 0u;
        }
    }
    // Both pixels' counts (the second's is unused past the band's end).
    let lambda = vec2<f32>(lambda_of(s0), lambda_of(s1));
    var n = lambda;
    if ((params.flags & FLAG_SHOT_NOISE) != 0u) {
        if (with_ptrs) {
            n = vec2<f32>(
                shot_noise(lambda.x, d.inv.x, pair, 0u, true),
                shot_noise(lambda.y, d.inv.y, pair, 1u, true),
            );
        } else {
            n = shot_noise_pair(s, lambda, d.inv_bits, d.inv, d.res, pair);
        }
    }
    let adu0 = digitise(s0, n.x, d.z.x, col0);
    var adu1 = 0u;
    if (p0 + 1u < params.band_pixels) {
        adu1 = digitise(s1, n.y, d.z.y, col1);
    }
    return adu0 | (adu1 << 16u);
}

// Whether pair excesses `s` go to the PTRS pass: a mean of 30 e- or more with shot noise, or
// (blooming) a pixel above full well, which that pass lists for its column.
fn listed(s: vec2<f32>) -> bool {
    let ptrs_needed = (params.flags & (FLAG_SHOT_NOISE | FLAG_BLOOMING)) != 0u;
    return ptrs_needed && lambda_of(max(s.x, s.y)) >= PTRS_MIN_MEAN_E;
}

// MAIN_WORKGROUP invocations (gpu::detector::MAIN_WORKGROUP): lavapipe pays per workgroup.
// Each takes two pairs, 2q and 2q + 1: one texel of each texture and one 8-byte store (lavapipe
// pays per invocation and per access; BENCHMARKS.md).
const MAIN_WORKGROUP: u32 = 256u;
@compute @workgroup_size(MAIN_WORKGROUP, 1, 1)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let quad = (wg.y * nwg.x + wg.x) * MAIN_WORKGROUP + li;
    let p0 = 2u * quad;
    let n_pairs = (params.band_pixels + 1u) / 2u;
    if (p0 >= n_pairs) {
        return;
    }
    let t = quad_texel(quad);
    let v = textureLoad(signal_quads, t, 0);
    var pat = vec4<u32>(0u);
    if (SENSOR) {
        pat = textureLoad(pattern_quads, t, 0);
    }
    let s0 = excess_pair(p0, v.xy, pat.xy);
    // Past the band's last pair (an odd count): nothing, its word past the read-back range.
    var s1 = vec2<f32>(0.0);
    if (p0 + 1u < n_pairs) {
        s1 = excess_pair(p0 + 1u, v.zw, pat.zw);
    }
    let list0 = listed(s0);
    // (The pair past the end is never listed: with a background of 30 e- or more it would be,
    // and overrun the list.)
    let list1 = p0 + 1u < n_pairs && listed(s1);
    let n_listed = u32(list0) + u32(list1);
    if (n_listed > 0u) {
        var slot = atomicAdd(&lists[0], n_listed);
        if (list0) {
            atomicStore(&lists[1u + slot], p0);
            slot = slot + 1u;
        }
        if (list1) {
            atomicStore(&lists[1u + slot], p0 + 1u);
        }
    }
    // A listed pair's word is the PTRS pass's to write (it runs after this pass). With one
    // pair listed, the other's word is stored with a placeholder for it, digitised without
    // signal so that the inversion stays short: the background is then below 30 e- (lavapipe
    // runs a loop while any active lane does). With both listed the invocation stores nothing
    // and its lanes sit out the loops.
    if (n_listed < 2u) {
        frame_adu[quad] = vec2<u32>(
            digitise_pair(p0, select(s0, vec2<f32>(0.0), list0), false),
            digitise_pair(p0 + 1u, select(s1, vec2<f32>(0.0), list1), false),
        );
    }
}

// Grid-stride over the listed pairs (a fixed dispatch; the list's length is only known here).
@compute @workgroup_size(64, 1, 1)
fn ptrs(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let n = atomicLoad(&lists[0]);
    let stride = nwg.x * 64u;
    let fw = params.full_well_e - params.background_e;
    for (var i = gid.x; i < n; i = i + stride) {
        let local_pair = atomicLoad(&lists[1u + i]);
        // From the textures, as the main pass: the star pass may have written only those
        // (gpu::renderer); with SENSOR they were copied after the deposits, as the buffer is.
        let s = pair_excess_from(local_pair, true);
        if (SENSOR && (params.flags & FLAG_BLOOMING) != 0u && max(s.x, s.y) > fw) {
            // Left for `redo`, after the blooming walk of its column(s).
            let p0 = 2u * local_pair;
            let row = row_of(p0);
            if (s.x > fw) {
                mark(p0 - row * params.width_px, row);
            }
            if (s.y > fw) {
                let p1 = p0 + 1u;
                let row1 = row_of(p1);
                mark(p1 - row1 * params.width_px, row1);
            }
            continue;
        }
        frame_adu[local_pair / 2u][local_pair % 2u] = digitise_pair(local_pair, s, true);
    }
}

// The pairs the blooming walk changed, digitised again (all pairs if the list overflowed).
@compute @workgroup_size(64, 1, 1)
fn redo(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let n = atomicLoad(&lists[params.redo0]);
    let all = n > params.redo_cap;
    let n_pairs = (params.band_pixels + 1u) / 2u;
    var count = n;
    if (all) {
        count = n_pairs;
    }
    let stride = nwg.x * 64u;
    for (var i = gid.x; i < count; i = i + stride) {
        var local_pair = i;
        if (!all) {
            local_pair = atomicLoad(&lists[params.redo0 + 1u + i]);
        }
        frame_adu[local_pair / 2u][local_pair % 2u] = digitise_pair(local_pair, pair_excess(local_pair), true);
    }
}
