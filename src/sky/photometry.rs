//! Photometry: catalogue magnitudes → spectra → electrons.
//!
//! - **V from Hp**: V − Hp as a function of B−V from Bessell (PASP 112, 961, 2000, Table 2, B–G
//!   dwarfs and K–M giants), whose argument BT−VT is turned into Johnson B−V by the same
//!   table's Δ(B−V) column. Held constant beyond its end (B−V > 1.03); the table's author gives
//!   ~0.01 mag for normal stars, and the brightest stars (Vega: V − Hp = −0.057 against the
//!   table's −0.010) show larger deviations.
//! - **Teff from B−V**: Ballesteros (EPL 97, 34008, 2012):
//!   T = 4600 K·(1/(0.92(B−V) + 1.7) + 1/(0.92(B−V) + 0.62)).
//! - **Spectrum**: a black body of that temperature, photon units.
//! - **Zero point**: a V = 0 star has a photon flux density of 1.0054e8 photons s⁻¹ m⁻² nm⁻¹
//!   at 550 nm (fλ = 3.631e-11 W m⁻² nm⁻¹, Bessell, Castelli & Plez, A&A 333, 231, 1998,
//!   Table A2; ×λ/hc). A star's black body is scaled so that its photon flux density averaged
//!   over the Johnson V passband (Bessell, PASP 102, 1181, 1990, Table 2) equals
//!   1.0054e8·10^(−0.4 V). Bessell's passbands are energy responses R(λ); counting photons,
//!   the average weights them by λ (Bessell & Murphy, PASP 124, 140, 2012, eq. A11):
//!   N̄ = ∫N·R·λ dλ / ∫R·λ dλ.
//! - **Instrumental magnitude** of a spectrum at the sensor: m_inst = −2.5·log10 ∫N·QE dλ over
//!   400–1100 nm ([`instrumental_mag`]; the lens's flat transmission cancels in differences).
//! - **Electrons** = ∫ N(λ)·T(λ)·QE(λ) dλ × aperture area × exposure, per band over
//!   400–1100 nm (trapezoid rule on a 1 nm grid).

/// Planck constant, J s.
pub const H_J_S: f64 = 6.626_070_15e-34;
/// Speed of light, m/s.
pub const C_M_S: f64 = 299_792_458.0;
/// Boltzmann constant, J/K.
pub const K_J_K: f64 = 1.380_649e-23;
/// Stefan–Boltzmann constant, W m⁻² K⁻⁴.
pub const SIGMA_SB: f64 = 5.670_374_419e-8;
/// Photon flux density of a V = 0 star at 550 nm, photons s⁻¹ m⁻² nm⁻¹.
pub const V0_PHOTON_FLUX_550: f64 = 3.631e-11 * 550e-9 / (H_J_S * C_M_S);
/// The simulated band, nm.
pub const BAND_NM: (f64, f64) = (400.0, 1100.0);

/// Linear interpolation in a table of (x, y) sorted by x; flat beyond its ends.
pub fn interp(table: &[(f64, f64)], x: f64) -> f64 {
    let n = table.len();
    if x <= table[0].0 {
        return table[0].1;
    }
    if x >= table[n - 1].0 {
        return table[n - 1].1;
    }
    let i = table.partition_point(|p| p.0 <= x) - 1;
    let (a, b) = (table[i], table[i + 1]);
    a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0)
}

/// Bessell (2000) Table 2: (B−V Johnson, V − Hp), B−V = (BT−VT) + Δ(B−V).
const V_MINUS_HP: [(f64, f64); 30] = [
    (-0.219, 0.066),
    (-0.179, 0.051),
    (-0.139, 0.036),
    (-0.095, 0.021),
    (-0.048, 0.006),
    (-0.005, -0.011),
    (0.040, -0.025),
    (0.083, -0.038),
    (0.130, -0.048),
    (0.179, -0.058),
    (0.227, -0.069),
    (0.275, -0.079),
    (0.325, -0.087),
    (0.374, -0.094),
    (0.420, -0.101),
    (0.465, -0.108),
    (0.505, -0.114),
    (0.549, -0.120),
    (0.590, -0.127),
    (0.632, -0.131),
    (0.674, -0.134),
    (0.715, -0.137),
    (0.756, -0.142),
    (0.796, -0.147),
    (0.837, -0.151),
    (0.878, -0.155),
    (0.919, -0.158),
    (0.958, -0.157),
    (0.996, -0.160),
    (1.034, -0.162),
];

/// Johnson V from Hp and B−V.
pub fn v_from_hp(hp: f64, b_v: f64) -> f64 {
    hp + interp(&V_MINUS_HP, b_v)
}

/// Effective temperature from B−V (Ballesteros 2012), K; B−V clamped to [−0.4, 2.5].
pub fn teff_from_bv(b_v: f64) -> f64 {
    let x = 0.92 * b_v.clamp(-0.4, 2.5);
    4600.0 * (1.0 / (x + 1.7) + 1.0 / (x + 0.62))
}

/// Black-body spectral radiance, W m⁻² sr⁻¹ per m of wavelength.
pub fn planck_radiance(lambda_m: f64, t_k: f64) -> f64 {
    let x = H_J_S * C_M_S / (lambda_m * K_J_K * t_k);
    2.0 * H_J_S * C_M_S * C_M_S / lambda_m.powi(5) / x.exp_m1()
}

/// Black-body photon radiance, photons s⁻¹ m⁻² sr⁻¹ nm⁻¹.
pub fn planck_photons_per_nm(lambda_nm: f64, t_k: f64) -> f64 {
    let l = lambda_nm * 1e-9;
    planck_radiance(l, t_k) * l / (H_J_S * C_M_S) * 1e-9
}

/// Johnson V passband (Bessell 1990, Table 2), relative response.
pub const V_BAND: [(f64, f64); 24] = [
    (470.0, 0.000),
    (480.0, 0.030),
    (490.0, 0.163),
    (500.0, 0.458),
    (510.0, 0.780),
    (520.0, 0.967),
    (530.0, 1.000),
    (540.0, 0.973),
    (550.0, 0.898),
    (560.0, 0.792),
    (570.0, 0.684),
    (580.0, 0.574),
    (590.0, 0.461),
    (600.0, 0.359),
    (610.0, 0.270),
    (620.0, 0.197),
    (630.0, 0.135),
    (640.0, 0.081),
    (650.0, 0.045),
    (660.0, 0.025),
    (670.0, 0.017),
    (680.0, 0.013),
    (690.0, 0.009),
    (700.0, 0.000),
];

/// V-band average of a photon spectrum (photons s⁻¹ m⁻² nm⁻¹ in, same out), the energy
/// passband weighted by λ for photon counting.
pub fn v_band_average(spectrum: impl Fn(f64) -> f64) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..=230 {
        let l = 470.0 + i as f64;
        // R(λ)·λ: the energy response as a photon-counting one.
        let w = interp(&V_BAND, l) * l;
        num += w * spectrum(l);
        den += w;
    }
    num / den
}

/// B−V of the reference spectrum that derives the zero point of `random` and `list` scenes: a
/// solar-type star (the Sun's B−V = 0.65, e.g. Allen's Astrophysical Quantities, 4th ed.,
/// §14.7; star trackers quote sensitivities for such stars). Our choice, stated.
pub const REFERENCE_B_V: f64 = 0.65;

/// Electrons per second that a V = 0 star of the reference spectrum ([`REFERENCE_B_V`]) gives a
/// sensor of quantum efficiency `qe`, lens transmission `transmission` and entrance pupil
/// `aperture_mm`: ∫ N·T·QE dλ over 400–1100 nm × the pupil's area, as a `sky`-source star.
pub fn zero_point_e_per_s(qe: &[(f64, f64)], transmission: f64, aperture_mm: f64) -> f64 {
    let star = StarSpectrum::new(0.0, teff_from_bv(REFERENCE_B_V));
    let area_m2 = std::f64::consts::PI * (0.5e-3 * aperture_mm).powi(2);
    let (a, b) = BAND_NM;
    integrate_nm(a, b, |l| star.at(l) * transmission * interp(qe, l)) * area_m2
}

/// The instrumental magnitude of the photon spectrum `spectrum` (photons s⁻¹ m⁻² nm⁻¹) for a
/// sensor of quantum efficiency `qe`: −2.5·log10 ∫ N·QE dλ over 400–1100 nm (1 nm trapezoids).
pub fn instrumental_mag(spectrum: impl Fn(f64) -> f64, qe: &[(f64, f64)]) -> f64 {
    let (a, b) = BAND_NM;
    -2.5 * integrate_nm(a, b, |l| spectrum(l) * interp(qe, l)).log10()
}

/// A typical front-illuminated CCD's quantum efficiency over 400–1100 nm (our assumption,
/// shaped after published curves of front-illuminated full-frame CCDs: ~0.2 in the blue where
/// the gate electrodes absorb, a 0.5 plateau at 650–700 nm, falling to the silicon band gap at
/// 1.1 µm).
pub const DEFAULT_QE: [(f64, f64); 15] = [
    (400.0, 0.20),
    (450.0, 0.30),
    (500.0, 0.38),
    (550.0, 0.44),
    (600.0, 0.48),
    (650.0, 0.50),
    (700.0, 0.50),
    (750.0, 0.46),
    (800.0, 0.40),
    (850.0, 0.32),
    (900.0, 0.24),
    (950.0, 0.15),
    (1000.0, 0.07),
    (1050.0, 0.02),
    (1100.0, 0.005),
];

/// A star's photon spectrum at the telescope: photons s⁻¹ m⁻² nm⁻¹.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StarSpectrum {
    /// Black-body temperature, K.
    pub teff_k: f64,
    /// Scale from photon radiance to photon flux density (the star's solid angle).
    pub scale: f64,
}

impl StarSpectrum {
    /// The black body of `teff_k` scaled to Johnson magnitude `v_mag`.
    pub fn new(v_mag: f64, teff_k: f64) -> Self {
        let unit = v_band_average(|l| planck_photons_per_nm(l, teff_k));
        Self {
            teff_k,
            scale: V0_PHOTON_FLUX_550 * 10f64.powf(-0.4 * v_mag) / unit,
        }
    }

    /// Photon flux density at `lambda_nm`.
    pub fn at(&self, lambda_nm: f64) -> f64 {
        self.scale * planck_photons_per_nm(lambda_nm, self.teff_k)
    }
}

/// Integrates `f` over [a, b] nm by the trapezoid rule on a 1 nm grid.
pub fn integrate_nm(a: f64, b: f64, f: impl Fn(f64) -> f64) -> f64 {
    let n = ((b - a).round() as usize).max(1);
    let h = (b - a) / n as f64;
    let mut s = 0.5 * (f(a) + f(b));
    for i in 1..n {
        s += f(a + i as f64 * h);
    }
    s * h
}

/// The rms wavelength of the electrons a photon spectrum gives through `throughput(λ)`
/// (transmission × QE) over 400–1100 nm: √(∫λ²·N·T dλ / ∫N·T dλ), nm (1 nm trapezoids).
///
/// The PSF atlas picks a star's colour by it. A polychromatic PSF is Σ_b w_b·PSF_b, so its
/// second moment is Σ_b w_b·M_b; diffraction makes M_b grow as λ_b² and a geometric aberration
/// adds a part free of λ (M_b ≈ a·λ_b² + g), so two spectra of equal ⟨λ²⟩ give PSFs of equal
/// second moment, whatever their shapes (a rig's narrow LED × filter band, a star's black
/// body).
pub fn rms_wavelength_nm(spectrum: impl Fn(f64) -> f64, throughput: impl Fn(f64) -> f64) -> f64 {
    let (a, b) = BAND_NM;
    let n = integrate_nm(a, b, |l| spectrum(l) * throughput(l));
    let n2 = integrate_nm(a, b, |l| l * l * spectrum(l) * throughput(l));
    (n2 / n).sqrt()
}

/// Photon weights of a spectrum through `throughput` in `count` equal-width bands over
/// [lo, hi] nm (the PSF's bands, `[optics.bands]`), normalised to unit sum.
pub fn band_weights(
    spectrum: impl Fn(f64) -> f64,
    throughput: impl Fn(f64) -> f64,
    lo_nm: f64,
    hi_nm: f64,
    count: usize,
) -> Vec<f64> {
    let w = (hi_nm - lo_nm) / count as f64;
    let v: Vec<f64> = (0..count)
        .map(|i| {
            let a = lo_nm + i as f64 * w;
            integrate_nm(a, a + w, |l| spectrum(l) * throughput(l))
        })
        .collect();
    let total: f64 = v.iter().sum();
    v.into_iter().map(|x| x / total).collect()
}

/// Equal-width bands over 400–1100 nm.
pub fn bands(n: usize) -> Vec<(f64, f64)> {
    let (a, b) = BAND_NM;
    let w = (b - a) / n.max(1) as f64;
    (0..n.max(1))
        .map(|i| (a + i as f64 * w, a + (i + 1) as f64 * w))
        .collect()
}

/// Electrons per band of a photon spectrum through `throughput(λ)` (transmission × QE)
/// over `area_m2` and `exposure_s`.
pub fn electrons_per_band(
    spectrum: impl Fn(f64) -> f64,
    throughput: impl Fn(f64) -> f64,
    area_m2: f64,
    exposure_s: f64,
    bands: &[(f64, f64)],
) -> Vec<f64> {
    bands
        .iter()
        .map(|&(a, b)| integrate_nm(a, b, |l| spectrum(l) * throughput(l)) * area_m2 * exposure_s)
        .collect()
}

/// The reference spectrum's photon spectrum (unit scale: only its shape is used): a black body
/// of B−V = [`REFERENCE_B_V`].
pub fn reference_spectrum() -> impl Fn(f64) -> f64 {
    black_body(teff_from_bv(REFERENCE_B_V))
}

/// A black body's photon spectrum of temperature `teff_k` (unit scale).
pub fn black_body(teff_k: f64) -> impl Fn(f64) -> f64 {
    move |l| planck_photons_per_nm(l, teff_k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_v0_a0_star_has_the_zero_point_photon_flux() {
        // B−V = 0 (A0 V): its black body scaled to V = 0 gives the zero point at 550 nm within
        // 1 %: the V-band average and the 550-nm value differ by the spectrum's curvature.
        let s = StarSpectrum::new(0.0, teff_from_bv(0.0));
        let r = s.at(550.0) / V0_PHOTON_FLUX_550;
        assert!((r - 1.0).abs() < 0.01, "ratio {r}");
        // Self-test that must fail: V = 0.05 is 4.5 % fainter, outside the 1 % band.
        let off = StarSpectrum::new(0.05, teff_from_bv(0.0)).at(550.0) / V0_PHOTON_FLUX_550;
        assert!((off - 1.0).abs() > 0.01);
        // 2.5 mag is a factor 10.
        let f = StarSpectrum::new(2.5, teff_from_bv(0.0)).at(550.0);
        assert!((f / s.at(550.0) - 0.1).abs() < 1e-12);
        // About 1000 photons cm⁻² s⁻¹ Å⁻¹ (the classic figure).
        assert!(
            (V0_PHOTON_FLUX_550 / 1e8 - 1.0).abs() < 0.01,
            "{V0_PHOTON_FLUX_550}"
        );
    }

    #[test]
    fn electrons_scale_with_magnitude() {
        let qe = |l: f64| interp(&DEFAULT_QE, l);
        let bands = bands(7);
        let e = |m: f64| -> f64 {
            electrons_per_band(
                |l| StarSpectrum::new(m, 6000.0).at(l),
                qe,
                1e-3,
                0.1,
                &bands,
            )
            .iter()
            .sum()
        };
        let (a, b) = (e(3.0), e(5.5));
        assert!((b / a / 10f64.powf(-1.0) - 1.0).abs() < 1e-6, "{a} {b}");
    }

    #[test]
    fn black_body_integrates_to_sigma_t4_over_pi() {
        let t = 5772.0;
        // ∫ B_λ dλ over 50 nm – 200 µm on a log grid (Simpson); the tails beyond hold < 1e-6.
        let (a, b) = (50e-9f64.ln(), 200e-6f64.ln());
        let n = 20000;
        let h = (b - a) / n as f64;
        let f = |u: f64| planck_radiance(u.exp(), t) * u.exp();
        let mut s = f(a) + f(b);
        for i in 1..n {
            s += f(a + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        let total = s * h / 3.0;
        let want = SIGMA_SB * t.powi(4) / std::f64::consts::PI;
        assert!((total / want - 1.0).abs() < 1e-4, "{total} vs {want}");
    }

    #[test]
    fn v_from_hp_and_teff_follow_their_tables() {
        // Procyon (B−V 0.43, Hp 0.4607, V 0.34) and Arcturus (1.24, 0.1114, −0.05).
        assert!((v_from_hp(0.4607, 0.432) - 0.34).abs() < 0.03);
        assert!((v_from_hp(0.1114, 1.239) + 0.05).abs() < 0.03);
        // The Sun: B−V 0.65 → ~5800 K; Vega-like B−V 0 → ~10,100 K.
        assert!(
            (teff_from_bv(0.65) - 5800.0).abs() < 150.0,
            "{}",
            teff_from_bv(0.65)
        );
        assert!((teff_from_bv(0.0) - 10125.0).abs() < 50.0);
    }
}
