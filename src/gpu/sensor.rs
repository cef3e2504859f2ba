//! `SensorPipeline`, label `starplate.sensor`: runs `shaders/sensor.wgsl`.
//! CPU twin: `model::sensor::apply`.

use std::sync::Arc;

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::pipeline::{fold_groups, uniform, Binding, GrowBuffer, Stage};
use crate::gpu::shaders;
use crate::model::sensor::{FixedPattern, SensorBand};
use crate::types::{SensorParams, FLAG_BLOOMING};

/// Invocations per workgroup (every entry point).
const WORKGROUP: u32 = 64;
/// Pixels per invocation of `response` (`RESPONSE_PIXELS` in the shader).
const RESPONSE_PIXELS: u32 = 16;
/// Workgroups of the blooming walk (a grid-stride over the listed columns).
const BLOOM_GROUPS: u32 = 16;

/// The sensor pass, with the fixed pattern of the band it last uploaded kept on the device.
pub struct SensorPipeline {
    response: Stage,
    deposit: Stage,
    bloom: Stage,
    pattern: GrowBuffer,
    cosmic: GrowBuffer,
    list: GrowBuffer,
    /// (pattern, first row) of the resident band.
    resident: Option<(Arc<FixedPattern>, u32)>,
}

impl SensorPipeline {
    /// Compiles the three entry points.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let layout = [
            Uniform,
            StorageReadWrite,
            StorageRead,
            StorageRead,
            StorageReadWrite,
        ];
        let src = shaders::sensor();
        Ok(Self {
            response: Stage::with_entry(ctx, &src, &layout, "response")?,
            deposit: Stage::with_entry(ctx, &src, &layout, "deposit")?,
            bloom: Stage::with_entry(ctx, &src, &layout, "bloom_columns")?,
            pattern: GrowBuffer::new("starplate.sensor.pattern", usage),
            cosmic: GrowBuffer::new("starplate.sensor.cosmic", usage),
            list: GrowBuffer::new("starplate.sensor.bloom_list", usage),
            resident: None,
        })
    }

    /// Records the pass over band `b` of `signal` (in place). `deposits`: the frame's
    /// cosmic-ray charge per pixel (global index, each pixel once).
    pub fn encode(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        b: &SensorBand,
        pattern: &Arc<FixedPattern>,
        deposits: &[(u32, f64)],
        signal: &wgpu::Buffer,
    ) {
        let (w, rows) = (b.width as usize, b.rows as usize);
        let px0 = b.row0 as usize * w;
        let band_pixels = w * rows;
        let buf = self.pattern.get(ctx, (band_pixels * 4) as u64).clone();
        let fresh = self
            .resident
            .as_ref()
            .is_none_or(|(p, r)| !Arc::ptr_eq(p, pattern) || *r != b.row0);
        if fresh {
            ctx.queue.write_buffer(
                &buf,
                0,
                bytemuck::cast_slice(&pattern.packed[px0..px0 + band_pixels]),
            );
            self.resident = Some((pattern.clone(), b.row0));
        }
        // (band pixel, e⁻ as f32 bits) of the band's deposits.
        let pairs: Vec<u32> = deposits
            .iter()
            .filter(|&&(p, _)| (p as usize) >= px0 && (p as usize) < px0 + band_pixels)
            .flat_map(|&(p, e)| [p - px0 as u32, (e as f32).to_bits()])
            .collect();
        let cosmic = self.cosmic.get(ctx, (pairs.len() * 4) as u64).clone();
        if !pairs.is_empty() {
            ctx.queue
                .write_buffer(&cosmic, 0, bytemuck::cast_slice(&pairs));
        }
        let n_deposits = (pairs.len() / 2) as u32;
        let list_bytes = 4 * (1 + 3 * w as u64);
        let list = self.list.get(ctx, list_bytes).clone();
        if b.blooming {
            encoder.clear_buffer(&list, 0, Some(list_bytes));
        }
        let params = SensorParams {
            width_px: b.width,
            band_rows: b.rows,
            flags: if b.blooming { FLAG_BLOOMING } else { 0 },
            n_deposits,
            sky_e: b.sky_e as f32,
            dark_e: b.dark_e as f32,
            base_e: b.base_e as f32,
            full_well_e: b.full_well_e as f32,
        };
        let u = uniform(ctx, "starplate.sensor.params", &params);
        let buffers = [&u, signal, &buf, &cosmic, &list];
        let bg = self.response.bind(ctx, &buffers);
        let groups = fold_groups(
            (band_pixels as u32).div_ceil(WORKGROUP * RESPONSE_PIXELS),
            ctx.limits.max_compute_workgroups_per_dimension,
        );
        self.response.dispatch(encoder, &bg, groups);
        if n_deposits > 0 {
            let bg = self.deposit.bind(ctx, &buffers);
            self.deposit
                .dispatch(encoder, &bg, [n_deposits.div_ceil(WORKGROUP), 1, 1]);
        }
        if b.blooming {
            let bg = self.bloom.bind(ctx, &buffers);
            self.bloom.dispatch(encoder, &bg, [BLOOM_GROUPS, 1, 1]);
        }
    }
}
