"""A bounded fuzz test of the PettingZoo env: random valid configs (small sizes, a few fields
perturbed around their defaults), random valid actions in every accepted form and random
malformed ones, each episode under a wall-clock limit.

Asserted: no exception (a config the warehouse cannot hold may be refused at reset with a
PlacementError), no NaN/inf in observations or rewards, the bandwidth budget never exceeded,
every malformed action refused with a ValueError naming the agent and without advancing the env.
Seeded: a failure names the episode and its config, and reruns alone.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import time
from typing import Any

import numpy as np
import pytest

import iknap_env
from iknap_bench.soak import try_invalid_action
from iknap_env.comm.channel import budget_ok
from iknap_env.config import EnvConfig
from iknap_env.sim.layout import PlacementError

EPISODES = 40
#: [s] wall limit per episode: a warm one takes well under 1 s; the margin is for the few
#: kernels of a mode the warm-up does not run (humans avoiding robots, oracle beliefs, the
#: paper noise model), compiled in the first episode that uses it when the cache is cold
EPISODE_LIMIT_S = 60.0
PERTURBED = 4  # random numeric fields per config scaled by a factor in [0.7, 1.4]
#: fields kept at their defaults by the perturbation (switches, sizes drawn below, and fields
#: whose valid range a relative change can leave: probabilities and fractions)
KEEP = {"robots.n_robots", "humans.n_humans", "world.n_walls", "world.n_cross_aisles",
        "nav.speed_levels", "humans.n_stations", "nav.anticipation", "nav.slowdown_fraction",
        "nav.corner_risk", "max_time_s"}


def _numeric_fields() -> list[str]:
    out = []
    default = EnvConfig()
    for f in dataclasses.fields(default):
        sec = getattr(default, f.name)
        if not dataclasses.is_dataclass(sec):
            continue
        for g in dataclasses.fields(sec):
            key, v = f"{f.name}.{g.name}", getattr(sec, g.name)
            if str(g.type) == "float" and math.isfinite(v) and v > 0 and key not in KEEP:
                out.append(key)
    return out


NUMERIC = _numeric_fields()


def draw_config(rng: np.random.Generator) -> dict[str, Any]:
    """A random valid config (rejection-sampled: perturbations the config refuses are drawn
    again)."""
    default = EnvConfig()
    while True:
        cfg: dict[str, Any] = {
            "n_robots": int(rng.integers(1, 5)),
            "n_humans": int(rng.integers(0, 6)),
            "n_walls": int(rng.integers(0, 5)),
            "noise_model": str(rng.choice(["quadratic", "paper"])),
            "noise_alpha": float(rng.uniform(0.005, 0.1)),
            "latency_s": float(rng.choice([0.0, 0.1, 0.35])),
            "comm_hz": float(rng.choice([2.0, 5.0, 10.0])),
            "bandwidth": float(rng.choice([0.0, 3.0, 10.0, math.inf])),
            "horizon_s": float(rng.uniform(1.0, 6.0)),
            "max_time_s": float(rng.uniform(2.0, 4.0)),
            "flat_observation": bool(rng.random() < 0.3),
            "nav.oracle": bool(rng.random() < 0.2),
            "nav.anticipation": float(rng.choice([0.0, 0.5])),
            "humans.avoid_robots": str(rng.choice(["none", "seen", "all"])),
            "debug": True,
        }
        for key in rng.choice(NUMERIC, size=PERTURBED, replace=False):
            sec, name = key.split(".")
            cfg[key] = getattr(getattr(default, sec), name) * float(rng.uniform(0.7, 1.4))
        try:
            EnvConfig().replace(**cfg)
        except ValueError:
            continue
        return cfg


def good_action(rng: np.random.Generator, slots: int) -> tuple[Any, int] | None:
    """A random well-formed action in one of the accepted forms, and its request count; None
    for leaving the agent out."""
    bits = rng.integers(0, 2, size=slots)
    form = int(rng.integers(6))
    if form == 0:
        return None
    if form == 1:
        return (None, 0)
    action: Any = [bits.astype(np.int8), bits.astype(bool), bits.tolist(),
                   bits.astype(np.float32), bits.astype(np.int64)][form - 1]
    return action, int(bits.sum())


class _Timeout(Exception):
    pass


def _alarm(signum: int, frame: Any) -> None:
    raise _Timeout


def _finite_observations(obs: dict[str, Any]) -> bool:
    for o in obs.values():
        for arr in (o.values() if isinstance(o, dict) else [o]):
            if not np.all(np.isfinite(np.asarray(arr, dtype=np.float64))):
                return False
    return True


def run_fuzz_episode(index: int, seed: int = 0) -> dict[str, int]:
    rng = np.random.default_rng([seed, index])
    cfg = draw_config(rng)
    where = f"fuzz episode {index} (seed {seed}), config {cfg}"
    env = iknap_env.parallel_env(**cfg)
    try:
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
    except PlacementError:
        return {"episodes": 0, "rejected": 1, "invalid": 0}
    assert _finite_observations(obs), where
    slots = env.unwrapped.n_slots
    invalid = 0
    while env.agents:
        if rng.random() < 0.3:
            invalid += 1
            kind, finding = try_invalid_action(env, rng)
            assert finding is None, f"{where}: {finding}"
        actions, expect = {}, {}
        for agent in env.agents:
            drawn = good_action(rng, slots)
            if drawn is not None:
                actions[agent], expect[agent] = drawn
        obs, rewards, _, _, infos = env.step(actions)
        assert _finite_observations(obs), where
        assert all(math.isfinite(r) for r in rewards.values()), (where, rewards)
        for agent, info in infos.items():
            comm = info["comm"]
            assert budget_ok(comm["bandwidth_used"], comm["bandwidth_budget"]), (where, comm)
            assert comm["own_requested"] == expect.get(agent, 0), (where, agent, comm)
            if "episode" in info:
                assert info["episode"]["budget_violations"] == 0, where
    return {"episodes": 1, "rejected": 0, "invalid": invalid}


def test_fuzz_episodes() -> None:
    from iknap_bench.warmup import warm_up

    warm_up(selectors=(), processes=1)  # compiling is not what the time limit is about
    totals = {"episodes": 0, "rejected": 0, "invalid": 0}
    old = signal.signal(signal.SIGALRM, _alarm)
    t_all = time.perf_counter()
    try:
        for index in range(EPISODES):
            signal.setitimer(signal.ITIMER_REAL, EPISODE_LIMIT_S)
            try:
                counts = run_fuzz_episode(index)
            except _Timeout:
                pytest.fail(f"fuzz episode {index} ran past {EPISODE_LIMIT_S} s")
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            for k, v in counts.items():
                totals[k] += v
    finally:
        signal.signal(signal.SIGALRM, old)
    print(f"fuzz: {totals} in {time.perf_counter() - t_all:.1f} s")
    assert totals["episodes"] >= EPISODES // 2, totals  # most configs fit the warehouse
    assert totals["invalid"] >= EPISODES, totals
