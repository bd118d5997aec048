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

from iknap_env.comm.uplink import to_other_robots

__all__ = ["pair_costs", "Admission", "Channel"]


def pair_costs(robot_pos: np.ndarray, occluded: np.ndarray, beta_base: float, beta_dist: float,
               beta_occl: float) -> np.ndarray:
    """β_ab for all robot pairs [n, n]; the diagonal is 0 (a robot never messages itself)."""
    return _pair_costs(np.ascontiguousarray(robot_pos, dtype=np.float64),
                       np.ascontiguousarray(occluded, dtype=np.bool_), float(beta_base),
                       float(beta_dist), float(beta_occl))


@numba.njit(cache=True)
def _pair_costs(pos: np.ndarray, occluded: np.ndarray, beta_base: float, beta_dist: float,
                beta_occl: float) -> np.ndarray:
    n = pos.shape[0]
    c = np.zeros((n, n))
    for a in range(n):
        for b in range(n):
            if a != b:
                d = math.hypot(pos[a, 0] - pos[b, 0], pos[a, 1] - pos[b, 1])
                c[a, b] = beta_base + beta_dist * d + beta_occl * (1.0 if occluded[a, b] else 0.0)
    return c


@dataclass
class Admission:
    admitted: np.ndarray  # bool [n, n, m]
    requested: int
    masked: int
    dropped: int
    bandwidth_used: float
    bandwidth_requested: float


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
        """Budget admission of one cycle's requests (bool [n, n, m], sender-receiver-subject)."""
        allowed = to_other_robots(fresh)
        valid = requests & allowed
        masked = int(np.count_nonzero(requests & ~allowed))
        a, b, h = np.nonzero(valid)
        c = costs[a, b]
        total = float(c.sum())
        admitted = np.zeros_like(requests, dtype=bool)
        # the permutation is always drawn, so rng consumption does not depend on the load
        order = rng.permutation(a.size)
        if total <= budget:
            admitted[a, b, h] = True
            used = total
        else:
            keep = np.zeros(a.size, dtype=bool)
            left = budget
            for k in order:
                if c[k] <= left:
                    keep[k] = True
                    left -= c[k]
            admitted[a[keep], b[keep], h[keep]] = True
            used = float(c[keep].sum())
        return Admission(admitted, int(a.size) + masked, masked,
                         int(a.size - np.count_nonzero(admitted)), used, total)

    def send(self, admitted: np.ndarray, obs_mean: np.ndarray, obs_sigma: np.ndarray,
             obs_time: np.ndarray, now: float) -> None:
        a, b, h = np.nonzero(admitted)
        if a.size == 0:
            return
        self.queue.append(_Pending(now + self.latency_s, a, b, h, obs_mean[a, h].copy(),
                                   obs_sigma[a, h].copy(), obs_time[a, h].copy()))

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
