//! The Cramér–Rao lower bound on a star's position.
//!
//! For independent pixels with mean μᵢ(θ) and variance vᵢ, the Fisher information is
//! Iⱼₖ = Σᵢ (∂μᵢ/∂θⱼ)(∂μᵢ/∂θₖ)/vᵢ (Winick, "Cramér–Rao lower bounds on the performance of
//! charge-coupled-device optical position estimators", JOSA A 3, 1809, 1986). The pixel's
//! count is Poisson plus Gaussian read noise plus ADC rounding; we use the shifted-Poisson
//! approximation vᵢ = μᵢ + σ_read² + g²/12 (Huang et al., Nature Methods 10, 653, 2013),
//! exact for pure Poisson and accurate within a few per cent otherwise. μᵢ = F·Pᵢ(x, y) + b
//! with Pᵢ the pixel-integrated PSF. θ = (x, y, F) and, when the estimator fits it, b: the
//! bound inverts the whole matrix, so unknown flux and background cost what they cost. For a
//! well-sampled Gaussian without background or read noise the bound tends to σ²/N per axis
//! (Mortensen et al., Nature Methods 7, 377, 2010), which the tests check.
//! Everything here is in electrons.

use crate::centroid::fit::PsfModel;
use crate::centroid::linalg::spd_inverse;

/// The star and the noise around it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrlbInput {
    /// Sub-pixel position of the star relative to the centre of its pixel, px.
    pub phase_x_px: f64,
    /// Same in y, px.
    pub phase_y_px: f64,
    /// Total electrons of the star.
    pub flux_e: f64,
    /// Background electrons per pixel.
    pub background_e: f64,
    /// Read noise σ, e⁻.
    pub read_noise_e: f64,
    /// Gain, e⁻/ADU (ADC rounding adds g²/12 e⁻²; 0 for none).
    pub gain_e_per_adu: f64,
    /// Whether the background is a parameter to estimate.
    pub fit_background: bool,
}

/// The bound's 1σ on x and y, px, summing pixels within ±`half_px` of the star.
pub fn crlb_position(psf: &dyn PsfModel, c: &CrlbInput, half_px: i64) -> (f64, f64) {
    let n = if c.fit_background { 4 } else { 3 };
    let floor = c.read_noise_e.powi(2) + c.gain_e_per_adu.powi(2) / 12.0;
    let mut fisher = vec![0.0; n * n];
    let mut g = [0.0; 4];
    for j in -half_px..=half_px {
        for i in -half_px..=half_px {
            let [p, dpx, dpy] = psf.pixel(i as f64 - c.phase_x_px, j as f64 - c.phase_y_px);
            let mu = c.flux_e * p + c.background_e;
            let v = (mu + floor).max(1e-300);
            // ∂μ/∂x = −F·∂P/∂dx (dx = pixel − star).
            g[0] = -c.flux_e * dpx;
            g[1] = -c.flux_e * dpy;
            g[2] = p;
            g[3] = 1.0;
            for a in 0..n {
                for b in 0..n {
                    fisher[a * n + b] += g[a] * g[b] / v;
                }
            }
        }
    }
    match spd_inverse(&fisher, n) {
        Some(inv) => (inv[0].sqrt(), inv[n + 1].sqrt()),
        None => (f64::INFINITY, f64::INFINITY),
    }
}

/// The SNR of a star of `flux_e` over a per-pixel variance `pixel_var_e2` (background + read
/// noise + rounding), through the noise-equivalent area 4πσ² of a Gaussian PSF of width σ:
/// SNR = N/√(N + 4πσ²·v) (King, PASP 95, 163, 1983, for the area).
pub fn snr_of_flux(flux_e: f64, pixel_var_e2: f64, sigma_px: f64) -> f64 {
    let area = 4.0 * std::f64::consts::PI * (sigma_px * sigma_px + 1.0 / 12.0);
    flux_e / (flux_e + area * pixel_var_e2).sqrt()
}

/// The flux with SNR `snr` (inverse of [`snr_of_flux`]).
pub fn flux_of_snr(snr: f64, pixel_var_e2: f64, sigma_px: f64) -> f64 {
    let area = 4.0 * std::f64::consts::PI * (sigma_px * sigma_px + 1.0 / 12.0);
    let s2 = snr * snr;
    0.5 * (s2 + (s2 * s2 + 4.0 * s2 * area * pixel_var_e2).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::centroid::fit::GaussianPsf;

    fn input(flux: f64) -> CrlbInput {
        CrlbInput {
            phase_x_px: 0.13,
            phase_y_px: -0.31,
            flux_e: flux,
            background_e: 0.0,
            read_noise_e: 0.0,
            gain_e_per_adu: 0.0,
            fit_background: false,
        }
    }

    #[test]
    fn well_sampled_gaussian_without_background_is_sigma_squared_over_n() {
        // σ = 3 px: pixelisation adds 1/12 px² to σ² (0.9 %); the ±30 px box holds all but
        // e^(−50) of the flux.
        let (s, n) = (3.0, 1e4);
        let (bx, by) = crlb_position(&GaussianPsf { sigma_px: s }, &input(n), 30);
        let want = s / n.sqrt();
        assert!((bx / want - 1.0).abs() < 0.02, "x {bx} vs {want}");
        assert!((by / want - 1.0).abs() < 0.02, "y {by} vs {want}");
        // Self-test: the bound for twice the flux is √2 smaller, so the comparison must fail.
        let (b2, _) = crlb_position(&GaussianPsf { sigma_px: s }, &input(2.0 * n), 30);
        assert!((b2 / want - 1.0).abs() > 0.2);
    }

    #[test]
    fn background_and_read_noise_raise_the_bound() {
        let psf = GaussianPsf { sigma_px: 1.0 };
        let (a, _) = crlb_position(&psf, &input(1e3), 8);
        let noisy = CrlbInput {
            background_e: 10.0,
            read_noise_e: 8.0,
            gain_e_per_adu: 6.0,
            fit_background: true,
            ..input(1e3)
        };
        let (b, _) = crlb_position(&psf, &noisy, 8);
        assert!(b > 1.5 * a, "{a} {b}");
    }

    #[test]
    fn snr_and_flux_are_inverse() {
        let f = flux_of_snr(20.0, 77.0, 1.0);
        assert!((snr_of_flux(f, 77.0, 1.0) - 20.0).abs() < 1e-9);
    }
}
