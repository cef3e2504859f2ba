//! Blends (issue #22 item 3): pairs of stars at 1–6 σ apart and flux ratios 1–10, rendered by
//! the CPU reference and measured by the Gaussian fit. Pairs that no saddle separates are split
//! by `centroid::pair`'s two-star fit; the table of the fraction split is printed
//! (`cargo test --release --test blends -- --nocapture`) and its figures are in BENCHMARKS.md.

use starplate::benchmark::centroid::{bench_detector, sky_variance_e2};
use starplate::centroid::crlb::flux_of_snr;
use starplate::centroid::detect::FLAG_BLENDED;
use starplate::centroid::image::Image;
use starplate::centroid::{centroid_frame, Centroid, CentroidParams, Method};
use starplate::frame::{FrameSpec, RenderOptions};
use starplate::model::rng::{draw, uniform_open01, Counter, Purpose};
use starplate::model::star::StarOnDetector;

const CELLS: usize = 12;
const CELL_PX: f64 = 40.0;
const SIGMA_PX: f64 = 1.0;
/// The fainter star's SNR (the benchmark's definition, `crlb::flux_of_snr`).
const FAINT_SNR: f64 = 30.0;

/// A frame of CELLS² pairs: the fainter star of SNR [`FAINT_SNR`], the brighter `ratio` times
/// it, `sep_sigma` PSF σ apart at a random angle and phase (draw `d`). With `sep_sigma` 0 the
/// cells hold single stars of the fainter flux.
fn pairs(sep_sigma: f64, ratio: f64, d: u32) -> Vec<[StarOnDetector; 2]> {
    let det = bench_detector();
    let faint = flux_of_snr(FAINT_SNR, sky_variance_e2(&det), SIGMA_PX);
    (0..CELLS * CELLS)
        .map(|i| {
            let r = draw(9, Counter::new(Purpose::Scene, i as u32).with_draw(d));
            let cx = CELL_PX * ((i % CELLS) as f64 + 0.5) + uniform_open01(r[0]) - 0.5;
            let cy = CELL_PX * ((i / CELLS) as f64 + 0.5) + uniform_open01(r[1]) - 0.5;
            let angle = std::f64::consts::TAU * uniform_open01(r[2]);
            let (ux, uy) = (angle.cos(), angle.sin());
            let half = 0.5 * sep_sigma * SIGMA_PX;
            let star = |s: f64, e: f64| StarOnDetector {
                x_px: cx + s * ux,
                y_px: cy + s * uy,
                electrons_e: e,
                sigma_px: SIGMA_PX,
                colour_nm: None,
            };
            [star(-half, ratio * faint), star(half, faint)]
        })
        .collect()
}

fn measure(stars: &[StarOnDetector], frame: u32, split_pairs: bool) -> Vec<Centroid> {
    let det = bench_detector();
    let side = (CELLS as f64 * CELL_PX) as u32;
    let spec = FrameSpec {
        psf_atlas: None,
        width_px: side,
        height_px: side,
        stars,
        detector: det,
        seed: 77,
        frame,
    };
    let out = starplate::render::render_cpu(&spec, &RenderOptions::default());
    let img = Image::new(side as usize, side as usize, &out.adu).unwrap();
    let mut p = CentroidParams {
        method: Method::Gauss,
        ..Default::default()
    };
    p.detect.gain_e_per_adu = Some(det.gain_e_per_adu);
    p.detect.split_pairs = split_pairs;
    centroid_frame(&img, &p, None).unwrap().stars
}

/// Of the pairs of frames with `sep_sigma` and `ratio`: the fraction with both stars found
/// (each the nearest detection to it, within 0.3 of the separation), and the rms error of the
/// fainter star where found, px.
fn split_fraction(sep_sigma: f64, ratio: f64, frames: u32, split_pairs: bool) -> (f64, f64) {
    let (mut split, mut total, mut sq, mut n) = (0usize, 0usize, 0.0, 0usize);
    for f in 0..frames {
        let cells = pairs(sep_sigma, ratio, 10 + f);
        let stars: Vec<StarOnDetector> = cells.iter().flatten().copied().collect();
        let found = measure(&stars, 200 + f, split_pairs);
        let gate = 0.3 * sep_sigma * SIGMA_PX;
        for [a, b] in &cells {
            let hit = |s: &StarOnDetector| {
                found
                    .iter()
                    .map(|c| (c.x - s.x_px).hypot(c.y - s.y_px))
                    .fold(f64::INFINITY, f64::min)
            };
            let (da, db) = (hit(a), hit(b));
            total += 1;
            if da < gate && db < gate {
                split += 1;
                sq += db * db;
                n += 1;
            }
        }
    }
    (split as f64 / total as f64, (sq / n.max(1) as f64).sqrt())
}

#[test]
fn pairs_beyond_two_sigma_are_split_and_single_stars_are_not() {
    let seps = [1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0];
    let ratios = [1.0, 2.0, 5.0, 10.0];
    let mut table = vec![vec![0.0; seps.len()]; ratios.len()];
    eprintln!(
        "fraction of {} pairs split (faint SNR {FAINT_SNR}, σ = {SIGMA_PX} px), Gaussian fit:",
        CELLS * CELLS * 2
    );
    eprintln!("ratio \\ separation/σ  {seps:?}");
    for (ri, &r) in ratios.iter().enumerate() {
        let mut line = format!("{r:>5}:");
        for (si, &s) in seps.iter().enumerate() {
            let (frac, rms) = split_fraction(s, r, 2, true);
            table[ri][si] = frac;
            line.push_str(&format!("  {frac:.3} ({rms:.3} px)"));
        }
        eprintln!("{line}");
    }
    // From 3 σ on every ratio up to 10 is split (nearly always), from 2 σ every unequal pair
    // (2:1 and more); an equal pair 2–2.5 σ apart is much like one star smeared along 3.5–4.3 σ
    // (a trail, which wins unless the pair is better by Δχ² > 9), and from 2.5 σ most are split.
    assert!(
        table[0][3] >= 0.75,
        "equal pairs at 2.5 σ: {:.3}",
        table[0][3]
    );
    for (ri, row) in table.iter().enumerate() {
        for (si, &frac) in row.iter().enumerate() {
            if seps[si] >= 3.0 || (seps[si] >= 2.0 && ratios[ri] >= 2.0) {
                assert!(
                    frac >= 0.9,
                    "ratio {}, {} σ: only {frac:.3} split",
                    ratios[ri],
                    seps[si]
                );
            }
        }
    }
    // Self-test: the detection's saddles alone split none of these pairs at 3 σ (ratio 5):
    // it is the pair fit that splits them.
    let (saddles_only, _) = split_fraction(3.0, 5.0, 1, false);
    assert!(saddles_only < 0.1, "saddles alone split {saddles_only:.3}");

    // Single stars of the same SNR are single: two detections within 3 σ of one are a false
    // split; flagged-blended single stars count too.
    let (mut false_splits, mut flagged, mut total) = (0, 0, 0);
    for f in 0..4 {
        let cells = pairs(0.0, 0.0, 50 + f);
        let stars: Vec<StarOnDetector> = cells.iter().map(|c| c[1]).collect();
        let found = measure(&stars, 300 + f, true);
        for s in &stars {
            let near: Vec<&Centroid> = found
                .iter()
                .filter(|c| (c.x - s.x_px).hypot(c.y - s.y_px) < 3.0 * SIGMA_PX)
                .collect();
            total += 1;
            false_splits += usize::from(near.len() > 1);
            flagged += usize::from(near.iter().any(|c| c.flags & FLAG_BLENDED != 0));
        }
    }
    eprintln!("single stars: {false_splits} of {total} split, {flagged} flagged blended");
    assert!(
        false_splits * 100 <= total,
        "{false_splits} of {total} single stars split"
    );
}

/// A star smeared along a line (the renderer's motion smear: sub-stars along the path) of
/// `length_sigma` PSF σ, as CELLS² cells: how many come out as two stars.
fn smeared_split_fraction(length_sigma: f64, snr: f64) -> f64 {
    let det = bench_detector();
    let flux = flux_of_snr(snr, sky_variance_e2(&det), SIGMA_PX);
    let steps = 9;
    let mut stars = Vec::new();
    let mut centres = Vec::new();
    for i in 0..CELLS * CELLS {
        let r = draw(11, Counter::new(Purpose::Scene, i as u32));
        let cx = CELL_PX * ((i % CELLS) as f64 + 0.5) + uniform_open01(r[0]) - 0.5;
        let cy = CELL_PX * ((i / CELLS) as f64 + 0.5) + uniform_open01(r[1]) - 0.5;
        let angle = std::f64::consts::TAU * uniform_open01(r[2]);
        for k in 0..steps {
            let t = (k as f64 / (steps - 1) as f64 - 0.5) * length_sigma * SIGMA_PX;
            stars.push(StarOnDetector {
                x_px: cx + t * angle.cos(),
                y_px: cy + t * angle.sin(),
                electrons_e: flux / steps as f64,
                sigma_px: SIGMA_PX,
                colour_nm: None,
            });
        }
        centres.push((cx, cy));
    }
    let found = measure(&stars, 400, true);
    let split = centres
        .iter()
        .filter(|(x, y)| {
            found
                .iter()
                .filter(|c| (c.x - x).hypot(c.y - y) < 0.5 * length_sigma * SIGMA_PX + 3.0)
                .count()
                > 1
        })
        .count();
    split as f64 / centres.len() as f64
}

/// A smeared star (motion) is one star: a pair mimics a short trail, so the pair must beat the
/// trail model as well. Without that rival, trails 2–6 σ long at SNR 100 were split 80–100 %
/// of the time (BENCHMARKS.md); the saddles alone split 0–0.7 %.
#[test]
fn smeared_stars_are_not_split_into_pairs() {
    for snr in [30.0, 100.0, 300.0] {
        let fractions: Vec<f64> = [1.0, 2.0, 3.0, 4.0, 6.0, 8.0]
            .iter()
            .map(|&l| smeared_split_fraction(l, snr))
            .collect();
        eprintln!("smeared, SNR {snr}, 1/2/3/4/6/8 σ long: {fractions:?}");
        for f in fractions {
            assert!(f <= 0.02, "SNR {snr}: {f:.3} of the smeared stars split");
        }
    }
}
