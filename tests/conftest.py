"""Shared fixtures and helpers: small configs, staged simulations, geometry checks."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from iknap_env.config import EnvConfig
from iknap_env.simulation import Simulation

#: Overrides that keep a full Simulation small and quick (few bodies, short episodes).
SMALL: dict[str, object] = {"n_robots": 3, "n_humans": 3, "n_walls": 2, "max_time_s": 4.0}


def small_config(**overrides: object) -> EnvConfig:
    """A validated small ``EnvConfig``; keyword overrides take flat or dotted names."""
    return EnvConfig().replace(**{**SMALL, **overrides})


def make_sim(seed: int = 0, **overrides: object) -> Simulation:
    """A reset ``Simulation`` of ``small_config(**overrides)`` seeded with ``seed``."""
    sim = Simulation(small_config(**overrides))
    sim.reset(np.random.default_rng(seed))
    return sim


def broadcast_fresh(sim: Simulation) -> np.ndarray:
    """Requests bool [n, n, m]: every fresh observation to every robot (diagonal included, so
    the channel must mask it)."""
    fresh = sim.uplink.fresh
    return np.broadcast_to(fresh[:, None, :], (sim.n, sim.n, sim.m)).copy()


def box_distance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Euclidean distance [P, K] from points [P, 2] to axis-aligned boxes [K, 4] (0 inside)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    dx = np.maximum.reduce([boxes[None, :, 0] - p[:, None, 0], np.zeros((len(p), len(boxes))),
                            p[:, None, 0] - boxes[None, :, 2]])
    dy = np.maximum.reduce([boxes[None, :, 1] - p[:, None, 1], np.zeros((len(p), len(boxes))),
                            p[:, None, 1] - boxes[None, :, 3]])
    return np.hypot(dx, dy)


def penetration(points: np.ndarray, radius: float | np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """How deep [P] discs of ``radius`` centred at ``points`` reach into the nearest box
    (<= 0 when clear). A centre inside a box counts as at least ``radius`` deep."""
    d = box_distance(points, boxes).min(axis=1)
    return np.asarray(radius) - d


@pytest.fixture
def sim_factory() -> Callable[..., Simulation]:
    return make_sim
