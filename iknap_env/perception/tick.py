"""One perception tick's bookkeeping after the sensors have measured, as one numba kernel.

``Simulation._sense`` did this with ~15 numpy operations per tick (Python overhead larger than
the arithmetic at n = m = 10); the kernel performs the same operations in the same order, so
episodes are bit-identical to the numpy version.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from iknap_env.perception.belief import _update_all

__all__ = ["sense_tick"]


@numba.njit(cache=True)
def sense_tick(robot_pos: np.ndarray, human_pos: np.ndarray, speed: np.ndarray,
               visible: np.ndarray, prev_visible: np.ndarray, b_mean: np.ndarray,
               b_cov: np.ndarray, b_has: np.ndarray, b_t_update: np.ndarray,
               track_since: np.ndarray, obs_mean: np.ndarray, obs_sigma: np.ndarray,
               last_obs_mean: np.ndarray, last_obs_sigma: np.ndarray, last_obs_time: np.ndarray,
               t: float, track_timeout: float) -> int:
    """Count surprises, Kalman-update the beliefs with the visible observations, start new
    tracks and keep the latest observation of every visible pair. Returns the number of
    surprises (a worker first seen within 2.5 m of a robot driving faster than 0.3 m/s that
    knew nothing from the last second), or -1 if a visible observation has σ <= 0 (nothing is
    changed then)."""
    n, m = visible.shape
    surprises = 0
    stale = np.empty((n, m), dtype=np.bool_)
    for i in range(n):
        for j in range(m):
            if not visible[i, j]:
                continue
            if obs_sigma[i, j, 0] <= 0.0 or obs_sigma[i, j, 1] <= 0.0:
                return -1
            old = not b_has[i, j] or t - b_t_update[i, j] > 1.0
            if (not prev_visible[i, j] and old and speed[i] > 0.3
                    and math.hypot(robot_pos[i, 0] - human_pos[j, 0],
                                   robot_pos[i, 1] - human_pos[j, 1]) < 2.5):
                surprises += 1
            # a belief updated after being absent or stale starts a new track (confirmation)
            stale[i, j] = not b_has[i, j] or t - b_t_update[i, j] > track_timeout
    _update_all(b_mean, b_cov, b_has, b_t_update, obs_mean, obs_sigma, visible, t)
    for i in range(n):
        for j in range(m):
            if not visible[i, j]:
                continue
            if stale[i, j]:
                track_since[i, j] = t
            for k in range(4):
                last_obs_mean[i, j, k] = obs_mean[i, j, k]
            last_obs_sigma[i, j, 0] = obs_sigma[i, j, 0]
            last_obs_sigma[i, j, 1] = obs_sigma[i, j, 1]
            last_obs_time[i, j] = t
    return surprises
