//! Backend choice and the one `render` entry point: the GPU passes or the f64 CPU reference.

use std::str::FromStr;
use std::time::Instant;

use crate::error::{Error, Result};
use crate::frame::{FrameSpec, RenderOptions, RenderedFrame, StageTimings};
use crate::gpu::psf::GpuPsf;
use crate::gpu::{GpuBackend, GpuContext, GpuRenderer};
use crate::io::atlas_cache::{key, load_or_build, AtlasCache, CacheOutcome};
use crate::model;
use crate::optics::atlas::{self, Atlas};
use crate::rig::Rig;

/// What `--backend` / `STARPLATE_BACKEND` asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendChoice {
    /// A GPU if there is one (Vulkan, then GL), else the CPU reference with a warning.
    Auto,
    /// Vulkan only.
    Vulkan,
    /// OpenGL only.
    Gl,
    /// The f64 CPU reference.
    Cpu,
}

impl FromStr for BackendChoice {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(Self::Auto),
            "vulkan" => Ok(Self::Vulkan),
            "gl" => Ok(Self::Gl),
            "cpu" => Ok(Self::Cpu),
            _ => Err(Error::Invalid {
                key: "backend".into(),
                message: format!("`{s}` is not one of auto, vulkan, gl, cpu"),
            }),
        }
    }
}

/// A frame renderer on one backend.
pub enum Renderer {
    /// The CPU reference.
    Cpu,
    /// A GPU device.
    Gpu(Box<GpuRenderer>),
}

impl Renderer {
    /// Opens `choice`. `Auto` without any adapter falls back to the CPU and returns the
    /// warning to print; an explicit GPU backend without an adapter is an error.
    pub fn open(choice: BackendChoice) -> Result<(Self, Option<String>)> {
        let gpu =
            |b| -> Result<Self> { Ok(Self::Gpu(Box::new(GpuRenderer::new(GpuContext::new(b)?)?))) };
        match choice {
            BackendChoice::Cpu => Ok((Self::Cpu, None)),
            BackendChoice::Vulkan => Ok((gpu(GpuBackend::Vulkan)?, None)),
            BackendChoice::Gl => Ok((gpu(GpuBackend::Gl)?, None)),
            BackendChoice::Auto => match gpu(GpuBackend::Auto) {
                Ok(r) => Ok((r, None)),
                Err(Error::NoAdapter { message, .. }) => Ok((
                    Self::Cpu,
                    Some(format!(
                        "warning: no GPU adapter ({message}); using the CPU reference backend"
                    )),
                )),
                Err(e) => Err(e),
            },
        }
    }

    /// Backend name: `cpu`, or wgpu's backend (`vulkan`, `gl`).
    pub fn backend_name(&self) -> String {
        match self {
            Self::Cpu => "cpu".into(),
            Self::Gpu(g) => format!("{:?}", g.ctx.info.backend).to_lowercase(),
        }
    }

    /// The adapter, as "name (driver, backend)", or the CPU reference's description.
    pub fn adapter(&self) -> String {
        match self {
            Self::Cpu => format!(
                "starplate CPU reference (f64, {} rayon threads)",
                rayon::current_num_threads()
            ),
            Self::Gpu(g) => g.ctx.describe(),
        }
    }

    /// Renders one frame.
    pub fn render(&mut self, spec: &FrameSpec, opts: &RenderOptions) -> Result<RenderedFrame> {
        spec.check()?;
        match self {
            Self::Cpu => Ok(render_cpu(spec, opts)),
            Self::Gpu(g) => g.render(spec, opts),
        }
    }
}

/// The CPU reference of a whole frame (star pass and detector pass in f64).
pub fn render_cpu(spec: &FrameSpec, opts: &RenderOptions) -> RenderedFrame {
    let t0 = Instant::now();
    let expected = match spec.psf_atlas {
        Some(a) => atlas::render_expected(a, spec.width_px, spec.height_px, spec.stars),
        None => model::star::render_expected(spec.width_px, spec.height_px, spec.stars),
    };
    let star_pass_ms = t0.elapsed().as_secs_f64() * 1e3;
    let t1 = Instant::now();
    let n = expected.len() as u32;
    let det = &spec.detector;
    let mut signal = expected.clone();
    let (background, columns, cosmic_rays, spread) = model::sensor::frame_cpu(
        det,
        spec.width_px,
        spec.height_px,
        spec.seed,
        spec.frame,
        &mut signal,
    );
    let mut p = det.params(spec.seed, spec.frame, spec.width_px, 0, n);
    model::detector::set_background(&mut p, background, spread);
    let adu = model::detector::digitise(&p, &signal, &columns);
    let detector_pass_ms = t1.elapsed().as_secs_f64() * 1e3;
    RenderedFrame {
        width_px: spec.width_px,
        height_px: spec.height_px,
        adu,
        expected_e: opts
            .want_expected
            .then(|| expected.iter().map(|&e| e as f32).collect()),
        cosmic_rays,
        timings: StageTimings {
            star_pass_ms,
            detector_pass_ms,
            readback_ms: 0.0,
        },
    }
}

/// The PSF atlas `rig` asks for (`None`: the Gaussian PSF), from `cache` when it holds one
/// built from the same inputs by the same builder, else built ([`build_atlas`]) and stored
/// there (`io::atlas_cache`). The outcome says which (`None` without a cache or an atlas).
pub fn build_atlas_cached(
    rig: &Rig,
    renderer: &Renderer,
    cache: &AtlasCache,
) -> Result<(Option<Atlas>, Option<CacheOutcome>)> {
    let (Some(spec), AtlasCache::Dir(dir)) = (&rig.atlas, cache) else {
        return Ok((build_atlas(rig, renderer)?, None));
    };
    let builder = match AtlasBuilder::Auto.resolve(renderer) {
        AtlasBuilder::Gpu => format!("gpu {}", renderer.adapter()),
        _ => "cpu f64".to_owned(),
    };
    let k = key(spec, &builder);
    let (mut atlas, outcome) = load_or_build(dir, &k, || {
        build_atlas(rig, renderer)?.ok_or_else(|| Error::Invalid {
            key: "optics.atlas".into(),
            message: "the rig asks for an atlas and none was built".into(),
        })
    })?;
    atlas.camera = rig.geometry.camera;
    Ok((Some(atlas), Some(outcome)))
}

/// Where a PSF atlas is built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AtlasBuilder {
    /// The renderer's GPU when it is a real one; in f64 on the CPU when the renderer is the
    /// CPU or its adapter is itself a CPU (lavapipe, llvmpipe, SwiftShader: the same cores
    /// run the f64 build ~20× faster than they emulate the GPU's f32 one, BENCHMARKS.md).
    Auto,
    /// The renderer's GPU (`gpu::psf::GpuPsf`; the CPU when the renderer is the CPU).
    Gpu,
    /// f64 on the CPU (`AtlasSpec::build_cpu`, the GPU build's reference).
    Cpu,
}

impl AtlasBuilder {
    /// `Gpu` or `Cpu`: where this choice builds with `renderer`.
    pub fn resolve(self, renderer: &Renderer) -> Self {
        match (self, renderer) {
            (_, Renderer::Cpu) | (Self::Cpu, _) => Self::Cpu,
            (Self::Gpu, Renderer::Gpu(_)) => Self::Gpu,
            (Self::Auto, Renderer::Gpu(g)) => {
                if g.ctx.info.device_type == wgpu::DeviceType::Cpu {
                    Self::Cpu
                } else {
                    Self::Gpu
                }
            }
        }
    }
}

/// Builds the PSF atlas `rig` asks for (`None`: the Gaussian PSF) where
/// [`AtlasBuilder::Auto`] puts it.
pub fn build_atlas(rig: &Rig, renderer: &Renderer) -> Result<Option<Atlas>> {
    build_atlas_with(rig, renderer, AtlasBuilder::Auto)
}

/// Builds the PSF atlas `rig` asks for (`None`: the Gaussian PSF): on the renderer's GPU
/// (`gpu::psf::GpuPsf`), or in f64 on the CPU, as `builder` says.
pub fn build_atlas_with(
    rig: &Rig,
    renderer: &Renderer,
    builder: AtlasBuilder,
) -> Result<Option<Atlas>> {
    let Some(spec) = &rig.atlas else {
        return Ok(None);
    };
    // Stars pick their field nodes through the rig's camera.
    let camera = rig.geometry.camera;
    let with_camera = |mut a: Atlas| {
        a.camera = camera;
        Some(a)
    };
    match (builder.resolve(renderer), renderer) {
        (AtlasBuilder::Gpu, Renderer::Gpu(g)) => {
            let (_, grid) = spec.fine_grid()?;
            let gpu = GpuPsf::new(&g.ctx, grid.n)?;
            let views = spec.views()?;
            let weights = spec.colour_weights();
            let k = weights.len();
            // Views in groups whose PSFs (every colour's) fit 64 MiB of device memory at once.
            let per = ((64 << 20) / (grid.n * grid.n * 4 * k)).max(1);
            let mut per_view: Vec<Vec<Vec<f64>>> = Vec::with_capacity(views.len());
            for group in views.chunks(per) {
                let psfs = gpu.polychromatic_colours(
                    &g.ctx,
                    &spec.sensor,
                    group,
                    &spec.bands,
                    &weights,
                    grid,
                )?;
                let mut it = psfs.into_iter();
                for _ in group {
                    per_view.push(
                        (&mut it)
                            .take(k)
                            .map(|p| p.into_iter().map(f64::from).collect())
                            .collect(),
                    );
                }
            }
            spec.from_fine(&atlas::colour_major(per_view))
                .map(with_camera)
        }
        _ => spec.build_cpu().map(with_camera),
    }
}
