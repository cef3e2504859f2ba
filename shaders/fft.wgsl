// Radix-2 complex FFT of power-of-two length N along one axis of a batch of 2-D arrays:
// one workgroup per line, the line held in workgroup memory (N ≤ 1024: 8 KiB), loaded in
// bit-reversed order and transformed in place by log2 N decimation-in-time stages.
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
    _pad: u32,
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
    let base = wg.y * f.array_step + wg.x * f.line_step;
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
