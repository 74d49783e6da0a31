"""SB3 TD3 or SAC on pushbench/Push-v1's continuous `planar-box` with the hyperparameters of
configs/td3.toml or configs/sac.toml, scored on a panel.

    .venv/bin/python examples/sb3_continuous.py --algo td3 --seed 0 --train-freq 4 --out sweeps/out/sb3-td3/seed-0

OUT becomes a run directory that `pushbench report` reads like one of its own (run.json with
action set planar-box, config.toml with the SB3 arguments as mapped, metrics.jsonl with the
learning curve, model.zip) and OUT/eval the panel evaluation (`pushbench.evaluate(...,
action_set="planar-box")` with the model's critic values: the same metrics.{json,md,csv},
status.json and audit.mcap as `pushbench eval`). scripts/sb3_continuous_rows.sh runs the
published seeds 0–4 of both, with `--train-freq 4` (the published table's value, for pushbench's
own TD3/SAC rows and these alike; the configs say 1).

The learning curve is what `pushbench train` records: every `--eval-every` env steps (and at
the end) greedy success on the tuning panel's nominal seeds (panels/tune.toml, 2000..2049),
never on the published panel's seeds, played by the same evaluator with the deterministic
action (TD3: the actor μ(s); SAC: its mean action tanh(μ(s)), as `predict(deterministic=True)`).

What the evaluation's values are. The policy handed to `pushbench.evaluate` returns the
deterministic action a = π(s) and each *online* critic's Q_i(s, a) (`model.critic`; two with
twin critics). So `critic_q`/`online_q` of step t are Q_i(s_t, a_t) of the action taken, and B,
which the batched evaluator takes from the next round, is

    B(s') = min_i Q_i(s', π(s'))     (online critics, deterministic next action)

(`bootstrap_source` "policy"). That is not the target either learner trained against: TD3's is
min_i Q'_i(s', clip(μ'(s') + clipped noise)) of the *target* critics at the smoothed *target*
actor's action; SAC's is min_i Q'_i(s', ã) − α·log π(ã|s') at a sampled ã. The TD errors are
therefore the online critics' one-step consistency along the greedy trajectory, and the value
bias compares Q_1(s_t, a_t) with the discounted return actually obtained — the same definition
as for pushbench's own TD3/SAC rows, whose B is their learner's target (see their
bootstrap_source).

Every key of the config is mapped to its SB3 argument below (the config stays the one home of
the numbers); a key SB3 cannot express (different actor and critic learning rates, n-step
beyond SB3's, a finite gradient clip) is refused rather than silently dropped. One difference
cannot be mapped and is recorded in config.toml instead: SB3's SAC hard-clamps log σ to
[−20, 2], where configs/sac.toml squashes it smoothly into [log_std_min, log_std_max]. The
config's fixed input scaling (`obs_scale`) becomes examples/sb3_dqn.py's `ScaleObservation`.
"""

import argparse
import math
import pathlib
import sys
import tempfile
import time
import tomllib

import gymnasium
import numpy as np

import pushbench  # noqa: F401  (registers pushbench/Push-v1)

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from sb3_dqn import ScaleObservation, toml_text  # noqa: E402  (the DQN example's, one home)

REPO = pathlib.Path(__file__).resolve().parents[1]
ALGORITHMS = ("td3", "sac")


def sb3_arguments(config: dict, train_freq: int | None = None) -> dict:
    """TD3(...) or SAC(...) keyword arguments for a configs/td3.toml or configs/sac.toml, key
    by key (`train_freq` overrides the config's). The TD3 action noise is returned as its σ
    (`exploration_noise`): the caller builds the noise object for the env's action shape."""
    algorithm = config["algorithm"]

    def refuse(key, value, why):
        raise SystemExit(f"configs: `{key}` = {value!r} has no SB3 {algorithm.upper()} equivalent ({why})")

    if algorithm not in ALGORITHMS:
        refuse("algorithm", algorithm, "this example runs td3 and sac; SB3 has DDPG, but pushbench's configs/ddpg.toml is not mapped")
    if config["actor_lr"] != config["critic_lr"]:
        refuse("critic_lr", config["critic_lr"], f"SB3 uses one learning rate for the actor and the critics (actor_lr = {config['actor_lr']})")
    if math.isfinite(config.get("max_grad_norm", math.inf)):
        refuse("max_grad_norm", config["max_grad_norm"], "SB3's TD3/SAC do not clip gradients")
    if not config.get("replay", {}).get("enabled", True):
        refuse("replay.enabled", False, "SB3's off-policy learners always sample a replay buffer")
    common = dict(
        gamma=config["gamma"],                                           # gamma
        learning_rate=config["actor_lr"],                                # actor_lr = critic_lr
        batch_size=config["batch_size"],                                 # batch_size
        buffer_size=config.get("replay", {}).get("capacity", 100_000),   # replay.capacity
        learning_starts=config["learning_starts"],                       # learning_starts (uniform in the box, as SB3's)
        train_freq=config["train_freq"] if train_freq is None else train_freq,  # train_freq (--train-freq)
        gradient_steps=config.get("gradient_steps", 1),                  # gradient_steps
        n_steps=config.get("n_step", 1),                                 # n_step
        tau=config["tau"],                                               # tau
    )
    net_arch = dict(pi=list(config["actor_hidden"]), qf=list(config["critic_hidden"]))  # actor_hidden, critic_hidden
    optimizer_kwargs = dict(eps=config.get("adam_eps", 1e-8))                            # adam_eps
    if algorithm == "td3":
        td3 = config.get("td3", {})
        twin = td3.get("twin_critics", True)
        smoothing = td3.get("target_smoothing", True)
        return common | dict(
            exploration_noise=td3.get("exploration_noise", 0.1),              # td3.exploration_noise
            policy_delay=td3.get("policy_delay", 2),                          # td3.policy_delay
            target_policy_noise=td3.get("target_noise", 0.2) if smoothing else 0.0,  # td3.target_smoothing, target_noise
            target_noise_clip=td3.get("target_noise_clip", 0.5),              # td3.target_noise_clip
            policy_kwargs=dict(net_arch=net_arch, n_critics=2 if twin else 1,  # td3.twin_critics
                               optimizer_kwargs=optimizer_kwargs),
        )
    sac = config.get("sac", {})
    if sac.get("learn_alpha", True) and sac.get("alpha_lr", config["actor_lr"]) != config["actor_lr"]:
        refuse("sac.alpha_lr", sac["alpha_lr"], "SB3 learns log α at the actor's learning rate")
    alpha = sac.get("alpha", 1.0)
    target_entropy = sac.get("target_entropy")
    return common | dict(
        ent_coef=f"auto_{alpha}" if sac.get("learn_alpha", True) else alpha,  # sac.learn_alpha, sac.alpha
        target_entropy="auto" if target_entropy is None else float(target_entropy),  # sac.target_entropy (auto: −2)
        target_update_interval=1,                                             # every gradient step, as the config's
        policy_kwargs=dict(net_arch=net_arch, n_critics=2 if sac.get("twin_critics", True) else 1,  # sac.twin_critics
                           optimizer_kwargs=optimizer_kwargs),
    )


def build_model(algorithm: str, env: gymnasium.Env, arguments: dict, seed: int):
    """The SB3 model for `arguments` (sb3_arguments), TD3's Gaussian collecting noise built for
    the env's action shape."""
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.noise import NormalActionNoise

    arguments = dict(arguments)
    if algorithm == "td3":
        sigma = arguments.pop("exploration_noise")
        dim = env.action_space.shape[0]
        arguments["action_noise"] = NormalActionNoise(np.zeros(dim), np.full(dim, sigma))
        return TD3("MlpPolicy", env, seed=seed, verbose=0, **arguments)
    return SAC("MlpPolicy", env, seed=seed, verbose=0, **arguments)


def recorded_config(config: dict, arguments: dict, steps: int, source: pathlib.Path, eval_every: int) -> str:
    """config.toml of the run: the TD3/SAC(...) arguments exactly as passed, the input scaling,
    where they came from, and what could not be mapped."""
    recorded = {k: v for k, v in arguments.items() if k != "policy_kwargs"}
    kwargs = arguments["policy_kwargs"]
    extra = {}
    if config["algorithm"] == "sac":
        sac = config.get("sac", {})
        extra["log_std_bounds"] = (
            f"SB3 hard-clamps log std to [-20, 2]; {source} squashes it smoothly into "
            f"[{sac.get('log_std_min', -5.0)}, {sac.get('log_std_max', 2.0)}] (not mapped)"
        )
    return toml_text({
        "trainer": f"stable-baselines3 {config['algorithm'].upper()}",
        "policy": "MlpPolicy",
        "config_source": str(source),
        "total_timesteps": steps,
        "eval_every": eval_every,
        "action_set": "planar-box",
        **recorded,
        "actor_net_arch": kwargs["net_arch"]["pi"],
        "critic_net_arch": kwargs["net_arch"]["qf"],
        "n_critics": kwargs["n_critics"],
        "adam_eps": kwargs["optimizer_kwargs"]["eps"],
        "observation_wrapper": "ScaleObservation(obs_scale)" if config.get("obs_scale") else "none",
        "obs_scale": config.get("obs_scale", []),
        **extra,
    })


def critic_policy(model, scale):
    """``policy(obs, episode_ids)`` for pushbench.evaluate(action_set="planar-box"): the model's
    deterministic actions and each online critic's value of them, ``(n, 2)`` and ``(n, k)``,
    from one batched forward on the observations as the model sees them (the wrapper's scaling,
    then SB3's own preprocessing). The box is [−1, 1]², so the actor's squashed output is the
    action itself (SB3's unscaling is the identity)."""
    import torch
    from stable_baselines3 import SAC

    # SAC's actor samples unless told otherwise; TD3's is deterministic.
    act = (lambda t: model.actor(t, deterministic=True)) if isinstance(model, SAC) else model.actor

    def policy(obs, episode_ids):
        seen = obs * scale if scale is not None else obs
        with torch.no_grad():
            tensor, _ = model.policy.obs_to_tensor(seen.astype(np.float32))
            actions = act(tensor)
            q = torch.cat(model.critic(tensor, actions), dim=1)
        return actions.cpu().numpy().astype(np.float32), q.cpu().numpy().astype(np.float64)

    return policy


def tuning_success(model, scale, name: str, batch: int) -> float:
    """Greedy success on the tuning panel (panels/tune.toml: nominal, seeds 2000..2049), played
    by pushbench's evaluator into a scratch directory."""
    with tempfile.TemporaryDirectory(prefix="sb3-curve-") as scratch:
        greedy = critic_policy(model, scale)
        metrics = pushbench.evaluate(lambda o, i: greedy(o, i)[0], name=f"{name} (curve)", panel="tune",
                                     out=scratch, batch_size=batch, action_set="planar-box")
    (nominal,) = metrics["conditions"]
    return nominal["success_rate"]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=ALGORITHMS, required=True)
    parser.add_argument("--config", type=pathlib.Path, help="default: configs/ALGO.toml")
    parser.add_argument("--steps", type=int, help="env steps (default: the config's total_timesteps)")
    parser.add_argument("--train-freq", type=int,
                        help="env steps between training rounds (default: the config's; the published table uses 4)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path, required=True, help="run directory (evaluation in OUT/eval)")
    parser.add_argument("--panel", default="default", help="panel name or .toml path (default: default)")
    parser.add_argument("--eval-every", type=int, default=25_000,
                        help="env steps between learning-curve points on the tuning seeds (0: only at the end)")
    parser.add_argument("--net", type=int, nargs="+",
                        help="hidden widths of actor and critics instead of the config's (a wiring check's small net)")
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch intra-op threads (default 1: two seeds run side by side on 2 cores)")
    args = parser.parse_args(argv)
    config_path = args.config or REPO / "configs" / f"{args.algo}.toml"
    config = tomllib.loads(config_path.read_text())
    if config.get("algorithm") != args.algo:
        parser.error(f"{config_path} is a {config.get('algorithm')!r} config, not {args.algo}")
    steps = config["total_timesteps"] if args.steps is None else args.steps
    if steps < 1 or args.eval_every < 0 or args.torch_threads < 1 or (args.train_freq is not None and args.train_freq < 1):
        parser.error("--steps, --train-freq and --torch-threads must be at least 1, --eval-every at least 0")
    if args.net:
        if any(w < 1 for w in args.net):
            parser.error("--net widths must be at least 1")
        config["actor_hidden"] = config["critic_hidden"] = list(args.net)

    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(args.torch_threads)
    arguments = sb3_arguments(config, args.train_freq)
    env = gymnasium.make("pushbench/Push-v1", action_set="planar-box")
    scale = None
    if config.get("obs_scale"):
        env = ScaleObservation(env, config["obs_scale"])
        scale = env.scale
    model = build_model(args.algo, env, arguments, args.seed)
    label = f"sb3 {args.algo.upper()}"

    curve: list[tuple[int, float]] = []
    curve_seconds = 0.0

    class LearningCurve(BaseCallback):
        """Every `--eval-every` env steps: greedy success on the tuning seeds."""

        def _on_step(self) -> bool:
            nonlocal curve_seconds
            if args.eval_every and self.num_timesteps % args.eval_every == 0:
                started = time.perf_counter()
                curve.append((self.num_timesteps, tuning_success(self.model, scale, label, 1024)))
                curve_seconds += time.perf_counter() - started
                print(f"step {self.num_timesteps:>7}: greedy success {curve[-1][1]:.2f} on the tuning seeds", flush=True)
            return True

    started = time.perf_counter()
    model.learn(total_timesteps=steps, callback=LearningCurve())
    train_seconds = time.perf_counter() - started - curve_seconds
    if not curve or curve[-1][0] != model.num_timesteps:
        started = time.perf_counter()
        curve.append((model.num_timesteps, tuning_success(model, scale, label, 1024)))
        curve_seconds += time.perf_counter() - started
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "model.zip")
    trainer = f"stable-baselines3 {stable_baselines3.__version__} {args.algo.upper()}"
    source = config_path.relative_to(REPO) if config_path.resolve().is_relative_to(REPO) else config_path
    pushbench.record_run(
        args.out, variant=f"sb3-{args.algo}", seed=args.seed, trainer=trainer,
        config_toml=recorded_config(config, arguments, steps, source, args.eval_every),
        curve=curve, action_set="planar-box",
    )
    print(f"trained {model.num_timesteps} steps in {train_seconds:.1f} s ({model.num_timesteps / train_seconds:.0f} "
          f"env steps/s); learning curve: {len(curve)} evaluations on the tuning seeds in {curve_seconds:.1f} s",
          flush=True)

    started = time.perf_counter()
    metrics = pushbench.evaluate(
        critic_policy(model, scale), name=f"{label}, seed {args.seed}", panel=args.panel,
        out=args.out / "eval", gamma=model.gamma, action_set="planar-box",
    )
    eval_seconds = time.perf_counter() - started
    for c in metrics["conditions"]:
        print(f"{c['condition']:<24} success {c['success_rate']:.2f}  value bias {c['value_bias']:+.3f}  "
              f"|δ| p50 {c['abs_td_error_quantiles']['p50']:.4f}")
    print(f"evaluated on panel {metrics['panel']} ({sum(c['episodes'] for c in metrics['conditions'])} episodes) "
          f"in {eval_seconds:.1f} s → {args.out / 'eval'}")


if __name__ == "__main__":
    main()
