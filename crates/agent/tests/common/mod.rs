//! Small MDPs implemented as `gym::Env`s for the agent's integration tests.
#![allow(dead_code)]

use agent::config::{ExplorationKind, HeadKind, ReplayKind, ValueKind};
use agent::{DqnConfig, ExplorationConfig, TargetConfig};
use gym::{ActionRef, Env, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt;

/// Errors of the test environments (misuse only).
#[derive(Debug)]
pub struct TestEnvError(pub String);

impl fmt::Display for TestEnvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for TestEnvError {}

impl From<gym::ActionError> for TestEnvError {
    fn from(e: gym::ActionError) -> Self {
        Self(e.to_string())
    }
}

fn one_hot(i: usize, n: usize) -> Vec<f32> {
    let mut v = vec![0.0; n];
    v[i] = 1.0;
    v
}

/// A deterministic chain: states `0..n`, action 0 = left (floored at 0), 1 = right. Stepping
/// right from state `n − 2` reaches the goal `n − 1`: reward 1, terminated. Every other step
/// rewards 0. Episodes start in a uniformly random non-goal state (from the reset seed) and are
/// truncated after `time_limit` steps. Observations are one-hot of length `n`.
///
/// With discount γ: `Q*(s, right) = γ^(n−2−s)`, `Q*(s, left) = γ · V*(max(s − 1, 0))`,
/// `V*(s) = γ^(n−2−s)`.
#[derive(Debug)]
pub struct Chain {
    pub n: usize,
    pub time_limit: usize,
    state: usize,
    t: usize,
    done: bool,
}

impl Chain {
    pub fn new(n: usize, time_limit: usize) -> Self {
        Self { n, time_limit, state: 0, t: 0, done: true }
    }

    /// Closed-form `Q*(s, a)` for the non-goal states.
    pub fn q_star(&self, s: usize, a: usize, gamma: f64) -> f64 {
        let v = |s: usize| gamma.powi((self.n - 2 - s) as i32);
        if a == 1 { v(s) } else { gamma * v(s.saturating_sub(1)) }
    }

    pub fn obs_of(&self, s: usize) -> Vec<f32> {
        one_hot(s, self.n)
    }
}

impl Env for Chain {
    type Condition = ();
    type Info = ();
    type Error = TestEnvError;

    fn obs_dim(&self) -> usize {
        self.n
    }

    fn action_space(&self) -> gym::ActionSpace {
        gym::ActionSpace::Discrete { n: 2 }
    }

    fn reset(&mut self, seed: u64, _: &()) -> Result<Vec<f32>, TestEnvError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.state = rng.random_range(0..self.n - 1);
        self.t = 0;
        self.done = false;
        Ok(one_hot(self.state, self.n))
    }

    fn step(&mut self, action: ActionRef<'_>) -> Result<Step<()>, TestEnvError> {
        let action = self.action_space().index_of(action)?;
        if self.done {
            return Err(TestEnvError("step after episode end".into()));
        }
        if action > 1 {
            return Err(TestEnvError(format!("action {action}")));
        }
        self.state = if action == 1 { self.state + 1 } else { self.state.saturating_sub(1) };
        self.t += 1;
        let terminated = self.state == self.n - 1;
        let truncated = !terminated && self.t >= self.time_limit;
        self.done = terminated || truncated;
        Ok(Step {
            obs: one_hot(self.state, self.n),
            reward: if terminated { 1.0 } else { 0.0 },
            terminated,
            truncated,
            info: (),
        })
    }
}

/// Van Hasselt's maximisation-bias MDP: state A (`[1, 0]`), any of `n_actions` actions moves to
/// state B (`[0, 1]`) with reward 0; in B every action gives a reward drawn from N(0, σ²)
/// (uniform on ±σ√3, same variance) and terminates. So `Q*(B, ·) = 0` and `Q*(A, ·) = 0`.
#[derive(Debug)]
pub struct MaxBias {
    pub n_actions: usize,
    pub sigma: f64,
    rng: ChaCha8Rng,
    in_b: bool,
    done: bool,
}

impl MaxBias {
    pub fn new(n_actions: usize, sigma: f64) -> Self {
        Self { n_actions, sigma, rng: ChaCha8Rng::seed_from_u64(0), in_b: false, done: true }
    }

    pub const A: [f32; 2] = [1.0, 0.0];
    pub const B: [f32; 2] = [0.0, 1.0];
}

impl Env for MaxBias {
    type Condition = ();
    type Info = ();
    type Error = TestEnvError;

    fn obs_dim(&self) -> usize {
        2
    }

    fn action_space(&self) -> gym::ActionSpace {
        gym::ActionSpace::Discrete { n: self.n_actions }
    }

    fn reset(&mut self, seed: u64, _: &()) -> Result<Vec<f32>, TestEnvError> {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.in_b = false;
        self.done = false;
        Ok(Self::A.to_vec())
    }

    fn step(&mut self, action: ActionRef<'_>) -> Result<Step<()>, TestEnvError> {
        let action = self.action_space().index_of(action)?;
        if self.done || action >= self.n_actions {
            return Err(TestEnvError("invalid step".into()));
        }
        if !self.in_b {
            self.in_b = true;
            return Ok(Step {
                obs: Self::B.to_vec(),
                reward: 0.0,
                terminated: false,
                truncated: false,
                info: (),
            });
        }
        self.done = true;
        let half_width = self.sigma * 3f64.sqrt();
        let reward = self.rng.random_range(-half_width..half_width);
        Ok(Step { obs: Self::B.to_vec(), reward, terminated: true, truncated: false, info: () })
    }
}

/// Tsitsiklis & Van Roy's "w → 2w" pair: a single action; state A has feature 1, state B feature
/// 2 (observations `[1]` and `[2]`); A → B and B → B, reward always 0, truncated after
/// `time_limit` steps. True Q is 0 everywhere; with a shared, generalising approximator the
/// online TD target `γ Q(B)` chases its own estimate.
#[derive(Debug)]
pub struct TwoState {
    pub time_limit: usize,
    t: usize,
    done: bool,
}

impl TwoState {
    pub fn new(time_limit: usize) -> Self {
        Self { time_limit, t: 0, done: true }
    }
}

impl Env for TwoState {
    type Condition = ();
    type Info = ();
    type Error = TestEnvError;

    fn obs_dim(&self) -> usize {
        1
    }

    fn action_space(&self) -> gym::ActionSpace {
        gym::ActionSpace::Discrete { n: 1 }
    }

    fn reset(&mut self, _seed: u64, _: &()) -> Result<Vec<f32>, TestEnvError> {
        self.t = 0;
        self.done = false;
        Ok(vec![1.0])
    }

    fn step(&mut self, action: ActionRef<'_>) -> Result<Step<()>, TestEnvError> {
        let action = self.action_space().index_of(action)?;
        if self.done || action != 0 {
            return Err(TestEnvError("invalid step".into()));
        }
        self.t += 1;
        let truncated = self.t >= self.time_limit;
        self.done = truncated;
        Ok(Step { obs: vec![2.0], reward: 0.0, terminated: false, truncated, info: () })
    }
}

/// `base` with all six of Rainbow's parts: prioritized replay, dueling C51 on [−1, 2] (these
/// MDPs' returns lie in [0, 1]), noisy nets, 3-step double Q.
pub fn rainbow(base: &DqnConfig) -> DqnConfig {
    DqnConfig {
        double_q: true,
        n_step: 3,
        head: HeadKind::Dueling,
        value: ValueKind::C51,
        atoms: Some(11),
        v_min: Some(-1.0),
        v_max: Some(2.0),
        replay: agent::ReplayConfig {
            kind: ReplayKind::Prioritized,
            ..agent::ReplayConfig::uniform(true, 600)
        },
        exploration: ExplorationConfig { kind: ExplorationKind::Noisy, ..ExplorationConfig::default() },
        target: TargetConfig::Hard { period: 150 },
        ..base.clone()
    }
}

/// [`Chain`] seen only through an image: the vector is one constant value, and each frame is a
/// 1 × `n` strip whose pixel at the current state is bright (every channel 200 + the step's
/// parity, so consecutive frames differ), the rest dark; frames stack `frames` deep, oldest
/// first, the reset frame in every slot. A learner that ignores the image cannot tell the
/// states apart.
#[derive(Debug)]
pub struct ImageChain {
    pub chain: Chain,
    pub frames: usize,
    recent: std::collections::VecDeque<Vec<u8>>,
}

impl ImageChain {
    pub fn new(n: usize, time_limit: usize, frames: usize) -> Self {
        Self { chain: Chain::new(n, time_limit), frames, recent: Default::default() }
    }

    pub fn image(&self) -> gym::ImageShape {
        gym::ImageShape { height: 1, width: self.chain.n, frames: self.frames }
    }

    fn frame(&self) -> Vec<u8> {
        let mut f = vec![0u8; 3 * self.chain.n];
        f[3 * self.chain.state..3 * self.chain.state + 3].fill(200 + (self.chain.t % 2) as u8);
        f
    }

    fn observation(&self) -> Vec<f32> {
        let mut obs = vec![0.5];
        for p in 0..self.chain.n {
            for frame in &self.recent {
                obs.extend(frame[3 * p..3 * p + 3].iter().map(|&b| f32::from(b)));
            }
        }
        obs
    }

    /// The stacked observation of a fresh episode in state `s`.
    pub fn obs_of(&mut self, s: usize) -> Vec<f32> {
        self.chain.state = s;
        self.chain.t = 0;
        self.recent = std::iter::repeat_n(self.frame(), self.frames).collect();
        self.observation()
    }
}

impl Env for ImageChain {
    type Condition = ();
    type Info = ();
    type Error = TestEnvError;

    fn obs_dim(&self) -> usize {
        self.obs_layout().len()
    }

    fn obs_layout(&self) -> gym::ObsLayout {
        gym::ObsLayout { vector: 1, image: Some(self.image()) }
    }

    fn action_space(&self) -> gym::ActionSpace {
        gym::ActionSpace::Discrete { n: 2 }
    }

    fn reset(&mut self, seed: u64, c: &()) -> Result<Vec<f32>, TestEnvError> {
        self.chain.reset(seed, c)?;
        self.recent = std::iter::repeat_n(self.frame(), self.frames).collect();
        Ok(self.observation())
    }

    fn step(&mut self, action: ActionRef<'_>) -> Result<Step<()>, TestEnvError> {
        let step = self.chain.step(action)?;
        self.recent.pop_front();
        self.recent.push_back(self.frame());
        Ok(Step { obs: self.observation(), ..step })
    }
}
