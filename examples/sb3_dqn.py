"""SB3 DQN on pushbench/Push-v1 with the hyperparameters of configs/dqn.toml.

    .venv/bin/python examples/sb3_dqn.py --steps 300000 --seed 0 --out runs/sb3-dqn-seed0

Every key of the config is mapped to its SB3 argument below (the config stays the one home of
the numbers); a key SB3 cannot express (double-Q, no target network, no replay, an MSE loss) is
refused rather than silently dropped. The config's fixed input scaling (`obs_scale`, the Rust
Q-network's non-trainable first layer) becomes the wrapper `ScaleObservation`, named in the
run's description. The ε schedule decays over `exploration.fraction` of `--steps`, as the Rust
trainer's does over `total_timesteps`.
"""

import argparse
import pathlib
import tomllib

import gymnasium
import numpy as np

import pushbench  # noqa: F401  (registers pushbench/Push-v1)

REPO = pathlib.Path(__file__).resolve().parents[1]


class ScaleObservation(gymnasium.ObservationWrapper):
    """Multiplies each observation value by a fixed factor (configs/dqn.toml `obs_scale`)."""

    def __init__(self, env: gymnasium.Env, scale) -> None:
        super().__init__(env)
        self.scale = np.asarray(scale, dtype=np.float32)
        if self.scale.shape != env.observation_space.shape or not np.all(self.scale > 0):
            raise ValueError(f"obs_scale must hold {env.observation_space.shape[0]} positive values, got {scale!r}")
        box = env.observation_space
        self.observation_space = gymnasium.spaces.Box(box.low * self.scale, box.high * self.scale, dtype=np.float32)

    def observation(self, observation):
        return (observation * self.scale).astype(np.float32)


def sb3_arguments(config: dict) -> dict:
    """DQN(...) keyword arguments for a configs/dqn.toml, key by key."""
    def refuse(key, value, why):
        raise SystemExit(f"configs: `{key}` = {value!r} has no SB3 DQN equivalent ({why})")

    if config.get("double_q", False):
        refuse("double_q", True, "SB3's DQN bootstraps with the plain max")
    if config.get("loss", "huber") != "huber":
        refuse("loss", config["loss"], "SB3's DQN uses the Huber loss (smooth L1, δ = 1)")
    replay = config.get("replay", {})
    if not replay.get("enabled", True):
        refuse("replay.enabled", False, "SB3's DQN always samples a replay buffer")
    target = config.get("target", {"kind": "hard", "period": 1000})
    if target["kind"] == "hard":
        tau, target_update_interval = 1.0, target.get("period", 1000)  # both count env steps
    elif target["kind"] == "polyak":
        tau, target_update_interval = target.get("tau", 0.005), 1
    else:
        refuse("target.kind", target["kind"], "SB3's DQN always has a target network")
    lr, lr_end = config["lr"], config.get("lr_end")
    # lr_end: a linear decay over the run (SB3 schedules get the remaining progress, 1 → 0).
    learning_rate = lr if lr_end is None else (lambda remaining: lr_end + (lr - lr_end) * remaining)
    exploration = config.get("exploration", {})
    return dict(
        gamma=config["gamma"],                                        # gamma
        learning_rate=learning_rate,                                  # lr, lr_end
        batch_size=config["batch_size"],                              # batch_size
        buffer_size=replay.get("capacity", 100_000),                  # replay.capacity
        learning_starts=config["learning_starts"],                    # learning_starts
        train_freq=config["train_freq"],                              # train_freq
        gradient_steps=config.get("gradient_steps", 1),               # gradient_steps
        n_steps=config.get("n_step", 1),                              # n_step
        max_grad_norm=config.get("max_grad_norm", 10.0),              # max_grad_norm
        tau=tau,                                                      # target.kind
        target_update_interval=target_update_interval,                # target.period
        exploration_initial_eps=exploration.get("start", 1.0),        # exploration.start
        exploration_final_eps=exploration.get("end", 0.05),           # exploration.end
        exploration_fraction=exploration.get("fraction", 0.1),        # exploration.fraction
        policy_kwargs=dict(
            net_arch=list(config["hidden"]),                          # hidden
            optimizer_kwargs=dict(eps=config.get("adam_eps", 1e-8)),  # adam_eps
        ),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=pathlib.Path, default=REPO / "configs" / "dqn.toml")
    parser.add_argument("--steps", type=int, default=None, help="env steps (default: the config's total_timesteps)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path, default=None, help="save the model here (model.zip)")
    args = parser.parse_args()

    from stable_baselines3 import DQN

    config = tomllib.loads(args.config.read_text())
    steps = args.steps or config["total_timesteps"]
    env = gymnasium.make("pushbench/Push-v1")
    if config.get("obs_scale"):
        env = ScaleObservation(env, config["obs_scale"])
    model = DQN("MlpPolicy", env, seed=args.seed, verbose=1, **sb3_arguments(config))
    model.learn(total_timesteps=steps)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        model.save(args.out / "model.zip")

    # --- evaluation: pushbench.evaluate goes here --------------------------------------------
    # The panel evaluation (`pushbench.evaluate(policy, panel="default", out=DIR)`, the same Rust
    # evaluator as `pushbench eval`, called with every live episode's observations as one batch
    # and this model's Q-values) is not wired yet. Until it is, a greedy check on nominal seeds:
    successes = 0
    for seed in range(1000, 1010):
        obs, _ = env.reset(seed=seed)
        while True:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(int(action))
            if terminated or truncated:
                successes += info["is_success"]
                break
    print(f"greedy success on nominal seeds 1000..1009: {successes}/10 "
          f"(SB3 DQN, configs/{args.config.name}, ScaleObservation(obs_scale), seed {args.seed}, {steps} steps)")
    # --- end of evaluation --------------------------------------------------------------------


if __name__ == "__main__":
    main()
