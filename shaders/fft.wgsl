// Radix-2 complex FFT of power-of-two length N along one axis of a batch of 2-D arrays, the
// line loaded in bit-reversed order and transformed in place by log2 N decimation-in-time
// stages. Two schedules of the same arithmetic: `main`, one workgroup per line held in
// workgroup memory (N ≤ 1024: 8 KiB) with a barrier per stage, for GPUs; `line`, one
// invocation per line in private memory and no barriers, for CPU adapters such as lavapipe,
// where the barriers cost more than the butterflies (BENCHMARKS.md).
// Forward transform, kernel exp(−2πi·jk/N), unnormalised (rustfft's convention).
// CPU twin: rustfft, through `optics::psf::fft2`.
//
// Prepended by the host: const N: u32, const LOG2N: u32, const WG: u32 (= min(256, N/2)).

struct FftParams {
    // Element step along the line (1: rows; N: columns).
    stride: u32,
    // Offset between consecutive lines (N: rows; 1: columns).
    line_step: u32,
    // Offset between consecutive arrays of the batch (N²).
    array_step: u32,
    // N again, as a run-time value: `line`'s loops are bounded by it, not unrolled.
    n: u32,
    // First line transformed (a pass over rows skips the all-zero rows outside the pupil).
    first_line: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> f: FftParams;
// exp(−2πi·k/N), k < N/2, computed in f64 on the host.
@group(0) @binding(1) var<storage, read> twiddle: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read_write> data: array<vec2<f32>>;

var<workgroup> buf: array<vec2<f32>, N>;

fn cmul(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x);
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let base = wg.y * f.array_step + (wg.x + f.first_line) * f.line_step;
    for (var i = lid; i < N; i += WG) {
        buf[reverseBits(i) >> (32u - LOG2N)] = data[base + i * f.stride];
    }
    workgroupBarrier();
    for (var s = 1u; s <= LOG2N; s++) {
        let half = 1u << (s - 1u);
        for (var b = lid; b < N / 2u; b += WG) {
            let k = b & (half - 1u);
            let i = ((b >> (s - 1u)) << s) + k;
            let j = i + half;
            let w = twiddle[k << (LOG2N - s)];
            let u = buf[i];
            let v = cmul(buf[j], w);
            buf[i] = u + v;
            buf[j] = u - v;
        }
        workgroupBarrier();
    }
    for (var i = lid; i < N; i += WG) {
        data[base + i * f.stride] = buf[i];
    }
}

var<private> line_buf: array<vec2<f32>, N>;

@compute @workgroup_size(64)
fn line(@builtin(global_invocation_id) gid: vec3<u32>) {
    // gid.x: the line; gid.y: the array.
    let n = f.n;
    if gid.x + f.first_line >= n - f.first_line {
        return;
    }
    let base = gid.y * f.array_step + (gid.x + f.first_line) * f.line_step;
    for (var i = 0u; i < n; i++) {
        line_buf[reverseBits(i) >> (32u - LOG2N)] = data[base + i * f.stride];
    }
    for (var s = 1u; s <= LOG2N; s++) {
        let half = 1u << (s - 1u);
        for (var b = 0u; b < n / 2u; b++) {
            let k = b & (half - 1u);
            let i = ((b >> (s - 1u)) << s) + k;
            let j = i + half;
            let w = twiddle[k << (LOG2N - s)];
            let u = line_buf[i];
            let v = cmul(line_buf[j], w);
            line_buf[i] = u + v;
            line_buf[j] = u - v;
        }
    }
    for (var i = 0u; i < n; i++) {
        data[base + i * f.stride] = line_buf[i];
    }
}
