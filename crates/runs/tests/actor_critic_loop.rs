//! The actor-critics through `runs::train` with what the one loop gives every learner: the
//! pipelined collector and `[[training_conditions]]` (push-v1 fields, checked as DQN's).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("runs-actor-critic-loop-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// configs/td3.toml shrunk (1200 steps, learning from 300, [32, 32], batch 32), `extra` appended.
fn td3(extra: &str) -> String {
    let text = std::fs::read_to_string(root().join("configs/td3.toml")).unwrap();
    let mut table: toml::Table = text.parse().unwrap();
    table.insert("total_timesteps".into(), 1200.into());
    table.insert("learning_starts".into(), 300.into());
    table.insert("batch_size".into(), 32.into());
    for key in ["actor_hidden", "critic_hidden"] {
        table.insert(key.into(), toml::Value::Array(vec![32.into(), 32.into()]));
    }
    table["replay"].as_table_mut().unwrap().insert("capacity".into(), 1000.into());
    format!("collector = \"pipelined\"\n{}{extra}", toml::to_string(&table).unwrap())
}

const RANDOMIZED: &str = "\n[[training_conditions]]\nname = \"nominal\"\nweight = 1\n\
    [[training_conditions]]\nname = \"randomized\"\nweight = 2\n\
    friction_scale = { min = 0.3, max = 2.0 }\n";

fn train(dir: &Path, name: &str, text: &str) -> Result<PathBuf, String> {
    let config = dir.join(format!("{name}.toml"));
    std::fs::write(&config, text).unwrap();
    let out = dir.join(name);
    let opts = runs::TrainOptions {
        eval_every: 0,
        eval_seeds: 1,
        checkpoint_every: 0,
        log_every: 300,
        audit_every: 0,
        scene: root().join(sim::DEFAULT_SCENE),
        ..runs::TrainOptions::default()
    };
    let target = runs::TrainTarget::New(runs::NewRun { seed: 7, ..runs::NewRun::new(&config, &out) });
    runs::train(&target, &opts, &mut runs::Silent, &AtomicBool::new(false)).map_err(|e| runs::error_chain(&e))
}

#[test]
fn a_pipelined_td3_run_trains_under_its_training_conditions() {
    let dir = tmp("randomized");
    let run = train(&dir, "run", &td3(RANDOMIZED)).unwrap();
    let meta = rundir::RunMeta::read(&run).unwrap();
    assert!(meta.training_conditions.contains("randomized (p 0.6667): friction_scale ∈"), "{meta:?}");
    let side = rundir::load_checkpoint(&run).unwrap().meta;
    assert_eq!(side.training_conditions, meta.training_conditions);
    let metrics = std::fs::read_to_string(run.join(rundir::METRICS_FILE)).unwrap();
    assert!(metrics.contains("train/randomized/episodic_return"), "{metrics}");
    assert!(metrics.contains("train/nominal/episodic_return"), "{metrics}");
    // Every replay row carries its episode's drawn component.
    let trainer =
        agent::continuous::ContinuousTrainer::load_state(run.join(rundir::TRAINER_STATE_FILE)).unwrap();
    assert_eq!(trainer.config().collector, agent::Collector::Pipelined);
    assert!(trainer.progress().finished);
    let config = agent::continuous::ContinuousConfig::from_toml_file(run.join(rundir::CONFIG_FILE)).unwrap();
    let schedule = runs::conditions::TrainingSchedule::of(config.training_conditions.as_deref(), 7);
    let replay = trainer.replay().inner();
    let mut seen = [0usize; 2];
    for i in 0..replay.len() {
        let [episode, _, component] = replay.tag(i);
        assert_eq!(component, schedule.drawn(u64::from(episode)).component, "row {i}");
        seen[component as usize] += 1;
    }
    assert!(seen.iter().all(|&n| n > 0), "{seen:?}");
}

#[test]
fn impossible_distributions_are_refused_before_a_run_directory_exists() {
    let dir = tmp("bad");
    let bad = "\n[[training_conditions]]\nname = \"r\"\nfriction_scale = { min = -0.1, max = 1.0 }\n";
    let err = train(&dir, "run", &td3(bad)).unwrap_err();
    assert!(err.contains("training_conditions[0].friction_scale") && err.contains("> 0"), "{err}");
    assert!(!dir.join("run").exists());
}
