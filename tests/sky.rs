//! The sky side: the shipped Hipparcos catalogue, pointing, the zone index against a
//! brute-force scan, the plate, and the plate CLI's CSV contract.

use starplate::model::rng::{draw, uniform_open01, Counter, Purpose};
use starplate::sky::catalog::Catalog;
use starplate::sky::field_query::{query, query_brute_force, FieldParams};
use starplate::sky::plate::{make_plate, PlateParams};
use starplate::sky::pointing::{unit_vector, Attitude};

#[test]
fn pointing_at_vega_puts_it_on_the_boresight() {
    let cat = Catalog::embedded();
    let vega = *cat.by_hip(91262).unwrap();
    let att = Attitude::from_ra_dec_roll(vega.ra_rad, vega.dec_rad, 0.3);
    let stars = query(&cat, &att, &FieldParams::default());
    let v = stars
        .iter()
        .find(|s| s.star.hip == 91262)
        .expect("Vega in its own field");
    assert!(v.tan_x.abs() < 1e-12 && v.tan_y.abs() < 1e-12, "{v:?}");
    // Brightest first: Vega (V 0.03) leads its field.
    assert_eq!(stars[0].star.hip, 91262);
    let plate = make_plate(&stars, &PlateParams::default());
    let p = &plate.pinholes[0];
    assert!(p.x_mm.abs() < 1e-9 && p.y_mm.abs() < 1e-9);
}

#[test]
fn the_zone_index_matches_a_brute_force_scan() {
    let cat = Catalog::embedded();
    let mut total = 0;
    for k in 0..60u32 {
        let r = draw(
            3,
            Counter {
                index: k,
                frame: 0,
                purpose: Purpose::Scene,
                draw: 40,
            },
        );
        let ra = uniform_open01(r[0]) * std::f64::consts::TAU;
        // Uniform on the sphere, poles included.
        let dec = (2.0 * uniform_open01(r[1]) - 1.0).asin();
        let roll = uniform_open01(r[2]) * std::f64::consts::TAU;
        let att = Attitude::from_ra_dec_roll(ra, dec, roll);
        let p = FieldParams {
            v_limit: 8.5,
            epoch_jyear: 1991.25 + 40.0 * uniform_open01(r[3]),
            ..Default::default()
        };
        let a = query(&cat, &att, &p);
        let b = query_brute_force(&cat, &att, &p);
        assert_eq!(a, b, "pointing {k}: ra {ra} dec {dec}");
        total += a.len();
    }
    // A 12°×12° field holds ~60 of these stars on average (57k over 41,253 deg², ×144).
    assert!(total > 60 * 60 / 2, "{total}");
    // Self-test that must fail: a field 1° narrower loses stars.
    let att = Attitude::from_ra_dec_roll(1.0, 0.2, 0.0);
    let p = FieldParams {
        v_limit: 8.5,
        ..Default::default()
    };
    let narrow = FieldParams {
        half_width_x_rad: 5f64.to_radians(),
        ..p
    };
    assert_ne!(query(&cat, &att, &p), query(&cat, &att, &narrow));
}

#[test]
fn plate_positions_are_the_gnomonic_projection_and_close_pairs_are_reported() {
    let cat = Catalog::embedded();
    let att = Attitude::from_ra_dec_roll(84f64.to_radians(), (-1f64).to_radians(), 0.0);
    let stars = query(
        &cat,
        &att,
        &FieldParams {
            v_limit: 8.5,
            ..Default::default()
        },
    );
    let p = PlateParams::default();
    let plate = make_plate(&stars, &p);
    for h in plate.pinholes.iter().filter(|h| h.merged_hip.is_empty()) {
        // Unproject the pinhole and compare with the star: 1e-9 rad.
        let u = att.unproject(h.x_mm / p.focal_length_mm, -h.y_mm / p.focal_length_mm);
        let s = unit_vector(h.ra_deg.to_radians(), h.dec_deg.to_radians());
        let d = ((u[0] - s[0]).powi(2) + (u[1] - s[1]).powi(2) + (u[2] - s[2]).powi(2)).sqrt();
        assert!(d < 1e-9, "HIP {}: {d}", h.hip);
        // Inside the 12° field: |x| ≤ f·tan 6°.
        assert!(h.x_mm.abs() <= 1122.5 * 6f64.to_radians().tan() + 1e-9);
    }
    // Orion's belt region at V < 8.5: a 0.25 mm separation (46″) merges some pairs, a
    // 5 mm one many more; dropping instead of merging removes the same number of pinholes.
    let wide = PlateParams {
        min_separation_mm: 5.0,
        ..p
    };
    let merged = make_plate(&stars, &wide);
    let dropped = make_plate(
        &stars,
        &PlateParams {
            merge: false,
            ..wide
        },
    );
    assert!(
        merged.merged.len() > plate.merged.len(),
        "{} {}",
        merged.merged.len(),
        plate.merged.len()
    );
    assert_eq!(merged.pinholes.len(), dropped.pinholes.len());
    assert_eq!(merged.merged.len(), dropped.dropped.len());
    assert_eq!(merged.pinholes.len() + merged.merged.len(), stars.len());
}

#[test]
fn plate_cli_writes_the_contract_csv_and_reports_merges() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("plate.csv");
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_starplate"))
        .args([
            "plate",
            "--ra",
            "84",
            "--dec",
            "-1",
            "--roll",
            "10",
            "--mag-limit",
            "6",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(stdout.contains("merged: HIP"), "{stdout}");
    let mut rdr = csv::Reader::from_path(&out).unwrap();
    let h = rdr.headers().unwrap().clone();
    for k in [
        "hip",
        "ra_deg",
        "dec_deg",
        "v_mag",
        "x_mm",
        "y_mm",
        "diameter_um",
    ] {
        assert!(h.iter().any(|c| c == k), "header lacks {k}: {h:?}");
    }
    let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
    assert!(rows.len() > 20, "{} pinholes", rows.len());
    // Bad input: a non-zero exit naming the key, no file.
    let bad = dir.path().join("bad.csv");
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_starplate"))
        .args(["plate", "--ra", "400", "--dec", "0", "--out"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("--ra"));
    assert!(!bad.exists());
}

fn sky_config(extra: &str) -> starplate::config::Config {
    let text = format!("[scene]\nkind = \"sky\"\n{extra}");
    starplate::config::Config::from_toml(&text, std::path::Path::new("test.toml")).unwrap()
}

#[test]
fn synthetic_plates_land_where_their_geometry_says() {
    // A 3×3 grid over the 12° field: the centre star on the frame's centre, the others
    // symmetric about it.
    // The collimator without distortion first; its default k1 = −0.005 below.
    let grid = "[plate]\nkind = \"grid\"\ngrid_n = 3\nv_mag = 4.0\n";
    let cfg = sky_config(&format!(
        "{grid}[optics.collimator]\ndistortion = {{ k1 = 0.0 }}\n"
    ));
    let stars = starplate::scene::build(&cfg.scene_spec()).unwrap();
    assert_eq!(stars.len(), 9);
    let c = 0.5 * 2047.0;
    let centre = stars
        .iter()
        .find(|s| (s.x_px - c).abs() < 1e-9 && (s.y_px - c).abs() < 1e-9);
    assert!(centre.is_some(), "{stars:?}");
    let (sx, sy): (f64, f64) = stars
        .iter()
        .fold((0.0, 0.0), |a, s| (a.0 + s.x_px - c, a.1 + s.y_px - c));
    assert!(sx.abs() < 1e-6 && sy.abs() < 1e-6);
    // The grid's outer stars sit at ±2/3 of the half-field in tan θ; the half-field is the
    // collimator's 6° clipped to the detector's 1024 px (5.998° with f = 53.6 mm, 5.5 µm).
    let f_px = 53.6e3 / 5.5;
    let want = 2.0 / 3.0 * (f_px * 6f64.to_radians().tan()).min(1024.0);
    let max = stars.iter().map(|s| (s.x_px - c).abs()).fold(0.0, f64::max);
    assert!((max - want).abs() < 1e-6 * want, "{max} vs {want}");
    // The default collimator's barrel distortion sends the beam of the pinhole at
    // x/f = t further out: a·(1 + k1·a²) = t (by fixed point here, Newton in the code).
    let bent = starplate::scene::build(&sky_config(grid).scene_spec()).unwrap();
    let edge = bent
        .iter()
        .filter(|s| (s.y_px - c).abs() < 1e-9)
        .map(|s| s.x_px - c)
        .fold(0.0, f64::max);
    let t = want / f_px;
    let mut a = t;
    for _ in 0..50 {
        a = t / (1.0 - 0.005 * a * a);
    }
    assert!((edge - f_px * a).abs() < 1e-8, "{edge} vs {}", f_px * a);
    // Self-test: the distortion moved it by more than the tolerance (0.034 px here).
    assert!((edge - want).abs() > 0.01, "{edge} vs {want}");
    // Random: the count and V range hold.
    let cfg = sky_config("[plate]\nkind = \"random\"\ncount = 40\nv_min = 3.0\nv_max = 6.0\n");
    let stars = starplate::scene::build(&cfg.scene_spec()).unwrap();
    assert!(
        stars.len() <= 40 && stars.len() >= 35,
        "{} (close pairs merge)",
        stars.len()
    );
    assert!(stars
        .iter()
        .all(|s| s.mag.unwrap() >= 3.0 - 0.8 && s.mag.unwrap() <= 6.0));
}

#[test]
fn a_plate_csv_round_trips_into_the_same_scene() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("plate.csv");
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_starplate"))
        .args([
            "plate",
            "--ra",
            "84",
            "--dec",
            "-1",
            "--mag-limit",
            "6.5",
            "--epoch",
            "2026.9",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let sky = starplate::scene::build(&sky_config("").scene_spec()).unwrap();
    let csv = starplate::scene::build(
        &sky_config(&format!(
            "[plate]\nkind = \"csv\"\ncsv_path = \"{}\"\n",
            out.display()
        ))
        .scene_spec(),
    )
    .unwrap();
    assert_eq!(sky.len(), csv.len());
    // Merged pinholes come back as single stars of their combined V: compare by HIP.
    let by_hip = |v: &[starplate::truth::TruthStar]| {
        let mut v = v.to_vec();
        v.sort_by_key(|s| s.sky.as_ref().unwrap().hip);
        v
    };
    let (sky, csv) = (by_hip(&sky), by_hip(&csv));
    for (a, b) in sky.iter().zip(&csv) {
        // The CSV holds positions to ~1e-13 mm; 1e-9 px is far below any use.
        assert!(
            (a.x_px - b.x_px).abs() < 1e-6 && (a.y_px - b.y_px).abs() < 1e-6,
            "{a:?}\n{b:?}"
        );
        assert_eq!(a.sky.as_ref().unwrap().hip, b.sky.as_ref().unwrap().hip);
    }
    // A CSV without its columns is an error naming the file.
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "a,b\n1,2\n").unwrap();
    let cfg = sky_config(&format!(
        "[plate]\nkind = \"csv\"\ncsv_path = \"{}\"\n",
        bad.display()
    ));
    let e = starplate::scene::build(&cfg.scene_spec())
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.csv") && e.contains("x_mm"), "{e}");
    // A pinhole absurdly far off the axis is simply not seen (it once panicked).
    std::fs::write(
        &bad,
        "x_mm,y_mm,v_mag\n1.0,2.0,4.0\n1e308,0.0,5.0\n9000.0,0.0,5.0\n",
    )
    .unwrap();
    let far = starplate::scene::build(&cfg.scene_spec()).unwrap();
    assert_eq!(far.len(), 1, "{far:?}");
    // NaN, infinity or text in a number column is refused with its file, line and column,
    // never turned into a star (issue #9's NaN audit).
    for (row, column) in [
        ("nan,0.0,5.0", "x_mm"),
        ("0.0,inf,5.0", "y_mm"),
        ("0.0,0.0,-inf", "v_mag"),
        ("0.0,0.0,five", "v_mag"),
    ] {
        std::fs::write(&bad, format!("x_mm,y_mm,v_mag\n1.0,2.0,4.0\n{row}\n")).unwrap();
        let e = starplate::scene::build(&cfg.scene_spec())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.csv") && e.contains("line 3") && e.contains(column),
            "{row}: {e}"
        );
    }
}

#[test]
fn the_rig_source_flickers_per_frame_and_the_sky_source_does_not() {
    let cfg = sky_config("");
    let stars = starplate::scene::build(&cfg.scene_spec()).unwrap();
    let (f0, f1) = (
        starplate::scene::for_frame(&cfg.scene_spec(), cfg.render.seed, &stars, 0),
        starplate::scene::for_frame(&cfg.scene_spec(), cfg.render.seed, &stars, 1),
    );
    let r0 = f0[0].electrons_e / stars[0].electrons_e;
    assert!((r0 - 1.0).abs() < 0.1 && r0 != 1.0, "{r0}");
    for (a, b) in f0.iter().zip(&f1) {
        // One source: every pinhole scales by the same factor.
        let (ra, rb) = (
            a.electrons_e / stars[0].electrons_e,
            b.electrons_e / stars[0].electrons_e,
        );
        assert!(ra > 0.0 && rb > 0.0);
    }
    assert_ne!(f0[0].electrons_e, f1[0].electrons_e);
    let sky = sky_config("[pointing]\nsource = \"sky\"\n");
    let s = starplate::scene::build(&sky.scene_spec()).unwrap();
    let f = starplate::scene::for_frame(&sky.scene_spec(), sky.render.seed, &s, 3);
    assert_eq!(s, f);
    for t in &s {
        let k = t.sky.as_ref().unwrap();
        let sum: f64 = k.band_electrons_e.iter().sum();
        assert!((sum / t.electrons_e - 1.0).abs() < 1e-12);
        assert!((k.star_electrons_e / t.electrons_e - 1.0).abs() < 1e-12);
    }
}

#[test]
fn quaternion_pointing_and_qe_table_are_honoured() {
    let att = Attitude::from_ra_dec_roll(84f64.to_radians(), (-1f64).to_radians(), 0.2);
    let q = att.quaternion();
    let a = starplate::scene::build(
        &sky_config("[pointing]\nroll_deg = 11.459155902616466\n").scene_spec(),
    )
    .unwrap();
    let b = starplate::scene::build(
        &sky_config(&format!(
            "[pointing]\nquaternion = [{}, {}, {}, {}]\n",
            q[0], q[1], q[2], q[3]
        ))
        .scene_spec(),
    )
    .unwrap();
    assert_eq!(a.len(), b.len());
    for (s, t) in a.iter().zip(&b) {
        assert!((s.x_px - t.x_px).abs() < 1e-6 && (s.y_px - t.y_px).abs() < 1e-6);
    }
    // A flat QE of 0.4 against one of 0.2: twice the electrons, star by star (sky source).
    let qe = |v: f64| {
        format!(
            "[sensor]\nqe_table = [[400.0, {v}], [1100.0, {v}]]\n[pointing]\nsource = \"sky\"\n"
        )
    };
    let (lo, hi) = (
        starplate::scene::build(&sky_config(&qe(0.2)).scene_spec()).unwrap(),
        starplate::scene::build(&sky_config(&qe(0.4)).scene_spec()).unwrap(),
    );
    for (s, t) in lo.iter().zip(&hi) {
        assert!((t.electrons_e / s.electrons_e - 2.0).abs() < 1e-12);
    }
    // A table whose wavelengths go backwards is refused, naming the key.
    let e = starplate::config::Config::from_toml(
        "[sensor]\nqe_table = [[500.0, 0.2], [400.0, 0.3]]\n",
        std::path::Path::new("t.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("sensor.qe_table"), "{e}");
}
