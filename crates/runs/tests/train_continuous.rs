//! `runs::train` of the actor-critics (TD3, SAC) on real push-v1: the run directory a DQN run
//! gets, a checkpoint the agent crate loads and whose actor reproduces the run's own last
//! evaluation, same seed → same bytes, an interrupted and resumed run → the bytes of one that
//! never stopped, and a learner on the other kind of action set refused naming both.
//!
//! The shipped configs are shrunk (600 steps, 16-unit layers, learning from step 100) so each
//! run takes about a second; every mechanism still runs (updates, delayed actor, α).

mod support;

use runs::AgentConfigExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use gym::Env;

use support::CancelAfter;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("runs-train-continuous-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `configs/NAME.toml` shrunk to a test's size, written into `dir`.
fn small_config(dir: &Path, name: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join(format!("configs/{name}.toml"))).unwrap();
    let mut table: toml::Table = text.parse().unwrap();
    table.insert("total_timesteps".into(), 600.into());
    table.insert("learning_starts".into(), 100.into());
    table.insert("batch_size".into(), 32.into());
    for key in ["actor_hidden", "critic_hidden"] {
        table.insert(key.into(), toml::Value::Array(vec![16.into(), 16.into()]));
    }
    table["replay"].as_table_mut().unwrap().insert("capacity".into(), 1000.into());
    let path = dir.join(format!("{name}-small.toml"));
    std::fs::write(&path, toml::to_string(&table).unwrap()).unwrap();
    path
}

fn options() -> runs::TrainOptions {
    runs::TrainOptions {
        eval_every: 300,
        eval_seeds: 2,
        // Mid-episode (episodes are 100 steps): a resume replays the unfinished episode.
        checkpoint_every: 250,
        log_every: 100,
        scene: root().join(sim::DEFAULT_SCENE),
        ..runs::TrainOptions::default()
    }
}

fn train(
    target: &runs::TrainTarget,
    progress: &mut dyn runs::Progress,
    cancel: &AtomicBool,
) -> Result<PathBuf, String> {
    runs::train(target, &options(), progress, cancel).map_err(|e| runs::error_chain(&e))
}

fn new_run(config: &Path, out: &Path, seed: u64) -> runs::TrainTarget {
    runs::TrainTarget::New(runs::NewRun { seed, ..runs::NewRun::new(config, out) })
}

fn metrics(run: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn bytes(run: &Path, file: &str) -> Vec<u8> {
    std::fs::read(run.join(file)).unwrap()
}

#[test]
fn td3_and_sac_runs_write_the_run_directory_and_a_checkpoint_whose_actor_reproduces_the_last_eval() {
    let dir = tmp("layout");
    for name in ["td3", "sac"] {
        let out = dir.join(name);
        let run =
            train(&new_run(&small_config(&dir, name), &out, 3), &mut runs::Silent, &AtomicBool::new(false))
                .unwrap();
        assert_eq!(run, out);

        let config = runs::AgentConfig::from_toml_file(&run.join("config.toml")).unwrap();
        assert_eq!(config.algorithm(), name);
        assert_eq!(config.total_timesteps(), 600);
        let meta = rundir::RunMeta::read(&run).unwrap();
        assert_eq!(meta.trainer, format!("pushbench {name}"));
        assert_eq!((meta.action_set.as_str(), meta.seed), ("planar-box", 3));
        assert_eq!(meta.training_conditions, "nominal");
        assert!(rundir::read_status(&run).unwrap().unwrap().is_complete());
        assert!(run.join("timing.jsonl").exists() && run.join("trainer_state.json").exists());

        let lines = metrics(&run);
        let train_lines: Vec<_> = lines.iter().filter(|l| l.get("eval/success_rate").is_none()).collect();
        // A line per 100 steps, and at the checkpoints (250, 500) that close an interval.
        assert_eq!(
            train_lines.iter().map(|l| l["global_step"].as_u64().unwrap()).collect::<Vec<_>>(),
            [100, 200, 250, 300, 400, 500, 600]
        );
        let last = train_lines.last().unwrap();
        for key in [
            "losses/qf_loss",
            "losses/actor_loss",
            "losses/q_values",
            "charts/episodic_return",
            "charts/episodic_length",
            "charts/success_rate",
            "charts/episodes",
        ] {
            assert!(last.get(key).is_some_and(|v| v.is_number()), "{name}: {key} in {last}");
        }
        assert_eq!(last.get("losses/alpha").is_some(), name == "sac", "{name}: α only for SAC: {last}");
        assert!(train_lines[0].get("losses/qf_loss").is_none(), "no updates before learning_starts");
        let evals: Vec<_> = lines.iter().filter(|l| l.get("eval/success_rate").is_some()).collect();
        assert_eq!(evals.iter().map(|l| l["global_step"].as_u64().unwrap()).collect::<Vec<_>>(), [300, 600]);

        // The last checkpoint, loaded as the agent crate loads one, acts as the run's final
        // evaluation did: the same return on the same tuning seeds.
        let ckpt = rundir::load_checkpoint(&run).unwrap();
        assert_eq!(ckpt.meta.step, 600);
        assert_eq!(runs::AgentConfig::from_toml_str(&ckpt.meta.config_toml).unwrap(), config);
        assert!(run.join("checkpoints/step-000000250.safetensors").exists());
        let mut policy = agent::continuous::load_checkpoint_actor(&ckpt.bytes).unwrap();
        let scene = sim::Sim::load(root().join(sim::DEFAULT_SCENE)).unwrap();
        let mut env = task::PushEnv::with_scene(scene, task::ActionSet::PlanarBox).unwrap();
        let (mut total, mut steps) = (0.0, 0u64);
        for seed in [2000, 2001] {
            let mut obs = env.reset(seed, &task::Condition::nominal()).unwrap();
            loop {
                let action = policy.act(&obs).unwrap();
                assert!(action.len() == 2 && action.iter().all(|a| a.abs() <= 1.0), "{action:?}");
                let step = env.step(gym::ActionRef::Vector(&action)).unwrap();
                total += step.reward;
                steps += 1;
                if step.done() {
                    break;
                }
                obs = step.obs;
            }
        }
        let final_eval = evals.last().unwrap();
        assert_eq!(final_eval["eval/seeds"], 2);
        assert!((final_eval["eval/episodic_return"].as_f64().unwrap() - total / 2.0).abs() < 1e-12, "{name}");
        assert_eq!(final_eval["eval/episodic_length"].as_f64().unwrap(), steps as f64 / 2.0);
    }
}

#[test]
fn the_same_config_and_seed_train_the_same_bytes_and_another_seed_does_not() {
    let dir = tmp("determinism");
    let config = small_config(&dir, "td3");
    let run = |name: &str, seed| {
        train(&new_run(&config, &dir.join(name), seed), &mut runs::Silent, &AtomicBool::new(false)).unwrap()
    };
    let (a, b, c) = (run("a", 7), run("b", 7), run("c", 8));
    for file in ["trainer_state.safetensors", "metrics.jsonl", "checkpoints/step-000000600.safetensors"] {
        assert_eq!(bytes(&a, file), bytes(&b, file), "{file}");
    }
    assert_ne!(bytes(&a, "trainer_state.safetensors"), bytes(&c, "trainer_state.safetensors"));
}

#[test]
fn an_interrupted_and_resumed_run_ends_with_the_bytes_of_one_that_never_stopped() {
    let dir = tmp("resume");
    for name in ["td3", "sac"] {
        let config = small_config(&dir, name);
        let whole = train(
            &new_run(&config, &dir.join(format!("{name}-whole")), 4),
            &mut runs::Silent,
            &AtomicBool::new(false),
        )
        .unwrap();

        let out = dir.join(format!("{name}-stopped"));
        let cancel = AtomicBool::new(false);
        // Stops after step 400: the last save is step 250, in the middle of episode 3; the
        // metrics lines of 300 and 400 and the eval of 300 are written again on resume.
        let e = train(&new_run(&config, &out, 4), &mut CancelAfter { after: 400, cancel: &cancel }, &cancel)
            .unwrap_err();
        assert!(e.contains("interrupted at step 400"), "{e}");
        let status = rundir::read_status(&out).unwrap().unwrap();
        assert_eq!(status.state, "interrupted", "{status:?}");
        assert_eq!(rundir::read_trainer_state_meta(&out).unwrap().env_steps, 250);

        let resumed =
            train(&runs::TrainTarget::Resume(out.clone()), &mut runs::Silent, &AtomicBool::new(false))
                .unwrap();
        for file in ["trainer_state.safetensors", "metrics.jsonl", "checkpoints/step-000000600.safetensors"] {
            assert_eq!(bytes(&whole, file), bytes(&resumed, file), "{name}: {file}");
        }
        assert!(rundir::read_status(&resumed).unwrap().unwrap().is_complete());
    }
}

#[test]
fn an_actor_critic_on_a_discrete_action_set_is_refused_naming_both_and_leaves_no_run() {
    let dir = tmp("refused");
    let out = dir.join("run");
    let target = runs::TrainTarget::New(runs::NewRun {
        action_set: Some("planar-9".into()),
        ..runs::NewRun::new(&small_config(&dir, "td3"), &out)
    });
    let e = train(&target, &mut runs::Silent, &AtomicBool::new(false)).unwrap_err();
    assert!(e.contains("td3") && e.contains("planar-9"), "{e}");
    assert!(!out.exists());
}
