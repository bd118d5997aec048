"""Who sees whom: the share of the workers a robot sees, and the share the team sees.

    python -m iknap_bench.sensing_coverage [--seeds 20] [--scenario v0] \\
        [--set sensors.max_range=6]

Over every cycle of ``--seeds`` evaluation episodes (``EVAL_SEED_BASE + k``, no messages:
sensing does not depend on what is shared), the mean over robots of the share of workers in
each robot's line of sight and range (``Simulation.tracks.visible``), and the share of
workers that at least one robot sees. A low first and high second figure is what makes
sharing worth something (docs/design.md, "How information matters", item 1). Runs through the one
episode loop (``run_selector``, an ``on_cycle`` hook).
"""

from __future__ import annotations

import argparse
import statistics
from typing import Any

from iknap_bench.cli import add_set, add_version, parse_set, prog
from iknap_bench.episode import Hooks, Step, make_config, make_selector, run_selector
from iknap_env import scenarios
from iknap_env.config import EVAL_SEED_BASE

__all__ = ["sensing_coverage", "main"]


def sensing_coverage(config: dict[str, Any], seeds: int) -> tuple[float, float]:
    """(mean share of the workers one robot sees, mean share the team sees), over all cycles
    of ``seeds`` episodes."""
    cfg = make_config(config)
    own: list[float] = []
    team: list[float] = []

    def each(step: Step) -> None:
        vis = step.sim.tracks.visible
        if vis.shape[1]:
            own.append(float(vis.mean()))
            team.append(float(vis.any(axis=0).mean()))

    for k in range(seeds):
        run_selector(cfg, make_selector("none"), EVAL_SEED_BASE + k, use_env=False,
                     hooks=Hooks(on_cycle=each))
    return statistics.fmean(own), statistics.fmean(team)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=prog("iknap_bench.sensing_coverage"),
                                 description=__doc__.split("\n\n")[0])
    add_version(ap)
    ap.add_argument("--seeds", type=int, default=20, help="evaluation episodes (default 20)")
    ap.add_argument("--scenario", choices=scenarios.available(), default=None,
                    help="a scenario (default: v1, the installed defaults)")
    add_set(ap, "every episode (e.g. sensors.max_range=inf)")
    args = ap.parse_args(argv)
    try:
        config = {**({"scenario": args.scenario} if args.scenario else {}),
                  **parse_set(args.sets)}
    except ValueError as exc:
        ap.error(str(exc))
    own, team = sensing_coverage(config, args.seeds)
    label = f"scenario {args.scenario}" if args.scenario else "the defaults"
    label += f" with {' '.join(args.sets)}" if args.sets else ""
    print(f"{label}: a robot sees {100 * own:.0f}% of the workers, "
          f"the team {100 * team:.0f}% ({args.seeds} episodes, every cycle)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
