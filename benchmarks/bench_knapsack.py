"""Benchmark policies.knapsack.solve against OR-Tools' knapsack DP solver.

Run with ``python -m benchmarks.bench_knapsack`` (or ``python benchmarks/bench_knapsack.py``).

For each N: costs ~ U[1, 10] on a 0.001 grid, utilities ~ lognormal, budget =
20 % of the total cost. Columns:

* ``solve_ms``: median wall time of :func:`solve` at the default units (after
  numba warm-up);
* ``ortools_ms``: median time of OR-Tools' KNAPSACK_DYNAMIC_PROGRAMMING_SOLVER
  on the *same rounded* integer instance (``init`` + ``solve``); skipped where
  its estimated time exceeds 10 s;
* ``ratio``: ortools_ms / solve_ms;
* ``loss_%``: utility lost by rounding, against the exact optimum of the float
  problem (OR-Tools branch and bound on the 0.001-grid integer costs, 10 s
  limit; ``n/a`` where it does not prove optimality);
* ``lp_bound_%``: ``info["rounding_bound"]`` relative to the value, an upper
  bound on the loss that needs no oracle.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
from ortools.algorithms.python import knapsack_solver as ks

if __package__ in (None, ""):  # run as a plain script
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from policies.knapsack import DEFAULT_UNITS, round_costs, solve  # noqa: E402

SIZES = (100, 900, 5_000, 20_000, 100_000)
BUDGET_FRACTION = 0.2
ORTOOLS_LIMIT_S = 10.0
VALUE_SCALE = 1e6  # utilities are scaled to integers for OR-Tools
COST_GRID = 1000  # costs are multiples of 1 / COST_GRID


def median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def make_instance(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    rng = np.random.default_rng(seed)
    cost_ticks = rng.integers(COST_GRID, 10 * COST_GRID + 1, n)
    costs = cost_ticks / COST_GRID
    values = rng.lognormal(0.0, 1.0, n)
    budget = BUDGET_FRACTION * float(costs.sum())
    return values, costs, cost_ticks, budget


def ortools_run(
    solver_type: ks.SolverType,
    values: list[int],
    weights: list[int],
    capacity: int,
    time_limit: float | None = None,
) -> tuple[int, bool]:
    solver = ks.KnapsackSolver(solver_type, "bench")
    if time_limit is not None:
        solver.set_time_limit(time_limit)
    solver.init(values, [weights], [capacity])
    best = solver.solve()
    return int(best), bool(solver.is_solution_optimal())


def main() -> None:
    # numba warm-up (compilation or cache load) outside the timings
    w_values, w_costs, _, w_budget = make_instance(50, 0)
    solve(w_values, w_costs, w_budget)

    dp = ks.SolverType.KNAPSACK_DYNAMIC_PROGRAMMING_SOLVER
    bb = ks.SolverType.KNAPSACK_MULTIDIMENSION_BRANCH_AND_BOUND_SOLVER
    ortools_cells_per_s: float | None = None
    notes: list[str] = []

    header = (
        f"{'N':>8} {'solve_ms':>10} {'ortools_ms':>11} {'ratio':>7} "
        f"{'loss_%':>8} {'lp_bound_%':>11}"
    )
    print(f"units={DEFAULT_UNITS}, budget={BUDGET_FRACTION:.0%} of total cost")
    print(header)
    print("-" * len(header))
    for n in SIZES:
        values, costs, cost_ticks, budget = make_instance(n, seed=n)
        repeats = 7 if n <= 5_000 else 3
        t_solve = median_time(partial(solve, values, costs, budget), repeats)
        sel, info = solve(values, costs, budget, return_info=True)
        value = info["value"]

        # OR-Tools DP on the same rounded instance
        weights, _ = round_costs(costs, budget, DEFAULT_UNITS)
        int_values = np.round(values * VALUE_SCALE).astype(np.int64).tolist()
        int_weights = weights.tolist()
        cells = n * DEFAULT_UNITS
        est = None if ortools_cells_per_s is None else cells / ortools_cells_per_s
        if est is not None and est > ORTOOLS_LIMIT_S:
            t_ortools = None
            notes.append(f"N={n}: OR-Tools DP skipped (estimated {est:.0f} s > 10 s)")
        else:
            run_dp = partial(ortools_run, dp, int_values, int_weights, DEFAULT_UNITS)
            t0 = time.perf_counter()
            or_value, _ = run_dp()
            first = time.perf_counter() - t0
            ortools_cells_per_s = cells / first
            # a few repeats where cheap; the single run otherwise
            t_ortools = median_time(run_dp, 3) if first < 1.0 else first
            ours = int(np.asarray(int_values)[sel].sum())
            if ours != or_value:
                notes.append(f"N={n}: MISMATCH solve={ours} ortools_dp={or_value}")

        # rounding loss against the exact float optimum (integer cost grid)
        budget_ticks = int(np.floor(budget * COST_GRID))
        bb_value, optimal = ortools_run(
            bb, int_values, cost_ticks.tolist(), budget_ticks, time_limit=ORTOOLS_LIMIT_S
        )
        if optimal:
            ours = int(np.asarray(int_values)[sel].sum())
            loss = f"{100.0 * (1.0 - ours / bb_value):8.3f}"
        else:
            loss = f"{'n/a':>8}"
            notes.append(f"N={n}: branch and bound did not prove optimality in 10 s")

        lp_bound = 100.0 * info["rounding_bound"] / value
        or_ms = f"{1e3 * t_ortools:11.1f}" if t_ortools is not None else f"{'skipped':>11}"
        ratio = f"{t_ortools / t_solve:7.1f}" if t_ortools is not None else f"{'-':>7}"
        print(f"{n:>8} {1e3 * t_solve:10.2f} {or_ms} {ratio} {loss} {lp_bound:11.3f}")
        sys.stdout.flush()
    for note in notes:
        print(note)


if __name__ == "__main__":
    main()
