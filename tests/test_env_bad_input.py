"""Bad input: a ValueError naming the field (or agent), the value and what is allowed."""

from __future__ import annotations

import numpy as np
import pytest

import iknap_env

SMALL = dict(n_robots=3, n_humans=4, max_time_s=20.0)


@pytest.mark.parametrize(
    "overrides, words",
    [
        (dict(no_such_key=1), ["no_such_key"]),
        (dict(n_robots=0), ["n_robots", "0", "allowed"]),
        (dict(bandwidth=-1.0), ["bandwidth", "-1", "allowed"]),
        (dict(latency_s=-1.0), ["latency_s", "-1", "allowed"]),
        (dict(comm_hz=0.0), ["comm_hz", "0", "allowed"]),
        ({"comm.no_such": 1}, ["no_such"]),
    ],
)
def test_bad_config_raises_naming_field(overrides: dict, words: list[str]) -> None:
    with pytest.raises(ValueError) as info:
        iknap_env.parallel_env(**overrides)
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_bad_config_type_and_render_mode() -> None:
    with pytest.raises(ValueError, match="config"):
        iknap_env.parallel_env(42)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="render_mode.*'ansi'"):
        iknap_env.parallel_env(render_mode="ansi", **SMALL)


def test_too_many_bodies_raises_at_reset() -> None:
    env = iknap_env.parallel_env(n_robots=3, n_humans=5000)
    with pytest.raises(ValueError) as info:
        env.reset(seed=0)
    msg = str(info.value)
    assert "n_humans=5000" in msg and "allowed" in msg


@pytest.fixture
def env():
    e = iknap_env.parallel_env(**SMALL)
    e.reset(seed=0)
    return e


def test_unknown_agent(env) -> None:
    with pytest.raises(ValueError, match="'robot_9'.*allowed: robot_0"):
        env.step({"robot_9": np.zeros(8, np.int8)})
    with pytest.raises(ValueError, match="'pilot'"):
        env.step({"pilot": np.zeros(8, np.int8)})
    with pytest.raises(ValueError, match="robot_7"):
        env.action_space("robot_7")


@pytest.mark.parametrize(
    "action, words",
    [
        (np.zeros(7, np.int8), ["robot_1", "(7,)", "(8,)"]),
        (np.zeros((2, 4), np.int8), ["robot_1", "(2, 4)", "(8,)"]),
        (np.full(8, 0.5), ["robot_1", "0.5", "allowed"]),
        (np.array([0, 1, 2, 0, 0, 0, 0, 0]), ["robot_1", "2", "allowed"]),
        (np.array([0, -1, 0, 0, 0, 0, 0, 0]), ["robot_1", "-1"]),
        (np.full(8, np.nan), ["robot_1", "nan"]),
        (np.array(list("01010101")), ["robot_1", "dtype"]),
        ("robot", ["robot_1"]),
        (3, ["robot_1", "shape"]),
    ],
)
def test_bad_action_raises_naming_agent_and_value(env, action, words) -> None:
    with pytest.raises(ValueError) as info:
        env.step({"robot_1": action})
    for w in words:
        assert w in str(info.value), (w, str(info.value))
    # the env was not advanced by the rejected step
    assert env.unwrapped.cycles == 0


@pytest.mark.parametrize(
    "action",
    [
        np.ones(8, dtype=bool),
        np.ones(8, dtype=np.int64),
        np.ones(8, dtype=np.float32),
        [0, 1, 0, 1, 0, 1, 0, 1],
        None,
    ],
)
def test_good_action_forms_accepted(env, action) -> None:
    _, _, _, _, infos = env.step({"robot_1": action})
    expect = 0 if action is None else int(np.sum(action))
    assert infos["robot_1"]["comm"]["own_requested"] == expect
    assert infos["robot_0"]["comm"]["own_requested"] == 0  # missing agent = no requests


def test_actions_not_a_dict(env) -> None:
    with pytest.raises(ValueError, match="dict"):
        env.step([np.zeros(8)])  # type: ignore[arg-type]


def test_renderer_bad_arguments() -> None:
    pytest.importorskip("pygame")  # the render extra
    from iknap_env.render import Renderer

    cfg = iknap_env.EnvConfig.from_dict(**SMALL)
    with pytest.raises(ValueError, match="scale"):
        Renderer(cfg, scale=-1)
    with pytest.raises(ValueError, match="belief_robot"):
        Renderer(cfg, belief_robot=5)
