//! `starplate render`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use starplate::frame::RenderOptions;
use starplate::render::{BackendChoice, Renderer};
use starplate::scene;
use starplate::views::{render_views, View};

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
    /// star-sensor | autocollimator | x-ccd | all. The star-sensor frames go into the output
    /// folder, the others into its `autocollimator/` and `x-ccd/` sub-folders.
    #[arg(long, default_value = "star-sensor", value_parser = parse_view)]
    pub view: ViewChoice,
    /// auto | vulkan | gl | cpu.
    #[arg(long, env = "STARPLATE_BACKEND", default_value = "auto", value_parser = super::parse_backend)]
    pub backend: BackendChoice,
    /// Where the PSF atlas is cached: a folder, or `off` (default: the user's cache,
    /// $XDG_CACHE_HOME/starplate/atlas or ~/.cache/starplate/atlas).
    #[arg(long, env = "STARPLATE_ATLAS_CACHE")]
    pub atlas_cache: Option<String>,
}

/// Which views `render` writes.
#[derive(Clone, Debug)]
pub struct ViewChoice(pub Vec<View>);

fn parse_view(s: &str) -> Result<ViewChoice, String> {
    Ok(ViewChoice(match s {
        "all" => View::ALL.to_vec(),
        _ => vec![View::ALL
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| format!("`{s}`: expected star-sensor, autocollimator, x-ccd or all"))?],
    }))
}

/// Runs `render`. Everything is validated before the output folder is touched.
pub fn run(args: &RenderArgs) -> Result<()> {
    let mut cfg = super::load_config(&args.config)?;
    if let Some(s) = args.seed {
        cfg.render.seed = s;
    }
    if let Some(n) = args.frames {
        cfg.render.frames = n;
    }
    cfg.validate()?;
    let rig = cfg.rig()?;
    let stars = scene::build(&rig.scene)?;
    let (mut renderer, warning) = Renderer::open(args.backend)?;
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    eprintln!(
        "adapter: {} [backend {}]",
        renderer.adapter(),
        renderer.backend_name()
    );
    let (atlas, outcome) = starplate::render::build_atlas_cached(
        &rig,
        &renderer,
        &super::atlas_cache(&args.atlas_cache),
    )?;
    if let Some(o) = outcome {
        eprintln!("{}", super::describe_atlas(&o));
    }
    let views = &args.view.0;
    let dir_of = |v: View| match v {
        View::StarSensor => args.out.clone(),
        other => args.out.join(other.name()),
    };
    for &v in views {
        let d = dir_of(v);
        std::fs::create_dir_all(&d)
            .with_context(|| format!("creating output folder {}", d.display()))?;
    }
    for frame in 0..cfg.render.frames {
        let opts = RenderOptions {
            want_expected: true,
            poison: false,
        };
        let rendered = render_views(
            &mut renderer,
            &rig,
            &stars,
            views,
            frame,
            &opts,
            atlas.as_ref(),
        )
        .with_context(|| format!("rendering frame {frame}"))?;
        for vf in rendered {
            let meta = starplate::views::fits_meta(
                &rig,
                vf.view,
                frame,
                renderer.backend_name(),
                renderer.adapter(),
            );
            let truth = Some(&vf.truth.to_json());
            starplate::io::write_frame_with(
                &dir_of(vf.view),
                &vf.frame,
                &vf.truth_stars,
                &meta,
                truth,
            )
            .with_context(|| format!("writing frame {frame} of the {} view", vf.view.name()))?;
        }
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
