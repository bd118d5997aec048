"""reward.mode = "individual": each robot's own terms, which add up to the team's."""

from __future__ import annotations

import numpy as np
import pytest

import iknap_env
from iknap_env.rewards import reward_components


def _episode(mode: str, scenario: str = "v1", seed: int = 3, **over):
    env = iknap_env.parallel_env(scenario=scenario, n_robots=4, n_humans=6, max_time_s=60.0,
                                 comm_hz=5.0, **{"reward.mode": mode, "reward.comm": -0.01},
                                 **over)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    steps = []
    while env.agents:
        acts = {a: rng.integers(0, 2, env.action_space(a).shape).astype(np.int8)
                for a in env.agents}
        before = env.unwrapped.sim.at_goal.copy()
        _, rewards, _, _, infos = env.step(acts)
        steps.append((rewards, infos, env.unwrapped.last_cycle, before,
                      env.unwrapped.sim.at_goal.copy()))
    return env, steps


@pytest.mark.parametrize("scenario", ["v1", "lifelong"])
def test_individual_terms_add_up_to_the_team_terms_every_cycle(scenario: str) -> None:
    env, steps = _episode("individual", scenario)
    cfg = env.config
    n = cfg.n_robots
    seen = {"collision": 0.0, "goal": 0.0, "comm": 0.0}
    for rewards, infos, cycle, _, _ in steps:
        team = reward_components(cycle, cfg)
        own = [infos[a]["reward_components"] for a in env.possible_agents]
        total = {k: sum(o[k] for o in own) for k in team}
        assert total["time"] == pytest.approx(n * team["time"])
        assert total["goal"] == pytest.approx(n * team["goal"])
        assert total["collision"] == pytest.approx(team["collision"])
        assert total["comm"] == pytest.approx(team["comm"])
        for a, o in zip(env.possible_agents, own, strict=True):
            assert rewards[a] == pytest.approx(sum(o.values()))
        for k in seen:
            seen[k] += abs(total[k])
    assert seen["comm"] > 0 and seen["goal"] > 0  # the episode exercised the terms


def test_only_the_robot_that_arrives_gets_the_goal_reward() -> None:
    env, steps = _episode("individual")
    arrivals = 0
    for _, infos, _, before, after in steps:
        for i, a in enumerate(env.possible_agents):
            arrived = bool(after[i] and not before[i])
            goal = infos[a]["reward_components"]["goal"]
            assert goal == (env.config.reward.goal if arrived else 0.0)
            if before[i]:  # at its goal all cycle: no time cost any more
                assert infos[a]["reward_components"]["time"] == 0.0
            arrivals += arrived
    assert arrivals >= 1


def test_the_team_mode_gives_every_robot_the_team_reward_and_the_same_episode() -> None:
    team_env, team = _episode("team")
    ind_env, ind = _episode("individual")
    for (r_t, _, c_t, _, _), (_, _, c_i, _, _) in zip(team, ind, strict=True):
        assert len(set(r_t.values())) == 1  # the same for every agent
        assert c_t["new_collisions"] == c_i["new_collisions"]  # rewards never steer the sim
    assert len(team) == len(ind)


def test_an_unknown_reward_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="reward.mode"):
        iknap_env.parallel_env(**{"reward.mode": "credit_sharing"})
