"""push-v1 for Python: a Gymnasium environment over pushbench's Rust implementation.

``import pushbench`` registers ``pushbench/Push-v1``:

- ``gymnasium.make("pushbench/Push-v1", condition=None, action_set="planar-9", scene=None,
  render_mode=None, obs_mode="state")`` gives a :class:`PushEnv` (one MuJoCo scene, stepped in
  Rust; ``obs_mode="pixels"`` observes stacked camera frames and the proprioception);
- ``gymnasium.make_vec("pushbench/Push-v1", num_envs=N, num_threads=None)`` gives a
  :class:`PushVecEnv` (N scenes stepped in Rust on a thread pool, the GIL released, one NumPy
  array in and out per step, same-step autoreset with the true final observation in
  ``info["final_obs"]``).

The task is not reimplemented here: observation, reward terms, events and endings all come from
the same Rust code as the ``pushbench`` binary (crate ``task``), so a seed and an action
sequence give the same bytes from Python as from ``pushbench rollout``.

``pushbench.evaluate(policy, name=…, panel="default", out=DIR)`` scores a Python policy on a
panel through the same Rust evaluator as ``pushbench eval`` (one batched call per round, with
optional Q-values); ``pushbench.record_run(DIR, variant=…, seed=…, trainer=…)`` writes the run
directory around it, so ``pushbench report`` gives it a row. ``pushbench.load_policy(path)``
loads a pushbench DQN checkpoint (a published one included) as such a policy.
"""

import gymnasium

from . import _native
from .env import PushEnv, observation_space, pixel_observation_space
from .checkpoint import CheckpointPolicy, load_policy
from .evaluation import evaluate, record_run
from .vector import PushVecEnv

__version__ = _native.VERSION
SPEC_VERSION = _native.SPEC_VERSION
MUJOCO_VERSION = _native.MUJOCO_VERSION
ENV_ID = "pushbench/Push-v1"

__all__ = [
    "ENV_ID", "MUJOCO_VERSION", "SPEC_VERSION", "CheckpointPolicy", "PushEnv", "PushVecEnv", "evaluate",
    "load_policy", "observation_space", "pixel_observation_space", "record_run",
]


def _register() -> None:
    if ENV_ID in gymnasium.registry:
        return
    # No max_episode_steps: push-v1 truncates itself at 100 actions (info["end_reason"] says
    # "time_limit"), so Gymnasium's TimeLimit wrapper would only duplicate it.
    gymnasium.register(
        id=ENV_ID,
        entry_point="pushbench.env:PushEnv",
        vector_entry_point="pushbench.vector:make_vector_env",
    )


_register()
