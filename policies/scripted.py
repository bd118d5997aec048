"""Scripted baselines (paper Sec. V-G): no communication, random broadcast / pairwise, unlimited.

**Budget.** ``Unlimited``, ``RandomBroadcast`` and ``RandomPairwise`` ignore the budget ``B``
by default, as in the paper: when their requests exceed ``B``, the infrastructure admits them
in a seeded random order and drops the overflow (counted in ``infos["comm"]["dropped"]``) — a
real channel cannot exceed its capacity. With ``budget_aware=True`` the random baselines
instead visit their chosen items in a random order and stop at the first one that no longer
fits (a broadcast item costs ``sum_b beta_ab`` over all receivers ``b != a``), so nothing is
dropped. ``Unlimited`` is the ceiling "every fresh observation to everyone" and is meant to be
run with ``bandwidth = inf``.

Randomness: one ``numpy.random.Generator`` per selector, ``default_rng(seed)`` at construction
and again at ``reset(seed)`` when ``seed`` is not None; no global RNG.
"""

from __future__ import annotations

import time

import numpy as np

from iknap_env import to_other_robots
from iknap_policies.base import Uplink

__all__ = ["NoComm", "RandomBroadcast", "RandomPairwise", "Unlimited"]


def _check_p(p: float) -> float:
    if not (isinstance(p, int | float) and 0.0 <= float(p) <= 1.0):
        raise ValueError(f"p must be a number in [0, 1], got {p!r}")
    return float(p)


def _fit_in_order(costs: np.ndarray, order: np.ndarray, budget: float) -> np.ndarray:
    """Take items in ``order`` while the running cost stays <= budget; stop at the first misfit."""
    keep = np.zeros(costs.shape[0], dtype=bool)
    if not np.isfinite(budget):
        keep[order] = True
        return keep
    cum = np.cumsum(costs[order])
    k = int(np.searchsorted(cum, budget, side="right"))
    keep[order[:k]] = True
    return keep


class _Seeded:
    name = "scripted"

    def __init__(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.last_ms = 0.0

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)


class NoComm(_Seeded):
    """Never sends anything (robots rely on their own sensors)."""

    name = "No communication"

    def select(self, uplink: Uplink) -> np.ndarray:
        t0 = time.perf_counter()
        out = np.zeros((uplink.n, uplink.n, uplink.m), dtype=bool)
        self.last_ms = (time.perf_counter() - t0) * 1e3
        return out


class Unlimited(_Seeded):
    """Every fresh observation to every other robot; ignores the budget (run with B = inf)."""

    name = "Unlimited"

    def select(self, uplink: Uplink) -> np.ndarray:
        t0 = time.perf_counter()
        out = to_other_robots(uplink.fresh)
        self.last_ms = (time.perf_counter() - t0) * 1e3
        return out


class _RandomSelector(_Seeded):
    """Shared parameters of the random baselines: the send probability ``p`` and whether to stop
    at the budget (``budget_aware``, visiting the picked items in random order)."""

    def __init__(self, p: float = 0.5, budget_aware: bool = False, seed: int | None = None):
        super().__init__(seed)
        self.p = _check_p(p)
        self.budget_aware = bool(budget_aware)


class RandomBroadcast(_RandomSelector):
    """Each fresh ``(a, h)`` is broadcast to all other robots with probability ``p``.

    ``budget_aware=False`` (paper): the budget is ignored, overflow is dropped by the channel.
    """

    name = "Random broadcast"

    def select(self, uplink: Uplink) -> np.ndarray:
        t0 = time.perf_counter()
        n, m = uplink.n, uplink.m
        fresh = np.asarray(uplink.fresh, dtype=bool)
        pick = fresh & (self.rng.random((n, m)) < self.p)
        if self.budget_aware and np.isfinite(uplink.bandwidth):
            a, h = np.nonzero(pick)
            cost = np.asarray(uplink.costs, dtype=np.float64).sum(axis=1)[a]
            keep = _fit_in_order(cost, self.rng.permutation(a.size), float(uplink.bandwidth))
            pick = np.zeros((n, m), dtype=bool)
            pick[a[keep], h[keep]] = True
        out = to_other_robots(pick)
        self.last_ms = (time.perf_counter() - t0) * 1e3
        return out


class RandomPairwise(_RandomSelector):
    """Each candidate ``(a, b, h)`` (a holds a fresh observation of h, b != a) is sent
    independently with probability ``p``.

    ``budget_aware=False`` (paper): the budget is ignored, overflow is dropped by the channel.
    """

    name = "Random pairwise"

    def select(self, uplink: Uplink) -> np.ndarray:
        t0 = time.perf_counter()
        n, m = uplink.n, uplink.m
        cand = to_other_robots(uplink.fresh)
        pick = cand & (self.rng.random((n, n, m)) < self.p)
        if self.budget_aware and np.isfinite(uplink.bandwidth):
            a, b, h = np.nonzero(pick)
            cost = np.asarray(uplink.costs, dtype=np.float64)[a, b]
            keep = _fit_in_order(cost, self.rng.permutation(a.size), float(uplink.bandwidth))
            pick = np.zeros((n, n, m), dtype=bool)
            pick[a[keep], b[keep], h[keep]] = True
        self.last_ms = (time.perf_counter() - t0) * 1e3
        return pick
