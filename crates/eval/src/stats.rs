//! The statistics of an evaluation row: Wilson intervals, bootstrap intervals, quantiles.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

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
