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
    let tm = v["throughput_methods"].as_array().unwrap();
    let methods: Vec<&str> = tm.iter().map(|m| m["method"].as_str().unwrap()).collect();
    assert_eq!(methods, ["cog", "iwc", "gauss", "psf"]);
    for m in tm {
        for k in ["ms_per_frame", "us_per_star", "threads"] {
            assert!(
                m[k].as_f64().is_some_and(|x| x > 0.0),
                "throughput_methods: {m}"
            );
        }
        // The fitting methods also report their single-star fits alone; the moments do not.
        let single = &m["us_per_star_without_pair_fits"];
        match m["method"].as_str().unwrap() {
            "gauss" | "psf" => assert!(single.as_f64().is_some_and(|x| x > 0.0), "{m}"),
            _ => assert!(single.is_null(), "{m}"),
        }
    }
    let det = v["detection"].as_array().unwrap();
    assert_eq!(det.len(), 6 * 2, "six SNRs, two PSF widths");
    for k in [
        "psf_sigma_px",
        "snr",
        "completeness",
        "false_alarms_per_mpix",
    ] {
        assert!(det[0].get(k).is_some(), "detection lacks {k}");
    }
    // Completeness rises with SNR: all of the SNR-20 stars, few of the SNR-3 ones.
    for w in det.chunks(6) {
        let c = |i: usize| w[i]["completeness"].as_f64().unwrap();
        assert!(c(5) > 0.9 && c(0) < 0.5, "{w:?}");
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

/// CRC-32 (ISO-HDLC, PNG's), bit by bit.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

#[test]
fn headers_that_declare_more_pixels_than_their_file_can_hold_are_refused_before_decoding() {
    let dir = tempfile::tempdir().unwrap();
    // FITS: one 2880-byte header block declaring 30,000² f32 (3.6 GB) and no data. Below the
    // 2^30-pixel cap, so only the budget tied to the file's size stops it.
    let mut h = String::new();
    for card in [
        "SIMPLE  =                    T",
        "BITPIX  =                  -32",
        "NAXIS   =                    2",
        "NAXIS1  =                30000",
        "NAXIS2  =                30000",
        "END",
    ] {
        h.push_str(&format!("{card:<80}"));
    }
    let fits = dir.path().join("liar.fits");
    std::fs::write(&fits, format!("{h:<2880}")).unwrap();
    // PNG: a valid signature and IHDR declaring 12,000² 16-bit grey (288 MB: under the image crate's own 512 MiB default, over our budget), one byte of data.
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend(12_000u32.to_be_bytes());
    ihdr.extend(12_000u32.to_be_bytes());
    ihdr.extend([16, 0, 0, 0, 0]);
    png.extend(13u32.to_be_bytes());
    png.extend(&ihdr);
    png.extend(crc32(&ihdr).to_be_bytes());
    // One IDAT (zlib of a single zero byte): the decoder reads its header up to here.
    let mut idat = b"IDAT".to_vec();
    idat.extend([0x78, 0x9c, 0x63, 0x00, 0x00, 0x00, 0x01, 0x00, 0x01]);
    png.extend(9u32.to_be_bytes());
    png.extend(&idat);
    png.extend(crc32(&idat).to_be_bytes());
    let png_path = dir.path().join("liar.png");
    std::fs::write(&png_path, png).unwrap();
    for (p, want) in [
        (&fits, "more than a file of this size"),
        (&png_path, "imit"),
    ] {
        let t = std::time::Instant::now();
        let e = starplate::io::read::read_frame(p).unwrap_err().to_string();
        let name = p.file_name().unwrap().to_string_lossy();
        assert!(e.contains(&*name) && e.contains(want), "{e}");
        // Refused from the header: no gigabytes touched.
        assert!(t.elapsed().as_secs_f64() < 1.0, "{name}: {:?}", t.elapsed());
    }
    // The budget: 4096 × the file's size, at least 64 MiB.
    assert_eq!(
        starplate::io::frame_data::decoded_budget_bytes(&fits),
        64 << 20
    );
    // A real frame passes it: the renderer's 512² FITS and PNG read back.
    let out = render(dir.path());
    for f in ["frame_0000.fits", "frame_0000.png"] {
        starplate::io::read::read_frame(&out.join(f)).unwrap();
    }
}

/// Writes `data` (row-major, `h` rows of `w`) as a 32-bit float FITS image.
fn write_f32_fits(path: &Path, w: usize, h: usize, data: &[f32]) {
    use fitsio::images::{ImageDescription, ImageType};
    let desc = ImageDescription {
        data_type: ImageType::Float,
        dimensions: &[h, w],
    };
    let mut f = fitsio::FitsFile::create(path)
        .with_custom_primary(&desc)
        .open()
        .unwrap();
    let hdu = f.primary_hdu().unwrap();
    hdu.write_image(&mut f, data).unwrap();
}

#[test]
fn a_float_frame_with_nan_and_infinite_pixels_centroids_the_rest_and_an_all_nan_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = render(dir.path());
    let frame = starplate::io::read::read_frame(&out.join("frame_0000.fits")).unwrap();
    let starplate::io::read::FrameData::U16(adu) = frame.data else {
        panic!("the renderer's FITS is u16")
    };
    let (w, h) = (frame.width, frame.height);
    // Dead columns 300..306 as NaN, a row of +∞ (a hot readout glitch) and scattered −∞.
    let mut v: Vec<f32> = adu.iter().map(|&a| f32::from(a)).collect();
    for y in 0..h {
        for x in 300..306 {
            v[y * w + x] = f32::NAN;
        }
    }
    // The infinite row runs through the brightest star clear of the NaN columns.
    let rows = starplate::io::truth::read_truth_csv(&out.join("frame_0000_truth.csv")).unwrap();
    let cut = rows
        .iter()
        .filter(|r| r.y_px > 10.0 && r.y_px < h as f64 - 10.0 && (r.x_px - 303.0).abs() > 12.0)
        .filter(|r| r.x_px > 10.0 && r.x_px < w as f64 - 10.0)
        .max_by(|a, b| a.electrons_e.total_cmp(&b.electrons_e))
        .unwrap();
    let row = cut.y_px.round() as usize;
    for x in 0..w {
        v[row * w + x] = f32::INFINITY;
    }
    for k in (7..w * h).step_by(9973) {
        v[k] = f32::NEG_INFINITY;
    }
    let holed = dir.path().join("holed.fits");
    write_f32_fits(&holed, w, h, &v);
    let r = starplate()
        .arg("centroid")
        .arg(&holed)
        .args(["--json", "--truth"])
        .arg(out.join("frame_0000_truth.csv"))
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let j: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let stars = j["stars"].as_array().unwrap();
    for s in stars {
        for k in ["x", "y", "flux", "snr", "background"] {
            assert!(s[k].as_f64().is_some_and(f64::is_finite), "{k} of {s}");
        }
        let x = s["x"].as_f64().unwrap();
        assert!(
            !(299.5..306.5).contains(&x),
            "a star on the NaN columns: {s}"
        );
    }
    // Missing pixels may lose the stars on them, never invent one: the star cut in two by the
    // infinite row is one estimate, not two.
    let m = &j["match"];
    let near: Vec<_> = stars
        .iter()
        .filter(|s| {
            (s["x"].as_f64().unwrap() - cut.x_px).hypot(s["y"].as_f64().unwrap() - cut.y_px) < 4.0
        })
        .collect();
    assert_eq!(near.len(), 1, "the star cut by row {row}: {near:?}");
    assert_eq!(m["false_positives"].as_u64(), Some(0), "{m}");
    assert!(m["completeness"].as_f64().unwrap() >= 0.85, "{m}");
    // Nothing finite: an error naming the file.
    let blank = dir.path().join("blank.fits");
    write_f32_fits(&blank, 64, 64, &vec![f32::NAN; 64 * 64]);
    let r = starplate().arg("centroid").arg(&blank).output().unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert!(
        err.contains("blank.fits") && err.contains("no finite pixel"),
        "{err}"
    );
}

#[test]
fn npy_frames_round_trip_and_keep_numpy_s_layout() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (5u32, 3u32);
    let adu: Vec<u16> = (0..w * h).map(|k| (k * 4099) as u16).collect();
    let p = dir.path().join("f.npy");
    starplate::io::npy::write_npy(&p, w, h, &adu).unwrap();
    // NEP 1 by hand: magic, version 1.0, a header dict, then C-order little-endian u16.
    let bytes = std::fs::read(&p).unwrap();
    assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
    let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(&bytes[10..10 + hlen]).unwrap();
    assert!(header.contains("'descr': '<u2'"), "{header}");
    assert!(header.contains("'fortran_order': False"), "{header}");
    let compact: String = header.chars().filter(|c| *c != ' ').collect();
    assert!(
        compact.contains("'shape':(3,5)") || compact.contains("'shape':(3,5,)"),
        "{header}"
    );
    assert_eq!((10 + hlen) % 64, 0, "the data start is 64-byte aligned");
    let data: Vec<u16> = bytes[10 + hlen..]
        .chunks(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect();
    assert_eq!(
        data, adu,
        "row-major: a[row, column] = adu[row * width + column]"
    );
    // The centroider's reader takes it back as the same u16 frame.
    let f = starplate::io::read::read_frame(&p).unwrap();
    assert_eq!((f.width, f.height), (5, 3));
    assert_eq!(f.data, starplate::io::read::FrameData::U16(adu));
    // A 3-D array is refused by name.
    let bad = dir.path().join("cube.npy");
    let mut b = bytes.clone();
    let open = header.find("'shape': (").unwrap() + "'shape': (".len();
    let close = open + header[open..].find(')').unwrap();
    // One character longer: take one of the padding spaces after the dict.
    let h3 = format!("{}3, 5, 1{}", &header[..open], &header[close..]).replacen("} ", "}", 1);
    assert_eq!(h3.len(), hlen);
    b.splice(10..10 + hlen, h3.bytes());
    std::fs::write(&bad, &b).unwrap();
    let e = starplate::io::read::read_frame(&bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cube.npy") && e.contains("2-D"), "{e}");
}
