//! The pipelined collector is exactly the sequential loop with a one-round policy lag.
//!
//! The reference below is a plain single-threaded program written from the definition in
//! `Collector`'s docs, round by round: act with a copy of the online network taken before the
//! previous round's updates (lag 1) or after them (lag 0), then store the round's transitions.
//! The trainer's sequential loop must equal lag 0 and its pipelined loop lag 1, bit for bit
//! (that both learn the chain's Q* is in `convergence.rs`).
mod common;

use agent::qnet::argmax;
use agent::replay::ReplayBuffer;
use agent::seeding::{STREAM_EXPLORE, STREAM_INIT, STREAM_REPLAY, derive_seed, episode_seed, stream_rng};
use agent::{Collector, Dqn, DqnConfig, DqnTrainer, ExplorationConfig, QNetwork, TargetConfig};
use common::Chain;
use gym::Env;
use rand::Rng;

const SEED: u64 = 3;

fn config(collector: Collector) -> DqnConfig {
    DqnConfig {
        total_timesteps: 1500,
        gamma: 0.9,
        lr: 2e-3,
        batch_size: 16,
        hidden: vec![16],
        learning_starts: 50,
        train_freq: 3,
        gradient_steps: 2,
        target: TargetConfig::Hard { period: 40 },
        exploration: ExplorationConfig::epsilon(1.0, 0.1, 0.5),
        collector,
        ..DqnConfig::default()
    }
}

/// The round-by-round reference; returns the final online parameters.
fn reference(config: &DqnConfig, lag: bool) -> Vec<agent::qnet::NamedTensor> {
    let mut env = Chain::new(6, 9);
    let (d, n) = (env.obs_dim(), env.action_space().size());
    let mut dqn = Dqn::new(config, d, n, derive_seed(SEED, STREAM_INIT)).unwrap();
    let mut replay = ReplayBuffer::new(config.buffer_capacity(), d);
    let (mut explore, mut sample) = (stream_rng(SEED, STREAM_EXPLORE), stream_rng(SEED, STREAM_REPLAY));
    let mut acting = dqn.online().clone();
    let (mut t, mut episodes, mut obs, mut pending) = (0u64, 0u64, None::<Vec<f32>>, false);
    let mut q = vec![0.0; n];
    let total = config.total_timesteps;
    let train = |dqn: &mut Dqn<_>, replay: &ReplayBuffer, sample: &mut _| {
        for _ in 0..config.gradient_steps {
            dqn.update(replay, sample);
        }
    };
    while t < total {
        let round_end = ((t / config.train_freq + 1) * config.train_freq).min(total);
        if !lag && pending {
            train(&mut dqn, &replay, &mut sample);
        }
        acting.copy_from(dqn.online());
        if lag && pending {
            train(&mut dqn, &replay, &mut sample);
        }
        let mut staged = Vec::new();
        let mut s = t;
        while s < round_end {
            let o = match obs.take() {
                Some(o) => o,
                None => env.reset(episode_seed(SEED, episodes), &()).unwrap(),
            };
            // Uniform before learning starts; after, uniform with probability ε (the ε draw
            // comes first), else greedy on the acting copy.
            let explores = s < config.learning_starts || explore.random::<f64>() < config.epsilon_at(s);
            let a = if explores {
                explore.random_range(0..n)
            } else {
                acting.forward(&o, 1, &mut q);
                argmax(&q)
            };
            let step = env.step(gym::ActionRef::Index(a)).unwrap();
            s += 1;
            if step.done() {
                episodes += 1;
            } else {
                obs = Some(step.obs.clone());
            }
            staged.push((o, a, step));
        }
        for (o, a, step) in staged {
            replay.push(&o, a, step.reward, &step.obs, step.terminated, step.truncated).unwrap();
            t += 1;
            dqn.after_env_step(t);
        }
        pending =
            t > config.learning_starts && t.is_multiple_of(config.train_freq) && dqn.can_update(&replay);
    }
    if pending {
        train(&mut dqn, &replay, &mut sample);
    }
    dqn.online().parameters()
}

fn trained(config: &DqnConfig, chunks: &[u64]) -> Vec<agent::qnet::NamedTensor> {
    let mut env = Chain::new(6, 9);
    let mut t = DqnTrainer::for_env(config, &env, SEED).unwrap();
    for &k in chunks {
        t.run_until(&mut env, &(), k, |_| {}).unwrap();
        // Through the saved state at every chunk boundary (pending updates included).
        t = DqnTrainer::from_state_bytes(&t.state_bytes().unwrap()).unwrap();
        env = Chain::new(6, 9);
    }
    assert!(t.run_until(&mut env, &(), u64::MAX, |_| {}).unwrap().finished);
    t.dqn().online().parameters()
}

#[test]
fn sequential_is_lag_zero_and_pipelined_is_lag_one_bit_for_bit() {
    let seq = config(Collector::Sequential);
    let pipe = config(Collector::Pipelined);
    let (lag0, lag1) = (reference(&seq, false), reference(&seq, true));
    assert_ne!(lag0, lag1, "the lag changes the trained weights (so the comparison can fail)");
    assert_eq!(trained(&seq, &[]), lag0, "sequential loop");
    assert_eq!(trained(&pipe, &[]), lag1, "pipelined loop");
    // Interrupted and resumed at boundaries that are and are not multiples of train_freq,
    // mid-episode, with an update pending: the same bytes.
    assert_eq!(trained(&pipe, &[100, 301, 302, 900, 1200]), lag1, "pipelined, resumed");
}

/// [`Chain`] whose step info is `(steps into the episode, whether this step ended it)`: what the
/// loop must hand back as each finished episode's `last_info`.
struct Stamped {
    chain: Chain,
    t: u64,
}

impl Env for Stamped {
    type Condition = ();
    type Info = (u64, bool);
    type Error = common::TestEnvError;
    fn obs_dim(&self) -> usize {
        self.chain.obs_dim()
    }
    fn action_space(&self) -> gym::ActionSpace {
        self.chain.action_space()
    }
    fn reset(&mut self, seed: u64, c: &()) -> Result<Vec<f32>, Self::Error> {
        self.t = 0;
        self.chain.reset(seed, c)
    }
    fn step(&mut self, action: gym::ActionRef<'_>) -> Result<gym::Step<(u64, bool)>, Self::Error> {
        let s = self.chain.step(action)?;
        self.t += 1;
        let done = s.done();
        Ok(gym::Step {
            obs: s.obs,
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
            info: (self.t, done),
        })
    }
}

/// Each finished episode carries the info of the step that ended it (no side channel needed to
/// learn how an episode ended), under both collectors, in episode order.
#[test]
fn episode_ends_carry_their_last_steps_info() {
    for collector in [Collector::Sequential, Collector::Pipelined] {
        let cfg = config(collector);
        let mut env = Stamped { chain: Chain::new(6, 9), t: 0 };
        let (d, n) = (env.obs_dim(), env.action_space().size());
        let mut trainer = DqnTrainer::new(&cfg, d, n, SEED).unwrap();
        let mut ends = Vec::new();
        trainer
            .run_until(&mut env, &(), u64::MAX, |ev| {
                if let agent::TrainEvent::EpisodeEnd(ep) = ev {
                    ends.push(ep);
                }
            })
            .unwrap();
        assert!(ends.len() > 20, "{collector:?}: {} episodes", ends.len());
        for (i, ep) in ends.iter().enumerate() {
            assert_eq!(ep.index, i as u64, "{collector:?}");
            assert_eq!(ep.last_info, (ep.length, true), "{collector:?}: episode {i}");
        }
    }
}
