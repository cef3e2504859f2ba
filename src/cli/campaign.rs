//! `starplate campaign`: the thermal-drift calibration campaign over a temperature sweep.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use serde::Serialize;
use starplate::campaign::{parse_temps, run as run_campaign, CampaignParams, CampaignReport};
use starplate::io::atomic::write_bytes_atomic;
use starplate::io::plot::{write_chart, Chart, Series};
use starplate::render::{BackendChoice, Renderer};

/// Arguments of `campaign`.
#[derive(Args, Debug)]
pub struct CampaignArgs {
    /// Scene and detector (default: the embedded default scene).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Temperatures lo:hi:step, °C.
    #[arg(long, default_value = "-25:60:5", allow_hyphen_values = true)]
    pub temps: String,
    /// Output folder: report.json, report.md, drift.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the JSON report.
    #[arg(long)]
    pub json: bool,
    /// Star-sensor frames averaged at each temperature (1–1000).
    #[arg(long, default_value_t = 16)]
    pub frames_per_temp: u32,
    /// auto | vulkan | gl | cpu.
    #[arg(long, env = "STARPLATE_BACKEND", default_value = "auto", value_parser = super::parse_backend)]
    pub backend: BackendChoice,
    /// Where the PSF atlas is cached: a folder, or `off` (default: the user's cache,
    /// $XDG_CACHE_HOME/starplate/atlas or ~/.cache/starplate/atlas).
    #[arg(long, env = "STARPLATE_ATLAS_CACHE")]
    pub atlas_cache: Option<String>,
}

#[derive(Serialize)]
struct Json<'a> {
    rates: &'a [starplate::campaign::RateRow],
    elapsed_s: f64,
    adapter: &'a str,
    temperatures: &'a [starplate::campaign::TemperatureRow],
}

fn markdown(r: &CampaignReport) -> String {
    let mut s = format!(
        "# starplate campaign\n\nRenderer: {}; {} temperatures in {:.1} s. Rates ″/°C: s = A⁻¹⊗B (the paper's decoupled result), s⊗b = A⁻¹⊗raw (the sensor's own drift, fixture removed), b = B⁻¹⊗raw (the boresight relative to its flange), each beside its simulated truth.\n\n| range | axis | s truth | raw (star sensor) | ± | s | ± | fixture | s⊗b truth | s⊗b | ± | b truth | b | ± |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        r.adapter,
        r.temperatures.len(),
        r.elapsed_s
    );
    for x in &r.rates {
        s.push_str(&format!(
            "| {} | {} | {:.6} | {:.6} | {:.6} | {:.6} | {:.6} | {:.6} | {:.6} | {:.6} | {:.6} | {:.6} | {:.6} | {:.6} |\n",
            x.range,
            x.axis,
            x.truth_arcsec_per_c,
            x.raw_arcsec_per_c,
            x.raw_stderr_arcsec_per_c,
            x.decoupled_arcsec_per_c,
            x.stderr_arcsec_per_c,
            x.fixture_arcsec_per_c,
            x.truth_sensor_own_arcsec_per_c,
            x.sensor_own_arcsec_per_c,
            x.sensor_own_stderr_arcsec_per_c,
            x.truth_boresight_arcsec_per_c,
            x.boresight_arcsec_per_c,
            x.boresight_stderr_arcsec_per_c
        ));
    }
    let worst = r
        .temperatures
        .iter()
        .map(|t| t.prism_error_arcsec)
        .fold(0.0, f64::max);
    s.push_str(&format!(
        "\nLargest prism-angle error from the autocollimator and X-CCD frames: {worst:.5}″.\n"
    ));
    s
}

fn plot(path: &std::path::Path, r: &CampaignReport) -> Result<()> {
    let mut series = Vec::new();
    for (ai, axis) in ["X", "Y", "Z"].iter().enumerate() {
        let pts = |f: fn(&starplate::campaign::TemperatureRow) -> [f64; 3]| -> Vec<(f64, f64)> {
            r.temperatures
                .iter()
                .map(|t| (t.temperature_c, f(t)[ai]))
                .collect()
        };
        series.push(Series {
            label: format!("raw {axis}"),
            points: pts(|t| t.raw_arcsec),
            dashed: false,
        });
        series.push(Series {
            label: format!("decoupled {axis}"),
            points: pts(|t| t.decoupled_arcsec),
            dashed: false,
        });
        series.push(Series {
            label: format!("truth {axis}"),
            points: pts(|t| t.truth_arcsec),
            dashed: true,
        });
    }
    let chart = Chart {
        title: "Drift vs temperature".into(),
        x_label: "temperature [°C]".into(),
        y_label: "rotation [″]".into(),
        log_x: false,
        log_y: false,
        series,
    };
    Ok(write_chart(path, &chart)?)
}

/// Runs `campaign`.
pub fn run(a: &CampaignArgs) -> Result<()> {
    let temps = parse_temps(&a.temps)?;
    let cfg = super::load_config(&a.config)?;
    let (mut renderer, warning) = Renderer::open(a.backend)?;
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    if !(1..=1000).contains(&a.frames_per_temp) {
        anyhow::bail!(
            "--frames-per-temp {}: expected 1…1000 star frames a temperature",
            a.frames_per_temp
        );
    }
    let p = CampaignParams {
        temps_c: temps,
        thermal: cfg.thermal.model(),
        measurement_matrix: cfg.thermal.measurement_matrix,
        star_frames_per_temperature: a.frames_per_temp,
        atlas_cache: super::atlas_cache(&a.atlas_cache),
        errors: Default::default(),
    };
    let show = !a.json && std::io::stderr().is_terminal();
    let bar = indicatif::ProgressBar::new(p.temps_c.len() as u64);
    if show {
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} temperatures, {per_sec}, ETA {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let rep = run_campaign(&mut renderer, &cfg, &p, |done, _| {
        bar.set_position(done as u64)
    })
    .context("running the campaign")?;
    bar.finish_and_clear();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let json = serde_json::to_string_pretty(&Json {
        rates: &rep.rates,
        elapsed_s: rep.elapsed_s,
        adapter: &rep.adapter,
        temperatures: &rep.temperatures,
    })?;
    write_bytes_atomic(&a.out.join("report.json"), json.as_bytes())?;
    let md = markdown(&rep);
    write_bytes_atomic(&a.out.join("report.md"), md.as_bytes())?;
    plot(&a.out.join("drift.png"), &rep)?;
    if a.json {
        println!("{json}");
    } else {
        print!("{md}");
    }
    Ok(())
}
