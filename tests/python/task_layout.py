"""Test helper: an observation vector from `pushbench rollout`'s by-field JSON, in the layout
the extension itself exports (`pushbench._native.OBS_FIELDS`)."""

import numpy as np
import pushbench


def obs_from_fields(fields: dict) -> np.ndarray:
    obs = np.zeros(pushbench._native.OBS_DIM, dtype=np.float32)
    for name, offset, length in pushbench._native.OBS_FIELDS:
        values = fields[name] if length > 1 else [fields[name]]
        assert len(values) == length, name
        obs[offset : offset + length] = [np.float32(float(v)) for v in values]
    return obs
