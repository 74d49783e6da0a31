"""PushEnv against Gymnasium's and SB3's checkers, the registry, seeding and info."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pushbench


def test_gymnasium_check_env_passes():
    check_env(pushbench.PushEnv(), skip_render_check=True)


def test_sb3_check_env_passes():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    sb3_check_env(pushbench.PushEnv(), warn=True)


def test_make_registered_env_and_spaces():
    env = gymnasium.make("pushbench/Push-v1")
    assert isinstance(env.unwrapped, pushbench.PushEnv)
    assert env.observation_space.shape == (21,) and env.observation_space.dtype == np.float32
    assert env.action_space == gymnasium.spaces.Discrete(9)
    five = gymnasium.make("pushbench/Push-v1", action_set="planar-5")
    assert five.action_space.n == 5


def test_observations_stay_in_the_declared_box_over_random_episodes():
    env = pushbench.PushEnv(condition={"name": "noisy", "obs_noise_std": 0.005})
    env.action_space.seed(0)
    obs, _ = env.reset(seed=11)
    for _ in range(300):
        assert env.observation_space.contains(obs), obs
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()


def test_info_carries_every_term_event_and_the_end():
    env = pushbench.PushEnv()
    env.reset(seed=5)
    total, steps = 0.0, 0
    while True:
        _, reward, terminated, truncated, info = env.step(4)  # hold: runs to the time limit
        steps += 1
        assert set(info["reward_terms"]) == {"progress", "reach", "success", "collision", "force_spike"}
        assert set(info["events"]) == {"success", "collision_onset", "force_spike_onset", "object_lost", "unstable"}
        assert reward == pytest.approx(sum(info["reward_terms"].values()), abs=1e-12)
        assert info["is_success"] == info["events"]["success"]
        assert info["step"] == steps - 1 and info["episode_seed"] == 5
        total += reward
        if terminated or truncated:
            break
    assert truncated and not terminated
    assert info["end_reason"] == "time_limit" and steps == 100


def test_scripted_actions_reach_success_with_is_success(pushbench_bin):
    """The scripted reference policy's actions for seed 1000 (as `pushbench rollout` plays them)
    replayed from Python end the episode in success, reported as such."""
    import subprocess
    import json

    lines = subprocess.run(
        [pushbench_bin, "rollout", "--policy", "scripted", "--seeds", "1000"], check=True, capture_output=True, text=True
    ).stdout.splitlines()
    actions = [json.loads(line)["action_id"] for line in lines[1:]]
    env = pushbench.PushEnv()
    env.reset(seed=1000)
    for a in actions:
        _, _, terminated, truncated, info = env.step(a)
    assert terminated and not truncated
    assert info["is_success"] and info["end_reason"] == "success"


def test_seed_none_is_reproducible_through_np_random():
    def episode_seeds(first_seed):
        env = pushbench.PushEnv()
        seeds = [env.reset(seed=first_seed)[1]["episode_seed"]]
        seeds += [env.reset()[1]["episode_seed"] for _ in range(3)]
        return seeds

    a, b = episode_seeds(7), episode_seeds(7)
    assert a == b and a[0] == 7 and len(set(a)) == 4
    assert episode_seeds(8)[1:] != a[1:]


def test_same_seed_same_bytes_and_condition_changes_them():
    def first_obs(**kw):
        env = pushbench.PushEnv(**kw)
        return env.reset(seed=3)[0].tobytes()

    assert first_obs() == first_obs()
    shifted = first_obs(condition={"name": "offset", "object_offset": [0.02, 0.0]})
    assert shifted != first_obs()


def test_reset_options_condition_and_init():
    env = pushbench.PushEnv()
    init = {"gripper": [0.0, -0.15, 0.025], "object_pos": [0.05, 0.0, 0.025], "object_yaw": 0.0, "goal": [0.1, 0.1]}
    obs, _ = env.reset(seed=1, options={"init": init})
    np.testing.assert_allclose(obs[6:9], [0.05, 0.0, 0.025], atol=1e-6)  # obj_pos_seen
    np.testing.assert_allclose(obs[11:13], [0.1, 0.1], atol=1e-7)  # goal_xy
    noisy, _ = env.reset(seed=1, options={"init": init, "condition": {"obs_noise_std": 0.01}})
    assert not np.allclose(noisy[6:9], [0.05, 0.0, 0.025], atol=1e-4)


def test_every_condition_of_the_default_panel_is_accepted(repo):
    import tomllib

    panel = tomllib.loads((repo / "panels" / "default.toml").read_text())
    conditions = panel["condition"]
    assert len(conditions) >= 2
    env = pushbench.PushEnv()
    for condition in conditions:
        obs, _ = env.reset(seed=0, options={"condition": condition})
        assert np.all(np.isfinite(obs)), condition


def test_mujoco_version_is_the_pinned_one():
    assert pushbench._native.mujoco_version() == "3.17.0" == pushbench.MUJOCO_VERSION


def test_extension_loads_libmujoco_from_the_mujoco_wheel():
    """No .mujoco/ and no LD_LIBRARY_PATH: the rpath $ORIGIN/../mujoco finds the library of the
    `mujoco==3.17.0` wheel installed beside the package."""
    import os
    import pathlib

    import mujoco

    maps = pathlib.Path(f"/proc/{os.getpid()}/maps").read_text()
    loaded = {line.split()[-1] for line in maps.splitlines() if "libmujoco.so" in line}
    expected = pathlib.Path(mujoco.__file__).parent / "libmujoco.so.3.17.0"
    assert {pathlib.Path(p).resolve() for p in loaded} == {expected.resolve()}, loaded
