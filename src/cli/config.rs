//! `starplate config default` and `starplate validate FILE`.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use starplate::config::Config;

/// `config` subcommands.
#[derive(Subcommand, Debug)]
pub enum ConfigCommand {
    /// Print the full default configuration, commented (every key is optional).
    Default,
    /// Print the reference of every key (type, default, meaning) as Markdown, generated
    /// from the code (docs/config-reference.md).
    Reference,
}

/// Arguments of `validate`.
#[derive(Args, Debug)]
pub struct ValidateArgs {
    /// The configuration or batch job to check.
    pub file: PathBuf,
}

/// Runs `config`.
pub fn run(c: &ConfigCommand) -> Result<()> {
    match c {
        ConfigCommand::Default => print!("{}", Config::default_toml()),
        ConfigCommand::Reference => print!("{}", starplate::config::reference::markdown()),
    }
    Ok(())
}

/// Runs `validate`: parses, checks every value and, for a batch job, every frame's; reports
/// every error at once, each with its file:line:column where the file gives the key.
pub fn validate(a: &ValidateArgs) -> Result<()> {
    let text = std::fs::read_to_string(&a.file)
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.file.display()))?;
    let errors = starplate::config::check::check(&text, &a.file);
    if !errors.is_empty() {
        for e in &errors {
            eprintln!("error: {e}");
        }
        anyhow::bail!("{}: {} error(s)", a.file.display(), errors.len());
    }
    let cfg = Config::load(&a.file)?;
    let frames = starplate::batch::plan(&cfg)?.len();
    for w in cfg.warnings() {
        eprintln!("{}: {w}", a.file.display());
    }
    println!(
        "{}: valid ({frames} batch frame(s) checked)",
        a.file.display()
    );
    Ok(())
}
