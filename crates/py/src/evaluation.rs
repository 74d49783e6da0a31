//! `pushbench.evaluate` and `pushbench.record_run`: a Python policy on a panel through the
//! same driver as `pushbench eval` (`runs::evaluate_batched`), and the run directory of an agent
//! trained in Python (`runs::record_external_run`), so `pushbench report` reads both like its
//! own runs.
//!
//! Why batched: a torch policy pays a fixed cost per call, so the evaluator calls it once per
//! round with every live episode's observations (`eval::BatchPolicy`: action ids, or action
//! vectors for `planar-box`). Why the GIL is held only inside [`PyBatchPolicy::call`]: the physics of every round runs in Rust threads, and the
//! interpreter (Ctrl-C included) stays responsive between rounds.
//!
//! What a Python policy does wrong is a Python exception, never a lost one: the exception the
//! policy raised (KeyboardInterrupt included) is kept and raised again once the driver has
//! marked the output directory `interrupted`; a decision the evaluator refuses (an action out
//! of range, a NaN Q-value) is a `ValueError` that names the episode.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use eval::{BatchDecision, BatchPolicy};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use task::ActionSet;
use task::obs::OBS_DIM;

use crate::data;
use crate::errors::{guarded, task_err};

/// A Python callable as an [`eval::BatchPolicy`].
///
/// `decide` is `pushbench.evaluation`'s adapter around the user's policy: it is called as
/// `decide(obs (n, 21) float32, episode_ids (n,) uint64)` and returns, in a discrete set,
/// `(actions (n,) int64, q_values (n·A,) float64 or None)`, in `planar-box` `(actions (n·dim,)
/// float32, critic_q (n·k,) float64 or None, k)`, already checked for type and shape (in
/// Python, where the user's return value is easiest to inspect). Ranges and finiteness are the
/// evaluator's to check: it names the episode.
struct PyBatchPolicy<'a> {
    decide: Py<PyAny>,
    name: String,
    /// The set it acts in: which answer the adapter gives.
    actions: ActionSet,
    /// The pixel observation's size and depth, when the policy observes pixels: `decide` is
    /// then called as `decide(obs, ids, pixels (n, H, W, 3·k) uint8)`.
    pixels: Option<task::pixels::PixelConfig>,
    /// The exception the policy raised (or the KeyboardInterrupt seen between rounds).
    raised: Option<PyErr>,
    cancel: &'a AtomicBool,
}

impl PyBatchPolicy<'_> {
    /// Calls `decide(obs, ids)` and reads its answer with `read`; a Python exception (the
    /// policy's, or Ctrl-C seen between rounds) is kept in `raised` and its text returned.
    fn call<T>(
        &mut self,
        obs: &[f32],
        pixels: Option<&[u8]>,
        n: usize,
        episodes: &[u64],
        read: impl FnOnce(&Bound<'_, PyAny>) -> PyResult<T>,
    ) -> Result<T, String> {
        Python::attach(|py| {
            // Ctrl-C while the physics ran (GIL released) is seen here, between rounds.
            if let Err(e) = py.check_signals() {
                self.cancel.store(true, Ordering::SeqCst);
                let text = e.to_string();
                self.raised = Some(e);
                return Err(text);
            }
            let answer = (|| -> PyResult<T> {
                let obs_array = PyArray1::from_slice(py, obs).reshape([n, OBS_DIM])?;
                let ids = PyArray1::from_slice(py, episodes);
                let out = match (self.pixels, pixels) {
                    (Some(c), Some(bytes)) => {
                        let frames =
                            PyArray1::from_slice(py, bytes).reshape([n, c.height, c.width, 3 * c.frames])?;
                        self.decide.bind(py).call1((obs_array, ids, frames))?
                    }
                    _ => self.decide.bind(py).call1((obs_array, ids))?,
                };
                read(&out)
            })();
            answer.map_err(|e| {
                if e.is_instance_of::<pyo3::exceptions::PyKeyboardInterrupt>(py) {
                    self.cancel.store(true, Ordering::SeqCst);
                }
                let text = e.to_string();
                self.raised = Some(e);
                text
            })
        })
    }
}

/// A flat array the adapter handed over (it flattens; anything else is a bug of the adapter).
fn flat<T: numpy::Element + Copy>(array: &PyReadonlyArray1<'_, T>, what: &str) -> PyResult<Vec<T>> {
    if array.ndim() != 1 {
        return Err(PyTypeError::new_err(format!("internal: {what} must come flattened")));
    }
    Ok(array.as_slice()?.to_vec())
}

impl BatchPolicy for PyBatchPolicy<'_> {
    fn decide(
        &mut self,
        obs: &[f32],
        pixels: Option<&[u8]>,
        n: usize,
        episodes: &[u64],
    ) -> Result<BatchDecision, String> {
        let actions_of = self.actions;
        self.call(obs, pixels, n, episodes, |out| match actions_of.action_dim() {
            None => {
                let (actions, q): (PyReadonlyArray1<'_, i64>, Option<PyReadonlyArray1<'_, f64>>) =
                    out.extract()?;
                let actions = actions
                    .as_slice()?
                    .iter()
                    .zip(episodes)
                    .map(|(&a, id)| {
                        usize::try_from(a).map(gym::Action::Index).map_err(|_| {
                            PyValueError::new_err(format!(
                                "policy failed on episode {id}: action {a} is out of range (negative)"
                            ))
                        })
                    })
                    .collect::<PyResult<Vec<_>>>()?;
                let values = q.map(|q| flat(&q, "Q-values")).transpose()?;
                Ok(BatchDecision { actions, values, width: actions_of.len() })
            }
            Some(dim) => {
                let (actions, q, critics): (
                    PyReadonlyArray1<'_, f32>,
                    Option<PyReadonlyArray1<'_, f64>>,
                    usize,
                ) = out.extract()?;
                let actions = flat(&actions, "actions")?;
                if actions.len() != n * dim {
                    return Err(PyTypeError::new_err(format!(
                        "internal: {} action values for {n} observations × {dim}",
                        actions.len()
                    )));
                }
                Ok(BatchDecision {
                    actions: actions.chunks(dim).map(|a| gym::Action::Vector(a.to_vec())).collect(),
                    values: q.map(|q| flat(&q, "critic values")).transpose()?,
                    width: critics,
                })
            }
        })
    }

    fn name(&self) -> &str {
        &self.name
    }
}

/// `_native.evaluate(decide, name, panel, out, gamma, batch_size, threads, scene, action_set,
/// overwrite, pixels)` (`pixels`: `(width, height, frames)` for a policy that observes them):
/// the panel played by `decide` (see [`PyBatchPolicy`]) into `out`, as `pushbench eval` writes
/// it. Returns nothing: the Python side reads `out/metrics.json`.
#[pyfunction]
#[pyo3(signature = (decide, name, panel, out, gamma, batch_size, threads, scene, action_set, overwrite=false, pixels=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn evaluate(
    py: Python<'_>,
    decide: Py<PyAny>,
    name: String,
    panel: &str,
    out: PathBuf,
    gamma: Option<f64>,
    batch_size: usize,
    threads: Option<usize>,
    scene: Option<PathBuf>,
    action_set: &str,
    overwrite: bool,
    pixels: Option<(usize, usize, usize)>,
) -> PyResult<()> {
    guarded("evaluate", || {
        let pixels =
            pixels.map(|(width, height, frames)| task::pixels::PixelConfig { width, height, frames });
        let actions = ActionSet::from_name(action_set).map_err(task_err)?;
        if batch_size == 0 {
            return Err(PyValueError::new_err("batch_size must be at least 1, got 0"));
        }
        if threads == Some(0) {
            return Err(PyValueError::new_err("threads must be at least 1, got 0"));
        }
        if let Some(g) = gamma
            && !(0.0..=1.0).contains(&g)
        {
            return Err(PyValueError::new_err(format!("gamma must be in [0, 1], got {g}")));
        }
        let opts = runs::EvalOptions {
            panel: data::panel_path(py, panel)?,
            out,
            threads: threads
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, std::num::NonZero::get)),
            scene: data::scene_or_shipped(py, scene)?,
            audit: true,
            videos: 0,
            force: overwrite,
            ..runs::EvalOptions::default()
        };
        let mut provenance = BTreeMap::new();
        provenance.insert("policy".to_string(), name.clone());
        provenance.insert("pushbench_python".to_string(), env!("CARGO_PKG_VERSION").to_string());
        let observation = pixels.map_or_else(|| "state".to_string(), |c| c.label());
        provenance.insert("observation".to_string(), observation);
        let cancel = AtomicBool::new(false);
        let mut policy = PyBatchPolicy { decide, name, actions, pixels, raised: None, cancel: &cancel };
        // γ only matters when the policy returns values, and the adapter refuses values
        // without one; the evaluator's default stands in otherwise.
        let batch = eval::BatchOptions {
            max_live: batch_size,
            gamma: gamma.unwrap_or(eval::BatchOptions::default().gamma),
            pixels,
        };
        let result = py.detach(|| {
            let mut request = runs::BatchedRequest {
                policy: &mut policy,
                batch,
                actions,
                run_name: None,
                provenance: &provenance,
            };
            // Boxed: the driver's error is large, and only its text and kind are needed here.
            runs::evaluate_batched(&mut request, &opts, &mut runs::Silent, &cancel).map_err(Box::new)
        });
        match result {
            Ok(_) => Ok(()),
            Err(e) => Err(match policy.raised.take() {
                Some(raised) => {
                    let note = format!(
                        "pushbench.evaluate: {}; the pass is marked interrupted (a complete evaluation already in {} is left as it was)",
                        runs::error_chain(&e),
                        opts.out.display()
                    );
                    let _ = raised.value(py).call_method1("add_note", (note,));
                    raised
                }
                None => runs_err(&e),
            }),
        }
    })
}

/// A driver error as the Python exception a caller expects: what the caller gave is wrong
/// (`ValueError`: a panel, a scene, a refused decision), or the machine failed (`OSError`
/// for files, `RuntimeError` otherwise). The message is the whole cause chain.
fn runs_err(e: &runs::RunsError) -> PyErr {
    use runs::RunsError as R;
    let text = runs::error_chain(e);
    let eval_err = match e {
        R::Eval(inner) | R::EvalIncomplete { source: inner, .. } => Some(inner),
        _ => None,
    };
    match (e, eval_err) {
        (
            _,
            Some(
                eval::EvalError::Policy { .. }
                | eval::EvalError::Panel { .. }
                | eval::EvalError::PanelIo { .. },
            ),
        ) => PyValueError::new_err(text),
        (
            R::Scene { .. }
            | R::Task(_)
            | R::ContinuousActionSet { .. }
            | R::UnknownVideoCondition { .. }
            | R::EvalWouldReplace { .. },
            _,
        ) => PyValueError::new_err(text),
        (R::Io { .. } | R::RunDir(_), _) => pyo3::exceptions::PyOSError::new_err(text),
        _ => PyRuntimeError::new_err(text),
    }
}

/// `_native.record_run(dir, variant, seed, trainer, config_toml, curve, action_set, scene,
/// training_conditions)`: writes the run directory of a policy trained elsewhere
/// (`runs::record_external_run`).
#[pyfunction]
#[pyo3(signature = (dir, variant, seed, trainer, config_toml, curve, action_set, scene, training_conditions))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn record_run(
    py: Python<'_>,
    dir: PathBuf,
    variant: String,
    seed: u64,
    trainer: String,
    config_toml: Option<String>,
    curve: Vec<(u64, f64)>,
    action_set: &str,
    scene: Option<PathBuf>,
    training_conditions: String,
) -> PyResult<()> {
    guarded("record_run", || {
        let run = runs::ExternalRun {
            variant,
            seed,
            trainer,
            action_set: ActionSet::from_name(action_set).map_err(task_err)?,
            scene: data::scene_or_shipped(py, scene)?,
            config_toml,
            curve,
            training_conditions,
        };
        runs::record_external_run(&dir, &run).map_err(|e| runs_err(&e))
    })
}

/// Names of the actions of `action_set` (a `ValueError` for an unknown set).
#[pyfunction]
pub(crate) fn action_names(action_set: &str) -> PyResult<Vec<&'static str>> {
    let set = ActionSet::from_name(action_set).map_err(task_err)?;
    Ok(set.actions().iter().map(|a| a.name).collect())
}

/// Length of an action of `action_set`: `Some(2)` for the continuous `planar-box`, `None` for
/// a discrete set (a `ValueError` for an unknown set).
#[pyfunction]
pub(crate) fn action_dim(action_set: &str) -> PyResult<Option<usize>> {
    Ok(ActionSet::from_name(action_set).map_err(task_err)?.action_dim())
}
