//! The one-pass evaluator on real MuJoCo: metrics co-computed from the same transitions,
//! independent of thread count, values absent (not zero) for policies without them, and the TD
//! bookkeeping (termination stops the bootstrap, truncation bootstraps) as docs/push-v1.md
//! defines it.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use eval::{EvalOptions, Panel, ValueModel, evaluate};
use gym::Policy;
use task::{ActionSet, RandomPolicy, ScriptedPolicy};

fn panel(text: &str) -> Panel {
    Panel::parse(text, Path::new("<test>")).unwrap()
}

const SMALL: &str = r#"
name = "t"
seeds = [1000, 1001, 1002, 1003]
[[condition]]
name = "nominal"
[[condition]]
name = "slippery"
friction_scale = 0.3
"#;

fn run(
    p: &Panel,
    threads: usize,
    policy: &(dyn Fn() -> Box<dyn Policy + Send> + Sync),
    values: Option<eval::ValueFactory<'_>>,
) -> (eval::EvalReport, Vec<eval::Episode>) {
    let cancel = AtomicBool::new(false);
    let scene = sim::default_scene_path();
    let opts = EvalOptions { threads, scene: &scene, actions: ActionSet::Planar9, cancel: &cancel };
    let mut episodes = Vec::new();
    let report = evaluate(
        p,
        eval::Actor { policy, values: values.into(), pixels: None },
        &opts,
        &mut |ep, _| {
            episodes.push(ep.clone());
            Ok(())
        },
        &mut |_, _| {},
    )
    .unwrap();
    (report, episodes)
}

fn scripted() -> Box<dyn Policy + Send> {
    Box::new(ScriptedPolicy::new(ActionSet::Planar9))
}

#[test]
fn scripted_rows_are_co_computed_and_values_are_absent() {
    let p = panel(SMALL);
    let (r, episodes) = run(&p, 2, &scripted, None);
    assert!(r.complete);
    assert_eq!(r.conditions.len(), 2);
    for (i, c) in r.conditions.iter().enumerate() {
        let eps: Vec<_> = episodes.iter().filter(|e| e.condition == i).collect();
        assert_eq!(c.episodes as usize, eps.len());
        let successes = eps.iter().filter(|e| e.end == task::EndReason::Success).count();
        assert_eq!(c.successes as usize, successes);
        let transitions: usize = eps.iter().map(|e| e.transitions.len()).sum();
        assert_eq!(c.transitions as usize, transitions);
        let returns: f64 = eps.iter().flat_map(|e| &e.transitions).map(|t| t.reward).sum();
        assert!((c.return_mean - returns / eps.len() as f64).abs() < 1e-12);
        assert_eq!(c.action_histogram.values().sum::<u64>() as usize, transitions);
        assert!(c.td_error_quantiles.is_none() && c.value_bias.is_none() && c.mean_max_q.is_none());
        assert!(c.success_ci95[0] <= c.success_rate && c.success_rate <= c.success_ci95[1]);
        let terms: f64 = c.reward_terms.values().sum();
        assert!((terms - c.return_mean).abs() < 1e-9, "terms sum to the return");
    }
    assert!(r.conditions[0].success_rate >= 0.75, "scripted nominal {}", r.conditions[0].success_rate);
    let md = eval::output::markdown(&r);
    assert!(md.contains("| nominal |") && md.contains("absent"), "{md}");
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let p = panel(SMALL);
    let random = || -> Box<dyn Policy + Send> { Box::new(RandomPolicy::new(ActionSet::Planar9)) };
    let (a, ea) = run(&p, 1, &random, None);
    let (b, eb) = run(&p, 2, &random, None);
    assert_eq!(serde_json::to_string(&a).unwrap(), serde_json::to_string(&b).unwrap());
    assert_eq!(ea, eb);
    assert_eq!(ea.iter().map(|e| e.id).collect::<Vec<_>>(), (0..8).collect::<Vec<_>>(), "in panel order");
}

/// Q(s, a) = c + k·a for every state: B = max = c + k·(A−1) (plain).
struct Affine {
    c: f64,
    k: f64,
    gamma: f64,
}

impl ValueModel for Affine {
    fn gamma(&self) -> f64 {
        self.gamma
    }
    fn q_values(&mut self, _obs: &[f32], n: usize) -> Vec<f64> {
        (0..n).flat_map(|_| (0..9).map(|a| self.c + self.k * a as f64)).collect()
    }
    fn bootstrap(&mut self, _next: &[f32], n: usize) -> Vec<(f64, usize)> {
        vec![(self.c + self.k * 8.0, 8); n]
    }
    fn bootstrap_source(&self) -> &'static str {
        "target"
    }
}

#[test]
fn td_errors_bootstrap_through_truncation_and_not_through_termination() {
    let p = panel(SMALL);
    let make = || -> Box<dyn ValueModel + Send> { Box::new(Affine { c: 0.5, k: 0.01, gamma: 0.9 }) };
    let policy = || -> Box<dyn Policy + Send> { Box::new(RandomPolicy::new(ActionSet::Planar9)) };
    let (r, mut episodes) = run(&p, 2, &policy, Some(&make));
    // The random policy hits the time limit; the scripted one reaches the goal (termination).
    episodes.extend(run(&p, 2, &scripted, Some(&make)).1);
    let b = 0.5 + 0.08;
    let mut saw = (false, false);
    for ep in &episodes {
        for t in &ep.transitions {
            let v = t.values.as_ref().unwrap();
            let q = 0.5 + 0.01 * t.action.index().unwrap() as f64;
            assert_eq!(v.online_q, q);
            assert_eq!(v.greedy_action, Some(8));
            let expect_boot = if t.terminated { 0.0 } else { 0.9 * b };
            assert!((v.bootstrap - expect_boot).abs() < 1e-12);
            assert!((v.td_error - (t.reward + expect_boot - q)).abs() < 1e-12);
        }
        let last = ep.transitions.last().unwrap();
        let v = last.values.as_ref().unwrap();
        if last.truncated {
            saw.0 = true;
            // G at a truncation is bootstrapped with B.
            assert!((v.realised_return - (last.reward + 0.9 * b)).abs() < 1e-12);
        }
        if last.terminated {
            saw.1 = true;
            assert!((v.realised_return - last.reward).abs() < 1e-12);
        }
        // G_t = r_t + γ G_{t+1} along the episode.
        for w in ep.transitions.windows(2) {
            let (g0, g1) = (
                w[0].values.as_ref().unwrap().realised_return,
                w[1].values.as_ref().unwrap().realised_return,
            );
            assert!((g0 - (w[0].reward + 0.9 * g1)).abs() < 1e-9);
        }
    }
    assert!(saw.0, "the random policy should hit the time limit at least once");
    assert!(saw.1, "the scripted policy should reach the goal (a termination) at least once");
    let c = &r.conditions[0];
    assert!(c.td_error_quantiles.is_some() && c.value_bias.is_some());
    assert!((c.mean_max_q.unwrap() - b).abs() < 1e-12);
    assert_eq!(r.gamma, Some(0.9));
}

/// [`Affine`] with distributional values: action `a`'s predicted return has std `s·(a + 1)`.
struct Spread {
    affine: Affine,
    s: f64,
    rows: usize,
}

impl ValueModel for Spread {
    fn gamma(&self) -> f64 {
        self.affine.gamma
    }
    fn q_values(&mut self, obs: &[f32], n: usize) -> Vec<f64> {
        self.rows = n;
        self.affine.q_values(obs, n)
    }
    fn bootstrap(&mut self, next: &[f32], n: usize) -> Vec<(f64, usize)> {
        self.affine.bootstrap(next, n)
    }
    fn bootstrap_source(&self) -> &'static str {
        "target"
    }
    fn q_std(&mut self) -> Option<Vec<f64>> {
        Some((0..self.rows).flat_map(|_| (0..9).map(|a| self.s * (a + 1) as f64)).collect())
    }
    fn has_spread(&self) -> bool {
        true
    }
}

/// The spread columns: each transition carries the std of its taken action's predicted return,
/// and the condition's `value_std` and `return_within_std` are their mean and the fraction of
/// |G_t − Q(s_t, a_t)| ≤ std, recomputed here from the transitions; a scalar model has neither.
#[test]
fn distributional_spread_is_the_taken_actions_std_and_its_calibration() {
    let p = panel(SMALL);
    let make = || -> Box<dyn ValueModel + Send> {
        Box::new(Spread { affine: Affine { c: 0.5, k: 0.01, gamma: 0.9 }, s: 0.02, rows: 0 })
    };
    let policy = || -> Box<dyn Policy + Send> { Box::new(RandomPolicy::new(ActionSet::Planar9)) };
    let (r, episodes) = run(&p, 2, &policy, Some(&make));
    for (index, c) in r.conditions.iter().enumerate() {
        let (mut stds, mut within) = (Vec::new(), 0usize);
        for ep in episodes.iter().filter(|e| e.condition == index) {
            for t in &ep.transitions {
                let v = t.values.as_ref().unwrap();
                let sd = 0.02 * (t.action.index().unwrap() + 1) as f64;
                assert_eq!(v.value_std, Some(sd));
                stds.push(sd);
                within += usize::from((v.realised_return - v.online_q).abs() <= sd);
            }
        }
        let mean = stds.iter().sum::<f64>() / stds.len() as f64;
        assert!((c.value_std.unwrap() - mean).abs() < 1e-12, "{}", c.condition);
        assert_eq!(c.return_within_std, Some(within as f64 / stds.len() as f64));
    }
    assert!(r.conditions.iter().any(|c| c.return_within_std.unwrap() > 0.0), "some G within the spread");
    let md = eval::output::markdown(&r);
    assert!(md.contains("| value std | G within std |"), "{md}");
    let csv = eval::output::csv(&r);
    assert!(csv.lines().next().unwrap().ends_with(",value_std,return_within_std"), "{csv}");
    // A scalar model: absent, and its outputs carry no spread column or key.
    let scalar = || -> Box<dyn ValueModel + Send> { Box::new(Affine { c: 0.5, k: 0.01, gamma: 0.9 }) };
    let (r, _) = run(&p, 2, &policy, Some(&scalar));
    assert!(r.conditions.iter().all(|c| c.value_std.is_none() && c.return_within_std.is_none()));
    let json = serde_json::to_string(&r).unwrap();
    assert!(
        !json.contains("value_std")
            && !eval::output::csv(&r).contains("value_std")
            && !eval::output::markdown(&r).contains("value std")
    );
}

#[test]
fn a_cancelled_evaluation_is_incomplete_not_passed_off_as_done() {
    let p = panel(SMALL);
    let cancel = AtomicBool::new(true);
    let scene = sim::default_scene_path();
    let opts = EvalOptions { threads: 1, scene: &scene, actions: ActionSet::Planar9, cancel: &cancel };
    let err = evaluate(
        &p,
        eval::Actor { policy: &scripted, values: eval::Values::None, pixels: None },
        &opts,
        &mut |_, _| Ok(()),
        &mut |_, _| {},
    )
    .unwrap_err();
    assert!(matches!(err, eval::EvalError::Interrupted { done: 0, total: 8 }), "{err}");
}

/// Tuning never sees the evaluation seeds: the tuning panel (training-time evaluation and
/// tuning sweeps) shares no seed with any published panel, and its seeds are the ones the
/// training loop uses.
#[test]
fn tuning_seeds_are_disjoint_from_every_published_panel() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let tune = Panel::load(root.join("panels/tune.toml")).unwrap();
    assert_eq!(tune.seeds.first(), Some(&eval::TUNING_SEED_START));
    assert_eq!(tune.seeds.len(), 50);
    // Every panel in panels/ is published except the tuning panel itself and CI's smoke panel.
    let published: Vec<_> = std::fs::read_dir(root.join("panels"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| !p.ends_with("tune.toml") && !p.ends_with("smoke.toml"))
        .collect();
    assert!(published.iter().any(|p| p.ends_with("default.toml")), "{published:?}");
    for published in published {
        let published = published.display();
        let p = Panel::load(published.to_string()).unwrap();
        let shared: Vec<_> = p.seeds.iter().filter(|s| tune.seeds.contains(s)).collect();
        assert!(shared.is_empty(), "{published} shares seeds {shared:?} with panels/tune.toml");
    }
    for sweep in ["sweeps/tune-a.toml", "sweeps/tune-b.toml", "sweeps/tune-c.toml"] {
        let text = std::fs::read_to_string(root.join(sweep)).unwrap();
        assert!(text.contains("panel = \"panels/tune.toml\""), "{sweep} must be scored on the tuning panel");
    }
}

/// Holds still: every episode runs to the time limit.
struct Hold;
impl Policy for Hold {
    fn act(&mut self, _obs: &[f32]) -> Result<gym::Action, String> {
        Ok(gym::Action::Index(0))
    }
    fn name(&self) -> &str {
        "hold"
    }
}

/// Value bias as a number, from the definition: with Q ≡ c everywhere and a policy that holds
/// still (reward 0 at every step, truncation at T = 100), G_t = γ^(T−t)·c, so the bias
/// mean_t (c − G_t) is c·(1 − (1/T)·Σ_{k=1..T} γ^k) = 0.5·(1 − 0.9·(1 − 0.9¹⁰⁰)/(0.1·100)).
#[test]
fn value_bias_of_a_constant_q_under_holding_is_the_closed_form_number() {
    let p = panel(SMALL);
    let make = || -> Box<dyn ValueModel + Send> { Box::new(Affine { c: 0.5, k: 0.0, gamma: 0.9 }) };
    let hold = || -> Box<dyn Policy + Send> { Box::new(Hold) };
    let (r, episodes) = run(&p, 2, &hold, Some(&make));
    let rewards: f64 = episodes.iter().flat_map(|e| &e.transitions).map(|t| t.reward.abs()).sum();
    // The gripper settles by a few µm after reset: rewards are ~1e-6, not exactly 0, and they
    // move the bias by at most their sum per episode.
    assert!(rewards < 1e-4, "holding at home should earn (almost) nothing, got Σ|r| = {rewards}");
    let expected = 0.5 * (1.0 - 0.9 * (1.0 - 0.9f64.powi(100)) / (0.1 * 100.0));
    assert!((expected - 0.4550).abs() < 1e-4, "closed form {expected}");
    for c in &r.conditions {
        assert_eq!(c.mean_length, 100.0);
        let bias = c.value_bias.unwrap();
        assert!((bias - expected).abs() < 1e-5, "{}: value bias {bias}, expected {expected}", c.condition);
    }
}

/// One policy trait for every action set: the scripted policy plays `planar-box` through the
/// same pass, an action of the other kind fails the evaluation with the env's error naming the
/// set, and values of the other kind are refused before any episode runs.
#[test]
fn actions_and_values_of_the_other_kind_are_named_errors() {
    let p = panel(SMALL);
    let cancel = AtomicBool::new(false);
    let scene = sim::default_scene_path();
    let boxed = EvalOptions { threads: 1, scene: &scene, actions: ActionSet::PlanarBox, cancel: &cancel };
    let scripted_box = || -> Box<dyn Policy + Send> { Box::new(ScriptedPolicy::new(ActionSet::PlanarBox)) };
    let plain = eval::Actor { policy: &scripted_box, values: eval::Values::None, pixels: None };
    let r = evaluate(&p, plain, &boxed, &mut |_, _| Ok(()), &mut |_, _| {}).unwrap();
    assert!(r.complete && r.action_set == "planar-box" && r.policy == "scripted");
    assert!(r.conditions.iter().all(|c| c.action_histogram.is_empty() && c.value_bias.is_none()));

    let hold = || -> Box<dyn Policy + Send> { Box::new(Hold) };
    let wrong_kind = eval::Actor { policy: &hold, values: eval::Values::None, pixels: None };
    let err = evaluate(&p, wrong_kind, &boxed, &mut |_, _| Ok(()), &mut |_, _| {}).unwrap_err();
    assert!(err.to_string().contains("planar-box") && err.to_string().contains("action id 0"), "{err}");

    let make = || -> Box<dyn ValueModel + Send> { Box::new(Affine { c: 0.5, k: 0.0, gamma: 0.9 }) };
    let q_on_box = eval::Actor { policy: &scripted_box, values: eval::Values::Q(&make), pixels: None };
    let mut episodes = 0;
    let err = evaluate(
        &p,
        q_on_box,
        &boxed,
        &mut |_, _| {
            episodes += 1;
            Ok(())
        },
        &mut |_, _| {},
    )
    .unwrap_err();
    assert!(err.to_string().contains("Q-values") && err.to_string().contains("Box(-1, 1, (2,))"), "{err}");
    assert_eq!(episodes, 0, "refused before any episode");
}

/// Every published evaluation's panel hash is what its panel file hashes to now: fields added
/// to conditions later (lighting) must leave the panels that do not use them, and so every
/// published result's identity, unchanged.
#[test]
fn published_panel_hashes_still_match_their_panel_files() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut checked = 0;
    let mut stack = vec![root.join("results")];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            if path.file_name().is_none_or(|n| n != "metrics.json") {
                continue;
            }
            let metrics: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            let name = metrics["panel"].as_str().unwrap();
            let panel = Panel::load(root.join("panels").join(format!("{name}.toml"))).unwrap();
            assert_eq!(metrics["panel_hash"].as_str(), Some(panel.hash.as_str()), "{}", path.display());
            checked += 1;
        }
    }
    assert!(checked >= 100, "only {checked} published metrics.json found");
}
