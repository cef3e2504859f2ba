//! Matching detections to the truth: one-to-one, nearest first, within a gate. Each truth
//! star and each detection takes part in at most one pair; pairs are formed in order of
//! increasing distance (greedy, which is optimal when stars are farther apart than twice the
//! gate, as on the benchmark's grids).

use serde::Serialize;

use crate::centroid::Centroid;
use crate::model::star::StarOnDetector;

/// A true star position.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthPoint {
    /// Star id.
    pub id: u32,
    /// Column, px.
    pub x_px: f64,
    /// Row, px.
    pub y_px: f64,
}

/// The truth points a `width` × `height` frame can show: those not outside it
/// (`outside`: the truth's placement says so) whose centre lies on its pixels, [−½, w − ½) ×
/// [−½, h − ½). `starplate centroid --truth` and the Python module score against these.
pub fn visible_truth(
    points: impl IntoIterator<Item = (TruthPoint, bool)>,
    width: usize,
    height: usize,
) -> Vec<TruthPoint> {
    points
        .into_iter()
        .filter(|(p, outside)| {
            !outside
                && p.x_px >= -0.5
                && p.x_px < width as f64 - 0.5
                && p.y_px >= -0.5
                && p.y_px < height as f64 - 0.5
        })
        .map(|(p, _)| p)
        .collect()
}

/// The truth points of stars on the detector, indexed by their position in `stars`.
pub fn truth_points(stars: &[StarOnDetector]) -> Vec<TruthPoint> {
    stars
        .iter()
        .enumerate()
        .map(|(i, s)| TruthPoint {
            id: i as u32,
            x_px: s.x_px,
            y_px: s.y_px,
        })
        .collect()
}

/// A matched pair.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Pair {
    /// Index into the truth.
    pub truth: usize,
    /// Index into the detections.
    pub detection: usize,
    /// Measured − true x, px.
    pub dx_px: f64,
    /// Measured − true y, px.
    pub dy_px: f64,
}

/// Statistics of a match.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MatchStats {
    /// RMS of measured − true x over the pairs, px.
    pub rms_x_px: f64,
    /// RMS in y, px.
    pub rms_y_px: f64,
    /// Mean of measured − true x, px.
    pub bias_x_px: f64,
    /// Mean in y, px.
    pub bias_y_px: f64,
    /// Matched truth stars / truth stars.
    pub completeness: f64,
    /// Detections matched to no truth star.
    pub false_positives: usize,
    /// Pairs.
    pub matched: usize,
    /// Truth stars considered.
    pub truth_count: usize,
    /// Detections considered.
    pub detection_count: usize,
}

/// Greedy nearest-first one-to-one matching within `gate_px`.
pub fn match_stars(truth: &[TruthPoint], det: &[Centroid], gate_px: f64) -> Vec<Pair> {
    // Bucket the truth on a grid of gate-sized cells; candidates come from the 3×3 cells.
    let cell = gate_px.max(1e-6);
    let key = |x: f64, y: f64| ((x / cell).floor() as i64, (y / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
    for (i, t) in truth.iter().enumerate() {
        grid.entry(key(t.x_px, t.y_px)).or_default().push(i);
    }
    let mut cand: Vec<(f64, usize, usize)> = Vec::new();
    for (d, c) in det.iter().enumerate() {
        if !(c.x.is_finite() && c.y.is_finite()) {
            continue;
        }
        let (kx, ky) = key(c.x, c.y);
        for gy in ky - 1..=ky + 1 {
            for gx in kx - 1..=kx + 1 {
                for &t in grid.get(&(gx, gy)).map_or(&[][..], |v| v) {
                    let r = (c.x - truth[t].x_px).hypot(c.y - truth[t].y_px);
                    if r <= gate_px {
                        cand.push((r, t, d));
                    }
                }
            }
        }
    }
    cand.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let (mut t_used, mut d_used) = (vec![false; truth.len()], vec![false; det.len()]);
    let mut pairs = Vec::new();
    for (_, t, d) in cand {
        if !t_used[t] && !d_used[d] {
            t_used[t] = true;
            d_used[d] = true;
            pairs.push(Pair {
                truth: t,
                detection: d,
                dx_px: det[d].x - truth[t].x_px,
                dy_px: det[d].y - truth[t].y_px,
            });
        }
    }
    pairs.sort_by_key(|p| p.truth);
    pairs
}

/// Statistics of `pairs` of `truth_count` truth stars and `detection_count` detections.
pub fn stats(pairs: &[Pair], truth_count: usize, detection_count: usize) -> MatchStats {
    let n = pairs.len() as f64;
    let mean = |f: fn(&Pair) -> f64| pairs.iter().map(f).sum::<f64>() / n;
    MatchStats {
        rms_x_px: mean(|p| p.dx_px * p.dx_px).sqrt(),
        rms_y_px: mean(|p| p.dy_px * p.dy_px).sqrt(),
        bias_x_px: mean(|p| p.dx_px),
        bias_y_px: mean(|p| p.dy_px),
        completeness: if truth_count == 0 {
            1.0
        } else {
            n / truth_count as f64
        },
        false_positives: detection_count - pairs.len(),
        matched: pairs.len(),
        truth_count,
        detection_count,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(x: f64, y: f64) -> Centroid {
        Centroid {
            x,
            y,
            flux: 1.0,
            background: 0.0,
            snr: 1.0,
            fwhm_px: 1.0,
            sigma_x_px: 0.1,
            sigma_y_px: 0.1,
            area_px: 1,
            peak: 1.0,
            flags: 0,
        }
    }

    #[test]
    fn nearest_pairs_win_and_far_ones_are_false_positives() {
        let truth = [
            TruthPoint {
                id: 1,
                x_px: 10.0,
                y_px: 10.0,
            },
            TruthPoint {
                id: 2,
                x_px: 11.5,
                y_px: 10.0,
            },
            TruthPoint {
                id: 3,
                x_px: 50.0,
                y_px: 50.0,
            },
        ];
        // d0 is nearer truth 1 than d1 is; d1 then takes truth 0; d2 is far from everything.
        let d = [det(11.4, 10.0), det(10.3, 10.0), det(30.0, 30.0)];
        let pairs = match_stars(&truth, &d, 2.0);
        assert_eq!(pairs.len(), 2);
        assert_eq!((pairs[0].truth, pairs[0].detection), (0, 1));
        assert_eq!((pairs[1].truth, pairs[1].detection), (1, 0));
        let s = stats(&pairs, truth.len(), d.len());
        assert_eq!(s.false_positives, 1);
        assert!((s.completeness - 2.0 / 3.0).abs() < 1e-15);
        assert!((s.bias_x_px - 0.1).abs() < 1e-12, "{}", s.bias_x_px);
        assert!((s.rms_x_px - (0.05f64).sqrt()).abs() < 1e-12);
    }
}
