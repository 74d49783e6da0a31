"""Are two variants' per-seed results distinguishable? An exact two-sided permutation test.

    python3 scripts/seed_permutation_test.py RUNS_A RUNS_B [--metric success|value_bias|abs_td_p50]

RUNS_A and RUNS_B are directories holding run directories (each with `eval/metrics.json`, as a
sweep's `cells/VARIANT/` or a report's `runs/VARIANT/` does). Each run contributes one number
per metric: its mean over the panel's conditions of the condition's success rate, value bias or
|δ| median (conditions weigh equally, as in the report's "all conditions" row). The statistic is
the difference of the two groups' means; the p-value is the share of all C(nA + nB, nA) ways to
relabel the runs whose |difference| is at least the observed one (exact, no sampling: 252
relabelings for 5 + 5 seeds, so the smallest p-value possible is 2/252 ≈ 0.008).

Why a permutation test: with 5 seeds per arm nothing about the distribution of a run's score
can be assumed; the permutation test assumes only that, under the null hypothesis "the switch
changes nothing", the labels are exchangeable. It is the test `configs/dqn.toml` and
results/collector/README.md cite. Standard library only.
"""

import argparse
import itertools
import json
import math
import pathlib
import sys

METRICS = {
    "success": lambda c: c["success_rate"],
    "value_bias": lambda c: c.get("value_bias"),
    "abs_td_p50": lambda c: (c.get("abs_td_error_quantiles") or {}).get("p50"),
}


def per_run(root: pathlib.Path, metric: str) -> list[tuple[str, float]]:
    files = sorted(root.glob("*/eval/metrics.json"))
    if not files:
        raise SystemExit(f"{root}: no */eval/metrics.json (expected a directory of run directories)")
    out = []
    for f in files:
        m = json.loads(f.read_text())
        if not m.get("complete"):
            raise SystemExit(f"{f}: the evaluation is not complete")
        values = [METRICS[metric](c) for c in m["conditions"]]
        if any(v is None for v in values):
            raise SystemExit(f"{f}: a condition has no `{metric}` (a policy without Q-values?)")
        out.append((f.parent.parent.name, sum(values) / len(values)))
    return out


def permutation_p(a: list[float], b: list[float]) -> tuple[float, float]:
    pooled = a + b
    observed = sum(a) / len(a) - sum(b) / len(b)
    total = sum(pooled)
    hits = count = 0
    for idx in itertools.combinations(range(len(pooled)), len(a)):
        s = sum(pooled[i] for i in idx)
        diff = s / len(a) - (total - s) / len(b)
        count += 1
        # A relative tolerance so that relabelings equal to the observed one count as ≥.
        if abs(diff) >= abs(observed) - 1e-12 * max(1.0, abs(observed)):
            hits += 1
    return observed, hits / count


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs_a", type=pathlib.Path)
    p.add_argument("runs_b", type=pathlib.Path)
    p.add_argument("--metric", choices=sorted(METRICS), action="append")
    args = p.parse_args()
    for metric in args.metric or ["success", "value_bias"]:
        a, b = per_run(args.runs_a, metric), per_run(args.runs_b, metric)
        diff, pval = permutation_p([v for _, v in a], [v for _, v in b])
        n = math.comb(len(a) + len(b), len(a))
        show = lambda runs: ", ".join(f"{name} {v:.4f}" for name, v in runs)
        print(f"{metric}: A [{show(a)}]")
        print(f"{metric}: B [{show(b)}]")
        print(f"{metric}: mean(A) − mean(B) = {diff:+.4f}, exact two-sided permutation p = {pval:.3f} ({n} relabelings)")


if __name__ == "__main__":
    sys.exit(main())
