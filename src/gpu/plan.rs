//! A frame's GPU plan as data, built on the host by one pure function ([`FramePlan::new`]) and
//! read by `GpuRenderer`: the stars as the star pass takes them (Gaussian chunks or atlas
//! chunks, each fitting one binding), the sensor's fixed pattern and this frame's cosmic-ray
//! deposits, and the bands of rows the frame is drawn in. No device is touched here, so every
//! decision (chunking, band edges, the blooming rule) is unit-tested on the CPU.
//!
//! Bands: a frame is drawn in bands of whole tile rows whose f32 image (plus the detector's
//! lists) fits one binding, whose tile rows fit one dispatch dimension and whose pixel pairs
//! fit the detector's pair textures. With blooming, a band ends only at a row that no bloom
//! can cross ([`crate::model::sensor::bloom_free_edges`]); with no such row the frame is
//! refused naming `defects.blooming`.

use std::ops::Range;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::frame::FrameSpec;
use crate::gpu::shaders::{DetectorVariant, MAX_UNIFORM_COLUMNS};
use crate::model::detector::{background_tables, set_background};
use crate::model::sensor::{self, CosmicRay, FixedPattern, SensorBand};
use crate::model::star::to_gpu;
use crate::tiling::{atlas_chunks, bin_stars, chunk_stars, PreparedStars, TileBins};
use crate::types::{DetectorParams, GpuStar, FLAG_BLOOMING, TILE_PX};

/// Words of `lists` and `sensor_words` beside the per-pixel ones, for a band of `width`
/// columns with `deposits` cosmic-ray deposits: the bloom list (1 + 3·width), the counts,
/// the column offsets (width) and the deposits (2 each). Bands are sized to leave room.
pub fn extra_words(width: u32, deposits: usize) -> u64 {
    4 * u64::from(width) + 8 + 2 * deposits as u64
}

/// Pixel pairs a row of the detector's pair textures (`PAIR_TEXTURE_WIDTH` in
/// `detector.wgsl`, two pairs a texel): the main and PTRS passes read a band's signal and
/// pattern with `textureLoad`, which lavapipe vectorises, where its storage loads go lane by
/// lane (BENCHMARKS.md).
pub const PAIR_TEXTURE_WIDTH: u32 = 2048;

/// Texture rows holding `pairs` pixel pairs.
pub fn pair_texture_rows(pairs: u32) -> u32 {
    pairs.div_ceil(PAIR_TEXTURE_WIDTH).max(1)
}

/// What the device allows, as the plan needs it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DeviceBudget {
    /// Bytes of one storage binding (and buffer) the frame's passes may use.
    pub max_band_bytes: u64,
    /// Workgroups in one dispatch dimension.
    pub max_workgroups_per_dimension: u32,
    /// Side of a 2-D texture, texels.
    pub max_texture_dimension_2d: u32,
}

impl DeviceBudget {
    /// Rows per band for a frame of `width` × `height` with `extra` words in each binding
    /// beside the per-pixel ones (the detector's lists and sensor words): whole tile rows.
    pub fn band_rows(&self, width: u32, height: u32, extra: u64) -> u32 {
        let room = self.max_band_bytes.saturating_sub(4 * extra);
        let by_bytes = (room / (4 * u64::from(width))) as u32;
        let by_dispatch = self.max_workgroups_per_dimension.saturating_mul(TILE_PX);
        // The detector's pair textures: PAIR_TEXTURE_WIDTH pairs a row.
        let by_texture =
            (2 * u64::from(PAIR_TEXTURE_WIDTH) * u64::from(self.max_texture_dimension_2d)
                / u64::from(width))
            .min(u64::from(u32::MAX)) as u32;
        let rows = (by_bytes.min(by_dispatch).min(by_texture) / TILE_PX * TILE_PX).max(TILE_PX);
        rows.min(height.next_multiple_of(TILE_PX))
    }

    /// Entries of one tile-list chunk that fit a binding.
    pub fn max_entries(&self) -> u64 {
        self.max_band_bytes / 4
    }
}

/// The frame's stars as a star pass takes them.
pub enum StarChunks {
    /// Gaussian stars (`shaders/star.wgsl`): the stars that touch the frame, and chunks of
    /// them whose tile lists each fit a binding.
    Gaussian {
        /// The stars.
        stars: Vec<GpuStar>,
        /// Each chunk's range of `stars`.
        chunks: Vec<Range<usize>>,
        /// Each chunk's tile lists.
        bins: Vec<TileBins>,
    },
    /// Stars through the PSF atlas (`shaders/star_atlas.wgsl`), in chunks whose stamps and
    /// tile lists each fit a binding.
    Atlas(Vec<PreparedStars>),
}

impl StarChunks {
    /// Chunks of stars the pass draws one after the other (the later ones accumulating).
    pub fn len(&self) -> usize {
        match self {
            Self::Gaussian { chunks, .. } => chunks.len(),
            Self::Atlas(p) => p.len(),
        }
    }

    /// Whether there is no chunk at all (a Gaussian frame without stars has one empty chunk,
    /// so that the pass still clears its bands).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The tile lists of chunk `chunk`.
    pub fn bins(&self, chunk: usize) -> &TileBins {
        match self {
            Self::Gaussian { bins, .. } => &bins[chunk],
            Self::Atlas(p) => &p[chunk].bins,
        }
    }

    /// Every star's box and charge for the blooming bound: Gaussian stars with their column
    /// shares (the erf of their σ), atlas stars with a share of 1.
    fn charge_sources(&self) -> Vec<sensor::ChargeSource> {
        let source = |b: [i32; 4], e: f32, gaussian| sensor::ChargeSource {
            box_px: b.map(i64::from),
            electrons_e: f64::from(e),
            gaussian,
        };
        match self {
            Self::Atlas(prepared) => prepared
                .iter()
                .flat_map(|c| &c.stars)
                .map(|s| {
                    let b = [s.box_x0, s.box_y0, s.box_x1, s.box_y1];
                    source(b, s.electrons_e, None)
                })
                .collect(),
            Self::Gaussian { stars, .. } => stars
                .iter()
                .map(|s| {
                    let b = [s.box_x0, s.box_y0, s.box_x1, s.box_y1];
                    let x = f64::from(s.box_x0) + f64::from(s.dx_px);
                    let k = f64::from(s.inv_sigma_sqrt2_per_px);
                    source(b, s.electrons_e, Some((x, k)))
                })
                .collect(),
        }
    }
}

/// One band of rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Band {
    /// First row.
    pub row0: u32,
    /// Rows.
    pub rows: u32,
    /// The detector pass's numbers for the band.
    pub detector: BandDetector,
}

/// What the detector pass of one band computes with, decided on the host: its uniform block
/// (noise terms, the background's ladder of tables, the sensor's sky and dark), the sensor
/// pass's numbers, the background's Poisson tables and the shader variant. (The buffers'
/// layout words, `pattern0`, `n_deposits` and the lists, are the encoder's.)
#[derive(Clone, Debug, PartialEq)]
pub struct BandDetector {
    /// The uniform block.
    pub params: DetectorParams,
    /// The sensor pass's numbers (None without sensor terms).
    pub sensor: Option<SensorBand>,
    /// The background tables' CDFs, table after table (None: no table reaches 1).
    pub tables: Option<Vec<f32>>,
    /// The shader variant that runs the band.
    pub variant: DetectorVariant,
}

impl BandDetector {
    /// The band `row0..row0 + rows` of `spec`'s frame (`sensor`: the frame's sensor terms).
    fn new(spec: &FrameSpec, sensor: Option<&SensorPlan>, row0: u32, rows: u32) -> Self {
        let w = spec.width_px;
        let det = &spec.detector;
        let mut params = det.params(spec.seed, spec.frame, w, row0 * w, rows * w);
        params.band_rows = rows;
        let sensor = sensor.map(|s| SensorBand::of_frame(det, &s.pattern, w, row0, rows));
        if let Some(b) = &sensor {
            params.sky_e = b.sky_e as f32;
            params.dark_e = b.dark_e as f32;
            set_background(&mut params, b.base_e, b.spread_e);
            if b.blooming {
                params.flags |= FLAG_BLOOMING;
            }
        }
        let tables = background_tables(&params);
        let variant = variant_of(
            sensor.is_some(),
            params.adc_inl_adu != 0.0,
            w,
            tables.is_some(),
        );
        Self {
            params,
            sensor,
            tables,
            variant,
        }
    }
}

/// The variant of a band: with the sensor terms, with the ADC's nonlinearity, of `width`
/// columns, with background tables.
pub fn variant_of(sensor: bool, adc_inl: bool, width: u32, tables: bool) -> DetectorVariant {
    let column_terms = sensor || adc_inl;
    DetectorVariant {
        column_terms,
        sensor,
        // (Only variants with column terms read the offsets: the others keep one key.)
        uniform_columns: column_terms && width <= MAX_UNIFORM_COLUMNS,
        background_tables: tables,
    }
}

impl Band {
    /// Pixels of the band on a frame `width` wide.
    pub fn pixels(&self, width: u32) -> u32 {
        self.rows * width
    }
}

/// The sensor terms of a frame: its fixed pattern (cached per sensor) and this frame's hits.
pub struct SensorPlan {
    /// The sensor's fixed pattern (whole frame).
    pub pattern: Arc<FixedPattern>,
    /// The frame's cosmic rays (truth).
    pub cosmic_rays: Vec<CosmicRay>,
    /// Their deposits (global pixel, e⁻), each pixel once.
    pub deposits: Vec<(u32, f64)>,
}

/// Everything the GPU passes of one frame are run from.
pub struct FramePlan {
    /// Frame width, px.
    pub width_px: u32,
    /// Frame height, px.
    pub height_px: u32,
    /// The stars.
    pub stars: StarChunks,
    /// The sensor terms, when the detector has any.
    pub sensor: Option<SensorPlan>,
    /// The bands, top to bottom, covering every row once.
    pub bands: Vec<Band>,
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

impl FramePlan {
    /// The plan of `spec` on a device of `budget`.
    pub fn new(spec: &FrameSpec, budget: &DeviceBudget) -> Result<Self> {
        let (w, h) = (spec.width_px, spec.height_px);
        let stars = match spec.psf_atlas {
            Some(atlas) => StarChunks::Atlas(atlas_chunks(
                atlas,
                spec.stars,
                w,
                h,
                budget.max_band_bytes,
            )?),
            None => {
                let stars: Vec<GpuStar> =
                    spec.stars.iter().filter_map(|s| to_gpu(s, w, h)).collect();
                let chunks = chunk_stars(&stars, budget.max_entries());
                let bins = chunks
                    .iter()
                    .map(|c| bin_stars(&stars[c.clone()], w, h))
                    .collect();
                StarChunks::Gaussian {
                    stars,
                    chunks,
                    bins,
                }
            }
        };
        let det = &spec.detector;
        let defects = &det.defects;
        let sensor = defects.has_sensor_pass().then(|| {
            let cosmic_rays = sensor::cosmic_rays(det, w, h, spec.seed, spec.frame);
            SensorPlan {
                pattern: sensor::fixed_pattern(defects, w, h),
                deposits: sensor::deposits(&cosmic_rays, w, h),
                cosmic_rays,
            }
        });
        let deposits = sensor.as_ref().map_or(0, |s| s.deposits.len());
        let rows_per_band = budget.band_rows(w, h, extra_words(w, deposits));
        // With blooming, bands end only where no bloom can cross.
        let allowed = match &sensor {
            Some(s) if defects.blooming && rows_per_band < h => {
                let band = SensorBand::of_frame(det, &s.pattern, w, 0, h);
                let sources = stars.charge_sources();
                Some(sensor::bloom_free_edges(
                    &band,
                    &s.pattern,
                    &sources,
                    &s.deposits,
                    w,
                    h,
                ))
            }
            _ => None,
        };
        let mut bands = Vec::new();
        let mut row0 = 0;
        while row0 < h {
            let end = band_end(row0, rows_per_band, h, allowed.as_deref())?;
            bands.push(Band {
                row0,
                rows: end - row0,
                detector: BandDetector::new(spec, sensor.as_ref(), row0, end - row0),
            });
            row0 = end;
        }
        Ok(Self {
            width_px: w,
            height_px: h,
            stars,
            sensor,
            bands,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::defects::Defects;
    use crate::model::detector::Detector;
    use crate::model::star::StarOnDetector;

    fn budget(bytes: u64) -> DeviceBudget {
        DeviceBudget {
            max_band_bytes: bytes,
            max_workgroups_per_dimension: 65535,
            max_texture_dimension_2d: 8192,
        }
    }

    fn detector() -> Detector {
        Detector {
            defects: Defects::default(),
            sky_e: 10.0,
            dark_e: 0.0,
            exposure_s: 1.0,
            pixel_pitch_um: 10.0,
            gain_e_per_adu: 1.0,
            bias_adu: 100.0,
            read_noise_e: 2.0,
            full_well_e: 1e5,
            bit_depth: 16,
            shot_noise: true,
            read_noise: true,
        }
    }

    fn spec<'a>(w: u32, h: u32, stars: &'a [StarOnDetector], det: Detector) -> FrameSpec<'a> {
        FrameSpec {
            width_px: w,
            height_px: h,
            stars,
            detector: det,
            seed: 1,
            frame: 0,
            psf_atlas: None,
        }
    }

    fn star(x: f64, y: f64, e: f64) -> StarOnDetector {
        StarOnDetector {
            x_px: x,
            y_px: y,
            electrons_e: e,
            sigma_px: 1.0,
            colour_nm: None,
        }
    }

    #[test]
    fn bands_cover_every_row_once_in_whole_tile_rows() {
        // 100 × 70 px, 4 KiB bindings: (4096 − 4·extra)/(4·100) px rows → whole tiles.
        let stars = [star(10.0, 10.0, 1e3), star(50.0, 60.0, 1e3)];
        let s = spec(100, 70, &stars, detector());
        let p = FramePlan::new(&s, &budget(4096)).unwrap();
        let mut next = 0;
        for b in &p.bands {
            assert_eq!(b.row0, next);
            assert!(b.rows > 0);
            if b.row0 + b.rows < 70 {
                assert_eq!(b.rows % TILE_PX, 0, "{b:?}");
            }
            next = b.row0 + b.rows;
        }
        assert_eq!(next, 70);
        assert!(p.bands.len() > 1, "{:?}", p.bands);
        // A budget that holds the frame: one band.
        let one = FramePlan::new(&s, &budget(1 << 20)).unwrap();
        let rows: Vec<(u32, u32)> = one.bands.iter().map(|b| (b.row0, b.rows)).collect();
        assert_eq!(rows, [(0, 70)]);
        // Self-test: the checks above see a gap.
        let mut bad = p.bands.clone();
        bad[1].row0 += 1;
        assert!(bad.windows(2).any(|b| b[0].row0 + b[0].rows != b[1].row0));
    }

    #[test]
    fn gaussian_stars_are_chunked_to_a_binding_and_off_frame_stars_dropped() {
        let stars: Vec<_> = (0..200)
            .map(|i| star(f64::from(i % 20) * 5.0, f64::from(i / 20) * 6.0, 1e3))
            .chain([star(-500.0, 10.0, 1e3)])
            .collect();
        let s = spec(100, 64, &stars, detector());
        let small = FramePlan::new(&s, &budget(2048)).unwrap();
        let StarChunks::Gaussian {
            stars: g,
            chunks,
            bins,
        } = &small.stars
        else {
            panic!("Gaussian stars expected");
        };
        assert_eq!(g.len(), 200, "the far star is not drawn");
        assert!(chunks.len() > 1);
        assert_eq!(chunks.len(), bins.len());
        let covered: usize = chunks.iter().map(|c| c.len()).sum();
        assert_eq!(covered, 200);
        for b in bins {
            assert!(b.entries.len() as u64 <= budget(2048).max_entries());
        }
        let big = FramePlan::new(&s, &budget(1 << 20)).unwrap();
        assert_eq!(big.stars.len(), 1);
    }

    #[test]
    fn sensor_terms_are_planned_only_when_the_detector_has_them() {
        let stars = [star(10.0, 10.0, 1e3)];
        let plain = FramePlan::new(&spec(64, 64, &stars, detector()), &budget(1 << 20)).unwrap();
        assert!(plain.sensor.is_none());
        let mut det = detector();
        det.defects.prnu_sigma = 0.01;
        det.defects.cosmic_rate_per_cm2_s = 1e4;
        let with = FramePlan::new(&spec(64, 64, &stars, det), &budget(1 << 20)).unwrap();
        let s = with.sensor.as_ref().expect("sensor terms");
        assert!(!s.cosmic_rays.is_empty() && !s.deposits.is_empty());
        assert_eq!(s.pattern.packed.len(), 64 * 64);
        assert_eq!(with.bands[0].detector.sensor.map(|b| b.rows), Some(64));
        assert!(plain.bands[0].detector.sensor.is_none());
    }

    /// The shader variant each band runs: the sensor terms and the ADC's bow compile the
    /// column terms in, frames wider than the uniform block read the offsets from storage, and
    /// a background with no Poisson table runs without tables.
    #[test]
    fn each_band_is_planned_with_its_shader_variant() {
        let stars = [star(10.0, 10.0, 1e3)];
        let variant = |det: Detector, w: u32| {
            let p = FramePlan::new(&spec(w, 32, &stars, det), &budget(1 << 24)).unwrap();
            p.bands[0].detector.variant
        };
        let plain = variant(detector(), 64);
        assert_eq!(
            plain,
            DetectorVariant {
                column_terms: false,
                sensor: false,
                uniform_columns: false,
                background_tables: true,
            }
        );
        let mut bowed = detector();
        bowed.defects.adc_inl_adu = 2.0;
        let v = variant(bowed, 64);
        assert!(v.column_terms && !v.sensor && v.uniform_columns);
        assert!(!variant(bowed, MAX_UNIFORM_COLUMNS + 2).uniform_columns);
        let mut sensor = detector();
        sensor.defects.prnu_sigma = 0.01;
        let v = variant(sensor, 64);
        assert!(v.column_terms && v.sensor);
        let dark = Detector {
            sky_e: 0.0,
            ..detector()
        };
        assert!(!variant(dark, 64).background_tables);
        // The band's uniform block carries the sensor's sky and dark split.
        let mut split = sensor;
        split.dark_e = 3.0;
        let p = FramePlan::new(&spec(64, 32, &stars, split), &budget(1 << 24)).unwrap();
        let d = &p.bands[0].detector;
        assert_eq!((d.params.sky_e, d.params.dark_e), (10.0, 3.0));
        assert_eq!(d.params.band_rows, 32);
    }

    #[test]
    fn a_band_edge_moves_up_to_a_row_no_bloom_can_cross() {
        // Allowed edges every 32 rows: a 48-row band ends at 32.
        let allowed: Vec<bool> = (0..=128).map(|r| r % 32 == 0).collect();
        assert_eq!(band_end(0, 48, 128, Some(&allowed)).unwrap(), 32);
        assert_eq!(band_end(0, 48, 128, None).unwrap(), 48);
        // No allowed edge within the band: refused by key.
        let none = vec![false; 129];
        let e = band_end(0, 48, 128, Some(&none)).unwrap_err().to_string();
        assert!(e.contains("defects.blooming"), "{e}");
        // The frame's end is always an edge.
        assert_eq!(band_end(96, 48, 128, Some(&none)).unwrap(), 128);
    }
}
