//! Aggregate statistics over runs, as rliable computes them (Agarwal et al., 2021, "Deep
//! Reinforcement Learning at the Edge of the Statistical Precipice"; rliable 1.2.0), so a
//! published number is the number a reader gets from rliable on the same scores
//! (`tests/golden/`, checked against rliable itself).
//!
//! - [`iqm`]: interquartile mean, rliable's `metrics.aggregate_iqm`, which is
//!   `scipy.stats.trim_mean(scores, 0.25)` over all scores: sort, drop `⌊n/4⌋` scores at each
//!   end (scipy's cut `int(0.25·n)`), take the mean of the rest. Whole scores only: for `n < 4`
//!   nothing is dropped.
//! - [`probability_of_improvement`]: `P(X > Y)`, the Mann–Whitney U over `n·m`: mean over all
//!   pairs `(x, y)` of `[x > y] + ½[x = y]`; over several conditions, the mean of the
//!   per-condition values.
//! - Percentile bootstrap intervals, [`BOOTSTRAP_RESAMPLES`] resamples, ChaCha8 seeded:
//!   [`stratified_bootstrap_iqm`] resamples runs with replacement *within each condition*
//!   independently and takes the IQM over all (run, condition) scores (rliable's
//!   `StratifiedBootstrap` with `task_bootstrap=False`; with one condition it is the plain
//!   bootstrap over runs); [`bootstrap_poi`] resamples the runs of X and of Y independently
//!   within each condition (rliable's `StratifiedIndependentBootstrap`). Interval ends are the
//!   2.5% and 97.5% percentiles of the resampled statistic, with linear interpolation between
//!   order statistics (`numpy.percentile`'s default, which arch's `method='percentile'` uses).
//!   Only the random stream differs from rliable's (numpy's global Mersenne Twister there), so
//!   intervals agree within Monte Carlo error, not to the bit.
//! - Per evaluation row (used by the `eval` crate): [`wilson`] intervals of a success rate,
//!   [`bootstrap_mean`] of a return, [`quantiles`] of TD errors ([`quantile_sorted`], the same
//!   interpolation).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Bootstrap resamples per interval.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;
/// Coverage of every interval.
pub const CONFIDENCE: f64 = 0.95;
const LOWER_Q: f64 = 0.025;
const UPPER_Q: f64 = 0.975;

/// What [`iqm`] is, in one line (the report's `bootstrap.iqm` and its legend say it).
pub const IQM_DEFINITION: &str = "rliable's metrics.aggregate_iqm = scipy.stats.trim_mean(scores, 0.25): \
     drop int(n/4) sorted scores at each end, mean of the rest";

/// Interquartile mean, `scipy.stats.trim_mean(scores, 0.25)` (rliable's `aggregate_iqm`);
/// `None` for no scores.
pub fn iqm(scores: &[f64]) -> Option<f64> {
    if scores.is_empty() {
        return None;
    }
    let mut v = scores.to_vec();
    v.sort_by(f64::total_cmp);
    Some(iqm_sorted(&v))
}

fn iqm_sorted(v: &[f64]) -> f64 {
    // scipy: lowercut = int(proportiontocut * nobs); 0.25·n is exact, so this is ⌊n/4⌋.
    let cut = v.len() / 4;
    let kept = &v[cut..v.len() - cut];
    kept.iter().sum::<f64>() / kept.len() as f64
}

/// Arithmetic mean; `None` for no values.
pub fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// `P(X > Y)` for one condition: mean over all pairs of `[x > y] + ½[x = y]`; `None` when
/// either side is empty.
pub fn probability_of_improvement(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.is_empty() || y.is_empty() {
        return None;
    }
    let mut u = 0.0;
    for a in x {
        for b in y {
            u += if a > b {
                1.0
            } else if a == b {
                0.5
            } else {
                0.0
            };
        }
    }
    Some(u / (x.len() * y.len()) as f64)
}

/// Mean over conditions of [`probability_of_improvement`]; `xs[c]`, `ys[c]` are the runs'
/// scores on condition `c`. `None` if any condition has an empty side or there are none.
pub fn probability_of_improvement_over(xs: &[Vec<f64>], ys: &[Vec<f64>]) -> Option<f64> {
    if xs.is_empty() || xs.len() != ys.len() {
        return None;
    }
    let per: Option<Vec<f64>> = xs.iter().zip(ys).map(|(x, y)| probability_of_improvement(x, y)).collect();
    mean(&per?)
}

/// The `[2.5%, 97.5%]` percentiles of `stats` (sorted in place), linear interpolation.
pub fn percentile_interval(stats: &mut [f64]) -> [f64; 2] {
    stats.sort_by(f64::total_cmp);
    [quantile_sorted(stats, LOWER_Q), quantile_sorted(stats, UPPER_Q)]
}

/// A seed for one bootstrap from a description of what it estimates (FNV-1a 64 of `key`
/// mixed with `base`), so intervals do not depend on the order they are computed in.
pub fn seed_for(base: u64, key: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ base;
    for b in key.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// IQM over all scores of `strata` (one vector of run scores per condition) with its
/// stratified percentile bootstrap interval; `None` if any stratum is empty or there are
/// none.
pub fn stratified_bootstrap_iqm(strata: &[Vec<f64>], resamples: usize, seed: u64) -> Option<(f64, [f64; 2])> {
    if strata.is_empty() || strata.iter().any(Vec::is_empty) {
        return None;
    }
    let all: Vec<f64> = strata.iter().flatten().copied().collect();
    let point = iqm(&all)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut buf = Vec::with_capacity(all.len());
    let mut stats = Vec::with_capacity(resamples);
    for _ in 0..resamples {
        buf.clear();
        for s in strata {
            for _ in 0..s.len() {
                buf.push(s[rng.random_range(0..s.len())]);
            }
        }
        buf.sort_by(f64::total_cmp);
        stats.push(iqm_sorted(&buf));
    }
    Some((point, percentile_interval(&mut stats)))
}

/// [`probability_of_improvement_over`] with a percentile bootstrap interval: in each
/// resample the runs of X and of Y are drawn with replacement, independently, per condition.
pub fn bootstrap_poi(
    xs: &[Vec<f64>],
    ys: &[Vec<f64>],
    resamples: usize,
    seed: u64,
) -> Option<(f64, [f64; 2])> {
    let point = probability_of_improvement_over(xs, ys)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draw =
        |s: &[f64]| -> Vec<f64> { (0..s.len()).map(|_| s[rng.random_range(0..s.len())]).collect() };
    let mut stats = Vec::with_capacity(resamples);
    for _ in 0..resamples {
        let mut total = 0.0;
        for (x, y) in xs.iter().zip(ys) {
            let (rx, ry) = (draw(x), draw(y));
            total += probability_of_improvement(&rx, &ry).expect("non-empty");
        }
        stats.push(total / xs.len() as f64);
    }
    Some((point, percentile_interval(&mut stats)))
}

// Per-evaluation statistics (the evaluator's rows): Wilson intervals, the bootstrap of a
// mean, TD quantiles. They live here with the per-report ones so every formula has one home.

/// z for a two-sided 95% interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval for `k` successes out of `n` at 95%: `(low, high)`.
/// For `n = 0` it is the whole range `(0, 1)`.
pub fn wilson(k: u64, n: u64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    // At k = 0 (k = n) the bound is exactly 0 (1); rounding would leave ~1e-17.
    let lo = if k == 0.0 { 0.0 } else { (centre - half).max(0.0) };
    let hi = if k == n { 1.0 } else { (centre + half).min(1.0) };
    (lo, hi)
}

/// Mean and 95% percentile-bootstrap interval of the mean (`resamples` draws from a ChaCha8
/// stream seeded by `seed`, so the interval is reproducible).
pub fn bootstrap_mean(values: &[f64], resamples: usize, seed: u64) -> (f64, f64, f64) {
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    (mean, quantile_sorted(&means, 0.025), quantile_sorted(&means, 0.975))
}

/// Quantile `q ∈ [0, 1]` of sorted data by linear interpolation between order statistics
/// (numpy's default, "linear"): position `q·(n−1)`.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let w = pos - lo as f64;
    sorted[lo] * (1.0 - w) + sorted[hi] * w
}

/// The quantile levels every TD table reports.
pub const QUANTILE_LEVELS: [(&str, f64); 6] =
    [("p05", 0.05), ("p25", 0.25), ("p50", 0.50), ("p75", 0.75), ("p95", 0.95), ("p99", 0.99)];

/// p05…p99 of `values` (sorted internally), in [`QUANTILE_LEVELS`] order.
pub fn quantiles(values: &[f64]) -> [f64; 6] {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    QUANTILE_LEVELS.map(|(_, q)| quantile_sorted(&v, q))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn iqm_is_scipy_trim_mean_quarter() {
        // Values of scipy.stats.trim_mean(x, 0.25), worked by hand: sort, drop int(n/4) each end.
        // n = 8: drop 2 each side, mean(3, 4, 5, 6).
        let v: Vec<f64> = (1..=8).map(f64::from).collect();
        assert!(close(iqm(&v).unwrap(), 4.5));
        // Order does not matter.
        assert!(close(iqm(&[8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0]).unwrap(), 4.5));
        // n = 4 (scipy's docstring example, [1, 2, 3, 5] → 2.5): mean of the middle two.
        assert!(close(iqm(&[1.0, 2.0, 3.0, 5.0]).unwrap(), 2.5));
        assert!(close(iqm(&[1.0, 2.0, 3.0, 40.0]).unwrap(), 2.5));
        // n = 5: drop 1 each side, mean(1, 2, 4); fractional weights would give 2.3.
        assert!(close(iqm(&[8.0, 0.0, 4.0, 1.0, 2.0]).unwrap(), 7.0 / 3.0));
        // n = 8 with outliers: (0.2 + 0.3 + 0.4 + 0.5) / 4.
        assert!(close(iqm(&[-100.0, 0.0, 0.2, 0.3, 0.4, 0.5, 0.9, 100.0]).unwrap(), 0.35));
        // n = 1, 2, 3: nothing dropped, the mean.
        assert!(close(iqm(&[0.7]).unwrap(), 0.7));
        assert!(close(iqm(&[0.2, 0.6]).unwrap(), 0.4));
        assert!(close(iqm(&[0.0, 0.3, 0.9]).unwrap(), 0.4));
        // n = 6, 7: drop 1 each side.
        assert!(close(iqm(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]).unwrap(), 2.5));
        assert!(close(iqm(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 20.0]).unwrap(), 3.0));
        // n = 10 (one run on 10 conditions): drop 2 each side, the middle 6.
        let v: Vec<f64> = (0..10).map(f64::from).collect();
        assert!(close(iqm(&v).unwrap(), 4.5));
        assert!(close(iqm(&[0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0]).unwrap(), 5.0 / 6.0));
        assert_eq!(iqm(&[]), None);
    }

    #[test]
    fn poi_hand_computed() {
        assert_eq!(probability_of_improvement(&[0.9, 0.8], &[0.1, 0.2, 0.3]), Some(1.0));
        assert_eq!(probability_of_improvement(&[0.1, 0.2], &[0.8, 0.9]), Some(0.0));
        let same = [0.3, 0.5, 0.7];
        assert_eq!(probability_of_improvement(&same, &same), Some(0.5));
        // x = [0.5, 0.7], y = [0.5, 0.6, 0.8]:
        // 0.5 vs: tie .5, lose, lose = 0.5; 0.7 vs: win, win, lose = 2; 2.5 / 6.
        let p = probability_of_improvement(&[0.5, 0.7], &[0.5, 0.6, 0.8]).unwrap();
        assert!(close(p, 2.5 / 6.0));
        // Two conditions average: 1 and 2.5/6.
        let over =
            probability_of_improvement_over(&[vec![0.9], vec![0.5, 0.7]], &[vec![0.1], vec![0.5, 0.6, 0.8]])
                .unwrap();
        assert!(close(over, (1.0 + 2.5 / 6.0) / 2.0));
        assert_eq!(probability_of_improvement(&[], &[1.0]), None);
    }

    #[test]
    fn percentile_interpolates() {
        let mut s: Vec<f64> = (0..=100).map(f64::from).rev().collect();
        assert_eq!(percentile_interval(&mut s), [2.5, 97.5]);
        let mut t = vec![0.0, 1.0];
        assert_eq!(percentile_interval(&mut t), [0.025, 0.975]);
    }

    #[test]
    fn stratified_bootstrap_brackets_and_reproduces() {
        let strata =
            vec![vec![0.1, 0.4, 0.5, 0.9, 0.6], vec![0.2, 0.3, 0.8, 0.7, 0.5], vec![0.0, 1.0, 0.5, 0.5, 0.4]];
        let (p, ci) = stratified_bootstrap_iqm(&strata, BOOTSTRAP_RESAMPLES, 7).unwrap();
        let all: Vec<f64> = strata.iter().flatten().copied().collect();
        assert!(close(p, iqm(&all).unwrap()));
        assert!(ci[0] < p && p < ci[1], "{ci:?} does not bracket {p}");
        assert!(ci[0] >= 0.0 && ci[1] <= 1.0);
        assert_eq!(stratified_bootstrap_iqm(&strata, BOOTSTRAP_RESAMPLES, 7), Some((p, ci)));
        let (_, other) = stratified_bootstrap_iqm(&strata, BOOTSTRAP_RESAMPLES, 8).unwrap();
        assert_ne!(other, ci, "the seed must matter");
        // Constant scores: a degenerate interval at the value.
        let (p, ci) = stratified_bootstrap_iqm(&[vec![0.5; 4]], 100, 1).unwrap();
        assert_eq!((p, ci), (0.5, [0.5, 0.5]));
        assert_eq!(stratified_bootstrap_iqm(&[vec![0.5], vec![]], 100, 1), None);
    }

    #[test]
    fn stratified_bootstrap_resamples_within_strata() {
        // Stratum 0 is all 0, stratum 1 all 1: any resample keeps 3 zeros and 3 ones, so the
        // IQM never moves; a pooled bootstrap would.
        let (p, ci) = stratified_bootstrap_iqm(&[vec![0.0; 3], vec![1.0; 3]], 500, 3).unwrap();
        assert_eq!((p, ci), (0.5, [0.5, 0.5]));
    }

    #[test]
    fn bootstrap_poi_brackets() {
        let xs = vec![vec![0.9, 0.8, 0.95], vec![0.7, 0.6, 0.65]];
        let ys = vec![vec![0.1, 0.2, 0.3], vec![0.3, 0.2, 0.25]];
        assert_eq!(bootstrap_poi(&xs, &ys, 500, 1), Some((1.0, [1.0, 1.0])));
        let xs = vec![vec![0.5, 0.7, 0.2, 0.9]];
        let ys = vec![vec![0.5, 0.6, 0.8, 0.1]];
        let (p, ci) = bootstrap_poi(&xs, &ys, BOOTSTRAP_RESAMPLES, 2).unwrap();
        assert!(ci[0] < p && p < ci[1]);
        assert_eq!(bootstrap_poi(&xs, &ys, BOOTSTRAP_RESAMPLES, 2), Some((p, ci)));
    }

    #[test]
    fn seeds_differ_by_key() {
        assert_ne!(seed_for(0, "a|b"), seed_for(0, "a|c"));
        assert_eq!(seed_for(5, "a|b"), seed_for(5, "a|b"));
    }

    #[test]
    fn wilson_matches_published_values() {
        // 8/10 at 95%: (0.4902, 0.9433) — e.g. Newcombe (1998), and statsmodels' proportion_confint(method="wilson").
        let (lo, hi) = wilson(8, 10);
        assert!((lo - 0.4902).abs() < 1e-4 && (hi - 0.9433).abs() < 1e-4, "{lo} {hi}");
        let (lo, hi) = wilson(0, 50);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.07135).abs() < 1e-5, "{hi}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }

    #[test]
    fn quantiles_interpolate_linearly_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0, 10.0];
        // numpy.quantile([1,2,3,4,10], [0.05, 0.25, 0.5, 0.75, 0.95, 0.99])
        let want = [1.2, 2.0, 3.0, 4.0, 8.8, 9.76];
        for (got, want) in quantiles(&v).iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
    }

    #[test]
    fn bootstrap_interval_brackets_the_mean_and_is_reproducible() {
        let v: Vec<f64> = (0..50).map(|i| f64::from(i % 7) - 3.0).collect();
        let (m, lo, hi) = bootstrap_mean(&v, 2000, 0);
        assert!(lo < m && m < hi);
        assert_eq!(bootstrap_mean(&v, 2000, 0), (m, lo, hi));
        let constant = bootstrap_mean(&[2.5; 10], 500, 1);
        assert_eq!(constant, (2.5, 2.5, 2.5));
    }
}
