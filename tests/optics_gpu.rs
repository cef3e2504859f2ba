//! The GPU optics twins against their f64 CPU references: the WGSL FFT against rustfft, and
//! the GPU's polychromatic PSFs (pupil, FFT, weighted |F|²) against `polychromatic_view`.

mod common;

use rustfft::num_complex::Complex64;
use starplate::config::Config;
use starplate::gpu::psf::GpuPsf;
use starplate::optics::psf::{self, Grid, System};
use starplate::optics::pupil::{Aperture, PupilWavefront};
use starplate::optics::zernike::Wavefront;

fn rel_l2(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    let den: f64 = b.iter().map(|y| y * y).sum();
    (num / den).sqrt()
}

fn rel_l2_complex(a: &[Complex64], b: &[Complex64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).norm_sqr()).sum();
    let den: f64 = b.iter().map(|y| y.norm_sqr()).sum();
    (num / den).sqrt()
}

/// Deterministic values in [−1, 1) (splitmix64).
fn noise(seed: u64, len: usize) -> Vec<f64> {
    let mut s = seed;
    (0..len)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        })
        .collect()
}

/// f32 FFT against rustfft (f64): relative L2 ≤ 1e-5 at every size. An f32 radix-2 FFT's
/// error grows as ε₃₂·√(log₂N) ≈ 2e-7 for N = 1024; 1e-5 is the bound. Two arrays per
/// batch, so the batch stride is tested too; the comparison fails for a wrong transform (its
/// inverse direction) — the self-test below.
#[test]
fn gpu_fft_matches_rustfft() {
    let Some(g) = common::gpu() else { return };
    // Each size on the adapter's own schedule, and both schedules at two sizes.
    let runs = [
        (64usize, None),
        (64, Some(true)),
        (64, Some(false)),
        (128, None),
        (256, None),
        (256, Some(false)),
        (512, None),
        (1024, None),
    ];
    for (n, schedule) in runs {
        let fft = match schedule {
            None => GpuPsf::new(&g.ctx, n),
            Some(per_line) => GpuPsf::with_schedule(&g.ctx, n, per_line),
        }
        .unwrap();
        let re = noise(n as u64, 2 * n * n);
        let im = noise(n as u64 + 99, 2 * n * n);
        let input: Vec<Complex64> = re
            .iter()
            .zip(&im)
            .map(|(&a, &b)| Complex64::new(a, b))
            .collect();
        let got = fft.fft2(&g.ctx, &input, 2).unwrap();
        let mut want = input.clone();
        for a in want.chunks_mut(n * n) {
            psf::fft2(a, n);
        }
        let e = rel_l2_complex(&got, &want);
        eprintln!("FFT {n}² ({schedule:?}): relative L2 {e:.2e}");
        assert!(e <= 1e-5, "FFT {n}²: relative L2 {e}");
        if n == 64 {
            // Self-test: the conjugate transform (wrong sign) is far off.
            let conj: Vec<Complex64> = want
                .chunks(n * n)
                .flat_map(|a| {
                    (0..n * n).map(move |k| {
                        let (r, c) = (k / n, k % n);
                        a[((n - r) % n) * n + (n - c) % n]
                    })
                })
                .collect();
            assert!(rel_l2_complex(&got, &conj) > 0.5);
        }
    }
}

/// GPU polychromatic PSFs against the f64 twin for three pupils: the collimator at 8.5°, a
/// star sensor's pupil taking an off-centre sub-aperture of it plus its own defocus, and an
/// obscured, four-vaned aperture. Tolerance 2e-5 relative L2: f32 phase (≤ 1e-6 rad for a few
/// waves) and FFT (≤ 2e-7) errors are far below it (measured: 2e-7); what can come near it is
/// an edge sub-sample that f32 rounding puts on the other side of the aperture's edge (one
/// flip = 1/16 of one of ~10⁴ pupil samples, ~6e-6 of the field, ~1e-5 of the PSF): 2e-5
/// allows one or two.
#[test]
fn gpu_psf_matches_the_f64_twin() {
    let Some(g) = common::gpu() else { return };
    let o = Config::default_scene().collimator_optics().unwrap();
    let bands = psf::flat_bands(400.0, 1100.0, 4);
    let n = 256;
    let gpu = GpuPsf::new(&g.ctx, n).unwrap();

    let collimator_grid = Grid {
        n,
        step_um: 0.5 * 0.4 * o.system.f_number(),
    };
    let sensor = System {
        focal_length_mm: 53.6,
        aperture: Aperture::circular(30.0),
        reference_wavelength_nm: 632.8,
    };
    let sensor_grid = Grid {
        n,
        step_um: 0.5 * 0.4 * sensor.f_number(),
    };
    let vaned = System {
        aperture: Aperture {
            diameter_mm: 232.0,
            obscuration_ratio: 0.3,
            spider_count: 4,
            spider_width_mm: 6.0,
            spider_angle_deg: 10.0,
        },
        ..o.system.clone()
    };
    let cases: Vec<(&str, &System, Grid, PupilWavefront)> = vec![
        (
            "collimator 8.5°",
            &o.system,
            collimator_grid,
            PupilWavefront::from(&o.table.on_axis_y(8.5)),
        ),
        (
            "sensor sub-aperture",
            &sensor,
            sensor_grid,
            PupilWavefront {
                own: Wavefront {
                    terms: vec![(4, 0.4), (11, -0.05)],
                },
                outer: o.table.at(3.0, 4.0),
                sub_scale: 30.0 / o.system.aperture.diameter_mm,
                sub_offset: [0.2, -0.35],
            },
        ),
        (
            "obscured, vaned",
            &vaned,
            Grid {
                n,
                step_um: 0.5 * 0.4 * vaned.f_number(),
            },
            PupilWavefront::from(&o.table.on_axis_y(6.0)),
        ),
    ];
    for (name, system, grid, view) in cases {
        let want = psf::polychromatic_view(system, &view, &bands, grid).unwrap();
        let got = gpu
            .polychromatic(&g.ctx, system, std::slice::from_ref(&view), &bands, grid)
            .unwrap();
        let got: Vec<f64> = got[0].iter().map(|&v| f64::from(v)).collect();
        let e = rel_l2(&got, &want);
        let sum: f64 = got.iter().sum();
        eprintln!("{name}: relative L2 {e:.2e}, sum {sum:.7}");
        assert!(e <= 2e-5, "{name}: relative L2 {e}");
        assert!((sum - 1.0).abs() < 1e-5, "{name}: sum {sum}");
    }
}
