"""CleanRL-style DQN in one file, on pushbench's native vector env.

    .venv/bin/python examples/cleanrl_dqn.py --num-envs 4 --total-timesteps 200000 --seed 0

The vector env (`gymnasium.make_vec("pushbench/Push-v1", num_envs=N)`) steps its N envs in
Rust on a thread pool and autoresets in the same step (`AutoresetMode.SAME_STEP`): when env i's
episode ends, `next_obs[i]` already belongs to the next episode and the true final observation
is `infos["final_obs"][i]`. The replay buffer stores that final observation as the transition's
next state, and `dones` is `terminated` only: a time-limit truncation still bootstraps,
a success or a lost object does not.

Hyperparameters follow configs/dqn.toml (γ 0.95, lr 2.5e-4, [256, 256], batch 256, buffer
100k, hard target every 1000 env steps, ε 1 → 0.05 over 20%, train every 4 steps, learning
from 1000 steps, the config's input scaling).
"""

import argparse
import pathlib
import random
import time
import tomllib

import gymnasium
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

import pushbench  # noqa: F401  (registers pushbench/Push-v1)

REPO = pathlib.Path(__file__).resolve().parents[1]


def parse_args():
    p = argparse.ArgumentParser()
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--num-threads", type=int, default=None)
    p.add_argument("--total-timesteps", type=int, default=200_000)
    p.add_argument("--config", type=pathlib.Path, default=REPO / "configs" / "dqn.toml")
    return p.parse_args()


class QNetwork(nn.Module):
    def __init__(self, obs_dim, n_actions, hidden, obs_scale):
        super().__init__()
        self.register_buffer("obs_scale", torch.as_tensor(obs_scale, dtype=torch.float32))
        layers, width = [], obs_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.net = nn.Sequential(*layers, nn.Linear(width, n_actions))

    def forward(self, x):
        return self.net(x * self.obs_scale)


def linear_schedule(start_e, end_e, duration, t):
    return max(end_e, start_e + (end_e - start_e) * t / duration)


def main():
    args = parse_args()
    cfg = tomllib.loads(args.config.read_text())
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)

    envs = gymnasium.make_vec("pushbench/Push-v1", num_envs=args.num_envs, num_threads=args.num_threads)
    assert envs.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    obs_dim = envs.single_observation_space.shape[0]
    n_actions = envs.single_action_space.n
    scale = cfg.get("obs_scale") or [1.0] * obs_dim
    q_network = QNetwork(obs_dim, n_actions, cfg["hidden"], scale)
    optimizer = torch.optim.Adam(q_network.parameters(), lr=cfg["lr"], eps=cfg.get("adam_eps", 1e-8))
    target_network = QNetwork(obs_dim, n_actions, cfg["hidden"], scale)
    target_network.load_state_dict(q_network.state_dict())

    capacity = cfg["replay"]["capacity"]
    rb_obs = np.zeros((capacity, obs_dim), np.float32)
    rb_next = np.zeros((capacity, obs_dim), np.float32)
    rb_act = np.zeros(capacity, np.int64)
    rb_rew = np.zeros(capacity, np.float32)
    rb_done = np.zeros(capacity, np.float32)
    rb_pos, rb_full = 0, False

    gamma, batch = cfg["gamma"], cfg["batch_size"]
    eps = cfg["exploration"]
    period = cfg["target"].get("period", 1000)
    start_time = time.time()
    obs, _ = envs.reset(seed=args.seed)
    episodes, successes, returns = 0, 0, np.zeros(args.num_envs)
    steps_per_iter = args.num_envs
    for global_step in range(0, args.total_timesteps, steps_per_iter):
        epsilon = linear_schedule(eps["start"], eps["end"], eps["fraction"] * args.total_timesteps, global_step)
        if random.random() < epsilon:
            actions = envs.action_space.sample()
        else:
            with torch.no_grad():
                actions = q_network(torch.as_tensor(obs)).argmax(dim=1).numpy()
        next_obs, rewards, terminations, truncations, infos = envs.step(actions)
        returns += rewards

        # The true next state: a finished env's next_obs is already the next episode's first.
        real_next_obs = next_obs.copy()
        if "final_obs" in infos:
            for i in np.flatnonzero(infos["_final_obs"]):
                real_next_obs[i] = infos["final_obs"][i]
                episodes += 1
                successes += bool(infos["final_info"]["is_success"][i])
                if episodes % 50 == 0:
                    print(f"step {global_step}: episode {episodes}, return {returns[i]:.3f}, "
                          f"success rate so far {successes / episodes:.2f}, SPS {int(global_step / (time.time() - start_time))}")
                returns[i] = 0.0
        idx = (rb_pos + np.arange(args.num_envs)) % capacity
        rb_obs[idx], rb_next[idx], rb_act[idx], rb_rew[idx] = obs, real_next_obs, actions, rewards
        rb_done[idx] = terminations  # truncation bootstraps: only a terminal state stops it
        rb_full |= rb_pos + args.num_envs >= capacity
        rb_pos = (rb_pos + args.num_envs) % capacity
        obs = next_obs

        if global_step > cfg["learning_starts"] and global_step % cfg["train_freq"] < steps_per_iter:
            size = capacity if rb_full else rb_pos
            b = np.random.randint(0, size, batch)
            with torch.no_grad():
                target_max = target_network(torch.as_tensor(rb_next[b])).max(dim=1).values
                td_target = torch.as_tensor(rb_rew[b]) + gamma * target_max * (1 - torch.as_tensor(rb_done[b]))
            old_val = q_network(torch.as_tensor(rb_obs[b])).gather(1, torch.as_tensor(rb_act[b])[:, None]).squeeze(1)
            loss = F.smooth_l1_loss(old_val, td_target)
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(q_network.parameters(), cfg.get("max_grad_norm", 10.0))
            optimizer.step()
        if global_step % period < steps_per_iter:
            target_network.load_state_dict(q_network.state_dict())
    envs.close()
    print(f"done: {episodes} episodes, success rate {successes / max(episodes, 1):.2f}")


if __name__ == "__main__":
    main()
