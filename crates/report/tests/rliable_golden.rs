//! The report's statistics against rliable itself: `tests/golden/rliable_golden.json` holds
//! what rliable 1.2.0 computes for fixed score matrices (written by
//! `tests/golden/make_rliable_golden.py`, kept current by `tests/python/test_rliable_golden.py`).
//!
//! - Point estimates (IQM over all conditions and per condition, P(X > Y) over all conditions
//!   and per condition) agree within [`POINT_TOL`]: both sides sum the same scores, in a
//!   different order (numpy's pairwise sum over a partitioned array against a sequential sum
//!   over a sorted one), so only the last bits may differ.
//! - Intervals come from different random streams (numpy's Mersenne Twister, ChaCha8 here), so
//!   they agree within Monte Carlo error. The tolerance is computed, not guessed: the same
//!   bootstrap (same resample count as rliable's) is run here with [`MC_SEEDS`] seeds; their mean
//!   is our estimate and their standard deviation σ the Monte Carlo error of one such bootstrap,
//!   rliable's included. The test asserts `|ours − rliable| ≤ 4·σ·√(1 + 1/MC_SEEDS)` plus
//!   [`POINT_TOL`] (for the degenerate intervals, where σ = 0 and the ends are points).
//!   To show the tolerance is tight enough to tell methods apart, the same check must fail for
//!   a bootstrap that pools the runs of all conditions instead of stratifying by condition.

use std::path::PathBuf;

use report::stats;
use serde_json::Value;

/// Point estimates: the same numbers summed in a different order.
const POINT_TOL: f64 = 1e-12;
/// Independent bootstraps that estimate our interval and its Monte Carlo error.
const MC_SEEDS: u64 = 16;

struct Case {
    name: String,
    /// `x[c][run]`, `y[c][run]`: per condition, the runs' scores (the report's strata).
    x: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
    v: Value,
}

fn fixture() -> (Value, Vec<Case>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/golden/rliable_golden.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let root: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    // rliable's layout is rows = runs, columns = conditions; the report's strata are columns.
    let strata = |m: &Value| -> Vec<Vec<f64>> {
        let rows: Vec<Vec<f64>> = m
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
            .collect();
        (0..rows[0].len()).map(|c| rows.iter().map(|r| r[c]).collect()).collect()
    };
    let cases = root["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| Case {
            name: c["name"].as_str().unwrap().into(),
            x: strata(&c["x"]),
            y: strata(&c["y"]),
            v: c.clone(),
        })
        .collect();
    (root, cases)
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn pair(v: &Value) -> [f64; 2] {
    [f(&v[0]), f(&v[1])]
}

fn flat(strata: &[Vec<f64>]) -> Vec<f64> {
    strata.iter().flatten().copied().collect()
}

/// Mean and Monte Carlo standard deviation of each interval end over [`MC_SEEDS`] bootstraps.
fn mc(run: impl Fn(u64) -> [f64; 2]) -> ([f64; 2], [f64; 2]) {
    let runs: Vec<[f64; 2]> =
        (0..MC_SEEDS).map(|s| run(stats::seed_for(0x60_1de2, &s.to_string()))).collect();
    let n = MC_SEEDS as f64;
    let mean = [0, 1].map(|i| runs.iter().map(|r| r[i]).sum::<f64>() / n);
    let sd = [0, 1].map(|i| (runs.iter().map(|r| (r[i] - mean[i]).powi(2)).sum::<f64>() / (n - 1.0)).sqrt());
    (mean, sd)
}

/// Whether every end of `ours` (mean over seeds, with σ) is within the Monte Carlo tolerance
/// of rliable's; `Err` says which end and by how much. `what` labels the comparison in the
/// test's output (`--nocapture`).
fn within(what: &str, ours: ([f64; 2], [f64; 2]), theirs: [f64; 2]) -> Result<(), String> {
    let (mean, sd) = ours;
    for i in 0..2 {
        let tol = 4.0 * sd[i] * (1.0 + 1.0 / MC_SEEDS as f64).sqrt() + POINT_TOL;
        let d = (mean[i] - theirs[i]).abs();
        eprintln!(
            "{what}, end {i}: ours {:.5} rliable {:.5} |Δ| {d:.5} tolerance {tol:.5}",
            mean[i], theirs[i]
        );
        if d > tol {
            return Err(format!(
                "end {i}: ours {} vs rliable {} (|Δ| {d:.5} > tolerance {tol:.5})",
                mean[i], theirs[i]
            ));
        }
    }
    Ok(())
}

fn close(what: &str, ours: f64, theirs: f64) {
    assert!((ours - theirs).abs() <= POINT_TOL, "{what}: ours {ours:?} vs rliable {theirs:?}");
}

#[test]
fn fixture_covers_the_shapes_the_issue_names() {
    let (root, cases) = fixture();
    assert_eq!(root["versions"]["rliable"], "1.2.0");
    let shapes: Vec<(usize, usize)> = cases.iter().map(|c| (c.x[0].len(), c.x.len())).collect();
    for want in [(5, 10), (3, 1), (1, 10)] {
        assert!(shapes.contains(&want), "no {want:?} (runs × conditions) case in {shapes:?}");
    }
    let all: Vec<f64> = cases.iter().flat_map(|c| flat(&c.x)).collect();
    assert!(all.contains(&0.0) && all.contains(&1.0), "0/1 scores");
    assert!(
        cases.iter().any(|c| c.x.iter().any(|s| s.iter().any(|a| s.iter().filter(|b| *b == a).count() > 1)))
    );
}

#[test]
fn iqm_is_rliables_aggregate_iqm() {
    let (_, cases) = fixture();
    for c in &cases {
        close(&format!("{}: IQM", c.name), stats::iqm(&flat(&c.x)).unwrap(), f(&c.v["iqm"]));
        close(&format!("{}: baseline IQM", c.name), stats::iqm(&flat(&c.y)).unwrap(), f(&c.v["y_iqm"]));
        for (k, s) in c.x.iter().enumerate() {
            close(
                &format!("{}: IQM on condition {k}", c.name),
                stats::iqm(s).unwrap(),
                f(&c.v["iqm_per_condition"][k]),
            );
        }
    }
}

#[test]
fn probability_of_improvement_is_rliables() {
    let (_, cases) = fixture();
    for c in &cases {
        let p = stats::probability_of_improvement_over(&c.x, &c.y).unwrap();
        close(&format!("{}: P(X > Y)", c.name), p, f(&c.v["poi"]));
        for (k, (x, y)) in c.x.iter().zip(&c.y).enumerate() {
            let p = stats::probability_of_improvement(x, y).unwrap();
            close(&format!("{}: P(X > Y) on condition {k}", c.name), p, f(&c.v["poi_per_condition"][k]));
        }
    }
}

#[test]
fn stratified_bootstrap_intervals_match_rliable_within_monte_carlo_error() {
    let (root, cases) = fixture();
    let iqm_reps = root["bootstrap"]["iqm_reps"].as_u64().unwrap() as usize;
    let poi_reps = root["bootstrap"]["poi_reps"].as_u64().unwrap() as usize;
    let mut separating = 0;
    for c in &cases {
        let iqm_ci =
            |strata: &[Vec<f64>], seed| stats::stratified_bootstrap_iqm(strata, iqm_reps, seed).unwrap().1;
        let ours = mc(|seed| iqm_ci(&c.x, seed));
        within(&format!("{}: IQM", c.name), ours, pair(&c.v["iqm_ci95"]))
            .unwrap_or_else(|e| panic!("{}: IQM interval {e}", c.name));
        // A bootstrap that ignores the conditions (one pooled stratum) is a different method:
        // where the conditions differ, the tolerance must be tight enough to reject it.
        if c.x.len() > 1 && c.x[0].len() > 1 {
            let pooled = mc(|seed| iqm_ci(&[flat(&c.x)], seed));
            if within(&format!("{}: IQM, pooled bootstrap", c.name), pooled, pair(&c.v["iqm_ci95"])).is_err()
            {
                separating += 1;
            }
        }
        let ours = mc(|seed| stats::bootstrap_poi(&c.x, &c.y, poi_reps, seed).unwrap().1);
        within(&format!("{}: P(X > Y)", c.name), ours, pair(&c.v["poi_ci95"]))
            .unwrap_or_else(|e| panic!("{}: P(X > Y) interval {e}", c.name));
        if let Some(per) = c.v.get("iqm_ci95_per_condition").and_then(Value::as_object) {
            for (k, want) in per {
                let s = &c.x[k.parse::<usize>().unwrap()];
                let ours = mc(|seed| iqm_ci(std::slice::from_ref(s), seed));
                within(&format!("{}: IQM on condition {k}", c.name), ours, pair(want))
                    .unwrap_or_else(|e| panic!("{}: IQM interval on condition {k} {e}", c.name));
            }
        }
    }
    assert!(
        separating > 0,
        "the tolerance tells no stratified interval from a pooled one: too loose to test anything"
    );
}
