//! `runs::evaluate` of DDPG/TD3/SAC checkpoints on real push-v1 (`planar-box`): the one-pass
//! evaluator's metrics are recomputed here from the audit log's continuous records alone
//! (value bias from each episode's own discounted return, |δ| from reward, γ, B and the first
//! critic), the record carries the action vector, every critic's value and what B is; the pass
//! does not depend on the thread count; and a learner on the other kind of action set is
//! refused naming both.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("runs-eval-continuous-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `configs/NAME.toml` shrunk to seconds (16-unit layers, 800 steps, learning from step 100).
fn small_config(dir: &Path, name: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join(format!("configs/{name}.toml"))).unwrap();
    let mut table: toml::Table = text.parse().unwrap();
    table.insert("total_timesteps".into(), 800.into());
    table.insert("learning_starts".into(), 100.into());
    table.insert("batch_size".into(), 32.into());
    if table.contains_key("actor_hidden") {
        for key in ["actor_hidden", "critic_hidden"] {
            table.insert(key.into(), toml::Value::Array(vec![16.into(), 16.into()]));
        }
        table["replay"].as_table_mut().unwrap().insert("capacity".into(), 1000.into());
    }
    let path = dir.join(format!("{name}-small.toml"));
    std::fs::write(&path, toml::to_string(&table).unwrap()).unwrap();
    path
}

fn train(config: &Path, out: &Path) -> PathBuf {
    let opts = runs::TrainOptions {
        eval_every: 0,
        eval_seeds: 1,
        checkpoint_every: 800,
        log_every: 400,
        scene: root().join(sim::DEFAULT_SCENE),
        audit_every: 0,
        ..runs::TrainOptions::default()
    };
    let target = runs::TrainTarget::New(runs::NewRun { seed: 3, ..runs::NewRun::new(config, out) });
    runs::train(&target, &opts, &mut runs::Silent, &AtomicBool::new(false)).unwrap()
}

fn eval_opts(out: &Path, threads: usize) -> runs::EvalOptions {
    runs::EvalOptions {
        threads,
        scene: root().join(sim::DEFAULT_SCENE),
        ..runs::EvalOptions::new(&root().join("panels/smoke.toml"), out)
    }
}

fn evaluate(run: &Path, opts: &runs::EvalOptions) -> Result<eval::EvalReport, String> {
    runs::evaluate(
        &runs::PolicySpec::Checkpoint(run.to_path_buf()),
        opts,
        None,
        &mut runs::Silent,
        &AtomicBool::new(false),
    )
    .map_err(|e| runs::error_chain(&e))
}

/// Linear-interpolation quantile of sorted values (numpy's default), written here so the
/// check does not reuse the evaluator's.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

#[test]
fn continuous_metrics_are_recomputable_from_the_audit_records_alone() {
    let dir = tmp("recompute");
    for (name, twins, source) in [
        ("td3", 2, "min of 2 target critics at the smoothed target actor's action"),
        ("sac", 2, "min of 2 target critics at a policy sample, minus alpha·log pi"),
        ("ddpg", 1, "target critic at the target actor's action"),
    ] {
        let run = train(&small_config(&dir, name), &dir.join(format!("{name}-run")));
        let out = dir.join(format!("{name}-eval"));
        let report = evaluate(&run, &eval_opts(&out, 2)).unwrap();
        assert_eq!(report.action_set, "planar-box");
        assert_eq!(report.policy, name);
        assert_eq!(report.bootstrap_source.as_deref(), Some(source));
        let gamma = report.gamma.unwrap();
        let log = audit::read_audit(out.join("audit.mcap")).unwrap();
        assert!(log.completeness.complete, "{name}: {:?}", log.completeness);
        let expected: u64 = report.conditions.iter().map(|c| c.transitions).sum();
        assert_eq!(log.transitions.len() as u64, expected, "{name}");

        // Per condition: |δ| and Q − G from the record fields, G from the rewards backwards.
        let mut by_condition: BTreeMap<String, BTreeMap<u64, Vec<&audit::TransitionRecord>>> =
            BTreeMap::new();
        for r in &log.transitions {
            assert!(r.action_id.is_none() && r.action_name.is_none() && r.q_all.is_none(), "{name}: {r:?}");
            let a = r.action.as_ref().expect("continuous record carries the action vector");
            assert_eq!(a.len(), 2);
            assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)), "{name}: actor output outside the box {a:?}");
            let critics = r.critic_q.as_ref().unwrap();
            assert_eq!(critics.len(), twins, "{name}");
            assert_eq!(r.online_q, Some(critics[0]), "{name}: online_q is the first critic");
            assert_eq!(r.bootstrap_next_action.as_ref().map(Vec::len), Some(2));
            assert_eq!(r.bootstrap_source.as_deref(), Some(source));
            by_condition.entry(r.condition.clone()).or_default().entry(r.episode).or_default().push(r);
        }
        for c in &report.conditions {
            let mut abs_td = Vec::new();
            let mut bias = Vec::new();
            for steps in by_condition[&c.condition].values() {
                let last = steps.last().unwrap();
                let mut g = if last.truncated { last.next_value.unwrap() } else { 0.0 };
                let mut returns = vec![0.0; steps.len()];
                for t in (0..steps.len()).rev() {
                    g = steps[t].reward + gamma * g;
                    returns[t] = g;
                }
                for (r, g) in steps.iter().zip(returns) {
                    let q = r.online_q.unwrap();
                    let y = r.reward + if r.terminated { 0.0 } else { gamma * r.next_value.unwrap() };
                    abs_td.push((y - q).abs());
                    bias.push(q - g);
                }
            }
            abs_td.sort_by(f64::total_cmp);
            let mean_bias = bias.iter().sum::<f64>() / bias.len() as f64;
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + b.abs());
            let got = c.value_bias.unwrap();
            assert!(
                close(got, mean_bias),
                "{name} {}: value bias {got} vs recomputed {mean_bias}",
                c.condition
            );
            let abs_q = c.abs_td_error_quantiles.as_ref().unwrap();
            for (key, level) in [("p50", 0.5), ("p95", 0.95), ("p99", 0.99)] {
                let (got, want) = (abs_q[key], quantile(&abs_td, level));
                assert!(close(got, want), "{name} {} |δ| {key}: {got} vs recomputed {want}", c.condition);
            }
            assert!(c.action_histogram.is_empty(), "{name}: a continuous set has no action names");
        }
        // The audit log's own verifier agrees with every record.
        let verify = audit::verify(&log.transitions);
        assert!(verify.failures.is_empty(), "{name}: {:?}", &verify.failures[..verify.failures.len().min(3)]);
    }
}

#[test]
fn a_continuous_pass_is_the_same_for_any_thread_count_and_twice() {
    let dir = tmp("threads");
    let run = train(&small_config(&dir, "sac"), &dir.join("run"));
    let passes: Vec<(String, Vec<u8>)> = [1, 3, 1]
        .iter()
        .enumerate()
        .map(|(i, &threads)| {
            let out = dir.join(format!("eval-{i}"));
            let report = evaluate(&run, &eval_opts(&out, threads)).unwrap();
            (
                serde_json::to_string(&report.conditions).unwrap(),
                std::fs::read(out.join("audit.mcap")).unwrap(),
            )
        })
        .collect();
    assert_eq!(passes[0], passes[1], "1 vs 3 threads");
    assert_eq!(passes[0], passes[2], "the same pass twice (SAC's sampled B is seeded by the episode)");
}

#[test]
fn a_learner_on_the_other_kind_of_action_set_is_refused_naming_both() {
    let dir = tmp("refuse");
    let td3 = train(&small_config(&dir, "td3"), &dir.join("td3"));
    let dqn = train(&root().join("tests/fixtures/tiny-dqn.toml"), &dir.join("dqn"));
    for (run, set, learner) in [(&td3, "planar-9", "td3"), (&dqn, "planar-box", "dqn")] {
        let opts = runs::EvalOptions { action_set: Some(set.into()), ..eval_opts(&dir.join("out"), 1) };
        let e = evaluate(run, &opts).unwrap_err();
        assert!(e.contains(learner) && e.contains(set), "{e}");
    }
    // A DQN checkpoint on a discrete set of another size: refused naming both sets.
    let opts = runs::EvalOptions { action_set: Some("planar-5".into()), ..eval_opts(&dir.join("out"), 1) };
    let e = evaluate(&dqn, &opts).unwrap_err();
    assert!(e.contains("planar-9") && e.contains("planar-5"), "{e}");
}
