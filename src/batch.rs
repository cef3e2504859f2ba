//! Headless batches (`starplate batch`): N frames whose parameters derive only from (job seed,
//! frame index), so that any subset renders identically anywhere; shards that need no
//! coordinator; a manifest with checksums; resume that trusts only verified files.
//!
//! - **Parameters.** Frame k's drawn values come from Philox keyed by the job seed, counter
//!   (k, 0, `Purpose::Batch`, 0): exposure, temperature and a random scene's faintest magnitude
//!   uniform over their `[lo, hi]`, and a random attitude uniform over the sphere (RA uniform,
//!   sin Dec uniform, roll uniform). `[[batch.overrides]]` replace drawn values for listed
//!   frames. A `random` scene also gets its own star seed per frame. The noise uses the job seed
//!   and the frame index as its counter word, as `render` does.
//! - **Shards.** `I/N` (0 ≤ I < N) renders frames I, I + N, I + 2N, …: a Slurm array task or a
//!   Kubernetes Indexed Job passes its index. Each shard keeps its own manifest,
//!   `manifest/shard-I-of-N.jsonl`; `merge` joins them into `manifest.jsonl`.
//! - **Manifest.** One JSON line a frame, appended (and flushed) only after all its files are
//!   in place under their final names and synced (each written to a temporary name and
//!   renamed; a syncer thread syncs a frame's files while the next frame is written): its
//!   parameters, every file's path, size and SHA-256, and its timings. A process killed at any
//!   moment loses at most the frames in flight; a line it cut short is ignored on resume.
//! - **Resume.** A frame is skipped when its manifest line's files all exist with their sizes
//!   and checksums; anything else is rendered again (the same bytes: the frame depends only on
//!   its index), and the shard's manifest is rewritten without the entries that failed.

use std::collections::BTreeMap;
use std::io::{BufRead, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::config::Config;
use crate::error::{Error, Result};
use crate::frame::RenderOptions;
use crate::io::atomic::write_bytes_atomic;
use crate::io::Format;
use crate::optics::atlas::Atlas;
use crate::render::Renderer;
use crate::rig::Rig;
use crate::views::{render_views, View, ViewFrame};

pub use crate::config::batch_plan::{frame_config, frame_params, plan, FrameParams};
use crate::io;
use crate::io::atlas_cache::AtlasCache;
use crate::io::atlas_cache::CacheOutcome;
use crate::io::atomic;
use crate::io::preview;
use crate::render;
use crate::scene;
use crate::views;

/// A shard: frames `index`, `index + count`, ….
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// 0-based shard index.
    pub index: u32,
    /// Shards in all.
    pub count: u32,
}

impl Default for Shard {
    /// The whole job.
    fn default() -> Self {
        Self::ALL
    }
}

impl Shard {
    /// The whole job.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `I/N` with 0 ≤ I < N.
    pub fn parse(s: &str) -> Result<Self> {
        let bad = || Error::Invalid {
            key: "--shard".into(),
            message: format!("`{s}`: expected I/N with 0 <= I < N (e.g. 0/4)"),
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (u32, u32) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }

    /// The shard's frames of a job of `frames`.
    pub fn frames(self, frames: u32) -> impl Iterator<Item = u32> {
        (self.index..frames).step_by(self.count as usize)
    }

    /// The shard's manifest under `out`.
    pub fn manifest(self, out: &Path) -> PathBuf {
        out.join("manifest")
            .join(format!("shard-{}-of-{}.jsonl", self.index, self.count))
    }
}

/// One written file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileRecord {
    /// Path relative to the batch folder, `/`-separated.
    pub path: String,
    /// Size, bytes.
    pub bytes: u64,
    /// SHA-256, lower-case hex.
    pub sha256: String,
}

/// One manifest line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ManifestEntry {
    /// Frame index.
    pub frame: u32,
    /// Its parameters.
    pub params: FrameParams,
    /// Its files.
    pub files: Vec<FileRecord>,
    /// Rendering time of all its views, ms.
    pub render_ms: f64,
    /// Writing time, ms.
    pub write_ms: f64,
}

/// SHA-256 of a file, hex.
pub fn sha256_file(path: &Path) -> Result<String> {
    let io = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(io)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// The entries of a manifest file (none if it does not exist). A last line without its newline
/// (a process killed while appending it) is ignored; any other unreadable line is an error
/// naming the file and line.
pub fn read_manifest(path: &Path) -> Result<Vec<ManifestEntry>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(Error::Io {
                path: path.to_owned(),
                source,
            })
        }
    };
    let complete = text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<ManifestEntry>(line) {
            Ok(e) => out.push(e),
            Err(_) if i + 1 == lines.len() && !complete => {}
            Err(e) => {
                return Err(Error::Format {
                    path: path.to_owned(),
                    message: format!("line {}: {e}", i + 1),
                })
            }
        }
    }
    Ok(out)
}

/// The entry's files all exist with their sizes and checksums.
pub fn verify(out: &Path, e: &ManifestEntry) -> bool {
    e.files.iter().all(|f| {
        let p = out.join(&f.path);
        std::fs::metadata(&p).is_ok_and(|m| m.len() == f.bytes)
            && sha256_file(&p).is_ok_and(|h| h == f.sha256)
    })
}

/// The folder of a view's files.
pub fn view_dir(out: &Path, v: View) -> PathBuf {
    out.join(v.name())
}

/// What a batch run did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct BatchReport {
    /// Frames rendered now.
    pub rendered: u32,
    /// Frames skipped as already done and verified.
    pub skipped: u32,
    /// Frames retried on a fresh device after a GPU error.
    pub retried: u32,
    /// Wall time, s.
    pub seconds: f64,
}

/// What a batch run reports as it goes: the library prints nothing, its caller shows these.
#[derive(Clone, Debug, PartialEq)]
pub enum BatchEvent<'a> {
    /// `done` of the shard's `total` frames are in place.
    Progress {
        /// Frames in place.
        done: u32,
        /// The shard's frames.
        total: u32,
    },
    /// Frame `frame` met a GPU error and is retried once on a fresh device.
    Retrying {
        /// The frame.
        frame: u32,
        /// What the device said.
        message: &'a str,
    },
    /// The syncer failed too, after the writer had (the writer's error is returned).
    SyncerFailed {
        /// The syncer's error.
        message: String,
    },
    /// The job's PSF atlas came from (or went into) the atlas cache.
    Atlas(CacheOutcome),
}

/// A rendered frame on its way to the writer.
struct Done {
    params: FrameParams,
    /// The frame's rig (its FITS headers come from it).
    rig: Box<Rig>,
    views: Vec<ViewFrame>,
    render_ms: f64,
}

fn write_done(
    out: &Path,
    cfg: &Config,
    d: &Done,
    backend: &str,
    adapter: &str,
) -> Result<ManifestEntry> {
    let t = Instant::now();
    let mut files = Vec::new();
    for vf in &d.views {
        let dir = view_dir(out, vf.view);
        let meta = views::fits_meta(
            &d.rig,
            vf.view,
            d.params.frame,
            backend.to_owned(),
            adapter.to_owned(),
        );
        let written = io::write_frame_formats(
            &dir,
            &vf.frame,
            &vf.truth_stars,
            &meta,
            Some(&vf.truth.to_json()),
            &cfg.batch.formats,
        )?;
        for p in written {
            let rel = p
                .strip_prefix(out)
                .unwrap_or(&p)
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect::<Vec<_>>()
                .join("/");
            files.push(FileRecord {
                bytes: std::fs::metadata(&p)
                    .map_err(|source| Error::Io {
                        path: p.clone(),
                        source,
                    })?
                    .len(),
                sha256: sha256_file(&p)?,
                path: rel,
            });
        }
    }
    Ok(ManifestEntry {
        frame: d.params.frame,
        params: d.params.clone(),
        files,
        render_ms: d.render_ms,
        write_ms: t.elapsed().as_secs_f64() * 1e3,
    })
}

/// Faults a batch provokes on purpose, to test its fault handling on a real device
/// (`starplate batch --inject-device-loss K[:always]`, hidden from `--help`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Faults {
    /// Lose the GPU device just before rendering this frame.
    pub lose_device_at: Option<u32>,
    /// Lose the fresh device of the retry as well, so that the run must stop.
    pub persistent: bool,
    /// Submit one invalid command in this frame (a validation error; the retry is clean).
    pub validation_error_at: Option<u32>,
}

impl Faults {
    /// Parses `K` or `K:always`.
    pub fn parse_device_loss(s: &str) -> Result<Self> {
        let (k, persistent) = match s.strip_suffix(":always") {
            Some(k) => (k, true),
            None => (s, false),
        };
        let k = k.parse::<u32>().map_err(|_| Error::Invalid {
            key: "--inject-device-loss".into(),
            message: format!("`{s}`: expected a frame index K or K:always"),
        })?;
        Ok(Self {
            lose_device_at: Some(k),
            persistent,
            validation_error_at: None,
        })
    }

    fn inject(&self, renderer: &mut Renderer, frame: u32, retry: bool) {
        if let Renderer::Gpu(g) = renderer {
            if self.lose_device_at == Some(frame) && (!retry || self.persistent) {
                g.ctx.lose_device();
            }
            if self.validation_error_at == Some(frame) && !retry {
                g.inject_validation_error();
            }
        }
    }

    fn any(&self) -> bool {
        self.lose_device_at.is_some() || self.validation_error_at.is_some()
    }
}

/// A batch run's claim on its shard of an output folder: an exclusive advisory lock
/// (`flock(2)`) on `manifest/.lock-shard-I-of-N`, which the kernel drops when the process ends,
/// however it ends (so `--resume` after a kill is never refused). Two runs of one shard into one
/// folder would both render every frame and race on its manifest; shards of different counts
/// (0/1 beside 1/2) overlap in their frames. Both are refused; different shards of one count
/// run side by side, as a job array runs them. A lock cannot be taken on a file system without
/// `flock` (some network mounts): then the run goes on unlocked, as before.
pub struct ShardLock {
    _file: std::fs::File,
}

impl ShardLock {
    fn lock_path(out: &Path, shard: Shard) -> PathBuf {
        out.join("manifest")
            .join(format!(".lock-shard-{}-of-{}", shard.index, shard.count))
    }

    /// Tries an exclusive lock on `f` without waiting: Ok(true) taken, Ok(false) held by
    /// another, Err for a file system that cannot lock.
    fn try_exclusive(f: &std::fs::File) -> std::io::Result<bool> {
        use std::os::unix::io::AsRawFd;
        // SAFETY: flock on a file descriptor this function borrows for the call's duration.
        let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if r == 0 {
            return Ok(true);
        }
        let e = std::io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::EWOULDBLOCK) => Ok(false),
            _ => Err(e),
        }
    }

    /// Claims `shard` of `out` (whose `manifest/` exists).
    pub fn take(out: &Path, shard: Shard) -> Result<Option<Self>> {
        let path = Self::lock_path(out, shard);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(|source| Error::Io {
                path: path.clone(),
                source,
            })?;
        match Self::try_exclusive(&file) {
            Ok(true) => {}
            Ok(false) => {
                return Err(Error::Invalid {
                    key: "--out".into(),
                    message: format!(
                        "another batch run is rendering shard {}/{} into {} (it holds {}); \
                         wait for it, or give this run another folder or another shard",
                        shard.index,
                        shard.count,
                        out.display(),
                        path.display()
                    ),
                })
            }
            Err(_) => return Ok(None),
        }
        // A live run of another shard count overlaps this one's frames.
        if let Ok(rd) = std::fs::read_dir(out.join("manifest")) {
            for e in rd.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                let Some(spec) = name.strip_prefix(".lock-shard-") else {
                    continue;
                };
                let Some((i, n)) = spec.split_once("-of-") else {
                    continue;
                };
                let (Ok(i), Ok(n)) = (i.parse::<u32>(), n.parse::<u32>()) else {
                    continue;
                };
                if n == shard.count {
                    continue;
                }
                let Ok(other) = std::fs::File::open(e.path()) else {
                    continue;
                };
                if let Ok(false) = Self::try_exclusive(&other) {
                    return Err(Error::Invalid {
                        key: "--shard".into(),
                        message: format!(
                            "a batch run of shard {i}/{n} is rendering into {}: shards of \
                             {n} and of {} overlap in their frames; give this run another \
                             folder, or the same shard count",
                            out.display(),
                            shard.count
                        ),
                    });
                }
                // Taken just to test it: dropping `other` releases it at once.
            }
        }
        Ok(Some(Self { _file: file }))
    }
}

/// How [`run`] runs a job: which shard, whether it resumes, the faults it provokes and where
/// the PSF atlas is cached.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// The shard of the job's frames.
    pub shard: Shard,
    /// Keep the verified frames of an earlier run of this shard.
    pub resume: bool,
    /// Device faults to provoke (tests).
    pub faults: Faults,
    /// Where the job's PSF atlas is cached.
    pub atlas_cache: AtlasCache,
}

/// Runs the shard `o.shard` of the job `cfg` into `out`. `reopen` gives a fresh renderer after
/// a GPU error (the frame is retried once on it, then the run stops with the error; the
/// manifest then lists exactly the frames whose files are in place, so `--resume` goes on).
/// `events` hears of every frame done, every retry and a second failure. Rendering overlaps writing: a writer thread
/// takes finished frames through a queue of two, and a syncer thread syncs their files and
/// appends their manifest lines. `o.faults` provokes device losses (tests). The job's PSF
/// atlas, if it asks for one, comes from `o.atlas_cache` when that holds it.
pub fn run(
    renderer: &mut Renderer,
    mut reopen: impl FnMut() -> Result<Renderer>,
    cfg: &Config,
    out: &Path,
    o: &RunOptions,
    mut events: impl FnMut(BatchEvent),
) -> Result<BatchReport> {
    let (shard, resume, faults) = (o.shard, o.resume, o.faults);
    if faults.any() && matches!(renderer, Renderer::Cpu) {
        return Err(Error::Invalid {
            key: "--inject-device-loss / --inject-validation-error".into(),
            message: "needs a GPU backend (the CPU reference has no device to fault)".into(),
        });
    }
    let t0 = Instant::now();
    let plan = plan(cfg)?;
    let mine: Vec<u32> = shard.frames(cfg.batch.frames).collect();
    let manifest = shard.manifest(out);
    let dir_err = |path: PathBuf| {
        move |source| Error::Io {
            path: path.clone(),
            source,
        }
    };
    std::fs::create_dir_all(out.join("manifest")).map_err(dir_err(out.join("manifest")))?;
    // Held until this run returns: a second run of this shard into `out` is refused.
    let _lock = ShardLock::take(out, shard)?;
    for v in &cfg.batch.views {
        let d = view_dir(out, *v);
        std::fs::create_dir_all(&d).map_err(dir_err(d.clone()))?;
    }
    // A killed run of this shard may have left temporary files of its frames (hidden names,
    // never the final ones); other shards' temporaries are theirs, and left alone.
    for v in &cfg.batch.views {
        remove_stale_temporaries(&view_dir(out, *v), &mine);
    }
    // Resume: keep the verified entries of this shard (the manifest rewritten atomically).
    let mut done: BTreeMap<u32, ManifestEntry> = BTreeMap::new();
    if resume {
        for e in read_manifest(&manifest)? {
            if mine.contains(&e.frame) && e.params == plan[e.frame as usize] && verify(out, &e) {
                done.insert(e.frame, e);
            }
        }
    }
    let mut text = String::new();
    for e in done.values() {
        text.push_str(&serde_json::to_string(e).map_err(|e| Error::Format {
            path: manifest.clone(),
            message: e.to_string(),
        })?);
        text.push('\n');
    }
    write_bytes_atomic(&manifest, text.as_bytes())?;
    let mut report = BatchReport {
        skipped: done.len() as u32,
        ..Default::default()
    };
    let todo: Vec<u32> = mine
        .iter()
        .copied()
        .filter(|k| !done.contains_key(k))
        .collect();
    let total = mine.len() as u32;
    events(BatchEvent::Progress {
        done: report.skipped,
        total,
    });
    // The noiseless expected image is read back only for the EXR files.
    let opts = RenderOptions {
        want_expected: cfg.batch.formats.contains(&Format::Exr),
        poison: false,
    };
    let (backend, adapter) = (renderer.backend_name(), renderer.adapter());
    // One atlas for the job (frames vary exposure, temperature and stars, not the optics).
    let (atlas, outcome) = render::build_atlas_cached(&cfg.rig()?, renderer, &o.atlas_cache)?;
    if let Some(o) = outcome {
        events(BatchEvent::Atlas(o));
    }
    // Three stages: this thread renders; a writer writes each frame's files (renamed into
    // place, their syncs deferred) and checksums them; a syncer syncs them and only then
    // appends the frame's manifest line. Disk latency (a few fsyncs a frame) then overlaps the
    // next frames' writing instead of holding it up; queues of two and four frames keep the
    // memory flat.
    let (tx, rx) = std::sync::mpsc::sync_channel::<Done>(2);
    let (sync_tx, sync_rx) = std::sync::mpsc::sync_channel::<(ManifestEntry, Vec<PathBuf>)>(4);
    let syncer = {
        let manifest = manifest.clone();
        std::thread::spawn(move || -> Result<u32> {
            let io = |source| Error::Io {
                path: manifest.clone(),
                source,
            };
            let mut f = std::fs::OpenOptions::new()
                .append(true)
                .open(&manifest)
                .map_err(io)?;
            let mut n = 0;
            for (e, files) in sync_rx {
                atomic::sync_files(&files)?;
                let mut line = serde_json::to_string(&e).map_err(|e| Error::Format {
                    path: manifest.clone(),
                    message: e.to_string(),
                })?;
                line.push('\n');
                f.write_all(line.as_bytes()).map_err(io)?;
                f.flush().map_err(io)?;
                n += 1;
            }
            Ok(n)
        })
    };
    let writer = {
        let (out, cfg) = (out.to_owned(), cfg.clone());
        std::thread::spawn(move || -> Result<()> {
            for d in rx {
                let (e, files) =
                    atomic::deferring_sync(|| write_done(&out, &cfg, &d, &backend, &adapter));
                if sync_tx.send((e?, files)).is_err() {
                    break; // the syncer failed; its error is reported below
                }
            }
            Ok(())
        })
    };
    let mut failure = None;
    for (i, &k) in todo.iter().enumerate() {
        let p = &plan[k as usize];
        let t = Instant::now();
        let rig = match frame_config(cfg, p).rig() {
            Ok(r) => Box::new(r),
            Err(e) => {
                failure = Some(e);
                break;
            }
        };
        let views = &cfg.batch.views;
        faults.inject(renderer, k, false);
        let rendered = match fc_render(renderer, &rig, views, k, &opts, atlas.as_ref()) {
            Ok(v) => Ok(v),
            Err(Error::Gpu { message, .. }) => {
                events(BatchEvent::Retrying {
                    frame: k,
                    message: &message,
                });
                report.retried += 1;
                reopen()
                    .and_then(|r| {
                        *renderer = r;
                        faults.inject(renderer, k, true);
                        fc_render(renderer, &rig, views, k, &opts, atlas.as_ref())
                    })
                    .map_err(|e| match e {
                        Error::Gpu { message, .. } => Error::Gpu {
                            frame: k,
                            message: format!(
                                "{message} (again after a retry on a fresh device: stopping; \
                                 the manifest lists every frame written, `--resume` goes on)"
                            ),
                        },
                        other => other,
                    })
            }
            Err(e) => Err(e),
        };
        match rendered {
            Ok(views) => {
                let d = Done {
                    params: p.clone(),
                    rig,
                    views,
                    render_ms: t.elapsed().as_secs_f64() * 1e3,
                };
                if tx.send(d).is_err() {
                    break; // the writer failed; its error is reported below
                }
            }
            Err(e) => {
                failure = Some(e);
                break;
            }
        }
        events(BatchEvent::Progress {
            done: report.skipped + i as u32 + 1,
            total,
        });
    }
    drop(tx);
    let panicked = |which: &'static str| Error::ThreadPanicked { thread: which };
    let wrote = writer.join().map_err(|_| panicked("writer"));
    let written = syncer.join().map_err(|_| panicked("syncer"))?;
    if let (Ok(Err(_)), Err(e)) = (&wrote, &written) {
        // Both failed: the writer's error is returned, the syncer's shown.
        events(BatchEvent::SyncerFailed {
            message: e.to_string(),
        });
    }
    wrote??;
    let written = written?;
    if let Some(e) = failure {
        return Err(e);
    }
    if cfg.batch.formats.contains(&Format::Preview) {
        for v in &cfg.batch.views {
            let previews: Vec<PathBuf> = mine
                .iter()
                .take(64)
                .map(|k| view_dir(out, *v).join(format!("frame_{k:04}_preview.png")))
                .collect();
            let sheet = out.join(format!(
                "contact-sheet-{}-shard-{}-of-{}.png",
                v.name(),
                shard.index,
                shard.count
            ));
            preview::write_contact_sheet(&sheet, &previews, 8, 192)?;
        }
    }
    report.rendered = written;
    report.seconds = t0.elapsed().as_secs_f64();
    Ok(report)
}

/// Removes `.frame_NNNN….tmp-PID` files of the frames `mine` from `dir`.
fn remove_stale_temporaries(dir: &Path, mine: &[u32]) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let frame = name
            .strip_prefix(".frame_")
            .filter(|_| name.contains(".tmp-"))
            .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
            .and_then(|d| d.parse::<u32>().ok());
        if frame.is_some_and(|k| mine.binary_search(&k).is_ok()) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

fn fc_render(
    renderer: &mut Renderer,
    rig: &Rig,
    views: &[View],
    k: u32,
    opts: &RenderOptions,
    atlas: Option<&Atlas>,
) -> Result<Vec<ViewFrame>> {
    let stars = scene::build(&rig.scene)?;
    render_views(renderer, rig, &stars, views, k, opts, atlas)
}

/// Joins the shard manifests under `out` into `manifest.jsonl` (sorted by frame, atomically).
/// Fails, naming the frames, if a frame is listed twice; returns (frames, missing frames).
pub fn merge(out: &Path, frames: Option<u32>) -> Result<(usize, Vec<u32>)> {
    let dir = out.join("manifest");
    let mut all: BTreeMap<u32, ManifestEntry> = BTreeMap::new();
    let rd = std::fs::read_dir(&dir).map_err(|source| Error::Io {
        path: dir.clone(),
        source,
    })?;
    let mut names: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jsonl"))
        .collect();
    names.sort();
    for p in names {
        for e in read_manifest(&p)? {
            if all.contains_key(&e.frame) {
                return Err(Error::Format {
                    path: p.clone(),
                    message: format!("frame {} is listed by more than one shard", e.frame),
                });
            }
            all.insert(e.frame, e);
        }
    }
    let last = frames.unwrap_or_else(|| all.keys().last().map_or(0, |k| k + 1));
    let missing: Vec<u32> = (0..last).filter(|k| !all.contains_key(k)).collect();
    let mut text = String::new();
    for e in all.values() {
        text.push_str(&serde_json::to_string(e).map_err(|e| Error::Format {
            path: out.join("manifest.jsonl"),
            message: e.to_string(),
        })?);
        text.push('\n');
    }
    write_bytes_atomic(&out.join("manifest.jsonl"), text.as_bytes())?;
    Ok((all.len(), missing))
}

/// Reads a manifest's lines as (frame, files) pairs, for comparisons in tests and tools.
pub fn manifest_files(path: &Path) -> Result<Vec<(u32, Vec<FileRecord>)>> {
    let f = std::fs::File::open(path).map_err(|source| Error::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut v = Vec::new();
    for (i, line) in std::io::BufReader::new(f).lines().enumerate() {
        let line = line.map_err(|source| Error::Io {
            path: path.to_owned(),
            source,
        })?;
        let e: ManifestEntry = serde_json::from_str(&line).map_err(|e| Error::Format {
            path: path.to_owned(),
            message: format!("line {}: {e}", i + 1),
        })?;
        v.push((e.frame, e.files));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_frames() {
        for n in 1..6u32 {
            let mut seen: Vec<u32> = (0..n)
                .flat_map(|i| Shard { index: i, count: n }.frames(23))
                .collect();
            seen.sort();
            assert_eq!(seen, (0..23).collect::<Vec<_>>(), "{n} shards");
        }
        assert!(Shard::parse("3/3").is_err() && Shard::parse("x").is_err());
        assert_eq!(Shard::parse("1/4").unwrap(), Shard { index: 1, count: 4 });
    }

    #[test]
    fn a_shard_removes_its_own_stale_temporaries_only() {
        let dir = tempfile::tempdir().unwrap();
        let names = [
            ".frame_0003.fits.tmp-999",
            ".frame_0004.fits.tmp-999",
            "frame_0003.fits",
            ".frame_0012_truth.json.tmp-5",
        ];
        for n in names {
            std::fs::write(dir.path().join(n), b"x").unwrap();
        }
        remove_stale_temporaries(dir.path(), &[3, 7, 12]);
        let left: Vec<bool> = names.iter().map(|n| dir.path().join(n).exists()).collect();
        assert_eq!(left, [false, true, true, false]);
    }

    #[test]
    fn a_cut_last_line_is_ignored_and_a_bad_middle_line_is_not() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.jsonl");
        let e = ManifestEntry {
            frame: 0,
            params: frame_params(&Config::default(), 0),
            files: vec![],
            render_ms: 1.0,
            write_ms: 1.0,
        };
        let line = serde_json::to_string(&e).unwrap();
        std::fs::write(&p, format!("{line}\n{}", &line[..20])).unwrap();
        assert_eq!(read_manifest(&p).unwrap().len(), 1);
        std::fs::write(&p, format!("{}\n{line}\n", &line[..20])).unwrap();
        let err = read_manifest(&p).unwrap_err().to_string();
        assert!(err.contains("line 1"), "{err}");
    }
}
