"""The gate: does information matter here, and does *which* information is sent matter?

Paired episodes (same seed = same warehouse, starts, goals, crowd and sensor noise) at the
default config (or ``--scenario v0`` / ``--set``), on evaluation seeds. Three parts:

1. **Selection** (does *which* message is sent matter? — the acceptance of world v1): arms

   * ``none``             — no communication (each robot knows what it sees);
   * ``unlimited``        — every fresh observation to every robot, B = ∞ (the ceiling);
   * ``random_pairwise``  — the paper's random baseline at the default budget B;
   * ``BEST`` (``--best``, default ``aoi``) at B, at B/4 and at 2B;
   * ``iknap`` (the paper's selector) at B, and with ``--iknap-curve`` also at B/4 and 2B,

   a table of makespan, mean travel time, collisions and the chain (corner stops, hard stops,
   slowdown) per arm, and the paired checks with 95% intervals and a verdict each:
   headroom (none − unlimited ≥ ``--headroom`` of none's makespan, collisions apart), the
   budget binds (random pairwise − unlimited > 0), the selection matters (random pairwise −
   BEST > 0), bandwidth matters to BEST (BEST at B/4 − at 2B > 0), and where iKnap stands.
2. **Sweeps under no communication** (``noise_alpha`` and ``n_walls``, ``--sweep-seeds``
   paired seeds each, default 100): a step of either moves mean makespan by a few seconds
   while makespan varies by 7-15 s between seeds, so few seeds cannot order the levels.
3. Optional ``--oracle`` arm: every robot believes the true human states (the bound).

Timeouts: makespan is NaN on a timeout (``timeout`` counted per arm); paired differences use
the seeds where both arms finished, and the count is printed.

Usage (``iknap-gate`` = ``python -m iknap_bench.gate``)::

    iknap-gate                                  # ≈ 10-16 min on 2 cores
    iknap-gate --seeds 10 --no-sweeps
    iknap-gate --set n_robots=4 --set n_humans=6
    iknap-gate --scenario v0 --markdown docs/gate_v0.md
    iknap-gate --log gate.jsonl                 # resumable: finished episodes are kept

A progress bar per part goes to stderr (``--quiet``: none); the tables go to stdout at the
end. Exit status: 0 when the selection gate passes (or ``--no-selection``), 1 when it fails,
2 on bad arguments.

Seeds are the evaluation seeds ``EVAL_SEED_BASE + k`` (``--seed0 0`` for training seeds).
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from iknap_bench.cli import add_quiet, add_set, add_version, parse_set, prog
from iknap_bench.episode import EVAL_SEED_BASE
from iknap_bench.report import describe, format_ci, paired_stats
from iknap_bench.runner import Experiment, Job, JsonlLog, Pool, by_arm, pending, run_jobs
from iknap_env import metrics as metric_table
from iknap_env import scenarios
from iknap_env.config import EnvConfig

__all__ = ["main", "plan_arms", "checks"]

#: What the gate records per episode, and the columns of its per-arm table (iknap_env.metrics).
METRICS = list(metric_table.names("gate"))
TABLE_METRICS = list(metric_table.names("gate_table"))


def plan_arms(budget: float, best: str, iknap_curve: bool,
              oracle: bool) -> dict[str, tuple[str, dict[str, Any]]]:
    """Arm name -> (policy string, config overrides) of the selection part."""
    arms: dict[str, tuple[str, dict[str, Any]]] = {
        "none": ("none", {}),
        "unlimited": ("unlimited", {"bandwidth": math.inf}),
        "random_pairwise": ("random_pairwise", {}),
        best: (best, {}),
        f"{best} @ B/4": (best, {"bandwidth": budget / 4}),
        f"{best} @ 2B": (best, {"bandwidth": budget * 2}),
        "iknap": ("iknap", {}),
    }
    if best == "iknap":
        del arms["iknap"]
    if iknap_curve and best != "iknap":
        arms["iknap @ B/4"] = ("iknap", {"bandwidth": budget / 4})
        arms["iknap @ 2B"] = ("iknap", {"bandwidth": budget * 2})
    if oracle:
        arms["oracle"] = ("none", {"nav.oracle": True})
    return arms


def _labels(job: Job) -> dict[str, Any]:
    return {"arm": job.arm, "seed": job.seed}


def run_arms(arms: Mapping[str, tuple[str, dict[str, Any]]], base: Mapping[str, Any],
             seeds: Sequence[int], pool: Pool, log: JsonlLog,
             desc: str | None = None) -> dict[str, list[dict[str, Any]]]:
    """Run every arm on every seed (skipping logged ones) -> arm -> rows in seed order.
    ``desc``: show a progress bar (on stderr) of that name; None: silent."""
    jobs = Experiment(arms=arms, seeds=seeds, base=base, record=tuple(METRICS),
                      labels=_labels).jobs()
    todo = pending(jobs, log)
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="ep", desc=desc,
               disable=desc is None, dynamic_ncols=True, smoothing=0.05, file=sys.stderr)
    try:
        run_jobs(todo, log, pool, on_row=lambda job, row: bar.update(1))
    finally:
        bar.close()
    return by_arm(log, jobs)


def checks(rows: Mapping[str, list[dict[str, Any]]], best: str, headroom: float,
           iknap_curve: bool) -> list[tuple[str, str, str, bool | None]]:
    """(check, difference, paired result, verdict) rows; verdict None = reported, not judged.

    A check passes when the paired 95% interval lies entirely above 0 (and, for the headroom,
    the mean is at least ``headroom`` of none's mean makespan)."""
    out: list[tuple[str, str, str, bool | None]] = []

    def add(name: str, a: str, b: str, key: str, judged: bool = True,
            min_frac: float = 0.0) -> None:
        if a not in rows or b not in rows:
            return
        d = paired_stats(rows[a], rows[b], key)
        m, h = d.mean, d.ci95
        ref = math.nan
        ok: bool | None = None
        text = f"{format_ci(m, h, 2)} ({d.n} seeds)"
        if min_frac:
            ref = describe(r[key] for r in rows[a]).mean
            text += f", {100 * m / ref:.1f}% of {a}"
        if judged:
            ok = bool(math.isfinite(h) and m - h > 0 and (not min_frac or m >= min_frac * ref))
        out.append((name, f"{a} − {b}: {key}", text, ok))

    add("headroom", "none", "unlimited", "makespan", min_frac=headroom)
    add("headroom", "none", "unlimited", "collisions")
    add("the budget binds", "random_pairwise", "unlimited", "makespan")
    add("the selection matters", "random_pairwise", best, "makespan")
    add("bandwidth matters", f"{best} @ B/4", f"{best} @ 2B", "makespan")
    add("the selection matters (safety)", "random_pairwise", best, "collisions", judged=False)
    add("where iKnap stands", "iknap", "random_pairwise", "makespan", judged=False)
    add("where iKnap stands", "iknap", best, "makespan", judged=False)
    add("where iKnap stands", "iknap", "unlimited", "makespan", judged=False)
    if iknap_curve:
        add("bandwidth matters to iKnap", "iknap @ B/4", "iknap @ 2B", "makespan",
            judged=False)
    return out


def _table(header: Sequence[str], lines: Sequence[Sequence[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(line) + " |" for line in lines)]


def main(argv: list[str] | None = None) -> int:
    """The gate's command line; returns the exit status: 0 when the selection gate passed
    (or was not run), 1 when it failed, 2 on bad arguments (``SystemExit``)."""
    name = prog("iknap_bench.gate")
    ap = argparse.ArgumentParser(prog=name, description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    add_version(ap)
    ap.add_argument("--seeds", type=int, default=40, help="paired seeds per arm (default 40)")
    ap.add_argument("--sweep-seeds", type=int, default=100,
                    help="paired seeds of each sweep level (default 100)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--seed0", type=int, default=EVAL_SEED_BASE,
                    help=f"first seed (default {EVAL_SEED_BASE}, the evaluation range; 0 to tune)")
    ap.add_argument("--scenario", choices=scenarios.available(), default="v1",
                    help="the scenario (iknap_env.scenarios; default v1, the installed "
                         "defaults)")
    ap.add_argument("--best", default="aoi",
                    help="the selector whose bandwidth curve is checked (default aoi)")
    ap.add_argument("--headroom", type=float, default=0.15,
                    help="required none − unlimited makespan gap, share of none (default 0.15)")
    ap.add_argument("--iknap-curve", action="store_true", help="also run iKnap at B/4 and 2B")
    ap.add_argument("--oracle", action="store_true", help="also run the oracle reference arm")
    ap.add_argument("--no-selection", action="store_true", help="skip the selection part")
    ap.add_argument("--no-sweeps", action="store_true", help="skip the alpha and wall sweeps")
    add_set(ap, "every arm")
    ap.add_argument("--log", type=Path, default=None,
                    help="JSON-lines log of finished episodes (resumable)")
    ap.add_argument("--markdown", default=None, help="also write the tables to this file")
    ap.add_argument("--panel", nargs="?", const="benchmarks/presets/panel.json", default=None,
                    metavar="FILE", help="run the gate over a pre-registered panel instead "
                    "(iknap_bench.panel run; default file benchmarks/presets/panel.json): per "
                    "point the checks, pooled estimates, the heat map and bandwidth curves")
    ap.add_argument("--panel-out", default="docs/panel",
                    help="the panel's results folder (default docs/panel)")
    add_quiet(ap)
    args = ap.parse_args(argv)
    if args.panel is not None:
        from iknap_bench import panel

        return panel.main(["run", "--panel", args.panel, "--out", args.panel_out,
                           "--workers", str(args.workers), *(["--quiet"] if args.quiet else [])])
    if args.workers < 1:
        ap.error(f"--workers {args.workers} is invalid; allowed: an integer >= 1")
    if args.seeds < 2:
        ap.error(f"--seeds must be >= 2 (got {args.seeds}) to give a confidence interval")
    if args.sweep_seeds < 2:
        ap.error(f"--sweep-seeds must be >= 2 (got {args.sweep_seeds}) to give a confidence "
                 "interval")
    try:
        base: dict[str, Any] = {"scenario": args.scenario, **parse_set(args.sets)}
        cfg = EnvConfig.from_dict(base)  # validate early, with the config's own messages
    except ValueError as exc:
        ap.error(str(exc))
    budget = float(cfg.comm.bandwidth)
    seeds = [args.seed0 + k for k in range(args.seeds)]
    lines: list[str] = [f"Gate: scenario {args.scenario}, n = {cfg.n_robots} robots, "
                        f"m = {cfg.n_humans} workers, B = {budget:g} per cycle"
                        + (f", overrides {args.sets}" if args.sets else "")]
    t0 = time.perf_counter()
    try:
        log = JsonlLog(args.log)
    except ValueError as exc:
        ap.error(f"--log: {exc}")
    verdict: bool | None = None

    def part(text: str) -> str | None:  # a progress bar's name, or None with --quiet
        return None if args.quiet else text
    pool = Pool(workers=args.workers)
    try:
        if not args.no_selection:
            arms = plan_arms(budget, args.best, args.iknap_curve, args.oracle)
            rows = run_arms(arms, base, seeds, pool, log,
                            part(f"selection ({len(arms)} arms × {args.seeds} seeds)"))
            lines += ["", f"Selection: {args.seeds} paired evaluation seeds from {args.seed0} "
                      "(mean ± 95% CI per arm)", ""]
            body = []
            for arm in arms:
                stats = [describe(r[k] for r in rows[arm]) for k in TABLE_METRICS]
                cells = [format_ci(s.mean, s.ci95, 2) for s in stats]
                body.append([arm, *cells, str(sum(bool(r["timeout"]) for r in rows[arm]))])
            lines += _table(["arm", *TABLE_METRICS, "timeouts"], body)
            lines += ["", "Paired checks (difference, 95% CI; PASS = interval above 0)", ""]
            res = checks(rows, args.best, args.headroom, args.iknap_curve)
            lines += _table(["check", "difference", "paired", "verdict"],
                            [[c, d, t, "—" if ok is None else ("PASS" if ok else "FAIL")]
                             for c, d, t, ok in res])
            judged = [ok for *_, ok in res if ok is not None]
            verdict = all(judged)
            lines += ["", f"selection gate: {'PASS' if verdict else 'FAIL'} "
                      f"({sum(judged)}/{len(judged)} checks)"]
        if not args.no_sweeps:
            sweep_seeds = [args.seed0 + k for k in range(args.sweep_seeds)]
            held = {"noise_alpha": cfg.sensors.noise_alpha, "n_walls": cfg.world.n_walls}
            sweeps = (("noise_alpha", [0.0, held["noise_alpha"], 0.05, 0.1]),
                      ("n_walls", [0, held["n_walls"], 8, 12]))
            for key, values in sweeps:
                values = sorted(set(values))
                arms = {f"{key}={v}": ("none", {key: v}) for v in values}
                rows = run_arms(arms, base, sweep_seeds, pool, log,
                                part(f"sweep {key} ({len(arms)} levels × "
                                     f"{args.sweep_seeds} seeds)"))
                lines += ["", f"No communication, makespan vs {key} ({args.sweep_seeds} paired "
                          f"seeds each; Δ = paired difference to {key} = {values[0]}, step = "
                          "to the previous level)", ""]
                body = []
                means = []
                names = list(arms)
                for k, level in enumerate(names):
                    ms = describe(r["makespan"] for r in rows[level])
                    means.append(ms.mean)
                    d = paired_stats(rows[level], rows[names[0]], "makespan")
                    prev = paired_stats(rows[level], rows[names[k - 1]], "makespan")
                    step = "—" if k == 0 else format_ci(prev.mean, prev.ci95, 2)
                    tt = describe(r["mean_travel_time"] for r in rows[level])
                    dt = paired_stats(rows[level], rows[names[0]], "mean_travel_time")
                    col = describe(r["collisions"] for r in rows[level])
                    body.append([str(values[k])] + [format_ci(s.mean, s.ci95, 2) for s in (
                        ms, d)] + [step] + [format_ci(s.mean, s.ci95, 2) for s in (tt, dt, col)])
                lines += _table([key, "makespan", "Δ makespan", "step", "mean travel time",
                                 "Δ travel", "collisions"], body)
                rises = all(b > a for a, b in zip(means, means[1:], strict=False))
                lines += ["", f"mean makespan rises with {key} at every step: "
                          + ("yes" if rises else "no")]
    finally:
        log.close()
    command = f"{name} {shlex.join(sys.argv[1:] if argv is None else argv)}".rstrip()
    lines += ["", f"wall time {time.perf_counter() - t0:.0f} s (command: {command})"]
    text = "\n".join(lines)
    print(text)
    if args.markdown:
        Path(args.markdown).write_text(text + "\n")
    if verdict is False:
        print("selection gate: FAIL (exit status 1)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
