//! The bytes training publishes, pinned: short `runs::train` runs on real push-v1 for every
//! learner and collector (DQN sequential, pipelined, with `[[training_conditions]]`, with
//! LayerNorm; DDPG, TD3, SAC on `planar-box`), each file's sha256 compared with
//! `tests/golden/training_bytes.json`.
//!
//! Why: a refactor of the training loop, the learners or the driver must keep the bytes a run
//! publishes (final checkpoint, resumable trainer state, the deterministic metrics log and, for
//! DQN, the training audit log). The golden file was written by the code before the one-loop
//! redesign (issue 21), so this test is the proof that the redesign changed no byte.
//!
//! Regenerating (only when a change of bytes is intended, and said so in the commit):
//! `PUSHBENCH_BLESS=1 cargo test --release -p runs --test training_bytes` rewrites the golden
//! file from the code under test, then fails so a blessing never passes silently.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

fn golden_path() -> PathBuf {
    root().join("tests/golden/training_bytes.json")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("runs-training-bytes-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const PIPELINED: &str = "collector = \"pipelined\"\n";
/// LayerNorm after each hidden layer (its batched rows are pinned here, the pipelined helper's
/// share of them too).
const LAYER_NORM: &str = "layer_norm = true\n";

const CONDITIONS: &str = "\n[[training_conditions]]\nname = \"nominal\"\nweight = 1\n\
    [[training_conditions]]\nname = \"randomized\"\nweight = 2\n\
    friction_scale = { min = 0.3, max = 2.0 }\n\
    camera_translation = { min = [-0.02, -0.02, 0.0], max = [0.02, 0.02, 0.0] }\n";

/// tests/fixtures/tiny-dqn.toml (3000 steps, [32, 32]) with top-level keys `top` put first and
/// tables `tail` appended.
fn dqn_config(top: &str, tail: &str) -> String {
    format!("{top}{}{tail}", std::fs::read_to_string(root().join("tests/fixtures/tiny-dqn.toml")).unwrap())
}

/// `configs/NAME.toml` shrunk: 1500 steps, learning from 300, [32, 32] layers, batch 32.
fn continuous_config(name: &str) -> String {
    let text = std::fs::read_to_string(root().join(format!("configs/{name}.toml"))).unwrap();
    let mut table: toml::Table = text.parse().unwrap();
    table.insert("total_timesteps".into(), 1500.into());
    table.insert("learning_starts".into(), 300.into());
    table.insert("batch_size".into(), 32.into());
    for key in ["actor_hidden", "critic_hidden"] {
        table.insert(key.into(), toml::Value::Array(vec![32.into(), 32.into()]));
    }
    table["replay"].as_table_mut().unwrap().insert("capacity".into(), 1000.into());
    toml::to_string(&table).unwrap()
}

/// The cases: (name, config text, whether the run writes a training audit log).
fn cases() -> Vec<(&'static str, String, bool)> {
    vec![
        ("dqn-sequential", dqn_config("", ""), true),
        ("dqn-pipelined", dqn_config(PIPELINED, ""), true),
        ("dqn-conditions", dqn_config("", CONDITIONS), true),
        ("dqn-conditions-pipelined", dqn_config(PIPELINED, CONDITIONS), false),
        ("dqn-layernorm", dqn_config(LAYER_NORM, ""), false),
        ("dqn-layernorm-pipelined", dqn_config(&format!("{LAYER_NORM}{PIPELINED}"), ""), false),
        ("ddpg", continuous_config("ddpg"), false),
        ("td3", continuous_config("td3"), false),
        ("sac", continuous_config("sac"), false),
    ]
}

/// Trains `config_text` (seed 11) into a fresh directory; the sha256 of each published file.
fn train_and_hash(name: &str, config_text: &str, audit: bool) -> BTreeMap<String, String> {
    let dir = tmp(name);
    let config = dir.join("config.toml");
    std::fs::write(&config, config_text).unwrap();
    let out = dir.join("run");
    let opts = runs::TrainOptions {
        eval_every: 1000,
        eval_seeds: 2,
        // Mid-episode saves (episodes are 100 steps): the state holds an unfinished episode.
        checkpoint_every: 750,
        log_every: 250,
        audit_every: if audit { 500 } else { 0 },
        audit_rows: 16,
        scene: root().join(sim::DEFAULT_SCENE),
        tensorboard: true,
    };
    let target = runs::TrainTarget::New(runs::NewRun { seed: 11, ..runs::NewRun::new(&config, &out) });
    runs::train(&target, &opts, &mut runs::Silent, &AtomicBool::new(false))
        .unwrap_or_else(|e| panic!("{name}: {}", runs::error_chain(&e)));
    let latest: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out.join(rundir::CHECKPOINTS_DIR).join(rundir::LATEST_FILE)).unwrap(),
    )
    .unwrap();
    let ckpt = out.join(rundir::CHECKPOINTS_DIR).join(latest["file"].as_str().unwrap());
    let mut files = vec![
        ("checkpoint".to_string(), ckpt),
        ("trainer_state".to_string(), out.join(rundir::TRAINER_STATE_FILE)),
        ("metrics".to_string(), out.join(rundir::METRICS_FILE)),
    ];
    if audit {
        let mut logs: Vec<PathBuf> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect();
        logs.sort();
        assert!(!logs.is_empty(), "{name}: no training audit log in {}", out.display());
        for p in logs {
            files.push((p.file_name().unwrap().to_string_lossy().into_owned(), p));
        }
    }
    let hashes = files
        .into_iter()
        .map(|(k, p)| {
            let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{name}: {}: {e}", p.display()));
            assert!(!bytes.is_empty(), "{name}: {} is empty", p.display());
            (k, rundir::sha256_hex(&bytes))
        })
        .collect();
    let _ = std::fs::remove_dir_all(&dir);
    hashes
}

#[test]
fn every_learner_publishes_the_golden_bytes() {
    let got: BTreeMap<String, BTreeMap<String, String>> = cases()
        .into_iter()
        .map(|(name, text, audit)| (name.to_string(), train_and_hash(name, &text, audit)))
        .collect();
    if std::env::var("PUSHBENCH_BLESS").is_ok_and(|v| v == "1") {
        let text = serde_json::to_string_pretty(&got).unwrap() + "\n";
        std::fs::write(golden_path(), text).unwrap();
        panic!("PUSHBENCH_BLESS=1: wrote {} from this build; rerun without it", golden_path().display());
    }
    let want: BTreeMap<String, BTreeMap<String, String>> = serde_json::from_slice(
        &std::fs::read(golden_path())
            .unwrap_or_else(|e| panic!("{}: {e} (PUSHBENCH_BLESS=1 writes it)", golden_path().display())),
    )
    .unwrap();
    let mut diffs = Vec::new();
    for (case, files) in &want {
        for (file, sha) in files {
            let g = got.get(case).and_then(|f| f.get(file));
            if g != Some(sha) {
                diffs.push(format!("{case}/{file}: golden {sha}, got {}", g.map_or("nothing", |s| s)));
            }
        }
    }
    for (case, files) in &got {
        for file in files.keys() {
            if want.get(case).is_none_or(|f| !f.contains_key(file)) {
                diffs.push(format!("{case}/{file}: not in the golden file"));
            }
        }
    }
    assert!(diffs.is_empty(), "the published bytes changed:\n{}", diffs.join("\n"));
}
