"""The native vector env equals N single envs, bootstraps through truncation with the true
final observation, and gives the same bytes on 1 and 2 threads."""

import gymnasium
import numpy as np
import pushbench
from gymnasium.vector import AutoresetMode

N, STEPS = 3, 260  # past two time limits (100 actions), with terminations in between


def action_schedule(n_envs, steps, seed=0):
    return np.random.default_rng(seed).integers(0, 9, size=(steps, n_envs))


def test_make_vec_gives_the_native_env_with_its_autoreset_mode():
    envs = gymnasium.make_vec("pushbench/Push-v1", num_envs=2)
    assert isinstance(envs.unwrapped, pushbench.PushVecEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert envs.observation_space.shape == (2, 21)


def test_vector_env_equals_n_single_envs():
    vec = pushbench.PushVecEnv(num_envs=N, num_threads=2)
    singles = [pushbench.PushEnv() for _ in range(N)]
    obs, _ = vec.reset(seed=100)
    single_obs = [env.reset(seed=100 + i)[0] for i, env in enumerate(singles)]
    assert obs.tobytes() == np.stack(single_obs).tobytes()
    ended = 0
    for actions in action_schedule(N, STEPS):
        obs, rewards, terminated, truncated, info = vec.step(actions)
        for i, env in enumerate(singles):
            o, r, term, trunc, single_info = env.step(int(actions[i]))
            assert rewards[i] == r and terminated[i] == term and truncated[i] == trunc
            assert info["end_reason"][i] == single_info["end_reason"]
            assert info["reward_terms"]["progress"][i] == single_info["reward_terms"]["progress"]
            if term or trunc:
                ended += 1
                assert info["_final_obs"][i]
                assert info["final_obs"][i].tobytes() == o.tobytes()  # the true final observation
                o, reset_info = env.reset()
                assert info["episode_seed"][i] == reset_info["episode_seed"]
            else:
                assert not info["_final_obs"][i] if "_final_obs" in info else True
            assert obs[i].tobytes() == o.tobytes(), f"env {i}"
    assert ended >= N * 2


def test_truncation_reports_the_true_final_observation():
    vec = pushbench.PushVecEnv(num_envs=2, num_threads=1)
    obs, _ = vec.reset(seed=5)
    hold = np.full(2, 4)  # hold never ends an episode before the time limit
    for _ in range(99):
        obs, _, terminated, truncated, info = vec.step(hold)
        assert not (terminated.any() or truncated.any())
    last = obs.copy()
    obs, _, terminated, truncated, info = vec.step(hold)
    assert truncated.all() and not terminated.any()
    assert info["_final_obs"].all()
    # Holding, the gripper barely moves: the final observation is the 100th step's, next to the
    # 99th; the returned observation is the next episode's first, drawn from a new seed.
    for i in range(2):
        assert np.abs(info["final_obs"][i][:3] - last[i][:3]).max() < 1e-3
        assert info["final_info"]["end_reason"][i] == "time_limit"
        assert obs[i].tobytes() != info["final_obs"][i].tobytes()


def test_one_and_two_threads_give_the_same_bytes():
    def run(threads):
        vec = pushbench.PushVecEnv(num_envs=4, num_threads=threads)
        out = [vec.reset(seed=9)[0].tobytes()]
        for actions in action_schedule(4, 120, seed=1):
            obs, rewards, *_ = vec.step(actions)
            out.append(obs.tobytes() + rewards.tobytes())
        return out

    assert run(1) == run(2)
