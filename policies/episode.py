"""One episode of a selector: a config, a policy string and a seed in, one row of metrics out
(the benchmark's unit of work, ``iknap_bench.episode``; the trainers evaluate through it).

``run_episode(config, policy, seed)`` is the unit of work of every study and the public entry
point for users who want single episodes::

    >>> from iknap_bench import run_episode
    >>> row = run_episode({"n_robots": 2, "n_humans": 2, "max_time_s": 10}, "iknap", 1_000_000)
    >>> row["makespan"], row["timeout"], row["optimizer_ms"]  # doctest: +SKIP

Policy strings (:func:`parse_policy`):

* a registry name: ``iknap``, ``ocbc``, ``none``, ... (``iknap_policies.available()``);
* a name with keyword arguments: ``random_pairwise:p=0.3``, ``iknap:p1=1,p2=0.5``
  (values are Python literals -- numbers, ``True``/``False``, ``None`` -- else strings);
* ``NAME:tuned``: the selector's committed tuned setting (``iknap_policies.tuned(NAME)``,
  written by ``python -m iknap_bench.tune``; ``iknap:tuned`` may build ``iknap_mc``);
* a learned checkpoint: ``ppo:PATH`` / ``ppo_knapsack:PATH`` (= ``iknap_policies.make("ppo",
  path=PATH)``); further arguments after a comma: ``ppo:path=PATH,deterministic=False``.

Seeds. The scenario (layout, starts, goals, crowd, sensor noise, channel admission order) is
drawn from ``numpy.random.default_rng(seed)``, exactly as ``env.reset(seed=seed)`` does. The
selector is reset with ``seed + SELECTOR_SEED_OFFSET`` (2**31), so its random stream is never the
scenario's stream of the same or of any other evaluation episode. Evaluation seeds start at
``EVAL_SEED_BASE`` = 1,000,000: training uses seeds 0 ... 999,999, so a learned policy is never
evaluated on a scenario it was trained on.

Two paths, same episode. Centralized selectors run on :class:`iknap_env.simulation.Simulation`
directly (the env is a thin adapter over it; this skips building observations). Per-agent
policies (``needs_observations = True``, e.g. ``iknap_policies.AgentPolicySelector``) need the
observations, so they run through ``iknap_env.parallel_env``. Both truncate after
``config.max_cycles`` cycles and return the same metrics for the same selections.
"""

from __future__ import annotations

import ast
import math
import statistics
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

import iknap_env
import iknap_policies
from iknap_env.config import EVAL_SEED_BASE, EnvConfig
from iknap_env.simulation import Simulation

__all__ = [
    "EVAL_SEED_BASE",
    "SELECTOR_SEED_OFFSET",
    "parse_policy",
    "make_selector",
    "make_config",
    "run_episode",
    "run_selector",
    "record_episode",
    "Hooks",
    "Step",
    "format_error",
]

#: The selector of episode ``seed`` is reset with ``seed + SELECTOR_SEED_OFFSET``.
SELECTOR_SEED_OFFSET = 2**31
#: Learned policies whose ``name:VALUE`` form means ``path=VALUE``.
_PATH_POLICIES = ("ppo", "ppo_knapsack")


def _literal(text: str) -> Any:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_policy(spec: str) -> tuple[str, dict[str, Any]]:
    """``"random_pairwise:p=0.3"`` -> ``("random_pairwise", {"p": 0.3})``.

    Raises ValueError for an empty spec, an unknown name (listing ``iknap_policies.available()``) or
    a malformed argument list.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"policy must be a non-empty string, got {spec!r}; "
                         f"allowed: {iknap_policies.available()}")
    name, _, rest = spec.strip().partition(":")
    name = name.strip()
    if name not in iknap_policies.available():
        raise ValueError(f"unknown policy {name!r} (in {spec!r}); allowed: "
                         f"{iknap_policies.available()}, optionally as NAME:key=value,...")
    kwargs: dict[str, Any] = {}
    if not rest:
        return name, kwargs
    if rest.strip() == "tuned":  # the committed tuned setting (iknap_policies.tuned)
        return iknap_policies.tuned(name)
    if name in _PATH_POLICIES and "=" not in rest.split(",", 1)[0]:
        path, _, rest = rest.partition(",")
        kwargs["path"] = path
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq or not key.strip().isidentifier():
            raise ValueError(f"malformed policy argument {item!r} in {spec!r}; "
                             "allowed: NAME:key=value,key=value (or ppo:PATH)")
        kwargs[key.strip()] = _literal(value.strip())
    return name, kwargs


def make_selector(spec: str) -> Any:
    """Build the selector a policy string names (ValueError for bad names or arguments)."""
    name, kwargs = parse_policy(spec)
    return iknap_policies.make(name, **kwargs)


def make_config(config: EnvConfig | Mapping[str, Any] | None) -> EnvConfig:
    """An EnvConfig from a (flat, dotted or nested) dict; ValueError names a bad key/value."""
    if isinstance(config, EnvConfig):
        return config.validate()
    return EnvConfig.from_dict(dict(config or {}))


def format_error(exc: BaseException) -> str:
    """``Type: message (at file:line)`` on one line (CSV rows are one line each)."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {frames[-1].filename}:{frames[-1].lineno})" if frames else ""
    return " ".join(f"{type(exc).__name__}: {exc}{where}".split())


def _select_ms(selector: Any, t0: float) -> float:
    wall = (time.perf_counter() - t0) * 1e3
    reported = getattr(selector, "last_ms", None)
    if isinstance(reported, int | float) and math.isfinite(reported) and reported > 0:
        return float(reported)
    return wall


@dataclass
class Step:
    """What an episode hook sees: the simulation, the env (None on the simulation path), the
    cycles run so far, and what the last cycle returned: ``result`` (``Simulation.cycle``'s
    stats; on the env path ``env.unwrapped.last_cycle``) and, on the env path, the
    observations, rewards and infos of the last ``reset``/``step``."""

    sim: Simulation
    env: Any = None
    cycles: int = 0
    result: Mapping[str, Any] | None = None
    observations: Mapping[str, Any] | None = None
    rewards: Mapping[str, Any] | None = None
    infos: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class Hooks:
    """How :func:`run_selector` runs an episode beyond the defaults, and what it calls.

    ``on_reset(step)`` runs after the reset, ``on_cycle(step)`` after every cycle (the same
    :class:`Step`, updated). ``max_cycles`` stops earlier than the config's cap (metrics are
    then those of a truncated episode). ``until_done=False`` runs all the cycles even after
    every robot arrived (throughput benchmarks; simulation path only). ``phase_totals``: a
    dict that receives the wall seconds per phase of the simulation
    (:meth:`iknap_env.simulation.Simulation.time_phases`), timed from the reset on.
    """

    on_reset: Callable[[Step], None] | None = None
    on_cycle: Callable[[Step], None] | None = None
    max_cycles: int | None = None
    until_done: bool = True
    phase_totals: dict[str, float] | None = None


_NO_HOOKS = Hooks()


def _run_sim(cfg: EnvConfig, selector: Any, seed: int,
             hooks: Hooks) -> tuple[dict[str, Any], list[float]]:
    sim = Simulation(cfg)
    sim.reset(np.random.default_rng(seed))
    if hooks.phase_totals is not None:
        sim.time_phases(hooks.phase_totals)
    step = Step(sim)
    if hooks.on_reset is not None:
        hooks.on_reset(step)
    limit = cfg.max_cycles if hooks.max_cycles is None else hooks.max_cycles
    times: list[float] = []
    while (not sim.done or not hooks.until_done) and step.cycles < limit:
        t0 = time.perf_counter()
        selection = selector.select(sim.uplink)
        times.append(_select_ms(selector, t0))
        step.result = sim.cycle(selection)
        step.cycles += 1
        if hooks.on_cycle is not None:
            hooks.on_cycle(step)
    return sim.metrics(not sim.done), times


def _run_env(cfg: EnvConfig, selector: Any, seed: int,
             hooks: Hooks) -> tuple[dict[str, Any], list[float]]:
    env = iknap_env.parallel_env(cfg)
    try:
        observations, infos = env.reset(seed=seed)
        base = env.unwrapped
        if hooks.phase_totals is not None:
            base.sim.time_phases(hooks.phase_totals)
        step = Step(base.sim, env, observations=observations, infos=infos)
        if hooks.on_reset is not None:
            hooks.on_reset(step)
        observe = getattr(selector, "observe", None)
        if callable(observe):
            observe(observations, episode_start=True)
        limit = cfg.max_cycles if hooks.max_cycles is None else hooks.max_cycles
        times: list[float] = []
        metrics: dict[str, Any] | None = None
        while env.agents and step.cycles < limit:
            t0 = time.perf_counter()
            selection = selector.select(base.uplink())
            times.append(_select_ms(selector, t0))
            observations, rewards, _, _, infos = env.step(iknap_policies.to_actions(selection,
                                                                                    env))
            step.cycles += 1
            step.result, step.observations = base.last_cycle, observations
            step.rewards, step.infos = rewards, infos
            if callable(observe):
                observe(observations)
            for info in infos.values():
                if "episode" in info:
                    metrics = dict(info["episode"])
                    break
            if hooks.on_cycle is not None:
                hooks.on_cycle(step)
        if metrics is None and env.agents:  # stopped by hooks.max_cycles
            metrics = base.sim.metrics(truncated=True)
        if metrics is None:
            raise RuntimeError("the env ended without infos[agent]['episode'] metrics")
        return metrics, times
    finally:
        env.close()


def run_selector(cfg: EnvConfig, selector: Any, seed: int, use_env: bool | None = None,
                 hooks: Hooks | None = None) -> tuple[dict[str, Any], list[float]]:
    """Run one episode of ``selector`` (already built) -> (metrics, select() times in ms).

    The one episode loop: the benchmark, the gate, the speed benches and the soak run through
    it (``hooks``: what they add -- per-cycle checks, timing, an earlier stop). The selector is
    reset with ``seed + SELECTOR_SEED_OFFSET``; the scenario is ``default_rng(seed)``.
    ``use_env=None`` picks the env path only for selectors with ``needs_observations``.
    """
    hooks = _NO_HOOKS if hooks is None else hooks
    selector.reset(seed + SELECTOR_SEED_OFFSET)
    if use_env is None:
        use_env = bool(getattr(selector, "needs_observations", False))
    if use_env and not hooks.until_done:
        raise ValueError("hooks.until_done=False is allowed on the simulation path only "
                         "(use_env=False): the env ends its episode when every robot arrived")
    return (_run_env if use_env else _run_sim)(cfg, selector, seed, hooks)


def record_episode(config: EnvConfig | Mapping[str, Any] | None, policy: Any = None,
                   seed: int = EVAL_SEED_BASE, max_cycles: int | None = None,
                   renderer: Any = None) -> list[np.ndarray]:
    """Run one episode through :func:`run_selector` and return its frames (H x W x 3 uint8):
    the reset, then one frame per cycle (messages delivered in that cycle drawn as arcs).

    ``policy``: a policy string (as :func:`run_episode`), a selector, or None (no messages).
    ``max_cycles`` stops earlier than the config. Frames are drawn by ``renderer`` (default: a
    new ``iknap_env.render.Renderer`` of the config; needs pygame-ce).
    ``iknap_env.render.save_episode_gif(frames, path, fps)`` writes them to a GIF.
    """
    from iknap_env.render import Renderer

    cfg = make_config(config)
    policy = "none" if policy is None else policy
    selector = make_selector(policy) if isinstance(policy, str) else policy
    rend = Renderer(cfg) if renderer is None else renderer
    frames: list[np.ndarray] = []

    def first(step: Step) -> None:
        frames.append(rend.rgb_array(step.sim, delivered=False))

    def each(step: Step) -> None:
        delivered = bool(step.result and step.result["delivered"])
        frames.append(rend.rgb_array(step.sim, delivered=delivered))

    run_selector(cfg, selector, seed, hooks=Hooks(on_reset=first, on_cycle=each,
                                                  max_cycles=max_cycles))
    return frames


def run_episode(config: EnvConfig | Mapping[str, Any] | None, policy: str,
                seed: int) -> dict[str, Any]:
    """Run one seeded episode and return its row.

    Keys: every metric of ``Simulation.metrics`` (``makespan`` is NaN on a timeout, see
    ``timeout``), plus ``policy`` (the string given), ``seed``, ``optimizer_ms`` (median wall
    time of ``select()``, from the selector's ``last_ms``), ``wall_s`` (the whole episode) and
    ``error`` (``""``). Same (config, policy, seed) -> identical metrics; only ``optimizer_ms``
    and ``wall_s`` vary between runs.

    Invalid input -- a bad config key or value, an unknown policy or policy argument, a seed
    that is not a non-negative int -- raises ValueError before anything runs. A failure
    *during* the episode (an exception in the simulation or the selector) is returned as a row
    with ``error`` set (``Type: message (at file:line)``) and no metrics, so a sweep records it
    and goes on.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    seed = int(seed)
    cfg = make_config(config)
    selector = make_selector(policy)
    row: dict[str, Any] = {"policy": policy, "seed": seed}
    t0 = time.perf_counter()
    try:
        metrics, times = run_selector(cfg, selector, seed)
    except Exception as exc:  # recorded, not raised: one bad episode must not end a sweep
        row.update(optimizer_ms=math.nan, wall_s=time.perf_counter() - t0,
                   error=format_error(exc))
        return row
    row.update(metrics)
    row.update(optimizer_ms=statistics.median(times) if times else math.nan,
               wall_s=time.perf_counter() - t0, error="")
    return row
