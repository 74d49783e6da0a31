//! The update's split phases (`agent::parallel`) give the same bytes whoever runs the parts:
//! no crew (every part on the calling thread, in order), a crew with 1 or 2 helper threads, and
//! the trainer with 0, 1 or 2 dedicated helpers under both collectors (the pipelined collector's
//! own thread helps too). Batch and layer widths are not multiples of the split's 8-row tiles,
//! so uneven and single-row parts occur.
mod common;

use agent::parallel::Crew;
use agent::replay::ReplayBuffer;
use agent::{Collector, Dqn, DqnConfig, DqnTrainer, ExplorationConfig, QNetwork, TargetConfig};
use common::Chain;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn config(collector: Collector, target: TargetConfig, double_q: bool) -> DqnConfig {
    DqnConfig {
        total_timesteps: 1200,
        gamma: 0.9,
        lr: 1e-3,
        batch_size: 42,
        hidden: vec![40, 9],
        learning_starts: 100,
        train_freq: 3,
        gradient_steps: 2,
        max_grad_norm: 0.5, // small, so the clip's scaling runs
        double_q,
        target,
        exploration: ExplorationConfig::epsilon(1.0, 0.1, 0.5),
        collector,
        ..DqnConfig::default()
    }
}

/// Everything an update leaves behind, as bytes: parameters and Adam moments of the online net,
/// the target's parameters, and each update's statistics and TD errors.
#[derive(Debug, PartialEq)]
struct Trace {
    params: Vec<agent::qnet::NamedTensor>,
    target: Vec<agent::qnet::NamedTensor>,
    moments: Vec<agent::qnet::NamedTensor>,
    per_update: Vec<(u32, u32, u32, Vec<u32>)>,
}

/// 150 updates of a learner on a fixed replay, with `helpers` helper threads (`None`: no crew).
/// Returns the trace and how many parts the helpers ran.
fn updates(config: &DqnConfig, helpers: Option<usize>) -> (Trace, u64) {
    let (d, n) = (7, 5);
    let mut dqn = Dqn::new(config, d, n, 17).unwrap();
    let mut replay = ReplayBuffer::new(500, d);
    let mut data = ChaCha8Rng::seed_from_u64(4);
    // Random episodes (each next observation is the following step's observation).
    let draw = |data: &mut ChaCha8Rng| -> Vec<f32> { (0..d).map(|_| data.random_range(-1.0..1.0)).collect() };
    let mut obs = draw(&mut data);
    for _ in 0..400 {
        let next = draw(&mut data);
        let terminated = data.random_bool(0.1);
        replay
            .push(&obs, data.random_range(0..n), data.random_range(-1.0..1.0), &next, terminated, false)
            .unwrap();
        obs = if terminated { draw(&mut data) } else { next };
    }
    let mut sample = ChaCha8Rng::seed_from_u64(9);
    let mut per_update = Vec::new();
    let mut run = |dqn: &mut Dqn| {
        for _ in 0..150 {
            let s = dqn.update(&replay, &mut sample);
            let td = dqn.last_td_errors().iter().map(|x| x.to_bits()).collect();
            per_update.push((s.loss.to_bits(), s.mean_q.to_bits(), s.grad_norm.to_bits(), td));
        }
    };
    let crew = Crew::new();
    match helpers {
        None => run(&mut dqn),
        Some(k) => std::thread::scope(|scope| {
            let _release = crew.release_on_drop();
            for _ in 0..k {
                scope.spawn(|| crew.help());
            }
            crew.lead(|| run(&mut dqn));
        }),
    }
    let trace = Trace {
        params: dqn.online().parameters(),
        target: dqn.target().map(QNetwork::parameters).unwrap_or_default(),
        moments: dqn.online().optimizer_state().1,
        per_update,
    };
    (trace, crew.parts_helped())
}

#[test]
fn an_update_split_across_threads_is_bit_identical() {
    for (target, double_q) in
        [(TargetConfig::Hard { period: 50 }, false), (TargetConfig::Polyak { tau: 0.05 }, true)]
    {
        let config = config(Collector::Sequential, target.clone(), double_q);
        let (alone, _) = updates(&config, None);
        for helpers in [1, 2] {
            // Repeated until the helpers did take parts (on a loaded machine they may not be
            // scheduled in time): every repetition must match.
            let mut helped = 0;
            for _ in 0..50 {
                let (shared, parts) = updates(&config, Some(helpers));
                assert!(
                    shared == alone,
                    "{helpers} helper(s) changed the update ({target:?}, double_q {double_q})"
                );
                helped += parts;
                if helped > 100 {
                    break;
                }
            }
            // Any part a helper took ran on another thread and was compared above; how many it
            // gets depends on scheduling (a loaded CI machine gave 39 in 50 repetitions), so
            // only "at least one" is asserted.
            assert!(
                helped > 0,
                "{helpers} helper(s) took no part in 50 repetitions: the test proved nothing"
            );
        }
        // The trace can tell runs apart: another learning rate changes it.
        let other = DqnConfig { lr: 2e-3, ..config.clone() };
        assert!(updates(&other, None).0 != alone);
    }
}

fn trained_state(config: &DqnConfig, helpers: usize) -> Vec<u8> {
    let mut env = Chain::new(6, 9);
    let mut t = DqnTrainer::for_env(config, &env, 5).unwrap();
    t.set_update_helpers(helpers);
    // In chunks, as the CLI runs it (each call leads its own crew).
    for limit in [333, 800, u64::MAX] {
        t.run_until(&mut env, &(), limit, |_| {}).unwrap();
    }
    t.state_bytes().unwrap()
}

#[test]
fn trainer_bytes_do_not_depend_on_update_helpers() {
    // Hard target, plain max: the paired forward (and the collector helping with it first);
    // Polyak and double Q: the unpaired one.
    for (target, double_q) in
        [(TargetConfig::Hard { period: 50 }, false), (TargetConfig::Polyak { tau: 0.05 }, true)]
    {
        for collector in [Collector::Sequential, Collector::Pipelined] {
            let config = config(collector, target.clone(), double_q);
            let want = trained_state(&config, 0);
            for helpers in [1, 2] {
                assert!(
                    trained_state(&config, helpers) == want,
                    "{collector:?} {target:?} with {helpers} helper(s)"
                );
            }
        }
    }
}

/// Rainbow's parts (noisy nets' per-step noise, prioritized sampling, dueling C51) on 1, 2 and
/// 3 threads: the same trainer bytes, with either collector.
#[test]
fn rainbow_bytes_do_not_depend_on_the_thread_count() {
    for collector in [Collector::Sequential, Collector::Pipelined] {
        let config = common::rainbow(&config(collector, TargetConfig::Hard { period: 50 }, true));
        let want = trained_state(&config, 0);
        for helpers in [1, 2] {
            assert!(
                trained_state(&config, helpers) == want,
                "rainbow {collector:?} with {helpers} helper(s)"
            );
        }
        let other = DqnConfig {
            exploration: ExplorationConfig { sigma0: 0.4, ..config.exploration.clone() },
            ..config
        };
        assert!(trained_state(&other, 0) != want, "σ₀ reaches the trained bytes");
    }
}

/// A chain that fails (an error, or a panic) at its `fail_at`-th step.
struct Failing {
    chain: Chain,
    steps: u64,
    fail_at: u64,
    panic: bool,
}

impl gym::Env for Failing {
    type Condition = ();
    type Info = ();
    type Error = common::TestEnvError;

    fn obs_dim(&self) -> usize {
        self.chain.obs_dim()
    }

    fn action_space(&self) -> gym::ActionSpace {
        self.chain.action_space()
    }

    fn reset(&mut self, seed: u64, c: &()) -> Result<Vec<f32>, Self::Error> {
        self.chain.reset(seed, c)
    }

    fn step(&mut self, action: gym::ActionRef<'_>) -> Result<gym::Step<()>, Self::Error> {
        self.steps += 1;
        if self.steps == self.fail_at {
            assert!(!self.panic, "the environment panics at step {}", self.steps);
            return Err(common::TestEnvError(format!("fails at step {}", self.steps)));
        }
        self.chain.step(action)
    }
}

/// The pipelined collector's failures reach the caller (with helpers running), not a hang: an
/// environment error as the typed error, a panic as a panic.
#[test]
fn collector_failures_reach_the_caller() {
    let config = config(Collector::Pipelined, TargetConfig::Hard { period: 50 }, false);
    for panic in [false, true] {
        let mut env = Failing { chain: Chain::new(6, 9), steps: 0, fail_at: 700, panic };
        let mut t = DqnTrainer::for_env(&config, &env, 5).unwrap();
        t.set_update_helpers(1);
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            t.run_until(&mut env, &(), u64::MAX, |_| {}).map(|p| p.env_steps)
        }));
        match outcome {
            Ok(Err(agent::AgentError::Env(e))) if !panic => {
                assert!(e.to_string().contains("step 700"), "{e}")
            }
            Err(payload) if panic => {
                let message = payload.downcast_ref::<String>().cloned().unwrap_or_default();
                assert!(message.contains("panics at step 700"), "{message}");
            }
            other => panic!("panic {panic}: {other:?}"),
        }
    }
}
