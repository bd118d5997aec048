"""Kernel speed: the control tick on captured states, and one geodesic row.

The env's largest kernel is the control tick (``nav.control.control_tick``: belief-based speed
caps, protective field, pure pursuit, drive limits). Timing it inside an episode mixes it with
everything else, so this script records its arguments at random ticks of a few default-config
episodes (random actions), then replays deep copies of them: every replay runs the same work,
and the minimum over repeats is comparable between two versions of the code run one after the
other (the control tick's time). Parameter knock-outs (no blind-spot
rule, a zero prediction horizon) show what each rule costs; geodesic rows (``dijkstra_row``,
computed when a robot's blind-corner probe reaches a cell without one) are counted per tick and
timed on the default map. Last, what it costs to cross into numba: the arguments the env's
hot kernels received in a few default-config cycles are handed to an empty kernel of the same
arity (numba's dispatcher types and unboxes them, the body does nothing), per kernel, with the
arrays and scalars each call carries.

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
        used = [c[9].geo_used for c in calls]  # the MapView's row counter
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


#: The hot kernels whose crossing into numba ``dispatch_us`` times: (module, name), each called
#: through its module's global (so a wrapper set there sees every call).
DISPATCH_KERNELS = (
    ("iknap_env.nav.control", "_control_tick_fields"),
    ("iknap_env.sim.crowd", "_human_velocities"),
    ("iknap_env.sim.crowd", "_fsm_tick"),
    ("iknap_env.simulation", "perceive_tick"),
    ("iknap_env.simulation", "deliver_tick"),
    ("iknap_env.simulation", "_uplink_arrays"),
    ("iknap_env.observations", "_fill_observations"),
    ("iknap_env.observations", "_scatter_actions"),
    ("iknap_env.comm.channel", "_valid_requests"),
    ("iknap_env.comm.channel", "_fit_in_order"),
    ("iknap_env.comm.channel", "_gather_observations"),
)


def _leaves(args: tuple[Any, ...]) -> tuple[int, int]:
    """(arrays, scalars) among ``args``, counting into tuples."""
    arrays = scalars = 0
    for a in args:
        if isinstance(a, tuple):
            sub = _leaves(a)
            arrays, scalars = arrays + sub[0], scalars + sub[1]
        elif isinstance(a, np.ndarray):
            arrays += 1
        else:
            scalars += 1
    return arrays, scalars


def dispatch_us(seed: int, repeats: int, calls: int = 3000
                ) -> dict[str, tuple[float, int, int]]:
    """{kernel: (µs per call of an empty kernel given its arguments, arrays, scalars)} for the
    :data:`DISPATCH_KERNELS` called in five cycles of a default env (random actions, fixed);
    the minimum over ``repeats`` runs of ``calls`` calls."""
    import importlib
    import timeit

    import numba

    seen: dict[str, tuple[Any, ...]] = {}
    patched = []
    for module, name in DISPATCH_KERNELS:
        mod = importlib.import_module(module)
        kernel = getattr(mod, name)

        def spy(*args: Any, _kernel: Any = kernel, _name: str = name) -> Any:
            seen.setdefault(_name, args)
            return _kernel(*args)

        patched.append((mod, name, kernel))
        setattr(mod, name, spy)
    try:
        env = iknap_env.parallel_env()
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        actions = {a: rng.integers(0, 2, env.action_space(a).shape).astype(np.int8)
                   for a in env.possible_agents}
        for _ in range(5):
            env.step(actions)
        env.close()
    finally:
        for mod, name, kernel in patched:
            setattr(mod, name, kernel)
    out = {}
    for name, args in seen.items():
        params = ", ".join(f"a{i}" for i in range(len(args)))
        scope: dict[str, Any] = {}
        exec(f"def empty({params}):\n    return 0\n", scope)  # noqa: S102 - fixed text
        empty = numba.njit(scope["empty"])
        empty(*args)  # compile for these argument types
        def call(e: Any = empty, a: tuple[Any, ...] = args) -> Any:
            return e(*a)

        best = min(timeit.repeat(call, number=calls, repeat=repeats))
        out[name] = (best / calls * 1e6, *_leaves(args))
    return out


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
    costs = dispatch_us(args.seed, args.repeats)
    print(f"crossing into numba (an empty kernel given each kernel's arguments, min of "
          f"{args.repeats} x 3000 calls): {sum(c[0] for c in costs.values()):.1f} us for one "
          f"call of each")
    for name, (us, arrays, scalars) in costs.items():
        print(f"  {name}: {us:.2f} us ({arrays} arrays, {scalars} scalars)")


if __name__ == "__main__":
    main()
