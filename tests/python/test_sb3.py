"""An SB3 DQN smoke run trains on pushbench/Push-v1 (a few thousand steps, MlpPolicy)."""

import gymnasium
import numpy as np
import pushbench  # noqa: F401  (registers pushbench/Push-v1)


def test_sb3_dqn_trains_a_few_thousand_steps():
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
    obs, _ = env.reset(seed=1000)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))
    q = model.q_net(torch.as_tensor(obs[None])).detach().numpy()
    assert q.shape == (1, 9) and np.isfinite(q).all()
