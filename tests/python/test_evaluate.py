"""`pushbench.evaluate`: a Python policy on a panel through the Rust driver of `pushbench eval`
(real MuJoCo, the smoke panel: 3 conditions × 3 seeds)."""

import json
import subprocess
import tomllib

import numpy as np
import pytest

import pushbench
from scripted import ScriptedPolicy


def read_json(path):
    return json.loads(path.read_text())


def smoke_conditions(repo):
    panel = tomllib.loads((repo / "panels" / "smoke.toml").read_text())
    return panel["seeds"], panel["condition"]


def test_scripted_policy_in_python_gives_the_binarys_metrics(repo, pushbench_bin, tmp_path):
    rust_dir, py_dir = tmp_path / "rust", tmp_path / "py"
    subprocess.run(
        [pushbench_bin, "eval", "--policy", "scripted", "--panel", "panels/smoke.toml", "--out", rust_dir],
        cwd=repo, check=True, capture_output=True,
    )
    returned = pushbench.evaluate(ScriptedPolicy(), name="scripted", panel="smoke", out=py_dir)

    rust, py = read_json(rust_dir / "metrics.json"), read_json(py_dir / "metrics.json")
    assert returned == py
    rust_provenance, py_provenance = rust.pop("provenance"), py.pop("provenance")
    assert py == rust  # every metric, every condition, the policy name, the panel hash
    assert py_provenance["policy"] == "scripted"
    assert py_provenance["pushbench_python"] == pushbench.__version__
    assert py_provenance["scene_sha256"] == rust_provenance["scene_sha256"]
    assert py_provenance["task"] == rust_provenance["task"] == "push-v1"
    assert py_provenance["panel_path"].endswith("panels/smoke.toml")
    assert read_json(py_dir / "status.json")["state"] == "complete"
    # The same table and the same audit log, checked by the binary's own verifier.
    assert (py_dir / "metrics.csv").read_text() == (rust_dir / "metrics.csv").read_text()
    verify = subprocess.run([pushbench_bin, "audit", py_dir / "audit.mcap", "--verify"], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stdout + verify.stderr


def test_batch_size_and_threads_change_nothing(tmp_path):
    a = pushbench.evaluate(ScriptedPolicy(), name="scripted", panel="smoke", out=tmp_path / "a", batch_size=1024)
    b = pushbench.evaluate(
        ScriptedPolicy(), name="scripted", panel="smoke", out=tmp_path / "b", batch_size=2, threads=1
    )
    assert a["conditions"] == b["conditions"]


class LinearReluQ:
    """A fixed random Q-function, relu(obs·W1 + b1)·W2, computed by elementwise products only
    (no BLAS, no transcendental functions), so a row's Q is the same bytes whatever its batch."""

    def __init__(self, n_actions=9, hidden=16, seed=0):
        rng = np.random.default_rng(seed)
        self.w1 = rng.normal(0, 0.5, (pushbench._native.OBS_DIM, hidden))
        self.b1 = rng.normal(0, 0.1, hidden)
        self.w2 = rng.normal(0, 0.5, (hidden, n_actions))
        self.calls = 0

    def q(self, obs):
        x = np.asarray(obs, dtype=np.float64).reshape(-1, self.w1.shape[0])
        h = np.tile(self.b1, (len(x), 1))
        for j in range(self.w1.shape[0]):
            h = h + x[:, j : j + 1] * self.w1[j]
        h = np.maximum(h, 0.0)
        q = np.zeros((len(x), self.w2.shape[1]))
        for k in range(self.w2.shape[0]):
            q = q + h[:, k : k + 1] * self.w2[k]
        return q

    def __call__(self, obs, episode_ids):
        self.calls += 1
        q = self.q(obs)
        return q.argmax(axis=1), q


def test_q_values_give_td_quantiles_and_value_bias_as_defined(repo, tmp_path):
    gamma = 0.9
    net = LinearReluQ()
    metrics = pushbench.evaluate(net, name="numpy Q", panel="smoke", out=tmp_path / "q", gamma=gamma)
    assert metrics["gamma"] == gamma
    assert metrics["bootstrap_source"] == "policy"
    assert net.calls <= 101 + 1  # one call per round for the whole batch, not per episode

    # The definition (docs/push-v1.md), recomputed here from episodes played with PushEnv:
    # δ = r + γ(1 − terminated)·max Q(s′) − Q(s, a); bias = Q(s_t, a_t) − G_t, G bootstrapped
    # with max Q(s_T) at a truncation.
    seeds, conditions = smoke_conditions(repo)
    env = pushbench.PushEnv()
    for condition, got in zip(conditions, metrics["conditions"]):
        td, bias, max_q = [], [], []
        for seed in seeds:
            obs, _ = env.reset(seed=seed, options={"condition": condition})
            qs, actions, rewards, terminated = [], [], [], []
            while True:
                q = net.q(obs)[0]
                a = int(q.argmax())
                obs, r, term, trunc, _ = env.step(a)
                qs.append(q), actions.append(a), rewards.append(r), terminated.append(term)
                if term or trunc:
                    break
            q_next = [qs[t + 1].max() for t in range(len(qs) - 1)] + [net.q(obs)[0].max()]
            g = q_next[-1] if trunc else 0.0
            returns = []
            for r in reversed(rewards):
                g = r + gamma * g
                returns.append(g)
            returns.reverse()
            for t, a in enumerate(actions):
                y = rewards[t] + gamma * (0.0 if terminated[t] else q_next[t])
                td.append(y - qs[t][a])
                bias.append(qs[t][a] - returns[t])
                max_q.append(qs[t].max())
        levels = [0.05, 0.25, 0.5, 0.75, 0.95, 0.99]
        want_abs = dict(zip(["p05", "p25", "p50", "p75", "p95", "p99"], np.quantile(np.abs(td), levels)))
        assert got["condition"] == condition["name"]
        assert got["abs_td_error_quantiles"] == pytest.approx(want_abs, rel=1e-9, abs=1e-12)
        assert got["value_bias"] == pytest.approx(np.mean(bias), rel=1e-9, abs=1e-12)
        assert got["mean_max_q"] == pytest.approx(np.mean(max_q), rel=1e-9, abs=1e-12)
        assert got["transitions"] == len(td)


# --- bad input: each a Python exception naming the problem, the directory marked interrupted ---


def status(out):
    return read_json(out / "status.json")["state"]


def with_answer(answer):
    """A policy returning `answer(obs, ids)` on every call."""
    return lambda obs, ids: answer(obs, ids)


@pytest.mark.parametrize(
    "policy, error, match",
    [
        (with_answer(lambda o, i: np.zeros((len(i), 1), np.int64)), ValueError, r"actions of shape \(\d+, 1\).*expected \(\d+,\)"),
        (with_answer(lambda o, i: np.full(len(i), 9)), ValueError, r"episode 0: action 9 is out of range"),
        (with_answer(lambda o, i: np.full(len(i), -1)), ValueError, r"episode 0: action -1 is out of range"),
        (with_answer(lambda o, i: np.zeros(len(i), np.float32)), TypeError, r"actions of dtype float32"),
        (with_answer(lambda o, i: (np.zeros(len(i), np.int64), np.zeros((len(i), 5)))), ValueError,
         r"Q-values of shape \(\d+, 5\).*expected \(\d+, 9\)"),
        (with_answer(lambda o, i: (np.zeros(len(i), np.int64), np.where(i[:, None] == 4, np.nan, np.zeros((len(i), 9))))),
         ValueError, r"episode 4: Q-value for action 0 is NaN"),
        (with_answer(lambda o, i: (np.zeros(len(i)), np.zeros((len(i), 9)), 1)), TypeError, r"tuple of 3"),
    ],
    ids=["actions-shape", "action-9", "action-negative", "float-actions", "q-shape", "nan-q", "triple"],
)
def test_a_bad_decision_is_an_exception_naming_it(tmp_path, policy, error, match):
    with pytest.raises(error, match=match):
        pushbench.evaluate(policy, name="bad", panel="smoke", out=tmp_path, gamma=0.9)
    assert status(tmp_path) == "interrupted"


def test_q_values_without_gamma_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"returned Q-values but gamma was not given"):
        pushbench.evaluate(LinearReluQ(), name="no gamma", panel="smoke", out=tmp_path)
    assert status(tmp_path) == "interrupted"


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(panel="no-such-panel"), ValueError, r"panel 'no-such-panel'.*known panels: .*smoke"),
        (dict(panel="/nonexistent/p.toml"), ValueError, r"/nonexistent/p.toml"),
        (dict(gamma=1.5), ValueError, r"gamma must be in \[0, 1\], got 1.5"),
        (dict(batch_size=0), ValueError, r"batch_size must be at least 1, got 0"),
        (dict(threads=0), ValueError, r"threads must be at least 1, got 0"),
        (dict(action_set="planar-7"), ValueError, r"planar-7"),
        (dict(name=""), ValueError, r"name must be a non-empty string"),
        (dict(scene="/nonexistent/scene.xml"), ValueError, r"/nonexistent/scene.xml"),
    ],
    ids=["panel-name", "panel-path", "gamma", "batch", "threads", "action-set", "name", "scene"],
)
def test_bad_arguments_are_refused_naming_them(tmp_path, kwargs, error, match):
    args = dict(name="scripted", panel="smoke", out=tmp_path / "out") | kwargs
    with pytest.raises(error, match=match):
        pushbench.evaluate(ScriptedPolicy(), **args)


def test_a_policy_must_take_observations_and_episode_ids(tmp_path):
    with pytest.raises(TypeError, match=r"policy\(obs, episode_ids\)"):
        pushbench.evaluate(lambda obs: np.zeros(len(obs), np.int64), name="one arg", panel="smoke", out=tmp_path)
    with pytest.raises(TypeError, match=r"must be a callable"):
        pushbench.evaluate("scripted", name="not callable", panel="smoke", out=tmp_path)


def test_an_exception_in_the_policy_propagates(tmp_path):
    calls = []

    def policy(obs, ids):
        calls.append(len(ids))
        if len(calls) == 3:
            raise ZeroDivisionError("the policy's own bug")
        return np.zeros(len(ids), np.int64)

    with pytest.raises(ZeroDivisionError, match="the policy's own bug") as raised:
        pushbench.evaluate(policy, name="buggy", panel="smoke", out=tmp_path)
    notes = " ".join(getattr(raised.value, "__notes__", []))
    assert "episodes 0…8 (a batch of 9)" in notes and "interrupted" in notes
    assert any(frame.name == "policy" for frame in raised.traceback)  # the policy's own frame
    assert status(tmp_path) == "interrupted"
    assert len(calls) == 3


def test_keyboard_interrupt_leaves_the_directory_interrupted(tmp_path):
    calls = []

    def policy(obs, ids):
        calls.append(1)
        if len(calls) == 5:
            raise KeyboardInterrupt
        return np.zeros(len(ids), np.int64)

    with pytest.raises(KeyboardInterrupt):
        pushbench.evaluate(policy, name="ctrl-c", panel="smoke", out=tmp_path)
    assert status(tmp_path) == "interrupted"
    assert not (tmp_path / "metrics.json").exists()
    assert (tmp_path / "audit.mcap").is_file()  # finished, holding the episodes that ran


def test_a_second_pass_moves_the_first_aside(tmp_path):
    pushbench.evaluate(ScriptedPolicy(), name="scripted", panel="smoke", out=tmp_path)
    first = (tmp_path / "metrics.json").read_text()
    pushbench.evaluate(ScriptedPolicy(), name="scripted", panel="smoke", out=tmp_path)
    assert (tmp_path / "previous" / "metrics.json").read_text() == first


def test_a_real_sigint_during_the_evaluation_interrupts_it(tmp_path):
    # Sent from inside a call, the signal surfaces either in the policy or in the check the
    # evaluator makes between rounds (where the GIL is back); both end the same way.
    import os
    import signal

    calls = []

    def policy(obs, ids):
        calls.append(1)
        if len(calls) == 4:
            os.kill(os.getpid(), signal.SIGINT)
        return np.zeros(len(ids), np.int64)

    # A process started in the background by a non-interactive shell inherits SIGINT ignored,
    # and Python then installs no handler: give it the one an interactive Python has.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            pushbench.evaluate(policy, name="sigint", panel="smoke", out=tmp_path)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert status(tmp_path) == "interrupted"
    assert len(calls) in (4, 5)


PASS_FILES = ("metrics.json", "metrics.md", "metrics.csv", "audit.mcap", "status.json")


def pass_files(out):
    return {name: (out / name).read_bytes() for name in PASS_FILES}


def zeros(obs, ids):
    return np.zeros(len(ids), np.int64)


def test_an_evaluation_of_another_policy_into_the_same_directory_is_refused(tmp_path):
    pushbench.evaluate(ScriptedPolicy(), name="A", panel="smoke", out=tmp_path)
    first = pass_files(tmp_path)
    with pytest.raises(ValueError, match=r"policy: A in the directory, B in the new evaluation.*overwrite=True"):
        pushbench.evaluate(zeros, name="B", panel="smoke", out=tmp_path)
    assert pass_files(tmp_path) == first  # untouched
    # A different panel is a different evaluation too.
    with pytest.raises(ValueError, match=r"panel_hash: "):
        pushbench.evaluate(ScriptedPolicy(), name="A", panel="default", out=tmp_path)
    assert pass_files(tmp_path) == first


def test_overwrite_true_replaces_another_evaluation_keeping_the_old_files_aside(tmp_path):
    pushbench.evaluate(ScriptedPolicy(), name="A", panel="smoke", out=tmp_path)
    first = pass_files(tmp_path)
    metrics = pushbench.evaluate(zeros, name="B", panel="smoke", out=tmp_path, overwrite=True)
    assert metrics["policy"] == "B" and read_json(tmp_path / "metrics.json")["policy"] == "B"
    assert status(tmp_path) == "complete"
    assert (tmp_path / "previous" / "metrics.json").read_bytes() == first["metrics.json"]


def test_an_interrupted_re_evaluation_leaves_the_previous_complete_result_whole(tmp_path):
    pushbench.evaluate(ScriptedPolicy(), name="scripted", panel="smoke", out=tmp_path, batch_size=2)
    first = pass_files(tmp_path)
    scripted, calls = ScriptedPolicy(), []

    def interrupted(obs, ids):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return scripted(obs, ids)

    with pytest.raises(KeyboardInterrupt):
        pushbench.evaluate(interrupted, name="scripted", panel="smoke", out=tmp_path, batch_size=2)
    assert pass_files(tmp_path) == first  # not a mix of two passes
    assert status(tmp_path / ".next") == "interrupted"
    # Run again to completion: the same result (idempotent), the staged pass moved in.
    pushbench.evaluate(ScriptedPolicy(), name="scripted", panel="smoke", out=tmp_path, batch_size=2)
    assert pass_files(tmp_path)["metrics.json"] == first["metrics.json"]
    assert not (tmp_path / ".next").exists()
