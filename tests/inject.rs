//! Error injection (`[inject]`, issue #8): false, missing, moved and rescaled stars and a wrong
//! focal length, each recorded in the truth, with the statistics they were asked for, and
//! visible in the rendered frame where the truth says.

use starplate::config::Config;
use starplate::inject::apply;
use starplate::truth::TruthStar;

/// The injection of `cfg`'s frame `frame`.
fn inject(cfg: &Config, stars: &[TruthStar], frame: u32) -> (Vec<TruthStar>, Vec<TruthStar>) {
    let (scene, cam) = (cfg.scene_spec(), cfg.camera());
    apply(&cfg.inject, &scene, &cam, cfg.render.seed, stars, frame)
}
use starplate::truth::InjectedKind;

fn config(extra: &str) -> Config {
    let text = format!(
        "[frame]\nwidth_px = 512\nheight_px = 512\n[scene]\nkind = \"random\"\nstar_count = 2000\n{extra}"
    );
    Config::from_toml(&text, std::path::Path::new("inject.toml")).unwrap()
}

#[test]
fn injected_errors_have_their_statistics_and_are_recorded() {
    let cfg = config(
        "[inject]\nfalse_stars = 25\nmissing_probability = 0.3\ncentroid_sigma_px = 0.8\n\
         brightness_sigma = 0.1\nfocal_length_error = 0.01\n",
    );
    let stars = starplate::scene::build(&cfg.scene_spec()).unwrap();
    let (truth, drawn) = inject(&cfg, &stars, 3);
    let kind = |k: InjectedKind| {
        truth
            .iter()
            .filter(|t| t.injected.map(|i| i.kind) == Some(k))
            .count()
    };
    let (missing, falses, moved) = (
        kind(InjectedKind::Missing),
        kind(InjectedKind::False),
        kind(InjectedKind::Perturbed),
    );
    assert_eq!(falses, 25);
    assert_eq!(missing + moved, stars.len());
    assert_eq!(
        drawn.len(),
        moved + falses,
        "the frame shows what the truth says"
    );
    // Missing: binomial(2000, 0.3), σ = 20.5: within 4σ.
    assert!((missing as f64 - 600.0).abs() < 82.0, "{missing}");
    // False stars: ids after the real ones, inside the frame, V in [5, 7].
    let mut ids: Vec<u32> = truth.iter().map(|t| t.id).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), truth.len(), "ids are unique");
    for t in truth
        .iter()
        .filter(|t| t.injected.unwrap().kind == InjectedKind::False)
    {
        assert!(t.id > 2000 && t.mag.unwrap() >= 5.0 && t.mag.unwrap() <= 7.0);
        assert!(t.sky.is_none() && (t.sigma_px - 1.5 * cfg.optics.psf_sigma_px).abs() < 1e-12);
    }
    // Moved: (rendered − c) − 1.01·(nominal − c) is N(0, 0.8²) per axis; the sample σ of
    // 2·1400 values is within 4·σ/√(2n) = 4 %; brightness ratios have σ 0.1 likewise.
    let c = 0.5 * 511.0;
    let (mut d2, mut b1, mut b2, mut n) = (0.0, 0.0, 0.0, 0.0);
    for t in &truth {
        let i = t.injected.unwrap();
        if i.kind != InjectedKind::Perturbed {
            continue;
        }
        let dx = (i.rendered_x_px - c) - 1.01 * (t.x_px - c);
        let dy = (i.rendered_y_px - c) - 1.01 * (t.y_px - c);
        d2 += dx * dx + dy * dy;
        let r = i.rendered_electrons_e / t.electrons_e - 1.0;
        b1 += r;
        b2 += r * r;
        n += 1.0;
    }
    let sigma = (d2 / (2.0 * n)).sqrt();
    assert!((sigma - 0.8).abs() < 0.04 * 0.8, "position σ {sigma}");
    let (mean, sd) = (b1 / n, (b2 / n - (b1 / n).powi(2)).sqrt());
    assert!(
        mean.abs() < 4.0 * 0.1 / n.sqrt() && (sd - 0.1).abs() < 0.006,
        "{mean} {sd}"
    );
    // Reproducible per frame, different between frames.
    let (again, _) = inject(&cfg, &stars, 3);
    assert!(again == truth, "frame 3 drew other errors the second time");
    let (other, _) = inject(&cfg, &stars, 4);
    assert!(other != truth, "frames 3 and 4 drew the same errors");
    // A wrong focal length alone is an exact scaling about the principal point.
    let f = config("[inject]\nfocal_length_error = -0.02\n");
    let (t, d) = inject(&f, &starplate::scene::build(&f.scene_spec()).unwrap(), 0);
    for (t, d) in t.iter().zip(&d) {
        assert!((d.x_px - c - 0.98 * (t.x_px - c)).abs() < 1e-12);
        assert!((d.y_px - c - 0.98 * (t.y_px - c)).abs() < 1e-12);
    }
    // False stars alone leave the real stars unmarked.
    let ghosts = config("[inject]\nfalse_stars = 3\n");
    let s = starplate::scene::build(&ghosts.scene_spec()).unwrap();
    let (t, d) = inject(&ghosts, &s, 0);
    assert_eq!((t.len(), d.len()), (s.len() + 3, s.len() + 3));
    assert!(t[..s.len()].iter().all(|t| t.injected.is_none()));
    assert!(t[s.len()..]
        .iter()
        .all(|t| t.injected.unwrap().kind == InjectedKind::False));
    // Nothing asked: nothing changed, nothing recorded (the comparisons above can fail).
    let plain = config("");
    let s = starplate::scene::build(&plain.scene_spec()).unwrap();
    let (t, d) = inject(&plain, &s, 3);
    assert!(t == s && d == s, "errors drawn while none were asked for");
    assert!(t.iter().all(|t| t.injected.is_none()));
}

#[test]
fn the_frame_shows_the_injected_stars_and_the_truth_lists_them() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("inject.toml");
    std::fs::write(
        &cfg,
        "[frame]\nwidth_px = 384\nheight_px = 384\n[optics]\npsf_sigma_px = 1.0\n\
         [scene]\nkind = \"random\"\nstar_count = 40\nmag_min = 3.0\nmag_max = 5.0\nseed = 9\n\
         [inject]\nfalse_stars = 4\nmissing_probability = 0.2\ncentroid_sigma_px = 2.0\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_starplate"))
        .args(["render", "--backend", "cpu", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let rows = starplate::io::truth::read_truth_csv(&out.join("frame_0000_truth.csv")).unwrap();
    assert!(rows.iter().all(|r| r.injected.is_some()));
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("frame_0000_truth.json")).unwrap()).unwrap();
    assert_eq!(
        json["view"]["inject"]["false_stars"], 4,
        "{}",
        json["view"]["inject"]
    );
    // Centroid the frame: every detection sits on a drawn star (rendered position), none on
    // a missing one, and the nominal positions are 2 px off.
    let frame = starplate::io::read::read_frame(&out.join("frame_0000.fits")).unwrap();
    let starplate::io::read::FrameData::U16(adu) = frame.data else {
        panic!("u16 FITS")
    };
    let img = starplate::centroid::image::Image::new(384, 384, &adu).unwrap();
    let found = starplate::centroid::centroid_frame(&img, &Default::default(), None)
        .unwrap()
        .stars;
    let near = |x: f64, y: f64| {
        found
            .iter()
            .map(|s| (s.x - x).hypot(s.y - y))
            .fold(f64::INFINITY, f64::min)
    };
    let mut checked = 0;
    for r in &rows {
        // Isolated stars only: a neighbour within 8 px blends.
        let (rx, ry) = (r.rendered_x_px.unwrap(), r.rendered_y_px.unwrap());
        let crowded = rows.iter().any(|o| {
            o.id != r.id
                && o.rendered_x_px
                    .is_some_and(|x| (x - rx).hypot(o.rendered_y_px.unwrap() - ry) < 8.0)
        });
        if crowded || !(4.0..380.0).contains(&rx) || !(4.0..380.0).contains(&ry) {
            continue;
        }
        match r.injected.unwrap() {
            InjectedKind::Missing => {
                assert!(near(r.x_px, r.y_px) > 3.0, "missing star found: {}", r.id)
            }
            InjectedKind::Perturbed | InjectedKind::False => {
                assert!(near(rx, ry) < 0.2, "drawn star {} not found", r.id);
                checked += 1;
            }
        }
    }
    assert!(checked >= 20, "{checked}");
}
