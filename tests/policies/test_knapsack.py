"""Tests for iknap_policies.knapsack.solve / greedy: exact optimum for real costs, feasibility,
ties."""

from __future__ import annotations

import math
import warnings
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from ortools.algorithms.python import knapsack_solver as ks

from iknap_policies import knapsack
from iknap_policies.knapsack import fractional_upper_bound, greedy, round_costs, solve

# ---------------------------------------------------------------------------
# oracles
# ---------------------------------------------------------------------------


def exact_weights(costs: np.ndarray, budget: float) -> tuple[list[int], int]:
    """Costs and budget as integers over their common power-of-two denominator (exact)."""
    fr = [Fraction(float(x)) for x in costs.tolist()]
    fb = Fraction(float(budget))
    den = max([f.denominator for f in fr] + [fb.denominator])
    return [int(f * den) for f in fr], int(fb * den)


def _subsets(n: int) -> np.ndarray:
    idx = np.arange(2**n, dtype=np.int64)[:, None]
    return ((idx >> np.arange(n, dtype=np.int64)) & 1).astype(bool)


def brute_force(values: np.ndarray, costs: np.ndarray, budget: float,
                groups: np.ndarray | None = None) -> float:
    """Best value over all subsets whose exact cost is <= budget (one per group if given)."""
    n = values.size
    if n == 0:
        return 0.0
    w, cap = exact_weights(costs, budget)
    masks = _subsets(n)
    tot_w = masks.astype(object) @ np.array(w, dtype=object)
    ok = np.array([x <= cap for x in tot_w], dtype=bool)
    if groups is not None:
        for g in np.unique(groups):
            ok &= masks[:, groups == g].sum(axis=1) <= 1
    tot_v = masks @ values
    return float(max(0.0, tot_v[ok].max()))


def exact_cost_le(costs: np.ndarray, budget: float) -> bool:
    return sum((Fraction(x) for x in costs.tolist()), Fraction(0)) <= Fraction(budget)


def ortools_bb(values: np.ndarray, weights: np.ndarray, capacity: int) -> int:
    solver = ks.KnapsackSolver(
        ks.SolverType.KNAPSACK_MULTIDIMENSION_BRANCH_AND_BOUND_SOLVER, "oracle")
    solver.set_time_limit(30.0)
    solver.init([int(x) for x in values], [[int(x) for x in weights]], [int(capacity)])
    best = solver.solve()
    assert solver.is_solution_optimal(), "OR-Tools did not prove optimality"
    return int(best)


def dp_oracle(values: np.ndarray, weights: np.ndarray, capacity: int) -> int:
    """Textbook O(N * C) DP over integer capacities (for tied instances, where OR-Tools'
    branch and bound can take very long)."""
    best = np.zeros(capacity + 1, dtype=np.int64)
    for v, w in zip(values.tolist(), weights.tolist(), strict=True):
        if w <= capacity:
            best[w:] = np.maximum(best[w:], best[: capacity + 1 - w] + v)
    return int(best[-1])


def check_solution(values: np.ndarray, costs: np.ndarray, budget: float,
                   sel: np.ndarray) -> float:
    assert sel.dtype == bool and sel.shape == values.shape
    assert exact_cost_le(costs[sel], budget)
    assert math.fsum(costs[sel].tolist()) <= budget
    assert not np.any(sel & (values <= 0))
    assert np.all(sel[(values > 0) & (costs == 0)])
    return float(values[sel].sum())


# ---------------------------------------------------------------------------
# strategies: integer, float, exact-fit, heavily tied
# ---------------------------------------------------------------------------

_int_values = st.integers(-5, 50).map(float)
_tied_values = st.sampled_from([0.0, 1.0, 1.0, 2.0, 0.7954, 0.7954, 1.0063])
_float_values = st.floats(-1.0, 100.0, allow_nan=False, allow_infinity=False)
_int_costs = st.integers(0, 40).map(float)
_tied_costs = st.sampled_from([0.0, 1.5, 1.5, 1.5, 2.3, 1.7])
_float_costs = st.floats(0.0, 40.0, allow_nan=False, allow_infinity=False)
_eighths = st.integers(0, 320).map(lambda k: k / 8)  # exact sums: exact fits are testable


@st.composite
def instances(draw: st.DrawFn, max_n: int = 12) -> tuple[np.ndarray, np.ndarray, float]:
    n = draw(st.integers(0, max_n))
    kind = draw(st.sampled_from(["int", "float", "tied", "eighths"]))
    vs = {"int": _int_values, "float": _float_values, "tied": _tied_values,
          "eighths": _int_values}[kind]
    cs = {"int": _int_costs, "float": _float_costs, "tied": _tied_costs,
          "eighths": _eighths}[kind]
    values = np.array(draw(st.lists(vs, min_size=n, max_size=n)), dtype=np.float64)
    costs = np.array(draw(st.lists(cs, min_size=n, max_size=n)), dtype=np.float64)
    subset = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)), dtype=bool)
    budget = draw(st.one_of(
        st.just(0.0),
        st.integers(0, 60).map(float),
        st.floats(0.0, 80.0, allow_nan=False, allow_infinity=False),
        # a subset's cost: exactly representable for integer and eighths costs
        st.just(float(math.fsum(costs[subset].tolist()))),
    ))
    return values, costs, budget


# ---------------------------------------------------------------------------
# exactness against brute force
# ---------------------------------------------------------------------------


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances())
# subnormal values: a zero slope between equal (underflowed) values once divided by zero
@example((np.array([0.0, 2.22507386e-311, 0.0, 0.0, 2.22507386e-309]),
          np.array([0.0, 1.73176169, 0.0, 0.0, 1.0]), 2.0))
def test_matches_brute_force(inst) -> None:
    values, costs, budget = inst
    sel, info = solve(values, costs, budget, return_info=True)
    value = check_solution(values, costs, budget, sel)
    assert info["value"] == pytest.approx(value)
    assert info["cost"] <= budget
    assert info["lp_bound"] >= value - 1e-9
    assert value == pytest.approx(brute_force(values, costs, budget), rel=1e-12, abs=1e-12)
    assert np.array_equal(solve(values, costs, budget), sel)  # deterministic


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(1, 200), min_size=1, max_size=12), st.data())
def test_exact_fit_is_found(ticks: list[int], data: st.DataObject) -> None:
    """A selection costing exactly the budget is found (costs on a 1/64 grid: exact sums)."""
    costs = np.array(ticks, dtype=np.float64) / 64.0
    values = costs.copy()  # value = cost: the optimum is the largest feasible cost sum
    subset = np.array(data.draw(st.lists(st.booleans(), min_size=costs.size,
                                         max_size=costs.size)), dtype=bool)
    budget = float(costs[subset].sum())  # exact
    sel = solve(values, costs, budget)
    check_solution(values, costs, budget, sel)
    assert float(costs[sel].sum()) == budget  # fills the budget exactly


def test_real_costs_no_grid() -> None:
    # 0.1 + 0.2 > 0.3 in exact arithmetic on these floats: only one of the two fits with 0.3
    values = np.array([1.0, 1.0, 1.5])
    costs = np.array([0.1, 0.2, 0.3])
    assert solve(values, costs, 0.3).tolist() == [False, False, True]
    assert solve(values, costs, 0.1 + 0.2).tolist() == [True, True, False]
    # three unit costs in a budget of 3: the old 4096-unit grid fitted only two
    assert int(solve(np.ones(4), np.ones(4), 3.0).sum()) == 3
    # an item costing exactly the budget
    assert solve(np.array([1.0, 5.0, 1.0]), np.array([0.7, 0.3, 0.2]), 0.3).tolist() == [
        False, True, False]


def test_tiny_and_huge_costs_use_the_exact_fallback() -> None:
    values = np.array([1.0, 2.0, 3.0, 0.5])
    costs = np.array([1e-300, 40.0, 39.0, 1e-200])
    sel, info = solve(values, costs, 40.0, return_info=True)
    assert info["method"] == "exact_fallback"
    assert sel.tolist() == [True, False, True, True]  # 39 + 1e-300 + 1e-200 <= 40
    sel = solve(values, costs, 39.0)  # 39 + tiny > 39: the tiny items or item 2
    assert check_solution(values, costs, 39.0, sel) == brute_force(values, costs, 39.0) == 3.0


def test_fallback_agrees_with_the_kernel() -> None:
    rng = np.random.default_rng(5)
    for _ in range(40):
        n = int(rng.integers(1, 40))
        values = rng.integers(1, 30, n).astype(float)
        costs = rng.integers(1, 30, n) / 4.0
        budget = float(rng.uniform(0.1, 0.5) * costs.sum())
        fast = solve(values, costs, budget)
        slow = knapsack._solve_mc_exact_py(values, costs, np.arange(n), budget)
        assert exact_cost_le(costs[slow], budget)
        assert values[fast].sum() == values[slow].sum()


def test_prefilter_cases() -> None:
    values = np.array([3.0, -1.0, 0.0, 2.0, 4.0])
    costs = np.array([1.0, 0.0, 0.0, 0.0, 99.0])
    sel, info = solve(values, costs, 2.0, return_info=True)
    # free positive item taken, negative/zero-value never, too expensive never
    assert sel.tolist() == [True, False, False, True, False]
    assert info["method"] == "all_fit"
    assert info["cost"] == 1.0


def test_zero_budget_selects_only_free_positive_items() -> None:
    values = np.array([1.0, 2.0, 0.0, -3.0, 5.0])
    costs = np.array([0.0, 1.0, 0.0, 0.0, 1e-12])
    assert solve(values, costs, 0.0).tolist() == [True, False, False, False, False]
    assert solve(values, costs, 0).tolist() == [True, False, False, False, False]


def test_empty_input() -> None:
    sel, info = solve(np.array([]), np.array([]), 5.0, return_info=True)
    assert sel.shape == (0,) and sel.dtype == bool
    assert info["value"] == 0.0 and info["method"] == "empty"


def test_tie_breaking_is_deterministic_and_prefers_lower_indices() -> None:
    assert solve(np.ones(6), np.ones(6), 4.0).tolist() == [True] * 4 + [False] * 2
    assert solve(np.full(4, 2.0), np.full(4, 5.0), 10.0).tolist() == [True, True, False, False]
    # ties in efficiency: the greedy order (value / cost, then index) decides
    v = np.array([2.0, 1.0, 1.0, 2.0])
    c = np.array([2.0, 1.0, 1.0, 2.0])
    assert solve(v, c, 3.0).tolist() == [True, True, False, False]
    rng = np.random.default_rng(3)
    v = rng.integers(1, 4, 300).astype(float)
    c = rng.integers(1, 4, 300).astype(float)
    first = solve(v, c, 100.0)
    for _ in range(3):
        assert np.array_equal(solve(v, c, 100.0), first)
    assert c[first].sum() <= 100.0


@pytest.mark.parametrize("n", [1000, 5000])
def test_heavily_tied_instances_are_fast_and_exact(n: int) -> None:
    rng = np.random.default_rng(n)
    for v_set, c_set in [([1.0], [1.5]), ([1.0, 2.0], [1.5, 3.0]), ([0.7954, 1.0063], [1.7]),
                         ([0.7954, 1.0063, 0.2512], [1.5, 2.3, 1.9])]:
        values = rng.choice(v_set, n)
        costs = rng.choice(c_set, n)
        budget = float(0.1 * costs.sum()) + 0.01
        sel, info = solve(values, costs, budget, return_info=True)
        check_solution(values, costs, budget, sel)
        # cross-check with a DP on integer versions (values and costs scaled exactly)
        vi = np.round(values * 10_000).astype(np.int64)
        ci = np.round(costs * 10).astype(np.int64)
        assert np.allclose(vi / 10_000, values) and np.allclose(ci / 10, costs)
        best = dp_oracle(vi, ci, int(math.floor(budget * 10 + 1e-9)))
        assert int(vi[sel].sum()) == best
        assert info["n_states"] < 50 * n


# ---------------------------------------------------------------------------
# exactness against OR-Tools on random integer instances
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(("n", "seed", "kind"), [
    (50, 0, "uncorrelated"), (300, 1, "weak"), (1000, 2, "uncorrelated"),
    (2000, 3, "tied"), (10_000, 4, "uncorrelated"),
])
def test_matches_ortools_on_integer_instances(n: int, seed: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    costs = rng.integers(1, 60, n)
    if kind == "uncorrelated":
        values = rng.integers(1, 1001, n)
    elif kind == "weak":  # weakly correlated: value = 10 * cost +- 50
        values = np.maximum(1, 10 * costs + rng.integers(-50, 51, n))
    else:
        values = rng.integers(1, 4, n)
    budget = int(rng.uniform(0.05, 0.3) * costs.sum())
    sel, info = solve(values.astype(float), costs.astype(float), float(budget), return_info=True)
    assert int(costs[sel].sum()) <= budget
    # OR-Tools' branch and bound is slow on tied values: the textbook DP there
    oracle = dp_oracle if kind == "tied" else ortools_bb
    assert int(values[sel].sum()) == oracle(values, costs, budget)
    assert info["lp_bound"] >= info["value"]


# ---------------------------------------------------------------------------
# greedy: the 1/2-approximation
# ---------------------------------------------------------------------------


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances())
def test_greedy_is_a_half_approximation(inst) -> None:
    values, costs, budget = inst
    sel = greedy(values, costs, budget)
    value = check_solution(values, costs, budget, sel)
    opt = brute_force(values, costs, budget)
    assert value >= 0.5 * opt - 1e-9
    assert value <= opt + 1e-9
    plain = greedy(values, costs, budget, best_single=False)
    assert value >= float(values[plain].sum())


def test_greedy_best_single_item_fix() -> None:
    values = np.array([2.0, 100.0])
    costs = np.array([1.0, 100.0])  # ratio 2 vs 1: greedy takes item 0, then 100 no longer fits
    assert greedy(values, costs, 100.0, best_single=False).tolist() == [True, False]
    assert greedy(values, costs, 100.0).tolist() == [False, True]
    assert solve(values, costs, 100.0).tolist() == [False, True]


# ---------------------------------------------------------------------------
# bounds, legacy helpers, validation
# ---------------------------------------------------------------------------


def test_fractional_upper_bound_dominates_brute_force() -> None:
    rng = np.random.default_rng(11)
    for _ in range(50):
        n = int(rng.integers(1, 11))
        values = rng.integers(-2, 10, n).astype(float)
        costs = rng.integers(0, 10, n).astype(float)
        budget = float(rng.integers(0, 30))
        assert fractional_upper_bound(values, costs, budget) >= brute_force(
            values, costs, budget) - 1e-9


def test_round_costs_legacy_grid() -> None:
    weights, res = round_costs(np.array([0.0, 1.0, 2.5, 11.0]), 10.0, 16)
    assert Fraction(16) * Fraction(res) <= 10
    assert weights.tolist() == [0, 2, 4, 17]
    with pytest.raises(ValueError, match="budget must be > 0"):
        round_costs(np.array([1.0]), 0.0, 16)


def test_units_is_deprecated_and_ignored() -> None:
    with pytest.warns(DeprecationWarning, match="units"):
        sel = solve(np.ones(4), np.ones(4), 3.0, units=4096)
    assert int(sel.sum()) == 3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        solve(np.ones(4), np.ones(4), 3.0)  # no warning without units


@pytest.mark.parametrize(
    ("values", "costs", "budget", "kwargs", "match"),
    [
        ([1.0, 2.0], [1.0], 1.0, {}, r"costs must have the same shape as values \(2,\)"),
        ([[1.0]], [[1.0]], 1.0, {}, r"values must be a 1-D array"),
        ([1.0, np.nan], [1.0, 1.0], 1.0, {}, r"values must be finite, got values\[1\] = nan"),
        ([1.0, 1.0], [np.inf, 1.0], 1.0, {}, r"costs must be finite, got costs\[0\] = inf"),
        ([1.0, 1.0], [1.0, -0.5], 1.0, {}, r"costs must be >= 0, got costs\[1\] = -0.5"),
        ([1.0], [1.0], -1.0, {}, r"budget must be a finite number >= 0, got -1.0"),
        ([1.0], [1.0], float("nan"), {}, r"budget must be a finite number >= 0, got nan"),
        ([1.0], [1.0], float("inf"), {}, r"budget must be a finite number >= 0, got inf"),
        ([1.0], [1.0], "lots", {}, r"budget must be a finite number >= 0, got 'lots'"),
        ([1.0], [1.0], 1.0, {"units": 0}, r"units must be an integer >= 1, got 0"),
        ([1.0], [1.0], 1.0, {"units": 2.5}, r"units must be an integer >= 1, got 2.5"),
    ],
)
def test_validation_errors(values, costs, budget, kwargs, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        solve(np.array(values), np.array(costs), budget, **kwargs)
    if not kwargs:
        with pytest.raises(ValueError, match=match):
            greedy(np.array(values), np.array(costs), budget)
