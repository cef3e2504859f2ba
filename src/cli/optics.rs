//! `starplate optics report`: the collimator's imaging quality against its specification.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use starplate::optics::report;

/// Optics commands.
#[derive(Subcommand, Debug)]
pub enum OpticsCommand {
    /// Wavefront, Strehl, MTF at 38 lp/mm, EE80 and distortion per field point: JSON, CSV, PNG.
    Report(ReportArgs),
}

/// Arguments of `optics report`.
#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Configuration (TOML); default: the embedded default scene.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory (report.json, report.csv, mtf_sagittal.png, mtf_tangential.png,
    /// wavefront.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the report's JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `optics report`.
pub fn run(a: &ReportArgs) -> Result<()> {
    let cfg = super::load_config(&a.config)?;
    cfg.validate()?;
    let optics = cfg.collimator_optics()?;
    let r = report::write(&optics, &a.out)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!(
            "field   PV     RMS    Strehl  MTF38 sag/tan (400, 650, 1100 nm, poly)                EE80   distortion"
        );
        for f in &r.fields {
            let m = |s: &report::MtfSet| {
                format!(
                    "{:.3} {:.3} {:.3} {:.3}",
                    s["400"], s["650"], s["1100"], s["poly"]
                )
            };
            println!(
                "{:5.1}°  {:.4} {:.4} {:.3}   {} / {}   {:.2} µm  {:+.2} µm",
                f.field_deg,
                f.wavefront_pv_waves,
                f.wavefront_rms_waves,
                f.strehl,
                m(&f.mtf38_sagittal),
                m(&f.mtf38_tangential),
                f.ee80_radius_um,
                f.distortion_um
            );
        }
        println!(
            "diffraction limit at 38 lp/mm: 400 nm {:.3}, 650 nm {:.3}, 1100 nm {:.3}, poly {:.3}; files in {}",
            r.diffraction_mtf38["400"],
            r.diffraction_mtf38["650"],
            r.diffraction_mtf38["1100"],
            r.diffraction_mtf38["poly"],
            a.out.display()
        );
    }
    Ok(())
}
