//! An interrupted sweep cell is resumed only into the config it was started with: after the
//! sweep file changes, the cell process (what a Slurm task or the local pool runs) refuses it,
//! naming the key, and leaves it as it was.

mod support;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use support::CancelAfter;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

fn write_sweep(dir: &Path, lr: &str) -> PathBuf {
    let f = dir.join("sweep.toml");
    std::fs::write(
        &f,
        format!(
            "name = \"resume\"\nbase_config = \"{}\"\npanel = \"{}\"\nseeds = [0]\ntotal_timesteps = 1500\n\
             eval_every = 1500\neval_seeds = 1\ncheckpoint_every = 500\npatch = {{ lr = {lr} }}\n",
            root().join("tests/fixtures/tiny-dqn.toml").display(),
            root().join("panels/smoke.toml").display()
        ),
    )
    .unwrap();
    f
}

#[test]
fn an_interrupted_cell_resumes_only_into_the_config_it_started_with() {
    // A cell trains on the default scene, a path relative to the repository (as the binary is
    // run); this file's only test, so changing the directory affects no other.
    std::env::set_current_dir(root()).unwrap();
    let dir = std::env::temp_dir().join(format!("runs-sweep-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("out");
    let sweep = write_sweep(&dir, "0.0005");
    let opts = runs::CellOptions { sweep: sweep.clone(), out: out.clone(), index: Some(0) };
    let cancel = AtomicBool::new(false);
    let e = runs::run_cell(&opts, &mut CancelAfter { after: 700, cancel: &cancel }, &cancel).unwrap_err();
    let cell = out.join("cells/base/seed-0");
    assert!(cell.join("run.json").is_file() && !rundir::is_complete(&cell), "interrupted mid-training: {e}");
    let state = std::fs::read(cell.join("trainer_state.json")).unwrap();

    write_sweep(&dir, "0.001");
    let never = AtomicBool::new(false);
    let e = runs::run_cell(&opts, &mut runs::Silent, &never).unwrap_err();
    let text = runs::error_chain(&e);
    assert!(
        matches!(e, runs::RunsError::StaleCells { .. })
            && text.contains("lr: 0.0005 in the cell, 0.001 in the grid")
            && text.contains("--rerun-stale"),
        "{text}"
    );
    assert_eq!(std::fs::read(cell.join("trainer_state.json")).unwrap(), state, "left as it was");
    // Back to the config it started with, it resumes and completes.
    write_sweep(&dir, "0.0005");
    runs::run_cell(&opts, &mut runs::Silent, &never).unwrap();
    assert!(rundir::is_complete(&cell) && rundir::is_complete(&cell.join("eval")));
}
