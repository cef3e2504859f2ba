//! `GpuPsf`, labels `starplate.fft` and `starplate.psf`: builds polychromatic PSFs (an atlas
//! of field nodes) on the GPU — pupil fields, a 2-D FFT (rows, then columns), and the
//! weighted sum of |F|² — from `shaders/psf.wgsl` and `shaders/fft.wgsl`. CPU twin:
//! `optics::psf::polychromatic_view` (f64, rustfft).

use rustfft::num_complex::Complex64;

use crate::error::{Error, Result};
use crate::gpu::context::GpuContext;
use crate::gpu::pipeline;
use crate::gpu::pipeline::{read_back, uniform, Binding, Stage};
use crate::gpu::shaders;
use crate::optics::psf::{Band, Grid, System};
use crate::optics::pupil::{self, PupilWavefront};
use crate::optics::zernike::{Term, Wavefront};
use crate::types::{FftParams, PsfJob, PsfParams, PsfTerm};

/// Colours one accumulation sums at most (`psf.wgsl`'s `MAX_COLOURS`; the configuration allows
/// 1–15 `[optics.atlas] colour_temperatures_k` and the reference spectrum).
pub const MAX_COLOURS: usize = 16;

/// Builds the GPU FFT and PSF stages for one grid size.
pub struct GpuPsf {
    n: u32,
    per_line: bool,
    fft: Stage,
    pupil: Stage,
    accumulate: Stage,
    twiddles: wgpu::Buffer,
}

const STORAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

fn storage_init(ctx: &GpuContext, label: &str, bytes: &[u8]) -> wgpu::Buffer {
    // A binding is never empty: pad to 256 bytes.
    let mut v = bytes.to_vec();
    v.resize(bytes.len().max(256), 0);
    pipeline::buffer_init(ctx, label, STORAGE, &v)
}

fn gpu_err(message: String) -> Error {
    Error::Gpu { frame: 0, message }
}

/// Packs `w`'s terms (amplitudes folded in) for the shader.
fn pack_terms(w: &Wavefront, out: &mut Vec<PsfTerm>) -> Result<(u32, u32)> {
    let first = out.len() as u32;
    for (t, a) in w.compiled() {
        let Term { m, radial, .. } = &t;
        if radial.len() > 8 {
            return Err(Error::Invalid {
                key: "optics.collimator.wavefront".into(),
                message: format!("Z{} has more than 8 radial coefficients for the GPU", t.j),
            });
        }
        let mut c = [0f32; 8];
        for (k, v) in radial.iter().enumerate() {
            c[k] = (a * v) as f32;
        }
        out.push(PsfTerm {
            m: *m,
            count: radial.len() as u32,
            pad: [0; 2],
            c,
        });
    }
    Ok((first, out.len() as u32 - first))
}

impl GpuPsf {
    /// Compiles the stages for n × n grids (n a power of two, 64…1024).
    pub fn new(ctx: &GpuContext, n: usize) -> Result<Self> {
        // CPU adapters (lavapipe) pay more for the barriers than for a line's butterflies, up
        // to 256 points: beyond, LLVM takes minutes to compile the private array.
        let per_line = ctx.info.device_type == wgpu::DeviceType::Cpu && n <= 256;
        Self::with_schedule(ctx, n, per_line)
    }

    /// [`Self::new`] with the FFT's schedule chosen: `per_line` runs the `line` entry (one
    /// invocation per line), else `main` (one workgroup per line). Both compute the same.
    pub fn with_schedule(ctx: &GpuContext, n: usize, per_line: bool) -> Result<Self> {
        let n32 = n as u32;
        if !shaders::FFT_SIZES.contains(&n32) {
            return Err(Error::Invalid {
                key: "optics.psf.grid_n".into(),
                message: format!("the GPU FFT takes {:?}, not {n}", shaders::FFT_SIZES),
            });
        }
        use Binding::*;
        let entry = if per_line { "line" } else { "main" };
        let fft = Stage::with_entry(
            ctx,
            &shaders::fft(n32),
            &[Uniform, StorageRead, StorageReadWrite],
            entry,
        )?;
        let psf_bindings = [
            Uniform,
            StorageRead,
            StorageRead,
            StorageReadWrite,
            StorageReadWrite,
        ];
        let src = shaders::psf();
        let pupil = Stage::with_entry(ctx, &src, &psf_bindings, "pupil")?;
        let accumulate = Stage::with_entry(ctx, &src, &psf_bindings, "accumulate")?;
        let tw: Vec<[f32; 2]> = (0..n / 2)
            .map(|k| {
                let a = -std::f64::consts::TAU * k as f64 / n as f64;
                [a.cos() as f32, a.sin() as f32]
            })
            .collect();
        let twiddles = storage_init(ctx, "starplate.fft.twiddles", bytemuck::cast_slice(&tw));
        Ok(Self {
            n: n32,
            per_line,
            fft,
            pupil,
            accumulate,
            twiddles,
        })
    }

    fn record_fft2(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        data: &wgpu::Buffer,
        arrays: u32,
        box_lo: u32,
    ) {
        let n = self.n;
        // Rows outside the pupils' square are zero and stay zero: the row pass skips them.
        for (stride, line_step, first_line) in [(1, n, box_lo), (n, 1, 0)] {
            let u = uniform(
                ctx,
                "starplate.fft.params",
                &FftParams {
                    stride,
                    line_step,
                    array_step: n * n,
                    n,
                    first_line,
                    pad: [0; 3],
                },
            );
            let bg = self.fft.bind(ctx, &[&u, &self.twiddles, data]);
            let count = n - 2 * first_line;
            let lines = if self.per_line {
                count.div_ceil(64)
            } else {
                count
            };
            self.fft.dispatch(encoder, &bg, [lines, arrays, 1]);
        }
    }

    /// Forward 2-D FFTs of `arrays` n × n row-major complex arrays (the GPU twin of
    /// `optics::psf::fft2`, in f32).
    pub fn fft2(
        &self,
        ctx: &GpuContext,
        input: &[Complex64],
        arrays: usize,
    ) -> Result<Vec<Complex64>> {
        let nn = (self.n * self.n) as usize;
        assert_eq!(input.len(), nn * arrays);
        let host: Vec<[f32; 2]> = input.iter().map(|z| [z.re as f32, z.im as f32]).collect();
        let data = storage_init(ctx, "starplate.fft.data", bytemuck::cast_slice(&host));
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        self.record_fft2(ctx, &mut enc, &data, arrays as u32, 0);
        let bytes = (host.len() * 8) as u64;
        let out = self.read(ctx, enc, &data, bytes)?;
        let v: &[[f32; 2]] = bytemuck::cast_slice(&out);
        Ok(v.iter()
            .map(|z| Complex64::new(f64::from(z[0]), f64::from(z[1])))
            .collect())
    }

    fn read(
        &self,
        ctx: &GpuContext,
        mut enc: wgpu::CommandEncoder,
        src: &wgpu::Buffer,
        bytes: u64,
    ) -> Result<Vec<u8>> {
        let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("starplate.psf.readback"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        enc.copy_buffer_to_buffer(src, 0, &staging, 0, bytes);
        let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
        ctx.queue.submit([enc.finish()]);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_err(e.to_string()));
        }
        let mut out = vec![0u8; bytes as usize];
        read_back(ctx, &staging, bytes, &mut out)?;
        Ok(out)
    }

    /// The polychromatic PSF of each of `views` on `grid` (unit sum each; f32), as
    /// `optics::psf::polychromatic_view` computes it in f64.
    pub fn polychromatic(
        &self,
        ctx: &GpuContext,
        system: &System,
        views: &[PupilWavefront],
        bands: &[Band],
        grid: Grid,
    ) -> Result<Vec<Vec<f32>>> {
        let weights: Vec<f64> = bands.iter().map(|b| b.weight).collect();
        self.polychromatic_colours(ctx, system, views, bands, &[weights], grid)
    }

    /// The polychromatic PSFs of each of `views` in each colour (a colour: one weight a band),
    /// view-major (view v's colour c at v·colours + c), as
    /// `optics::psf::polychromatic_colours` computes them in f64. Each band's pupil is
    /// transformed once a view, and one pass adds each band's |FFT|² to every colour's sum.
    pub fn polychromatic_colours(
        &self,
        ctx: &GpuContext,
        system: &System,
        views: &[PupilWavefront],
        bands: &[Band],
        colours: &[Vec<f64>],
        grid: Grid,
    ) -> Result<Vec<Vec<f32>>> {
        if grid.n != self.n as usize {
            return Err(Error::Invalid {
                key: "optics.psf.grid_n".into(),
                message: format!("the stages were built for {}, not {}", self.n, grid.n),
            });
        }
        for b in bands {
            grid.check(system, b.wavelength_nm)?;
        }
        let n = grid.n;
        let nn = n * n;
        let nb = bands.len();
        let kc = colours.len();
        let r = system.aperture.radius_mm();
        // Σ|A|² per band (it depends on the sampling only), in f64 as the CPU twin has it.
        let energies: Vec<f64> = bands
            .iter()
            .map(|b| {
                let step = grid.pupil_step_mm(system, b.wavelength_nm);
                pupil::sample(&system.aperture, &Wavefront::default(), 1.0, n, step).energy
            })
            .collect();
        let mut terms = Vec::new();
        let mut jobs = Vec::new();
        // Per view, one run of `nb` jobs a colour (the same pupils, the colour's gains): the
        // pupil and FFT passes read the first run, each colour's accumulation its own.
        for v in views {
            let (own_first, own_count) = pack_terms(&v.own, &mut terms)?;
            let (outer_first, outer_count) = pack_terms(&v.outer, &mut terms)?;
            for w in colours {
                let total: f64 = w.iter().sum();
                for ((b, e), wb) in bands.iter().zip(&energies).zip(w) {
                    jobs.push(PsfJob {
                        scale: (system.reference_wavelength_nm / b.wavelength_nm) as f32,
                        step: (grid.pupil_step_mm(system, b.wavelength_nm) / r) as f32,
                        gain: (wb / (total * nn as f64 * e)) as f32,
                        sub_scale: v.sub_scale as f32,
                        sub_offset: [v.sub_offset[0] as f32, v.sub_offset[1] as f32],
                        own_first,
                        own_count,
                        outer_first,
                        outer_count,
                        pad: [0; 2],
                    });
                }
            }
        }
        let a = &system.aperture;
        let terms_buf = storage_init(ctx, "starplate.psf.terms", bytemuck::cast_slice(&terms));
        let jobs_buf = storage_init(ctx, "starplate.psf.jobs", bytemuck::cast_slice(&jobs));
        let field = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("starplate.psf.field"),
            size: nb as u64 * nn as u64 * 8,
            usage: STORAGE,
            mapped_at_creation: false,
        });
        let atlas_bytes = (views.len() * kc * nn * 4) as u64;
        let atlas = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("starplate.psf.atlas"),
            size: atlas_bytes.max(256),
            usage: STORAGE,
            mapped_at_creation: false,
        });
        // The square around the centre that holds every band's pupil (the shortest
        // wavelength's is the widest: its samples are the finest), with a sample to spare.
        let min_step = jobs.iter().map(|j| j.step).fold(f32::INFINITY, f32::min);
        let half_box = ((1.0 / min_step).ceil() as u32 + 2).min(n as u32 / 2);
        let box_lo = n as u32 / 2 - half_box;
        let box_side = n as u32 - 2 * box_lo;
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        let groups = (n as u32).div_ceil(16);
        let box_groups = box_side.div_ceil(16);
        if kc == 0 || kc > MAX_COLOURS {
            return Err(Error::Invalid {
                key: "optics.atlas.colour_temperatures_k".into(),
                message: format!("{kc} colours: the atlas sums 1…{MAX_COLOURS}"),
            });
        }
        let params_of = |job_base: usize, out_slot: usize| {
            uniform(
                ctx,
                "starplate.psf.params",
                &PsfParams {
                    n: n as u32,
                    job_base: job_base as u32,
                    job_count: nb as u32,
                    spider_count: if a.spider_width_mm > 0.0 {
                        a.spider_count
                    } else {
                        0
                    },
                    obscuration: a.obscuration_ratio as f32,
                    spider_half_width: (0.5 * a.spider_width_mm / r) as f32,
                    spider_angle: a.spider_angle_deg.to_radians() as f32,
                    out_slot: out_slot as u32,
                    box_lo,
                    colour_count: kc as u32,
                    pad: [0; 2],
                },
            )
        };
        for slot in 0..views.len() {
            let first = slot * kc;
            let params = params_of(first * nb, first);
            let bg = self
                .pupil
                .bind(ctx, &[&params, &jobs_buf, &terms_buf, &field, &atlas]);
            enc.clear_buffer(&field, 0, None);
            let z = nb as u32;
            self.pupil
                .dispatch(&mut enc, &bg, [box_groups, box_groups, z]);
            self.record_fft2(ctx, &mut enc, &field, z, box_lo);
            self.accumulate.dispatch(&mut enc, &bg, [groups, groups, 1]);
        }
        let out = self.read(ctx, enc, &atlas, atlas_bytes)?;
        let all: &[f32] = bytemuck::cast_slice(&out);
        Ok(all.chunks(nn).map(<[f32]>::to_vec).collect())
    }
}
