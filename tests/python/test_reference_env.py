"""The pure-Python push-v1 (scripts/push_v1_mujoco.py, written from docs/push-v1.md on the
`mujoco` bindings) against the Rust env: a second, independent reading of the definition.

Both start from the same explicit initial state (the reference draws it; the Rust env takes it
as `reset(options={"init": …})`) and get the same actions: the scripted policy's, on the Rust
env's observations, with random actions mixed in, plus episodes made to hit the workspace
boundary and to lose the object. Every observation value is compared to f32 tolerance, the
reward and each of its terms to 1e-9, and the endings exactly. Two tests show the comparison
can fail: with the reference reading positions one physics step stale, and with a wrong reach
weight.

The continuous set `planar-box` gets the same comparison (both envs built with
`action_set="planar-box"`): the scripted choices played as their box points, mixed with
uniform actions from a box larger than [−1, 1]² (so some are clipped), and the same wall and
off-table episodes; the applied action and `action_clipped` are compared too. A wrong box step
(0.021 m per unit) shows that comparison can fail.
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


def box_point(action_id):
    """A planar-9 action as its point of the box (docs/push-v1.md: push_pos_x is (1, 0))."""
    _, dx, dy = push_v1_mujoco.PLANAR_9[action_id]
    return np.array([dx, dy], dtype=np.float32) / np.float32(push_v1_mujoco.BOX_STEP)


def box_episodes(reference):
    """`episodes` on planar-box: scripted choices as box points + 30% uniform in [−1.3, 1.3]²."""
    plans = []
    for k in range(6):
        rng = np.random.default_rng(200 + k)
        policy = ScriptedPolicy()

        def choose(t, obs, p=policy, r=rng):
            if r.random() > 0.3:
                return box_point(p.act(0, obs))
            return r.uniform(-1.3, 1.3, size=2).astype(np.float32)

        plans.append((reference.draw_start(rng), choose))
    wall = reference.draw_start(np.random.default_rng(7))
    plans.append((wall, lambda t, obs: np.array([0.1, -1.0] if t < 12 else [1.0, 0.2], dtype=np.float32)))
    off = {"gripper": [0.0, -0.15, 0.025], "object_pos": [0.0, 0.42, 0.025], "object_yaw": 0.3, "goal": [0.1, 0.0]}
    plans.append((off, lambda t, obs: np.array([0.0, 1.0], dtype=np.float32)))
    return plans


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


def compare(reference, rust, plans=episodes):
    """Steps both envs through `plans(reference)` and asserts they agree; returns what was exercised."""
    seen = {"contact": 0, "collision_onset": 0, "force_spike_onset": 0, "action_clipped": 0}
    ends = []
    for e, (start, choose) in enumerate(plans(reference)):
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
            if "action_clipped" in rust_info:
                assert ref_info["action_clipped"] == rust_info["action_clipped"], where
                np.testing.assert_array_equal(ref_info["action"], rust_info["action"], err_msg=where)
                seen["action_clipped"] += rust_info["action_clipped"]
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


@pytest.fixture
def box_envs():
    return push_v1_mujoco.PushV1Mujoco(action_set="planar-box"), pushbench.PushEnv(scene=SCENE, action_set="planar-box")


def test_reference_steps_like_the_rust_env_from_the_same_state(envs):
    seen, ends = compare(*envs)
    # The comparison covered contact, both onsets and every reachable ending.
    seen.pop("action_clipped")  # planar-9 has no box to clip to
    assert all(count > 0 for count in seen.values()), seen
    assert {"success", "time_limit", "object_lost"} <= set(ends), ends


def test_reference_planar_box_steps_like_the_rust_env(box_envs):
    reference, rust = box_envs
    assert reference.action_space == rust.action_space
    seen, ends = compare(reference, rust, box_episodes)
    # Contact, both onsets, clipped actions and every reachable ending were exercised.
    assert all(count > 0 for count in seen.values()), seen
    assert {"success", "time_limit", "object_lost"} <= set(ends), ends


def test_the_box_comparison_catches_a_wrong_box_step(box_envs, monkeypatch):
    monkeypatch.setattr(push_v1_mujoco, "BOX_STEP", 0.021)
    with pytest.raises(AssertionError, match="grip_pos|obj_minus_grip|grip_vel"):
        compare(*box_envs, box_episodes)


def test_the_reference_refuses_a_malformed_box_action(box_envs):
    reference, _ = box_envs
    reference.reset(options={"init": reference.draw_start(np.random.default_rng(0))})
    for bad in ([0.5], [0.1, float("nan")], [np.inf, 0.0]):
        with pytest.raises(ValueError, match="planar-box action"):
            reference.step(bad)
    with pytest.raises(ValueError, match="action_set 'planar-7'"):
        push_v1_mujoco.PushV1Mujoco(action_set="planar-7")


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
