//! Rainbow's parts end to end on real push-v1: a short run with prioritized replay, a dueling
//! C51 head, noisy nets and 3-step double-Q trains, writes a training audit whose rows carry
//! their priority and importance weight, and its checkpoint evaluates with the predicted
//! return's spread in every record and every condition's row, recomputed here from the log.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

const RAINBOW: &str = "double_q = true\nn_step = 3\nhead = \"dueling\"\nvalue = \"c51\"\n\
    atoms = 21\nv_min = -2.0\nv_max = 6.0\n";

#[test]
fn a_rainbow_run_audits_priorities_and_evaluates_with_its_spread() {
    let tmp = std::env::temp_dir().join(format!("runs-rainbow-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    let base = std::fs::read_to_string(root().join("tests/fixtures/tiny-dqn.toml")).unwrap();
    let mut table: toml::Table = format!("{RAINBOW}{base}").parse().unwrap();
    table.insert("total_timesteps".into(), 1500.into());
    let replay: toml::Table = "enabled = true\ncapacity = 2000\nkind = \"prioritized\"\nalpha = 0.5\n\
        beta_start = 0.4\nbeta_end = 1.0\npriority_eps = 1e-6"
        .parse()
        .unwrap();
    table.insert("replay".into(), replay.into());
    let noisy: toml::Table = "kind = \"noisy\"\nsigma0 = 0.5".parse().unwrap();
    table.insert("exploration".into(), noisy.into());
    let config = tmp.join("rainbow.toml");
    std::fs::write(&config, toml::to_string(&table).unwrap()).unwrap();
    let run = tmp.join("run");
    let train = runs::TrainOptions {
        eval_every: 1500,
        eval_seeds: 1,
        checkpoint_every: 1500,
        audit_every: 100,
        audit_rows: 8,
        scene: root().join(sim::DEFAULT_SCENE),
        ..runs::TrainOptions::default()
    };
    let never = AtomicBool::new(false);
    let new = runs::NewRun { seed: 3, ..runs::NewRun::new(&config, &run) };
    runs::train(&runs::TrainTarget::New(new), &train, &mut runs::Silent, &never)
        .unwrap_or_else(|e| panic!("{}", runs::error_chain(&e)));

    // The training audit: every sampled row has a priority |δ| + ε and a weight in (0, 1],
    // the batch's largest weight exactly 1.
    let log = std::fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .expect("a training audit log");
    let rows = audit::read_audit(&log).unwrap().transitions;
    assert!(rows.len() >= 2 * 8, "{} rows", rows.len());
    for r in &rows {
        let (p, w) = (r.priority.expect("priority"), r.importance_weight.expect("importance weight"));
        assert!(p > 0.0 && p.is_finite(), "{p}");
        assert!(w > 0.0 && w <= 1.0, "{w}");
    }
    assert!(rows.iter().any(|r| r.importance_weight.unwrap() < 1.0), "β < 1 weights differ");

    // The evaluation: the spread of the predicted return, per record and per condition.
    let out = tmp.join("eval");
    let opts = runs::EvalOptions {
        scene: root().join(sim::DEFAULT_SCENE),
        threads: 2,
        ..runs::EvalOptions::new(&root().join("panels/smoke.toml"), &out)
    };
    let report =
        runs::evaluate(&runs::PolicySpec::Checkpoint(run.clone()), &opts, None, &mut runs::Silent, &never)
            .unwrap();
    let records = audit::read_audit(out.join("audit.mcap")).unwrap().transitions;
    assert!(audit::verify(&records).failures.is_empty(), "the TD targets recompute");
    for c in &report.conditions {
        let mine: Vec<&audit::TransitionRecord> =
            records.iter().filter(|r| r.condition == c.condition).collect();
        let stds: Vec<f64> = mine.iter().map(|r| r.value_std.expect("value_std in every record")).collect();
        assert!(stds.iter().all(|&s| s > 0.0 && s <= 4.0), "a std on the [−2, 6] support: {stds:?}");
        let mean = stds.iter().sum::<f64>() / stds.len() as f64;
        assert!((c.value_std.unwrap() - mean).abs() < 1e-9, "{}: {:?} vs {mean}", c.condition, c.value_std);
        let within = c.return_within_std.unwrap();
        assert!((0.0..=1.0).contains(&within), "{within}");
    }
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    assert!(metrics["conditions"][0]["value_std"].is_number(), "{}", metrics["conditions"][0]);
    let _ = std::fs::remove_dir_all(&tmp);
}
