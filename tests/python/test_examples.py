"""The examples run end to end (tiny budgets: they check wiring, not learning)."""

import subprocess
import sys


def run(repo, *args):
    result = subprocess.run([sys.executable, *args], cwd=repo, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def test_sb3_dqn_example_runs_with_the_config_hyperparameters(repo, tmp_path):
    out = run(repo, "examples/sb3_dqn.py", "--steps", "1500", "--seed", "0", "--out", str(tmp_path))
    assert "greedy success on nominal seeds" in out
    assert (tmp_path / "model.zip").is_file()


def test_cleanrl_dqn_example_runs_on_the_vector_env(repo):
    out = run(repo, "examples/cleanrl_dqn.py", "--total-timesteps", "1600", "--num-envs", "4")
    assert out.strip().splitlines()[-1].startswith("done: ")
