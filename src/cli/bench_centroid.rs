//! `starplate bench centroid`: accuracy vs the Cramér–Rao bound, S-curves, completeness and
//! throughput, as JSON, markdown and PNG plots.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use serde::Serialize;
use starplate::benchmark::centroid::{
    markdown, run as run_bench, AccuracyRow, BenchParams, BenchReport,
};
use starplate::io::atomic::write_bytes_atomic;
use starplate::io::plot::{write_chart, Chart, Series};
use starplate::render::{BackendChoice, Renderer};

/// Arguments of `bench centroid`.
#[derive(Args, Debug)]
pub struct BenchCentroidArgs {
    /// Print the JSON report instead of the markdown one.
    #[arg(long)]
    pub json: bool,
    /// Also write report.json, report.md and the PNG plots into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Renderer backend: auto | vulkan | gl | cpu.
    #[arg(long, env = "STARPLATE_BACKEND", default_value = "auto", value_parser = super::parse_backend)]
    pub backend: BackendChoice,
    /// Stars per side of each accuracy grid (side² stars per SNR).
    #[arg(long, default_value_t = 32)]
    pub grid_side: usize,
    /// Side of the completeness / throughput frame, px.
    #[arg(long, default_value_t = 2048)]
    pub field_px: u32,
    /// Stars of the completeness / throughput frame.
    #[arg(long, default_value_t = 1000)]
    pub field_stars: usize,
    /// Timed throughput runs (median).
    #[arg(long, default_value_t = 7)]
    pub runs: usize,
}

/// The `--json` document: the contract's keys first.
#[derive(Serialize)]
struct Json<'a> {
    #[serde(flatten)]
    report: &'a BenchReport,
}

/// One curve per method of `f` against SNR.
fn per_method(rows: &[&AccuracyRow], f: fn(&AccuracyRow) -> f64) -> Vec<Series> {
    starplate::centroid::Method::ALL
        .iter()
        .map(|m| Series {
            label: m.name().into(),
            points: rows
                .iter()
                .filter(|a| a.method == *m)
                .map(|a| (a.snr, f(a)))
                .collect(),
            dashed: false,
        })
        .collect()
}

fn plots(dir: &std::path::Path, rep: &BenchReport) -> Result<()> {
    let mut sigmas: Vec<f64> = rep.accuracy.iter().map(|a| a.psf_sigma_px).collect();
    sigmas.dedup();
    for s in sigmas {
        let rows: Vec<_> = rep
            .accuracy
            .iter()
            .filter(|a| a.psf_sigma_px == s)
            .collect();
        let mut series = per_method(&rows, |a| a.rms_px);
        series.push(Series {
            label: "Cramér–Rao bound".into(),
            points: rows
                .iter()
                .filter(|a| a.method == starplate::centroid::Method::Cog)
                .map(|a| (a.snr, a.crlb_px))
                .collect(),
            dashed: true,
        });
        let chart = Chart {
            title: format!("Centroid RMS error vs SNR (Gaussian PSF, σ = {s} px)"),
            x_label: "SNR".into(),
            y_label: "per-axis RMS error [px]".into(),
            log_x: true,
            log_y: true,
            series,
        };
        write_chart(&dir.join(format!("accuracy_sigma{s}.png")), &chart)?;
        let mut ratio = per_method(&rows, |a| a.ratio);
        let snr_span = |v: f64| vec![(rows[0].snr, v), (rows[rows.len() - 1].snr, v)];
        ratio.push(Series {
            label: "target: gauss 1.15".into(),
            points: snr_span(1.15),
            dashed: true,
        });
        ratio.push(Series {
            label: "target: iwc 1.5".into(),
            points: snr_span(1.5),
            dashed: true,
        });
        let chart = Chart {
            title: format!("RMS error / Cramér–Rao bound (σ = {s} px)"),
            x_label: "SNR".into(),
            y_label: "rms / CRLB".into(),
            log_x: true,
            log_y: false,
            series: ratio,
        };
        write_chart(&dir.join(format!("ratio_sigma{s}.png")), &chart)?;
    }
    let chart = Chart {
        title: "S-curve: x error vs sub-pixel phase (noiseless)".into(),
        x_label: "phase [px]".into(),
        y_label: "x error [px]".into(),
        log_x: false,
        log_y: false,
        series: rep
            .scurve
            .iter()
            .map(|c| Series {
                label: format!("{} σ={}", c.method.name(), c.psf_sigma_px),
                points: c.points.clone(),
                dashed: false,
            })
            .collect(),
    };
    write_chart(&dir.join("scurve.png"), &chart)?;
    let chart = Chart {
        title: "Completeness vs magnitude (IWC, σ = 1 px)".into(),
        x_label: "magnitude".into(),
        y_label: "completeness".into(),
        log_x: false,
        log_y: false,
        series: vec![Series {
            label: "completeness".into(),
            points: rep
                .completeness
                .iter()
                .map(|c| (0.5 * (c.mag_lo + c.mag_hi), c.completeness))
                .collect(),
            dashed: false,
        }],
    };
    write_chart(&dir.join("completeness.png"), &chart)?;
    Ok(())
}

/// Runs `bench centroid`.
pub fn run(a: &BenchCentroidArgs) -> Result<()> {
    anyhow::ensure!(a.grid_side >= 1, "`--grid-side` must be at least 1");
    anyhow::ensure!(a.field_px >= 16, "`--field-px` must be at least 16");
    let (mut renderer, warning) = Renderer::open(a.backend)?;
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    let bp = BenchParams {
        grid_side: a.grid_side,
        field_px: a.field_px,
        field_stars: a.field_stars,
        throughput_runs: a.runs,
        ..Default::default()
    };
    let rep = run_bench(&mut renderer, &bp).context("running the centroid benchmark")?;
    let json = serde_json::to_string_pretty(&Json { report: &rep })?;
    let md = markdown(&rep);
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        write_bytes_atomic(&dir.join("report.json"), json.as_bytes())?;
        write_bytes_atomic(&dir.join("report.md"), md.as_bytes())?;
        plots(dir, &rep)?;
    }
    if a.json {
        println!("{json}");
    } else {
        print!("{md}");
    }
    Ok(())
}
