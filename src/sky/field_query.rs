//! Field queries: the catalogue stars inside a rectangular field of view around an attitude,
//! through the catalogue's zone index (a cone around the boresight covering the field's
//! corners, then the exact rectangle test on the tangent plane).

use crate::sky::catalog::{Catalog, CatalogStar, CATALOG_EPOCH_JYEAR};
use crate::sky::photometry::v_from_hp;
use crate::sky::pointing::Attitude;

/// What to select.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FieldParams {
    /// Half-width of the field along the image's x (sensor Y), rad.
    pub half_width_x_rad: f64,
    /// Half-width along the image's y (sensor Z), rad.
    pub half_width_y_rad: f64,
    /// Faintest V magnitude kept.
    pub v_limit: f64,
    /// Epoch of the positions, Julian years (proper motion applied from J1991.25).
    pub epoch_jyear: f64,
}

impl Default for FieldParams {
    /// The collimator's 12° × 12° field, V ≤ 6.5, at the catalogue epoch.
    fn default() -> Self {
        Self {
            half_width_x_rad: 6f64.to_radians(),
            half_width_y_rad: 6f64.to_radians(),
            v_limit: 6.5,
            epoch_jyear: CATALOG_EPOCH_JYEAR,
        }
    }
}

/// A star in the field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FieldStar {
    /// The catalogue entry.
    pub star: CatalogStar,
    /// Johnson V.
    pub v_mag: f64,
    /// Tangent-plane coordinate along the image's x (tan of the field angle).
    pub tan_x: f64,
    /// Tangent-plane coordinate along the image's y (down).
    pub tan_y: f64,
}

/// The fastest proper motion in the catalogue is ~10.4″/yr (Barnard's star is fainter than
/// the shipped limit; 61 Cyg A has 5.3″/yr): 11″/yr bounds every star's motion.
const MAX_PM_RAD_PER_YR: f64 = 11.0 / 206_264.806;

fn select(att: &Attitude, p: &FieldParams, s: &CatalogStar) -> Option<FieldStar> {
    let v = v_from_hp(s.hp_mag, s.b_v);
    if v > p.v_limit {
        return None;
    }
    let (tx, ty) = att.project(s.unit_vector(p.epoch_jyear))?;
    (tx.abs() <= p.half_width_x_rad.tan() && ty.abs() <= p.half_width_y_rad.tan()).then_some(
        FieldStar {
            star: *s,
            v_mag: v,
            tan_x: tx,
            tan_y: ty,
        },
    )
}

fn sorted(mut v: Vec<FieldStar>) -> Vec<FieldStar> {
    v.sort_by(|a, b| {
        a.v_mag
            .total_cmp(&b.v_mag)
            .then(a.star.hip.cmp(&b.star.hip))
    });
    v
}

/// The stars of `cat` in the field of `att`, brightest first.
pub fn query(cat: &Catalog, att: &Attitude, p: &FieldParams) -> Vec<FieldStar> {
    let (ra, dec, _) = att.ra_dec_roll();
    let corner = (p.half_width_x_rad.tan().powi(2) + p.half_width_y_rad.tan().powi(2))
        .sqrt()
        .atan();
    let margin = MAX_PM_RAD_PER_YR * (p.epoch_jyear - CATALOG_EPOCH_JYEAR).abs() + 1e-9;
    let mut idx = Vec::new();
    cat.cone(ra, dec, corner + margin, &mut idx);
    let stars = cat.stars();
    sorted(
        idx.iter()
            .filter_map(|&i| select(att, p, &stars[i as usize]))
            .collect(),
    )
}

/// The same by testing every star (the reference the index is checked against).
pub fn query_brute_force(cat: &Catalog, att: &Attitude, p: &FieldParams) -> Vec<FieldStar> {
    sorted(
        cat.stars()
            .iter()
            .filter_map(|s| select(att, p, s))
            .collect(),
    )
}
