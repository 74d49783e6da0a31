"""Speed of push-v1 from Python, as ratios measured in one run (no absolute claims).

    .venv/bin/python scripts/bench_python.py [--steps 20000] [--num-envs 8]

Single-env times are this thread's CPU time (`time.thread_time`: the physics runs on the calling
thread, so other processes on a shared machine do not inflate it), best of `--repeats`; the
vector env's are wall time (its speed-up is the point), best of `--repeats`: run it on a quiet
machine for the thread ratio.

Measures, in this process:
1. the Rust env step alone (`pushbench._native.bench_rust_steps`: a `task::PushEnv` stepped in
   a Rust loop), the floor;
2. the same step through `pushbench.PushEnv.step` from Python (same actions, same resets):
   the Python overhead per step is (2) − (1) (target: at most 15 µs);
3. the native vector env (`PushVecEnv`) on 1 and on 2 threads: env steps per second and their
   ratio (target: at least 1.6× on 2 threads; needs 2 free cores);
4. SB3 DQN training on `pushbench/Push-v1` with configs/dqn.toml's hyperparameters (as
   examples/sb3_dqn.py maps them, input scaling included), env steps per second over
   `--sb3-steps` steps after learning_starts + 500, next to `pushbench bench agent`'s training
   SPS (the Rust trainer, same config, same window) run by this script just before, both on
   `--threads` threads for the matrix products (torch's intra-op threads, MATMUL_NUM_THREADS):
   their ratio; and SB3 DQN the same way on scripts/push_v1_mujoco.py, push-v1 written in pure
   Python on the `mujoco` bindings (what a user without pushbench would write). Needs
   target/release/pushbench (`cargo build --release -p cli`); `--sb3-steps 0` skips it.

`--json` measures only the two SB3 rates (pushbench/Push-v1 first, then the pure-Python env,
back to back) and prints them as one JSON object: `pushbench bench train` runs this script so,
as a subprocess in the same command as its own training measurement. With a DDPG/TD3/SAC
config (`algorithm = "ddpg" | "td3" | "sac"`, configs/{ddpg,td3,sac}.toml) it times SB3's
DDPG/TD3/SAC instead, on both envs' `planar-box` (`pushbench/Push-v1` with
`action_set="planar-box"`, `PushV1Mujoco(action_set="planar-box")`), the config mapped key by
key as examples/sb3_continuous.py maps it (DDPG as TD3 with its switches off, which is SB3's
DDPG). With a pixel config (`observation = "pixels"`, configs/dqn-pixels.toml) it times SB3's
DQN with MultiInputPolicy on `pushbench/Push-v1` alone (the pure-Python env renders no frames),
on the config's frames and its encoder (examples/sb3_dqn.py's `ConfigEncoder`): `pushbench bench
pixels` runs it so. `--train-freq N` replaces the config's `train_freq` (as `pushbench bench
train --train-freq N` does for its own trainer).
"""

import argparse
import json
import os
import pathlib
import re
import subprocess
import sys
import time

import numpy as np

import pushbench
from pushbench import _native

REPO = pathlib.Path(__file__).resolve().parents[1]


def rust_training_sps(config: pathlib.Path, total_steps: int, threads: int) -> float:
    """`pushbench bench agent`'s end-to-end training SPS (steps after learning_starts + 500)."""
    binary = REPO / "target" / "release" / "pushbench"
    if not binary.is_file():
        raise SystemExit(f"{binary} not found: build it with `cargo build --release -p cli` (or pass --sb3-steps 0)")
    result = subprocess.run(
        [binary, "bench", "agent", "--config", config, "--train-steps", str(total_steps), "--iters", "50"],
        cwd=REPO, capture_output=True, text=True, env=os.environ | {"MATMUL_NUM_THREADS": str(threads)},
    )
    if result.returncode != 0:
        raise SystemExit(f"pushbench bench agent failed:\n{result.stderr[-2000:]}")
    found = re.search(r"^\| training SPS .*?\| ([0-9.]+) env steps/s \|", result.stdout, re.MULTILINE)
    if not found:
        raise SystemExit(f"no training SPS row in `pushbench bench agent`'s output:\n{result.stdout}")
    return float(found.group(1))


def pushbench_env(action_set: str = "planar-9", **options):
    """pushbench/Push-v1 as a user makes it (the scene named, so a wheel built in another
    checkout still reads this one's models/push/scene.xml); `options` are PushEnv's (the pixel
    observation's)."""
    import gymnasium

    return gymnasium.make("pushbench/Push-v1", scene=str(REPO / "models" / "push" / "scene.xml"),
                          action_set=action_set, **options)


def pure_python_env(action_set: str = "planar-9"):
    """push-v1 in pure Python on the `mujoco` bindings (scripts/push_v1_mujoco.py)."""
    sys.path.insert(0, str(REPO / "scripts"))
    from push_v1_mujoco import PushV1Mujoco

    return PushV1Mujoco(action_set=action_set)


CONTINUOUS = ("ddpg", "td3", "sac")


def sb3_continuous_model(config: dict, env, seed: int = 0):
    """SB3's model for a configs/{ddpg,td3,sac}.toml: examples/sb3_continuous.py's key-by-key
    mapping (the one home of it). DDPG is mapped as what configs/ddpg.toml says it is, TD3 with
    its three switches off (one critic, no delay, no target smoothing): SB3's `DDPG` is that
    `TD3` too. Returns (model, the algorithm's name)."""
    sys.path.insert(0, str(REPO / "examples"))
    from sb3_continuous import build_model, sb3_arguments

    algorithm = config["algorithm"]
    if algorithm == "ddpg":
        ddpg = config.get("ddpg", {})
        config = {key: value for key, value in config.items() if key != "ddpg"} | {
            "algorithm": "td3",
            "td3": {"exploration_noise": ddpg.get("exploration_noise", 0.1), "twin_critics": False,
                    "policy_delay": 1, "target_smoothing": False},
        }
    arguments = sb3_arguments(config) | {"device": "cpu"}
    return build_model(config["algorithm"], env, arguments, seed), algorithm.upper()


def load_config(config_path: pathlib.Path, train_freq: int | None = None) -> dict:
    """The agent config as a dict, `train_freq` replaced when given."""
    import tomllib

    config = tomllib.loads(config_path.read_text())
    if train_freq is not None:
        config["train_freq"] = train_freq
    return config


def sb3_training_sps(config_path: pathlib.Path, measured_steps: int, threads: int, make_env=pushbench_env,
                     train_freq: int | None = None) -> tuple[float, int, str, str]:
    """SB3's env steps per second (DQN; DDPG/TD3/SAC for such a config, on planar-box; DQN
    with MultiInputPolicy on the config's frames and encoder for a pixel config) on
    `make_env(action_set)` over `measured_steps` steps after learning_starts + 500 (the window
    `pushbench bench agent`, `bench train` and `bench pixels` time); returns (SPS, the run's
    total steps, the SB3 version, the SB3 class's name)."""
    import stable_baselines3
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    sys.path.insert(0, str(REPO / "examples"))
    from sb3_dqn import ScaleObservation, ScaleProprioception, pixel_env_options, pixel_policy_kwargs, sb3_arguments

    torch.set_num_threads(threads)
    config = load_config(config_path, train_freq)
    warm = config["learning_starts"] + 500
    total = warm + measured_steps
    continuous = config.get("algorithm", "dqn") in CONTINUOUS
    if is_pixel_config(config):
        env = make_env("planar-9", **pixel_env_options(config))
        if config.get("obs_scale"):
            env = ScaleProprioception(env, config["obs_scale"])
        arguments = sb3_arguments(config)
        arguments["policy_kwargs"] |= pixel_policy_kwargs(config)
        model, name = DQN("MultiInputPolicy", env, seed=0, verbose=0, **arguments), "DQN"
    else:
        env = make_env("planar-box" if continuous else "planar-9")
        if config.get("obs_scale"):
            env = ScaleObservation(env, config["obs_scale"])
        if continuous:
            model, name = sb3_continuous_model(config, env)
        else:
            model, name = DQN("MlpPolicy", env, seed=0, verbose=0, **sb3_arguments(config)), "DQN"
    marks = {}

    class Clock(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps in (warm, total):
                marks[self.num_timesteps] = time.perf_counter()
            return True

    model.learn(total_timesteps=total, callback=Clock())
    return measured_steps / (marks[total] - marks[warm]), total, stable_baselines3.__version__, name


def is_pixel_config(config: dict) -> bool:
    """A config whose learner observes pixels (`observation = "pixels"`)."""
    return config.get("observation", "state") == "pixels"


def python_steps(steps: int, seed: int = 0) -> float:
    env = pushbench.PushEnv()
    n = env.action_space.n
    episode = seed
    env.reset(seed=episode)
    started = time.thread_time()
    for t in range(steps):
        _, _, terminated, truncated, _ = env.step(t % n)
        if terminated or truncated:
            episode += 1
            env.reset(seed=episode)
    return time.thread_time() - started


def rust_steps(steps: int) -> float:
    started = time.thread_time()
    _native.bench_rust_steps(steps)
    return time.thread_time() - started


def vector_steps(num_envs: int, threads: int, iterations: int) -> float:
    envs = pushbench.PushVecEnv(num_envs=num_envs, num_threads=threads)
    envs.reset(seed=0)
    schedule = np.random.default_rng(0).integers(0, envs.single_action_space.n, size=(iterations, num_envs))
    started = time.perf_counter()
    for actions in schedule:
        envs.step(actions)
    return time.perf_counter() - started


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=20_000, help="single-env steps per measurement")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--sb3-steps", type=int, default=4000,
                   help="SB3 DQN training steps timed after learning_starts + 500 (0: skip the SB3 row)")
    p.add_argument("--config", type=pathlib.Path, default=REPO / "configs" / "dqn.toml")
    p.add_argument("--threads", type=int, default=1, help="threads for both trainers' matrix products")
    p.add_argument("--json", action="store_true",
                   help="measure only SB3 (DQN, or the config's DDPG/TD3/SAC on planar-box) on both envs "
                        "(back to back) and print one JSON object")
    p.add_argument("--train-freq", type=int, default=None,
                   help="replaces the config's train_freq (pushbench bench train --train-freq passes it)")
    args = p.parse_args()
    if args.train_freq is not None and args.train_freq < 1:
        p.error(f"--train-freq must be at least 1, got {args.train_freq}")

    if args.json:
        rates = {}
        envs = [("pushbench/Push-v1", pushbench_env), ("push_v1_mujoco", pure_python_env)]
        if is_pixel_config(load_config(args.config)):
            envs = envs[:1]  # the pure-Python push-v1 renders no frames
        for name, make_env in envs:
            rates[name], total, version, algorithm = sb3_training_sps(
                args.config, args.sb3_steps, args.threads, make_env, args.train_freq)
        print(json.dumps({"sb3_version": version, "algorithm": algorithm, "torch_threads": args.threads,
                          "measured_steps": args.sb3_steps, "total_steps": total,
                          "train_freq": load_config(args.config, args.train_freq)["train_freq"], "sps": rates}))
        return
    if load_config(args.config).get("algorithm", "dqn") in CONTINUOUS:
        p.error(f"{args.config} is an actor-critic config: only --json times it (pushbench bench train --config {args.config})")

    _native.bench_rust_steps(1000)  # warm-up (page faults, caches)
    rust = python = one = two = float("inf")
    iterations = max(1, args.steps // args.num_envs)
    for _ in range(args.repeats):  # interleaved, so a burst of load hits every measurement alike
        rust = min(rust, rust_steps(args.steps) / args.steps * 1e6)
        python = min(python, python_steps(args.steps) / args.steps * 1e6)
        one = min(one, vector_steps(args.num_envs, 1, iterations))
        two = min(two, vector_steps(args.num_envs, 2, iterations))
    sps1 = iterations * args.num_envs / one
    sps2 = iterations * args.num_envs / two

    print(f"| measurement ({args.steps} steps) | per step | ratio |")
    print("| --- | --- | --- |")
    print(f"| Rust env step (floor) | {rust:.1f} µs | 1.00 × |")
    print(f"| PushEnv.step from Python | {python:.1f} µs | {python / rust:.2f} × floor; overhead {python - rust:.1f} µs (target ≤ 15) |")
    print(f"| PushVecEnv, {args.num_envs} envs, 1 thread | {1e6 / sps1:.1f} µs/env step | {rust * sps1 / 1e6:.2f} × floor speed |")
    print(f"| PushVecEnv, {args.num_envs} envs, 2 threads | {1e6 / sps2:.1f} µs/env step | {sps2 / sps1:.2f} × 1 thread (target ≥ 1.6) |")

    if args.sb3_steps > 0:
        sb3, total, version, _ = sb3_training_sps(args.config, args.sb3_steps, args.threads)
        rust_sps = rust_training_sps(args.config, total, args.threads)
        print(f"| pushbench train ({args.config.name}, `pushbench bench agent`, {args.threads} thread(s)) "
              f"| {rust_sps:.0f} env steps/s | 1.00 × |")
        print(f"| SB3 {version} DQN on pushbench/Push-v1 (same config and window, {args.threads} torch thread(s)) "
              f"| {sb3:.0f} env steps/s | {sb3 / rust_sps:.2f} × pushbench train |")
        reference, _, _, _ = sb3_training_sps(args.config, args.sb3_steps, args.threads, pure_python_env)
        print(f"| SB3 {version} DQN on push-v1 in pure Python (scripts/push_v1_mujoco.py, same config and window) "
              f"| {reference:.0f} env steps/s | {reference / rust_sps:.2f} × pushbench train |")


if __name__ == "__main__":
    main()
