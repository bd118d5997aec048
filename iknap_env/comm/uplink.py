"""What the infrastructure knows: the snapshot every robot uploads each cycle (paper Sec. IV-A).

The ``Uplink`` holds exactly what robots upload — their states, planned paths, latest fresh
observations (μ, σ) and beliefs — plus the message costs and the budget. It contains **no ground
truth**: a human that no robot has observed appears nowhere in it. Centralized selectors read it
through ``env.unwrapped.uplink()``. Arrays are read-only copies.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields

import numba
import numpy as np

__all__ = ["Uplink", "to_other_robots", "candidates_kernel"]


@functools.lru_cache(maxsize=64)
def _off_diagonal(n: int) -> np.ndarray:
    mask = ~np.eye(n, dtype=bool)[:, :, None]
    mask.flags.writeable = False
    return mask


def to_other_robots(per_sender: np.ndarray) -> np.ndarray:
    """bool [n, n, m]: ``per_sender[a, h]`` addressed to every robot b != a (a robot never
    messages itself) — e.g. ``to_other_robots(uplink.fresh)`` is every sendable message."""
    per_sender = np.asarray(per_sender, dtype=bool)
    return per_sender[:, None, :] & _off_diagonal(per_sender.shape[0])


@dataclass(frozen=True)
class Uplink:
    time: float  # [s] simulation time of the snapshot (start of the cycle)
    # robot states (known to all, paper Sec. II)
    robot_pos: np.ndarray  # [n, 2] m
    robot_heading: np.ndarray  # [n] rad
    robot_vel: np.ndarray  # [n, 2] m/s
    goal: np.ndarray  # [n, 2] m
    at_goal: np.ndarray  # bool [n]
    # planned paths: points[i, :count[i]] waypoints, arc length arc[i, k], progress[i] along it
    path_points: np.ndarray  # [n, W, 2]
    path_arc: np.ndarray  # [n, W]
    path_count: np.ndarray  # int [n]
    path_progress: np.ndarray  # [n]
    # latest own observations taken during the last cycle
    fresh: np.ndarray  # bool [n, m]: robot a holds a fresh observation of human h
    obs_mean: np.ndarray  # [n, m, 4] px, py, vx, vy (0 where not fresh)
    obs_sigma: np.ndarray  # [n, m, 2] perceived σ_pos [m], σ_vel [m/s] (0 where not fresh)
    obs_time: np.ndarray  # [n, m] s (-inf where never observed)
    # beliefs, predicted to belief_time
    belief_mean: np.ndarray  # [n, m, 4]
    belief_cov: np.ndarray  # [n, m, 4, 4]
    belief_has: np.ndarray  # bool [n, m]: False = never seen nor told (broad prior in mean/cov)
    belief_age: np.ndarray  # [n, m] s since the newest information (inf if none)
    belief_time: float
    # communication
    costs: np.ndarray  # [n, n] β_ab (diagonal 0)
    occluded: np.ndarray  # bool [n, n] I_occl(a, b)
    bandwidth: float  # B: the cycle's budget (comm.bandwidth; inf = unlimited)
    latency_s: float
    # constants selectors need (from the config, not from the world)
    horizon_s: float
    v_max: float
    robot_radius: float
    human_radius: float
    process_noise: float

    @classmethod
    def build(cls, **values: object) -> Uplink:
        """``Uplink(**values)`` for the simulation's per-cycle snapshot: every field, by
        name, set in one ``__dict__`` update instead of the frozen dataclass's one
        ``object.__setattr__`` call per field (~4 us of a cycle's glue). Raises TypeError,
        as the constructor does, if a field is missing or unknown."""
        if values.keys() != _FIELD_NAMES:
            missing = sorted(_FIELD_NAMES - values.keys())
            unknown = sorted(values.keys() - _FIELD_NAMES)
            raise TypeError(f"Uplink.build: missing fields {missing}, unknown fields {unknown}")
        up = object.__new__(cls)
        up.__dict__.update(values)
        return up

    @property
    def n(self) -> int:
        return int(self.robot_pos.shape[0])

    @property
    def m(self) -> int:
        return int(self.fresh.shape[1])

    def candidates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All sendable (a, b, h): a != b and a holds a fresh observation of h, as int64 index
        arrays in C order (``np.nonzero(to_other_robots(self.fresh))``)."""
        return candidates_kernel(np.asarray(self.fresh, dtype=np.bool_))


@numba.njit(cache=True)
def candidates_kernel(fresh: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``np.nonzero(to_other_robots(fresh))`` in one pass (selectors call it every cycle; a
    numba kernel, so selectors' own kernels can call it too)."""
    n, m = fresh.shape
    per_sender = np.zeros(n, dtype=np.int64)
    for a in range(n):
        for h in range(m):
            per_sender[a] += fresh[a, h]
    k = int(per_sender.sum()) * max(n - 1, 0)
    ca = np.empty(k, dtype=np.int64)
    cb = np.empty(k, dtype=np.int64)
    ch = np.empty(k, dtype=np.int64)
    q = 0
    for a in range(n):
        for b in range(n):
            if b == a:
                continue
            for h in range(m):
                if fresh[a, h]:
                    ca[q], cb[q], ch[q] = a, b, h
                    q += 1
    return ca, cb, ch


_FIELD_NAMES = frozenset(f.name for f in fields(Uplink))
