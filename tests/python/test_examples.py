"""The examples run end to end (tiny budgets: they check wiring, not learning)."""

import json
import subprocess
import sys
import tomllib


def run(repo, *args):
    result = subprocess.run([sys.executable, *args], cwd=repo, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def test_sb3_dqn_example_trains_records_and_evaluates_a_run(repo, tmp_path):
    out = run(repo, "examples/sb3_dqn.py", "--steps", "1500", "--eval-every", "1000", "--seed", "3",
              "--panel", "smoke", "--out", str(tmp_path))
    assert "trained 1500 steps in" in out and "evaluated on panel smoke (9 episodes) in" in out
    assert (tmp_path / "model.zip").is_file()
    meta = json.loads((tmp_path / "run.json").read_text())
    assert meta["seed"] == 3 and meta["config_source"] == "sb3-dqn"
    assert meta["trainer"].startswith("stable-baselines3 ") and meta["trainer"].endswith(" DQN")
    config = tomllib.loads((tmp_path / "config.toml").read_text())
    dqn = tomllib.loads((repo / "configs" / "dqn.toml").read_text())
    assert (config["gamma"], config["learning_rate"], config["batch_size"]) == (dqn["gamma"], dqn["lr"], dqn["batch_size"])
    assert config["net_arch"] == dqn["hidden"] and config["obs_scale"] == dqn["obs_scale"]
    curve = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [p["global_step"] for p in curve] == [1000, 1500]
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert metrics["complete"] and metrics["panel"] == "smoke"
    assert metrics["gamma"] == dqn["gamma"] and metrics["bootstrap_source"] == "policy"
    assert metrics["provenance"]["policy"] == "sb3 DQN, seed 3"


def test_cleanrl_dqn_example_runs_on_the_vector_env(repo):
    out = run(repo, "examples/cleanrl_dqn.py", "--total-timesteps", "1600", "--num-envs", "4")
    assert out.strip().splitlines()[-1].startswith("done: ")
