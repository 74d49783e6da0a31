"""The scripted reference policy (crates/task/src/scripted.rs) ported line by line to Python,
batched over rows for ``pushbench.evaluate``, with its one piece of state (the axis being worked)
kept per episode id.

Arithmetic is per row in Python floats (IEEE doubles through the C library's atan2/cos/sin, as
the Rust code's f64), never NumPy's vectorised transcendental functions, so each decision is the
Rust policy's bit for bit: the test that uses it compares whole metrics files.
"""

import math

import numpy as np

import pushbench

CUBE_HALF = 0.025
FINGERS_HALF = (0.010, 0.012)


class ScriptedPolicy:
    """``policy(obs, episode_ids) -> actions`` for ``pushbench.evaluate``."""

    def __init__(self, action_set: str = "planar-9") -> None:
        self.names = pushbench._native.action_names(action_set)
        self.axis: dict[int, int] = {}  # episode id -> axis being worked (absent: None)

    def id_of(self, name: str):
        return self.names.index(name) if name in self.names else None

    def move_along(self, axis: int, delta: float):
        has_nudge = len(self.names) > 5
        coarse = 0.012 if has_nudge else 0.008
        if abs(delta) >= coarse:
            name = ["push_pos_x", "push_neg_x", "push_pos_y", "push_neg_y"][2 * axis + int(delta < 0.0)]
        elif has_nudge and abs(delta) >= 0.0025:
            name = ["nudge_pos_x", "nudge_neg_x", "nudge_pos_y", "nudge_neg_y"][2 * axis + int(delta < 0.0)]
        else:
            return None
        return self.id_of(name)

    def act(self, episode: int, obs) -> int:
        v = lambda i: float(obs[i])  # noqa: E731  (f64::from(obs[i]))
        grip = [v(0), v(1)]
        obj = [v(6), v(7)]
        yaw = math.atan2(v(9), v(10))
        goal = [v(11), v(12)]
        err = [goal[0] - obj[0], goal[1] - obj[1]]

        larger = 0 if abs(err[0]) >= abs(err[1]) else 1
        previous = self.axis.get(episode)
        k = previous if previous is not None and abs(err[previous]) > 0.008 else larger
        self.axis[episode] = k
        p = 1 - k
        direction = 1.0 if err[k] >= 0.0 else -1.0

        extent = CUBE_HALF * (abs(math.cos(yaw)) + abs(math.sin(yaw)))
        contact = extent + FINGERS_HALF[k]
        clear = extent + FINGERS_HALF[p] + 0.012
        rel_k = (grip[k] - obj[k]) * direction
        rel_p = grip[p] - obj[p]

        hold = 0
        or_hold = lambda a: hold if a is None else a  # noqa: E731  (.unwrap_or(hold))
        if rel_k > -(contact - 0.004):
            if abs(rel_p) < clear:
                side = 1.0 if rel_p >= 0.0 else -1.0
                return or_hold(self.move_along(p, obj[p] + side * (clear + 0.006) - grip[p]))
            behind = obj[k] - direction * (contact + 0.012)
            return or_hold(self.move_along(k, behind - grip[k]))
        if abs(rel_p) > 0.006:
            if rel_k > -(contact + 0.004):
                return or_hold(self.move_along(k, -direction * 0.01))
            return or_hold(self.move_along(p, -rel_p))
        step = direction * 0.02 if abs(err[k]) > 0.035 else direction * 0.005
        return or_hold(self.move_along(k, step))

    def __call__(self, obs: np.ndarray, episode_ids: np.ndarray) -> np.ndarray:
        return np.array([self.act(int(e), row) for e, row in zip(episode_ids, obs)], dtype=np.int64)
