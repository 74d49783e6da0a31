//! The batched evaluator (one policy call per round for every live episode) against the
//! per-episode one on real MuJoCo: the same episodes, the same transitions, the same values and
//! the same metrics, whatever the batch size or thread count; bad answers are named errors.

use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::AtomicBool;

use eval::{BatchDecision, BatchOptions, BatchPolicy, EvalOptions, EvalReport, Panel, ValueModel};
use gym::Policy;
use task::{ActionSet, ScriptedPolicy};

const PANEL: &str = r#"
name = "t"
seeds = [1000, 1001, 1002]
[[condition]]
name = "nominal"
[[condition]]
name = "camera"
camera_translation = [0.02, 0.0, 0.0]
"#;

fn panel() -> Panel {
    Panel::parse(PANEL, Path::new("<test>")).unwrap()
}

/// A value function that depends on the state (so `B(s′)` differs from `Q(s)`): the same
/// numbers whichever evaluator asks.
fn q_row(obs: &[f32]) -> Vec<f64> {
    let base: f64 = obs.iter().map(|&v| f64::from(v)).sum::<f64>() * 0.1;
    (0..9).map(|a| base + 0.01 * a as f64 * f64::from(obs[13])).collect()
}

/// How a test policy picks actions: the scripted reference, or `hold` forever (every episode
/// truncates, so the bootstrap at a truncation is exercised).
#[derive(Clone, Copy)]
enum Acts {
    Scripted,
    Hold,
}

/// The per-episode policy for `eval::evaluate`.
struct Single(Acts, ScriptedPolicy);
impl Policy for Single {
    fn act(&mut self, obs: &[f32]) -> Result<gym::Action, String> {
        match self.0 {
            Acts::Scripted => self.1.act(obs),
            Acts::Hold => Ok(gym::Action::Index(0)),
        }
    }
    fn reset(&mut self, seed: u64) {
        self.1.reset(seed);
    }
    fn name(&self) -> &str {
        "test"
    }
}

/// The same policy, batched: one scripted instance per panel episode id.
struct Batched {
    acts: Acts,
    values: bool,
    per_episode: HashMap<u64, ScriptedPolicy>,
    calls: usize,
}
impl BatchPolicy for Batched {
    fn decide(
        &mut self,
        obs: &[f32],
        _: Option<&[u8]>,
        n: usize,
        episodes: &[u64],
    ) -> Result<BatchDecision, String> {
        self.calls += 1;
        let dim = obs.len() / n;
        let mut actions = Vec::with_capacity(n);
        let mut q = Vec::new();
        for (i, id) in episodes.iter().enumerate() {
            let row = &obs[i * dim..(i + 1) * dim];
            let p = self.per_episode.entry(*id).or_insert_with(|| ScriptedPolicy::new(ActionSet::Planar9));
            actions.push(match self.acts {
                Acts::Scripted => p.act(row)?.index().ok_or("scripted: not an index")?,
                Acts::Hold => 0,
            });
            q.extend(q_row(row));
        }
        let actions = actions.into_iter().map(gym::Action::Index).collect();
        Ok(BatchDecision { actions, values: self.values.then_some(q), width: 9 })
    }
    fn name(&self) -> &str {
        "test"
    }
}

/// `q_row` as a checkpoint-style value model with `B(s′) = max_a Q(s′, a)`.
struct Values;
impl ValueModel for Values {
    fn gamma(&self) -> f64 {
        0.9
    }
    fn q_values(&mut self, obs: &[f32], n: usize) -> Vec<f64> {
        obs.chunks(obs.len() / n).flat_map(q_row).collect()
    }
    fn bootstrap(&mut self, next_obs: &[f32], n: usize) -> Vec<(f64, usize)> {
        next_obs
            .chunks(next_obs.len() / n)
            .map(|o| {
                let r = q_row(o);
                let a = (0..r.len()).fold(0, |b, i| if r[i] > r[b] { i } else { b });
                (r[a], a)
            })
            .collect()
    }
    fn bootstrap_source(&self) -> &'static str {
        "policy"
    }
}

fn options<'a>(threads: usize, scene: &'a Path, cancel: &'a AtomicBool) -> EvalOptions<'a> {
    EvalOptions { threads, scene, actions: ActionSet::Planar9, cancel }
}

fn per_episode(acts: Acts, values: bool) -> (EvalReport, Vec<eval::Episode>) {
    let (cancel, scene) = (AtomicBool::new(false), sim::default_scene_path());
    let policy =
        move || -> Box<dyn Policy + Send> { Box::new(Single(acts, ScriptedPolicy::new(ActionSet::Planar9))) };
    let make = || -> Box<dyn ValueModel + Send> { Box::new(Values) };
    let mut eps = Vec::new();
    let r = eval::evaluate(
        &panel(),
        eval::Actor {
            policy: &policy,
            values: values.then_some(&make as eval::ValueFactory<'_>).into(),
            pixels: None,
        },
        &options(2, &scene, &cancel),
        &mut |e, _| {
            eps.push(e.clone());
            Ok(())
        },
        &mut |_, _| {},
    )
    .unwrap();
    (r, eps)
}

fn batched(
    acts: Acts,
    values: bool,
    max_live: usize,
    threads: usize,
) -> (EvalReport, Vec<eval::Episode>, usize) {
    let (cancel, scene) = (AtomicBool::new(false), sim::default_scene_path());
    let mut policy = Batched { acts, values, per_episode: HashMap::new(), calls: 0 };
    let mut eps = Vec::new();
    let r = eval::evaluate_batched(
        &panel(),
        &mut policy,
        &options(threads, &scene, &cancel),
        &BatchOptions { max_live, gamma: 0.9, pixels: None },
        &mut |e, _| {
            eps.push(e.clone());
            Ok(())
        },
        &mut |_, _| {},
    )
    .unwrap();
    (r, eps, policy.calls)
}

#[test]
fn batched_scripted_equals_the_per_episode_evaluator() {
    let (want, want_eps) = per_episode(Acts::Scripted, false);
    assert!(want.conditions[0].successes > 0, "the scripted policy should succeed at least once");
    for (max_live, threads) in [(1, 1), (4, 2), (1024, 3)] {
        let (got, eps, _) = batched(Acts::Scripted, false, max_live, threads);
        assert_eq!(eps, want_eps, "episodes (max_live {max_live}, threads {threads})");
        assert_eq!(got, want, "report (max_live {max_live}, threads {threads})");
    }
}

#[test]
fn batched_values_equal_a_value_model_giving_the_same_q_through_termination_and_truncation() {
    for acts in [Acts::Scripted, Acts::Hold] {
        let (mut want, want_eps) = per_episode(acts, true);
        let (got, eps, calls) = batched(acts, true, 1024, 2);
        // One call per round: the longest episode's length plus the round for final values.
        let longest = eps.iter().map(|e| e.transitions.len()).max().unwrap();
        assert_eq!(calls, longest + 1, "one policy call per round for the whole panel");
        assert_eq!(eps, want_eps);
        assert_eq!(got.bootstrap_source.as_deref(), Some("policy"));
        want.bootstrap_source = got.bootstrap_source.clone();
        assert_eq!(got, want);
        let ends: Vec<_> = eps.iter().map(|e| e.transitions.last().unwrap()).collect();
        match acts {
            Acts::Scripted => assert!(ends.iter().any(|t| t.terminated), "a terminated episode was seen"),
            Acts::Hold => assert!(ends.iter().all(|t| t.truncated), "holding truncates every episode"),
        }
    }
}

/// Answers with whatever the test wants, once.
struct Wrong(BatchDecision);
impl BatchPolicy for Wrong {
    fn decide(&mut self, _: &[f32], _: Option<&[u8]>, _: usize, _: &[u64]) -> Result<BatchDecision, String> {
        Ok(self.0.clone())
    }
    fn name(&self) -> &str {
        "wrong"
    }
}

#[test]
fn bad_batch_answers_are_named_errors() {
    let (cancel, scene) = (AtomicBool::new(false), sim::default_scene_path());
    let n = 6; // the whole panel is live at once
    let ids = |ids: &[usize]| ids.iter().map(|&i| gym::Action::Index(i)).collect::<Vec<_>>();
    let decision =
        |actions: Vec<gym::Action>, values: Option<Vec<f64>>| BatchDecision { actions, values, width: 9 };
    let cases = [
        (decision(ids(&[0; 5]), None), "returned 5 actions for a batch of 6"),
        (decision(ids(&[0, 0, 9, 0, 0, 0]), None), "episode 2: action 9 is out of range (valid: 0..9)"),
        (decision(ids(&[0; 6]), Some(vec![0.0; 9 * n - 1])), "expected 54"),
        (
            decision(ids(&[0; 6]), Some((0..9 * n).map(|i| if i == 21 { f64::NAN } else { 0.0 }).collect())),
            "episode 2: Q-value for action 3 is NaN",
        ),
        (
            decision(vec![gym::Action::Vector(vec![1.0, 0.0]); 6], None),
            "episode 0: the action vector [1.0, 0.0] does not belong to the action space Discrete(9)",
        ),
    ];
    for (decision, needle) in cases {
        let err = eval::evaluate_batched(
            &panel(),
            &mut Wrong(decision),
            &options(1, &scene, &cancel),
            &BatchOptions::default(),
            &mut |_, _| Ok(()),
            &mut |_, _| {},
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains(needle), "{needle:?} not in {err:?}");
    }
}
