//! `starplate budget [--config FILE] --trials N --out DIR [--shard I/N] [--json]` and
//! `starplate budget merge DIR…`: the Monte Carlo error budget of the calibration.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use starplate::batch::Shard;
use starplate::budget::{read_trials, run as run_budget, summarise, BudgetParams, BudgetReport};
use starplate::campaign::parse_temps;
use starplate::io::atomic::write_bytes_atomic;
use starplate::io::plot::{write_chart, Chart, Series};
use starplate::render::{BackendChoice, Renderer};

/// Arguments of `budget`.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BudgetArgs {
    /// `merge DIR…`: summarise the shards' trials.
    #[command(subcommand)]
    pub command: Option<BudgetCommand>,
    /// Rig, scene and `[budget]` effects (default: the embedded default scene).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Monte Carlo trials (1–100000).
    #[arg(long, default_value_t = 100)]
    pub trials: u32,
    /// Trials (the first ones) that also run the sensitivity table's 2 + 2E campaigns (E
    /// enabled effects; common random numbers make a few enough).
    #[arg(long, default_value_t = 5)]
    pub sensitivity_trials: u32,
    /// Temperatures lo:hi:step, °C.
    #[arg(long, default_value = "-25:60:5", allow_hyphen_values = true)]
    pub temps: String,
    /// Star-sensor frames averaged at each temperature (1–1000; each divides the roll's
    /// noise by √N and costs ~0.15 s a 2048² frame on lavapipe).
    #[arg(long, default_value_t = 1)]
    pub frames_per_temp: u32,
    /// Output folder: trials/, report.json, report.md, tornado.png.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run only trials I, I + N, … (0 <= I < N); `budget merge` summarises.
    #[arg(long)]
    pub shard: Option<String>,
    /// Print the JSON report.
    #[arg(long)]
    pub json: bool,
    /// auto | vulkan | gl | cpu.
    #[arg(long, env = "STARPLATE_BACKEND", default_value = "auto", value_parser = super::parse_backend)]
    pub backend: BackendChoice,
    /// Where the PSF atlas is cached: a folder, or `off`.
    #[arg(long, env = "STARPLATE_ATLAS_CACHE")]
    pub atlas_cache: Option<String>,
}

/// `budget` subcommands.
#[derive(Subcommand, Debug)]
pub enum BudgetCommand {
    /// Summarise the trials of one or more budget folders into the first's report.
    Merge {
        /// The folders (each with a trials/ folder).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Print the JSON report.
        #[arg(long)]
        json: bool,
        /// The trial count the run was asked for: trials 0…N−1 must all be there (higher
        /// ones are left out). Without it, the trials present must run 0…K−1 with no gap.
        #[arg(long)]
        trials: Option<u32>,
    },
}

fn json_of(r: &BudgetReport) -> Result<String> {
    Ok(serde_json::to_string_pretty(r)?)
}

fn markdown(r: &BudgetReport) -> String {
    let mut s = format!(
        "# starplate budget\n\n{} trials ({:.1} s of campaigns). Calibration error = fitted rate − truth, ″/°C; s⊗b is the sensor's own drift, b the boresight relative to its flange.\n\n| range | axis | quantity | mean | σ | p95 |error| |\n|---|---|---|---|---|---|\n",
        r.trials, r.elapsed_s
    );
    for x in &r.rates {
        s.push_str(&format!(
            "| {} | {} | {} | {:.5} | {:.5} | {:.5} |\n",
            x.range,
            x.axis,
            x.quantity,
            x.mean_error_arcsec_per_c,
            x.sigma_arcsec_per_c,
            x.p95_abs_arcsec_per_c
        ));
    }
    if !r.sensitivity.is_empty() {
        s.push_str("\nSensitivity (worst RMS over ranges, axes and quantities, ″/°C; contribution = RMS of alone − none, the common noise removed):\n\n| effect | alone | all but it | contribution |\n|---|---|---|---|\n");
        for x in &r.sensitivity {
            s.push_str(&format!(
                "| {} | {:.5} | {:.5} | {:.5} |\n",
                x.effect,
                x.sigma_alone_arcsec_per_c,
                x.sigma_without_arcsec_per_c,
                x.contribution_arcsec_per_c
            ));
        }
        if let Some(n) = r.noise_only_sigma_arcsec_per_c {
            s.push_str(&format!("\nNoise only (no effect): {n:.5} ″/°C.\n"));
        }
    }
    let worst = r
        .rates
        .iter()
        .max_by(|a, b| a.p95_abs_arcsec_per_c.total_cmp(&b.p95_abs_arcsec_per_c));
    let verdict = match worst {
        Some(w) if r.meets_0_02 => format!(
            "this rig calibrates to 0.02 ″/°C: every rate's p95 |error| is within it (the largest, {} {} {}: {:.5} ″/°C)",
            w.quantity, w.range, w.axis, w.p95_abs_arcsec_per_c
        ),
        Some(w) => format!(
            "this rig does NOT calibrate to 0.02 ″/°C: the p95 |error| of {} {} {} is {:.5} ″/°C",
            w.quantity, w.range, w.axis, w.p95_abs_arcsec_per_c
        ),
        None => "no rates".into(),
    };
    s.push_str(&format!(
        "\nVerdict: {verdict}{}.\n",
        r.dominant_effect
            .as_ref()
            .map_or(String::new(), |d| format!("; the dominant effect: {d}"))
    ));
    s
}

/// The tornado: each effect's contribution (solid) and its RMS alone (dashed) as horizontal
/// bars, largest on top.
fn tornado(path: &Path, r: &BudgetReport) -> Result<()> {
    let n = r.sensitivity.len();
    let mut series = Vec::new();
    for (i, x) in r.sensitivity.iter().enumerate() {
        let y = (n - i) as f64;
        series.push(Series {
            label: format!("{} contribution", x.effect),
            points: vec![(0.0, y), (x.contribution_arcsec_per_c, y)],
            dashed: false,
        });
        series.push(Series {
            label: format!("{} alone", x.effect),
            points: vec![(0.0, y - 0.2), (x.sigma_alone_arcsec_per_c, y - 0.2)],
            dashed: true,
        });
    }
    if let Some(noise) = r.noise_only_sigma_arcsec_per_c {
        series.push(Series {
            label: "noise only".into(),
            points: vec![(noise, 0.0), (noise, n as f64 + 0.5)],
            dashed: true,
        });
    }
    let chart = Chart {
        title: "Error budget: each effect's share (rank from the top)".into(),
        x_label: "worst RMS rate error [″/°C]".into(),
        y_label: "effect rank".into(),
        log_x: false,
        log_y: false,
        series,
    };
    Ok(write_chart(path, &chart)?)
}

fn write_report(out: &Path, r: &BudgetReport, json: bool) -> Result<()> {
    let j = json_of(r)?;
    write_bytes_atomic(&out.join("report.json"), j.as_bytes())?;
    let md = markdown(r);
    write_bytes_atomic(&out.join("report.md"), md.as_bytes())?;
    if !r.sensitivity.is_empty() {
        tornado(&out.join("tornado.png"), r)?;
    }
    if json {
        println!("{j}");
    } else {
        print!("{md}");
    }
    Ok(())
}

/// Runs `budget`.
pub fn run(a: &BudgetArgs) -> Result<()> {
    if let Some(BudgetCommand::Merge { dirs, json, trials }) = &a.command {
        let trials = read_trials(dirs, *trials)?;
        let rep = summarise(&trials);
        return write_report(&dirs[0], &rep, *json);
    }
    let out = a
        .out
        .as_ref()
        .context("--out DIR is required (where the trials and the report go)")?;
    if !(1..=100_000).contains(&a.trials) {
        anyhow::bail!("--trials {}: expected 1…100000", a.trials);
    }
    if !(1..=1000).contains(&a.frames_per_temp) {
        anyhow::bail!(
            "--frames-per-temp {}: expected 1…1000 star frames a temperature",
            a.frames_per_temp
        );
    }
    let temps = parse_temps(&a.temps)?;
    let shard = match &a.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::ALL,
    };
    let cfg = super::load_config(&a.config)?;
    let (mut renderer, warning) = Renderer::open(a.backend)?;
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    let p = BudgetParams {
        temps_c: temps,
        trials: a.trials,
        sensitivity_trials: a.sensitivity_trials.min(a.trials),
        star_frames_per_temperature: a.frames_per_temp,
        shard,
        atlas_cache: super::atlas_cache(&a.atlas_cache),
    };
    let show = !a.json && std::io::stderr().is_terminal();
    let bar = indicatif::ProgressBar::new(0);
    if show {
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} trials, ETA {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let trials = run_budget(&mut renderer, &cfg, &p, out, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })
    .context("running the budget")?;
    bar.finish_and_clear();
    if shard != Shard::ALL {
        let done = trials.len();
        eprintln!(
            "budget: shard {}/{}: {done} trials in {}; `starplate budget merge {}` summarises",
            shard.index,
            shard.count,
            out.join("trials").display(),
            out.display()
        );
        return Ok(());
    }
    write_report(out, &summarise(&trials), a.json)
}
