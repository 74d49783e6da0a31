//! Same config + seed → identical bytes; an interrupted, saved and resumed run ends identical to
//! a straight one; bad actions are typed errors.
mod continuous_common;

use agent::AgentError;
use agent::continuous::{Algorithm, ContinuousConfig, ContinuousTrainer, load_checkpoint_actor};
use continuous_common::Reach2D;
use gym::Env;

const TOTAL: u64 = 1500;

fn configs() -> Vec<ContinuousConfig> {
    let small = |a: Algorithm| {
        let mut c = ContinuousConfig::new(a);
        c.total_timesteps = TOTAL;
        c.batch_size = 16;
        c.actor_hidden = vec![16, 8];
        c.critic_hidden = vec![16, 8];
        c.learning_starts = 100;
        c.train_freq = 2;
        c.gradient_steps = 2;
        c.replay.capacity = 400; // wraps around
        c
    };
    let mut td3 = small(Algorithm::Td3);
    td3.n_step = 2;
    td3.obs_scale = vec![2.0, 2.0, 1.0, 1.0];
    let mut sac_fixed = small(Algorithm::Sac);
    sac_fixed.sac.as_mut().unwrap().learn_alpha = false;
    vec![small(Algorithm::Ddpg), td3, small(Algorithm::Sac), sac_fixed]
}

fn straight(config: &ContinuousConfig, seed: u64) -> (Vec<u8>, Vec<u8>) {
    let mut env = Reach2D::new(9);
    let mut t = ContinuousTrainer::for_env(config, &env, seed).unwrap();
    t.run_until(&mut env, &(), TOTAL, |_| {}).unwrap();
    (t.checkpoint_bytes().unwrap(), t.state_bytes().unwrap())
}

#[test]
fn same_seed_same_bytes() {
    for config in configs() {
        let (a, sa) = straight(&config, 11);
        let (b, sb) = straight(&config, 11);
        assert_eq!(a, b, "{:?}", config.algorithm);
        assert_eq!(sa, sb);
        let (c, _) = straight(&config, 12);
        assert_ne!(a, c, "another seed trains other weights");
    }
}

#[test]
fn resume_from_saved_state_is_byte_identical() {
    for config in configs() {
        let (want_ckpt, want_state) = straight(&config, 5);
        let mut env = Reach2D::new(9);
        let mut first = ContinuousTrainer::for_env(&config, &env, 5).unwrap();
        let mut k = 617;
        first.run_until(&mut env, &(), k, |_| {}).unwrap();
        while first.episode_steps() < 2 {
            k += 1;
            first.run_until(&mut env, &(), k, |_| {}).unwrap();
        }
        let saved = first.state_bytes().unwrap();
        drop(first);
        let mut resumed = ContinuousTrainer::from_state_bytes(&saved).unwrap();
        assert_eq!(resumed.state_bytes().unwrap(), saved, "load → save is the identity");
        resumed.run_until(&mut Reach2D::new(9), &(), 1100, |_| {}).unwrap();
        let path = std::env::temp_dir().join(format!(
            "agent-continuous-resume-{}-{:?}.safetensors",
            std::process::id(),
            config.algorithm
        ));
        resumed.save_state(&path).unwrap();
        let mut again = ContinuousTrainer::load_state(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let progress = again.run_until(&mut Reach2D::new(9), &(), u64::MAX, |_| {}).unwrap();
        assert!(progress.finished && progress.gradient_steps > 1000);
        assert_eq!(again.checkpoint_bytes().unwrap(), want_ckpt, "{:?}", config.algorithm);
        assert_eq!(again.state_bytes().unwrap(), want_state);
        // The checkpoint loads as a policy acting like the trainer's learner.
        let mut policy = load_checkpoint_actor(&want_ckpt).unwrap();
        let obs = [0.1, -0.3, 0.5, 0.2];
        assert_eq!(policy.act(&obs).unwrap(), again.learner_mut().greedy_action(&obs).unwrap());
    }
}

#[test]
fn resume_on_a_different_env_is_an_error() {
    let config = &configs()[0];
    let mut env = Reach2D::new(9);
    let mut t = ContinuousTrainer::for_env(config, &env, 5).unwrap();
    let mut k = 617;
    t.run_until(&mut env, &(), k, |_| {}).unwrap();
    while t.episode_steps() < 3 {
        k += 1;
        t.run_until(&mut env, &(), k, |_| {}).unwrap();
    }
    let mut resumed = ContinuousTrainer::from_state_bytes(&t.state_bytes().unwrap()).unwrap();
    let err = resumed.run_until(&mut Reach2D::new(2), &(), 1100, |_| {}).unwrap_err();
    assert!(matches!(err, AgentError::EnvReplayMismatch { .. }), "{err}");
}

#[test]
fn bad_actions_are_typed_errors_not_panics() {
    let mut env = Reach2D::new(9);
    env.reset(1, &()).unwrap();
    let err = env.step(gym::ActionRef::Vector(&[f32::NAN, 0.0])).unwrap_err();
    assert!(matches!(err, AgentError::NonFiniteAction { index: 0, .. }), "{err}");
    let err = env.step(gym::ActionRef::Vector(&[0.0])).unwrap_err();
    assert!(matches!(err, AgentError::Shape { expected: 2, got: 1, .. }), "{err}");

    let config = &configs()[1];
    let t = ContinuousTrainer::for_env(config, &env, 1).unwrap();
    let mut learner = t.learner().clone();
    let obs = [0.0f32; 4];
    let err = learner.critic_values(&obs, &[0.0, f32::INFINITY], 1).unwrap_err();
    assert!(matches!(err, AgentError::NonFiniteAction { index: 1, .. }), "{err}");
    let err = learner.critic_values(&obs, &[0.0], 1).unwrap_err();
    assert!(matches!(err, AgentError::Shape { .. }), "{err}");
    let err = learner.greedy_action(&[0.0; 3]).unwrap_err();
    assert!(matches!(err, AgentError::Shape { expected: 4, got: 3, .. }), "{err}");
    let err = learner
        .audit(&obs, &[f32::NAN, 0.0], &[0.0], &obs, &[false], &mut agent::seeding::stream_rng(0, 1))
        .unwrap_err();
    assert!(matches!(err, AgentError::NonFiniteAction { .. }), "{err}");

    // An environment of another action length is refused before any step.
    let mut other = continuous_common::Quadratic::default();
    let mut t = ContinuousTrainer::new(&configs()[0], 1, 2, 1).unwrap();
    let err = t.run_until(&mut other, &(), 10, |_| {}).unwrap_err();
    assert!(matches!(err, AgentError::Shape { expected: 2, got: 1, .. }), "{err}");

    // A DQN checkpoint is not a continuous one: refused naming both formats.
    let dqn = agent::Dqn::new(&agent::DqnConfig { hidden: vec![4], ..agent::DqnConfig::default() }, 4, 3, 0)
        .unwrap();
    let err =
        load_checkpoint_actor(&agent::checkpoint::checkpoint_bytes(&dqn).unwrap()).unwrap_err().to_string();
    assert!(
        err.contains("pushbench-dqn-checkpoint-v1") && err.contains("pushbench-continuous-checkpoint-v1"),
        "{err}"
    );
}
