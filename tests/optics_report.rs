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
            // Through the stop (F/11.2) the paper's "MTF > 0.8 at 38 lp/mm" cannot hold: the
            // diffraction limit itself is 0.652 at 650 nm.
            assert!(set["650"] < 0.66, "{f:?}");
            // Hopkins: |OTF| never exceeds the diffraction limit.
            for k in ["400", "650", "1100", "poly"] {
                assert!(set[k] <= r.diffraction_mtf38[k] + 1e-9, "{k}: {f:?}");
            }
        }
        for set in [
            &f.mtf38_full_aperture_sagittal,
            &f.mtf38_full_aperture_tangential,
        ] {
            // At 1100 nm not even the full aperture's diffraction limit reaches 0.8 (0.744).
            assert!(set["1100"] < 0.8, "{f:?}");
            for k in ["400", "650", "1100", "poly"] {
                assert!(
                    set[k] <= r.diffraction_mtf38_full_aperture[k] + 1e-9,
                    "{k}: {f:?}"
                );
            }
        }
        // Maréchal: Strehl ≈ exp(−(2πσ)²) for σ ≤ 0.13 waves (within a few per cent).
        let marechal = (-(std::f64::consts::TAU * f.wavefront_rms_untilted_waves).powi(2)).exp();
        assert!(
            (f.strehl - marechal).abs() < 0.03,
            "{} vs {marechal}",
            f.strehl
        );
        // At the sensor's Nyquist on the plate (90.9 lp/mm × 53.6/1122.5 = 4.34 lp/mm) the
        // collimator passes > 0.9 of the contrast: it is no limit for the frames.
        assert!((f.sensor_nyquist_lp_per_mm_at_plate - 4.3414).abs() < 1e-3);
        assert!(f.mtf_sensor_nyquist_sagittal["poly"] > 0.9, "{f:?}");
        assert!(f.strehl > 0.5 && f.strehl <= 1.0);
        // F/11.2: the Airy core is 2.3× the full aperture's (EE80 ≈ 1.0·λ·F#: 7.6 µm at the
        // reference spectrum's ~680 nm); aberrations widen it further.
        assert!(f.ee80_radius_um > 7.0 && f.ee80_radius_um < 15.0, "{f:?}");
        let sum: f64 = psfs[0].iter().sum();
        assert!((sum - 1.0).abs() < 1e-12);
    }
    assert!((r.f_number - 11.225).abs() < 1e-9 && r.stop_diameter_mm == 100.0);
    assert!((r.diffraction_mtf38["650"] - 0.6516).abs() < 1e-4);
    assert!((r.diffraction_mtf38["1100"] - 0.4253).abs() < 1e-4);
    assert!((r.diffraction_mtf38_full_aperture["650"] - 0.8482).abs() < 1e-4);
    assert!((r.diffraction_mtf38_full_aperture["1100"] - 0.744).abs() < 1e-3);
    // The default is a design without tilt (distortion is the Brown–Conrady term alone): its
    // RMS is the paper's with tilt removed, and its PV is within the paper's.
    assert!((worst.wavefront_rms_untilted_waves - 0.1247).abs() < 2e-4);
    assert!((worst.wavefront_rms_untilted_waves - worst.wavefront_rms_waves).abs() < 1e-12);
    // The full aperture meets 0.8 on axis, not at 8.5° tangentially.
    assert!(r.fields[0].mtf38_full_aperture_tangential["650"] > 0.8);
    assert!(worst.mtf38_full_aperture_tangential["650"] < 0.8);
    // The report's verdict on the paper's figures: PV and RMS met, the MTF neither through
    // the stop nor at the full aperture, and why (σ ≤ 0.038 waves would be needed).
    let met: Vec<bool> = r.paper_claims.iter().map(|c| c.met).collect();
    assert_eq!(met, [true, true, false, false], "{:?}", r.paper_claims);
    assert!(
        r.paper_claims[3].note.contains("σ ≤ 0.038"),
        "{}",
        r.paper_claims[3].note
    );
    // Distortion grows with field: zero on axis, −18.7 µm at 8.5° for k1 = −0.005.
    assert_eq!(r.fields[0].distortion_um, 0.0);
    assert!(
        (worst.distortion_um + 18.73).abs() < 0.01,
        "{}",
        worst.distortion_um
    );
}

/// EE80 of the unaberrated polychromatic PSF is the band-weighted Airy's: each band's Airy
/// EE(r) averaged with the bands' weights (the reference spectrum's electrons, which must not
/// be flat: the blue-weighted mean is the narrower), solved for 0.8 (bisection). The report
/// integrates the sampled PSF as cell-constant, i.e. convolved with one sample's box (h = 2.24
/// µm: Nyquist at 400 nm for F/11.2), which moves a radius of 3–4 samples outwards by about
/// h²/(6r)/2 ≈ 1 % (measured +1.35 % at the reference spectrum's 7.4 µm): outwards, within 2 %.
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
    let total: f64 = o.bands.iter().map(|b| b.weight).sum();
    let (w_lo, w_hi) = (o.bands[0].weight / total, o.bands[15].weight / total);
    assert!(w_lo > 4.0 * w_hi, "400 nm {w_lo}, 1100 nm {w_hi}");
    let ee = |radius: f64| {
        o.bands
            .iter()
            .map(|b| {
                b.weight
                    * starplate::optics::psf::airy_encircled_energy(
                        radius,
                        b.wavelength_nm,
                        f_number,
                    )
            })
            .sum::<f64>()
            / total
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
        got > lo && got / lo - 1.0 < 0.02,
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
fn the_stops_on_axis_diffraction_mtf_is_the_circular_pupils() {
    // The stop's OTF computed from its pupil (no aberration) against the analytic MTF of a
    // circular pupil, (2/π)(acos ν − ν√(1 − ν²)), ν = f·λ·F#, written here.
    let o = Config::default_scene().collimator_optics().unwrap();
    let n = o.system.f_number();
    assert!((n - 1122.5 / 100.0).abs() < 1e-12, "F/{n}");
    let w = starplate::optics::zernike::Wavefront::default();
    for nm in [400.0, 650.0, 1100.0] {
        for freq in [5.0, 38.0, 90.0] {
            let nu: f64 = freq * nm * 1e-6 * n;
            let want = if nu >= 1.0 {
                0.0
            } else {
                2.0 / std::f64::consts::PI * (nu.acos() - nu * (1.0 - nu * nu).sqrt())
            };
            for axis in [
                starplate::optics::psf::Axis::X,
                starplate::optics::psf::Axis::Y,
            ] {
                let got = starplate::optics::psf::mtf(&o.system, &w, nm, freq, axis);
                assert!(
                    (got - want).abs() < 1e-4,
                    "{nm} nm, {freq} lp/mm: {got} vs {want}"
                );
            }
        }
    }
    // Self-test: the full aperture's F-number would be told apart at 38 lp/mm.
    let full: f64 = 38.0 * 650e-6 * 1122.5 / 232.0;
    let full = 2.0 / std::f64::consts::PI * (full.acos() - full * (1.0 - full * full).sqrt());
    let got =
        starplate::optics::psf::mtf(&o.system, &w, 650.0, 38.0, starplate::optics::psf::Axis::X);
    assert!((got - full).abs() > 0.1);
}

#[test]
fn a_stop_whose_walk_off_overfills_the_element_is_refused() {
    let mut cfg = Config::default_scene();
    cfg.optics.collimator.exit_pupil_distance_mm = 800.0;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(
        e.contains("optics.collimator.aperture_mm") && e.contains("vignetted"),
        "{e}"
    );
    cfg.optics.collimator.exit_pupil_distance_mm = 400.0;
    cfg.validate().unwrap();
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
        for set in [
            "mtf38_sagittal",
            "mtf38_tangential",
            "mtf38_full_aperture_sagittal",
            "mtf38_full_aperture_tangential",
            "mtf_sensor_nyquist_sagittal",
            "mtf_sensor_nyquist_tangential",
        ] {
            for k in ["400", "650", "1100", "poly"] {
                assert!(f[set][k].is_number(), "{set}.{k} in {f}");
            }
        }
        assert!(f["sensor_nyquist_lp_per_mm_at_plate"].is_number(), "{f}");
        let terms = f["zernike_noll_waves"].as_array().unwrap();
        assert!(!terms.is_empty() && terms.iter().all(|t| t[0].is_number() && t[1].is_number()));
    }
    for k in ["stop_diameter_mm", "f_number"] {
        assert!(v[k].is_number(), "{k}");
    }
    for k in ["400", "650", "1100"] {
        assert!(v["diffraction_mtf38"][k].is_number(), "{k}");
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
        ("[optics.psf]\nstep_um = 3.0\n", "optics.psf.step_um"),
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
