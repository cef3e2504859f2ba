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
use crate::model::rng::{draw, uniform_open01, Counter, Purpose};
use crate::sky::catalog::{Catalog, CatalogStar, CATALOG_EPOCH_JYEAR};
use crate::sky::field_query::{query, FieldParams, FieldStar};
use crate::sky::pointing::Attitude;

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

/// The plate of `stars` (brightest first, as [`crate::sky::field_query::query`] returns them).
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

/// A synthetic plate: stars placed on the plate rather than taken from the sky.
#[derive(Clone, Debug, PartialEq)]
pub enum SyntheticPlate {
    /// One star on the axis.
    Single {
        /// Its V.
        v_mag: f64,
        /// Its B−V.
        b_v: f64,
    },
    /// n × n stars evenly over the field (cell centres).
    Grid {
        /// Stars per side.
        n: usize,
        /// Their V.
        v_mag: f64,
        /// Their B−V.
        b_v: f64,
    },
    /// Stars uniform over the field, V from a power law (density ∝ 10^(slope·V)).
    Random {
        /// Stars.
        count: usize,
        /// Brightest V.
        v_min: f64,
        /// Faintest V.
        v_max: f64,
        /// d log10 N / dV.
        slope: f64,
        /// B−V of every star.
        b_v: f64,
        /// Seed.
        seed: u64,
    },
    /// Stars read from a CSV with columns `x_mm`, `y_mm`, `v_mag` and optionally `b_v` and
    /// `hip` (the plate CSV that `starplate plate` writes qualifies).
    Csv(std::path::PathBuf),
}

/// The stars of a synthetic plate of collimator focal length `f_mm` and field half-widths,
/// as field stars (HIP 0 unless the CSV names one; RA/Dec through `att`).
pub fn synthetic_stars(
    kind: &SyntheticPlate,
    att: &Attitude,
    f_mm: f64,
    half_x_rad: f64,
    half_y_rad: f64,
) -> Result<Vec<FieldStar>> {
    let (tx_max, ty_max) = (half_x_rad.tan(), half_y_rad.tan());
    let star = |hip: u32, tan_x: f64, tan_y: f64, v: f64, b_v: f64| {
        let u = att.unproject(tan_x, tan_y);
        FieldStar {
            star: CatalogStar {
                hip,
                ra_rad: u[1].atan2(u[0]).rem_euclid(std::f64::consts::TAU),
                dec_rad: u[2].clamp(-1.0, 1.0).asin(),
                pm_ra_mas_yr: 0.0,
                pm_dec_mas_yr: 0.0,
                hp_mag: v,
                b_v,
                v_i: 0.0,
            },
            v_mag: v,
            tan_x,
            tan_y,
        }
    };
    let mut out = match kind {
        SyntheticPlate::Single { v_mag, b_v } => vec![star(0, 0.0, 0.0, *v_mag, *b_v)],
        SyntheticPlate::Grid { n, v_mag, b_v } => {
            let n = (*n).max(1);
            let c = |i: usize, m: f64| (2.0 * (i as f64 + 0.5) / n as f64 - 1.0) * m;
            (0..n * n)
                .map(|k| star(0, c(k % n, tx_max), c(k / n, ty_max), *v_mag, *b_v))
                .collect()
        }
        SyntheticPlate::Random {
            count,
            v_min,
            v_max,
            slope,
            b_v,
            seed,
        } => (0..*count)
            .map(|i| {
                let r = draw(*seed, Counter::new(Purpose::Scene, i as u32).with_draw(60));
                let u = |k: usize| uniform_open01(r[k]);
                let v = if slope.abs() < 1e-12 || v_max <= v_min {
                    v_min + u(2) * (v_max - v_min)
                } else {
                    let (a, b) = (10f64.powf(slope * v_min), 10f64.powf(slope * v_max));
                    (a + u(2) * (b - a)).log10() / slope
                };
                star(
                    0,
                    (2.0 * u(0) - 1.0) * tx_max,
                    (2.0 * u(1) - 1.0) * ty_max,
                    v,
                    *b_v,
                )
            })
            .collect(),
        SyntheticPlate::Csv(path) => {
            let fmt = |m: String| Error::Format {
                path: path.clone(),
                message: m,
            };
            let mut rdr = csv::Reader::from_path(path).map_err(|e| fmt(e.to_string()))?;
            let h = rdr.headers().map_err(|e| fmt(e.to_string()))?.clone();
            let col = |name: &str| h.iter().position(|c| c == name);
            let need = |name: &str| col(name).ok_or_else(|| fmt(format!("no `{name}` column")));
            let (cx, cy, cv) = (need("x_mm")?, need("y_mm")?, need("v_mag")?);
            let (cb, ch) = (col("b_v"), col("hip"));
            let mut v = Vec::new();
            for (i, rec) in rdr.records().enumerate() {
                let line = i + 2;
                let rec = rec.map_err(|e| fmt(format!("line {line}: {e}")))?;
                let num = |c: usize, name: &str| -> Result<f64> {
                    rec.get(c)
                        .and_then(|s| s.trim().parse::<f64>().ok())
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| fmt(format!("line {line}: column `{name}` is not a number")))
                };
                let b_v = match cb {
                    Some(c) => num(c, "b_v")?,
                    None => 0.65,
                };
                let hip = ch
                    .and_then(|c| rec.get(c))
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(0);
                v.push(star(
                    hip,
                    num(cx, "x_mm")? / f_mm,
                    -num(cy, "y_mm")? / f_mm,
                    num(cv, "v_mag")?,
                    b_v,
                ));
            }
            v
        }
    };
    out.sort_by(|a, b| a.v_mag.total_cmp(&b.v_mag));
    Ok(out)
}

/// A plate for an attitude, as `starplate plate` and the Python module's `plate` ask for it:
/// the catalogue's stars of V ≤ `mag_limit` in a square field of `field_deg` at
/// `epoch_jyear`, drilled through a collimator of `focal_length_mm`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlateRequest {
    /// Boresight right ascension, deg (ignored with `quaternion`).
    pub ra_deg: f64,
    /// Boresight declination, deg (ignored with `quaternion`).
    pub dec_deg: f64,
    /// Roll: the image's up from north through east, deg (ignored with `quaternion`).
    pub roll_deg: f64,
    /// Faintest Johnson V.
    pub mag_limit: f64,
    /// Field of view (square), deg.
    pub field_deg: f64,
    /// Epoch of the positions, Julian years (proper motion from J1991.25).
    pub epoch_jyear: f64,
    /// Collimator focal length, mm.
    pub focal_length_mm: f64,
    /// Pinhole diameter, µm.
    pub pinhole_um: f64,
    /// Closest pinhole separation, mm.
    pub min_separation_mm: f64,
    /// Merge close pinholes (true) or drop the fainter (false).
    pub merge: bool,
    /// The attitude as q_sensor_from_icrs, scalar first, instead of RA/Dec/roll.
    pub quaternion: Option<[f64; 4]>,
}

impl Default for PlateRequest {
    /// The CLI's defaults: the rig's collimator and a 12° field at the catalogue's epoch.
    fn default() -> Self {
        let p = PlateParams::default();
        Self {
            ra_deg: 0.0,
            dec_deg: 0.0,
            roll_deg: 0.0,
            mag_limit: 6.5,
            field_deg: 12.0,
            epoch_jyear: CATALOG_EPOCH_JYEAR,
            focal_length_mm: p.focal_length_mm,
            pinhole_um: p.pinhole_diameter_um,
            min_separation_mm: p.min_separation_mm,
            merge: p.merge,
            quaternion: None,
        }
    }
}

/// A plate with the attitude and stars it was made for.
#[derive(Clone, Debug)]
pub struct MadePlate {
    /// The attitude's (RA, Dec, roll), deg.
    pub ra_dec_roll_deg: [f64; 3],
    /// q_sensor_from_icrs, scalar first.
    pub quaternion: [f64; 4],
    /// Catalogue stars in the field.
    pub star_count: usize,
    /// The plate.
    pub plate: Plate,
}

impl MadePlate {
    /// As JSON: the attitude, `stars`, `pinholes` (the CSV's rows), `merged` and `dropped`
    /// (kept, other) HIP pairs.
    pub fn to_json(&self) -> serde_json::Value {
        let [ra, dec, roll] = self.ra_dec_roll_deg;
        serde_json::json!({
            "ra_deg": ra,
            "dec_deg": dec,
            "roll_deg": roll,
            "q_sensor_from_icrs": self.quaternion,
            "stars": self.star_count,
            "pinholes": self.plate.pinholes,
            "merged": self.plate.merged,
            "dropped": self.plate.dropped,
        })
    }
}

impl PlateRequest {
    /// Checks every value: an error names the CLI's flag (`--ra`, …) of the first bad one.
    pub fn check(&self) -> Result<()> {
        let checks = [
            ("--ra", self.ra_deg, (0.0..360.0).contains(&self.ra_deg)),
            (
                "--dec",
                self.dec_deg,
                (-90.0..=90.0).contains(&self.dec_deg),
            ),
            ("--roll", self.roll_deg, self.roll_deg.is_finite()),
            ("--mag-limit", self.mag_limit, self.mag_limit.is_finite()),
            (
                "--field-deg",
                self.field_deg,
                self.field_deg > 0.0 && self.field_deg < 90.0,
            ),
            (
                "--epoch",
                self.epoch_jyear,
                (1000.0..3000.0).contains(&self.epoch_jyear),
            ),
            (
                "--focal-length-mm",
                self.focal_length_mm,
                self.focal_length_mm > 0.0 && self.focal_length_mm.is_finite(),
            ),
            (
                "--pinhole-um",
                self.pinhole_um,
                self.pinhole_um > 0.0 && self.pinhole_um.is_finite(),
            ),
            (
                "--min-separation-mm",
                self.min_separation_mm,
                self.min_separation_mm >= 0.0 && self.min_separation_mm.is_finite(),
            ),
        ];
        for (key, v, ok) in checks {
            if !ok {
                return Err(Error::Invalid {
                    key: key.into(),
                    message: format!("{v} is out of range"),
                });
            }
        }
        if let Some(q) = self.quaternion {
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !(n > 1e-6 && n.is_finite()) {
                return Err(Error::Invalid {
                    key: "--quaternion".into(),
                    message: format!("has norm {n}"),
                });
            }
        }
        Ok(())
    }

    /// The plate of `catalog`'s stars for this request.
    pub fn make(&self, catalog: &Catalog) -> Result<MadePlate> {
        self.check()?;
        let att = match self.quaternion {
            Some(q) => Attitude::from_quaternion(q),
            None => Attitude::from_ra_dec_roll(
                self.ra_deg.to_radians(),
                self.dec_deg.to_radians(),
                self.roll_deg.to_radians(),
            ),
        };
        let (r, d, o) = att.ra_dec_roll();
        let half = (self.field_deg / 2.0).to_radians();
        let stars = query(
            catalog,
            &att,
            &FieldParams {
                half_width_x_rad: half,
                half_width_y_rad: half,
                v_limit: self.mag_limit,
                epoch_jyear: self.epoch_jyear,
            },
        );
        let plate = make_plate(
            &stars,
            &PlateParams {
                focal_length_mm: self.focal_length_mm,
                pinhole_diameter_um: self.pinhole_um,
                min_separation_mm: self.min_separation_mm,
                merge: self.merge,
            },
        );
        Ok(MadePlate {
            ra_dec_roll_deg: [r.to_degrees(), d.to_degrees(), o.to_degrees()],
            quaternion: att.quaternion(),
            star_count: stars.len(),
            plate,
        })
    }
}
