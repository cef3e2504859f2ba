//! Command-line interface: `starplate render`, `starplate centroid` and `starplate bench`.

pub mod batch;
pub mod bench;
pub mod bench_centroid;
pub mod bench_sky;
pub mod budget;
pub mod campaign;
pub mod centroid;
pub mod config;
pub mod optics;
pub mod paper;
pub mod plate;
pub mod render;

use clap::{Parser, Subcommand};

/// starplate: synthetic star-sensor frames of a thermal-drift calibration rig, on the GPU.
#[derive(Parser, Debug)]
#[command(name = "starplate", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Render frames (the embedded default scene unless --config is given).
    Render(render::RenderArgs),
    /// Detect and measure the stars of a frame (FITS, PNG, EXR or NPY).
    Centroid(centroid::CentroidArgs),
    /// The star plate for a pointing: pinhole positions (mm) from the Hipparcos catalogue.
    Plate(plate::PlateArgs),
    /// The thermal-drift calibration campaign over a temperature sweep.
    Campaign(campaign::CampaignArgs),
    /// The Monte Carlo error budget of the campaign (or `budget merge DIR…`).
    Budget(budget::BudgetArgs),
    /// The seed paper's results recomputed.
    #[command(subcommand)]
    Paper(paper::PaperCommand),
    /// The collimator's optics: `optics report`.
    #[command(subcommand)]
    Optics(optics::OpticsCommand),
    /// Render a batch job (frames from seed and index; shardable, resumable), or merge shards.
    Batch(batch::BatchArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Configuration helpers.
    #[command(subcommand)]
    Config(config::ConfigCommand),
    /// Check a configuration or batch job (its every frame) without rendering.
    Validate(config::ValidateArgs),
}

/// The configuration a `--config` value names: the file, or the embedded default scene.
pub fn load_config(
    path: &Option<std::path::PathBuf>,
) -> starplate::Result<starplate::config::Config> {
    match path {
        Some(p) => starplate::config::Config::load(p),
        None => Ok(starplate::config::Config::default_scene()),
    }
}

/// The atlas cache a `--atlas-cache` value names: `off`, a folder, or (absent) the user's.
pub fn atlas_cache(arg: &Option<String>) -> starplate::io::atlas_cache::AtlasCache {
    use starplate::io::atlas_cache::AtlasCache;
    arg.as_deref()
        .map_or_else(AtlasCache::user, AtlasCache::parse)
}

/// One line on what the atlas cache did.
pub fn describe_atlas(o: &starplate::io::atlas_cache::CacheOutcome) -> String {
    use starplate::io::atlas_cache::CacheOutcome;
    match o {
        CacheOutcome::Hit(p) => format!("atlas: from the cache, {}", p.display()),
        CacheOutcome::Stored(p) => format!("atlas: built and cached, {}", p.display()),
        CacheOutcome::Replaced(p, why) => {
            format!(
                "atlas: the cached file was not usable ({why}): rebuilt, {}",
                p.display()
            )
        }
    }
}

/// Parses a `--backend` value.
pub fn parse_backend(s: &str) -> Result<starplate::render::BackendChoice, String> {
    s.parse().map_err(|e: starplate::Error| e.to_string())
}
