//! Small continuous-action problems implemented as `gym::Env`s over a box for the actor-critic tests.
#![allow(dead_code)]

use agent::AgentError;
use agent::continuous::{check_action, standard_normal};
use gym::{ActionRef, ActionSpace, Env, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The values of a box action of `dim` finite values, else the error naming `what`.
pub fn box_action<'a>(what: &str, action: ActionRef<'a>, dim: usize) -> Result<&'a [f32], AgentError> {
    let values = action.vector().ok_or_else(|| AgentError::ActionSpace {
        expected: "a box action",
        got: format!("{} in {what}", action.describe()),
    })?;
    check_action(what, values, dim)?;
    Ok(values)
}

/// One step: observation `x ~ U(−1, 1)` (from the reset seed), action `a ∈ [−1, 1]` (clipped),
/// reward `−(a − a*(x))²` with the known optimum `a*(x) = 0.5·x − 0.2`, terminated.
#[derive(Debug, Default)]
pub struct Quadratic {
    x: Option<f32>,
}

impl Quadratic {
    pub fn optimum(x: f32) -> f32 {
        0.5 * x - 0.2
    }
}

impl Env for Quadratic {
    type Condition = ();
    type Info = ();
    type Error = AgentError;

    fn obs_dim(&self) -> usize {
        1
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::Box { dim: 1, low: -1.0, high: 1.0 }
    }

    fn reset(&mut self, seed: u64, _: &()) -> Result<Vec<f32>, AgentError> {
        let x = ChaCha8Rng::seed_from_u64(seed).random_range(-1.0f32..1.0);
        self.x = Some(x);
        Ok(vec![x])
    }

    fn step(&mut self, action: ActionRef<'_>) -> Result<Step<()>, AgentError> {
        let action = box_action("Quadratic step", action, 1)?;
        let x = self.x.take().ok_or_else(|| AgentError::Metadata("step after the episode ended".into()))?;
        let a = action[0].clamp(-1.0, 1.0);
        let reward = -f64::from(a - Self::optimum(x)).powi(2);
        Ok(Step { obs: vec![x], reward, terminated: true, truncated: false, info: () })
    }
}

/// Van Hasselt's maximisation-bias setup with a continuous action: from A (obs `[1, 0]`, reward 0)
/// every action (`action_dim` values) leads to B (obs `[0, 1]`), where action `a` pays `−Σ a_j² + N(0, σ²)` (noise drawn from the reset seed) and
/// terminates. With γ = 1 the true values are `Q(B, a) = −Σ a_j²` and `Q(A, ·) = max Q(B, ·) = 0`.
#[derive(Debug)]
pub struct NoisyTwoStep {
    pub sigma: f32,
    pub action_dim: usize,
    at_b: bool,
    done: bool,
    rng: ChaCha8Rng,
}

impl NoisyTwoStep {
    pub const A: [f32; 2] = [1.0, 0.0];
    pub const B: [f32; 2] = [0.0, 1.0];

    /// The true mean reward at B of `action`: `−Σ a_j²` (clipped to the box), best at 0.
    pub fn mean_reward(action: &[f32]) -> f32 {
        -action.iter().map(|a| a.clamp(-1.0, 1.0).powi(2)).sum::<f32>()
    }

    pub fn new(sigma: f32, action_dim: usize) -> Self {
        Self { sigma, action_dim, at_b: false, done: true, rng: ChaCha8Rng::seed_from_u64(0) }
    }
}

impl Env for NoisyTwoStep {
    type Condition = ();
    type Info = ();
    type Error = AgentError;

    fn obs_dim(&self) -> usize {
        2
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::Box { dim: self.action_dim, low: -1.0, high: 1.0 }
    }

    fn reset(&mut self, seed: u64, _: &()) -> Result<Vec<f32>, AgentError> {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.at_b = false;
        self.done = false;
        Ok(Self::A.to_vec())
    }

    fn step(&mut self, action: ActionRef<'_>) -> Result<Step<()>, AgentError> {
        let action = box_action("NoisyTwoStep step", action, self.action_dim)?;
        if self.done {
            return Err(AgentError::Metadata("step after the episode ended".into()));
        }
        if self.at_b {
            self.done = true;
            let reward = f64::from(Self::mean_reward(action) + self.sigma * standard_normal(&mut self.rng));
            Ok(Step { obs: Self::B.to_vec(), reward, terminated: true, truncated: false, info: () })
        } else {
            self.at_b = true;
            Ok(Step { obs: Self::B.to_vec(), reward: 0.0, terminated: false, truncated: false, info: () })
        }
    }
}

/// A 2-D point to steer to a goal: obs `[p, g]` (4 values), action moves `p += 0.2·a`
/// (clipped to the box), reward `−|g − p|`, terminated within 0.1 of the goal, truncated after
/// `time_limit` steps. Start and goal from the reset seed; deterministic given it.
#[derive(Debug)]
pub struct Reach2D {
    pub time_limit: usize,
    p: [f32; 2],
    g: [f32; 2],
    t: usize,
    done: bool,
}

impl Reach2D {
    pub fn new(time_limit: usize) -> Self {
        Self { time_limit, p: [0.0; 2], g: [0.0; 2], t: 0, done: true }
    }

    fn obs(&self) -> Vec<f32> {
        vec![self.p[0], self.p[1], self.g[0], self.g[1]]
    }
}

impl Env for Reach2D {
    type Condition = ();
    type Info = ();
    type Error = AgentError;

    fn obs_dim(&self) -> usize {
        4
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::Box { dim: 2, low: -1.0, high: 1.0 }
    }

    fn reset(&mut self, seed: u64, _: &()) -> Result<Vec<f32>, AgentError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for v in self.p.iter_mut().chain(self.g.iter_mut()) {
            *v = rng.random_range(-1.0..1.0);
        }
        self.t = 0;
        self.done = false;
        Ok(self.obs())
    }

    fn step(&mut self, action: ActionRef<'_>) -> Result<Step<()>, AgentError> {
        let action = box_action("Reach2D step", action, 2)?;
        if self.done {
            return Err(AgentError::Metadata("step after the episode ended".into()));
        }
        for (p, a) in self.p.iter_mut().zip(action) {
            *p = (*p + 0.2 * a.clamp(-1.0, 1.0)).clamp(-1.5, 1.5);
        }
        self.t += 1;
        let dist = ((self.g[0] - self.p[0]).powi(2) + (self.g[1] - self.p[1]).powi(2)).sqrt();
        let terminated = dist < 0.1;
        let truncated = !terminated && self.t >= self.time_limit;
        self.done = terminated || truncated;
        Ok(Step { obs: self.obs(), reward: -f64::from(dist), terminated, truncated, info: () })
    }
}
