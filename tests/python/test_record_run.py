"""`pushbench.record_run` + `pushbench.evaluate`: a run made in Python is a row of `pushbench
report`, beside a run the binary trained."""

import json
import subprocess

import pytest

import pushbench
from scripted import ScriptedPolicy


def test_a_python_run_is_a_report_row_beside_a_rust_run(repo, pushbench_bin, tmp_path):
    rust_run, py_run, report = tmp_path / "rust-dqn", tmp_path / "py-run", tmp_path / "report"
    run = lambda *args: subprocess.run([pushbench_bin, *args], cwd=repo, check=True, capture_output=True)  # noqa: E731
    run("train", "--config", "configs/dqn.toml", "--seed", "0", "--out", rust_run,
        "--total-timesteps", "1500", "--eval-every", "0", "--checkpoint-every", "1500")
    run("eval", "--checkpoint", rust_run, "--panel", "panels/smoke.toml", "--out", rust_run / "eval")

    curve = [(1000, 0.25), (2000, 0.75)]
    pushbench.record_run(py_run, variant="py-scripted", seed=7, trainer="scripted policy, ported to Python",
                         config_toml="note = 'no hyperparameters'\n", curve=curve)
    pushbench.evaluate(ScriptedPolicy(), name="scripted (Python)", panel="smoke", out=py_run / "eval")
    meta = json.loads((py_run / "run.json").read_text())
    assert (meta["seed"], meta["trainer"], meta["action_set"]) == (7, "scripted policy, ported to Python", "planar-9")
    assert meta["scene"]["task"] == "push-v1"
    assert (py_run / "config.toml").read_text() == "note = 'no hyperparameters'\n"
    lines = [json.loads(line) for line in (py_run / "metrics.jsonl").read_text().splitlines()]
    assert [(p["global_step"], p["eval/success_rate"]) for p in lines] == curve

    run("report", rust_run, py_run, "--out", report)
    table = json.loads((report / "table.json").read_text())
    (panel,) = table["panels"]  # one panel: both were evaluated on the smoke panel
    rows = {(r["variant"], r["condition"]): r for r in panel["rows"] if not r["aggregate"]}
    assert {v for v, _ in rows} == {"dqn", "py-scripted"}
    ours = json.loads((py_run / "eval" / "metrics.json").read_text())
    for c in ours["conditions"]:
        row = rows[("py-scripted", c["condition"])]
        assert row["run_seeds"] == [7]
        assert row["success_iqm"]["value"] == pytest.approx(c["success_rate"])
        assert row["return_mean"] == pytest.approx(c["return_mean"])
    assert "| py-scripted | nominal |" in (report / "table.md").read_text()


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(variant=""), ValueError, r"variant must be a non-empty string"),
        (dict(variant="a/b"), ValueError, r"variant 'a/b'"),
        (dict(seed=-1), ValueError, r"seed must be non-negative, got -1"),
        (dict(seed=1.5), TypeError, r"seed must be an integer"),
        (dict(config_toml="gamma = "), ValueError, r"config_toml is not valid TOML"),
        (dict(curve=[(10, 0.5), (5, 0.6)]), ValueError, r"curve\[1\].*steps must increase"),
        (dict(curve=[(10, 1.5)]), ValueError, r"curve\[0\].*in \[0, 1\]"),
        (dict(curve=[10]), TypeError, r"curve\[0\] = 10"),
        (dict(action_set="planar-7"), ValueError, r"planar-7"),
    ],
    ids=["variant", "variant-slash", "seed", "seed-float", "toml", "curve-order", "curve-rate", "curve-pair", "actions"],
)
def test_bad_run_records_are_refused_naming_the_field(tmp_path, kwargs, error, match):
    args = dict(variant="v", seed=0, trainer="t") | kwargs
    with pytest.raises(error, match=match):
        pushbench.record_run(tmp_path / "run", **args)
