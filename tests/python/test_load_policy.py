"""`pushbench.load_policy`: a published DQN checkpoint (results/collector, seed 0) as a Python
policy, run through the Rust library; it plays what `pushbench eval` plays (real MuJoCo, the
smoke panel)."""

import json
import shutil
import subprocess

import numpy as np
import pytest

import pushbench

PUBLISHED = "results/collector/runs/collector-pipelined/seed-0"


def rust_and_python_metrics(repo, pushbench_bin, tmp_path, checkpoint, policy, name):
    """metrics.json of `pushbench eval --checkpoint` and of `pushbench.evaluate(policy)` on the
    smoke panel."""
    rust_dir = tmp_path / "rust"
    subprocess.run(
        [pushbench_bin, "eval", "--checkpoint", checkpoint, "--panel", "panels/smoke.toml", "--out", rust_dir],
        cwd=repo, check=True, capture_output=True,
    )
    py = pushbench.evaluate(
        policy, name=name, panel="smoke", out=tmp_path / "py", gamma=policy.gamma, action_set=policy.action_set,
    )
    return json.loads((rust_dir / "metrics.json").read_text()), py


def test_a_published_checkpoint_scores_in_python_as_pushbench_eval_scores_it(repo, pushbench_bin, tmp_path):
    policy = pushbench.load_policy(repo / PUBLISHED)
    sidecar = json.loads((repo / PUBLISHED / "checkpoints" / "step-000300000.json").read_text())
    assert (policy.sha256, policy.step, policy.seed) == (sidecar["sha256"], 300000, 0)
    assert (policy.action_set, policy.gamma) == ("planar-9", 0.95)
    rust, py = rust_and_python_metrics(repo, pushbench_bin, tmp_path, PUBLISHED, policy, "published DQN seed 0")
    assert [c["condition"] for c in py["conditions"]] == [c["condition"] for c in rust["conditions"]]
    for p, r in zip(py["conditions"], rust["conditions"]):
        # The same actions (so the same episodes) and the same online Q; only the bootstrap
        # differs (the policy's own Q here, the target network in `pushbench eval`).
        for key in ("episodes", "transitions", "successes", "return_mean", "mean_length", "action_histogram", "end_reasons", "mean_max_q"):
            assert p[key] == r[key], (p["condition"], key)
    assert py["bootstrap_source"] == "policy" and rust["bootstrap_source"] == "target"


def test_one_observation_and_a_batch_agree(repo):
    policy = pushbench.load_policy(repo / PUBLISHED / "checkpoints" / "step-000300000.safetensors")
    obs = np.random.default_rng(0).normal(size=(5, 21)).astype(np.float32)
    actions, q = policy(obs, np.arange(5, dtype=np.uint64))
    assert actions.shape == (5,) and q.shape == (5, 9)
    assert (actions == q.argmax(axis=1)).all()
    # One observation alone: the same action; Q equal up to the last bits (the matrix product
    # sums a lone row in another order than a batch's).
    a0, q0 = policy(obs[0])
    assert a0 == actions[0]
    np.testing.assert_allclose(q0, q[0], rtol=1e-6, atol=0)


def test_a_corrupt_copy_is_refused_naming_the_file(repo, tmp_path):
    src = repo / PUBLISHED / "checkpoints"
    shutil.copy(src / "step-000300000.json", tmp_path / "ck.json")
    data = bytearray((src / "step-000300000.safetensors").read_bytes())
    data[-1] ^= 1
    (tmp_path / "ck.safetensors").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="ck.safetensors.*corrupt or truncated"):
        pushbench.load_policy(tmp_path / "ck.safetensors")
    (tmp_path / "ck.json").unlink()
    with pytest.raises(ValueError, match="no sidecar"):
        pushbench.load_policy(tmp_path / "ck.safetensors")


TD3 = "results/learners/runs/learner-td3/seed-0"


def test_a_published_actor_critic_scores_in_python_as_pushbench_eval_scores_it(repo, pushbench_bin, tmp_path):
    policy = pushbench.load_policy(repo / TD3)
    sidecar = json.loads((repo / TD3 / "checkpoints" / "step-000300000.json").read_text())
    assert (policy.sha256, policy.algorithm, policy.action_set) == (sidecar["sha256"], "td3", "planar-box")
    obs = np.random.default_rng(1).normal(size=(4, 21)).astype(np.float32)
    actions, q = policy(obs, np.arange(4, dtype=np.uint64))
    assert actions.shape == (4, 2) and actions.dtype == np.float32 and np.abs(actions).max() <= 1.0
    assert q.shape == (4, 2), "TD3's twin critics"
    rust, py = rust_and_python_metrics(repo, pushbench_bin, tmp_path, TD3, policy, "published TD3 seed 0")
    for p, r in zip(py["conditions"], rust["conditions"], strict=True):
        # The same actor's actions, so the same episodes; the critics' Q of them is the same.
        for key in ("condition", "episodes", "transitions", "successes", "return_mean", "mean_length", "end_reasons"):
            assert p[key] == r[key], (p["condition"], key)
        assert p["mean_max_q"] == pytest.approx(r["mean_max_q"], rel=1e-6), p["condition"]
