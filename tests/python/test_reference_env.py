"""The pure-Python push-v1 (scripts/push_v1_mujoco.py, written from docs/push-v1.md on the
`mujoco` bindings) against the Rust env: a second, independent reading of the definition.

Both start from the same explicit initial state (the reference draws it; the Rust env takes it
as `reset(options={"init": …})`) and get the same actions: the scripted policy's, on the Rust
env's observations, with random actions mixed in, plus episodes made to hit the workspace
boundary and to lose the object. Every observation value is compared to f32 tolerance, the
reward and each of its terms to 1e-9, and the endings exactly. Two tests show the comparison
can fail: with the reference reading positions one physics step stale, and with a wrong reach
weight.
"""

import math
import pathlib
import sys

import numpy as np
import pytest

import pushbench
from scripted import ScriptedPolicy

REPO = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "scripts"))
import push_v1_mujoco  # noqa: E402

SCENE = str(REPO / "models" / "push" / "scene.xml")
OBS_NAMES = [name for name, _, length in pushbench._native.OBS_FIELDS for _ in range(length)]


def episodes(reference):
    """(initial state, action chooser) per episode: scripted + 15% random, to the wall, off the table."""
    plans = []
    for k in range(6):
        rng = np.random.default_rng(100 + k)
        policy = ScriptedPolicy()
        plans.append((reference.draw_start(rng), lambda t, obs, p=policy, r=rng: p.act(0, obs) if r.random() > 0.15 else int(r.integers(9))))
    wall = reference.draw_start(np.random.default_rng(7))
    plans.append((wall, lambda t, obs: 4 if t < 12 else 1))  # push_neg_y into y = −0.30, then +x
    off = {"gripper": [0.0, -0.15, 0.025], "object_pos": [0.0, 0.42, 0.025], "object_yaw": 0.3, "goal": [0.1, 0.0]}
    plans.append((off, lambda t, obs: 3))  # a block placed beside the table: lost
    return plans


def compare(reference, rust):
    """Steps both envs through `episodes` and asserts they agree; returns what was exercised."""
    seen = {"contact": 0, "collision_onset": 0, "force_spike_onset": 0}
    ends = []
    for e, (start, choose) in enumerate(episodes(reference)):
        ref_obs, _ = reference.reset(options={"init": start})
        rust_obs, _ = rust.reset(seed=e, options={"init": start})
        np.testing.assert_allclose(ref_obs, rust_obs, rtol=1e-5, atol=1e-6, err_msg=f"episode {e} reset")
        for t in range(100):
            action = choose(t, rust_obs)
            ref_obs, ref_r, ref_term, ref_trunc, ref_info = reference.step(action)
            rust_obs, rust_r, rust_term, rust_trunc, rust_info = rust.step(action)
            where = f"episode {e} step {t + 1} (action {action})"
            bad = ~np.isclose(ref_obs, rust_obs, rtol=1e-5, atol=1e-6)
            assert not bad.any(), f"{where}: {[(OBS_NAMES[i], ref_obs[i], rust_obs[i]) for i in np.flatnonzero(bad)]}"
            for term, value in rust_info["reward_terms"].items():
                assert ref_info["reward_terms"][term] == pytest.approx(value, abs=1e-9), f"{where}: term {term}"
            assert ref_r == pytest.approx(rust_r, abs=1e-9), where
            assert (ref_term, ref_trunc, ref_info["end_reason"]) == (rust_term, rust_trunc, rust_info["end_reason"]), where
            seen["contact"] += int(rust_obs[18] > 0)
            seen["collision_onset"] += rust_info["events"]["collision_onset"]
            seen["force_spike_onset"] += rust_info["events"]["force_spike_onset"]
            if rust_term or rust_trunc:
                ends.append(rust_info["end_reason"])
                break
    return seen, ends


@pytest.fixture
def envs():
    return push_v1_mujoco.PushV1Mujoco(), pushbench.PushEnv(scene=SCENE)


def test_reference_steps_like_the_rust_env_from_the_same_state(envs):
    seen, ends = compare(*envs)
    # The comparison covered contact, both onsets and every reachable ending.
    assert all(count > 0 for count in seen.values()), seen
    assert {"success", "time_limit", "object_lost"} <= set(ends), ends


def test_the_comparison_catches_positions_one_physics_step_stale(envs, monkeypatch):
    monkeypatch.setattr(push_v1_mujoco.mujoco, "mj_kinematics", lambda model, data: None)
    with pytest.raises(AssertionError, match="grip_pos|obj_minus_grip"):
        compare(*envs)


def test_the_comparison_catches_a_wrong_reward_weight(envs, monkeypatch):
    monkeypatch.setitem(push_v1_mujoco.REWARD_WEIGHTS, "reach", 1.5)
    with pytest.raises(AssertionError, match="term reach"):
        compare(*envs)


def test_both_reset_distributions_are_the_definitions():
    """Object xy in [−0.10, 0.10]², yaw in [−π, π), goal in [−0.15, 0.15]² at least 0.10 from
    the object, gripper at home: the reference's draws and the Rust env's seeded resets."""
    reference, rust = push_v1_mujoco.PushV1Mujoco(), pushbench.PushEnv(scene=SCENE)
    rng = np.random.default_rng(0)
    for seed in range(200):
        for obs in (reference.reset(options={"init": reference.draw_start(rng)})[0], rust.reset(seed=seed)[0]):
            grip, obj, goal = obs[0:3].astype(float), obs[6:9].astype(float), obs[11:13].astype(float)
            assert grip == pytest.approx([0.0, -0.15, 0.025], abs=1e-6)
            assert np.all(np.abs(obj[:2]) <= 0.10 + 1e-6) and obj[2] == pytest.approx(0.025, abs=1e-6)
            assert np.all(np.abs(goal) <= 0.15 + 1e-6)
            assert math.dist(goal, obj[:2]) >= 0.10 - 1e-6
            assert obs[9] ** 2 + obs[10] ** 2 == pytest.approx(1.0, abs=1e-5)
