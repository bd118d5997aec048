"""Simulation speed: simulated seconds per wall second, peak memory and a per-phase profile.

Runs ``Simulation`` (the core under the env, no PettingZoo overhead) in one process with
send-everything actions (every fresh observation requested to every teammate), bandwidth inf,
``comm_hz`` 10, at n = m = 10 and n = m = 50, through the one episode loop
(``iknap_bench.run_selector``). The per-phase profile uses the simulation's own timing hook
(``Simulation.time_phases``, wrappers on that instance only), so it adds a little overhead of
its own; the throughput figure is measured on a separate, untimed run.

    python -m iknap_bench.bench_speed                # both sizes, 60 simulated seconds each
    python -m iknap_bench.bench_speed --sizes 10 --sim-seconds 20
    python -m iknap_bench.bench_speed --markdown docs/speed.md   # docs/performance.md's block

Then the RL loop through the public API (``env.step`` + ``env.unwrapped.uplink()`` + a
selector's ``select`` + ``iknap_policies.to_actions``) at 10 + 10, ``comm_hz`` 10, with iKnap and
with the cheap ``random_pairwise`` (which isolates the env's cost from the selector's), and the
PettingZoo env at the default config (and at world v0's) with random actions; the env
figures are the best of two runs, each line says whether its goal is reached.

Goals (docs/design.md, "Speed goals"): >= 200 sim-s/s at 10+10, >= 10 at 50+50 (one core);
through the public API >= 200 sim-s/s at 10+10 and >= 2,000 env steps per wall s at the default
config. With the ``peers`` extra, two peer envs are timed in the same run (rware-small-12ag,
MPE2 simple_spread with N = 12) and the default env's speed is printed over theirs.
"""

from __future__ import annotations

import argparse
import contextlib
import resource
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

import iknap_policies
from iknap_bench.episode import Hooks, Step, run_selector
from iknap_env.config import EnvConfig
from iknap_env.simulation import Simulation

LARGE_WORLD = {"world.width": 60.0, "world.height": 40.0}


def make(n: int, seconds: float, seed: int) -> tuple[EnvConfig, str]:
    """The config of n robots and n humans; a larger world if the default cannot hold the
    bodies (tried with a reset). Returns it with a description of the world used."""
    base = dict(n_robots=n, n_humans=n, comm_hz=10.0, bandwidth=float("inf"),
                max_time_s=seconds)
    for extra, label in (({}, "default 30 x 20 m"), (LARGE_WORLD, "60 x 40 m")):
        cfg = EnvConfig().replace(**base, **extra)
        try:
            Simulation(cfg).reset(np.random.default_rng(seed))
        except ValueError as err:
            print(f"  n = m = {n}: the {label} world cannot hold the bodies ({err})")
            continue
        return cfg, label
    raise SystemExit(f"no world holds n = m = {n}")


def run_cycles(cfg: EnvConfig, seed: int, phase_totals: dict[str, float] | None = None,
               on_reset: Any = None) -> tuple[Simulation, float]:
    """Send everything (``unlimited``) until max_time_s, ignoring arrivals, through the one
    episode loop; returns the simulation and the wall seconds of its cycles (the reset and
    ``on_reset`` excluded)."""
    clock: dict[str, Any] = {}

    def started(step: Step) -> None:
        if on_reset is not None:
            on_reset(step)
        clock["sim"], clock["t0"] = step.sim, time.perf_counter()

    run_selector(cfg, iknap_policies.make("unlimited"), seed, use_env=False,
                 hooks=Hooks(on_reset=started, until_done=False, phase_totals=phase_totals))
    return clock["sim"], time.perf_counter() - clock["t0"]


#: Printed label -> phase of ``iknap_env.simulation.PHASES`` (indented: part of the one above).
PHASES = {
    "physics (pymunk step + read)": "physics",
    "control/nav total": "control",
    "  of which caps + drive kernel": "control_tick",
    "  of which route replanning": "replan",
    "crowd (FSM + ORCA)": "crowd",
    "perception (sensors + Kalman)": "perception",
    "contacts": "contacts",
    "comm: admission": "admission",
    "comm: delivery + fusion": "delivery",
    "comm: uplink snapshot + costs": "snapshot",
}


def profile(n: int, seconds: float, seed: int) -> tuple[dict[str, float], float]:
    """Seconds spent per phase over one episode (``Simulation.time_phases``)."""
    cfg, _ = make(n, seconds, seed)
    totals: dict[str, float] = {}
    _, wall = run_cycles(cfg, seed, phase_totals=totals)
    return {label: totals.get(phase, 0.0) for label, phase in PHASES.items()}, wall


def python_heap_peak(n: int, seconds: float, seed: int) -> float:
    """tracemalloc peak [MiB] of a short run from its reset on (Python allocations only,
    numpy included; pymunk's C heap is not traced)."""
    cfg, _ = make(n, seconds, seed)
    run_cycles(cfg, seed, on_reset=lambda step: tracemalloc.start())
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


class FixedRandomActions:
    """A fixed random 0/1 action per agent for the whole episode, masks ignored (drawn at the
    first ``select`` of an episode from ``reset``'s seed)."""

    name = "fixed random actions"
    last_ms = 0.0
    requests: np.ndarray | None = None

    def reset(self, seed: int | None = None) -> None:
        self.rng, self.requests = np.random.default_rng(seed), None

    def select(self, uplink: Any) -> np.ndarray:
        if self.requests is None:
            self.requests = self.rng.integers(0, 2, (uplink.n, uplink.n, uplink.m)) == 1
        return self.requests


def _env_episodes(cfg: EnvConfig, selector: Any, episodes: int,
                  seed: int) -> tuple[float, float, int, float]:
    """``episodes`` env episodes through the one loop: (wall s from each reset on, simulated
    s, env steps, s spent in ``select``)."""
    wall, sim_s, steps, select_s = 0.0, 0.0, 0, 0.0
    clock: dict[str, Any] = {}
    hooks = Hooks(on_reset=lambda step: clock.update(t0=time.perf_counter(), sim=step.sim))
    for ep in range(episodes):
        _, times = run_selector(cfg, selector, seed + ep, use_env=True, hooks=hooks)
        wall += time.perf_counter() - clock["t0"]
        sim_s += clock["sim"].t
        steps += len(times)
        select_s += sum(times) / 1e3
    return wall, sim_s, steps, select_s


def env_rate(episodes: int, seed: int, scenario: str = "v1") -> tuple[float, float, int]:
    """PettingZoo ``parallel_env()`` at a scenario's config (default: v1, the defaults), a
    fixed random action per agent per episode: (env steps per wall s, simulated s per wall s,
    steps). Observations, action validation, rewards and infos included."""
    cfg = EnvConfig.for_scenario(scenario)
    wall, _, steps, _ = _env_episodes(cfg, FixedRandomActions(), episodes, seed)
    return steps / wall, steps / wall / cfg.comm.comm_hz, steps


def rl_loop_rate(selector: str, n: int, seconds: float, episodes: int,
                 seed: int) -> tuple[float, float, float]:
    """The RL loop through the public API at n robots + n humans, ``comm_hz`` 10:
    ``env.step(iknap_policies.to_actions(sel.select(env.unwrapped.uplink()), env))`` until the
    episode ends (``run_selector``'s env path). Returns (simulated s per wall s, env steps per
    wall s, share of the wall time spent in ``select``) — the last isolates the selector from
    the env's own cost."""
    cfg = EnvConfig().replace(n_robots=n, n_humans=n, comm_hz=10.0, max_time_s=seconds)
    wall, sim_s, steps, select_s = _env_episodes(cfg, iknap_policies.make(selector), episodes,
                                                 seed)
    return sim_s / wall, steps / wall, select_s / wall


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 50], help="n = m values")
    ap.add_argument("--sim-seconds", type=float, default=60.0, help="simulated seconds per run")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--env-episodes", type=int, default=4,
                    help="episodes of the PettingZoo env at the default config (0: skip)")
    ap.add_argument("--markdown", type=Path, default=None,
                    help="also write the output, as an indented block headed by the command, "
                         "to this file (docs/speed.md, which docs/performance.md includes)")
    args = ap.parse_args(argv)
    if args.markdown is None:
        _run(args)
        return
    tee = _Tee(sys.stdout)
    with contextlib.redirect_stdout(tee):
        _run(args)
    command = " ".join(["python -m iknap_bench.bench_speed",
                        *[a for a in (argv if argv is not None else sys.argv[1:])
                          if a != "--markdown" and a != str(args.markdown)]])
    lines = [f"$ {command}", *"".join(tee.parts).rstrip("\n").splitlines()]
    args.markdown.parent.mkdir(parents=True, exist_ok=True)
    args.markdown.write_text("".join(f"    {line}\n" for line in lines))
    print(f"wrote {args.markdown}")


def _run(args: argparse.Namespace) -> None:
    # compile/warm numba kernels outside the measurements (every code path of a short episode)
    run_cycles(make(10, 10.0, args.seed + 1)[0], args.seed + 1)
    for n in args.sizes:
        walls = []
        cfg, world = make(n, args.sim_seconds, args.seed)
        for _ in range(2):  # best of two: the first run of a size may still compile kernels
            sim, wall = run_cycles(cfg, args.seed)
            walls.append(wall)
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
        # every phase runs inside the cycle loop, so the rest is the loop and the selector
        print(f"    {'cycle loop / other':<34s} {pwall - accounted:7.3f} s  "
              f"{100 * (pwall - accounted) / pwall:5.1f}%")

    if args.env_episodes > 0:
        eps = args.env_episodes
        for selector in ("random_pairwise", "iknap"):
            rl_loop_rate(selector, 10, 5.0, 1, args.seed)  # warm the selector's kernels
            # best of two runs (a shared machine only ever slows a run down)
            sim_rate, rate, share = max(rl_loop_rate(selector, 10, args.sim_seconds, eps,
                                                     args.seed) for _ in range(2))
            print(f"RL loop (env.step + uplink() + {selector}.select + to_actions, 10 + 10, "
                  f"comm_hz 10, {eps} episodes, best of 2): {sim_rate:.0f} sim-s per wall s "
                  f"({_goal(sim_rate, RL_LOOP_GOAL)}), {rate:.0f} env steps per wall s, "
                  f"select {100 * share:.0f}% of the wall time")
        ours = float("nan")
        for world, label in (("v1", "default config = scenario v1, 12 + 18"),
                             ("v0", "scenario v0, 8 + 12")):
            rate, sim_rate, steps = max(env_rate(eps, args.seed, world) for _ in range(2))
            print(f"PettingZoo parallel_env ({label}, comm_hz 5, fixed random actions, {eps} "
                  f"episodes, {steps} steps, best of 2): {rate:.0f} env steps per wall s"
                  + (f" ({_goal(rate, ENV_STEPS_GOAL)})" if world == "v1" else "")
                  + f" = {sim_rate:.0f} sim-s per wall s")
            if world == "v1":
                ours = rate
        # peers in the same run: machines differ about 2x for the same code, ratios less
        for name, peer in PEERS.items():
            try:
                peer_rate = max(peer(PEER_STEPS, args.seed) for _ in range(2))
            except ImportError as err:
                print(f"peer {name}: not installed ({err.name}; pip install -e '.[peers]')")
                continue
            print(f"peer {name} (random actions, {PEER_STEPS} steps, best of 2): "
                  f"{peer_rate:.0f} env steps per wall s; iknap default / peer = "
                  f"{ours / peer_rate:.2f}")


#: env steps per peer measurement
PEER_STEPS = 2000


def rware_rate(steps: int, seed: int) -> float:
    """rware's ``rware-small-12ag-v2`` (12 agents; Gymnasium API), seeded random actions:
    env steps per wall s (resets included)."""
    import gymnasium as gym
    import rware  # noqa: F401  (registers the ids)

    env = gym.make("rware-small-12ag-v2", disable_env_checker=True)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if np.all(term) or np.all(trunc):
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def mpe2_rate(steps: int, seed: int) -> float:
    """MPE2's ``simple_spread_v4`` with N = 12 (PettingZoo parallel API), seeded random
    actions: env steps per wall s (resets included)."""
    from mpe2 import simple_spread_v4

    env = simple_spread_v4.parallel_env(N=12, max_cycles=25)
    env.reset(seed=seed)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(seed + i)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step({a: env.action_space(a).sample() for a in env.agents})
        if not env.agents:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


PEERS = {"rware-small-12ag": rware_rate, "MPE2 simple_spread N = 12": mpe2_rate}


#: The goals for the RL loop (docs/design.md, "Speed goals"): simulated s per wall s through the
#: public API at 10 + 10 with iKnap, and env steps per wall s at the default config.
RL_LOOP_GOAL, ENV_STEPS_GOAL = 200.0, 2000.0


def _goal(value: float, goal: float) -> str:
    return f"goal {goal:.0f}: {'reached' if value >= goal else 'not reached'}"


class _Tee:
    """stdout that also keeps what was written (``--markdown``)."""

    def __init__(self, stream: Any) -> None:
        self.stream = stream
        self.parts: list[str] = []

    def write(self, text: str) -> int:
        self.parts.append(text)
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()


if __name__ == "__main__":
    main()
