//! `DetectorPipeline`, label `starplate.detector`: runs `shaders/detector.wgsl`.
//! CPU twin: `model::detector`.

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::pipeline::{fold_groups, uniform, Binding, GrowBuffer, Stage};
use crate::gpu::shaders;
use crate::model::detector::background_cdf;
use crate::types::{DetectorParams, BACKGROUND_CDF_LEN, FLAG_BACKGROUND_CDF};

/// Invocations per detector workgroup (one pixel pair each).
const WORKGROUP: u32 = 64;

/// Workgroups of the PTRS pass (a grid-stride loop over the list: 4096 invocations).
const PTRS_GROUPS: u32 = 64;

/// The detector pass: `main` over every pair, then `ptrs` over the pairs it listed.
pub struct DetectorPipeline {
    /// `main` and `ptrs` without, then with, the column terms.
    stages: [(Stage, Stage); 2],
    list: GrowBuffer,
    columns: GrowBuffer,
    /// The column offsets now in `columns` (None: zeros).
    columns_of: Option<std::sync::Arc<crate::model::sensor::FixedPattern>>,
    columns_width: u32,
    cdf: GrowBuffer,
}

impl DetectorPipeline {
    /// Compiles the stage.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let bindings = [
            Uniform,
            StorageRead,
            StorageReadWrite,
            StorageReadWrite,
            StorageRead,
            Uniform,
        ];
        let plain = shaders::detector(ctx.caps, false);
        let columns = shaders::detector(ctx.caps, true);
        let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let uniform_usage = wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST;
        Ok(Self {
            stages: [
                (
                    Stage::new(ctx, &plain, &bindings)?,
                    Stage::with_entry(ctx, &plain, &bindings, "ptrs")?,
                ),
                (
                    Stage::new(ctx, &columns, &bindings)?,
                    Stage::with_entry(ctx, &columns, &bindings, "ptrs")?,
                ),
            ],
            list: GrowBuffer::new("starplate.detector.ptrs", usage),
            columns: GrowBuffer::new("starplate.detector.column_offset_adu", usage),
            columns_of: None,
            columns_width: 0,
            cdf: GrowBuffer::new("starplate.detector.bg_cdf", uniform_usage),
        })
    }

    /// Records the pass over one band: `expected_e` (f32 per pixel) → `frame_adu` (u16 pairs).
    /// `pattern`: the fixed pattern whose column offsets apply (None: none).
    pub fn encode(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        params: &DetectorParams,
        pattern: Option<&std::sync::Arc<crate::model::sensor::FixedPattern>>,
        expected_e: &wgpu::Buffer,
        frame_adu: &wgpu::Buffer,
    ) {
        let width = params.width_px;
        let columns = self.columns.get(ctx, 4 * u64::from(width)).clone();
        let same = match (pattern, &self.columns_of) {
            (Some(a), Some(b)) => std::sync::Arc::ptr_eq(a, b),
            (None, None) => self.columns_width >= width,
            _ => false,
        };
        if !same || self.columns_width < width {
            let zeros = vec![0f32; width as usize];
            let v = pattern.map_or(&zeros[..], |p| &p.column_offset_adu[..]);
            ctx.queue.write_buffer(&columns, 0, bytemuck::cast_slice(v));
            self.columns_of = pattern.cloned();
            self.columns_width = width;
        }
        let mut params = *params;
        let table = background_cdf(f64::from(params.background_e));
        let cdf = self.cdf.get(ctx, 4 * BACKGROUND_CDF_LEN as u64).clone();
        if let Some(t) = &table {
            ctx.queue.write_buffer(&cdf, 0, bytemuck::cast_slice(t));
            params.flags |= FLAG_BACKGROUND_CDF;
        }
        let u = uniform(ctx, "starplate.detector.params", &params);
        let pairs = params.band_pixels.div_ceil(2);
        let list = self.list.get(ctx, 4 * (u64::from(pairs) + 1)).clone();
        encoder.clear_buffer(&list, 0, Some(4));
        let buffers = [&u, expected_e, frame_adu, &list, &columns, &cdf];
        let with_columns = pattern.is_some() || params.adc_inl_adu != 0.0;
        let (stage, ptrs) = &self.stages[usize::from(with_columns)];
        let bg = stage.bind(ctx, &buffers);
        let groups = fold_groups(
            pairs.div_ceil(WORKGROUP),
            ctx.limits.max_compute_workgroups_per_dimension,
        );
        stage.dispatch(encoder, &bg, groups);
        let bg = ptrs.bind(ctx, &buffers);
        ptrs.dispatch(encoder, &bg, [PTRS_GROUPS, 1, 1]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn background_table_is_the_poisson_cdf_and_searches_like_the_loop() {
        let t = background_cdf(11.0).unwrap();
        assert_eq!(t.len(), BACKGROUND_CDF_LEN);
        assert!((f64::from(t[0]) - (-11f64).exp()).abs() < 1e-9);
        assert_eq!(t[BACKGROUND_CDF_LEN - 1], 2.0);
        // The shader's lower-bound search, mirrored: the count of entries below u equals the
        // CPU twin's sequential inversion (f64) except within f32 rounding of a CDF value.
        let search = |u: f32| t.iter().filter(|&&c| u > c).count() as f64;
        for i in 1..1000 {
            let u = i as f64 / 1000.0 + 1.3e-4;
            let want = crate::model::detector::poisson_inversion(11.0, u);
            assert_eq!(search(u as f32), want, "u {u}");
        }
        assert!(background_cdf(0.0).is_none());
        assert!(
            background_cdf(40.0).is_none(),
            "the table would not reach 1"
        );
    }
}
