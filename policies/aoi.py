"""Age-of-information selector: tell each receiver what it knows least recently, where it matters.

The age of information (AoI) of receiver ``b`` about worker ``h`` is the time since the newest
information ``b`` holds about ``h`` (``uplink.belief_age``; infinite if it never saw nor was told
about ``h``). AoI scheduling (Kaul, Yates and Gruteser, "Real-time status: how often should one
update?", INFOCOM 2012) asks which status updates to send over a shared channel so that the
receivers' information stays fresh; for many sources sharing one channel, the greedy
*max-age-first* rule and the Whittle index policy are near-optimal (Kadota, Sinha, Uysal-Biyikoglu,
Singh and Modiano, "Scheduling policies for minimizing age of information in broadcast wireless
networks", IEEE/ACM ToN 2018). With a reliable channel and weight ``w`` the Whittle index of a
source of age ``A`` (in slots of length δ) is ``w · A (A + δ) / 2``: it grows quadratically with the
age, so one very stale belief outranks several slightly stale ones.

Value of a candidate message ``(a, b, h)`` — "a sends its fresh observation of h to b":

    value = w_bh · Ā (Ā + δ) / 2,        Ā = min(belief_age[b, h], age_cap_s)

* ``δ`` is the communication period (the slot length). The age is capped at ``age_cap_s``
  (default 10 s, about the time a walking worker needs to cross the warehouse) so that a worker
  ``b`` never heard of (age ∞) gets a finite, largest value.
* ``w_bh`` is the relevance of ``h`` to ``b``'s motion: ``exp(-d² / (2 ℓ²))`` where ``d`` is the
  distance from the observed position of ``h`` (its most accurate fresh observation this cycle,
  moved to ``belief_time``) to the nearest point of ``b``'s planned motion over the next
  ``lookahead_s`` seconds at cruise speed (``iknap_policies.utility.planned_motion``), and
  ``ℓ = relevance_m``. A worker beside the receiver's route matters; one across the warehouse
  hardly does. Receivers already at their goal get ``w = 0`` (they no longer move).
* The uncertainty of ``b``'s belief enters through its age: beliefs are constant-velocity
  Kalman filters with white-noise acceleration, so the believed position's σ grows
  monotonically (≈ t^1.5) with the time since the last update, and a receiver that sees ``h``
  itself has age ≈ 0 and value ≈ 0 — nothing to refresh.

At most one message per ``(b, h)`` per cycle: a second message about the same worker to the same
receiver resets the same age once. The selection is a multiple-choice knapsack with groups
``(b, h)`` and the real costs ``β_ab``. Because the value above depends only on the group, every
optimal solution can use the cheapest sender of each group (swapping any chosen sender for a
cheaper one keeps the value and lowers the cost), so the multiple-choice knapsack reduces
*exactly* to a 0/1 knapsack over one item per group — the cheapest sender (ties: the smaller
observation σ, then the lower sender index) — solved by :func:`iknap_policies.knapsack.solve`.
With an unlimited budget every group with a positive value is sent once.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from iknap_policies import knapsack
from iknap_policies.base import Uplink
from iknap_policies.utility import observations_now, planned_motion, time_grid

__all__ = ["AoI", "aoi_values", "group_representatives"]


def _check_positive(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def aoi_values(uplink: Uplink, *, age_cap_s: float = 10.0, relevance_m: float = 4.0,
               lookahead_s: float = 5.0, cycle_s: float = 0.2,
               dt: float = 0.25) -> dict[str, np.ndarray]:
    """Every sendable candidate and its AoI terms (module docstring).

    Returns a dict of 1-D arrays over the candidates ``uplink.candidates()``: ``a, b, h``
    (int64), ``age`` (capped receiver age [s]), ``relevance`` (w in [0, 1]), ``value``,
    ``cost`` (β_ab) and ``sigma`` (the sender's perceived σ_pos [m]).
    """
    a, b, h = (np.asarray(x, dtype=np.int64) for x in uplink.candidates())
    out: dict[str, np.ndarray] = {"a": a, "b": b, "h": h}
    if a.size == 0:
        z = np.zeros(0)
        out.update(age=z, relevance=z, value=z, cost=z, sigma=z)
        return out
    age = np.minimum(np.asarray(uplink.belief_age, dtype=np.float64)[b, h], age_cap_s)
    age = np.where(np.isfinite(age), np.maximum(age, 0.0), age_cap_s)
    obs_mean, obs_sigma = observations_now(uplink)
    times = time_grid(lookahead_s, dt)
    traj = planned_motion(uplink, times)  # [n, T, 2]
    sigma = obs_sigma[a, h, 0]
    # where the worker is: the most accurate fresh observation of it (smallest σ, then the
    # lowest sender index), the same for every candidate about that worker — so the value
    # depends on the group (b, h) only, which makes the reduction below exact
    best = np.lexsort((a, sigma, h))
    first = np.ones(best.size, dtype=bool)
    first[1:] = h[best[1:]] != h[best[:-1]]
    where = np.zeros((uplink.m, 2))
    where[h[best[first]]] = obs_mean[a[best[first]], h[best[first]], 0:2]
    p = where[h]  # [N, 2]
    d2 = np.min(np.sum((traj[b] - p[:, None, :]) ** 2, axis=2), axis=1)
    rel = np.exp(-d2 / (2.0 * relevance_m * relevance_m))
    rel[np.asarray(uplink.at_goal, dtype=bool)[b]] = 0.0
    value = rel * age * (age + cycle_s) / 2.0
    out.update(age=age, relevance=rel, value=value,
               cost=np.asarray(uplink.costs, dtype=np.float64)[a, b], sigma=sigma)
    return out


def group_representatives(u: dict[str, np.ndarray], m: int) -> np.ndarray:
    """Candidate indices of one representative per group (b, h) of :func:`aoi_values`'s output:
    the cheapest sender, then the smaller σ, then the lower sender index (group order)."""
    group = u["b"] * m + u["h"]
    order = np.lexsort((u["a"], u["sigma"], u["cost"], group))  # lexsort: last key first
    first = np.ones(order.size, dtype=bool)
    first[1:] = group[order[1:]] != group[order[:-1]]
    return order[first]


class AoI:
    """Age-of-information selector (module docstring): Whittle-style AoI value × path relevance,
    one message per (receiver, worker), exact knapsack over the real costs.

    Parameters
    ----------
    age_cap_s: [s] cap of the receiver's age (a never-heard-of worker counts as this old).
    relevance_m: [m] length scale ℓ of the relevance ``exp(-d²/2ℓ²)`` to the receiver's path.
    lookahead_s: [s] how far along its planned motion (at cruise speed) a receiver looks.
    cycle_s: [s] slot length δ of the Whittle index (default 0.2 = the default 5 Hz cycle).
    """

    name = "AoI"

    def __init__(self, *, age_cap_s: float = 10.0, relevance_m: float = 4.0,
                 lookahead_s: float = 5.0, cycle_s: float = 0.2,
                 seed: int | None = None) -> None:
        self.age_cap_s = _check_positive("age_cap_s", age_cap_s)
        self.relevance_m = _check_positive("relevance_m", relevance_m)
        self.lookahead_s = _check_positive("lookahead_s", lookahead_s)
        self.cycle_s = _check_positive("cycle_s", cycle_s)
        self.last_ms = 0.0
        self.last_info: dict[str, Any] = {}

    def reset(self, seed: int | None = None) -> None:
        """AoI is deterministic; nothing to reseed."""

    def values(self, uplink: Uplink) -> dict[str, np.ndarray]:
        return aoi_values(uplink, age_cap_s=self.age_cap_s, relevance_m=self.relevance_m,
                          lookahead_s=self.lookahead_s, cycle_s=self.cycle_s)

    def select(self, uplink: Uplink) -> np.ndarray:
        t0 = time.perf_counter()
        u = self.values(uplink)
        n, m = uplink.n, uplink.m
        out = np.zeros((n, n, m), dtype=bool)
        value, cost = u["value"], u["cost"]
        n_groups = 0
        chosen = np.zeros(0, dtype=np.int64)
        if value.size:
            rep = group_representatives(u, m)
            n_groups = int(rep.size)
            budget = float(uplink.bandwidth)
            if math.isinf(budget):
                take = value[rep] > 0
            else:
                take = knapsack.solve(value[rep], cost[rep], budget)
            chosen = rep[take]
            out[u["a"][chosen], u["b"][chosen], u["h"][chosen]] = True
        self.last_ms = (time.perf_counter() - t0) * 1e3
        self.last_info = {
            "n_candidates": int(value.size),
            "n_groups": n_groups,
            "n_selected": int(chosen.size),
            "value": float(value[chosen].sum()) if chosen.size else 0.0,
            "cost": float(cost[chosen].sum()) if chosen.size else 0.0,
        }
        return out
