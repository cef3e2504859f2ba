//! Proof of no behaviour change (issue #20): SHA-256 sums of a fixed set of reference outputs,
//! kept in `tests/fixtures/reference_sums.txt`.
//!
//! Each case runs the `starplate` binary on the f64 CPU reference backend (its results depend
//! only on the code and on glibc's libm, not on a GPU driver; the GPU twin tests hold the GPU
//! to it) and hashes every file it writes and its JSON on stdout. Timings are removed from the
//! JSON before hashing (`elapsed_s`, `timings`, keys ending in `_ms`), and the temporary
//! folder's name from its strings; nothing else is. EXR files are hashed by their decoded
//! size and pixels: the exr crate compresses blocks in parallel and may write them in any
//! order, so the bytes differ from run to run while the image does not. Of `bench centroid`
//! only the accuracy rows are kept (its other keys are timings and the adapter). A
//! refactor must leave every sum equal. A change that is meant to change outputs (a physics
//! fix) rewrites the fixture explicitly:
//!
//! ```text
//! STARPLATE_UPDATE_REFERENCE=1 cargo test --release --test reference_outputs
//! ```
//!
//! and the diff of the fixture shows which outputs moved.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use sha2::{Digest, Sha256};

const FIXTURE: &str = "tests/fixtures/reference_sums.txt";

/// A small atlas frame: 256² px of the default rig, 3 × 3 field nodes, 256² FFTs, 4 bands.
const ATLAS_TOML: &str = "\
[frame]\nwidth_px = 256\nheight_px = 256\n\
[optics]\npsf_model = \"atlas\"\n\
[optics.bands]\ncount = 4\n\
[optics.atlas]\nnodes_x = 3\nnodes_y = 3\ngrid_n = 256\ndefocus_waves = 0.5\n\
[scene]\nkind = \"random\"\nstar_count = 40\nseed = 5\nmag_min = 3.0\nmag_max = 7.0\n";

fn starplate() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_starplate"));
    // The CPU reference, on a fixed thread count: its FITS ADAPTER card names the count.
    c.env("STARPLATE_BACKEND", "cpu")
        .env("RAYON_NUM_THREADS", "2");
    c
}

fn run(args: &[&str]) -> String {
    let out = starplate().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "starplate {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn sha(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// `v` without its timings: `elapsed_s`, `timings` and every key ending in `_ms`.
fn scrub(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|k, _| !(k == "elapsed_s" || k == "timings" || k.ends_with("_ms")));
            m.values_mut().for_each(scrub);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(scrub),
        _ => {}
    }
}

fn json_sum(stdout: &str, tmp: &Path) -> String {
    let mut v: serde_json::Value = serde_json::from_str(stdout).unwrap();
    scrub(&mut v);
    let text = v.to_string().replace(&*tmp.to_string_lossy(), "<tmp>");
    sha(text.as_bytes())
}

/// A file's sum: its bytes, or an EXR's decoded size and pixels.
fn file_sum(p: &Path) -> String {
    if p.extension().is_some_and(|e| e == "exr") {
        let (w, h, v) = starplate::io::exr::read_exr(p).unwrap();
        let mut bytes = format!("{w}x{h}:").into_bytes();
        bytes.extend(v.iter().flat_map(|x| x.to_le_bytes()));
        return sha(&bytes);
    }
    sha(&std::fs::read(p).unwrap())
}

/// Every file under `dir`, by its path relative to `dir`, into `sums` as `case/path`.
fn file_sums(case: &str, dir: &Path, sums: &mut BTreeMap<String, String>) {
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                sums.insert(format!("{case}/{rel}"), file_sum(&p));
            }
        }
    }
}

fn reference_sums() -> BTreeMap<String, String> {
    let tmp = tempfile::tempdir().unwrap();
    let dir = |n: &str| tmp.path().join(n).to_string_lossy().into_owned();
    let mut sums = BTreeMap::new();

    // The default scene (the README's first command), one frame.
    run(&["render", "--out", &dir("render")]);
    file_sums("render", &tmp.path().join("render"), &mut sums);
    // Its three views from one truth.
    run(&["render", "--view", "all", "--out", &dir("views")]);
    file_sums("views", &tmp.path().join("views"), &mut sums);
    // An atlas frame.
    let atlas_cfg = tmp.path().join("atlas.toml");
    std::fs::write(&atlas_cfg, ATLAS_TOML).unwrap();
    let atlas_cfg = atlas_cfg.to_string_lossy().into_owned();
    run(&["render", "--config", &atlas_cfg, "--out", &dir("atlas")]);
    file_sums("atlas", &tmp.path().join("atlas"), &mut sums);
    // The centroider on the default frame, against its truth.
    let frame = format!("{}/frame_0000.fits", dir("render"));
    let truth = format!("{}/frame_0000_truth.csv", dir("render"));
    for method in ["iwc", "gauss"] {
        let s = run(&[
            "centroid", &frame, "--truth", &truth, "--method", method, "--json",
        ]);
        sums.insert(format!("centroid-{method}.json"), json_sum(&s, tmp.path()));
    }
    // A three-temperature campaign of the default scene, two star frames a temperature.
    let s = run(&[
        "campaign",
        "--temps",
        "-25:55:40",
        "--frames-per-temp",
        "2",
        "--out",
        &dir("campaign"),
        "--json",
    ]);
    sums.insert("campaign.json".into(), json_sum(&s, tmp.path()));
    // The collimator's optics report.
    let s = run(&["optics", "report", "--out", &dir("optics"), "--json"]);
    sums.insert("optics-report.json".into(), json_sum(&s, tmp.path()));
    // The centroid benchmark's accuracy rows (a small grid).
    let s = run(&[
        "bench",
        "centroid",
        "--json",
        "--grid-side",
        "6",
        "--field-px",
        "512",
        "--field-stars",
        "60",
        "--runs",
        "1",
    ]);
    let accuracy = serde_json::from_str::<serde_json::Value>(&s).unwrap()["accuracy"].to_string();
    assert!(accuracy.len() > 100, "no accuracy rows: {s}");
    sums.insert(
        "bench-centroid-accuracy.json".into(),
        json_sum(&accuracy, tmp.path()),
    );
    sums
}

#[test]
fn reference_outputs_keep_their_sums() {
    let got = reference_sums();
    let text: String = got.iter().map(|(k, v)| format!("{v}  {k}\n")).collect();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(FIXTURE);
    if std::env::var("STARPLATE_UPDATE_REFERENCE").as_deref() == Ok("1") {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &text).unwrap();
        eprintln!("rewrote {FIXTURE} ({} sums)", got.len());
        return;
    }
    let want = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{FIXTURE}: {e} (STARPLATE_UPDATE_REFERENCE=1 writes it)"));
    let want: BTreeMap<String, String> = want
        .lines()
        .filter_map(|l| l.split_once("  "))
        .map(|(s, k)| (k.to_owned(), s.to_owned()))
        .collect();
    let changed: Vec<String> = want
        .keys()
        .chain(got.keys())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .filter(|k| want.get(*k) != got.get(*k))
        .map(|k| {
            format!(
                "{k}: fixture {} / now {}",
                want.get(k).map_or("-", String::as_str),
                got.get(k).map_or("-", String::as_str)
            )
        })
        .collect();
    assert!(
        changed.is_empty(),
        "reference outputs changed (a refactor must not change them; a physics change rewrites \
         the fixture with STARPLATE_UPDATE_REFERENCE=1):\n{}",
        changed.join("\n")
    );
}

#[test]
fn the_scrubber_removes_timings_only() {
    // Self-test: timings go, every other value stays and changes the sum.
    let a = r#"{"elapsed_s":1.5,"x":{"total_ms":3,"timings":{"a":1},"bias_px":0.01}}"#;
    let b = r#"{"elapsed_s":9.0,"x":{"total_ms":7,"timings":{"a":2},"bias_px":0.01}}"#;
    let c = r#"{"elapsed_s":1.5,"x":{"total_ms":3,"timings":{"a":1},"bias_px":0.02}}"#;
    let tmp = Path::new("/nowhere");
    assert_eq!(json_sum(a, tmp), json_sum(b, tmp));
    assert_ne!(json_sum(a, tmp), json_sum(c, tmp));
}
