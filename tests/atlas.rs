//! The PSF atlas: unit-sum nodes, flux conservation, continuity across field nodes (with a
//! nearest-node self-test that must fail), the GPU build and the GPU star pass against their
//! f64 twins, and the configuration path end to end.

mod common;

use starplate::config::{Config, PsfModel};
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::model::star::StarOnDetector;
use starplate::optics::atlas::{self, Atlas, AtlasColour, AtlasSpec};
use starplate::optics::field::{FieldNode, FieldTable};
use starplate::optics::psf;
use starplate::optics::zernike::Wavefront;
use starplate::render::{AtlasBuilder, Renderer};

const W: u32 = 128;
const H: u32 = 96;

/// A small atlas whose nodes differ visibly: the sensor (f = 53.6 mm, 30 mm pupil, 5.5 µm)
/// defocused by 0.5 wave, behind a collimator whose astigmatism and coma grow strongly with
/// field, its pupil 1.2 m from the exit pupil so the sub-aperture wanders across the beam.
fn spec() -> AtlasSpec {
    let nodes = [0.0, 0.5, 1.0]
        .iter()
        .map(|&h: &f64| FieldNode {
            field_deg: h,
            wavefront: Wavefront {
                terms: vec![(6, 3.0 * h * h), (7, 2.0 * h), (11, 0.3)],
            },
        })
        .collect();
    let bands = psf::flat_bands(400.0, 1100.0, 4);
    let colours =
        [[0.4, 0.3, 0.2, 0.1], [0.1, 0.2, 0.3, 0.4]].map(|w: [f64; 4]| colour(&bands, &w));
    let reference_colour_nm = 0.5 * (colours[0].rms_wavelength_nm + colours[1].rms_wavelength_nm);
    AtlasSpec {
        sensor: atlas::circular(53.6, 30.0),
        sensor_wavefront: Wavefront {
            terms: vec![(4, 0.5)],
        },
        collimator: Some((FieldTable::new(632.8, nodes, "t").unwrap(), 232.0)),
        pupil_offset_mm: 1200.0,
        bands,
        colours: colours.to_vec(),
        reference_colour_nm,
        pixel_pitch_um: 5.5,
        rotation_rad: 0.0,
        width_px: W,
        height_px: H,
        nodes: [3, 3],
        oversample: 4,
        footprint_px: 10,
        grid_n: 256,
        pinhole_um: 0.0,
    }
}

/// A colour of band weights `w` (unit sum) and its rms wavelength √(Σ w·λ²).
fn colour(bands: &[psf::Band], w: &[f64]) -> AtlasColour {
    let ms: f64 = bands
        .iter()
        .zip(w)
        .map(|(b, w)| w * b.wavelength_nm.powi(2))
        .sum();
    AtlasColour {
        label: "test".into(),
        rms_wavelength_nm: ms.sqrt(),
        weights: w.to_vec(),
    }
}

/// A noiseless W × H frame of `stars` drawn through atlas `a`.
fn through<'a>(a: &'a Atlas, stars: &'a [StarOnDetector]) -> FrameSpec<'a> {
    FrameSpec {
        width_px: W,
        height_px: H,
        stars,
        detector: common::noiseless_detector(),
        seed: 1,
        frame: 0,
        psf_atlas: Some(a),
    }
}

/// The expected image back, the buffers poisoned first.
const EXPECTED: RenderOptions = RenderOptions {
    want_expected: true,
    poison: true,
};

fn star(x: f64, y: f64) -> StarOnDetector {
    StarOnDetector {
        x_px: x,
        y_px: y,
        electrons_e: 1e5,
        sigma_px: 1.0,
        colour_nm: None,
    }
}

#[test]
fn nodes_sum_to_one_and_flux_is_conserved() {
    let a = spec().build_cpu().unwrap();
    let stride = a.side + 1;
    // Every table: 9 nodes × 2 colours.
    assert_eq!(a.sat.len(), 18 * stride * stride);
    for node in 0..18 {
        let last = a.sat[node * stride * stride + stride * stride - 1];
        assert!((last - 1.0).abs() < 1e-12, "node {node}: {last}");
    }
    for (x, y) in [(20.3, 30.7), (64.0, 48.0), (101.9, 70.2), (33.5, 81.25)] {
        let img = atlas::render_expected(&a, W, H, &[star(x, y)]);
        let sum: f64 = img.iter().sum();
        assert!((sum / 1e5 - 1.0).abs() < 1e-12, "({x}, {y}): {sum}");
    }
}

/// With the sensor lens alone (defocus and spherical: no tilt, no coma), the image centroid
/// sits on the star within 0.005 px anywhere: the table's origin, the k × k binning's
/// half-sample offset and the pixel integration are consistent. (Behind this test's strongly
/// comatic collimator the image moves by a tenth of a pixel: coma near the pupil's centre is
/// locally a tilt, and the sub-aperture sees it; that is physics, not tested here.)
#[test]
fn the_image_sits_on_the_star() {
    let a = AtlasSpec {
        collimator: None,
        ..spec()
    }
    .build_cpu()
    .unwrap();
    for (x, y) in [(64.2, 48.7), (20.5, 20.5), (100.37, 75.81)] {
        let img = atlas::render_expected(&a, W, H, &[star(x, y)]);
        let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for (i, v) in img.iter().enumerate() {
            s += v;
            sx += v * (i % W as usize) as f64;
            sy += v * (i / W as usize) as f64;
        }
        let (cx, cy) = (sx / s, sy / s);
        assert!(
            (cx - x).abs() < 0.005 && (cy - y).abs() < 0.005,
            "({cx}, {cy}) vs ({x}, {y})"
        );
    }
}

/// Across the field node at the frame's centre column, the image changes continuously: a
/// star 1e-6 px either side of it renders the same within 1e-5 of the peak. A nearest-node
/// atlas (the self-test) jumps there by far more.
#[test]
fn interpolation_is_continuous_across_nodes() {
    let a = spec().build_cpu().unwrap();
    let node_x = a.centre_px[0];
    let y = 20.0;
    let left = atlas::render_expected(&a, W, H, &[star(node_x - 1e-6, y)]);
    let right = atlas::render_expected(&a, W, H, &[star(node_x + 1e-6, y)]);
    let peak = left.iter().fold(0f64, |m, &v| m.max(v));
    let jump = left
        .iter()
        .zip(&right)
        .map(|(l, r)| (l - r).abs())
        .fold(0.0, f64::max);
    assert!(jump < 1e-5 * peak, "jump {jump} of peak {peak}");
    // Self-test: the two neighbouring cells' own node PSFs differ, so snapping to the nearest
    // node (here: the nodes at the cell's two ends) would show.
    let nearest = |a: &Atlas, fx: f64| {
        let mut b = a.clone();
        let (i0, i1) = (0usize, 1usize);
        let stride = (b.side + 1) * (b.side + 1);
        // Replace every node of column i1 by column i0's (or the reverse): a hard switch.
        for j in 0..b.nodes[1] {
            let (from, to) = if fx < 0.5 { (i0, i1) } else { (i1, i0) };
            let src = (j * b.nodes[0] + from) * stride;
            let dst = (j * b.nodes[0] + to) * stride;
            let row: Vec<f64> = b.sat[src..src + stride].to_vec();
            b.sat[dst..dst + stride].copy_from_slice(&row);
        }
        b
    };
    let x_mid = a.centre_px[0] - 0.5 * (a.centre_px[0] + 0.5);
    let l = atlas::render_expected(&nearest(&a, 0.49), W, H, &[star(x_mid - 1e-6, y)]);
    let r = atlas::render_expected(&nearest(&a, 0.51), W, H, &[star(x_mid + 1e-6, y)]);
    let snap = l
        .iter()
        .zip(&r)
        .map(|(l, r)| (l - r).abs())
        .fold(0.0, f64::max);
    assert!(
        snap > 1e-3 * peak,
        "nearest-node switch {snap} should show, peak {peak}"
    );
}

/// The GPU build (f32 pupil, FFT, sum) gives the f64 tables within 2e-6: a table entry is a
/// partial sum ≤ 1 of PSF values whose relative L2 error is ~2e-7 (tests/optics_gpu.rs).
#[test]
fn gpu_build_matches_the_cpu_build() {
    let Some(g) = common::gpu() else { return };
    let s = spec();
    let cpu = s.build_cpu().unwrap();
    let (_, grid) = s.fine_grid().unwrap();
    let gpu = starplate::gpu::psf::GpuPsf::new(&g.ctx, grid.n).unwrap();
    let k = s.colours.len();
    let flat: Vec<Vec<f64>> = gpu
        .polychromatic_colours(
            &g.ctx,
            &s.sensor,
            &s.views().unwrap(),
            &s.bands,
            &s.colour_weights(),
            grid,
        )
        .unwrap()
        .into_iter()
        .map(|p| p.into_iter().map(f64::from).collect())
        .collect();
    let per_view: Vec<Vec<Vec<f64>>> = flat.chunks(k).map(<[Vec<f64>]>::to_vec).collect();
    let built = s.from_fine(&atlas::colour_major(per_view)).unwrap();
    assert_eq!(built.sat.len(), cpu.sat.len());
    let worst = cpu
        .sat
        .iter()
        .zip(&built.sat)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    eprintln!("GPU atlas build: worst table difference {worst:.2e}");
    assert!(worst < 2e-6, "worst {worst}");
}

/// The GPU star pass through the atlas against the f64 twin, on a frame of 60 stars, edges
/// and corners included: within 2e-5 of the peak. A pixel is a difference of four f32 table
/// reads per corner (each ≤ 1, rounded to 6e-8), weighted over four nodes: ≲ 1e-6 of the
/// star's electrons, ≲ 1e-5 of a peak pixel holding ≥ 10 % of them.
#[test]
fn gpu_star_pass_matches_the_f64_twin() {
    let Some(mut g) = common::gpu() else { return };
    let a = spec().build_cpu().unwrap();
    let mut stars = common::random_stars(5, 60, W, H);
    stars.push(star(0.1, 0.2));
    stars.push(star(f64::from(W) - 0.7, f64::from(H) - 0.2));
    // Colours below, inside and above the atlas's two, and none (the reference).
    let (blue, red) = (a.colour_nm[0], a.colour_nm[1]);
    for (i, s) in stars.iter_mut().enumerate() {
        s.colour_nm = match i % 4 {
            0 => None,
            1 => Some(blue - 20.0),
            2 => Some(blue + (red - blue) * (i as f64 / 64.0)),
            _ => Some(red + 5.0),
        };
    }
    let spec = through(&a, &stars);
    let opts = EXPECTED;
    let got = g.render(&spec, &opts).unwrap().expected_e.unwrap();
    let want = atlas::render_expected(&a, W, H, &stars);
    let r = common::compare_images(W as usize, &want, &got, 2e-5);
    assert!(r.is_ok(), "{r:?}");
    // The comparison fails for the Gaussian pass of the same stars.
    let gauss = FrameSpec {
        psf_atlas: None,
        ..spec
    };
    let other = g.render(&gauss, &opts).unwrap().expected_e.unwrap();
    assert!(common::compare_images(W as usize, &want, &other, 2e-5).is_err());
}

/// Without an expected image the atlas pass writes the detector's signal texture directly
/// (gpu::renderer); with it, the band's buffer, which the detector copies. The frames are the
/// same bytes, a frame of other stars after them too (the tiles of the first are zeroed).
/// Noise on, so that the star cores go through the PTRS pass, which reads the texture too.
#[test]
fn the_direct_atlas_pass_gives_the_buffered_frames() {
    let Some(mut g) = common::gpu() else { return };
    let a = spec().build_cpu().unwrap();
    let detector = Config::default().detector();
    for seed in [6, 7] {
        let stars = common::random_stars(seed, 30, W, H);
        let spec = FrameSpec {
            detector,
            seed,
            ..through(&a, &stars)
        };
        let direct = RenderOptions {
            want_expected: false,
            poison: true,
        };
        let got = g.render(&spec, &direct).unwrap().adu;
        let want = g.render(&spec, &EXPECTED).unwrap().adu;
        assert_eq!(got, want, "seed {seed}");
        // Twice direct: the second's zeroing has nothing to do, and the frame is the same.
        g.render(&spec, &direct).unwrap();
        assert_eq!(
            g.render(&spec, &direct).unwrap().adu,
            want,
            "seed {seed}, again"
        );
    }
}

/// Bands and chunks: with one binding capped at 4 KiB, the frame is drawn in bands of 16 rows
/// and its 40 stars in chunks whose stamps fit 4 KiB (64 B a 4×4 block), each chunk uploaded
/// and stamped again for every band. The image equals the one-band, one-chunk frame to f32
/// rounding (1e-6 of the peak: a pixel adds a few stars' values in another order, each add
/// rounding by 6e-8 of it) and the f64 twin as closely as that frame does.
#[test]
fn atlas_bands_and_star_chunks_give_the_same_image() {
    let Some(mut g) = common::gpu() else { return };
    let a = spec().build_cpu().unwrap();
    let stars = common::random_stars(11, 40, W, H);
    let spec = through(&a, &stars);
    let opts = EXPECTED;
    let whole = g.render(&spec, &opts).unwrap().expected_e.unwrap();
    let prepared = starplate::tiling::atlas_chunks(&a, &stars, W, H, 4096).unwrap();
    assert!(prepared.len() >= 4, "{} chunks", prepared.len());
    let on_frame = stars
        .iter()
        .filter(|s| atlas::footprint(&a, s, W, H).is_some())
        .count();
    assert_eq!(
        prepared.iter().map(|c| c.stars.len()).sum::<usize>(),
        on_frame
    );
    assert_eq!(g.set_max_band_bytes(4096), 4096);
    assert!(g.band_rows(W, H) < H);
    let split = g.render(&spec, &opts).unwrap().expected_e.unwrap();
    let want = atlas::render_expected(&a, W, H, &stars);
    let as_f64 = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
    let r = common::compare_images(W as usize, &as_f64(&whole), &split, 1e-6);
    assert!(r.is_ok(), "{r:?}");
    let r = common::compare_images(W as usize, &want, &split, 2e-5);
    assert!(r.is_ok(), "{r:?}");
}

/// Where an atlas is built: `Auto` builds on the CPU when the renderer is the CPU or its
/// adapter is itself a CPU (lavapipe), on the GPU otherwise; `Gpu` and `Cpu` are obeyed (the
/// CPU renderer has no GPU to obey). Under lavapipe this holds the CPU route; on a real GPU
/// (`scripts/gpu-bench.sh`'s machine) the GPU one.
#[test]
fn the_atlas_builder_follows_the_adapter() {
    assert_eq!(
        AtlasBuilder::Auto.resolve(&Renderer::Cpu),
        AtlasBuilder::Cpu
    );
    assert_eq!(AtlasBuilder::Gpu.resolve(&Renderer::Cpu), AtlasBuilder::Cpu);
    let Some(g) = common::gpu() else {
        return;
    };
    let emulated = g.ctx.info.device_type == wgpu::DeviceType::Cpu;
    let r = Renderer::Gpu(Box::new(g));
    let want = if emulated {
        AtlasBuilder::Cpu
    } else {
        AtlasBuilder::Gpu
    };
    assert_eq!(AtlasBuilder::Auto.resolve(&r), want);
    assert_eq!(AtlasBuilder::Gpu.resolve(&r), AtlasBuilder::Gpu);
    assert_eq!(AtlasBuilder::Cpu.resolve(&r), AtlasBuilder::Cpu);
}

/// `optics.psf_model = "atlas"` end to end: the configuration builds an atlas on the backend
/// under test and a frame's expected electrons keep every interior star's flux.
#[test]
fn config_atlas_renders_with_flux_kept() {
    let mut cfg = Config::default_scene();
    cfg.scene.kind = starplate::config::SceneKind::Random;
    cfg.frame.width_px = 160;
    cfg.frame.height_px = 160;
    cfg.optics.psf_model = PsfModel::Atlas;
    cfg.optics.atlas.nodes_x = 3;
    cfg.optics.atlas.nodes_y = 3;
    cfg.optics.atlas.defocus_waves = 0.6;
    cfg.optics.bands.count = 4;
    cfg.validate().unwrap();
    let renderer = match common::gpu() {
        Some(g) => Renderer::Gpu(Box::new(g)),
        None => Renderer::Cpu,
    };
    let mut renderer = renderer;
    // The GPU's own build (`Auto` would build on the CPU under lavapipe).
    let a = starplate::render::build_atlas_with(&cfg.rig().unwrap(), &renderer, AtlasBuilder::Gpu)
        .unwrap()
        .unwrap();
    let stars = [star(40.3, 50.6), star(120.5, 100.25)];
    let spec = FrameSpec {
        width_px: 160,
        height_px: 160,
        stars: &stars,
        detector: common::noiseless_detector(),
        seed: 1,
        frame: 0,
        psf_atlas: Some(&a),
    };
    let opts = RenderOptions {
        want_expected: true,
        poison: false,
    };
    let e = renderer.render(&spec, &opts).unwrap().expected_e.unwrap();
    let sum: f64 = e.iter().map(|&v| f64::from(v)).sum();
    // f32 sums of ~10⁴ pixels: 1e-5.
    assert!((sum / 2e5 - 1.0).abs() < 1e-5, "sum {sum}");
    // A 0.6-wave defocus spreads a star: its peak pixel holds well under half of it.
    let peak = e.iter().fold(0f32, |m, &v| m.max(v));
    assert!(peak < 0.5e5, "peak {peak}");
}

/// Two PSFs convolved with the pinhole in one complex transform (`convolve_disk_pair`, as the
/// atlas build does) give each its own convolution: equal to the one-PSF transform within
/// 1e-15 of the peak (the two ride the real and imaginary parts; what leaks between them is
/// rounding, ~n·ε of the larger), and the disk's transfer function is exactly symmetric, which
/// lets it multiply the transposed spectrum. Self-test: the second output is not the first's.
#[test]
fn two_psfs_share_one_pinhole_transform() {
    let g = psf::Grid {
        n: 128,
        step_um: 1.0,
    };
    let spot = |x0: f64, y0: f64, sx: f64, sy: f64| -> Vec<f64> {
        let v: Vec<f64> = (0..128 * 128)
            .map(|i| {
                let (x, y) = (g.coord_um(i % 128) - x0, g.coord_um(i / 128) - y0);
                (-0.5 * (x * x / (sx * sx) + y * y / (sy * sy))).exp()
            })
            .collect();
        let t: f64 = v.iter().sum();
        v.iter().map(|a| a / t).collect()
    };
    let (a, b) = (spot(0.3, -0.2, 2.0, 3.0), spot(-6.0, 9.5, 4.0, 1.5));
    let h = atlas::disk_transfer(g, 6.0);
    for r in 0..128 {
        for c in 0..128 {
            assert_eq!(h[r * 128 + c], h[c * 128 + r], "H({r}, {c})");
        }
    }
    let (pa, pb) = atlas::convolve_disk_pair(&a, Some(&b), g, &h);
    let pb = pb.unwrap();
    let (sa, sb) = (
        atlas::convolve_disk_pair(&a, None, g, &h).0,
        atlas::convolve_disk_pair(&b, None, g, &h).0,
    );
    let diff = |x: &[f64], y: &[f64]| {
        let peak = y.iter().fold(0f64, |m, &v| m.max(v));
        x.iter()
            .zip(y)
            .map(|(p, q)| (p - q).abs())
            .fold(0f64, f64::max)
            / peak
    };
    assert!(diff(&pa, &sa) < 1e-15, "a: {}", diff(&pa, &sa));
    assert!(diff(&pb, &sb) < 1e-15, "b: {}", diff(&pb, &sb));
    assert!(diff(&pb, &sa) > 1e-3, "self-test: b's output is a's");
}

/// The pinhole: a uniform disk of diameter d adds d²/16 to a distribution's variance along
/// each axis and moves nothing. On a Gaussian spot (no cut, no wings) that holds to 1e-6
/// relative; through the atlas (a 4.4-µm disk, 0.8 px: a 92-µm pinhole seen through f_s/f_c)
/// the image's variance grows by 0.04 px² within 15 %: the footprint's 10-px cut weighs the
/// Airy wings the disk moves across it by x² ≈ 25 px² (measured: +9.7 %). The centroid stays
/// within the 5e-3 px the cut allows (`the_image_sits_on_the_star`).
#[test]
fn the_pinhole_adds_its_disk_variance() {
    // A Gaussian of σ = 3 µm on a 1-µm grid, convolved with an 8-µm disk: σ² + d²/16 = 13 µm².
    let g = psf::Grid {
        n: 128,
        step_um: 1.0,
    };
    let gauss: Vec<f64> = (0..128 * 128)
        .map(|i| {
            let (x, y) = (g.coord_um(i % 128) - 0.3, g.coord_um(i / 128) + 0.2);
            (-(x * x + y * y) / 18.0).exp()
        })
        .collect();
    let total: f64 = gauss.iter().sum();
    let gauss: Vec<f64> = gauss.iter().map(|v| v / total).collect();
    let conv = atlas::convolve_disk(&gauss, g, 8.0);
    let (mut s, mut sx, mut sxx) = (0.0, 0.0, 0.0);
    for (i, v) in conv.iter().enumerate() {
        let x = g.coord_um(i % 128);
        s += v;
        sx += v * x;
        sxx += v * x * x;
    }
    let var = sxx / s - (sx / s).powi(2);
    assert!(
        (s - 1.0).abs() < 1e-12 && (sx / s - 0.3).abs() < 1e-9,
        "sum {s}, mean {}",
        sx / s
    );
    assert!(
        (var / 13.0 - 1.0).abs() < 1e-6,
        "variance {var} µm², want 13"
    );

    let base = AtlasSpec {
        collimator: None,
        ..spec()
    };
    let d_um = 4.4;
    let plain = base.build_cpu().unwrap();
    let holed = AtlasSpec {
        pinhole_um: d_um,
        ..base
    }
    .build_cpu()
    .unwrap();
    let moments = |a: &Atlas| {
        let img = atlas::render_expected(a, W, H, &[star(64.3, 48.6)]);
        let (mut s, mut sx, mut sxx) = (0.0, 0.0, 0.0);
        for (i, v) in img.iter().enumerate() {
            let x = (i % W as usize) as f64;
            s += v;
            sx += v * x;
            sxx += v * x * x;
        }
        (sx / s, sxx / s - (sx / s).powi(2))
    };
    let (c0, v0) = moments(&plain);
    let (c1, v1) = moments(&holed);
    let want = (d_um / 5.5).powi(2) / 16.0;
    assert!((c1 - c0).abs() < 5e-3, "centroid moved {c0} → {c1}");
    assert!(
        ((v1 - v0) / want - 1.0).abs() < 0.15,
        "variance +{} px², disk {want}",
        v1 - v0
    );
}

/// A star picks its field nodes through the camera: with the principal point moved 7 px right,
/// a star 7 px right of the frame's centre is on the axis and takes the centre node's PSF, as
/// a star on the centre does with the centred camera. (The same star under the centred camera
/// sits 7 px off the axis: its weights differ, so the comparison can fail.)
#[test]
fn node_weights_follow_the_camera_s_principal_point() {
    let mut a = spec().build_cpu().unwrap();
    let c = a.centre_px;
    let centred = a.node_weights(c[0], c[1]);
    let off_axis = a.node_weights(c[0] + 7.0, c[1]);
    assert_ne!(centred, off_axis);
    a.camera.cx_px += 7.0;
    let moved = a.node_weights(c[0] + 7.0, c[1]);
    assert!(
        moved.i == centred.i
            && moved.j == centred.j
            && (moved.fx - centred.fx).abs() < 1e-12
            && (moved.fy - centred.fy).abs() < 1e-12,
        "{moved:?} vs {centred:?}"
    );
}

/// A node's table cells (x, y, value) in samples, from its summed-area table.
fn cells(a: &Atlas, node: usize) -> Vec<(f64, f64, f64)> {
    let (side, stride) = (a.side, a.side + 1);
    let t = &a.sat[node * stride * stride..(node + 1) * stride * stride];
    let mut out = Vec::with_capacity(side * side);
    for y in 0..side {
        for x in 0..side {
            let c = t[(y + 1) * stride + x + 1] - t[y * stride + x + 1] - t[(y + 1) * stride + x]
                + t[y * stride + x];
            out.push((x as f64, y as f64, c));
        }
    }
    out
}

/// Orientation of a node's PSF, rad (the major axis's angle from +x towards +y, in
/// (−π/2, π/2]), from its table cells' second moments.
fn orientation(a: &Atlas, node: usize) -> f64 {
    let cells = cells(a, node);
    let m: f64 = cells.iter().map(|c| c.2).sum();
    let cx = cells.iter().map(|c| c.2 * c.0).sum::<f64>() / m;
    let cy = cells.iter().map(|c| c.2 * c.1).sum::<f64>() / m;
    let (mut xx, mut yy, mut xy) = (0.0, 0.0, 0.0);
    for (x, y, c) in cells {
        xx += c * (x - cx) * (x - cx);
        yy += c * (y - cy) * (y - cy);
        xy += c * (x - cx) * (y - cy);
    }
    0.5 * (2.0 * xy).atan2(xx - yy)
}

/// The difference of two orientations, folded into (−π/2, π/2].
fn turn(from: f64, to: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let d = (to - from).rem_euclid(pi);
    if d > 0.5 * pi {
        d - pi
    } else {
        d
    }
}

/// `sensor.rotation_deg`: the PSF images are in the detector's axes. The collimator's
/// astigmatism (a rig-frame wavefront) turns by −ρ in them when the detector turns by ρ, and
/// the sensor lens's own astigmatism, fixed to the detector, does not turn at all. Measured on
/// the centre node (field 0, where the collimator's table is not turned by any azimuth) of
/// a defocused, astigmatic PSF, from its second moments, within 0.5°; the wrong sense of
/// rotation (the self-test) is 60° off.
#[test]
fn psf_images_turn_with_the_detector() {
    let astigmatic = |h: f64| FieldNode {
        field_deg: h,
        wavefront: Wavefront {
            terms: vec![(5, 0.25), (6, 0.15)],
        },
    };
    let table = FieldTable::new(632.8, vec![astigmatic(0.0), astigmatic(1.0)], "t").unwrap();
    let rig = AtlasSpec {
        collimator: Some((table, 232.0)),
        pupil_offset_mm: 0.0,
        // A fine node grid is not needed: the centre node is node 4 of 3 × 3.
        ..spec()
    };
    let own = AtlasSpec {
        collimator: None,
        sensor_wavefront: Wavefront {
            terms: vec![(4, 0.5), (5, 0.25), (6, 0.15)],
        },
        ..spec()
    };
    let rho = 30f64.to_radians();
    for (what, spec, want) in [("collimator", rig, -rho), ("sensor lens", own, 0.0)] {
        let at = |r: f64| {
            AtlasSpec {
                rotation_rad: r,
                ..spec.clone()
            }
            .build_cpu()
            .unwrap()
        };
        let (a0, a1) = (at(0.0), at(rho));
        let (o0, o1) = (orientation(&a0, 4), orientation(&a1, 4));
        let got = turn(o0, o1);
        assert!(
            (got - want).abs() < 0.5f64.to_radians(),
            "{what}: turned by {:.2}° (from {:.2}°), want {:.2}°",
            got.to_degrees(),
            o0.to_degrees(),
            want.to_degrees()
        );
        if want != 0.0 {
            // Self-test: the wrong sense is seen.
            assert!((got + want).abs() > 50f64.to_radians());
        }
    }
}

/// Centroid of a node's PSF from the table's centre, in samples (x along columns, y rows).
fn node_centroid(a: &Atlas, node: usize) -> (f64, f64) {
    let cells = cells(a, node);
    let m: f64 = cells.iter().map(|c| c.2).sum();
    // Cell (x, y) covers [x, x + 1) samples; the table's centre is side/2.
    let centre = 0.5 * a.side as f64 - 0.5;
    (
        cells.iter().map(|c| c.2 * (c.0 - centre)).sum::<f64>() / m,
        cells.iter().map(|c| c.2 * (c.1 - centre)).sum::<f64>() / m,
    )
}

/// Off-axis nodes of a turned detector: with ρ = 90° on a square frame, node (i, j) at
/// detector tangents (u, v) sees the rig field (−v, u), which the unturned atlas holds at its
/// node (u', v') = (−v, u); its PSF must be that one turned by −90°. The comatic collimator
/// with its pupil 1.2 m out moves the image by ~0.75 samples (the sub-aperture sees coma as a
/// local tilt), so the centroid offsets must turn: c₉₀ = (c₀.y, −c₀.x) within 2e-3 samples.
/// Turning only the field lookup or only the wavefront breaks it (the self-tests).
#[test]
fn off_axis_nodes_of_a_turned_detector_see_the_rig_field() {
    let square = AtlasSpec {
        width_px: 96,
        height_px: 96,
        ..spec()
    };
    let a0 = square.build_cpu().unwrap();
    let a90 = AtlasSpec {
        rotation_rad: std::f64::consts::FRAC_PI_2,
        ..square
    }
    .build_cpu()
    .unwrap();
    // Centroids from the centre node's (field 0, a symmetric PSF): the table's samples start
    // half a fine sample off the chief ray, a constant offset in x and y.
    let at = |a: &Atlas, node: usize| {
        let (c, o) = (node_centroid(a, node), node_centroid(a, 4));
        (c.0 - o.0, c.1 - o.1)
    };
    // (i, j) of the turned atlas and (i', j') of the unturned one, node = j·3 + i.
    for ((i, j), (i0, j0)) in [((2, 1), (1, 2)), ((2, 2), (0, 2)), ((1, 0), (2, 1))] {
        let c0 = at(&a0, j0 * 3 + i0);
        let c90 = at(&a90, j * 3 + i);
        let want = (c0.1, -c0.0);
        assert!(
            (c90.0 - want.0).abs() < 2e-3 && (c90.1 - want.1).abs() < 2e-3,
            "node ({i}, {j}): {c90:?}, want {want:?}"
        );
        // Self-tests, the two inconsistent halves: the rig field looked up but the wavefront
        // left unturned would give c₀ itself; the wavefront turned but looked up at the
        // detector field, the unturned node (i, j) turned by −90°. Both are > 0.5 samples off.
        let same = at(&a0, j * 3 + i);
        let half = (same.1, -same.0);
        for (what, c) in [("wavefront unturned", c0), ("field unturned", half)] {
            assert!(
                (c.0 - c90.0).hypot(c.1 - c90.1) > 0.5,
                "self-test ({what}): node ({i}, {j}) {c:?} vs {c90:?}"
            );
        }
        // The collimator is rotationally symmetric: at one detector position, turning the
        // detector about the beam changes nothing.
        assert!((same.0 - c90.0).hypot(same.1 - c90.1) < 2e-3);
    }
}

/// Simpson's rule over [a, b] nm in 1 nm steps (the test's own integration).
fn simpson(a: f64, b: f64, f: impl Fn(f64) -> f64) -> f64 {
    let n = (b - a).round() as usize;
    let n = n + n % 2;
    let h = (b - a) / n as f64;
    let mut s = f(a) + f(b);
    for i in 1..n {
        s += if i % 2 == 1 { 4.0 } else { 2.0 } * f(a + i as f64 * h);
    }
    s * h / 3.0
}

/// A black body's photon radiance at λ nm (unnormalised: 1/λ⁴ · 1/(exp(hc/λkT) − 1)).
fn planck(l_nm: f64, t_k: f64) -> f64 {
    let x = 6.626_070_15e-34 * 299_792_458.0 / (l_nm * 1e-9 * 1.380_649e-23 * t_k);
    1.0 / (l_nm.powi(4) * x.exp_m1())
}

/// The second moment Σv·r²/Σv of an image about its own centroid, px².
fn second_moment(img: &[f64]) -> f64 {
    let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for (i, v) in img.iter().enumerate() {
        s += v;
        sx += v * (i % W as usize) as f64;
        sy += v * (i / W as usize) as f64;
    }
    let (cx, cy) = (sx / s, sy / s);
    img.iter()
        .enumerate()
        .map(|(i, v)| {
            let (x, y) = ((i % W as usize) as f64 - cx, (i / W as usize) as f64 - cy);
            v * (x * x + y * y)
        })
        .sum::<f64>()
        / s
}

/// Issue #19 item 3(e): a red and a blue star's PSFs differ by what their own band weights
/// predict. The default configuration's atlas (its 16 bands, its five black-body colours,
/// the collimator and the pinhole) draws an M star (3500 K) and a B star (20000 K) on the
/// axis, each at the rms wavelength of its detected photons; the prediction is Σ_b w_b·M_b,
/// the star's own electrons per band (Planck × the default QE, integrated here by Simpson's
/// rule) times the second moment of each band's PSF alone (the same atlas built with one
/// colour a band). A mixture's second moment about a common centre is exactly that sum, so
/// what is left is the colour blend's: two black bodies of the star's rms wavelength mixed
/// instead of its own spectrum, which `sky::photometry::rms_wavelength_nm` makes exact for
/// M_b = a·λ_b² + g (diffraction plus geometry); the footprint's cut of the Airy wings
/// breaks that by ~1 % (measured: below 0.5 % of M). Must fail: drawn without their colours
/// (both in the reference spectrum) the two stars have one moment.
#[test]
fn a_red_and_a_blue_star_get_the_psfs_their_band_weights_predict() {
    let mut cfg = Config::default_scene();
    cfg.frame.width_px = W;
    cfg.frame.height_px = H;
    cfg.optics.psf_model = PsfModel::Atlas;
    cfg.optics.atlas.nodes_x = 2;
    cfg.optics.atlas.nodes_y = 2;
    let spec = cfg.atlas_spec().unwrap().unwrap();
    let a = spec.build_cpu().unwrap();
    let nb = spec.bands.len();
    assert_eq!(nb, 16);
    // Each band alone: one colour a band, its rms wavelength the band's centre.
    let one_hot = AtlasSpec {
        colours: (0..nb)
            .map(|b| {
                let mut w = vec![0.0; nb];
                w[b] = 1.0;
                colour(&spec.bands, &w)
            })
            .collect(),
        ..spec.clone()
    }
    .build_cpu()
    .unwrap();
    let (x, y) = (a.centre_px[0] + 0.21, a.centre_px[1] - 0.37);
    let draw = |at: &Atlas, colour_nm: Option<f64>| {
        let s = StarOnDetector {
            colour_nm,
            ..star(x, y)
        };
        atlas::render_expected(at, W, H, &[s])
    };
    let band_m: Vec<f64> = one_hot
        .colour_nm
        .iter()
        .map(|&l| second_moment(&draw(&one_hot, Some(l))))
        .collect();
    let qe =
        |l: f64| starplate::sky::photometry::interp(&starplate::sky::photometry::DEFAULT_QE, l);
    let (lo, hi) = (cfg.optics.bands.min_nm, cfg.optics.bands.max_nm);
    let width = (hi - lo) / nb as f64;
    let mut measured = Vec::new();
    let mut predicted = Vec::new();
    for t in [3500.0, 20000.0] {
        let n = |l: f64| planck(l, t) * qe(l);
        let rms = (simpson(400.0, 1100.0, |l| l * l * n(l)) / simpson(400.0, 1100.0, n)).sqrt();
        let w: Vec<f64> = (0..nb)
            .map(|b| simpson(lo + b as f64 * width, lo + (b + 1) as f64 * width, n))
            .collect();
        let total: f64 = w.iter().sum();
        predicted.push(w.iter().zip(&band_m).map(|(w, m)| w * m).sum::<f64>() / total);
        measured.push(second_moment(&draw(&a, Some(rms))));
        eprintln!(
            "{t} K: rms {rms:.1} nm, M {:.4} px², predicted {:.4}",
            measured.last().unwrap(),
            predicted.last().unwrap()
        );
    }
    for (m, p) in measured.iter().zip(&predicted) {
        assert!((m / p - 1.0).abs() < 0.01, "measured {m}, predicted {p}");
    }
    // The red star's PSF is wider, by what the weights say (10 % of the difference).
    let (dm, dp) = (measured[0] - measured[1], predicted[0] - predicted[1]);
    assert!(dp > 0.05 * predicted[1], "predicted difference {dp}");
    assert!(
        (dm / dp - 1.0).abs() < 0.1,
        "measured difference {dm}, predicted {dp}"
    );
    // Self-test: without their colours the two stars are drawn alike.
    let plain = second_moment(&draw(&a, None));
    assert!((plain - measured[0]).abs() > 0.3 * dp && (plain - measured[1]).abs() > 0.3 * dp);
}
