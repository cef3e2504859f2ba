//! Motion smear and the rolling shutter (`model::motion`) in rendered frames: a smear at rate ω
//! over exposure T has the predicted length in pixels and conserves flux, on both backends.

mod common;

use common::{gpu, noiseless_detector};
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::model::motion::Motion;
use starplate::model::star::StarOnDetector;
use starplate::optics::geometry::Camera;
use starplate::render::render_cpu;

const W: u32 = 192;
const H: u32 = 96;
const F_PX: f64 = 3000.0;

fn motion(rate: [f64; 3], row_time_s: f64) -> Motion {
    Motion {
        rate_rad_per_s: rate,
        exposure_s: 0.2,
        row_time_s,
        camera: Camera::centred(F_PX / 1000.0, 1.0, W, H),
    }
}

/// The expected image's total and its second central moments along x and y.
fn moments(img: &[f32]) -> (f64, f64, f64, f64, f64) {
    let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for (i, v) in img.iter().enumerate() {
        let (x, y, v) = (
            (i % W as usize) as f64,
            (i / W as usize) as f64,
            f64::from(*v),
        );
        s += v;
        sx += v * x;
        sy += v * y;
    }
    let (mx, my) = (sx / s, sy / s);
    let (mut vx, mut vy) = (0.0, 0.0);
    for (i, v) in img.iter().enumerate() {
        let (x, y, v) = (
            (i % W as usize) as f64,
            (i / W as usize) as f64,
            f64::from(*v),
        );
        vx += v * (x - mx).powi(2);
        vy += v * (y - my).powi(2);
    }
    (s, mx, my, vx / s, vy / s)
}

fn render(stars: &[StarOnDetector]) -> Vec<f32> {
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: W,
        height_px: H,
        stars,
        detector: noiseless_detector(),
        seed: 1,
        frame: 0,
    };
    let opts = RenderOptions {
        want_expected: true,
        poison: true,
    };
    let cpu = render_cpu(&spec, &opts).expected_e.unwrap();
    if let Some(mut g) = gpu() {
        let e = g.render(&spec, &opts).unwrap().expected_e.unwrap();
        let worst = e
            .iter()
            .zip(&cpu)
            .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
            .fold(0f32, f32::max);
        // The star pass's GPU/CPU tolerance (tests/star_pass.rs): f32 erf differences.
        assert!(worst < 1e-4, "GPU vs CPU smeared frame: {worst}");
    }
    cpu
}

#[test]
fn a_smear_has_the_predicted_length_and_conserves_flux() {
    let star = StarOnDetector {
        x_px: 0.5 * (f64::from(W) - 1.0),
        y_px: 0.5 * (f64::from(H) - 1.0),
        electrons_e: 1e6,
        sigma_px: 1.2,
        colour_nm: None,
    };
    let (s0, _, _, vx0, vy0) = moments(&render(&[star]));
    // About +Z at ω: the trail runs along the columns, length 2 f tan(ωT/2) ≈ f ω T.
    let omega = 0.1;
    let m = motion([0.0, 0.0, omega], 0.0);
    let subs = m.smear(&star);
    let (s, mx, _, vx, vy) = moments(&render(&subs));
    let want = 2.0 * F_PX * (omega * 0.1f64).tan();
    // A uniform trail of length L adds L²/12 to the variance along it (the PSF's and the
    // pixels' own variance is the still star's).
    let len = (12.0 * (vx - vx0)).sqrt();
    eprintln!(
        "smear: predicted {want:.4} px, measured {len:.4} px ({} sub-stars)",
        subs.len()
    );
    // 1e-3: K sub-stars shrink the variance by 1 − 1/K² (9e-6 of L here) and the positions
    // go as tan(ωt), not ωt, which bends the trail's density by ~(ωT/2)² = 1e-4.
    assert!((len - want).abs() < 1e-3 * want, "{len} vs {want}");
    assert!(
        (vy - vy0).abs() < 1e-6,
        "no smear across the trail: {vy} {vy0}"
    );
    assert!((s - s0).abs() < 1e-6 * s0, "flux {s} vs {s0}");
    assert!(
        (mx - star.x_px).abs() < 1e-3,
        "the trail is centred on t = 0: {mx}"
    );
    // Self-test: half the rate gives half the length.
    let half = motion([0.0, 0.0, 0.5 * omega], 0.0).smear(&star);
    let (_, _, _, vxh, _) = moments(&render(&half));
    let len_h = (12.0 * (vxh - vx0)).sqrt();
    assert!((len_h - 0.5 * len).abs() < 2e-3 * len, "{len_h} vs {len}");
}

#[test]
fn a_rolling_shutter_stretches_and_shifts_a_trail_along_the_rows() {
    let star = StarOnDetector {
        x_px: 95.5,
        y_px: 30.0,
        electrons_e: 1e6,
        sigma_px: 1.2,
        colour_nm: None,
    };
    let (_, _, _, _, vy0) = moments(&render(&[star]));
    // About +Y the stars run down the rows at v ≈ f ω (near the centre).
    let (omega, t_row) = (0.02, 2e-3);
    let v = F_PX * omega;
    let (_, _, my, _, vy) = moments(&render(&motion([0.0, omega, 0.0], t_row).smear(&star)));
    let len = (12.0 * (vy - vy0)).sqrt();
    // Row y is exposed around y·t_row: the star is caught at t = (τ + y0 t_row)/(1 − v t_row),
    // so the trail is v T/(1 − v t_row) long and centred Δy = v y0 t_row/(1 − v t_row) lower.
    let k = 1.0 / (1.0 - v * t_row);
    let (want_len, want_dy) = (v * 0.2 * k, v * star.y_px * t_row * k);
    eprintln!(
        "rolling shutter: length {len:.3} (predicted {want_len:.3}), shift {:.3} (predicted {want_dy:.3})",
        my - star.y_px
    );
    // 1 % covers the tan() curvature over the trail (ωt up to 0.02 rad: (ωt)²/3 ~ 1e-4) and
    // the centre star's 0.5-row offset from the principal point.
    assert!((len - want_len).abs() < 1e-2 * want_len, "{len} {want_len}");
    assert!(
        (my - star.y_px - want_dy).abs() < 1e-2 * want_dy,
        "{my} {want_dy}"
    );
}
