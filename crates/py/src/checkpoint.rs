//! `pushbench.load_policy`: a pushbench DQN checkpoint as a Python policy, through the same Rust
//! code as `pushbench eval` (no torch).
//!
//! Why: a published table's checkpoints (`results/*/runs/VARIANT/seed-N`) should be usable from
//! Python as they are: on a panel of one's own with `pushbench.evaluate`, or in one's own loop.
//! The file is verified against its sidecar's sha256 (`rundir::load_checkpoint`) before any
//! weight is read; the actions are the greedy policy `pushbench eval` plays
//! (`agent::checkpoint::load_greedy_policy`, same tie rule), the Q-values its online network's.

use std::path::PathBuf;

use eval::ValueModel;
use gym::Policy;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::guarded;

/// A verified DQN checkpoint: `__call__(obs (n, 21) float32) -> (actions (n,) int64, q (n, A))`.
#[pyclass(name = "NativeCheckpoint", module = "pushbench._native")]
pub(crate) struct NativeCheckpoint {
    greedy: agent::GreedyPolicy,
    values: runs::DqnValues,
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
    #[pyo3(get)]
    n_actions: usize,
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
            if let runs::AgentConfig::Continuous(_) = learner {
                return Err(bad(
                    &ck.path,
                    "a DDPG/TD3/SAC checkpoint; load_policy loads DQN checkpoints (score this one with `pushbench eval --checkpoint`)",
                ));
            }
            let greedy = agent::checkpoint::load_greedy_policy(&ck.bytes).map_err(|e| bad(&ck.path, e))?;
            let values = runs::DqnValues::from_bytes(&ck.bytes).map_err(|e| bad(&ck.path, e))?;
            let n_actions =
                agent::checkpoint::checkpoint_info(&ck.bytes).map_err(|e| bad(&ck.path, e))?.n_actions;
            Ok(Self {
                gamma: values.gamma(),
                greedy,
                values,
                sha256: ck.meta.sha256,
                step: ck.meta.step,
                seed: ck.meta.seed,
                action_set: ck.meta.action_set,
                path: ck.path,
                n_actions,
            })
        })
    }

    /// Greedy actions and Q(s, ·) for a batch of observations.
    #[allow(clippy::type_complexity)]
    fn __call__<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<(Bound<'py, PyArray1<i64>>, Bound<'py, PyArray2<f64>>)> {
        let shape = obs.shape();
        let (n, dim) = (shape[0], shape[1]);
        if dim != task::obs::OBS_DIM {
            return Err(PyValueError::new_err(format!(
                "observations of shape ({n}, {dim}); push-v1 observations are ({n}, {})",
                task::obs::OBS_DIM
            )));
        }
        let flat = obs
            .as_slice()
            .map_err(|_| PyValueError::new_err("observations must be a C-contiguous float32 array"))?;
        let actions: Vec<i64> = flat.chunks(dim).map(|row| self.greedy.act(row) as i64).collect();
        let q = self.values.q_values(flat, n);
        Ok((PyArray1::from_vec(py, actions), PyArray1::from_vec(py, q).reshape([n, self.n_actions])?))
    }
}
