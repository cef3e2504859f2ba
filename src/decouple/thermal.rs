//! The thermal model: piecewise-linear rotation rates (″/°C) per axis, one rate per
//! temperature range on each side of the reference temperature, integrated from it:
//! angle(T) = rate_low·(T − T_ref) below T_ref, rate_high·(T − T_ref) above. Defaults: the
//! paper's Table 2 mounting (fixture, m) and flange (prism B, m⊗s) rows, T_ref = 20 °C; the
//! sensor's boresight drift b relative to its flange is zero unless configured.

use crate::decouple::table2::{FLANGE, MOUNTING};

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
    /// Table 2's flange rates to first order); b = 0.
    fn default() -> Self {
        let s = |r: usize| [0, 1, 2].map(|a| FLANGE[r][a] - MOUNTING[r][a]);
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
            boresight: Rates::ZERO,
        }
    }
}
