// common/mulhi_u32.wgsl: mul_hi_u32 from 16-bit halves, for adapters without 64-bit integers.
// Exact: every partial sum below stays under 2^32.

// High 32 bits of the 64-bit product a*b (the low half is the wrapping product a*b).
fn mul_hi_u32(a: u32, b: u32) -> u32 {
    let a_lo = a & 0xFFFFu;
    let a_hi = a >> 16u;
    let b_lo = b & 0xFFFFu;
    let b_hi = b >> 16u;
    let lo_lo = a_lo * b_lo;
    let lo_hi = a_lo * b_hi;
    let hi_lo = a_hi * b_lo;
    let hi_hi = a_hi * b_hi;
    let mid = (lo_lo >> 16u) + (lo_hi & 0xFFFFu) + (hi_lo & 0xFFFFu);
    return hi_hi + (lo_hi >> 16u) + (hi_lo >> 16u) + (mid >> 16u);
}
