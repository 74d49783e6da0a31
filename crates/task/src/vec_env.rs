//! N push-v1 environments stepped on a thread pool.
//!
//! Each environment owns its own MuJoCo model and data, so stepping them in parallel shares
//! nothing; results are collected by index, so they do not depend on the number of threads
//! (a test compares 1 and 2 threads bit for bit).

use std::path::Path;

use gym::{ActionRef, Env, Step};
use rayon::prelude::*;

use crate::{ActionSet, Condition, PushEnv, StepInfo, TaskError};

/// A batch of [`PushEnv`]s with its own thread pool.
#[derive(Debug)]
pub struct VecEnv {
    envs: Vec<PushEnv>,
    pool: rayon::ThreadPool,
}

impl VecEnv {
    /// `n` environments on the shipped scene, stepped by `threads` worker threads.
    pub fn new(n: usize, threads: usize, actions: ActionSet) -> Result<Self, TaskError> {
        Self::with_scene(n, threads, actions, &sim::default_scene_path())
    }

    /// `n` environments on the MJCF scene `scene` (each loads its own model), stepped by
    /// `threads` worker threads.
    pub fn with_scene(n: usize, threads: usize, actions: ActionSet, scene: &Path) -> Result<Self, TaskError> {
        let envs = (0..n)
            .map(|_| PushEnv::with_scene(sim::Sim::load(scene)?, actions))
            .collect::<Result<Vec<_>, TaskError>>()?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()
            .expect("building a rayon pool with a fixed thread count does not fail");
        Ok(Self { envs, pool })
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// True when there are no environments.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Resets every environment `i` with `seeds[i]` under `conditions[i]`.
    pub fn reset_all(&mut self, seeds: &[u64], conditions: &[Condition]) -> Result<Vec<Vec<f32>>, TaskError> {
        assert_eq!(seeds.len(), self.envs.len(), "one seed per environment");
        assert_eq!(conditions.len(), self.envs.len(), "one condition per environment");
        let envs = &mut self.envs;
        self.pool.install(|| {
            envs.par_iter_mut()
                .zip(seeds.par_iter().zip(conditions.par_iter()))
                .map(|(env, (seed, cond))| env.reset(*seed, cond))
                .collect()
        })
    }

    /// Resets environment `i` alone.
    pub fn reset_one(&mut self, i: usize, seed: u64, condition: &Condition) -> Result<Vec<f32>, TaskError> {
        self.envs[i].reset(seed, condition)
    }

    /// Steps every environment `i` with `actions[i]` (each an action of the set's space);
    /// results in index order.
    pub fn step_all(&mut self, actions: &[ActionRef<'_>]) -> Vec<Result<Step<StepInfo>, TaskError>> {
        assert_eq!(actions.len(), self.envs.len(), "one action per environment");
        let envs = &mut self.envs;
        self.pool
            .install(|| envs.par_iter_mut().zip(actions.par_iter()).map(|(env, a)| env.step(*a)).collect())
    }

    /// The environments, for inspection.
    pub fn envs(&self) -> &[PushEnv] {
        &self.envs
    }
}
