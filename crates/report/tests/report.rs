//! End-to-end: fake run directories on disk → collect → build → outputs.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use report::{AGGREGATE_CONDITION, Report, ReportError, RunStatus, build, collect, stats};
use serde_json::json;

/// A temporary directory removed on drop.
struct Tmp(PathBuf);

impl Tmp {
    fn new(name: &str) -> Tmp {
        static N: AtomicUsize = AtomicUsize::new(0);
        let p = std::env::temp_dir().join(format!(
            "pushbench-report-{name}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Tmp(p)
    }
    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[derive(Clone)]
struct Spec {
    config: &'static str,
    seed: u64,
    /// (variant, state, error)
    cell: Option<(&'static str, &'static str, Option<&'static str>)>,
    status: &'static str,
    panel_hash: &'static str,
    /// (condition, success rate); `None`: no eval/metrics.json.
    eval: Option<Vec<(&'static str, f64)>>,
    eval_complete: bool,
    values: bool,
    curve: Vec<(u64, f64)>,
}

fn spec(seed: u64, conds: &[(&'static str, f64)]) -> Spec {
    Spec {
        config: "configs/dqn.toml",
        seed,
        cell: None,
        status: "complete",
        panel_hash: "sha256:aaaa",
        eval: Some(conds.to_vec()),
        eval_complete: true,
        values: true,
        curve: vec![(1000, 0.0), (2000, 0.5)],
    }
}

fn write_run(dir: &Path, s: &Spec) {
    std::fs::create_dir_all(dir).unwrap();
    let put = |name: &str, v: serde_json::Value| {
        let p = dir.join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    };
    put(
        "run.json",
        json!({"format":"pushbench-run-v1","spec_version":"push-v1","mujoco_version":"3.17.0",
               "commit":"c0ffee","seed":s.seed,"action_set":"planar-9","config_source":s.config}),
    );
    put("status.json", json!({"state": s.status, "progress": 10, "total": 10}));
    std::fs::write(dir.join("config.toml"), "lr = 0.001\n").unwrap();
    let mut lines = String::new();
    for (step, succ) in &s.curve {
        lines += &format!(
            "{}\n",
            json!({"global_step": step - 500, "charts/epsilon": 0.5, "losses/td_loss": 0.1})
        );
        lines += &format!(
            "{}\n",
            json!({"global_step": step, "eval/success_rate": succ, "eval/episodic_return": 1.0,
                   "eval/episodic_length": 50.0, "eval/seeds": 5})
        );
    }
    std::fs::write(dir.join("metrics.jsonl"), lines).unwrap();
    if let Some((variant, state, error)) = s.cell {
        put(
            "cell.json",
            json!({"sweep":"stabilizers","variant":variant,"seed":s.seed,"state":state,"error":error}),
        );
    }
    if let Some(conds) = &s.eval {
        let q = |scale: f64| {
            s.values.then(|| {
                json!({"p05": 0.01*scale, "p25": 0.05*scale, "p50": 0.1*scale, "p75": 0.2*scale,
                       "p95": 0.5*scale, "p99": 0.9*scale})
            })
        };
        let conditions: Vec<_> = conds
            .iter()
            .map(|(name, succ)| {
                json!({"condition": name, "episodes": 10, "transitions": 400,
                       "successes": (succ * 10.0).round() as u64, "success_rate": succ,
                       "success_ci95": [0.0, 1.0], "return_mean": 2.0 * succ, "return_ci95": [0.0, 3.0],
                       "reward_terms": {"progress": 1.0, "reach": 0.1, "success": 1.0, "collision": 0.0, "force_spike": 0.0},
                       "collisions_per_episode": 0.5, "force_spikes_per_episode": 1.5, "mean_length": 40.0,
                       "td_error_quantiles": q(1.0), "abs_td_error_quantiles": q(1.0 + s.seed as f64),
                       "value_bias": s.values.then_some(0.25), "mean_max_q": s.values.then_some(1.4),
                       "action_histogram": {"hold": 3}, "end_reasons": {"success": 5, "time_limit": 5}})
            })
            .collect();
        put(
            "eval/metrics.json",
            json!({"format":"pushbench-eval-v1","complete":s.eval_complete,"panel":"default",
                   "panel_hash":s.panel_hash,"seeds":[1000,1001],"policy":"dqn","action_set":"planar-9",
                   "spec_version":"push-v1","mujoco_version":"3.17.0","gamma":0.98,"bootstrap_source":"target",
                   "provenance":{"checkpoint":format!("checkpoints/step-{}.safetensors", s.seed),
                                 "checkpoint_sha256":format!("sha256:ck{}", s.seed),"commit":"beef"},
                   "conditions":conditions}),
        );
    }
}

fn cell(variant: &'static str, seed: u64, conds: &[(&'static str, f64)]) -> Spec {
    Spec { cell: Some((variant, "complete", None)), ..spec(seed, conds) }
}

const TWO: [&str; 2] = ["nominal", "heavy"];

fn conds(a: f64, b: f64) -> Vec<(&'static str, f64)> {
    vec![(TWO[0], a), (TWO[1], b)]
}

/// A sweep folder: variant `base` (5 seeds: 3 complete, 1 failed, 1 not evaluated) and
/// `good` (4 seeds, all complete, better everywhere).
fn sweep(root: &Path) -> PathBuf {
    let out = root.join("sweep-out");
    for (i, s) in [0.2, 0.3, 0.25].iter().enumerate() {
        write_run(&out.join(format!("base/seed-{i}")), &cell("base", i as u64, &conds(*s, s / 2.0)));
    }
    write_run(
        &out.join("base/seed-3"),
        &Spec { cell: Some(("base", "failed", Some("NaN in loss"))), eval: None, ..spec(3, &[]) },
    );
    write_run(&out.join("base/seed-4"), &Spec { eval: None, ..cell("base", 4, &[]) });
    for (i, s) in [0.9, 0.8, 0.85, 0.95].iter().enumerate() {
        let mut sp = cell("good", i as u64, &conds(*s, s - 0.1));
        sp.curve = vec![(1000, 0.1 * i as f64), (2000, 0.2 * i as f64), (3000, 0.3)];
        write_run(&out.join(format!("good/seed-{i}")), &sp);
    }
    out
}

fn row<'a>(r: &'a Report, variant: &str, condition: &str) -> &'a report::Row {
    r.panels
        .iter()
        .flat_map(|p| &p.rows)
        .find(|x| x.variant == variant && x.condition == condition)
        .unwrap_or_else(|| panic!("no row {variant} × {condition}"))
}

// ---------------------------------------------------------------- XML checker

/// Balanced tags, quoted attributes, only the five XML entities; panics otherwise.
fn assert_xml(s: &str) {
    assert!(s.starts_with("<svg "), "must start with <svg");
    let check_text = |t: &str| {
        assert!(!t.contains('>'), "raw > in text {t:?}");
        let mut rest = t;
        while let Some(i) = rest.find('&') {
            rest = &rest[i + 1..];
            assert!(
                ["amp;", "lt;", "gt;", "quot;", "apos;"].iter().any(|e| rest.starts_with(e)),
                "bad entity in {t:?}"
            );
        }
    };
    let mut stack: Vec<String> = Vec::new();
    let mut rest = s;
    let mut roots = 0;
    while let Some(i) = rest.find('<') {
        check_text(&rest[..i]);
        if !stack.is_empty() || i == 0 {
        } else {
            assert!(rest[..i].trim().is_empty(), "text outside the root");
        }
        let j = i + rest[i..].find('>').expect("unterminated tag");
        let tag = &rest[i + 1..j];
        assert!(!tag.contains('<'), "< inside tag {tag:?}");
        assert_eq!(tag.matches('"').count() % 2, 0, "unbalanced quotes in {tag:?}");
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(stack.pop().as_deref(), Some(name.trim()), "mismatched </{name}>");
        } else {
            let name: String = tag.chars().take_while(|c| !c.is_whitespace() && *c != '/').collect();
            assert!(
                !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-'),
                "{tag:?}"
            );
            let inner = tag.trim_end_matches('/');
            let attrs = &inner[name.len()..];
            check_text(&attrs.replace('>', ""));
            if stack.is_empty() {
                roots += 1;
            }
            if !tag.ends_with('/') {
                stack.push(name);
            }
        }
        rest = &rest[j + 1..];
    }
    assert!(stack.is_empty(), "unclosed: {stack:?}");
    assert!(rest.trim().is_empty());
    assert_eq!(roots, 1, "one root element");
}

#[test]
fn xml_checker_can_fail() {
    assert_xml("<svg a=\"1\"><g><text>x &amp; y</text></g><line/></svg>\n");
    for bad in [
        "<svg><g></svg>",
        "<svg><g></text></svg>",
        "<svg>a & b</svg>",
        "<svg a=\"1></svg>",
        "<svg></svg><svg></svg>",
    ] {
        assert!(std::panic::catch_unwind(|| assert_xml(bad)).is_err(), "{bad} passed");
    }
}

// ---------------------------------------------------------------- tests

#[test]
fn failed_and_incomplete_runs_are_counted_not_dropped() {
    let t = Tmp::new("counted");
    let out = sweep(t.path());
    let recs = collect(&[out]).unwrap();
    assert_eq!(recs.len(), 9);
    let base: Vec<_> = recs.iter().filter(|r| r.variant == "base").collect();
    assert_eq!(base.iter().map(|r| r.seed).collect::<Vec<_>>(), [0, 1, 2, 3, 4].map(Some));
    assert!(
        matches!(&base[3].status, RunStatus::Failed(m) if m.contains("NaN in loss")),
        "{:?}",
        base[3].status
    );
    assert!(
        matches!(&base[4].status, RunStatus::Incomplete(m) if m.contains("eval/metrics.json")),
        "{:?}",
        base[4].status
    );
    let rep = build(&recs, Some("base")).unwrap();
    for c in TWO.iter().copied().chain([AGGREGATE_CONDITION]) {
        let r = row(&rep, "base", c);
        assert_eq!((r.seeds.used, r.seeds.total, r.seeds.failed, r.seeds.incomplete), (3, 5, 1, 1));
        assert_eq!(r.seeds.describe(), "n = 3 of 5 seeds (1 failed, 1 incomplete)");
        assert_eq!(r.run_dirs.len(), 3);
        assert_eq!(row(&rep, "good", c).seeds.describe(), "n = 4 of 4 seeds");
    }
    assert_eq!(rep.missing.len(), 2);
    assert_eq!((rep.missing[0].seed, rep.missing[0].status.as_str()), (Some(3), "failed"));
    assert_eq!((rep.missing[1].seed, rep.missing[1].status.as_str()), (Some(4), "incomplete"));
    let md = rep.markdown();
    assert!(md.contains("n = 3 of 5 seeds (1 failed, 1 incomplete)"));
    assert!(md.contains("NaN in loss") && md.contains("missing eval/metrics.json"));
    assert!(md.contains("| base | 3 | failed |") && md.contains("| base | 4 | incomplete |"), "{md}");
    let csv = rep.csv();
    let line = csv.lines().find(|l| l.contains(",base,nominal,")).unwrap();
    assert!(line.contains(",false,3,5,1,1,"), "{line}");
    let j: serde_json::Value = serde_json::from_str(&rep.json()).unwrap();
    assert_eq!(j["missing"].as_array().unwrap().len(), 2);
    assert_eq!(j["runs"].as_array().unwrap().len(), 9);
}

#[test]
fn statuses_name_their_reason() {
    let t = Tmp::new("statuses");
    let p = t.path();
    let ok = spec(0, &conds(0.5, 0.5));
    write_run(&p.join("ok"), &ok);
    write_run(&p.join("running"), &Spec { seed: 1, status: "running", ..ok.clone() });
    write_run(&p.join("partial"), &Spec { seed: 2, eval_complete: false, ..ok.clone() });
    write_run(&p.join("nostatus"), &Spec { seed: 3, ..ok.clone() });
    std::fs::remove_file(p.join("nostatus/status.json")).unwrap();
    write_run(&p.join("badjson"), &Spec { seed: 4, ..ok.clone() });
    std::fs::write(p.join("badjson/eval/metrics.json"), "{\"format\": \"pushbench-eval-v1\", oops").unwrap();
    write_run(&p.join("badlines"), &Spec { seed: 5, ..ok.clone() });
    std::fs::write(p.join("badlines/metrics.jsonl"), "{\"global_step\": 1}\n{truncated\n").unwrap();
    write_run(&p.join("badcell"), &Spec { seed: 6, ..ok.clone() });
    std::fs::write(p.join("badcell/cell.json"), "[]").unwrap();

    let recs = collect(&[p.to_path_buf()]).unwrap();
    assert_eq!(recs.len(), 7, "nothing dropped");
    let by = |name: &str| recs.iter().find(|r| r.dir.ends_with(name)).unwrap();
    assert_eq!(by("ok").status, RunStatus::Complete);
    assert_eq!(by("ok").variant, "dqn", "variant from the config_source stem");
    let reason = |name: &str| by(name).status.reason().unwrap().to_string();
    assert!(matches!(by("running").status, RunStatus::Incomplete(_)));
    assert!(reason("running").contains("status.json: state running (10 of 10)"));
    assert!(matches!(by("partial").status, RunStatus::Incomplete(_)));
    assert!(reason("partial").contains("complete = false"));
    assert!(reason("nostatus").contains("missing status.json"));
    let bad = p.join("badjson/eval/metrics.json");
    assert!(matches!(by("badjson").status, RunStatus::Failed(_)));
    assert!(reason("badjson").contains(&bad.display().to_string()), "{}", reason("badjson"));
    assert!(reason("badjson").contains("malformed"));
    assert!(matches!(by("badlines").status, RunStatus::Failed(_)));
    assert!(reason("badlines").contains("metrics.jsonl: line 2"), "{}", reason("badlines"));
    assert!(matches!(by("badcell").status, RunStatus::Failed(_)));
    assert!(reason("badcell").contains("cell.json"));

    let rep = build(&recs, None).unwrap();
    assert_eq!(row(&rep, "dqn", "nominal").seeds.describe(), "n = 1 of 7 seeds (3 failed, 3 incomplete)");
    assert!(rep.markdown().contains(&bad.display().to_string()));
}

#[test]
fn aggregate_and_condition_rows_use_iqm_with_bootstrap() {
    let t = Tmp::new("iqm");
    let p = t.path();
    let scores = [(0.1, 0.0), (0.4, 0.2), (0.5, 0.3), (0.9, 0.8), (0.6, 0.7)];
    for (i, (a, b)) in scores.iter().enumerate() {
        write_run(&p.join(format!("s{i}")), &spec(i as u64, &conds(*a, *b)));
    }
    let rep = build(&collect(&[p.to_path_buf()]).unwrap(), None).unwrap();
    let nominal = row(&rep, "dqn", "nominal");
    // scipy.stats.trim_mean(·, 0.25). n = 5, sorted 0.1 0.4 0.5 0.6 0.9: drop one each end,
    // mean(.4, .5, .6) = 0.5.
    assert!((nominal.success_iqm.value - 0.5).abs() < 1e-12);
    let ci = nominal.success_iqm.ci95;
    assert!(ci[0] < 0.5 && 0.5 < ci[1] && ci[0] >= 0.1 && ci[1] <= 0.9, "{ci:?}");
    // Sorted 0 .2 .3 .7 .8: mean(.2, .3, .7) = 0.4 (fractional weights at the quartiles would
    // give 0.39).
    assert!((row(&rep, "dqn", TWO[1]).success_iqm.value - 0.4).abs() < 1e-12);
    let agg = rep.panels[0].rows.iter().find(|r| r.aggregate).unwrap();
    assert_eq!(agg.condition, AGGREGATE_CONDITION);
    let flat: Vec<f64> = scores.iter().flat_map(|(a, b)| [*a, *b]).collect();
    // n = 10: drop two each end; sorted 0 .1 .2 .3 .4 .5 .6 .7 .8 .9 → mean(.2 … .7) = 0.45.
    assert!((agg.success_iqm.value - 0.45).abs() < 1e-12);
    assert_eq!(stats::iqm(&flat), Some(agg.success_iqm.value));
    let (pt, ci) = stats::stratified_bootstrap_iqm(
        &[scores.iter().map(|s| s.0).collect(), scores.iter().map(|s| s.1).collect()],
        stats::BOOTSTRAP_RESAMPLES,
        stats::seed_for(
            report::BOOTSTRAP_BASE_SEED,
            &format!("success|sha256:aaaa|dqn|{AGGREGATE_CONDITION}"),
        ),
    )
    .unwrap();
    assert_eq!((pt, ci), (agg.success_iqm.value, agg.success_iqm.ci95), "documented seeding reproduces");
    assert!(ci[0] < pt && pt < ci[1]);
    // Means over seeds.
    assert!((agg.return_mean - 2.0 * flat.iter().sum::<f64>() / 10.0).abs() < 1e-12);
    assert_eq!(agg.collisions_per_episode, 0.5);
    assert_eq!(agg.force_spikes_per_episode, 1.5);
    // |δ| p50 of seed s is 0.1·(1 + s): mean over seeds 0..5 = 0.3.
    let td = nominal.abs_td.unwrap();
    assert!((td.p50 - 0.3).abs() < 1e-12 && (td.p95 - 1.5).abs() < 1e-12 && (td.p99 - 2.7).abs() < 1e-12);
    assert_eq!(nominal.value_bias, Some(0.25));
}

#[test]
fn probability_of_improvement_against_baseline() {
    let t = Tmp::new("poi");
    let out = sweep(t.path());
    let recs = collect(&[out]).unwrap();
    let rep = build(&recs, Some("base")).unwrap();
    for c in TWO.iter().copied().chain([AGGREGATE_CONDITION]) {
        let p = row(&rep, "good", c).poi.clone().unwrap();
        assert_eq!((p.baseline.as_str(), p.value, p.ci95), ("base", 1.0, [1.0, 1.0]));
        let b = row(&rep, "base", c);
        assert!(b.is_baseline && b.poi.is_none());
    }
    assert_eq!(rep.panels[0].variants, ["base", "good"], "baseline first");
    let md = rep.markdown();
    assert!(md.contains("P(improvement vs base)") && md.contains("| baseline |"));
    // Reversed: good as baseline, base never wins.
    let rev = build(&recs, Some("good")).unwrap();
    assert_eq!(row(&rev, "base", AGGREGATE_CONDITION).poi.as_ref().unwrap().value, 0.0);
    assert_eq!(rev.panels[0].variants, ["good", "base"]);
    // Without a baseline: none.
    let none = build(&recs, None).unwrap();
    assert!(none.panels[0].rows.iter().all(|r| r.poi.is_none() && !r.is_baseline));
    // Unknown baseline is an error naming it.
    let e = build(&recs, Some("nope")).unwrap_err();
    assert!(matches!(e, ReportError::UnknownBaseline { .. }) && e.to_string().contains("nope"));
}

#[test]
fn probability_of_improvement_identical_and_mixed() {
    let t = Tmp::new("poi2");
    let p = t.path();
    // x (nominal) = [0.5, 0.7], y = [0.5, 0.6, 0.8] → 2.5/6; heavy: x = y = [0.4, ...] → 0.5.
    let xs = [(0.5, 0.4), (0.7, 0.4)];
    let ys = [(0.5, 0.4), (0.6, 0.4), (0.8, 0.4)];
    for (i, (a, b)) in xs.iter().enumerate() {
        write_run(&p.join(format!("x{i}")), &cell("x", i as u64, &conds(*a, *b)));
    }
    for (i, (a, b)) in ys.iter().enumerate() {
        write_run(&p.join(format!("y{i}")), &cell("y", i as u64, &conds(*a, *b)));
    }
    let rep = build(&collect(&[p.to_path_buf()]).unwrap(), Some("y")).unwrap();
    let n = row(&rep, "x", "nominal").poi.clone().unwrap();
    assert!((n.value - 2.5 / 6.0).abs() < 1e-12);
    assert!(n.ci95[0] <= n.value && n.value <= n.ci95[1]);
    assert_eq!(row(&rep, "x", "heavy").poi.as_ref().unwrap().value, 0.5);
    let agg = row(&rep, "x", AGGREGATE_CONDITION).poi.clone().unwrap();
    assert!((agg.value - (2.5 / 6.0 + 0.5) / 2.0).abs() < 1e-12);
}

#[test]
fn absent_values_stay_absent() {
    let t = Tmp::new("absent");
    let p = t.path();
    for i in 0..2 {
        write_run(
            &p.join(format!("scripted-{i}")),
            &Spec { config: "configs/scripted.toml", values: false, ..spec(i, &conds(0.7, 0.6)) },
        );
        write_run(&p.join(format!("dqn-{i}")), &spec(i, &conds(0.3, 0.2)));
    }
    let rep = build(&collect(&[p.to_path_buf()]).unwrap(), None).unwrap();
    let s = row(&rep, "scripted", "nominal");
    assert_eq!((s.abs_td, s.value_bias, s.runs_with_values), (None, None, 0));
    assert!(row(&rep, "dqn", "nominal").abs_td.is_some());
    let md = rep.markdown();
    let line = md.lines().find(|l| l.starts_with("| scripted | nominal |")).unwrap();
    assert_eq!(line.matches("| absent ").count(), 4, "{line}");
    let dline = md.lines().find(|l| l.starts_with("| dqn | nominal |")).unwrap();
    assert!(!dline.contains("absent"), "{dline}");
    let csv = rep.csv();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let line: Vec<&str> =
        csv.lines().find(|l| l.contains(",scripted,nominal,")).unwrap().split(',').collect();
    for col in ["abs_td_p50", "abs_td_p95", "abs_td_p99", "value_bias"] {
        let i = header.iter().position(|h| *h == col).unwrap();
        assert_eq!(line[i], "", "{col} must be empty (absent), not 0");
    }
    let j: serde_json::Value = serde_json::from_str(&rep.json()).unwrap();
    let jr = j["panels"][0]["rows"].as_array().unwrap().iter().find(|r| r["variant"] == "scripted").unwrap();
    assert!(jr["abs_td"].is_null() && jr["value_bias"].is_null());
    let svg = rep.td_quantiles_svg();
    assert!(svg.contains("absent (no Q-values)"));
    assert_xml(&svg);
}

#[test]
fn mixed_panel_hashes_are_refused_within_a_variant() {
    let t = Tmp::new("mixed");
    let p = t.path();
    write_run(&p.join("a"), &spec(0, &conds(0.5, 0.5)));
    write_run(&p.join("b"), &Spec { panel_hash: "sha256:bbbb", ..spec(1, &conds(0.5, 0.5)) });
    let e = build(&collect(&[p.to_path_buf()]).unwrap(), None).unwrap_err();
    assert!(matches!(e, ReportError::MixedPanels { .. }), "{e}");
    let msg = e.to_string();
    for needle in ["sha256:aaaa", "sha256:bbbb", "dqn"] {
        assert!(msg.contains(needle), "{msg}");
    }
    assert!(
        msg.contains(&p.join("a").display().to_string()) && msg.contains(&p.join("b").display().to_string())
    );
    // An incomplete run on another panel does not count as mixing.
    std::fs::write(p.join("b/status.json"), "{\"state\":\"interrupted\"}").unwrap();
    assert!(build(&collect(&[p.to_path_buf()]).unwrap(), None).is_ok());
}

#[test]
fn different_variants_on_different_panels_get_separate_tables() {
    let t = Tmp::new("panels");
    let p = t.path();
    write_run(&p.join("a"), &cell("v1", 0, &conds(0.5, 0.5)));
    write_run(&p.join("b"), &Spec { panel_hash: "sha256:bbbb", ..cell("v2", 0, &conds(0.6, 0.5)) });
    let rep = build(&collect(&[p.to_path_buf()]).unwrap(), Some("v1")).unwrap();
    assert_eq!(rep.panels.len(), 2);
    assert_eq!(rep.panels[0].panel_hash, "sha256:aaaa");
    assert_eq!(rep.panels[1].variants, ["v2"]);
    assert!(rep.panels[1].rows.iter().all(|r| r.poi.is_none() && r.panel_hash == "sha256:bbbb"));
    assert!(rep.panels[1].notes[0].contains("baseline `v1` has no complete run on this panel"));
    let md = rep.markdown();
    assert!(
        md.contains("## Panel `default` · `sha256:aaaa`")
            && md.contains("## Panel `default` · `sha256:bbbb`")
    );
    // Same hash, different condition lists: refused.
    write_run(&p.join("c"), &Spec { panel_hash: "sha256:bbbb", ..cell("v3", 0, &[("nominal", 0.1)]) });
    let e = build(&collect(&[p.to_path_buf()]).unwrap(), None).unwrap_err();
    assert!(matches!(e, ReportError::InconsistentConditions { .. }), "{e}");
}

#[test]
fn discovery_and_collect_errors() {
    let t = Tmp::new("discover");
    let p = t.path();
    // Two levels of nesting and a direct run dir, given twice.
    write_run(&p.join("sweeps/s1/cell-a"), &cell("a", 0, &conds(0.1, 0.1)));
    write_run(&p.join("sweeps/s1/cell-b"), &cell("b", 0, &conds(0.1, 0.1)));
    write_run(&p.join("single"), &spec(0, &conds(0.1, 0.1)));
    let recs = collect(&[p.join("sweeps"), p.join("single"), p.join("single")]).unwrap();
    assert_eq!(recs.iter().map(|r| r.variant.as_str()).collect::<Vec<_>>(), ["a", "b", "dqn"]);
    assert_eq!(recs[0].sweep.as_deref(), Some("stabilizers"));
    assert_eq!(recs[2].curve.len(), 2);
    assert_eq!((recs[2].curve[1].step, recs[2].curve[1].success), (2000, 0.5));
    // A cell dir without run.json is still a run: incomplete, naming the file.
    std::fs::remove_file(p.join("sweeps/s1/cell-b/run.json")).unwrap();
    let recs = collect(&[p.join("sweeps")]).unwrap();
    assert!(recs[1].status.reason().unwrap().contains("missing run.json"));
    // Errors.
    assert!(matches!(collect(&[p.join("nowhere")]), Err(ReportError::NotFound(_))));
    std::fs::create_dir_all(p.join("empty/x")).unwrap();
    assert!(matches!(collect(&[p.join("empty")]), Err(ReportError::NoRuns(_))));
    write_run(&p.join("copy"), &spec(0, &conds(0.1, 0.1)));
    let e = collect(&[p.join("single"), p.join("copy")]).unwrap_err();
    assert!(matches!(e, ReportError::DuplicateRun { seed: 0, .. }), "{e}");
}

#[test]
fn learning_curves_are_iqm_over_seeds() {
    let t = Tmp::new("curves");
    let out = sweep(t.path());
    let rep = build(&collect(&[out]).unwrap(), None).unwrap();
    let good = rep.curves.iter().find(|c| c.variant == "good").unwrap();
    assert_eq!(good.runs, 4);
    assert_eq!(good.points.iter().map(|p| p.step).collect::<Vec<_>>(), [1000, 2000, 3000]);
    // Step 2000: 0, .2, .4, .6 → IQM mean(.2, .4) = .3; step 3000: all .3.
    assert!((good.points[1].success_iqm.value - 0.3).abs() < 1e-12);
    assert_eq!(good.points[2].success_iqm.ci95, [0.3, 0.3]);
    let ci = good.points[1].success_iqm.ci95;
    assert!(ci[0] <= 0.3 && 0.3 <= ci[1] && ci[0] < ci[1]);
    let base = rep.curves.iter().find(|c| c.variant == "base").unwrap();
    assert_eq!(base.runs, 3, "only complete runs");
    let svg = rep.learning_curves_svg();
    assert_xml(&svg);
    assert_eq!(svg.matches("<polygon").count(), 2, "one band per variant");
    assert_eq!(svg.matches("<polyline").count(), 2, "one line per variant");
    assert!(svg.contains("good (n = 4)") && svg.contains("environment steps"));
}

#[test]
fn outputs_are_deterministic_and_svgs_are_xml() {
    let t = Tmp::new("determinism");
    let out = sweep(t.path());
    let extra = t.path().join("extra/scripted");
    write_run(
        &extra,
        &Spec { config: "configs/scripted<&>.toml", values: false, ..spec(0, &conds(0.4, 0.4)) },
    );
    let write = |dirs: Vec<PathBuf>, name: &str| {
        let rep = build(&collect(&dirs).unwrap(), Some("base")).unwrap();
        let o = t.path().join(name);
        rep.write(&o).unwrap();
        o
    };
    let a = write(vec![out.clone(), t.path().join("extra")], "out-a");
    let b = write(vec![t.path().join("extra"), out.clone()], "out-b");
    if let Ok(keep) = std::env::var("REPORT_TEST_KEEP") {
        // For looking at the outputs by eye.
        std::fs::create_dir_all(&keep).unwrap();
        for e in std::fs::read_dir(&a).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), Path::new(&keep).join(e.file_name())).unwrap();
        }
    }
    let files =
        ["table.md", "table.csv", "table.json", "heatmap.svg", "learning_curves.svg", "td_quantiles.svg"];
    for f in files {
        let (x, y) = (std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap());
        assert!(!x.is_empty(), "{f} empty");
        assert_eq!(x, y, "{f} differs between identical inputs");
    }
    let mut names: Vec<_> =
        std::fs::read_dir(&a).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    assert_eq!(
        names,
        ["heatmap.svg", "learning_curves.svg", "table.csv", "table.json", "table.md", "td_quantiles.svg"]
    );
    for f in ["heatmap.svg", "learning_curves.svg", "td_quantiles.svg"] {
        let s = std::fs::read_to_string(a.join(f)).unwrap();
        assert_xml(&s);
    }
    assert!(
        std::fs::read_to_string(a.join("learning_curves.svg")).unwrap().contains("scripted&lt;&amp;&gt;")
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("table.json")).unwrap()).unwrap();
    assert_eq!(j["format"], "pushbench-report-v1");
    let run = j["runs"].as_array().unwrap().iter().find(|r| r["variant"] == "good").unwrap();
    assert_eq!(run["checkpoint_sha256"], "sha256:ck0");
    assert_eq!(run["train_commit"], "c0ffee");
    assert_eq!(run["eval_commit"], "beef");
    assert_eq!(run["panel_hash"], "sha256:aaaa");
    let csv = std::fs::read_to_string(a.join("table.csv")).unwrap();
    let line = csv.lines().find(|l| l.contains(",good,all conditions,")).unwrap();
    assert!(line.contains("good/seed-0;") && line.contains("good/seed-3,"), "{line}");
    // Markdown printed equals the file.
    let again = build(&collect(&[out, t.path().join("extra")]).unwrap(), Some("base")).unwrap();
    assert_eq!(std::fs::read_to_string(a.join("table.md")).unwrap(), again.markdown());
}

#[test]
fn empty_report_is_still_valid() {
    let t = Tmp::new("empty");
    write_run(&t.path().join("r"), &Spec { eval: None, ..spec(0, &[]) });
    let rep = build(&collect(&[t.path().to_path_buf()]).unwrap(), None).unwrap();
    assert!(rep.panels.is_empty());
    assert_eq!(rep.unevaluated[0].seeds.describe(), "n = 0 of 1 seeds (1 incomplete)");
    assert!(rep.markdown().contains("Variants without a complete run"));
    assert_xml(&rep.learning_curves_svg());
    assert_xml(&rep.td_quantiles_svg());
}

/// Edits a JSON file written by `write_run` in place.
fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

/// A row never mixes what made its runs: scene, action set, task version, MuJoCo version,
/// training conditions.
#[test]
fn runs_on_different_scenes_or_action_sets_are_refused_within_a_variant() {
    for (field, key, a, b) in [
        ("scene", "/provenance/scene_sha256", "aaaa1111", "bbbb2222"),
        ("action set", "/action_set", "planar-9", "planar-5"),
        ("MuJoCo version", "/mujoco_version", "3.17.0", "3.18.0"),
        (
            "training conditions",
            "/provenance/training_conditions",
            "nominal",
            "randomized: friction_scale ∈ 0.3…2",
        ),
    ] {
        let t = Tmp::new("identity");
        let p = t.path();
        for (dir, value) in [("a", a), ("b", b)] {
            write_run(&p.join(dir), &spec(u64::from(dir == "b"), &conds(0.5, 0.5)));
            edit_json(&p.join(dir).join("eval/metrics.json"), |v| {
                let (parent, leaf) = key.rsplit_once('/').unwrap();
                let obj = if parent.is_empty() {
                    v.as_object_mut()
                } else {
                    v.pointer_mut(parent).unwrap().as_object_mut()
                };
                obj.unwrap().insert(leaf.into(), json!(value));
            });
        }
        let e = build(&collect(&[p.to_path_buf()]).unwrap(), None).unwrap_err();
        assert!(matches!(e, ReportError::MixedIdentity { .. }), "{field}: {e}");
        let msg = e.to_string();
        assert!(msg.contains(field) && msg.contains(a) && msg.contains(b), "{msg}");
    }
}

/// A row trained on a distribution of conditions says so in its name, lists the distribution
/// under the table, and carries it in the CSV; nominal-only rows keep their plain name.
#[test]
fn training_conditions_are_shown_in_the_row() {
    let t = Tmp::new("training");
    let p = t.path();
    let described = "nominal (p 0.25); randomized (p 0.75): friction_scale ∈ 0.3…2";
    for seed in 0..2 {
        let d = p.join(format!("r{seed}"));
        write_run(&d, &spec(seed, &conds(0.5, 0.5)));
        edit_json(&d.join("eval/metrics.json"), |v| {
            v["provenance"]["training_conditions"] = json!(described)
        });
    }
    let rep = build(&collect(&[p.to_path_buf()]).unwrap(), None).unwrap();
    assert_eq!(row(&rep, "dqn", "nominal").training_conditions.as_deref(), Some(described));
    let md = rep.markdown();
    assert!(md.contains("| dqn (trained on nominal + randomized) | nominal |"), "{md}");
    assert!(md.contains(&format!("  - trained on: {described}")), "{md}");
    // Mean episode length is a column; each variant's action set is listed under the table.
    assert_eq!(row(&rep, "dqn", "nominal").mean_length, Some(40.0));
    assert!(md.contains("| 40.0 |") && md.contains("action set planar-9"), "{md}");
    let csv = rep.csv();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let column =
        header.iter().position(|h| *h == "training_conditions").expect("a training_conditions column");
    assert_eq!(csv.lines().nth(1).unwrap().split(',').nth(column), Some(described), "{csv}");
    // Runs that recorded nothing (before training conditions existed) trained on nominal.
    let t = Tmp::new("training-old");
    write_run(&t.path().join("r"), &spec(0, &conds(0.5, 0.5)));
    let rep = build(&collect(&[t.path().to_path_buf()]).unwrap(), None).unwrap();
    assert_eq!(row(&rep, "dqn", "nominal").training_conditions.as_deref(), Some("nominal"));
    assert!(rep.markdown().contains("| dqn | nominal |"));
    // A policy that was never trained claims no training conditions in its name.
    let t = Tmp::new("training-none");
    write_run(&t.path().join("r"), &spec(0, &conds(0.5, 0.5)));
    let untrained = format!("{} (scripted)", rundir::NOT_TRAINED);
    edit_json(&t.path().join("r/eval/metrics.json"), |v| {
        v["provenance"]["training_conditions"] = json!(untrained)
    });
    let md = build(&collect(&[t.path().to_path_buf()]).unwrap(), None).unwrap().markdown();
    assert!(md.contains("| dqn | nominal |") && md.contains(&format!("  - trained on: {untrained}")), "{md}");
}

/// A row describes each run's final checkpoint: an evaluation of an earlier one is refused
/// (listed as incomplete) unless asked for, and the row states the step either way.
#[test]
fn evaluations_of_a_non_final_checkpoint_are_refused_unless_asked() {
    let t = Tmp::new("checkpoint");
    let p = t.path();
    for (i, evaluated) in [(0, 2000), (1, 1000)] {
        let d = p.join(format!("r{i}"));
        write_run(&d, &spec(i, &conds(0.5, 0.5)));
        edit_json(&d.join("eval/metrics.json"), |v| {
            v["provenance"]["checkpoint_step"] = json!(evaluated.to_string())
        });
        std::fs::create_dir_all(d.join("checkpoints")).unwrap();
        std::fs::write(
            d.join("checkpoints/latest.json"),
            r#"{"file":"step-000002000.safetensors","step":2000}"#,
        )
        .unwrap();
    }
    let records = collect(&[p.to_path_buf()]).unwrap();
    let stale = records.iter().find(|r| r.seed == Some(1)).unwrap();
    let why = stale.status.reason().unwrap_or_default().to_string();
    assert!(why.contains("step 1000") && why.contains("final one (step 2000)"), "{why}");
    let rep = build(&records, None).unwrap();
    assert_eq!(row(&rep, "dqn", "nominal").checkpoint_steps, [2000]);
    assert!(rep.markdown().contains("n = 1 of 2 seeds (1 incomplete) @ step 2000"), "{}", rep.markdown());

    let any =
        report::collect_with(&[p.to_path_buf()], report::CollectOptions { any_checkpoint: true }).unwrap();
    let rep = build(&any, None).unwrap();
    assert_eq!(row(&rep, "dqn", "nominal").checkpoint_steps, [1000, 2000]);
    assert!(rep.markdown().contains("@ step 1000/2000"));
}

/// Readable names in the table and the figures, the variant id and what it stands for a line
/// below; the full config is in each run's directory.
#[test]
fn labels_name_variants_in_tables_and_plots_and_merged_variants_are_said() {
    let t = Tmp::new("labels");
    let out = t.path().join("sweep");
    for i in 0..2 {
        let d = out.join(format!("replay-on_target-none_double-off/seed-{i}"));
        write_run(&d, &cell("replay-on_target-none_double-off", i, &conds(0.5, 0.4)));
        edit_json(&d.join("cell.json"), |v| {
            v["label"] = json!("no target network");
            v["same_as"] = json!(["replay-on_target-none_double-on"]);
        });
    }
    let rep = build(&collect(&[out]).unwrap(), None).unwrap();
    let md = rep.markdown();
    assert!(md.contains("| no target network | nominal |"), "{md}");
    assert!(md.contains("no target network = `replay-on_target-none_double-off`"), "{md}");
    assert!(md.contains("also stands for `replay-on_target-none_double-on`"), "{md}");
    assert!(rep.learning_curves_svg().contains("no target network (n = 2)"));
    assert!(rep.td_quantiles_svg().contains(">no target network</text>"));
    let csv = rep.csv();
    let line = csv.lines().find(|l| l.contains(",replay-on_target-none_double-off,nominal,")).unwrap();
    assert!(line.contains(",no target network,"), "{line}");
}

/// `publish_evidence` copies what a reader needs next to the report, the report cites the
/// copies, and the copies alone rebuild the same table.
#[test]
fn published_evidence_rebuilds_the_same_table() {
    let t = Tmp::new("publish");
    let src = sweep(t.path());
    let out = t.path().join("published");
    let records = collect(std::slice::from_ref(&src)).unwrap();
    let published = report::publish_evidence(&records, &out).unwrap();
    assert!(published.iter().all(|r| r.dir.starts_with("runs")), "cited paths are inside the report");
    let from_src = build(&records, Some("base")).unwrap();
    let from_copies = build(&collect(&[out.join("runs")]).unwrap(), Some("base")).unwrap();
    let rows = |r: &Report| -> Vec<String> {
        r.markdown().lines().filter(|l| l.starts_with("| ") && !l.contains("`")).map(String::from).collect()
    };
    assert_eq!(rows(&from_src), rows(&from_copies));
    for f in ["run.json", "config.toml", "status.json", "eval/metrics.json", "metrics.jsonl", "cell.json"] {
        assert!(out.join("runs/good/seed-0").join(f).is_file(), "{f} not published");
    }
    let curve = std::fs::read_to_string(out.join("runs/good/seed-0/metrics.jsonl")).unwrap();
    assert!(curve.lines().all(|l| l.contains("eval/success_rate")), "only the learning curve: {curve}");
}

/// An evaluation audit log for `dir` with one episode per (id, condition, seed, rewards), written
/// by the audit crate's own writer.
fn write_audit(dir: &Path, episodes: &[(u64, &str, u64, &[f64])]) {
    let path = dir.join("eval/audit.mcap");
    let mut w = audit::AuditWriter::create(&path, &Default::default()).unwrap();
    for (id, condition, seed, rewards) in episodes {
        for (step, r) in rewards.iter().enumerate() {
            let rec: audit::TransitionRecord = serde_json::from_value(json!({
                "run": "r", "episode": id, "step": step, "seed": seed, "condition": condition,
                "source": format!("rollout: {condition}"), "obs_hash": "0000000000000000",
                "next_obs_hash": "0000000000000000", "action_id": 0, "action_name": "hold", "action": null,
                "reward": r, "terms": null, "terminated": step + 1 == rewards.len(), "truncated": false,
                "gamma": null, "online_q": null, "q_all": null, "critic_q": null, "next_value": null,
                "bootstrap_action": null, "bootstrap_next_action": null, "bootstrap_source": null,
                "bootstrap": null, "target_y": null, "td_error": null, "epsilon": 0.0, "greedy_action": null
            }))
            .unwrap();
            w.write_transition(&rec, audit::episode_log_time(*id, step as u32 + 1)).unwrap();
        }
    }
    w.finish().unwrap();
}

#[test]
fn contact_sheets_show_each_rows_worst_episode_from_the_runs_audit_logs() {
    let tmp = Tmp::new("contact");
    let out = sweep(tmp.path());
    // good/seed-0 and good/seed-1 kept their logs; the worst nominal episode is in seed 1, the
    // worst heavy one in seed 0; ties go to the first run, then the first episode.
    write_audit(
        &out.join("good/seed-0"),
        &[(0, "nominal", 1000, &[0.5, 0.1]), (1, "nominal", 1001, &[-0.2]), (2, "heavy", 1000, &[-1.0, 0.0])],
    );
    write_audit(
        &out.join("good/seed-1"),
        &[(0, "nominal", 1000, &[-0.3, -0.1]), (1, "heavy", 1000, &[-1.0]), (2, "heavy", 1001, &[0.2])],
    );
    let records = collect(std::slice::from_ref(&out)).unwrap();
    let r = build(&records, Some("base")).unwrap();
    let plans = report::contact::contact_sheet_plans(&r, &records);
    assert_eq!(plans.len(), 1);
    let plan = &plans[0];
    assert_eq!(plan.file, "contact_sheet.png");
    assert!(plan.has_picks());
    let pick = |variant: &str, cond: &str| plan.cell(variant, cond).unwrap().pick.clone();
    let nominal = pick("good", "nominal").unwrap();
    assert_eq!((nominal.run_seed, nominal.episode.id, nominal.episode.steps), (Some(1), 0, 2));
    assert!((nominal.episode.ret - -0.4).abs() < 1e-12);
    assert!(nominal.audit.ends_with("good/seed-1/eval/audit.mcap"));
    let heavy = pick("good", "heavy").unwrap();
    assert_eq!((heavy.run_seed, heavy.episode.id, heavy.episode.seed), (Some(0), 2, 1000));
    // A variant none of whose runs kept a log: a cell that says why, not a guess.
    let why = pick("base", "nominal").unwrap_err();
    assert!(why.contains("no audit log"), "{why}");
    // table.md links the sheet once it is drawn.
    let mut r = r;
    r.panels[0].contact_sheet = Some(plan.file.clone());
    assert!(r.markdown().contains("[contact_sheet.png](contact_sheet.png)"));
}

/// The columns only some tables have: a distributional learner's predicted spread and a sweep
/// cell's CPU seconds are the means over the row's runs, in every output, published with the
/// evidence; a table without them has neither column nor key.
#[test]
fn spread_and_cpu_columns_are_means_over_runs_and_absent_without_them() {
    let t = Tmp::new("spread-cpu");
    let src = sweep(t.path());
    // `good` is distributional (value_std 0.3 + 0.1·seed per condition) with measured CPU
    // (100·(seed + 1) s); `base` is neither.
    for i in 0..4u64 {
        let dir = src.join(format!("good/seed-{i}"));
        edit_json(&dir.join("eval/metrics.json"), |v| {
            for c in v["conditions"].as_array_mut().unwrap() {
                c["value_std"] = json!(0.3 + 0.1 * i as f64);
            }
        });
        rundir::add_cell_cpu(&dir, 60.0 * (i + 1) as f64).unwrap();
        rundir::add_cell_cpu(&dir, 40.0 * (i + 1) as f64).unwrap();
    }
    assert_eq!(
        rundir::read_cell_cpu(&src.join("good/seed-1")).unwrap(),
        Some(rundir::CellCpu { cpu_s: 200.0, processes: 2 })
    );
    let rep = build(&collect(std::slice::from_ref(&src)).unwrap(), Some("base")).unwrap();
    let good = row(&rep, "good", "nominal");
    assert!((good.value_std.unwrap() - 0.45).abs() < 1e-12, "{:?}", good.value_std);
    assert!((good.cpu_s.unwrap() - 250.0).abs() < 1e-9, "{:?}", good.cpu_s);
    let base = row(&rep, "base", "nominal");
    assert_eq!((base.value_std, base.cpu_s), (None, None));
    let md = rep.markdown();
    assert!(md.contains("| value bias | P(improvement vs base) [95% CI] | value std | CPU s/run |"), "{md}");
    let line = md.lines().find(|l| l.starts_with("| good | nominal |")).unwrap();
    assert!(line.ends_with("| 0.4500 | 250.0 |"), "{line}");
    let csv = rep.csv();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert_eq!(&header[header.len() - 2..], ["value_std", "cpu_s"]);
    let published =
        report::publish_evidence(&collect(std::slice::from_ref(&src)).unwrap(), &t.path().join("pub"))
            .unwrap();
    assert!(published.iter().all(|r| r.dir.starts_with("runs")));
    assert!(t.path().join("pub/runs/good/seed-1/cpu.json").is_file(), "cpu.json is evidence");

    // Without either: no column, no key.
    let plain = Tmp::new("spread-cpu-none");
    let rep = build(&collect(&[sweep(plain.path())]).unwrap(), Some("base")).unwrap();
    assert!(!rep.markdown().contains("value std") && !rep.markdown().contains("CPU s/run"));
    assert!(
        !rep.csv().contains("cpu_s") && !rep.json().contains("value_std") && !rep.json().contains("cpu_s")
    );
}
