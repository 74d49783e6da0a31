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
as a subprocess in the same command as its own training measurement.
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


def pushbench_env():
    """pushbench/Push-v1 as a user makes it (the scene named, so a wheel built in another
    checkout still reads this one's models/push/scene.xml)."""
    import gymnasium

    return gymnasium.make("pushbench/Push-v1", scene=str(REPO / "models" / "push" / "scene.xml"))


def pure_python_env():
    """push-v1 in pure Python on the `mujoco` bindings (scripts/push_v1_mujoco.py)."""
    sys.path.insert(0, str(REPO / "scripts"))
    from push_v1_mujoco import PushV1Mujoco

    return PushV1Mujoco()


def sb3_training_sps(config_path: pathlib.Path, measured_steps: int, threads: int, make_env=pushbench_env) -> tuple[float, int, str]:
    """SB3 DQN's env steps per second on `make_env()` over `measured_steps` steps after
    learning_starts + 500 (the window `pushbench bench agent` and `bench train` time); returns
    (SPS, the run's total steps, the SB3 version)."""
    import stable_baselines3
    import torch
    import tomllib
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    sys.path.insert(0, str(REPO / "examples"))
    from sb3_dqn import ScaleObservation, sb3_arguments

    torch.set_num_threads(threads)
    config = tomllib.loads(config_path.read_text())
    warm = config["learning_starts"] + 500
    total = warm + measured_steps
    env = make_env()
    if config.get("obs_scale"):
        env = ScaleObservation(env, config["obs_scale"])
    model = DQN("MlpPolicy", env, seed=0, verbose=0, **sb3_arguments(config))
    marks = {}

    class Clock(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps in (warm, total):
                marks[self.num_timesteps] = time.perf_counter()
            return True

    model.learn(total_timesteps=total, callback=Clock())
    return measured_steps / (marks[total] - marks[warm]), total, stable_baselines3.__version__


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
                   help="measure only SB3 DQN on both envs (back to back) and print one JSON object")
    args = p.parse_args()

    if args.json:
        rates = {}
        for name, make_env in (("pushbench/Push-v1", pushbench_env), ("push_v1_mujoco", pure_python_env)):
            rates[name], total, version = sb3_training_sps(args.config, args.sb3_steps, args.threads, make_env)
        print(json.dumps({"sb3_version": version, "torch_threads": args.threads, "measured_steps": args.sb3_steps,
                          "total_steps": total, "sps": rates}))
        return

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
        sb3, total, version = sb3_training_sps(args.config, args.sb3_steps, args.threads)
        rust_sps = rust_training_sps(args.config, total, args.threads)
        print(f"| pushbench train ({args.config.name}, `pushbench bench agent`, {args.threads} thread(s)) "
              f"| {rust_sps:.0f} env steps/s | 1.00 × |")
        print(f"| SB3 {version} DQN on pushbench/Push-v1 (same config and window, {args.threads} torch thread(s)) "
              f"| {sb3:.0f} env steps/s | {sb3 / rust_sps:.2f} × pushbench train |")
        reference, _, _ = sb3_training_sps(args.config, args.sb3_steps, args.threads, pure_python_env)
        print(f"| SB3 {version} DQN on push-v1 in pure Python (scripts/push_v1_mujoco.py, same config and window) "
              f"| {reference:.0f} env steps/s | {reference / rust_sps:.2f} × pushbench train |")


if __name__ == "__main__":
    main()
