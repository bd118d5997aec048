"""A metric added through its registry, in this one file: its declaration and its
computation are one object, and every episode's metrics include it."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

import iknap_env
from iknap_env import metrics
from iknap_env.metrics import EpisodeEnd, Metric, register_metric

NAME = "test_delivered_per_robot"


def delivered_per_robot(e: EpisodeEnd) -> float:
    """Messages fused into the robots' beliefs, per robot."""
    return e.stats.delivered / e.n_robots


@pytest.fixture
def per_robot() -> Iterator[Metric]:
    m = register_metric(Metric(NAME, "count", "messages delivered per robot",
                               compute=delivered_per_robot))
    yield m
    metrics.unregister(NAME)


def _episode() -> dict:
    env = iknap_env.parallel_env(n_robots=4, n_humans=8, max_time_s=30.0)
    env.reset(seed=5)
    done = False
    while not done:
        _, _, term, trunc, infos = env.step({a: np.ones(env.action_space(a).shape, np.int8)
                                             for a in env.agents})
        done = all(term.values()) or all(trunc.values())
    return infos[env.possible_agents[0]]["episode"]


def test_a_registered_metric_is_in_every_episode(per_robot: Metric) -> None:
    assert list(metrics.SIMULATION_METRICS)[-1] == NAME  # after the built-in ones
    assert metrics.metric(NAME) is per_robot
    episode = _episode()
    assert list(episode)[-1] == NAME
    assert episode[NAME] == episode["messages_delivered"] / 4
    assert episode[NAME] > 0  # every request is sent: messages are delivered
    assert NAME not in {n for names in metrics.TABLES.values() for n in names}


def test_the_episode_has_only_the_built_in_metrics_once_it_is_removed() -> None:
    assert NAME not in _episode()
    assert list(metrics.SIMULATION_METRICS) == [
        m.name for m in metrics.BUILTIN if m.measured_by == "simulation"]


def test_registration_errors_name_the_problem(per_robot: Metric) -> None:
    with pytest.raises(ValueError, match="already registered"):
        register_metric(Metric(NAME, "count", "again", compute=delivered_per_robot))
    with pytest.raises(ValueError, match="'makespan' is already registered"):
        register_metric(Metric("makespan", "s", "mine", compute=delivered_per_robot),
                        replace=True)
    with pytest.raises(ValueError, match="needs compute"):
        register_metric(Metric("no_compute", "count", "nothing computes it"))
    with pytest.raises(ValueError, match=r"nan_when = 'sometimes'; allowed: None or one of"):
        register_metric(Metric("odd", "count", "odd", compute=delivered_per_robot,
                               nan_when="sometimes"))
    with pytest.raises(ValueError, match="'two words' is not allowed"):
        register_metric(Metric("two words", "count", "a CSV column", compute=delivered_per_robot))
    with pytest.raises(ValueError, match="built in"):
        metrics.unregister("makespan")
    assert [m.name for m in metrics.METRICS][-1] == NAME
