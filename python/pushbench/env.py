"""``PushEnv``: push-v1 as a ``gymnasium.Env``, delegating every reset and step to Rust.

Why a pure-Python class: SB3 and Gymnasium's checkers require ``isinstance(env,
gymnasium.Env)``, which a Rust (PyO3) class cannot satisfy. This class only validates input,
names the fields of what Rust returns, and keeps Gymnasium's seeding contract.

Action sets. ``action_set="planar-9"`` (default) and ``"planar-5"`` are ``Discrete``;
``action_set="planar-box"`` is push-v1's continuous set, ``Box(-1, 1, (2,), float32)``: the
gripper target moves by 0.02·a m, values outside the box are clipped (``info["action_clipped"]``)
and a NaN, an infinity or a wrong length is a ``ValueError``. There is no separate registered id:
``gymnasium.make("pushbench/Push-v1", action_set="planar-box")`` makes it (the action set is a
constructor argument of the one env, as it is one argument of ``pushbench rollout``).

Seeding. ``reset(seed=s)`` plays episode seed ``s`` exactly as ``pushbench rollout --seeds s``
does (same observations, rewards and MuJoCo state, bit for bit) and seeds ``np_random`` with
``s``; ``reset()`` without a seed draws the next episode seed (a u64) from ``np_random``, so a
run seeded once is reproducible from then on.
"""

from __future__ import annotations

import importlib.util
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _native

RENDER_WIDTH, RENDER_HEIGHT = 320, 240
"""Frame size of ``render()`` (the binary's videos are 640×480, with an overlay: ``pushbench video``)."""

_OPTION_KEYS = ("condition", "init")


def observation_space() -> spaces.Box:
    """``Box(float32, (21,))`` with the bounds that hold by construction.

    Declared bounds: ``obj_yaw_seen`` (sin, cos) in [-1, 1], ``contact`` in [0, 1], and
    ``grip_load`` and ``finger_gap`` ≥ 0. Everything else is unbounded: positions can pass the
    workspace clip (the object can leave the table, noise is Gaussian), velocities and forces have
    no hard limit, and a Box must contain every observation the env returns (both checkers test
    it). Scale inputs for a network with a wrapper, as ``examples/sb3_dqn.py`` does.
    """
    low = np.full(_native.OBS_DIM, -np.inf, dtype=np.float32)
    high = np.full(_native.OBS_DIM, np.inf, dtype=np.float32)
    for name, offset, length in _native.OBS_FIELDS:
        window = slice(offset, offset + length)
        if name == "obj_yaw_seen":
            low[window], high[window] = -1.0, 1.0
        elif name == "contact":
            low[window], high[window] = 0.0, 1.0
        elif name in ("grip_load", "finger_gap"):
            low[window] = 0.0
    return spaces.Box(low, high, dtype=np.float32)


_GL_PREPARED = False


def prepare_gl() -> None:
    """Readies the process for an EGL context: if torch is installed, imports ``torch._dynamo``
    first, once. Why: Mesa's software EGL (llvmpipe, Mesa 22) loaded into a process before
    torch's dynamo segfaults that process later, when torch builds its first optimizer (torch
    2.x); loaded after it, both work. Called before every renderer this package makes."""
    global _GL_PREPARED
    if _GL_PREPARED:
        return
    _GL_PREPARED = True
    if importlib.util.find_spec("torch") is not None:
        import torch._dynamo  # noqa: F401


PIXEL_DEFAULTS = {"pixel_width": 64, "pixel_height": 64, "frame_stack": 3}
"""The pixel observation's defaults (docs/push-v1.md §Images): 64 × 64 RGB, the last 3 frames."""


def proprio_indices() -> np.ndarray:
    """Indices into the state observation of the proprioception a pixel agent gets (the fields
    ``_native.PROPRIO_FIELDS`` names: ``grip_pos``, ``grip_vel``, ``contact``, ``grip_load``,
    ``finger_gap``), in that order."""
    offsets = {name: (offset, length) for name, offset, length in _native.OBS_FIELDS}
    return np.concatenate([np.arange(o, o + n) for o, n in (offsets[f] for f in _native.PROPRIO_FIELDS)])


def pixel_observation_space(width: int, height: int, frames: int) -> spaces.Dict:
    """``Dict(pixels=Box(uint8, (height, width, 3·frames)), state=Box(float32, (9,)))``: the
    stacked frames through the actual camera, oldest first, and the proprioception with the
    state observation's bounds."""
    state = observation_space()
    idx = proprio_indices()
    return spaces.Dict(
        {
            "pixels": spaces.Box(0, 255, (height, width, 3 * frames), dtype=np.uint8),
            "state": spaces.Box(state.low[idx], state.high[idx], dtype=np.float32),
        }
    )


def check_pixel_options(obs_mode: Any, pixel_width: Any, pixel_height: Any, frame_stack: Any) -> None:
    """Refuses an unknown ``obs_mode`` and non-integer or non-positive pixel options, naming them
    (the size limit is checked in Rust against the scene's offscreen buffer)."""
    if obs_mode not in ("state", "pixels"):
        raise ValueError(f"obs_mode must be 'state' or 'pixels', got {obs_mode!r}")
    for name, value in (("pixel_width", pixel_width), ("pixel_height", pixel_height), ("frame_stack", frame_stack)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise TypeError(f"{name} must be an integer, got {value!r}")
        if value < 1:
            raise ValueError(f"{name} must be at least 1, got {value}")


def draw_episode_seed(rng: np.random.Generator) -> int:
    """The next episode seed (a u64) from a Gymnasium ``np_random`` generator; the single env and
    every sub-env of the vector env draw through this one function, so they agree."""
    return int(rng.integers(0, 2**64, dtype=np.uint64))


def check_condition(condition: Any, where: str) -> dict | None:
    """``None`` or a dict (the panel's field names; Rust checks every key and value)."""
    if condition is None or isinstance(condition, dict):
        return condition
    raise TypeError(f"{where}: a condition is a dict of panel fields or None, got {type(condition).__name__} {condition!r}")


def check_options(options: Any) -> tuple[dict | None, dict | None]:
    """``(condition, init)`` from ``reset``'s options, refusing unknown keys."""
    if options is None:
        return None, None
    if not isinstance(options, dict):
        raise TypeError(f"reset options must be a dict or None, got {type(options).__name__}")
    unknown = [k for k in options if k not in _OPTION_KEYS]
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown} (known: {list(_OPTION_KEYS)})")
    init = options.get("init")
    if init is not None and not isinstance(init, dict):
        raise TypeError(f"reset option 'init' must be a dict (gripper, object_pos, object_yaw, goal), got {init!r}")
    return check_condition(options.get("condition"), "reset option 'condition'"), init


def action_int(action: Any) -> int:
    """A discrete action as a Python int; anything but an integer (or a one-element integer
    array) is a ``TypeError`` naming it. The range is checked in Rust."""
    if type(action) is int:
        return action
    if isinstance(action, (bool, np.bool_)):
        raise TypeError(f"action must be an integer action id, got the bool {action!r}")
    if isinstance(action, np.integer):
        return int(action)
    if isinstance(action, np.ndarray) and action.size == 1 and action.dtype.kind in "iu":
        return int(action.reshape(()))
    raise TypeError(f"action must be an integer action id, got {type(action).__name__} {action!r}")


BOX_DIM = 2
"""Length of a ``planar-box`` action (x, y)."""


def action_box(action: Any) -> list[float]:
    """A ``planar-box`` action as two Python floats. Not numbers: ``TypeError``; not exactly two
    values, or a NaN/infinite one: ``ValueError`` naming the action. Values outside [-1, 1] pass:
    the env clips them and reports it."""
    not_numbers = TypeError(f"a planar-box action is 2 numbers (x, y), got {type(action).__name__} {action!r}")
    if isinstance(action, (bool, str, bytes, dict)):
        raise not_numbers
    try:
        raw = np.asarray(action)
    except ValueError as e:  # a ragged nesting
        raise ValueError(f"a planar-box action is 2 numbers (x, y), got {action!r}: {e}") from None
    if raw.dtype.kind not in "iuf":
        raise not_numbers
    values = raw.astype(np.float64)
    if values.shape != (BOX_DIM,):
        raise ValueError(
            f"a planar-box action is 2 numbers (x, y), got shape {values.shape}: {action!r}"
        )
    if not np.all(np.isfinite(values)):
        raise ValueError(f"a planar-box action must be finite, got {action!r}")
    return [float(v) for v in values]


def step_info(raw: tuple, episode_seed: int) -> dict[str, Any]:
    """Names the fields of the info tuple the Rust env returns."""
    step, terms, events, end, clipped, peak_table, peak_object, goal_distance = raw
    return {
        "step": step,
        "reward_terms": dict(zip(_native.REWARD_TERMS, terms)),
        "events": dict(zip(_native.EVENTS, events)),
        "is_success": events[0],
        "end_reason": end,
        "clipped": clipped,
        "peak_table_force": peak_table,
        "peak_object_force": peak_object,
        "goal_distance": goal_distance,
        # uint64, as seeds are: a SyncVectorEnv batches each info value in an array of its
        # type, and a drawn seed does not fit int64.
        "episode_seed": np.uint64(episode_seed),
    }


class PushEnv(gymnasium.Env):
    """push-v1 (``docs/push-v1.md``) as a Gymnasium 1.x environment.

    Args:
        condition: a panel condition as a dict of its fields (``friction_scale``,
            ``object_offset``, ``obs_noise_std``, …; see ``panels/default.toml``) applied at every
            reset; ``None`` is nominal. ``reset(options={"condition": …})`` overrides it for one
            episode.
        action_set: ``"planar-9"`` (default), ``"planar-5"`` or the continuous ``"planar-box"``.
        scene: an MJCF path (default: the shipped ``models/push/scene.xml``, in the package as
            ``pushbench/data/models/push/scene.xml``).
        obs_mode: ``"state"`` (default: the 21-value observation) or ``"pixels"``: a ``Dict``
            with ``"pixels"``, the last ``frame_stack`` frames of ``pixel_height × pixel_width``
            RGB through the episode's actual camera stacked along the channels (oldest first;
            default 64 × 64 × 3·3 uint8), and ``"state"``, the proprioception (``grip_pos``,
            ``grip_vel``, ``contact``, ``grip_load``, ``finger_gap``; nothing of the object or
            the goal). Rendering needs EGL: without it the constructor raises ``RuntimeError``.
        render_mode: ``None`` or ``"rgb_array"`` (the overhead camera, 320 × 240, headless EGL),
            seen through the episode's actual camera (a condition's camera offset moves the
            picture) and under its light (``light_diffuse_scale``, ``light_ambient_scale``,
            ``light_dir``: images only; ``panels/lighting.toml``).

    ``reset(seed=None, options=None)``: options may carry ``"condition"`` (a dict) and
    ``"init"`` (an explicit initial state ``{"gripper": [x, y, z], "object_pos": [x, y, z],
    "object_yaw": r, "goal": [x, y]}``, as ``pushbench rollout --init``; the condition's physics,
    camera and noise apply, its object offsets do not).

    ``step(a)`` returns Gymnasium's 5-tuple; ``info`` has ``reward_terms`` (each term; their sum
    is the reward), ``events``, ``is_success``, ``end_reason`` (``success``, ``object_lost``,
    ``unstable``, ``time_limit`` or ``None``), ``clipped``, the peak forces, ``goal_distance``,
    ``step`` and ``episode_seed`` (a ``numpy.uint64``). The episode ends itself at 100 actions
    (``truncated``). On
    ``planar-box`` it also has ``action`` (the float32 values applied, clipped to the box) and
    ``action_clipped``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        condition: dict | None = None,
        action_set: str = "planar-9",
        scene: str | None = None,
        render_mode: str | None = None,
        obs_mode: str = "state",
        pixel_width: int = PIXEL_DEFAULTS["pixel_width"],
        pixel_height: int = PIXEL_DEFAULTS["pixel_height"],
        frame_stack: int = PIXEL_DEFAULTS["frame_stack"],
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        check_pixel_options(obs_mode, pixel_width, pixel_height, frame_stack)
        self._condition = check_condition(condition, "PushEnv(condition=…)")
        self._native = _native.NativeEnv(action_set, None if scene is None else str(scene))
        self.render_mode = render_mode
        self.obs_mode = obs_mode
        self._pixels = None
        if obs_mode == "pixels":
            self._pixel_shape = (int(pixel_height), int(pixel_width), 3 * int(frame_stack))
            prepare_gl()
            self._pixels = _native.NativePixels(self._native, int(pixel_width), int(pixel_height), int(frame_stack))
            self._proprio = proprio_indices()
            self.observation_space = pixel_observation_space(int(pixel_width), int(pixel_height), int(frame_stack))
        else:
            self.observation_space = observation_space()
        self._continuous = self._native.action_dim is not None
        if self._continuous:
            self.action_space = spaces.Box(-1.0, 1.0, (self._native.action_dim,), dtype=np.float32)
        else:
            self.action_space = spaces.Discrete(self._native.n_actions)
        self.action_names = self._native.action_names
        self._renderer = None
        self._episode_seed: int | None = None

    @property
    def native(self) -> "_native.NativeEnv":
        """The Rust env (``state_hash()``, ``goal()``), for tests and tools."""
        return self._native

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        condition, init = check_options(options)
        if condition is None:
            condition = self._condition
        self._episode_seed = seed if seed is not None else draw_episode_seed(self.np_random)
        obs = self._native.reset(self._episode_seed, condition, init)
        if self.obs_mode == "pixels":
            obs = self._pixel_obs(obs, self._pixel_observer().reset(self._native))
        return obs, {"episode_seed": np.uint64(self._episode_seed)}

    @property
    def renderer_identity(self) -> str | None:
        """Who draws the pixel observations: the GL vendor, renderer and version
        (``"Mesa/X.org / llvmpipe (…) / 4.5 …"``), part of a pixel result's identity; ``None`` in
        state mode."""
        if self.obs_mode != "pixels":
            return None
        return self._pixel_observer().gl_identity()

    def _pixel_observer(self) -> "_native.NativePixels":
        if self._pixels is None:
            raise RuntimeError("this PushEnv was closed: its pixel renderer is gone; make a new env")
        return self._pixels

    def _pixel_obs(self, state: np.ndarray, frames: bytes) -> dict:
        pixels = np.frombuffer(frames, dtype=np.uint8).reshape(self._pixel_shape)
        return {"pixels": pixels, "state": state[self._proprio]}

    def step(self, action):
        native_action = action_box(action) if self._continuous else action_int(action)
        obs, reward, terminated, truncated, (raw, applied, clipped) = self._native.step(native_action)
        if self.obs_mode == "pixels":
            obs = self._pixel_obs(obs, self._pixel_observer().observe(self._native))
        info = step_info(raw, self._episode_seed)
        if self._continuous:
            info["action"] = np.asarray(applied, dtype=np.float32)
            info["action_clipped"] = clipped
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            prepare_gl()
            self._renderer = _native.NativeRenderer(self._native, RENDER_WIDTH, RENDER_HEIGHT)
        rgb = self._renderer.render(self._native)
        return np.frombuffer(rgb, dtype=np.uint8).reshape(RENDER_HEIGHT, RENDER_WIDTH, 3)

    def close(self) -> None:
        self._renderer = None
        self._pixels = None
