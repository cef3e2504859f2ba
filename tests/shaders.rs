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
    use starplate::gpu::psf::{PsfJob, PsfParams, PsfTerm};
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
    use starplate::gpu::star_atlas::{AtlasParams, AtlasStar};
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
        std::mem::size_of::<starplate::gpu::psf::FftParams>()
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
