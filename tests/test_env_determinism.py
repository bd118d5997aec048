"""Multi-step determinism: same config + seed -> the same episode bit for bit.

PettingZoo's ``parallel_seed_test`` checks one step only (pettingzoo 1.27); this runs 100
cycles (over several short episodes, the later ones reset without a seed) with random actions
from a seeded generator (masked slots included) and compares positions, beliefs, deliveries,
observations, rewards and metrics with ``np.array_equal``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

import iknap_env

STEPS = 100
CONFIGS = [
    dict(n_robots=3, n_humans=4, latency_s=0.3, bandwidth=4.0),
    dict(n_robots=2, n_humans=3, latency_s=0.0, bandwidth=math.inf, n_walls=4),
]


def _rollout(overrides: dict, seed: int, action_seed: int = 7) -> dict[str, Any]:
    env = iknap_env.parallel_env(max_time_s=12.0, **overrides)
    obs, _ = env.reset(seed=seed)
    sim = env.unwrapped.sim
    rng = np.random.default_rng(action_seed)
    trace: dict[str, list] = {k: [] for k in ("pos", "mean", "cov", "has", "obs", "reward",
                                               "admitted", "delivered", "state", "episodes")}
    for _ in range(STEPS):
        if not env.agents:  # episodes end early: continue unseeded (the generator goes on)
            obs, _ = env.reset()
        actions = {a: (rng.random(env.n_slots) < 0.5).astype(np.int8) for a in env.agents}
        obs, rew, _, _, infos = env.step(actions)
        trace["pos"].append(sim.world.pos.copy())
        trace["mean"].append(sim.beliefs.mean.copy())
        trace["cov"].append(sim.beliefs.cov.copy())
        trace["has"].append(sim.beliefs.has.copy())
        trace["obs"].append(np.stack([obs[a]["observation"] for a in env.possible_agents]))
        trace["reward"].append(rew["robot_0"])
        trace["admitted"].append(env.unwrapped.last_cycle["admitted_mask"].copy())
        trace["delivered"].append(tuple(np.array(x, copy=True) for x in sim.last_delivered))
        trace["state"].append(env.state())
        if "episode" in infos["robot_0"]:
            trace["episodes"].append(infos["robot_0"]["episode"])
    out: dict[str, Any] = {k: v for k, v in trace.items()}
    out["metrics"] = sim.metrics(truncated=not sim.done)
    return out


def _equal(x: Any, y: Any) -> bool:
    if isinstance(x, dict):
        return x.keys() == y.keys() and all(_equal(x[k], y[k]) for k in x)
    if isinstance(x, list | tuple):
        return len(x) == len(y) and all(_equal(a, b) for a, b in zip(x, y, strict=True))
    return bool(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=np.asarray(x).dtype.kind
                               == "f"))


@pytest.mark.parametrize("overrides", CONFIGS)
def test_same_seed_bit_identical_across_fresh_envs(overrides: dict) -> None:
    a = _rollout(overrides, seed=123)
    b = _rollout(overrides, seed=123)
    assert len(a["pos"]) == STEPS and len(a["episodes"]) >= 1
    for key in a:
        assert _equal(a[key], b[key]), f"{key} differs between two runs with the same seed"
    assert sum(len(d[0]) for d in a["delivered"]) > 0 or overrides["n_humans"] == 0


@pytest.mark.parametrize("overrides", CONFIGS)
def test_different_seed_differs(overrides: dict) -> None:
    a = _rollout(overrides, seed=123)
    c = _rollout(overrides, seed=124)
    assert not _equal(a["pos"], c["pos"])
    assert not _equal(a["mean"], c["mean"])


def test_reset_same_env_reproduces_and_unseeded_reset_continues() -> None:
    env = iknap_env.parallel_env(n_robots=3, n_humans=4, max_time_s=30.0)

    def run() -> list[np.ndarray]:
        out = []
        for _ in range(30):
            env.step({a: np.ones(env.n_slots, np.int8) for a in env.agents})
            out.append(env.unwrapped.sim.world.pos.copy())
        return out

    env.reset(seed=9)
    first = run()
    env.reset(seed=9)
    assert _equal(first, run())
    env.reset()  # no seed: the generator continues, so a different episode
    assert not _equal(first, run())
