"""Test helpers: an observation vector from `pushbench rollout`'s by-field JSON, in the layout
the extension itself exports (`pushbench._native.OBS_FIELDS`), and the bit-for-bit comparison
of a Python episode with the lines `pushbench rollout` printed for it."""

import numpy as np
import pushbench


def obs_from_fields(fields: dict) -> np.ndarray:
    obs = np.zeros(pushbench._native.OBS_DIM, dtype=np.float32)
    for name, offset, length in pushbench._native.OBS_FIELDS:
        values = fields[name] if length > 1 else [fields[name]]
        assert len(values) == length, name
        obs[offset : offset + length] = [np.float32(float(v)) for v in values]
    return obs


def assert_matches_rollout(env, seed, actions, lines):
    """Plays `seed` and `actions` on `env` (a pushbench.PushEnv) and asserts every observation,
    reward, reward term, event, ending and MuJoCo state hash equals `lines` (parsed JSON
    lines of `pushbench rollout --seeds SEED --actions ...`), bit for bit."""
    obs, _ = env.reset(seed=seed)
    assert obs.tobytes() == obs_from_fields(lines[0]["obs"]).tobytes()
    assert f"{env.native.state_hash():016x}" == lines[0]["state_hash"]
    for line, action in zip(lines[1:], actions):
        obs, reward, terminated, truncated, info = env.step(action)
        assert obs.tobytes() == obs_from_fields(line["obs"]).tobytes(), f"step {line['step']}"
        assert np.float64(reward).tobytes() == np.float64(line["reward"]).tobytes()
        for name, value in info["reward_terms"].items():
            assert np.float64(value).tobytes() == np.float64(line["terms"][name]).tobytes(), name
        assert info["events"] == line["events"]
        assert (terminated, truncated, info["end_reason"]) == (line["terminated"], line["truncated"], line["end"])
        assert f"{env.native.state_hash():016x}" == line["state_hash"]
    assert len(lines) == len(actions) + 1
