//! `pushbench report DIR… --out report/`: the benchmark table from run directories alone.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Run directories, cells, or folders holding them (a sweep's output folder).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output folder: table.md, table.csv, table.json, learning_curves.svg, td_quantiles.svg.
    #[arg(long)]
    pub out: PathBuf,
    /// Variant that probability of improvement is measured against.
    #[arg(long)]
    pub baseline: Option<String>,
}

/// Prints a built table and where it was written.
pub fn print(table: &report::Report, out: &Path) {
    println!("{}", table.markdown());
    println!("written: {}/table.{{md,csv,json}}, learning_curves.svg, td_quantiles.svg", out.display());
}

pub fn run(args: &ReportArgs) -> Result<()> {
    let table = runs::build_report(&args.dirs, &args.out, args.baseline.as_deref())?;
    print(&table, &args.out);
    Ok(())
}
