"""The continuous set planar-box from Python: Box space, both checkers, the discrete episodes
replayed bit for bit through the box points, clipping reported, bad actions refused."""

import json
import subprocess

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pushbench

# docs/push-v1.md: `push_pos_x` is a = (1, 0), a nudge is a component of ±0.25.
BOX_POINTS = {
    "hold": (0.0, 0.0),
    "push_pos_x": (1.0, 0.0),
    "push_neg_x": (-1.0, 0.0),
    "push_pos_y": (0.0, 1.0),
    "push_neg_y": (0.0, -1.0),
    "nudge_pos_x": (0.25, 0.0),
    "nudge_neg_x": (-0.25, 0.0),
    "nudge_pos_y": (0.0, 0.25),
    "nudge_neg_y": (0.0, -0.25),
}


def box_env(**kwargs):
    return pushbench.PushEnv(action_set="planar-box", **kwargs)


def test_gymnasium_check_env_passes():
    check_env(box_env(), skip_render_check=True)


def test_sb3_check_env_passes():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    sb3_check_env(box_env(), warn=True)


def test_action_space_is_the_unit_box_and_make_takes_the_set():
    env = gymnasium.make("pushbench/Push-v1", action_set="planar-box")
    assert isinstance(env.unwrapped, pushbench.PushEnv)
    assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.unwrapped.action_names == []
    assert env.unwrapped.native.action_dim == 2 and env.unwrapped.native.n_actions == 0
    assert pushbench.PushEnv().native.action_dim is None


def test_box_points_replay_the_planar_9_episode_bit_for_bit():
    discrete, continuous = pushbench.PushEnv(), box_env()
    names = discrete.action_names
    rng = np.random.default_rng(0)
    ids = [3] * 6 + [1] * 8 + [4] * 18 + list(rng.integers(0, 9, size=68))
    o_d, _ = discrete.reset(seed=42)
    o_c, _ = continuous.reset(seed=42)
    assert o_d.tobytes() == o_c.tobytes()
    clipped = 0
    for k, a in enumerate(ids):
        point = np.array(BOX_POINTS[names[a]], dtype=np.float32)
        o_d, r_d, term_d, trunc_d, i_d = discrete.step(int(a))
        o_c, r_c, term_c, trunc_c, i_c = continuous.step(point)
        assert o_d.tobytes() == o_c.tobytes(), f"step {k}"
        assert (r_d, term_d, trunc_d) == (r_c, term_c, trunc_c), f"step {k}"
        assert discrete.native.state_hash() == continuous.native.state_hash(), f"step {k}"
        assert i_c["reward_terms"] == i_d["reward_terms"] and i_c["clipped"] == i_d["clipped"]
        assert not i_c["action_clipped"] and i_c["action"].tolist() == point.tolist()
        clipped += i_c["clipped"]
        if term_d or trunc_d:
            break
    assert k == 99 and trunc_c, "the whole episode was compared"
    assert clipped > 0, "the workspace clip was exercised"


def test_out_of_box_actions_are_clipped_and_reported():
    outside, edge = box_env(), box_env()
    outside.reset(seed=11)
    edge.reset(seed=11)
    for given, inside in [((3.0, -2.0), (1.0, -1.0)), ([1e40, 0.5], (1.0, 0.5)), (np.array([-7, 0]), (-1.0, 0.0))]:
        o1, r1, *_, i1 = outside.step(given)
        o2, r2, *_, i2 = edge.step(np.array(inside, dtype=np.float32))
        assert i1["action_clipped"] and not i2["action_clipped"], given
        assert i1["action"].tolist() == list(inside) and i1["action"].dtype == np.float32
        assert o1.tobytes() == o2.tobytes() and r1 == r2
        assert outside.native.state_hash() == edge.native.state_hash()


def test_bad_actions_are_refused_naming_them():
    env = box_env()
    env.reset(seed=0)
    before = env.native.state_hash()
    for action, error, needle in [
        ([np.nan, 0.0], ValueError, "nan"),
        (np.array([0.0, np.inf], dtype=np.float32), ValueError, "inf"),
        ([0.5], ValueError, "shape (1,)"),
        ([0.5, 0.5, 0.5], ValueError, "shape (3,)"),
        (np.zeros((1, 2)), ValueError, "shape (1, 2)"),
        (0.5, ValueError, "shape ()"),
        ("1,0", TypeError, "'1,0'"),
        ([None, 1.0], TypeError, "None"),
        ([1.0, [2.0, 3.0]], ValueError, "[1.0, [2.0, 3.0]]"),
    ]:
        with pytest.raises(error) as e:
            env.step(action)
        assert needle in str(e.value), f"{action!r}: {e.value}"
    assert env.native.state_hash() == before, "a refused action does not move the simulation"
    _, _, _, _, info = env.step([0.0, 0.0])
    assert info["step"] == 0, "refusals are not steps"
    # The native layer (one `step` for both kinds) refuses on its own too, and a discrete env
    # refuses a vector.
    with pytest.raises(ValueError, match="not a finite number"):
        env.native.step([0.0, float("nan")])
    with pytest.raises(ValueError, match="takes actions of 2 values, got 3"):
        env.native.step([0.0, 0.0, 0.0])
    discrete = pushbench.PushEnv()
    discrete.reset(seed=0)
    with pytest.raises(ValueError, match="planar-9 takes a discrete action id"):
        discrete.native.step([1.0, 0.0])
    with pytest.raises(ValueError, match="planar-box takes a continuous action"):
        env.native.step(0)


def test_python_matches_pushbench_rollout_on_planar_box(pushbench_bin):
    pairs = "1,0;0.25,-1;0,0;-0.6,0.3;3,-2"
    lines = subprocess.run(
        [pushbench_bin, "rollout", "--seeds", "5", "--action-set", "planar-box", "--actions", pairs],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.splitlines()
    steps = [json.loads(line) for line in lines[1:]]
    env = box_env()
    env.reset(seed=5)
    for pair, line in zip(pairs.split(";"), steps):
        _, reward, _, _, info = env.step([float(v) for v in pair.split(",")])
        assert format(env.native.state_hash(), "016x") == line["state_hash"], pair
        assert reward == line["reward"] and info["action_clipped"] == line["action_clipped"]
        assert info["action"].tolist() == line["action_applied"]


def test_vectors_of_planar_box_envs_are_sync_vector_envs():
    with pytest.raises(ValueError, match="discrete action sets only"):
        pushbench.PushVecEnv(num_envs=2, action_set="planar-box")
    envs = gymnasium.vector.SyncVectorEnv([lambda: box_env() for _ in range(2)])
    obs, _ = envs.reset(seed=[1, 2])
    assert obs.shape == (2, 21)
    obs, rewards, *_ = envs.step(np.array([[1.0, 0.0], [0.0, -1.0]], dtype=np.float32))
    assert rewards.shape == (2,)
