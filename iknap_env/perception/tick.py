"""One perception tick's bookkeeping after the sensors have measured, as one numba kernel.

``Simulation._sense`` did this with ~15 numpy operations per tick (Python overhead larger than
the arithmetic at n = m = 10); the kernel performs the same operations in the same order, so
episodes are bit-identical to the numpy version.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from iknap_env.config import EnvConfig
from iknap_env.perception.belief import _fuse_delayed_all, _predict_all, _update_all
from iknap_env.perception.sensors import ObserveParams, _observe_kernel
from iknap_env.summation import pairwise_sum

__all__ = ["SenseParams", "Tracks", "BeliefArrays", "Prediction", "sense_tick",
           "perceive_tick", "deliver_tick", "squared_errors", "squared_error_sum"]


class Tracks(NamedTuple):
    """Perception's own state per (robot, worker) pair, [n, m] arrays written in place by
    :func:`sense_tick` (and by delivery, which starts tracks): one typed object."""

    visible: np.ndarray  # bool: in sight (line of sight and range) at the latest reading
    track_since: np.ndarray  # [s] start of the current track (inf: none)
    last_obs_mean: np.ndarray  # [n, m, 4] the latest own observation (px, py, vx, vy)
    last_obs_sigma: np.ndarray  # [n, m, 2] its perceived (σ_pos, σ_vel)
    last_obs_time: np.ndarray  # [s] its time (-inf: never observed)

    @classmethod
    def new(cls, n: int, m: int) -> Tracks:
        return cls(visible=np.zeros((n, m), dtype=bool), track_since=np.full((n, m), np.inf),
                   last_obs_mean=np.zeros((n, m, 4)), last_obs_sigma=np.zeros((n, m, 2)),
                   last_obs_time=np.full((n, m), -np.inf))


class BeliefArrays(NamedTuple):
    """The belief store's arrays (``perception.belief.Beliefs``), updated in place."""

    mean: np.ndarray  # [n, m, 4]
    cov: np.ndarray  # [n, m, 4, 4]
    has: np.ndarray  # bool [n, m]
    t_update: np.ndarray  # [n, m] [s]


class Prediction(NamedTuple):
    """The constant-velocity prediction of the beliefs before a reading
    (``Beliefs.predict``)."""

    dt: float  # [s] since the last reading (nothing is predicted when 0)
    q: float  # process noise
    max_pos_sigma: float  # [m] the position σ is capped here


class SenseParams(NamedTuple):
    """The perception tick's bookkeeping parameters (meanings, units and defaults:
    ``NavConfig``): when a track is new, and what counts as a surprise (a metric)."""

    track_timeout_s: float
    surprise_radius: float
    surprise_speed: float
    surprise_memory_s: float

    @classmethod
    def from_config(cls, cfg: EnvConfig) -> SenseParams:
        nav = cfg.nav
        return cls(track_timeout_s=nav.track_timeout_s, surprise_radius=nav.surprise_radius,
                   surprise_speed=nav.surprise_speed, surprise_memory_s=nav.surprise_memory_s)


@numba.njit(cache=True)
def sense_tick(robot_pos: np.ndarray, human_pos: np.ndarray, speed: np.ndarray,
               visible: np.ndarray, obs_mean: np.ndarray, obs_sigma: np.ndarray,
               beliefs: BeliefArrays, tracks: Tracks, t: float, p: SenseParams,
               predict: Prediction) -> int:
    """CV-predict the beliefs by ``predict`` first (as ``Beliefs.predict``; nothing when
    ``predict.dt`` = 0), then count surprises, Kalman-update the beliefs
    with the visible observations (``visible``,
    ``obs_mean``, ``obs_sigma``: this reading), start new tracks, keep the latest observation
    of every visible pair and make ``visible`` the tracks' current sight. Returns the number
    of surprises (a worker first seen within ``surprise_radius`` (2.5 m) of a robot driving
    faster than ``surprise_speed`` (0.3 m/s) that knew nothing of it for
    ``surprise_memory_s`` (1 s)), or -1 if a visible observation has σ <= 0 (nothing is
    changed then). ``p`` is a :class:`SenseParams`."""
    track_timeout, s_radius = p.track_timeout_s, p.surprise_radius
    s_speed, s_memory = p.surprise_speed, p.surprise_memory_s
    b_mean, b_cov, b_has, b_t_update = beliefs.mean, beliefs.cov, beliefs.has, beliefs.t_update
    if predict.dt > 0.0:
        _predict_all(b_mean, b_cov, b_has, predict.dt, predict.q, predict.max_pos_sigma)
    prev_visible, track_since = tracks.visible, tracks.track_since
    last_obs_mean, last_obs_sigma = tracks.last_obs_mean, tracks.last_obs_sigma
    last_obs_time = tracks.last_obs_time
    n, m = visible.shape
    surprises = 0
    stale = np.empty((n, m), dtype=np.bool_)
    for i in range(n):
        for j in range(m):
            if not visible[i, j]:
                continue
            if obs_sigma[i, j, 0] <= 0.0 or obs_sigma[i, j, 1] <= 0.0:
                return -1
            old = not b_has[i, j] or t - b_t_update[i, j] > s_memory
            if (not prev_visible[i, j] and old and speed[i] > s_speed
                    and math.hypot(robot_pos[i, 0] - human_pos[j, 0],
                                   robot_pos[i, 1] - human_pos[j, 1]) < s_radius):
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
    for i in range(n):
        for j in range(m):
            prev_visible[i, j] = visible[i, j]
    return surprises


@numba.njit(cache=True)
def deliver_tick(receivers: np.ndarray, subjects: np.ndarray, obs_mean: np.ndarray,
                 obs_sigma: np.ndarray, obs_time: np.ndarray, belief_time: float,
                 beliefs_fields: tuple, track_since: np.ndarray, t: float,
                 track_timeout_s: float, q: float) -> None:
    """Fuse delivered messages (``k`` observations of ``subjects[c]`` for ``receivers[c]``,
    taken at ``obs_time[c]``) into the beliefs, which are predicted to ``belief_time``
    (observations newer than that are taken at ``belief_time``), and start a new track
    (``track_since = t``) on every pair whose belief was absent or stale (older than
    ``track_timeout_s``) before the delivery. The arithmetic of
    ``Beliefs.fuse_delayed``, without its argument checks: the channel's messages are
    well-formed by construction (their σ were checked when they were observed).
    ``beliefs_fields`` is ``tuple()`` of the :class:`BeliefArrays` (numba's dispatcher types a
    plain tuple in C, a NamedTuple by its field names: about 1 us per argument)."""
    beliefs = BeliefArrays(*beliefs_fields)
    b_mean, b_cov, b_has, b_t_update = beliefs.mean, beliefs.cov, beliefs.has, beliefs.t_update
    k = receivers.shape[0]
    stale = np.empty(k, dtype=np.bool_)
    t_obs = np.empty(k)
    for c in range(k):
        i, j = receivers[c], subjects[c]
        stale[c] = not b_has[i, j] or t - b_t_update[i, j] > track_timeout_s
        t_obs[c] = min(obs_time[c], belief_time)
    _fuse_delayed_all(b_mean, b_cov, b_has, b_t_update, receivers, subjects, obs_mean,
                      obs_sigma, t_obs, belief_time, q)
    for c in range(k):
        if stale[c]:
            track_since[receivers[c], subjects[c]] = t


@numba.njit(cache=True)
def squared_errors(mean: np.ndarray, has: np.ndarray, human_pos: np.ndarray) -> np.ndarray:
    """The squared position errors of every belief with ``has`` ([2k]: dx², dy² per pair in C
    order): ``((mean[..., 0:2] - human_pos)[has] ** 2).ravel()``, whose ``sum()`` (numpy's,
    pairwise) the simulation adds to the RMSE."""
    n, m = has.shape
    k = 0
    for i in range(n):
        for j in range(m):
            k += has[i, j]
    out = np.empty(2 * k)
    k = 0
    for i in range(n):
        for j in range(m):
            if has[i, j]:
                dx = mean[i, j, 0] - human_pos[j, 0]
                dy = mean[i, j, 1] - human_pos[j, 1]
                out[k] = dx * dx
                out[k + 1] = dy * dy
                k += 2
    return out


@numba.njit(cache=True)
def squared_error_sum(mean: np.ndarray, has: np.ndarray,
                      human_pos: np.ndarray) -> tuple[float, int]:
    """(``squared_errors(...).sum()``, the number of beliefs it covers): what a perception tick
    adds to the episode's belief RMSE."""
    sq = squared_errors(mean, has, human_pos)
    return pairwise_sum(sq), sq.size // 2


@numba.njit(cache=True)
def perceive_tick(robot_pos: np.ndarray, human_pos: np.ndarray, human_vel: np.ndarray,
                  boxes: np.ndarray, noise: np.ndarray, sensor_fields: tuple, speed: np.ndarray,
                  beliefs_fields: tuple, tracks_fields: tuple, t: float, p_fields: tuple,
                  predict_fields: tuple) -> tuple[int, float, int]:
    """One perception tick in one call: the readings of ``sensors.observe`` (``noise`` drawn by
    ``sensors.draw_noise``, ``sensor_fields`` = ``SensorParams.kernel_args()``), then
    :func:`sense_tick` with them. Returns what ``sense_tick`` returns, then
    :func:`squared_error_sum` of the updated beliefs. The ``*_fields`` are ``tuple()`` of an
    ``ObserveParams``, a :class:`BeliefArrays`, :class:`Tracks`, :class:`SenseParams` and
    :class:`Prediction`, rebuilt here by class (numba's dispatcher types a plain tuple in C,
    a NamedTuple by its field names: about 1 us per argument)."""
    beliefs = BeliefArrays(*beliefs_fields)
    visible, mean, sigma, _ = _observe_kernel(robot_pos, human_pos, human_vel, boxes, noise,
                                              ObserveParams(*sensor_fields))
    surprises = sense_tick(robot_pos, human_pos, speed, visible, mean, sigma, beliefs,
                           Tracks(*tracks_fields), t, SenseParams(*p_fields),
                           Prediction(*predict_fields))
    sq_sum, count = squared_error_sum(beliefs.mean, beliefs.has, human_pos)
    return surprises, sq_sum, count
