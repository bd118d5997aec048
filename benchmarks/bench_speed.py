"""Simulation speed: simulated seconds per wall second, peak memory and a per-phase profile.

Runs ``Simulation`` (the core under the env, no PettingZoo overhead) in one process with
send-everything actions (every fresh observation requested to every teammate), bandwidth inf,
``comm_hz`` 10, at n = m = 10 and n = m = 50. The per-phase profile times Simulation's private
steps through wrappers installed on one instance (and on ``Channel.admit`` / ``control_tick``), so
it adds a little overhead of its own; the throughput figure is measured on a separate,
unwrapped run.

    python -m iknap_bench.bench_speed                # both sizes, 60 simulated seconds each
    python -m iknap_bench.bench_speed --sizes 10 --sim-seconds 20

Then the RL loop through the public API (``env.step`` + ``env.unwrapped.uplink()`` + a
selector's ``select`` + ``iknap_policies.to_actions``) at 10 + 10, ``comm_hz`` 10, with iKnap and
with the cheap ``random_pairwise`` (which isolates the env's cost from the selector's), and the
PettingZoo env at the default config with random actions.

Goals (DESIGN.md): >= 200 sim-s/s at 10+10, >= 10 at 50+50 (one core); through the public API
>= 200 sim-s/s at 10+10 and >= 2,000 env steps per wall s at the default config.
"""

from __future__ import annotations

import argparse
import functools
import resource
import time
import tracemalloc
from collections import defaultdict
from collections.abc import Callable

import numpy as np

import iknap_env.simulation as simulation_module
from iknap_env import to_other_robots
from iknap_env.comm.channel import Channel
from iknap_env.config import EnvConfig
from iknap_env.simulation import Simulation

LARGE_WORLD = {"world.width": 60.0, "world.height": 40.0}


def make(n: int, seconds: float, seed: int) -> tuple[Simulation, str]:
    """A reset Simulation of n robots and n humans; a larger world if the default cannot hold
    the bodies. Returns it with a description of the world used."""
    base = dict(n_robots=n, n_humans=n, comm_hz=10.0, bandwidth=float("inf"),
                max_time_s=seconds)
    for extra, label in (({}, "default 30 x 20 m"), (LARGE_WORLD, "60 x 40 m")):
        sim = Simulation(EnvConfig().replace(**base, **extra))
        try:
            sim.reset(np.random.default_rng(seed))
        except ValueError as err:
            print(f"  n = m = {n}: the {label} world cannot hold the bodies ({err})")
            continue
        return sim, label
    raise SystemExit(f"no world holds n = m = {n}")


def send_everything(sim: Simulation) -> np.ndarray:
    return to_other_robots(sim.uplink.fresh)


def run_cycles(sim: Simulation) -> float:
    """Run the episode to max_time_s (ignoring arrivals); returns wall seconds."""
    t0 = time.perf_counter()
    for _ in range(sim.cfg.max_cycles):
        sim.cycle(send_everything(sim))
    return time.perf_counter() - t0


def timed(fn: Callable, bucket: str, totals: dict[str, float]) -> Callable:
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[bucket] += time.perf_counter() - t0

    return wrapper


PHASES = [
    "physics (pymunk step + read)",
    "control/nav total",
    "  of which caps + drive kernel",
    "  of which route replanning",
    "crowd (FSM + ORCA)",
    "perception (sensors + Kalman)",
    "contacts",
    "comm: admission",
    "comm: delivery + fusion",
    "comm: uplink snapshot + costs",
]


def profile(n: int, seconds: float, seed: int) -> tuple[dict[str, float], float]:
    """Seconds spent per phase over one episode (wrappers on one instance)."""
    sim, _ = make(n, seconds, seed)
    totals: dict[str, float] = defaultdict(float)
    sim.world.step = timed(sim.world.step, "physics (pymunk step + read)", totals)
    sim._control = timed(sim._control, "control/nav total", totals)
    sim._replan = timed(sim._replan, "  of which route replanning", totals)
    sim._crowd = timed(sim._crowd, "crowd (FSM + ORCA)", totals)
    sim._sense = timed(sim._sense, "perception (sensors + Kalman)", totals)
    sim._contacts = timed(sim._contacts, "contacts", totals)
    sim._deliver = timed(sim._deliver, "comm: delivery + fusion", totals)
    sim._snapshot = timed(sim._snapshot, "comm: uplink snapshot + costs", totals)
    orig_admit = Channel.__dict__["admit"]
    orig_caps = simulation_module.control_tick
    Channel.admit = staticmethod(timed(orig_admit.__func__, "comm: admission", totals))
    simulation_module.control_tick = timed(orig_caps, "  of which caps + drive kernel", totals)
    try:
        wall = run_cycles(sim)
    finally:
        Channel.admit = orig_admit
        simulation_module.control_tick = orig_caps
    return dict(totals), wall


def python_heap_peak(n: int, seconds: float, seed: int) -> float:
    """tracemalloc peak [MiB] of a short run (Python allocations only, numpy included;
    pymunk's C heap is not traced)."""
    sim, _ = make(n, seconds, seed)
    tracemalloc.start()
    run_cycles(sim)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def env_rate(episodes: int, seed: int) -> tuple[float, float, int]:
    """PettingZoo ``parallel_env()`` at the default config, a fixed random action per agent per
    episode: (env steps per wall s, simulated s per wall s, steps). Observations, action
    validation, rewards and infos included."""
    import iknap_env

    env = iknap_env.parallel_env()
    rng = np.random.default_rng(seed)
    steps = 0
    t0 = time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        acts = {a: rng.integers(0, 2, env.action_space(a).shape, dtype=np.int8)
                for a in env.possible_agents}
        while env.agents:
            env.step(acts)
            steps += 1
    wall = time.perf_counter() - t0
    return steps / wall, steps / wall / env.config.comm.comm_hz, steps


def rl_loop_rate(selector: str, n: int, seconds: float, episodes: int,
                 seed: int) -> tuple[float, float, float]:
    """The RL loop through the public API at n robots + n humans, ``comm_hz`` 10:
    ``env.step(iknap_policies.to_actions(sel.select(env.unwrapped.uplink()), env))`` until the
    episode ends. Returns (simulated s per wall s, env steps per wall s, share of the wall time
    spent in ``select``) — the last isolates the selector from the env's own cost."""
    import iknap_env
    import iknap_policies

    env = iknap_env.parallel_env(n_robots=n, n_humans=n, comm_hz=10.0, max_time_s=seconds)
    sel = iknap_policies.make(selector)
    steps, sim_s, select_s = 0, 0.0, 0.0
    t0 = time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        sel.reset(seed=seed + ep)
        while env.agents:
            t1 = time.perf_counter()
            selection = sel.select(env.unwrapped.uplink())
            select_s += time.perf_counter() - t1
            env.step(iknap_policies.to_actions(selection, env))
            steps += 1
        sim_s += env.unwrapped.sim.t
    wall = time.perf_counter() - t0
    return sim_s / wall, steps / wall, select_s / wall


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 50], help="n = m values")
    ap.add_argument("--sim-seconds", type=float, default=60.0, help="simulated seconds per run")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--env-episodes", type=int, default=4,
                    help="episodes of the PettingZoo env at the default config (0: skip)")
    args = ap.parse_args(argv)
    # compile/warm numba kernels outside the measurements (every code path of a short episode)
    sim, _ = make(10, 10.0, args.seed + 1)
    run_cycles(sim)
    for n in args.sizes:
        walls = []
        for _ in range(2):  # best of two: the first run of a size may still compile kernels
            sim, world = make(n, args.sim_seconds, args.seed)
            walls.append(run_cycles(sim))
        wall = min(walls)
        rate = sim.t / wall
        m = sim.metrics(truncated=True)
        print(f"n = m = {n} ({world} world, comm_hz 10, bandwidth inf, send everything):")
        print(f"  {sim.t:.1f} simulated s in {wall:.2f} wall s (best of "
              f"{', '.join(f'{w:.2f}' for w in walls)}) -> {rate:.1f} sim-s per wall s")
        print(f"  delivered {m['messages_delivered']} messages "
              f"({m['messages_delivered'] / max(sim.t, 1e-9):.0f}/s), "
              f"{m['robots_arrived']} of {n} robots arrived")
        heap = python_heap_peak(n, min(args.sim_seconds, 10.0), args.seed)
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
        print(f"  peak memory: process max RSS so far {rss:.0f} MiB; "
              f"tracemalloc peak (10 s run) {heap:.1f} MiB")
        if args.no_profile:
            continue
        totals, pwall = profile(n, args.sim_seconds, args.seed)
        print(f"  per-phase profile (wrapped run, {pwall:.2f} wall s):")
        for name in PHASES:
            sec = totals.get(name, 0.0)
            print(f"    {name:<34s} {sec:7.3f} s  {100 * sec / pwall:5.1f}%")
        accounted = sum(v for k, v in totals.items() if not k.startswith("  "))
        print(f"    {'cycle loop / other':<34s} {pwall - accounted:7.3f} s  "
              f"{100 * (pwall - accounted) / pwall:5.1f}%")

    if args.env_episodes > 0:
        for selector in ("random_pairwise", "iknap"):
            rl_loop_rate(selector, 10, 5.0, 1, args.seed)  # warm the selector's kernels
            sim_rate, rate, share = rl_loop_rate(selector, 10, args.sim_seconds,
                                                 args.env_episodes, args.seed)
            print(f"RL loop (env.step + uplink() + {selector}.select + to_actions, 10 + 10, "
                  f"comm_hz 10, {args.env_episodes} episodes): {sim_rate:.0f} sim-s per wall "
                  f"s, {rate:.0f} env steps per wall s, select {100 * share:.0f}% of the wall "
                  "time")
        rate, sim_rate, steps = env_rate(args.env_episodes, args.seed)
        print(f"PettingZoo parallel_env (default config, fixed random actions, "
              f"{args.env_episodes} episodes, {steps} steps): {rate:.0f} env steps per wall s "
              f"= {sim_rate:.0f} sim-s per wall s")


if __name__ == "__main__":
    main()
