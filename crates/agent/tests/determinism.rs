//! Same config + seed → identical bytes; an interrupted, saved and resumed run ends identical
//! to a straight one.
mod common;

use agent::config::ValueKind;
use agent::{DqnConfig, DqnTrainer, ExplorationConfig, QNetwork, TargetConfig};
use common::Chain;

const TOTAL: u64 = 3000;

fn configs() -> Vec<DqnConfig> {
    let base = DqnConfig {
        total_timesteps: TOTAL,
        gamma: 0.95,
        batch_size: 16,
        hidden: vec![16, 8],
        learning_starts: 100,
        train_freq: 2,
        gradient_steps: 2,
        exploration: ExplorationConfig::epsilon(1.0, 0.1, 0.5),
        ..DqnConfig::default()
    };
    vec![
        DqnConfig {
            replay: agent::ReplayConfig::uniform(true, 700), // wraps around several times
            target: TargetConfig::Hard { period: 150 },
            ..base.clone()
        },
        DqnConfig {
            double_q: true,
            n_step: 3,
            replay: agent::ReplayConfig::uniform(true, 500),
            target: TargetConfig::Polyak { tau: 0.05 },
            ..base.clone()
        },
        DqnConfig {
            replay: agent::ReplayConfig::uniform(false, 1),
            target: TargetConfig::None,
            ..base.clone()
        },
        // A decaying learning rate: its clock is the env-step count, which resume must restore.
        DqnConfig { lr_end: Some(0.0), ..base.clone() },
        // Rainbow's parts: prioritized replay (its sum tree and β clock resume with the run),
        // dueling C51, noisy nets (noise seeded per gradient step), n-step double Q.
        common::rainbow(&base),
        // HL-Gauss and LayerNorm without a target network.
        DqnConfig {
            value: ValueKind::HlGauss,
            bins: Some(21),
            v_min: Some(-1.0),
            v_max: Some(2.0),
            layer_norm: true,
            target: TargetConfig::None,
            ..base
        },
    ]
}

/// The learning-rate schedule reaches the optimizer: decaying to `lr` itself is the constant rate
/// bit for bit, decaying to 0 changes the trained weights. (Weights, not checkpoint bytes: the
/// checkpoint also records the config, which differs.)
#[test]
fn lr_schedule_reaches_the_optimizer() {
    let weights = |config: &DqnConfig| {
        let mut env = Chain::new(6, 9);
        let mut t = DqnTrainer::for_env(config, &env, 5).unwrap();
        t.run_until(&mut env, &(), TOTAL, |_| {}).unwrap();
        t.dqn().online().parameters()
    };
    let constant = configs().swap_remove(0);
    let base = weights(&constant);
    assert_eq!(base, weights(&DqnConfig { lr_end: Some(constant.lr), ..constant.clone() }));
    assert_ne!(base, weights(&DqnConfig { lr_end: Some(0.0), ..constant }));
}

fn straight(config: &DqnConfig, seed: u64) -> (Vec<u8>, Vec<u8>) {
    let mut env = Chain::new(6, 9);
    let mut t = DqnTrainer::for_env(config, &env, seed).unwrap();
    t.run_until(&mut env, &(), TOTAL, |_| {}).unwrap();
    (t.checkpoint_bytes().unwrap(), t.state_bytes().unwrap())
}

/// Runs to `from` steps, then one step at a time until at least 2 steps into an episode.
fn run_into_an_episode(t: &mut DqnTrainer, env: &mut Chain, from: u64) -> u64 {
    let mut k = from;
    t.run_until(env, &(), k, |_| {}).unwrap();
    while t.episode_steps() < 2 {
        k += 1;
        t.run_until(env, &(), k, |_| {}).unwrap();
    }
    k
}

/// Two runs with the same config and seed produce byte-identical checkpoints; another seed does
/// not (so the comparison can fail).
#[test]
fn same_seed_same_bytes() {
    for config in configs() {
        let (a, _) = straight(&config, 11);
        let (b, _) = straight(&config, 11);
        assert_eq!(a, b, "{config:?}");
        let (c, _) = straight(&config, 12);
        assert_ne!(a, c);
    }
}

/// Interrupt at step ≈1237 (at least 2 steps into an episode, mid-schedule, replay wrapped), save the full state,
/// rebuild a trainer from the bytes alone with a fresh environment, continue to the end: the
/// final checkpoint **and** the final trainer state are byte-identical to a straight run.
#[test]
fn resume_from_saved_state_is_byte_identical() {
    for config in configs() {
        let (want_ckpt, want_state) = straight(&config, 5);
        let mut env = Chain::new(6, 9);
        let mut first = DqnTrainer::for_env(&config, &env, 5).unwrap();
        let k = run_into_an_episode(&mut first, &mut env, 1237);
        assert!(first.episode_steps() >= 2 && k < 1300, "the interruption falls inside an episode");
        let saved = first.state_bytes().unwrap();
        drop(first);
        let mut fresh_env = Chain::new(6, 9);
        let mut resumed = <DqnTrainer>::from_state_bytes(&saved).unwrap();
        assert_eq!(resumed.state_bytes().unwrap(), saved, "load → save is the identity");
        resumed.run_until(&mut fresh_env, &(), 2000, |_| {}).unwrap();
        // Save and resume a second time, through a file.
        let path = std::env::temp_dir().join(format!(
            "agent-resume-{}-{}.safetensors",
            std::process::id(),
            config.n_step
        ));
        resumed.save_state(&path).unwrap();
        let mut again = <DqnTrainer>::load_state(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let progress = again.run_until(&mut Chain::new(6, 9), &(), u64::MAX, |_| {}).unwrap();
        assert!(progress.finished);
        assert_eq!(again.checkpoint_bytes().unwrap(), want_ckpt, "{config:?}");
        assert_eq!(again.state_bytes().unwrap(), want_state);
    }
}

/// Resuming against a different environment is detected, not silently wrong.
#[test]
fn resume_on_a_different_env_is_an_error() {
    let config = &configs()[0];
    let mut env = Chain::new(6, 9);
    let mut t = DqnTrainer::for_env(config, &env, 5).unwrap();
    run_into_an_episode(&mut t, &mut env, 1237);
    let mut resumed = <DqnTrainer>::from_state_bytes(&t.state_bytes().unwrap()).unwrap();
    // Same sizes, but episodes end after 2 steps: the replayed episode cannot be reproduced.
    let err = resumed.run_until(&mut Chain::new(6, 2), &(), 2000, |_| {}).unwrap_err();
    assert!(matches!(err, agent::AgentError::EnvReplayMismatch { .. }), "{err}");
}

/// `DqnConfig::effective` only merges configs that train the same weights: double-Q without a
/// target network, an unused replay capacity and a decay to the same rate give the very
/// weights of the plain config; a setting it keeps (double-Q *with* a target) does not.
#[test]
fn effective_config_merges_only_configs_that_train_the_same_weights() {
    let weights = |config: &DqnConfig| {
        let mut env = Chain::new(6, 9);
        let mut t = DqnTrainer::for_env(config, &env, 3).unwrap();
        t.run_until(&mut env, &(), TOTAL, |_| {}).unwrap();
        t.dqn().online().parameters()
    };
    let plain = configs().swap_remove(0);
    let no_target = DqnConfig { target: TargetConfig::None, ..plain.clone() };
    let no_target_double = DqnConfig { double_q: true, ..no_target.clone() };
    assert_eq!(no_target_double.effective(), no_target.effective());
    assert_eq!(weights(&no_target_double), weights(&no_target));

    let no_replay = DqnConfig { replay: agent::ReplayConfig::uniform(false, 10), ..plain.clone() };
    let no_replay_other = DqnConfig { replay: agent::ReplayConfig::uniform(false, 99), ..plain.clone() };
    assert_eq!(no_replay.effective(), no_replay_other.effective());
    assert_eq!(weights(&no_replay), weights(&no_replay_other));

    let decay_to_same = DqnConfig { lr_end: Some(plain.lr), ..plain.clone() };
    assert_eq!(decay_to_same.effective(), plain.effective());

    let double_with_target = DqnConfig { double_q: true, ..plain.clone() };
    assert_ne!(double_with_target.effective(), plain.effective());
    assert_ne!(weights(&double_with_target), weights(&plain), "double-Q with a target changes training");
}
