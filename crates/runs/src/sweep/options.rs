//! What a sweep is asked to do and what it did, and the cell-status file's reads and writes:
//! the pieces the local pool, the Slurm array and the merge share with the driver.

use std::path::{Path, PathBuf};

use rundir::{CellState, CellStatus};

use super::spec::{Cell, Sweep};
use super::timing::SweepTiming;
use crate::RunsError;
use crate::error::io;

/// A sweep to run, submit or merge (the defaults are the command line's).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SweepOptions {
    /// Sweep grid (TOML), e.g. sweeps/stabilizers.toml.
    pub sweep: PathBuf,
    /// Output directory: cells/VARIANT/seed-N/ and report/.
    pub out: PathBuf,
    /// Cells run at once locally (default: the number of cores).
    pub jobs: Option<usize>,
    /// Submit the unfinished cells to Slurm as one job array instead of running them here;
    /// when every cell is finished, merge instead.
    pub slurm: bool,
    /// Extra arguments passed to sbatch, e.g. `--partition=gpu`.
    pub sbatch_args: Vec<String>,
    /// Baseline variant for probability of improvement (default: the sweep file's `baseline`,
    /// else its first variant).
    pub baseline: Option<String>,
    /// The `pushbench` binary that runs a cell (`EXE sweep-cell SWEEP --out OUT --index I`),
    /// locally or in a Slurm task (default: the running executable).
    pub exe: Option<PathBuf>,
    /// Retrain the cells that are not what the grid now asks for (see [`StaleCell`]), moving
    /// the old ones to `OUT/stale-<UTC time>/cells/…` (kept, outside what is read); without it
    /// such cells make the sweep refuse before anything starts.
    pub rerun_stale: bool,
}

/// One cell to run in this process.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CellOptions {
    /// Sweep grid (TOML).
    pub sweep: PathBuf,
    /// The sweep's output directory.
    pub out: PathBuf,
    /// Cell index in grid order (default: `$SLURM_ARRAY_TASK_ID`).
    pub index: Option<usize>,
}

/// What [`run_sweep`] did.
#[derive(Debug)]
pub enum SweepOutcome {
    /// The unfinished cells were submitted as a Slurm job array; run again after it finished
    /// to merge.
    Submitted {
        /// The job id sbatch printed.
        job: String,
        /// Cells submitted.
        cells: usize,
    },
    /// The cells ran (or had run) and the table was written.
    Merged {
        /// The table.
        report: Box<report::Report>,
        /// Where it was written (`OUT/report`).
        dir: PathBuf,
        /// Cells that failed in this run (recorded in their cell.json; a re-run retries them).
        failed: usize,
        /// This run's wall time against its floor (`None` when every cell had already run);
        /// also written to `OUT/timing.json`.
        timing: Option<SweepTiming>,
    },
}

pub(super) fn read_status(dir: &Path) -> Option<CellStatus> {
    rundir::read_cell(dir).ok().flatten()
}

pub(super) fn write_cell(
    dir: &Path,
    sweep: &Sweep,
    c: &Cell,
    state: CellState,
    error: Option<String>,
    identity: rundir::Identity,
) -> Result<(), RunsError> {
    let s = CellStatus {
        sweep: sweep.name.clone(),
        variant: c.variant.clone(),
        seed: c.seed,
        state: state.as_str().into(),
        error,
        label: sweep.labels.get(&c.variant).cloned(),
        same_as: sweep.same_as.get(&c.variant).cloned().unwrap_or_default(),
        identity,
    };
    Ok(rundir::write_cell(dir, &s)?)
}

pub(super) fn executable(opts: &SweepOptions) -> Result<PathBuf, RunsError> {
    match &opts.exe {
        Some(e) => Ok(e.clone()),
        None => std::env::current_exe().map_err(io("finding", Path::new("the running executable"))),
    }
}
