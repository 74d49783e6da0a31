"""render_mode="rgb_array" returns the overhead camera as an (H, W, 3) uint8 array.

Rendering needs an EGL implementation (Mesa's software EGL on machines without a GPU; `./dev
test` as root installs it); the frames are rendered in a child process (tests/python/rendering.py
says why, and what happens without EGL).
"""

import numpy as np
from rendering import run_rendering_child

CHILD = r"""
import json, sys
import numpy as np
import pushbench
env = pushbench.PushEnv(render_mode="rgb_array")
env.reset(seed=0)
try:
    first = env.render()
except RuntimeError as e:
    print(json.dumps({"error": str(e)}))
    sys.exit(0)
for _ in range(10):
    env.step(1)
moved = env.render()
np.save(sys.argv[1], np.stack([first, moved]))
print(json.dumps({"ok": True}))
"""


def test_render_returns_an_rgb_frame_that_shows_the_scene(tmp_path):
    out = tmp_path / "frames.npy"
    run_rendering_child(CHILD, str(out))
    first, moved = np.load(out)
    assert first.shape == (240, 320, 3) and first.dtype == np.uint8
    assert first.std() > 5  # a scene, not a blank buffer
    assert not np.array_equal(first, moved)  # the gripper moved: so did its pixels


VIEW_CHILD = r"""
import json, sys
import numpy as np
import pushbench
init = {"gripper": [0.15, 0.15, 0.025], "object_pos": [0.0, 0.0, 0.025], "object_yaw": 0.0, "goal": [-0.15, -0.1]}
frames, observations = [], []
for condition in [None, {"camera_translation": [0.02, 0.0, 0.0]}, {"light_diffuse_scale": 0.4, "light_ambient_scale": 0.4}]:
    env = pushbench.PushEnv(render_mode="rgb_array", condition=condition)
    obs, _ = env.reset(seed=0, options={"init": init})
    try:
        frames.append(env.render())
    except RuntimeError as e:
        print(json.dumps({"error": str(e)}))
        sys.exit(0)
    observations.append(obs)
np.save(sys.argv[1], np.stack(frames))
np.save(sys.argv[2], np.stack(observations))
print(json.dumps({"ok": True}))
"""


def test_render_sees_through_the_conditions_actual_camera_and_light(tmp_path):
    """The Gymnasium frame is the actual camera's: a 2 cm camera shift moves the block in the
    picture by the pinhole's pixels (its calibration model only misreads the object in the
    state), and dimmed lights darken the frame and leave the state observation bit-identical."""
    frames_path, obs_path = tmp_path / "frames.npy", tmp_path / "obs.npy"
    run_rendering_child(VIEW_CHILD, str(frames_path), str(obs_path))
    nominal, shifted, dim = np.load(frames_path).astype(np.int32)
    obs_nominal, _, obs_dim = np.load(obs_path)

    def block_column(frame):
        r, g, b = frame[..., 0], frame[..., 1], frame[..., 2]
        rows, cols = np.nonzero((r > 120) & (r - g > 45) & (r - b > 70))
        assert len(cols) > 100, "the block is in the picture"
        return cols.mean()

    focal = 120 / np.tan(np.radians(30))  # 240 rows, fovy 60°
    moved = block_column(shifted) - block_column(nominal)
    assert abs(moved - (-0.02 * focal / 0.55)) < 1.0, moved
    assert dim.mean() < nominal.mean() - 10
    assert obs_dim.tobytes() == obs_nominal.tobytes()


def test_no_render_mode_renders_nothing():
    import pushbench

    env = pushbench.PushEnv()
    env.reset(seed=0)
    assert env.render() is None
