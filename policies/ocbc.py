"""OCBC (reconstructed): broadcast selection by forward simulation and a combinatorial bandit.

After Marcotte et al., "Optimizing multi-robot communication under bandwidth constraints",
Autonomous Robots 2020 — the baseline of the iKnap paper. **Its full paper was not available
to us; this is a reconstruction from the iKnap paper's description** (broadcast-based; value of
information by forward simulation of the receivers with and without it; subset chosen by a
bandit-based combinatorial optimizer within the budget). Every constant below is ours.

Items
-----
One item per fresh observation ``(a, h)``: broadcast a's observation of h to every other robot.
A broadcast reaches everybody, robots at their goal included, so it costs
``sum_{b != a} beta_ab`` (the channel charges each pairwise delivery). Items costing more than
the budget alone are never considered.

Value of a set S of items (the forward simulation)
--------------------------------------------------
For each subject h with at least one fresh observation:

* **Reference** for receiver b — what b would believe with everything the infrastructure
  holds: b's belief fused with the precision-weighted pool of the fresh observations of h by
  all other robots (diagonal covariance, moved to ``belief_time``).
* **Samples** — ``n_samples`` (K = 16) standard-normal draws ``z_k`` per subject, drawn from the
  selector's seeded RNG once per ``select`` and shared by every belief (common random numbers):
  a belief ``N(μ, P)`` gives the states ``μ + L z_k`` (``P = L Lᵀ``), propagated with constant
  velocity (no process noise, as the robots' own CV prediction).
* **Conflict probability** ``p_G(b, t)`` — the fraction of samples within ``r_conf`` of
  receiver b's planned motion at time t (``r_conf = robot_radius + human_radius +
  conflict_margin``, ``conflict_margin = 0.2`` m like the navigation's safety margin), on the
  grid ``t = 0, dt, ..., t_H`` (``dt = 0.25`` s, ``t_H = uplink.horizon_s``). The receiver's
  motion is its path at ``v_max`` (see :mod:`iknap_policies.utility`).
* **Error** of a belief G of b about h — the expected conflict time it gets wrong against
  the reference: ``E(G) = sum_{t>0} dt · [w_miss · max(p_ref − p_G, 0) + w_fa · max(p_G −
  p_ref, 0)]`` [s] (missed conflict time weighs ``w_miss = 2``: a late reaction risks a
  collision or a hard stop; false-alarm time ``w_fa = 1``: an unnecessary slowdown).
* **With S**, receiver b fuses the observations of h sent in S by senders other than itself
  (their pool) into its belief; **without**, it keeps its belief (the broad prior if it has
  none). ``value(S) = sum_h sum_{b active} E(without) − E(with S)`` [s]; receivers at their goal
  count 0 (they do not move any more).

Sending every observation of h gives b exactly the reference (same draws), so ``E = 0`` and
that set has the largest value, ``E(without) >= 0``. A *partial* set can have negative value
(a sharp but offset observation can predict worse than a vague belief); the optimizer then
leaves it out.
The value is not additive: a second observation of the same subject adds less than the first.
Values per (subject, set of senders) are memoized within one ``select``.

Optimizer: naive sampling (Ontañón's CMAB, as used by Marcotte)
---------------------------------------------------------------
Local arms: per item, the values {0, 1} with their mean reward; global arms: the combinations
tried so far. Each of ``iterations`` (T = 500) steps: with probability ``eps0 = 0.4`` (or while
no global arm exists) *explore* — build a combination item by item, each value chosen
ε-greedily on the item's local arms (``eps_l = 0.3`` random, else the better mean; an untried
value first, ties at random), repair it if over budget by dropping random chosen items until
it fits, and add it to the global arms; otherwise *exploit* — the global arm of best mean
(``eps_g = 0``: purely greedy). The combination's value updates its global arm and, for every
item, the local arm of the value it took. The result is the most visited global arm (ties:
higher mean), or nothing if its mean value is <= 0. The bandit's random numbers come from a
splitmix64 stream seeded from the selector's RNG (no global RNG).

T = 500: on small instances (<= 10 items, ``tests/policies/test_ocbc.py``) naive sampling
found the exhaustive optimum of this value function in 88 / 93 / 95 / 99 % of cases at
T = 200 / 300 / 500 / 1000; 500 keeps a margin over the 90 % target and costs well under a
millisecond at n = m = 10 thanks to the memo.

``last_ms`` is the wall time of the last ``select``; ``last_info`` holds its break-down.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba as nb
import numpy as np
from numba import types
from numba.typed import Dict

from iknap_env import gaussian_fuse, to_other_robots
from iknap_policies.base import Uplink
from iknap_policies.utility import observations_now, planned_motion, time_grid

__all__ = ["OCBC", "OCBCProblem"]

_MAX_ROBOTS = 126  # memo keys hold the sender set as two 63-bit words

_KEY = types.UniTuple(types.int64, 3)


# ---------------------------------------------------------------------------
# random numbers without global state (splitmix64)
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def _splitmix64(state: np.ndarray) -> np.uint64:
    """The next output of the SplitMix64 generator whose state is ``state[0]`` (advanced)."""
    state[0] += np.uint64(0x9E3779B97F4A7C15)
    z = state[0]
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@nb.njit(cache=True)
def _uniform(state: np.ndarray) -> float:
    return float(_splitmix64(state) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@nb.njit(cache=True)
def _randint(state: np.ndarray, k: int) -> int:
    return min(int(_uniform(state) * k), k - 1)


# ---------------------------------------------------------------------------
# forward simulation
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def _chol4(P: np.ndarray, L: np.ndarray) -> None:
    """Lower Cholesky factor of a 4x4 SPD matrix; non-positive pivots are floored (jitter)."""
    for i in range(4):
        for j in range(4):
            L[i, j] = 0.0
    for j in range(4):
        s = P[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        ljj = math.sqrt(s) if s > 1e-18 else 1e-9
        L[j, j] = ljj
        for i in range(j + 1, 4):
            s = 0.5 * (P[i, j] + P[j, i])
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / ljj


@nb.njit(cache=True)
def _conflict_prob(traj_b: np.ndarray, times: np.ndarray, mu: np.ndarray, L: np.ndarray,
                   z: np.ndarray, r_conf: float, out: np.ndarray) -> None:
    """out[t] = fraction of samples mu + L z_k within r_conf of traj_b[t] (CV)."""
    K = z.shape[0]
    T = times.shape[0]
    r2 = r_conf * r_conf
    for t in range(T):
        out[t] = 0.0
    for k in range(K):
        s0 = mu[0]
        s1 = mu[1]
        s2 = mu[2]
        s3 = mu[3]
        for i in range(4):
            zi = z[k, i]
            s0 += L[0, i] * zi
            s1 += L[1, i] * zi
            s2 += L[2, i] * zi
            s3 += L[3, i] * zi
        for t in range(T):
            dx = traj_b[t, 0] - (s0 + s2 * times[t])
            dy = traj_b[t, 1] - (s1 + s3 * times[t])
            if dx * dx + dy * dy < r2:
                out[t] += 1.0
    for t in range(T):
        out[t] /= K


@nb.njit(cache=True)
def _error(p_g: np.ndarray, p_ref: np.ndarray, wts: np.ndarray, w_miss: float,
           w_fa: float) -> float:
    e = 0.0
    for t in range(p_g.shape[0]):
        d = p_ref[t] - p_g[t]
        e += wts[t] * (w_miss * d if d > 0.0 else -w_fa * d)
    return e


@nb.njit(cache=True)
def _pool_senders(h: int, b: int, senders: np.ndarray, n_send: int, omean: np.ndarray,
                  osig: np.ndarray, zc: np.ndarray, R: np.ndarray) -> bool:
    """Precision-weighted pool of the observations of h by ``senders[:n_send]`` other than b:
    mean into ``zc``, diagonal covariance into ``R``; False when no sender remains."""
    prec_p = 0.0
    prec_v = 0.0
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    for s in range(n_send):
        a = senders[s]
        if a == b:
            continue
        ip = 1.0 / (osig[a, h, 0] * osig[a, h, 0])
        iv = 1.0 / (osig[a, h, 1] * osig[a, h, 1])
        prec_p += ip
        prec_v += iv
        a0 += ip * omean[a, h, 0]
        a1 += ip * omean[a, h, 1]
        a2 += iv * omean[a, h, 2]
        a3 += iv * omean[a, h, 3]
    if prec_p == 0.0:
        return False
    zc[0] = a0 / prec_p
    zc[1] = a1 / prec_p
    zc[2] = a2 / prec_v
    zc[3] = a3 / prec_v
    for i in range(4):
        for j in range(4):
            R[i, j] = 0.0
    R[0, 0] = R[1, 1] = 1.0 / prec_p
    R[2, 2] = R[3, 3] = 1.0 / prec_v
    return True


@nb.njit(cache=True)
def _pool_observations(h: int, b: int, fresh: np.ndarray, omean: np.ndarray, osig: np.ndarray,
                       zc: np.ndarray, R: np.ndarray) -> bool:
    """Precision-weighted pool of the fresh observations of h by all robots other than b."""
    n = fresh.shape[0]
    senders = np.empty(n, dtype=np.int64)
    k = 0
    for a in range(n):
        if fresh[a, h]:
            senders[k] = a
            k += 1
    return _pool_senders(h, b, senders, k, omean, osig, zc, R)


class Forecast(NamedTuple):
    """What the forward simulation of one cycle reads (:meth:`OCBC.problem`)."""

    omean: np.ndarray  # [n, m, 4] the observations at belief time
    osig: np.ndarray  # [n, m, 2] their (σ_pos, σ_vel)
    bmean: np.ndarray  # [n, m, 4] the receivers' beliefs
    bcov: np.ndarray  # [n, m, 4, 4]
    active: np.ndarray  # bool [n] receivers still driving
    traj: np.ndarray  # [n, T, 2] their planned motion [m]
    times: np.ndarray  # [T] [s]
    wts: np.ndarray  # [T] right Riemann weights of the error integral
    z: np.ndarray  # [m, K, 4] the common standard normal samples


class Reference(NamedTuple):
    """The receivers' conflict forecasts with everything pooled, and the errors without news
    (:func:`_prepare`)."""

    p_ref: np.ndarray  # [n, m, T]
    err_wo: np.ndarray  # [n, m]


class ErrorWeights(NamedTuple):
    """How a forecast error is counted."""

    r_conf: float  # [m] conflict radius
    w_miss: float  # weight of a missed conflict
    w_fa: float  # weight of a false alarm


class Search(NamedTuple):
    """The naive-sampling search's parameters (see :class:`OCBC`)."""

    iterations: int
    eps0: float
    eps_l: float
    eps_g: float


@nb.njit(cache=True)
def _prepare(fresh: np.ndarray, fc: Forecast, ew: ErrorWeights) -> Reference:
    """Reference conflict probabilities p_ref[n, m, T] and errors without news err_wo[n, m]."""
    omean, osig, bmean, bcov, active = fc.omean, fc.osig, fc.bmean, fc.bcov, fc.active
    traj, times, wts, z = fc.traj, fc.times, fc.wts, fc.z
    r_conf, w_miss, w_fa = ew.r_conf, ew.w_miss, ew.w_fa
    n, m = fresh.shape
    T = times.shape[0]
    p_ref = np.zeros((n, m, T))
    err_wo = np.zeros((n, m))
    L = np.zeros((4, 4))
    R = np.zeros((4, 4))
    zc = np.zeros(4)
    pg = np.zeros(T)
    for h in range(m):
        for b in range(n):
            if not active[b]:
                continue
            _chol4(bcov[b, h], L)
            _conflict_prob(traj[b], times, bmean[b, h], L, z[h], r_conf, pg)
            if _pool_observations(h, b, fresh, omean, osig, zc, R):
                mu, P = gaussian_fuse(bmean[b, h], bcov[b, h], zc, R)
                _chol4(P, L)
                _conflict_prob(traj[b], times, mu, L, z[h], r_conf, p_ref[b, h])
                err_wo[b, h] = _error(pg, p_ref[b, h], wts, w_miss, w_fa)
            else:  # nobody else can tell b anything about h
                p_ref[b, h, :] = pg
    return Reference(p_ref, err_wo)


@nb.njit(cache=True)
def _value_h(h: int, senders: np.ndarray, n_send: int, fc: Forecast, ref: Reference,
             ew: ErrorWeights) -> float:
    """Σ_b E(without) − E(with the observations of h from senders[:n_send])."""
    omean, osig, bmean, bcov, active = fc.omean, fc.osig, fc.bmean, fc.bcov, fc.active
    traj, times, wts, z = fc.traj, fc.times, fc.wts, fc.z
    p_ref, err_wo = ref.p_ref, ref.err_wo
    r_conf, w_miss, w_fa = ew.r_conf, ew.w_miss, ew.w_fa
    n = active.shape[0]
    T = times.shape[0]
    L = np.zeros((4, 4))
    R = np.zeros((4, 4))
    zc = np.zeros(4)
    pg = np.zeros(T)
    total = 0.0
    for b in range(n):
        if not active[b]:
            continue
        if not _pool_senders(h, b, senders, n_send, omean, osig, zc, R):
            continue
        mu, P = gaussian_fuse(bmean[b, h], bcov[b, h], zc, R)
        _chol4(P, L)
        _conflict_prob(traj[b], times, mu, L, z[h], r_conf, pg)
        total += err_wo[b, h] - _error(pg, p_ref[b, h], wts, w_miss, w_fa)
    return total


@nb.njit(cache=True)
def _combo_value(sel: np.ndarray, item_a: np.ndarray, h_start: np.ndarray, h_items: np.ndarray,
                 memo: Any, fc: Forecast, ref: Reference, ew: ErrorWeights) -> float:
    m = h_start.shape[0] - 1
    senders = np.empty(fc.active.shape[0], dtype=np.int64)
    total = 0.0
    for h in range(m):
        n_send = 0
        lo = 0
        hi = 0
        for q in range(h_start[h], h_start[h + 1]):
            i = h_items[q]
            if sel[i]:
                a = item_a[i]
                senders[n_send] = a
                n_send += 1
                if a < 63:
                    lo |= 1 << a
                else:
                    hi |= 1 << (a - 63)
        if n_send == 0:
            continue
        key = (h, lo, hi)
        if key in memo:
            total += memo[key]
        else:
            v = _value_h(h, senders, n_send, fc, ref, ew)
            memo[key] = v
            total += v
    return total


@nb.njit(cache=True)
def _naive_sampling(cost: np.ndarray, budget: float, search: Search, seed: np.uint64,
                    item_a: np.ndarray, h_start: np.ndarray, h_items: np.ndarray, memo: Any,
                    fc: Forecast, ref: Reference,
                    ew: ErrorWeights) -> tuple[np.ndarray, float, int]:
    iterations, eps0, eps_l, eps_g = search.iterations, search.eps0, search.eps_l, search.eps_g
    N = cost.shape[0]
    state = np.empty(1, dtype=np.uint64)
    state[0] = seed
    zob = np.empty(N, dtype=np.uint64)
    for i in range(N):
        zob[i] = _splitmix64(state)
    l_n = np.zeros((N, 2))
    l_sum = np.zeros((N, 2))
    arms = np.zeros((iterations + 1, N), dtype=np.bool_)
    g_n = np.zeros(iterations + 1)
    g_sum = np.zeros(iterations + 1)
    n_arms = 0
    index = Dict.empty(key_type=types.int64, value_type=types.int64)
    combo = np.zeros(N, dtype=np.bool_)
    chosen = np.empty(N, dtype=np.int64)
    for _ in range(iterations):
        if n_arms == 0 or _uniform(state) < eps0:
            # explore: local epsilon-greedy per item
            for i in range(N):
                if _uniform(state) < eps_l:
                    combo[i] = _uniform(state) < 0.5
                elif l_n[i, 0] == 0.0 and l_n[i, 1] == 0.0:
                    combo[i] = _uniform(state) < 0.5
                elif l_n[i, 0] == 0.0:
                    combo[i] = False
                elif l_n[i, 1] == 0.0:
                    combo[i] = True
                else:
                    m0 = l_sum[i, 0] / l_n[i, 0]
                    m1 = l_sum[i, 1] / l_n[i, 1]
                    combo[i] = m1 > m0 or (m1 == m0 and _uniform(state) < 0.5)
            # budget repair: drop random chosen items until it fits
            total = 0.0
            k = 0
            for i in range(N):
                if combo[i]:
                    total += cost[i]
                    chosen[k] = i
                    k += 1
            while total > budget and k > 0:
                r = _randint(state, k)
                i = chosen[r]
                combo[i] = False
                total -= cost[i]
                chosen[r] = chosen[k - 1]
                k -= 1
            if k == 0:
                total = 0.0
            hkey = np.uint64(0)
            for i in range(N):
                if combo[i]:
                    hkey ^= zob[i]
            key = np.int64(hkey)
            if key in index:
                g = index[key]
            else:
                g = n_arms
                arms[g] = combo
                index[key] = g
                n_arms += 1
        else:
            # exploit: eps_g-greedy over the global arms
            if _uniform(state) < eps_g:
                g = _randint(state, n_arms)
            else:
                g = 0
                best = -np.inf
                for j in range(n_arms):
                    mj = g_sum[j] / g_n[j]
                    if mj > best:
                        best = mj
                        g = j
            combo[:] = arms[g]
        r = _combo_value(  # type: ignore[assignment]  # numba: one name, two SSA versions
            arms[g], item_a, h_start, h_items, memo, fc, ref, ew)
        g_n[g] += 1.0
        g_sum[g] += r
        for i in range(N):
            v = 1 if arms[g, i] else 0
            l_n[i, v] += 1.0
            l_sum[i, v] += r
    best_g = -1
    best_n = -1.0
    best_mean = -np.inf
    for j in range(n_arms):
        mj = g_sum[j] / g_n[j]
        if g_n[j] > best_n or (g_n[j] == best_n and mj > best_mean):
            best_g = j
            best_n = g_n[j]
            best_mean = mj
    out = np.zeros(N, dtype=np.bool_)
    if best_g >= 0 and best_mean > 0.0:
        out[:] = arms[best_g]
    return out, best_mean, n_arms


# ---------------------------------------------------------------------------
# Python side
# ---------------------------------------------------------------------------


def _new_memo() -> Any:
    return Dict.empty(key_type=_KEY, value_type=types.float64)


@dataclass
class OCBCProblem:
    """One cycle's OCBC instance: broadcast items and the (memoized) value function.

    ``item_a[i], item_h[i]``: item i broadcasts a's observation of h; ``cost[i]`` its bandwidth.
    ``value(mask)`` is the forward-simulated value [s] of the items in ``mask`` (bool[N]).
    """

    item_a: np.ndarray
    item_h: np.ndarray
    cost: np.ndarray
    budget: float
    forecast: Forecast
    reference: Reference
    weights: ErrorWeights
    h_start: np.ndarray
    h_items: np.ndarray
    memo: Any

    @property
    def size(self) -> int:
        return int(self.item_a.size)

    def value(self, mask: np.ndarray) -> float:
        sel = np.ascontiguousarray(mask, dtype=np.bool_)
        if sel.shape != (self.size,):
            raise ValueError(f"mask must have shape ({self.size},), got {sel.shape}")
        return float(_combo_value(sel, self.item_a, self.h_start, self.h_items, self.memo,
                                  self.forecast, self.reference, self.weights))


class OCBC:
    """OCBC (reconstructed): broadcasts chosen by forward-simulated value and naive sampling.

    Parameters (defaults and their reasons in the module docstring): ``iterations`` (T = 500),
    ``eps0`` (0.4), ``eps_l`` (0.3), ``eps_g`` (0.0), ``n_samples`` (K = 16), ``dt`` (0.25 s),
    ``conflict_margin`` (0.2 m), ``w_miss`` (2), ``w_fa`` (1), ``seed``.
    """

    name = "OCBC (reconstructed)"

    def __init__(
        self,
        *,
        iterations: int = 500,
        eps0: float = 0.4,
        eps_l: float = 0.3,
        eps_g: float = 0.0,
        n_samples: int = 16,
        dt: float = 0.25,
        conflict_margin: float = 0.2,
        w_miss: float = 2.0,
        w_fa: float = 1.0,
        seed: int | None = None,
    ) -> None:
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
            raise ValueError(f"iterations must be an integer >= 1, got {iterations!r}")
        if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 1:
            raise ValueError(f"n_samples must be an integer >= 1, got {n_samples!r}")
        for key, val in (("eps0", eps0), ("eps_l", eps_l), ("eps_g", eps_g)):
            if not 0.0 <= val <= 1.0:
                raise ValueError(f"{key} must be in [0, 1], got {val!r}")
        for key, val in (("conflict_margin", conflict_margin), ("w_miss", w_miss),
                         ("w_fa", w_fa)):
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"{key} must be a finite number >= 0, got {val!r}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        self.iterations = iterations
        self.eps0, self.eps_l, self.eps_g = float(eps0), float(eps_l), float(eps_g)
        self.n_samples = n_samples
        self.dt = float(dt)
        self.conflict_margin = float(conflict_margin)
        self.w_miss, self.w_fa = float(w_miss), float(w_fa)
        self.rng = np.random.default_rng(seed)
        self.last_ms = 0.0
        self.last_info: dict[str, Any] = {}

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def problem(self, uplink: Uplink) -> OCBCProblem:
        """Build this cycle's items and value function (draws the common random numbers)."""
        n, m = uplink.n, uplink.m
        if n > _MAX_ROBOTS:
            raise ValueError(f"OCBC supports at most {_MAX_ROBOTS} robots, got n = {n}")
        fresh = np.ascontiguousarray(uplink.fresh, dtype=np.bool_)
        budget = float(uplink.bandwidth)
        costs = np.asarray(uplink.costs, dtype=np.float64)
        bcast = costs.sum(axis=1) - np.diag(costs)
        a, h = np.nonzero(fresh)
        cost = bcast[a]
        ok = cost <= budget
        a, h, cost = a[ok].astype(np.int64), h[ok].astype(np.int64), cost[ok]
        order = np.argsort(h, kind="stable")
        h_items = order.astype(np.int64)
        h_start = np.searchsorted(h[order], np.arange(m + 1)).astype(np.int64)
        times = time_grid(float(uplink.horizon_s), self.dt)
        wts = np.diff(times, prepend=times[0])  # right Riemann weights; t = 0 weighs 0
        traj = planned_motion(uplink, times, "v_max")
        omean, osig = observations_now(uplink)
        bmean = np.ascontiguousarray(uplink.belief_mean, dtype=np.float64)
        bcov = np.ascontiguousarray(uplink.belief_cov, dtype=np.float64)
        active = np.ascontiguousarray(~np.asarray(uplink.at_goal, dtype=bool))
        z = self.rng.standard_normal((m, self.n_samples, 4))
        r_conf = float(uplink.robot_radius + uplink.human_radius + self.conflict_margin)
        fc = Forecast(omean=omean, osig=osig, bmean=bmean, bcov=bcov, active=active, traj=traj,
                      times=times, wts=wts, z=z)
        ew = ErrorWeights(r_conf=r_conf, w_miss=self.w_miss, w_fa=self.w_fa)
        return OCBCProblem(item_a=a, item_h=h, cost=cost, budget=budget, forecast=fc,
                           reference=_prepare(fresh, fc, ew), weights=ew, h_start=h_start,
                           h_items=h_items, memo=_new_memo())

    def optimize(self, problem: OCBCProblem) -> tuple[np.ndarray, float, int]:
        """Naive-sampling search: (chosen items bool[N], mean value of the result, #arms)."""
        if problem.size == 0:
            return np.zeros(0, dtype=bool), 0.0, 0
        seed = np.uint64(int(self.rng.integers(0, 2**63)))
        search = Search(iterations=self.iterations, eps0=self.eps0, eps_l=self.eps_l,
                        eps_g=self.eps_g)
        return _naive_sampling(problem.cost, problem.budget, search, seed, problem.item_a,
                               problem.h_start, problem.h_items, problem.memo, problem.forecast,
                               problem.reference, problem.weights)

    def select(self, uplink: Uplink) -> np.ndarray:
        t0 = time.perf_counter()
        prob = self.problem(uplink)
        t1 = time.perf_counter()
        chosen, value, n_arms = self.optimize(prob)
        n = uplink.n
        pick = np.zeros((n, uplink.m), dtype=bool)
        pick[prob.item_a[chosen], prob.item_h[chosen]] = True
        out = to_other_robots(pick)
        t2 = time.perf_counter()
        self.last_ms = (t2 - t0) * 1e3
        self.last_info = {
            "n_items": prob.size,
            "n_selected": int(chosen.sum()),
            "value": float(value) if chosen.any() else 0.0,
            "cost": float(prob.cost[chosen].sum()),
            "global_arms": int(n_arms),
            "prepare_ms": (t1 - t0) * 1e3,
            "bandit_ms": (t2 - t1) * 1e3,
        }
        return out
