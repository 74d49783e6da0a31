"""``pushbench.evaluate`` and ``pushbench.record_run``: Python agents on pushbench's panels.

``evaluate`` plays a panel with a Python policy through the same Rust driver as ``pushbench
eval`` (``runs::evaluate_batched``) and writes the same ``metrics.{json,md,csv}``,
``status.json`` and ``audit.mcap``. ``record_run`` writes the run directory around it
(``run.json``, ``config.toml``, the learning curve) so ``pushbench report`` puts the agent in a
row beside pushbench's own variants.

The policy contract. ``policy(obs, episode_ids)`` is called once per round with every live
episode: ``obs`` is a ``(n, 21)`` float32 array, ``episode_ids`` a ``(n,)`` uint64 array of
panel episode ids (``condition index × seeds + seed index``; an id never comes back after its
episode ended, so a stateful policy keys its state by it). It returns actions, an integer array
``(n,)``, or ``(actions, q_values)`` with ``q_values`` a float ``(n, A)`` array of Q(s, ·) for
all A actions. With values, TD errors and value bias are computed as for a checkpoint:
``B(s′) = max_a Q(s′, a)`` of what the policy returned for s′ (``bootstrap_source`` "policy"),
at the training ``gamma`` (required then). An ended episode's final observation is sent once
more, for its values only; the action returned for it is ignored.

The continuous action set ``planar-box`` (``action_set="planar-box"``). The policy returns
actions as a float ``(n, 2)`` array, or ``(actions, q_values)`` with ``q_values`` each critic's
value *of the actions it returned*: a ``(n,)`` array for one critic or ``(n, k)`` for k critics
(twin critics: k = 2). A value outside [−1, 1] is clipped to the box by the env, as in training
(push-v1 §Actions; the audit record keeps the action as returned); a NaN or infinite action or
value, or a wrong shape, is a ``ValueError`` naming the episode or the batch. With values, the
continuous audit record is filled as follows, at the training ``gamma`` (required then):

- ``critic_q`` at step t is the row returned with a_t, i.e. Q_i(s_t, a_t) with a_t = π(s_t)
  (the policy is deterministic: the action valued is the action taken); ``online_q`` is the
  first critic's, and TD quantiles and value bias use it.
- ``B(s_{t+1}) = min_i Q_i(s_{t+1}, π(s_{t+1}))``: the smallest of the values the policy
  returned for the next observation, at the action it returned there
  (``bootstrap_next_action``). The final observation is sent once more for this, its action
  not stepped. So B is the policy's own value of s′ — whatever the callable's critics are
  (online critics, usually), with no target network, no target-policy smoothing noise and no
  entropy term — not necessarily the target its learner trained against;
  ``bootstrap_source`` says ``"policy"``.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import pathlib
import tomllib
from typing import Any, Callable, Iterable

import numpy as np

from . import _native
from .env import check_pixel_options, prepare_gl, proprio_indices

__all__ = ["evaluate", "record_run"]


def _describe(ids: np.ndarray) -> str:
    if len(ids) == 1:
        return f"episode {int(ids[0])}"
    return f"episodes {int(ids[0])}…{int(ids[-1])} (a batch of {len(ids)})"


def _check_callable(policy: Any) -> None:
    if not callable(policy):
        raise TypeError(f"policy must be a callable policy(obs, episode_ids), got {type(policy).__name__} {policy!r}")
    try:
        signature = inspect.signature(policy)
    except (TypeError, ValueError):
        return  # a builtin without a signature: the first call will tell
    try:
        signature.bind(np.zeros((1, _native.OBS_DIM), np.float32), np.zeros(1, np.uint64))
    except TypeError:
        raise TypeError(
            f"policy {policy!r} must accept two arguments, policy(obs, episode_ids) "
            f"(its signature is {signature}); ignore episode_ids if it keeps no state"
        ) from None


def _seen(obs: np.ndarray, pixels: np.ndarray | None):
    """What the policy observes: the state rows, or with pixels the ``Dict`` observation of
    ``PushEnv(obs_mode="pixels")``, ``{"pixels": (n, H, W, 3k) uint8, "state": (n, 9)}``."""
    if pixels is None:
        return obs
    return {"pixels": pixels, "state": np.ascontiguousarray(obs[:, proprio_indices()])}


def _answer(policy: Callable, obs: np.ndarray, ids: np.ndarray, pixels: np.ndarray | None = None):
    """``policy(observation, ids)`` split into ``(actions, q_values or None)``; a tuple of
    another length is a TypeError naming the episodes (both adapters' first step)."""
    answer = policy(_seen(obs, pixels), ids)
    if not isinstance(answer, tuple):
        return answer, None
    if len(answer) != 2:
        raise TypeError(
            f"policy returned a tuple of {len(answer)} on {_describe(ids)}; "
            "return actions, or (actions, q_values)"
        )
    return answer


def _adapter(policy: Callable, n_actions: int, gamma: float | None) -> Callable:
    """Checks each answer of ``policy`` for type and shape and hands Rust exactly
    ``(int64 (n,), float64 (n·A,) or None)``; ranges and NaN are the evaluator's to refuse."""

    def decide(obs: np.ndarray, ids: np.ndarray, pixels: np.ndarray | None = None):
        n = len(ids)
        answer, q = _answer(policy, obs, ids, pixels)
        actions = np.asarray(answer)
        if actions.dtype.kind not in "iu":
            raise TypeError(
                f"policy returned actions of dtype {actions.dtype} on {_describe(ids)}; "
                "actions are integer action ids"
            )
        if actions.shape != (n,):
            raise ValueError(
                f"policy returned actions of shape {actions.shape} for a batch of {n} observations "
                f"({_describe(ids)}); expected ({n},)"
            )
        if actions.dtype.kind == "u" and n and actions.max() > np.iinfo(np.int64).max:
            bad = int(np.argmax(actions))
            raise ValueError(f"policy failed on episode {int(ids[bad])}: action {int(actions[bad])} is out of range")
        actions = np.ascontiguousarray(actions, dtype=np.int64)
        if q is None:
            return actions, None
        if gamma is None:
            raise ValueError(
                "policy returned Q-values but gamma was not given: pass the discount it was trained with, "
                "pushbench.evaluate(..., gamma=γ); TD targets and value bias are computed at that γ"
            )
        q = np.asarray(q)
        if q.dtype.kind not in "fiu":
            raise TypeError(f"policy returned Q-values of dtype {q.dtype} on {_describe(ids)}; expected floats")
        if q.shape != (n, n_actions):
            raise ValueError(
                f"policy returned Q-values of shape {q.shape} for a batch of {n} observations × "
                f"{n_actions} actions ({_describe(ids)}); expected ({n}, {n_actions})"
            )
        return actions, np.ascontiguousarray(q, dtype=np.float64).reshape(-1)

    return decide


def _continuous_adapter(policy: Callable, action_dim: int, gamma: float | None) -> Callable:
    """Checks each answer of a ``planar-box`` policy for type and shape and hands Rust exactly
    ``(float32 (n·dim,), float64 (n·k,) or None, k)``; non-finite values are the evaluator's to
    refuse (it names the episode)."""

    def decide(obs: np.ndarray, ids: np.ndarray, pixels: np.ndarray | None = None):
        n = len(ids)
        answer, q = _answer(policy, obs, ids, pixels)
        actions = np.asarray(answer)
        if actions.dtype.kind not in "fiu":
            raise TypeError(
                f"policy returned actions of dtype {actions.dtype} on {_describe(ids)}; "
                "planar-box actions are float vectors"
            )
        if actions.shape != (n, action_dim):
            raise ValueError(
                f"policy returned actions of shape {actions.shape} for a batch of {n} observations "
                f"({_describe(ids)}); planar-box is a continuous action set: expected ({n}, {action_dim})"
            )
        actions = np.ascontiguousarray(actions, dtype=np.float32).reshape(-1)
        if q is None:
            return actions, None, 0
        if gamma is None:
            raise ValueError(
                "policy returned critic values but gamma was not given: pass the discount it was trained "
                "with, pushbench.evaluate(..., gamma=γ); TD targets and value bias are computed at that γ"
            )
        q = np.asarray(q)
        if q.dtype.kind not in "fiu":
            raise TypeError(f"policy returned Q-values of dtype {q.dtype} on {_describe(ids)}; expected floats")
        if q.ndim == 1 and q.shape == (n,):
            q = q.reshape(n, 1)
        if q.ndim != 2 or q.shape[0] != n or q.shape[1] < 1:
            raise ValueError(
                f"policy returned Q-values of shape {q.shape} for a batch of {n} observations "
                f"({_describe(ids)}); expected ({n},) for one critic or ({n}, k) for k critics"
            )
        return actions, np.ascontiguousarray(q, dtype=np.float64).reshape(-1), int(q.shape[1])

    return decide


def evaluate(
    policy: Callable,
    *,
    name: str,
    panel: str | os.PathLike = "default",
    out: str | os.PathLike,
    gamma: float | None = None,
    batch_size: int = 1024,
    threads: int | None = None,
    scene: str | os.PathLike | None = None,
    action_set: str = "planar-9",
    overwrite: bool = False,
    obs_mode: str = "state",
    pixel_width: int = 64,
    pixel_height: int = 64,
    frame_stack: int = 3,
) -> dict:
    """Plays ``panel`` with ``policy`` and writes the evaluation directory ``out``.

    Args:
        policy: ``policy(obs, episode_ids)`` (see the module doc): actions, or
            ``(actions, q_values)`` (``planar-box``: ``(n, 2)`` float actions and ``(n,)`` or
            ``(n, k)`` critic values of those actions).
        name: what the policy is ("sb3 DQN, seed 0"): the ``policy`` of metrics.json and of
            its provenance, and the ``run`` of every audit record.
        panel: a panel name (``"default"``, ``"smoke"``, ``"tune"``: the repository's
            ``panels/NAME.toml``, shipped in the package as ``pushbench/data/panels/``) or a
            path to a panel ``.toml``.
        out: output directory (metrics.json, metrics.md, metrics.csv, status.json, audit.mcap;
            results of an earlier pass are moved to ``out/previous/``). A complete evaluation
            of something else there (another ``name``, panel, scene or action set) is refused
            unless ``overwrite``; over a complete evaluation of the same, the new pass is
            written to ``out/.next/`` and replaces it only once complete.
        gamma: the discount the policy was trained with; required when it returns Q-values.
        batch_size: at most this many episodes live at once (the policy's largest batch).
        threads: threads stepping the episodes (default: every core; results do not depend
            on it).
        scene: MJCF scene (default: the shipped ``models/push/scene.xml``, in the package as
            ``pushbench/data/models/push/scene.xml``).
        action_set: ``"planar-9"``, ``"planar-5"`` or the continuous ``"planar-box"`` (see the
            module doc for what its values and B are).
        overwrite: replace a complete evaluation of something else in ``out`` (its files are
            kept in ``out/previous/``).
        obs_mode: ``"state"`` (``obs`` is the ``(n, 21)`` state) or ``"pixels"``: ``obs`` is
            then ``PushEnv(obs_mode="pixels")``'s ``Dict`` batched, ``{"pixels": (n, H, W, 3k)
            uint8, "state": (n, 9) float32}``, each episode's last ``frame_stack`` frames of
            ``pixel_height × pixel_width`` through its actual camera and its proprioception
            (needs EGL). Each audit record adds ``pixels_hash`` and ``next_pixels_hash``, the
            hash of the frames shown at s and s'; ``provenance["renderer"]`` names the GL
            renderer that drew them.

    Returns:
        metrics.json as a dict.

    Raises:
        ValueError / TypeError naming the argument, or the episode whose decision was refused
        (wrong shape, an action out of range, a non-finite Q-value, Q-values without gamma);
        ValueError naming what differs when ``out`` holds a complete evaluation of something
        else and ``overwrite`` is false.
        An exception the policy raises propagates (with a note naming the batch). On any of
        these, or on KeyboardInterrupt, ``out/status.json`` says ``interrupted``.
    """
    _check_callable(policy)
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"name must be a non-empty string describing the policy, got {name!r}")
    if gamma is not None:
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float, np.floating)):
            raise TypeError(f"gamma must be a number in [0, 1], got {type(gamma).__name__} {gamma!r}")
        gamma = float(gamma)
        if not (math.isfinite(gamma) and 0.0 <= gamma <= 1.0):
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
    for field, value, least in (("batch_size", batch_size, 1), ("threads", threads, 1)):
        if value is None and field == "threads":
            continue
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise TypeError(f"{field} must be an integer, got {type(value).__name__} {value!r}")
        if value < least:
            raise ValueError(f"{field} must be at least {least}, got {value}")
    check_pixel_options(obs_mode, pixel_width, pixel_height, frame_stack)
    pixels = (int(pixel_width), int(pixel_height), int(frame_stack)) if obs_mode == "pixels" else None
    _check_observation_mode(policy, obs_mode, pixels)
    if obs_mode == "pixels":
        prepare_gl()
    action_dim = _native.action_dim(action_set)
    if action_dim is None:
        decide = _adapter(policy, len(_native.action_names(action_set)), gamma)
    else:
        decide = _continuous_adapter(policy, action_dim, gamma)
    out = pathlib.Path(out)
    _native.evaluate(
        decide,
        name,
        os.fspath(panel),
        out,
        gamma,
        int(batch_size),
        None if threads is None else int(threads),
        None if scene is None else pathlib.Path(scene),
        action_set,
        bool(overwrite),
        pixels,
    )
    return json.loads((out / "metrics.json").read_text())


def _check_observation_mode(policy: Callable, obs_mode: str, pixels: tuple | None) -> None:
    """Refuses, before anything runs, a policy that says what it observes (a loaded checkpoint's
    ``obs_mode`` and ``pixels``) when that is not what ``evaluate`` would show it."""
    wants = getattr(policy, "obs_mode", None)
    if wants is None:
        return
    if wants != obs_mode:
        raise ValueError(
            f"the policy observes {wants!r} but obs_mode is {obs_mode!r}: evaluate it with "
            f"obs_mode={wants!r}"
            + ("" if wants == "state" else " and its frame size (policy.pixels: width, height, frames)")
        )
    trained = getattr(policy, "pixels", None)
    if pixels is not None and trained is not None and tuple(trained) != pixels:
        raise ValueError(
            f"the policy observes frames of (width, height, frames) = {tuple(trained)}, but "
            f"pixel_width, pixel_height, frame_stack are {pixels}"
        )


def record_run(
    dir: str | os.PathLike,
    *,
    variant: str,
    seed: int,
    trainer: str,
    config_toml: str | None = None,
    curve: Iterable[tuple[int, float]] = (),
    action_set: str = "planar-9",
    scene: str | os.PathLike | None = None,
    training_conditions: str = "nominal",
) -> pathlib.Path:
    """Writes the run directory of an agent trained outside pushbench (``run.json``,
    ``config.toml``, ``metrics.jsonl`` with the curve, a complete ``status.json``), which
    ``pushbench report`` reads like one of its own runs. Evaluate it into ``dir/"eval"``.

    Args:
        variant: the report's row label ("sb3-dqn").
        seed: the trainer's seed.
        trainer: what trained it ("stable-baselines3 2.9.2 DQN").
        config_toml: its hyperparameters as TOML text (checked to parse), or None.
        curve: ``(env steps, greedy success rate)`` pairs, steps increasing, rates in [0, 1]:
            the learning curve (``eval/success_rate`` lines of metrics.jsonl).
        action_set, scene: what it acts in (``"planar-box"`` for a continuous agent) and
            trained on.
        training_conditions: the conditions its training episodes ran under, in words
            ("nominal": every episode on the env's default condition); the report shows it
            in the row and refuses to pool runs that differ in it.

    Returns:
        ``dir`` as a path.
    """
    for field, value in (("variant", variant), ("trainer", trainer), ("training_conditions", training_conditions)):
        if not isinstance(value, str) or not value.strip():
            raise ValueError(f"{field} must be a non-empty string, got {value!r}")
    if "/" in variant or variant != variant.strip():
        raise ValueError(f"variant {variant!r} must be a plain label (no '/', no surrounding spaces)")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an integer, got {type(seed).__name__} {seed!r}")
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    if config_toml is not None:
        if not isinstance(config_toml, str):
            raise TypeError(f"config_toml must be TOML text or None, got {type(config_toml).__name__}")
        try:
            tomllib.loads(config_toml)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"config_toml is not valid TOML: {e}") from e
    points = []
    for i, point in enumerate(curve):
        try:
            step, success = point
        except (TypeError, ValueError):
            raise TypeError(f"curve[{i}] = {point!r}: expected a pair (env steps, success rate)") from None
        if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
            raise ValueError(f"curve[{i}] = {point!r}: env steps must be a non-negative integer")
        success = float(success)
        if not (0.0 <= success <= 1.0):
            raise ValueError(f"curve[{i}] = {point!r}: the success rate must be in [0, 1]")
        if points and step <= points[-1][0]:
            raise ValueError(f"curve[{i}] = {point!r}: steps must increase (previous: {points[-1][0]})")
        points.append((int(step), success))
    dir = pathlib.Path(dir)
    _native.record_run(
        dir, variant, int(seed), trainer, config_toml, points, action_set,
        None if scene is None else pathlib.Path(scene), training_conditions,
    )
    return dir
