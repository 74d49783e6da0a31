"""``PushVecEnv``: N push-v1 envs stepped in Rust, for ``gymnasium.make_vec``.

Why native: a Python loop over N envs (``SyncVectorEnv``) pays Python per env per step and
holds the GIL through the physics; here one call steps all N on a rayon pool with the GIL
released, with one NumPy array in (the actions) and one out (the observations).

Autoreset is Gymnasium's ``SAME_STEP``: the step that ends an env's episode also resets it, so
``obs[i]`` is the next episode's first observation and the true final observation is
``info["final_obs"][i]`` (mask ``info["_final_obs"]``), with the ending step's info in
``info["final_info"]``. A learner bootstraps through a truncation from ``final_obs``.

Seeding matches the single env: ``reset(seed=s)`` gives env ``i`` episode seed ``s + i`` and its
own ``np_random`` seeded with ``s + i``; each later episode of env ``i`` draws its seed from that
generator, exactly as ``PushEnv.reset()`` would. So env ``i`` of the vector env plays the same
episodes as a ``PushEnv`` reset with ``seed=s + i`` and then without a seed (tested).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _native
from .env import check_condition, check_options, draw_episode_seed, observation_space

_COLUMNS = {name: k for k, name in enumerate(_native.VEC_INFO_COLUMNS)}
_END_NAMES = np.array([*_native.END_REASONS, None], dtype=object)  # code -1 → None


def make_vector_env(num_envs: int = 1, obs_mode: str = "state", **kwargs: Any) -> VectorEnv:
    """What ``gymnasium.make_vec("pushbench/Push-v1", num_envs=…)`` gives: a :class:`PushVecEnv`
    for the state, or for ``obs_mode="pixels"`` a ``SyncVectorEnv`` of ``num_envs``
    :class:`pushbench.PushEnv` (``obs_mode="pixels"``, the same keyword arguments) with the
    same contract: ``SAME_STEP`` autoreset and env ``i`` seeded ``s + i`` by ``reset(seed=s)``.
    Each env renders its own frames in this thread (a GL context each), so pixels are not
    stepped in parallel."""
    if obs_mode != "pixels":
        return PushVecEnv(num_envs=num_envs, obs_mode=obs_mode, **kwargs)
    from gymnasium.vector import SyncVectorEnv

    from .env import PushEnv

    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    if "num_threads" in kwargs:
        raise TypeError("num_threads: pixel envs render in the calling thread, one after another")
    PushEnv(obs_mode="pixels", **kwargs).close()  # a bad option is refused here, by name, once
    make = lambda: PushEnv(obs_mode="pixels", **kwargs)  # noqa: E731
    return SyncVectorEnv([make] * int(num_envs), autoreset_mode=AutoresetMode.SAME_STEP)


class PushVecEnv(VectorEnv):
    """``num_envs`` push-v1 envs on ``num_threads`` worker threads (default: one per core, at
    most one per env). ``condition`` and ``action_set`` as for :class:`pushbench.PushEnv`;
    ``reset(options={"condition": …})`` sets the condition for every env from then on."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        condition: dict | None = None,
        action_set: str = "planar-9",
        num_threads: int | None = None,
        obs_mode: str = "state",
    ) -> None:
        if obs_mode != "state":
            raise NotImplementedError(
                f"PushVecEnv observes the state only (obs_mode={obs_mode!r} asked); for pixels use "
                "gymnasium.make_vec('pushbench/Push-v1', obs_mode='pixels'), a SyncVectorEnv over "
                "pushbench.PushEnv(obs_mode='pixels')"
            )
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise TypeError(f"num_envs must be an integer, got {num_envs!r}")
        if num_threads is None:
            num_threads = max(1, min(int(num_envs), os.cpu_count() or 1))
        self._condition = check_condition(condition, "PushVecEnv(condition=…)")
        self._native = _native.NativeVecEnv(int(num_envs), int(num_threads), action_set)
        self.num_envs = int(num_envs)
        self.num_threads = int(num_threads)
        self.single_observation_space = observation_space()
        self.single_action_space = spaces.Discrete(self._native.n_actions)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._rngs: list[np.random.Generator] | None = None
        self._episode_seeds = np.zeros(self.num_envs, dtype=np.uint64)
        self._next_seeds = np.zeros(self.num_envs, dtype=np.uint64)
        self._all = np.ones(self.num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        condition, init = check_options(options)
        if init is not None:
            raise ValueError("reset option 'init' is for the single env (PushEnv); the vector env draws every start from its seed")
        if condition is not None:
            self._condition = condition
        if seed is None:
            if self._rngs is None:
                self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
            seeds = [draw_episode_seed(rng) for rng in self._rngs]
        else:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, (int, np.integer)) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset: {len(seeds)} seeds for {self.num_envs} environments")
            self._rngs = [seeding.np_random(int(s))[0] for s in seeds]
        obs = self._native.reset([int(s) for s in seeds], self._condition)
        self._episode_seeds[:] = seeds
        self._next_seeds[:] = [draw_episode_seed(rng) for rng in self._rngs]
        return obs, {"episode_seed": self._episode_seeds.copy(), "_episode_seed": self._all.copy()}

    def step(self, actions):
        a = np.asarray(actions)
        if a.dtype.kind not in "iu":
            raise TypeError(f"actions must be integer action ids, got an array of dtype {a.dtype}: {a!r}")
        if a.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {a.shape}")
        a = np.ascontiguousarray(a, dtype=np.int64)
        obs, rewards, terminated, truncated, final_obs, info, ends = self._native.step(a, self._next_seeds)
        done = terminated | truncated
        step_info = self._info(info, ends)
        infos: dict[str, Any] = dict(step_info)
        for key in step_info:
            infos["_" + key] = self._all
        if done.any():
            finished = np.flatnonzero(done)
            final = np.full(self.num_envs, None, dtype=object)
            for i in finished:
                final[i] = final_obs[i]
                self._episode_seeds[i] = self._next_seeds[i]
                self._next_seeds[i] = draw_episode_seed(self._rngs[i])
            infos["final_obs"], infos["_final_obs"] = final, done
            infos["final_info"], infos["_final_info"] = step_info, done
        infos["episode_seed"] = self._episode_seeds.copy()
        infos["_episode_seed"] = self._all
        return obs, rewards, terminated, truncated, infos

    @staticmethod
    def _info(info: np.ndarray, ends: np.ndarray) -> dict[str, Any]:
        """Names the columns of the Rust info matrix (one row per env)."""
        col = lambda name: info[:, _COLUMNS[name]]  # noqa: E731
        events = {name: col("event_" + name).astype(bool) for name in _native.EVENTS}
        return {
            "step": col("step").astype(np.int64),
            "reward_terms": {name: col(name) for name in _native.REWARD_TERMS},
            "events": events,
            "is_success": events["success"],
            "end_reason": _END_NAMES[ends],
            "clipped": col("clipped").astype(bool),
            "peak_table_force": col("peak_table_force"),
            "peak_object_force": col("peak_object_force"),
            "goal_distance": col("goal_distance"),
        }

    def close_extras(self, **kwargs) -> None:
        self._native = None
