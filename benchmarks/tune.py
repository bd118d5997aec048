"""Fair tuning: every parameterised selector gets the same budget, on the same training seeds.

Each of ``aoi``, ``iknap`` and ``ocbc`` is evaluated at ``--budget`` settings (default 8): its
paper-faithful default first, then ``budget - 1`` settings drawn at random (``--seed``) from
its search space below, the same number for every selector. Each setting runs on the same
training seeds (``--seeds`` per point, from ``--seed0``, below ``EVAL_SEED_BASE``) at the same
tuning points (one per scenario family: ``v1``, ``paper``, ``lifelong``). The objective is the
panel's first primary metric relative to no communication at the same point and seed, averaged
over the points (lower is better):

* one-shot scenarios: mean travel time / none's mean travel time;
* lifelong: none's throughput / throughput.

The best setting (lowest objective) of each selector is written to
``policies/tuned/<name>.json`` (``NAME:tuned`` in every policy string), with the objective of
every tried setting, the seeds, the points and the command, and the per-episode log
(``--log``, resumable) is kept for the record::

    python -m iknap_bench.tune --out docs/tuning              # ≈ 10 min on 2 cores

Search spaces (log-uniform where a scale is unknown; the defaults are the paper's / the
selector's documented ones):

* ``iknap``: p1, p2 ∈ [0.1, 10] (log), kappa_ref ∈ [2, 200] nats (log), horizon_s ∈ [2, 10] s
  (the paper's best was about 7 s), unseen_only ∈ {False, True}, multiple-choice ∈ {False, True}
  (``iknap_mc``: at most one message per receiver and worker);
* ``aoi``: age_cap_s ∈ [2, 20] s, relevance_m ∈ [1, 10] m, lookahead_s ∈ [2, 10] s (log);
* ``ocbc``: eps0 ∈ [0.1, 0.8], eps_l ∈ [0.1, 0.6], w_miss ∈ [0.5, 5] (log), w_fa ∈ [0.25, 4]
  (log), conflict_margin ∈ [0.05, 0.5] m.

Tuning never sees an evaluation seed, and nothing about the world is changed here.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import iknap_policies
from iknap_bench.episode import EVAL_SEED_BASE
from iknap_bench.runner import Experiment, Job, JsonlLog, Pool, pending, redigest, run_jobs
from iknap_bench.warmup import warm_for
from iknap_env import scenarios

__all__ = ["SPACES", "POINTS", "settings", "objective", "main"]

#: The tuning points: one per scenario family (config dicts for run_episode).
POINTS: dict[str, dict[str, Any]] = {
    "v1": {"scenario": "v1"},
    "paper": {"scenario": "paper"},
    "lifelong": {"scenario": "lifelong"},
}


def _log_uniform(lo: float, hi: float) -> Callable[[np.random.Generator], float]:
    return lambda rng: float(round(math.exp(rng.uniform(math.log(lo), math.log(hi))), 4))


def _uniform(lo: float, hi: float) -> Callable[[np.random.Generator], float]:
    return lambda rng: float(round(rng.uniform(lo, hi), 4))


def _choice(*values: Any) -> Callable[[np.random.Generator], Any]:
    return lambda rng: values[int(rng.integers(len(values)))]


#: selector -> parameter -> sampler. ``mc`` is iKnap's multiple-choice switch (``iknap_mc``).
SPACES: dict[str, dict[str, Callable[[np.random.Generator], Any]]] = {
    "iknap": {"p1": _log_uniform(0.1, 10), "p2": _log_uniform(0.1, 10),
              "kappa_ref": _log_uniform(2, 200), "horizon_s": _uniform(2, 10),
              "unseen_only": _choice(False, True), "mc": _choice(False, True)},
    "aoi": {"age_cap_s": _uniform(2, 20), "relevance_m": _uniform(1, 10),
            "lookahead_s": _log_uniform(2, 10)},
    "ocbc": {"eps0": _uniform(0.1, 0.8), "eps_l": _uniform(0.1, 0.6),
             "w_miss": _log_uniform(0.5, 5), "w_fa": _log_uniform(0.25, 4),
             "conflict_margin": _uniform(0.05, 0.5)},
}


def policy_string(selector: str, params: Mapping[str, Any]) -> str:
    """``iknap`` + {p1: 2, mc: True} -> ``"iknap_mc:p1=2"`` (the default: the bare name)."""
    params = dict(params)
    name = selector
    if selector == "iknap" and params.pop("mc", False):
        name = "iknap_mc"
    params.pop("mc", None)
    args = ",".join(f"{k}={params[k]!r}" for k in sorted(params))
    return f"{name}:{args}" if args else name


def settings(selector: str, budget: int, seed: int) -> list[dict[str, Any]]:
    """The default ({}) and ``budget - 1`` random settings of ``selector`` (seeded)."""
    rng = np.random.default_rng([seed, sorted(SPACES).index(selector)])
    out: list[dict[str, Any]] = [{}]
    for _ in range(budget - 1):
        out.append({k: draw(rng) for k, draw in sorted(SPACES[selector].items())})
    return out


def _primary(point: Mapping[str, Any]) -> str:
    return "throughput" if scenarios.get(point.get("scenario", "v1")).lifelong \
        else "mean_travel_time"


def objective(rows: Mapping[tuple[str, int], Mapping[str, Any]],
              none: Mapping[tuple[str, int], Mapping[str, Any]]) -> float:
    """Mean over (point, seed) of the primary metric relative to none's (lower is better):
    the setting's and none's rows keyed by (point, seed)."""
    ratios = []
    for (point, seed), row in rows.items():
        key = _primary(POINTS[point])
        ref = float(none[(point, seed)][key])
        val = float(row[key])
        r = val / ref if key != "throughput" else ref / val
        ratios.append(r if math.isfinite(r) else math.inf)
    # per point first, then over points: every point weighs the same
    by_point: dict[str, list[float]] = {}
    for (point, _), r in zip(rows, ratios, strict=True):
        by_point.setdefault(point, []).append(r)
    return float(np.mean([np.mean(v) for v in by_point.values()]))


#: what a tuning episode's row keeps (with timeout, error and the digest of what it ran)
RECORD = ("mean_travel_time", "throughput", "collisions", "makespan")


def _key(job: Job) -> str:
    return json.dumps([job.policy, dict(job.config), job.seed], sort_keys=True)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m iknap_bench.tune", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--selectors", nargs="*", default=sorted(SPACES), choices=sorted(SPACES))
    ap.add_argument("--budget", type=int, default=8, help="settings per selector (default 8)")
    ap.add_argument("--seeds", type=int, default=12, help="training seeds per point (default 12)")
    ap.add_argument("--seed0", type=int, default=100_000, help="first training seed")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random settings")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=Path("docs/tuning"),
                    help="folder of the log and the report (default docs/tuning)")
    ap.add_argument("--write", type=Path, default=iknap_policies.TUNED_DIR,
                    help="folder of the tuned settings (default: iknap_policies' tuned/)")
    ap.add_argument("--redigest", action="store_true",
                    help="only stamp the current digest into the log's stale rows, after "
                    "re-running one per distinct config and policy and finding it unchanged "
                    "(e.g. after a new config field whose default changes nothing); refused "
                    "if any differs. Runs no tuning and writes no report")
    args = ap.parse_args(argv)
    if args.budget < 1 or args.seeds < 2:
        ap.error("--budget must be >= 1 and --seeds >= 2")
    if args.workers < 1:
        ap.error(f"--workers {args.workers} is invalid; allowed: an integer >= 1")
    if args.seed0 + args.seeds > EVAL_SEED_BASE:
        ap.error(f"tuning seeds must stay below EVAL_SEED_BASE = {EVAL_SEED_BASE}")
    seeds = list(range(args.seed0, args.seed0 + args.seeds))
    command = "python -m iknap_bench.tune " + shlex.join(argv if argv is not None
                                                          else sys.argv[1:])
    args.out.mkdir(parents=True, exist_ok=True)
    arms: list[tuple[str, str, dict[str, Any]]] = [("none", "none", {})]
    for sel in args.selectors:
        for params in settings(sel, args.budget, args.seed):
            arms.append((sel, policy_string(sel, params), params))
    # a logged row is reused only while its digest (resolved config and policy) still matches
    jobs = Experiment(arms={pol: (pol, {}) for _, pol, _ in arms}, seeds=seeds, points=POINTS,
                      record=RECORD, key=_key, digest=True).jobs()
    if args.redigest:
        try:
            n, checked = redigest(jobs, args.out / "tuning.jsonl", Pool(workers=args.workers))
        except ValueError as exc:
            ap.error(str(exc))
        print(f"{n} stale logged rows now carry the current digest ({checked} of them re-ran "
              "equal to their logged rows first)")
        return 0
    try:
        log = JsonlLog(args.out / "tuning.jsonl")
    except ValueError as exc:
        ap.error(str(exc))
    todo = pending(jobs, log)
    print(f"warm-up {warm_for([pol for _, pol, _ in arms], list(POINTS.values())):.0f} s",
          flush=True)
    t0 = time.perf_counter()
    print(f"tuning {args.selectors}: {args.budget} settings each, {len(POINTS)} points x "
          f"{len(seeds)} training seeds; {len(todo)} of {len(jobs)} episodes to run", flush=True)
    ran = [0]

    def progress(job: Job, row: Mapping[str, Any]) -> None:
        ran[0] += 1
        if ran[0] % 50 == 0 or ran[0] == len(todo):
            print(f"  {ran[0]}/{len(todo)} episodes, {time.perf_counter() - t0:.0f} s",
                  flush=True)

    with log:
        run_jobs(todo, log, Pool(workers=args.workers, warm=False), on_row=progress)
    point_names = list(POINTS)

    def rows_of(pol: str) -> dict[tuple[str, int], dict[str, Any]]:
        out = {}
        for pname in point_names:
            for s in seeds:
                row = log.done[_key(Job("", pol, POINTS[pname], s))]
                if row.get("error"):
                    raise RuntimeError(f"{pol} at {pname} seed {s} failed: {row['error']}")
                out[(pname, s)] = row
        return out

    none = rows_of("none")
    lines = [f"# Tuning ({args.budget} settings per selector, {len(seeds)} training seeds "
             f"{seeds[0]}..{seeds[-1]} at each of {', '.join(point_names)})", "",
             f"`{command}`", "",
             "Objective: primary metric relative to none (mean travel time / none's; "
             "lifelong: none's throughput / throughput), mean over points; lower is better.", ""]
    args.write.mkdir(parents=True, exist_ok=True)
    for sel in args.selectors:
        tried = [(obj, pol, params) for arm_sel, pol, params in arms if arm_sel == sel
                 for obj in [objective(rows_of(pol), none)]]
        best = min(tried, key=lambda t: t[0])
        name, kwargs = _parse(best[1])
        record = {"selector": sel, "policy": name, "kwargs": kwargs, "objective": best[0],
                  "default_objective": tried[0][0], "budget": args.budget,
                  "points": POINTS, "seeds": [seeds[0], seeds[-1]], "command": command,
                  "tried": [{"policy": p, "objective": o} for o, p, _ in tried]}
        (args.write / f"{sel}.json").write_text(json.dumps(record, indent=2) + "\n")
        lines += [f"## {sel}", "", "| setting | objective |", "|---|---|"]
        lines += [f"| `{p}`{' (default)' if i == 0 else ''}{' **best**' if p == best[1] else ''} "
                  f"| {o:.4f} |" for i, (o, p, _) in enumerate(tried)]
        lines.append("")
        print(f"{sel}: best {best[1]} (objective {best[0]:.4f}; default {tried[0][0]:.4f})")
    lines.append(f"wall time {time.perf_counter() - t0:.0f} s")
    (args.out / "tuning.md").write_text("\n".join(lines) + "\n")
    return 0


def _parse(spec: str) -> tuple[str, dict[str, Any]]:
    from iknap_bench.episode import parse_policy

    return parse_policy(spec)


if __name__ == "__main__":
    raise SystemExit(main())
