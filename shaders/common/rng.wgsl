// common/rng.wgsl: Philox4x32-10 counter-based generator (Salmon et al., "Parallel random numbers:
// as easy as 1, 2, 3", SC'11), bit-identical to src/model/rng.rs.
//
// mul_hi_u32 (the high word of a 32x32 -> 64-bit product) comes from one of common/mulhi_*.wgsl,
// prepended before this file: u64 arithmetic where the adapter has SHADER_INT64, else 16-bit halves.
// Key = the 64-bit seed; counter = (index, frame, purpose, draw), see DESIGN.md section 4.

const PHILOX_M0: u32 = 0xD2511F53u;
const PHILOX_M1: u32 = 0xCD9E8D57u;
const PHILOX_W0: u32 = 0x9E3779B9u;
const PHILOX_W1: u32 = 0xBB67AE85u;

fn philox_round(c: vec4<u32>, k: vec2<u32>) -> vec4<u32> {
    let hi0 = mul_hi_u32(PHILOX_M0, c.x);
    let lo0 = PHILOX_M0 * c.x;
    let hi1 = mul_hi_u32(PHILOX_M1, c.z);
    let lo1 = PHILOX_M1 * c.z;
    return vec4<u32>(hi1 ^ c.y ^ k.x, lo1, hi0 ^ c.w ^ k.y, lo0);
}

fn philox4x32_10(counter: vec4<u32>, key: vec2<u32>) -> vec4<u32> {
    var c = counter;
    var k = key;
    for (var i = 0u; i < 9u; i = i + 1u) {
        c = philox_round(c, k);
        k = k + vec2<u32>(PHILOX_W0, PHILOX_W1);
    }
    return philox_round(c, k);
}

// u32 -> f32 uniform on the open interval (0, 1): the top 23 bits plus half a step, which
// needs 24 significant bits and so is exact in f32 (never 0, never 1).
fn uniform_open01(x: u32) -> f32 {
    return (f32(x >> 9u) + 0.5) * (1.0 / 8388608.0);
}
