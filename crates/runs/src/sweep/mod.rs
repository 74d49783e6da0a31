//! Sweeps: ablation grids. A sweep is a list of independent cells (variant × seed);
//! a cell is a pure function of its config and seed — train, then evaluate on the panel — and
//! writes a self-describing run directory `OUT/cells/VARIANT/seed-N/` with a `cell.json`.
//!
//! Execution: locally, cells run as child processes (`pushbench sweep-cell`), as many at once
//! as `--jobs`; a crash costs one cell, re-running skips finished cells and resumes interrupted
//! ones. With `--slurm` the same cells are submitted as one job array (each array task runs the
//! cell `SLURM_ARRAY_TASK_ID`); running the same command after the array finished merges.
//! Merging is only reading the cells: the table comes from the report's code ([`build_report`]).
//!
//! Re-running: a finished cell is reused, and an interrupted one resumed, only when it is what
//! the grid now asks for (`stale.rs`); otherwise the sweep refuses before it starts, submits or
//! merges anything, or with `rerun_stale` moves such cells aside and retrains them.
//!
//! Modules: `spec` (the sweep file and its grid), `stale` (cells against the grid), `local` (the
//! pool of cell processes), `slurm` (the job array), `timing` (wall time against the CPU-time
//! floor), `merge` (the table).
//!
//! Concurrency: the sweep holds `OUT/.sweep.lock` while it runs cells and each cell holds its
//! own `.lock`, so two sweeps on one directory never run (or write) the same cell twice.

mod local;
mod merge;
mod options;
mod slurm;
mod spec;
mod stale;
mod timing;

use std::fs::File;

use std::sync::atomic::{AtomicBool, Ordering};

use rundir::{CellState, CellStatus};

pub use crate::error::StaleCell;
pub use merge::{ReportOptions, build_report, build_report_with, prepare_report, write_report};
pub use options::{CellOptions, SweepOptions, SweepOutcome};
pub use spec::{Cell, Sweep, Variant};
pub use timing::{CellTiming, SweepTiming, TIMING_FILE, WorkSource};

use crate::error::io;
use crate::{Progress, RunsError};
use options::{read_status, write_cell};

/// Runs one cell in this process: train (or resume), evaluate, mark complete or failed.
pub fn run_cell(
    opts: &CellOptions,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<(), RunsError> {
    let sweep = Sweep::load(&opts.sweep)?;
    let index = match opts.index {
        Some(i) => i,
        None => {
            let v = std::env::var("SLURM_ARRAY_TASK_ID").map_err(|_| RunsError::NoCellIndex)?;
            v.parse().map_err(|_| RunsError::BadSlurmTaskId { value: v })?
        }
    };
    let cells = sweep.cells();
    let cell = cells.get(index).ok_or(RunsError::CellIndexOutOfRange { index, cells: cells.len() })?;
    let dir = Sweep::cell_dir(&opts.out, cell);
    std::fs::create_dir_all(&dir).map_err(io("creating", &dir))?;
    let lock_path = dir.join(".lock");
    let lock = File::create(&lock_path).map_err(io("creating", &lock_path))?;
    if lock.try_lock().is_err() {
        return Err(RunsError::CellBusy { index, variant: cell.variant.clone(), seed: cell.seed });
    }
    // Finished or interrupted, a cell is reused or resumed only as what the grid asks for now
    // (a Slurm task may start after the sweep file was edited).
    let variant = sweep.variants.iter().find(|v| v.name == cell.variant).expect("variant of a cell");
    let wanted = stale::GridContext::new(&sweep)?.wanted(variant)?;
    let reasons = stale::reasons(&dir, cell.seed, &wanted);
    if !reasons.is_empty() {
        return Err(RunsError::StaleCells { out: opts.out.clone(), cells: vec![StaleCell { dir, reasons }] });
    }
    if read_status(&dir).is_some_and(|s| s.is(CellState::Complete)) {
        progress.note(&format!("cell {index} ({} seed {}) is already complete", cell.variant, cell.seed));
        return Ok(());
    }
    write_cell(&dir, &sweep, cell, CellState::Running, None, wanted.clone())?;
    let mut run = || -> Result<(), RunsError> {
        let config_path = dir.join("cell-config.toml");
        rundir::write_atomic(&config_path, variant.config.to_toml_string()?.as_bytes())?;
        if !rundir::is_complete(&dir) {
            let opts = crate::TrainOptions {
                eval_every: sweep.eval_every,
                eval_seeds: sweep.eval_seeds,
                checkpoint_every: sweep.checkpoint_every,
                ..crate::TrainOptions::default()
            };
            let target = if dir.join(rundir::RUN_FILE).exists() {
                crate::TrainTarget::Resume(dir.clone())
            } else {
                crate::TrainTarget::New(crate::NewRun {
                    seed: cell.seed,
                    action_set: Some(variant.action_set.name().to_string()),
                    ..crate::NewRun::new(&config_path, &dir)
                })
            };
            crate::train(&target, &opts, progress, cancel)?;
        }
        let opts = crate::EvalOptions {
            threads: 1,
            ..crate::EvalOptions::new(&sweep.panel, &dir.join(rundir::EVAL_DIR))
        };
        crate::evaluate(&crate::PolicySpec::Checkpoint(dir.clone()), &opts, None, progress, cancel)?;
        Ok(())
    };
    match run() {
        Ok(()) => write_cell(&dir, &sweep, cell, CellState::Complete, None, wanted),
        Err(e) if cancel.load(Ordering::SeqCst) => {
            // Leave it `running`-free for the next attempt: resumable, not failed.
            let _ = std::fs::remove_file(dir.join(rundir::CELL_FILE));
            Err(e)
        }
        Err(e) => {
            write_cell(&dir, &sweep, cell, CellState::Failed, Some(crate::error_chain(&e)), wanted)?;
            Err(e)
        }
    }
}

/// Runs (or submits, or merges) a sweep.
pub fn run_sweep(
    opts: &SweepOptions,
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<SweepOutcome, RunsError> {
    let sweep = Sweep::load(&opts.sweep)?;
    std::fs::create_dir_all(&opts.out).map_err(io("creating", &opts.out))?;
    let lock_path = opts.out.join(".sweep.lock");
    let lock = File::create(&lock_path).map_err(io("creating", &lock_path))?;
    if lock.try_lock().is_err() {
        return Err(RunsError::SweepBusy { out: opts.out.clone() });
    }
    // Before anything starts: every cell on disk must be what the grid asks for now.
    let ctx = stale::GridContext::new(&sweep)?;
    ctx.grid(&sweep, &opts.sweep)?.write(&opts.out)?;
    let stale = stale::stale_cells(&sweep, &opts.out, &ctx)?;
    if !stale.is_empty() {
        if !opts.rerun_stale {
            return Err(RunsError::StaleCells { out: opts.out.clone(), cells: stale });
        }
        let dest = stale::move_aside(&opts.out, &stale)?;
        progress.note(&format!(
            "sweep {}: moved {} stale cell(s) to {}; they are retrained as the grid asks",
            sweep.name,
            stale.len(),
            dest.display()
        ));
    }
    let cells = sweep.cells();
    // Finished cells checked above whose cell.json predates identities record theirs now, so
    // that a report of the directory can check them too.
    for c in &cells {
        let dir = Sweep::cell_dir(&opts.out, c);
        if let Some(s) = read_status(&dir).filter(|s| s.is(CellState::Complete)) {
            let variant = sweep.variants.iter().find(|v| v.name == c.variant).expect("variant of a cell");
            let wanted = ctx.wanted(variant)?;
            if s.identity != wanted {
                rundir::write_cell(&dir, &CellStatus { identity: wanted, ..s })?;
            }
        }
    }
    let todo: Vec<&Cell> = cells
        .iter()
        .filter(|c| read_status(&Sweep::cell_dir(&opts.out, c)).is_none_or(|s| !s.is(CellState::Complete)))
        .collect();
    progress.note(&format!(
        "sweep {}: {} variants × {} seeds = {} cells, {} finished, {} to run",
        sweep.name,
        sweep.variants.len(),
        sweep.seeds.len(),
        cells.len(),
        cells.len() - todo.len(),
        todo.len()
    ));
    for (kept, merged) in &sweep.same_as {
        progress.note(&format!(
            "sweep {}: {} trains the same weights as {kept} (same effective config): run once, as {kept}",
            sweep.name,
            merged.join(", ")
        ));
    }
    if opts.slurm && !todo.is_empty() {
        drop(lock);
        return slurm::submit_slurm(&sweep, opts, &todo);
    }
    let (failed, timing) = if todo.is_empty() {
        (0, None)
    } else {
        let (failed, timing) = local::run_local(&sweep, opts, &todo, progress, cancel)?;
        let path = SweepTiming::file_in(&opts.out);
        let json = serde_json::to_string_pretty(&timing).expect("timing serialises");
        rundir::write_atomic(&path, format!("{json}\n").as_bytes())?;
        progress.note(&format!("sweep {}: {} ({})", sweep.name, timing.summary(), path.display()));
        (failed, Some(timing))
    };
    drop(lock);
    let (report, dir) = merge::merge(&sweep, opts, progress)?;
    Ok(SweepOutcome::Merged { report: Box::new(report), dir, failed, timing })
}
