"""SB3 DQN on pushbench/Push-v1 with the hyperparameters of configs/dqn.toml, scored on a panel.

    .venv/bin/python examples/sb3_dqn.py --seed 0 --steps 300000 --out sweeps/out/sb3-dqn/seed-0
    .venv/bin/python examples/sb3_dqn.py --obs pixels --seed 0 --steps 300000 --out sweeps/out/sb3-dqn-pixels/seed-0

``--obs pixels`` trains on ``PushEnv(obs_mode="pixels")`` (stacked 64 × 64 frames through the
actual camera, and the proprioception) with SB3's ``MultiInputPolicy``, and is evaluated on the
same pixels; ``obs_scale`` then scales the proprioception's fields only. A pixel config
(configs/dqn-pixels.toml) also sets the frames (``[pixels]`` width, height, frames) and the
encoder (``conv``: the same convolutions, each with a ReLU, as the Rust pixel DQN's, in
``ConfigEncoder``); without ``conv`` SB3's NatureCNN reads the frames. DrQ's ``random_shift``
has no SB3 equivalent: the SB3 run goes without it, and its config.toml says so.

OUT becomes a run directory that `pushbench report` reads like one of its own (run.json,
config.toml with the SB3 arguments as mapped, metrics.jsonl with the learning curve, model.zip)
and OUT/eval the panel evaluation (`pushbench.evaluate` with the model's Q-values: the same
metrics.{json,md,csv}, status.json and audit.mcap as `pushbench eval`). scripts/sb3_rows.sh
runs the published seeds 0–4.

The learning curve is what `pushbench train` records: every `--eval-every` env steps (and at
the end) greedy success on the tuning panel's nominal seeds (panels/tune.toml, 2000..2049),
never on the published panel's seeds, played by the same evaluator.

Every key of the config is mapped to its SB3 argument below (the config stays the one home of
the numbers); a key SB3 cannot express (double-Q, no target network, no replay, an MSE loss) is
refused rather than silently dropped. The config's fixed input scaling (`obs_scale`, the Rust
Q-network's non-trainable first layer) becomes the wrapper `ScaleObservation`, named in the
run's description. The ε schedule decays over `exploration.fraction` of `--steps`, as the Rust
trainer's does over `total_timesteps`.
"""

import argparse
import pathlib
import tempfile
import time
import tomllib

import gymnasium
import numpy as np

import pushbench  # noqa: F401  (registers pushbench/Push-v1)

REPO = pathlib.Path(__file__).resolve().parents[1]


class ScaleProprioception(gymnasium.ObservationWrapper):
    """Multiplies the pixel observation's ``"state"`` (the proprioception) by the
    ``obs_scale`` values of its fields; the frames pass unchanged."""

    def __init__(self, env: gymnasium.Env, scale) -> None:
        super().__init__(env)
        scale = np.asarray(scale, dtype=np.float32)
        proprio = pushbench.env.proprio_indices()
        # A state config's obs_scale has a value per state field, a pixel config's one per
        # proprioception field.
        self.scale = scale if scale.shape == (len(proprio),) else scale[proprio]
        box = env.observation_space["state"]
        spaces = dict(env.observation_space.spaces)
        spaces["state"] = gymnasium.spaces.Box(box.low * self.scale, box.high * self.scale, dtype=np.float32)
        self.observation_space = gymnasium.spaces.Dict(spaces)

    def observation(self, observation):
        return {"pixels": observation["pixels"], "state": (observation["state"] * self.scale).astype(np.float32)}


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


def pixel_env_options(config: dict) -> dict:
    """``PushEnv``'s pixel arguments for a config: its ``[pixels]`` frames, or the defaults."""
    pixels = config.get("pixels", {})
    return dict(
        obs_mode="pixels",
        pixel_width=pixels.get("width", 64),    # pixels.width
        pixel_height=pixels.get("height", 64),  # pixels.height
        frame_stack=pixels.get("frames", 3),    # pixels.frames
    )


def pixel_policy_kwargs(config: dict) -> dict:
    """The ``policy_kwargs`` a pixel config adds: its convolutions as the features extractor
    (``ConfigEncoder``), or nothing (SB3's NatureCNN) when it names none."""
    conv = config.get("pixels", {}).get("conv")
    if not conv:
        return {}
    return dict(features_extractor_class=config_encoder_class(), features_extractor_kwargs=dict(conv=conv))


def config_encoder_class():
    """``ConfigEncoder``: the Rust pixel DQN's encoder in torch, for SB3's ``MultiInputPolicy``.
    SB3 gives it the frames channels-first and scaled to [0, 1] (its ``VecTransposeImage`` and
    image normalisation), as the Rust encoder scales bytes by 1/255; each convolution (no
    padding) is followed by a ReLU, the output flattened and joined by the proprioception."""
    import torch
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    class ConfigEncoder(BaseFeaturesExtractor):
        def __init__(self, observation_space, conv):
            channels, height, width = observation_space["pixels"].shape
            layers = []
            for layer in conv:
                layers += [torch.nn.Conv2d(channels, layer["filters"], layer["kernel"], layer["stride"]),
                           torch.nn.ReLU()]
                channels = layer["filters"]
                height = (height - layer["kernel"]) // layer["stride"] + 1
                width = (width - layer["kernel"]) // layer["stride"] + 1
            state = observation_space["state"].shape[0]
            super().__init__(observation_space, features_dim=channels * height * width + state)
            self.conv = torch.nn.Sequential(*layers, torch.nn.Flatten())

        def forward(self, observations):
            return torch.cat([observations["state"], self.conv(observations["pixels"])], dim=1)

    return ConfigEncoder


def toml_text(values: dict) -> str:
    """A flat TOML document (scalars, lists, one level of tables) for config.toml."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        raise TypeError(f"config.toml: cannot write {v!r}")

    tables = {k: v for k, v in values.items() if isinstance(v, dict)}
    lines = [f"{k} = {value(v)}" for k, v in values.items() if k not in tables]
    for name, table in tables.items():
        lines += ["", f"[{name}]"] + [f"{k} = {value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def recorded_config(
    config: dict, arguments: dict, steps: int, source: pathlib.Path, eval_every: int, obs: str = "state"
) -> str:
    """config.toml of the run: the DQN(...) arguments exactly as passed (the lr schedule as its
    two ends), the input scaling and where they came from."""
    recorded = {k: v for k, v in arguments.items() if k not in ("learning_rate", "policy_kwargs")}
    recorded["learning_rate"] = config["lr"]
    if config.get("lr_end") is not None:
        recorded["learning_rate_end"] = config["lr_end"]  # linear over the run
    return toml_text({
        "trainer": "stable-baselines3 DQN",
        "policy": "MlpPolicy" if obs == "state" else "MultiInputPolicy",
        "observation": obs,
        "config_source": str(source),
        "total_timesteps": steps,
        "eval_every": eval_every,
        **recorded,
        "net_arch": arguments["policy_kwargs"]["net_arch"],
        "adam_eps": arguments["policy_kwargs"]["optimizer_kwargs"]["eps"],
        "observation_wrapper": ("ScaleObservation(obs_scale)" if obs == "state" else "ScaleProprioception(obs_scale)")
        if config.get("obs_scale") else "none",
        "obs_scale": config.get("obs_scale", []),
        **({} if obs == "state" else {
            "pixels": pixel_env_options(config) | {
                "encoder": "ConfigEncoder(pixels.conv)" if config.get("pixels", {}).get("conv") else "NatureCNN",
                "random_shift": "none (SB3 has no DrQ shift)",
            },
        }),
    })


def q_policy(model, scale):
    """``policy(obs, episode_ids)`` for pushbench.evaluate: the model's greedy actions and
    Q-values from one batched forward of ``model.q_net`` on the observations as the model sees
    them (the wrapper's scaling, then SB3's own preprocessing). A pixel observation is a dict:
    its proprioception is scaled, its frames pass."""
    import torch

    def policy(obs, episode_ids):
        if isinstance(obs, dict):
            state = obs["state"] * scale if scale is not None else obs["state"]
            seen = {"pixels": obs["pixels"], "state": state.astype(np.float32)}
        else:
            seen = (obs * scale if scale is not None else obs).astype(np.float32)
        with torch.no_grad():
            tensor, _ = model.policy.obs_to_tensor(seen)
            q = model.q_net(tensor).cpu().numpy().astype(np.float64)
        return q.argmax(axis=1), q

    return policy


def observation_options(config: dict, obs: str) -> dict:
    """``pushbench.evaluate``'s observation arguments for the run: the state, or the config's
    frames."""
    return {"obs_mode": "state"} if obs == "state" else pixel_env_options(config)


def tuning_success(model, scale, batch: int, observation: dict) -> float:
    """Greedy success on the tuning panel (panels/tune.toml: nominal, seeds 2000..2049), played
    by pushbench's evaluator into a scratch directory."""
    with tempfile.TemporaryDirectory(prefix="sb3-curve-") as scratch:
        greedy = q_policy(model, scale)
        metrics = pushbench.evaluate(lambda o, i: greedy(o, i)[0], name="sb3 DQN (curve)", panel="tune",
                                     out=scratch, batch_size=batch, **observation)
    (nominal,) = metrics["conditions"]
    return nominal["success_rate"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=pathlib.Path, default=REPO / "configs" / "dqn.toml")
    parser.add_argument("--steps", type=int, default=300_000, help="env steps (default: 300000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path, required=True, help="run directory (evaluation in OUT/eval)")
    parser.add_argument("--panel", default="default", help="panel name or .toml path (default: default)")
    parser.add_argument("--eval-every", type=int, default=25_000,
                        help="env steps between learning-curve points on the tuning seeds (0: only at the end)")
    parser.add_argument("--obs", choices=["state", "pixels"], default="state",
                        help="the 21-value state (MlpPolicy) or stacked camera frames + proprioception (MultiInputPolicy)")
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch intra-op threads (default 1: two seeds run side by side on 2 cores)")
    args = parser.parse_args()
    if args.steps < 1 or args.eval_every < 0 or args.torch_threads < 1:
        parser.error("--steps and --torch-threads must be at least 1, --eval-every at least 0")

    import stable_baselines3
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(args.torch_threads)
    config = tomllib.loads(args.config.read_text())
    arguments = sb3_arguments(config)
    if args.obs == "pixels":
        arguments["policy_kwargs"] |= pixel_policy_kwargs(config)
    observation = observation_options(config, args.obs)
    env = gymnasium.make("pushbench/Push-v1", **observation)
    scale = None
    if config.get("obs_scale"):
        env = (ScaleObservation if args.obs == "state" else ScaleProprioception)(env, config["obs_scale"])
        scale = env.scale
    policy_kind = "MlpPolicy" if args.obs == "state" else "MultiInputPolicy"
    model = DQN(policy_kind, env, seed=args.seed, verbose=0, **arguments)

    curve: list[tuple[int, float]] = []
    curve_seconds = 0.0

    class LearningCurve(BaseCallback):
        """Every `--eval-every` env steps: greedy success on the tuning seeds."""

        def _on_step(self) -> bool:
            nonlocal curve_seconds
            if args.eval_every and self.num_timesteps % args.eval_every == 0:
                started = time.perf_counter()
                curve.append((self.num_timesteps, tuning_success(self.model, scale, 1024, observation)))
                curve_seconds += time.perf_counter() - started
                print(f"step {self.num_timesteps:>7}: greedy success {curve[-1][1]:.2f} on the tuning seeds", flush=True)
            return True

    started = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=LearningCurve())
    train_seconds = time.perf_counter() - started - curve_seconds
    if not curve or curve[-1][0] != model.num_timesteps:
        started = time.perf_counter()
        curve.append((model.num_timesteps, tuning_success(model, scale, 1024, observation)))
        curve_seconds += time.perf_counter() - started
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "model.zip")
    trainer = f"stable-baselines3 {stable_baselines3.__version__} DQN" + (" (pixels)" if args.obs == "pixels" else "")
    source = args.config.relative_to(REPO) if args.config.is_relative_to(REPO) else args.config
    pushbench.record_run(
        args.out, variant="sb3-dqn" if args.obs == "state" else "sb3-dqn-pixels", seed=args.seed, trainer=trainer,
        config_toml=recorded_config(config, arguments, args.steps, source, args.eval_every, args.obs),
        curve=curve,
    )
    print(f"trained {model.num_timesteps} steps in {train_seconds:.1f} s ({model.num_timesteps / train_seconds:.0f} "
          f"env steps/s); learning curve: {len(curve)} evaluations on the tuning seeds in {curve_seconds:.1f} s",
          flush=True)

    started = time.perf_counter()
    metrics = pushbench.evaluate(
        q_policy(model, scale), name=f"sb3 DQN{' (pixels)' if args.obs == 'pixels' else ''}, seed {args.seed}",
        panel=args.panel, out=args.out / "eval", gamma=model.gamma, **observation,
    )
    eval_seconds = time.perf_counter() - started
    for c in metrics["conditions"]:
        print(f"{c['condition']:<24} success {c['success_rate']:.2f}  value bias {c['value_bias']:+.3f}  "
              f"|δ| p50 {c['abs_td_error_quantiles']['p50']:.4f}")
    print(f"evaluated on panel {metrics['panel']} ({sum(c['episodes'] for c in metrics['conditions'])} episodes) "
          f"in {eval_seconds:.1f} s → {args.out / 'eval'}")


if __name__ == "__main__":
    main()
