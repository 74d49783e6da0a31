//! The checkpoints shipped beside the published tables (`results/*/runs/VARIANT/seed-N/
//! checkpoints/*.safetensors`): each is the file its sidecar's sha256 names, and re-scoring one
//! on the published panel with `pushbench eval --checkpoint RUN_DIR` reproduces the published
//! `eval/metrics.json` exactly, except the two provenance fields that say where and by what
//! build it was scored (`provenance.checkpoint`, a path on the machine that ran it, and
//! `provenance.commit`, the evaluating binary's commit).

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

/// Every committed `.safetensors` under `results/*/runs/*/*/checkpoints/`.
fn published_checkpoints() -> Vec<PathBuf> {
    let mut found = Vec::new();
    let results = root().join("results");
    for table in std::fs::read_dir(&results).unwrap().flatten() {
        let Ok(variants) = std::fs::read_dir(table.path().join("runs")) else { continue };
        for variant in variants.flatten() {
            for run in std::fs::read_dir(variant.path()).into_iter().flatten().flatten() {
                let dir = run.path().join("checkpoints");
                for f in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
                    if f.path().extension().is_some_and(|e| e == "safetensors") {
                        found.push(f.path());
                    }
                }
            }
        }
    }
    found.sort();
    found
}

#[test]
fn every_published_checkpoint_is_the_file_its_sidecar_names() {
    let all = published_checkpoints();
    assert!(!all.is_empty(), "results/ ships checkpoints");
    for path in &all {
        let ck = rundir::load_checkpoint(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(ck.meta.step, 300_000, "{}: the final checkpoint of a 300k-step run", path.display());
        let run = rundir::RunMeta::read(path.parent().unwrap().parent().unwrap()).unwrap();
        assert_eq!(ck.meta.seed, run.seed, "{}: the run's own seed", path.display());
    }
}

/// `metrics.json` as JSON, with the fields that record where and by what build it was scored
/// removed.
fn comparable(path: &Path) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let provenance = v["provenance"].as_object_mut().expect("metrics.json has provenance");
    for local in ["checkpoint", "commit"] {
        assert!(provenance.remove(local).is_some(), "{}: provenance.{local}", path.display());
    }
    v
}

/// Re-scores `run` on the published panel into a scratch directory and compares.
fn rescore(run: &str) {
    let name = run.replace('/', "-");
    let out = std::env::temp_dir().join(format!("pushbench-rescore-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = Command::new(env!("CARGO_BIN_EXE_pushbench"))
        .current_dir(root())
        .args(["eval", "--checkpoint", run, "--panel", "panels/default.toml", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{run}: {}", String::from_utf8_lossy(&o.stderr));
    let published = root().join(run).join("eval/metrics.json");
    assert_eq!(comparable(&out.join("metrics.json")), comparable(&published), "{run}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_published_checkpoint_rescored_on_the_published_panel_gives_the_published_metrics() {
    // The default DQN, seed 0 (`configs/dqn.toml`, the pipelined collector): 500 episodes.
    rescore("results/collector/runs/collector-pipelined/seed-0");
}

#[test]
fn a_published_actor_critic_rescored_on_the_published_panel_gives_the_published_metrics() {
    // TD3 on planar-box, seed 0: its actor acts, its critics give every value column.
    rescore("results/learners/runs/learner-td3/seed-0");
}
