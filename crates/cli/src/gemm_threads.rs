//! How many threads the Q-network's matrix products use (matrixmultiply's `threading` feature).
//!
//! Why here: matrixmultiply reads `MATMUL_NUM_THREADS` once, at the first product, so the
//! binary decides before any work starts. Training gets every core (one process, the update is
//! most of a step); a local sweep gives each of its `--jobs` cells an equal share; everything
//! else (evaluation parallelises over episodes instead, and its products are one observation
//! wide) gets one. A value the user exported always wins. The count never changes results: the
//! library splits the rows of each product over threads, so every sum keeps its order.

use crate::Command;

/// The environment variable matrixmultiply reads.
pub const VAR: &str = "MATMUL_NUM_THREADS";

/// Cores this process may use.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The product threads `command` should use.
pub fn wanted(command: &Command) -> usize {
    match command {
        Command::Train(args) => args.threads.unwrap_or_else(cores),
        Command::Demo(_) | Command::Bench(_) => cores(),
        // Inherited by the cell processes: an equal share of the cores each.
        Command::Sweep(args) => cores() / args.jobs.unwrap_or_else(cores).max(1),
        _ => 1,
    }
    .max(1)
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
