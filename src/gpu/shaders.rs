//! WGSL sources, embedded at build time. Shared code in `shaders/common/` is prepended to the
//! stage that uses it; [`validate`] runs naga's parser and validator on every stage.

/// A shader stage: its label and full source.
pub struct ShaderSource {
    /// GPU label, `starplate.<stage>`.
    pub label: &'static str,
    /// Complete WGSL (common code included).
    pub source: String,
    /// The source uses u64 (needs `Features::SHADER_INT64`).
    pub int64: bool,
}

const RNG: &str = include_str!("../../shaders/common/rng.wgsl");
const MULHI_U32: &str = include_str!("../../shaders/common/mulhi_u32.wgsl");
const MULHI_INT64: &str = include_str!("../../shaders/common/mulhi_int64.wgsl");
const STAR: &str = include_str!("../../shaders/star.wgsl");
const DETECTOR: &str = include_str!("../../shaders/detector.wgsl");
const SENSOR_WGSL: &str = include_str!("../../shaders/sensor.wgsl");
const FFT: &str = include_str!("../../shaders/fft.wgsl");
const PSF: &str = include_str!("../../shaders/psf.wgsl");
const STAR_ATLAS: &str = include_str!("../../shaders/star_atlas.wgsl");
const TILE_PASS: &str = include_str!("../../shaders/common/tile_pass.wgsl");

/// Sizes the FFT stage is built for.
pub const FFT_SIZES: [u32; 5] = [64, 128, 256, 512, 1024];

/// `shaders/fft.wgsl` for length `n` (a power of two, 64…1024).
pub fn fft(n: u32) -> ShaderSource {
    assert!(
        FFT_SIZES.contains(&n),
        "FFT length {n} not in {FFT_SIZES:?}"
    );
    let wg = (n / 2).min(256);
    ShaderSource {
        label: "starplate.fft",
        source: format!(
            "const N: u32 = {n}u;\nconst LOG2N: u32 = {}u;\nconst WG: u32 = {wg}u;\n{FFT}",
            n.trailing_zeros()
        ),
        int64: false,
    }
}

/// `shaders/star_atlas.wgsl` with `common/tile_pass.wgsl`.
pub fn star_atlas() -> ShaderSource {
    ShaderSource {
        label: "starplate.star_atlas",
        source: format!("{STAR_ATLAS}\n{TILE_PASS}"),
        int64: false,
    }
}

/// `shaders/psf.wgsl`.
pub fn psf() -> ShaderSource {
    ShaderSource {
        label: "starplate.psf",
        source: PSF.to_owned(),
        int64: false,
    }
}

/// `shaders/star.wgsl` with `common/tile_pass.wgsl`.
pub fn star() -> ShaderSource {
    ShaderSource {
        label: "starplate.star",
        source: format!("{STAR}\n{TILE_PASS}"),
        int64: false,
    }
}

/// How the shaders may do integer arithmetic: `int64` where the device has
/// `wgpu::Features::SHADER_INT64` (one widening multiply per Philox product), else 32-bit
/// words only. Both give bit-identical random streams.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShaderCaps {
    /// u64 arithmetic is available.
    pub int64: bool,
}

/// `common/rng.wgsl` with the `mul_hi_u32` that `caps` allows.
fn rng(caps: ShaderCaps) -> String {
    let mulhi = if caps.int64 { MULHI_INT64 } else { MULHI_U32 };
    format!("{mulhi}\n{RNG}")
}

/// Widest frame whose column offsets the detector reads from a uniform block
/// (`MAX_UNIFORM_COLUMNS` of `shaders/detector.wgsl`: 16 KiB of f32).
pub const MAX_UNIFORM_COLUMNS: u32 = 4096;

/// What a detector shader variant compiles in (lavapipe pays for code under a branch no lane
/// takes, so terms a frame does not have are compiled out).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DetectorVariant {
    /// The column terms: bias offsets, the ADC's nonlinearity.
    pub column_terms: bool,
    /// The sensor terms: fixed pattern, cosmic rays, blooming.
    pub sensor: bool,
    /// The column offsets from a uniform block (frames up to [`MAX_UNIFORM_COLUMNS`] wide)
    /// instead of storage.
    pub uniform_columns: bool,
    /// The background's Poisson count from the host's tables (`model::detector::
    /// background_tables`); without them, the sequential inversion.
    pub background_tables: bool,
}

impl DetectorVariant {
    /// Every variant.
    pub fn all() -> Vec<Self> {
        let mut v = Vec::new();
        for (column_terms, sensor) in [(false, false), (true, false), (true, true)] {
            for uniform_columns in [false, true] {
                for background_tables in [false, true] {
                    v.push(Self {
                        column_terms,
                        sensor,
                        uniform_columns,
                        background_tables,
                    });
                }
            }
        }
        v
    }
}

/// `shaders/detector.wgsl` with `common/rng.wgsl` and `shaders/sensor.wgsl`, in variant `v`.
pub fn detector(caps: ShaderCaps, v: DetectorVariant) -> ShaderSource {
    ShaderSource {
        label: "starplate.detector",
        source: format!(
            "const COLUMN_TERMS: bool = {};\nconst SENSOR: bool = {};\nconst UNIFORM_COLUMNS: bool = {};\nconst BACKGROUND_TABLES: bool = {};\n{}\n{DETECTOR}\n{SENSOR_WGSL}",
            v.column_terms,
            v.sensor,
            v.uniform_columns,
            v.background_tables,
            rng(caps)
        ),
        int64: caps.int64,
    }
}

/// Every stage, in every variant of [`ShaderCaps`].
pub fn all() -> Vec<ShaderSource> {
    let mut v = vec![star(), star_atlas(), psf()];
    v.extend(FFT_SIZES.iter().map(|&n| fft(n)));
    for int64 in [false, true] {
        for variant in DetectorVariant::all() {
            v.push(detector(ShaderCaps { int64 }, variant));
        }
    }
    v
}

/// Parses and validates `src` with naga, as wgpu would with the capabilities starplate uses.
pub fn validate(src: &ShaderSource) -> Result<naga::Module, String> {
    let module =
        naga::front::wgsl::parse_str(&src.source).map_err(|e| e.emit_to_string(&src.source))?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        // unpack2x16float is core WGSL, which naga files under
        // SHADER_FLOAT16_IN_FLOAT32; wgpu grants it on every device.
        if src.int64 {
            naga::valid::Capabilities::SHADER_INT64
                | naga::valid::Capabilities::SHADER_FLOAT16_IN_FLOAT32
        } else {
            naga::valid::Capabilities::SHADER_FLOAT16_IN_FLOAT32
        },
    )
    .validate(&module)
    .map_err(|e| e.emit_to_string(&src.source))?;
    Ok(module)
}
