"""An SB3 DQN smoke run trains on pushbench/Push-v1 (a few thousand steps, MlpPolicy) and is
scored by `pushbench.evaluate` on the smoke panel with its Q-values."""

import json
import math

import gymnasium
import numpy as np
import pushbench  # noqa: F401  (registers pushbench/Push-v1)


def test_sb3_dqn_trains_a_few_thousand_steps_and_is_evaluated_with_its_q_values(tmp_path):
    import torch
    from stable_baselines3 import DQN

    torch.set_num_threads(1)
    env = gymnasium.make("pushbench/Push-v1")
    model = DQN(
        "MlpPolicy", env, learning_starts=500, train_freq=4, batch_size=64, buffer_size=5000,
        target_update_interval=500, policy_kwargs={"net_arch": [64, 64]}, seed=0, verbose=0,
    )
    before = [p.detach().clone() for p in model.q_net.parameters()]
    model.learn(total_timesteps=3000)
    assert model.num_timesteps == 3000
    assert model._n_updates > 0
    changed = any(not torch.equal(a, b) for a, b in zip(before, model.q_net.parameters()))
    assert changed, "training did not change the Q-network"

    batches = []

    def policy(obs, episode_ids):
        with torch.no_grad():
            tensor, _ = model.policy.obs_to_tensor(obs)  # the preprocessing predict() applies
            q = model.q_net(tensor).cpu().numpy().astype(np.float64)
        actions = q.argmax(axis=1)
        # One batched forward gives the actions SB3's own greedy predict() takes.
        assert np.array_equal(actions, model.predict(obs, deterministic=True)[0])
        batches.append(len(obs))
        return actions, q

    out = tmp_path / "eval"
    metrics = pushbench.evaluate(policy, name="sb3 DQN smoke, seed 0", panel="smoke", out=out, gamma=model.gamma)
    assert metrics["complete"] and metrics["gamma"] == model.gamma
    assert metrics["bootstrap_source"] == "policy"
    assert metrics["provenance"]["policy"] == "sb3 DQN smoke, seed 0"
    assert max(batches) == 9  # every episode of the panel in one batch
    for c in metrics["conditions"]:
        assert c["episodes"] == 3
        assert all(math.isfinite(v) for v in c["abs_td_error_quantiles"].values())
        assert math.isfinite(c["value_bias"]) and math.isfinite(c["mean_max_q"])
    assert json.loads((out / "status.json").read_text())["state"] == "complete"
