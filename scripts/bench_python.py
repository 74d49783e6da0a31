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
   ratio (target: at least 1.6× on 2 threads; needs 2 free cores).
"""

import argparse
import time

import numpy as np

import pushbench
from pushbench import _native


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
    args = p.parse_args()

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


if __name__ == "__main__":
    main()
