//! Philox4x32-10, the counter-based generator of every random draw (CPU twin of
//! `shaders/common/rng.wgsl`, bit-identical).
//!
//! Source: Salmon, Moraes, Dror, Shaw, "Parallel random numbers: as easy as 1, 2, 3", SC'11.
//! A draw is a pure function of `(seed, index, frame, purpose, draw)`, so any frame, pixel or star
//! can be reproduced on its own (DESIGN.md §4), whatever else was rendered before it.

/// Philox4x32's multipliers and Weyl key increments (Salmon et al. 2011, Table 2), as in
/// `shaders/common/rng.wgsl` (a naga test compares them).
pub const PHILOX_M0: u32 = 0xD251_1F53;
/// Second multiplier.
pub const PHILOX_M1: u32 = 0xCD9E_8D57;
/// First key increment (the golden ratio's fraction, 2³²·(√5 − 1)/2).
pub const PHILOX_W0: u32 = 0x9E37_79B9;
/// Second key increment (√3 − 1, 2³²·0.7320508).
pub const PHILOX_W1: u32 = 0xBB67_AE85;

/// What a draw is for: the third counter word, so that streams never overlap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Purpose {
    /// One draw per pixel pair: six 21-bit uniforms (`model::detector::pair_uniforms`): the
    /// shot-noise inversion and residual uniforms of its two pixels and one Box–Muller pair.
    PixelPair = 1,
    /// PTRS attempts of the pair's first pixel (two attempts, four words, per draw).
    Ptrs0 = 2,
    /// PTRS attempts of the pair's second pixel.
    Ptrs1 = 3,
    /// Synthetic scene generation, indexed by star.
    Scene = 16,
    /// The rig source's per-frame intensity jitter.
    Source = 17,
    /// Cosmic-ray hits, indexed by hit (the count: index u32::MAX).
    Cosmic = 18,
    /// A batch frame's parameters, indexed by frame (key: the job seed).
    Batch = 19,
    /// Injected per-star errors (missing, position, brightness), indexed by star id.
    Inject = 20,
    /// Injected false stars, indexed by false star.
    Ghost = 21,
    /// The error budget's draws, indexed by trial (`draw`: the effect's draw number; the
    /// frame word: the temperature, or the pinhole).
    Budget = 22,
    /// The sensor's fixed pattern, indexed by pixel (key: the sensor seed, frame 0).
    FixedPattern = 32,
    /// The sensor's column defects, indexed by column (key: the sensor seed, frame 0).
    Column = 33,
}

/// The 128-bit counter of one Philox call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Counter {
    /// Pixel pair, star or other element index.
    pub index: u32,
    /// Frame index within a run.
    pub frame: u32,
    /// What the draw is for.
    pub purpose: Purpose,
    /// Draw number within (index, frame, purpose).
    pub draw: u32,
}

impl Counter {
    /// The first draw for `purpose` of element `index` in frame 0.
    pub fn new(purpose: Purpose, index: u32) -> Self {
        Self {
            index,
            frame: 0,
            purpose,
            draw: 0,
        }
    }

    /// The same in frame `frame`.
    pub fn with_frame(self, frame: u32) -> Self {
        Self { frame, ..self }
    }

    /// The same, draw number `draw`.
    pub fn with_draw(self, draw: u32) -> Self {
        Self { draw, ..self }
    }
}

fn round(c: [u32; 4], k: [u32; 2]) -> [u32; 4] {
    let p0 = u64::from(PHILOX_M0) * u64::from(c[0]);
    let p1 = u64::from(PHILOX_M1) * u64::from(c[2]);
    let (hi0, lo0) = ((p0 >> 32) as u32, p0 as u32);
    let (hi1, lo1) = ((p1 >> 32) as u32, p1 as u32);
    [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0]
}

/// Raw Philox4x32-10 on a counter and key.
pub fn philox4x32_10(counter: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let mut c = counter;
    let mut k = key;
    for _ in 0..9 {
        c = round(c, k);
        k = [k[0].wrapping_add(PHILOX_W0), k[1].wrapping_add(PHILOX_W1)];
    }
    round(c, k)
}

/// The Philox key of a 64-bit seed: (low word, high word).
pub fn key_of_seed(seed: u64) -> [u32; 2] {
    [seed as u32, (seed >> 32) as u32]
}

/// Four random words for `counter` under `seed`: the same words on any machine, whatever
/// was drawn before.
///
/// ```
/// use starplate::model::rng::{draw, uniform_open01, Counter, Purpose};
///
/// let c = Counter { index: 7, frame: 3, purpose: Purpose::Scene, draw: 0 };
/// assert_eq!(draw(42, c), draw(42, c));
/// assert_ne!(draw(42, c), draw(42, Counter { frame: 4, ..c }));
/// let u = uniform_open01(draw(42, c)[0]);
/// assert!(u > 0.0 && u < 1.0);
/// ```
pub fn draw(seed: u64, counter: Counter) -> [u32; 4] {
    philox4x32_10(
        [
            counter.index,
            counter.frame,
            counter.purpose as u32,
            counter.draw,
        ],
        key_of_seed(seed),
    )
}

/// u32 → uniform on the open interval (0, 1): the top 23 bits plus half a step. That needs 24
/// significant bits, so it is exact in f32 and the GPU's `uniform_open01` yields the very same
/// number, never 0 and never 1.
pub fn uniform_open01(x: u32) -> f64 {
    (f64::from(x >> 9) + 0.5) * (1.0 / 8_388_608.0)
}

/// Two independent standard normals from two uniforms in (0, 1) (Box & Muller 1958, Ann. Math.
/// Statist. 29, 610): r = √(−2 ln u₁), θ = 2π·u₂, (r cos θ, r sin θ). The one copy of the
/// transform on the CPU; the shaders' own (`shaders/detector.wgsl`) is checked statistically.
pub fn box_muller(u1: f64, u2: f64) -> (f64, f64) {
    let r = (-2.0 * u1.ln()).sqrt();
    let t = std::f64::consts::TAU * u2;
    (r * t.cos(), r * t.sin())
}

/// Two standard normals from two Philox words ([`uniform_open01`], then [`box_muller`]).
pub fn normals(w0: u32, w1: u32) -> (f64, f64) {
    box_muller(uniform_open01(w0), uniform_open01(w1))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Known-answer vectors of Philox4x32-10 from Random123's `kat_vectors`.
    #[test]
    fn philox_known_answers() {
        assert_eq!(
            philox4x32_10([0, 0, 0, 0], [0, 0]),
            [0x6627_e8d5, 0xe169_c58d, 0xbc57_ac4c, 0x9b00_dbd8]
        );
        assert_eq!(
            philox4x32_10([u32::MAX; 4], [u32::MAX; 2]),
            [0x408f_276d, 0x41c8_3b0e, 0xa20b_c7c6, 0x6d54_51fd]
        );
        assert_eq!(
            philox4x32_10(
                [0x243f_6a88, 0x85a3_08d3, 0x1319_8a2e, 0x0370_7344],
                [0xa409_3822, 0x299f_31d0]
            ),
            [0xd16c_fe09, 0x94fd_cceb, 0x5001_e420, 0x2412_6ea1]
        );
    }

    #[test]
    fn uniform_is_open_and_exact_in_f32() {
        assert!(uniform_open01(0) > 0.0);
        assert!(uniform_open01(u32::MAX) < 1.0);
        assert!(
            (uniform_open01(u32::MAX) as f32) < 1.0,
            "must stay below 1 in f32 too"
        );
        for x in [0u32, 1 << 9, 12_345_678, u32::MAX - 1, u32::MAX] {
            let u = uniform_open01(x);
            assert_eq!(f64::from(u as f32), u, "uniform of {x} not exact in f32");
        }
    }
}
