"""Tests for policies.knapsack: exactness, feasibility, rounding loss, validation."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ortools.algorithms.python import knapsack_solver as ks

from policies.knapsack import (
    DEFAULT_UNITS,
    fractional_upper_bound,
    round_costs,
    solve,
)

# ---------------------------------------------------------------------------
# oracles
# ---------------------------------------------------------------------------


def _all_subsets(n: int) -> np.ndarray:
    """(2**n, n) boolean matrix of every subset."""
    idx = np.arange(2**n, dtype=np.int64)[:, None]
    return ((idx >> np.arange(n, dtype=np.int64)) & 1).astype(bool)


def brute_force(values: np.ndarray, weights: np.ndarray, capacity: float) -> float:
    """Best total value over all subsets with sum(weights) <= capacity."""
    n = values.size
    if n == 0:
        return 0.0
    masks = _all_subsets(n)
    tot_v = masks @ values.astype(np.float64)
    tot_w = masks @ weights.astype(np.float64)
    return float(max(0.0, tot_v[tot_w <= capacity].max()))


def brute_force_rounded(values: np.ndarray, costs: np.ndarray, budget: float, units: int) -> float:
    """Brute force on the rounded problem, with the solver's own integer weights."""
    if budget == 0:
        return float(values[(values > 0) & (costs == 0)].sum())
    weights, _ = round_costs(costs, budget, units)
    return brute_force(values, weights, units)


def brute_force_float(values: np.ndarray, costs: np.ndarray, budget: float) -> float:
    """Brute force on the real problem (float cost sums; exact for our integer data)."""
    n = values.size
    if n == 0:
        return 0.0
    masks = _all_subsets(n)
    tot_v = masks @ values
    ok = np.array([math.fsum(costs[m].tolist()) <= budget for m in masks])
    return float(max(0.0, tot_v[ok].max()))


def ortools_solve(
    values: np.ndarray,
    weights: np.ndarray,
    capacity: int,
    solver_type: ks.SolverType = ks.SolverType.KNAPSACK_DYNAMIC_PROGRAMMING_SOLVER,
) -> int:
    solver = ks.KnapsackSolver(solver_type, "oracle")
    solver.set_time_limit(60.0)
    solver.init([int(x) for x in values], [[int(x) for x in weights]], [int(capacity)])
    best = solver.solve()
    assert solver.is_solution_optimal(), "OR-Tools did not prove optimality"
    return int(best)


def exact_cost_le(costs: np.ndarray, budget: float) -> bool:
    return sum((Fraction(x) for x in costs.tolist()), Fraction(0)) <= Fraction(budget)


# ---------------------------------------------------------------------------
# strategies
# ---------------------------------------------------------------------------

_small_values = st.one_of(
    st.sampled_from([0.0, 1.0, 2.0, 3.0]),  # many ties and zeros
    st.integers(-5, 50).map(float),
)
_small_costs = st.one_of(
    st.sampled_from([0.0, 1.0, 2.0, 5.0]),
    st.integers(0, 40).map(float),
    st.floats(0.0, 40.0, allow_nan=False, allow_infinity=False),
)


@st.composite
def small_instances(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, float, int]:
    n = draw(st.integers(0, 12))
    values = np.array(draw(st.lists(_small_values, min_size=n, max_size=n)), dtype=np.float64)
    costs = np.array(draw(st.lists(_small_costs, min_size=n, max_size=n)), dtype=np.float64)
    budget = draw(
        st.one_of(
            st.just(0.0),
            st.integers(0, 60).map(float),
            st.floats(0.0, 80.0, allow_nan=False, allow_infinity=False),
            # budget equal to a subset sum: exercises the "exactly fits" edge
            st.just(float(costs[: n // 2].sum())),
        )
    )
    units = draw(st.one_of(st.just(DEFAULT_UNITS), st.integers(1, 64)))
    return values, costs, budget, units


# ---------------------------------------------------------------------------
# exactness against brute force
# ---------------------------------------------------------------------------


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_instances())
def test_matches_brute_force_on_rounded_problem(inst) -> None:
    values, costs, budget, units = inst
    sel, info = solve(values, costs, budget, units=units, return_info=True)
    assert sel.dtype == bool and sel.shape == values.shape

    # feasibility of the real problem, in exact arithmetic
    assert exact_cost_le(costs[sel], budget)
    # never selects useless items, always the free ones
    assert not np.any(sel & (values <= 0))
    assert np.all(sel[(values > 0) & (costs == 0)])

    value = float(values[sel].sum())
    assert info["value"] == pytest.approx(value)
    best_rounded = brute_force_rounded(values, costs, budget, units)
    best_float = brute_force_float(values, costs, budget)
    assert value <= best_float + 1e-9
    if info["n_items_dp"] > 0:
        # the DP ran: exact optimum of the rounded problem
        assert value == best_rounded
    else:
        # no DP (everything fits, or nothing to choose): the real optimum
        assert value == best_float
        assert value >= best_rounded
    assert info["rounding_bound"] >= best_float - value - 1e-9


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.floats(1e-300, 1e300, allow_nan=False, allow_infinity=False), max_size=20),
    st.floats(1e-300, 1e300, allow_nan=False, allow_infinity=False),
    st.integers(1, 100_000),
)
def test_rounding_is_exact_and_tight(costs: list[float], budget: float, units: int) -> None:
    c = np.array(costs, dtype=np.float64)
    weights, res = round_costs(c, budget, units)
    assert Fraction(units) * Fraction(res) <= Fraction(budget)
    assert res > 0
    for ci, wi in zip(c.tolist(), weights.tolist(), strict=True):
        if ci > budget:
            assert wi > units  # never feasible
            continue
        assert 1 <= wi <= units
        if wi == units:
            continue  # may be capped: fills the capacity alone, feasible since ci <= budget
        assert Fraction(wi) * Fraction(res) >= Fraction(ci)  # never rounds down
        assert Fraction(wi - 1) * Fraction(res) < Fraction(ci)  # smallest such integer


def test_item_costing_exactly_the_budget_is_selectable() -> None:
    values = np.array([1.0, 5.0, 1.0])
    costs = np.array([0.7, 0.3, 0.2])  # 0.3 + 0.2 + 0.7 > 0.3
    sel = solve(values, costs, 0.3)
    assert sel.tolist() == [False, True, False]


def test_tie_breaking_prefers_lower_indices_and_is_deterministic() -> None:
    values = np.ones(6)
    costs = np.ones(6)
    sel = solve(values, costs, 4.0)  # resolution 1/1024: costs round exactly
    assert sel.tolist() == [True, True, True, True, False, False]

    rng = np.random.default_rng(3)
    v = rng.integers(1, 4, 300).astype(float)  # heavy ties
    c = rng.integers(1, 4, 300).astype(float)
    first = solve(v, c, 100.0)
    for _ in range(3):
        assert np.array_equal(solve(v, c, 100.0), first)
    # permuting tied duplicates to the front moves the selection with them
    v2 = np.array([2.0, 2.0, 2.0, 2.0])
    c2 = np.array([5.0, 5.0, 5.0, 5.0])
    assert solve(v2, c2, 10.0).tolist() == [True, True, False, False]


def test_round_up_can_lose_an_item_that_fits_exactly() -> None:
    # Documented caveat: budget 3 = three unit costs, but 1 / (3 / 4096) rounds up
    # to 1366 units and 3 * 1366 > 4096, so the rounded problem fits only two.
    values, costs = np.ones(4), np.ones(4)
    assert int(solve(values, costs, 3.0).sum()) == 2
    assert int(solve(values, costs, 3.0, units=3).sum()) == 3  # grid matches costs


def test_prefilter_cases() -> None:
    values = np.array([3.0, -1.0, 0.0, 2.0, 4.0])
    costs = np.array([1.0, 0.0, 0.0, 0.0, 99.0])
    sel, info = solve(values, costs, 2.0, return_info=True)
    # free positive item taken, negative/zero-value never, too-expensive never
    assert sel.tolist() == [True, False, False, True, False]
    assert info["n_items_dp"] == 0  # item 0 alone fits: no DP needed
    assert info["cost"] == 1.0


def test_zero_budget_selects_only_free_positive_items() -> None:
    values = np.array([1.0, 2.0, 0.0, -3.0, 5.0])
    costs = np.array([0.0, 1.0, 0.0, 0.0, 1e-12])
    sel = solve(values, costs, 0.0)
    assert sel.tolist() == [True, False, False, False, False]
    sel, info = solve(values, costs, 0, return_info=True)
    assert sel.tolist() == [True, False, False, False, False]
    assert math.isnan(info["resolution"])


def test_empty_input() -> None:
    sel, info = solve(np.array([]), np.array([]), 5.0, return_info=True)
    assert sel.shape == (0,) and sel.dtype == bool
    assert info["value"] == 0.0


# ---------------------------------------------------------------------------
# exactness against OR-Tools on integer instances
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("n", "seed", "tied"),
    [(50, 0, False), (300, 1, True), (1000, 2, False), (2000, 3, True), (2000, 4, False)],
)
def test_matches_ortools_dp(n: int, seed: int, tied: bool) -> None:
    rng = np.random.default_rng(seed)
    costs = rng.uniform(1.0, 10.0, n)
    if tied:
        values = rng.integers(1, 5, n).astype(np.float64)
    else:
        values = rng.integers(1, 100_000, n).astype(np.float64)
    budget = float(rng.uniform(0.1, 0.3) * costs.sum())
    units = 2048 if n > 1000 else DEFAULT_UNITS  # keep OR-Tools' DP time reasonable
    sel, info = solve(values, costs, budget, units=units, return_info=True)
    assert info["n_items_dp"] == n
    weights, _ = round_costs(costs, budget, units)
    assert int(weights[sel].sum()) <= units
    assert exact_cost_le(costs[sel], budget)
    assert int(values[sel].sum()) == ortools_solve(values, weights, units)


# ---------------------------------------------------------------------------
# rounding loss against the exact float optimum
# ---------------------------------------------------------------------------

# Costs are integers in [100, 1000] (i.e. U[1, 10] in units of 0.01) and utilities
# integers, so the float problem is an integer problem that OR-Tools' branch and
# bound solves exactly (fast here: untied utilities). Measured loss at
# units = 4096 over this grid: 0.15-0.37 % at N = 200, 0.5-1.0 % at N = 500,
# 1.0-1.9 % at N = 1,000, 2.0-3.7 % at N = 2,000; loss / (n_sel / units) was
# 0.19-0.33 throughout (half a unit of waste per selected item on average).
LOSS_PER_SELECTED_FRACTION = 0.5  # asserted: loss <= 0.5 * n_sel / units


@pytest.mark.parametrize("n", [200, 500, 1000, 2000])
@pytest.mark.parametrize("frac", [0.1, 0.3])
def test_rounding_loss_against_float_optimum(n: int, frac: float) -> None:
    rng = np.random.default_rng(1000 * n + int(100 * frac))
    costs_i = rng.integers(100, 1001, n)
    values_i = np.round(rng.lognormal(size=n) * 1e4).astype(np.int64) + 1
    budget_i = int(frac * costs_i.sum())
    costs, values, budget = costs_i.astype(float), values_i.astype(float), float(budget_i)

    bb = ks.SolverType.KNAPSACK_MULTIDIMENSION_BRANCH_AND_BOUND_SOLVER
    float_opt = ortools_solve(values_i, costs_i, budget_i, bb)
    sel, info = solve(values, costs, budget, return_info=True)
    value = int(values_i[sel].sum())
    assert int(costs_i[sel].sum()) <= budget_i
    assert value <= float_opt

    loss = 1.0 - value / float_opt
    n_sel = int(sel.sum())
    print(f"N={n} frac={frac}: loss={100 * loss:.3f}% n_sel/units={n_sel / DEFAULT_UNITS:.4f}")
    assert loss <= LOSS_PER_SELECTED_FRACTION * n_sel / DEFAULT_UNITS
    if n <= 500:
        assert loss <= 0.01
    # the a-posteriori bound is a valid upper bound on the loss
    assert info["rounding_bound"] >= float_opt - value - 1e-6

    # guaranteed: at least the float optimum with the budget shrunk by K units,
    # K = most items that fit together (one unit of rounding per item at most)
    k_max = int(np.searchsorted(np.cumsum(np.sort(costs_i)), budget_i, side="right"))
    shrunk = math.floor(budget - k_max * info["resolution"])
    if shrunk > 0:
        assert value >= ortools_solve(values_i, costs_i, shrunk, bb)


def test_more_units_reduce_loss() -> None:
    rng = np.random.default_rng(7)
    costs = rng.uniform(1.0, 10.0, 2000)
    values = rng.lognormal(size=2000)
    budget = 0.2 * costs.sum()
    lp = fractional_upper_bound(values, costs, budget)
    coarse = float(values[solve(values, costs, budget, units=1024)].sum())
    fine = float(values[solve(values, costs, budget, units=32768)].sum())
    assert coarse < fine <= lp
    assert 1.0 - fine / lp < 0.005


def test_fractional_upper_bound_dominates_brute_force() -> None:
    rng = np.random.default_rng(11)
    for _ in range(50):
        n = int(rng.integers(1, 11))
        values = rng.integers(-2, 10, n).astype(float)
        costs = rng.integers(0, 10, n).astype(float)
        budget = float(rng.integers(0, 30))
        assert (
            fractional_upper_bound(values, costs, budget)
            >= brute_force_float(values, costs, budget) - 1e-9
        )


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("values", "costs", "budget", "units", "match"),
    [
        ([1.0, 2.0], [1.0], 1.0, 16, r"costs must have the same shape as values \(2,\)"),
        ([[1.0]], [[1.0]], 1.0, 16, r"values must be a 1-D array"),
        ([1.0, np.nan], [1.0, 1.0], 1.0, 16, r"values must be finite, got values\[1\] = nan"),
        ([1.0, 1.0], [np.inf, 1.0], 1.0, 16, r"costs must be finite, got costs\[0\] = inf"),
        ([1.0, 1.0], [1.0, -0.5], 1.0, 16, r"costs must be >= 0, got costs\[1\] = -0.5"),
        ([1.0], [1.0], -1.0, 16, r"budget must be a finite number >= 0, got -1.0"),
        ([1.0], [1.0], float("nan"), 16, r"budget must be a finite number >= 0, got nan"),
        ([1.0], [1.0], float("inf"), 16, r"budget must be a finite number >= 0, got inf"),
        ([1.0], [1.0], "lots", 16, r"budget must be a finite number >= 0, got 'lots'"),
        ([1.0], [1.0], 1.0, 0, r"units must be an integer >= 1, got 0"),
        ([1.0], [1.0], 1.0, 2.5, r"units must be an integer >= 1, got 2.5"),
        ([1.0], [1.0], 1.0, True, r"units must be an integer >= 1, got True"),
    ],
)
def test_validation_errors(values, costs, budget, units, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        solve(np.array(values), np.array(costs), budget, units=units)


def test_round_costs_rejects_zero_budget() -> None:
    with pytest.raises(ValueError, match="budget must be > 0"):
        round_costs(np.array([1.0]), 0.0, 16)
