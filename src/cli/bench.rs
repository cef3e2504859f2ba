//! `starplate bench render`: per-stage median timings of frames on one backend.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use serde::Serialize;
use starplate::benchmark::median;
use starplate::config::Config;
use starplate::frame::{FrameSpec, RenderOptions, StageTimings};
use starplate::render::{BackendChoice, Renderer};
use starplate::scene;

/// Benchmarks.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Star pass, detector pass and readback of a random scene.
    Render(BenchRenderArgs),
    /// Centroid accuracy vs the Cramér–Rao bound, S-curves, completeness, throughput.
    Centroid(super::bench_centroid::BenchCentroidArgs),
    /// Catalogue load and 12°×12° field-query times.
    Sky(super::bench_sky::BenchSkyArgs),
    /// A throw-away batch: frames per second and peak memory.
    Batch(super::batch::BenchBatchArgs),
    /// The PSF atlas build (`[optics.atlas]`): pupils, FFTs and the polychromatic sums.
    Atlas(BenchAtlasArgs),
}

/// Arguments of `bench atlas`.
#[derive(Args, Debug)]
pub struct BenchAtlasArgs {
    /// Builds timed (the median is reported; a first, untimed build compiles the stages).
    #[arg(long, default_value_t = 3)]
    pub repeats: u32,
    /// Backend: auto, vulkan, gl or cpu.
    #[arg(long, env = "STARPLATE_BACKEND", default_value = "auto", value_parser = super::parse_backend)]
    pub backend: BackendChoice,
    /// Configuration (its `[optics.atlas]` is used; `psf_model` is forced to `atlas`).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Where the atlas is built: auto (what `render` does: the GPU unless the adapter is a
    /// CPU), gpu (the backend's GPU, even a CPU-emulated one) or cpu (f64).
    #[arg(long, default_value = "auto", value_parser = parse_builder)]
    pub builder: starplate::render::AtlasBuilder,
    /// Print JSON: {"adapter","backend","builder","nodes","bands","grid_n","build_ms"}.
    #[arg(long)]
    pub json: bool,
}

fn parse_builder(s: &str) -> std::result::Result<starplate::render::AtlasBuilder, String> {
    use starplate::render::AtlasBuilder;
    match s {
        "auto" => Ok(AtlasBuilder::Auto),
        "gpu" => Ok(AtlasBuilder::Gpu),
        "cpu" => Ok(AtlasBuilder::Cpu),
        _ => Err(format!("`{s}` is not one of auto, gpu, cpu")),
    }
}

/// Runs `bench atlas`.
pub fn run_atlas(args: &BenchAtlasArgs) -> Result<()> {
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    cfg.optics.psf_model = starplate::config::PsfModel::Atlas;
    cfg.validate()?;
    let (renderer, warning) = Renderer::open(args.backend)?;
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    let mut times = Vec::new();
    for i in 0..=args.repeats.max(1) {
        let t0 = std::time::Instant::now();
        let _ = starplate::render::build_atlas_with(&cfg.rig()?, &renderer, args.builder)?;
        if i > 0 {
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let a = &cfg.optics.atlas;
    let r = serde_json::json!({
        "adapter": renderer.adapter(),
        "backend": renderer.backend_name(),
        "builder": match args.builder.resolve(&renderer) {
            starplate::render::AtlasBuilder::Gpu => "gpu",
            _ => "cpu",
        },
        "nodes": a.nodes_x * a.nodes_y,
        "bands": cfg.optics.bands.count,
        "grid_n": a.grid_n,
        "build_ms": median(times),
    });
    if args.json {
        println!("{r}");
    } else {
        println!(
            "atlas: {} nodes x {} bands, {}^2 FFTs: {:.1} ms (median of {}) on {} [{}], built on the {}",
            r["nodes"],
            r["bands"],
            a.grid_n,
            r["build_ms"].as_f64().unwrap_or(0.0),
            args.repeats.max(1),
            r["adapter"],
            r["backend"],
            r["builder"]
        );
    }
    Ok(())
}

/// Arguments of `bench render`.
#[derive(Args, Debug)]
pub struct BenchRenderArgs {
    /// Frame width, px.
    #[arg(long, default_value_t = 2048)]
    pub width: u32,
    /// Frame height, px.
    #[arg(long, default_value_t = 2048)]
    pub height: u32,
    /// Stars (uniform positions, V 2–8.5 power law, σ = 1 px).
    #[arg(long, default_value_t = 1000)]
    pub stars: usize,
    /// Measured frames (after one warm-up frame).
    #[arg(long, default_value_t = 20)]
    pub frames: u32,
    /// auto | vulkan | gl | cpu.
    #[arg(long, env = "STARPLATE_BACKEND", default_value = "auto", value_parser = super::parse_backend)]
    pub backend: BackendChoice,
    /// Detector (and PSF) settings from this TOML file instead of the defaults; the frame size
    /// and star count still come from the flags.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// The JSON report (keys are a contract: scripts read them).
#[derive(Serialize)]
struct Report {
    adapter: String,
    backend: String,
    width: u32,
    height: u32,
    stars: usize,
    frames: u32,
    star_pass_ms: f64,
    detector_pass_ms: f64,
    readback_ms: f64,
    total_ms: f64,
    mpix_per_s: f64,
    min_total_ms: f64,
    max_total_ms: f64,
}

/// Runs `bench render`.
pub fn run(args: &BenchRenderArgs) -> Result<()> {
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    // A random scene of `--stars` stars (the configuration's own scene kind is the sky).
    cfg.scene = Config::default().scene;
    cfg.scene.kind = starplate::config::SceneKind::Random;
    cfg.frame.width_px = args.width;
    cfg.frame.height_px = args.height;
    cfg.scene.star_count = args.stars;
    cfg.render.frames = args.frames.max(1);
    cfg.validate()?;
    let rig = cfg.rig()?;
    let still: Vec<_> = scene::build(&rig.scene)?
        .iter()
        .map(|s| s.on_detector())
        .collect();
    let stars = rig.motion.apply(&still);
    let (mut renderer, warning) = Renderer::open(args.backend)?;
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    let atlas = starplate::render::build_atlas(&rig, &renderer)?;
    let mut timings: Vec<StageTimings> = Vec::new();
    for frame in 0..=cfg.render.frames {
        let spec = FrameSpec {
            psf_atlas: atlas.as_ref(),
            width_px: args.width,
            height_px: args.height,
            stars: &stars,
            detector: rig.detector,
            seed: rig.seed,
            frame,
        };
        let out = renderer
            .render(&spec, &RenderOptions::default())
            .with_context(|| format!("frame {frame}"))?;
        if frame > 0 {
            timings.push(out.timings);
        }
    }
    let col = |f: fn(&StageTimings) -> f64| median(timings.iter().map(f).collect());
    let totals: Vec<f64> = timings.iter().map(StageTimings::total_ms).collect();
    let total_ms = median(totals.clone());
    let r = Report {
        adapter: renderer.adapter(),
        backend: renderer.backend_name(),
        width: args.width,
        height: args.height,
        stars: args.stars,
        frames: cfg.render.frames,
        star_pass_ms: col(|t| t.star_pass_ms),
        detector_pass_ms: col(|t| t.detector_pass_ms),
        readback_ms: col(|t| t.readback_ms),
        total_ms,
        mpix_per_s: f64::from(args.width) * f64::from(args.height) / 1e6 / (total_ms / 1e3),
        min_total_ms: totals.iter().copied().fold(f64::INFINITY, f64::min),
        max_total_ms: totals.iter().copied().fold(0.0, f64::max),
    };
    if args.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!("adapter   {} [{}]", r.adapter, r.backend);
        println!(
            "frame     {}x{} px, {} stars, {} frames (median)",
            r.width, r.height, r.stars, r.frames
        );
        println!("star      {:9.2} ms", r.star_pass_ms);
        println!("detector  {:9.2} ms", r.detector_pass_ms);
        println!("readback  {:9.2} ms", r.readback_ms);
        println!(
            "total     {:9.2} ms  ({:.1} Mpix/s)",
            r.total_ms, r.mpix_per_s
        );
    }
    Ok(())
}
