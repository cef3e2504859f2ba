//! `starplate centroid` and `starplate bench centroid`: the renderer's files in, the JSON
//! contracts out, and bad input that exits non-zero naming the file.

use std::path::Path;
use std::process::Command;

fn starplate() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_starplate"));
    c.env(
        "STARPLATE_BACKEND",
        std::env::var("STARPLATE_CLI_BACKEND").unwrap_or_else(|_| "cpu".into()),
    );
    c
}

/// Renders a 512² frame of 60 stars (V 2–8.5: SNR ≥ 60 with the default detector).
fn render(dir: &Path) -> std::path::PathBuf {
    let cfg = dir.join("scene.toml");
    std::fs::write(
        &cfg,
        "[frame]\nwidth_px = 512\nheight_px = 512\n[optics]\npsf_sigma_px = 1.0\n[scene]\nkind = \"random\"\nstar_count = 60\nseed = 3\n",
    )
    .unwrap();
    let out = dir.join("out");
    let r = starplate()
        .args(["render", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    out
}

#[test]
fn centroid_json_matches_the_truth_of_each_output_format() {
    let dir = tempfile::tempdir().unwrap();
    let out = render(dir.path());
    let truth = out.join("frame_0000_truth.csv");
    for (file, method) in [
        ("frame_0000.fits", "gauss"),
        ("frame_0000.png", "iwc"),
        ("frame_0000.fits", "cog"),
    ] {
        let r = starplate()
            .arg("centroid")
            .arg(out.join(file))
            .args(["--method", method, "--json", "--truth"])
            .arg(&truth)
            .output()
            .unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
        let stars = v["stars"].as_array().unwrap();
        for k in [
            "x",
            "y",
            "flux",
            "snr",
            "flags",
            "fwhm_px",
            "sigma_x_px",
            "background",
        ] {
            assert!(stars[0].get(k).is_some(), "star lacks {k}: {}", stars[0]);
        }
        let m = &v["match"];
        for k in [
            "rms_x_px",
            "rms_y_px",
            "bias_x_px",
            "bias_y_px",
            "completeness",
            "false_positives",
        ] {
            assert!(m.get(k).is_some(), "match lacks {k}: {m}");
        }
        // Bright, mostly isolated stars: all but close pairs are found, none invented; the
        // worst method's RMS (CoG) stays near its SNR-60 scale of ~0.03 px, blends aside.
        assert!(
            m["completeness"].as_f64().unwrap() >= 0.95,
            "{file} {method}: {m}"
        );
        assert_eq!(
            m["false_positives"].as_u64(),
            Some(0),
            "{file} {method}: {m}"
        );
        assert!(
            m["rms_x_px"].as_f64().unwrap() < 0.2,
            "{file} {method}: {m}"
        );
    }
    // The EXR (expected electrons, no noise) reads as f32 and gives a star list.
    let r = starplate()
        .arg("centroid")
        .arg(out.join("frame_0000_expected.exr"))
        .arg("--json")
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

#[test]
fn psf_fit_takes_an_oversampled_psf_image() {
    let dir = tempfile::tempdir().unwrap();
    let out = render(dir.path());
    // The renderer's PSF (σ = 1 px) as an EXR sampled 4× per pixel over ±6σ.
    let (n, os) = (49usize, 4.0);
    let c = (n as f64 - 1.0) / 2.0;
    let v: Vec<f32> = (0..n * n)
        .map(|k| {
            let (x, y) = (((k % n) as f64 - c) / os, ((k / n) as f64 - c) / os);
            (-(x * x + y * y) / 2.0).exp() as f32
        })
        .collect();
    let psf = dir.path().join("psf.exr");
    starplate::io::exr::write_exr(&psf, n as u32, n as u32, &v).unwrap();
    let r = starplate()
        .arg("centroid")
        .arg(out.join("frame_0000.fits"))
        .args([
            "--method",
            "psf",
            "--psf-oversample",
            "4",
            "--json",
            "--psf",
        ])
        .arg(&psf)
        .arg("--truth")
        .arg(out.join("frame_0000_truth.csv"))
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let m = &v["match"];
    assert!(m["completeness"].as_f64().unwrap() >= 0.95, "{m}");
    assert!(m["rms_x_px"].as_f64().unwrap() < 0.2, "{m}");
    // The PSF image with another method is refused.
    let r = starplate()
        .arg("centroid")
        .arg(out.join("frame_0000.fits"))
        .arg("--psf")
        .arg(&psf)
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("--method psf"));
}

#[test]
fn centroid_bad_input_names_the_file_and_fails() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.fits");
    std::fs::write(&junk, b"not a fits file at all").unwrap();
    let bad_truth = dir.path().join("t.csv");
    std::fs::write(&bad_truth, "id,x_px,y_px\n1,2,three\n").unwrap();
    let out = render(dir.path());
    let cases: Vec<(Vec<std::ffi::OsString>, &str)> = vec![
        (vec![junk.clone().into()], "junk.fits"),
        (vec![dir.path().join("none.fits").into()], "none.fits"),
        (
            vec![
                out.join("frame_0000.fits").into(),
                "--method".into(),
                "median".into(),
            ],
            "unknown centroid method",
        ),
        (
            vec![
                out.join("frame_0000.fits").into(),
                "--truth".into(),
                bad_truth.clone().into(),
            ],
            "t.csv",
        ),
        (
            vec![
                out.join("frame_0000.fits").into(),
                "--method".into(),
                "psf".into(),
            ],
            "--psf-sigma",
        ),
    ];
    for (args, want) in cases {
        let r = starplate().arg("centroid").args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "must fail: {args:?}");
        assert!(stderr.contains(want), "stderr lacks `{want}`:\n{stderr}");
    }
}

#[test]
fn bench_centroid_keeps_its_contract_and_writes_its_plots() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench");
    let r = starplate()
        .args([
            "bench",
            "centroid",
            "--grid-side",
            "6",
            "--field-px",
            "256",
            "--field-stars",
            "30",
            "--runs",
            "1",
            "--json",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let acc = v["accuracy"].as_array().unwrap();
    assert_eq!(acc.len(), 6 * 4, "six SNRs, four methods");
    for k in [
        "method",
        "psf_sigma_px",
        "snr",
        "rms_px",
        "crlb_px",
        "ratio",
    ] {
        assert!(acc[0].get(k).is_some(), "accuracy lacks {k}");
    }
    for a in acc {
        let (rms, crlb, ratio) = (
            a["rms_px"].as_f64().unwrap(),
            a["crlb_px"].as_f64().unwrap(),
            a["ratio"].as_f64().unwrap(),
        );
        assert!((ratio - rms / crlb).abs() < 1e-9 * ratio.max(1.0), "{a}");
    }
    let sc = v["scurve"].as_array().unwrap();
    assert_eq!(sc.len(), 6, "three widths, CoG and IWC");
    for k in ["method", "psf_sigma_px", "amplitude_px"] {
        assert!(sc[0].get(k).is_some(), "scurve lacks {k}");
    }
    for k in ["method", "width", "height", "stars", "ms_per_frame"] {
        assert!(v["throughput"].get(k).is_some(), "throughput lacks {k}");
    }
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "accuracy_sigma1.png",
            "completeness.png",
            "ratio_sigma1.png",
            "report.json",
            "report.md",
            "scurve.png"
        ]
    );
}

#[test]
fn a_fuzzed_exr_declaring_a_huge_window_is_refused_before_any_allocation() {
    // libFuzzer's `read` target found it: 1.7 kB whose header declares 65,482 × 131,062 px; the
    // exr crate allocated the 34 GB it declared and the process aborted. The reader now checks
    // every layer's size from the header first. (The corpus file's first byte picks the format.)
    let bytes = include_bytes!("../fuzz/corpus/read/finding_exr_huge_window");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("huge.exr");
    std::fs::write(&p, &bytes[1..]).unwrap();
    let e = starplate::io::read::read_frame(&p).unwrap_err().to_string();
    assert!(e.contains("exceeds the limit"), "{e}");
}
