//! The wavefront over the field: Zernike coefficients given at field nodes along +y (the
//! optical designer's convention for a rotationally symmetric system), interpolated in field
//! radius by a natural cubic spline (C² across nodes), and rotated in the pupil to the field
//! point's azimuth.

use crate::error::{Error, Result};
use crate::optics::zernike::{Wavefront, MAX_NOLL};

/// One field node: its radius and the wavefront there (field point on +y).
#[derive(Clone, Debug, PartialEq)]
pub struct FieldNode {
    /// Field angle, deg.
    pub field_deg: f64,
    /// Zernike coefficients, waves at the table's reference wavelength.
    pub wavefront: Wavefront,
}

/// The wavefront table.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldTable {
    /// Wavelength the coefficients are given at, nm.
    pub reference_wavelength_nm: f64,
    /// Nodes, field_deg strictly increasing.
    pub nodes: Vec<FieldNode>,
    /// Per Noll index j present anywhere: the spline's second derivatives at the nodes.
    splines: Vec<(usize, Vec<f64>, Vec<f64>)>,
}

impl FieldTable {
    /// Builds the table; `key` names the config table in errors.
    pub fn new(reference_wavelength_nm: f64, nodes: Vec<FieldNode>, key: &str) -> Result<Self> {
        if nodes.is_empty() {
            return Err(Error::Invalid {
                key: key.to_owned(),
                message: "needs at least one field node".into(),
            });
        }
        for (i, w) in nodes.windows(2).enumerate() {
            if w[1].field_deg <= w[0].field_deg {
                return Err(Error::Invalid {
                    key: format!("{key}[{}].field_deg", i + 1),
                    message: format!(
                        "field nodes must increase strictly ({} after {})",
                        w[1].field_deg, w[0].field_deg
                    ),
                });
            }
        }
        let mut js: Vec<usize> = nodes
            .iter()
            .flat_map(|n| n.wavefront.terms.iter().map(|t| t.0))
            .collect();
        js.sort_unstable();
        js.dedup();
        let x: Vec<f64> = nodes.iter().map(|n| n.field_deg).collect();
        let splines = js
            .into_iter()
            .map(|j| {
                let y: Vec<f64> = nodes
                    .iter()
                    .map(|n| {
                        n.wavefront
                            .terms
                            .iter()
                            .filter(|t| t.0 == j)
                            .map(|t| t.1)
                            .sum()
                    })
                    .collect();
                let m = natural_spline(&x, &y);
                (j, y, m)
            })
            .collect();
        Ok(Self {
            reference_wavelength_nm,
            nodes,
            splines,
        })
    }

    /// The wavefront at field radius `field_deg` on +y (clamped to the table's range).
    pub fn on_axis_y(&self, field_deg: f64) -> Wavefront {
        let x: Vec<f64> = self.nodes.iter().map(|n| n.field_deg).collect();
        let h = field_deg.clamp(x[0], x[x.len() - 1]);
        let terms = self
            .splines
            .iter()
            .map(|(j, y, m)| (*j, spline_eval(&x, y, m, h)))
            .filter(|(_, a)| *a != 0.0)
            .collect();
        Wavefront { terms }
    }

    /// The wavefront at field point (θx, θy), deg: the +y wavefront at the same radius,
    /// rotated in the pupil by the field's azimuth from +y.
    pub fn at(&self, field_x_deg: f64, field_y_deg: f64) -> Wavefront {
        let h = field_x_deg.hypot(field_y_deg);
        let w = self.on_axis_y(h);
        if h == 0.0 {
            return w;
        }
        let azimuth = field_y_deg.atan2(field_x_deg);
        w.rotated(azimuth - std::f64::consts::FRAC_PI_2)
    }

    /// Largest field radius the table covers, deg.
    pub fn max_field_deg(&self) -> f64 {
        self.nodes[self.nodes.len() - 1].field_deg
    }
}

/// Second derivatives of the natural cubic spline through (x, y) (Thomas algorithm).
fn natural_spline(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    let mut m = vec![0.0; n];
    if n < 3 {
        return m;
    }
    let mut c = vec![0.0; n];
    let mut d = vec![0.0; n];
    for i in 1..n - 1 {
        let h0 = x[i] - x[i - 1];
        let h1 = x[i + 1] - x[i];
        let a = h0 / 6.0;
        let b = (h0 + h1) / 3.0;
        let cc = h1 / 6.0;
        let r = (y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0;
        let denom = b - a * c[i - 1];
        c[i] = cc / denom;
        d[i] = (r - a * d[i - 1]) / denom;
    }
    for i in (1..n - 1).rev() {
        m[i] = d[i] - c[i] * m[i + 1];
    }
    m
}

fn spline_eval(x: &[f64], y: &[f64], m: &[f64], t: f64) -> f64 {
    let n = x.len();
    if n == 1 {
        return y[0];
    }
    let i = match x.iter().position(|&xi| xi > t) {
        Some(0) => 0,
        Some(k) => k - 1,
        None => n - 2,
    };
    let h = x[i + 1] - x[i];
    let a = (x[i + 1] - t) / h;
    let b = (t - x[i]) / h;
    a * y[i] + b * y[i + 1] + ((a * a * a - a) * m[i] + (b * b * b - b) * m[i + 1]) * h * h / 6.0
}

/// The default collimator wavefront over the stop (ours, a plausible design; the paper gives
/// only its totals at 8.5°: RMS 0.1247 λ, PV ≤ 0.7874 waves at 632.8 nm). Terms follow a
/// rotationally symmetric lens's Seidel field dependence: spherical (Z11) constant; coma
/// (Z7, y) ∝ h; astigmatism (Z6) and field curvature (Z4) ∝ h². No tilt: design programs
/// remove it before quoting an RMS (it only moves the image), and the collimator's image
/// displacement is its Brown–Conrady distortion (`[optics.collimator] distortion`) alone. The
/// amplitudes at 8.5° (spherical 0.016, coma 0.048, astigmatism 0.0905, curvature −0.0693
/// waves) give RMS 0.1247 waves there (tilt removed, as the paper's figure is read) and PV
/// 0.62 ≤ 0.7874. The paper's third figure, MTF > 0.8 at 38 lp/mm, cannot hold with them:
/// through the stop even the diffraction limit is 0.652, and at the full aperture 0.1247
/// waves of aberration (Strehl ≈ 0.54) pull the 8.5° field below 0.8 (`optics report`'s
/// `paper_claims`).
pub fn default_table() -> FieldTable {
    let fields = [0.0, 0.8, 1.6, 4.5, 6.0, 8.5];
    // Amplitudes at 8.5°, waves at 632.8 nm.
    const SPHERICAL: f64 = 0.016;
    const COMA_Y: f64 = 0.048;
    const ASTIG: f64 = 0.0905;
    const CURVATURE: f64 = -0.0693;
    let nodes = fields
        .iter()
        .map(|&h| {
            let t = h / 8.5;
            FieldNode {
                field_deg: h,
                wavefront: Wavefront {
                    terms: vec![
                        (4, CURVATURE * t * t),
                        (6, ASTIG * t * t),
                        (7, COMA_Y * t),
                        (11, SPHERICAL),
                    ],
                },
            }
        })
        .collect();
    FieldTable::new(632.8, nodes, "optics.wavefront").expect("the default table is valid")
}

/// Checks a Noll index from the config.
pub fn check_noll(key: &str, j: usize) -> Result<()> {
    if (1..=MAX_NOLL).contains(&j) {
        Ok(())
    } else {
        Err(Error::Invalid {
            key: key.to_owned(),
            message: format!("Noll index {j} is outside 1..={MAX_NOLL}"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spline_passes_through_nodes_and_is_smooth() {
        let t = default_table();
        for node in &t.nodes {
            let w = t.on_axis_y(node.field_deg);
            for &(j, a) in &node.wavefront.terms {
                let got: f64 = w.terms.iter().filter(|x| x.0 == j).map(|x| x.1).sum();
                assert!((got - a).abs() < 1e-12, "Z{j} at {}°", node.field_deg);
            }
        }
        // Continuity of value and slope across the 4.5° node.
        let e = 1e-6;
        let c = |h: f64| t.on_axis_y(h).rms_waves();
        let left = (c(4.5) - c(4.5 - e)) / e;
        let right = (c(4.5 + e) - c(4.5)) / e;
        assert!((left - right).abs() < 1e-4, "slope {left} vs {right}");
    }

    #[test]
    fn default_meets_the_paper_totals_at_8_5_degrees() {
        let w = default_table().on_axis_y(8.5);
        let rms = w.rms_waves();
        assert!((rms - 0.1247).abs() < 5e-4, "RMS {rms}");
    }

    #[test]
    fn field_azimuth_rotates_the_wavefront() {
        let t = default_table();
        // A field point on +x sees the +y wavefront turned by −90°: its coma lies along x.
        let wx = t.at(6.0, 0.0);
        let wy = t.at(0.0, 6.0);
        for (rho, th) in [(0.5, 0.3), (1.0, 2.0)] {
            let a = wy.eval(rho, th + std::f64::consts::FRAC_PI_2);
            let b = wx.eval(rho, th);
            assert!((a - b).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_tables_are_refused() {
        let n = |h| FieldNode {
            field_deg: h,
            wavefront: Wavefront::default(),
        };
        let e = FieldTable::new(632.8, vec![n(1.0), n(1.0)], "optics.wavefront").unwrap_err();
        assert!(
            e.to_string().contains("optics.wavefront[1].field_deg"),
            "{e}"
        );
        assert!(FieldTable::new(632.8, vec![], "k").is_err());
        assert!(check_noll("k", 0).is_err() && check_noll("k", 67).is_err());
    }
}
