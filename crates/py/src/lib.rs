//! `pushbench._native`: push-v1 for Python, thin over `task` (the env, the vector env), `sim`
//! (the overhead-camera renderer) and `runs` (the panel evaluation and run directories of
//! [`evaluation`]).
//!
//! Why native classes under a pure-Python package: SB3 checks `isinstance(env, gymnasium.Env)`
//! and a PyO3 class cannot subclass a Python class, so `python/pushbench` holds the Gymnasium
//! classes and delegates every step here. The task itself is never reimplemented in Python:
//! observation, reward terms, events and endings all come from `task::PushEnv`.
//!
//! Rules every entry point follows:
//! - Bad input is a Python `ValueError` (a value out of range, an unknown or impossible condition
//!   field), `TypeError` (a value of the wrong type) or `RuntimeError` (a call out of order:
//!   `step` before `reset`), each naming the value, the field or the environment index.
//! - A Rust panic never aborts the interpreter and never surfaces as PyO3's `PanicException`
//!   (a `BaseException` that `except Exception` misses): [`guarded`] turns it into a
//!   `RuntimeError`, and an env whose step panicked refuses further use.
//! - Physics runs with the GIL released (`Python::detach`); the vector env steps its N envs on
//!   its own rayon pool, with one NumPy array in and one out per step.

mod checkpoint;
mod data;
mod errors;
mod evaluation;

use std::sync::{Mutex, MutexGuard};

use gym::{Env, Step};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use task::obs::OBS_DIM;
use task::{ActionSet, Condition, EndReason, PushEnv, Start, StepInfo, TaskError};

use errors::{guarded, sim_err_to_py, task_err};

/// Event names in the order [`events_tuple`] returns them (the fields of `task::Events`).
const EVENT_NAMES: [&str; 5] = ["success", "collision_onset", "force_spike_onset", "object_lost", "unstable"];
/// End reasons by code, as the vector env reports them (`-1`: the episode goes on).
const END_REASONS: [EndReason; 4] =
    [EndReason::Success, EndReason::ObjectLost, EndReason::Unstable, EndReason::TimeLimit];
/// Number of columns of the vector env's per-step info matrix ([`vec_info_columns`]).
const VEC_INFO_LEN: usize = 1 + task::RewardTerms::NAMES.len() + EVENT_NAMES.len() + 4;

/// Names of the vector env's per-step info columns, in order: the step index, the reward
/// terms, the events (`event_` prefixed), then clipped and the three readings.
fn vec_info_columns() -> Vec<String> {
    let mut names = vec!["step".to_string()];
    names.extend(task::RewardTerms::NAMES.iter().map(|n| n.to_string()));
    names.extend(EVENT_NAMES.iter().map(|n| format!("event_{n}")));
    names.extend(["clipped", "peak_table_force", "peak_object_force", "goal_distance"].map(String::from));
    debug_assert_eq!(names.len(), VEC_INFO_LEN);
    names
}

fn lock<'a>(m: &'a Mutex<PushEnv>, what: &str) -> PyResult<MutexGuard<'a, PushEnv>> {
    m.lock().map_err(|_| {
        PyRuntimeError::new_err(format!(
            "{what}: this environment stopped in an internal error earlier and cannot be used; create a new one"
        ))
    })
}

/// A condition from a dict with the panel's field names; every key is checked, so a typo is an
/// error naming it rather than a silently nominal field. `validate` then refuses impossible
/// values (NaN included), naming the field.
fn condition_from_dict(d: Option<&Bound<'_, PyDict>>) -> PyResult<Condition> {
    let mut c = Condition::nominal();
    let Some(d) = d else { return Ok(c) };
    for (key, value) in d.iter() {
        let key: String = key
            .extract()
            .map_err(|_| PyTypeError::new_err(format!("condition keys must be strings, got {key}")))?;
        let type_err = |want: &str| {
            PyTypeError::new_err(format!("condition field `{key}`: expected {want}, got {value:?}"))
        };
        let number = || value.extract::<f64>().map_err(|_| type_err("a number"));
        match key.as_str() {
            "name" => c.name = value.extract().map_err(|_| type_err("a string"))?,
            "friction_scale" => c.friction_scale = number()?,
            "object_offset" => c.object_offset = value.extract().map_err(|_| type_err("2 numbers"))?,
            "object_yaw_deg" => c.object_yaw_deg = number()?,
            "object_mass_scale" => c.object_mass_scale = number()?,
            "camera_translation" => {
                c.camera_translation = value.extract().map_err(|_| type_err("3 numbers"))?
            }
            "camera_rotation_deg" => {
                c.camera_rotation_deg = value.extract().map_err(|_| type_err("3 numbers"))?
            }
            "obs_noise_std" => c.obs_noise_std = number()?,
            "light_diffuse_scale" => c.light_diffuse_scale = number()?,
            "light_ambient_scale" => c.light_ambient_scale = number()?,
            "light_dir" => c.light_dir = Some(value.extract().map_err(|_| type_err("3 numbers"))?),
            other => {
                return Err(PyValueError::new_err(format!(
                    "unknown condition field `{other}` (known: name, friction_scale, object_offset, \
                     object_yaw_deg, object_mass_scale, camera_translation, camera_rotation_deg, obs_noise_std, \
                     light_diffuse_scale, light_ambient_scale, light_dir)"
                )));
            }
        }
    }
    c.validate().map_err(task_err)?;
    Ok(c)
}

/// An explicit initial state from a dict with `pushbench rollout --init`'s keys.
fn start_from_dict(d: &Bound<'_, PyDict>) -> PyResult<Start> {
    const KEYS: [&str; 4] = ["gripper", "object_pos", "object_yaw", "goal"];
    for (key, _) in d.iter() {
        let key: String =
            key.extract().map_err(|_| PyTypeError::new_err("initial-state keys must be strings"))?;
        if !KEYS.contains(&key.as_str()) {
            return Err(PyValueError::new_err(format!(
                "unknown initial-state field `{key}` (known: gripper, object_pos, object_yaw, goal)"
            )));
        }
    }
    fn get<'py, T: for<'a> FromPyObject<'a, 'py>>(
        d: &Bound<'py, PyDict>,
        key: &str,
        want: &str,
    ) -> PyResult<T> {
        let v = d
            .get_item(key)?
            .ok_or_else(|| PyValueError::new_err(format!("initial state: field `{key}` is missing")))?;
        v.extract().map_err(|_| {
            PyTypeError::new_err(format!("initial state: field `{key}`: expected {want}, got {v:?}"))
        })
    }
    let start = Start {
        gripper: get(d, "gripper", "3 numbers")?,
        object_pos: get(d, "object_pos", "3 numbers")?,
        object_yaw: get(d, "object_yaw", "a number")?,
        goal: get(d, "goal", "2 numbers")?,
    };
    let fields: [(&str, &[f64]); 4] = [
        ("gripper", &start.gripper),
        ("object_pos", &start.object_pos),
        ("object_yaw", std::slice::from_ref(&start.object_yaw)),
        ("goal", &start.goal),
    ];
    for (field, values) in fields {
        if values.iter().any(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "initial state: field `{field}` = {values:?}: every value must be finite"
            )));
        }
    }
    Ok(start)
}

fn action_id(action: i64, set: ActionSet) -> PyResult<usize> {
    usize::try_from(action).map_err(|_| {
        PyValueError::new_err(format!(
            "action {action} is out of range for action set {} (valid: 0..{})",
            set.name(),
            set.len()
        ))
    })
}

/// A continuous action from Python floats as the f32 values the env takes. A finite f64 beyond
/// f32's range saturates to ±f32::MAX (it would become ±inf, which the env refuses), so it is
/// clipped to the box and reported like any other out-of-box value; NaN and ±inf go through to
/// the env's own check and its error.
fn box_action_f32(action: &[f64]) -> Vec<f32> {
    let most = f64::from(f32::MAX);
    action.iter().map(|&v| if v.is_finite() { v.clamp(-most, most) as f32 } else { v as f32 }).collect()
}

fn events_tuple(e: &task::Events) -> (bool, bool, bool, bool, bool) {
    (e.success, e.collision_onset, e.force_spike_onset, e.object_lost, e.unstable)
}

type InfoTuple = (usize, [f64; 5], (bool, bool, bool, bool, bool), Option<&'static str>, bool, f64, f64, f64);

/// What [`NativeEnv::step`] returns: `(obs, reward, terminated, truncated, (info, action
/// applied, action_clipped))`.
type StepOut<'py> = (Bound<'py, PyArray1<f32>>, f64, bool, bool, (InfoTuple, [f32; 2], bool));

/// An action from Python: an int id, or the floats of a `planar-box` action.
#[derive(Debug, FromPyObject)]
enum PyAction {
    /// A discrete action id.
    Index(i64),
    /// A `planar-box` action's values.
    Vector(Vec<f64>),
}

fn info_tuple(i: &StepInfo) -> InfoTuple {
    (
        i.step,
        i.terms.as_array(),
        events_tuple(&i.events),
        i.end.map(EndReason::name),
        i.clipped,
        i.peak_table_force,
        i.peak_object_force,
        i.goal_distance,
    )
}

/// One push-v1 environment (`task::PushEnv`).
#[pyclass(module = "pushbench._native")]
struct NativeEnv {
    env: Mutex<PushEnv>,
    actions: ActionSet,
}

#[pymethods]
impl NativeEnv {
    /// `NativeEnv(action_set="planar-9", scene=None)`: `scene` is an MJCF path (default: the
    /// package's `data/models/push/scene.xml`).
    #[new]
    #[pyo3(signature = (action_set = "planar-9", scene = None))]
    fn new(py: Python<'_>, action_set: &str, scene: Option<std::path::PathBuf>) -> PyResult<Self> {
        guarded("NativeEnv()", || {
            let actions = ActionSet::from_name(action_set).map_err(task_err)?;
            let scene = data::scene_or_shipped(py, scene)?;
            let sim = py.detach(|| sim::Sim::load(&scene)).map_err(sim_err_to_py)?;
            let env = PushEnv::with_scene(sim, actions).map_err(task_err)?;
            Ok(Self { env: Mutex::new(env), actions })
        })
    }

    /// Number of discrete actions of the action set (0 for the continuous `planar-box`).
    #[getter]
    fn n_actions(&self) -> usize {
        self.actions.len()
    }

    /// Length of a continuous action (2 for `planar-box`), `None` for a discrete set.
    #[getter]
    fn action_dim(&self) -> Option<usize> {
        self.actions.action_dim()
    }

    /// Name of the action set.
    #[getter]
    fn action_set(&self) -> &'static str {
        self.actions.name()
    }

    /// Names of the actions, by id.
    #[getter]
    fn action_names(&self) -> Vec<&'static str> {
        self.actions.actions().iter().map(|a| a.name).collect()
    }

    /// Starts an episode: from `seed`'s draw under `condition` (a dict with the panel's field
    /// names), or from the explicit state `init` (the seed still seeds observation noise).
    #[pyo3(signature = (seed, condition = None, init = None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: u64,
        condition: Option<&Bound<'py, PyDict>>,
        init: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        guarded("reset", || {
            let condition = condition_from_dict(condition)?;
            let start = init.map(start_from_dict).transpose()?;
            let mut guard = lock(&self.env, "reset")?;
            let env: &mut PushEnv = &mut guard;
            let obs = py
                .detach(|| match &start {
                    Some(s) => env.reset_to(s, &condition, seed),
                    None => env.reset(seed, &condition),
                })
                .map_err(task_err)?;
            Ok(PyArray1::from_slice(py, &obs))
        })
    }

    /// One action of the env's action space, an int id (discrete set) or a sequence of floats
    /// (`planar-box`): `(obs, reward, terminated, truncated, (info, action, action_clipped))`,
    /// `info` as the tuple `(step, reward_terms[5], events[5], end_reason, clipped,
    /// peak_table_force, peak_object_force, goal_distance)` (the Python side names its fields),
    /// `action` the point of the box the target moved by (a `planar-box` value clipped to
    /// [-1, 1]; a discrete action's own point) and `action_clipped` whether the box clipped it.
    /// An out-of-range id, a vector of the wrong length, a NaN/infinite value or an action of
    /// the other kind is a `ValueError` naming it.
    fn step<'py>(&self, py: Python<'py>, action: PyAction) -> PyResult<StepOut<'py>> {
        guarded("step", || {
            let action = match action {
                PyAction::Index(id) => gym::Action::Index(action_id(id, self.actions)?),
                PyAction::Vector(v) => gym::Action::Vector(box_action_f32(&v)),
            };
            let mut guard = lock(&self.env, "step")?;
            let env: &mut PushEnv = &mut guard;
            let s: Step<StepInfo> = py.detach(|| env.step(action.as_ref())).map_err(task_err)?;
            let i = &s.info;
            let info = (info_tuple(i), i.action, i.action_clipped);
            Ok((PyArray1::from_slice(py, &s.obs), s.reward, s.terminated, s.truncated, info))
        })
    }

    /// FNV-1a hash of the MuJoCo state (as `pushbench rollout` prints it), for byte-exact tests.
    fn state_hash(&self) -> PyResult<u64> {
        guarded("state_hash", || Ok(lock(&self.env, "state_hash")?.sim().state_hash()))
    }

    /// The goal of the current episode (x, y).
    fn goal(&self) -> PyResult<[f64; 2]> {
        guarded("goal", || Ok(lock(&self.env, "goal")?.goal()))
    }
}

/// An offscreen renderer of the `overhead` camera for one [`NativeEnv`] (an EGL context: it
/// stays on the thread that made it, hence `unsendable`).
#[pyclass(module = "pushbench._native", unsendable)]
struct NativeRenderer {
    renderer: sim::FrameRenderer,
}

#[pymethods]
impl NativeRenderer {
    #[new]
    fn new(env: &NativeEnv, width: usize, height: usize) -> PyResult<Self> {
        guarded("NativeRenderer()", || {
            let env = lock(&env.env, "render")?;
            let renderer = sim::FrameRenderer::new(env.sim(), width, height).map_err(sim_err_to_py)?;
            Ok(Self { renderer })
        })
    }

    /// RGB bytes of the current state (row-major, top row first, `height × width × 3`), seen
    /// through the episode's actual camera and under its condition's light (docs/push-v1.md
    /// §Images).
    fn render<'py>(&mut self, py: Python<'py>, env: &NativeEnv) -> PyResult<Bound<'py, PyBytes>> {
        guarded("render", || {
            let mut env = lock(&env.env, "render")?;
            let rgb = env.render(&mut self.renderer).map_err(task_err)?;
            Ok(PyBytes::new(py, rgb))
        })
    }
}

/// The pixel observation of one [`NativeEnv`] (`task::pixels::PixelObserver`): its last
/// frames through the episode's actual camera, stacked. An EGL context, as [`NativeRenderer`]:
/// `unsendable`.
#[pyclass(module = "pushbench._native", unsendable)]
struct NativePixels {
    observer: task::pixels::PixelObserver,
}

#[pymethods]
impl NativePixels {
    /// Frames of `width × height`, the last `frames` stacked; a size that does not fit the
    /// scene's offscreen buffer or 0 frames is a `ValueError`, no GL context a `RuntimeError`.
    #[new]
    fn new(env: &NativeEnv, width: usize, height: usize, frames: usize) -> PyResult<Self> {
        guarded("NativePixels()", || {
            let env = lock(&env.env, "pixels")?;
            let config = task::pixels::PixelConfig { width, height, frames };
            let observer = task::pixels::PixelObserver::new(&env, config).map_err(task_err)?;
            Ok(Self { observer })
        })
    }

    /// The first stacked observation of the episode `env` was just reset to
    /// (`height × width × 3·frames` bytes).
    fn reset<'py>(&mut self, py: Python<'py>, env: &NativeEnv) -> PyResult<Bound<'py, PyBytes>> {
        guarded("pixels reset", || {
            let mut env = lock(&env.env, "pixels reset")?;
            Ok(PyBytes::new(py, self.observer.reset(&mut env).map_err(task_err)?))
        })
    }

    /// Who draws the frames: the GL vendor, renderer and version (`None` if unreadable).
    fn gl_identity(&mut self) -> PyResult<Option<String>> {
        guarded("gl_identity", || Ok(self.observer.gl_identity()))
    }

    /// The stacked observation after a step of `env`.
    fn observe<'py>(&mut self, py: Python<'py>, env: &NativeEnv) -> PyResult<Bound<'py, PyBytes>> {
        guarded("pixels observe", || {
            let mut env = lock(&env.env, "pixels observe")?;
            Ok(PyBytes::new(py, self.observer.observe(&mut env).map_err(task_err)?))
        })
    }
}

/// Per-step output of [`NativeVecEnv::step`]: `(obs, rewards, terminated, truncated,
/// final_obs, info, end_codes)`.
type VecStepOut<'py> = (
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<i64>>,
);

/// N push-v1 environments (`task::VecEnv`) that reset themselves in the same call as the step
/// that ended an episode (Gymnasium's same-step autoreset): the returned observation of a
/// finished env is the next episode's first, and the true final observation comes back beside it.
#[pyclass(module = "pushbench._native")]
struct NativeVecEnv {
    envs: Mutex<task::VecEnv>,
    actions: ActionSet,
    condition: Mutex<Condition>,
    started: Mutex<bool>,
}

fn vec_lock<'a, T>(m: &'a Mutex<T>) -> PyResult<MutexGuard<'a, T>> {
    m.lock().map_err(|_| {
        PyRuntimeError::new_err(
            "this vector environment stopped in an internal error earlier and cannot be used; create a new one",
        )
    })
}

#[pymethods]
impl NativeVecEnv {
    #[new]
    #[pyo3(signature = (num_envs, num_threads, action_set = "planar-9"))]
    fn new(py: Python<'_>, num_envs: usize, num_threads: usize, action_set: &str) -> PyResult<Self> {
        guarded("NativeVecEnv()", || {
            if num_envs == 0 {
                return Err(PyValueError::new_err("num_envs must be at least 1, got 0"));
            }
            if num_threads == 0 {
                return Err(PyValueError::new_err("num_threads must be at least 1, got 0"));
            }
            let actions = ActionSet::from_name(action_set).map_err(task_err)?;
            if actions.is_continuous() {
                return Err(PyValueError::new_err(format!(
                    "the native vector env steps discrete action sets only, not {action_set}; for a \
                     vector of planar-box envs use gymnasium.vector.SyncVectorEnv over pushbench.PushEnv"
                )));
            }
            let scene = data::shipped_scene(py)?;
            let envs = py
                .detach(|| task::VecEnv::with_scene(num_envs, num_threads, actions, &scene))
                .map_err(task_err)?;
            Ok(Self {
                envs: Mutex::new(envs),
                actions,
                condition: Mutex::new(Condition::nominal()),
                started: Mutex::new(false),
            })
        })
    }

    #[getter]
    fn num_envs(&self) -> PyResult<usize> {
        Ok(vec_lock(&self.envs)?.len())
    }

    #[getter]
    fn n_actions(&self) -> usize {
        self.actions.len()
    }

    /// Resets env `i` with `seeds[i]` under `condition` (kept for every later autoreset).
    #[pyo3(signature = (seeds, condition = None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seeds: Vec<u64>,
        condition: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        guarded("vector reset", || {
            let condition = condition_from_dict(condition)?;
            let mut guard = vec_lock(&self.envs)?;
            let envs: &mut task::VecEnv = &mut guard;
            if seeds.len() != envs.len() {
                return Err(PyValueError::new_err(format!(
                    "reset: {} seeds for {} environments (one each)",
                    seeds.len(),
                    envs.len()
                )));
            }
            let conditions = vec![condition.clone(); envs.len()];
            let obs = py.detach(|| envs.reset_all(&seeds, &conditions)).map_err(task_err)?;
            *vec_lock(&self.condition)? = condition;
            *vec_lock(&self.started)? = true;
            let flat: Vec<f32> = obs.concat();
            PyArray1::from_vec(py, flat).reshape([seeds.len(), OBS_DIM])
        })
    }

    /// Steps env `i` with `actions[i]`; an env whose episode ends is reset at once with
    /// `next_seeds[i]` (unused otherwise).
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
        next_seeds: PyReadonlyArray1<'py, u64>,
    ) -> PyResult<VecStepOut<'py>> {
        guarded("vector step", || {
            if !*vec_lock(&self.started)? {
                return Err(PyRuntimeError::new_err("step called before reset"));
            }
            let mut guard = vec_lock(&self.envs)?;
            let envs: &mut task::VecEnv = &mut guard;
            let n = envs.len();
            let actions = actions.as_slice().map_err(|e| PyValueError::new_err(format!("actions: {e}")))?;
            let next_seeds =
                next_seeds.as_slice().map_err(|e| PyValueError::new_err(format!("next_seeds: {e}")))?;
            if actions.len() != n || next_seeds.len() != n {
                return Err(PyValueError::new_err(format!(
                    "step: {} actions and {} next seeds for {n} environments (one each)",
                    actions.len(),
                    next_seeds.len()
                )));
            }
            let ids = actions
                .iter()
                .enumerate()
                .map(|(i, &a)| {
                    let in_range = usize::try_from(a).ok().filter(|&id| id < self.actions.len());
                    in_range.ok_or_else(|| {
                        PyValueError::new_err(format!(
                            "environment {i}: action {a} is out of range for action set {} (valid: 0..{})",
                            self.actions.name(),
                            self.actions.len()
                        ))
                    })
                })
                .collect::<PyResult<Vec<usize>>>()?;
            let condition = vec_lock(&self.condition)?.clone();
            let out = py.detach(|| -> Result<_, (usize, TaskError)> {
                let actions: Vec<gym::ActionRef<'_>> =
                    ids.iter().map(|&id| gym::ActionRef::Index(id)).collect();
                let steps = envs.step_all(&actions);
                let mut obs = Vec::with_capacity(n * OBS_DIM);
                let mut final_obs = vec![0.0f32; n * OBS_DIM];
                let mut rewards = Vec::with_capacity(n);
                let mut terminated = Vec::with_capacity(n);
                let mut truncated = Vec::with_capacity(n);
                let mut info = Vec::with_capacity(n * VEC_INFO_LEN);
                let mut ends = Vec::with_capacity(n);
                for (i, s) in steps.into_iter().enumerate() {
                    let s = s.map_err(|e| (i, e))?;
                    let inf = &s.info;
                    info.push(inf.step as f64);
                    info.extend_from_slice(&inf.terms.as_array());
                    let ev = events_tuple(&inf.events);
                    info.extend([ev.0, ev.1, ev.2, ev.3, ev.4].map(f64::from));
                    info.extend([
                        f64::from(inf.clipped),
                        inf.peak_table_force,
                        inf.peak_object_force,
                        inf.goal_distance,
                    ]);
                    ends.push(
                        inf.end
                            .and_then(|e| END_REASONS.iter().position(|r| *r == e))
                            .map_or(-1, |p| p as i64),
                    );
                    rewards.push(s.reward);
                    terminated.push(s.terminated);
                    truncated.push(s.truncated);
                    if s.done() {
                        final_obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&s.obs);
                        obs.extend(envs.reset_one(i, next_seeds[i], &condition).map_err(|e| (i, e))?);
                    } else {
                        obs.extend(s.obs);
                    }
                }
                Ok((obs, final_obs, rewards, terminated, truncated, info, ends))
            });
            let (obs, final_obs, rewards, terminated, truncated, info, ends) = out.map_err(|(i, e)| {
                let inner = task_err(e);
                let text = Python::attach(|py| inner.value(py).to_string());
                PyRuntimeError::new_err(format!("environment {i}: {text}"))
            })?;
            Ok((
                PyArray1::from_vec(py, obs).reshape([n, OBS_DIM])?,
                PyArray1::from_vec(py, rewards),
                PyArray1::from_vec(py, terminated),
                PyArray1::from_vec(py, truncated),
                PyArray1::from_vec(py, final_obs).reshape([n, OBS_DIM])?,
                PyArray1::from_vec(py, info).reshape([n, VEC_INFO_LEN])?,
                PyArray1::from_vec(py, ends),
            ))
        })
    }
}

/// Steps one `task::PushEnv` `steps` times in Rust alone (action `t % n_actions`, episodes
/// reset with seeds `seed, seed + 1, …`); returns the seconds it took. The floor that
/// `scripts/bench_python.py` compares `PushEnv.step` from Python against.
#[pyfunction]
#[pyo3(signature = (steps, seed = 0))]
fn bench_rust_steps(py: Python<'_>, steps: u64, seed: u64) -> PyResult<f64> {
    guarded("bench_rust_steps", || {
        py.detach(|| -> Result<f64, TaskError> {
            let mut env = PushEnv::new()?;
            let n = env.action_space().size() as u64;
            let cond = Condition::nominal();
            let mut episode = seed;
            env.reset(episode, &cond)?;
            let started = std::time::Instant::now();
            for t in 0..steps {
                if env.step(gym::ActionRef::Index((t % n) as usize))?.done() {
                    episode += 1;
                    env.reset(episode, &cond)?;
                }
            }
            Ok(started.elapsed().as_secs_f64())
        })
        .map_err(task_err)
    })
}

/// Raises `RuntimeError` unless the loaded libmujoco is the pinned version; returns it.
#[pyfunction]
fn mujoco_version() -> PyResult<&'static str> {
    guarded("mujoco_version", || sim::check_mujoco_version().map_err(sim_err_to_py))
}

/// Panics on purpose, so a test can check that a panic becomes a `RuntimeError`.
#[pyfunction]
fn _panic_for_test() -> PyResult<()> {
    guarded("_panic_for_test", || panic!("deliberate panic from the test suite"))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<NativeEnv>()?;
    m.add_class::<NativeVecEnv>()?;
    m.add_class::<NativeRenderer>()?;
    m.add_class::<NativePixels>()?;
    m.add_function(wrap_pyfunction!(bench_rust_steps, m)?)?;
    m.add_function(wrap_pyfunction!(evaluation::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(evaluation::record_run, m)?)?;
    m.add_class::<checkpoint::NativeCheckpoint>()?;
    m.add_function(wrap_pyfunction!(evaluation::action_names, m)?)?;
    m.add_function(wrap_pyfunction!(evaluation::action_dim, m)?)?;
    m.add_function(wrap_pyfunction!(data::py_panel_path, m)?)?;
    m.add_function(wrap_pyfunction!(data::data_dir, m)?)?;
    m.add_function(wrap_pyfunction!(mujoco_version, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_test, m)?)?;
    m.add("SPEC_VERSION", task::SPEC_VERSION)?;
    m.add("MUJOCO_VERSION", sim::MUJOCO_VERSION)?;
    m.add("OBS_DIM", OBS_DIM)?;
    m.add("MAX_STEPS", task::MAX_STEPS)?;
    m.add("OBS_FIELDS", task::obs::OBS_FIELDS.iter().map(|f| (f.name, f.offset, f.len)).collect::<Vec<_>>())?;
    m.add("REWARD_TERMS", task::RewardTerms::NAMES.to_vec())?;
    m.add("PROPRIO_FIELDS", task::pixels::PROPRIO_FIELDS.to_vec())?;
    m.add("EVENTS", EVENT_NAMES.to_vec())?;
    m.add("END_REASONS", END_REASONS.map(EndReason::name).to_vec())?;
    m.add("VEC_INFO_COLUMNS", vec_info_columns())?;
    m.add("VERSION", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
