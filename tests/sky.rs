//! The sky side: the shipped Hipparcos catalogue, pointing, the zone index against a
//! brute-force scan, the plate, and the plate CLI's CSV contract.

use starplate::model::rng::{draw, uniform_open01, Counter, Purpose};
use starplate::sky::attitude::{unit_vector, Attitude};
use starplate::sky::catalog::Catalog;
use starplate::sky::field::{query, query_brute_force, FieldParams};
use starplate::sky::plate::{make_plate, PlateParams};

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
