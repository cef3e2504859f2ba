//! The pupil: a circular aperture with an optional central obscuration and spider vanes, and
//! its complex field A·exp(i·2π·W·λ_ref/λ) sampled on a square grid (the wavefront's optical
//! path difference is taken as achromatic: W waves at λ_ref are W·λ_ref/λ waves at λ).

use rustfft::num_complex::Complex64;

use crate::optics::zernike::{eval_compiled, Cartesian, Term, Wavefront};

/// Sub-samples per side used to anti-alias the aperture's edges.
pub const EDGE_SUBSAMPLES: usize = 4;

/// The aperture stop.
#[derive(Clone, Debug, PartialEq)]
pub struct Aperture {
    /// Clear diameter, mm.
    pub diameter_mm: f64,
    /// Central obscuration diameter over the clear diameter (0: none).
    pub obscuration_ratio: f64,
    /// Number of spider vanes (0: none), equally spaced.
    pub spider_count: u32,
    /// Width of a vane, mm.
    pub spider_width_mm: f64,
    /// Angle of the first vane from +u, deg.
    pub spider_angle_deg: f64,
}

impl Aperture {
    /// A clear circular aperture.
    pub fn circular(diameter_mm: f64) -> Self {
        Self {
            diameter_mm,
            obscuration_ratio: 0.0,
            spider_count: 0,
            spider_width_mm: 0.0,
            spider_angle_deg: 0.0,
        }
    }

    /// Radius, mm.
    pub fn radius_mm(&self) -> f64 {
        0.5 * self.diameter_mm
    }

    /// Whether the point (u, v) mm transmits.
    pub fn transmits(&self, u: f64, v: f64) -> bool {
        let r = self.radius_mm();
        let r2 = u * u + v * v;
        if r2 > r * r {
            return false;
        }
        let ro = self.obscuration_ratio * r;
        if r2 < ro * ro {
            return false;
        }
        if self.spider_count > 0 && self.spider_width_mm > 0.0 {
            let half = 0.5 * self.spider_width_mm;
            let a0 = self.spider_angle_deg.to_radians();
            for k in 0..self.spider_count {
                let a = a0 + std::f64::consts::TAU * f64::from(k) / f64::from(self.spider_count);
                let (s, c) = a.sin_cos();
                // Along the vane's direction ≥ 0 and within half its width across it.
                let along = u * c + v * s;
                let across = -u * s + v * c;
                if along >= 0.0 && across.abs() < half {
                    return false;
                }
            }
        }
        true
    }

    /// Transmitted fraction of the square cell of side `cell_mm` centred on (u, v), by
    /// [`EDGE_SUBSAMPLES`]² sub-samples (cells far from every edge skip the sub-sampling).
    pub fn cell_fraction(&self, u: f64, v: f64, cell_mm: f64) -> f64 {
        let r = self.radius_mm();
        // ρ compared through ρ² (no hypot: this runs for every pupil sample); a cell that a
        // rounding difference sends to the sub-sampling instead gets the same 0 or 1 from it.
        let rho2 = u * u + v * v;
        let half_diag = cell_mm * std::f64::consts::FRAC_1_SQRT_2;
        if rho2 > (r + half_diag) * (r + half_diag) {
            return 0.0;
        }
        let ro = self.obscuration_ratio * r;
        let near_spider = self.spider_count > 0 && self.spider_width_mm > 0.0;
        if !near_spider
            && r > half_diag
            && rho2 < (r - half_diag) * (r - half_diag)
            && rho2 > (ro + half_diag) * (ro + half_diag)
        {
            return 1.0;
        }
        let k = EDGE_SUBSAMPLES;
        let mut inside = 0usize;
        for a in 0..k {
            for b in 0..k {
                let du = ((a as f64 + 0.5) / k as f64 - 0.5) * cell_mm;
                let dv = ((b as f64 + 0.5) / k as f64 - 0.5) * cell_mm;
                if self.transmits(u + du, v + dv) {
                    inside += 1;
                }
            }
        }
        inside as f64 / (k * k) as f64
    }
}

/// A sampled pupil field on an n × n grid, row-major (rows along v), the grid's centre
/// (n/2, n/2) on the optical axis.
pub struct PupilField {
    /// Side, samples.
    pub n: usize,
    /// Sample spacing, mm.
    pub step_mm: f64,
    /// Complex amplitude.
    pub field: Vec<Complex64>,
    /// Σ|A|² over the grid.
    pub energy: f64,
    /// The rows (and columns) that can transmit: every sample outside this square of the grid
    /// is exactly zero.
    pub support: std::ops::Range<usize>,
}

/// The wavefront a pupil sees, in waves at λ_ref, as a function of normalised pupil
/// coordinates (x, y) = (u, v)/R: the lens's own terms over its pupil, plus an outer system's
/// wavefront (the collimator's) over the sub-aperture this pupil takes of it:
/// outer coordinates = offset + scale·(x, y).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PupilWavefront {
    /// Terms over this pupil.
    pub own: Wavefront,
    /// Terms over the outer pupil.
    pub outer: Wavefront,
    /// Sub-aperture radius over the outer pupil's radius (1: the same pupil).
    pub sub_scale: f64,
    /// Sub-aperture centre in the outer pupil's normalised coordinates.
    pub sub_offset: [f64; 2],
}

impl From<&Wavefront> for PupilWavefront {
    fn from(w: &Wavefront) -> Self {
        Self {
            own: w.clone(),
            outer: Wavefront::default(),
            sub_scale: 1.0,
            sub_offset: [0.0, 0.0],
        }
    }
}

/// [`PupilWavefront`] with its terms built, ready to evaluate (in Cartesian form: the pupil is
/// sampled at up to ~10⁴ points a band).
pub struct Phase {
    own: Cartesian,
    outer: Cartesian,
    scale: f64,
    offset: [f64; 2],
}

impl PupilWavefront {
    /// Builds the terms.
    pub fn compile(&self) -> Phase {
        Phase {
            own: Cartesian::new(&self.own.compiled()),
            outer: Cartesian::new(&self.outer.compiled()),
            scale: self.sub_scale,
            offset: self.sub_offset,
        }
    }
}

impl Phase {
    /// W at normalised pupil coordinates (x, y), waves at λ_ref (ρ clamped to 1 on each pupil).
    pub fn waves(&self, x: f64, y: f64) -> f64 {
        let mut w = if self.own.is_empty() {
            0.0
        } else {
            self.own.eval(x, y)
        };
        if !self.outer.is_empty() {
            w += self.outer.eval(
                self.offset[0] + self.scale * x,
                self.offset[1] + self.scale * y,
            );
        }
        w
    }
}

/// Samples A·exp(i·2π·W·λ_ref/λ) with spacing `step_mm` (`wavefront_scale` = λ_ref/λ).
pub fn sample(
    aperture: &Aperture,
    wavefront: &Wavefront,
    wavefront_scale: f64,
    n: usize,
    step_mm: f64,
) -> PupilField {
    sample_view(
        aperture,
        &PupilWavefront::from(wavefront),
        wavefront_scale,
        n,
        step_mm,
    )
}

/// [`sample`] of a [`PupilWavefront`].
pub fn sample_view(
    aperture: &Aperture,
    wavefront: &PupilWavefront,
    wavefront_scale: f64,
    n: usize,
    step_mm: f64,
) -> PupilField {
    let phase_of = wavefront.compile();
    let r = aperture.radius_mm();
    let mut field = vec![Complex64::new(0.0, 0.0); n * n];
    let mut energy = 0.0;
    let half = (n / 2) as f64;
    // A cell whose centre lies more than r + step from the centre along either axis is beyond
    // r + half its diagonal: `cell_fraction` gives it 0. Only the square within is sampled.
    let m = ((r + step_mm) / step_mm).floor() as usize + 1;
    let support = (n / 2).saturating_sub(m)..(n / 2 + m + 1).min(n);
    for (row, line) in field.chunks_mut(n).enumerate() {
        if !support.contains(&row) {
            continue;
        }
        let v = (row as f64 - half) * step_mm;
        for (col, out) in line
            .iter_mut()
            .enumerate()
            .take(support.end)
            .skip(support.start)
        {
            let u = (col as f64 - half) * step_mm;
            let a = aperture.cell_fraction(u, v, step_mm);
            if a == 0.0 {
                continue;
            }
            let phase = std::f64::consts::TAU * wavefront_scale * phase_of.waves(u / r, v / r);
            *out = Complex64::from_polar(a, phase);
            energy += a * a;
        }
    }
    PupilField {
        n,
        step_mm,
        field,
        energy,
        support,
    }
}

fn wavefront_at(terms: &[(Term, f64)], rho: f64, theta: f64) -> f64 {
    if terms.is_empty() {
        0.0
    } else {
        eval_compiled(terms, rho, theta)
    }
}

/// Peak-to-valley and RMS (aperture-weighted, over the samples that transmit) of a wavefront,
/// waves, on a grid of `n` samples across the aperture.
pub fn wavefront_stats(aperture: &Aperture, wavefront: &Wavefront, n: usize) -> (f64, f64) {
    let terms = wavefront.compiled();
    let r = aperture.radius_mm();
    let step = aperture.diameter_mm / n as f64;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
    for row in 0..n {
        let v = (row as f64 + 0.5) * step - r;
        for col in 0..n {
            let u = (col as f64 + 0.5) * step - r;
            if !aperture.transmits(u, v) {
                continue;
            }
            let w = wavefront_at(&terms, (u / r).hypot(v / r), v.atan2(u));
            lo = lo.min(w);
            hi = hi.max(w);
            s0 += 1.0;
            s1 += w;
            s2 += w * w;
        }
    }
    let mean = s1 / s0;
    (hi - lo, (s2 / s0 - mean * mean).max(0.0).sqrt())
}
