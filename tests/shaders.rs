//! Static shader checks: every WGSL stage parses and validates with naga, and every struct
//! shared with Rust has the same size on both sides.

use starplate::gpu::shaders;
use starplate::types::{DetectorParams, GpuStar, StarParams};

fn struct_size(module: &naga::Module, name: &str) -> u32 {
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).expect("layout");
    let (handle, _) = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("struct {name} not in shader"));
    layouter[handle].size
}

#[test]
fn every_shader_validates() {
    let all = shaders::all();
    assert_eq!(
        all.len(),
        32,
        "star, star_atlas, psf, the FFT at 5 sizes, and the detector (plain, column terms, column + sensor terms) with and without u64, each with its column offsets in uniform or storage memory and with or without background tables"
    );
    for s in &all {
        shaders::validate(s).unwrap_or_else(|e| panic!("{}: {e}", s.label));
    }
}

#[test]
fn validator_rejects_a_broken_shader() {
    let bad = shaders::ShaderSource {
        label: "starplate.broken",
        source: "fn main() { let x: u32 = 1.5; }".into(),
        int64: false,
    };
    assert!(shaders::validate(&bad).is_err());
}

#[test]
fn pod_sizes_match_naga_layout() {
    let star = shaders::validate(&shaders::star()).unwrap();
    assert_eq!(
        struct_size(&star, "Star") as usize,
        std::mem::size_of::<GpuStar>()
    );
    assert_eq!(
        struct_size(&star, "StarParams") as usize,
        std::mem::size_of::<StarParams>()
    );
    let variant = shaders::DetectorVariant {
        column_terms: true,
        sensor: true,
        ..Default::default()
    };
    let det = shaders::validate(&shaders::detector(
        shaders::ShaderCaps { int64: false },
        variant,
    ))
    .unwrap();
    assert_eq!(
        struct_size(&det, "DetectorParams") as usize,
        std::mem::size_of::<DetectorParams>()
    );
    let psf = shaders::validate(&shaders::psf()).unwrap();
    use starplate::types::{PsfJob, PsfParams, PsfTerm};
    assert_eq!(
        struct_size(&psf, "Params") as usize,
        std::mem::size_of::<PsfParams>()
    );
    assert_eq!(
        struct_size(&psf, "Job") as usize,
        std::mem::size_of::<PsfJob>()
    );
    assert_eq!(
        struct_size(&psf, "Term") as usize,
        std::mem::size_of::<PsfTerm>()
    );
    let sa = shaders::validate(&shaders::star_atlas()).unwrap();
    use starplate::types::{AtlasParams, AtlasStar};
    assert_eq!(
        struct_size(&sa, "AtlasParams") as usize,
        std::mem::size_of::<AtlasParams>()
    );
    assert_eq!(
        struct_size(&sa, "AtlasStar") as usize,
        std::mem::size_of::<AtlasStar>()
    );
    let fft = shaders::validate(&shaders::fft(256)).unwrap();
    assert_eq!(
        struct_size(&fft, "FftParams") as usize,
        std::mem::size_of::<starplate::types::FftParams>()
    );
}

#[test]
fn the_u64_philox_variant_needs_its_capability() {
    // The validator must refuse u64 without SHADER_INT64, so that the fallback is the one an
    // adapter without the feature gets.
    let all = shaders::DetectorVariant {
        column_terms: true,
        sensor: true,
        uniform_columns: true,
        background_tables: true,
    };
    let mut src = shaders::detector(shaders::ShaderCaps { int64: true }, all);
    assert!(shaders::validate(&src).is_ok());
    src.int64 = false;
    assert!(shaders::validate(&src).is_err());
}

/// The value of WGSL constant `name` of `module` (a literal).
fn wgsl_const(module: &naga::Module, name: &str) -> f64 {
    let (_, c) = module
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("const {name} not in shader"));
    match module.global_expressions[c.init] {
        naga::Expression::Literal(naga::Literal::U32(v)) => f64::from(v),
        naga::Expression::Literal(naga::Literal::I32(v)) => f64::from(v),
        naga::Expression::Literal(naga::Literal::F32(v)) => f64::from(v),
        ref e => panic!("const {name} is not a literal: {e:?}"),
    }
}

/// A shader, its module, and its constants that Rust also writes, with the Rust values.
type SharedConstants = (&'static str, naga::Module, Vec<(&'static str, f64)>);

/// Every constant written both in WGSL and in Rust, with the Rust value.
fn shared_constants() -> Vec<SharedConstants> {
    use starplate::gpu::detector;
    use starplate::model::{poisson, rng};
    use starplate::tiling as star_atlas;
    use starplate::types::*;
    let det = shaders::validate(&shaders::detector(
        shaders::ShaderCaps { int64: false },
        shaders::DetectorVariant {
            column_terms: true,
            sensor: true,
            ..Default::default()
        },
    ))
    .unwrap();
    vec![
        (
            "detector",
            det,
            vec![
                (
                    "MAX_UNIFORM_COLUMNS",
                    f64::from(shaders::MAX_UNIFORM_COLUMNS),
                ),
                (
                    "PAIR_TEXTURE_WIDTH",
                    f64::from(detector::PAIR_TEXTURE_WIDTH),
                ),
                ("MAIN_WORKGROUP", f64::from(detector::MAIN_WORKGROUP)),
                (
                    "PURPOSE_PIXEL_PAIR",
                    f64::from(rng::Purpose::PixelPair as u32),
                ),
                ("PURPOSE_PTRS0", f64::from(rng::Purpose::Ptrs0 as u32)),
                ("FLAG_SHOT_NOISE", f64::from(FLAG_SHOT_NOISE)),
                ("FLAG_READ_NOISE", f64::from(FLAG_READ_NOISE)),
                ("FLAG_BLOOMING", f64::from(FLAG_BLOOMING)),
                ("PTRS_MIN_MEAN_E", poisson::PTRS_MIN_MEAN_E),
                ("PTRS_MAX_ATTEMPTS", f64::from(poisson::PTRS_MAX_ATTEMPTS)),
                ("DEAD_BELOW_E", starplate::model::detector::DEAD_BELOW_E),
                ("PHILOX_M0", f64::from(rng::PHILOX_M0)),
                ("PHILOX_M1", f64::from(rng::PHILOX_M1)),
                ("PHILOX_W0", f64::from(rng::PHILOX_W0)),
                ("PHILOX_W1", f64::from(rng::PHILOX_W1)),
            ],
        ),
        (
            "star",
            shaders::validate(&shaders::star()).unwrap(),
            vec![
                ("TILE", f64::from(TILE_PX)),
                ("BLOCK", star_atlas::BLOCK as f64),
            ],
        ),
        (
            "star_atlas",
            shaders::validate(&shaders::star_atlas()).unwrap(),
            vec![
                ("TILE", f64::from(TILE_PX)),
                ("BLOCK", star_atlas::BLOCK as f64),
                ("MAX_STAMP_CORNERS", star_atlas::MAX_STAMP_CORNERS as f64),
            ],
        ),
        (
            "psf",
            shaders::validate(&shaders::psf()).unwrap(),
            vec![
                ("MAX_COLOURS", starplate::gpu::psf::MAX_COLOURS as f64),
                ("EDGE", starplate::optics::pupil::EDGE_SUBSAMPLES as f64),
            ],
        ),
    ]
}

#[test]
fn constants_written_in_wgsl_and_rust_agree() {
    for (shader, module, pairs) in shared_constants() {
        for (name, rust) in pairs {
            let wgsl = wgsl_const(&module, name);
            assert_eq!(wgsl, rust, "{shader}.wgsl {name} = {wgsl}, Rust has {rust}");
        }
    }
    // Self-test: a shader whose constant was edited on one side only is caught.
    let edited = shaders::ShaderSource {
        label: "starplate.edited",
        source: shaders::star()
            .source
            .replace("const TILE: u32 = 16u;", "const TILE: u32 = 8u;"),
        int64: false,
    };
    let m = shaders::validate(&edited).unwrap();
    assert_ne!(wgsl_const(&m, "TILE"), f64::from(starplate::types::TILE_PX));
}
