//! `pushbench.load_policy`: a pushbench checkpoint (DQN, or DDPG/TD3/SAC) as a Python policy,
//! through the same Rust code as `pushbench eval` (no torch).
//!
//! Why: a published table's checkpoints (`results/*/runs/VARIANT/seed-N`) should be usable from
//! Python as they are: on a panel of one's own with `pushbench.evaluate`, or in one's own loop.
//! The file is verified against its sidecar's sha256 (`rundir::load_checkpoint`) before any
//! weight is read; the actions are the greedy policy `pushbench eval` plays
//! (`agent::checkpoint::load_greedy_policy`, same tie rule; an actor-critic's deterministic
//! actor, SAC's mean action), the Q-values its online network's (an actor-critic's: each online
//! critic's `Q_i(s, a)` of the action returned).

use std::path::PathBuf;

use eval::ValueModel;
use gym::Policy;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::errors::guarded;

/// What a checkpoint acts with.
enum Acting {
    /// DQN: the greedy policy and the online network's Q.
    Dqn { greedy: Box<agent::GreedyPolicy>, values: Box<runs::DqnValues> },
    /// DDPG/TD3/SAC: the deterministic actor and its learner's online critics.
    ActorCritic(Box<agent::continuous::CheckpointActor>),
}

/// A verified checkpoint. DQN: `__call__(obs (n, 21) float32) -> (actions (n,) int64, q (n,
/// A))`; an actor-critic: `-> (actions (n, action_dim) float32, critic_q (n, critics))`.
#[pyclass(name = "NativeCheckpoint", module = "pushbench._native")]
pub(crate) struct NativeCheckpoint {
    acting: Acting,
    #[pyo3(get)]
    path: PathBuf,
    #[pyo3(get)]
    sha256: String,
    #[pyo3(get)]
    step: u64,
    #[pyo3(get)]
    seed: u64,
    #[pyo3(get)]
    action_set: String,
    #[pyo3(get)]
    gamma: f64,
    /// DQN: the number of actions; an actor-critic: the action vector's length.
    #[pyo3(get)]
    n_actions: usize,
    /// `dqn`, `ddpg`, `td3` or `sac`.
    #[pyo3(get)]
    algorithm: String,
    /// What the policy observes: `state` or `pixels`.
    #[pyo3(get)]
    obs_mode: String,
    /// Values of one observation row: the state's, or the proprioception's then the frames'.
    #[pyo3(get)]
    obs_dim: usize,
    /// A pixel policy's frames: (width, height, frames stacked); `None` for a state policy.
    #[pyo3(get)]
    pixels: Option<(usize, usize, usize)>,
}

fn bad(path: &std::path::Path, e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("checkpoint {}: {e}", path.display()))
}

#[pymethods]
impl NativeCheckpoint {
    #[new]
    fn new(path: PathBuf) -> PyResult<Self> {
        guarded("load_policy", || {
            let ck =
                rundir::load_checkpoint(&path).map_err(|e| PyValueError::new_err(runs::error_chain(&e)))?;
            let learner =
                runs::AgentConfig::from_toml_str(&ck.meta.config_toml).map_err(|e| bad(&ck.path, e))?;
            let pixel_settings = learner.pixel_settings();
            let obs_mode = if pixel_settings.is_some() { "pixels" } else { "state" }.to_string();
            let pixels = pixel_settings.as_ref().map(|p| (p.width, p.height, p.frames));
            let obs_dim = runs::observed_obs_dim(pixel_settings);
            // What the values are: Q-values of a discrete learner's network, or an actor-critic's
            // critics; the learner's own name and γ come from its config.
            let (acting, n_actions) = match learner.action_space() {
                runs::ActionSpaceKind::Box => {
                    let policy =
                        agent::continuous::load_checkpoint_actor(&ck.bytes).map_err(|e| bad(&ck.path, e))?;
                    (Acting::ActorCritic(Box::new(policy)), task::BOX_DIM)
                }
                runs::ActionSpaceKind::Discrete => {
                    let greedy =
                        agent::checkpoint::load_greedy_policy(&ck.bytes).map_err(|e| bad(&ck.path, e))?;
                    let values = runs::DqnValues::from_bytes(&ck.bytes).map_err(|e| bad(&ck.path, e))?;
                    let n = agent::checkpoint::checkpoint_info(&ck.bytes)
                        .map_err(|e| bad(&ck.path, e))?
                        .n_actions;
                    (Acting::Dqn { greedy: Box::new(greedy), values: Box::new(values) }, n)
                }
            };
            let (gamma, algorithm) = (learner.gamma(), learner.algorithm().to_string());
            Ok(Self {
                acting,
                gamma,
                algorithm,
                sha256: ck.meta.sha256,
                step: ck.meta.step,
                seed: ck.meta.seed,
                action_set: ck.meta.action_set,
                path: ck.path,
                n_actions,
                obs_mode,
                obs_dim,
                pixels,
            })
        })
    }

    /// Greedy actions and their values for a batch of observations (see the class).
    fn __call__<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let shape = obs.shape();
        let (n, dim) = (shape[0], shape[1]);
        if dim != self.obs_dim {
            let what = match self.pixels {
                None => "push-v1 state observations".to_string(),
                Some((w, h, k)) => format!(
                    "this pixel checkpoint's rows (the proprioception, then {k} stacked {w}×{h} RGB frames)"
                ),
            };
            return Err(PyValueError::new_err(format!(
                "observations of shape ({n}, {dim}); {what} are ({n}, {})",
                self.obs_dim
            )));
        }
        let flat = obs
            .as_slice()
            .map_err(|_| PyValueError::new_err("observations must be a C-contiguous float32 array"))?;
        let path = self.path.clone();
        match &mut self.acting {
            Acting::Dqn { greedy, values } => {
                let actions = flat
                    .chunks(dim)
                    .map(|row| {
                        let action = greedy.act(row).map_err(|e| bad(&path, e))?;
                        action.index().map(|a| a as i64).ok_or_else(|| bad(&path, "not an action id"))
                    })
                    .collect::<PyResult<Vec<i64>>>()?;
                let q = values.q_values(flat, n);
                let q = PyArray1::from_vec(py, q).reshape([n, self.n_actions])?;
                (PyArray1::from_vec(py, actions), q).into_pyobject(py)
            }
            Acting::ActorCritic(policy) => guarded("load_policy", || {
                let mut actions = Vec::with_capacity(n * self.n_actions);
                for row in flat.chunks(dim) {
                    actions.extend(policy.act(row).map_err(|e| bad(&path, e))?);
                }
                let per_critic =
                    policy.learner_mut().critic_values(flat, &actions, n).map_err(|e| bad(&path, e))?;
                let k = per_critic.len();
                let q: Vec<f64> =
                    (0..n).flat_map(|i| per_critic.iter().map(move |c| f64::from(c[i]))).collect();
                let actions = PyArray1::from_vec(py, actions).reshape([n, self.n_actions])?;
                let q = PyArray1::from_vec(py, q).reshape([n, k])?;
                (actions, q).into_pyobject(py)
            }),
        }
    }
}
