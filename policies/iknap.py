"""iKnap: pairwise observation sharing by exact 0/1 knapsack (paper Sec. IV, V-D).

Every sendable candidate ``(a, b, h)`` of ``uplink.candidates()`` (a holds a fresh observation
of h, b != a) gets the utility

    θ = p1 · κ / kappa_ref  +  p2 · τ · r0²

* κ [nats]: KL(posterior || prior) between robot b's belief about h before and after fusing
  a's observation (``fusion_kl``). Where b has no belief (``belief_has[b, h]`` False) its broad
  prior is used (that is what ``belief_mean``/``belief_cov`` hold there), so a first sighting is
  worth much more than a refinement. Scaled by ``kappa_ref = 20`` nats: about the information of
  a first sighting (the default prior σ = 50 m / 2 m/s against an observation of σ ≈ 5 cm), so
  κ / kappa_ref is ≈ 1 for news and ≈ 0.02–0.2 for refining a live track.
* τ [1/m²]: ``1 / max(d_min, r0)²``, d_min = minimum distance over the horizon ``t_H``
  (``uplink.horizon_s``) between b's planned motion (along its path from ``path_progress`` at
  ``v_max``; ``receiver_speed="current"`` uses its current speed) and h's constant-velocity
  prediction from a's observation; ``r0 = robot_radius + human_radius`` caps it at contact.
  Scaled by ``r0²`` so τ · r0² is in (0, 1]: 1 on a collision course, 0.01 at 10 r0 ≈ 5.5 m.
  See :mod:`iknap_policies.utility` for the geometry.
* Receivers at their goal get θ = 0: they no longer move, so nothing changes for them. With θ = 0
  they are never selected, whatever the budget.

Options beyond the paper (all default off, so the paper's θ is unchanged):

* ``latency_aware=True``: value every observation at its delivery time, ``uplink.latency_s``
  later -- the observation CV-propagated (mean moved, covariance grown by the process noise
  ``uplink.process_noise``), the receiver's belief predicted to the same time, τ's horizon
  starting at delivery (:func:`iknap_policies.utility.score_candidates_delayed`). With
  ``latency_s = 0`` θ is exactly the plain one (the same code path).
* ``unseen_only=True``: θ = 0 where the receiver holds a fresh observation of the worker
  itself (``uplink.fresh[b, h]``): only news about workers it does not see now is paid for.

With ``p1 = p2 = 1`` (default) both terms weigh equally on comparable scales: a message about a
human b has never seen, or about one on b's path, is worth about 1; a refinement of a far-away
track is worth little. Then ``knapsack.solve(θ, β_ab, B)``: the exact optimum for the real
costs (no grid; never over budget, see :mod:`iknap_policies.knapsack`). With ``B = inf`` every
candidate with θ > 0 is selected.

Beyond the paper, same θ and costs:

* :class:`IKnapMC` (``iknap_mc``): at most one message per (receiver b, worker h) per cycle --
  additive utilities otherwise pay twice for the same news when two senders see the same
  worker. An exact multiple-choice knapsack over the groups (b, h)
  (``knapsack.solve_mc``; Sinha & Zoltners 1979, Pisinger 1995).
* :class:`GreedyRatio` (``greedy_ratio``): θ/β greedy with the best-single-item fix
  (``knapsack.greedy``), the classic 1/2-approximation: what exactness buys.

Speed: before the DP, candidates that cannot be in any optimal selection are removed exactly
(:func:`prune_dominated`), so the DP runs on a few hundred items even at n = m = 50.
``last_ms`` is the wall time of the last ``select`` (utilities included), ``last_info`` its
break-down.
"""

from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

import numba as nb
import numpy as np

from iknap_env import candidates_kernel
from iknap_policies import knapsack
from iknap_policies.base import Uplink
from iknap_policies.utility import (
    SIGMA_FLOOR,
    _observations_now,
    _planned_motion,
    observations_now,
    planned_motion,
    receiver_speeds,
    score_candidates,
    score_candidates_delayed,
    time_grid,
)

__all__ = ["GreedyRatio", "IKnap", "IKnapMC", "prune_dominated"]


@nb.njit(cache=True)
def _max_items(costs: np.ndarray, budget: float) -> int:
    """Largest number of items that fit together (the cheapest ones)."""
    c = np.sort(costs)
    total = 0.0
    for i in range(c.shape[0]):
        total += c[i]
        if total > budget:
            return i
    return c.shape[0]


@nb.njit(cache=True)
def _dominated(values: np.ndarray, costs: np.ndarray, order: np.ndarray, k: int) -> np.ndarray:
    """Items with at least ``k`` earlier items (in ``order``) that are no more expensive.

    A max-heap keeps the ``k`` smallest costs seen so far.
    """
    N = values.shape[0]
    out = np.zeros(N, dtype=np.bool_)
    heap = np.empty(max(k, 1))
    size = 0
    for idx in range(N):
        j = order[idx]
        c = costs[j]
        if size == k and k > 0 and heap[0] <= c:
            out[j] = True
            continue
        if k == 0:
            out[j] = True
            continue
        if size < k:  # push
            i = size
            heap[i] = c
            size += 1
            while i > 0:
                p = (i - 1) // 2
                if heap[p] < heap[i]:
                    heap[p], heap[i] = heap[i], heap[p]
                    i = p
                else:
                    break
        elif c < heap[0]:  # replace the max
            heap[0] = c
            i = 0
            while True:
                left = 2 * i + 1
                right = left + 1
                big = i
                if left < size and heap[left] > heap[big]:
                    big = left
                if right < size and heap[right] > heap[big]:
                    big = right
                if big == i:
                    break
                heap[big], heap[i] = heap[i], heap[big]
                i = big
    return out


def prune_dominated(values: np.ndarray, costs: np.ndarray, budget: float) -> np.ndarray:
    """Mask of items that may be needed by an optimal knapsack selection (exact reduction).

    Let ``k`` be the most items that fit in ``budget`` together. An item j with at least ``k``
    other items i that are no more expensive (``c_i <= c_j``) and at least as valuable
    (ordered before j by value desc, cost asc, index) is dropped: an optimal selection holding
    j has at most k - 1 other items, so one of those i is free and swapping it in for j keeps
    the selection feasible and its value as high. Taking the optimum that is smallest in that
    order shows one optimum avoids all dropped items at once: the optimal *value* is unchanged.
    Items with value <= 0 or cost > budget are dropped as well. (Not valid for the
    multiple-choice problem: the swapped-in item may share a group with a selected one.)
    """
    v = np.ascontiguousarray(values, dtype=np.float64)
    c = np.ascontiguousarray(costs, dtype=np.float64)
    return _prune_kernel(v, c, float(budget))


@nb.njit(cache=True)
def _prune_kernel(v: np.ndarray, c: np.ndarray, budget: float) -> np.ndarray:
    """:func:`prune_dominated` in one kernel. The order (value desc, cost asc, index) is two
    stable sorts (by cost, then by -value) of the kept items in index order, which is what
    ``np.lexsort((idx, c, -v))`` gives (``tests/policies/test_iknap.py`` compares the masks)."""
    keep = (v > 0) & (c <= budget)
    idx = np.flatnonzero(keep)
    if idx.size == 0 or not math.isfinite(budget):
        return keep
    ci = c[idx]
    k = _max_items(ci, budget)
    if k >= idx.size:
        return keep
    by_cost = np.argsort(ci, kind="mergesort")
    order = by_cost[np.argsort(-v[idx][by_cost], kind="mergesort")]
    dom = _dominated(v[idx], ci, order.astype(np.int64), k)
    for q in range(idx.size):
        if dom[q]:
            keep[idx[q]] = False
    return keep


class Observed(NamedTuple):
    """The senders' latest observations, as the uplink carries them ([n, m] rows)."""

    fresh: np.ndarray  # bool [n, m]
    mean: np.ndarray  # [n, m, 4]
    sigma: np.ndarray  # [n, m, 2] (σ_pos, σ_vel)
    time: np.ndarray  # [n, m] [s]


class Motion(NamedTuple):
    """The receivers' planned motion: positions, speeds and paths ([n] rows)."""

    robot_pos: np.ndarray  # [n, 2] [m]
    speed: np.ndarray  # [n] [m/s]
    points: np.ndarray  # [n, w, 2] [m]
    arc: np.ndarray  # [n, w] [m]
    count: np.ndarray  # type: ignore[assignment]  # int64 [n]; the field shadows tuple.count
    progress: np.ndarray  # [n] [m]


class ThetaParams(NamedTuple):
    """The weights of θ = p1·κ/kappa_ref + p2·τ·r0² (see :class:`IKnap`)."""

    p1: float
    p2: float
    kappa_ref: float  # [nats]
    r0: float  # [m] robot + worker radius
    unseen_only: bool  # θ = 0 for a receiver that sees the worker itself


@nb.njit(cache=True)
def _utilities_now(obs: Observed, belief_time: float, belief_mean: np.ndarray,
                   belief_cov: np.ndarray, motion: Motion, times: np.ndarray,
                   prm: ThetaParams, at_goal: np.ndarray, costs: np.ndarray,
                   sigma_floor: float):  # pragma: no cover
    """``IKnap.utilities`` without latency awareness as one kernel: the candidates
    (``Uplink.candidates``), the observations at belief time (``observations_now``), the
    receivers' planned motion (``planned_motion``), κ and τ (``score_candidates``), θ and the
    costs, by calling the same kernels in the same order (one Python call instead of six:
    selectors run every cycle)."""
    fresh = obs.fresh
    r0 = prm.r0
    a, b, h = candidates_kernel(fresh)
    if a.size == 0:
        z = np.zeros(0)
        return a, b, h, z, z, z.copy(), z.copy()
    omean, osig = _observations_now(obs.mean, obs.sigma, obs.time, fresh, belief_time,
                                    sigma_floor)
    traj = _planned_motion(motion.robot_pos, motion.speed, motion.points, motion.arc,
                           motion.count, motion.progress, times)
    kappa, tau = score_candidates(a, b, h, belief_mean, belief_cov, omean, osig, traj, times,
                                  r0)
    theta, cost = _theta_and_cost(kappa, tau, a, b, h, prm, at_goal, fresh, costs)
    return a, b, h, kappa, tau, theta, cost


@nb.njit(cache=True)
def _utilities_now_entry(obs: tuple, belief_time: float, belief_mean: np.ndarray,
                         belief_cov: np.ndarray, motion: tuple, times: np.ndarray, prm: tuple,
                         at_goal: np.ndarray, costs: np.ndarray,
                         sigma_floor: float):  # pragma: no cover
    """The Python entry of :func:`_utilities_now`: its groups as plain tuples, rebuilt here by
    class (numba's dispatcher types a plain tuple in C, a NamedTuple by its field names, about
    1 µs more per field, and ``select`` runs every cycle)."""
    return _utilities_now(Observed(*obs), belief_time, belief_mean, belief_cov,
                          Motion(*motion), times, ThetaParams(*prm), at_goal, costs,
                          sigma_floor)


@nb.njit(cache=True)
def _selection(a: np.ndarray, b: np.ndarray, h: np.ndarray, chosen: np.ndarray, n: int,
               m: int) -> np.ndarray:
    """bool [n, n, m]: the chosen candidates (a, b, h) as requests."""
    out = np.zeros((n, n, m), dtype=np.bool_)
    for i in range(chosen.shape[0]):
        if chosen[i]:
            out[a[i], b[i], h[i]] = True
    return out


@nb.njit(cache=True)
def _theta_and_cost(kappa: np.ndarray, tau: np.ndarray, a: np.ndarray, b: np.ndarray,
                    h: np.ndarray, prm: ThetaParams, at_goal: np.ndarray, fresh: np.ndarray,
                    costs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """θ = p1·κ/kappa_ref + p2·τ·r0² per candidate (0 for a receiver at its goal, and with
    ``unseen_only`` for one that sees the worker itself) and its cost β_ab: the numpy
    expression's operations in its order."""
    p1, p2, kappa_ref, r0 = prm.p1, prm.p2, prm.kappa_ref, prm.r0
    unseen_only = prm.unseen_only
    k = kappa.shape[0]
    theta = np.empty(k)
    cost = np.empty(k)
    r0sq = r0 * r0
    for i in range(k):
        theta[i] = p1 * kappa[i] / kappa_ref + p2 * tau[i] * r0sq
        if at_goal[b[i]] or (unseen_only and fresh[b[i], h[i]]):
            theta[i] = 0.0
        cost[i] = costs[a[i], b[i]]
    return theta, cost


class IKnap:
    """iKnap selector: utility θ = p1·κ/kappa_ref + p2·τ·r0² per pairwise candidate, exact knapsack.

    Parameters
    ----------
    p1, p2: weights of the normalized information (κ) and relevance (τ) terms (default 1, 1).
    kappa_ref: KL scale [nats] (default 20: about a first sighting, see module docstring).
    units: ignored (a cost grid; the knapsack is exact for real costs). Accepted so that
        configurations that set it still load.
    dt: time step [s] of the τ prediction grid (default 0.1; exact between grid points).
    receiver_speed: ``"v_max"`` (default, intended motion) or ``"current"``.
    prune: remove provably useless candidates before the DP (default True; exact in value).
    latency_aware: value observations at their delivery time ``uplink.latency_s`` later
        (default False; module docstring).
    unseen_only: θ = 0 where the receiver has its own fresh observation of the worker
        (default False).
    horizon_s: prediction horizon t_H [s] of τ (default None: the robots' own
        ``nav.horizon_s``, as read from the uplink).
    """

    name = "iKnap"

    def __init__(
        self,
        p1: float = 1.0,
        p2: float = 1.0,
        *,
        kappa_ref: float = 20.0,
        units: int | None = None,
        dt: float = 0.1,
        receiver_speed: str = "v_max",
        prune: bool = True,
        latency_aware: bool = False,
        unseen_only: bool = False,
        horizon_s: float | None = None,
        seed: int | None = None,
    ) -> None:
        for key, val in (("p1", p1), ("p2", p2)):
            if not (math.isfinite(val) and val >= 0):
                raise ValueError(f"{key} must be a finite number >= 0, got {val!r}")
        if not (math.isfinite(kappa_ref) and kappa_ref > 0):
            raise ValueError(f"kappa_ref must be a finite number > 0, got {kappa_ref!r}")
        if receiver_speed not in ("v_max", "current"):
            raise ValueError(f"receiver_speed must be 'v_max' or 'current', got {receiver_speed!r}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if horizon_s is not None and not (isinstance(horizon_s, int | float)
                                          and math.isfinite(horizon_s) and 0 < horizon_s <= 30):
            raise ValueError(f"horizon_s must be None (the robots' nav.horizon_s) or a number in "
                             f"(0, 30], got {horizon_s!r}")
        for key, flag in (("latency_aware", latency_aware), ("unseen_only", unseen_only)):
            if not isinstance(flag, (bool, np.bool_)):
                raise ValueError(f"{key} must be True or False, got {flag!r}")
        self.p1, self.p2 = float(p1), float(p2)
        self.kappa_ref = float(kappa_ref)
        self.units = units
        self.dt = float(dt)
        self.receiver_speed = receiver_speed
        self.prune = bool(prune)
        self.latency_aware = bool(latency_aware)
        self.unseen_only = bool(unseen_only)
        self.horizon_s = None if horizon_s is None else float(horizon_s)
        self.last_ms = 0.0
        self._info: dict[str, Any] = {}
        # what the last select's break-down is made of, until it is read (last_info)
        self._info_parts: tuple[np.ndarray, np.ndarray, np.ndarray, int, float, float] | None
        self._info_parts = None

    @property
    def last_info(self) -> dict[str, Any]:
        """The break-down of the last ``select``: candidates, of them in the knapsack,
        selected, their value and cost (exact sum), the utility and knapsack wall times [ms].
        Computed when first read: ``select`` runs every cycle, the break-down is read by
        benchmarks (the sums cost some 5 us, a tenth of a select at 10 + 10)."""
        if self._info_parts is not None:
            theta, cost, chosen, n_dp, utility_ms, knapsack_ms = self._info_parts
            self._info = {
                "n_candidates": int(theta.size),
                "n_knapsack": n_dp,
                "n_selected": int(chosen.sum()),
                "value": float(theta[chosen].sum()),
                "cost": math.fsum(cost[chosen].tolist()),
                "utility_ms": utility_ms,
                "knapsack_ms": knapsack_ms,
            }
            self._info_parts = None
        return self._info

    def reset(self, seed: int | None = None) -> None:
        """iKnap is deterministic; nothing to reseed."""

    def utilities(self, uplink: Uplink) -> dict[str, np.ndarray]:
        """Candidates and their terms: keys ``a, b, h, kappa, tau, theta, cost``."""
        r0 = float(uplink.robot_radius + uplink.human_radius)
        horizon = uplink.horizon_s if self.horizon_s is None else self.horizon_s
        times = time_grid(float(horizon), self.dt)
        latency = float(uplink.latency_s)
        prm = ThetaParams(p1=self.p1, p2=self.p2, kappa_ref=self.kappa_ref, r0=r0,
                          unseen_only=self.unseen_only)
        if not (self.latency_aware and latency > 0.0):
            # the common case in one kernel call: the functions below, composed
            obs = Observed(fresh=np.asarray(uplink.fresh, dtype=np.bool_),
                           mean=np.asarray(uplink.obs_mean, dtype=np.float64),
                           sigma=np.asarray(uplink.obs_sigma, dtype=np.float64),
                           time=np.asarray(uplink.obs_time, dtype=np.float64))
            motion = Motion(robot_pos=np.asarray(uplink.robot_pos, dtype=np.float64),
                            speed=receiver_speeds(uplink, self.receiver_speed),
                            points=np.asarray(uplink.path_points, dtype=np.float64),
                            arc=np.asarray(uplink.path_arc, dtype=np.float64),
                            count=np.asarray(uplink.path_count, dtype=np.int64),
                            progress=np.asarray(uplink.path_progress, dtype=np.float64))
            a, b, h, kappa, tau, theta, cost = _utilities_now_entry(
                tuple(obs), float(uplink.belief_time),
                np.asarray(uplink.belief_mean, dtype=np.float64),
                np.asarray(uplink.belief_cov, dtype=np.float64), tuple(motion), times,
                tuple(prm), np.asarray(uplink.at_goal, dtype=np.bool_),
                np.asarray(uplink.costs, dtype=np.float64), SIGMA_FLOOR)
            return {"a": a, "b": b, "h": h, "kappa": kappa, "tau": tau, "theta": theta,
                    "cost": cost}
        # latency-aware: observations and receivers valued at the delivery time
        a, b, h = (np.asarray(x, dtype=np.int64) for x in uplink.candidates())
        if a.size == 0:
            z = np.zeros(0)
            return {"a": a, "b": b, "h": h, "kappa": z, "tau": z, "theta": z, "cost": z}
        obs_mean, obs_sigma = observations_now(uplink)
        bmean = np.ascontiguousarray(uplink.belief_mean, dtype=np.float64)
        bcov = np.ascontiguousarray(uplink.belief_cov, dtype=np.float64)
        # receiver motion at L + t (the first sample of planned_motion is always "now")
        shifted = np.concatenate([[0.0], latency + times])
        traj = np.ascontiguousarray(planned_motion(uplink, shifted, self.receiver_speed)[:, 1:])
        kappa, tau = score_candidates_delayed(a, b, h, bmean, bcov, obs_mean, obs_sigma, traj,
                                              times, r0, latency, float(uplink.process_noise))
        theta, cost = _theta_and_cost(kappa, tau, a, b, h, prm,
                                      np.asarray(uplink.at_goal, dtype=np.bool_),
                                      np.asarray(uplink.fresh, dtype=np.bool_),
                                      np.asarray(uplink.costs, dtype=np.float64))
        return {"a": a, "b": b, "h": h, "kappa": kappa, "tau": tau, "theta": theta, "cost": cost}

    def _solve(self, theta: np.ndarray, cost: np.ndarray, budget: float,
               u: dict[str, np.ndarray], idx: np.ndarray) -> np.ndarray:
        """The knapsack over candidates ``idx`` (exact 0/1)."""
        return knapsack.solve(theta, cost, budget)

    def _prune(self, theta: np.ndarray, cost: np.ndarray, budget: float) -> np.ndarray:
        if self.prune:
            return prune_dominated(theta, cost, budget)
        return np.ones(theta.size, dtype=bool)

    def _unlimited(self, theta: np.ndarray, u: dict[str, np.ndarray], n: int,
                   m: int) -> np.ndarray:
        """Selection with ``B = inf``: every candidate with θ > 0."""
        return theta > 0

    def select(self, uplink: Uplink) -> np.ndarray:
        t0 = time.perf_counter()
        u = self.utilities(uplink)
        t1 = time.perf_counter()
        theta, cost = u["theta"], u["cost"]
        budget = float(uplink.bandwidth)
        chosen = np.zeros(theta.size, dtype=bool)
        n_dp = 0
        if theta.size and math.isinf(budget):
            chosen = self._unlimited(theta, u, uplink.n, uplink.m)
        elif theta.size:
            keep = self._prune(theta, cost, budget)
            idx = np.flatnonzero(keep)
            n_dp = int(idx.size)
            if idx.size:
                chosen[idx] = self._solve(theta[idx], cost[idx], budget, u, idx)
        out = _selection(u["a"], u["b"], u["h"], chosen, uplink.n, uplink.m)
        t2 = time.perf_counter()
        self.last_ms = (t2 - t0) * 1e3
        self._info_parts = (theta, cost, chosen, n_dp, (t1 - t0) * 1e3, (t2 - t1) * 1e3)
        return out


class IKnapMC(IKnap):
    """iKnap with at most one message per (receiver b, worker h) per cycle (``iknap_mc``).

    Same θ and costs as :class:`IKnap` (:meth:`IKnap.utilities`); the candidates are grouped by
    (b, h) and ``knapsack.solve_mc(θ, β_ab, group, B)`` chooses at most one sender per group:
    the exact optimum of the multiple-choice knapsack (Sinha & Zoltners 1979; Pisinger 1995).
    With ``B = inf`` the most valuable sender of each group is chosen (ties: lowest sender).
    ``prune`` is accepted for symmetry and ignored: :func:`prune_dominated`'s swap argument
    does not hold with groups (``solve_mc`` removes dominated items within each group itself).
    """

    name = "iKnap-MC"

    def _prune(self, theta: np.ndarray, cost: np.ndarray, budget: float) -> np.ndarray:
        return np.ones(theta.size, dtype=bool)

    @staticmethod
    def groups(u: dict[str, np.ndarray], m: int) -> np.ndarray:
        """Group id ``b * m + h`` of every candidate."""
        return u["b"] * m + u["h"]

    def _solve(self, theta: np.ndarray, cost: np.ndarray, budget: float,
               u: dict[str, np.ndarray], idx: np.ndarray) -> np.ndarray:
        m = int(u["h"].max()) + 1 if u["h"].size else 1
        return knapsack.solve_mc(theta, cost, self.groups(u, m)[idx], budget)

    def _unlimited(self, theta: np.ndarray, u: dict[str, np.ndarray], n: int,
                   m: int) -> np.ndarray:
        # per group the largest θ, ties to the lowest sender (candidate order)
        return knapsack.best_per_group(theta, self.groups(u, m))


class GreedyRatio(IKnap):
    """θ/β greedy with the best-single-item fix (``greedy_ratio``): the 1/2-approximation.

    Same θ and costs as :class:`IKnap`. Candidates by decreasing θ/β (ties: candidate order)
    are taken while they fit; if the single most valuable candidate that fits alone is worth
    more than that whole selection it is sent alone instead (``knapsack.greedy``). The result
    is at least half the optimum (e.g. Kellerer, Pferschy & Pisinger 2004, Sec. 2.5) -- the
    baseline that shows what the exact knapsack buys.
    """

    name = "greedy-ratio"

    def _prune(self, theta: np.ndarray, cost: np.ndarray, budget: float) -> np.ndarray:
        return np.ones(theta.size, dtype=bool)

    def _solve(self, theta: np.ndarray, cost: np.ndarray, budget: float,
               u: dict[str, np.ndarray], idx: np.ndarray) -> np.ndarray:
        return knapsack.greedy(theta, cost, budget)
