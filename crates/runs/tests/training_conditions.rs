//! Training conditions through `runs::train` on real push-v1: every audited replay row names
//! the condition its episode was really collected under (checked against the stored
//! observation, not against the code that wrote the name), a distribution collapsed to nominal
//! trains the same bytes as no distribution, and an impossible distribution is refused before a
//! run directory exists.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use agent::QNetwork;
use gym::Env;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("runs-training-conditions-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn fixture() -> String {
    std::fs::read_to_string(root().join("tests/fixtures/tiny-dqn.toml")).unwrap()
}

/// Trains `config_text` (3000 steps, seed 5) into `dir/name/run`, auditing every gradient step.
fn train(dir: &Path, name: &str, config_text: &str) -> Result<PathBuf, String> {
    let config = dir.join(format!("{name}.toml"));
    std::fs::write(&config, config_text).unwrap();
    let out = dir.join(name).join("run");
    let opts = runs::TrainOptions {
        eval_every: 0,
        eval_seeds: 1,
        checkpoint_every: 0,
        audit_every: 1,
        audit_rows: 32,
        scene: root().join(sim::DEFAULT_SCENE),
        ..runs::TrainOptions::default()
    };
    let target = runs::TrainTarget::New(runs::NewRun { seed: 5, ..runs::NewRun::new(&config, &out) });
    runs::train(&target, &opts, &mut runs::Silent, &AtomicBool::new(false)).map_err(|e| runs::error_chain(&e))
}

fn audit_rows(run: &Path) -> Vec<audit::TransitionRecord> {
    audit::read_audit(run.join("train-audit-from-000000000.mcap")).unwrap().transitions
}

const RANDOMIZED: &str = "\n[[training_conditions]]\nname = \"nominal\"\nweight = 1\n\
    [[training_conditions]]\nname = \"randomized\"\nweight = 2\n\
    friction_scale = { min = 0.3, max = 2.0 }\n\
    camera_translation = { min = [-0.02, -0.02, 0.0], max = [0.02, 0.02, 0.0] }\n";

#[test]
fn every_audited_replay_row_names_the_condition_its_episode_ran_under() {
    let dir = tmp("audit");
    let run = train(&dir, "randomized", &(fixture() + RANDOMIZED)).unwrap();
    let config = agent::DqnConfig::from_toml_file(run.join("config.toml")).unwrap();
    let schedule = runs::conditions::TrainingSchedule::new(&config, 5);
    let rows = audit_rows(&run);
    assert!(rows.len() > 5000, "{} rows", rows.len());
    let mut env = task::PushEnv::new().unwrap();
    let (mut first_steps, mut by_component) = (0, [0usize; 2]);
    for r in &rows {
        assert_eq!(r.source, format!("replay: {}", r.condition), "episode {} step {}", r.episode, r.step);
        let (condition, drawn) = schedule.condition(r.episode).unwrap();
        assert_eq!(r.condition, drawn.label, "episode {}", r.episode);
        by_component[drawn.component as usize] += 1;
        if r.step == 0 {
            // The stored observation of an episode's first step is its reset observation:
            // rebuild it under the named condition. The camera offset moves the perceived
            // object, so under another condition it would differ (checked for the randomized).
            let obs = env.reset(r.seed, &condition).unwrap();
            assert_eq!(audit::obs_hash(&obs), r.obs_hash, "episode {} under {}", r.episode, r.condition);
            if drawn.component == 1 {
                let nominal = env.reset(r.seed, &task::Condition::nominal()).unwrap();
                assert_ne!(audit::obs_hash(&nominal), r.obs_hash, "the check can tell conditions apart");
            }
            first_steps += 1;
        }
    }
    assert!(first_steps > 50, "{first_steps} first-step rows checked");
    assert!(by_component.iter().all(|&n| n > 500), "rows per component {by_component:?}");

    // Training metrics per training condition: their episode counts add up to the total.
    let metrics = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let mut checked = 0;
    for line in metrics.lines() {
        let m: serde_json::Value = serde_json::from_str(line).unwrap();
        let Some(total) = m["charts/episodes"].as_u64() else { continue };
        let parts: u64 = ["nominal", "randomized"]
            .iter()
            .map(|c| m[format!("train/{c}/episodes")].as_u64().unwrap_or(0))
            .sum();
        assert_eq!(parts, total, "{line}");
        checked += 1;
    }
    assert!(checked > 0);
    let meta = rundir::RunMeta::read(&run).unwrap();
    assert!(meta.training_conditions.contains("randomized (p 0.6667): camera_translation ∈"), "{meta:?}");
    let side = rundir::load_checkpoint(&run).unwrap().meta;
    assert_eq!(side.training_conditions, meta.training_conditions);
}

#[test]
fn a_distribution_collapsed_to_nominal_trains_the_same_bytes() {
    let dir = tmp("collapsed");
    let plain = train(&dir, "plain", &fixture()).unwrap();
    let named = "\n[[training_conditions]]\nname = \"nominal\"\n";
    let degenerate = "\n[[training_conditions]]\nname = \"nominal\"\nweight = 3\n\
                      friction_scale = { min = 1.0, max = 1.0 }\ncamera_translation = [0.0, 0.0, 0.0]\n";
    let state = |run: &Path| <agent::DqnTrainer>::load_state(run.join(rundir::TRAINER_STATE_FILE)).unwrap();
    let want = state(&plain);
    let want_metrics = std::fs::read(plain.join("metrics.jsonl")).unwrap();
    let want_audit = audit_rows(&plain);
    for (name, section) in [("named", named), ("degenerate", degenerate)] {
        let run = train(&dir, name, &(fixture() + section)).unwrap();
        let got = state(&run);
        assert_eq!(got.dqn().online().parameters(), want.dqn().online().parameters(), "{name}: weights");
        assert_eq!(got.replay().snapshot(), want.replay().snapshot(), "{name}: replay, tags included");
        assert_eq!(std::fs::read(run.join("metrics.jsonl")).unwrap(), want_metrics, "{name}: metrics.jsonl");
        assert_eq!(audit_rows(&run), want_audit, "{name}: training audit");
    }
    // Non-vacuous: a distribution that is not nominal trains other weights.
    let other = train(&dir, "other", &(fixture() + RANDOMIZED)).unwrap();
    assert_ne!(state(&other).dqn().online().parameters(), want.dqn().online().parameters());
}

#[test]
fn impossible_distributions_are_refused_before_a_run_directory_exists() {
    let dir = tmp("bad");
    let cases = [
        (
            "friction_scale = { min = 2.0, max = 0.3 }",
            "training_conditions[0].friction_scale",
            "min 2 > max 0.3",
        ),
        ("friction_scale = nan", "training_conditions[0].friction_scale", "finite"),
        ("friction_scale = { min = -0.1, max = 1.0 }", "training_conditions[0].friction_scale", "> 0"),
        ("object_mass_scale = -2.0", "training_conditions[0].object_mass_scale", "> 0"),
        ("camera_shift = [0.0, 0.0, 0.0]", "training_conditions[0].camera_shift", "unknown field"),
        ("weight = 0", "training_conditions", "sum to 0"),
    ];
    for (i, (line, field, reason)) in cases.iter().enumerate() {
        let name = format!("bad{i}");
        let err =
            train(&dir, &name, &format!("{}\n[[training_conditions]]\nname = \"r\"\n{line}\n", fixture()))
                .unwrap_err();
        let msg = err;
        assert!(msg.contains(&format!("{name}.toml")), "{line}: names the file: {msg}");
        assert!(msg.contains(field) && msg.contains(reason), "{line}: {msg}");
        assert!(!dir.join(&name).exists(), "{line}: a run directory was left behind");
    }
}
