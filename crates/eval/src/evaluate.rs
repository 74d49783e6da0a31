//! The one-pass evaluator (docs/push-v1.md §"What an evaluation reports").
//!
//! Every episode of a panel (each seed under each condition) is played once with the greedy
//! policy; every metric of a condition's row — success, return, reward terms, collisions, force
//! spikes, TD-error quantiles, value bias, max-Q, actions, end reasons — is computed from those
//! same transitions. Episodes run on worker threads, each with its own environment and policy
//! instance; results are consumed in (condition, seed) order, so neither the metrics nor the
//! audit log depend on the thread count.
//!
//! Values come through [`ValueModel`], an optional second trait: a policy without values
//! (scripted, random) gets its value columns marked absent (`None`), never zero.
//!
//! A policy that observes pixels ([`Actor::pixels`]) plays [`task::pixels::PixelPushEnv`]: it
//! sees the proprioception and the stacked frames; its records keep `obs_hash` as the state's
//! (so a log replays from seed, condition and actions as any other) and add the stacked
//! frames' hash at s and s' (`pixels_hash`), as the batched evaluator's do. Everything the
//! metrics read (poses, rewards, events) is the state environment's.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

use gym::{Action, Env, Policy};
use serde::Serialize;
use task::pixels::{PixelConfig, PixelPushEnv};
use task::{ActionSet, Condition, PushEnv, RewardTerms};

use crate::stats::{bootstrap_mean, quantiles, wilson};
use crate::{EvalError, Panel};

/// Q-values of a policy that has them (a DQN checkpoint): the online network for `Q(s, ·)`,
/// the target network (or the online one when training had none) for the bootstrap.
pub trait ValueModel {
    /// Discount γ the values were trained with.
    fn gamma(&self) -> f64;
    /// `Q_online(s, ·)` for `n` observations (`obs` is `n × obs_dim`), row-major `n × A`.
    fn q_values(&mut self, obs: &[f32], n: usize) -> Vec<f64>;
    /// `B(s')` and the action that chose it, per next observation: double-Q
    /// `Q_target(s', argmax Q_online(s', ·))` or plain `max Q_target(s', ·)`, as trained.
    fn bootstrap(&mut self, next_obs: &[f32], n: usize) -> Vec<(f64, usize)>;
    /// Which network supplied `B`: `"target"` or `"online"`.
    fn bootstrap_source(&self) -> &'static str;
    /// Distributional values (C51, HL-Gauss): the standard deviation of each predicted return
    /// distribution of the last [`ValueModel::q_values`] call, row-major `n × A` like it; `None`
    /// (the default) for scalar values.
    fn q_std(&mut self) -> Option<Vec<f64>> {
        None
    }
    /// Whether [`ValueModel::q_std`] gives spreads (distributional values).
    fn has_spread(&self) -> bool {
        false
    }
}

/// Builds one policy per worker thread.
pub type PolicyFactory<'a> = &'a (dyn Fn() -> Box<dyn Policy + Send> + Sync);
/// Builds one value model per worker thread.
pub type ValueFactory<'a> = &'a (dyn Fn() -> Box<dyn ValueModel + Send> + Sync);

/// What a continuous learner's critics say of one transition (docs/push-v1.md §"The audit
/// record", continuous record).
#[derive(Debug, Clone, PartialEq)]
pub struct CriticValues {
    /// Each online critic's `Q_i(s, a)` of the taken action; the first is `online_q`.
    pub critic_q: Vec<f64>,
    /// `B(s')`, what the learner bootstraps with.
    pub next_value: f64,
    /// The next action `B` was computed at.
    pub next_action: Vec<f32>,
}

/// The critics of a continuous learner, for its evaluation transitions.
pub trait CriticModel {
    /// Discount γ the critics were trained with.
    fn gamma(&self) -> f64;
    /// [`CriticValues`] for `n` transitions of one episode (`obs`, `next_obs` `n × obs_dim`,
    /// `actions` `n × action_dim`, `rewards` and `terminated` per row). `episode_seed` seeds
    /// any randomness of `B` (TD3's smoothing noise, SAC's next-action sample), so a pass is
    /// reproducible.
    #[allow(clippy::too_many_arguments)]
    fn values(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rewards: &[f64],
        next_obs: &[f32],
        terminated: &[bool],
        n: usize,
        episode_seed: u64,
    ) -> Result<Vec<CriticValues>, String>;
    /// What `B` is, in words (`min of 2 target critics at the smoothed target actor's action`).
    fn bootstrap_source(&self) -> String;
}

/// Builds one critic model per worker thread.
pub type CriticFactory<'a> = &'a (dyn Fn() -> Box<dyn CriticModel + Send> + Sync);

/// The values an evaluation attaches to each transition, if the policy has any: `Q(s, ·)` over
/// a discrete set, or the critics of the action a policy took in a box.
#[derive(Clone, Copy)]
#[allow(missing_debug_implementations)] // factories are closures
pub enum Values<'a> {
    /// No values: the value columns are absent.
    None,
    /// `Q_online(s, ·)` and `B` of a discrete set.
    Q(ValueFactory<'a>),
    /// The critics' `Q_i(s, a)` and `B` of a box.
    Critics(CriticFactory<'a>),
}

/// The policy an evaluation plays (any [`Policy`], for either kind of action set) and its values.
#[derive(Clone, Copy)]
#[allow(missing_debug_implementations)] // factories are closures
pub struct Actor<'a> {
    /// Builds the policy, one per worker thread.
    pub policy: PolicyFactory<'a>,
    /// Its values, if any.
    pub values: Values<'a>,
    /// The frames it observes (`None`: the state vector).
    pub pixels: Option<PixelConfig>,
}

/// The environment a worker plays: push-v1's state, or seen through pixels.
#[allow(clippy::large_enum_variant)]
enum WorkerEnv {
    State(PushEnv),
    Pixels(PixelPushEnv),
}

impl WorkerEnv {
    fn new(opts: &EvalOptions<'_>, pixels: Option<PixelConfig>) -> Result<Self, EvalError> {
        let sim = sim::Sim::load(opts.scene).map_err(task::TaskError::from)?;
        let env = PushEnv::with_scene(sim, opts.actions)?;
        Ok(match pixels {
            None => Self::State(env),
            Some(config) => Self::Pixels(PixelPushEnv::new(env, config)?),
        })
    }

    fn state(&self) -> &PushEnv {
        match self {
            Self::State(e) => e,
            Self::Pixels(p) => p.state_env(),
        }
    }

    fn observed(
        &mut self,
    ) -> &mut dyn Env<Condition = Condition, Info = task::StepInfo, Error = task::TaskError> {
        match self {
            Self::State(e) => e,
            Self::Pixels(p) => p,
        }
    }

    /// For a pixel env, what the audit records of the last reset or step beside what the
    /// policy observed: the state observation and the stacked frames' hash (`None` for a state
    /// env, whose records are of what the policy observed).
    fn recorded(&self) -> Option<(Vec<f32>, u64)> {
        match self {
            Self::State(_) => None,
            Self::Pixels(p) => Some((p.state_obs().to_vec(), gym::stable_hash(p.stacked()))),
        }
    }
}

/// What every transition's values share: γ, where `B` came from, whether they carry a spread.
#[derive(Debug, Clone, PartialEq)]
pub struct ValuesSummary {
    /// γ the values were trained with.
    pub gamma: f64,
    /// Where `B` came from, in words.
    pub bootstrap_source: String,
    /// Whether each value carries its predicted spread (distributional values).
    pub spread: bool,
}

impl Values<'_> {
    /// [`ValuesSummary`] of these values (one model built to ask), `None` without values.
    pub fn summary(&self) -> Option<ValuesSummary> {
        match self {
            Self::None => None,
            Self::Q(f) => {
                let v = f();
                Some(ValuesSummary {
                    gamma: v.gamma(),
                    bootstrap_source: v.bootstrap_source().to_string(),
                    spread: v.has_spread(),
                })
            }
            Self::Critics(f) => {
                let c = f();
                Some(ValuesSummary {
                    gamma: c.gamma(),
                    bootstrap_source: c.bootstrap_source(),
                    spread: false,
                })
            }
        }
    }
}

impl<'a> From<Option<ValueFactory<'a>>> for Values<'a> {
    /// Q-values when given, else none.
    fn from(values: Option<ValueFactory<'a>>) -> Self {
        values.map_or(Self::None, Self::Q)
    }
}

/// Value detail of one transition.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransitionValues {
    /// `Q_online(s, ·)` (discrete action sets).
    pub q_all: Option<Vec<f64>>,
    /// Each online critic's `Q_i(s, a)` (continuous learners; twins: two).
    pub critic_q: Option<Vec<f64>>,
    /// `Q_online(s, a)`; a continuous learner's first critic.
    pub online_q: f64,
    /// `B(s')`.
    pub next_value: f64,
    /// The action `B` chose (discrete).
    pub bootstrap_action: Option<usize>,
    /// The next action `B` was computed at (continuous).
    pub bootstrap_next_action: Option<Vec<f32>>,
    /// `γ·(1 − terminated)·B(s')`.
    pub bootstrap: f64,
    /// `r + bootstrap`.
    pub target_y: f64,
    /// `target_y − online_q`.
    pub td_error: f64,
    /// `argmax Q_online(s, ·)` (discrete; a continuous evaluation's action is its actor's).
    pub greedy_action: Option<usize>,
    /// `G_t`, the discounted return actually obtained from this step (bootstrapped at a truncation).
    pub realised_return: f64,
    /// Distributional values: the standard deviation of the predicted return at the taken
    /// action (its mean is `online_q`).
    pub value_std: Option<f64>,
}

/// Poses after a transition, for the audit's scene channel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Poses {
    /// `grip_center`.
    pub gripper: [f64; 3],
    /// Object centre.
    pub object_pos: [f64; 3],
    /// Object orientation (w, x, y, z).
    pub object_quat: [f64; 4],
    /// Goal.
    pub goal: [f64; 2],
}

/// One evaluation transition.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalTransition {
    /// Action index in the episode, from 0.
    pub step: usize,
    /// Stable hash of `s`.
    pub obs_hash: u64,
    /// Stable hash of `s'`.
    pub next_obs_hash: u64,
    /// The action taken, as the policy chose it (a `planar-box` value outside the box is
    /// clipped by the env, not here).
    pub action: Action,
    /// Reward (= the sum of `terms`).
    pub reward: f64,
    /// Reward terms.
    pub terms: RewardTerms,
    /// Terminated.
    pub terminated: bool,
    /// Truncated.
    pub truncated: bool,
    /// Values, when the policy has them.
    pub values: Option<TransitionValues>,
    /// Poses after the step.
    pub poses: Poses,
    /// A pixel policy's: [`gym::stable_hash`] of the stacked frames it was shown at `s` and at
    /// `s'` (the batched evaluator with pixels).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pixels_hash: Option<[u64; 2]>,
}

impl EvalTransition {
    /// The transition `obs --action--> step` of `env` (values filled in later, if any).
    pub(crate) fn of(obs: &[f32], action: Action, step: &gym::Step<task::StepInfo>, env: &PushEnv) -> Self {
        Self {
            step: step.info.step,
            obs_hash: gym::hash_f32s(obs),
            next_obs_hash: gym::hash_f32s(&step.obs),
            action,
            reward: step.reward,
            terms: step.info.terms,
            terminated: step.terminated,
            truncated: step.truncated,
            values: None,
            poses: poses(env),
            pixels_hash: None,
        }
    }
}

/// One finished episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Episode {
    /// Index of the condition in the panel.
    pub condition: usize,
    /// Episode seed.
    pub seed: u64,
    /// Episode id within the evaluation: `condition × seeds + seed index`.
    pub id: u64,
    /// Poses at reset.
    pub start: Poses,
    /// Its transitions, in order.
    pub transitions: Vec<EvalTransition>,
    /// How it ended.
    pub end: task::EndReason,
}

/// Per-condition metrics, all from the same transitions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConditionMetrics {
    /// Condition name.
    pub condition: String,
    /// Episodes.
    pub episodes: u64,
    /// Transitions.
    pub transitions: u64,
    /// Successful episodes.
    pub successes: u64,
    /// Success rate.
    pub success_rate: f64,
    /// 95% Wilson interval of the success rate.
    pub success_ci95: [f64; 2],
    /// Mean undiscounted return.
    pub return_mean: f64,
    /// 95% bootstrap interval of the mean return.
    pub return_ci95: [f64; 2],
    /// Mean per-episode sum of each reward term, by name.
    pub reward_terms: BTreeMap<String, f64>,
    /// Collision onsets per episode.
    pub collisions_per_episode: f64,
    /// Force-spike onsets per episode.
    pub force_spikes_per_episode: f64,
    /// Mean episode length, actions.
    pub mean_length: f64,
    /// p05…p99 of δ = y − Q_online(s, a); absent without values.
    pub td_error_quantiles: Option<BTreeMap<String, f64>>,
    /// p05…p99 of |δ|; absent without values.
    pub abs_td_error_quantiles: Option<BTreeMap<String, f64>>,
    /// Mean of Q_online(s_t, a_t) − G_t; absent without values.
    pub value_bias: Option<f64>,
    /// Mean of max_a Q_online(s_t, a); for a continuous learner `Q_1(s_t, π(s_t))`, its
    /// actor's maximiser; absent without values.
    pub mean_max_q: Option<f64>,
    /// Distributional values: the mean over transitions of the predicted return's standard
    /// deviation at the taken action (absent, and not written, otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub value_std: Option<f64>,
    /// Distributional values: the fraction of transitions whose realised return `G_t` lies
    /// within one predicted standard deviation of `Q_online(s_t, a_t)`, how calibrated the
    /// spread is (absent, and not written, otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub return_within_std: Option<f64>,
    /// Actions taken, by action name (empty for a continuous action set).
    pub action_histogram: BTreeMap<String, u64>,
    /// Episode end reasons, by name.
    pub end_reasons: BTreeMap<String, u64>,
}

/// The result of one evaluation: one pass, one policy, one panel.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// Format tag.
    pub format: String,
    /// True only when every episode of the panel ran.
    pub complete: bool,
    /// Panel name.
    pub panel: String,
    /// Panel hash.
    pub panel_hash: String,
    /// Seeds (the same for every condition).
    pub seeds: Vec<u64>,
    /// Policy name (`dqn`, `scripted`, `random`).
    pub policy: String,
    /// Action set.
    pub action_set: String,
    /// Task version.
    pub spec_version: String,
    /// MuJoCo version.
    pub mujoco_version: String,
    /// γ of the values, when there are values.
    pub gamma: Option<f64>,
    /// Where B came from (`target`/`online`), when there are values.
    pub bootstrap_source: Option<String>,
    /// Caller-supplied provenance (checkpoint path and hash, commit, ...).
    pub provenance: BTreeMap<String, String>,
    /// Rows, in panel order.
    pub conditions: Vec<ConditionMetrics>,
}

/// How to run an evaluation.
#[derive(Debug)]
pub struct EvalOptions<'a> {
    /// Worker threads (≥ 1).
    pub threads: usize,
    /// MJCF scene.
    pub scene: &'a Path,
    /// Action set.
    pub actions: ActionSet,
    /// Set to stop early (Ctrl-C): workers finish their episode and the result is incomplete.
    pub cancel: &'a AtomicBool,
}

pub(crate) fn poses(env: &PushEnv) -> Poses {
    let s = env.sim();
    Poses {
        gripper: s.grip_pos(),
        object_pos: s.object_pos(),
        object_quat: s.object_quat(),
        goal: env.goal(),
    }
}

/// One played episode: poses at reset, its transitions, how it ended, and every observation
/// and next observation row-major (for the values).
struct Played {
    start: Poses,
    transitions: Vec<EvalTransition>,
    end: task::EndReason,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
}

/// Plays one episode, `choose` picking each action and `step` applying it.
fn play_with(
    env: &mut WorkerEnv,
    cond: &Condition,
    seed: u64,
    mut choose: impl FnMut(&[f32]) -> Result<Action, EvalError>,
) -> Result<Played, EvalError> {
    let mut obs = env.observed().reset(seed, cond)?;
    let mut pixels = env.recorded();
    let start = poses(env.state());
    let (mut all_obs, mut all_next, mut out) = (Vec::new(), Vec::new(), Vec::new());
    let end = loop {
        let a = choose(&obs)?;
        let mut s = env.observed().step(a.as_ref())?;
        all_obs.extend_from_slice(&obs);
        all_next.extend_from_slice(&s.obs);
        let next_pixels = env.recorded();
        let record = match (&pixels, &next_pixels) {
            (None, _) | (_, None) => EvalTransition::of(&obs, a, &s, env.state()),
            // A pixel policy's record is the state's (obs_hash, next_obs_hash) and its frames'.
            (Some((state, at)), Some((next_state, next))) => {
                let observed = std::mem::replace(&mut s.obs, next_state.clone());
                let mut record = EvalTransition::of(state, a, &s, env.state());
                record.pixels_hash = Some([*at, *next]);
                s.obs = observed;
                record
            }
        };
        out.push(record);
        if let Some(end) = s.info.end {
            break end;
        }
        (obs, pixels) = (s.obs, next_pixels);
    };
    Ok(Played { start, transitions: out, end, obs: all_obs, next_obs: all_next })
}

/// One worker's values, as [`Values`] builds them.
enum WorkerValues {
    None,
    Q(Box<dyn ValueModel + Send>),
    Critics(Box<dyn CriticModel + Send>),
}

/// One worker's policy and values, as [`Actor`] builds them.
struct Worker {
    policy: Box<dyn Policy + Send>,
    values: WorkerValues,
}

impl Worker {
    fn new(actor: Actor<'_>) -> Self {
        let values = match actor.values {
            Values::None => WorkerValues::None,
            Values::Q(f) => WorkerValues::Q(f()),
            Values::Critics(f) => WorkerValues::Critics(f()),
        };
        Self { policy: (actor.policy)(), values }
    }

    /// Plays one episode of `cond` from `seed` and attaches its values, if any.
    fn play(
        &mut self,
        env: &mut WorkerEnv,
        cond: &Condition,
        seed: u64,
        id: u64,
    ) -> Result<(Poses, Vec<EvalTransition>, task::EndReason), EvalError> {
        let failed = |message: String| EvalError::Policy { episodes: format!("episode {id}"), message };
        let policy = &mut self.policy;
        policy.reset(seed);
        let mut p = play_with(env, cond, seed, |obs| policy.act(obs).map_err(failed))?;
        let n = p.transitions.len();
        match &mut self.values {
            WorkerValues::None => {}
            WorkerValues::Q(v) => {
                let q = v.q_values(&p.obs, n);
                let q_std = v.q_std();
                let b = v.bootstrap(&p.next_obs, n);
                attach_values(&mut p.transitions, &q, q_std.as_deref(), &b, v.gamma());
            }
            WorkerValues::Critics(c) => {
                let actions: Vec<f32> =
                    p.transitions.iter().flat_map(|t| t.action.vector().unwrap_or(&[]).to_vec()).collect();
                let rewards: Vec<f64> = p.transitions.iter().map(|t| t.reward).collect();
                let terminated: Vec<bool> = p.transitions.iter().map(|t| t.terminated).collect();
                let v = c
                    .values(&p.obs, &actions, &rewards, &p.next_obs, &terminated, n, seed)
                    .map_err(failed)?;
                if v.len() != n {
                    return Err(failed(format!("critics returned {} rows for {n} transitions", v.len())));
                }
                attach_critic_values(&mut p.transitions, v, c.gamma());
            }
        }
        Ok((p.start, p.transitions, p.end))
    }
}

/// Fills every transition's values of one finished episode, the only place the evaluator's TD
/// target and realised return are computed (the checkpoint path and the batched path share it).
///
/// `q` is `Q_online(s_t, ·)` row-major (`n × A`), `q_std` the spread of each of its predicted
/// returns (distributional values only), `b[t]` is `(B(s_{t+1}), the action B chose)`.
/// `y = r + γ·(1 − terminated)·B(s')`, `δ = y − Q_online(s, a)`, and `G_t` runs backwards from
/// the episode's end: bootstrapped with `B` at a truncation, 0 after a termination.
pub(crate) fn attach_values(
    out: &mut [EvalTransition],
    q: &[f64],
    q_std: Option<&[f64]>,
    b: &[(f64, usize)],
    gamma: f64,
) {
    let n = out.len();
    if n == 0 {
        return;
    }
    let na = q.len() / n;
    let next_values: Vec<f64> = b.iter().map(|&(v, _)| v).collect();
    let realised = realised_returns(out, &next_values, gamma);
    for (t, tr) in out.iter_mut().enumerate() {
        let q_all = q[t * na..(t + 1) * na].to_vec();
        let online_q = tr.action.index().map_or(f64::NAN, |a| q_all[a]);
        let value_std = q_std.and_then(|s| tr.action.index().map(|a| s[t * na + a]));
        let (next_value, bootstrap_action) = b[t];
        let greedy_action = argmax(&q_all);
        tr.values = Some(TransitionValues {
            q_all: Some(q_all),
            value_std,
            critic_q: None,
            bootstrap_action: Some(bootstrap_action),
            bootstrap_next_action: None,
            greedy_action: Some(greedy_action),
            ..td_values(tr, online_q, next_value, gamma, realised[t])
        });
    }
}

/// The continuous counterpart of [`attach_values`]: `online_q` is the first critic's value
/// (the learner's own δ is against it), `B` what the learner bootstraps with; the TD target
/// and realised return are computed by the same code.
pub(crate) fn attach_critic_values(out: &mut [EvalTransition], values: Vec<CriticValues>, gamma: f64) {
    let next_values: Vec<f64> = values.iter().map(|v| v.next_value).collect();
    let realised = realised_returns(out, &next_values, gamma);
    for ((tr, v), g) in out.iter_mut().zip(values).zip(realised) {
        let online_q = v.critic_q.first().copied().unwrap_or(f64::NAN);
        tr.values = Some(TransitionValues {
            critic_q: Some(v.critic_q),
            bootstrap_next_action: Some(v.next_action),
            ..td_values(tr, online_q, v.next_value, gamma, g)
        });
    }
}

/// `G_t` of every step of one finished episode, backwards from its end: bootstrapped with the
/// last `B` at a truncation, 0 after a termination.
fn realised_returns(out: &[EvalTransition], next_values: &[f64], gamma: f64) -> Vec<f64> {
    let n = out.len();
    let mut realised = vec![0.0; n];
    let Some(last) = out.last() else { return realised };
    let mut g = if last.truncated { next_values[n - 1] } else { 0.0 };
    for t in (0..n).rev() {
        g = out[t].reward + gamma * g;
        realised[t] = g;
    }
    realised
}

/// The TD quantities of one transition: `γ·(1 − terminated)·B` and `r + that` through the
/// project's one TD formula ([`gym::td_target`]), `δ = y − online_q`; the action-set specific
/// fields empty.
fn td_values(
    tr: &EvalTransition,
    online_q: f64,
    next_value: f64,
    gamma: f64,
    realised_return: f64,
) -> TransitionValues {
    let bootstrap = gym::td_target(0.0, gamma, tr.terminated, next_value);
    let target_y = gym::td_target(tr.reward, gamma, tr.terminated, next_value);
    TransitionValues {
        q_all: None,
        critic_q: None,
        online_q,
        next_value,
        bootstrap_action: None,
        bootstrap_next_action: None,
        bootstrap,
        target_y,
        td_error: target_y - online_q,
        greedy_action: None,
        realised_return,
        value_std: None,
    }
}

/// Index of the largest value, the first on ties (as the learner's greedy action).
pub(crate) fn argmax(row: &[f64]) -> usize {
    (0..row.len()).fold(0, |best, i| if row[i] > row[best] { i } else { best })
}

/// Runs every episode of `panel` with `actor` and computes the report. `on_episode` sees each
/// episode in (condition, seed) order (to write the audit log); `on_progress` gets (done, total).
/// Values of the other kind than `opts.actions` (Q-values over a box, critics over a discrete
/// set) are refused before any episode runs; a policy's action of the wrong kind fails the
/// episode that took it, with the env's error.
pub fn evaluate(
    panel: &Panel,
    actor: Actor<'_>,
    opts: &EvalOptions<'_>,
    on_episode: &mut dyn FnMut(&Episode, &Condition) -> Result<(), String>,
    on_progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, EvalError> {
    let refuse = |values: &str| EvalError::Policy {
        episodes: "no episodes".into(),
        message: format!(
            "{values} cannot describe the action set {} ({})",
            opts.actions.name(),
            opts.actions.space()
        ),
    };
    match actor.values {
        Values::Q(_) if opts.actions.is_continuous() => return Err(refuse("Q-values over discrete actions")),
        Values::Critics(_) if !opts.actions.is_continuous() => return Err(refuse("critics of a box action")),
        _ => {}
    }
    let total = panel.episodes();
    let n_seeds = panel.seeds.len();
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel::<Result<Episode, EvalError>>();
    let mut accumulators: Vec<Accumulator> =
        panel.conditions.iter().map(|_| Accumulator::default()).collect();
    let mut done = 0usize;
    let mut failure: Option<EvalError> = None;
    let summary = actor.values.summary();
    let gamma = summary.as_ref().map(|s| s.gamma);
    let source = summary.map(|s| s.bootstrap_source);
    // A pixel policy's renderer is made once here, so a missing GL context or a frame the
    // scene cannot hold is one named error before any episode, and the report names who drew.
    let renderer = match actor.pixels {
        None => None,
        Some(_) => match WorkerEnv::new(opts, actor.pixels)? {
            WorkerEnv::Pixels(mut p) => Some(p.gl_identity().unwrap_or_else(|| "unknown".into())),
            WorkerEnv::State(_) => None,
        },
    };

    std::thread::scope(|scope| {
        for _ in 0..opts.threads.max(1) {
            let tx = tx.clone();
            let next = &next;
            scope.spawn(move || {
                let mut env = match WorkerEnv::new(opts, actor.pixels) {
                    Ok(e) => e,
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return;
                    }
                };
                let mut worker = Worker::new(actor);
                loop {
                    if opts.cancel.load(Ordering::SeqCst) {
                        return;
                    }
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= total {
                        return;
                    }
                    let (c, s) = (i / n_seeds, i % n_seeds);
                    let seed = panel.seeds[s];
                    let r = worker.play(&mut env, &panel.conditions[c], seed, i as u64).map(
                        |(start, transitions, end)| Episode {
                            condition: c,
                            seed,
                            id: i as u64,
                            start,
                            transitions,
                            end,
                        },
                    );
                    let failed = r.is_err();
                    if tx.send(r).is_err() || failed {
                        return;
                    }
                }
            });
        }
        drop(tx);
        // Consume in index order: buffer what arrives early.
        let mut pending: BTreeMap<u64, Episode> = BTreeMap::new();
        let mut want = 0u64;
        for r in rx {
            match r {
                Err(e) => {
                    opts.cancel.store(true, Ordering::SeqCst);
                    failure.get_or_insert(e);
                }
                Ok(ep) => {
                    pending.insert(ep.id, ep);
                    while let Some(ep) = pending.remove(&want) {
                        let cond = &panel.conditions[ep.condition];
                        if failure.is_none()
                            && let Err(msg) = on_episode(&ep, cond)
                        {
                            opts.cancel.store(true, Ordering::SeqCst);
                            failure = Some(EvalError::Audit(msg));
                        }
                        accumulators[ep.condition].add(&ep, opts.actions);
                        want += 1;
                        done += 1;
                        on_progress(done, total);
                    }
                }
            }
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let name = (actor.policy)().name().to_string();
    let mut report = finish_report(panel, accumulators, done, name, opts.actions, gamma, source)?;
    if let (Some(identity), Some(pixels)) = (renderer, actor.pixels) {
        report.provenance.insert("renderer".into(), identity);
        report.provenance.insert("observation".into(), pixels.label());
    }
    Ok(report)
}

/// The report from the per-condition accumulators: shared by every way of running a panel, so
/// a row means the same whichever path produced it. `Err(Interrupted)` unless every episode ran.
pub(crate) fn finish_report(
    panel: &Panel,
    accumulators: Vec<Accumulator>,
    done: usize,
    policy: String,
    actions: ActionSet,
    gamma: Option<f64>,
    bootstrap_source: Option<String>,
) -> Result<EvalReport, EvalError> {
    let total = panel.episodes();
    if done < total {
        return Err(EvalError::Interrupted { done, total });
    }
    let conditions = panel
        .conditions
        .iter()
        .zip(accumulators)
        .enumerate()
        .map(|(i, (c, a))| a.finish(&c.name, i as u64))
        .collect();
    Ok(EvalReport {
        format: "pushbench-eval-v1".into(),
        complete: true,
        panel: panel.name.clone(),
        panel_hash: panel.hash.clone(),
        seeds: panel.seeds.clone(),
        policy,
        action_set: actions.name().into(),
        spec_version: task::SPEC_VERSION.into(),
        mujoco_version: sim::MUJOCO_VERSION.into(),
        gamma,
        bootstrap_source,
        provenance: BTreeMap::new(),
        conditions,
    })
}

#[derive(Default)]
pub(crate) struct Accumulator {
    episodes: u64,
    transitions: u64,
    successes: u64,
    returns: Vec<f64>,
    terms: [f64; 5],
    collisions: u64,
    spikes: u64,
    length: u64,
    td: Vec<f64>,
    bias: Vec<f64>,
    max_q: Vec<f64>,
    value_std: Vec<f64>,
    within_std: u64,
    has_values: bool,
    actions: BTreeMap<String, u64>,
    ends: BTreeMap<String, u64>,
}

impl Accumulator {
    pub(crate) fn add(&mut self, ep: &Episode, actions: ActionSet) {
        self.episodes += 1;
        self.successes += u64::from(ep.end == task::EndReason::Success);
        *self.ends.entry(ep.end.name().into()).or_default() += 1;
        let mut ret = 0.0;
        for t in &ep.transitions {
            self.transitions += 1;
            self.length += 1;
            ret += t.reward;
            for (acc, v) in self.terms.iter_mut().zip(t.terms.as_array()) {
                *acc += v;
            }
            self.collisions += u64::from(t.terms.collision != 0.0);
            self.spikes += u64::from(t.terms.force_spike != 0.0);
            if let Some(a) = t.action.index() {
                let name = actions.get(a).map(|a| a.name).unwrap_or("?");
                *self.actions.entry(name.into()).or_default() += 1;
            }
            if let Some(v) = &t.values {
                self.has_values = true;
                self.td.push(v.td_error);
                self.bias.push(v.online_q - v.realised_return);
                if let Some(sd) = v.value_std {
                    self.value_std.push(sd);
                    self.within_std += u64::from((v.realised_return - v.online_q).abs() <= sd);
                }
                // A continuous learner's action is its actor's maximiser of Q_1.
                self.max_q.push(match &v.q_all {
                    Some(q) => q.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    None => v.online_q,
                });
            }
        }
        self.returns.push(ret);
        for a in actions.actions() {
            self.actions.entry(a.name.into()).or_default();
        }
    }

    pub(crate) fn finish(self, name: &str, index: u64) -> ConditionMetrics {
        let n = self.episodes.max(1) as f64;
        let (lo, hi) = wilson(self.successes, self.episodes);
        let (mean, rlo, rhi) = bootstrap_mean(&self.returns, 2000, index);
        let named = |q: [f64; 6]| -> BTreeMap<String, f64> {
            crate::stats::QUANTILE_LEVELS.iter().zip(q).map(|((k, _), v)| ((*k).to_string(), v)).collect()
        };
        let abs: Vec<f64> = self.td.iter().map(|d| d.abs()).collect();
        let avg = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        ConditionMetrics {
            condition: name.into(),
            episodes: self.episodes,
            transitions: self.transitions,
            successes: self.successes,
            success_rate: self.successes as f64 / n,
            success_ci95: [lo, hi],
            return_mean: mean,
            return_ci95: [rlo, rhi],
            reward_terms: RewardTerms::NAMES
                .iter()
                .zip(self.terms)
                .map(|(k, v)| ((*k).to_string(), v / n))
                .collect(),
            collisions_per_episode: self.collisions as f64 / n,
            force_spikes_per_episode: self.spikes as f64 / n,
            mean_length: self.length as f64 / n,
            td_error_quantiles: self.has_values.then(|| named(quantiles(&self.td))),
            abs_td_error_quantiles: self.has_values.then(|| named(quantiles(&abs))),
            value_bias: self.has_values.then(|| avg(&self.bias)),
            mean_max_q: self.has_values.then(|| avg(&self.max_q)),
            value_std: (!self.value_std.is_empty()).then(|| avg(&self.value_std)),
            return_within_std: (!self.value_std.is_empty())
                .then(|| self.within_std as f64 / self.value_std.len() as f64),
            action_histogram: self.actions,
            end_reasons: self.ends,
        }
    }
}
