//! The continuous learners on real push-v1 `planar-box` through the one `gym::Env` interface:
//! the shipped TD3 and SAC configs (shrunk to seconds) train deterministically, resume
//! mid-episode to the same bytes (the saved episode is replayed on MuJoCo), and every action they
//! take is applied inside the box.

use agent::continuous::{ContinuousConfig, ContinuousEvent, ContinuousTrainer};
use gym::{ActionRef, ActionSpace, Env};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

fn small(name: &str) -> ContinuousConfig {
    let mut c = ContinuousConfig::from_toml_file(root().join("configs").join(name)).unwrap();
    c.total_timesteps = 1500;
    c.learning_starts = 300;
    c.batch_size = 32;
    c.actor_hidden = vec![32, 32];
    c.critic_hidden = vec![32, 32];
    c.replay.capacity = 1000;
    c
}

fn env_of(set: task::ActionSet) -> task::PushEnv {
    let sim = sim::Sim::load(root().join(sim::DEFAULT_SCENE)).unwrap();
    task::PushEnv::with_scene(sim, set).unwrap()
}

fn env() -> task::PushEnv {
    env_of(task::ActionSet::PlanarBox)
}

/// Trains to `total`, through a save and a resume at `stop` when given; returns the state bytes
/// and the number of episodes that ended.
fn train(config: &ContinuousConfig, stop: Option<u64>) -> (Vec<u8>, u64) {
    let cond = task::Condition::nominal();
    let mut e = env();
    let mut t = ContinuousTrainer::for_env(config, &e, 4).unwrap();
    let mut episodes = 0;
    let mut count = |ev: ContinuousEvent<'_, task::StepInfo>| {
        if let ContinuousEvent::EpisodeEnd(_) = ev {
            episodes += 1;
        }
    };
    if let Some(k) = stop {
        let mut k = k;
        t.run_until(&mut e, &cond, k, &mut count).unwrap();
        while t.episode_steps() < 2 {
            k += 1;
            t.run_until(&mut e, &cond, k, &mut count).unwrap();
        }
        let saved = t.state_bytes().unwrap();
        t = ContinuousTrainer::from_state_bytes(&saved).unwrap();
        e = env();
    }
    assert!(t.run_until(&mut e, &cond, u64::MAX, &mut count).unwrap().finished);
    (t.state_bytes().unwrap(), episodes)
}

#[test]
fn td3_and_sac_train_on_planar_box_deterministically_and_resume_to_the_same_bytes() {
    for name in ["td3.toml", "sac.toml"] {
        let config = small(name);
        let (straight, episodes) = train(&config, None);
        assert!(episodes >= 10, "{name}: {episodes} episodes in 1500 steps");
        assert_eq!(train(&config, None).0, straight, "{name}: same seed, same bytes");
        assert_eq!(train(&config, Some(777)).0, straight, "{name}: resumed mid-episode, same bytes");
    }
}

#[test]
fn planar_box_declares_its_box_applies_actions_inside_it_and_refuses_bad_ones() {
    let mut e = env();
    assert_eq!(e.obs_dim(), task::obs::OBS_DIM);
    assert_eq!(e.action_space(), ActionSpace::Box { dim: 2, low: -1.0, high: 1.0 });
    e.reset(1000, &task::Condition::nominal()).unwrap();
    let s = e.step(ActionRef::Vector(&[3.0, -0.5])).unwrap();
    assert!(s.info.action_clipped && s.info.action == [1.0, -0.5], "{:?}", s.info);
    assert!(e.step(ActionRef::Vector(&[f32::NAN, 0.0])).is_err());
    assert!(e.step(ActionRef::Vector(&[0.0])).is_err());
    assert!(e.step(ActionRef::Index(0)).is_err());
}

/// Each learner reads the kind of space it acts in from the environment and refuses the other
/// kind with an error naming it, before anything is trained.
#[test]
fn a_learner_refuses_an_environment_of_the_other_action_kind() {
    let td3 = small("td3.toml");
    let err = ContinuousTrainer::for_env(&td3, &env_of(task::ActionSet::Planar9), 0).unwrap_err();
    assert!(matches!(err, agent::AgentError::ActionSpace { .. }), "{err}");
    assert!(err.to_string().contains("Discrete(9)"), "{err}");
    let dqn = agent::DqnConfig::from_toml_file(root().join("configs/dqn.toml")).unwrap();
    let err = agent::Trainer::for_env(&dqn, &env(), 0).unwrap_err();
    assert!(err.to_string().contains("Box(-1, 1, (2,))"), "{err}");
}
