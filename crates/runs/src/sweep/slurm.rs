//! The Slurm path: the unfinished cells as one job array, each task running
//! `EXE sweep-cell SWEEP --out OUT --index $SLURM_ARRAY_TASK_ID`.

use std::path::Path;
use std::process::Command;

use super::options::{SweepOptions, SweepOutcome, executable};
use super::spec::{Cell, Sweep};
use crate::RunsError;
use crate::error::io;

pub(super) fn submit_slurm(
    sweep: &Sweep,
    opts: &SweepOptions,
    todo: &[&Cell],
) -> Result<SweepOutcome, RunsError> {
    let out = std::path::absolute(&opts.out).map_err(io("resolving", &opts.out))?;
    let slurm_dir = out.join("slurm");
    std::fs::create_dir_all(&slurm_dir).map_err(io("creating", &slurm_dir))?;
    let exe = executable(opts)?;
    let sweep_file = std::path::absolute(&opts.sweep).map_err(io("resolving", &opts.sweep))?;
    let script = slurm_dir.join("cell.sbatch");
    let text = format!(
        "#!/bin/bash\n# One pushbench sweep cell per array task (written by `pushbench sweep --slurm`).\n\
         #SBATCH --job-name=pushbench-{name}\n#SBATCH --output={dir}/%A_%a.out\n#SBATCH --error={dir}/%A_%a.err\n\
         # The cell's matrix products use the CPUs Slurm gave the task (runs::gemm_threads).\n\
         exec '{exe}' sweep-cell '{sweep}' --out '{out}' --index \"$SLURM_ARRAY_TASK_ID\"\n",
        name = sweep.name,
        dir = slurm_dir.display(),
        exe = exe.display(),
        sweep = sweep_file.display(),
        out = out.display()
    );
    rundir::write_atomic(&script, text.as_bytes())?;
    let indices: Vec<String> = todo.iter().map(|c| c.index.to_string()).collect();
    let cwd = std::env::current_dir().map_err(io("reading", Path::new("the working directory")))?;
    let o = Command::new("sbatch")
        .arg("--parsable")
        .arg(format!("--array={}", indices.join(",")))
        .arg(format!("--chdir={}", cwd.display()))
        .args(&opts.sbatch_args)
        .arg(&script)
        // sbatch passes this process's environment on; the local pool's product-thread setting
        // must not reach the tasks, whose cells take the CPUs Slurm gives them.
        .env_remove(crate::gemm_threads::VAR)
        .output()
        .map_err(|source| RunsError::SbatchMissing { source })?;
    if !o.status.success() {
        return Err(RunsError::SbatchFailed {
            stderr: String::from_utf8_lossy(&o.stderr).trim().to_string(),
        });
    }
    let job = String::from_utf8_lossy(&o.stdout).trim().to_string();
    rundir::write_atomic(&slurm_dir.join("job.txt"), format!("{job}\n").as_bytes())?;
    Ok(SweepOutcome::Submitted { job, cells: todo.len() })
}
