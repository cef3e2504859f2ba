//! The PSF atlas cache (issue #23 item 2): a cached atlas is the fresh build's, bit for bit; any
//! input that shapes the atlas gives another key (one case per class of input), so a changed
//! configuration is rebuilt; a corrupt, truncated or foreign file is rebuilt, never trusted.

use starplate::config::{Config, PsfModel};
use starplate::io::atlas_cache::{self, AtlasCache, CacheOutcome};
use starplate::optics::atlas::Atlas;
use starplate::render::{build_atlas, build_atlas_cached, Renderer};

/// A small atlas configuration (2 × 2 nodes, 4 bands, 128² FFTs): fast on the CPU.
fn small() -> Config {
    let mut c = Config::default_scene();
    c.frame.width_px = 128;
    c.frame.height_px = 96;
    c.optics.psf_model = PsfModel::Atlas;
    let a = &mut c.optics.atlas;
    a.nodes_x = 2;
    a.nodes_y = 2;
    a.grid_n = 128;
    a.footprint_px = 8;
    c.optics.bands.count = 4;
    c.validate().unwrap();
    c
}

fn cached(cfg: &Config, dir: &std::path::Path) -> (Atlas, CacheOutcome) {
    let (a, o) = build_atlas_cached(
        &cfg.rig().unwrap(),
        &Renderer::Cpu,
        &AtlasCache::Dir(dir.to_owned()),
    )
    .unwrap();
    (a.unwrap(), o.unwrap())
}

fn same_tables(a: &Atlas, b: &Atlas) -> bool {
    a.sat.len() == b.sat.len()
        && a.sat
            .iter()
            .zip(&b.sat)
            .all(|(x, y)| x.to_bits() == y.to_bits())
        && a.colour_nm == b.colour_nm
        && a.reference_colour_nm.to_bits() == b.reference_colour_nm.to_bits()
        && (a.nodes, a.oversample, a.side) == (b.nodes, b.oversample, b.side)
        && a.half_tan == b.half_tan
        && a.centre_px == b.centre_px
        && a.tan_per_px.to_bits() == b.tan_per_px.to_bits()
        && a.origin_px.to_bits() == b.origin_px.to_bits()
        && a.camera == b.camera
}

#[test]
fn a_cached_atlas_is_the_fresh_build_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small();
    let fresh = build_atlas(&cfg.rig().unwrap(), &Renderer::Cpu)
        .unwrap()
        .unwrap();
    let (first, o1) = cached(&cfg, dir.path());
    assert!(matches!(o1, CacheOutcome::Stored(_)), "{o1:?}");
    let (second, o2) = cached(&cfg, dir.path());
    assert!(matches!(o2, CacheOutcome::Hit(_)), "{o2:?}");
    assert!(same_tables(&fresh, &first) && same_tables(&fresh, &second));
    // Each atlas has its own id (the GPU caches its upload by it).
    assert_ne!(first.id, second.id);
    // The comparator sees a one-ulp change.
    let mut off = second.clone();
    off.sat[7] = f64::from_bits(off.sat[7].to_bits() + 1);
    assert!(!same_tables(&fresh, &off));
}

#[test]
fn every_class_of_input_changes_the_key() {
    let base = small();
    let key = |c: &Config| {
        let spec = c.rig().unwrap().atlas.unwrap();
        atlas_cache::key(&spec, "cpu f64")
    };
    let k0 = key(&base);
    type Change = Box<dyn Fn(&mut Config)>;
    let cases: Vec<(&str, Change)> = vec![
        (
            "collimator wavefront",
            Box::new(|c| {
                c.optics.collimator.wavefront = [0.0, 8.5]
                    .map(|h| starplate::config::FieldWavefrontConfig {
                        field_deg: h,
                        zernike_noll_waves: vec![[9.0, 0.01]],
                    })
                    .to_vec()
            }),
        ),
        (
            "collimator stop",
            Box::new(|c| c.optics.collimator.stop_diameter_mm = 90.0),
        ),
        ("bands", Box::new(|c| c.optics.bands.count = 5)),
        ("band range", Box::new(|c| c.optics.bands.min_nm = 450.0)),
        (
            "colours",
            Box::new(|c| c.optics.atlas.colour_temperatures_k[0] = 3100.0),
        ),
        (
            "sensor focal length",
            Box::new(|c| c.sensor.focal_length_mm = 50.0),
        ),
        (
            "sensor pupil",
            Box::new(|c| c.sensor.aperture_diameter_mm = 28.0),
        ),
        ("pixel pitch", Box::new(|c| c.sensor.pixel_pitch_um = 6.0)),
        ("sensor rotation", Box::new(|c| c.sensor.rotation_deg = 0.5)),
        (
            "sensor lens wavefront",
            Box::new(|c| c.optics.atlas.defocus_waves = 0.25),
        ),
        ("nodes", Box::new(|c| c.optics.atlas.nodes_x = 3)),
        ("oversampling", Box::new(|c| c.optics.atlas.oversample = 5)),
        ("footprint", Box::new(|c| c.optics.atlas.footprint_px = 6)),
        ("FFT size", Box::new(|c| c.optics.atlas.grid_n = 256)),
        ("frame", Box::new(|c| c.frame.width_px = 130)),
        (
            "pupil offset",
            Box::new(|c| c.optics.atlas.pupil_offset_mm = 10.0),
        ),
        ("pinhole", Box::new(|c| c.rig.pinhole_diameter_um *= 1.5)),
        (
            "QE",
            Box::new(|c| c.sensor.qe_table = Some(vec![[400.0, 0.3], [1100.0, 0.3]])),
        ),
    ];
    for (what, change) in &cases {
        let mut c = base.clone();
        change(&mut c);
        c.validate().unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_ne!(key(&c), k0, "{what} left the key as it was");
    }
    // The builder and the code's version are in it too.
    let spec = base.rig().unwrap().atlas.unwrap();
    assert_ne!(atlas_cache::key(&spec, "gpu llvmpipe"), k0);
    // And an unchanged configuration keeps it.
    assert_eq!(key(&base.clone()), k0);
}

#[test]
fn a_changed_configuration_is_rebuilt_and_both_stay_cached() {
    let dir = tempfile::tempdir().unwrap();
    let a = small();
    let mut b = small();
    b.optics.atlas.defocus_waves = 0.4;
    assert!(matches!(cached(&a, dir.path()).1, CacheOutcome::Stored(_)));
    let (built_b, ob) = cached(&b, dir.path());
    assert!(matches!(ob, CacheOutcome::Stored(_)), "{ob:?}");
    let fresh_b = build_atlas(&b.rig().unwrap(), &Renderer::Cpu)
        .unwrap()
        .unwrap();
    assert!(same_tables(&built_b, &fresh_b));
    assert!(matches!(cached(&a, dir.path()).1, CacheOutcome::Hit(_)));
    assert!(matches!(cached(&b, dir.path()).1, CacheOutcome::Hit(_)));
}

#[test]
fn a_corrupt_truncated_or_foreign_file_is_rebuilt_never_trusted() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small();
    let fresh = build_atlas(&cfg.rig().unwrap(), &Renderer::Cpu)
        .unwrap()
        .unwrap();
    let (_, o) = cached(&cfg, dir.path());
    let CacheOutcome::Stored(file) = o else {
        panic!("{o:?}")
    };
    let good = std::fs::read(&file).unwrap();
    let damage: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "a flipped bit in a table",
            {
                let mut v = good.clone();
                let i = v.len() / 2;
                v[i] ^= 0x10;
                v
            },
            "SHA-256",
        ),
        ("truncated", good[..good.len() - 100].to_vec(), "SHA-256"),
        ("empty", Vec::new(), "too short"),
        (
            "another key's file",
            {
                let other = {
                    let mut c = cfg.clone();
                    c.optics.atlas.defocus_waves = 0.3;
                    let spec = c.rig().unwrap().atlas.unwrap();
                    atlas_cache::key(&spec, "cpu f64")
                };
                atlas_cache::encode(&fresh, &other)
            },
            "another key",
        ),
    ];
    for (what, bytes, reason) in damage {
        std::fs::write(&file, &bytes).unwrap();
        let (a, o) = cached(&cfg, dir.path());
        match &o {
            CacheOutcome::Replaced(_, why) => assert!(why.contains(reason), "{what}: {why}"),
            other => panic!("{what}: {other:?}"),
        }
        assert!(same_tables(&a, &fresh), "{what}");
        // The replacement is good again.
        assert_eq!(std::fs::read(&file).unwrap(), good, "{what}");
    }
}
