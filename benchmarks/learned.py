"""The learned selectors' report: shipped checkpoints against the hand-made ones, and the
learning curves of the training runs.

    python -m iknap_bench.learned --seeds 100 --workers 2 --out docs/learned

1. **Evaluation table.** ``ppo_knapsack`` and ``ppo`` (the checkpoints shipped in the package,
   or ``--policies`` to name others) against ``aoi``, ``iknap``, ``random_pairwise`` and
   ``none`` at the default config on evaluation seeds ``EVAL_SEED_BASE + i``, ``i < --seeds``,
   every policy on the same seeds; means with 95% t-intervals and paired differences (the
   learned selectors' goals: beat random pairwise with the interval apart, not be
   worse than iKnap, beat iKnap, beat AoI). Episodes go to ``OUT/episodes.jsonl`` one line at a
   time (fsync'd), so an interrupted run keeps every finished episode and a rerun skips them.
2. **Learning curves.** Every training folder under ``--runs`` (default ``OUT/runs``; each a
   copy of a training run's ``eval.csv`` + ``config.json``, see docs/learned.md) gives one curve of
   the deterministic policy's mean makespan / travel time over the 10 curve seeds against
   timesteps; per method the curves of the training seeds are averaged (mean ± 95% t-interval
   over training seeds) and plotted (``OUT/curves.png``); the table gives the first (warm start)
   and the last point and their paired difference over training seeds.

Writes ``OUT/report.md`` (docs/learned.md's tables are copied from it by
``python -m iknap_bench.readme``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from iknap_bench.report import describe, format_ci, paired_stats
from iknap_bench.runner import Experiment, Job, JsonlLog, Pool, by_arm, pending, run_jobs
from iknap_env.config import EVAL_SEED_BASE
from iknap_env.metrics import label

__all__ = ["DEFAULT_POLICIES", "GOALS", "main"]

DEFAULT_POLICIES = ("ppo_knapsack", "ppo", "aoi", "iknap", "random_pairwise", "none")
METRICS = ("makespan", "mean_travel_time", "collisions", "hard_stops", "messages_delivered",
           "messages_dropped")
#: the metrics of the paired and the team-size tables
PAIRED = ("makespan", "mean_travel_time", "collisions")
#: (learned, other): the paired differences ``other - learned`` that decide the goals
GOALS = (("random_pairwise", "beats random pairwise"), ("iknap", "vs iKnap"),
         ("aoi", "vs AoI (the best hand-made selector)"))


def _key(job: Job) -> str:
    return f"{job.policy}|{job.seed}|{job.point}"


def _labels(job: Job) -> dict[str, Any]:
    return {"policy": job.policy, "seed": job.seed, "size": job.point}


def _run(policies: Sequence[str], seeds: Sequence[int], log_path: Path, workers: int,
         size: str = "") -> dict[str, list[dict[str, Any]]]:
    """Every policy on every seed at ``size`` ("NxM"; "" = the default), resumable through
    the episode log (one fsync'd JSON line per finished episode, keyed policy|seed|size)."""
    config: dict[str, Any] = {}
    if size:
        n, m = (int(v) for v in size.split("x"))
        config = {"n_robots": n, "n_humans": m}
    jobs = Experiment(arms={p: (p, {}) for p in policies}, seeds=seeds, points={size: config},
                      record=METRICS, key=_key, labels=_labels).jobs()
    with JsonlLog(log_path) as log:
        run_jobs(pending(jobs, log), log, Pool(workers=workers))
    return by_arm(log, jobs)


# ------------------------------------------------------------------------------ curves
def read_curves(runs: Path) -> dict[str, list[dict[str, Any]]]:
    """method -> one record per training run: seed, timesteps [T], and per metric [T].

    A run is a folder with ``eval.csv``; a finished one also has ``config.json`` (method, seed,
    wall time, speed). A run stopped before the end (no ``config.json``) is read from its
    folder name ``METHOD_sSEED`` and marked ``finished = False``.
    """
    out: dict[str, list[dict[str, Any]]] = {}
    for folder in sorted(p for p in runs.glob("*") if (p / "eval.csv").is_file()):
        if (folder / "config.json").is_file():
            record = json.loads((folder / "config.json").read_text())
            finished = True
        else:
            method, sep, seed = folder.name.rpartition("_s")
            if not sep or not seed.isdigit():
                continue
            record, finished = {"method": method, "seed": int(seed)}, False
        with open(folder / "eval.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        if not rows:
            continue
        curve: dict[str, Any] = {"seed": record["seed"], "folder": folder.name,
                                 "finished": finished, "wall_s": record.get("wall_s"),
                                 "steps_per_s": record.get("ppo_agent_steps_per_s"),
                                 "timesteps": np.array([int(r["timesteps"]) for r in rows])}
        for k in ("makespan", "mean_travel_time", "collisions"):
            curve[k] = np.array([float(r[k]) if r[k] != "" else math.nan for r in rows])
        out.setdefault(record["method"], []).append(curve)
    return out


def _plot_curves(curves: Mapping[str, list[dict[str, Any]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key in zip(axes, ("makespan", "mean_travel_time"), strict=True):
        for method, runs in curves.items():
            T = min(len(r["timesteps"]) for r in runs)
            t = runs[0]["timesteps"][:T] / 1e6
            ys = np.array([r[key][:T] for r in runs])
            mean = ys.mean(axis=0)
            half = np.array([describe(ys[:, j].tolist()).ci95 for j in range(T)])
            line, = ax.plot(t, mean, marker=".", lw=2,
                            label=f"{method} (mean of {len(runs)} training seeds)")
            if len(runs) > 1:
                ax.fill_between(t, mean - half, mean + half, alpha=0.2, color=line.get_color())
            for r in runs:  # every run, as far as it got
                ax.plot(r["timesteps"] / 1e6, r[key], lw=0.6, alpha=0.5,
                        color=line.get_color())
        ax.set_xlabel("PPO timesteps (millions of agent transitions)")
        ax.set_ylabel(f"{label(key)}, mean over the curve seeds")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Learning curves: deterministic policy on 10 evaluation seeds "
                 "(band: 95% interval over training seeds)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _curve_lines(curves: Mapping[str, list[dict[str, Any]]]) -> list[str]:
    """Per method: warm start (first point) and end, over the training seeds, at the last
    timestep that every run reached; wall time and speed of the finished runs."""
    lines = ["| method | training seeds | up to timesteps | wall (min) | agent-steps/s | "
             "makespan at warm start | makespan at end | end − start | travel at warm start | "
             "travel at end | end − start |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for method, runs in curves.items():
        T = min(len(r["timesteps"]) for r in runs)
        cells = [method, ", ".join(str(r["seed"]) + ("" if r["finished"] else " (stopped)")
                                   for r in runs),
                 f"{int(runs[0]['timesteps'][T - 1]):,}",
                 "/".join(f"{r['wall_s'] / 60:.0f}" for r in runs if r["finished"]) or "–",
                 "/".join(f"{r['steps_per_s']:.0f}" for r in runs if r["finished"]) or "–"]
        for key in ("makespan", "mean_travel_time"):
            first = [float(r[key][0]) for r in runs]
            last = [float(r[key][T - 1]) for r in runs]
            s0, s1 = describe(first), describe(last)
            d = describe([b - a for a, b in zip(first, last, strict=True)])
            cells += [format_ci(s.mean, s.ci95, 2) for s in (s0, s1, d)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


# ------------------------------------------------------------------------------ main
def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m iknap_bench.learned", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=100, help="evaluation seeds (default 100)")
    ap.add_argument("--policies", nargs="+", default=list(DEFAULT_POLICIES))
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=Path("docs/learned"))
    ap.add_argument("--runs", type=Path, default=None,
                    help="folder of training runs for the curves (default OUT/runs)")
    ap.add_argument("--sizes", nargs="*", default=[], metavar="NxM",
                    help="other team sizes (robots x workers) for the size table")
    ap.add_argument("--size-seeds", type=int, default=30)
    ap.add_argument("--size-policies", nargs="+",
                    default=["ppo_knapsack", "ppo", "aoi", "random_pairwise"])
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error(f"--workers {args.workers} is invalid; allowed: an integer >= 1")
    if args.seeds < 2 or args.size_seeds < 2:
        ap.error(f"--seeds and --size-seeds must be >= 2, got {args.seeds}, {args.size_seeds}")
    for size in args.sizes:
        n, x, m = size.partition("x")
        if not (x and n.isdigit() and m.isdigit() and int(n) >= 2 and int(m) >= 1):
            ap.error(f"--sizes takes NxM with N >= 2 robots and M >= 1 workers, got {size!r}")
    from iknap_bench.episode import make_selector

    for p in args.policies:  # fail fast: a bad name or checkpoint before any episode
        try:
            make_selector(p)
        except ValueError as exc:
            ap.error(f"policy {p!r}: {exc}")
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = [EVAL_SEED_BASE + i for i in range(args.seeds)]
    t0 = time.perf_counter()
    rows = _run(args.policies, seeds, args.out / "episodes.jsonl", args.workers)
    cmd = "python -m iknap_bench.learned " + shlex.join(
        list(argv) if argv is not None else sys.argv[1:])
    md = ["# Learned selectors", "",
          f"Default config (world v1), evaluation seeds {seeds[0]} … {seeds[-1]} "
          f"({len(seeds)}), every policy on the same seeds; mean ± 95% t-interval. "
          f"Command: `{cmd}`.", "",
          "## Evaluation", "",
          "| policy | " + " | ".join(label(k) for k in METRICS) + " | timeouts |",
          "|---|" + "---|" * (len(METRICS) + 1)]
    for p in args.policies:
        stats = [describe(r[k] for r in rows[p]) for k in METRICS]
        cells = [format_ci(s.mean, s.ci95, 0 if k.startswith("messages") else 2)
                 for k, s in zip(METRICS, stats, strict=True)]
        md.append(f"| {p} | " + " | ".join(cells)
                  + f" | {sum(bool(r['timeout']) for r in rows[p])} |")
    learned = [p for p in args.policies if p.split(":")[0] in ("ppo", "ppo_knapsack")]
    md += ["", "Paired by seed, *other − learned* (positive: the learned selector is faster / "
           "collides less); “apart” when the 95% interval excludes 0.", "",
           "| learned | other | " + " | ".join(label(k) for k in PAIRED) + " |",
           "|---|---|---|---|---|"]
    for lp in learned:
        same_method = [q for q in learned if q != lp and q.split(":")[0] == lp.split(":")[0]]
        for other in [g for g, _label in GOALS] + same_method:
            if other not in rows:
                continue
            cells = []
            for k in PAIRED:
                d = paired_stats(rows[other], rows[lp], k)
                cells.append(format_ci(d.mean, d.ci95, 2) + (
                    " (apart)" if math.isfinite(d.ci95) and abs(d.mean) > d.ci95 else ""))
            md.append(f"| {lp} | {other} | " + " | ".join(cells) + " |")
    if args.sizes:
        size_seeds = [EVAL_SEED_BASE + i for i in range(args.size_seeds)]
        md += ["", "## Other team sizes (the same checkpoints)", "",
               f"Evaluation seeds {size_seeds[0]} … {size_seeds[-1]} ({len(size_seeds)}); "
               "the checkpoints were trained at 12 + 18 only.", "",
               "| robots + workers | policy | " + " | ".join(label(k) for k in PAIRED) + " | "
               "random pairwise − policy, makespan | random pairwise − policy, travel |",
               "|---|---|---|---|---|---|---|"]
        for size in args.sizes:
            srows = _run(args.size_policies, size_seeds, args.out / "episodes.jsonl",
                         args.workers, size)
            for p in args.size_policies:
                cells = [format_ci(s.mean, s.ci95, 2) for s in (
                    describe(r[k] for r in srows[p])
                    for k in PAIRED)]
                for k in ("makespan", "mean_travel_time"):
                    if p == "random_pairwise" or "random_pairwise" not in srows:
                        cells.append("")
                        continue
                    d = paired_stats(srows["random_pairwise"], srows[p], k)
                    cells.append(format_ci(d.mean, d.ci95, 2)
                                 + (" (apart)" if abs(d.mean) > d.ci95 else ""))
                md.append(f"| {size.replace('x', ' + ')} | {p} | " + " | ".join(cells) + " |")
    runs = args.runs or args.out / "runs"
    curves = read_curves(runs) if runs.is_dir() else {}
    if curves:
        _plot_curves(curves, args.out / "curves.png")
        md += ["", "## Learning curves", "",
               f"From the training runs in `{runs}` (each run's `eval.csv`: the deterministic "
               "policy on 10 curve seeds ≥ 1,900,000, disjoint from the table's seeds, at the "
               "start of PPO — right after the warm start — and every 150,000 timesteps). "
               "Intervals over training seeds.", "", *_curve_lines(curves), "",
               "## Plot", "", "![learning curves](curves.png)"]
    wall = time.perf_counter() - t0
    md += ["", f"Wall time of this run: {wall / 60:.1f} min for the episodes not already in "
           "`episodes.jsonl` (the log makes reruns resumable)."]
    (args.out / "report.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
