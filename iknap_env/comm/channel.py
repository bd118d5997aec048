"""The centralized communication infrastructure: message costs, budget admission, latency queue.

A *request* ``(a, b, h)`` asks the infrastructure to send robot a's latest fresh observation of
human h to robot b. Per cycle:

1. requests where a holds no fresh observation of h (or a == b) are *masked*: ignored, counted;
2. the remaining ones cost ``β_ab = β_base + β_dist·‖x_a − x_b‖ + β_occl·I_occl(a, b)``
   (paper Sec. V-C); a broadcast is the sum of its pairwise messages;
3. if their total cost fits the budget B they are all admitted; otherwise they are considered in
   a seeded random order and each is admitted if it still fits, else *dropped* (counted). A real
   channel cannot exceed its capacity, so a selector that ignores B loses messages at random;
4. admitted messages are delivered ``latency_s`` later (at the first control tick at or after
   the due time); delivered cost <= B holds in every cycle by construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from iknap_env.summation import pairwise_sum

__all__ = ["pair_costs", "Admission", "Channel"]


def pair_costs(robot_pos: np.ndarray, occluded: np.ndarray, beta_base: float, beta_dist: float,
               beta_occl: float) -> np.ndarray:
    """β_ab for all robot pairs [n, n]; the diagonal is 0 (a robot never messages itself)."""
    return pair_costs_kernel(np.ascontiguousarray(robot_pos, dtype=np.float64),
                       np.ascontiguousarray(occluded, dtype=np.bool_), float(beta_base),
                       float(beta_dist), float(beta_occl))


@numba.njit(cache=True)
def pair_costs_kernel(pos: np.ndarray, occluded: np.ndarray, beta_base: float,
                      beta_dist: float, beta_occl: float) -> np.ndarray:
    """:func:`pair_costs` on float64 [n, 2] positions and bool [n, n] occlusion (no checks).
    The distance of a pair is computed once for both directions (``hypot`` is even in each
    argument, and x_b - x_a is exactly -(x_a - x_b)); the occlusion is read per direction."""
    n = pos.shape[0]
    c = np.zeros((n, n))
    for a in range(n):
        for b in range(a + 1, n):
            d = math.hypot(pos[a, 0] - pos[b, 0], pos[a, 1] - pos[b, 1])
            near = beta_base + beta_dist * d
            c[a, b] = near + beta_occl * (1.0 if occluded[a, b] else 0.0)
            c[b, a] = near + beta_occl * (1.0 if occluded[b, a] else 0.0)
    return c


@numba.njit(cache=True, inline='always')
def _request_arrays(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Room for k requests: (a, b, h) int64 and their costs float64."""
    return np.empty(k, dtype=np.int64), np.empty(k, dtype=np.int64), np.empty(k, dtype=np.int64), \
        np.empty(k)


@numba.njit(cache=True)
def _valid_requests(requests: np.ndarray, fresh: np.ndarray, costs: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, float]:
    """The valid requests (a != b, a holds a fresh observation of h) as index arrays (a, b, h)
    in C order (``np.nonzero``'s), their costs ``costs[a, b]``, the number masked and the
    costs' total (numpy's ``sum``, to the last bit)."""
    n, _, m = requests.shape
    # random requests make a branch on each request a coin flip: the count is branch-free,
    # and the gather branches once per slot, on "valid" (rare at the default, and equal for
    # every receiver of a sender's observation), not on the request and then on the
    # observation (writing every slot and advancing by "valid" wrote 4 values for each of
    # the 122,500 slots at n = m = 50)
    k = 0
    n_req = 0
    for i in range(n):
        for j in range(n):
            for q in range(m):
                r = requests[i, j, q]
                k += r & (i != j) & fresh[i, q]
                n_req += r
    a, b, h, c = _request_arrays(k)
    k = 0
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            for q in range(m):
                if requests[i, j, q] & fresh[i, q]:
                    a[k], b[k], h[k], c[k] = i, j, q, costs[i, j]
                    k += 1
    return a, b, h, c, n_req - k, pairwise_sum(c)


@numba.njit(cache=True)
def _fit_in_order(order: np.ndarray, cost: np.ndarray, budget: float, a: np.ndarray,
                  b: np.ndarray, h: np.ndarray, n: int, m: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
    """The requests (a, b, h) with costs ``cost`` kept when message ``order[i]`` is kept if its
    cost still fits what is left of ``budget`` (the admission's seeded random order): the kept
    (a, b, h) in their original order, the kept costs' total (numpy's ``sum``) and the
    admitted mask bool [n, n, m]. (A Python
    loop over every request cost ~0.1 us per request; numpy's boolean and fancy indexing
    several us per cycle.)"""
    keep = np.zeros(cost.size, dtype=np.bool_)
    left = budget
    k = 0
    for q in order:  # selects, not branches (whether a message still fits is data)
        fits = cost[q] <= left
        keep[q] = fits
        left = left - cost[q] if fits else left
        k += fits
    ka, kb, kh, kc = _request_arrays(k + 1)  # one spare entry (branch-free gather)
    k = 0
    for q in range(cost.size):
        ka[k], kb[k], kh[k], kc[k] = a[q], b[q], h[q], cost[q]
        k += keep[q]
    ka, kb, kh, kc = ka[:k], kb[:k], kh[:k], kc[:k]
    return ka, kb, kh, pairwise_sum(kc), _admitted(n, m, ka, kb, kh)


@numba.njit(cache=True)
def _admitted(n: int, m: int, a: np.ndarray, b: np.ndarray, h: np.ndarray) -> np.ndarray:
    """bool [n, n, m], True at the requests (a, b, h)."""
    out = np.zeros((n, n, m), dtype=np.bool_)
    for q in range(a.size):
        out[a[q], b[q], h[q]] = True
    return out


@numba.njit(cache=True)
def _gather_observations(a: np.ndarray, h: np.ndarray, obs_mean: np.ndarray,
                         obs_sigma: np.ndarray, obs_time: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``obs_mean[a, h]``, ``obs_sigma[a, h]``, ``obs_time[a, h]`` (new arrays) in one call."""
    k = a.size
    mean = np.empty((k, obs_mean.shape[2]))
    sigma = np.empty((k, obs_sigma.shape[2]))
    t = np.empty(k)
    for q in range(k):
        mean[q] = obs_mean[a[q], h[q]]
        sigma[q] = obs_sigma[a[q], h[q]]
        t[q] = obs_time[a[q], h[q]]
    return mean, sigma, t


@dataclass
class Admission:
    admitted: np.ndarray  # bool [n, n, m]
    requested: int
    masked: int
    dropped: int
    bandwidth_used: float
    bandwidth_requested: float
    #: (senders, receivers, subjects) of the admitted messages, ``np.nonzero(admitted)``
    index: tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass
class _Pending:
    due: float
    senders: np.ndarray
    receivers: np.ndarray
    subjects: np.ndarray
    obs_mean: np.ndarray
    obs_sigma: np.ndarray
    obs_time: np.ndarray


@dataclass
class Channel:
    latency_s: float
    queue: list[_Pending] = field(default_factory=list)

    def reset(self) -> None:
        self.queue.clear()

    @staticmethod
    def admit(requests: np.ndarray, fresh: np.ndarray, costs: np.ndarray, budget: float,
              rng: np.random.Generator) -> Admission:
        """Budget admission of one cycle's requests (bool [n, n, m], sender-receiver-subject).

        The index work runs in two numba kernels (``_valid_requests``, ``_fit_in_order``); the
        sums are numpy's pairwise summation (``iknap_env.summation.pairwise_sum``), so the figures
        are the same to the last bit as the numpy formulation (``tests/comm/test_channel.py``
        compares the two)."""
        requests = np.asarray(requests, dtype=np.bool_)
        fresh = np.asarray(fresh, dtype=np.bool_)
        n, m = fresh.shape
        if requests.shape != (n, n, m):  # the kernel indexes [sender, receiver, subject]
            raise ValueError(f"requests must have shape (n, n, m) = {(n, n, m)} (sender, "
                             f"receiver, subject), got {requests.shape}")
        a, b, h, c, masked, total = _valid_requests(requests, fresh,
                                                    np.asarray(costs, dtype=np.float64))
        # the permutation is always drawn, so rng consumption does not depend on the load
        order = rng.permutation(a.size)
        if total <= budget:
            used = total
            admitted = _admitted(requests.shape[0], requests.shape[2], a, b, h)
        else:
            a, b, h, used, admitted = _fit_in_order(order, c, float(budget), a, b, h,
                                                    requests.shape[0], requests.shape[2])
        return Admission(admitted, int(c.size) + masked, masked, int(c.size - a.size), used,
                         total, (a, b, h))

    def send(self, admitted: np.ndarray, obs_mean: np.ndarray, obs_sigma: np.ndarray,
             obs_time: np.ndarray, now: float,
             index: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        """Queue the admitted messages (bool [n, n, m]) with their observations, due at
        ``now + latency_s``; ``index`` is ``np.nonzero(admitted)`` when the caller has it
        (``Admission.index``)."""
        a, b, h = np.nonzero(admitted) if index is None else index
        if a.size == 0:
            return
        # copies: the queued observations do not alias the snapshot's
        self.queue.append(_Pending(now + self.latency_s, a, b, h,
                                   *_gather_observations(a, h, obs_mean, obs_sigma, obs_time)))

    def pop_due(self, now: float) -> _Pending | None:
        """All messages due at ``now`` (concatenated, in send order), or None."""
        due = [p for p in self.queue if p.due <= now + 1e-9]
        if not due:
            return None
        self.queue = [p for p in self.queue if p.due > now + 1e-9]
        if len(due) == 1:
            return due[0]
        cat = lambda name: np.concatenate([getattr(p, name) for p in due])  # noqa: E731
        return _Pending(max(p.due for p in due), cat("senders"), cat("receivers"),
                        cat("subjects"), cat("obs_mean"), cat("obs_sigma"), cat("obs_time"))

    @property
    def in_flight(self) -> int:
        return sum(p.senders.size for p in self.queue)


def budget_ok(used: float, budget: float) -> bool:
    return used <= budget + 1e-9 * max(1.0, abs(budget)) or math.isinf(budget)
