"""Selector runtime: iKnap and OCBC ``select()`` and the knapsack alone vs OR-Tools.

Realistic uplinks: a Simulation runs a few cycles with unlimited sharing through the one episode
loop (``run_selector``; so beliefs exist),
then the bandwidth of the snapshot is set to the benchmark budget (``6 * n`` by default: 60 at
n = 10, where a pairwise message costs about 1.5-3) and each selector is timed on it (median
of ``--repeats`` calls after a warm-up; utilities included). The knapsack rows time
``iknap_policies.knapsack.solve`` alone on iKnap's own instance (θ, β_ab, B; all candidates, no
pruning) and OR-Tools' dynamic-programming solver on the same instance with costs scaled to
the same integer units (``KNAPSACK_DYNAMIC_PROGRAMMING_SOLVER``).

Run: ``python -m iknap_bench.bench_selectors [--sizes 10 50] [--repeats 21] [--budget-per-robot 6]``
Goals: iKnap <= 1 ms at n = m = 10 and <= 50 ms at n = m = 50.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from iknap_bench.episode import Hooks, run_selector
from iknap_env.config import EnvConfig
from iknap_env.simulation import Simulation
from iknap_policies import OCBC, IKnap, Unlimited
from iknap_policies import knapsack as ks

__all__ = ["main", "realistic_uplink"]


def realistic_uplink(n: int, m: int, budget: float, cycles: int = 10, seed: int = 0):
    """Uplink after ``cycles`` cycles of unlimited sharing, with the budget set to ``budget``."""
    cfg = EnvConfig().replace(n_robots=n, n_humans=m, max_time_s=120.0, bandwidth=math.inf)
    if n > 20:  # room for 50 robots and 50 workers
        cfg = cfg.replace(**{"world.width": 60.0, "world.height": 40.0,
                             "humans.n_stations": 60})
    held: list[Simulation] = []
    run_selector(cfg, Unlimited(), seed, use_env=False,
                 hooks=Hooks(on_reset=lambda step: held.append(step.sim), max_cycles=cycles))
    return dataclasses.replace(held[0].uplink, bandwidth=float(budget))


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up (JIT, caches)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def _ortools_dp(values: np.ndarray, costs: np.ndarray, budget: float, units: int) -> float:
    from ortools.algorithms.python import knapsack_solver

    weights, _ = ks.round_costs(costs, budget, units)
    keep = (values > 0) & (costs <= budget)
    scale = 1e6 / max(float(values[keep].max()), 1e-12) if keep.any() else 1.0
    vals = [int(round(v * scale)) for v in values[keep]]
    w = [[int(x) for x in weights[keep]]]
    solver = knapsack_solver.KnapsackSolver(
        knapsack_solver.SolverType.KNAPSACK_DYNAMIC_PROGRAMMING_SOLVER, "bench")
    t0 = time.perf_counter()
    solver.init(vals, w, [units])
    solver.solve()
    return (time.perf_counter() - t0) * 1e3


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 50],
                        help="n = m values to benchmark")
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--budget-per-robot", type=float, default=6.0,
                        help="budget B = this * n (bandwidth units per cycle)")
    args = parser.parse_args(argv)

    rows = []
    for n in args.sizes:
        budget = args.budget_per_robot * n
        up = realistic_uplink(n, n, budget)
        ik = IKnap()
        oc = OCBC(seed=0)
        t_ik = _median_ms(functools.partial(ik.select, up), args.repeats)
        info = dict(ik.last_info)
        t_oc = _median_ms(functools.partial(oc.select, up), max(5, args.repeats // 3))
        oinfo = dict(oc.last_info)
        u = ik.utilities(up)
        theta, cost = u["theta"], u["cost"]
        t_ks = _median_ms(functools.partial(ks.solve, theta, cost, budget), args.repeats)
        t_or = statistics.median(
            _ortools_dp(theta, cost, budget, ks.DEFAULT_UNITS) for _ in range(5))
        rows.append((n, budget, info, t_ik, oinfo, t_oc, t_ks, t_or))

    head = (f"{'n=m':>4} {'B':>6} {'cands':>6} {'dp':>5} {'sel':>4} {'iKnap ms':>9} "
            f"{'items':>6} {'sel':>4} {'OCBC ms':>8} {'knap ms':>8} {'OR-DP ms':>9} "
            f"{'OR/ours':>8}")
    print(head)
    print("-" * len(head))
    for n, budget, info, t_ik, oinfo, t_oc, t_ks, t_or in rows:
        print(f"{n:>4} {budget:>6.0f} {info['n_candidates']:>6} {info['n_knapsack']:>5} "
              f"{info['n_selected']:>4} {t_ik:>9.3f} {oinfo['n_items']:>6} "
              f"{oinfo['n_selected']:>4} {t_oc:>8.3f} {t_ks:>8.3f} {t_or:>9.3f} "
              f"{t_or / max(t_ks, 1e-9):>8.1f}")
    print("\niKnap ms: select() incl. utilities and pruning; knap ms: knapsack.solve alone on "
          "all candidates;\nOR-DP ms: OR-Tools DP solver on the same rounded instance "
          f"({ks.DEFAULT_UNITS} units).")


if __name__ == "__main__":
    main()
