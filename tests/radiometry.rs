//! Radiometric consistency (issue #19, item 3): a V = 5 star of one spectrum gives the same
//! electrons, within 1 %, as a `sky`-source star (in orbit: the sensor's lens only), as a rig
//! pinhole after its ND (set from the sensor's own band), and as a `list` star (the zero point
//! derived from the sensor), all against a numerical integration written here: Planck's law in
//! photons, scaled to V through Bessell's passband weighted by λ for photon counting, times the
//! lens transmission, the QE and the pupil's area, integrated by Simpson's rule.
//!
//! Each old error of the chain shows against it: the collimator × window applied again to the
//! rig's light (−18 %), the ND matched in Johnson V (−22 % for this star), the fixed zero point
//! of a 100 mm pupil (×11.5), or the energy passband used as a photon one (~1–2 %).

use std::path::Path;

use starplate::config::Config;
use starplate::sky::photometry::{teff_from_bv, DEFAULT_QE, V0_PHOTON_FLUX_550, V_BAND};

const V: f64 = 5.0;
const B_V: f64 = 0.65;

/// Linear interpolation in a sorted table, flat beyond its ends (written here, not the
/// library's).
fn lerp(t: &[(f64, f64)], x: f64) -> f64 {
    if x <= t[0].0 {
        return t[0].1;
    }
    if x >= t[t.len() - 1].0 {
        return t[t.len() - 1].1;
    }
    let i = t.iter().position(|p| p.0 > x).unwrap() - 1;
    t[i].1 + (t[i + 1].1 - t[i].1) * (x - t[i].0) / (t[i + 1].0 - t[i].0)
}

/// Simpson's rule on [a, b] with n (even) intervals.
fn simpson(a: f64, b: f64, n: usize, f: impl Fn(f64) -> f64) -> f64 {
    let h = (b - a) / n as f64;
    let mut s = f(a) + f(b);
    for i in 1..n {
        s += f(a + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    s * h / 3.0
}

/// Photons s⁻¹ m⁻² sr⁻¹ nm⁻¹ of a black body at `t_k` (Planck: 2c/λ⁴ / (e^{hc/λkT} − 1)).
fn planck_photons(l_nm: f64, t_k: f64) -> f64 {
    let (h, c, k) = (6.626_070_15e-34, 299_792_458.0, 1.380_649e-23);
    let l = l_nm * 1e-9;
    2.0 * c / l.powi(4) / ((h * c / (l * k * t_k)).exp() - 1.0) * 1e-9
}

/// The electrons of the test's star through the default sensor in the default exposure.
fn expected_electrons(cfg: &Config) -> f64 {
    let t = teff_from_bv(B_V);
    // Scale the black body so that its V-band photon average (R(λ)·λ weights) is the zero
    // point's 10^(−0.4 V).
    let w = |l: f64| lerp(&V_BAND, l) * l;
    let avg =
        simpson(470.0, 700.0, 460, |l| w(l) * planck_photons(l, t)) / simpson(470.0, 700.0, 460, w);
    let scale = V0_PHOTON_FLUX_550 * 10f64.powf(-0.4 * V) / avg;
    let s = &cfg.sensor;
    let area = std::f64::consts::PI * (0.5e-3 * s.aperture_diameter_mm).powi(2);
    let per_s = simpson(400.0, 1100.0, 1400, |l| {
        scale * planck_photons(l, t) * s.optics_transmission * lerp(&DEFAULT_QE, l)
    });
    per_s * area * cfg.detector.exposure_s
}

fn sky_star(source: &str) -> (Config, f64) {
    let toml = format!(
        "[scene]\nkind = \"sky\"\n[pointing]\nsource = \"{source}\"\n\
         [plate]\nkind = \"single\"\nv_mag = {V}\nb_v = {B_V}\n\
         [rig]\nnd_step_od = 1e-6\nnd_slope_per_1000nm = 0.0\n"
    );
    let cfg = Config::from_toml(&toml, Path::new("radiometry.toml")).unwrap();
    let stars = starplate::scene::build(&cfg.scene_spec()).unwrap();
    assert_eq!(stars.len(), 1, "{stars:?}");
    (cfg, stars[0].electrons_e)
}

#[test]
fn a_v5_star_gives_the_same_electrons_in_orbit_on_the_rig_and_in_a_list() {
    let (cfg, in_orbit) = sky_star("sky");
    let want = expected_electrons(&cfg);
    let (_, on_rig) = sky_star("rig");
    let list = Config::from_toml(
        &format!(
            "[scene]\nkind = \"list\"\nstars = [{{ x_px = 100.0, y_px = 100.0, mag = {V} }}]\n"
        ),
        Path::new("list.toml"),
    )
    .unwrap();
    let listed = starplate::scene::build(&list.scene_spec()).unwrap()[0].electrons_e;
    eprintln!(
        "V = {V}, B−V = {B_V}: integrated {want:.1} e⁻; sky source {in_orbit:.1}, rig {on_rig:.1}, list {listed:.1}"
    );
    for (what, got) in [("sky source", in_orbit), ("rig", on_rig), ("list", listed)] {
        assert!(
            (got / want - 1.0).abs() < 0.01,
            "{what}: {got} e⁻ against {want} e⁻ ({:+.2} %)",
            100.0 * (got / want - 1.0)
        );
    }
    // Self-test: the old double-counted collimator × window (0.9 × 0.92) is told apart.
    assert!((0.828 * on_rig / want - 1.0).abs() > 0.05);
}

#[test]
fn a_reference_measured_at_the_plate_loses_the_collimator_and_window_once() {
    let (_, at_sensor) = sky_star("rig");
    let toml = format!(
        "[scene]\nkind = \"sky\"\n[plate]\nkind = \"single\"\nv_mag = {V}\nb_v = {B_V}\n\
         [rig]\nnd_step_od = 1e-6\nnd_slope_per_1000nm = 0.0\nreference_measured_at = \"plate\"\n\
         reference_v_mag = -4.0\n"
    );
    let cfg = Config::from_toml(&toml, Path::new("plate.toml")).unwrap();
    let e = starplate::scene::build(&cfg.scene_spec()).unwrap()[0].electrons_e;
    // The ND makes up for the losses: the star's electrons do not change (only the source's
    // brightness, hence the OD, does).
    assert!((e / at_sensor - 1.0).abs() < 1e-3, "{e} vs {at_sensor}");
}
