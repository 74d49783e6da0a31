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
//!
//! A continuous action set (`planar-box`) is played the same way through the same
//! [`BatchPolicy::decide`]: the policy returns an action vector per row and, with values, each
//! of its `k` critics' `Q_i(s, π(s))` *of the action it returned*. Because that
//! action is the one taken, round `t`'s row is `Q_i(s_t, a_t)` (the continuous record's
//! `critic_q`; `online_q` is the first critic), and `B(s_{t+1})` is `min_i Q_i(s_{t+1},
//! π(s_{t+1}))` of the next round's row, at the action returned there (its
//! `bootstrap_next_action`): the policy's own value of the next state, with no target network,
//! no smoothing noise and no entropy term (bootstrap source `"policy"` again). The final
//! observation's extra round supplies the last `B` and its action, which is not stepped.

//!
//! A policy that observes pixels ([`BatchOptions::pixels`]) is shown, beside each row's state,
//! the episode's last frames through its own condition's camera and light, stacked
//! (`task::pixels`). One renderer draws every live episode on the calling thread (an EGL context
//! stays on the thread that made it; the physics still steps on the worker threads); each
//! transition keeps the hash of the frames shown at `s` and `s'`.

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;

use gym::{Action, Env};
use task::PushEnv;
use task::pixels::{FrameStack, PixelConfig};

use crate::evaluate::{
    Accumulator, CriticValues, EvalOptions, EvalTransition, attach_critic_values, attach_values,
    finish_report, poses,
};
use crate::{Episode, EvalError, EvalReport, Panel};

/// `bootstrap_source` of a batched evaluation with values: `B(s′)` is the max of the values the
/// policy itself returned for `s′` (a continuous policy: the min over its critics of the values
/// it returned for `s′` at its own action there).
pub const BATCH_BOOTSTRAP_SOURCE: &str = "policy";

/// What a batch policy returns for `n` observations, in either kind of action set.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchDecision {
    /// One action per observation, of the action set's space: an index of a discrete set, or a
    /// `planar-box` vector as the policy chose it (the env clips a value outside the box, as in
    /// training, and the audit keeps the chosen one).
    pub actions: Vec<Action>,
    /// The policy's values, row-major `n × width`, when it has them: `Q(s, ·)` in a discrete
    /// set (`width` = its number of actions), or each of its critics' `Q_i(s, a)` of the
    /// returned action in `planar-box` (`width` = its number of critics).
    pub values: Option<Vec<f64>>,
    /// Values per row (≥ 1 when `values` is given).
    pub width: usize,
}

/// A policy called once per round with every live episode's observation, in any action set.
pub trait BatchPolicy {
    /// Decides for `n` observations (`obs` is `n × obs_dim`, row-major; `pixels`, with
    /// [`BatchOptions::pixels`], each row's stacked frames, `n × stacked_len` bytes).
    /// `episodes[i]` is the panel episode id of row `i` (`condition × seeds + seed index`). An
    /// `Err` stops the evaluation and is reported with the episode ids of the batch; an action
    /// outside the set's space is refused naming its episode.
    fn decide(
        &mut self,
        obs: &[f32],
        pixels: Option<&[u8]>,
        n: usize,
        episodes: &[u64],
    ) -> Result<BatchDecision, String>;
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
    /// The policy also observes pixels: each episode's last frames through its actual camera,
    /// stacked (`task::pixels`), rendered on the calling thread by one renderer for all.
    pub pixels: Option<PixelConfig>,
}

impl Default for BatchOptions {
    fn default() -> Self {
        Self { max_live: 1024, gamma: 0.99, pixels: None }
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
    /// `Q(s_t, ·)` of each step, when the policy has values (continuous: each critic's
    /// `Q_i(s_t, a_t)`), the final observation's row included once it came.
    q_rows: Vec<f64>,
    /// Continuous: the action vector returned at each round, the final observation's included
    /// (the one its `B` was computed at).
    actions: Vec<f32>,
    /// Set once the episode ended: it waits one more round for the values of its final
    /// observation (values mode) before it is finished.
    end: Option<task::EndReason>,
    /// Its stacked frames, when the policy observes pixels.
    frames: Option<FrameStack>,
    /// The hash of each stacked observation so far (at reset, then after each step).
    pixel_hashes: Vec<u64>,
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
    // A continuous set is decided with vectors; how many critics its values have is known
    // from the first answer with values.
    let action_dim = opts.actions.action_dim();
    let mut critics: Option<usize> = None;
    let new_env = || -> Result<PushEnv, EvalError> {
        let sim = sim::Sim::load(opts.scene).map_err(task::TaskError::from)?;
        Ok(PushEnv::with_scene(sim, opts.actions)?)
    };
    // One renderer draws every episode's frames (each through its own condition's view).
    let mut renderer = match batch.pixels {
        Some(config) => {
            let env = new_env()?;
            let renderer = task::pixels::renderer_for(&env, config)?;
            spare.push(env);
            Some((renderer, config))
        }
        None => None,
    };
    let renderer_identity =
        renderer.as_mut().map(|(r, _)| r.gl_identity().unwrap_or_else(|| "unknown".into()));

    while done < total {
        if opts.cancel.load(Ordering::SeqCst) {
            break;
        }
        // Fill free slots in episode order.
        while live.len() < batch.max_live.max(1) && next_id < total {
            let (c, s) = (next_id / n_seeds, next_id % n_seeds);
            let mut env = match spare.pop() {
                Some(e) => e,
                None => new_env()?,
            };
            let seed = panel.seeds[s];
            let obs = env.reset(seed, &panel.conditions[c])?;
            let start = poses(&env);
            let mut pixel_hashes = Vec::new();
            let frames = match &mut renderer {
                Some((r, config)) => {
                    let mut stack = FrameStack::new(*config);
                    pixel_hashes.push(gym::stable_hash(stack.start(env.render(r)?)));
                    Some(stack)
                }
                None => None,
            };
            live.push(Live {
                id: next_id as u64,
                condition: c,
                seed,
                env,
                obs,
                start,
                transitions: Vec::new(),
                q_rows: Vec::new(),
                actions: Vec::new(),
                end: None,
                frames,
                pixel_hashes,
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
        let pixels: Option<Vec<u8>> = renderer.as_ref().map(|_| {
            live.iter()
                .flat_map(|l| l.frames.as_ref().map_or(&[][..], FrameStack::stacked).iter().copied())
                .collect()
        });
        let decision = policy
            .decide(&obs, pixels.as_deref(), n, &ids)
            .map_err(|message| EvalError::Policy { episodes: describe(&ids), message })?;
        // Values per row of `q_rows`: one per action (discrete), one per critic (continuous),
        // the same on every call.
        let width = match action_dim {
            None => n_actions,
            Some(_) if decision.values.is_none() => critics.unwrap_or(0),
            Some(_) => {
                let k = decision.width;
                if *critics.get_or_insert(k) != k {
                    return Err(EvalError::Policy {
                        episodes: describe(&ids),
                        message: format!(
                            "returned the values of {k} critics after {} on earlier calls",
                            critics.unwrap_or(k)
                        ),
                    });
                }
                k
            }
        };
        check_decision(&decision, opts.actions.space(), width, &ids, &live)?;
        let returned_values = decision.values.is_some();
        if let Some(q) = &decision.values {
            for (i, l) in live.iter_mut().enumerate() {
                l.q_rows.extend_from_slice(&q[i * width..(i + 1) * width]);
            }
        }
        if action_dim.is_some() {
            for (l, a) in live.iter_mut().zip(&decision.actions) {
                l.actions.extend_from_slice(a.vector().unwrap_or_default());
            }
        }
        let taken = decision.actions;
        let values = *has_values.get_or_insert(returned_values);
        if values != returned_values {
            return Err(EvalError::Policy {
                episodes: describe(&ids),
                message: "returned Q-values on some calls and not on others".into(),
            });
        }
        // Step every episode still running, on `threads` workers (each episode's result
        // depends on its own env only, so the thread count changes nothing).
        let stepping: Vec<bool> = live.iter().map(|l| l.end.is_none()).collect();
        step_all(&mut live, taken, threads)?;
        if let Some((r, _)) = &mut renderer {
            // The new frame of every episode that stepped (an ended one's final frame too: its
            // values are asked for once more).
            for (l, _) in live.iter_mut().zip(&stepping).filter(|(_, s)| **s) {
                let frame = l.env.render(r)?;
                if let Some(stack) = &mut l.frames {
                    l.pixel_hashes.push(gym::stable_hash(stack.push(frame)));
                }
            }
        }

        // Finish what is complete: without values at once, with values one round after the
        // end (its final row now has Q). Keep the panel order for the audit.
        let mut still = Vec::with_capacity(live.len());
        for mut l in live.drain(..) {
            let Some(end) = l.end else {
                still.push(l);
                continue;
            };
            let steps = l.transitions.len();
            if values && l.q_rows.len() < (steps + 1) * width {
                still.push(l);
                continue;
            }
            match (values, action_dim) {
                (false, _) => {}
                (true, None) => {
                    let b: Vec<(f64, usize)> = (1..=steps)
                        .map(|t| {
                            let row = &l.q_rows[t * n_actions..(t + 1) * n_actions];
                            let a = crate::evaluate::argmax(row);
                            (row[a], a)
                        })
                        .collect();
                    attach_values(&mut l.transitions, &l.q_rows[..steps * n_actions], None, &b, batch.gamma);
                }
                (true, Some(dim)) => {
                    let critic_values = policy_critic_values(&l.q_rows, &l.actions, steps, width, dim);
                    attach_critic_values(&mut l.transitions, critic_values, batch.gamma);
                }
            }
            if l.frames.is_some() {
                for (t, tr) in l.transitions.iter_mut().enumerate() {
                    tr.pixels_hash = Some([l.pixel_hashes[t], l.pixel_hashes[t + 1]]);
                }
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
    let mut report =
        finish_report(panel, accumulators, done, policy.name().to_string(), opts.actions, gamma, source)?;
    if let Some(identity) = renderer_identity {
        // Images are part of what the policy was scored on: who drew them is part of the result.
        report.provenance.insert("renderer".into(), identity);
    }
    Ok(report)
}

/// Advances every running episode by its action; ended ones (waiting for values) are skipped.
fn step_all(live: &mut [Live], actions: Vec<Action>, threads: usize) -> Result<(), EvalError> {
    let chunk = live.len().div_ceil(threads).max(1);
    let mut actions = actions.into_iter();
    let results: Vec<Result<(), EvalError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = live
            .chunks_mut(chunk)
            .map(|ls| {
                let acts: Vec<Action> = actions.by_ref().take(ls.len()).collect();
                scope.spawn(move || -> Result<(), EvalError> {
                    for (l, a) in ls.iter_mut().zip(acts) {
                        if l.end.is_some() {
                            continue;
                        }
                        let s = l.env.step(a.as_ref())?;
                        l.transitions.push(EvalTransition::of(&l.obs, a, &s, &l.env));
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

/// The critic values of one finished continuous episode of `steps` transitions from the rows
/// the policy returned (`q_rows`: `(steps + 1) × critics`, `actions`: `(steps + 1) × dim`):
/// step `t`'s `critic_q` is row `t` (the values of the action it took), its `B` the smallest
/// critic of row `t + 1`, at the action returned there.
fn policy_critic_values(
    q_rows: &[f64],
    actions: &[f32],
    steps: usize,
    critics: usize,
    dim: usize,
) -> Vec<CriticValues> {
    let row = |t: usize| &q_rows[t * critics..(t + 1) * critics];
    (0..steps)
        .map(|t| CriticValues {
            critic_q: row(t).to_vec(),
            next_value: row(t + 1).iter().copied().fold(f64::INFINITY, f64::min),
            next_action: actions[(t + 1) * dim..(t + 2) * dim].to_vec(),
        })
        .collect()
}

/// Refuses a decision of the wrong length, an action outside the set's space (through the one
/// action check, [`gym::ActionSpace::check`]) or values of the wrong shape or not finite,
/// naming the episode. A discrete row whose episode ended is asked for its values only, so its
/// action is not checked; a `planar-box` row's action there is the one `B` is computed at.
fn check_decision(
    d: &BatchDecision,
    space: gym::ActionSpace,
    width: usize,
    ids: &[u64],
    live: &[Live],
) -> Result<(), EvalError> {
    let n = ids.len();
    let bad = |message: String| EvalError::Policy { episodes: describe(ids), message };
    let at =
        |i: usize, message: String| EvalError::Policy { episodes: format!("episode {}", ids[i]), message };
    if d.actions.len() != n {
        return Err(bad(format!("returned {} actions for a batch of {n} observations", d.actions.len())));
    }
    for (i, a) in d.actions.iter().enumerate() {
        if live[i].end.is_some() && space.is_discrete() {
            continue;
        }
        space.check(a.as_ref()).map_err(|e| at(i, e.to_string()))?;
    }
    let Some(q) = &d.values else { return Ok(()) };
    let (per_row, value) = if space.is_discrete() {
        ("actions", "Q-value for action")
    } else {
        ("critics", "the value of critic")
    };
    if width == 0 || q.len() != n * width {
        return Err(bad(format!(
            "returned {} values for a batch of {n} observations × {width} {per_row} (expected {})",
            q.len(),
            n * width
        )));
    }
    match q.iter().position(|v| !v.is_finite()) {
        Some(k) => Err(at(k / width, format!("{value} {} is {}", k % width, q[k]))),
        None => Ok(()),
    }
}

/// "episodes 3–7" style description of a batch, short for large batches.
fn describe(ids: &[u64]) -> String {
    match ids {
        [] => "no episodes".into(),
        [one] => format!("episode {one}"),
        [first, .., last] => format!("episodes {first}…{last} (a batch of {})", ids.len()),
    }
}

#[cfg(test)]
mod tests {
    //! The continuous batched path against the per-episode evaluator on real MuJoCo: a batch
    //! policy returning `(π(s), Q_i(s, π(s)))` gives exactly the episodes and metrics of the same
    //! actor evaluated per episode with a [`CriticModel`] whose `B(s′)` is `min_i Q_i(s′, π(s′))`
    //! at `π(s′)` — what the module doc says the batched path computes.

    use std::path::Path;
    use std::sync::atomic::AtomicBool;

    use task::ActionSet;

    use super::*;
    use crate::evaluate::{CriticModel, CriticValues};
    use gym::Policy;

    const PANEL: &str = r#"
name = "t"
seeds = [1000, 1001]
[[condition]]
name = "nominal"
[[condition]]
name = "low-friction"
friction_scale = 0.3
"#;

    /// A state-dependent actor that leaves the box (the env clips) and two critics of (s, a).
    fn actor(obs: &[f32]) -> Vec<f32> {
        // obj_minus_grip (x, y), scaled so the push towards the object leaves the box.
        vec![20.0 * obs[13], 20.0 * obs[14] - 0.1]
    }

    fn critics(obs: &[f32], a: &[f32]) -> Vec<f64> {
        let s: f64 = obs.iter().map(|&v| f64::from(v)).sum();
        vec![0.1 * s + f64::from(a[0]), 0.05 * s - f64::from(a[1]) * f64::from(obs[13])]
    }

    struct Actor;
    impl Policy for Actor {
        fn name(&self) -> &str {
            "linear"
        }
        fn act(&mut self, obs: &[f32]) -> Result<Action, String> {
            Ok(Action::Vector(actor(obs)))
        }
    }

    struct Critics;
    impl CriticModel for Critics {
        fn gamma(&self) -> f64 {
            0.9
        }
        fn values(
            &mut self,
            obs: &[f32],
            actions: &[f32],
            _: &[f64],
            next_obs: &[f32],
            _: &[bool],
            n: usize,
            _: u64,
        ) -> Result<Vec<CriticValues>, String> {
            let d = obs.len() / n;
            Ok((0..n)
                .map(|t| {
                    let next = &next_obs[t * d..(t + 1) * d];
                    let next_action = actor(next);
                    CriticValues {
                        critic_q: critics(&obs[t * d..(t + 1) * d], &actions[t * 2..(t + 1) * 2]),
                        next_value: critics(next, &next_action).into_iter().fold(f64::INFINITY, f64::min),
                        next_action,
                    }
                })
                .collect())
        }
        fn bootstrap_source(&self) -> String {
            BATCH_BOOTSTRAP_SOURCE.into()
        }
    }

    struct Batch {
        values: bool,
    }
    impl BatchPolicy for Batch {
        fn decide(
            &mut self,
            obs: &[f32],
            _: Option<&[u8]>,
            n: usize,
            _: &[u64],
        ) -> Result<BatchDecision, String> {
            let rows: Vec<&[f32]> = obs.chunks(obs.len() / n).collect();
            let actions: Vec<Vec<f32>> = rows.iter().map(|o| actor(o)).collect();
            let q: Vec<f64> = rows.iter().zip(&actions).flat_map(|(o, a)| critics(o, a)).collect();
            let actions = actions.into_iter().map(Action::Vector).collect();
            Ok(BatchDecision { actions, values: self.values.then_some(q), width: 2 })
        }
        fn name(&self) -> &str {
            "linear"
        }
    }

    type Played = (EvalReport, Vec<Episode>);

    fn options<'a>(threads: usize, scene: &'a Path, cancel: &'a AtomicBool) -> EvalOptions<'a> {
        EvalOptions { threads, scene, actions: ActionSet::PlanarBox, cancel }
    }

    fn per_episode(values: bool) -> Played {
        let (panel, cancel, scene) = (
            Panel::parse(PANEL, Path::new("<test>")).unwrap(),
            AtomicBool::new(false),
            sim::default_scene_path(),
        );
        let policy = || -> Box<dyn Policy + Send> { Box::new(Actor) };
        let make = || -> Box<dyn CriticModel + Send> { Box::new(Critics) };
        let mut eps = Vec::new();
        let actor = crate::Actor {
            policy: &policy,
            values: if values { crate::Values::Critics(&make) } else { crate::Values::None },
            pixels: None,
        };
        let report = crate::evaluate(
            &panel,
            actor,
            &options(2, &scene, &cancel),
            &mut |e, _| {
                eps.push(e.clone());
                Ok(())
            },
            &mut |_, _| {},
        )
        .unwrap();
        (report, eps)
    }

    fn batched(values: bool, max_live: usize, threads: usize) -> Result<Played, EvalError> {
        let (panel, cancel, scene) = (
            Panel::parse(PANEL, Path::new("<test>")).unwrap(),
            AtomicBool::new(false),
            sim::default_scene_path(),
        );
        let mut eps = Vec::new();
        let report = evaluate_batched(
            &panel,
            &mut Batch { values },
            &options(threads, &scene, &cancel),
            &BatchOptions { max_live, gamma: 0.9, pixels: None },
            &mut |e, _| {
                eps.push(e.clone());
                Ok(())
            },
            &mut |_, _| {},
        )?;
        Ok((report, eps))
    }

    #[test]
    fn continuous_batches_equal_the_per_episode_actor_with_the_documented_bootstrap() {
        for values in [true, false] {
            let want = per_episode(values);
            for (max_live, threads) in [(64, 2), (3, 1)] {
                let got = batched(values, max_live, threads).unwrap();
                assert_eq!(got.1, want.1, "episodes, values {values}, max_live {max_live}");
                assert_eq!(got.0, want.0, "report, values {values}, max_live {max_live}");
            }
            let first = &want.1[0].transitions;
            assert_eq!(first[0].values.is_some(), values);
            assert!(
                want.1.iter().flat_map(|e| &e.transitions).any(|t| t.action.vector().unwrap()[0].abs() > 1.0)
            );
        }
    }

    #[test]
    fn a_policy_of_the_other_kind_is_refused_naming_it() {
        let (panel, cancel, scene) = (
            Panel::parse(PANEL, Path::new("<test>")).unwrap(),
            AtomicBool::new(false),
            sim::default_scene_path(),
        );
        let err = evaluate_batched(
            &panel,
            &mut Batch { values: false },
            &EvalOptions { threads: 1, scene: &scene, actions: ActionSet::Planar9, cancel: &cancel },
            &BatchOptions::default(),
            &mut |_, _| Ok(()),
            &mut |_, _| {},
        )
        .unwrap_err();
        let err = err.to_string();
        assert!(
            err.contains("episode 0") && err.contains("does not belong to the action space Discrete(9)"),
            "{err}"
        );
    }
}
