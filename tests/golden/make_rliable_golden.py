"""Golden values from rliable itself, for the report's statistics (crates/report/src/stats.rs).

For fixed score matrices (runs x conditions, success rates as the report reads them) this
computes, with the pinned rliable (python/requirements.txt), the interquartile mean
(`metrics.aggregate_iqm`), the probability of improvement (`metrics.probability_of_improvement`)
and their 95% stratified-bootstrap percentile intervals (`library.get_interval_estimates`:
`StratifiedBootstrap` for the IQM, `StratifiedIndependentBootstrap` for P(X > Y)), over all
conditions and per condition, and writes them as JSON:

    python tests/golden/make_rliable_golden.py > tests/golden/rliable_golden.json

`crates/report/tests/rliable_golden.rs` reproduces the fixture; `tests/python/
test_rliable_golden.py` re-runs `golden()` and checks the fixture is what the pinned rliable
gives now, so the fixture cannot go stale.

rliable's `library` imports `arch`; arch 7.2 fails to import with pandas 3 (it calls pandas'
`deprecate_kwarg` with the old signature), hence the pins on pandas 2.3.3 and arch 7.2.0.
rliable draws bootstrap indices from numpy's global generator (not from `random_state`), so
`golden()` seeds it.
"""

import json
import sys
from importlib import metadata

import numpy as np
from rliable import library, metrics

# Bootstrap replications per interval (P(X > Y) fewer: rliable's calls scipy's Mann-Whitney
# U per condition per replication, about 14 ms a replication for 10 conditions) and the seed of
# numpy's global generator.
IQM_REPS = 10000
POI_REPS = 2000
SEED = 20210802
CONFIDENCE = 0.95

# Success rates on a 50-episode panel are multiples of 0.02. Rows are runs, columns
# conditions (rliable's layout). Each case has ties, all-0 / all-1 conditions and 0/1 scores.
CASES = [
    {
        "name": "5 runs x 10 conditions",
        "x": [
            [1.00, 0.94, 0.00, 1.00, 0.42, 0.80, 0.00, 0.98, 0.50, 0.10],
            [1.00, 0.90, 0.00, 1.00, 0.34, 0.70, 1.00, 0.96, 0.50, 0.30],
            [0.98, 0.96, 0.00, 1.00, 0.50, 0.86, 0.00, 0.98, 0.50, 0.20],
            [1.00, 0.92, 0.00, 1.00, 0.38, 0.62, 1.00, 0.98, 0.52, 0.00],
            [0.96, 0.90, 0.00, 1.00, 0.46, 0.78, 1.00, 1.00, 0.48, 0.24],
        ],
        # The baseline has 4 runs: P(X > Y) over 5 x 4 pairs.
        "y": [
            [0.98, 0.94, 0.00, 1.00, 0.20, 0.80, 0.00, 0.90, 0.50, 0.40],
            [1.00, 0.86, 0.02, 1.00, 0.28, 0.66, 0.00, 0.92, 0.50, 0.36],
            [1.00, 0.90, 0.00, 0.98, 0.30, 0.74, 1.00, 0.94, 0.46, 0.30],
            [0.96, 0.88, 0.00, 1.00, 0.42, 0.70, 0.00, 0.96, 0.54, 0.28],
        ],
    },
    {
        "name": "5 runs x 10 conditions, 0/1 scores",
        "x": [
            [1, 1, 0, 1, 0, 1, 1, 1, 0, 1],
            [1, 0, 0, 1, 1, 1, 1, 1, 0, 1],
            [0, 1, 0, 1, 0, 1, 1, 0, 0, 1],
            [1, 1, 0, 1, 1, 0, 1, 1, 1, 1],
            [1, 1, 0, 1, 0, 1, 0, 1, 0, 1],
        ],
        "y": [
            [1, 0, 0, 1, 0, 1, 1, 0, 0, 1],
            [0, 0, 1, 1, 0, 1, 1, 1, 0, 0],
            [1, 1, 0, 1, 0, 0, 1, 0, 1, 1],
            [1, 0, 0, 0, 1, 1, 1, 1, 0, 1],
            [0, 1, 0, 1, 0, 1, 0, 0, 0, 1],
        ],
    },
    {
        "name": "3 runs x 1 condition",
        "x": [[0.60], [0.90], [0.90]],
        "y": [[0.90], [0.30], [0.60]],
    },
    {
        "name": "1 run x 10 conditions",
        "x": [[1.00, 0.96, 0.00, 1.00, 0.44, 0.82, 1.00, 0.98, 0.50, 0.18]],
        # Equal to x on four conditions (rliable's array_equal branch), 0/1 on two.
        "y": [[1.00, 0.98, 0.00, 1.00, 0.40, 0.82, 0.00, 0.98, 0.50, 0.22]],
    },
]


def _interval(scores, func, reps):
    """rliable's percentile interval of `func` over the stratified bootstrap of `scores`
    (an array for the IQM, a list [x, y] for P(X > Y)), numpy's global generator seeded."""
    np.random.seed(SEED)
    _, ci = library.get_interval_estimates(
        {"k": scores}, func, method="percentile", reps=reps, confidence_interval_size=CONFIDENCE
    )
    return [float(v) for v in np.asarray(ci["k"]).reshape(-1)]


def _iqm(s):
    return np.array([metrics.aggregate_iqm(s)])


def _poi(x, y):
    return np.array([metrics.probability_of_improvement(x, y)])


def case_values(case):
    x = np.asarray(case["x"], dtype=np.float64)
    y = np.asarray(case["y"], dtype=np.float64)
    conds = range(x.shape[1])
    out = {
        "name": case["name"],
        "x": x.tolist(),
        "y": y.tolist(),
        "iqm": float(metrics.aggregate_iqm(x)),
        "iqm_ci95": _interval(x, _iqm, IQM_REPS),
        "y_iqm": float(metrics.aggregate_iqm(y)),
        "poi": float(metrics.probability_of_improvement(x, y)),
        "poi_ci95": _interval([x, y], _poi, POI_REPS),
        "iqm_per_condition": [float(metrics.aggregate_iqm(x[:, [c]])) for c in conds],
        "poi_per_condition": [float(metrics.probability_of_improvement(x[:, [c]], y[:, [c]])) for c in conds],
    }
    # Per-condition intervals (a one-condition bootstrap over runs) for the 5-run matrix's
    # conditions with spread; the 3 x 1 case is the same computation on its own.
    if x.shape[0] == 5 and x.shape[1] == 10 and "0/1" not in case["name"]:
        out["iqm_ci95_per_condition"] = {str(c): _interval(x[:, [c]], _iqm, IQM_REPS) for c in (4, 5, 6)}
    return out


def golden():
    """The whole fixture, as the pinned rliable computes it now."""
    return {
        "about": "rliable's IQM, probability of improvement and stratified-bootstrap percentile "
        "intervals for fixed score matrices (rows runs, columns conditions); written by "
        "tests/golden/make_rliable_golden.py",
        "versions": {p: metadata.version(p) for p in ("rliable", "arch", "numpy", "scipy", "pandas")},
        "bootstrap": {
            "iqm_reps": IQM_REPS,
            "poi_reps": POI_REPS,
            "numpy_global_seed": SEED, "confidence": CONFIDENCE,
            "method": "percentile",
        },
        "cases": [case_values(c) for c in CASES],
    }


if __name__ == "__main__":
    json.dump(golden(), sys.stdout, indent=1)
    sys.stdout.write("\n")
