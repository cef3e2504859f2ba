//! `SensorPipeline`, label `starplate.sensor`: runs `shaders/sensor.wgsl`.
//! CPU twin: `model::sensor::apply`.

use std::sync::Arc;

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::pipeline::{uniform, Binding, GrowBuffer, Stage};
use crate::gpu::shaders;
use crate::model::sensor::{FixedPattern, SensorBand};
use crate::types::{SensorParams, FLAG_BLOOMING};

/// Invocations per workgroup (one column each).
const WORKGROUP: u32 = 64;

/// The sensor pass, with the fixed pattern of the band it last uploaded kept on the device.
pub struct SensorPipeline {
    stage: Stage,
    pattern: GrowBuffer,
    cosmic: GrowBuffer,
    /// (pattern, first row) of the resident band.
    resident: Option<(Arc<FixedPattern>, u32)>,
}

impl SensorPipeline {
    /// Compiles the stage.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        Ok(Self {
            stage: Stage::new(
                ctx,
                &shaders::sensor(),
                &[Uniform, StorageReadWrite, StorageRead, StorageRead],
            )?,
            pattern: GrowBuffer::new("starplate.sensor.pattern", usage),
            cosmic: GrowBuffer::new("starplate.sensor.cosmic", usage),
            resident: None,
        })
    }

    /// Records the pass over band `b` of `signal` (in place). `deposits`: the frame's
    /// cosmic-ray charge per pixel (global index, sorted by column then row).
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
        let band_bytes = (w * rows * 4) as u64;
        let buf = self.pattern.get(ctx, band_bytes).clone();
        let fresh = self
            .resident
            .as_ref()
            .is_none_or(|(p, r)| !Arc::ptr_eq(p, pattern) || *r != b.row0);
        if fresh {
            ctx.queue.write_buffer(
                &buf,
                0,
                bytemuck::cast_slice(&pattern.packed[px0..px0 + w * rows]),
            );
            self.resident = Some((pattern.clone(), b.row0));
        }
        // Column offsets, then (row in band, e⁻ as f32 bits) pairs in column order.
        let (lo, hi) = (b.row0, b.row0 + b.rows);
        let mut counts = vec![0u32; w + 1];
        let mut pairs: Vec<u32> = Vec::new();
        for &(p, e) in deposits {
            let (x, y) = (p % b.width, p / b.width);
            if y >= lo && y < hi {
                counts[x as usize + 1] += 1;
                pairs.extend([y - lo, (e as f32).to_bits()]);
            }
        }
        for c in 0..w {
            counts[c + 1] += counts[c];
        }
        counts.extend(pairs);
        let cosmic = self.cosmic.get(ctx, (counts.len() * 4) as u64).clone();
        ctx.queue
            .write_buffer(&cosmic, 0, bytemuck::cast_slice(&counts));
        let params = SensorParams {
            width_px: b.width,
            band_rows: b.rows,
            flags: if b.blooming { FLAG_BLOOMING } else { 0 },
            _pad: 0,
            sky_e: b.sky_e as f32,
            dark_e: b.dark_e as f32,
            base_e: b.base_e as f32,
            full_well_e: b.full_well_e as f32,
        };
        let u = uniform(ctx, "starplate.sensor.params", &params);
        let bg = self.stage.bind(ctx, &[&u, signal, &buf, &cosmic]);
        self.stage
            .dispatch(encoder, &bg, [b.width.div_ceil(WORKGROUP), 1, 1]);
    }
}
