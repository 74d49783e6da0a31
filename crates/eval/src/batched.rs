//! The panel played in lockstep for a policy that acts on a whole batch at once.
//!
//! Why a second driver: a policy living in another runtime (a PyTorch network called from
//! Python) pays a fixed cost per call, so calling it once per episode step — 500 times a step on
//! the default panel — would dominate the evaluation. Here every live episode advances one
//! action per round and the policy sees all their observations as one `n × obs_dim` batch.
//!
//! What does not change: every episode is still played once, from its panel seed, with the same
//! environment; its transitions, values, TD targets and realised returns go through the same
//! [`attach_values`](crate::evaluate) and the same per-condition accumulators as
//! [`evaluate`](crate::evaluate()), and episodes reach `on_episode` in (condition, seed) order, so
//! the metrics and the audit log mean exactly what they mean for a checkpoint.
//!
//! Values: a batch policy may return `Q(s, ·)` with its actions. Then `B(s′)` is
//! `max_a Q(s′, a)` of the values the policy itself returned for `s′` (bootstrap source
//! `"policy"`: the evaluator sees no separate target network), and each episode's final
//! observation is sent once more, in the next round, for its values only (its action is
//! ignored), so a truncated episode bootstraps exactly as docs/push-v1.md says.

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;

use gym::Env;
use task::PushEnv;

use crate::evaluate::{
    Accumulator, EvalOptions, EvalTransition, TakenAction, attach_values, finish_report, poses,
};
use crate::{Episode, EvalError, EvalReport, Panel};

/// `bootstrap_source` of a batched evaluation with values: `B(s′)` is the max of the values the
/// policy itself returned for `s′`.
pub const BATCH_BOOTSTRAP_SOURCE: &str = "policy";

/// What a batch policy returns for `n` observations.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchDecision {
    /// One action id per observation.
    pub actions: Vec<usize>,
    /// `Q(s, ·)` row-major (`n × A`), when the policy has values.
    pub q_values: Option<Vec<f64>>,
}

/// A policy called once per round with every live episode's observation.
pub trait BatchPolicy {
    /// Decides for `n` observations (`obs` is `n × obs_dim`, row-major). `episodes[i]` is the
    /// panel episode id of row `i` (`condition × seeds + seed index`). An `Err` stops the
    /// evaluation and is reported with the episode ids of the batch.
    fn decide(&mut self, obs: &[f32], n: usize, episodes: &[u64]) -> Result<BatchDecision, String>;
    /// A short stable name for tables.
    fn name(&self) -> &str;
}

/// Options of a batched evaluation beyond [`EvalOptions`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchOptions {
    /// At most this many episodes are live at once (the policy's batch size; ≥ 1).
    pub max_live: usize,
    /// γ for the TD targets and realised returns when the policy returns values.
    pub gamma: f64,
}

impl Default for BatchOptions {
    fn default() -> Self {
        Self { max_live: 1024, gamma: 0.99 }
    }
}

/// One live episode: its environment, its transitions so far and its next observation.
struct Live {
    id: u64,
    condition: usize,
    seed: u64,
    env: PushEnv,
    obs: Vec<f32>,
    start: crate::Poses,
    transitions: Vec<EvalTransition>,
    /// `Q(s_t, ·)` of each step, when the policy has values.
    q_rows: Vec<f64>,
    /// Set once the episode ended: it waits one more round for the values of its final
    /// observation (values mode) before it is finished.
    end: Option<task::EndReason>,
}

/// Runs every episode of `panel` with a batch policy; `on_episode` sees each finished episode
/// in (condition, seed) order, `on_progress` gets (done, total).
pub fn evaluate_batched(
    panel: &Panel,
    policy: &mut dyn BatchPolicy,
    opts: &EvalOptions<'_>,
    batch: &BatchOptions,
    on_episode: &mut dyn FnMut(&Episode, &task::Condition) -> Result<(), String>,
    on_progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, EvalError> {
    let total = panel.episodes();
    let n_seeds = panel.seeds.len();
    let n_actions = opts.actions.len();
    let mut accumulators: Vec<Accumulator> =
        panel.conditions.iter().map(|_| Accumulator::default()).collect();
    let mut spare: Vec<PushEnv> = Vec::new();
    let mut live: Vec<Live> = Vec::new();
    let mut next_id = 0usize;
    let mut pending: BTreeMap<u64, Episode> = BTreeMap::new();
    let mut want = 0u64;
    let mut done = 0usize;
    // Unknown until the policy's first answer: does it return values?
    let mut has_values: Option<bool> = None;
    let threads = opts.threads.max(1);

    while done < total {
        if opts.cancel.load(Ordering::SeqCst) {
            break;
        }
        // Fill free slots in episode order.
        while live.len() < batch.max_live.max(1) && next_id < total {
            let (c, s) = (next_id / n_seeds, next_id % n_seeds);
            let mut env = match spare.pop() {
                Some(e) => e,
                None => {
                    let sim = sim::Sim::load(opts.scene).map_err(task::TaskError::from)?;
                    PushEnv::with_scene(sim, opts.actions)?
                }
            };
            let seed = panel.seeds[s];
            let obs = env.reset(seed, &panel.conditions[c])?;
            let start = poses(&env);
            live.push(Live {
                id: next_id as u64,
                condition: c,
                seed,
                env,
                obs,
                start,
                transitions: Vec::new(),
                q_rows: Vec::new(),
                end: None,
            });
            next_id += 1;
        }

        // One policy call for every live row (ended episodes only while their final values
        // are still missing).
        let n = live.len();
        let mut obs = Vec::with_capacity(n * task::obs::OBS_DIM);
        let ids: Vec<u64> = live.iter().map(|l| l.id).collect();
        for l in &live {
            obs.extend_from_slice(&l.obs);
        }
        let decision = policy
            .decide(&obs, n, &ids)
            .map_err(|message| EvalError::Policy { episodes: describe(&ids), message })?;
        check_decision(&decision, n, n_actions, &ids, &live)?;
        let values = *has_values.get_or_insert(decision.q_values.is_some());
        if values != decision.q_values.is_some() {
            return Err(EvalError::Policy {
                episodes: describe(&ids),
                message: "returned Q-values on some calls and not on others".into(),
            });
        }
        if let Some(q) = &decision.q_values {
            for (i, l) in live.iter_mut().enumerate() {
                l.q_rows.extend_from_slice(&q[i * n_actions..(i + 1) * n_actions]);
            }
        }

        // Step every episode still running, on `threads` workers (each episode's result
        // depends on its own env only, so the thread count changes nothing).
        step_all(&mut live, &decision.actions, threads)?;

        // Finish what is complete: without values at once, with values one round after the
        // end (its final row now has Q). Keep the panel order for the audit.
        let mut still = Vec::with_capacity(live.len());
        for mut l in live.drain(..) {
            let Some(end) = l.end else {
                still.push(l);
                continue;
            };
            let steps = l.transitions.len();
            if values && l.q_rows.len() < (steps + 1) * n_actions {
                still.push(l);
                continue;
            }
            if values {
                let b: Vec<(f64, usize)> = (1..=steps)
                    .map(|t| {
                        let row = &l.q_rows[t * n_actions..(t + 1) * n_actions];
                        let a = crate::evaluate::argmax(row);
                        (row[a], a)
                    })
                    .collect();
                attach_values(&mut l.transitions, &l.q_rows[..steps * n_actions], &b, batch.gamma);
            }
            let ep = Episode {
                condition: l.condition,
                seed: l.seed,
                id: l.id,
                start: l.start,
                transitions: std::mem::take(&mut l.transitions),
                end,
            };
            spare.push(l.env);
            pending.insert(ep.id, ep);
        }
        live = still;
        while let Some(ep) = pending.remove(&want) {
            on_episode(&ep, &panel.conditions[ep.condition]).map_err(EvalError::Audit)?;
            accumulators[ep.condition].add(&ep, opts.actions);
            want += 1;
            done += 1;
            on_progress(done, total);
        }
    }
    let (gamma, source) = if has_values == Some(true) {
        (Some(batch.gamma), Some(BATCH_BOOTSTRAP_SOURCE.to_string()))
    } else {
        (None, None)
    };
    finish_report(panel, accumulators, done, policy.name().to_string(), opts.actions, gamma, source)
}

/// Advances every running episode by its action; ended ones (waiting for values) are skipped.
fn step_all(live: &mut [Live], actions: &[usize], threads: usize) -> Result<(), EvalError> {
    let chunk = live.len().div_ceil(threads).max(1);
    let results: Vec<Result<(), EvalError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = live
            .chunks_mut(chunk)
            .zip(actions.chunks(chunk))
            .map(|(ls, acts)| {
                scope.spawn(move || -> Result<(), EvalError> {
                    for (l, &a) in ls.iter_mut().zip(acts) {
                        if l.end.is_some() {
                            continue;
                        }
                        let s = l.env.step(a)?;
                        l.transitions.push(EvalTransition::of(&l.obs, TakenAction::Index(a), &s, &l.env));
                        l.obs = s.obs;
                        l.end = s.info.end;
                    }
                    Ok(())
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or(Err(EvalError::WorkerPanic))).collect()
    });
    results.into_iter().collect()
}

/// Refuses a decision of the wrong shape, an action out of range or a non-finite value, naming
/// the episode.
fn check_decision(
    d: &BatchDecision,
    n: usize,
    n_actions: usize,
    ids: &[u64],
    live: &[Live],
) -> Result<(), EvalError> {
    let bad = |message: String| EvalError::Policy { episodes: describe(ids), message };
    if d.actions.len() != n {
        return Err(bad(format!("returned {} actions for a batch of {n} observations", d.actions.len())));
    }
    for (i, &a) in d.actions.iter().enumerate() {
        if a >= n_actions && live[i].end.is_none() {
            return Err(EvalError::Policy {
                episodes: format!("episode {}", ids[i]),
                message: format!("action {a} is out of range (the action set has {n_actions} actions)"),
            });
        }
    }
    if let Some(q) = &d.q_values {
        if q.len() != n * n_actions {
            return Err(bad(format!(
                "returned {} Q-values for a batch of {n} observations × {n_actions} actions (expected {})",
                q.len(),
                n * n_actions
            )));
        }
        if let Some(k) = q.iter().position(|v| !v.is_finite()) {
            return Err(EvalError::Policy {
                episodes: format!("episode {}", ids[k / n_actions]),
                message: format!("Q-value for action {} is {}", k % n_actions, q[k]),
            });
        }
    }
    Ok(())
}

/// "episodes 3–7" style description of a batch, short for large batches.
fn describe(ids: &[u64]) -> String {
    match ids {
        [] => "no episodes".into(),
        [one] => format!("episode {one}"),
        [first, .., last] => format!("episodes {first}…{last} (a batch of {})", ids.len()),
    }
}
