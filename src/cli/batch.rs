//! `starplate batch JOB.toml --out DIR [--shard I/N] [--resume]`, `starplate batch merge DIR`
//! and `starplate bench batch`.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use starplate::batch::{self, Shard};
use starplate::config::{Config, Format, SceneKind};
use starplate::render::{BackendChoice, Renderer};

/// Arguments of `batch`.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BatchArgs {
    /// `merge DIR`: join the shards' manifests.
    #[command(subcommand)]
    pub command: Option<BatchCommand>,
    /// The job: a configuration with a `[batch]` table.
    pub job: Option<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "batch")]
    pub out: PathBuf,
    /// Render only frames I, I + N, … (0 <= I < N).
    #[arg(long)]
    pub shard: Option<String>,
    /// Skip frames already in the manifest whose files verify.
    #[arg(long)]
    pub resume: bool,
    /// auto | vulkan | gl | cpu.
    #[arg(long, env = "STARPLATE_BACKEND", default_value = "auto", value_parser = super::parse_backend)]
    pub backend: BackendChoice,
    /// Where the PSF atlas is cached: a folder, or `off` (default: the user's cache,
    /// $XDG_CACHE_HOME/starplate/atlas or ~/.cache/starplate/atlas).
    #[arg(long, env = "STARPLATE_ATLAS_CACHE")]
    pub atlas_cache: Option<String>,
    /// Print one JSON report; no progress bar.
    #[arg(long)]
    pub json: bool,
    /// Fault injection for tests: lose the GPU device before frame K (K:always: on the
    /// retry as well).
    #[arg(long, hide = true, value_name = "K[:always]")]
    pub inject_device_loss: Option<String>,
    /// Fault injection for tests: submit one invalid command in frame K.
    #[arg(long, hide = true, value_name = "K")]
    pub inject_validation_error: Option<u32>,
}

/// `batch` subcommands.
#[derive(Subcommand, Debug)]
pub enum BatchCommand {
    /// Join `DIR/manifest/shard-*.jsonl` into `DIR/manifest.jsonl`.
    Merge {
        /// The batch folder.
        dir: PathBuf,
        /// The job's frame count (to report missing frames).
        #[arg(long)]
        frames: Option<u32>,
    },
}

fn open(choice: BackendChoice) -> Result<Renderer> {
    let (r, warning) = Renderer::open(choice)?;
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    Ok(r)
}

fn bar(total: u64, hidden: bool) -> ProgressBar {
    if hidden || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(total);
    b.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames  {per_sec}  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    b
}

/// Runs `batch`.
pub fn run(args: &BatchArgs) -> Result<()> {
    if let Some(BatchCommand::Merge { dir, frames }) = &args.command {
        let (n, missing) = batch::merge(dir, *frames)?;
        if missing.is_empty() {
            println!(
                "merged {n} frame(s) into {}",
                dir.join("manifest.jsonl").display()
            );
            return Ok(());
        }
        anyhow::bail!(
            "merged {n} frame(s); {} missing: {:?}",
            missing.len(),
            &missing[..missing.len().min(20)]
        );
    }
    let job = args
        .job
        .as_ref()
        .context("give the job file: starplate batch JOB.toml --out DIR")?;
    let cfg = Config::load(job)?;
    let shard = match &args.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::ALL,
    };
    // Every frame's parameters are checked before anything is rendered.
    batch::plan(&cfg)?;
    let mut faults = match &args.inject_device_loss {
        Some(s) => batch::Faults::parse_device_loss(s)?,
        None => batch::Faults::default(),
    };
    faults.validation_error_at = args.inject_validation_error;
    let mut renderer = open(args.backend)?;
    let total = shard.frames(cfg.batch.frames).count() as u64;
    let pb = bar(total, args.json);
    let report = batch::run(
        &mut renderer,
        || Renderer::open(args.backend).map(|r| r.0),
        &cfg,
        &args.out,
        &batch::RunOptions {
            shard,
            resume: args.resume,
            faults,
            atlas_cache: super::atlas_cache(&args.atlas_cache),
        },
        |e| match e {
            batch::BatchEvent::Progress { done, .. } => pb.set_position(u64::from(done)),
            batch::BatchEvent::Retrying { frame, message } => pb.suspend(|| {
                eprintln!("frame {frame}: GPU error ({message}); retrying once on a fresh device")
            }),
            batch::BatchEvent::SyncerFailed { message } => {
                pb.suspend(|| eprintln!("batch: the syncer failed as well: {message}"))
            }
            batch::BatchEvent::Atlas(o) => {
                pb.suspend(|| eprintln!("{}", super::describe_atlas(&o)))
            }
        },
    )?;
    pb.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "batch: {} frame(s) rendered, {} skipped (verified), {:.1} s, into {}",
            report.rendered,
            report.skipped,
            report.seconds,
            args.out.display()
        );
    }
    Ok(())
}

/// Arguments of `bench batch`.
#[derive(Args, Debug)]
pub struct BenchBatchArgs {
    /// Frames.
    #[arg(long, default_value_t = 100)]
    pub frames: u32,
    /// Frame width, px.
    #[arg(long, default_value_t = 1024)]
    pub width: u32,
    /// Frame height, px.
    #[arg(long, default_value_t = 1024)]
    pub height: u32,
    /// Stars.
    #[arg(long, default_value_t = 300)]
    pub stars: usize,
    /// fits | png16 | exr.
    #[arg(long, default_value = "fits")]
    pub format: String,
    /// Detector and defect settings (TOML; default: benches/full_noise.toml's full noise model).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// auto | vulkan | gl | cpu.
    #[arg(long, env = "STARPLATE_BACKEND", default_value = "auto", value_parser = super::parse_backend)]
    pub backend: BackendChoice,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// The JSON report of `bench batch` (keys are a contract).
#[derive(Serialize)]
struct BenchReport {
    frames: u32,
    frames_per_s: f64,
    peak_rss_mb: f64,
}

/// The full noise model `bench batch` uses by default (the file `benches/full_noise.toml`).
const FULL_NOISE: &str = include_str!("../../benches/full_noise.toml");

fn peak_rss_mb() -> f64 {
    // SAFETY: getrusage fills the struct it is given; RUSAGE_SELF is valid.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    u.ru_maxrss as f64 / 1024.0 // KiB on Linux
}

/// Runs `bench batch`: a throw-away batch in a temporary folder.
pub fn run_bench(args: &BenchBatchArgs) -> Result<()> {
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::from_toml(FULL_NOISE, std::path::Path::new("benches/full_noise.toml"))?,
    };
    cfg.scene = Config::default().scene;
    cfg.scene.kind = SceneKind::Random;
    cfg.scene.star_count = args.stars;
    cfg.frame.width_px = args.width;
    cfg.frame.height_px = args.height;
    cfg.batch.frames = args.frames;
    cfg.batch.formats = vec![match args.format.as_str() {
        "fits" => Format::Fits,
        "png16" => Format::Png16,
        "exr" => Format::Exr,
        "npy" => Format::Npy,
        other => anyhow::bail!("--format `{other}`: expected fits, png16, exr or npy"),
    }];
    let dir = tempfile::tempdir().context("creating a temporary folder")?;
    let mut renderer = open(args.backend)?;
    let report = batch::run(
        &mut renderer,
        || Renderer::open(args.backend).map(|r| r.0),
        &cfg,
        dir.path(),
        &batch::RunOptions::default(),
        |e| match e {
            batch::BatchEvent::Progress { .. } => {}
            batch::BatchEvent::Retrying { frame, message } => {
                eprintln!("frame {frame}: GPU error ({message}); retrying once on a fresh device")
            }
            batch::BatchEvent::SyncerFailed { message } => {
                eprintln!("batch: the syncer failed as well: {message}")
            }
            batch::BatchEvent::Atlas(_) => {}
        },
    )?;
    let out = BenchReport {
        frames: report.rendered,
        frames_per_s: f64::from(report.rendered) / report.seconds,
        peak_rss_mb: peak_rss_mb(),
    };
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "bench batch: {} frames of {}x{} px, {} stars, {}: {:.2} frames/s, peak RSS {:.0} MB ({})",
            out.frames,
            args.width,
            args.height,
            args.stars,
            args.format,
            out.frames_per_s,
            out.peak_rss_mb,
            renderer.adapter()
        );
    }
    Ok(())
}
