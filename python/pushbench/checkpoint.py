"""``pushbench.load_policy``: a pushbench checkpoint (DQN, or DDPG/TD3/SAC) as a policy, loaded
and run by the same Rust code as ``pushbench eval`` (no torch).

``load_policy(path)`` takes a ``.safetensors`` checkpoint (with its ``.json`` sidecar) or a run
directory (its latest checkpoint, e.g. a published ``results/collector/runs/collector-pipelined/
seed-0``), refuses a file whose sha256 is not the sidecar's, and returns a
:class:`CheckpointPolicy`: ``policy(obs, episode_ids)`` gives the greedy actions ``pushbench
eval`` plays and the online network's Q(s, ·), the contract of ``pushbench.evaluate``::

    policy = pushbench.load_policy("results/collector/runs/collector-pipelined/seed-0")
    pushbench.evaluate(policy, name="published DQN, seed 0", panel="my_panel.toml", out="eval",
                       gamma=policy.gamma, action_set=policy.action_set)

A DDPG/TD3/SAC checkpoint (``action_set`` "planar-box") gives its deterministic actor's action
vectors (SAC: the mean action) and each online critic's Q_i(s, a) of them, the contract of
``pushbench.evaluate(..., action_set="planar-box")``.

Scored this way the success, returns and Q-values are ``pushbench eval``'s; the TD errors
bootstrap from the policy's own Q (``bootstrap_source`` "policy"), where ``pushbench eval``
uses the checkpoint's target network.
"""

from __future__ import annotations

import os
import pathlib

import numpy as np

from . import _native

__all__ = ["CheckpointPolicy", "load_policy"]


class CheckpointPolicy:
    """A verified checkpoint as ``policy(obs, episode_ids) -> (actions, q_values)``: DQN's greedy
    action ids and Q(s, ·), or an actor-critic's action vectors and each critic's Q(s, a)."""

    def __init__(self, native: "_native.NativeCheckpoint"):
        self._native = native

    def __call__(self, obs, episode_ids: np.ndarray | None = None):
        if self.obs_mode == "pixels":
            obs = self._pixel_rows(obs)
        elif isinstance(obs, dict):
            raise ValueError(
                f"{self.path}: this checkpoint observes the state vector, not a Dict of pixels "
                "(PushEnv(obs_mode='state'))"
            )
        obs = np.ascontiguousarray(obs, dtype=np.float32)
        if obs.ndim == 1:
            actions, q = self._native(obs.reshape(1, -1))
            return actions[0], q[0]
        return self._native(obs)

    path = property(lambda self: pathlib.Path(self._native.path), doc="the checkpoint file read")
    sha256 = property(lambda self: self._native.sha256, doc="its sha256, as its sidecar says")
    step = property(lambda self: self._native.step, doc="environment steps it was trained for")
    seed = property(lambda self: self._native.seed, doc="the seed of the run that trained it")
    action_set = property(lambda self: self._native.action_set, doc="the action set it acts in")
    gamma = property(lambda self: self._native.gamma, doc="the discount it was trained with")
    algorithm = property(lambda self: self._native.algorithm, doc="dqn, ddpg, td3 or sac")
    obs_mode = property(lambda self: self._native.obs_mode, doc="'state' or 'pixels': what it observes")
    pixels = property(
        lambda self: self._native.pixels,
        doc="a pixel checkpoint's (width, height, frames stacked); None for a state one",
    )

    def _pixel_rows(self, obs) -> np.ndarray:
        """``PushEnv(obs_mode="pixels")`` observations (one ``Dict`` or a batch of them) as the
        rows the network reads: the proprioception, then the frames' bytes, channels-last."""
        if not isinstance(obs, dict) or set(obs) != {"pixels", "state"}:
            raise ValueError(
                f"{self.path}: this checkpoint observes pixels: pass PushEnv(obs_mode='pixels') "
                "observations, a dict of 'pixels' and 'state'"
            )
        width, height, frames = self.pixels
        pixels, state = np.asarray(obs["pixels"]), np.asarray(obs["state"], dtype=np.float32)
        single = pixels.ndim == 3
        if single:
            pixels, state = pixels[None], state[None]
        if pixels.shape[1:] != (height, width, 3 * frames):
            raise ValueError(
                f"{self.path}: pixels of shape {pixels.shape[1:]}; this checkpoint observes "
                f"{frames} stacked {width}×{height} RGB frames, ({height}, {width}, {3 * frames})"
            )
        rows = np.concatenate([state, pixels.reshape(len(pixels), -1).astype(np.float32)], axis=1)
        return rows[0] if single else rows

    def __repr__(self) -> str:
        return f"CheckpointPolicy({str(self.path)!r}, step={self.step}, {self.sha256})"


def load_policy(path: str | os.PathLike) -> CheckpointPolicy:
    """Loads a checkpoint (a ``.safetensors`` file or a run directory) as a policy.

    Raises:
        ValueError naming the file: no sidecar, or a sha256 mismatch (a corrupt or truncated
        file).
    """
    return CheckpointPolicy(_native.NativeCheckpoint(pathlib.Path(path)))
