//! `starplate render`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use starplate::config::Config;
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::io::fits::FitsMeta;
use starplate::render::{BackendChoice, Renderer};
use starplate::scene;

/// Arguments of `render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Scene and detector configuration (TOML); default: the embedded default scene.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Noise seed (overrides render.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Frames to render (overrides render.frames).
    #[arg(long)]
    pub frames: Option<u32>,
    /// auto | vulkan | gl | cpu.
    #[arg(long, env = "STARPLATE_BACKEND", default_value = "auto", value_parser = super::parse_backend)]
    pub backend: BackendChoice,
}

/// Runs `render`. Everything is validated before the output folder is touched.
pub fn run(args: &RenderArgs) -> Result<()> {
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default_scene(),
    };
    if let Some(s) = args.seed {
        cfg.render.seed = s;
    }
    if let Some(n) = args.frames {
        cfg.render.frames = n;
    }
    cfg.validate()?;
    let stars = scene::build(&cfg)?;
    let (mut renderer, warning) = Renderer::open(args.backend)?;
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    eprintln!(
        "adapter: {} [backend {}]",
        renderer.adapter(),
        renderer.backend_name()
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating output folder {}", args.out.display()))?;
    let detector = cfg.detector();
    for frame in 0..cfg.render.frames {
        // A rig scene's source flickers from frame to frame (seeded).
        let stars = starplate::sky::scene::for_frame(&cfg, &stars, frame);
        let still: Vec<_> = stars.iter().map(|s| s.on_detector()).collect();
        // Motion smear and the rolling shutter (sub-stars; the truth keeps t = 0 positions).
        let on_detector = cfg.motion().apply(&still);
        let spec = FrameSpec {
            width_px: cfg.frame.width_px,
            height_px: cfg.frame.height_px,
            stars: &on_detector,
            detector,
            seed: cfg.render.seed,
            frame,
        };
        let out = renderer
            .render(
                &spec,
                &RenderOptions {
                    want_expected: true,
                    poison: false,
                },
            )
            .with_context(|| format!("rendering frame {frame}"))?;
        let meta = FitsMeta {
            exposure_s: cfg.detector.exposure_s,
            gain_e_per_adu: cfg.detector.gain_e_per_adu,
            read_noise_e: cfg.detector.read_noise_e,
            bias_adu: cfg.detector.bias_adu,
            saturate_adu: f64::from((1u32 << cfg.detector.bit_depth) - 1),
            seed: cfg.render.seed,
            frame,
            backend: renderer.backend_name(),
            adapter: renderer.adapter(),
        };
        starplate::io::write_frame(&args.out, &out, &stars, &meta)
            .with_context(|| format!("writing frame {frame}"))?;
    }
    println!(
        "rendered {} frame(s) of {}x{} px with {} stars into {}",
        cfg.render.frames,
        cfg.frame.width_px,
        cfg.frame.height_px,
        stars.len(),
        args.out.display()
    );
    Ok(())
}
