//! The PSF by Fraunhofer diffraction, f64 on the CPU (rustfft): the specification that the
//! GPU atlas (`shaders/fft.wgsl`) is tested against.
//!
//! PSF_λ(x) = |FFT{P·exp(i·2π·W/λ)}|² on an n × n grid of step Δx in the focal plane. The pupil
//! is sampled at Δu = λ·f/(n·Δx), so every wavelength lands on the same focal-plane grid with
//! no resampling; the pupil spans D/Δu = n·Δx/(λ·F#) samples, and Nyquist sampling of the PSF
//! (Δx ≤ λ·F#/2) is the same as padding the pupil at least 2×. A positive tilt (Z2 > 0) moves
//! the image towards +x: the forward transform's kernel is exp(−i·2π·u·x/(λ·f)).
//!
//! The discrete PSF is periodic with period n·Δx: wings beyond half of it fold back in, so
//! every PSF sums to 1 exactly (Parseval) and its DFT is the pupil's exact discrete
//! autocorrelation, the OTF at the grid's frequencies k/(n·Δx).

use rayon::prelude::*;
use rustfft::num_complex::Complex64;
use rustfft::FftPlanner;

use crate::error::{Error, Result};
use crate::optics;
use crate::optics::pupil::{self, Aperture, PupilWavefront};
use crate::optics::zernike;
use crate::optics::zernike::Wavefront;

/// An imaging system: focal length and aperture stop.
#[derive(Clone, Debug, PartialEq)]
pub struct System {
    /// Focal length, mm.
    pub focal_length_mm: f64,
    /// The stop.
    pub aperture: Aperture,
    /// Wavelength the wavefront coefficients are given at, nm.
    pub reference_wavelength_nm: f64,
}

impl System {
    /// Working F-number f/D.
    pub fn f_number(&self) -> f64 {
        self.focal_length_mm / self.aperture.diameter_mm
    }

    /// Incoherent cutoff frequency 1/(λ·F#), cycles/mm.
    pub fn cutoff_per_mm(&self, wavelength_nm: f64) -> f64 {
        1.0 / (wavelength_nm * 1e-6 * self.f_number())
    }
}

/// The focal-plane grid of a PSF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    /// Side, samples (a power of two, 64…4096).
    pub n: usize,
    /// Sample step, µm.
    pub step_um: f64,
}

impl Grid {
    /// Pupil sample spacing that puts wavelength `wavelength_nm` on this grid, mm.
    pub fn pupil_step_mm(&self, system: &System, wavelength_nm: f64) -> f64 {
        wavelength_nm * 1e-6 * system.focal_length_mm / (self.n as f64 * self.step_um * 1e-3)
    }

    /// Checks the grid Nyquist-samples `wavelength_nm`.
    pub fn check(&self, system: &System, wavelength_nm: f64) -> Result<()> {
        if !self.n.is_power_of_two() || !(64..=4096).contains(&self.n) {
            return Err(Error::Invalid {
                key: "optics.psf.grid_n".into(),
                message: format!("{} is not a power of two in 64…4096", self.n),
            });
        }
        let nyquist_um = 0.5 * wavelength_nm * 1e-3 * system.f_number();
        if self.step_um > nyquist_um * (1.0 + 1e-12) {
            return Err(Error::Invalid {
                key: "optics.psf.step_um".into(),
                message: format!(
                    "{} µm undersamples the PSF at {wavelength_nm} nm: Nyquist needs ≤ λ·F#/2 = {nyquist_um:.4} µm",
                    self.step_um
                ),
            });
        }
        Ok(())
    }

    /// Focal-plane coordinate of sample index `k` (the centre n/2 is 0), µm.
    pub fn coord_um(&self, k: usize) -> f64 {
        (k as f64 - (self.n / 2) as f64) * self.step_um
    }
}

/// In-place 2-D forward FFT of an n × n row-major array (rows, then columns).
pub fn fft2(data: &mut [Complex64], n: usize) {
    let t = fft2_within_transposed(data, n, 0..n);
    transpose(&t, data, n, 0..n);
}

/// [`fft2`] of an array whose rows outside `rows` are zero (their row transforms are zero and
/// are skipped: a pupil padded ≥ 2× fills at most half of them), left transposed: returns X
/// with `t[c·n + r]` = X[r][c] (the same numbers, the same operations; the transpose back is
/// left to the caller, who can often read the spectrum in this order instead). Only the rows
/// in `rows` are transposed into the column pass; the rest of it is zero.
pub fn fft2_within_transposed(
    data: &mut [Complex64],
    n: usize,
    rows: std::ops::Range<usize>,
) -> Vec<Complex64> {
    let fft = FftPlanner::<f64>::new().plan_fft_forward(n);
    data[rows.start * n..rows.end * n]
        .par_chunks_mut(n)
        .for_each(|row| fft.process(row));
    let mut t = vec![Complex64::new(0.0, 0.0); n * n];
    transpose(data, &mut t, n, rows);
    t.par_chunks_mut(n).for_each(|row| fft.process(row));
    t
}

/// `dst[c·n + r] = src[r·n + c]` for the source rows r in `rows`, in 8 × 8 blocks (two cache
/// lines of complex samples a block row; measured against 32 × 32 and 16 × 16 on the default
/// atlas build: 0.74–0.83 s against 0.94–0.98 and 0.87–0.91, BENCHMARKS.md).
fn transpose<T: Copy>(src: &[T], dst: &mut [T], n: usize, rows: std::ops::Range<usize>) {
    const B: usize = 8;
    for r0 in rows.clone().step_by(B) {
        for c0 in (0..n).step_by(B) {
            for r in r0..(r0 + B).min(rows.end) {
                for c in c0..(c0 + B).min(n) {
                    dst[c * n + r] = src[r * n + c];
                }
            }
        }
    }
}

/// `out` = the transpose of the n × n `t` (real values).
pub fn untranspose(t: &[f64], n: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * n];
    transpose(t, &mut out, n, 0..n);
    out
}

/// |F|² of a transformed pupil held transposed (`t[c·n + r]` = X[r][c]), fft-shifted so the
/// zero frequency lands at (n/2, n/2), scaled by `scale` and added to `out` (row-major).
pub fn accumulate_shifted_transposed(t: &[Complex64], n: usize, scale: f64, out: &mut [f64]) {
    let h = n / 2;
    for (c, line) in t.chunks(n).enumerate() {
        let ocol = (c + h) % n;
        for (r, z) in line.iter().enumerate() {
            out[((r + h) % n) * n + ocol] += scale * z.norm_sqr();
        }
    }
}

/// The monochromatic PSF at `wavelength_nm` on `grid`, normalised to unit sum.
pub fn monochromatic(
    system: &System,
    wavefront: &Wavefront,
    wavelength_nm: f64,
    grid: Grid,
) -> Result<Vec<f64>> {
    let mut out = vec![0.0; grid.n * grid.n];
    add_monochromatic(system, wavefront, wavelength_nm, grid, 1.0, &mut out)?;
    Ok(out)
}

/// Adds `weight`·PSF_λ (unit sum) to `out`.
pub fn add_monochromatic(
    system: &System,
    wavefront: &Wavefront,
    wavelength_nm: f64,
    grid: Grid,
    weight: f64,
    out: &mut [f64],
) -> Result<()> {
    let view = PupilWavefront::from(wavefront);
    add_monochromatic_view(system, &view, wavelength_nm, grid, weight, out)
}

/// [`add_monochromatic`] of a [`PupilWavefront`].
pub fn add_monochromatic_view(
    system: &System,
    wavefront: &PupilWavefront,
    wavelength_nm: f64,
    grid: Grid,
    weight: f64,
    out: &mut [f64],
) -> Result<()> {
    let (t, norm) = band_spectrum(system, wavefront, wavelength_nm, grid)?;
    accumulate_shifted_transposed(&t, grid.n, weight / norm, out);
    Ok(())
}

/// A spectral band of a polychromatic PSF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Band {
    /// Wavelength, nm.
    pub wavelength_nm: f64,
    /// Relative weight (detected photons).
    pub weight: f64,
}

/// `count` bands of equal width over [lo, hi] nm, at their centres, flat in photon count.
pub fn flat_bands(lo_nm: f64, hi_nm: f64, count: usize) -> Vec<Band> {
    let w = (hi_nm - lo_nm) / count as f64;
    (0..count)
        .map(|i| Band {
            wavelength_nm: lo_nm + (i as f64 + 0.5) * w,
            weight: 1.0,
        })
        .collect()
}

/// Σ w_b·PSF_b / Σ w_b on `grid`.
pub fn polychromatic(
    system: &System,
    wavefront: &Wavefront,
    bands: &[Band],
    grid: Grid,
) -> Result<Vec<f64>> {
    polychromatic_view(system, &PupilWavefront::from(wavefront), bands, grid)
}

/// [`polychromatic`] of a [`PupilWavefront`].
pub fn polychromatic_view(
    system: &System,
    wavefront: &PupilWavefront,
    bands: &[Band],
    grid: Grid,
) -> Result<Vec<f64>> {
    let total: f64 = bands.iter().map(|b| b.weight).sum();
    let mut out = vec![0.0; grid.n * grid.n];
    for b in bands {
        let w = b.weight / total;
        add_monochromatic_view(system, wavefront, b.wavelength_nm, grid, w, &mut out)?;
    }
    Ok(out)
}

/// The polychromatic PSFs of `wavefront` in several colours at once: colour c is
/// Σ_b w_cb·PSF_b / Σ_b w_cb (`colours[c]` holds one weight a band of `bands`, whose own weights
/// are unused). Each band's PSF is computed once.
pub fn polychromatic_colours(
    system: &System,
    wavefront: &PupilWavefront,
    bands: &[Band],
    colours: &[Vec<f64>],
    grid: Grid,
) -> Result<Vec<Vec<f64>>> {
    let n = grid.n;
    // Each colour is summed transposed (the spectra's order, `fft2_within_transposed`) and
    // turned back once at the end: the same sums, term by term, as adding each band's
    // unit-sum PSF (`add_monochromatic_view`) to every colour.
    let mut out_t = vec![vec![0.0; n * n]; colours.len()];
    let totals: Vec<f64> = colours.iter().map(|w| w.iter().sum()).collect();
    let mut mono_t = vec![0.0; n * n];
    let h = n / 2;
    for (b, band) in bands.iter().enumerate() {
        let (t, norm) = band_spectrum(system, wavefront, band.wavelength_nm, grid)?;
        let scale = 1.0 / norm;
        // fft-shifted, still transposed: the line of column c is row (c + h) mod n.
        for (c, line) in t.chunks(n).enumerate() {
            let o = &mut mono_t[((c + h) % n) * n..][..n];
            let (lo, hi) = line.split_at(n - h);
            o[h..]
                .iter_mut()
                .zip(lo)
                .for_each(|(o, z)| *o = scale * z.norm_sqr());
            o[..h]
                .iter_mut()
                .zip(hi)
                .for_each(|(o, z)| *o = scale * z.norm_sqr());
        }
        for (c, o) in out_t.iter_mut().enumerate() {
            let w = colours[c][b] / totals[c];
            if w != 0.0 {
                o.iter_mut().zip(&mono_t).for_each(|(o, m)| *o += w * m);
            }
        }
    }
    Ok(out_t.iter().map(|o| untranspose(o, n)).collect())
}

/// A band's transformed pupil, transposed ([`fft2_within_transposed`]), and the divisor
/// n²·energy that makes its |F|² a unit-sum PSF.
fn band_spectrum(
    system: &System,
    wavefront: &PupilWavefront,
    wavelength_nm: f64,
    grid: Grid,
) -> Result<(Vec<Complex64>, f64)> {
    grid.check(system, wavelength_nm)?;
    let step = grid.pupil_step_mm(system, wavelength_nm);
    let scale = system.reference_wavelength_nm / wavelength_nm;
    let mut p = pupil::sample_view(&system.aperture, wavefront, scale, grid.n, step);
    if p.energy == 0.0 {
        return Err(Error::Invalid {
            key: "optics.aperture".into(),
            message: "the aperture transmits nothing".into(),
        });
    }
    let t = fft2_within_transposed(&mut p.field, grid.n, p.support.clone());
    let nn = (grid.n * grid.n) as f64;
    Ok((t, nn * p.energy))
}

/// Strehl ratio |⟨A·e^{iφ}⟩|²/⟨A⟩² with piston and tilt (Z1–Z3) removed, so the peak is
/// measured wherever the image lies.
pub fn strehl(system: &System, wavefront: &Wavefront, wavelength_nm: f64) -> f64 {
    let untilted = Wavefront {
        terms: wavefront
            .terms
            .iter()
            .copied()
            .filter(|t| t.0 > 3)
            .collect(),
    };
    let n = 256;
    let step = system.aperture.diameter_mm / (n - 2) as f64;
    let p = pupil::sample(
        &system.aperture,
        &untilted,
        system.reference_wavelength_nm / wavelength_nm,
        n,
        step,
    );
    let sum: Complex64 = p.field.iter().sum();
    let amp: f64 = p.field.iter().map(|z| z.norm()).sum();
    sum.norm_sqr() / (amp * amp)
}

/// Direction of a spatial frequency.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// Along x (u): the sagittal direction of a field point on +y.
    X,
    /// Along y (v): the tangential direction of a field point on +y.
    Y,
}

/// |OTF| at `freq_per_mm` along `axis`: the pupil's autocorrelation at the shear
/// s = λ·f·ν, OTF(s) = ∫ P(u + s/2)·P*(u − s/2) du / ∫|P|² du.
///
/// For a clear circular aperture the integral over the two circles' lens-shaped overlap is
/// done by Gauss–Legendre quadrature (96 × 96 nodes, the outer variable substituted
/// v = V·sin φ to smooth the lens's ends): exact to ~1e-6 for wavefronts of a few waves. An
/// obscured or vaned aperture is sampled instead (about 400 samples across, the shear a whole
/// number of samples), good to ~2e-3.
pub fn mtf(
    system: &System,
    wavefront: &Wavefront,
    wavelength_nm: f64,
    freq_per_mm: f64,
    axis: Axis,
) -> f64 {
    otf(system, wavefront, wavelength_nm, freq_per_mm, axis).norm()
}

/// The complex OTF of [`mtf`] (its phase relative to the grid's origin, the chief ray, so that
/// bands add: OTF_poly = Σ w_b·OTF_b / Σ w_b).
pub fn otf(
    system: &System,
    wavefront: &Wavefront,
    wavelength_nm: f64,
    freq_per_mm: f64,
    axis: Axis,
) -> Complex64 {
    if freq_per_mm == 0.0 {
        return Complex64::new(1.0, 0.0);
    }
    let d = system.aperture.diameter_mm;
    let shear_mm = wavelength_nm * 1e-6 * system.focal_length_mm * freq_per_mm.abs();
    if shear_mm >= d {
        return Complex64::new(0.0, 0.0);
    }
    let scale = system.reference_wavelength_nm / wavelength_nm;
    let a = &system.aperture;
    if a.obscuration_ratio == 0.0 && (a.spider_count == 0 || a.spider_width_mm == 0.0) {
        mtf_clear(a.radius_mm(), wavefront, scale, shear_mm, axis)
    } else {
        mtf_sampled(system, wavefront, scale, shear_mm, axis)
    }
}

fn mtf_clear(r: f64, wavefront: &Wavefront, scale: f64, shear_mm: f64, axis: Axis) -> Complex64 {
    use std::f64::consts::{FRAC_PI_2, PI, TAU};
    let terms = wavefront.compiled();
    let (nodes, weights) = optics::gauss_legendre(96);
    let half = 0.5 * shear_mm;
    let big_v = (r * r - half * half).sqrt();
    let w_at = |along: f64, across: f64| {
        let (u, v) = match axis {
            Axis::X => (along, across),
            Axis::Y => (across, along),
        };
        let rho = (u.hypot(v) / r).min(1.0);
        if terms.is_empty() {
            0.0
        } else {
            zernike::eval_compiled(&terms, rho, v.atan2(u))
        }
    };
    let mut acc = Complex64::new(0.0, 0.0);
    for (xp, wp) in nodes.iter().zip(&weights) {
        let phi = FRAC_PI_2 * xp;
        let across = big_v * phi.sin();
        let dv = big_v * phi.cos() * FRAC_PI_2 * wp;
        let w = (r * r - across * across).sqrt();
        let len = w - half;
        if len <= 0.0 {
            continue;
        }
        for (xt, wt) in nodes.iter().zip(&weights) {
            let along = len * xt;
            let dw = w_at(along + half, across) - w_at(along - half, across);
            acc += Complex64::from_polar(dv * len * wt, TAU * scale * dw);
        }
    }
    acc / (PI * r * r)
}

fn mtf_sampled(
    system: &System,
    wavefront: &Wavefront,
    scale: f64,
    shear_mm: f64,
    axis: Axis,
) -> Complex64 {
    let d = system.aperture.diameter_mm;
    let k = (shear_mm / (d / 400.0)).ceil().max(1.0) as usize;
    let step = shear_mm / k as f64;
    let n = ((d / step).ceil() as usize + 4).next_multiple_of(2);
    let p = pupil::sample(&system.aperture, wavefront, scale, n, step);
    let mut acc = Complex64::new(0.0, 0.0);
    for r in 0..n {
        for c in 0..n {
            let (r2, c2) = match axis {
                Axis::X => (r, c + k),
                Axis::Y => (r + k, c),
            };
            if r2 >= n || c2 >= n {
                continue;
            }
            acc += p.field[r2 * n + c2] * p.field[r * n + c].conj();
        }
    }
    acc / p.energy
}

/// The diffraction-limited MTF of a clear circular aperture: (2/π)(acos x − x·√(1 − x²)),
/// x = ν/ν_c.
pub fn diffraction_mtf(freq_per_mm: f64, cutoff_per_mm: f64) -> f64 {
    let x = (freq_per_mm / cutoff_per_mm).abs();
    if x >= 1.0 {
        0.0
    } else {
        std::f64::consts::FRAC_2_PI * (x.acos() - x * (1.0 - x * x).sqrt())
    }
}

/// Airy encircled energy 1 − J0(v)² − J1(v)², v = π·r/(λ·F#).
pub fn airy_encircled_energy(radius_um: f64, wavelength_nm: f64, f_number: f64) -> f64 {
    let v = std::f64::consts::PI * radius_um / (wavelength_nm * 1e-3 * f_number);
    1.0 - libm::j0(v).powi(2) - libm::j1(v).powi(2)
}

/// Centroid of a PSF grid, µm from the grid's centre (x, y).
pub fn centroid_um(psf: &[f64], grid: Grid) -> (f64, f64) {
    let n = grid.n;
    let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for (r, line) in psf.chunks(n).enumerate() {
        for (c, &v) in line.iter().enumerate() {
            s += v;
            sx += v * grid.coord_um(c);
            sy += v * grid.coord_um(r);
        }
    }
    (sx / s, sy / s)
}

/// Energy within radius `radius_um` of (cx, cy) µm, each sample standing for its cell (cells
/// cut by the circle are split by 8 × 8 sub-samples).
pub fn encircled_energy(psf: &[f64], grid: Grid, cx: f64, cy: f64, radius_um: f64) -> f64 {
    let n = grid.n;
    let h = grid.step_um;
    let half_diag = h * std::f64::consts::FRAC_1_SQRT_2;
    let mut e = 0.0;
    for (r, line) in psf.chunks(n).enumerate() {
        let y = grid.coord_um(r) - cy;
        if y.abs() - h > radius_um {
            continue;
        }
        for (c, &v) in line.iter().enumerate() {
            let x = grid.coord_um(c) - cx;
            let d = x.hypot(y);
            if d - half_diag > radius_um {
                continue;
            }
            if d + half_diag <= radius_um {
                e += v;
                continue;
            }
            let mut inside = 0u32;
            for a in 0..8 {
                for b in 0..8 {
                    let sx = x + ((a as f64 + 0.5) / 8.0 - 0.5) * h;
                    let sy = y + ((b as f64 + 0.5) / 8.0 - 0.5) * h;
                    if sx * sx + sy * sy <= radius_um * radius_um {
                        inside += 1;
                    }
                }
            }
            e += v * f64::from(inside) / 64.0;
        }
    }
    e
}

/// Radius holding `fraction` of the energy around the PSF's centroid, µm (bisection to
/// 1e-4 µm).
pub fn encircled_radius_um(psf: &[f64], grid: Grid, fraction: f64) -> f64 {
    let (cx, cy) = centroid_um(psf, grid);
    let (mut lo, mut hi) = (0.0, 0.5 * grid.n as f64 * grid.step_um);
    while hi - lo > 1e-4 {
        let mid = 0.5 * (lo + hi);
        if encircled_energy(psf, grid, cx, cy, mid) < fraction {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The MTF of a PSF grid along `axis` at the grid frequencies k/(n·Δx), k = 0…n/2: the modulus
/// of its 2-D DFT on the axis (for a 2×-padded pupil this is the pupil's exact discrete
/// autocorrelation).
pub fn grid_mtf(psf: &[f64], grid: Grid, axis: Axis) -> Vec<(f64, f64)> {
    let n = grid.n;
    // The line spread function (projection onto the axis), then its 1-D DFT.
    let mut lsf = vec![Complex64::new(0.0, 0.0); n];
    for (r, line) in psf.chunks(n).enumerate() {
        for (c, &v) in line.iter().enumerate() {
            match axis {
                Axis::X => lsf[c].re += v,
                Axis::Y => lsf[r].re += v,
            }
        }
    }
    FftPlanner::<f64>::new()
        .plan_fft_forward(n)
        .process(&mut lsf);
    let dc = lsf[0].norm();
    let df = 1.0 / (n as f64 * grid.step_um * 1e-3);
    (0..=n / 2)
        .map(|k| (k as f64 * df, lsf[k].norm() / dc))
        .collect()
}
