"""scripts/seed_permutation_test.py: the exact permutation test the published comparisons cite."""

import importlib.util
import json
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("seed_permutation_test", REPO / "scripts" / "seed_permutation_test.py")
perm = importlib.util.module_from_spec(spec)
spec.loader.exec_module(perm)


def test_fully_separated_groups_get_the_smallest_p_value():
    diff, p = perm.permutation_p([1.0, 1.1, 1.2, 1.3, 1.4], [0.0, 0.1, 0.2, 0.3, 0.4])
    assert diff == pytest.approx(1.0)
    assert p == pytest.approx(2 / 252)  # the observed split and its mirror image


def test_exchangeable_groups_are_not_distinguished():
    diff, p = perm.permutation_p([0.1, 0.5, 0.3], [0.1, 0.5, 0.3])
    assert diff == 0 and p == 1.0
    # One overlap: brute force over the 10 relabelings of 2 + 3 by hand.
    _, p = perm.permutation_p([0.0, 3.0], [1.0, 2.0, 4.0])
    splits = [(0.0, 1.0), (0.0, 2.0), (0.0, 3.0), (0.0, 4.0), (1.0, 2.0), (1.0, 3.0), (1.0, 4.0), (2.0, 3.0), (2.0, 4.0), (3.0, 4.0)]
    observed = abs(1.5 - 7 / 3)
    want = sum(abs(sum(s) / 2 - (10 - sum(s)) / 3) >= observed - 1e-12 for s in splits) / 10
    assert p == pytest.approx(want)


def test_runs_are_read_from_their_evaluations(tmp_path):
    for i, rates in enumerate([(1.0, 0.5), (0.5, 0.5)]):
        d = tmp_path / f"seed-{i}" / "eval"
        d.mkdir(parents=True)
        conds = [{"success_rate": r, "value_bias": 0.1 * i} for r in rates]
        (d / "metrics.json").write_text(json.dumps({"complete": True, "conditions": conds}))
    runs = perm.per_run(tmp_path, "success")
    assert runs == [("seed-0", 0.75), ("seed-1", 0.5)]
    assert perm.per_run(tmp_path, "value_bias")[1] == ("seed-1", pytest.approx(0.1))
    with pytest.raises(SystemExit, match="no \\*/eval/metrics.json"):
        perm.per_run(tmp_path / "seed-0", "success")
