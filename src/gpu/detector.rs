//! `DetectorPipeline`, label `starplate.detector`: runs `shaders/detector.wgsl` with the
//! sensor terms of `shaders/sensor.wgsl` fused in. CPU twins: `model::detector`,
//! `model::sensor`.

use std::sync::Arc;

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::pipeline::{fold_groups, uniform, Binding, GrowBuffer, Stage};
pub use crate::gpu::plan::{extra_words, pair_texture_rows, PAIR_TEXTURE_WIDTH};
use crate::gpu::plan::{BandDetector, SensorPlan};
use crate::gpu::shaders::{self, DetectorVariant};
use crate::model::detector::{background_guide, ladder_guides};
use crate::model::sensor::FixedPattern;
use crate::types::{
    BACKGROUND_CDF_LEN, BACKGROUND_GUIDE_LEN, FLAG_BACKGROUND_CDF, MAX_BACKGROUND_TABLES,
};

/// Invocations per workgroup of the deposit pass (one deposit each).
const WORKGROUP: u32 = 64;

/// Invocations per workgroup of the main pass (`MAIN_WORKGROUP` in `detector.wgsl`): fewer,
/// larger workgroups cost lavapipe less (BENCHMARKS.md).
pub const MAIN_WORKGROUP: u32 = 256;

/// Workgroups of the PTRS, redo and blooming passes (grid-stride loops over their lists).
const PTRS_GROUPS: u32 = 64;

/// A 2-D texture of four 32-bit channels, two pixel pairs a texel, `PAIR_TEXTURE_WIDTH` pairs
/// a row, that grows on demand.
struct PairTexture {
    label: &'static str,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
    texture: Option<(wgpu::Texture, wgpu::TextureView)>,
}

impl PairTexture {
    fn new(label: &'static str, format: wgpu::TextureFormat, usage: wgpu::TextureUsages) -> Self {
        Self {
            label,
            format,
            usage: usage | wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            texture: None,
        }
    }

    /// The texture, at least `rows` rows tall, and whether it was (re)created.
    fn get(&mut self, ctx: &GpuContext, rows: u32) -> (wgpu::Texture, wgpu::TextureView, bool) {
        let fits = self
            .texture
            .as_ref()
            .is_some_and(|(t, _)| t.height() >= rows);
        if !fits {
            let texture = ctx.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(self.label),
                size: wgpu::Extent3d {
                    width: PAIR_TEXTURE_WIDTH / 2,
                    height: rows,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: self.format,
                usage: self.usage,
                view_formats: &[],
            });
            let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
            self.texture = Some((texture, view));
        }
        let (t, v) = self.texture.as_ref().expect("created above");
        (t.clone(), v.clone(), !fits)
    }
}

/// Records copies of `pairs` pixel pairs (8 bytes each, from offset 0 of `buffer`, which holds
/// whole texels: a multiple of 16 bytes) into the rows of `texture`: the whole rows in one
/// copy, the last partial row in another.
fn copy_pairs_to_texture(
    encoder: &mut wgpu::CommandEncoder,
    buffer: &wgpu::Buffer,
    texture: &wgpu::Texture,
    pairs: u32,
) {
    let full = pairs / PAIR_TEXTURE_WIDTH;
    let rest = pairs % PAIR_TEXTURE_WIDTH;
    let row_bytes = 8 * PAIR_TEXTURE_WIDTH;
    let copy = |encoder: &mut wgpu::CommandEncoder, row: u32, width: u32, height: u32| {
        encoder.copy_buffer_to_texture(
            wgpu::TexelCopyBufferInfo {
                buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: u64::from(row) * u64::from(row_bytes),
                    bytes_per_row: Some(row_bytes),
                    rows_per_image: Some(height),
                },
            },
            wgpu::TexelCopyTextureInfo {
                texture,
                mip_level: 0,
                origin: wgpu::Origin3d { x: 0, y: row, z: 0 },
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
        );
    };
    if full > 0 {
        copy(encoder, 0, PAIR_TEXTURE_WIDTH / 2, full);
    }
    if rest > 0 {
        copy(encoder, full, rest.div_ceil(2), 1);
    }
}

/// A band's buffers for [`DetectorPipeline::encode`].
pub struct BandIo<'a> {
    /// The band's star signal, f32 a pixel.
    pub expected_e: &'a wgpu::Buffer,
    /// The band's codes, two u16 a word.
    pub frame_adu: &'a wgpu::Buffer,
    /// The star pass wrote the signal texture itself ([`DetectorPipeline::signal_target`]):
    /// no copy from `expected_e`.
    pub signal_written: bool,
}

/// One variant's entry points.
struct Variant {
    main: Stage,
    ptrs: Stage,
    redo: Stage,
    deposit: Stage,
    bloom: Stage,
}

/// What the detector's sensor words and pattern texture hold: the band of one sensor's fixed
/// pattern (or zero column offsets without sensor terms), so that the next band or frame of
/// the same sensor and size skips the upload.
#[derive(Clone, Debug)]
struct Resident {
    /// The pattern (compared by identity: patterns are cached per sensor), or `None` for zero
    /// column offsets.
    pattern: Option<Arc<FixedPattern>>,
    /// The band's first row (0 without sensor terms).
    row0: u32,
    /// Frame width, px.
    width_px: u32,
    /// The band's pixels.
    band_pixels: u32,
}

impl Resident {
    fn same_as(&self, other: &Resident) -> bool {
        self.row0 == other.row0
            && self.width_px == other.width_px
            && self.band_pixels == other.band_pixels
            && match (&self.pattern, &other.pattern) {
                (Some(a), Some(b)) => Arc::ptr_eq(a, b),
                (None, None) => true,
                _ => false,
            }
    }
}

/// The detector pass: `deposit` (sensor), `main` over every pair, `ptrs` over the pairs it
/// listed, then with blooming `bloom_columns` and `redo`.
pub struct DetectorPipeline {
    /// Compiled on first use, by what they compile in.
    variants: Vec<(DetectorVariant, Variant)>,
    lists: GrowBuffer,
    words: GrowBuffer,
    /// What `words` and the pattern texture hold.
    resident: Option<Resident>,
    cdf: GrowBuffer,
    /// The guide table of the background's table 0 (a uniform block of
    /// [`BACKGROUND_GUIDE_LEN`] u32) or, for the sensor variant, of each table of its ladder
    /// (`ladder_guides`), and the tables it was written for (with whether they are a ladder).
    guide: wgpu::Buffer,
    guide_of: Option<(bool, Vec<f32>)>,
    /// The column offsets as a uniform block ([`shaders::MAX_UNIFORM_COLUMNS`] f32), written
    /// with `words`.
    columns: wgpu::Buffer,
    /// The band's signal, copied from `expected_e` after the deposits (main pass only).
    signal: PairTexture,
    /// The band's pattern words, written with `words` (one row, unread, without a sensor).
    pattern: PairTexture,
}

impl DetectorPipeline {
    /// Prepares the pipeline (the shader variants compile on first use).
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let uniform_usage = wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST;
        let mut p = Self {
            variants: Vec::new(),
            lists: GrowBuffer::new("starplate.detector.lists", usage),
            words: GrowBuffer::new("starplate.detector.sensor_words", usage),
            resident: None,
            cdf: GrowBuffer::new("starplate.detector.bg_cdf", uniform_usage),
            guide: ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("starplate.detector.bg_guide"),
                size: 4 * BACKGROUND_GUIDE_LEN as u64,
                usage: uniform_usage,
                mapped_at_creation: false,
            }),
            guide_of: None,
            columns: ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("starplate.detector.columns"),
                size: 4 * u64::from(shaders::MAX_UNIFORM_COLUMNS),
                usage: uniform_usage,
                mapped_at_creation: false,
            }),
            // A star pass may write the signal itself (`signal_target`); a render pass clears it.
            signal: PairTexture::new(
                "starplate.detector.signal",
                wgpu::TextureFormat::Rgba32Float,
                if ctx.signal_storage {
                    wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::RENDER_ATTACHMENT
                } else {
                    wgpu::TextureUsages::empty()
                },
            ),
            pattern: PairTexture::new(
                "starplate.detector.pattern",
                wgpu::TextureFormat::Rgba32Uint,
                wgpu::TextureUsages::empty(),
            ),
        };
        // The plain variant a frame with a background uses (compiled now so that a shader
        // error shows at once).
        p.variant(
            ctx,
            DetectorVariant {
                background_tables: true,
                ..DetectorVariant::default()
            },
        )?;
        Ok(p)
    }

    fn variant(&mut self, ctx: &GpuContext, key: DetectorVariant) -> Result<&Variant> {
        if let Some(i) = self.variants.iter().position(|(k, _)| *k == key) {
            return Ok(&self.variants[i].1);
        }
        use Binding::*;
        let bindings = [
            Uniform,
            StorageReadWrite,
            StorageReadWrite,
            StorageReadWrite,
            StorageRead,
            Uniform,
            Uniform,
            TextureFloat,
            TextureUint,
            Uniform,
        ];
        let src = shaders::detector(ctx.caps, key);
        // The five entry points compile side by side (a variant is compiled in a frame, the
        // first that needs it; on lavapipe each takes tens of ms of one core).
        let stage = |e: &'static str| Stage::with_entry(ctx, &src, &bindings, e);
        let [main, ptrs, redo, deposit, bloom] = std::thread::scope(|scope| {
            ["main", "ptrs", "redo", "deposit", "bloom_columns"]
                .map(|e| scope.spawn(move || stage(e)))
                .map(|h| h.join().expect("a shader compile thread panicked"))
        });
        let v = Variant {
            main: main?,
            ptrs: ptrs?,
            redo: redo?,
            deposit: deposit?,
            bloom: bloom?,
        };
        self.variants.push((key, v));
        Ok(&self.variants.last().expect("pushed").1)
    }

    /// The signal texture, at least tall enough for `band_pixels`, for a star pass to write
    /// directly (then [`Self::encode`] with `signal_written`), and whether it was (re)created.
    pub fn signal_target(
        &mut self,
        ctx: &GpuContext,
        band_pixels: u32,
    ) -> (wgpu::TextureView, bool) {
        let (_, view, created) = self
            .signal
            .get(ctx, pair_texture_rows(band_pixels.div_ceil(2)));
        (view, created)
    }

    /// Records a clear of the signal texture `view` to zeros (a render pass's clear).
    pub fn clear_signal(encoder: &mut wgpu::CommandEncoder, view: &wgpu::TextureView) {
        encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("starplate.detector.signal_clear"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
    }

    /// Records the pass over one band of the plan: `io.expected_e` (f32 per pixel, the star
    /// signal; changed in place by the sensor terms) → `io.frame_adu` (u16 pairs).
    /// `frame_sensor`: the frame's sensor terms (pattern and deposits), when `band.sensor` has
    /// numbers.
    pub fn encode(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        band: &BandDetector,
        frame_sensor: Option<&SensorPlan>,
        io: BandIo,
    ) -> Result<()> {
        let BandIo {
            expected_e,
            frame_adu,
            signal_written,
        } = io;
        let mut params = band.params;
        let width = params.width_px;
        let n = params.band_pixels;
        debug_assert_eq!(
            band.sensor.is_some(),
            frame_sensor.is_some(),
            "a band's sensor numbers come with the frame's sensor terms (FramePlan)"
        );
        let sensor = band.sensor.as_ref().zip(frame_sensor);
        // sensor_words: column offsets, then the band's pattern and deposits.
        let band_deposits: Vec<u32> = match sensor {
            Some((b, t)) => {
                let px0 = b.row0 * b.width;
                t.deposits
                    .iter()
                    .filter(|&&(p, _)| p >= px0 && p < px0 + n)
                    .flat_map(|&(p, e)| [p - px0, (e as f32).to_bits()])
                    .collect()
            }
            None => Vec::new(),
        };
        // Read as u32 pairs: the offsets and the pattern each padded to a whole pair.
        let head_words = u64::from(width.next_multiple_of(2));
        let pattern_words = if sensor.is_some() {
            u64::from(n.next_multiple_of(2))
        } else {
            0
        };
        let words_len = head_words + pattern_words + band_deposits.len() as u64;
        let (words, grown) = self.words.get_grown(ctx, 4 * words_len);
        let pairs = n.div_ceil(2);
        let pattern_rows = if sensor.is_some() {
            pair_texture_rows(pairs)
        } else {
            1
        };
        let (pattern_tex, pattern_view, pattern_grown) = self.pattern.get(ctx, pattern_rows);
        let want = Resident {
            pattern: sensor.map(|(_, t)| t.pattern.clone()),
            row0: sensor.map_or(0, |(b, _)| b.row0),
            width_px: width,
            band_pixels: n,
        };
        let same = self.resident.as_ref().is_some_and(|r| r.same_as(&want));
        if !same || grown || pattern_grown {
            let mut head: Vec<u32> = match &want.pattern {
                Some(p) => p.column_offset_adu.iter().map(|v| v.to_bits()).collect(),
                None => vec![0; width as usize],
            };
            head.resize(head_words as usize, 0);
            if let Some((b, t)) = sensor {
                let px0 = (b.row0 * b.width) as usize;
                head.extend_from_slice(&t.pattern.packed[px0..px0 + n as usize]);
                head.resize((head_words + pattern_words) as usize, 0);
            }
            ctx.queue
                .write_buffer(&words, 0, bytemuck::cast_slice(&head));
            if width <= shaders::MAX_UNIFORM_COLUMNS {
                ctx.queue.write_buffer(
                    &self.columns,
                    0,
                    bytemuck::cast_slice(&head[..width as usize]),
                );
            }
            if sensor.is_some() {
                // The pattern's words again, as texture rows (padded to whole rows).
                let mut rows = head[head_words as usize..].to_vec();
                rows.resize((2 * PAIR_TEXTURE_WIDTH * pattern_rows) as usize, 0);
                ctx.queue.write_texture(
                    wgpu::TexelCopyTextureInfo {
                        texture: &pattern_tex,
                        mip_level: 0,
                        origin: wgpu::Origin3d::ZERO,
                        aspect: wgpu::TextureAspect::All,
                    },
                    bytemuck::cast_slice(&rows),
                    wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(8 * PAIR_TEXTURE_WIDTH),
                        rows_per_image: Some(pattern_rows),
                    },
                    wgpu::Extent3d {
                        width: PAIR_TEXTURE_WIDTH / 2,
                        height: pattern_rows,
                        depth_or_array_layers: 1,
                    },
                );
            }
            self.resident = Some(want);
        }
        if !band_deposits.is_empty() {
            ctx.queue.write_buffer(
                &words,
                4 * (head_words + pattern_words),
                bytemuck::cast_slice(&band_deposits),
            );
        }
        let blooming = sensor.is_some_and(|(b, _)| b.blooming);
        if sensor.is_some() {
            params.pattern0 = (head_words / 2) as u32;
            params.n_deposits = (band_deposits.len() / 2) as u32;
        }
        let table = &band.tables;
        let cdf = self
            .cdf
            .get(ctx, 4 * (MAX_BACKGROUND_TABLES * BACKGROUND_CDF_LEN) as u64)
            .clone();
        if let Some(t) = &table {
            ctx.queue.write_buffer(&cdf, 0, bytemuck::cast_slice(t));
            params.flags |= FLAG_BACKGROUND_CDF;
            let ladder = band.variant.sensor;
            let of = if ladder {
                &t[..]
            } else {
                &t[..BACKGROUND_CDF_LEN]
            };
            if self
                .guide_of
                .as_ref()
                .is_none_or(|(l, g)| *l != ladder || g[..] != *of)
            {
                let guide = if ladder {
                    ladder_guides(of)
                } else {
                    background_guide(of)
                };
                ctx.queue
                    .write_buffer(&self.guide, 0, bytemuck::cast_slice(&guide));
                self.guide_of = Some((ladder, of.to_vec()));
            }
        }
        // lists: PTRS (1 + pairs), bloom (1 + 3·width), redo (1 + pairs).
        params.bloom0 = 1 + pairs;
        params.redo0 = params.bloom0 + 1 + 3 * width;
        params.redo_cap = if blooming { pairs } else { 0 };
        let list_words = u64::from(params.redo0) + 1 + u64::from(params.redo_cap);
        let lists = self.lists.get(ctx, 4 * list_words).clone();
        encoder.clear_buffer(&lists, 0, Some(4));
        if blooming {
            let b = 4 * u64::from(params.bloom0);
            encoder.clear_buffer(&lists, b, Some(4 * (u64::from(params.redo0) + 1) - b));
        }
        let u = uniform(ctx, "starplate.detector.params", &params);
        let columns = self.columns.clone();
        let guide = self.guide.clone();
        let (signal_tex, signal_view, _) = self.signal.get(ctx, pair_texture_rows(pairs));
        let resources = || {
            let mut r: Vec<wgpu::BindingResource> =
                [&u, expected_e, frame_adu, &lists, &words, &cdf, &columns]
                    .iter()
                    .map(|b| b.as_entire_binding())
                    .collect();
            r.push(wgpu::BindingResource::TextureView(&signal_view));
            r.push(wgpu::BindingResource::TextureView(&pattern_view));
            r.push(guide.as_entire_binding());
            r
        };
        let v = self.variant(ctx, band.variant)?;
        let run = |stage: &Stage, encoder: &mut wgpu::CommandEncoder, groups: [u32; 3]| {
            let bg = stage.bind_resources(ctx, resources());
            stage.dispatch(encoder, &bg, groups);
        };
        if params.n_deposits > 0 {
            run(
                &v.deposit,
                encoder,
                [params.n_deposits.div_ceil(WORKGROUP), 1, 1],
            );
        }
        // Two pairs a main invocation.
        let groups = fold_groups(
            pairs.div_ceil(2 * MAIN_WORKGROUP),
            ctx.limits.max_compute_workgroups_per_dimension,
        );
        if !signal_written {
            copy_pairs_to_texture(encoder, expected_e, &signal_tex, pairs);
        }
        run(&v.main, encoder, groups);
        run(&v.ptrs, encoder, [PTRS_GROUPS, 1, 1]);
        if blooming {
            run(&v.bloom, encoder, [PTRS_GROUPS, 1, 1]);
            run(&v.redo, encoder, [PTRS_GROUPS, 1, 1]);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::detector::background_cdf;
    use crate::model::poisson::poisson_inversion;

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
            let want = poisson_inversion(11.0, u);
            assert_eq!(search(u as f32), want, "u {u}");
        }
        assert!(background_cdf(0.0).is_none());
        assert!(
            background_cdf(40.0).is_none(),
            "the table would not reach 1"
        );
    }
}
