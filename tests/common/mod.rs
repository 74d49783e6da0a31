//! Shared by the end-to-end tests: what a test does when a tool it needs is missing.
//!
//! Why: a test that returns early when a tool is missing is reported "ok" and hides that it
//! never ran. Here it fails instead, unless the person running it opted out by name
//! (`PUSHBENCH_SKIP_…=1`); an opted-out skip is printed and appended to
//! `target/pushbench-skipped.txt`, which `./dev test` lists in its closing summary.

use std::io::Write;
use std::path::PathBuf;

/// The file `./dev test` reads for its summary of skipped tests.
pub fn skip_log() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../target/pushbench-skipped.txt"))
}

/// Call when `test` cannot run here because of `why`: panics (the test fails) unless
/// `opt_out` is set to `1`, in which case the skip is logged and the caller should return.
pub fn cannot_run(test: &str, opt_out: &str, why: &str) {
    if std::env::var(opt_out).is_ok_and(|v| v == "1") {
        eprintln!("SKIPPED {test} ({opt_out}=1): {why}");
        if let Ok(mut f) = std::fs::OpenOptions::new().create(true).append(true).open(skip_log()) {
            let _ = writeln!(f, "{test}: {why} (opted out with {opt_out}=1)");
        }
        return;
    }
    panic!(
        "{test} cannot run: {why}. It fails rather than skip silently; set {opt_out}=1 to skip it on purpose"
    );
}
