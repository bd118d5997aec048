"""The "information matters" gate: does knowing more make robots faster and safer?

Runs paired episodes (same seed = same warehouse, starts, goals and crowd) with

* ``none``      — no communication: every robot knows only what it sees itself;
* ``everything``— every fresh observation to every robot, unlimited budget;
* ``oracle``    — (reference, optional) every robot believes the true human states: the bound
                  on what any communication could give,

and prints makespan, mean travel time, collisions, slowdown time and the chain of mechanisms
(blind-intersection stops, surprises, hard stops) as mean ± 95% CI, with the paired difference
"everything − none". Then two sweeps under no communication (``noise_alpha`` and ``n_walls``)
that must rise, on ``--sweep-seeds`` paired seeds (default 100): one step of either sweep moves
mean makespan by ~0.5-3 s while makespan varies by ~7 s (sd) from seed to seed, so 20 seeds
(±3 s per level) cannot order the levels; each row also shows the paired step to the previous
level. Usage::

    python -m benchmarks.gate                 # 20 + 100 seeds (~1 min on 2 cores)
    python -m benchmarks.gate --seeds 10 --no-sweeps --oracle
    python -m benchmarks.gate --markdown gate.md   # also write the tables as markdown

Seeds are the evaluation seeds 1_000_000 + k (see README, "Seeds").
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from iknap_env import to_other_robots
from iknap_env.config import EnvConfig
from iknap_env.simulation import Simulation

EVAL_SEED0 = 1_000_000
METRICS = ["makespan", "mean_travel_time", "collisions", "slowdown_time", "slowdown_corner",
           "slowdown_human", "corner_stops", "hard_stops", "surprises", "contacts", "timeout"]


def run_arm(args: tuple[int, str, dict[str, Any]]) -> dict[str, float]:
    """One episode of one arm; returns the episode metrics."""
    seed, arm, overrides = args
    extra = {"nav.oracle": True} if arm == "oracle" else {}
    budget = {"bandwidth": math.inf} if arm == "everything" else {}
    cfg = EnvConfig().replace(**{**overrides, **extra, **budget})
    sim = Simulation(cfg)
    sim.reset(np.random.default_rng(seed))
    n, m = sim.n, sim.m
    for _ in range(cfg.max_cycles):
        up = sim.uplink
        if arm == "everything":
            req = to_other_robots(up.fresh)
        else:
            req = np.zeros((n, n, m), dtype=bool)
        sim.cycle(req)
        if sim.done:
            break
    return sim.metrics(truncated=not sim.done)


def mean_ci(x: np.ndarray) -> tuple[float, float, int]:
    """Mean and 95% CI half-width (t-distribution) ignoring NaN."""
    from scipy import stats

    x = x[~np.isnan(x)]
    if x.size < 2:
        return (float(x.mean()) if x.size else float("nan")), float("nan"), int(x.size)
    half = stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return float(x.mean()), float(half), int(x.size)


def fmt(m: float, h: float) -> str:
    return f"{m:.2f} ± {h:.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20, help="paired seeds (default 20)")
    ap.add_argument("--sweep-seeds", type=int, default=100,
                    help="paired seeds of each sweep level (default 100)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed0", type=int, default=EVAL_SEED0,
                    help=f"first seed (default {EVAL_SEED0}, the evaluation range; use 0 to tune)")
    ap.add_argument("--oracle", action="store_true", help="also run the oracle reference arm")
    ap.add_argument("--no-sweeps", action="store_true", help="skip the alpha and wall sweeps")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="config overrides for all arms (flat or dotted names)")
    ap.add_argument("--markdown", default=None, help="also write the tables to this file")
    args = ap.parse_args(argv)
    if args.seeds < 2:
        ap.error(f"--seeds must be >= 2 (got {args.seeds}) to give a confidence interval")
    if args.sweep_seeds < 2:
        ap.error(f"--sweep-seeds must be >= 2 (got {args.sweep_seeds}) to give a confidence "
                 "interval")
    overrides: dict[str, Any] = {}
    for item in args.set:
        if "=" not in item:
            ap.error(f"--set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        try:
            overrides[k] = float(v) if v.replace(".", "", 1).replace("-", "", 1).isdigit() else v
        except ValueError:
            overrides[k] = v
        if isinstance(overrides[k], float) and overrides[k].is_integer() and "." not in v:
            overrides[k] = int(overrides[k])
    EnvConfig().replace(**overrides)  # validate early, with the config's own error messages
    seeds = [args.seed0 + k for k in range(args.seeds)]
    arms = ["none", "everything"] + (["oracle"] if args.oracle else [])
    lines: list[str] = []
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as ex:
        jobs = [(s, a, overrides) for s in seeds for a in arms]
        res = list(ex.map(run_arm, jobs))
        by = {a: [r for (s, aa, _), r in zip(jobs, res, strict=True) if aa == a] for a in arms}
        head = "| metric | " + " | ".join(arms) + " | everything − none (paired) |"
        lines += [f"Information gate: {args.seeds} paired seeds, default config"
                  + (f" with {overrides}" if overrides else ""), "", head,
                  "|" + "---|" * (len(arms) + 2)]
        for key in METRICS:
            vals = {a: np.array([float(r[key]) for r in by[a]]) for a in arms}
            cells = [fmt(*mean_ci(vals[a])[:2]) for a in arms]
            d = vals["everything"] - vals["none"]
            dm, dh, _ = mean_ci(d)
            verdict = "" if math.isnan(dh) else (" (apart)" if abs(dm) > dh else " (overlap)")
            lines.append(f"| {key} | " + " | ".join(cells) + f" | {fmt(dm, dh)}{verdict} |")
        if not args.no_sweeps:
            sweep_seeds = [args.seed0 + k for k in range(args.sweep_seeds)]
            sweeps = (("noise_alpha", [0.0, 0.02, 0.05, 0.1]), ("n_walls", [0, 4, 8, 12]))
            for key, values in sweeps:
                lines += ["", f"No communication, makespan vs {key} ({args.sweep_seeds} paired "
                          f"seeds each; Δ = paired difference to {key} = {values[0]}, step = "
                          "to the previous level)", "",
                          f"| {key} | makespan | Δ makespan | step | mean travel time | "
                          "Δ travel | collisions |", "|---|---|---|---|---|---|---|"]
                ref: dict[str, np.ndarray] = {}
                prev: dict[str, np.ndarray] = {}
                means = []
                for v in values:
                    jobs = [(s, "none", {**overrides, key: v}) for s in sweep_seeds]
                    rs = list(ex.map(run_arm, jobs))
                    arr = {k: np.array([float(r[k]) for r in rs])
                           for k in ("makespan", "mean_travel_time", "collisions")}
                    if not ref:
                        ref = prev = arr
                    means.append(float(np.nanmean(arr["makespan"])))
                    step = ("—" if arr is ref else
                            fmt(*mean_ci(arr["makespan"] - prev["makespan"])[:2]))
                    cells = [fmt(*mean_ci(arr["makespan"])[:2]),
                             fmt(*mean_ci(arr["makespan"] - ref["makespan"])[:2]), step,
                             fmt(*mean_ci(arr["mean_travel_time"])[:2]),
                             fmt(*mean_ci(arr["mean_travel_time"] - ref["mean_travel_time"])[:2]),
                             fmt(*mean_ci(arr["collisions"])[:2])]
                    lines.append(f"| {v} | " + " | ".join(cells) + " |")
                    prev = arr
                rises = all(b > a for a, b in zip(means, means[1:], strict=False))
                lines += ["", f"mean makespan rises with {key} at every step: "
                          + ("yes" if rises else "no")]
    lines += ["", f"wall time {time.perf_counter() - t0:.0f} s"]
    text = "\n".join(lines)
    print(text)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
