//! `starplate plate`: the star plate a rig builder drills for a pointing.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use starplate::sky::catalog::Catalog;
use starplate::sky::plate::{write_plate_csv, PlateRequest};

/// Arguments of `plate`.
#[derive(Args, Debug)]
pub struct PlateArgs {
    /// Boresight right ascension, deg.
    #[arg(
        long,
        allow_hyphen_values = true,
        required_unless_present = "quaternion"
    )]
    pub ra: Option<f64>,
    /// Boresight declination, deg.
    #[arg(
        long,
        allow_hyphen_values = true,
        required_unless_present = "quaternion"
    )]
    pub dec: Option<f64>,
    /// The attitude as q_sensor_from_icrs, scalar first: q0,q1,q2,q3 (instead of --ra/--dec/--roll).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, conflicts_with_all = ["ra", "dec"])]
    pub quaternion: Option<Vec<f64>>,
    /// Roll: the image's up from north through east, deg.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub roll: f64,
    /// Faintest Johnson V.
    #[arg(long, default_value_t = 6.5)]
    pub mag_limit: f64,
    /// Field of view (square), deg.
    #[arg(long, default_value_t = 12.0)]
    pub field_deg: f64,
    /// Epoch of the positions, Julian years (proper motion from J1991.25).
    #[arg(long, default_value_t = 1991.25)]
    pub epoch: f64,
    /// Collimator focal length, mm.
    #[arg(long, default_value_t = 1122.5)]
    pub focal_length_mm: f64,
    /// Pinhole diameter, µm.
    #[arg(long, default_value_t = 25.0)]
    pub pinhole_um: f64,
    /// Closest pinhole separation, mm.
    #[arg(long, default_value_t = 0.25)]
    pub min_separation_mm: f64,
    /// Drop the fainter of two close stars instead of merging them.
    #[arg(long)]
    pub drop_close: bool,
    /// Another catalogue (same CSV columns as assets/hipparcos_hp8.5.csv).
    #[arg(long)]
    pub catalog: Option<PathBuf>,
    /// The plate CSV.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `plate`.
pub fn run(a: &PlateArgs) -> Result<()> {
    let quaternion = match &a.quaternion {
        Some(q) => {
            anyhow::ensure!(
                q.len() == 4,
                "`--quaternion` takes four numbers, q0,q1,q2,q3"
            );
            Some([q[0], q[1], q[2], q[3]])
        }
        None => None,
    };
    let req = PlateRequest {
        ra_deg: a.ra.unwrap_or(0.0),
        dec_deg: a.dec.unwrap_or(0.0),
        roll_deg: a.roll,
        mag_limit: a.mag_limit,
        field_deg: a.field_deg,
        epoch_jyear: a.epoch,
        focal_length_mm: a.focal_length_mm,
        pinhole_um: a.pinhole_um,
        min_separation_mm: a.min_separation_mm,
        merge: !a.drop_close,
        quaternion,
    };
    req.check()?;
    let cat = match &a.catalog {
        Some(p) => Catalog::load(p)?,
        None => Catalog::embedded(),
    };
    let made = req.make(&cat)?;
    let plate = &made.plate;
    let [ra_deg, dec_deg, roll_deg] = made.ra_dec_roll_deg;
    let q = made.quaternion;
    write_plate_csv(&a.out, plate)?;
    println!(
        "plate for RA {:.4}° Dec {:+.4}° roll {:.2}° (q_sensor_from_icrs = [{:.9}, {:.9}, {:.9}, {:.9}]), V ≤ {}: {} stars, {} pinholes -> {}",
        ra_deg, dec_deg, roll_deg, q[0], q[1], q[2], q[3], a.mag_limit, made.star_count, plate.pinholes.len(), a.out.display()
    );
    for (kept, other) in &plate.merged {
        println!(
            "merged: HIP {other} into the pinhole of HIP {kept} (closer than {} mm)",
            a.min_separation_mm
        );
    }
    for (kept, other) in &plate.dropped {
        println!(
            "dropped: HIP {other}, closer than {} mm to HIP {kept}",
            a.min_separation_mm
        );
    }
    Ok(())
}
