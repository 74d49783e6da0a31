"""``obs_mode="pixels"``: a ``Dict`` observation of stacked camera frames through the actual
camera and the proprioception, rendered by MuJoCo's real renderer (Mesa's EGL here).

Run in a child process (tests/python/rendering.py says why, and what happens without EGL).
"""

from rendering import run_rendering_child

CHILD = r"""
import json, sys
import gymnasium
import numpy as np
import pushbench

try:
    env = gymnasium.make("pushbench/Push-v1", obs_mode="pixels")
except RuntimeError as e:
    print(json.dumps({"error": str(e)}))
    sys.exit(0)

space = env.observation_space
assert isinstance(space, gymnasium.spaces.Dict), space
assert space["pixels"].shape == (64, 64, 9) and space["pixels"].dtype == np.uint8, space
assert space["state"].shape == (9,) and space["state"].dtype == np.float32, space

from gymnasium.utils.env_checker import check_env as gym_check
gym_check(env.unwrapped)
from stable_baselines3.common.env_checker import check_env as sb3_check
sb3_check(pushbench.PushEnv(obs_mode="pixels", frame_stack=2), warn=True)

def play(condition, seed=7, steps=12, **kw):
    e = pushbench.PushEnv(obs_mode="pixels", condition=condition, **kw)
    obs, _ = e.reset(seed=seed)
    out = [obs]
    for t in range(steps):
        obs, *_ = e.step(1 + t % 2)
        out.append(obs)
    return out

a, b = play(None), play(None)
assert all(x["pixels"].tobytes() == y["pixels"].tobytes() and x["state"].tobytes() == y["state"].tobytes() for x, y in zip(a, b)), "same seed, same bytes"
first = a[0]["pixels"]
assert all(np.array_equal(first[..., 0:3], first[..., 3 * k:3 * k + 3]) for k in range(3)), "reset fills every slot"
assert np.array_equal(a[1]["pixels"][..., 3:6], a[0]["pixels"][..., 6:9]), "frames move one slot older each step"
assert not np.array_equal(a[5]["pixels"][..., 6:9], a[0]["pixels"][..., 6:9]), "the gripper moves in the picture"

state_env = pushbench.PushEnv()
s, _ = state_env.reset(seed=7)
idx = pushbench.env.proprio_indices()
assert a[0]["state"].tobytes() == s[idx].tobytes(), "the proprioception is the state observation's fields"

shifted = play({"camera_translation": [0.02, 0.0, 0.0]})
assert all(x["state"].tobytes() == y["state"].tobytes() for x, y in zip(a, shifted)), "a camera shift leaves the proprioception"
assert not np.array_equal(a[0]["pixels"], shifted[0]["pixels"]), "and moves the picture"
dim = play({"light_diffuse_scale": 0.3, "light_ambient_scale": 0.3})
assert dim[0]["pixels"].mean() < a[0]["pixels"].mean() - 10, "dim light darkens it"

errors = {}
for kwargs in [{"obs_mode": "rgb"}, {"obs_mode": "pixels", "frame_stack": 0}, {"obs_mode": "pixels", "pixel_width": 1000},
               {"obs_mode": "pixels", "pixel_height": 2.5}]:
    try:
        pushbench.PushEnv(**kwargs)
        errors[json.dumps(kwargs)] = "no error"
    except (ValueError, TypeError) as e:
        errors[json.dumps(kwargs)] = f"{type(e).__name__}: {e}"
try:
    pushbench.PushVecEnv(num_envs=2, obs_mode="pixels")
    errors["vector"] = "no error"
except NotImplementedError as e:
    errors["vector"] = str(e)

# The vector env on pixels: env i plays what PushEnv(obs_mode="pixels") reset with seed s + i
# plays, and a step that ends an episode resets it in the same step (SAME_STEP).
vec = gymnasium.make_vec("pushbench/Push-v1", num_envs=2, obs_mode="pixels", pixel_width=32, pixel_height=32, frame_stack=2)
assert vec.observation_space["pixels"].shape == (2, 32, 32, 6), vec.observation_space
obs, _ = vec.reset(seed=40)
for i in range(2):
    single, _ = pushbench.PushEnv(obs_mode="pixels", pixel_width=32, pixel_height=32, frame_stack=2).reset(seed=40 + i)
    assert obs["pixels"][i].tobytes() == single["pixels"].tobytes() and obs["state"][i].tobytes() == single["state"].tobytes()
ended = False
for t in range(100):
    obs, reward, terminated, truncated, info = vec.step(np.array([0, 0]))  # hold: the time limit ends both
    if truncated.any():
        ended = True
        assert "final_obs" in info and info["_final_obs"].all(), sorted(info)
        break
assert ended, "holding reaches the time limit"
try:
    gymnasium.make_vec("pushbench/Push-v1", num_envs=2, obs_mode="pixels", frame_stack=0)
    errors["vector frames"] = "no error"
except ValueError as e:
    errors["vector frames"] = str(e)
print(json.dumps({"ok": True, "errors": errors}))
"""


def test_pixel_observations_pass_both_checkers_and_see_the_actual_camera():
    errors = run_rendering_child(CHILD)["errors"]
    assert errors['{"obs_mode": "rgb"}'].startswith("ValueError: obs_mode must be 'state' or 'pixels'")
    assert errors['{"obs_mode": "pixels", "frame_stack": 0}'].startswith("ValueError: frame_stack must be at least 1")
    assert "1000×64 frame does not fit" in errors['{"obs_mode": "pixels", "pixel_width": 1000}'], errors
    assert errors['{"obs_mode": "pixels", "pixel_height": 2.5}'].startswith("TypeError: pixel_height must be an integer")
    assert "SyncVectorEnv" in errors["vector"], errors
    assert errors["vector frames"].startswith("frame_stack must be at least 1"), errors


EVAL_CHILD = r"""
import json, sys
import numpy as np
import pushbench

seen = {}

def policy(obs, ids):
    assert isinstance(obs, dict) and set(obs) == {"pixels", "state"}, type(obs)
    assert obs["pixels"].dtype == np.uint8 and obs["pixels"].shape[1:] == (32, 32, 6), obs["pixels"].shape
    assert obs["state"].dtype == np.float32 and obs["state"].shape[1:] == (9,), obs["state"].shape
    for i, episode in enumerate(ids):
        seen.setdefault(int(episode), []).append(obs["pixels"][i].copy())
    # An action that is a function of the picture only (the newest frame's red channel).
    return (obs["pixels"][..., 3].astype(np.int64).sum(axis=(1, 2)) % 9).astype(np.int64)

kwargs = dict(name="pixel test", panel="smoke", obs_mode="pixels", pixel_width=32, pixel_height=32, frame_stack=2)
try:
    first = pushbench.evaluate(policy, out=sys.argv[1], **kwargs)
except RuntimeError as e:
    print(json.dumps({"error": str(e)}))
    sys.exit(0)
frames_first = {k: [f.tobytes() for f in v] for k, v in seen.items()}
seen.clear()
second = pushbench.evaluate(policy, out=sys.argv[2], **kwargs)
assert first["conditions"] == second["conditions"], "the same policy and panel give the same metrics"
assert frames_first == {k: [f.tobytes() for f in v] for k, v in seen.items()}, "and the same pictures"

# Episode 0 (nominal, seed 1000) replayed in PushEnv(obs_mode="pixels") with the actions the
# policy chose: the evaluator showed the policy exactly the env's own pixel observations.
env = pushbench.PushEnv(obs_mode="pixels", pixel_width=32, pixel_height=32, frame_stack=2)
obs, _ = env.reset(seed=1000)
replayed = [obs["pixels"].tobytes()]
while True:
    action = int(np.frombuffer(replayed[-1], np.uint8).reshape(32, 32, 6)[..., 3].astype(np.int64).sum() % 9)
    obs, _, terminated, truncated, _ = env.step(action)
    replayed.append(obs["pixels"].tobytes())
    if terminated or truncated:
        break
shown = frames_first[0]
# Without values the final observation is never shown (the episode ends with its last action).
assert len(shown) == len(replayed) - 1 and shown == replayed[:-1], (len(shown), len(replayed))
# Seed 1000 under each condition (episodes 0, 3, 6): friction leaves the first picture as it is
# (the same state, seen nominally), the camera shift moves it (each episode has its own view).
assert frames_first[3][0] == frames_first[0][0] and frames_first[6][0] != frames_first[0][0]
assert env.renderer_identity == first["provenance"]["renderer"], (env.renderer_identity, first["provenance"])

# The audit log names the frames each transition was shown (FNV-1a of the stacked bytes) beside
# the state's obs_hash, which still replays the episode.
from mcap.reader import make_reader

def fnv1a(data):
    h = 0xcbf29ce484222325
    for b in data:
        h = ((h ^ b) * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"

with open(sys.argv[1] + "/audit.mcap", "rb") as f:
    records = [json.loads(m.data) for _, c, m in make_reader(f).iter_messages() if c.topic == "/transitions"]
episode0 = sorted((r for r in records if r["episode"] == 0), key=lambda r: r["step"])
assert [r["pixels_hash"] for r in episode0] == [fnv1a(b) for b in replayed[:-1]]
assert [r["next_pixels_hash"] for r in episode0] == [fnv1a(b) for b in replayed[1:]]
assert all(len(r["obs_hash"]) == 16 for r in records) and len(records) == sum(c["transitions"] for c in first["conditions"])
assert pushbench.PushEnv().renderer_identity is None
print(json.dumps({"ok": True, "observation": first["provenance"]["observation"], "renderer": first["provenance"]["renderer"],
                  "episodes": sum(c["episodes"] for c in first["conditions"])}))
"""


def test_a_pixel_policy_is_evaluated_on_the_env_s_own_pixel_observations(tmp_path):
    status = run_rendering_child(EVAL_CHILD, str(tmp_path / "a"), str(tmp_path / "b"))
    assert status["observation"] == "pixels 32×32 RGB, 2 frames stacked, and proprioception"
    assert status["episodes"] == 9
    assert len(status["renderer"].split(" / ")) == 3, status["renderer"]  # vendor / renderer / version


SB3_CHILD = r"""
import json
import gymnasium
import pushbench

# The pixel env first, then SB3 building its optimizer: the order that segfaulted torch when
# Mesa's EGL was loaded before torch's dynamo (pushbench.env.prepare_gl orders them).
try:
    env = gymnasium.make("pushbench/Push-v1", obs_mode="pixels", pixel_width=36, pixel_height=36, frame_stack=2)
except RuntimeError as e:
    print(json.dumps({"error": str(e)}))
    raise SystemExit(0)
from stable_baselines3 import DQN

model = DQN("MultiInputPolicy", env, learning_starts=50, buffer_size=300, batch_size=8, seed=0, verbose=0)
model.learn(120)
print(json.dumps({"ok": True, "steps": model.num_timesteps}))
"""


def test_sb3_trains_on_pixels_in_the_process_that_made_the_pixel_env():
    assert run_rendering_child(SB3_CHILD)["steps"] == 120




CHECKPOINT_CHILD = r"""
import json, subprocess, sys
import numpy as np
import pushbench

bin, run, rust, py = sys.argv[1:5]
policy = pushbench.load_policy(run)
assert (policy.obs_mode, policy.pixels) == ("pixels", (24, 16, 2)), (policy.obs_mode, policy.pixels)
errors = {}
for label, kwargs in [("state", {}), ("size", dict(obs_mode="pixels", pixel_width=32, pixel_height=16, frame_stack=2))]:
    try:
        pushbench.evaluate(policy, name="pixel ck", panel="smoke", out=py + "-" + label, gamma=policy.gamma, **kwargs)
        errors[label] = "no error"
    except ValueError as e:
        errors[label] = str(e)
try:
    policy(np.zeros((2, 21), np.float32))
    errors["state rows"] = "no error"
except ValueError as e:
    errors["state rows"] = str(e)
try:
    got = pushbench.evaluate(policy, name="pixel ck", panel="smoke", out=py, gamma=policy.gamma,
                             obs_mode="pixels", pixel_width=24, pixel_height=16, frame_stack=2)
except RuntimeError as e:
    print(json.dumps({"error": str(e)}))
    sys.exit(0)
subprocess.run([bin, "eval", "--checkpoint", run, "--panel", "panels/smoke.toml", "--out", rust], check=True, capture_output=True)
want = json.load(open(rust + "/metrics.json"))
keys = ("episodes", "transitions", "successes", "return_mean", "mean_length", "action_histogram", "end_reasons", "mean_max_q")
same = all(p[k] == r[k] for p, r in zip(got["conditions"], want["conditions"]) for k in keys)
print(json.dumps({"ok": True, "errors": errors, "same": same,
                  "observations": [got["provenance"]["observation"], want["provenance"]["observation"]],
                  "renderers": [got["provenance"]["renderer"], want["provenance"]["renderer"]]}))
"""


def test_a_pixel_checkpoint_scores_in_python_as_pushbench_eval_scores_it_and_refuses_state(repo, pushbench_bin, tmp_path):
    """A pixel DQN trained by ``pushbench train`` loads with its observation mode; evaluated in
    state mode, or with another frame size, it is refused before anything runs; on its own
    frames it plays the same episodes and Q as ``pushbench eval`` (its per-episode evaluator
    on the pixel environment), under the same renderer."""
    import subprocess

    config = repo / "tests/fixtures/tiny-dqn-pixels.toml"
    run = tmp_path / "run"
    subprocess.run(
        [pushbench_bin, "train", "--config", config, "--seed", "0", "--out", run, "--checkpoint-every", "800", "--eval-seeds", "2"],
        cwd=repo, check=True, capture_output=True,
    )
    status = run_rendering_child(
        CHECKPOINT_CHILD, str(pushbench_bin), str(run), str(tmp_path / "rust"), str(tmp_path / "py")
    )
    errors = status["errors"]
    assert "the policy observes 'pixels' but obs_mode is 'state'" in errors["state"], errors
    assert "(24, 16, 2)" in errors["size"] and "(32, 16, 2)" in errors["size"], errors
    assert "this checkpoint observes pixels: pass PushEnv(obs_mode='pixels') observations" in errors["state rows"], errors
    assert status["same"], "the same episodes, actions and Q as pushbench eval"
    assert status["observations"][0] == status["observations"][1] == "pixels 24×16 RGB, 2 frames stacked, and proprioception"
    assert status["renderers"][0] == status["renderers"][1]
