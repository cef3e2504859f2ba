//! The thermal model: piecewise-linear rotation rates (″/°C) per axis, one rate per
//! temperature range on each side of the reference temperature, integrated from it:
//! angle(T) = rate_low·(T − T_ref) below T_ref, rate_high·(T − T_ref) above. Defaults: the
//! paper's Table 2 mounting (fixture, m) and flange (prism B, m⊗s) rows, T_ref = 20 °C, and
//! the sensor's boresight drift b relative to its flange such that the sensor's own drift s⊗b
//! is Table 2's "ideal" row with the Y-sign erratum (DESIGN.md §2–3): b = ideal′ − (flange −
//! mounting) = (−0.0166, 0.0121, −0.0084) ″/°C below 20 °C and (−0.0011, 0.0047, 0.0129)
//! above, every axis under the paper's 0.02 (first order: the rotations are arcseconds).

use crate::decouple::table2::{FLANGE, IDEAL, MOUNTING};

/// Arcseconds per radian.
pub const ARCSEC_PER_RAD: f64 = 648_000.0 / std::f64::consts::PI;

/// Rates of one rotation about X, Y, Z below and above the reference temperature, ″/°C.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rates {
    /// Below T_ref.
    pub low: [f64; 3],
    /// Above T_ref.
    pub high: [f64; 3],
}

impl Rates {
    /// No drift.
    pub const ZERO: Self = Self {
        low: [0.0; 3],
        high: [0.0; 3],
    };

    /// The rotation angles (rad) at `t_c` for reference `t_ref_c`.
    pub fn angles_rad(&self, t_c: f64, t_ref_c: f64) -> [f64; 3] {
        let dt = t_c - t_ref_c;
        let r = if dt < 0.0 { self.low } else { self.high };
        [
            r[0] * dt / ARCSEC_PER_RAD,
            r[1] * dt / ARCSEC_PER_RAD,
            r[2] * dt / ARCSEC_PER_RAD,
        ]
    }
}

/// The three rotations' rates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThermalModel {
    /// Reference temperature, °C.
    pub t_ref_c: f64,
    /// Fixture deformation m.
    pub fixture: Rates,
    /// Flange relative to the fixture, s.
    pub flange: Rates,
    /// Boresight relative to the flange, b.
    pub boresight: Rates,
}

impl Default for ThermalModel {
    /// m = Table 2's mounting rows; s = flange − mounting (so that prism B, m⊗s, drifts at
    /// Table 2's flange rates to first order); b = ideal′ − s, ideal′ the "ideal" row with its
    /// Y sign flipped (so that s⊗b drifts at it).
    fn default() -> Self {
        let s = |r: usize| [0, 1, 2].map(|a| FLANGE[r][a] - MOUNTING[r][a]);
        let ideal = |r: usize, a: usize| if a == 1 { -IDEAL[r][a] } else { IDEAL[r][a] };
        let b = |r: usize| [0, 1, 2].map(|a| ideal(r, a) - (FLANGE[r][a] - MOUNTING[r][a]));
        Self {
            t_ref_c: 20.0,
            fixture: Rates {
                low: MOUNTING[0],
                high: MOUNTING[1],
            },
            flange: Rates {
                low: s(0),
                high: s(1),
            },
            boresight: Rates {
                low: b(0),
                high: b(1),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_boresight_drift_is_small_and_makes_s_b_the_ideal_row() {
        let t = ThermalModel::default();
        let want = [[-0.0166, 0.0121, -0.0084], [-0.0011, 0.0047, 0.0129]];
        for (r, (b, s)) in [
            (t.boresight.low, t.flange.low),
            (t.boresight.high, t.flange.high),
        ]
        .iter()
        .enumerate()
        {
            for a in 0..3 {
                assert!((b[a] - want[r][a]).abs() < 5e-5, "{r} {a}: {}", b[a]);
                assert!(b[a].abs() < 0.02);
                let sb = s[a] + b[a];
                let ideal = if a == 1 { -IDEAL[r][a] } else { IDEAL[r][a] };
                assert!((sb - ideal).abs() < 1e-12);
            }
        }
    }
}
