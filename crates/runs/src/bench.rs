//! The measurements behind `pushbench bench`, returning data (the front end prints it): the
//! physics floor (20 raw `mj_step` per action replaying recorded random-policy episodes), the
//! environment's step and `VecEnv` throughput against it, the training loop's env steps/s, and
//! a config's floor parts (physics + one update) for `bench train`.
//!
//! Why here: a measurement is a result like any other, and a second front end (a notebook, a
//! CI speed check) must get the same numbers without parsing a table. Nothing here asserts a
//! time; the ratios are made by whoever prints them, from figures of one run.

use crate::AgentConfigExt;
use std::time::Instant;

use gym::{ActionRef, Env, Policy};
use task::{ActionSet, Condition, PushEnv, RandomPolicy, Start, VecEnv};

use crate::{AgentConfig, RunsError};

/// The median of `v` (the upper one of an even count); `v` must not be empty.
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One recorded episode: its start, its action ids (discrete sets) and the position target
/// after each action.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedEpisode {
    /// The initial state.
    pub start: Start,
    /// Action ids (empty for `planar-box`).
    pub actions: Vec<usize>,
    /// The gripper's position target after each action.
    pub targets: Vec<[f64; 3]>,
}

/// `total` actions of uniformly random episodes on `set` (`planar-box` episodes keep no action
/// ids), recorded for a physics replay.
pub fn record_random_episodes(set: ActionSet, total: usize) -> Result<Vec<RecordedEpisode>, RunsError> {
    let mut env = PushEnv::with_scene(sim::Sim::load_default()?, set)?;
    let mut policy = RandomPolicy::new(set);
    let cond = Condition::nominal();
    let mut episodes = Vec::new();
    let (mut n, mut seed) = (0, 0u64);
    while n < total {
        let start = PushEnv::draw_start(seed, &cond);
        let mut o = env.reset_to(&start, &cond, seed)?;
        let mut ep = RecordedEpisode { start, actions: vec![], targets: vec![] };
        policy.reset(seed);
        while n < total {
            let a = policy
                .act(&o)
                .map_err(|message| eval::EvalError::Policy { episodes: format!("seed {seed}"), message })?;
            ep.actions.extend(a.index());
            let s = env.step(a.as_ref())?;
            ep.targets.push(env.sim().gripper_target());
            n += 1;
            let done = s.done();
            o = s.obs;
            if done {
                break;
            }
        }
        episodes.push(ep);
        seed += 1;
    }
    Ok(episodes)
}

/// Mean seconds of 20 raw `mj_step` per action, replaying `episodes` (their starts and
/// position targets, `total` actions) on a bare model: the physics floor.
pub fn raw_physics_seconds(episodes: &[RecordedEpisode], total: usize) -> Result<f64, RunsError> {
    let mut sim = sim::Sim::load_default()?;
    let t = Instant::now();
    for ep in episodes {
        sim.set_initial_state(&ep.start);
        for target in &ep.targets {
            sim.set_gripper_target(*target);
            sim.step_raw(sim::PHYSICS_STEPS_PER_ACTION);
        }
    }
    Ok(t.elapsed().as_secs_f64() / total as f64)
}

/// What `bench env` measured (medians over the passes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvRates {
    /// Seconds of 20 raw `mj_step` per action (the floor).
    pub raw_s: f64,
    /// Seconds of one `PushEnv::step` on the same episodes.
    pub env_s: f64,
    /// `VecEnv` env steps/s on one thread.
    pub vec_one: f64,
    /// `VecEnv` env steps/s on two threads.
    pub vec_two: f64,
    /// The machine's own 2-core ceiling: raw physics on 2 independent threads ÷ on 1.
    pub ceiling: f64,
}

/// What `bench pixels` measured (medians over the passes), per action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelRates {
    /// Seconds of 20 raw `mj_step` (the physics of one action).
    pub physics_s: f64,
    /// Seconds of one pixel observation: a frame rendered through the actual camera and stacked.
    pub observe_s: f64,
}

/// `total` actions of random planar-9 episodes, `repeats` passes: their raw physics, and the
/// pixel observation of every state they pass through at `config`'s size and depth (each
/// episode's frames rendered once per action, as a pixel agent observes them; the stepping is
/// not timed).
pub fn pixel_rates(
    config: task::pixels::PixelConfig,
    total: usize,
    repeats: usize,
) -> Result<PixelRates, RunsError> {
    let episodes = record_random_episodes(ActionSet::Planar9, total)?;
    let cond = Condition::nominal();
    let mut env = PushEnv::new()?;
    let mut observer = task::pixels::PixelObserver::new(&env, config)?;
    let (mut physics, mut observe) = (Vec::new(), Vec::new());
    for _ in 0..repeats {
        physics.push(raw_physics_seconds(&episodes, total)?);
        let mut spent = 0.0;
        for (seed, ep) in episodes.iter().enumerate() {
            env.reset_to(&ep.start, &cond, seed as u64)?;
            observer.reset(&mut env)?;
            for &a in &ep.actions {
                env.step(ActionRef::Index(a))?;
                let t = Instant::now();
                std::hint::black_box(observer.observe(&mut env)?);
                spent += t.elapsed().as_secs_f64();
            }
        }
        observe.push(spent / total as f64);
    }
    Ok(PixelRates { physics_s: median(physics), observe_s: median(observe) })
}

/// `total` actions of random planar-9 episodes, `repeats` passes each: raw physics against the
/// env's step replaying exactly the same targets and resets, `VecEnv` of `n_envs` on 1 and 2
/// threads, and raw physics on 1 and 2 independent threads.
pub fn env_rates(total: usize, repeats: usize, n_envs: usize) -> Result<EnvRates, RunsError> {
    let episodes = record_random_episodes(ActionSet::Planar9, total)?;
    let cond = Condition::nominal();
    let mut env = PushEnv::new()?;
    let (mut raw, mut wrapped) = (Vec::new(), Vec::new());
    for _ in 0..repeats {
        raw.push(raw_physics_seconds(&episodes, total)?);
        let t = Instant::now();
        for (seed, ep) in episodes.iter().enumerate() {
            env.reset_to(&ep.start, &cond, seed as u64)?;
            for &a in &ep.actions {
                std::hint::black_box(env.step(ActionRef::Index(a))?);
            }
        }
        wrapped.push(t.elapsed().as_secs_f64() / total as f64);
    }
    let (raw, wrapped) = (median(raw), median(wrapped));

    let vec_throughput = |threads: usize| -> Result<f64, RunsError> {
        let mut v = VecEnv::new(n_envs, threads, ActionSet::Planar9)?;
        let conds = vec![cond.clone(); n_envs];
        let mut seeds: Vec<u64> = (0..n_envs as u64).collect();
        v.reset_all(&seeds, &conds)?;
        let mut policies: Vec<RandomPolicy> =
            (0..n_envs).map(|_| RandomPolicy::new(ActionSet::Planar9)).collect();
        for (p, s) in policies.iter_mut().zip(&seeds) {
            p.reset(*s);
        }
        let mut obs = vec![vec![0.0f32; task::obs::OBS_DIM]; n_envs];
        let rounds = (total / n_envs).max(1);
        let mut samples = Vec::new();
        for _ in 0..repeats {
            let t = Instant::now();
            for _ in 0..rounds {
                let acts = policies
                    .iter_mut()
                    .zip(&obs)
                    .map(|(p, o)| p.act(o))
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|message| eval::EvalError::Policy { episodes: "vec env".into(), message })?;
                let acts: Vec<ActionRef<'_>> = acts.iter().map(gym::Action::as_ref).collect();
                for (i, s) in v.step_all(&acts).into_iter().enumerate() {
                    let s = s?;
                    if s.done() {
                        seeds[i] += n_envs as u64;
                        obs[i] = v.reset_one(i, seeds[i], &cond)?;
                        policies[i].reset(seeds[i]);
                    } else {
                        obs[i] = s.obs;
                    }
                }
            }
            samples.push((rounds * n_envs) as f64 / t.elapsed().as_secs_f64());
        }
        Ok(median(samples))
    };
    let one = vec_throughput(1)?;
    let two = vec_throughput(2)?;
    // The machine's own 2-core ceiling, measured now: raw physics on 1 vs 2 independent threads.
    let raw_rate = |threads: usize| -> Result<f64, RunsError> {
        let per = (total / threads).max(1);
        let mut samples = Vec::new();
        for _ in 0..repeats {
            let t = Instant::now();
            std::thread::scope(|s| -> Result<(), RunsError> {
                let handles: Vec<_> = (0..threads)
                    .map(|k| {
                        s.spawn(move || -> Result<(), RunsError> {
                            let mut sim = sim::Sim::load_default()?;
                            sim.set_initial_state(&PushEnv::draw_start(k as u64, &Condition::nominal()));
                            for i in 0..per {
                                let x = 0.1 * ((i % 20) as f64 / 10.0 - 1.0);
                                sim.set_gripper_target([x, -0.15, 0.025]);
                                sim.step_raw(sim::PHYSICS_STEPS_PER_ACTION);
                            }
                            Ok(())
                        })
                    })
                    .collect();
                for h in handles {
                    h.join().expect("bench thread")?;
                }
                Ok(())
            })?;
            samples.push((per * threads) as f64 / t.elapsed().as_secs_f64());
        }
        Ok(median(samples))
    };
    let ceiling = raw_rate(2)? / raw_rate(1)?;
    Ok(EnvRates { raw_s: raw, env_s: wrapped, vec_one: one, vec_two: two, ceiling })
}

/// The trainer's env steps/s on push-v1 (nominal, seed 0) for `config` run for
/// `total_steps(config)` env steps (also the ε schedule's horizon), timed after
/// `learning_starts + 500` warm-up steps (updates running by then), with the product threads
/// this process was given; `train_freq` replaces the config's. Returns the config as run and
/// the rate.
pub fn training_sps(
    config: &std::path::Path,
    train_freq: Option<u64>,
    total_steps: impl Fn(&agent::DqnConfig) -> u64,
) -> Result<(agent::DqnConfig, f64), RunsError> {
    let mut cfg = agent::DqnConfig::from_toml_file(config)?;
    if let Some(f) = train_freq {
        cfg.train_freq = f;
    }
    let warm = cfg.learning_starts + 500;
    cfg.total_timesteps = total_steps(&cfg).max(warm + 1000);
    // A pixel config trains on the pixel environment, as `pushbench train` does.
    let mut env: Box<crate::train::DynTaskEnv> = match crate::pixel_config(cfg.pixel_settings()) {
        None => Box::new(PushEnv::new()?),
        Some(pixels) => Box::new(task::pixels::PixelPushEnv::new(PushEnv::new()?, pixels)?),
    };
    let mut trainer = agent::DqnTrainer::new(
        &cfg,
        crate::observed_obs_dim(cfg.pixel_settings()),
        ActionSet::Planar9.len(),
        0,
    )?;
    trainer.run_until(&mut env, &Condition::nominal(), warm, |_| {})?;
    let t = Instant::now();
    trainer.run_until(&mut env, &Condition::nominal(), cfg.total_timesteps, |_| {})?;
    let sps = (cfg.total_timesteps - warm) as f64 / t.elapsed().as_secs_f64();
    Ok((cfg, sps))
}

/// What one `bench floor` process measured.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct Floor {
    /// Product threads of the process (1 when `bench train` runs it).
    pub gemm_threads: usize,
    /// µs of 20 raw `mj_step` per action.
    pub physics_us: f64,
    /// µs of one update of the config's learner.
    pub update_us: f64,
}

/// The physics of random episodes on the config's action set (DQN: planar-9; DDPG/TD3/SAC:
/// planar-box) and one update of the config's learner (actor-critics: the mean over whole
/// policy-delay cycles), in this process.
pub fn measure_floor(
    config: &std::path::Path,
    iters: usize,
    physics_actions: usize,
) -> Result<Floor, RunsError> {
    let config = AgentConfig::from_toml_file(config)?;
    let set = config.natural_action_set();
    let action_size = if set.is_continuous() { task::BOX_DIM } else { set.len() };
    let update_us = config.time_update_us(task::obs::OBS_DIM, action_size, iters)?;
    let episodes = record_random_episodes(set, physics_actions)?;
    let physics_us = raw_physics_seconds(&episodes, physics_actions)? * 1e6;
    Ok(Floor { gemm_threads: crate::gemm_threads::in_effect(), physics_us, update_us })
}

/// `ContinuousTrainer`'s env steps/s on push-v1 (nominal, `planar-box`, seed 0)
/// over `steps` env steps timed after `learning_starts + 500` warm-up steps (updates running by
/// then), with the product threads this process was given: the loop `pushbench train` drives
/// for an actor-critic config, without its periodic evaluations and logs (as for DQN).
pub fn continuous_training_sps(
    cfg: &agent::continuous::ContinuousConfig,
    steps: u64,
) -> Result<f64, RunsError> {
    let mut cfg = cfg.clone();
    let warm = cfg.learning_starts + 500;
    cfg.total_timesteps = warm + steps;
    let mut env = PushEnv::with_scene(sim::Sim::load_default()?, ActionSet::PlanarBox)?;
    let mut trainer = agent::continuous::ContinuousTrainer::new(&cfg, task::obs::OBS_DIM, task::BOX_DIM, 0)?;
    trainer.run_until(&mut env, &Condition::nominal(), warm, |_| {})?;
    let t = Instant::now();
    trainer.run_until(&mut env, &Condition::nominal(), cfg.total_timesteps, |_| {})?;
    Ok(steps as f64 / t.elapsed().as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The recordings replay what was played (every action's target, episodes ending where the
    /// env ended them), and every measurement returns finite positive figures; no time is
    /// asserted.
    #[test]
    fn measurements_return_data_from_real_episodes() {
        for set in [ActionSet::Planar9, ActionSet::PlanarBox] {
            let eps = record_random_episodes(set, 250).unwrap();
            assert_eq!(eps.iter().map(|e| e.targets.len()).sum::<usize>(), 250, "{set:?}");
            assert!(eps.len() >= 2, "random episodes of 100 actions end: {}", eps.len());
            let ids: usize = eps.iter().map(|e| e.actions.len()).sum();
            assert_eq!(ids, if set.is_continuous() { 0 } else { 250 });
            assert!(raw_physics_seconds(&eps, 250).unwrap() > 0.0);
        }
        let r = env_rates(200, 1, 2).unwrap();
        for x in [r.raw_s, r.env_s, r.vec_one, r.vec_two, r.ceiling] {
            assert!(x.is_finite() && x > 0.0, "{r:?}");
        }
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let f = measure_floor(&root.join("tests/fixtures/tiny-dqn.toml"), 3, 100).unwrap();
        assert!(f.physics_us > 0.0 && f.update_us > 0.0 && f.gemm_threads >= 1, "{f:?}");
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
    }
}
