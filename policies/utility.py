"""Shared numba kernels of the selectors: planned motion, CV prediction, candidate scoring.

Everything here reads only what an :class:`~iknap_env.Uplink` holds (robot states, planned
paths, fresh observations, beliefs): no ground truth.

Conventions used by both iKnap and OCBC
---------------------------------------
* **Observation time.** Fresh observations were taken during the last cycle, at
  ``obs_time <= belief_time``. :func:`observations_now` moves their *mean* to ``belief_time``
  with constant velocity (``p += v * (belief_time - obs_time)``); the small growth of their
  covariance over that gap (at most one cycle, 0.2 s by default) is neglected, so a sent
  observation is scored with the σ the sender reported.
* **Planned motion of a receiver.** :func:`planned_motion` puts robot ``b`` at its uploaded
  position at ``t = 0`` and then at arc length ``path_progress[b] + speed * t`` along its
  planned path (clamped at the path end, the goal). ``speed`` is ``v_max`` by default: the
  motion the robot *intends*, which is what the information is for (a robot slowed down by an
  unknown worker would drive on once informed; its current speed would under-rate exactly
  those messages). ``speed="current"`` uses ``|robot_vel|`` instead. Robots at their goal do
  not move.
* **Delivery time** (``latency_aware`` selectors, :func:`score_candidates_delayed`). A message
  sent now arrives ``L = latency_s`` later. The observation is moved to that time by the CV
  model (mean ``p += v L``, covariance ``F R F^T + Q(L)`` with ``Q`` the white-noise
  acceleration of density ``process_noise``), the receiver's belief is predicted by the same
  ``L`` (:func:`iknap_env.cv_predict`), and κ is the KL of fusing the one into the other (full
  covariances: :func:`iknap_env.gaussian_fuse`, :func:`iknap_env.gaussian_kl`). τ's horizon
  starts at delivery: the receiver's planned motion at ``L + t`` against the propagated
  observation's CV line at ``t``, ``t`` in ``[0, horizon_s]``.
* **Minimum distance.** Both trajectories are piecewise linear in time between the grid times
  (the robot's between its samples, the human's constant-velocity line exactly), so the
  minimum distance on each interval is computed in closed form (no sampling error inside an
  interval).
"""

from __future__ import annotations

import functools
import math

import numba as nb
import numpy as np

from iknap_env import (  # the public API, exported on purpose for selectors
    Uplink,
    cv_predict,
    fusion_kl,
    gaussian_fuse,
    gaussian_kl,
    obs_cov,
)

__all__ = [
    "Uplink",
    "min_distance_cv",
    "observations_now",
    "planned_motion",
    "score_candidates",
    "score_candidates_delayed",
    "time_grid",
]

#: smallest σ [m or m/s] accepted from an observation (guards a sender reporting 0)
SIGMA_FLOOR = 1e-6


@functools.lru_cache(maxsize=32)
def time_grid(horizon_s: float, dt: float) -> np.ndarray:
    """``0, dt, 2 dt, ..., horizon_s`` (the last step shortened to end exactly at the horizon).

    Read-only and cached: every selector asks for the same grid every cycle."""
    if not (math.isfinite(horizon_s) and horizon_s >= 0.0):
        raise ValueError(f"horizon_s must be a finite number >= 0, got {horizon_s!r}")
    if not dt > 0.0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    k = max(1, math.ceil(horizon_s / dt - 1e-9))
    t = np.minimum(np.arange(k + 1, dtype=np.float64) * dt, horizon_s)
    t.flags.writeable = False
    return t


def observations_now(uplink: Uplink) -> tuple[np.ndarray, np.ndarray]:
    """Fresh observation means at ``belief_time`` (CV) ``[n,m,4]`` and floored σ ``[n,m,2]``."""
    return _observations_now(np.asarray(uplink.obs_mean, dtype=np.float64),
                             np.asarray(uplink.obs_sigma, dtype=np.float64),
                             np.asarray(uplink.obs_time, dtype=np.float64),
                             np.asarray(uplink.fresh, dtype=np.bool_),
                             float(uplink.belief_time), SIGMA_FLOOR)


@nb.njit(cache=True)
def _observations_now(obs_mean: np.ndarray, obs_sigma: np.ndarray, obs_time: np.ndarray,
                      fresh: np.ndarray, belief_time: float,
                      floor: float) -> tuple[np.ndarray, np.ndarray]:
    """The arithmetic of :func:`observations_now`, as numpy did it: position + velocity · gap
    (gap = belief_time - obs_time, >= 0, where fresh and finite, else 0), σ floored (NaN
    kept, as ``np.maximum``)."""
    n, m = fresh.shape
    mean = obs_mean.copy()
    sigma = np.empty((n, m, 2))
    for i in range(n):
        for j in range(m):
            gap = belief_time - obs_time[i, j]
            if fresh[i, j] and math.isfinite(gap):
                gap = gap if (gap >= 0.0 or gap != gap) else 0.0
            else:
                gap = 0.0
            mean[i, j, 0] += mean[i, j, 2] * gap
            mean[i, j, 1] += mean[i, j, 3] * gap
            for k in range(2):
                v = obs_sigma[i, j, k]
                sigma[i, j, k] = v if (v >= floor or v != v) else floor
    return mean, sigma


@nb.njit(cache=True, inline="always")
def _point_at(points: np.ndarray, arc: np.ndarray, count: int, s: float,
              k: int = 0) -> tuple[float, float, int]:
    """Point at arc length ``s`` on a path (clamped to its ends) and the segment index found.
    The segment search starts at ``k``: pass the index a smaller ``s`` found (the search's
    predicate is monotone in k on a non-decreasing ``arc``, so the result is the same as from
    0, without rescanning the path at every time step)."""
    if count <= 1:
        return points[0, 0], points[0, 1], k
    if s <= arc[0]:
        return points[0, 0], points[0, 1], k
    if s >= arc[count - 1]:
        return points[count - 1, 0], points[count - 1, 1], k
    while k < count - 2 and arc[k + 1] < s:
        k += 1
    seg = arc[k + 1] - arc[k]
    if seg <= 1e-12:
        return points[k + 1, 0], points[k + 1, 1], k
    u = (s - arc[k]) / seg
    return (points[k, 0] + u * (points[k + 1, 0] - points[k, 0]),
            points[k, 1] + u * (points[k + 1, 1] - points[k, 1]), k)


@nb.njit(cache=True)
def _planned_motion(robot_pos: np.ndarray, speed: np.ndarray, points: np.ndarray,
                    arc: np.ndarray, count: np.ndarray, progress: np.ndarray,
                    times: np.ndarray) -> np.ndarray:
    n = robot_pos.shape[0]
    T = times.shape[0]
    out = np.empty((n, T, 2))
    for i in range(n):
        out[i, 0, 0] = robot_pos[i, 0]
        out[i, 0, 1] = robot_pos[i, 1]
        seg = 0  # arc length grows with time (speed >= 0): the segment search carries on
        pts, ar = points[i], arc[i]  # one view per robot, not one per time step
        for k in range(1, T):
            if speed[i] <= 0.0 or count[i] < 1:
                out[i, k, 0] = robot_pos[i, 0]
                out[i, k, 1] = robot_pos[i, 1]
            else:
                x, y, seg = _point_at(pts, ar, count[i], progress[i] + speed[i] * times[k],
                                      seg)
                out[i, k, 0] = x
                out[i, k, 1] = y
    return out


def receiver_speeds(uplink: Uplink, speed: str = "v_max") -> np.ndarray:
    """[n] the speed each robot is assumed to drive its path at: ``"v_max"`` (intended
    motion) or ``"current"``; 0 at the goal."""
    if speed == "v_max":
        v = np.full(uplink.n, float(uplink.v_max))
    elif speed == "current":
        v = np.hypot(uplink.robot_vel[:, 0], uplink.robot_vel[:, 1]).astype(np.float64)
    else:
        raise ValueError(f"speed must be 'v_max' or 'current', got {speed!r}")
    v[np.asarray(uplink.at_goal, dtype=bool)] = 0.0
    return v


def planned_motion(uplink: Uplink, times: np.ndarray, speed: str = "v_max") -> np.ndarray:
    """Positions ``[n, T, 2]`` of every robot at ``times`` along its planned path (module doc)."""
    v = receiver_speeds(uplink, speed)
    return _planned_motion(
        np.ascontiguousarray(uplink.robot_pos, dtype=np.float64), v,
        np.ascontiguousarray(uplink.path_points, dtype=np.float64),
        np.ascontiguousarray(uplink.path_arc, dtype=np.float64),
        np.ascontiguousarray(uplink.path_count, dtype=np.int64),
        np.ascontiguousarray(uplink.path_progress, dtype=np.float64),
        np.ascontiguousarray(times, dtype=np.float64))


@nb.njit(cache=True, inline="always")
def min_distance_cv(traj: np.ndarray, times: np.ndarray, px: float, py: float, vx: float,
                    vy: float) -> float:
    """Minimum distance between a piecewise-linear trajectory ``traj[T, 2]`` (at ``times``) and
    the constant-velocity point ``(px, py) + t (vx, vy)``, exact on every interval."""
    best = math.inf
    T = times.shape[0]
    t0 = times[0]
    rx0 = traj[0, 0] - (px + vx * t0)
    ry0 = traj[0, 1] - (py + vy * t0)
    d2 = rx0 * rx0 + ry0 * ry0
    if d2 < best:
        best = d2
    for k in range(1, T):
        t1 = times[k]
        rx1 = traj[k, 0] - (px + vx * t1)
        ry1 = traj[k, 1] - (py + vy * t1)
        ex = rx1 - rx0
        ey = ry1 - ry0
        ee = ex * ex + ey * ey
        if ee > 0.0:
            u = -(rx0 * ex + ry0 * ey) / ee
            if u > 0.0 and u < 1.0:
                qx = rx0 + u * ex
                qy = ry0 + u * ey
                d2 = qx * qx + qy * qy
                if d2 < best:
                    best = d2
        d2 = rx1 * rx1 + ry1 * ry1
        if d2 < best:
            best = d2
        rx0 = rx1
        ry0 = ry1
    return math.sqrt(best)


@nb.njit(cache=True)
def score_candidates(ca: np.ndarray, cb: np.ndarray, ch: np.ndarray,
                     belief_mean: np.ndarray, belief_cov: np.ndarray,
                     obs_mean: np.ndarray, obs_sigma: np.ndarray,
                     traj: np.ndarray, times: np.ndarray,
                     r0: float) -> tuple[np.ndarray, np.ndarray]:
    """κ [nats] and τ [1/m²] of candidates ``(ca[i], cb[i], ch[i])``.

    κ = KL(posterior || prior) of fusing ``obs[a, h]`` into ``belief[b, h]`` (the broad prior
    where b has none; that is what the uplink holds there); NaN (non-PD input) -> 0.
    τ = 1 / max(d_min, r0)² with d_min the minimum distance between b's planned motion
    ``traj[b]`` and h's CV prediction from a's observation over ``times``.
    """
    N = ca.shape[0]
    kappa = np.empty(N)
    tau = np.empty(N)
    r0sq = r0 * r0
    for i in range(N):
        a = ca[i]
        b = cb[i]
        h = ch[i]
        k = fusion_kl(belief_mean[b, h], belief_cov[b, h], obs_mean[a, h], obs_sigma[a, h])
        kappa[i] = k if k == k and k > 0.0 else 0.0
        z = obs_mean[a, h]
        d = min_distance_cv(traj[b], times, z[0], z[1], z[2], z[3])
        d2 = d * d
        tau[i] = 1.0 / (d2 if d2 > r0sq else r0sq)
    return kappa, tau


@nb.njit(cache=True)
def score_candidates_delayed(ca: np.ndarray, cb: np.ndarray, ch: np.ndarray,
                             belief_mean: np.ndarray, belief_cov: np.ndarray,
                             obs_mean: np.ndarray, obs_sigma: np.ndarray,
                             traj: np.ndarray, times: np.ndarray, r0: float,
                             latency: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """κ [nats] and τ [1/m²] of candidates valued at their delivery time ``latency`` [s] later.

    The observation ``obs[a, h]`` (mean at ``belief_time``, covariance
    ``diag(sp², sp², sv², sv²)``) and the receiver's belief ``belief[b, h]`` are both
    CV-predicted by ``latency`` with process noise ``q``; κ = KL(posterior || prior) of fusing
    the one into the other (NaN -> 0). ``traj[b]`` must be b's planned motion at
    ``latency + times`` (module doc); τ = 1 / max(d_min, r0)² against the propagated
    observation's CV line over ``times``.
    """
    N = ca.shape[0]
    kappa = np.empty(N)
    tau = np.empty(N)
    r0sq = r0 * r0
    R = np.zeros((4, 4))
    for i in range(N):
        a = ca[i]
        b = cb[i]
        h = ch[i]
        obs_cov(obs_sigma[a, h, 0], obs_sigma[a, h, 1], R)
        z, Rz = cv_predict(obs_mean[a, h], R, latency, q)
        mu, P = cv_predict(belief_mean[b, h], belief_cov[b, h], latency, q)
        mu_post, P_post = gaussian_fuse(mu, P, z, Rz)
        k = gaussian_kl(mu_post, P_post, mu, P)
        kappa[i] = k if k == k and k > 0.0 else 0.0
        d = min_distance_cv(traj[b], times, z[0], z[1], z[2], z[3])
        d2 = d * d
        tau[i] = 1.0 / (d2 if d2 > r0sq else r0sq)
    return kappa, tau
