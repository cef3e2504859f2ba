//! `starplate plate`: the star plate a rig builder drills for a pointing.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use starplate::sky::catalog::Catalog;
use starplate::sky::field_query::{query, FieldParams};
use starplate::sky::plate::{make_plate, write_plate_csv, PlateParams};
use starplate::sky::pointing::Attitude;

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
    let (ra, dec) = (a.ra.unwrap_or(0.0), a.dec.unwrap_or(0.0));
    let checks = [
        ("--ra", ra, (0.0..360.0).contains(&ra)),
        ("--dec", dec, (-90.0..=90.0).contains(&dec)),
        ("--roll", a.roll, a.roll.is_finite()),
        ("--mag-limit", a.mag_limit, a.mag_limit.is_finite()),
        (
            "--field-deg",
            a.field_deg,
            a.field_deg > 0.0 && a.field_deg < 90.0,
        ),
        ("--epoch", a.epoch, (1000.0..3000.0).contains(&a.epoch)),
        (
            "--focal-length-mm",
            a.focal_length_mm,
            a.focal_length_mm > 0.0 && a.focal_length_mm.is_finite(),
        ),
        (
            "--pinhole-um",
            a.pinhole_um,
            a.pinhole_um > 0.0 && a.pinhole_um.is_finite(),
        ),
        (
            "--min-separation-mm",
            a.min_separation_mm,
            a.min_separation_mm >= 0.0 && a.min_separation_mm.is_finite(),
        ),
    ];
    for (key, v, ok) in checks {
        anyhow::ensure!(ok, "`{key}` = {v} is out of range");
    }
    let cat = match &a.catalog {
        Some(p) => Catalog::load(p)?,
        None => Catalog::embedded(),
    };
    let att = match &a.quaternion {
        Some(q) => {
            anyhow::ensure!(
                q.len() == 4,
                "`--quaternion` takes four numbers, q0,q1,q2,q3"
            );
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            anyhow::ensure!(n > 1e-6 && n.is_finite(), "`--quaternion` has norm {n}");
            Attitude::from_quaternion([q[0], q[1], q[2], q[3]])
        }
        None => Attitude::from_ra_dec_roll(ra.to_radians(), dec.to_radians(), a.roll.to_radians()),
    };
    let (ra_deg, dec_deg, roll_deg) = {
        let (r, d, o) = att.ra_dec_roll();
        (r.to_degrees(), d.to_degrees(), o.to_degrees())
    };
    let half = (a.field_deg / 2.0).to_radians();
    let stars = query(
        &cat,
        &att,
        &FieldParams {
            half_width_x_rad: half,
            half_width_y_rad: half,
            v_limit: a.mag_limit,
            epoch_jyear: a.epoch,
        },
    );
    let plate = make_plate(
        &stars,
        &PlateParams {
            focal_length_mm: a.focal_length_mm,
            pinhole_diameter_um: a.pinhole_um,
            min_separation_mm: a.min_separation_mm,
            merge: !a.drop_close,
        },
    );
    write_plate_csv(&a.out, &plate).with_context(|| format!("writing {}", a.out.display()))?;
    let q = att.quaternion();
    println!(
        "plate for RA {:.4}° Dec {:+.4}° roll {:.2}° (q_sensor_from_icrs = [{:.9}, {:.9}, {:.9}, {:.9}]), V ≤ {}: {} stars, {} pinholes -> {}",
        ra_deg, dec_deg, roll_deg, q[0], q[1], q[2], q[3], a.mag_limit, stars.len(), plate.pinholes.len(), a.out.display()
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
