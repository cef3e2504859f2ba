//! Plain-old-data structs shared with WGSL, byte for byte (explicit padding, no `vec3` in
//! storage). Each mirrors a struct of the same name in a shader; `tests/shaders.rs` checks the
//! sizes against naga's layout.

use bytemuck::{Pod, Zeroable};

/// Width and height of a star-pass tile in pixels (one 4×4 workgroup, each invocation a 4×4
/// block, per tile that some star touches).
pub const TILE_PX: u32 = 16;

/// One star as the star pass sees it (`Star` in `shaders/star.wgsl`).
///
/// The footprint box is in 0-based pixel indices (DESIGN.md §4), already clipped to the frame;
/// the position is given relative to the box origin so that f32 keeps ~1e-6 px of it even on a
/// 16384-pixel frame.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuStar {
    /// First column of the footprint (inclusive).
    pub box_x0: i32,
    /// First row of the footprint (inclusive).
    pub box_y0: i32,
    /// Last column of the footprint (inclusive).
    pub box_x1: i32,
    /// Last row of the footprint (inclusive).
    pub box_y1: i32,
    /// Star x minus `box_x0`, px.
    pub dx_px: f32,
    /// Star y minus `box_y0`, px.
    pub dy_px: f32,
    /// Expected electrons of the whole (untruncated) star.
    pub electrons_e: f32,
    /// 1 / (σ·√2), 1/px: the erf argument scale of the Gaussian PSF.
    pub inv_sigma_sqrt2_per_px: f32,
}

/// Uniform parameters of one star-pass dispatch (`StarParams` in `shaders/star.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct StarParams {
    /// Frame width, px.
    pub width_px: u32,
    /// Frame height, px.
    pub height_px: u32,
    /// First frame row of this band (a multiple of `TILE_PX`).
    pub band_row0: u32,
    /// Rows in this band.
    pub band_rows: u32,
    /// Tiles per frame row.
    pub tiles_x: u32,
    /// 1: add to the band's existing values (second and later star chunks); 0: overwrite.
    /// The host picks the shader's entry point by it (`main` or `accumulate`).
    pub accumulate: u32,
    /// Index in the tile-offsets buffer of the band's first active tile (`TileBins::active`,
    /// stored after the CSR offsets).
    pub active_at: u32,
    /// Active tiles in the band: the dispatch's workgroups.
    pub active_count: u32,
}

/// Uniform parameters of one detector-pass dispatch (`DetectorParams` in `shaders/detector.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct DetectorParams {
    /// Global index of the band's first pixel (even: bands start on a pixel pair).
    pub band_pixel0: u32,
    /// Pixels in this band.
    pub band_pixels: u32,
    /// Low word of the noise seed.
    pub seed_lo: u32,
    /// High word of the noise seed.
    pub seed_hi: u32,
    /// Frame index (second counter word).
    pub frame: u32,
    /// Bit 0: shot noise on; bit 1: read noise on.
    pub flags: u32,
    /// Frame width, px (for the column of a pixel).
    pub width_px: u32,
    /// Rows in this band (the blooming walk's length).
    pub band_rows: u32,
    /// Uniform background, e⁻ per pixel per exposure.
    pub background_e: f32,
    /// Conversion gain, e⁻/ADU.
    pub gain_e_per_adu: f32,
    /// Bias, ADU.
    pub bias_adu: f32,
    /// Read noise σ, e⁻.
    pub read_noise_e: f32,
    /// Full-well capacity, e⁻ (collected charge is clipped here).
    pub full_well_e: f32,
    /// Largest ADC code, 2^bits − 1.
    pub adc_max_adu: f32,
    /// ADC integral nonlinearity at mid-scale, ADU.
    pub adc_inl_adu: f32,
    /// Uniform sky background before the pixel response, e⁻ (the sensor terms).
    pub sky_e: f32,
    /// Word of `sensor_words` where the band's fixed pattern starts (after the column offsets).
    pub pattern0: u32,
    /// Cosmic-ray deposits in this band (after the pattern in `sensor_words`).
    pub n_deposits: u32,
    /// Word of `lists` where the bloom list starts.
    pub bloom0: u32,
    /// Word of `lists` where the redo list starts.
    pub redo0: u32,
    /// Capacity of the redo list, pairs.
    pub redo_cap: u32,
    /// 1 / `gain_e_per_adu` (the shader multiplies).
    pub inv_gain_adu_per_e: f32,
    /// Mean dark charge before the dark factor, e⁻ (the sensor terms).
    pub dark_e: f32,
    /// 1 / `adc_max_adu`.
    pub inv_adc_max: f32,
    /// Step δ of the ladder of background tables B + j·δ, e⁻ (`model::detector::set_background`).
    pub table_step_e: f32,
    /// 1 / δ (0 for a single table).
    pub inv_table_step: f32,
    /// Tables in the ladder (1: the background B alone).
    pub tables: u32,
    /// Padding to a multiple of 16 bytes.
    pub _pad_t: u32,
}

/// `DetectorParams::flags` bit: Poisson shot noise on signal + background.
pub const FLAG_SHOT_NOISE: u32 = 1;
/// `DetectorParams::flags` bit: Gaussian read noise.
pub const FLAG_READ_NOISE: u32 = 2;
/// The detector pass's `bg_cdf` binding holds the Poisson CDF of the background mean (set by
/// the GPU pipeline, which also compiles the shader variant that searches it,
/// `DetectorVariant::background_tables`; ignored by the CPU twin, which searches sequentially).
pub const FLAG_BACKGROUND_CDF: u32 = 4;
/// `DetectorParams::flags` bit: blooming (the fused sensor terms' column walk).
pub const FLAG_BLOOMING: u32 = 8;
/// Entries of the background CDF table (searched by its guide: `model::detector::
/// background_guide`, `ladder_guides`).
pub const BACKGROUND_CDF_LEN: usize = 64;
/// Buckets of the guide table of the background's CDF (`model::detector::background_guide`):
/// 4,096 u32 entries, 16 KiB of uniforms. A power of two, so that a 21-bit uniform's bucket is
/// its top 12 bits.
pub const BACKGROUND_GUIDE_LEN: usize = 4096;
/// Bit of a guide entry: two or more CDF values fall inside the bucket, so the search steps
/// on through the table from the entry's k.
pub const GUIDE_SEARCH: u32 = 1 << 31;
/// Buckets of each ladder table's guide (`model::detector::ladder_guides`): 64 tables × 64
/// u32, the same 16 KiB.
pub const LADDER_GUIDE_LEN: usize = 64;
/// Most tables in the ladder of background tables (`model::detector::set_background`):
/// 64 × 64 f32, 16 KiB of uniforms (the smallest uniform binding an adapter may offer).
pub const MAX_BACKGROUND_TABLES: usize = 64;

/// `AtlasParams` of `star_atlas.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct AtlasParams {
    /// Frame width, px.
    pub width_px: u32,
    /// Frame height, px.
    pub height_px: u32,
    /// First row of the band.
    pub band_row0: u32,
    /// Rows of the band.
    pub band_rows: u32,
    /// Tiles per row.
    pub tiles_x: u32,
    /// Where the CSR entries start in the tiles buffer.
    pub entries_at: u32,
    /// Add to the band (1) or overwrite (0).
    pub accumulate: u32,
    /// Field nodes across x.
    pub nodes_x: u32,
    /// Table samples a side.
    pub side: u32,
    /// Table samples per px.
    pub oversample: f32,
    /// Table origin, px from the star.
    pub origin_px: f32,
    /// Stars in the list (the stamp pass's invocations).
    pub star_count: u32,
    /// Index in the tiles buffer of the band's first active tile (`TileBins::active`, stored
    /// after the CSR entries).
    pub active_at: u32,
    /// Active tiles in the band: the tile pass's workgroups.
    pub active_count: u32,
    /// Nodes a colour, nodes_x·nodes_y: colour c + 1's tables start this many nodes after
    /// colour c's.
    pub colour_stride: u32,
    /// Padding to 16 bytes.
    pub _pad: u32,
}

/// `AtlasStar` of `star_atlas.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct AtlasStar {
    /// Footprint, first column.
    pub box_x0: i32,
    /// Footprint, first row.
    pub box_y0: i32,
    /// Footprint, last column.
    pub box_x1: i32,
    /// Footprint, last row.
    pub box_y1: i32,
    /// x − box_x0, px.
    pub dx_px: f32,
    /// y − box_y0, px.
    pub dy_px: f32,
    /// Electrons.
    pub electrons_e: f32,
    /// Lower-left node of the star's colour c: c·nodes_x·nodes_y + j·nodes_x + i.
    pub node: u32,
    /// Fraction towards node i + 1.
    pub fx: f32,
    /// Fraction towards node j + 1.
    pub fy: f32,
    /// Where the star's stamp starts, in vec4 rows of `stamps`.
    pub stamp_at: u32,
    /// Fraction towards colour c + 1 (0: the star's PSF is colour c's alone).
    pub fc: f32,
}

/// `Params` of `psf.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct PsfParams {
    /// Grid side.
    pub n: u32,
    /// First job of the batch.
    pub job_base: u32,
    /// Jobs in the batch.
    pub job_count: u32,
    /// Vanes.
    pub spider_count: u32,
    /// Obscuration ratio.
    pub obscuration: f32,
    /// Half vane width over the radius.
    pub spider_half_width: f32,
    /// First vane's angle, rad.
    pub spider_angle: f32,
    /// Atlas slot.
    pub out_slot: u32,
    /// First row and column of the pupils' square.
    pub box_lo: u32,
    /// Colours the accumulation sums (their runs of jobs follow each other; their sums go to
    /// consecutive slots).
    pub colour_count: u32,
    /// Padding.
    pub pad: [u32; 2],
}

/// `Job` of `psf.wgsl`: one band of one field node.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct PsfJob {
    /// λ_ref/λ.
    pub scale: f32,
    /// Pupil sample spacing over the radius.
    pub step: f32,
    /// weight/(Σw·n²·Σ|A|²).
    pub gain: f32,
    /// Sub-aperture scale.
    pub sub_scale: f32,
    /// Sub-aperture centre.
    pub sub_offset: [f32; 2],
    /// First own term.
    pub own_first: u32,
    /// Own terms.
    pub own_count: u32,
    /// First outer term.
    pub outer_first: u32,
    /// Outer terms.
    pub outer_count: u32,
    /// Padding.
    pub pad: [u32; 2],
}

/// `Term` of `psf.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct PsfTerm {
    /// Signed azimuthal order.
    pub m: i32,
    /// Radial coefficients in use.
    pub count: u32,
    /// Padding.
    pub pad: [u32; 2],
    /// amplitude × normalisation × radial coefficients, highest power first.
    pub c: [f32; 8],
}

/// `FftParams` of `fft.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct FftParams {
    /// Element step along a line.
    pub stride: u32,
    /// Step between lines.
    pub line_step: u32,
    /// Step between arrays.
    pub array_step: u32,
    /// Line length (as a run-time value).
    pub n: u32,
    /// First line transformed; lines [first_line, n − first_line) are.
    pub first_line: u32,
    /// Padding.
    pub pad: [u32; 3],
}
