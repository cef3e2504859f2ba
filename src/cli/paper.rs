//! `starplate paper table2`: the seed paper's Table 2 recomputed from its inputs.

use anyhow::Result;
use clap::{Args, Subcommand};
use starplate::decouple::table2::{markdown, table2};

/// The paper's results.
#[derive(Subcommand, Debug)]
pub enum PaperCommand {
    /// Table 2: decoupled = flange − mounting, against "ideal", with the errata.
    Table2(Table2Args),
}

/// Arguments of `paper table2`.
#[derive(Args, Debug)]
pub struct Table2Args {
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `paper table2`.
pub fn run(a: &Table2Args) -> Result<()> {
    let t = table2();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&t)?);
    } else {
        print!("{}", markdown(&t));
    }
    Ok(())
}
