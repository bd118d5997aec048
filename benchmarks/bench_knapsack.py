"""Benchmark the exact knapsacks against OR-Tools' branch and bound, and iKnap's select().

Run with ``python -m iknap_bench.bench_knapsack`` (or ``python benchmarks/bench_knapsack.py``).

1. **Random integer instances**, N = 100, 1,000, 10,000: costs ~ U{1..59}, budget 10 % of the
   total cost; values uncorrelated (U{1..1000}) and tied (U{1..3}, costs U{1..3}); and
   "tied reals" at N = 1,000 (three real θ levels, three real β levels: OR-Tools' branch and
   bound typically runs into its time limit there).
2. **Instances recorded from real iKnap episodes** at 10 robots + 10 workers and 50 + 50:
   every cycle of an episode run by iKnap, θ and β_ab from ``IKnap().utilities(uplink)``
   (all candidates, no pruning), at the default budget (B = 60) and with
   ``comm.beta_dist = 0`` (integer costs: every β is 1 or 1 + occlusion, heavily tied).
   For OR-Tools the costs are scaled to integers exactly where they are integers, else on a
   1e-6 grid, and θ to integers on a 1e-9 grid (so its optimum is of a slightly different
   problem there: only its time is comparable; ours is exact for the real costs).

For each family: ``ours_ms`` (median ``knapsack.solve`` call, validation included),
``ortools_ms`` (median ``init`` + ``solve`` of KNAPSACK_MULTIDIMENSION_BRANCH_AND_BOUND_SOLVER,
list conversion excluded) with a time limit of ``--ortools-limit`` s per call, the ratio
``ours / ortools`` (median over instances; goal <= 1) and how often OR-Tools hit its limit.
Then iKnap's and iknap_mc's ``select()`` median ms (utilities included) at 10 + 10 and 50 + 50
(goals <= 1 ms and <= 50 ms for iKnap).
"""

from __future__ import annotations

import argparse
import functools
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from ortools.algorithms.python import knapsack_solver as ks

if __package__ in (None, ""):  # run as a plain script
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from iknap_bench.episode import Hooks, run_selector  # noqa: E402
from iknap_env.config import EnvConfig  # noqa: E402
from iknap_policies import IKnap, IKnapMC  # noqa: E402
from iknap_policies.knapsack import solve, solve_mc  # noqa: E402

__all__ = ["main", "record_episode", "random_instances"]

Instance = tuple[np.ndarray, np.ndarray, float]


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def random_instances(n: int, kind: str, count: int, seed: int = 0) -> list[Instance]:
    out = []
    for k in range(count):
        rng = np.random.default_rng([seed, n, k])
        if kind == "tied":
            costs = rng.integers(1, 4, n)
            values = rng.integers(1, 4, n)
        elif kind == "tied reals":  # three θ levels, three β levels (as in fresh episodes)
            values = rng.choice([0.7954, 1.0063, 0.2512], n)
            costs = rng.choice([1.5, 2.3, 1.9], n)
            out.append((values, costs, float(0.1 * costs.sum()) + 0.01))
            continue
        else:
            costs = rng.integers(1, 60, n)
            values = rng.integers(1, 1001, n)
        out.append((values.astype(float), costs.astype(float), float(int(0.1 * costs.sum()))))
    return out


def _config(n: int, beta_dist: float | None) -> EnvConfig:
    cfg = EnvConfig().replace(n_robots=n, n_humans=n, max_time_s=60.0)
    if n > 20:  # room for 50 robots and 50 workers (as iknap_bench.bench_selectors)
        cfg = cfg.replace(**{"world.width": 60.0, "world.height": 40.0,
                             "humans.n_stations": 60})
    if beta_dist is not None:
        cfg = cfg.replace(**{"comm.beta_dist": beta_dist})
    return cfg


def record_episode(n: int, cycles: int, beta_dist: float | None = None, seed: int = 0,
                   ) -> tuple[list[Instance], list]:
    """(θ, β, B) of every cycle of an iKnap episode (up to ``cycles``), and the uplinks; the
    episode runs through the one episode loop (``run_selector``)."""
    inst, ups = [], []

    class Recording(IKnap):
        def select(self, up):
            u = self.utilities(up)
            inst.append((u["theta"].copy(), u["cost"].copy(), float(up.bandwidth)))
            ups.append(up)
            return super().select(up)

    run_selector(_config(n, beta_dist), Recording(), seed, use_env=False,
                 hooks=Hooks(max_cycles=cycles))
    return inst, ups


def _to_int(x: np.ndarray, grid: float) -> list[int]:
    if np.all(x == np.round(x)):
        return [int(v) for v in x]
    return [int(round(v / grid)) for v in x]


def _ortools(values: list[int], weights: list[int], cap: int, limit: float,
             ) -> tuple[float, bool]:
    solver = ks.KnapsackSolver(ks.SolverType.KNAPSACK_MULTIDIMENSION_BRANCH_AND_BOUND_SOLVER,
                               "bench")
    solver.set_time_limit(limit)
    t0 = time.perf_counter()
    solver.init(values, [weights], [cap])
    solver.solve()
    return (time.perf_counter() - t0) * 1e3, bool(solver.is_solution_optimal())


def compare(name: str, instances: list[Instance], limit: float, repeats: int) -> None:
    ratios, ours_all, or_all, limited, mism = [], [], [], 0, 0
    for values, costs, budget in instances:
        keep = (values > 0) & (costs <= budget)
        t_ours = _median_ms(functools.partial(solve, values, costs, budget), repeats)
        sel = solve(values, costs, budget)
        vi = _to_int(values[keep], 1e-9)
        ci = _to_int(costs[keep], 1e-6)
        integer = np.all(costs == np.round(costs)) and np.all(values == np.round(values))
        cap = int(budget) if np.all(costs == np.round(costs)) else int(budget / 1e-6)
        runs = [_ortools(vi, ci, cap, limit)]
        if runs[0][1] and runs[0][0] < 200.0:  # repeat only the quick ones
            runs += [_ortools(vi, ci, cap, limit) for _ in range(max(0, min(repeats, 3) - 1))]
        t_or = statistics.median(r[0] for r in runs)
        if not all(r[1] for r in runs):
            limited += 1
        elif integer:
            solver = ks.KnapsackSolver(
                ks.SolverType.KNAPSACK_MULTIDIMENSION_BRANCH_AND_BOUND_SOLVER, "check")
            solver.init(vi, [ci], [cap])
            if int(solver.solve()) != int(values[sel].sum()):
                mism += 1
        ours_all.append(t_ours)
        or_all.append(t_or)
        ratios.append(t_ours / max(t_or, 1e-6))
    n_med = int(statistics.median(int(((v > 0) & (c <= b)).sum()) for v, c, b in instances))
    lim = f"{limited}/{len(instances)}"
    print(f"{name:<28} {n_med:>6} {statistics.median(ours_all):>9.3f} "
          f"{statistics.median(or_all):>11.3f} {statistics.median(ratios):>8.3f} "
          f"{max(ratios):>8.3f} {lim:>8} {mism:>5}")
    sys.stdout.flush()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=5, help="random instances per size")
    parser.add_argument("--cycles", type=int, default=30, help="recorded cycles per episode")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--ortools-limit", type=float, default=2.0,
                        help="OR-Tools time limit per call [s]")
    args = parser.parse_args(argv)

    # numba warm-up (compilation or cache load) outside the timings
    solve(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 3.0]), 3.5)
    solve_mc(np.array([1.0, 2.0]), np.array([1.0, 2.0]), np.array([0, 0]), 1.5)

    head = (f"{'instances':<28} {'N':>6} {'ours_ms':>9} {'ortools_ms':>11} {'ratio':>8} "
            f"{'max':>8} {'limit':>8} {'diff':>5}")
    print("knapsack.solve vs OR-Tools branch and bound (medians; ratio = ours / OR-Tools,")
    print(f"goal <= 1; 'limit': calls where OR-Tools hit its {args.ortools_limit:g} s limit; "
          "'diff': optimum differs)")
    print(head)
    print("-" * len(head))
    for n in (100, 1_000, 10_000):
        for kind in ("uncorrelated", "tied"):
            count = args.count if n < 10_000 else max(2, args.count // 2)
            compare(f"random {kind} N={n}", random_instances(n, kind, count), args.ortools_limit,
                    args.repeats if n < 10_000 else 3)
    compare("random tied reals N=1000", random_instances(1_000, "tied reals", 2),
            args.ortools_limit, args.repeats)
    recorded = {}
    for n in (10, 50):
        for beta_dist, label in ((None, "default costs"), (0.0, "beta_dist=0")):
            inst, ups = record_episode(n, args.cycles, beta_dist)
            recorded[(n, label)] = ups
            compare(f"iKnap {n}+{n} {label}", inst, args.ortools_limit, args.repeats)

    print("\nselect() median ms, utilities included (goals for iKnap: <= 1 ms at 10 + 10, "
          "<= 50 ms at 50 + 50)")
    print(f"{'episode':<28} {'iknap':>8} {'iknap_mc':>9} {'mc/iknap value':>15}")
    for (n, label), ups in recorded.items():
        ik, mc = IKnap(), IKnapMC()
        ik.select(ups[0])
        mc.select(ups[0])
        t_ik, t_mc, ratio = [], [], []
        for up in ups:
            t_ik.append(_median_ms(functools.partial(ik.select, up), 3))
            t_mc.append(_median_ms(functools.partial(mc.select, up), 3))
            if ik.last_info["value"] > 0:
                ratio.append(mc.last_info["value"] / ik.last_info["value"])
        print(f"{f'{n}+{n} {label}':<28} {statistics.median(t_ik):>8.3f} "
              f"{statistics.median(t_mc):>9.3f} {statistics.median(ratio):>15.3f}")


if __name__ == "__main__":
    main()
