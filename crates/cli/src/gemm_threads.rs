//! Which command's matrix products get how many threads; the rules and the setting are
//! `runs::gemm_threads` (matrixmultiply reads `MATMUL_NUM_THREADS` once, so `main` sets it
//! before any work starts).

pub use runs::gemm_threads::{VAR, configure, cores, in_effect};

use crate::Command;

/// The product threads `command` should use.
pub fn wanted(command: &Command) -> usize {
    match command {
        // One: a second product thread does not speed the [256, 256] update up on 2 cores
        // (measured: it waits about as long as it saves), and the pipelined collector runs
        // the environment on the other core.
        Command::Train(args) => args.threads.unwrap_or(1),
        // The demo trains as `pushbench train` does; `bench train` measures training that way.
        Command::Demo(_) | Command::Bench(crate::bench::BenchCommand::Train { .. }) => 1,
        Command::Bench(_) => cores(),
        // Inherited by the cell processes: an equal share of the cores each.
        Command::Sweep(args) => runs::gemm_threads::per_sweep_cell(args.jobs),
        _ => 1,
    }
    .max(1)
}
