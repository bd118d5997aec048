"""Per-candidate features: what a learned selector sees about one message ``a -> b about h``.

A learned selector scores every sendable candidate ``(a, b, h)`` of ``uplink.candidates()`` with
one network shared over all candidates, from that candidate's own feature vector. Nothing in the
vector depends on how many robots or workers there are, so one checkpoint runs at every
(n, m) -- the capability study's sizes included.

The features are those behind the hand-made utilities, computed from the uplink only (no ground
truth), each scaled to about [-1, 1] or [0, 1] (:data:`FEATURES` lists them in column order):

* the receiver's **age of information** about h (capped at ``age_cap_s``) and whether it has any
  belief / sees h itself now -- what :class:`iknap_policies.AoI` values;
* the **relevance** of h to the receiver's planned motion (``exp(-d²/2ℓ²)``, AoI's ``w``), the
  receiver-to-worker distance and speed, and iKnap's **τ·r0²** (collision course over the
  horizon) and **κ/κ_ref** (information gain of fusing the observation into the receiver's
  belief) -- :class:`iknap_policies.IKnap`'s terms;
* the **sender's observation** quality (log σ_pos);
* the **cost** β_ab relative to the budget, whether a is the cheapest sender of the group
  (b, h), how many senders the group has, and two budget-context features: the share of the
  budget that the groups ranked above this one by AoI value per cost would use (a greedy
  prefix), and the whole demand (cheapest sender of every group) over the budget;
* the AoI selector's own **log value** (``log(value + 1e-3)``): the warm start of
  ``ppo_knapsack`` regresses the score onto it, so training starts from the best hand-made
  selector and reinforcement learning changes it where that pays.

With an unlimited budget the budget features are 0.
"""

from __future__ import annotations

import math

import numpy as np

from iknap_policies.aoi import aoi_values, group_representatives
from iknap_policies.base import Uplink
from iknap_policies.iknap import IKnap

__all__ = ["FEATURES", "N_FEATURES", "VALUE_FLOOR", "CandidateFeatures", "candidate_features",
           "slot_index"]

#: column names of the feature matrix, in order
FEATURES: tuple[str, ...] = (
    "aoi_log_value",    # log(AoI value + VALUE_FLOOR) / 5
    "age",              # capped receiver age / age_cap_s
    "relevance",        # exp(-d²/2ℓ²) to the receiver's planned motion
    "kappa",            # iKnap κ / κ_ref, clipped to [0, 2]
    "tau",              # iKnap τ · r0², in (0, 1]
    "sender_log_sigma",  # log10(sender's σ_pos [m]), clipped to [-3, 1]
    "cost_share",       # β_ab / B (0 if B = inf), clipped to [0, 2]
    "cheapest",         # 1 if a is the group's cheapest sender (AoI's representative)
    "group_senders",    # log1p(senders of the group (b, h)) / 2
    "receiver_sees",    # 1 if b holds a fresh observation of h itself
    "receiver_knows",   # 1 if b has any belief about h
    "greedy_prefix",    # budget share used by groups ranked above + this one, clipped to [0, 4] / 4
    "demand",           # all groups' cheapest cost / B, clipped to [0, 10] / 10
    "receiver_speed",   # |v_b| / v_max
    "distance",         # |p_b - p_h| / 10 m, clipped to [0, 2]
)
N_FEATURES = len(FEATURES)
#: added to the AoI value before the log (a zero value becomes log(1e-3))
VALUE_FLOOR = 1e-3


class CandidateFeatures:
    """Candidates ``a, b, h`` (int64 [N]), their feature matrix ``x`` (float32 [N, F]), the
    real costs ``cost`` [N], the group id ``group = b*m + h`` [N], AoI's ``value`` [N] and the
    cycle's budget ``bandwidth`` (B, ``Uplink.bandwidth``)."""

    __slots__ = ("a", "b", "h", "x", "cost", "group", "value", "n", "m", "bandwidth")

    def __init__(self, a: np.ndarray, b: np.ndarray, h: np.ndarray, x: np.ndarray,
                 cost: np.ndarray, value: np.ndarray, n: int, m: int, bandwidth: float) -> None:
        self.a, self.b, self.h, self.x = a, b, h, x
        self.cost, self.value = cost, value
        self.group = b * m + h
        self.n, self.m, self.bandwidth = n, m, bandwidth

    def __len__(self) -> int:
        return int(self.a.size)


def slot_index(a: np.ndarray, b: np.ndarray, h: np.ndarray, m: int) -> np.ndarray:
    """The env's action-slot index ``r*m + h`` of candidate (a, b, h) in robot a's action
    (``r = b`` if ``b < a`` else ``b - 1``)."""
    r = np.where(b < a, b, b - 1)
    return r * m + h


_IKNAP = IKnap()


def candidate_features(uplink: Uplink, *, age_cap_s: float = 10.0, relevance_m: float = 4.0,
                       lookahead_s: float = 5.0, cycle_s: float = 0.2) -> CandidateFeatures:
    """The features of every sendable candidate this cycle (module docstring). The AoI terms
    use :class:`iknap_policies.AoI`'s defaults; iKnap's its defaults (p1 = p2 = 1, κ_ref = 20)."""
    n, m = uplink.n, uplink.m
    u = aoi_values(uplink, age_cap_s=age_cap_s, relevance_m=relevance_m,
                   lookahead_s=lookahead_s, cycle_s=cycle_s)
    a, b, h = u["a"], u["b"], u["h"]
    N = a.size
    budget = float(uplink.bandwidth)
    x = np.zeros((N, N_FEATURES), dtype=np.float32)
    if N == 0:
        return CandidateFeatures(a, b, h, x, np.zeros(0), np.zeros(0), n, m, budget)
    k = _IKNAP.utilities(uplink)  # same candidate order (uplink.candidates())
    cost = u["cost"]
    value = u["value"]
    group = b * m + h
    rep = group_representatives(u, m)  # candidate index of each group's cheapest sender
    cheapest = np.zeros(N, dtype=bool)
    cheapest[rep] = True
    senders = np.bincount(group, minlength=n * m)[group]
    finite = math.isfinite(budget) and budget > 0
    prefix = np.zeros(N)
    demand = 0.0
    if finite:
        # groups by decreasing AoI value per cost (ties: group id): cumulative cost / B
        ratio = value[rep] / np.maximum(cost[rep], 1e-12)
        order = np.lexsort((group[rep], -ratio))
        cum = np.cumsum(cost[rep][order]) / budget
        share = np.zeros(n * m)
        share[group[rep][order]] = cum
        prefix = share[group]
        demand = float(cost[rep].sum()) / budget
    r0 = float(uplink.robot_radius + uplink.human_radius)
    pos_b = np.asarray(uplink.robot_pos, dtype=np.float64)[b]
    obs = np.asarray(uplink.obs_mean, dtype=np.float64)[a, h, 0:2]
    dist = np.hypot(pos_b[:, 0] - obs[:, 0], pos_b[:, 1] - obs[:, 1])
    vel_b = np.asarray(uplink.robot_vel, dtype=np.float64)[b]
    speed_b = np.hypot(vel_b[:, 0], vel_b[:, 1]) / max(float(uplink.v_max), 1e-9)
    cols = (
        np.log(value + VALUE_FLOOR) / 5.0,
        u["age"] / age_cap_s,
        u["relevance"],
        np.clip(k["kappa"] / _IKNAP.kappa_ref, 0.0, 2.0),
        k["tau"] * r0 * r0,
        np.clip(np.log10(np.maximum(u["sigma"], 1e-6)), -3.0, 1.0),
        np.clip(cost / budget, 0.0, 2.0) if finite else np.zeros(N),
        cheapest,
        np.log1p(senders) / 2.0,
        np.asarray(uplink.fresh, dtype=bool)[b, h],
        np.asarray(uplink.belief_has, dtype=bool)[b, h],
        np.clip(prefix, 0.0, 4.0) / 4.0,
        np.full(N, min(demand, 10.0) / 10.0),
        np.clip(speed_b, 0.0, 2.0),
        np.clip(dist / 10.0, 0.0, 2.0),
    )
    for j, col in enumerate(cols):
        x[:, j] = col
    return CandidateFeatures(a, b, h, x, cost, value, n, m, budget)
