//! Records the commit this crate is built from (and `+dirty` when tracked files differ from
//! it), so a run directory names the code that actually ran, not whatever the working
//! directory holds when the binary is started. Outside a git checkout: `unknown`.
//!
//! Rebuilt when HEAD moves (the ref it points to, or packed refs) or when any file under
//! crates/, models/ or configs/ or the workspace manifests change: what can make the build
//! dirty or clean.

use std::path::Path;
use std::process::Command;

fn git(root: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git").arg("-C").arg(root).args(args).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    // Read when the script runs (not when it was compiled): the checkout being built.
    let manifest_dir =
        std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_else(|| env!("CARGO_MANIFEST_DIR").into());
    let root = Path::new(&manifest_dir).join("../..");
    // Only paths that exist: cargo re-runs a build script on every build for a missing one.
    let mut watching = false;
    for watched in
        ["crates", "models", "configs", "Cargo.toml", "Cargo.lock", ".git/HEAD", ".git/packed-refs"]
    {
        let path = root.join(watched);
        if path.exists() {
            println!("cargo:rerun-if-changed={}", path.display());
            watching = true;
        }
    }
    if !watching {
        // Nothing to watch (the workspace is not where it should be): a path that does not
        // exist makes cargo re-run this on every build, so an `unknown` never outlives the
        // state that caused it (without any rerun line, cargo would keep it until a source
        // file of this crate changes; a sweep's runs once recorded `unknown` that way).
        println!("cargo:rerun-if-changed={}", root.join(".git/HEAD").display());
    }
    if let Ok(head) = std::fs::read_to_string(root.join(".git/HEAD"))
        && let Some(r) = head.trim().strip_prefix("ref: ")
    {
        let path = root.join(".git").join(r);
        if path.exists() {
            println!("cargo:rerun-if-changed={}", path.display());
        }
    }
    let commit = match git(&root, &["rev-parse", "HEAD"]) {
        Some(c) if !c.is_empty() => {
            let dirty =
                git(&root, &["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
            if dirty { format!("{c}+dirty") } else { c }
        }
        _ => "unknown".to_string(),
    };
    println!("cargo:rustc-env=PUSHBENCH_BUILD_COMMIT={commit}");
}
