"""Paired arms: any arms (policy + config overrides) on the same seeds, with paired differences.

The tool behind the design decisions in docs/scenarios.md ("World versions"): each arm is
``NAME=POLICY`` or ``NAME=POLICY@key=value;key=value`` (config overrides in flat or dotted
names, values as JSON or ``inf``), all arms run on the same seeds (training seeds by default:
decisions are tuned there, never on evaluation seeds), and ``--diff A-B`` prints the paired
difference of two arms with its 95% interval::

    python -m iknap_bench.paired_arms --seeds 0:40 \\
        none=none aoi=aoi "seen=aoi@humans.avoid_robots=\\"seen\\"" --diff none-aoi seen-aoi

    python -m iknap_bench.paired_arms --seeds 0:40 "h1=aoi@horizon_s=1" "h8=aoi@horizon_s=8" \\
        --diff h8-h1 --metrics makespan collisions

``--base key=value`` applies to every arm; ``--log`` makes a run resumable (see
``iknap_bench.gate``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from iknap_bench.gate import run_arms
from iknap_bench.report import describe, format_ci, paired_stats
from iknap_bench.runner import JsonlLog, Pool
from iknap_env.config import EnvConfig

__all__ = ["main", "parse_arm"]

DEFAULT_METRICS = ["makespan", "mean_travel_time", "collisions", "hard_stops", "corner_stops"]


def _value(text: str) -> Any:
    if text == "inf":
        return math.inf
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_arm(text: str) -> tuple[str, str, dict[str, Any]]:
    """``"seen=aoi@humans.avoid_robots=\"seen\";bandwidth=5"`` -> (name, policy, overrides)."""
    name, eq, rest = text.partition("=")
    if not eq or not name or not rest:
        raise ValueError(f"arm {text!r} is malformed; allowed: NAME=POLICY or "
                         "NAME=POLICY@key=value;key=value")
    policy, _, sets = rest.partition("@")
    overrides: dict[str, Any] = {}
    for item in filter(None, sets.split(";")):
        key, eq2, val = item.partition("=")
        if not eq2:
            raise ValueError(f"override {item!r} in arm {text!r} is malformed; allowed: "
                             "key=value")
        overrides[key] = _value(val)
    return name, policy, overrides


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("arms", nargs="+", metavar="NAME=POLICY[@k=v;...]")
    ap.add_argument("--seeds", default="0:40", metavar="A:B",
                    help="seeds A ... B-1 (default 0:40, training seeds)")
    ap.add_argument("--base", nargs="*", default=[], metavar="KEY=VALUE",
                    help="config overrides for every arm")
    ap.add_argument("--diff", nargs="*", default=[], metavar="A-B",
                    help="paired differences to print (arm names)")
    ap.add_argument("--metrics", nargs="+", default=DEFAULT_METRICS)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--log", type=Path, default=None, help="JSON-lines log (resumable)")
    args = ap.parse_args(argv)
    lo, _, hi = args.seeds.partition(":")
    try:
        seeds = list(range(int(lo), int(hi)))
    except ValueError:
        ap.error(f"--seeds must be A:B with integers, got {args.seeds!r}")
    if len(seeds) < 2:
        ap.error(f"--seeds must give at least 2 seeds, got {args.seeds!r}")
    if args.workers < 1:
        ap.error(f"--workers {args.workers} is invalid; allowed: an integer >= 1")
    base = {}
    for item in args.base:
        k, eq, v = item.partition("=")
        if not eq:
            ap.error(f"--base expects KEY=VALUE, got {item!r}")
        base[k] = _value(v)
    arms: dict[str, tuple[str, dict[str, Any]]] = {}
    for text in args.arms:
        try:
            name, policy, overrides = parse_arm(text)
        except ValueError as exc:
            ap.error(str(exc))
        EnvConfig().replace(**{**base, **overrides})  # validate before anything runs
        arms[name] = (policy, overrides)
    for d in args.diff:
        a, sep, b = d.partition("-")
        if not sep or a not in arms or b not in arms:
            ap.error(f"--diff {d!r}: expected A-B with arm names from {sorted(arms)}")
    t0 = time.perf_counter()
    try:
        log = JsonlLog(args.log)
    except ValueError as exc:
        ap.error(f"--log: {exc}")
    with log:
        rows = run_arms(arms, base, seeds, Pool(workers=args.workers), log)
    metrics = [m for m in args.metrics]
    print(f"Paired arms: seeds {seeds[0]} … {seeds[-1]} ({len(seeds)}), base {base or '{}'}")
    print("")
    print("| arm | " + " | ".join(metrics) + " | timeouts |")
    print("|" + "---|" * (len(metrics) + 2))
    for name in arms:
        cells = []
        for k in metrics:
            s = describe(float(r.get(k, math.nan)) for r in rows[name])
            cells.append(format_ci(s.mean, s.ci95, 2))
        print(f"| {name} | " + " | ".join(cells)
              + f" | {sum(bool(r['timeout']) for r in rows[name])} |")
    if args.diff:
        print("")
        print("| paired difference | " + " | ".join(metrics) + " |")
        print("|" + "---|" * (len(metrics) + 1))
        for d in args.diff:
            a, _, b = d.partition("-")
            cells = []
            for k in metrics:
                d = paired_stats(rows[a], rows[b], k)
                apart = " (apart)" if math.isfinite(d.ci95) and abs(d.mean) > d.ci95 else ""
                cells.append(format_ci(d.mean, d.ci95, 2) + apart)
            print(f"| {a} − {b} | " + " | ".join(cells) + " |")
    print("")
    cmd = shlex.join(argv if argv is not None else sys.argv[1:])
    print(f"wall time {time.perf_counter() - t0:.0f} s "
          f"(command: python -m iknap_bench.paired_arms {cmd})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
