//! `pushbench report DIR… --out report/`: the benchmark table from run directories alone, and
//! a contact sheet per table (`contact.rs`) where the runs kept their evaluation audit logs.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Run directories, cells, or folders holding them (a sweep's output folder).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output folder: table.md, table.csv, table.json, learning_curves.svg, td_quantiles.svg,
    /// heatmap.svg.
    #[arg(long)]
    pub out: PathBuf,
    /// Variant that probability of improvement is measured against.
    #[arg(long)]
    pub baseline: Option<String>,
    /// Accept evaluations of a checkpoint other than each run's final one (by default such a
    /// run is listed as incomplete, not tabulated). Rows state the checkpoint step either way.
    #[arg(long)]
    pub any_checkpoint: bool,
    /// Also copy each run's evidence (run.json, cell.json, config, status, learning curve, final
    /// checkpoint sidecar with its sha256, eval metrics) into OUT/runs/ and cite those copies:
    /// for a report published in the repository (results/), whose readers have no sweeps/out/.
    #[arg(long)]
    pub publish: bool,
    /// Skip the contact sheets (one PNG per table: first and last frames of each variant's
    /// worst episode per condition, replayed from the runs' evaluation audit logs).
    #[arg(long)]
    pub no_contact_sheets: bool,
}

/// Prints a built table and where it was written.
pub fn print(table: &report::Report, out: &Path) {
    println!("{}", table.markdown());
    println!(
        "written: {}/table.{{md,csv,json}}, learning_curves.svg, td_quantiles.svg, heatmap.svg",
        out.display()
    );
}

pub fn run(args: &ReportArgs) -> Result<()> {
    let opts = runs::ReportOptions {
        baseline: args.baseline.clone(),
        any_checkpoint: args.any_checkpoint,
        publish: args.publish,
    };
    let (mut table, collected) = runs::prepare_report(&args.dirs, &args.out, &opts)?;
    if !args.no_contact_sheets {
        std::fs::create_dir_all(&args.out)?;
        for f in crate::contact::draw_sheets(&mut table, &collected, &args.out)? {
            eprintln!("contact sheet: {}", f.display());
        }
    }
    runs::write_report(&table, &args.out)?;
    print(&table, &args.out);
    Ok(())
}
