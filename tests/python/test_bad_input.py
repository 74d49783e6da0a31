"""Bad input is a Python exception naming what is wrong; a Rust panic is a RuntimeError."""

import numpy as np
import pushbench
import pytest


@pytest.fixture
def env():
    e = pushbench.PushEnv()
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("action", [1.5, "3", None, [1, 2], True])
def test_wrong_action_type_is_a_type_error(env, action):
    with pytest.raises(TypeError, match="action"):
        env.step(action)


@pytest.mark.parametrize("action", [9, -1, 2**40])
def test_out_of_range_action_is_a_value_error_naming_it(env, action):
    with pytest.raises(ValueError, match=str(action)):
        env.step(action)


def test_step_before_reset_is_a_runtime_error():
    with pytest.raises(RuntimeError, match="before reset"):
        pushbench.PushEnv().step(0)


def test_step_after_the_end_is_a_runtime_error(env):
    for _ in range(100):
        env.step(4)
    with pytest.raises(RuntimeError, match="time_limit"):
        env.step(4)


def test_unknown_condition_field_is_named():
    with pytest.raises(ValueError, match="frictoin_scale"):
        pushbench.PushEnv(condition={"frictoin_scale": 2.0}).reset(seed=0)
    with pytest.raises(ValueError, match="frictoin_scale"):
        pushbench.PushVecEnv(num_envs=1).reset(seed=0, options={"condition": {"frictoin_scale": 2.0}})


@pytest.mark.parametrize(
    "field,value,error",
    [
        ("friction_scale", float("nan"), ValueError),
        ("obs_noise_std", float("inf"), ValueError),
        ("object_offset", [float("nan"), 0.0], ValueError),
        ("object_mass_scale", -1.0, ValueError),
        ("friction_scale", "high", TypeError),
        ("camera_translation", [0.0, 0.0], TypeError),
    ],
)
def test_bad_condition_values_name_the_field(field, value, error):
    with pytest.raises(error, match=field):
        pushbench.PushEnv().reset(seed=0, options={"condition": {field: value}})


def test_bad_init_and_options_are_named(env):
    with pytest.raises(ValueError, match="goal"):
        env.reset(seed=0, options={"init": {"gripper": [0, -0.15, 0.025], "object_pos": [0, 0, 0.025], "object_yaw": 0.0}})
    with pytest.raises(ValueError, match="object_yaw"):
        env.reset(seed=0, options={"init": {"gripper": [0, 0, 0], "object_pos": [0, 0, 0], "object_yaw": float("nan"), "goal": [0, 0]}})
    with pytest.raises(ValueError, match="seeed"):
        env.reset(seed=0, options={"seeed": 1})
    with pytest.raises(TypeError, match="condition"):
        pushbench.PushEnv(condition="nominal")


def test_unknown_action_set_and_scene_are_value_errors(tmp_path):
    with pytest.raises(ValueError, match="planar-7"):
        pushbench.PushEnv(action_set="planar-7")
    with pytest.raises(ValueError, match="nowhere.xml"):
        pushbench.PushEnv(scene=str(tmp_path / "nowhere.xml"))


def test_vector_env_bad_actions_name_the_env_and_value():
    vec = pushbench.PushVecEnv(num_envs=3, num_threads=1)
    with pytest.raises(RuntimeError, match="before reset"):
        vec.step(np.zeros(3, dtype=np.int64))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"environment 1: action 12"):
        vec.step(np.array([0, 12, 0]))
    with pytest.raises(TypeError, match="float"):
        vec.step(np.array([0.0, 1.0, 2.0]))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        vec.step(np.array([0, 1]))


def test_a_rust_panic_becomes_a_runtime_error():
    with pytest.raises(RuntimeError, match="deliberate panic"):
        pushbench._native._panic_for_test()


def test_a_policy_returning_ids_on_the_continuous_set_is_refused(tmp_path):
    def hold(obs, episode_ids):
        return np.zeros(len(obs), dtype=np.int64)

    with pytest.raises(ValueError, match="planar-box.*continuous"):
        pushbench.evaluate(hold, name="hold", panel="smoke", out=tmp_path / "eval", action_set="planar-box")
    # Nothing was written as a result: no metrics, and no status claiming a complete pass.
    assert not (tmp_path / "eval" / "metrics.json").exists()
    status = tmp_path / "eval" / "status.json"
    assert not status.exists() or '"complete"' not in status.read_text()
