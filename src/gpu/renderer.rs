//! `GpuRenderer`: a frame through the star and detector passes, band by band.
//!
//! A frame taller than one storage binding allows is cut into bands of whole tile rows; each
//! band runs star pass → detector pass → readback into its slice of the host frame. Pipelines
//! are built once and buffers reused across frames of one size.

use std::time::Instant;

use crate::error::{Error, Result};
use crate::frame::{FrameSpec, RenderOptions, RenderedFrame, StageTimings};
use crate::gpu::context::GpuContext;
use crate::gpu::detector::{extra_words, DetectorPipeline, SensorTerms};
use crate::gpu::pipeline::{read_back, GrowBuffer};
use crate::gpu::star::{StarBuffers, StarPipeline};
use crate::gpu::star_atlas::{self, AtlasParams, StarAtlasPipeline};
use crate::model::sensor::{self, SensorBand};
use crate::model::star::to_gpu;
use crate::tiling::{bin_stars, chunk_stars, TileBins};
use crate::types::{DetectorParams, GpuStar, StarParams, TILE_PX};

/// Renders frames on one GPU device.
pub struct GpuRenderer {
    /// The device.
    pub ctx: GpuContext,
    star: StarPipeline,
    star_atlas: Option<StarAtlasPipeline>,
    detector: DetectorPipeline,
    stars: GrowBuffer,
    tile_offsets: GrowBuffer,
    tile_stars: GrowBuffer,
    expected: GrowBuffer,
    frame: GrowBuffer,
    readback_frame: GrowBuffer,
    readback_expected: GrowBuffer,
    max_band_bytes: u64,
    /// Fault injection: the next frame submits one invalid command (tests).
    inject_validation_error: bool,
}

/// Where the band from `row0` ends: `row0 + rows_per_band` (or the frame's end), moved up by
/// whole tile rows to an edge that `allowed` permits (every edge without it). No such edge:
/// an error naming the blooming.
fn band_end(row0: u32, rows_per_band: u32, h: u32, allowed: Option<&[bool]>) -> Result<u32> {
    let mut end = (row0 + rows_per_band).min(h);
    let Some(ok) = allowed else {
        return Ok(end);
    };
    while end < h && !ok[end as usize] {
        end -= TILE_PX.min(end - row0);
        if end == row0 {
            return Err(Error::Invalid {
                key: "defects.blooming".into(),
                message: format!(
                    "the frame needs bands of at most {rows_per_band} rows (one binding), and a bloom may cross every band edge in rows {row0}..{}: render it narrower, or with fewer saturating stars",
                    (row0 + rows_per_band).min(h)
                ),
            });
        }
    }
    Ok(end)
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl GpuRenderer {
    /// Builds the pipelines on `ctx`.
    pub fn new(ctx: GpuContext) -> Result<Self> {
        use wgpu::BufferUsages as U;
        let star = StarPipeline::new(&ctx)?;
        let detector = DetectorPipeline::new(&ctx)?;
        let max_band_bytes = ctx
            .limits
            .max_storage_buffer_binding_size
            .min(ctx.limits.max_buffer_size);
        Ok(Self {
            ctx,
            star,
            star_atlas: None,
            detector,
            stars: GrowBuffer::new("starplate.star.stars", U::STORAGE | U::COPY_DST),
            tile_offsets: GrowBuffer::new("starplate.star.tile_offsets", U::STORAGE | U::COPY_DST),
            tile_stars: GrowBuffer::new("starplate.star.tile_stars", U::STORAGE | U::COPY_DST),
            expected: GrowBuffer::new(
                "starplate.expected_e",
                U::STORAGE | U::COPY_SRC | U::COPY_DST,
            ),
            frame: GrowBuffer::new(
                "starplate.frame_adu",
                U::STORAGE | U::COPY_SRC | U::COPY_DST,
            ),
            readback_frame: GrowBuffer::new("starplate.readback.frame", U::MAP_READ | U::COPY_DST),
            readback_expected: GrowBuffer::new(
                "starplate.readback.expected",
                U::MAP_READ | U::COPY_DST,
            ),
            max_band_bytes,
            inject_validation_error: false,
        })
    }

    /// Makes the next frame submit one invalid command (a copy past a buffer's end) inside
    /// its error scopes: the fault-injection tests' validation error.
    pub fn inject_validation_error(&mut self) {
        self.inject_validation_error = true;
    }

    fn submit_invalid_copy(&self) {
        let b = |label: &str, size: u64| {
            self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let (src, dst) = (b("starplate.fault.src", 256), b("starplate.fault.dst", 256));
        let mut e = self.encoder("starplate.fault");
        e.copy_buffer_to_buffer(&src, 0, &dst, 0, 512);
        self.ctx.queue.submit([e.finish()]);
    }

    /// Caps the bytes of one band's f32 image below the device limit (tests use this to force
    /// band and chunk splitting on small frames). Returns the effective cap.
    pub fn set_max_band_bytes(&mut self, bytes: u64) -> u64 {
        let device_max = self
            .ctx
            .limits
            .max_storage_buffer_binding_size
            .min(self.ctx.limits.max_buffer_size);
        self.max_band_bytes = bytes.clamp(1024, device_max);
        self.max_band_bytes
    }

    /// Rows per band for a frame of `width` × `height`: whole tile rows whose f32 image fits
    /// one binding, whose tile rows fit one dispatch dimension and whose pixel pairs fit the
    /// detector's pair textures.
    pub fn band_rows(&self, width: u32, height: u32) -> u32 {
        self.band_rows_with(width, height, extra_words(width, 0))
    }

    /// [`Self::band_rows`] leaving room in each binding for `extra` words beside the
    /// per-pixel ones (the detector's lists and sensor words).
    fn band_rows_with(&self, width: u32, height: u32, extra: u64) -> u32 {
        let room = self.max_band_bytes.saturating_sub(4 * extra);
        let by_bytes = (room / (4 * u64::from(width))) as u32;
        let by_dispatch = self
            .ctx
            .limits
            .max_compute_workgroups_per_dimension
            .saturating_mul(TILE_PX);
        // The detector's pair textures: PAIR_TEXTURE_WIDTH pairs a row.
        let by_texture = (2
            * u64::from(crate::gpu::detector::PAIR_TEXTURE_WIDTH)
            * u64::from(self.ctx.limits.max_texture_dimension_2d)
            / u64::from(width))
        .min(u64::from(u32::MAX)) as u32;
        let rows = (by_bytes.min(by_dispatch).min(by_texture) / TILE_PX * TILE_PX).max(TILE_PX);
        rows.min(height.next_multiple_of(TILE_PX))
    }

    /// Entries of one tile-list chunk that fit a binding.
    fn max_entries(&self) -> u64 {
        self.max_band_bytes / 4
    }

    fn upload_chunk(&mut self, stars: &[GpuStar], bins: &TileBins) {
        let q = &self.ctx.queue;
        let b = self
            .stars
            .get(&self.ctx, std::mem::size_of_val(stars) as u64);
        q.write_buffer(b, 0, bytemuck::cast_slice(stars));
        // The CSR offsets, then the active tiles (`StarParams::active_at`).
        let words = bins.offsets.len() + bins.active.len();
        let b = self.tile_offsets.get(&self.ctx, (words * 4) as u64);
        q.write_buffer(b, 0, bytemuck::cast_slice(&bins.offsets));
        if !bins.active.is_empty() {
            q.write_buffer(
                b,
                (bins.offsets.len() * 4) as u64,
                bytemuck::cast_slice(&bins.active),
            );
        }
        let b = self
            .tile_stars
            .get(&self.ctx, (bins.entries.len() * 4) as u64);
        q.write_buffer(b, 0, bytemuck::cast_slice(&bins.entries));
    }

    fn submit_wait(&self, encoder: wgpu::CommandEncoder) -> Result<()> {
        self.ctx.queue.submit([encoder.finish()]);
        self.ctx.wait()
    }

    fn encoder(&self, label: &str) -> wgpu::CommandEncoder {
        self.ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) })
    }

    /// Renders one frame.
    pub fn render(&mut self, spec: &FrameSpec, opts: &RenderOptions) -> Result<RenderedFrame> {
        spec.check()?;
        let fault = |message: String| Error::Gpu {
            frame: spec.frame,
            message,
        };
        if let Some(m) = self.ctx.fault() {
            return Err(fault(m));
        }
        let scope_oom = self
            .ctx
            .device
            .push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let scope_val = self
            .ctx
            .device
            .push_error_scope(wgpu::ErrorFilter::Validation);
        if std::mem::take(&mut self.inject_validation_error) {
            self.submit_invalid_copy();
        }
        let result = self.render_inner(spec, opts);
        let val = pollster::block_on(scope_val.pop());
        let oom = pollster::block_on(scope_oom.pop());
        // A loss during the frame: its reason first (the scopes then hold its aftermath,
        // "invalid buffer" and the like).
        if let Some(m) = self.ctx.fault() {
            return Err(fault(m));
        }
        if let Some(e) = val.or(oom) {
            return Err(fault(e.to_string()));
        }
        result.map_err(|e| match e {
            Error::Gpu { message, .. } => Error::Gpu {
                frame: spec.frame,
                message,
            },
            other => other,
        })
    }

    fn render_inner(&mut self, spec: &FrameSpec, opts: &RenderOptions) -> Result<RenderedFrame> {
        let (w, h) = (spec.width_px, spec.height_px);
        let mut t = StageTimings::default();
        let t0 = Instant::now();
        // Through the atlas: the stars, their tile lists and the table, uploaded once a frame.
        let atlas_pass = match spec.psf_atlas {
            Some(atlas) => {
                if self.star_atlas.is_none() {
                    self.star_atlas = Some(StarAtlasPipeline::new(&self.ctx)?);
                }
                let pipe = self.star_atlas.as_mut().expect("compiled above");
                let table = pipe.table(&self.ctx, atlas)?;
                let prepared = star_atlas::prepare(atlas, spec.stars, w, h, self.max_band_bytes)?;
                // One chunk (the usual case) is uploaded and stamped once for every band.
                let uploaded = (prepared.len() == 1).then(|| pipe.upload(&self.ctx, &prepared[0]));
                let params = AtlasParams {
                    width_px: w,
                    height_px: h,
                    tiles_x: w.div_ceil(TILE_PX),
                    nodes_x: atlas.nodes[0] as u32,
                    side: atlas.side as u32,
                    oversample: atlas.oversample as f32,
                    origin_px: atlas.origin_px as f32,
                    ..AtlasParams::default()
                };
                Some((params, prepared, uploaded, table))
            }
            None => None,
        };
        let gstars: Vec<GpuStar> = if atlas_pass.is_some() {
            Vec::new()
        } else {
            spec.stars.iter().filter_map(|s| to_gpu(s, w, h)).collect()
        };
        let chunks = if atlas_pass.is_some() {
            Vec::new()
        } else {
            chunk_stars(&gstars, self.max_entries())
        };
        let bins: Vec<TileBins> = chunks
            .iter()
            .map(|c| bin_stars(&gstars[c.clone()], w, h))
            .collect();
        if chunks.len() == 1 {
            self.upload_chunk(&gstars[chunks[0].clone()], &bins[0]);
        }
        t.star_pass_ms += ms_since(t0);

        // The sensor's fixed pattern (generated once per sensor, cached) and this frame's hits.
        let det = &spec.detector;
        let defects = &det.defects;
        let pattern = defects
            .has_sensor_pass()
            .then(|| sensor::fixed_pattern(defects, w, h));
        let cosmic_rays = if defects.has_sensor_pass() {
            sensor::cosmic_rays(defects, w, h, spec.seed, spec.frame)
        } else {
            Vec::new()
        };
        let deposits = sensor::deposits(&cosmic_rays, w, h);
        t.detector_pass_ms += ms_since(t0) - t.star_pass_ms;

        let rows_per_band = self.band_rows_with(w, h, extra_words(w, deposits.len()));
        // With blooming, bands end only where no bloom can cross (`bloom_free_edges`).
        let allowed = match &pattern {
            Some(pat) if det.defects.blooming && rows_per_band < h => {
                let band = SensorBand::of_frame(det, pat, w, 0, h);
                let source = |b: [i32; 4], e: f32, gaussian| sensor::ChargeSource {
                    box_px: b.map(i64::from),
                    electrons_e: f64::from(e),
                    gaussian,
                };
                let sources: Vec<sensor::ChargeSource> = match &atlas_pass {
                    Some((_, prepared, _, _)) => prepared
                        .iter()
                        .flat_map(|c| &c.stars)
                        .map(|s| {
                            let b = [s.box_x0, s.box_y0, s.box_x1, s.box_y1];
                            source(b, s.electrons_e, None)
                        })
                        .collect(),
                    None => gstars
                        .iter()
                        .map(|s| {
                            let b = [s.box_x0, s.box_y0, s.box_x1, s.box_y1];
                            let x = f64::from(s.box_x0) + f64::from(s.dx_px);
                            let k = f64::from(s.inv_sigma_sqrt2_per_px);
                            source(b, s.electrons_e, Some((x, k)))
                        })
                        .collect(),
                };
                Some(sensor::bloom_free_edges(
                    &band, pat, &sources, &deposits, w, h,
                ))
            }
            _ => None,
        };
        let n_pixels = w as usize * h as usize;
        let mut adu = vec![0u16; n_pixels];
        let mut expected = opts.want_expected.then(|| vec![0f32; n_pixels]);
        let mut row0 = 0;
        while row0 < h {
            let rows = band_end(row0, rows_per_band, h, allowed.as_deref())? - row0;
            let band_pixels = rows * w;
            let px0 = (row0 * w) as usize;
            let exp_bytes = u64::from(band_pixels) * 4;
            let pairs_bytes = u64::from(band_pixels.div_ceil(2)) * 4;
            self.expected.get(&self.ctx, exp_bytes);
            self.frame.get(&self.ctx, pairs_bytes);
            if opts.poison {
                self.poison(exp_bytes, pairs_bytes);
            }

            // Star pass: each chunk of stars in turn, the later ones accumulating.
            let ts = Instant::now();
            if let Some((params, prepared, uploaded, table)) = &atlas_pass {
                let expected_e = self.expected.get(&self.ctx, 0).clone();
                for (ci, chunk) in prepared.iter().enumerate() {
                    let active = chunk.bins.active_in_rows(row0, rows);
                    let params = AtlasParams {
                        band_row0: row0,
                        band_rows: rows,
                        accumulate: u32::from(ci > 0),
                        active_at: active.start as u32,
                        active_count: active.len() as u32,
                        ..*params
                    };
                    let mut enc = self.encoder("starplate.star_atlas");
                    if ci == 0 {
                        enc.clear_buffer(&expected_e, 0, Some(exp_bytes));
                    }
                    let pipe = self.star_atlas.as_mut().expect("compiled with the stars");
                    let fresh;
                    let (up, stamps) = match uploaded {
                        Some(up) => (up, row0 == 0),
                        None => {
                            fresh = pipe.upload(&self.ctx, chunk);
                            (&fresh, true)
                        }
                    };
                    pipe.encode(&self.ctx, &mut enc, &params, up, table, &expected_e, stamps);
                    self.submit_wait(enc)?;
                }
            }
            for (ci, (chunk, bin)) in chunks.iter().zip(&bins).enumerate() {
                if chunks.len() > 1 {
                    self.upload_chunk(&gstars[chunk.clone()], bin);
                }
                let active = bin.active_in_rows(row0, rows);
                let params = StarParams {
                    width_px: w,
                    height_px: h,
                    band_row0: row0,
                    band_rows: rows,
                    tiles_x: bin.tiles_x,
                    accumulate: u32::from(ci > 0),
                    active_at: (bin.offsets.len() + active.start) as u32,
                    active_count: active.len() as u32,
                };
                let mut enc = self.encoder("starplate.star");
                if ci == 0 {
                    // Tiles no star touches get no workgroup: they are these zeros.
                    enc.clear_buffer(self.expected.get(&self.ctx, 0), 0, Some(exp_bytes));
                }
                let buffers = StarBuffers {
                    stars: self.stars.get(&self.ctx, 0),
                    tile_offsets: self.tile_offsets.get(&self.ctx, 0),
                    tile_stars: self.tile_stars.get(&self.ctx, 0),
                    expected_e: self.expected.get(&self.ctx, 0),
                };
                self.star.encode(&self.ctx, &mut enc, &params, &buffers);
                self.submit_wait(enc)?;
            }
            t.star_pass_ms += ms_since(ts);

            // Detector pass with the sensor terms fused in (they change the star signal in
            // place, so the noiseless expected image is copied out first).
            let td = Instant::now();
            let params: DetectorParams =
                det.params(spec.seed, spec.frame, w, row0 * w, band_pixels);
            let mut enc = self.encoder("starplate.detector");
            let mut expected_copied = false;
            let band = pattern
                .as_ref()
                .map(|pat| SensorBand::of_frame(det, pat, w, row0, rows));
            let terms = match (&pattern, &band) {
                (Some(pattern), Some(band)) => {
                    if expected.is_some() {
                        let src = self.expected.get(&self.ctx, 0).clone();
                        let d = self.readback_expected.get(&self.ctx, exp_bytes).clone();
                        enc.copy_buffer_to_buffer(&src, 0, &d, 0, exp_bytes);
                        expected_copied = true;
                    }
                    Some(SensorTerms {
                        band,
                        pattern,
                        deposits: &deposits,
                    })
                }
                _ => None,
            };
            let expected_buf = self.expected.get(&self.ctx, 0).clone();
            let frame_buf = self.frame.get(&self.ctx, 0).clone();
            self.detector.encode(
                &self.ctx,
                &mut enc,
                &params,
                terms.as_ref(),
                &expected_buf,
                &frame_buf,
            )?;
            self.submit_wait(enc)?;
            t.detector_pass_ms += ms_since(td);

            // Readback.
            let tr = Instant::now();
            let out = &mut adu[px0..px0 + band_pixels as usize];
            self.read_band(
                pairs_bytes,
                exp_bytes,
                expected_copied,
                out,
                expected
                    .as_mut()
                    .map(|e| &mut e[px0..px0 + band_pixels as usize]),
            )?;
            t.readback_ms += ms_since(tr);
            row0 += rows;
        }
        Ok(RenderedFrame {
            width_px: w,
            height_px: h,
            adu,
            expected_e: expected,
            timings: t,
            cosmic_rays,
        })
    }

    fn poison(&mut self, exp_bytes: u64, pairs_bytes: u64) {
        let nan = vec![f32::NAN; (exp_bytes / 4) as usize];
        self.ctx.queue.write_buffer(
            self.expected.get(&self.ctx, 0),
            0,
            bytemuck::cast_slice(&nan),
        );
        let ones = vec![u32::MAX; (pairs_bytes / 4) as usize];
        self.ctx
            .queue
            .write_buffer(self.frame.get(&self.ctx, 0), 0, bytemuck::cast_slice(&ones));
    }

    fn read_band(
        &mut self,
        pairs_bytes: u64,
        exp_bytes: u64,
        expected_copied: bool,
        adu: &mut [u16],
        expected: Option<&mut [f32]>,
    ) -> Result<()> {
        let mut enc = self.encoder("starplate.readback");
        let src = self.frame.get(&self.ctx, 0).clone();
        let dst = self.readback_frame.get(&self.ctx, pairs_bytes).clone();
        enc.copy_buffer_to_buffer(&src, 0, &dst, 0, pairs_bytes);
        let dst_exp = match expected {
            Some(_) => {
                let d = self.readback_expected.get(&self.ctx, exp_bytes).clone();
                if !expected_copied {
                    let src = self.expected.get(&self.ctx, 0).clone();
                    enc.copy_buffer_to_buffer(&src, 0, &d, 0, exp_bytes);
                }
                Some(d)
            }
            None => None,
        };
        self.ctx.queue.submit([enc.finish()]);
        read_back(&self.ctx, &dst, pairs_bytes, bytemuck::cast_slice_mut(adu))?;
        if let (Some(d), Some(e)) = (dst_exp, expected) {
            read_back(&self.ctx, &d, exp_bytes, bytemuck::cast_slice_mut(e))?;
        }
        Ok(())
    }
}
