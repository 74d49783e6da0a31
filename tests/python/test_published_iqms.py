"""Every IQM published in results/*/table.json (and results/*/*/table.json) is rliable's on the same scores.

For each table, each row's scores are read from the evidence the row cites (its runs'
`eval/metrics.json`, copied beside the table by `pushbench report --publish`): the runs' success
rates on the row's condition, or on every condition of the panel for an "all conditions" row.
The row's IQM must equal `rliable.metrics.aggregate_iqm` of that runs x conditions matrix, and
its P(improvement) rliable's `probability_of_improvement` against the baseline row's runs.
Each learning-curve point must be the IQM of the variant's runs' `eval/success_rate` at that
step (`metrics.jsonl`). Only the last bits may differ (the same scores summed in another order).
"""

import json
import pathlib

import numpy as np
import pytest
from rliable import metrics

REPO = pathlib.Path(__file__).resolve().parents[2]
# results/NAME/table.json, and a table's companion on another panel (results/pixels/lighting/).
TABLES = sorted([*(REPO / "results").glob("*/table.json"), *(REPO / "results").glob("*/*/table.json")])
TOL = 1e-12


def test_there_are_published_tables():
    assert TABLES, "no results/*/table.json"


def _metrics(table_dir, run_dir):
    path = table_dir / run_dir / "eval" / "metrics.json"
    m = json.loads(path.read_text())
    assert m["complete"], f"{path}: an incomplete evaluation is in a row"
    return path, {c["condition"]: c["success_rate"] for c in m["conditions"]}


def _scores(table_dir, row, conditions):
    """runs x conditions success rates of `row`'s runs, from their eval/metrics.json."""
    out = []
    for d in row["run_dirs"]:
        path, by_cond = _metrics(table_dir, d)
        missing = [c for c in conditions if c not in by_cond]
        assert not missing, f"{path}: no condition {missing}"
        out.append([by_cond[c] for c in conditions])
    return np.asarray(out, dtype=np.float64)


@pytest.mark.parametrize("table", TABLES, ids=[t.parent.name for t in TABLES])
def test_every_row_iqm_and_poi_is_rliables(table):
    t = json.loads(table.read_text())
    checked = 0
    for panel in t["panels"]:
        def conds(row):
            return panel["conditions"] if row["aggregate"] else [row["condition"]]

        rows = {(r["variant"], r["condition"]): r for r in panel["rows"]}
        for row in panel["rows"]:
            x = _scores(table.parent, row, conds(row))
            assert x.shape[0] == row["seeds"]["used"], f"{table}: {row['variant']} cites {x.shape[0]} runs"
            want = metrics.aggregate_iqm(x)
            got = row["success_iqm"]["value"]
            assert abs(got - want) <= TOL, (
                f"{table}: {row['variant']} / {row['condition']}: published IQM {got!r}, rliable {want!r}"
            )
            lo, hi = row["success_iqm"]["ci95"]
            assert lo <= got <= hi, f"{table}: {row['variant']} / {row['condition']}: {got} outside [{lo}, {hi}]"
            if row["poi"] is not None:
                base = rows[(row["poi"]["baseline"], row["condition"])]
                y = _scores(table.parent, base, conds(row))
                want = metrics.probability_of_improvement(x, y)
                got = row["poi"]["value"]
                assert abs(got - want) <= TOL, (
                    f"{table}: {row['variant']} / {row['condition']}: published P(improvement) {got!r}, "
                    f"rliable {want!r}"
                )
            checked += 1
    assert checked > 0, f"{table}: no rows"


@pytest.mark.parametrize("table", TABLES, ids=[t.parent.name for t in TABLES])
def test_every_learning_curve_iqm_is_rliables(table):
    t = json.loads(table.read_text())
    for curve in t["curves"]:
        runs = [r for r in t["runs"] if r["variant"] == curve["variant"] and r["status"] == "complete"]
        by_step = {}
        for r in runs:
            path = table.parent / r["dir"] / "metrics.jsonl"
            if not path.is_file():
                continue
            per_run = {}
            for line in path.read_text().splitlines():
                if line.strip():
                    v = json.loads(line)
                    if "eval/success_rate" in v:
                        per_run[v["global_step"]] = v["eval/success_rate"]  # the last value of a step
            for step, s in per_run.items():
                by_step.setdefault(step, []).append(s)
        assert [p["step"] for p in curve["points"]] == sorted(by_step), f"{table}: {curve['variant']} steps"
        for p in curve["points"]:
            scores = np.asarray(by_step[p["step"]], dtype=np.float64).reshape(-1, 1)
            assert p["n"] == scores.shape[0]
            want = metrics.aggregate_iqm(scores)
            got = p["success_iqm"]["value"]
            assert abs(got - want) <= TOL, (
                f"{table}: curve {curve['variant']} at step {p['step']}: published IQM {got!r}, rliable {want!r}"
            )
