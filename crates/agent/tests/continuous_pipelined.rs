//! The actor-critics on the one loop's pipelined collector and training conditions.
//!
//! The reference is a plain single-threaded program written from `Collector`'s definition, as
//! for DQN (`pipelined.rs`): each round acts with a copy of the learner taken before the
//! previous round's updates (lag 1) or after them (lag 0). The sequential loop must equal lag 0
//! and the pipelined loop lag 1, bit for bit, also when interrupted, saved and resumed.
mod continuous_common;

use agent::conditions::ConditionSchedule;
use agent::continuous::checkpoint::checkpoint_bytes;
use agent::continuous::{ActorCritic, Algorithm, ContinuousConfig, ContinuousReplay, ContinuousTrainer};
use agent::seeding::{STREAM_EXPLORE, STREAM_INIT, STREAM_REPLAY, derive_seed, episode_seed, stream_rng};
use agent::{AgentError, Collector, TrainEvent};
use continuous_common::Reach2D;
use gym::Env;
use rand::Rng;

const SEED: u64 = 3;

fn config(algorithm: Algorithm, collector: Collector) -> ContinuousConfig {
    let mut c = ContinuousConfig::new(algorithm);
    c.total_timesteps = 900;
    c.batch_size = 16;
    c.actor_hidden = vec![16];
    c.critic_hidden = vec![16];
    c.learning_starts = 100;
    c.train_freq = 3;
    c.gradient_steps = 2;
    c.replay.capacity = 400;
    c.collector = collector;
    c
}

/// The round-by-round reference; returns the final checkpoint.
fn reference(config: &ContinuousConfig, lag: bool) -> Vec<u8> {
    let mut env = Reach2D::new(9);
    let (d, k) = (env.obs_dim(), env.action_space().size());
    let mut learner = ActorCritic::new(config, d, k, derive_seed(SEED, STREAM_INIT)).unwrap();
    let mut replay = ContinuousReplay::new(config.replay.capacity, d, k);
    let (mut explore, mut sample) = (stream_rng(SEED, STREAM_EXPLORE), stream_rng(SEED, STREAM_REPLAY));
    let (mut t, mut episodes, mut obs, mut pending) = (0u64, 0u64, None::<Vec<f32>>, false);
    let total = config.total_timesteps;
    let train = |learner: &mut ActorCritic, replay: &ContinuousReplay, sample: &mut _| {
        for _ in 0..config.gradient_steps {
            learner.update(replay, sample);
        }
    };
    while t < total {
        let round_end = ((t / config.train_freq + 1) * config.train_freq).min(total);
        if !lag && pending {
            train(&mut learner, &replay, &mut sample);
        }
        let mut acting = learner.clone();
        if lag && pending {
            train(&mut learner, &replay, &mut sample);
        }
        let mut staged = Vec::new();
        let mut s = t;
        while s < round_end {
            let o = match obs.take() {
                Some(o) => o,
                None => env.reset(episode_seed(SEED, episodes), &()).unwrap(),
            };
            let mut a = vec![0.0; k];
            if s < config.learning_starts {
                a.iter_mut().for_each(|x| *x = explore.random_range(-1.0f32..=1.0));
            } else {
                acting.explore_action(&o, &mut explore, &mut a).unwrap();
            }
            let step = env.step(gym::ActionRef::Vector(&a)).unwrap();
            s += 1;
            if step.done() {
                episodes += 1;
            } else {
                obs = Some(step.obs.clone());
            }
            staged.push((o, a, step));
        }
        for (o, a, step) in staged {
            replay.push(&o, &a, step.reward, &step.obs, step.terminated, step.truncated).unwrap();
            t += 1;
        }
        pending =
            t > config.learning_starts && t.is_multiple_of(config.train_freq) && learner.can_update(&replay);
    }
    if pending {
        train(&mut learner, &replay, &mut sample);
    }
    checkpoint_bytes(&learner).unwrap()
}

/// The trainer, through its saved state at every chunk boundary; `helpers` update helpers.
fn trained(config: &ContinuousConfig, chunks: &[u64], helpers: usize) -> Vec<u8> {
    let mut env = Reach2D::new(9);
    let mut t = ContinuousTrainer::for_env(config, &env, SEED).unwrap();
    t.set_update_helpers(helpers);
    for &k in chunks {
        t.run_until(&mut env, &(), k, |_| {}).unwrap();
        t = ContinuousTrainer::from_state_bytes(&t.state_bytes().unwrap()).unwrap();
        t.set_update_helpers(helpers);
        env = Reach2D::new(9);
    }
    assert!(t.run_until(&mut env, &(), u64::MAX, |_| {}).unwrap().finished);
    t.checkpoint_bytes().unwrap()
}

#[test]
fn sequential_is_lag_zero_and_pipelined_is_lag_one_bit_for_bit() {
    for algorithm in [Algorithm::Ddpg, Algorithm::Td3, Algorithm::Sac] {
        let seq = config(algorithm, Collector::Sequential);
        let pipe = config(algorithm, Collector::Pipelined);
        // Checkpoints hold the config: each reference is built with its loop's config.
        let (lag0, lag1) = (reference(&seq, false), reference(&pipe, true));
        assert!(lag0 != reference(&seq, true), "{algorithm:?}: the lag changes the trained weights");
        assert!(trained(&seq, &[], 0) == lag0, "{algorithm:?}: sequential loop");
        assert!(trained(&pipe, &[], 0) == lag1, "{algorithm:?}: pipelined loop");
        // Interrupted and resumed on round ends (multiples of train_freq: a chunk that ends
        // inside a round syncs the acting copy again when the next starts, as DQN's does), mid-
        // episode, with an update pending; and with a helper thread: the same bytes.
        assert!(trained(&pipe, &[99, 300, 702], 0) == lag1, "{algorithm:?}: pipelined, resumed");
        assert!(trained(&pipe, &[], 1) == lag1, "{algorithm:?}: pipelined, one helper");
    }
}

/// Episode `i` under condition `i % 3` (tag `i % 3`); the env ignores it.
struct ByIndex;

impl ConditionSchedule<()> for ByIndex {
    fn episode_condition(&self, episode: u64) -> Result<((), u32), AgentError> {
        Ok(((), (episode % 3) as u32))
    }
}

#[test]
fn training_conditions_tag_episodes_and_replay_rows() {
    for collector in [Collector::Sequential, Collector::Pipelined] {
        let c = config(Algorithm::Td3, collector);
        let mut env = Reach2D::new(9);
        let mut t = ContinuousTrainer::for_env(&c, &env, SEED).unwrap();
        let mut ends = Vec::new();
        t.run_until_scheduled(&mut env, &ByIndex, u64::MAX, |ev| {
            if let TrainEvent::EpisodeEnd(e) = ev {
                ends.push((e.index, e.condition));
            }
        })
        .unwrap();
        assert!(ends.len() > 50 && ends.iter().all(|&(i, c)| c == (i % 3) as u32), "{collector:?}");
        let r = t.replay().inner();
        for i in 0..r.len() {
            let [episode, _, condition] = r.tag(i);
            assert_eq!(condition, episode % 3, "{collector:?}: row {i}");
        }
    }
}
