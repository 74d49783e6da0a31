//! The local pool: cells as child processes (`EXE sweep-cell …`), `--jobs` at a time.

use std::collections::BTreeMap;
use std::fs::File;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};

use rundir::CellState;

use super::options::{SweepOptions, executable, read_status, write_cell};
use super::spec::{Cell, Sweep};
use super::timing::{CellTiming, SweepTiming, WorkSource, try_reap};
use crate::error::io;
use crate::{Finish, Progress, RunsError, Unit};

pub(super) fn run_local(
    sweep: &Sweep,
    opts: &SweepOptions,
    todo: &[&Cell],
    progress: &mut dyn Progress,
    cancel: &AtomicBool,
) -> Result<(usize, SweepTiming), RunsError> {
    let jobs = opts.jobs.unwrap_or_else(crate::gemm_threads::cores).max(1);
    let exe = executable(opts)?;
    progress.begin(Unit::Cells, todo.len() as u64, 0);
    let mut queue: std::collections::VecDeque<&Cell> = todo.iter().copied().collect();
    let mut running: BTreeMap<usize, (std::process::Child, &Cell, std::time::Instant)> = BTreeMap::new();
    let (mut done, mut failed) = (0usize, 0usize);
    let sweep_started = std::time::Instant::now();
    let mut timings = Vec::with_capacity(todo.len());
    // The cells inherit this process's product-thread setting (the binary set it per cell).
    let threads_per_cell = crate::gemm_threads::in_effect();
    while !queue.is_empty() || !running.is_empty() {
        while running.len() < jobs && !cancel.load(Ordering::SeqCst) {
            let Some(c) = queue.pop_front() else { break };
            let dir = Sweep::cell_dir(&opts.out, c);
            std::fs::create_dir_all(&dir).map_err(io("creating", &dir))?;
            let log_path = dir.join("log.txt");
            let log = File::create(&log_path).map_err(io("creating", &log_path))?;
            let log_err = log.try_clone().map_err(io("opening", &log_path))?;
            let child = Command::new(&exe)
                .arg("sweep-cell")
                .arg(&opts.sweep)
                .arg("--out")
                .arg(&opts.out)
                .arg("--index")
                .arg(c.index.to_string())
                .stdout(Stdio::from(log_err))
                .stderr(Stdio::from(log))
                .spawn()
                .map_err(|source| RunsError::Spawn { exe: exe.clone(), source })?;
            running.insert(c.index, (child, c, std::time::Instant::now()));
        }
        if cancel.load(Ordering::SeqCst) && running.is_empty() {
            return Err(RunsError::SweepInterrupted);
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
        let mut finished = Vec::new();
        for (&i, (child, _, _)) in running.iter_mut() {
            if let Some(r) =
                try_reap(child).map_err(|source| RunsError::Spawn { exe: exe.clone(), source })?
            {
                finished.push((i, r));
            }
        }
        for (i, reaped) in finished {
            // Reaped above: the Child is only dropped (dropping never waits).
            let (_, c, started) = running.remove(&i).expect("present");
            let ok = reaped.status.success();
            let wall_s = started.elapsed().as_secs_f64();
            let (work_s, source) = match reaped.cpu_s {
                Some(secs) => {
                    // Its cell's own account, summed over the processes that ran it (a process
                    // that died before making its directory has nothing to add to).
                    let dir = Sweep::cell_dir(&opts.out, c);
                    if dir.is_dir() {
                        rundir::add_cell_cpu(&dir, secs)?;
                    }
                    (secs, WorkSource::CpuTime)
                }
                None => (wall_s * threads_per_cell as f64, WorkSource::WallTimesThreads),
            };
            timings.push(CellTiming {
                index: c.index,
                variant: c.variant.clone(),
                seed: c.seed,
                wall_s,
                work_s,
                source,
            });
            done += 1;
            if !ok {
                failed += 1;
                let dir = Sweep::cell_dir(&opts.out, c);
                if read_status(&dir).is_none_or(|s| !s.is(CellState::Failed))
                    && !cancel.load(Ordering::SeqCst)
                {
                    // The process died without recording why (killed, crashed): record it.
                    let identity = read_status(&dir).map(|s| s.identity).unwrap_or_default();
                    write_cell(
                        &dir,
                        sweep,
                        c,
                        CellState::Failed,
                        Some("the cell's process exited abnormally; see log.txt".into()),
                        identity,
                    )?;
                }
                progress.note(&format!(
                    "cell {} ({} seed {}) FAILED: see {}",
                    c.index,
                    c.variant,
                    c.seed,
                    dir.join("log.txt").display()
                ));
            }
            progress.set_position(done as u64);
            progress.set_message(&format!("{} running · {failed} failed", running.len()));
        }
    }
    progress.finish(Finish::Clear);
    progress.note(&format!("sweep {}: {done} cells run, {failed} failed", sweep.name));
    let wall_s = sweep_started.elapsed().as_secs_f64();
    Ok((failed, SweepTiming::new(wall_s, jobs, crate::gemm_threads::cores(), timings)))
}
