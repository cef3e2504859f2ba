//! The rig's three views from one truth (`starplate::views`): a 1″ prism tilt moves its
//! autocollimator return by f·tan(2″)/pitch px (and a 1″ roll its X-CCD spot by tan(2″)/k)
//! within 1e-3 px, noiseless, on the GPU and the CPU; the other prism's return stays put; the
//! star-sensor view turns with prism B and the boresight; the truth files carry it all.

mod common;

use starplate::config::{Config, Reticle};
use starplate::frame::RenderOptions;
use starplate::optics::autocollimator::{self, ReturnCcd};
use starplate::render::Renderer;
use starplate::views::{render_views, View, ViewFrame};

/// The returns `cfg`'s `view` shows (its truth's centres).
fn returns(cfg: &Config, view: View) -> Vec<autocollimator::PrismReturn> {
    let ccd = match view {
        View::XCcd => ReturnCcd::XCcd,
        _ => ReturnCcd::Autocollimator,
    };
    autocollimator::returns(&cfg.autocollimator, cfg.rig.collimator_focal_length_mm, ccd)
}

const ARCSEC: f64 = std::f64::consts::PI / 648_000.0;

fn noiseless() -> Config {
    let mut c = Config::default();
    c.detector.shot_noise = false;
    c.detector.read_noise = false;
    c.detector.background_e_per_s = 0.0;
    c.detector.dark_current_e_per_s = 0.0;
    c.detector.gain_e_per_adu = 1.0;
    c.detector.bit_depth = 16;
    c.detector.full_well_e = 1e7;
    c.autocollimator.reticle = Reticle::Pinhole;
    // A sharp return (σ = 0.72 px) for the ±6 px moment window of `centre`.
    c.autocollimator.psf_sigma_um = Some(3.96);
    c.autocollimator.return_electrons_e = 1e7;
    c.autocollimator.width_px = 256;
    c.autocollimator.height_px = 160;
    c.autocollimator.prism_a_offset_arcsec = [-20.0, 5.0];
    c.autocollimator.prism_b_offset_arcsec = [20.0, -5.0];
    c.autocollimator.xccd_separation_px = 80.0;
    c.validate().unwrap();
    c
}

fn renderers() -> Vec<(&'static str, Renderer)> {
    let mut v = vec![("cpu", Renderer::Cpu)];
    if let Some(g) = common::gpu() {
        v.push(("gpu", Renderer::Gpu(Box::new(g))));
    }
    v
}

/// The first moment of the expected image in a ±6σ window around (x, y): noiseless, so it is
/// the return's centre up to the pixel sampling's aliasing, ~exp(−2π²σ²) ≈ 4e-5 px at σ = 0.72 px.
fn centre(f: &ViewFrame, x: f64, y: f64) -> (f64, f64) {
    let img = f.frame.expected_e.as_ref().unwrap();
    let w = f.frame.width_px as i64;
    let r = 6;
    let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for j in (y.round() as i64 - r)..=(y.round() as i64 + r) {
        for i in (x.round() as i64 - r)..=(x.round() as i64 + r) {
            let v = f64::from(img[(j * w + i) as usize]);
            s += v;
            sx += v * i as f64;
            sy += v * j as f64;
        }
    }
    (sx / s, sy / s)
}

fn render(r: &mut Renderer, cfg: &Config, view: View) -> ViewFrame {
    let opts = RenderOptions {
        want_expected: true,
        poison: false,
    };
    render_views(r, &cfg.rig().unwrap(), &[], &[view], 0, &opts, None)
        .unwrap()
        .remove(0)
}

/// A prism's return on the autocollimator CCD, px from its centre (columns, rows), computed
/// here from first principles: the face's normal is X̂ turned by the prism's rotation vector
/// (arcsec) after its mounting tilt (about Y, Z), the beam arrives along −X̂ and leaves as its
/// mirror image t; the CCD's columns are the rig's Y and its rows Z, f·t/t_X over the pitch.
fn mirror_return_px(
    rotation_arcsec: [f64; 3],
    mount_arcsec: [f64; 2],
    f_mm: f64,
    pitch_mm: f64,
) -> (f64, f64) {
    use glam::{DQuat, DVec3};
    let r = DQuat::from_scaled_axis(DVec3::from_array(rotation_arcsec) * ARCSEC);
    let m = DQuat::from_scaled_axis(DVec3::new(0.0, mount_arcsec[0], mount_arcsec[1]) * ARCSEC);
    let n = r * m * DVec3::X;
    let d = -DVec3::X;
    let t = d - 2.0 * d.dot(n) * n;
    (f_mm * t.y / t.x / pitch_mm, f_mm * t.z / t.x / pitch_mm)
}

#[test]
fn a_one_arcsecond_tilt_moves_its_return_as_the_mirror_reflects_it() {
    let base = noiseless();
    let f_mm = base.rig.collimator_focal_length_mm;
    let pitch_mm = base.autocollimator.pixel_pitch_um * 1e-3;
    let want = f_mm * (2.0 * ARCSEC).tan() / pitch_mm;
    // 1″ about Y moves the return up the rows by f·tan 2″, −1″ about Z left along the columns
    // by as much; the independent reflection says the same to 1e-6 px.
    let mount = base.autocollimator.prism_a_offset_arcsec;
    let (mx0, my0) = mirror_return_px([0.0; 3], mount, f_mm, pitch_mm);
    let (mx1, my1) = mirror_return_px([1.0, 1.0, -1.0], mount, f_mm, pitch_mm);
    assert!((mx1 - mx0 + want).abs() < 1e-3 && (my1 - my0 + want).abs() < 1e-3);
    let mut tilted = base.clone();
    tilted.autocollimator.prism_a_arcsec = [1.0, 1.0, -1.0];
    for (name, mut r) in renderers() {
        let (a0, a1) = (
            render(&mut r, &base, View::Autocollimator),
            render(&mut r, &tilted, View::Autocollimator),
        );
        let (t0, t1) = (
            returns(&base, View::Autocollimator),
            returns(&tilted, View::Autocollimator),
        );
        let (pa0, pa1) = (
            centre(&a0, t0[0].x_px, t0[0].y_px),
            centre(&a1, t1[0].x_px, t1[0].y_px),
        );
        let (dx, dy) = (pa1.0 - pa0.0, pa1.1 - pa0.1);
        let (wx, wy) = (mx1 - mx0, my1 - my0);
        eprintln!("{name}: 1″ about X, Y and −1″ about Z moved A's return by ({dx:.5}, {dy:.5}) px; the mirror says ({wx:.5}, {wy:.5})");
        assert!((dx - wx).abs() < 1e-3, "{name}: dx {dx} vs {wx}");
        assert!((dy - wy).abs() < 1e-3, "{name}: dy {dy} vs {wy}");
        // Self-test: the paper's pairing (β along the columns) would be told apart.
        assert!((dx - (-wy)).abs() > 0.5 * want || (dy - (-wx)).abs() > 0.5 * want);
        assert!(
            (t1[0].x_px - t0[0].x_px - wx).abs() < 1e-6
                && (t1[0].y_px - t0[0].y_px - wy).abs() < 1e-6
        );
        // The measured centre is the truth's.
        assert!((pa1.0 - t1[0].x_px).abs() < 1e-3 && (pa1.1 - t1[0].y_px).abs() < 1e-3);
        // Prism B did not move.
        let (pb0, pb1) = (
            centre(&a0, t0[1].x_px, t0[1].y_px),
            centre(&a1, t1[1].x_px, t1[1].y_px),
        );
        assert!((pb1.0 - pb0.0).abs() < 1e-6 && (pb1.1 - pb0.1).abs() < 1e-6);
        // Self-test: a 2″ tilt is told apart from 1″ (the check can fail).
        let mut two = base.clone();
        two.autocollimator.prism_a_arcsec = [0.0, 2.0, 0.0];
        let a2 = render(&mut r, &two, View::Autocollimator);
        let t2 = returns(&two, View::Autocollimator);
        let p2 = centre(&a2, t2[0].x_px, t2[0].y_px);
        assert!((p2.1 - pa0.1 + want).abs() > 0.9 * want);

        // X-CCD: 1″ about X moves A's spot tan(2″)/k rows, k = pitch / f.
        let (x0, x1) = (
            render(&mut r, &base, View::XCcd),
            render(&mut r, &tilted, View::XCcd),
        );
        let (s0, s1) = (returns(&base, View::XCcd), returns(&tilted, View::XCcd));
        let (q0, q1) = (
            centre(&x0, s0[0].x_px, s0[0].y_px),
            centre(&x1, s1[0].x_px, s1[0].y_px),
        );
        let want_x = (2.0 * ARCSEC).tan() / (pitch_mm / f_mm);
        eprintln!(
            "{name}: 1″ about X moved A's X-CCD spot by {:.5} rows; tan(2″)/k = {want_x:.5}",
            q1.1 - q0.1
        );
        assert!((q1.1 - q0.1 - want_x).abs() < 1e-3 && (q1.0 - q0.0).abs() < 1e-6);
    }
}

#[test]
fn the_star_sensor_view_turns_with_prism_b_and_the_boresight() {
    let mut cfg = noiseless();
    cfg.frame.width_px = 512;
    cfg.frame.height_px = 512;
    cfg.scene.kind = starplate::config::SceneKind::Random;
    cfg.scene.star_count = 20;
    let stars = starplate::scene::build(&cfg.scene_spec()).unwrap();
    let opts = RenderOptions {
        want_expected: true,
        poison: false,
    };
    let mut r = Renderer::Cpu;
    let still = render_views(
        &mut r,
        &cfg.rig().unwrap(),
        &stars,
        &[View::StarSensor],
        0,
        &opts,
        None,
    )
    .unwrap();
    // 10″ of prism B (m⊗s) about Z plus 5″ of boresight about Z: the stars move ≈ f·15″ along
    // −x (the frame turns by +15″ about its down axis; `model::motion`'s sign).
    cfg.autocollimator.prism_b_arcsec = [0.0, 0.0, 10.0];
    cfg.autocollimator.boresight_arcsec = [0.0, 0.0, 5.0];
    let all = render_views(
        &mut r,
        &cfg.rig().unwrap(),
        &stars,
        &View::ALL,
        0,
        &opts,
        None,
    )
    .unwrap();
    assert_eq!(all.len(), 3);
    let f_px = cfg.sensor.focal_length_mm * 1e3 / cfg.sensor.pixel_pitch_um;
    let want = f_px * (15.0 * ARCSEC).tan();
    for (a, b) in still[0].truth_stars.iter().zip(&all[0].truth_stars) {
        let dx = b.x_px - a.x_px;
        // Off-axis stars move by f·tan(θ) (1 + (x/f)²): within 2 % over this field.
        assert!((dx + want).abs() < 0.02 * want, "{dx} vs {}", -want);
    }
    // The same truth drives the return views: 10″ of prism B about Z moved its autocollimator
    // return along the columns by f·(tan 2·(10 − 5)″ − tan 2·(−5)″) (its mounting tilt is −5″
    // about Z), not along the rows; A's did not move.
    let ret = returns(&cfg, View::Autocollimator);
    let base = returns(&noiseless(), View::Autocollimator);
    let pitch_mm = cfg.autocollimator.pixel_pitch_um * 1e-3;
    let f_mm = cfg.rig.collimator_focal_length_mm;
    let (dx, dz) = (ret[1].x_px - base[1].x_px, ret[1].y_px - base[1].y_px);
    let want_dx =
        f_mm * ((2.0 * (-5.0 + 10.0) * ARCSEC).tan() - (2.0 * -5.0 * ARCSEC).tan()) / pitch_mm;
    // The mounting tilt about Y (20″) couples the two at ~1e-4 of the motion.
    assert!((dx - want_dx).abs() < 1e-3 * want_dx, "{dx} {want_dx}");
    assert!(dz.abs() < 1e-3 * want_dx, "{dz}");
    // A turn of the sensor about Y moves its stars along the rows, like the return.
    let mut about_y = noiseless();
    about_y.frame = cfg.frame.clone();
    about_y.scene = cfg.scene.clone();
    about_y.autocollimator.prism_b_arcsec = [0.0, 15.0, 0.0];
    let turned = render_views(
        &mut r,
        &about_y.rig().unwrap(),
        &stars,
        &[View::StarSensor],
        0,
        &opts,
        None,
    )
    .unwrap();
    for (a, b) in still[0].truth_stars.iter().zip(&turned[0].truth_stars) {
        let (dx, dy) = (b.x_px - a.x_px, b.y_px - a.y_px);
        assert!(
            (dy - want).abs() < 0.02 * want && dx.abs() < 0.02 * want,
            "{dx} {dy}"
        );
    }
    assert_eq!(ret[0], base[0]);
    assert_eq!(all[1].truth.returns[1].rotation_arcsec[2], 10.0);
}
