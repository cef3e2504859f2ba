//! Config errors name the file, line, column and key, or the key and its valid range.

use std::path::Path;

use starplate::config::Config;
use starplate::Error;

fn err(toml: &str) -> String {
    Config::from_toml(toml, Path::new("scene.toml"))
        .unwrap_err()
        .to_string()
}

#[test]
fn syntax_and_type_errors_name_file_line_column_and_key() {
    let e = err("[frame]\nwidth_px = \"wide\"\n");
    assert!(
        e.starts_with("scene.toml:2:12: key `frame.width_px`:"),
        "{e}"
    );
    let e = err("[detector]\ngain_e_per_adu = 2.0\nexposure_s = = 1\n");
    assert!(e.starts_with("scene.toml:3:"), "{e}");
    let e = err("[frame]\nwidht_px = 10\n");
    assert!(
        e.contains("scene.toml:2:") && e.contains("unknown field `widht_px`"),
        "{e}"
    );
    let e = err("[frame]\nwidth_px = -5\n");
    assert!(
        e.starts_with("scene.toml:2:12: key `frame.width_px`:"),
        "{e}"
    );
}

#[test]
fn out_of_range_values_name_the_key_and_the_range() {
    let cases = [
        ("[detector]\nexposure_s = -1.0", "`detector.exposure_s` = -1 is out of range: valid values are [0.000001, 3600]"),
        ("[detector]\nexposure_s = nan", "`detector.exposure_s` = NaN is out of range"),
        ("[frame]\nwidth_px = 0", "`frame.width_px` = 0 is out of range: valid values are [1, 16384]"),
        ("[frame]\nheight_px = 20000", "`frame.height_px` = 20000 is out of range"),
        ("[optics]\npsf_sigma_px = 0.0", "`optics.psf_sigma_px` = 0 is out of range: valid values are (0, 64]"),
        ("[optics]\npsf_sigma_px = -1.0", "`optics.psf_sigma_px` = -1 is out of range"),
        ("[detector]\ngain_e_per_adu = 0.0", "`detector.gain_e_per_adu` = 0 is out of range: valid values are (0, 10000]"),
        ("[detector]\nbit_depth = 17", "`detector.bit_depth` = 17 is out of range: valid values are [1, 16]"),
        ("[detector]\nread_noise_e = inf", "`detector.read_noise_e` = inf is out of range"),
        ("[scene]\nstar_count = 200001", "`scene.star_count` = 200001 is out of range"),
        ("[scene]\nmag_min = 5.0\nmag_max = 4.0", "`scene.mag_max` = 4 is out of range: valid values are [5, 30]"),
        ("[render]\nframes = 0", "`render.frames` = 0 is out of range"),
        ("[scene]\nkind = \"list\"\n[[scene.stars]]\nx_px = nan\ny_px = 1.0\nmag = 3.0", "`scene.stars[0].x_px` = NaN is out of range"),
        ("[scene]\nkind = \"list\"\n[[scene.stars]]\nx_px = 1.0\ny_px = 1.0\nmag = 3.0\nelectrons_e = 5.0", "`scene.stars[0]`: give exactly one of `mag` and `electrons_e`"),
        ("[scene]\nkind = \"list\"\n[[scene.stars]]\nx_px = 1.0\ny_px = 1.0\nelectrons_e = 5.0\nsigma_px = 0.0", "`scene.stars[0].sigma_px` = 0 is out of range"),
        ("[sensor]\nrotation_deg = 400.0", "`sensor.rotation_deg` = 400 is out of range"),
        ("[sensor]\ndistortion = { k1 = 11.0 }", "`sensor.distortion.k1` = 11 is out of range"),
        // Distortions that fold over inside their field (r(1 − 2r²) turns at r = 0.41): a
        // 10 mm sensor lens (corner r ≈ 0.8) and a 40° collimator (corner r ≈ 0.5).
        ("[sensor]\nfocal_length_mm = 10.0\ndistortion = { k1 = -2.0 }", "`sensor.distortion`: the distortion"),
        ("[rig]\ncollimator_field_deg = 40.0\n[optics.collimator]\naperture_mm = 600.0\ndistortion = { k1 = -2.0 }", "`optics.collimator.distortion`: the distortion"),
        // Barrel distortion that reaches only r_d = 2/3 (r(1 − r²/3) peaks at r = 1), short of
        // the frame's corners at r_d = 0.8: the lens folds before the corners, though not
        // inside the ideal box of the frame's own size (the check is on the preimage).
        ("[sensor]\nfocal_length_mm = 10.0\ndistortion = { k1 = -0.3333 }", "`sensor.distortion`: the distortion"),
    ];
    for (toml, want) in cases {
        let e = err(toml);
        assert!(
            e.starts_with(want),
            "input:\n{toml}\ngave: {e}\nwant: {want}"
        );
    }
}

#[test]
fn missing_file_names_the_path() {
    let e = Config::load(Path::new("/nonexistent/x.toml")).unwrap_err();
    assert!(matches!(e, Error::Io { .. }));
    assert!(e.to_string().starts_with("/nonexistent/x.toml:"), "{e}");
}

#[test]
fn a_list_scene_round_trips() {
    let c = Config::from_toml(
        "[scene]\nkind = \"list\"\n[[scene.stars]]\nx_px = 3.0\ny_px = 4.5\nmag = 5.0\n[[scene.stars]]\nx_px = 10.0\ny_px = 2.0\nelectrons_e = 1234.0\nsigma_px = 2.0\n",
        Path::new("s.toml"),
    )
    .unwrap();
    let stars = starplate::scene::build(&c.scene_spec()).unwrap();
    assert_eq!(stars.len(), 2);
    assert_eq!(
        (stars[0].x_px, stars[0].y_px, stars[0].sigma_px),
        (3.0, 4.5, 1.0)
    );
    // The zero point derived from the default sensor (30 mm pupil, lens 0.85, its QE) for a
    // V = 0 solar-type star; `tests/radiometry.rs` checks it against an integration.
    let zp = c.scene_photometry().zero_point_e_per_s;
    let want = zp * 10f64.powf(-2.0) * 0.1;
    assert!((stars[0].electrons_e - want).abs() < 1e-9 * want);
    assert!(
        (zp / 1.2e8 - 0.1).abs() < 0.05,
        "{zp}: about 1/11.5 of a 100 mm pupil's"
    );
    // An explicit zero point is taken as it is.
    let mut fixed = c.clone();
    fixed.photometry.zero_point_e_per_s = Some(1.2e8);
    let s = starplate::scene::build(&fixed.scene_spec()).unwrap();
    assert!((s[0].electrons_e - 1.2e8 * 1e-2 * 0.1).abs() < 1e-6);
    assert_eq!((stars[1].electrons_e, stars[1].sigma_px), (1234.0, 2.0));
}

#[test]
fn the_committed_config_reference_is_the_one_the_code_generates() {
    let generated = starplate::config::reference::markdown();
    let committed = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/config-reference.md"),
    )
    .unwrap();
    assert!(
        generated == committed,
        "docs/config-reference.md is stale: run `starplate config reference > docs/config-reference.md`"
    );
    // Every key of the full default configuration has a row (tables and lists of tables by
    // their headers), so the reference misses nothing the parser takes.
    let all: toml::Table = toml::from_str(&starplate::config::Config::default_toml()).unwrap();
    fn walk(t: &toml::Table, path: &str, doc: &str, n: &mut usize) {
        for (k, v) in t {
            let key = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            match v {
                toml::Value::Table(sub) => {
                    assert!(
                        doc.contains(&format!("## `[{key}]`")),
                        "no section for [{key}]"
                    );
                    walk(sub, &key, doc, n);
                }
                _ => {
                    let section = doc
                        .find(&format!("## `[{path}]`"))
                        .or_else(|| path.is_empty().then_some(0))
                        .unwrap_or_else(|| panic!("no section for [{path}]"));
                    let rest = &doc[section..];
                    let end = rest[3..].find("\n## ").map_or(rest.len(), |e| e + 3);
                    assert!(
                        rest[..end].contains(&format!("| `{k}` |")),
                        "no row for {key}"
                    );
                    *n += 1;
                }
            }
        }
    }
    let mut n = 0;
    walk(&all, "", &generated, &mut n);
    assert!(n > 120, "only {n} keys checked");
}

/// Every value `assets/default_scene.toml` writes is the code's default: the file says its
/// values are the defaults, and a user who writes only `[pointing]` gets what it shows.
#[test]
fn the_default_scene_file_holds_the_codes_defaults() {
    let file: toml::Table = toml::from_str(starplate::config::DEFAULT_SCENE_TOML).unwrap();
    let code = Config::from_toml("", std::path::Path::new("empty.toml")).unwrap();
    let code = toml::Table::try_from(code).unwrap();
    let mut differ = Vec::new();
    compare_leaves("", &file, &code, &mut differ);
    assert!(
        differ.is_empty(),
        "the file and the code differ: {differ:#?}"
    );

    // Self-test: the comparison sees a changed integer, a changed float and a key the code
    // lacks.
    let mut bad = file.clone();
    bad["frame"]["width_px"] = toml::Value::Integer(1024);
    bad["pointing"]["ra_deg"] = toml::Value::Float(84.5);
    bad["scene"]
        .as_table_mut()
        .unwrap()
        .insert("no_such_key".into(), toml::Value::Boolean(true));
    let mut found = Vec::new();
    compare_leaves("", &bad, &code, &mut found);
    assert_eq!(found.len(), 3, "{found:#?}");
}

fn compare_leaves(at: &str, file: &toml::Table, code: &toml::Table, out: &mut Vec<String>) {
    for (k, v) in file {
        let key = if at.is_empty() {
            k.clone()
        } else {
            format!("{at}.{k}")
        };
        match (v, code.get(k)) {
            (toml::Value::Table(f), Some(toml::Value::Table(c))) => compare_leaves(&key, f, c, out),
            (f, Some(c)) if same_value(f, c) => {}
            (f, c) => out.push(format!("{key}: file {f}, code {c:?}")),
        }
    }
}

fn same_value(a: &toml::Value, b: &toml::Value) -> bool {
    use toml::Value as V;
    match (a, b) {
        (V::Integer(x), V::Float(y)) | (V::Float(y), V::Integer(x)) => (*x as f64) == *y,
        (V::Table(x), V::Table(y)) => {
            x.len() == y.len()
                && x.iter()
                    .all(|(k, v)| y.get(k).is_some_and(|w| same_value(v, w)))
        }
        (V::Array(x), V::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(v, w)| same_value(v, w))
        }
        _ => a == b,
    }
}
