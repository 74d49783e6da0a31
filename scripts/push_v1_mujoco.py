"""push-v1 in pure Python on the `mujoco` bindings: what a user without pushbench would write.

Why it exists: two jobs. (1) The yardstick of `pushbench bench train`: SB3 DQN on this env is the
"plain Python" baseline pushbench's trainer is compared with, measured in the same command.
(2) A second, independent reading of the task definition (docs/push-v1.md, "push-v1: the
benchmark task, defined"): written from the definition, not from the Rust code, on the same
`models/push/scene.xml`; tests/python/test_reference_env.py steps it beside the Rust env from
the same initial state and compares every observation value, reward term and ending.

Scope: the nominal condition (no perturbations), the `planar-9` action set and the continuous
`planar-box` (`PushV1Mujoco(action_set="planar-box")`: the definition's §Continuous set; SB3's
TD3/SAC train on it in `pushbench bench train --config configs/td3.toml`). The reset draws
use NumPy's generator (`np.random.default_rng(seed)`), so a seed here is not the Rust env's
episode; `reset(options={"init": {...}})` starts from an explicit state instead (the keys of
`pushbench rollout --init`: gripper, object_pos, object_yaw, goal).

How the definition is read here, where it leaves room:
- every position is read after `mj_kinematics` recomputed the kinematics following the
  action's last physics step (`mj_step` fills `xpos`/`site_xpos` before integrating); the
  gripper velocity is the `x`, `y`, `z` slide joints' qvel (world-aligned axes);
- contact forces are `mj_contactForce`'s normal component summed over the contacts between a
  geom of the `gripper` subtree and the object (or the table), after every physics step;
  `contact` is "some gripper–object contact exists" at the last physics step;
- `finger_gap` is the clear distance between the two finger boxes' facing sides;
- the position target starts at the gripper's initial position; z is set to 0.025 every action;
- a `planar-box` action is taken as float32 (a finite value beyond float32's range as its
  largest), clipped to [−1, 1]² (`info["action_clipped"]`, which is not a collision: only the
  workspace's clipping is), and moves the target by 0.02·a m computed in float64.
"""

from __future__ import annotations

import math
import pathlib

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

SCENE = pathlib.Path(__file__).resolve().parents[1] / "models" / "push" / "scene.xml"

PHYSICS_STEPS = 20
EPISODE_LIMIT = 100
HOME = (0.0, -0.15, 0.025)
GRIP_Z = 0.025
WORKSPACE_LOW = np.array([-0.30, -0.30, 0.005])
WORKSPACE_HIGH = np.array([0.30, 0.30, 0.20])
PLANAR_9 = (
    ("hold", 0.0, 0.0),
    ("push_pos_x", 0.02, 0.0),
    ("push_neg_x", -0.02, 0.0),
    ("push_pos_y", 0.0, 0.02),
    ("push_neg_y", 0.0, -0.02),
    ("nudge_pos_x", 0.005, 0.0),
    ("nudge_neg_x", -0.005, 0.0),
    ("nudge_pos_y", 0.0, 0.005),
    ("nudge_neg_y", 0.0, -0.005),
)
ACTION_SETS = ("planar-9", "planar-box")
BOX_STEP = 0.02  # target move per axis for a planar-box component of 1, m
SUCCESS_DISTANCE = 0.03
TABLE_HALF = 0.4
LOST_Z = -0.02
COLLISION_FORCE = 1.0
SPIKE_FORCE = 25.0
REWARD_WEIGHTS = {"progress": 10.0, "reach": 2.0, "success": 1.0, "collision": -0.1, "force_spike": -0.05}
UNSTABLE_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)


class PushV1Mujoco(gymnasium.Env):
    """push-v1 (nominal; planar-9 or planar-box) as a Gymnasium env on the official MuJoCo
    Python bindings."""

    metadata = {"render_modes": []}

    def __init__(self, scene: str | pathlib.Path = SCENE, action_set: str = "planar-9") -> None:
        if action_set not in ACTION_SETS:
            raise ValueError(f"action_set {action_set!r} is not one this env implements: {', '.join(ACTION_SETS)}")
        self.action_set = action_set
        m = self.model = mujoco.MjModel.from_xml_path(str(scene))
        self.data = mujoco.MjData(m)
        name = lambda kind, n: mujoco.mj_name2id(m, kind, n)  # noqa: E731
        self.grip_site = name(mujoco.mjtObj.mjOBJ_SITE, "grip_center")
        self.object_body = name(mujoco.mjtObj.mjOBJ_BODY, "object")
        self.table_geom = name(mujoco.mjtObj.mjOBJ_GEOM, "table")
        gripper = name(mujoco.mjtObj.mjOBJ_BODY, "gripper")
        in_gripper = [self._in_subtree(b, gripper) for b in range(m.nbody)]
        self.gripper_geom = np.array([in_gripper[m.geom_bodyid[g]] for g in range(m.ngeom)])
        self.object_geom = m.geom_bodyid == self.object_body
        self.goal_mocap = m.body_mocapid[m.site_bodyid[name(mujoco.mjtObj.mjOBJ_SITE, "goal")]]
        joints = [name(mujoco.mjtObj.mjOBJ_JOINT, j) for j in ("x", "y", "z")]
        self.grip_qpos = [m.jnt_qposadr[j] for j in joints]
        self.grip_dof = [m.jnt_dofadr[j] for j in joints]
        free = name(mujoco.mjtObj.mjOBJ_JOINT, "object_free")
        self.object_qpos = m.jnt_qposadr[free]
        self.actuators = [name(mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in ("x", "y", "z", "fingers")]
        fingers = [name(mujoco.mjtObj.mjOBJ_GEOM, f) for f in ("finger_left", "finger_right")]
        self.finger_geoms, self.finger_half_width = fingers, m.geom_size[fingers[0]][1]
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(21,), dtype=np.float32)
        if action_set == "planar-box":
            self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        else:
            self.action_space = spaces.Discrete(len(PLANAR_9))
        self._force = np.zeros(6)

    def _in_subtree(self, body: int, root: int) -> bool:
        while body != 0:
            if body == root:
                return True
            body = self.model.body_parentid[body]
        return False

    # --- reading the state -------------------------------------------------------------

    def _contact_forces(self) -> tuple[float, float, bool]:
        """(gripper–object, gripper–table) summed normal force and whether any gripper–object
        contact exists, for the contacts of the last physics step."""
        d, on_object, on_table, touching = self.data, 0.0, 0.0, False
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = c.geom1, c.geom2
            if self.gripper_geom[g2]:
                g1, g2 = g2, g1
            if not self.gripper_geom[g1] or self.gripper_geom[g2]:
                continue
            if self.object_geom[g2]:
                mujoco.mj_contactForce(self.model, d, i, self._force)
                on_object += self._force[0]
                touching = True
            elif g2 == self.table_geom:
                mujoco.mj_contactForce(self.model, d, i, self._force)
                on_table += self._force[0]
        return on_object, on_table, touching

    def _positions(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(grip_center, object centre, object yaw) from the current kinematics."""
        d = self.data
        yaw = math.atan2(d.xmat[self.object_body][3], d.xmat[self.object_body][0])
        return d.site_xpos[self.grip_site].copy(), d.xpos[self.object_body].copy(), yaw

    def _observation(self, grip_load: float, touching: bool) -> np.ndarray:
        grip, obj, yaw = self._positions()
        goal = self._goal
        left, right = (self.data.geom_xpos[g][1] for g in self.finger_geoms)
        gap = (left - right) - 2 * self.finger_half_width
        vel = self.data.qvel[self.grip_dof]
        values = [*grip, *vel, *obj, math.sin(yaw), math.cos(yaw), *goal, *(obj - grip), *(goal - obj[:2]),
                  1.0 if touching else 0.0, grip_load, gap]
        return np.array(values, dtype=np.float32)

    def _distances(self) -> tuple[float, float]:
        grip, obj, _ = self._positions()
        return float(np.linalg.norm(obj[:2] - self._goal)), float(np.linalg.norm(grip - obj))

    # --- Gymnasium API ------------------------------------------------------------------

    def draw_start(self, rng: np.random.Generator) -> dict:
        """The definition's reset distribution, drawn from `rng`."""
        obj = rng.uniform(-0.10, 0.10, size=2)
        yaw = rng.uniform(-math.pi, math.pi)
        while True:
            goal = rng.uniform(-0.15, 0.15, size=2)
            if np.linalg.norm(goal - obj) >= 0.10:
                break
        return {"gripper": list(HOME), "object_pos": [obj[0], obj[1], 0.025], "object_yaw": yaw, "goal": list(goal)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        start = (options or {}).get("init") or self.draw_start(self.np_random)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.grip_qpos] = start["gripper"]
        half = 0.5 * start["object_yaw"]
        d.qpos[self.object_qpos:self.object_qpos + 7] = [*start["object_pos"], math.cos(half), 0.0, 0.0, math.sin(half)]
        self._goal = np.array(start["goal"], dtype=np.float64)
        d.mocap_pos[self.goal_mocap] = [*self._goal, 0.0]
        self._target = np.array(start["gripper"], dtype=np.float64)
        d.ctrl[self.actuators] = [*self._target, 0.0]
        mujoco.mj_forward(m, d)
        on_object, _, touching = self._contact_forces()
        self._obs = self._observation(on_object, touching)
        self._steps, self._collided, self._spiked = 0, False, False
        return self._obs.copy(), {}

    @staticmethod
    def box_action(action) -> tuple[np.ndarray, bool]:
        """A planar-box action as applied: float32, clipped to [−1, 1]²; and whether it was clipped."""
        wide = np.asarray(action, dtype=np.float64).reshape(-1)
        if wide.shape != (2,):
            raise ValueError(f"a planar-box action has 2 values, got {wide.size}")
        if not np.all(np.isfinite(wide)):
            raise ValueError(f"a planar-box action must be finite, got {wide.tolist()}")
        largest = float(np.finfo(np.float32).max)
        given = np.clip(wide, -largest, largest).astype(np.float32)
        applied = np.clip(given, np.float32(-1.0), np.float32(1.0))
        return applied, bool(np.any(applied != given))

    def step(self, action):
        box_info = {}
        if self.action_set == "planar-box":
            applied, action_clipped = self.box_action(action)
            dx, dy = BOX_STEP * float(applied[0]), BOX_STEP * float(applied[1])
            box_info = {"action": applied, "action_clipped": action_clipped}
        else:
            _, dx, dy = PLANAR_9[int(action)]
        m, d = self.model, self.data
        wanted = self._target + (dx, dy, 0.0)
        wanted[2] = GRIP_Z
        self._target = np.clip(wanted, WORKSPACE_LOW, WORKSPACE_HIGH)
        clipped = bool(np.any(self._target != wanted))
        d.ctrl[self.actuators] = [*self._target, 0.0]
        d_before, e_before = self._distances()
        peak_object = peak_table = 0.0
        unstable = False
        for _ in range(PHYSICS_STEPS):
            mujoco.mj_step(m, d)
            warned = any(d.warning[w].number > 0 for w in UNSTABLE_WARNINGS)
            if warned or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
                unstable = True
                break
            on_object, on_table, touching = self._contact_forces()
            peak_object, peak_table = max(peak_object, on_object), max(peak_table, on_table)
        self._steps += 1
        truncated_now = self._steps >= EPISODE_LIMIT
        if unstable:
            terms = dict.fromkeys(REWARD_WEIGHTS, 0.0)
            info = {"reward_terms": terms, "end_reason": "unstable", "clipped": clipped, **box_info}
            return self._obs.copy(), 0.0, True, False, info
        mujoco.mj_kinematics(m, d)
        d_after, e_after = self._distances()
        obj = d.xpos[self.object_body]
        lost = abs(obj[0]) > TABLE_HALF or abs(obj[1]) > TABLE_HALF or obj[2] < LOST_Z
        success = not lost and d_after < SUCCESS_DISTANCE
        collided = peak_table > COLLISION_FORCE or clipped
        spiked = peak_object > SPIKE_FORCE
        terms = {
            "progress": REWARD_WEIGHTS["progress"] * (d_before - d_after),
            "reach": REWARD_WEIGHTS["reach"] * (e_before - e_after),
            "success": REWARD_WEIGHTS["success"] * float(success),
            "collision": REWARD_WEIGHTS["collision"] * float(collided and not self._collided),
            "force_spike": REWARD_WEIGHTS["force_spike"] * float(spiked and not self._spiked),
        }
        self._collided, self._spiked = collided, spiked
        self._obs = self._observation(on_object, touching)
        end = "object_lost" if lost else "success" if success else "time_limit" if truncated_now else None
        terminated = lost or success
        info = {"reward_terms": terms, "end_reason": end, "clipped": clipped,
                "peak_object_force": peak_object, "peak_table_force": peak_table, "goal_distance": d_after, **box_info}
        return self._obs.copy(), sum(terms.values()), terminated, truncated_now and not terminated, info
