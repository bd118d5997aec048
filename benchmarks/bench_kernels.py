"""Kernel speed: the control tick on captured states, and one geodesic row.

The env's largest kernel is the control tick (``nav.control.control_tick``: belief-based speed
caps, protective field, pure pursuit, drive limits). Timing it inside an episode mixes it with
everything else, so this script records its arguments at random ticks of a few default-config
episodes (random actions), then replays deep copies of them: every replay runs the same work,
and the minimum over repeats is comparable between two versions of the code run one after the
other (the control tick's time). Parameter knock-outs (no blind-spot
rule, a zero prediction horizon) show what each rule costs; geodesic rows (``dijkstra_row``,
computed when a robot's blind-corner probe reaches a cell without one) are counted per tick and
timed on the default map.

    python -m iknap_bench.bench_kernels
    python -m iknap_bench.bench_kernels --episodes 3 --captures 400 --repeats 7
"""

from __future__ import annotations

import argparse
import copy
import time
from typing import Any

import numpy as np

import iknap_env
from iknap_env.sim.layout import dijkstra_row

# AvoidanceParams fields the knock-outs zero (the first of control_tick's arguments)
KNOCKOUTS = {
    "no blind-spot rule (corner_lookahead 0)": {"corner_lookahead": 0.0},
    "no prediction (horizon_s 0)": {"horizon_s": 0.0},
    "neither": {"corner_lookahead": 0.0, "horizon_s": 0.0},
}


def capture(episodes: int, captures: int, seed: int) -> list[tuple[Any, ...]]:
    """Deep copies of ``control_tick``'s arguments at random ticks of ``episodes`` default
    episodes (random actions, fixed per episode), at most ``captures`` of them."""
    env = iknap_env.parallel_env()
    pick = np.random.default_rng(seed)
    rng = np.random.default_rng(seed + 1)
    out: list[tuple[Any, ...]] = []
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        sim = env.unwrapped.sim
        tick = sim._control_tick

        def recording(*args: Any, _tick: Any = tick) -> np.ndarray:
            if len(out) < captures and pick.random() < 0.3:
                out.append(copy.deepcopy(_tick.arguments(*args)))
            return _tick(*args)

        sim._control_tick = recording
        actions = {a: rng.integers(0, 2, env.action_space(a).shape).astype(np.int8)
                   for a in env.possible_agents}
        while env.agents:
            env.step({a: actions[a] for a in env.agents})
    env.close()
    return out


def replay(states: list[tuple[Any, ...]], repeats: int,
           changes: dict[str, float] | None = None) -> tuple[float, float]:
    """(min over ``repeats`` of the mean µs per call, new geodesic rows per call) of
    ``control_tick`` on fresh deep copies of ``states``, ``changes`` applied to its
    AvoidanceParams."""
    from iknap_env.nav.control import run_control_tick

    best, rows = float("inf"), 0
    for _ in range(repeats):
        calls = copy.deepcopy(states)
        if changes:
            calls = [(c[0]._replace(**changes),) + c[1:] for c in calls]
        used = [c[8][5] for c in calls]  # MapView's geo_used counter
        before = [int(u[0]) for u in used]
        t0 = time.perf_counter()
        for c in calls:
            run_control_tick(*c)
        best = min(best, time.perf_counter() - t0)
        rows = sum(int(u[0]) - b for u, b in zip(used, before, strict=True))
    return best / len(states) * 1e6, rows / len(states)


def row_us(seed: int, rows: int, repeats: int) -> float:
    """Mean µs of one ``dijkstra_row`` on the default map of ``reset(seed)`` (min of repeats),
    over the first ``rows`` free coarse cells as sources."""
    env = iknap_env.parallel_env()
    env.reset(seed=seed)
    free = env.unwrapped.sim.layout.coarse_free
    env.close()
    out = np.empty(free.size)
    sources = np.flatnonzero(free.ravel())[:rows]
    dijkstra_row(free, int(sources[0]), out)  # compile / load
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for s in sources:
            dijkstra_row(free, int(s), out)
        best = min(best, time.perf_counter() - t0)
    return best / len(sources) * 1e6


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=3, help="episodes to capture from")
    ap.add_argument("--captures", type=int, default=400, help="control ticks to capture")
    ap.add_argument("--repeats", type=int, default=7, help="replays (the minimum is printed)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    for name, value in (("--episodes", args.episodes), ("--captures", args.captures),
                        ("--repeats", args.repeats)):
        if value < 1:
            ap.error(f"{name} = {value} is not allowed; allowed: an integer >= 1")
    states = capture(args.episodes, args.captures, args.seed)
    replay(states[:5], 1)  # compile / load outside the measurement
    us, rows = replay(states, args.repeats)
    print(f"control_tick on {len(states)} captured default-config states (min of "
          f"{args.repeats} replays): {us:.1f} us per call, {rows:.3f} new geodesic rows per call")
    for label, changes in KNOCKOUTS.items():
        k_us, _ = replay(states, args.repeats, changes)
        print(f"  {label}: {k_us:.1f} us per call")
    print(f"dijkstra_row on the default map (200 sources, min of {args.repeats}): "
          f"{row_us(args.seed, 200, args.repeats):.1f} us per row")


if __name__ == "__main__":
    main()
