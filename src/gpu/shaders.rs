//! WGSL sources, embedded at build time. Shared code in `shaders/common/` is prepended to the
//! stage that uses it; [`validate`] runs naga's parser and validator on every stage.

/// A shader stage: its label and full source.
pub struct ShaderSource {
    /// GPU label, `starplate.<stage>`.
    pub label: &'static str,
    /// Complete WGSL (common code included).
    pub source: String,
}

const RNG: &str = include_str!("../../shaders/common/rng.wgsl");
const STAR: &str = include_str!("../../shaders/star.wgsl");
const DETECTOR: &str = include_str!("../../shaders/detector.wgsl");

/// `shaders/star.wgsl`.
pub fn star() -> ShaderSource {
    ShaderSource {
        label: "starplate.star",
        source: STAR.to_owned(),
    }
}

/// `shaders/detector.wgsl` with `common/rng.wgsl`.
pub fn detector() -> ShaderSource {
    ShaderSource {
        label: "starplate.detector",
        source: format!("{RNG}\n{DETECTOR}"),
    }
}

/// Every stage.
pub fn all() -> Vec<ShaderSource> {
    vec![star(), detector()]
}

/// Parses and validates `src` with naga, as wgpu would with the capabilities starplate uses.
pub fn validate(src: &ShaderSource) -> Result<naga::Module, String> {
    let module =
        naga::front::wgsl::parse_str(&src.source).map_err(|e| e.emit_to_string(&src.source))?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .map_err(|e| e.emit_to_string(&src.source))?;
    Ok(module)
}
