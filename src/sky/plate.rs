//! The star plate: where the rig builder drills a pinhole for each field star.
//!
//! The collimator (focal length f) images its focal plane at infinity, so a star at field
//! angle θ needs a pinhole at f·tan θ from the axis (gnomonic projection). Plate axes, as a
//! person facing the plate from the collimator sees them: x to the right, y up, origin on the
//! collimator's axis; these are the sensor image's right and up (the collimator shows the
//! plate upright, like a magnifier): x_mm = f·tan_x, y_mm = −f·tan_y. Pinholes closer than a
//! minimum separation are merged (the brighter star keeps its entry, the pinhole moves to the
//! flux-weighted mean and takes the summed flux) or the fainter one is dropped; the plate
//! lists both.

use serde::Serialize;

use crate::error::{Error, Result};
use crate::io::atomic::write_bytes_atomic;
use crate::sky::field::FieldStar;

/// How the plate is made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlateParams {
    /// Collimator focal length, mm.
    pub focal_length_mm: f64,
    /// Pinhole diameter, µm. 25 µm subtends 22 µrad through 1122.5 mm: a fifth of a 5.5-µm
    /// pixel behind a 50-mm lens, a point source for the sensor.
    pub pinhole_diameter_um: f64,
    /// Closest allowed pinhole separation, mm.
    pub min_separation_mm: f64,
    /// Merge close pinholes (true) or drop the fainter (false).
    pub merge: bool,
}

impl Default for PlateParams {
    fn default() -> Self {
        Self {
            focal_length_mm: 1122.5,
            pinhole_diameter_um: 25.0,
            min_separation_mm: 0.25,
            merge: true,
        }
    }
}

/// One pinhole (CSV row; the header is a contract).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Pinhole {
    /// HIP number of the star it stands for (the brightest, when merged).
    pub hip: u32,
    /// Right ascension (catalogue position, J1991.25), deg.
    pub ra_deg: f64,
    /// Declination, deg.
    pub dec_deg: f64,
    /// Johnson V (combined, when merged).
    pub v_mag: f64,
    /// B−V.
    pub b_v: f64,
    /// Plate x, mm (right, seen from the collimator).
    pub x_mm: f64,
    /// Plate y, mm (up).
    pub y_mm: f64,
    /// Diameter, µm.
    pub diameter_um: f64,
    /// Field angle along x, deg.
    pub field_x_deg: f64,
    /// Field angle along y (up), deg.
    pub field_y_deg: f64,
    /// HIP numbers merged into this pinhole, `;`-separated.
    pub merged_hip: String,
}

/// A plate and what happened to close pairs.
#[derive(Clone, Debug, Default)]
pub struct Plate {
    /// The pinholes, brightest first.
    pub pinholes: Vec<Pinhole>,
    /// (kept, merged) HIP pairs.
    pub merged: Vec<(u32, u32)>,
    /// (kept, dropped) HIP pairs.
    pub dropped: Vec<(u32, u32)>,
}

/// The plate of `stars` (brightest first, as [`crate::sky::field::query`] returns them).
pub fn make_plate(stars: &[FieldStar], p: &PlateParams) -> Plate {
    let f = p.focal_length_mm;
    let mut plate = Plate::default();
    // Flux (relative) of each pinhole, for merging.
    let mut flux: Vec<f64> = Vec::new();
    for s in stars {
        let (x, y) = (f * s.tan_x, -f * s.tan_y);
        let near = plate
            .pinholes
            .iter()
            .position(|h| (h.x_mm - x).hypot(h.y_mm - y) < p.min_separation_mm);
        let fl = 10f64.powf(-0.4 * s.v_mag);
        match near {
            Some(k) if p.merge => {
                let h = &mut plate.pinholes[k];
                let total = flux[k] + fl;
                h.x_mm = (h.x_mm * flux[k] + x * fl) / total;
                h.y_mm = (h.y_mm * flux[k] + y * fl) / total;
                h.v_mag = -2.5 * total.log10();
                h.field_x_deg = (h.x_mm / f).atan().to_degrees();
                h.field_y_deg = (h.y_mm / f).atan().to_degrees();
                if !h.merged_hip.is_empty() {
                    h.merged_hip.push(';');
                }
                h.merged_hip.push_str(&s.star.hip.to_string());
                flux[k] = total;
                plate.merged.push((h.hip, s.star.hip));
            }
            Some(k) => plate.dropped.push((plate.pinholes[k].hip, s.star.hip)),
            None => {
                flux.push(fl);
                plate.pinholes.push(Pinhole {
                    hip: s.star.hip,
                    ra_deg: s.star.ra_rad.to_degrees(),
                    dec_deg: s.star.dec_rad.to_degrees(),
                    v_mag: s.v_mag,
                    b_v: s.star.b_v,
                    x_mm: x,
                    y_mm: y,
                    diameter_um: p.pinhole_diameter_um,
                    field_x_deg: s.tan_x.atan().to_degrees(),
                    field_y_deg: (-s.tan_y).atan().to_degrees(),
                    merged_hip: String::new(),
                });
            }
        }
    }
    plate
}

/// The plate CSV's columns.
pub const PLATE_HEADER: [&str; 11] = [
    "hip",
    "ra_deg",
    "dec_deg",
    "v_mag",
    "b_v",
    "x_mm",
    "y_mm",
    "diameter_um",
    "field_x_deg",
    "field_y_deg",
    "merged_hip",
];

/// Writes the plate's CSV atomically.
pub fn write_plate_csv(path: &std::path::Path, plate: &Plate) -> Result<()> {
    let mut w = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    let fmt = |e: csv::Error| Error::Format {
        path: path.to_owned(),
        message: e.to_string(),
    };
    // The header is written even for an empty plate.
    w.write_record(PLATE_HEADER).map_err(fmt)?;
    for h in &plate.pinholes {
        w.serialize(h).map_err(fmt)?;
    }
    let bytes = w.into_inner().map_err(|e| Error::Format {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    write_bytes_atomic(path, &bytes)
}
