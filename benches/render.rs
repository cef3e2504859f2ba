//! Criterion benches of a whole frame (star pass + detector pass + readback) per backend.
//! The per-stage split is `starplate bench render --json`; both are recorded in BENCHMARKS.md.
//! The device and pipelines are created outside the measured loop.

use criterion::{criterion_group, criterion_main, Criterion};
use starplate::config::Config;
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::gpu::{GpuBackend, GpuContext, GpuRenderer};
use starplate::render::render_cpu;

fn scene(side: u32, stars: usize) -> (Config, Vec<starplate::model::star::StarOnDetector>) {
    let mut cfg = Config::default();
    cfg.frame.width_px = side;
    cfg.frame.height_px = side;
    cfg.scene.star_count = stars;
    let s = starplate::scene::build(&cfg.scene_spec())
        .expect("a random scene builds")
        .iter()
        .map(|s| s.on_detector())
        .collect();
    (cfg, s)
}

fn bench_render(c: &mut Criterion) {
    let mut group = c.benchmark_group("render");
    group.sample_size(10);
    let (cfg, stars) = scene(2048, 1000);
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: 2048,
        height_px: 2048,
        stars: &stars,
        detector: cfg.detector(),
        seed: 1,
        frame: 0,
    };
    match GpuContext::new(GpuBackend::Auto).and_then(GpuRenderer::new) {
        Ok(mut g) => {
            eprintln!("adapter: {}", g.ctx.describe());
            group.bench_function("gpu_2048x2048_1000_stars", |b| {
                b.iter(|| g.render(&spec, &RenderOptions::default()).expect("render"))
            });
        }
        Err(e) => eprintln!("no GPU adapter, GPU bench skipped: {e}"),
    }
    let (cfg512, stars512) = scene(512, 62);
    let spec512 = FrameSpec {
        psf_atlas: None,
        width_px: 512,
        height_px: 512,
        stars: &stars512,
        detector: cfg512.detector(),
        ..spec.clone()
    };
    group.bench_function("cpu_reference_512x512_62_stars", |b| {
        b.iter(|| render_cpu(&spec512, &RenderOptions::default()))
    });
    group.finish();
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
