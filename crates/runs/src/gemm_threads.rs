//! How many threads the Q-network's matrix products use (matrixmultiply's `threading` feature).
//!
//! The thread policy's one home. matrixmultiply reads `MATMUL_NUM_THREADS` once, at the first
//! product, so a front end names its [`Workload`] and calls [`configure`] before any work
//! starts. Training gets one product thread: a second does not speed the [256, 256] update up on
//! 2 cores (it waits about as long as it saves), and the pipelined collector runs the
//! environment on the other core. A local sweep gives each of its `--jobs` cells an equal share
//! of the cores (its cells inherit the setting); a cell run by Slurm gets the CPUs Slurm gave its
//! task (`SLURM_CPUS_PER_TASK`, one without it); a benchmark of the products themselves gets
//! every core; everything else
//! (evaluation parallelises over episodes instead, and its products are one observation wide)
//! gets one. A value the user exported always wins. The count never changes results: the
//! library splits the rows of each product over threads, so every sum keeps its order.

/// The environment variable matrixmultiply reads.
pub const VAR: &str = "MATMUL_NUM_THREADS";

/// What a process is about to do, as far as its matrix products are concerned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Workload {
    /// One training run (`pushbench train`, the demo, `bench train`); `threads` is an explicit
    /// request (`--threads`).
    Training { threads: Option<usize> },
    /// A local sweep running `jobs` cells at once (default: one per core); its cells inherit
    /// the setting.
    SweepCells { jobs: Option<usize> },
    /// One sweep cell (`pushbench sweep-cell`); `allotted` is what a scheduler gave it
    /// ([`slurm_cpus_per_task`]). A local sweep's cells inherit their pool's setting instead.
    SweepCell { allotted: Option<usize> },
    /// A benchmark of the products themselves (`bench agent`, `bench env`).
    ProductBenchmark,
    /// Anything else: evaluation, rollouts, reports.
    Other,
}

/// The product threads `workload` gets (at least one).
pub fn threads_for(workload: Workload) -> usize {
    match workload {
        Workload::Training { threads } => threads.unwrap_or(1),
        Workload::SweepCells { jobs } => per_sweep_cell(jobs),
        Workload::SweepCell { allotted } => allotted.unwrap_or(1),
        Workload::ProductBenchmark => cores(),
        Workload::Other => 1,
    }
    .max(1)
}

/// The CPUs Slurm gave this task (`SLURM_CPUS_PER_TASK`), when it runs in one.
pub fn slurm_cpus_per_task() -> Option<usize> {
    std::env::var("SLURM_CPUS_PER_TASK").ok()?.trim().parse().ok()
}

/// Cores this process may use.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The product threads of each cell of a local sweep running `jobs` cells at once (default:
/// one per core): an equal share of the cores, at least one.
pub fn per_sweep_cell(jobs: Option<usize>) -> usize {
    (cores() / jobs.unwrap_or_else(cores).max(1)).max(1)
}

/// Sets [`VAR`] to `threads` unless the user already set it.
///
/// # Safety
/// Call before any other thread exists (it writes the process environment).
pub unsafe fn configure(threads: usize) {
    if std::env::var_os(VAR).is_none() {
        // SAFETY: the caller guarantees no other thread reads or writes the environment.
        unsafe { std::env::set_var(VAR, threads.to_string()) };
    }
}

/// The products' thread count in effect (what matrixmultiply will read).
pub fn in_effect() -> usize {
    std::env::var(VAR).ok().and_then(|v| v.parse().ok()).unwrap_or(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_gets_one_thread_unless_asked_and_never_zero() {
        assert_eq!(threads_for(Workload::Training { threads: None }), 1);
        assert_eq!(threads_for(Workload::Training { threads: Some(3) }), 3);
        assert_eq!(threads_for(Workload::Training { threads: Some(0) }), 1);
        assert_eq!(threads_for(Workload::Other), 1);
        assert_eq!(threads_for(Workload::ProductBenchmark), cores());
        assert_eq!(threads_for(Workload::SweepCells { jobs: Some(cores()) }), 1);
        assert_eq!(threads_for(Workload::SweepCells { jobs: Some(1) }), cores());
        assert_eq!(threads_for(Workload::SweepCells { jobs: Some(0) }), cores());
        assert_eq!(threads_for(Workload::SweepCell { allotted: Some(4) }), 4);
        assert_eq!(threads_for(Workload::SweepCell { allotted: None }), 1);
        assert_eq!(threads_for(Workload::SweepCell { allotted: Some(0) }), 1);
    }
}
