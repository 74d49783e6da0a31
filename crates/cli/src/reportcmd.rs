//! `pushbench report DIR… --out report/`: the benchmark table from run directories alone.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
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

/// Collects the runs under `dirs`, builds the table, writes it into `out` and prints it.
pub fn report(dirs: &[PathBuf], out: &Path, baseline: Option<&str>) -> Result<()> {
    let records = report::collect(dirs)?;
    let table = report::build(&records, baseline)?;
    table.write(out).with_context(|| format!("writing the report into {}", out.display()))?;
    println!("{}", table.markdown());
    println!("written: {}/table.{{md,csv,json}}, learning_curves.svg, td_quantiles.svg", out.display());
    Ok(())
}

pub fn run(args: &ReportArgs) -> Result<()> {
    report(&args.dirs, &args.out, args.baseline.as_deref())
}
