"""The age-of-information selector: its value formula, one message per (receiver, worker),
the budget, and optimality against brute force over the multiple-choice knapsack."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import iknap_policies
from iknap_bench import run_episode
from iknap_policies.aoi import AoI, aoi_values
from tests.policies.test_selectors import synthetic_uplink


def _with(uplink, **changes):
    from dataclasses import replace

    return replace(uplink, **changes)


def test_value_follows_the_whittle_index_of_the_capped_age() -> None:
    up = synthetic_uplink(3, 4, np.random.default_rng(1), p_fresh=1.0)
    age = np.array([[0.0, 1.0, 5.0, np.inf]] * 3)
    up = _with(up, belief_age=age)
    u = aoi_values(up, age_cap_s=4.0, cycle_s=0.2)
    want_age = np.minimum(age[u["b"], u["h"]], 4.0)
    assert np.array_equal(u["age"], want_age)
    assert np.allclose(u["value"], u["relevance"] * want_age * (want_age + 0.2) / 2)
    assert np.all(u["value"][u["age"] == 0.0] == 0.0)  # nothing to refresh
    assert np.all((u["relevance"] >= 0) & (u["relevance"] <= 1))


def test_relevance_falls_with_distance_from_the_receivers_path() -> None:
    up = synthetic_uplink(2, 2, np.random.default_rng(2), p_fresh=1.0)
    path0 = up.path_points[1, 0]  # robot 1 starts here
    obs = np.array(up.obs_mean, copy=True)
    obs[0, 0, :2] = path0  # worker 0 on receiver 1's path
    obs[0, 1, :2] = path0 + np.array([30.0, 30.0])  # worker 1 far from it
    obs[0, :, 2:] = 0.0
    fresh = np.zeros((2, 2), dtype=bool)
    fresh[0] = True
    up = _with(up, obs_mean=obs, fresh=fresh, obs_time=np.zeros((2, 2)),
               belief_age=np.full((2, 2), 3.0), at_goal=np.zeros(2, dtype=bool))
    u = aoi_values(up)
    near = u["relevance"][(u["b"] == 1) & (u["h"] == 0)][0]
    far = u["relevance"][(u["b"] == 1) & (u["h"] == 1)][0]
    assert near == pytest.approx(1.0) and far < 1e-6


def _brute_force_mc(value, cost, group, budget) -> float:
    """Best total value choosing at most one item per group within the budget."""
    groups = sorted(set(group.tolist()))
    options = [[-1, *np.flatnonzero(group == g).tolist()] for g in groups]
    best = 0.0
    for pick in itertools.product(*options):
        items = [i for i in pick if i >= 0]
        if math.fsum(cost[items]) <= budget and (v := math.fsum(value[items])) > best:
            best = v
    return best


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), budget=st.sampled_from([0.0, 1.5, 3.0, 4.25, 7.0]))
def test_selection_is_an_optimal_multiple_choice_knapsack(seed: int, budget: float) -> None:
    rng = np.random.default_rng(seed)
    up = synthetic_uplink(3, 2, rng, p_fresh=0.7, bandwidth=budget)
    up = _with(up, belief_age=rng.choice([0.0, 0.5, 2.0, 6.0, np.inf], size=(3, 2)),
               costs=np.round(rng.uniform(1.0, 3.0, (3, 3)) * 4) / 4)
    sel = AoI().select(up)
    u = aoi_values(up)
    chosen = sel[u["a"], u["b"], u["h"]]
    assert sel.sum() == chosen.sum()  # only sendable candidates
    group = u["b"] * up.m + u["h"]
    assert np.bincount(group[chosen], minlength=up.n * up.m).max(initial=0) <= 1
    assert math.fsum(u["cost"][chosen]) <= budget
    assert math.fsum(u["value"][chosen]) == pytest.approx(
        _brute_force_mc(u["value"], u["cost"], group, budget), rel=1e-12, abs=1e-12)


def test_unlimited_budget_sends_each_valuable_pair_once_from_the_cheapest_sender() -> None:
    up = synthetic_uplink(4, 5, np.random.default_rng(3), p_fresh=0.9, bandwidth=math.inf)
    up = _with(up, belief_age=np.full((4, 5), 3.0))
    sel = AoI().select(up)
    u = aoi_values(up)
    for b, h in itertools.product(range(4), range(5)):
        g = (u["b"] == b) & (u["h"] == h)
        if not g.any() or u["value"][g].max() <= 0:
            assert not sel[:, b, h].any()
            continue
        assert sel[:, b, h].sum() == 1
        sender = int(np.flatnonzero(sel[:, b, h])[0])
        assert up.costs[sender, b] == u["cost"][g].min()


def test_registered_and_deterministic_in_real_episodes() -> None:
    assert "aoi" in iknap_policies.available()
    cfg = {"n_robots": 4, "n_humans": 6, "bandwidth": 5.0, "max_time_s": 20.0}
    a = run_episode(cfg, "aoi", 1_000_001)
    b = run_episode(cfg, "aoi", 1_000_001)
    assert a["error"] == "" and a["budget_violations"] == 0
    keep = [k for k in a if k not in ("optimizer_ms", "wall_s")]
    assert repr({k: a[k] for k in keep}) == repr({k: b[k] for k in keep})  # NaN-safe
    assert a["messages_delivered"] > 0


@pytest.mark.parametrize("kw", [{"age_cap_s": 0}, {"relevance_m": -1.0},
                                {"lookahead_s": math.inf}, {"cycle_s": "x"}])
def test_bad_parameters_are_rejected_naming_the_field(kw) -> None:
    name = next(iter(kw))
    with pytest.raises(ValueError, match=name):
        AoI(**kw)
