"""The smoke a user's machine runs on an installed pushbench wheel, away from any clone.

Run by test_wheel_standalone.py with the standalone venv's interpreter, from an empty folder,
as `python wheel_smoke.py INPUTS.json`; prints one JSON line (what it found) and exits 0, or
fails an assert. INPUTS.json: `rollout` (the lines `pushbench rollout` printed for `seed` and
`actions`), `rust_metrics` (metrics.json of `pushbench eval --policy scripted` on the smoke
panel, from the clone), `out` (where to evaluate), `unreachable` (folders no file of the run may
come from: the clone and the copy the wheel was built from).
"""

import json
import pathlib
import sys

import gymnasium
import numpy as np
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pushbench
from scripted import ScriptedPolicy
from task_layout import assert_matches_rollout


def under(path, folder):
    return pathlib.Path(path).resolve().is_relative_to(pathlib.Path(folder).resolve())


def mapped_files():
    """Every file mapped into this process (the extension, libmujoco, ...)."""
    paths = set()
    for line in pathlib.Path("/proc/self/maps").read_text().splitlines():
        parts = line.split(maxsplit=5)
        if len(parts) == 6 and parts[5].startswith("/"):
            paths.add(parts[5].removesuffix(" (deleted)"))
    return paths


def main():
    inputs = json.loads(pathlib.Path(sys.argv[1]).read_text())
    unreachable = [pathlib.Path(p) for p in inputs["unreachable"]]
    prefix = pathlib.Path(sys.prefix)
    package = pathlib.Path(pushbench.__file__).resolve().parent
    assert under(package, prefix), f"pushbench imported from {package}, not from the venv {prefix}"
    data = pathlib.Path(pushbench._native.data_dir())
    assert under(data, package), f"the package data {data} is not inside the package {package}"

    # Gymnasium's registration, and both checkers on the env it makes.
    env = gymnasium.make("pushbench/Push-v1")
    gymnasium_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(pushbench.PushEnv(), warn=True)
    vec = gymnasium.make_vec("pushbench/Push-v1", num_envs=2)
    vec.reset(seed=0)
    vec.step(np.array([1, 2]))

    # The rollout `pushbench rollout` printed in the clone, bit for bit.
    assert_matches_rollout(pushbench.PushEnv(), inputs["seed"], inputs["actions"], inputs["rollout"])

    # The smoke panel by name: the same metrics, scene hash and panel hash as the clone's binary.
    out = pathlib.Path(inputs["out"])
    metrics = pushbench.evaluate(ScriptedPolicy(), name="scripted", panel="smoke", out=out)
    rust = dict(inputs["rust_metrics"])
    provenance, rust_provenance = metrics.pop("provenance"), rust.pop("provenance")
    assert metrics["panel_hash"] == rust["panel_hash"]
    assert provenance["scene_sha256"] == rust_provenance["scene_sha256"]
    assert metrics == rust, "the wheel's smoke-panel metrics differ from the clone's binary"
    assert provenance["task"] == "push-v1"
    for field in ("scene", "panel_path"):
        assert under(provenance[field], data), f"provenance {field} = {provenance[field]}, not the package's data"

    loaded = mapped_files()
    mujoco = sorted(p for p in loaded if "libmujoco" in p)
    assert mujoco and all(under(p, prefix / "lib") for p in mujoco), f"libmujoco loaded from {mujoco}"
    modules = {getattr(m, "__file__", None) for m in list(sys.modules.values())} - {None}
    for folder in unreachable:
        reached = sorted(p for p in loaded | modules if under(p, folder))
        assert not reached, f"the run reached {folder}: {reached}"

    print(json.dumps({
        "package": str(package),
        "data": str(data),
        "libmujoco": mujoco,
        "scene": provenance["scene"],
        "panel_path": provenance["panel_path"],
        "scene_sha256": provenance["scene_sha256"],
        "panel_hash": metrics["panel_hash"],
        "mujoco_version": pushbench._native.mujoco_version(),
    }))


if __name__ == "__main__":
    main()
