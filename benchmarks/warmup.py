"""Compile the numba kernels once, in parallel, before episodes run (cold start).

Every kernel is ``numba.njit(cache=True)``: once compiled, a process loads it from the on-disk
cache (``.numba_cache/<digest of the sources>`` beside the packages, see
``iknap_env._numba_cache``, or ``NUMBA_CACHE_DIR``) in milliseconds. On a fresh
clone that cache is empty and the first episode compiles everything: 25-40 CPU-seconds (more on
a loaded machine) over about a hundred kernels -- the env's ~26 s (crowd and ORCA, avoidance
and control, perception, fusion, layout search), iKnap's knapsack ~9 s, and numba's own numpy
overloads ~7 s, which every compiling process compiles again. Left to the workers of a run,
every worker would compile all of it at once — W workers, W times the work, the first episode
of each waiting for all of it.

:func:`warm_up` instead compiles the independent groups (crowd; robot control; each selector)
in separate processes at the same time, each writing the shared cache (after compiling what
they all share, the reset's layout search and sensing, once here), then runs one short
episode here that loads those and compiles the few kernels left (message fusion, contacts).
Wall time is then about the largest group instead of the sum -- on idle cores. Last, two short
episodes through the PettingZoo API (dict and flat observations, actions of every common dtype)
compile what only the env runs: observations, masks and the action scatter. Where the cores
are busy, processes only contend (each also compiles numba's own numpy overloads again): on this
2-core machine at load 7, 2 processes took 50 s and 1 process 41 s for the same kernels. So the
default is one process per *idle* core (CPU count minus the 1-minute load average, at least 1).
It is best effort: a group that fails only means its kernels compile later, where first used.

    python -m iknap_bench.warmup                  # the env and the quick preset's selectors
    python -m iknap_bench.warmup iknap ocbc       # the env and these selectors

It prints each stage when it starts and each group as it finishes (``--quiet``: only the
total), so that a cold start of a minute or more is never silent.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

import numpy as np

from iknap_bench.cli import add_quiet, add_version, prog

__all__ = ["warm_up", "warm_for", "idle_cpus", "DEFAULT_SELECTORS"]

#: [s] a reset faster than this loaded its kernels from the cache (a cold one compiles ~5-10 s).
WARM_RESET_S = 2.0

#: Selectors warmed when none are named (``scripts/setup.sh``): the numba kernels of the quick
#: preset's selectors (iKnap's 0/1 knapsack, OCBC's simulation, AoI's multiple-choice knapsack).
DEFAULT_SELECTORS: tuple[str, ...] = ("iknap", "ocbc", "aoi")


def _reset_sim(**overrides: float):
    from iknap_env.config import EnvConfig
    from iknap_env.simulation import Simulation

    sim = Simulation(EnvConfig().replace(max_time_s=2.0, **overrides))
    sim.reset(np.random.default_rng(0))
    return sim


def _group_crowd() -> None:
    sim = _reset_sim()
    sim._crowd()
    # the FSM transitions (goal reached, dwell over, walk timeout) run only once a worker is
    # due, which no 2-s episode sees: called once here as the crowd's step calls them
    pos = np.ascontiguousarray(sim.world.human_pos, dtype=np.float64).reshape(-1, 2)
    sim.crowd._fsm_transitions(pos, sim.t, sim.rng_crowd)


def _group_control() -> None:
    _reset_sim()._control()


#: The selector groups' episode: short, and busy enough that a selector's kernels all run. One
#: ``select`` at a reset would not do: OCBC has no candidate then (nor in the first 30 s at the
#: v1 default; at 6 + 9 from t = 0.2 s), so its bandit kernels would compile later, in every
#: worker at once (17 s for each worker's first OCBC episode in the quick preset on a fresh
#: clone).
SELECTOR_WARM_UP: dict[str, float] = {"n_robots": 6, "n_humans": 9, "max_time_s": 2.0}


def _group_selector(spec: str) -> None:
    from iknap_bench.episode import Hooks, make_selector, run_selector
    from iknap_env.config import EnvConfig

    sel = make_selector(spec)
    if getattr(sel, "needs_observations", False):  # per-agent policies: no kernels of their own
        _reset_sim()
        return
    run_selector(EnvConfig().replace(**SELECTOR_WARM_UP), sel, 0, use_env=False,
                 hooks=Hooks(until_done=False))


def _run_group(name: str, arg: str | None) -> tuple[str, float, str]:
    """One group in a worker process: (name, seconds, error or '')."""
    t0 = time.perf_counter()
    groups: dict[str, Callable[..., None]] = {"crowd": _group_crowd, "control": _group_control,
                                              "selector": _group_selector}
    try:
        groups[name](*(() if arg is None else (arg,)))
        return name if arg is None else f"{name} {arg}", time.perf_counter() - t0, ""
    except Exception as exc:  # best effort: these kernels then compile where first used
        return name, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}"


def _short_episode(selectors: Sequence[str]) -> None:
    """Everything left (delivery, fusion, contacts, the cycle loop), with messages flowing:
    a short episode of ``unlimited`` through the one episode loop."""
    from iknap_bench.episode import Hooks, make_selector, run_selector
    from iknap_env.config import EnvConfig

    cfg = EnvConfig().replace(max_time_s=2.0, **{"comm.latency_s": 0.0})
    run_selector(cfg, make_selector("unlimited"), 0, use_env=False, hooks=Hooks(until_done=False))


#: dtypes of the actions an RL loop hands to ``step()``; each compiles a specialisation of the
#: action-scatter kernel of its own: bool (masks, README's loop), int8 (``action_space.sample()``,
#: ``iknap_policies.to_actions``), int64 and float32/64 (SB3, TorchRL and other libraries)
ACTION_DTYPES: tuple[type, ...] = (np.bool_, np.int8, np.int64, np.float32, np.float64)


def _api_episodes() -> None:
    """The PettingZoo API's own kernels, which the episode loop's simulation path never
    runs: observations and action masks (dict and flat mode, with the belief sigmas and their
    ``pos_sigma`` variant), the action scatter for every dtype of ``ACTION_DTYPES`` and the
    selection-to-actions gather of a centralized selector (``iknap_policies.to_actions``) and
    the request counts of an empty actions dict."""
    import iknap_env

    for flat in (False, True):
        env = iknap_env.parallel_env(max_time_s=2.0, flat_observation=flat)
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        n, m, slots = env.unwrapped.n, env.unwrapped.m, env.unwrapped.n_slots
        env.step(iknap_env.requests_to_actions(rng.random((n, n, m)) < 0.1, env.possible_agents))
        env.step({})  # no actions: the per-agent path's request counts
        cycle = 0
        while env.agents:
            dtype = ACTION_DTYPES[cycle % len(ACTION_DTYPES)]
            env.step({a: rng.integers(0, 2, slots).astype(dtype) for a in env.agents})
            cycle += 1


def idle_cpus() -> int:
    """CPUs this process may use minus the 1-minute load average, rounded, at least 1."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    return max(1, min(cpus or 1, round((cpus or 1) - load)))


def warm_up(selectors: Sequence[str] = DEFAULT_SELECTORS, processes: int | None = None,
            verbose: bool = False, say: Callable[[str], None] | None = None) -> float:
    """Fill the numba cache for the env and ``selectors`` (policy strings as in
    ``iknap_bench.run``); returns the wall seconds taken. ``processes`` defaults to one per
    group, at most :func:`idle_cpus`; 1 compiles everything in this process. ``verbose``:
    each stage is announced when it starts and timed when it ends, each group as it
    finishes, through ``say`` (default: ``print``, flushed)."""
    def log(text: str) -> None:
        if verbose:
            if say is None:
                print(text, flush=True)
            else:
                say(text)

    t0 = time.perf_counter()
    log("warm-up 1/3: the reset's kernels (layout search, sensing), here ...")
    _reset_sim()  # the kernels every group needs (layout search, sensing), compiled once here
    t_reset = time.perf_counter()
    jobs: list[tuple[str, str | None]] = [("crowd", None), ("control", None)]
    jobs += [("selector", s) for s in dict.fromkeys(selectors)]
    procs = min(len(jobs), processes or idle_cpus())
    cached = t_reset - t0 < WARM_RESET_S
    if cached:  # the reset's kernels came from the cache: so will the rest, and starting
        procs = 1  # processes would only cost time
    log(f"  reset {t_reset - t0:.1f} s" + (" (from the cache)" if cached else " (compiled)"))
    names = ", ".join(name if arg is None else f"{name} {arg}" for name, arg in jobs)
    log(f"warm-up 2/3: {len(jobs)} groups ({names}) in {procs} process"
        f"{'es' if procs > 1 else ''} ...")
    results: list[tuple[str, float, str]] = []

    def done(result: tuple[str, float, str]) -> None:
        name, sec, err = result
        results.append(result)
        log(f"  {name:<20s} {sec:6.1f} s" + (f"  (failed: {err})" if err else ""))

    if procs > 1:
        ctx = multiprocessing.get_context("spawn")  # as iknap_bench.run: no fork of threads
        with ProcessPoolExecutor(max_workers=procs, mp_context=ctx) as pool:
            for fut in as_completed([pool.submit(_run_group, name, arg) for name, arg in jobs]):
                done(fut.result())
    else:
        for name, arg in jobs:
            done(_run_group(name, arg))
    t1 = time.perf_counter()
    log(f"  groups {t1 - t_reset:.1f} s")
    log("warm-up 3/3: a short episode, the PettingZoo API and the selectors, here ...")
    _short_episode(selectors)
    _api_episodes()
    for sel in selectors:  # load (or compile) each selector's kernels here too
        _run_group("selector", sel)
    log(f"  short episode + rest {time.perf_counter() - t1:.1f} s")
    return time.perf_counter() - t0


def warm_for(policies: Sequence[str], configs: Sequence[Mapping[str, Any]]) -> float:
    """Fill the numba cache before a run's workers start: :func:`warm_up` for the run's
    policies, then one short episode per distinct scenario of its configs (each reaches its own
    kernel variants: the crowd avoiding robots, the anticipation rule); returns the wall
    seconds."""
    from iknap_bench.episode import run_episode

    t0 = time.perf_counter()
    warm_up(list(dict.fromkeys(policies)))
    for name in dict.fromkeys(str(c.get("scenario", "v1")) for c in configs):
        run_episode({"scenario": name, "n_robots": 3, "n_humans": 4, "max_time_s": 3.0},
                    "random_pairwise", 0)
    return time.perf_counter() - t0


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog=prog("iknap_bench.warmup"),
                                 description=__doc__.split("\n\n")[0])
    add_version(ap)
    ap.add_argument("selectors", nargs="*", default=list(DEFAULT_SELECTORS),
                    help="policy strings whose kernels to compile too (default: "
                         f"{' '.join(DEFAULT_SELECTORS)})")
    ap.add_argument("--processes", type=int, default=None,
                    help="worker processes (default: one per group, at most the idle cores)")
    add_quiet(ap)
    args = ap.parse_args(argv)
    wall = warm_up(args.selectors, args.processes, verbose=not args.quiet)
    print(f"numba kernels compiled or loaded in {wall:.1f} s")


if __name__ == "__main__":
    main()
