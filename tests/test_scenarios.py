"""Scenarios: a registry of worlds, one file each; configs re-based on them; lifelong tasks."""

from __future__ import annotations

import math
import sys
import textwrap

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import iknap_env
from iknap_env import EnvConfig, scenarios
from iknap_env.scenarios.lifelong import DROP_BAND, PICK_REACH, TaskSites, TaskState
from iknap_env.sim.layout import generate_layout

SMALL = {"n_robots": 3, "n_humans": 4, "max_time_s": 8.0}


def test_the_built_in_scenarios_are_available() -> None:
    assert {"v0", "v1", "paper", "lifelong"} <= set(scenarios.available())
    described = scenarios.describe()
    assert described["lifelong"]["lifelong"] and not described["paper"]["lifelong"]
    for name in scenarios.available():
        assert described[name]["description"]


@pytest.mark.parametrize("name", ["v0", "v1", "paper", "lifelong"])
def test_every_scenario_passes_pettingzoo_api_and_seed_tests(name: str) -> None:
    parallel_api_test(iknap_env.parallel_env(scenario=name, **SMALL), num_cycles=40)
    parallel_seed_test(lambda: iknap_env.parallel_env(scenario=name, **SMALL))


@pytest.mark.parametrize("name", ["paper", "lifelong"])
def test_the_same_seed_gives_the_same_episode_in_every_scenario(name: str) -> None:
    from iknap_bench import run_episode

    cfg = {"scenario": name, "n_robots": 4, "n_humans": 5, "max_time_s": 20.0}
    a = run_episode(cfg, "random_pairwise", 1_000_003)
    b = run_episode(cfg, "random_pairwise", 1_000_003)
    c = run_episode(cfg, "random_pairwise", 1_000_004)
    keys = ["sim_time", "collisions", "tasks_completed", "messages_delivered", "belief_rmse"]
    assert [a[k] for k in keys] == [b[k] for k in keys]
    assert [a[k] for k in keys] != [c[k] for k in keys]


def test_a_scenario_is_its_overrides_on_the_defaults_and_user_values_win() -> None:
    paper = EnvConfig.from_dict({"scenario": "paper"})
    assert paper.humans.avoid_robots == "all" and paper.nav.corner_stop_s == 0.0
    assert paper.nav.horizon_s == 7.0 and paper.scenario == "paper"
    mine = iknap_env.parallel_env(scenario="paper", n_robots=5, horizon_s=3.0).config
    assert (mine.n_robots, mine.nav.horizon_s, mine.humans.avoid_robots) == (5, 3.0, "all")
    assert mine.overrides() == {"robots.n_robots": 5, "nav.horizon_s": 3.0}
    assert EnvConfig.from_dict(mine.to_dict()) == mine
    assert EnvConfig.from_dict({"scenario": "paper", **mine.overrides()}) == mine


def test_changing_the_scenario_carries_the_users_changes_over() -> None:
    cfg = EnvConfig.from_dict({"scenario": "v0", "n_humans": 7})
    moved = cfg.replace(scenario="paper")
    assert moved.scenario == "paper" and moved.n_humans == 7
    assert moved.n_robots == 12  # v0's own 8 robots are v0's, not the user's
    assert moved.comm.bandwidth == 15.0 and moved.humans.avoid_robots == "all"


def test_an_unknown_scenario_is_refused_naming_the_value_and_the_names() -> None:
    with pytest.raises(ValueError, match=r"'scenario' = 'v9' is not a known scenario.*lifelong"):
        EnvConfig.from_dict({"scenario": "v9"})
    with pytest.raises(ValueError, match="'scenario'"):
        EnvConfig.from_dict({"scenario": 3})
    with pytest.raises(ValueError, match="cannot be imported"):
        iknap_env.parallel_env(scenario="no_such_module:Thing")


def test_a_new_scenario_is_one_file(tmp_path, monkeypatch) -> None:
    (tmp_path / "my_scenarios.py").write_text(textwrap.dedent('''
        from iknap_env.scenarios import Scenario, register

        @register
        class Sparse(Scenario):
            name = "sparse_test"
            description = "few workers, wide aisles"
            overrides = {"n_humans": 2, "world.aisle_width": 3.0}
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        env = iknap_env.parallel_env(scenario="my_scenarios:Sparse", n_robots=2, max_time_s=4.0)
        assert env.config.n_humans == 2 and env.config.world.aisle_width == 3.0
        env.reset(seed=0)
        assert "sparse_test" in scenarios.available()  # importing the file registered it
        by_name = iknap_env.parallel_env(scenario="sparse_test", n_robots=2).config
        assert by_name.world.aisle_width == 3.0
    finally:
        scenarios._REGISTERED.pop("sparse_test", None)
        scenarios._INSTANCES.pop("sparse_test", None)
        sys.modules.pop("my_scenarios", None)


def test_a_scenario_cannot_take_a_built_in_name_or_set_the_scenario() -> None:
    class Fake(scenarios.Scenario):
        name = "paper"

    with pytest.raises(ValueError, match="already registered|built-in"):
        scenarios.register(Fake)

    class Loop(scenarios.Scenario):
        name = "loop_test"
        overrides = {"scenario": "v0"}

    with pytest.raises(ValueError, match="may not set 'scenario'"):
        scenarios.register(Loop)


# ---------------------------------------------------------------------------- lifelong
def test_lifelong_pick_points_are_beside_shelves_and_drop_stations_by_the_wall() -> None:
    cfg = EnvConfig.from_dict({"scenario": "lifelong"})
    layout = generate_layout(cfg.world, np.random.default_rng(0))
    sites = TaskSites(layout, cfg)
    rr = cfg.robots.radius + cfg.robots.start_clearance
    shelves = layout.boxes[layout.kinds == 0]
    assert len(sites.pick) > 50 and len(sites.drop) == 8
    for p in sites.pick[:: max(1, len(sites.pick) // 40)]:
        assert layout.is_free(p, rr)
        dx = np.maximum(np.maximum(shelves[:, 0] - p[0], 0), p[0] - shelves[:, 2])
        dy = np.maximum(np.maximum(shelves[:, 1] - p[1], 0), p[1] - shelves[:, 3])
        assert np.hypot(dx, dy).min() <= rr + PICK_REACH + 1e-9
    for d in sites.drop:
        assert layout.is_free(d, rr)
        assert min(d[0], d[1], layout.width - d[0], layout.height - d[1]) <= rr + DROP_BAND
    assert len({tuple(d) for d in sites.drop}) == 8


def test_a_task_is_completed_at_the_drop_station_and_the_next_one_starts_at_once() -> None:
    cfg = EnvConfig.from_dict({"scenario": "lifelong", "n_robots": 2})
    rng = np.random.default_rng(1)
    layout = generate_layout(cfg.world, rng)
    lifelong = scenarios.get("lifelong")
    state = TaskState(TaskSites(layout, cfg), 2)
    at = state.sites.pick[0]
    goal, path, done = lifelong.advance(0, at, layout, rng, state)  # at pick: go and drop
    assert not done and any(np.array_equal(goal, d) for d in state.sites.drop)
    assert np.allclose(path[0], at, atol=layout.resolution) and np.allclose(path[-1], goal,
                                                                            atol=0.5)
    goal2, _, done2 = lifelong.advance(0, goal, layout, rng, state)  # dropped: a task done
    assert done2 and any(np.array_equal(goal2, p) for p in state.sites.pick)
    assert state.leg.tolist() == [0, 0]


def test_a_lifelong_episode_runs_its_full_duration_and_counts_tasks() -> None:
    env = iknap_env.parallel_env(scenario="lifelong", n_robots=3, n_humans=0, max_time_s=90.0)
    env.reset(seed=5)
    goals0 = env.unwrapped.uplink().goal.copy()
    arrivals, steps, goal_changes = 0, 0, 0
    last_goal = goals0
    while env.agents:
        _, rewards, terms, truncs, infos = env.step({a: np.zeros(env.action_space(a).shape,
                                                                 np.int8) for a in env.agents})
        steps += 1
        arrivals += env.unwrapped.last_cycle["new_arrivals"]
        goal = env.unwrapped.uplink().goal
        goal_changes += int(np.any(goal != last_goal, axis=1).sum())
        last_goal = goal.copy()
        assert not any(terms.values())  # continuous operation never terminates
    assert all(truncs.values()) and steps == env.unwrapped.config.max_cycles
    ep = infos["robot_0"]["episode"]
    assert ep["timeout"] is False and math.isnan(ep["makespan"])
    assert ep["tasks_completed"] == arrivals >= 1
    assert goal_changes >= 2 * ep["tasks_completed"]  # pick and drop legs
    assert ep["throughput"] == pytest.approx(ep["tasks_completed"] / (3 * 90.0 / 3600.0))
    assert ep["collisions_per_hour"] == pytest.approx(ep["collisions"] / (90.0 / 3600.0))
    assert 0 < ep["mean_task_time"] < 90.0


def test_one_shot_tasks_are_the_arrivals() -> None:
    from iknap_bench import run_episode

    r = run_episode({"n_robots": 3, "n_humans": 3, "max_time_s": 120.0}, "unlimited", 1_000_001)
    assert r["tasks_completed"] == r["robots_arrived"] == 3
    assert r["mean_task_time"] == pytest.approx(r["mean_travel_time"])
    assert r["throughput"] == pytest.approx(3 / (3 * r["sim_time"] / 3600.0))


def test_the_paper_scenario_has_no_blind_corner_caution_where_v1_stops() -> None:
    from iknap_bench import run_episode

    cfg = {"n_robots": 6, "n_humans": 9, "max_time_s": 40.0}
    v1 = run_episode({"scenario": "v1", **cfg}, "none", 1_000_002)
    paper = run_episode({"scenario": "paper", **cfg}, "none", 1_000_002)
    assert v1["corner_stops"] > 0 and v1["slowdown_corner"] > 0
    assert paper["corner_stops"] == 0 and paper["slowdown_corner"] == 0.0
