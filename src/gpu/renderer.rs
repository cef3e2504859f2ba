//! `GpuRenderer`: a frame through the star and detector passes, band by band.
//!
//! The frame's plan ([`FramePlan`]: its stars in chunks, its sensor terms, its bands of whole
//! tile rows) is built on the host first; then each band runs star pass → detector pass →
//! readback into its slice of the host frame. Pipelines are built once and buffers reused
//! across frames of one size.

use std::time::Instant;

use crate::error::{Error, Result};
use crate::frame::{FrameSpec, RenderOptions, RenderedFrame, StageTimings};
use crate::gpu::context::GpuContext;
use crate::gpu::detector::{extra_words, BandIo, DetectorPipeline};
use crate::gpu::pipeline::{read_back, GrowBuffer};
use crate::gpu::plan::{Band, DeviceBudget, FramePlan, StarChunks};
use crate::gpu::star::StarPipeline;
use crate::gpu::star_atlas::StarAtlasPipeline;
use crate::gpu::star_pass::{BandTarget, StarPass};

/// What the detector's signal texture holds after a star pass wrote it directly: zeros but in
/// `tiles` (sorted frame tile indices) of a band of `geometry` (width, height, tiles a row,
/// the band's first row and rows), which decide where a tile's texels are.
struct SignalTiles {
    geometry: [u32; 5],
    tiles: Vec<u32>,
}

/// The tiles of sorted `old` that are not in sorted `new`.
fn tiles_left(old: &[u32], new: &[u32]) -> Vec<u32> {
    let mut j = 0;
    old.iter()
        .copied()
        .filter(|&t| {
            while j < new.len() && new[j] < t {
                j += 1;
            }
            j == new.len() || new[j] != t
        })
        .collect()
}

/// Renders frames on one GPU device.
pub struct GpuRenderer {
    /// The device.
    pub ctx: GpuContext,
    star: StarPipeline,
    star_atlas: Option<StarAtlasPipeline>,
    detector: DetectorPipeline,
    expected: GrowBuffer,
    frame: GrowBuffer,
    readback_frame: GrowBuffer,
    readback_expected: GrowBuffer,
    max_band_bytes: u64,
    /// The signal texture's content, where known (`None`: anything, e.g. a band's copy).
    signal_tiles: Option<SignalTiles>,
    /// Fault injection: the next frame submits one invalid command (tests).
    inject_validation_error: bool,
}

/// The star pass the plan's stars take (the atlas pass is compiled with the first atlas
/// frame).
fn star_pass<'a>(
    star: &'a mut StarPipeline,
    atlas: &'a mut Option<StarAtlasPipeline>,
    plan: &FramePlan,
) -> &'a mut dyn StarPass {
    match (&plan.stars, atlas.as_mut()) {
        (StarChunks::Atlas(_), Some(a)) => a,
        _ => star,
    }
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
        // Read back in place where the device allows it (`GpuContext::map_storage`).
        let mapped = if ctx.map_storage {
            U::MAP_READ
        } else {
            U::empty()
        };
        Ok(Self {
            ctx,
            star,
            star_atlas: None,
            detector,
            expected: GrowBuffer::new(
                "starplate.expected_e",
                U::STORAGE | U::COPY_SRC | U::COPY_DST | mapped,
            ),
            frame: GrowBuffer::new(
                "starplate.frame_adu",
                U::STORAGE | U::COPY_SRC | U::COPY_DST | mapped,
            ),
            readback_frame: GrowBuffer::new("starplate.readback.frame", U::MAP_READ | U::COPY_DST),
            readback_expected: GrowBuffer::new(
                "starplate.readback.expected",
                U::MAP_READ | U::COPY_DST,
            ),
            max_band_bytes,
            signal_tiles: None,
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

    /// What this device allows a frame's plan.
    pub fn budget(&self) -> DeviceBudget {
        DeviceBudget {
            max_band_bytes: self.max_band_bytes,
            max_workgroups_per_dimension: self.ctx.limits.max_compute_workgroups_per_dimension,
            max_texture_dimension_2d: self.ctx.limits.max_texture_dimension_2d,
        }
    }

    /// Rows per band for a frame of `width` × `height` (without cosmic-ray deposits): whole
    /// tile rows whose f32 image fits one binding, whose tile rows fit one dispatch dimension
    /// and whose pixel pairs fit the detector's pair textures.
    pub fn band_rows(&self, width: u32, height: u32) -> u32 {
        self.budget()
            .band_rows(width, height, extra_words(width, 0))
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
        // A failed frame may not have run the direct star pass it recorded.
        if result.is_err() || val.is_some() || oom.is_some() || self.ctx.fault().is_some() {
            self.signal_tiles = None;
        }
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
        let mut t = StageTimings::default();
        // The plan (star chunks and tile lists, the sensor's pattern and hits, the bands) and
        // the stars' upload count with the star pass.
        let t0 = Instant::now();
        let plan = FramePlan::new(spec, &self.budget())?;
        if matches!(plan.stars, StarChunks::Atlas(_)) && self.star_atlas.is_none() {
            self.star_atlas = Some(StarAtlasPipeline::new(&self.ctx)?);
        }
        star_pass(&mut self.star, &mut self.star_atlas, &plan).prepare(&self.ctx, spec, &plan)?;
        t.star_pass_ms += ms_since(t0);

        let (w, h) = (plan.width_px, plan.height_px);
        let n_pixels = w as usize * h as usize;
        let mut adu = vec![0u16; n_pixels];
        let mut expected = opts.want_expected.then(|| vec![0f32; n_pixels]);
        for band in &plan.bands {
            let band_pixels = band.pixels(w);
            let px0 = (band.row0 * w) as usize;
            let exp_bytes = u64::from(band_pixels) * 4;
            let pairs_bytes = u64::from(band_pixels.div_ceil(2)) * 4;
            // Whole texels of the detector's textures (16 bytes) and whole vec2 words.
            self.expected.get(&self.ctx, exp_bytes.next_multiple_of(16));
            self.frame.get(&self.ctx, pairs_bytes.next_multiple_of(8));
            if opts.poison {
                self.poison(exp_bytes, pairs_bytes);
            }
            // The star pass writes the detector's signal texture itself where nothing else
            // needs the band's image: one chunk in one band (the texture's zeros are kept
            // between frames of one geometry), no sensor terms (they change the image in
            // place), no expected image asked for, a width that is a multiple of 4 (a block's
            // row is one texel), where the adapter can (`GpuContext::signal_storage`). Else it
            // writes the buffer, which the detector copies.
            let direct = self.ctx.signal_storage
                && plan.stars.len() == 1
                && plan.bands.len() == 1
                && band.detector.sensor.is_none()
                && expected.is_none()
                && w % 4 == 0;
            let ts = Instant::now();
            if direct {
                self.draw_stars_direct(&plan, band)?;
            } else {
                self.signal_tiles = None;
                self.draw_stars(&plan, band, exp_bytes)?;
            }
            t.star_pass_ms += ms_since(ts);
            let td = Instant::now();
            let expected_copied =
                self.detect(&plan, band, exp_bytes, expected.is_some(), direct)?;
            t.detector_pass_ms += ms_since(td);
            let tr = Instant::now();
            let band_px = px0..px0 + band_pixels as usize;
            self.read_band(
                pairs_bytes,
                exp_bytes,
                expected_copied,
                &mut adu[band_px.clone()],
                expected.as_mut().map(|e| &mut e[band_px]),
            )?;
            t.readback_ms += ms_since(tr);
        }
        Ok(RenderedFrame {
            width_px: w,
            height_px: h,
            adu,
            expected_e: expected,
            timings: t,
            cosmic_rays: plan.sensor.map(|s| s.cosmic_rays).unwrap_or_default(),
        })
    }

    /// Star pass over `band` (one chunk) into the detector's signal texture: first zeros over
    /// the tiles an earlier frame of the same geometry wrote and this one does not (the rest
    /// of the texture is zeros already), or a clear of the whole texture where its content is
    /// not known.
    fn draw_stars_direct(&mut self, plan: &FramePlan, band: &Band) -> Result<()> {
        let (view, created) = self
            .detector
            .signal_target(&self.ctx, band.pixels(plan.width_px));
        let bins = plan.stars.bins(0);
        let tiles = &bins.active[bins.active_in_rows(band.row0, band.rows)];
        let geometry = [
            plan.width_px,
            plan.height_px,
            bins.tiles_x,
            band.row0,
            band.rows,
        ];
        let mut enc = self.encoder("starplate.star.direct");
        // A new texture is not zeros either: wgpu counts a storage binding as initialising it.
        match self.signal_tiles.take() {
            Some(old) if !created && old.geometry == geometry => {
                let left = tiles_left(&old.tiles, tiles);
                let dims = (plan.width_px, plan.height_px, bins.tiles_x);
                self.star
                    .zero_tiles(&self.ctx, &mut enc, &view, &left, dims, band);
            }
            _ => DetectorPipeline::clear_signal(&mut enc, &view),
        }
        star_pass(&mut self.star, &mut self.star_atlas, plan).encode_band(
            &self.ctx,
            &mut enc,
            plan,
            band,
            0,
            BandTarget::Quads(&view),
        )?;
        self.submit_wait(enc)?;
        self.signal_tiles = Some(SignalTiles {
            geometry,
            tiles: tiles.to_vec(),
        });
        Ok(())
    }

    /// Star pass over `band`: each chunk of stars in turn, the later ones accumulating; the
    /// first clears the band (tiles no star touches get no workgroup: they are these zeros).
    fn draw_stars(&mut self, plan: &FramePlan, band: &Band, exp_bytes: u64) -> Result<()> {
        let expected_e = self.expected.get(&self.ctx, 0).clone();
        for chunk in 0..plan.stars.len() {
            let mut enc = self.encoder(match plan.stars {
                StarChunks::Atlas(_) => "starplate.star_atlas",
                StarChunks::Gaussian { .. } => "starplate.star",
            });
            if chunk == 0 {
                enc.clear_buffer(&expected_e, 0, Some(exp_bytes));
            }
            star_pass(&mut self.star, &mut self.star_atlas, plan).encode_band(
                &self.ctx,
                &mut enc,
                plan,
                band,
                chunk,
                BandTarget::Buffer(&expected_e),
            )?;
            self.submit_wait(enc)?;
        }
        Ok(())
    }

    /// Detector pass over `band`, with the sensor terms fused in (they change the star signal
    /// in place, so the noiseless expected image is copied out first when it is asked for).
    /// Returns whether that copy was made.
    fn detect(
        &mut self,
        plan: &FramePlan,
        band: &Band,
        exp_bytes: u64,
        want_expected: bool,
        signal_written: bool,
    ) -> Result<bool> {
        let mut enc = self.encoder("starplate.detector");
        let expected_copied = band.detector.sensor.is_some() && want_expected;
        if expected_copied {
            let src = self.expected.get(&self.ctx, 0).clone();
            let d = self.readback_expected.get(&self.ctx, exp_bytes).clone();
            enc.copy_buffer_to_buffer(&src, 0, &d, 0, exp_bytes);
        }
        let expected_buf = self.expected.get(&self.ctx, 0).clone();
        let frame_buf = self.frame.get(&self.ctx, 0).clone();
        self.detector.encode(
            &self.ctx,
            &mut enc,
            &band.detector,
            plan.sensor.as_ref(),
            BandIo {
                expected_e: &expected_buf,
                frame_adu: &frame_buf,
                signal_written,
            },
        )?;
        self.submit_wait(enc)?;
        Ok(expected_copied)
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
        // With `map_storage` the band's own buffers are mapped (the detector's submission has
        // completed); else they are copied to staging buffers first.
        let in_place = self.ctx.map_storage;
        let mut enc = self.encoder("starplate.readback");
        let src = self.frame.get(&self.ctx, 0).clone();
        let dst = if in_place {
            src
        } else {
            let dst = self.readback_frame.get(&self.ctx, pairs_bytes).clone();
            enc.copy_buffer_to_buffer(&src, 0, &dst, 0, pairs_bytes);
            dst
        };
        let dst_exp = match expected {
            Some(_) if expected_copied => {
                Some(self.readback_expected.get(&self.ctx, exp_bytes).clone())
            }
            Some(_) if in_place => Some(self.expected.get(&self.ctx, 0).clone()),
            Some(_) => {
                let d = self.readback_expected.get(&self.ctx, exp_bytes).clone();
                let src = self.expected.get(&self.ctx, 0).clone();
                enc.copy_buffer_to_buffer(&src, 0, &d, 0, exp_bytes);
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
