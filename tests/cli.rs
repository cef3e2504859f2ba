//! The `starplate` binary: default render, outputs readable by their own libraries, bench JSON
//! contract, and bad input that exits non-zero, names the problem and writes nothing.

use std::path::Path;
use std::process::Command;

fn starplate() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_starplate"));
    // The CLI tests check files and messages; the GPU path has its own tests.
    c.env(
        "STARPLATE_BACKEND",
        std::env::var("STARPLATE_CLI_BACKEND").unwrap_or_else(|_| "cpu".into()),
    );
    c
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn default_render_writes_every_file_readable() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let r = starplate()
        .args(["render", "--frames", "2", "--seed", "7", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(
        stdout.contains("rendered 2 frame(s)") && stdout.contains(&*out.to_string_lossy()),
        "{stdout}"
    );
    let names = files_in(&out);
    assert_eq!(names.len(), 10, "{names:?}");
    assert!(
        names.iter().all(|n| !n.contains(".tmp-")),
        "temporary file left: {names:?}"
    );

    // FITS via cfitsio: size, header, and the same pixels as the PNG.
    let mut f = fitsio::FitsFile::open(out.join("frame_0001.fits")).unwrap();
    let hdu = f.primary_hdu().unwrap();
    let data: Vec<u16> = hdu.read_image(&mut f).unwrap();
    assert_eq!(data.len(), 2048 * 2048);
    let exptime: f64 = hdu.read_key(&mut f, "EXPTIME").unwrap();
    assert_eq!(exptime, 0.1);
    let seed: String = hdu.read_key(&mut f, "SEED").unwrap();
    assert_eq!(seed, "7");
    let frame: i64 = hdu.read_key(&mut f, "FRAMEIDX").unwrap();
    assert_eq!(frame, 1);
    let offs: f64 = hdu.read_key(&mut f, "PIXOFFS").unwrap();
    assert_eq!(offs, 1.0);
    let png = image::open(out.join("frame_0001.png"))
        .unwrap()
        .into_luma16();
    assert_eq!(png.dimensions(), (2048, 2048));
    assert_eq!(png.as_raw(), &data, "FITS and PNG must hold the same frame");
    let other: Vec<u16> = {
        let mut f0 = fitsio::FitsFile::open(out.join("frame_0000.fits")).unwrap();
        f0.primary_hdu().unwrap().read_image(&mut f0).unwrap()
    };
    assert_ne!(other, data, "frames 0 and 1 must carry different noise");

    // EXR: expected electrons; its sum equals the truth's in-frame electrons.
    let (w, h, exp) = starplate::io::exr::read_exr(&out.join("frame_0001_expected.exr")).unwrap();
    assert_eq!((w, h), (2048, 2048));
    let truth = std::fs::read_to_string(out.join("frame_0001_truth.csv")).unwrap();
    let mut rdr = csv::Reader::from_reader(truth.as_bytes());
    let headers = rdr.headers().unwrap().clone();
    let col = headers
        .iter()
        .position(|h| h == "electrons_in_frame_e")
        .unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
    // The default scene is Orion's belt at V ≤ 6.5 through the rig: ~80 pinholes.
    assert!((40..=200).contains(&rows.len()), "{} stars", rows.len());
    let hip = headers.iter().position(|h| h == "hip").unwrap();
    assert!(
        rows.iter().all(|r| r[hip].parse::<u32>().is_ok()),
        "every star has its HIP id"
    );
    let in_frame: f64 = rows.iter().map(|r| r[col].parse::<f64>().unwrap()).sum();
    let total: f64 = exp.iter().map(|&v| f64::from(v)).sum();
    assert!(
        (total - in_frame).abs() < 1e-6 * in_frame,
        "EXR {total} vs truth {in_frame}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("frame_0001_truth.json")).unwrap())
            .unwrap();
    assert_eq!(json["stars"].as_array().unwrap().len(), rows.len());
    assert_eq!(json["frame"], 1);
}

fn fails_and_writes_nothing(args: &[&str], config: Option<&str>, want: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut cmd = starplate();
    cmd.args(args).arg("--out").arg(&out);
    if let Some(text) = config {
        let p = dir.path().join("bad.toml");
        std::fs::write(&p, text).unwrap();
        cmd.arg("--config").arg(&p);
    }
    let r = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success(), "must fail: {args:?} {config:?}");
    for w in want {
        assert!(stderr.contains(w), "stderr lacks `{w}`:\n{stderr}");
    }
    assert!(!out.exists(), "output folder written on error");
}

#[test]
fn bad_input_fails_cleanly() {
    fails_and_writes_nothing(
        &["render"],
        Some("[frame]\nwidth_px = \"x\"\n"),
        &["bad.toml:2:12", "frame.width_px"],
    );
    fails_and_writes_nothing(
        &["render"],
        Some("[detector]\nexposure_s = -0.5\n"),
        &["detector.exposure_s", "-0.5", "[0.000001, 3600]"],
    );
    fails_and_writes_nothing(
        &["render"],
        Some("[optics]\npsf_sigma_px = 0\n"),
        &["optics.psf_sigma_px"],
    );
    fails_and_writes_nothing(&["render", "--frames", "0"], None, &["render.frames"]);
    fails_and_writes_nothing(
        &["render", "--backend", "metal"],
        None,
        &["metal", "auto, vulkan, gl, cpu"],
    );
    fails_and_writes_nothing(
        &["render", "--config", "/nonexistent.toml"],
        None,
        &["/nonexistent.toml"],
    );
}

#[test]
fn bench_json_keeps_its_contract() {
    let r = starplate()
        .args([
            "bench", "render", "--width", "256", "--height", "128", "--stars", "50", "--frames",
            "3", "--json",
        ])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    for k in [
        "adapter",
        "backend",
        "width",
        "height",
        "stars",
        "frames",
        "star_pass_ms",
        "detector_pass_ms",
        "readback_ms",
        "total_ms",
        "mpix_per_s",
    ] {
        assert!(v.get(k).is_some(), "missing key {k} in {v}");
    }
    assert_eq!(
        (
            v["width"].as_u64(),
            v["height"].as_u64(),
            v["stars"].as_u64(),
            v["frames"].as_u64()
        ),
        (Some(256), Some(128), Some(50), Some(3))
    );
    assert!(v["total_ms"].as_f64().unwrap() > 0.0);
}

#[test]
fn paper_table2_json_keeps_its_contract() {
    let r = starplate()
        .args(["paper", "table2", "--json"])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 6);
    for k in [
        "range",
        "axis",
        "mounting",
        "flange",
        "ideal",
        "decoupled",
        "delta_to_ideal",
        "within_0_02",
    ] {
        assert!(rows[0].get(k).is_some(), "row lacks {k}");
    }
    assert_eq!(rows[0]["range"], "-25..20");
    assert_eq!(rows[5]["axis"], "z");
    assert!(v["improvement_percent"].is_number());
    assert!(!v["errata"].as_array().unwrap().is_empty());
}

#[test]
fn budget_json_keeps_its_contract_and_merge_reproduces_it() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("small.toml");
    std::fs::write(&cfg, "[frame]\nwidth_px = 1024\nheight_px = 1024\n").unwrap();
    let out = dir.path().join("budget");
    let budget = |extra: &[&str]| {
        let r = starplate()
            .args(["budget", "--temps", "0:40:20", "--trials", "2"])
            .args(["--sensitivity-trials", "1", "--json", "--config"])
            .arg(&cfg)
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        r.stdout
    };
    let v: serde_json::Value = serde_json::from_slice(&budget(&[])).unwrap();
    assert_eq!(v["trials"], 2);
    let rates = v["rates"].as_array().unwrap();
    assert_eq!(rates.len(), 12, "2 ranges × 3 axes × 2 quantities");
    for k in ["range", "axis", "quantity"] {
        assert!(rates[0][k].is_string(), "rate lacks {k}");
    }
    for k in [
        "mean_error_arcsec_per_c",
        "sigma_arcsec_per_c",
        "p95_abs_arcsec_per_c",
    ] {
        assert!(rates[0][k].is_number(), "rate lacks {k}");
    }
    let quantities: Vec<&str> = rates
        .iter()
        .map(|r| r["quantity"].as_str().unwrap())
        .collect();
    assert!(quantities.contains(&"sensor_own") && quantities.contains(&"boresight"));
    let sens = v["sensitivity"].as_array().unwrap();
    assert_eq!(sens.len(), 7, "every default effect");
    for k in [
        "sigma_alone_arcsec_per_c",
        "sigma_without_arcsec_per_c",
        "contribution_arcsec_per_c",
    ] {
        assert!(sens[0][k].is_number(), "sensitivity lacks {k}");
    }
    assert!(sens[0]["effect"].is_string());
    assert!(v["meets_0_02"].is_boolean());
    assert_eq!(v["dominant_effect"], sens[0]["effect"]);
    assert!(v["elapsed_s"].as_f64().unwrap() > 0.0);
    for f in [
        "report.json",
        "report.md",
        "tornado.png",
        "trials/trial-000001.json",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    // The merge of the folder reproduces the report (the trials are read back, not rerun).
    let r = starplate()
        .args(["budget", "merge", "--json"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let m: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(m, v);
    // Bad input names the flag and writes nothing.
    fails_and_writes_nothing(&["budget", "--trials", "0"], None, &["--trials"]);
    fails_and_writes_nothing(&["budget", "--shard", "2/2"], None, &["--shard", "2/2"]);
    fails_and_writes_nothing(
        &["budget"],
        Some("[budget.instrument]\nk_tolerance = -1\n"),
        &["budget.instrument.k_tolerance"],
    );
}

#[test]
fn campaign_json_keeps_its_contract() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("camp");
    let r = starplate()
        .args([
            "campaign",
            "--temps",
            "0:40:20",
            "--frames-per-temp",
            "2",
            "--json",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let rates = v["rates"].as_array().unwrap();
    assert_eq!(rates.len(), 6);
    for k in [
        "range",
        "axis",
        "truth_arcsec_per_c",
        "raw_arcsec_per_c",
        "decoupled_arcsec_per_c",
        "stderr_arcsec_per_c",
        "fixture_arcsec_per_c",
        "flange_arcsec_per_c",
        "sensor_own_arcsec_per_c",
        "truth_sensor_own_arcsec_per_c",
        "boresight_arcsec_per_c",
        "truth_boresight_arcsec_per_c",
    ] {
        // A range of two temperatures has no standard error (null); everything else is set.
        let ok = match k {
            "range" | "axis" => rates[0][k].is_string(),
            "stderr_arcsec_per_c" => rates[0].get(k).is_some(),
            _ => rates[0][k].is_number(),
        };
        assert!(ok, "rate lacks {k}");
    }
    assert_eq!(rates[0]["range"], "0..20");
    assert_eq!(rates[3]["range"], "20..40");
    assert!(v["elapsed_s"].as_f64().unwrap() > 0.0);
    for f in ["report.json", "report.md", "drift.png"] {
        assert!(out.join(f).exists(), "{f}");
    }
    let r = starplate()
        .args(["campaign", "--temps", "60:0:5", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("--temps"));
}

#[test]
fn render_view_all_writes_three_views_with_their_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let cfg = dir.path().join("c.toml");
    std::fs::write(
        &cfg,
        "[frame]\nwidth_px = 256\nheight_px = 256\n[scene]\nkind = \"random\"\nstar_count = 10\n\
         [defects]\ncosmic_rate_per_cm2_s = 1e4\n\
         [autocollimator]\nwidth_px = 128\nheight_px = 96\nprism_b_arcsec = [1.0, 2.0, 3.0]\n\
         prism_a_offset_arcsec = [-10.0, 0.0]\nprism_b_offset_arcsec = [10.0, 0.0]\n",
    )
    .unwrap();
    let r = starplate()
        .args(["render", "--view", "all", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for (sub, w) in [("", 256i64), ("autocollimator", 128), ("x-ccd", 128)] {
        let d = out.join(sub);
        assert!(
            files_in(&d)
                .iter()
                .filter(|n| n.starts_with("frame_0000"))
                .count()
                == 5
        );
        let mut f = fitsio::FitsFile::open(d.join("frame_0000.fits")).unwrap();
        let naxis1: i64 = f.primary_hdu().unwrap().read_key(&mut f, "NAXIS1").unwrap();
        assert_eq!(naxis1, w, "{sub}");
        let t: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join("frame_0000_truth.json")).unwrap())
                .unwrap();
        assert_eq!(t["view"]["rotations"]["prism_b_arcsec"][2], 3.0, "{sub}");
        assert!(t["cosmic_rays"].is_array(), "{sub}");
        if !sub.is_empty() {
            assert_eq!(t["view"]["returns"].as_array().unwrap().len(), 2);
            assert_eq!(t["stars"].as_array().unwrap().len(), 2);
        }
    }
    // 1e4 hits per cm² per s over 256² px of 5.5 µm (0.0198 cm²) for 0.1 s: ~20 hits, recorded.
    let t: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("frame_0000_truth.json")).unwrap()).unwrap();
    assert!(!t["cosmic_rays"].as_array().unwrap().is_empty());

    let bad = starplate()
        .args(["render", "--view", "sideways", "--out"])
        .arg(dir.path().join("bad"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("sideways"));
    assert!(!dir.path().join("bad").exists());
}

#[test]
fn config_default_prints_a_config_that_validates_and_validate_names_errors() {
    let dir = tempfile::tempdir().unwrap();
    let r = starplate().args(["config", "default"]).output().unwrap();
    assert!(r.status.success());
    let p = dir.path().join("default.toml");
    std::fs::write(&p, &r.stdout).unwrap();
    let v = starplate().arg("validate").arg(&p).output().unwrap();
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
    assert!(String::from_utf8_lossy(&v.stdout).contains("valid"));
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[detector]\nexposure_sec = 0.1\n").unwrap();
    let v = starplate().arg("validate").arg(&bad).output().unwrap();
    assert!(!v.status.success());
    let err = String::from_utf8_lossy(&v.stderr);
    assert!(
        err.contains("bad.toml:2") && err.contains("did you mean `exposure_s`?"),
        "{err}"
    );
}

/// How [`wcs_worst_arcsec`] reads the header: as written, with CD1_1 negated (the
/// comparator's self-test), or without its SIP terms (they must matter).
#[derive(Clone, Copy, PartialEq)]
enum WcsRead {
    AsWritten,
    FlipCd11,
    NoSip,
}

/// The largest separation, ″, between each single star's catalogue position and where the FITS
/// WCS of `fits` puts its truth pixel, and whether the header has SIP terms.
fn wcs_worst_arcsec(fits: &Path, truth: &Path, epoch: f64, read: WcsRead) -> (usize, f64, bool) {
    use starplate::sky::catalog::Catalog;
    let mut f = fitsio::FitsFile::open(fits).unwrap();
    let hdu = f.primary_hdu().unwrap();
    let s = |f: &mut fitsio::FitsFile, k: &str| -> String { hdu.read_key(f, k).unwrap() };
    let (c1, c2) = (s(&mut f, "CTYPE1"), s(&mut f, "CTYPE2"));
    let has_sip = c1.ends_with("-SIP");
    assert_eq!(c1, if has_sip { "RA---TAN-SIP" } else { "RA---TAN" });
    assert_eq!(c2, if has_sip { "DEC--TAN-SIP" } else { "DEC--TAN" });
    // SIP (Shupe et al. 2005): A_p_q, B_p_q for 2 ≤ p + q ≤ A_ORDER.
    let mut sip: Vec<(i32, i32, f64, f64)> = Vec::new();
    if has_sip && read != WcsRead::NoSip {
        let order: i64 = hdu.read_key(&mut f, "A_ORDER").unwrap();
        for n in 2..=order as i32 {
            for q in 0..=n {
                let p = n - q;
                let a: f64 = hdu.read_key(&mut f, &format!("A_{p}_{q}")).unwrap();
                let b: f64 = hdu.read_key(&mut f, &format!("B_{p}_{q}")).unwrap();
                sip.push((p, q, a, b));
            }
        }
    }
    let mut k = |name: &str| -> f64 { hdu.read_key(&mut f, name).unwrap() };
    let (crpix, crval) = ([k("CRPIX1"), k("CRPIX2")], [k("CRVAL1"), k("CRVAL2")]);
    let mut cd = [[k("CD1_1"), k("CD1_2")], [k("CD2_1"), k("CD2_2")]];
    if read == WcsRead::FlipCd11 {
        cd[0][0] = -cd[0][0];
    }
    // FITS WCS Paper II's TAN with LONPOLE 180, written as the gnomonic inverse of the
    // standard coordinates (ξ, η) = CD·(u + A, v + B), (u, v) = p − CRPIX (independently of
    // the writer's code).
    let sky_of = |x0: f64, y0: f64| -> [f64; 3] {
        let (u, v) = (x0 + 1.0 - crpix[0], y0 + 1.0 - crpix[1]);
        let (mut px, mut py) = (u, v);
        for &(p, q, a, b) in &sip {
            px += a * u.powi(p) * v.powi(q);
            py += b * u.powi(p) * v.powi(q);
        }
        let xi = (cd[0][0] * px + cd[0][1] * py).to_radians();
        let eta = (cd[1][0] * px + cd[1][1] * py).to_radians();
        let (a0, d0) = (crval[0].to_radians(), crval[1].to_radians());
        let dec = ((d0.sin() + eta * d0.cos()) / (1.0 + xi * xi + eta * eta).sqrt()).asin();
        let ra = a0 + xi.atan2(d0.cos() - eta * d0.sin());
        [dec.cos() * ra.cos(), dec.cos() * ra.sin(), dec.sin()]
    };
    let truth: serde_json::Value = serde_json::from_slice(&std::fs::read(truth).unwrap()).unwrap();
    let cat = Catalog::shared();
    let (mut worst, mut n): (f64, usize) = (0.0, 0);
    for st in truth["stars"].as_array().unwrap() {
        let merged = st["merged_hip"].as_str().is_some_and(|m| !m.is_empty());
        let Some(hip) = st["hip"].as_u64() else {
            continue;
        };
        if merged {
            continue;
        }
        let u = cat.by_hip(hip as u32).unwrap().unit_vector(epoch);
        let v = sky_of(st["x_px"].as_f64().unwrap(), st["y_px"].as_f64().unwrap());
        let cross = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let dot = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
        let sep = (cross[0].hypot(cross[1]).hypot(cross[2]))
            .atan2(dot)
            .to_degrees()
            * 3600.0;
        worst = worst.max(sep);
        n += 1;
    }
    (n, worst, has_sip)
}

#[test]
fn the_star_sensor_fits_carries_a_tan_sip_wcs_that_puts_each_star_on_its_catalogue_position() {
    let dir = tempfile::tempdir().unwrap();
    let epoch = starplate::config::Config::default_scene()
        .pointing
        .epoch_jyear;
    let scene = |name: &str, edit: &dyn Fn(String) -> String| {
        let p = dir.path().join(format!("{name}.toml"));
        std::fs::write(&p, edit(starplate::config::DEFAULT_SCENE_TOML.to_owned())).unwrap();
        p
    };
    // The default rig (the collimator's barrel distortion bends the beams: SIP); a rolled,
    // higher pointing through a sensor with its own distortion, rotation and principal-point
    // offset (SIP); and a precompensated plate seen by an ideal sensor (plain TAN, exact).
    let rolled = scene("rolled", &|t| {
        t.replace("roll_deg = 0.0", "roll_deg = 33.0")
            .replace("dec_deg = -1.0", "dec_deg = 41.0")
            .replace("rotation_deg = 0.0", "rotation_deg = 2.5")
            .replace(
                "principal_offset_px = [0.0, 0.0]",
                "principal_offset_px = [3.2, -1.7]",
            )
            .replace(
                "distortion = { k1 = 0.0, k2 = 0.0, k3 = 0.0, p1 = 0.0, p2 = 0.0 }",
                "distortion = { k1 = -0.02, k2 = 0.004, k3 = 0.0, p1 = 1e-4, p2 = -5e-5 }",
            )
    });
    let compensated = scene("compensated", &|t| {
        t.replace(
            "plate_precompensated = false",
            "plate_precompensated = true",
        )
    });
    for (name, p) in [("rolled", &rolled), ("compensated", &compensated)] {
        let t = std::fs::read_to_string(p).unwrap();
        assert_ne!(
            t,
            starplate::config::DEFAULT_SCENE_TOML,
            "{name}: no edit took"
        );
    }
    for (name, cfg, want_sip) in [
        ("default", None, true),
        ("rolled", Some(&rolled), true),
        ("compensated", Some(&compensated), false),
    ] {
        let out = dir.path().join(name);
        let mut c = starplate();
        c.args(["render", "--out"]).arg(&out);
        if let Some(p) = cfg {
            c.arg("--config").arg(p);
        }
        let r = c.output().unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let (fits, truth) = (
            out.join("frame_0000.fits"),
            out.join("frame_0000_truth.json"),
        );
        let (n, worst, sip) = wcs_worst_arcsec(&fits, &truth, epoch, WcsRead::AsWritten);
        eprintln!("{name}: WCS vs catalogue, {n} stars, worst {worst:.2e}″");
        assert_eq!(sip, want_sip, "{name}: SIP terms");
        // SIP of order 5 leaves < 1e-6 px (io::fits::SIP_ORDER) and the header holds 15
        // digits: 1e-4″ (5e-6 px at 21″/px) is a wide bound on both.
        assert!(n > 10 && worst < 1e-4, "{name}: {n} stars, worst {worst}″");
        // Self-tests: a wrong sign in the CD matrix (east and west swapped) must show, and
        // so must the distortion when its SIP terms are ignored (0.16 px at the corners).
        let (_, bad, _) = wcs_worst_arcsec(&fits, &truth, epoch, WcsRead::FlipCd11);
        assert!(
            bad > 10.0,
            "{name}: the comparator missed a flipped CD1_1 ({bad}″)"
        );
        if want_sip {
            let (_, plain, _) = wcs_worst_arcsec(&fits, &truth, epoch, WcsRead::NoSip);
            assert!(plain > 0.5, "{name}: without SIP only {plain}″ off");
        }
    }
}

#[test]
fn tile_compressed_fits_frames_read_back_to_the_same_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let render = |name: &str, compression: &str| {
        let cfg = dir.path().join(format!("{name}.toml"));
        std::fs::write(
            &cfg,
            format!(
                "[frame]\nwidth_px = 256\nheight_px = 256\n[scene]\nkind = \"random\"\n\
                 star_count = 30\n[batch]\nfits_compression = \"{compression}\"\n"
            ),
        )
        .unwrap();
        let out = dir.path().join(name);
        let r = starplate()
            .args(["render", "--backend", "cpu", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        out.join("frame_0000.fits")
    };
    let plain = render("plain", "none");
    let reference = starplate::io::read::read_frame(&plain).unwrap();
    let plain_bytes = std::fs::metadata(&plain).unwrap().len();
    for c in ["rice", "gzip", "hcompress"] {
        let p = render(c, c);
        let f = starplate::io::read::read_frame(&p).unwrap();
        assert_eq!(f.data, reference.data, "{c}: lossless");
        assert_eq!(f.gain_e_per_adu, reference.gain_e_per_adu, "{c}: header");
        // The image sits in a compressed binary table (ZIMAGE = T) behind an empty primary.
        let mut ff = fitsio::FitsFile::open(&p).unwrap();
        let hdu = ff.hdu(1).unwrap();
        let z: bool = hdu.read_key(&mut ff, "ZIMAGE").unwrap();
        assert!(z, "{c}: no ZIMAGE");
        let bytes = std::fs::metadata(&p).unwrap().len();
        eprintln!("{c}: {bytes} bytes against {plain_bytes}");
        assert!(bytes < plain_bytes, "{c}: {bytes} ≥ {plain_bytes}");
    }
    // A misspelt compression is named.
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[batch]\nfits_compression = \"zip\"\n").unwrap();
    let r = starplate()
        .args(["render", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.path().join("bad"))
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("fits_compression"));
}

#[test]
fn validate_reports_every_error_at_once_with_its_place() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "[frame]\nwidth_px = 0\nheigth_px = 512\n\n[detector]\nexposure_s = -1.0\n\
         gain_e_per_adu = 2.0\nread_noize_e = 3.0\n\n[sensor]\n\
         distortion = { k1 = 0.0, k9 = 1.0 }\nrotation_deg = 500.0\n\n[[scene.stars]]\n\
         x_px = 1.0\ny_px = 2.0\nmag = 3.0\ncolour = \"red\"\n\n[inject]\n\
         missing_probability = 2.0\n",
    )
    .unwrap();
    let r = starplate().arg("validate").arg(&bad).output().unwrap();
    assert!(!r.status.success());
    let err = String::from_utf8_lossy(&r.stderr);
    let want = [
        "bad.toml:2:12: key `frame.width_px`: = 0 is out of range",
        "bad.toml:3:1: unknown key `heigth_px` in `[frame]` (did you mean `height_px`?)",
        "bad.toml:6:14: key `detector.exposure_s`: = -1 is out of range",
        "bad.toml:8:1: unknown key `read_noize_e` in `[detector]` (did you mean `read_noise_e`?)",
        "bad.toml:11:26: unknown key `k9` in `[sensor.distortion]`",
        "bad.toml:12:16: key `sensor.rotation_deg`: = 500 is out of range",
        "bad.toml:18:1: unknown key `colour` in `[scene.stars[0]]`",
        "bad.toml:21:23: key `inject.missing_probability`: = 2 is out of range",
        "bad.toml: 8 error(s)",
    ];
    let mut at = 0;
    for w in want {
        let k = err[at..]
            .find(w)
            .unwrap_or_else(|| panic!("missing or out of order: {w}\n{err}"));
        at += k + w.len();
    }
    // The same checks accept a valid file, and a bad batch frame is still named.
    assert!(
        starplate::config::check::check(starplate::config::DEFAULT_SCENE_TOML, &bad).is_empty()
    );
    let job = dir.path().join("job.toml");
    std::fs::write(
        &job,
        "[batch]\nframes = 8\n[[batch.overrides]]\nframe = 5\nexposure_s = -1.0\n",
    )
    .unwrap();
    let r = starplate().arg("validate").arg(&job).output().unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && err.contains("frame 5") && err.contains("exposure_s"),
        "{err}"
    );
}

/// `validate` warns about tables the scene's kind ignores (a valid file, exit 0), and says
/// nothing of them when the kind reads them.
#[test]
fn validate_warns_about_tables_the_scene_kind_ignores() {
    let dir = tempfile::tempdir().unwrap();
    let random = dir.path().join("random.toml");
    std::fs::write(
        &random,
        "[scene]\nkind = \"random\"\nstar_count = 20\n[pointing]\nra_deg = 10.0\n",
    )
    .unwrap();
    let r = starplate().arg("validate").arg(&random).output().unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(
        err.contains(
            "random.toml: warning: [pointing] is set but ignored: `scene.kind` = \"random\""
        ),
        "{err}"
    );
    // A sky scene (the default kind) reads [pointing]; it ignores the random scene's count.
    let sky = dir.path().join("sky.toml");
    std::fs::write(
        &sky,
        "[scene]\nstar_count = 20\n[pointing]\nra_deg = 10.0\n",
    )
    .unwrap();
    let r = starplate().arg("validate").arg(&sky).output().unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(!err.contains("[pointing]"), "{err}");
    assert!(
        err.contains("warning: `scene.star_count` is set but ignored: `scene.kind` = \"sky\""),
        "{err}"
    );
}

/// A missing file is named once, with its cause once ("No such file" appeared twice in one
/// message when an I/O error's cause was printed after the error that already showed it).
#[test]
fn a_missing_file_is_named_once_with_its_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    for args in [
        vec!["batch", "no-such-job.toml", "--out", out],
        vec!["render", "--config", "no-such-job.toml", "--out", out],
        vec![
            "campaign",
            "--config",
            "no-such-job.toml",
            "--temps",
            "0:10:10",
            "--out",
            out,
        ],
        vec!["validate", "no-such-job.toml"],
        vec!["centroid", "no-such-job.fits"],
        vec![
            "optics",
            "report",
            "--config",
            "no-such-job.toml",
            "--out",
            out,
        ],
    ] {
        let r = starplate().args(&args).output().unwrap();
        assert!(!r.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&r.stderr).to_lowercase();
        assert_eq!(err.matches("no-such-job").count(), 1, "{args:?}: {err}");
        assert_eq!(err.matches("no such file").count(), 1, "{args:?}: {err}");
    }
}
