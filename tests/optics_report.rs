//! `optics report`: its JSON contract, the paper's claims under the default configuration
//! (stated per wavelength), Hopkins' bound (no aberration raises the MTF above the diffraction
//! limit), and bad optics input refused by key.

use std::process::Command;

use starplate::config::Config;
use starplate::optics::report;

#[test]
fn default_collimator_meets_the_paper_where_physics_allows() {
    let o = Config::default_scene().collimator_optics().unwrap();
    let (r, psfs) = report::compute(&o).unwrap();
    assert_eq!(r.fields.len(), 6);
    assert_eq!(psfs.len(), 6);
    let worst = &r.fields[5];
    assert_eq!(worst.field_deg, 8.5);
    // The paper's totals at 8.5°: RMS 0.1247 λ (sampled on 400² points: ±2e-4), PV ≤ 0.7874.
    assert!(
        (worst.wavefront_rms_waves - 0.1247).abs() < 2e-4,
        "{}",
        worst.wavefront_rms_waves
    );
    for f in &r.fields {
        assert!(
            f.wavefront_rms_waves <= 0.1249 && f.wavefront_pv_waves <= 0.7874,
            "{f:?}"
        );
        for set in [&f.mtf38_sagittal, &f.mtf38_tangential] {
            // MTF > 0.8 at 38 lp/mm holds at 650 nm (and 400 nm, and polychromatic) at every field…
            assert!(
                set["650"] > 0.8 && set["400"] > 0.8 && set["poly"] > 0.8,
                "{f:?}"
            );
            // …but not at 1100 nm, where even the diffraction limit is 0.744.
            assert!(set["1100"] < 0.8, "{f:?}");
            // Hopkins: |OTF| never exceeds the diffraction limit.
            for k in ["400", "650", "1100", "poly"] {
                assert!(set[k] <= r.diffraction_mtf38[k] + 1e-9, "{k}: {f:?}");
            }
        }
        assert!(f.strehl > 0.9 && f.strehl <= 1.0);
        assert!(f.ee80_radius_um > 3.0 && f.ee80_radius_um < 6.0, "{f:?}");
        let sum: f64 = psfs[0].iter().sum();
        assert!((sum - 1.0).abs() < 1e-12);
    }
    assert!((r.diffraction_mtf38["650"] - 0.8482).abs() < 1e-4);
    assert!((r.diffraction_mtf38["1100"] - 0.744).abs() < 1e-3);
    // Distortion grows with field: zero on axis, −18.7 µm at 8.5° for k1 = −0.005.
    assert_eq!(r.fields[0].distortion_um, 0.0);
    assert!(
        (worst.distortion_um + 18.73).abs() < 0.01,
        "{}",
        worst.distortion_um
    );
}

/// EE80 of the unaberrated polychromatic PSF is the flat-weighted Airy's: each band's Airy
/// EE(r) averaged, solved for 0.8 (bisection), within 1 %.
#[test]
fn ee80_of_a_perfect_collimator_is_the_mean_airy() {
    let mut cfg = Config::default_scene();
    cfg.optics.collimator.wavefront = vec![starplate::config::FieldWavefrontConfig {
        field_deg: 0.0,
        zernike_noll_waves: vec![],
    }];
    cfg.optics.psf.report_field_deg = vec![0.0];
    let o = cfg.collimator_optics().unwrap();
    let (r, _) = report::compute(&o).unwrap();
    let f_number = o.system.f_number();
    let ee = |radius: f64| {
        o.bands
            .iter()
            .map(|b| {
                starplate::optics::psf::airy_encircled_energy(radius, b.wavelength_nm, f_number)
            })
            .sum::<f64>()
            / o.bands.len() as f64
    };
    let (mut lo, mut hi) = (0.0, 20.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if ee(mid) < 0.8 {
            lo = mid
        } else {
            hi = mid
        }
    }
    let got = r.fields[0].ee80_radius_um;
    assert!(
        (got / lo - 1.0).abs() < 0.01,
        "EE80 {got} µm, Airy mean {lo} µm"
    );
    for k in ["400", "650", "1100", "poly"] {
        assert!(
            (r.fields[0].mtf38_sagittal[k] - r.diffraction_mtf38[k]).abs() < 1e-5,
            "{k}"
        );
    }
}

#[test]
fn cli_writes_the_contract_and_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("optics");
    let r = Command::new(env!("CARGO_BIN_EXE_starplate"))
        .args(["optics", "report", "--json", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let fields = v["fields"].as_array().unwrap();
    assert_eq!(fields.len(), 6);
    for f in fields {
        for k in [
            "field_deg",
            "wavefront_pv_waves",
            "wavefront_rms_waves",
            "strehl",
            "ee80_radius_um",
            "distortion_um",
        ] {
            assert!(f[k].is_number(), "{k} in {f}");
        }
        for set in ["mtf38_sagittal", "mtf38_tangential"] {
            for k in ["400", "650", "1100", "poly"] {
                assert!(f[set][k].is_number(), "{set}.{k} in {f}");
            }
        }
    }
    let on_disk: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(on_disk, v);
    let csv = std::fs::read_to_string(out.join("report.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7, "{csv}");
    for png in ["mtf_sagittal.png", "mtf_tangential.png", "wavefront.png"] {
        let img = image::open(out.join(png)).unwrap().into_rgb8();
        let inked = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(inked > 1000, "{png}: {inked} inked pixels");
    }
}

#[test]
fn bad_optics_are_refused_by_key() {
    let dir = tempfile::tempdir().unwrap();
    for (toml, key) in [
        ("[optics.collimator]\naperture_mm = -1.0\n", "optics.collimator.aperture_mm"),
        (
            "[[optics.collimator.wavefront]]\nfield_deg = 0.0\nzernike_noll_waves = [[4.5, 0.1]]\n",
            "optics.collimator.wavefront[0].zernike_noll_waves[0]",
        ),
        (
            "[[optics.collimator.wavefront]]\nfield_deg = 1.0\nzernike_noll_waves = []\n[[optics.collimator.wavefront]]\nfield_deg = 0.5\nzernike_noll_waves = []\n",
            "optics.collimator.wavefront[1].field_deg",
        ),
        ("[optics.bands]\ncount = 4\nweights = [1.0, 2.0]\n", "optics.bands.weights"),
        ("[optics.psf]\ngrid_n = 500\n", "optics.psf.grid_n"),
        ("[optics.psf]\nstep_um = 2.0\n", "optics.psf.step_um"),
        ("[optics.psf]\nreport_field_deg = [9.0]\n", "optics.psf.report_field_deg[0]"),
    ] {
        let p = dir.path().join("bad.toml");
        std::fs::write(&p, toml).unwrap();
        let out = dir.path().join("never");
        let r = Command::new(env!("CARGO_BIN_EXE_starplate"))
            .args(["optics", "report", "--config"])
            .arg(&p)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success() && err.contains(key), "{toml}: {err}");
        assert!(!out.exists(), "{toml}: output written");
    }
}
