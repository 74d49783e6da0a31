//! `pushbench sweep` and `pushbench sweep-cell`: ablation grids. The runner is `runs::run_sweep`
//! (cells as child processes `pushbench sweep-cell …` or a Slurm job array) and
//! `runs::run_cell`; this module is their command line.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use anyhow::{Result, bail};
use clap::Args;

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// Sweep grid (TOML), e.g. sweeps/stabilizers.toml.
    pub sweep: PathBuf,
    /// Output directory: cells/VARIANT/seed-N/ and report/.
    #[arg(long)]
    pub out: PathBuf,
    /// Cells run at once locally (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Submit the unfinished cells to Slurm as one job array instead of running them here;
    /// when every cell is finished, merge instead.
    #[arg(long)]
    pub slurm: bool,
    /// Extra argument passed to sbatch (repeatable), e.g. --sbatch-arg=--partition=gpu.
    #[arg(long = "sbatch-arg", allow_hyphen_values = true)]
    pub sbatch_args: Vec<String>,
    /// Baseline variant for probability of improvement (default: the sweep file's `baseline`,
    /// else its first variant).
    #[arg(long)]
    pub baseline: Option<String>,
    /// Retrain the cells that are not what the grid now asks for (another effective config,
    /// action set, seed, panel or scene than the sweep file gives now, or a variant or seed no
    /// longer in it). The old cells are kept, moved to OUT/stale-<UTC time>/cells/…, where
    /// neither the sweep nor `pushbench report OUT` reads them. Without this flag such cells
    /// make the sweep refuse before it starts, resumes or merges anything, naming each cell and
    /// the keys that differ.
    #[arg(long)]
    pub rerun_stale: bool,
}

#[derive(Args, Debug)]
pub struct SweepCellArgs {
    /// Sweep grid (TOML).
    pub sweep: PathBuf,
    /// The sweep's output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Cell index in grid order (Slurm: $SLURM_ARRAY_TASK_ID).
    #[arg(long)]
    pub index: Option<usize>,
}

/// Runs one cell in this process: train (or resume), evaluate, mark complete or failed.
pub fn run_cell(args: &SweepCellArgs, interrupted: &AtomicBool) -> Result<()> {
    let opts = runs::CellOptions { sweep: args.sweep.clone(), out: args.out.clone(), index: args.index };
    Ok(runs::run_cell(&opts, &mut crate::progress::Bars::default(), interrupted)?)
}

/// Runs (or submits, or merges) a sweep; prints what happened and the table.
pub fn run(args: &SweepArgs, interrupted: &AtomicBool) -> Result<()> {
    let opts = runs::SweepOptions {
        sweep: args.sweep.clone(),
        out: args.out.clone(),
        jobs: args.jobs,
        slurm: args.slurm,
        sbatch_args: args.sbatch_args.clone(),
        baseline: args.baseline.clone(),
        exe: None,
        rerun_stale: args.rerun_stale,
    };
    match runs::run_sweep(&opts, &mut crate::progress::Bars::default(), interrupted)? {
        runs::SweepOutcome::Submitted { job, cells } => println!(
            "submitted job array {job} ({cells} cells); when it has finished, run the same command again to merge"
        ),
        runs::SweepOutcome::Merged { report, dir, failed, timing } => {
            crate::reportcmd::print(&report, &dir);
            if let Some(t) = timing {
                println!("timing: {} ({})", t.summary(), t.written_to(&args.out).display());
            }
            if failed > 0 {
                bail!(
                    "{failed} cell(s) failed; see their cell.json and log.txt; re-run the same command to retry them"
                );
            }
        }
    }
    Ok(())
}
