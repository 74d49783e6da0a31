"""`pushbench.evaluate(..., action_set="planar-box")`: a continuous Python policy on the smoke
panel (real MuJoCo, 3 conditions × 3 seeds) through the batched Rust evaluator, its audit log
read back with the `mcap` package and recomputed here."""

import json
import tomllib

import numpy as np
import pytest
from mcap.reader import make_reader

import pushbench

GAMMA = 0.9


class LinearTwinCritics:
    """A fixed random actor and two critics of (obs, action), by elementwise products only (no
    BLAS), so a row's output is the same bytes whatever its batch. The actor is scaled past the
    box, so some actions are clipped by the env."""

    def __init__(self, seed=0, critics=2, hidden=8):
        rng = np.random.default_rng(seed)
        dim = pushbench._native.OBS_DIM
        self.actor = rng.normal(0, 1.0, (dim, 2))
        self.w = [rng.normal(0, 0.5, (dim + 2, hidden)) for _ in range(critics)]
        self.v = [rng.normal(0, 0.5, hidden) for _ in range(critics)]
        self.calls = 0

    def act(self, obs):
        x = np.asarray(obs, dtype=np.float64).reshape(-1, self.actor.shape[0])
        a = np.zeros((len(x), 2))
        for j in range(x.shape[1]):
            a = a + x[:, j : j + 1] * self.actor[j]
        return (1.5 * np.tanh(a)).astype(np.float32)

    def q(self, obs, actions):
        x = np.concatenate(
            [np.asarray(obs, dtype=np.float64).reshape(-1, self.actor.shape[0]), np.asarray(actions, np.float64)], 1
        )
        out = []
        for w, v in zip(self.w, self.v):
            h = np.zeros((len(x), w.shape[1]))
            for j in range(x.shape[1]):
                h = h + x[:, j : j + 1] * w[j]
            h = np.maximum(h, 0.0)
            out.append((h * v).sum(axis=1))
        return np.stack(out, 1)

    def __call__(self, obs, episode_ids):
        self.calls += 1
        a = self.act(obs)
        return a, self.q(obs, a)


def transitions(path):
    with open(path, "rb") as f:
        return [
            json.loads(message.data)
            for _, channel, message in make_reader(f).iter_messages()
            if channel.topic == "/transitions"
        ]


def by_episode(records):
    episodes = {}
    for r in records:
        episodes.setdefault(r["episode"], []).append(r)
    for steps in episodes.values():
        steps.sort(key=lambda r: r["step"])
    return episodes


def quantiles(values):
    levels = [0.05, 0.25, 0.5, 0.75, 0.95, 0.99]
    return dict(zip(["p05", "p25", "p50", "p75", "p95", "p99"], np.quantile(values, levels)))


def test_critic_values_give_the_continuous_record_and_metrics(repo, tmp_path):
    policy = LinearTwinCritics()
    metrics = pushbench.evaluate(
        policy, name="numpy twin critics", panel="smoke", out=tmp_path, gamma=GAMMA, action_set="planar-box"
    )
    assert metrics["action_set"] == "planar-box"
    assert metrics["gamma"] == GAMMA
    assert metrics["bootstrap_source"] == "policy"
    assert policy.calls <= 101 + 1  # one call per round for the whole batch

    # The episodes played again here with PushEnv and the same policy, one observation at a time:
    # critic_q[t] = Q_i(s_t, π(s_t)), B(s_{t+1}) = min_i Q_i(s_{t+1}, π(s_{t+1})).
    panel = tomllib.loads((repo / "panels" / "smoke.toml").read_text())
    seeds, conditions = panel["seeds"], panel["condition"]
    episodes = by_episode(transitions(tmp_path / "audit.mcap"))
    assert sorted(episodes) == list(range(len(seeds) * len(conditions)))
    env = pushbench.PushEnv(action_set="planar-box")
    clipped = 0
    for c, (condition, got) in enumerate(zip(conditions, metrics["conditions"])):
        abs_td, bias, first_q = [], [], []
        for s, seed in enumerate(seeds):
            records = episodes[c * len(seeds) + s]
            obs, _ = env.reset(seed=seed, options={"condition": condition})
            actions, qs, rewards, terminated = [], [], [], []
            while True:
                a = policy.act(obs)[0]
                qs.append(policy.q(obs[None], a[None])[0])
                obs, r, term, trunc, info = env.step(a)
                clipped += bool(info["action_clipped"])
                actions.append(a), rewards.append(r), terminated.append(term)
                if term or trunc:
                    break
            a_last = policy.act(obs)[0]
            qs.append(policy.q(obs[None], a_last[None])[0])
            actions.append(a_last)
            assert len(records) == len(rewards)
            b = [min(qs[t + 1]) for t in range(len(rewards))]
            g = b[-1] if trunc else 0.0
            returns = []
            for r in reversed(rewards):
                g = r + GAMMA * g
                returns.append(g)
            returns.reverse()
            for t, rec in enumerate(records):
                assert rec["condition"] == condition["name"] and rec["seed"] == seed
                assert rec["action"] == pytest.approx(actions[t].tolist(), abs=0)  # as returned, before the clip
                assert rec["action_id"] is None and rec["q_all"] is None
                assert rec["reward"] == pytest.approx(rewards[t], rel=1e-12, abs=1e-12)
                assert rec["critic_q"] == pytest.approx(qs[t].tolist(), rel=1e-12, abs=1e-12)
                assert rec["online_q"] == rec["critic_q"][0]
                assert rec["next_value"] == pytest.approx(b[t], rel=1e-12, abs=1e-12)
                assert rec["bootstrap_next_action"] == pytest.approx(actions[t + 1].tolist(), abs=0)
                assert rec["bootstrap_source"] == "policy" and rec["gamma"] == GAMMA
                y = rewards[t] + (0.0 if terminated[t] else GAMMA * b[t])
                assert rec["target_y"] == pytest.approx(y, rel=1e-12, abs=1e-12)
                assert rec["td_error"] == pytest.approx(y - qs[t][0], rel=1e-12, abs=1e-12)
                abs_td.append(abs(y - qs[t][0]))
                bias.append(qs[t][0] - returns[t])
                first_q.append(qs[t][0])
        assert got["condition"] == condition["name"]
        assert got["transitions"] == len(abs_td)
        assert got["action_histogram"] == {}
        assert got["abs_td_error_quantiles"] == pytest.approx(quantiles(abs_td), rel=1e-9, abs=1e-12)
        assert got["value_bias"] == pytest.approx(np.mean(bias), rel=1e-9, abs=1e-12)
        assert got["mean_max_q"] == pytest.approx(np.mean(first_q), rel=1e-9, abs=1e-12)
    assert clipped > 0  # the actor leaves the box, and the env clipped as in training


def test_one_critic_as_a_vector(tmp_path):
    policy = LinearTwinCritics(critics=1, seed=3)
    metrics = pushbench.evaluate(
        lambda obs, ids: (lambda a, q: (a, q[:, 0]))(*policy(obs, ids)),
        name="one critic", panel="smoke", out=tmp_path, gamma=GAMMA, action_set="planar-box",
    )
    assert metrics["conditions"][0]["value_bias"] is not None
    for steps in by_episode(transitions(tmp_path / "audit.mcap")).values():
        for rec, following in zip(steps, steps[1:]):
            assert len(rec["critic_q"]) == 1
            assert rec["next_value"] == following["critic_q"][0]


def test_without_values_the_value_columns_are_absent(tmp_path):
    policy = LinearTwinCritics()
    metrics = pushbench.evaluate(
        lambda obs, ids: policy.act(obs), name="actor only", panel="smoke", out=tmp_path, action_set="planar-box"
    )
    assert metrics["action_set"] == "planar-box"
    assert metrics["gamma"] is None and metrics["bootstrap_source"] is None
    for row in metrics["conditions"]:
        assert row["td_error_quantiles"] is None and row["abs_td_error_quantiles"] is None
        assert row["value_bias"] is None and row["mean_max_q"] is None
    records = transitions(tmp_path / "audit.mcap")
    assert records and all(r["critic_q"] is None and r["online_q"] is None for r in records)
    assert all(len(r["action"]) == 2 for r in records)


def status(out):
    return json.loads((out / "status.json").read_text())["state"]


def nan_at_episode_4(values):
    return lambda o, i: np.where(i[:, None] == 4, np.nan, values(len(i)))


def critics_change_on_second_call():
    calls = []

    def policy(obs, ids):
        calls.append(1)
        return np.zeros((len(ids), 2)), np.zeros((len(ids), len(calls)))

    return policy


@pytest.mark.parametrize(
    "policy, error, match",
    [
        (nan_at_episode_4(lambda n: np.zeros((n, 2), np.float32)), ValueError, r"episode 4: action component 0 is NaN"),
        (lambda o, i: (np.zeros((len(i), 2)), nan_at_episode_4(lambda n: np.zeros((n, 2)))(o, i)), ValueError,
         r"episode 4: the value of critic 0 is NaN"),
        (lambda o, i: np.zeros((len(i), 3)), ValueError, r"actions of shape \(\d+, 3\).*expected \(\d+, 2\)"),
        (lambda o, i: np.zeros(len(i), np.int64), ValueError, r"continuous action set: expected \(\d+, 2\)"),
        (lambda o, i: (np.zeros((len(i), 2)), np.zeros((len(i), 2, 1))), ValueError, r"Q-values of shape \(\d+, 2, 1\)"),
        (critics_change_on_second_call(), ValueError, r"values of 2 critics after 1"),
        (lambda o, i: np.full((len(i), 2), "a"), TypeError, r"dtype <U1"),
    ],
    ids=["nan-action", "nan-q", "action-length", "action-ids", "q-shape", "critics-change", "strings"],
)
def test_a_bad_continuous_decision_is_an_exception_naming_it(tmp_path, policy, error, match):
    with pytest.raises(error, match=match):
        pushbench.evaluate(policy, name="bad", panel="smoke", out=tmp_path, gamma=0.9, action_set="planar-box")
    assert status(tmp_path) == "interrupted"


def test_critic_values_without_gamma_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"critic values but gamma was not given"):
        pushbench.evaluate(LinearTwinCritics(), name="no gamma", panel="smoke", out=tmp_path, action_set="planar-box")
    assert status(tmp_path) == "interrupted"


def test_a_continuous_run_directory_is_recorded(tmp_path):
    run = pushbench.record_run(
        tmp_path / "run", variant="sb3-td3", seed=0, trainer="test TD3", curve=[(100, 0.0)], action_set="planar-box"
    )
    assert json.loads((run / "run.json").read_text())["action_set"] == "planar-box"
    assert status(run) == "complete"
