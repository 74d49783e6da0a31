//! How many threads the Q-network's matrix products use (matrixmultiply's `threading` feature).
//!
//! Why here: matrixmultiply reads `MATMUL_NUM_THREADS` once, at the first product, so the
//! binary decides before any work starts. Training gets every core (one process, the update is
//! most of a step); a local sweep gives each of its `--jobs` cells an equal share; everything
//! else (evaluation parallelises over episodes instead, and its products are one observation
//! wide) gets one. A value the user exported always wins. The count never changes results: the
//! library splits the rows of each product over threads, so every sum keeps its order.
//!
//! Which command gets which count is the front end's choice (the binary's `gemm_threads.rs`);
//! the rules and the setting are here.

/// The environment variable matrixmultiply reads.
pub const VAR: &str = "MATMUL_NUM_THREADS";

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
