"""Tests for iknap_policies.knapsack.solve_mc: exact multiple-choice knapsack for real costs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from iknap_policies import knapsack
from iknap_policies.knapsack import solve, solve_mc
from tests.policies.test_knapsack import brute_force, exact_cost_le, instances


def mc_dp_oracle(values: np.ndarray, weights: np.ndarray, groups: np.ndarray,
                 capacity: int) -> float:
    """Textbook MCKP DP over integer capacities: best[c] after each group."""
    best = np.zeros(capacity + 1)
    for g in np.unique(groups):
        new = best.copy()
        for i in np.flatnonzero(groups == g):
            w, v = int(weights[i]), float(values[i])
            if v > 0 and w <= capacity:
                cand = np.full(capacity + 1, -np.inf)
                cand[w:] = best[: capacity + 1 - w] + v
                new = np.maximum(new, cand)
        best = new
    return float(best[-1])


def check_groups(sel: np.ndarray, groups: np.ndarray) -> None:
    _, counts = np.unique(groups[sel], return_counts=True)
    assert np.all(counts <= 1), "two items of one group selected"


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(), st.data())
def test_matches_brute_force(inst, data: st.DataObject) -> None:
    values, costs, budget = inst
    n_groups = data.draw(st.integers(1, max(1, values.size)))
    groups = np.array(data.draw(st.lists(st.integers(0, n_groups - 1), min_size=values.size,
                                         max_size=values.size)), dtype=np.int64)
    sel, info = solve_mc(values, costs, groups, budget, return_info=True)
    assert sel.dtype == bool and sel.shape == values.shape
    check_groups(sel, groups)
    assert math.fsum(costs[sel].tolist()) <= budget
    assert exact_cost_le(costs[sel], budget)
    assert not np.any(sel & (values <= 0))
    value = float(values[sel].sum())
    assert info["value"] == pytest.approx(value)
    assert info["lp_bound"] >= value - 1e-9
    best = brute_force(values, costs, budget, groups)
    assert value == pytest.approx(best, rel=1e-12, abs=1e-12)
    assert np.array_equal(solve_mc(values, costs, groups, budget), sel)  # deterministic


@settings(max_examples=100, deadline=None)
@given(instances())
def test_singleton_groups_equal_the_01_knapsack(inst) -> None:
    values, costs, budget = inst
    sel_mc = solve_mc(values, costs, np.arange(values.size), budget)
    sel = solve(values, costs, budget)
    assert float(values[sel_mc].sum()) == pytest.approx(float(values[sel].sum()), abs=1e-12)


def test_exact_fit_and_real_costs() -> None:
    # dyadic costs: exact sums, a selection costing exactly the budget must be found
    values = np.array([1.0, 2.0, 2.0, 3.0])
    costs = np.array([0.25, 0.5, 0.5, 0.75])
    groups = np.array([0, 0, 1, 1])
    sel = solve_mc(values, costs, groups, 1.25)  # 0.5 + 0.75 = 1.25 exactly
    assert sel.tolist() == [False, True, False, True]
    sel = solve_mc(values, costs, groups, 1.2)
    assert float(values[sel].sum()) == 4.0  # 0.25 + 0.75 or 0.5 + 0.5
    # 0.1 + 0.2 > 0.3 exactly
    sel = solve_mc(np.array([1.0, 1.0, 1.5]), np.array([0.1, 0.2, 0.3]), np.array([0, 1, 2]),
                   0.3)
    assert sel.tolist() == [False, False, True]


def test_free_items_and_prefilter() -> None:
    values = np.array([1.0, 5.0, 0.0, -1.0, 3.0, 2.0])
    costs = np.array([0.0, 2.0, 0.0, 0.0, 1.0, 9.0])
    groups = np.array([0, 0, 1, 1, 2, 2])
    # group 0: free 1.0 or 5.0 for 2; group 1: nothing useful; group 2: 3.0 for 1 (9 > budget)
    assert solve_mc(values, costs, groups, 2.0).tolist() == [False, True, False, False,
                                                             False, False]
    assert solve_mc(values, costs, groups, 3.0).tolist() == [False, True, False, False,
                                                             True, False]
    assert solve_mc(values, costs, groups, 0.0).tolist() == [True, False, False, False,
                                                             False, False]


def test_identical_items_prefer_lower_index() -> None:
    values = np.array([1.0, 1.0, 1.0, 1.0])
    costs = np.array([1.0, 1.0, 1.0, 1.0])
    groups = np.array([7, 7, 3, 3])
    assert solve_mc(values, costs, groups, 5.0).tolist() == [True, False, True, False]
    assert solve_mc(values, costs, groups, 1.0).tolist() == [False, False, True, False]


def test_empty_and_all_fit() -> None:
    sel, info = solve_mc(np.array([]), np.array([]), np.array([], dtype=int), 1.0,
                         return_info=True)
    assert sel.shape == (0,) and info["method"] == "empty"
    values = np.array([1.0, 2.0, 3.0])
    sel, info = solve_mc(values, np.ones(3), np.array([0, 0, 1]), 10.0, return_info=True)
    assert sel.tolist() == [False, True, True] and info["method"] == "all_fit"


@pytest.mark.parametrize(("n_groups", "per_group", "seed", "kind"), [
    (50, 4, 0, "uniform"), (200, 8, 1, "uniform"), (500, 4, 2, "tied"), (100, 20, 3, "weak"),
])
def test_matches_integer_dp(n_groups: int, per_group: int, seed: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    n = n_groups * per_group
    groups = rng.permutation(np.repeat(np.arange(n_groups), per_group))
    costs = rng.integers(1, 40, n)
    if kind == "uniform":
        values = rng.integers(1, 1000, n).astype(float)
    elif kind == "weak":
        values = np.maximum(1, 10 * costs + rng.integers(-20, 21, n)).astype(float)
    else:
        values = rng.choice([1.0, 2.0, 3.0], n)
        costs = rng.choice([10, 15, 30], n)
    budget = int(rng.uniform(0.2, 0.5) * n_groups * 20)
    sel, info = solve_mc(values, costs.astype(float), groups, float(budget), return_info=True)
    check_groups(sel, groups)
    assert int(costs[sel].sum()) <= budget
    assert float(values[sel].sum()) == mc_dp_oracle(values, costs, groups, budget)


@pytest.mark.parametrize("seed", range(3))
def test_real_valued_medium_instances_match_the_fallback(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    n_groups, per_group = 30, 5
    groups = np.repeat(np.arange(n_groups), per_group)
    costs = rng.uniform(1.0, 3.0, groups.size)
    values = rng.lognormal(size=groups.size)
    budget = float(0.3 * n_groups * 2.0)
    fast = solve_mc(values, costs, groups, budget)
    slow = knapsack._solve_mc_exact_py(values, costs, groups, budget)
    check_groups(fast, groups)
    assert float(values[fast].sum()) == pytest.approx(float(values[slow].sum()), rel=1e-12)


def test_extreme_costs_use_the_exact_fallback() -> None:
    values = np.array([1.0, 2.0, 3.0, 0.5])
    costs = np.array([1e-300, 40.0, 39.0, 1e-200])
    groups = np.array([0, 0, 1, 2])
    sel, info = solve_mc(values, costs, groups, 39.0 + 2**-47, return_info=True)
    assert info["method"] == "exact_fallback"
    assert sel.tolist() == [True, False, True, True]


@pytest.mark.parametrize(("groups", "match"), [
    (np.array([0, 1]), r"groups must have the same shape as values \(3,\)"),
    (np.array([0.0, 1.5, 2.0]), r"groups must be integer ids"),
    (np.array(["a", "b", "c"]), r"groups must be integer ids"),
])
def test_validation(groups: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        solve_mc(np.ones(3), np.ones(3), groups, 1.0)
    with pytest.raises(ValueError, match=r"costs must be >= 0, got costs\[0\] = -1.0"):
        solve_mc(np.ones(2), np.array([-1.0, 1.0]), np.array([0, 1]), 1.0)
    with pytest.raises(ValueError, match="budget must be a finite number"):
        solve_mc(np.ones(2), np.ones(2), np.array([0, 1]), math.inf)
