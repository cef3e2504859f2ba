//! `starplate batch`: shards whose union is byte-identical to one run, kill-and-resume that
//! loses and duplicates nothing, a corrupted file found and rendered again, a job with a bad
//! frame refused before anything is rendered, and `merge` refusing a frame listed twice.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use starplate::batch::{manifest_files, read_manifest, FileRecord};

fn starplate() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_starplate"));
    c.env(
        "STARPLATE_BACKEND",
        std::env::var("STARPLATE_CLI_BACKEND").unwrap_or_else(|_| "cpu".into()),
    );
    c
}

fn job(dir: &Path, frames: u32, side: u32, extra: &str) -> std::path::PathBuf {
    let p = dir.join("job.toml");
    std::fs::write(
        &p,
        format!(
            "[frame]\nwidth_px = {side}\nheight_px = {side}\n[scene]\nkind = \"random\"\nstar_count = 40\n\
             [defects]\nprnu_sigma = 0.01\ncosmic_rate_per_cm2_s = 100.0\n\
             [batch]\nframes = {frames}\nseed = 11\nviews = [\"star-sensor\", \"x-ccd\"]\n\
             formats = [\"fits\", \"png16\", \"preview\"]\nexposure_s = [0.05, 0.2]\ntemperature_c = [-25.0, 60.0]\n{extra}"
        ),
    )
    .unwrap();
    p
}

fn ok(c: &mut Command) -> String {
    let r = c.output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    String::from_utf8_lossy(&r.stdout).into_owned()
}

/// frame → its files, from a merged manifest.
fn files(out: &Path) -> BTreeMap<u32, Vec<FileRecord>> {
    manifest_files(&out.join("manifest.jsonl"))
        .unwrap()
        .into_iter()
        .collect()
}

#[test]
fn the_union_of_shards_is_byte_identical_to_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let j = job(dir.path(), 7, 96, "");
    let one = dir.path().join("one");
    ok(starplate().arg("batch").arg(&j).arg("--out").arg(&one));
    ok(starplate().args(["batch", "merge"]).arg(&one));
    let sharded = dir.path().join("sharded");
    for i in 0..3 {
        ok(starplate()
            .arg("batch")
            .arg(&j)
            .args(["--shard", &format!("{i}/3"), "--out"])
            .arg(&sharded));
    }
    ok(starplate()
        .args(["batch", "merge", "--frames", "7"])
        .arg(&sharded));
    let (a, b) = (files(&one), files(&sharded));
    assert_eq!(a.len(), 7);
    assert_eq!(a, b, "the shards' files differ from the single run's");
    // 2 views × (FITS, PNG, preview, truth CSV, truth JSON) a frame.
    assert!(a.values().all(|f| f.len() == 10));
    assert!(one.join("contact-sheet-x-ccd-shard-0-of-1.png").exists());
    assert!(sharded
        .join("contact-sheet-star-sensor-shard-2-of-3.png")
        .exists());
    // Self-test: another job seed changes the files.
    let other = dir.path().join("other");
    let j2 = job(dir.path(), 7, 96, "");
    let text = std::fs::read_to_string(&j2)
        .unwrap()
        .replace("seed = 11", "seed = 12");
    std::fs::write(&j2, text).unwrap();
    ok(starplate().arg("batch").arg(&j2).arg("--out").arg(&other));
    ok(starplate().args(["batch", "merge"]).arg(&other));
    assert_ne!(files(&other), a);
    // A frame listed by two shards is refused by merge.
    let m = sharded.join("manifest");
    let s0 = std::fs::read_to_string(m.join("shard-0-of-3.jsonl")).unwrap();
    std::fs::write(
        m.join("shard-9-of-9.jsonl"),
        s0.lines().next().unwrap().to_owned() + "\n",
    )
    .unwrap();
    let r = starplate()
        .args(["batch", "merge"])
        .arg(&sharded)
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("more than one shard"));
}

#[test]
fn kill_and_resume_loses_no_frame_and_duplicates_none_and_corruption_is_rendered_again() {
    let dir = tempfile::tempdir().unwrap();
    let n = 30;
    let j = job(dir.path(), n, 384, "");
    let out = dir.path().join("killed");
    let manifest = out.join("manifest").join("shard-0-of-1.jsonl");
    let mut child = starplate()
        .arg("batch")
        .arg(&j)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill it (SIGKILL) once a few frames are done, mid-batch.
    let t = Instant::now();
    loop {
        let done = read_manifest(&manifest).map_or(0, |v| v.len());
        if done >= 3 || t.elapsed() > Duration::from_secs(120) {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = read_manifest(&manifest).unwrap().len();
    assert!(
        before >= 3 && before < n as usize,
        "killed after {before} frames"
    );
    let report: serde_json::Value = serde_json::from_str(&ok(starplate()
        .arg("batch")
        .arg(&j)
        .args(["--resume", "--json", "--out"])
        .arg(&out)))
    .unwrap();
    assert_eq!(report["skipped"].as_u64().unwrap() as usize, before);
    assert_eq!(
        report["rendered"].as_u64().unwrap() as usize,
        n as usize - before
    );
    ok(starplate()
        .args(["batch", "merge", "--frames", &n.to_string()])
        .arg(&out));
    let resumed = files(&out);
    assert_eq!(resumed.len(), n as usize, "every frame once");
    // The same bytes as a run that was never killed.
    let clean = dir.path().join("clean");
    ok(starplate().arg("batch").arg(&j).arg("--out").arg(&clean));
    ok(starplate().args(["batch", "merge"]).arg(&clean));
    assert_eq!(files(&clean), resumed);
    // No temporary file is left behind (resume removes the killed run's).
    for sub in ["star-sensor", "x-ccd"] {
        for e in std::fs::read_dir(out.join(sub)).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(!name.starts_with('.'), "left behind: {name}");
        }
    }

    // Corrupt one byte of one file: resume renders that frame (only) again.
    let victim = out.join("star-sensor").join("frame_0007.fits");
    let mut bytes = std::fs::read(&victim).unwrap();
    let k = bytes.len() - 10;
    bytes[k] ^= 0x55;
    std::fs::write(&victim, bytes).unwrap();
    let report: serde_json::Value = serde_json::from_str(&ok(starplate()
        .arg("batch")
        .arg(&j)
        .args(["--resume", "--json", "--out"])
        .arg(&out)))
    .unwrap();
    assert_eq!(report["rendered"], 1, "{report}");
    assert_eq!(report["skipped"].as_u64().unwrap(), u64::from(n) - 1);
    ok(starplate().args(["batch", "merge"]).arg(&out));
    assert_eq!(files(&out), resumed, "the corrupted file was not restored");
}

#[test]
fn a_job_with_a_bad_frame_is_refused_before_anything_is_rendered() {
    let dir = tempfile::tempdir().unwrap();
    let j = job(
        dir.path(),
        8,
        64,
        "[[batch.overrides]]\nframe = 5\nexposure_s = -1.0\n",
    );
    let out = dir.path().join("out");
    let r = starplate()
        .arg("batch")
        .arg(&j)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!r.status.success());
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("frame 5") && err.contains("exposure_s"),
        "{err}"
    );
    assert!(!out.exists(), "something was written");
    // An override of a frame outside the job is named by key.
    let j = job(dir.path(), 8, 64, "[[batch.overrides]]\nframe = 8\n");
    let r = starplate()
        .arg("batch")
        .arg(&j)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&r.stderr).contains("batch.overrides[0].frame"));
    // A bad shard is named.
    let j = job(dir.path(), 8, 64, "");
    let r = starplate()
        .arg("batch")
        .arg(&j)
        .args(["--shard", "4/4", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!r.status.success() && String::from_utf8_lossy(&r.stderr).contains("--shard"));
    assert!(!out.exists());
}

/// The GPU backend the device-loss test needs: `vulkan` (lavapipe in CI). Without an adapter:
/// a failure under CI=true, else a skip.
fn gpu_backend() -> Option<&'static str> {
    match starplate::gpu::GpuContext::new(starplate::gpu::GpuBackend::Vulkan) {
        Ok(_) => Some("vulkan"),
        Err(e) if std::env::var("CI").as_deref() == Ok("true") => {
            panic!("CI=true and no GPU adapter: {e} (install mesa-vulkan-drivers)")
        }
        Err(e) => {
            eprintln!("SKIPPING the device-loss test, no adapter: {e}");
            None
        }
    }
}

#[test]
fn gpu_faults_are_retried_on_a_fresh_device_and_a_persistent_one_stops_with_a_consistent_manifest()
{
    let Some(backend) = gpu_backend() else { return };
    let gpu = || {
        let mut c = starplate();
        c.env("STARPLATE_BACKEND", backend);
        c
    };
    let dir = tempfile::tempdir().unwrap();
    let n = 6;
    let j = job(dir.path(), n, 96, "");
    let clean = dir.path().join("clean");
    ok(gpu().arg("batch").arg(&j).arg("--out").arg(&clean));
    ok(gpu().args(["batch", "merge"]).arg(&clean));
    let reference = files(&clean);

    // One loss (wgpu's Device::destroy before frame 2): retried on a fresh device, and the
    // job's bytes are those of the run that lost nothing.
    let once = dir.path().join("once");
    let r = gpu()
        .arg("batch")
        .arg(&j)
        .args(["--inject-device-loss", "2", "--json", "--out"])
        .arg(&once)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(
        err.contains("frame 2: GPU error (device lost"),
        "the loss was not met: {err}"
    );
    let report: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(report["retried"], 1, "{report}");
    assert_eq!(report["rendered"], n, "{report}");
    ok(gpu().args(["batch", "merge"]).arg(&once));
    assert_eq!(files(&once), reference, "the retried job's files differ");

    // A loss that comes back on the fresh device: the run stops naming the frame, the
    // manifest lists exactly the frames before it (each verifies), and --resume completes.
    let stuck = dir.path().join("stuck");
    let r = gpu()
        .arg("batch")
        .arg(&j)
        .args(["--inject-device-loss", "3:always", "--out"])
        .arg(&stuck)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success(),
        "a persistent loss did not stop the run"
    );
    assert!(
        err.contains("GPU error in frame 3") && err.contains("fresh device"),
        "{err}"
    );
    let listed = read_manifest(&stuck.join("manifest").join("shard-0-of-1.jsonl")).unwrap();
    let frames: Vec<u32> = listed.iter().map(|e| e.frame).collect();
    assert_eq!(frames, vec![0, 1, 2], "the manifest after the stop");
    assert!(listed.iter().all(|e| starplate::batch::verify(&stuck, e)));
    let report: serde_json::Value = serde_json::from_str(&ok(gpu()
        .arg("batch")
        .arg(&j)
        .args(["--resume", "--json", "--out"])
        .arg(&stuck)))
    .unwrap();
    assert_eq!(
        (report["skipped"].as_u64(), report["rendered"].as_u64()),
        (Some(3), Some(3))
    );
    ok(gpu().args(["batch", "merge"]).arg(&stuck));
    assert_eq!(files(&stuck), reference);

    // A validation error (an invalid copy submitted inside frame 4's error scopes) is a
    // typed GPU error of that frame too: retried on a fresh device, the same bytes.
    let invalid = dir.path().join("invalid");
    let r = gpu()
        .arg("batch")
        .arg(&j)
        .args(["--inject-validation-error", "4", "--json", "--out"])
        .arg(&invalid)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(
        err.contains("frame 4: GPU error (Validation Error") && err.contains("Copy at offset"),
        "the validation error was not met: {err}"
    );
    let report: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(report["retried"], 1, "{report}");
    ok(gpu().args(["batch", "merge"]).arg(&invalid));
    assert_eq!(files(&invalid), reference, "the retried job's files differ");

    // The injection needs a device: on the CPU reference it is refused by name.
    let r = starplate()
        .env("STARPLATE_BACKEND", "cpu")
        .arg("batch")
        .arg(&j)
        .args(["--inject-device-loss", "1", "--out"])
        .arg(dir.path().join("cpu"))
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("--inject-device-loss"));
}

/// Holds `out`'s lock of shard `i/n` as another batch run would (flock on its own open file).
fn hold_lock(out: &Path, i: u32, n: u32) -> std::fs::File {
    use std::os::unix::io::AsRawFd;
    std::fs::create_dir_all(out.join("manifest")).unwrap();
    let f = std::fs::File::create(out.join(format!("manifest/.lock-shard-{i}-of-{n}"))).unwrap();
    // SAFETY: flock on the descriptor of a file this test owns.
    assert_eq!(
        unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) },
        0
    );
    f
}

/// Two runs of one shard into one folder would both render everything and race on the
/// manifest: the second is refused with a message naming the shard and the folder, and renders
/// nothing. Shards of another count overlap and are refused too; another shard of the same
/// count runs. A lock dies with its run, so the refused run then succeeds.
#[test]
fn a_second_run_of_one_shard_into_one_folder_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let j = job(dir.path(), 4, 64, "");
    let out = dir.path().join("out");
    let held = hold_lock(&out, 0, 1);
    let r = starplate()
        .arg("batch")
        .arg(&j)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert!(
        err.contains("another batch run is rendering shard 0/1 into"),
        "{err}"
    );
    assert!(!out.join("star-sensor").join("frame_0000.fits").exists());
    let r = starplate()
        .arg("batch")
        .arg(&j)
        .args(["--shard", "1/2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert!(err.contains("shards of 1 and of 2 overlap"), "{err}");
    drop(held);
    // Another shard of the same count beside a live one is fine.
    let held = hold_lock(&out, 0, 2);
    ok(starplate()
        .arg("batch")
        .arg(&j)
        .args(["--shard", "1/2", "--out"])
        .arg(&out));
    drop(held);
    ok(starplate()
        .arg("batch")
        .arg(&j)
        .args(["--shard", "0/2", "--out"])
        .arg(&out));
    ok(starplate()
        .args(["batch", "merge", "--frames", "4"])
        .arg(&out));
    assert_eq!(files(&out).len(), 4);
    assert!(out.join("star-sensor").join("frame_0000.fits").exists());
}
