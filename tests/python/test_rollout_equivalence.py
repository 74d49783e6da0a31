"""Python gives the same bytes as `pushbench rollout` for the same seed and actions.

How exact: `rollout` prints each f32 observation value through serde_json as the f64 of the
same value (f32 → f64 is exact) in shortest round-trip form, so `np.float32(float(text))`
recovers the f32's bits exactly; rewards are f64 printed round-trip. Both are compared bit for
bit, and the MuJoCo state hash (FNV-1a of the state's f64 bytes) after every step too.
"""

import json
import subprocess

import pushbench
from task_layout import assert_matches_rollout

ACTIONS = [3, 3, 1, 0, 8, 8, 2, 5, 6, 7, 4, 1, 1, 3, 0, 2, 2, 2, 5, 5]


def rollout(binary, seed, actions, condition_file=None):
    cmd = [binary, "rollout", "--seeds", str(seed), "--actions", ",".join(map(str, actions))]
    if condition_file:
        cmd += ["--condition", str(condition_file)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return [json.loads(line) for line in out.splitlines()]


def check_same(binary, seed, condition=None, condition_file=None):
    assert_matches_rollout(pushbench.PushEnv(condition=condition), seed, ACTIONS, rollout(binary, seed, ACTIONS, condition_file))


def test_nominal_seeds_match_rollout_bit_for_bit(pushbench_bin):
    for seed in (0, 3, 1000):
        check_same(pushbench_bin, seed)


def test_a_perturbed_condition_matches_rollout_bit_for_bit(pushbench_bin, tmp_path):
    condition = {"name": "mixed", "friction_scale": 0.5, "obs_noise_std": 0.004, "camera_translation": [0.01, 0.0, 0.0]}
    path = tmp_path / "condition.toml"
    path.write_text('name = "mixed"\nfriction_scale = 0.5\nobs_noise_std = 0.004\ncamera_translation = [0.01, 0.0, 0.0]\n')
    check_same(pushbench_bin, 42, condition=condition, condition_file=path)
