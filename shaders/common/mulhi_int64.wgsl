// common/mulhi_int64.wgsl: mul_hi_u32 through u64 (wgpu feature SHADER_INT64). Bit-identical to
// common/mulhi_u32.wgsl; on lavapipe it compiles to one widening vector multiply instead of four
// 16-bit products and their carries.

// High 32 bits of the 64-bit product a*b (the low half is the wrapping product a*b).
fn mul_hi_u32(a: u32, b: u32) -> u32 {
    return u32((u64(a) * u64(b)) >> 32u);
}
