"""The examples run end to end (tiny budgets: they check wiring, not learning)."""

import importlib.util
import json
import os
import subprocess
import sys
import tomllib

import numpy as np
import pytest


def run(repo, *args):
    result = subprocess.run([sys.executable, *args], cwd=repo, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def test_sb3_dqn_example_trains_records_and_evaluates_a_run(repo, tmp_path):
    out = run(repo, "examples/sb3_dqn.py", "--steps", "1500", "--eval-every", "1000", "--seed", "3",
              "--panel", "smoke", "--out", str(tmp_path))
    assert "trained 1500 steps in" in out and "evaluated on panel smoke (9 episodes) in" in out
    assert (tmp_path / "model.zip").is_file()
    meta = json.loads((tmp_path / "run.json").read_text())
    assert meta["seed"] == 3 and meta["config_source"] == "sb3-dqn"
    assert meta["trainer"].startswith("stable-baselines3 ") and meta["trainer"].endswith(" DQN")
    config = tomllib.loads((tmp_path / "config.toml").read_text())
    dqn = tomllib.loads((repo / "configs" / "dqn.toml").read_text())
    assert (config["gamma"], config["learning_rate"], config["batch_size"]) == (dqn["gamma"], dqn["lr"], dqn["batch_size"])
    assert config["net_arch"] == dqn["hidden"] and config["obs_scale"] == dqn["obs_scale"]
    curve = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [p["global_step"] for p in curve] == [1000, 1500]
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert metrics["complete"] and metrics["panel"] == "smoke"
    assert metrics["gamma"] == dqn["gamma"] and metrics["bootstrap_source"] == "policy"
    assert metrics["provenance"]["policy"] == "sb3 DQN, seed 3"


def test_sb3_dqn_example_trains_and_evaluates_on_pixels(repo, tmp_path):
    """``--obs pixels``: SB3's MultiInputPolicy on stacked frames and proprioception, scored by
    pushbench's evaluator on the same pixels (needs EGL, as every image test)."""
    result = subprocess.run(
        [sys.executable, "examples/sb3_dqn.py", "--obs", "pixels", "--steps", "300", "--eval-every", "0",
         "--seed", "1", "--panel", "smoke", "--out", str(tmp_path)],
        cwd=repo, capture_output=True, text=True, timeout=300,
    )
    if result.returncode != 0 and "EGL" in result.stderr and os.environ.get("PUSHBENCH_ALLOW_NO_EGL") == "1":
        pytest.skip("no EGL (PUSHBENCH_ALLOW_NO_EGL=1)")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "evaluated on panel smoke (9 episodes) in" in result.stdout
    config = tomllib.loads((tmp_path / "config.toml").read_text())
    assert config["policy"] == "MultiInputPolicy" and config["observation"] == "pixels"
    assert config["observation_wrapper"] == "ScaleProprioception(obs_scale)"
    meta = json.loads((tmp_path / "run.json").read_text())
    assert meta["trainer"].endswith(" DQN (pixels)")
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert metrics["complete"] and metrics["bootstrap_source"] == "policy"
    assert metrics["provenance"]["observation"] == "pixels 64×64 RGB, 3 frames stacked, and proprioception"
    assert len(metrics["provenance"]["renderer"].split(" / ")) == 3


def test_a_pixel_configs_frames_and_encoder_reach_sb3(repo, tmp_path):
    """A pixel config's ``[pixels]`` frames and convolutions are SB3's too: the env renders its
    size and stack, and ``ConfigEncoder`` is its encoder layer for layer (the Rust encoder's
    parameter count and feature width), so a side-by-side run trains the same network."""
    config_path = repo / "tests/fixtures/tiny-dqn-pixels.toml"
    result = subprocess.run(
        [sys.executable, "examples/sb3_dqn.py", "--obs", "pixels", "--config", str(config_path), "--steps", "300",
         "--eval-every", "0", "--seed", "1", "--panel", "smoke", "--out", str(tmp_path)],
        cwd=repo, capture_output=True, text=True, timeout=300,
    )
    if result.returncode != 0 and "EGL" in result.stderr and os.environ.get("PUSHBENCH_ALLOW_NO_EGL") == "1":
        pytest.skip("no EGL (PUSHBENCH_ALLOW_NO_EGL=1)")
    assert result.returncode == 0, result.stderr[-3000:]
    recorded = tomllib.loads((tmp_path / "config.toml").read_text())
    assert recorded["pixels"] == {"obs_mode": "pixels", "pixel_width": 24, "pixel_height": 16, "frame_stack": 2,
                                  "encoder": "ConfigEncoder(pixels.conv)",
                                  "random_shift": "none (SB3 has no DrQ shift)"}
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert metrics["provenance"]["observation"] == "pixels 24×16 RGB, 2 frames stacked, and proprioception"

    sys.path.insert(0, str(repo / "examples"))
    import torch
    from sb3_dqn import pixel_policy_kwargs
    import gymnasium

    config = tomllib.loads(config_path.read_text())
    (layer,) = config["pixels"]["conv"]
    space = gymnasium.spaces.Dict({
        "pixels": gymnasium.spaces.Box(0, 255, (6, 16, 24), dtype=np.uint8),  # channels-first, as SB3 gives it
        "state": gymnasium.spaces.Box(-np.inf, np.inf, (9,), dtype=np.float32),
    })
    kwargs = pixel_policy_kwargs(config)
    encoder = kwargs["features_extractor_class"](space, **kwargs["features_extractor_kwargs"])
    k, f = layer["kernel"], layer["filters"]
    assert sum(p.numel() for p in encoder.parameters()) == k * k * 6 * f + f
    out_h, out_w = (16 - k) // layer["stride"] + 1, (24 - k) // layer["stride"] + 1
    assert encoder.features_dim == 9 + f * out_h * out_w
    sample = {"pixels": torch.rand(2, 6, 16, 24), "state": torch.arange(18, dtype=torch.float32).reshape(2, 9)}
    features = encoder(sample)
    assert features.shape == (2, encoder.features_dim)
    assert torch.equal(features[:, :9], sample["state"]), "the proprioception passes first, unchanged"


def test_cleanrl_dqn_example_runs_on_the_vector_env(repo):
    out = run(repo, "examples/cleanrl_dqn.py", "--total-timesteps", "1600", "--num-envs", "4")
    assert out.strip().splitlines()[-1].startswith("done: ")


def small_config(repo, tmp_path, algo):
    """configs/ALGO.toml with learning starting after 100 steps on batches of 32, so a few
    hundred steps train (every other key the config's)."""
    text = (repo / "configs" / f"{algo}.toml").read_text()
    config = tomllib.loads(text)
    assert config["learning_starts"] > 100 and config["batch_size"] > 32
    path = tmp_path / f"{algo}-small.toml"
    path.write_text(text.replace(f"learning_starts = {config['learning_starts']}", "learning_starts = 100")
                    .replace(f"batch_size = {config['batch_size']}", "batch_size = 32"))
    return path


def test_sb3_td3_example_trains_records_and_evaluates_a_continuous_run(repo, tmp_path):
    config_path = small_config(repo, tmp_path, "td3")
    run_dir = tmp_path / "run"
    out = run(repo, "examples/sb3_continuous.py", "--algo", "td3", "--config", str(config_path), "--steps", "400",
              "--eval-every", "200", "--train-freq", "4", "--net", "32", "32", "--seed", "2", "--panel", "smoke",
              "--out", str(run_dir))
    assert "trained 400 steps in" in out and "evaluated on panel smoke (9 episodes) in" in out
    assert (run_dir / "model.zip").is_file()
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["seed"] == 2 and meta["config_source"] == "sb3-td3" and meta["action_set"] == "planar-box"
    assert meta["trainer"].startswith("stable-baselines3 ") and meta["trainer"].endswith(" TD3")
    config = tomllib.loads((run_dir / "config.toml").read_text())
    td3 = tomllib.loads((repo / "configs" / "td3.toml").read_text())
    assert (config["gamma"], config["learning_rate"], config["tau"]) == (td3["gamma"], td3["actor_lr"], td3["tau"])
    assert config["buffer_size"] == td3["replay"]["capacity"] and config["obs_scale"] == td3["obs_scale"]
    assert config["policy_delay"] == td3["td3"]["policy_delay"]
    assert config["exploration_noise"] == td3["td3"]["exploration_noise"]
    assert (config["target_policy_noise"], config["target_noise_clip"]) == (td3["td3"]["target_noise"],
                                                                            td3["td3"]["target_noise_clip"])
    assert config["train_freq"] == 4 and config["n_critics"] == 2
    assert config["actor_net_arch"] == config["critic_net_arch"] == [32, 32]
    curve = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [p["global_step"] for p in curve] == [200, 400]
    metrics = json.loads((run_dir / "eval" / "metrics.json").read_text())
    assert metrics["complete"] and metrics["panel"] == "smoke" and metrics["action_set"] == "planar-box"
    assert metrics["gamma"] == td3["gamma"] and metrics["bootstrap_source"] == "policy"
    assert metrics["provenance"]["policy"] == "sb3 TD3, seed 2"
    assert all(c["value_bias"] is not None for c in metrics["conditions"])


def load_example(repo, name):
    spec = importlib.util.spec_from_file_location(name, repo / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_the_evaluated_continuous_policy_is_sb3s_own_greedy_action(repo, tmp_path, algo):
    import gymnasium
    import torch

    example = load_example(repo, "sb3_continuous")
    config = tomllib.loads(small_config(repo, tmp_path, algo).read_text())
    config["actor_hidden"] = config["critic_hidden"] = [16]
    torch.set_num_threads(1)
    env = example.ScaleObservation(gymnasium.make("pushbench/Push-v1", action_set="planar-box"), config["obs_scale"])
    model = example.build_model(algo, env, example.sb3_arguments(config), seed=0)
    before = [p.detach().clone() for p in model.actor.parameters()]
    model.learn(total_timesteps=200)
    assert any(not torch.equal(a, b) for a, b in zip(before, model.actor.parameters())), "training did not change the actor"

    obs = np.stack([env.unwrapped.reset(seed=s)[0] for s in range(5)])
    actions, q = example.critic_policy(model, env.scale)(obs.astype(np.float32), np.arange(5, dtype=np.uint64))
    greedy, _ = model.predict(obs * env.scale, deterministic=True)
    assert actions.shape == (5, 2) and actions.dtype == np.float32
    assert np.allclose(actions, greedy, atol=1e-6)
    assert q.shape == (5, 2) and np.all(np.isfinite(q))


def test_a_config_sb3_cannot_express_is_refused(repo):
    example = load_example(repo, "sb3_continuous")
    config = tomllib.loads((repo / "configs" / "td3.toml").read_text())
    with pytest.raises(SystemExit, match="one learning rate"):
        example.sb3_arguments(config | {"critic_lr": config["actor_lr"] / 2})
    with pytest.raises(SystemExit, match="do not clip gradients"):
        example.sb3_arguments(config | {"max_grad_norm": 10.0})
