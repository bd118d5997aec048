"""The belief store: one Gaussian per (robot, human) pair, vectorized over all pairs.

The math (constant-velocity prediction, Joseph-form fusion, KL divergences, the observation
covariance, the worst-direction position σ) is :mod:`iknap_env.perception.gaussian`; this module
keeps the arrays and the kernels that run it over every pair. The public Gaussian functions are
re-exported here as well.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from iknap_env.perception.gaussian import (
    _cap_pos_sigma,
    _cv_predict_inplace,
    _fuse_into,
    cv_predict,
    cv_predict_batch,
    fusion_kl,
    fusion_kl_batch,
    gaussian_fuse,
    gaussian_fuse_batch,
    gaussian_kl,
    gaussian_kl_batch,
    obs_cov,
    pos_sigma,
)

__all__ = [
    "Beliefs",
    "obs_cov",
    "pos_sigma",
    "cv_predict",
    "cv_predict_batch",
    "fusion_kl",
    "fusion_kl_batch",
    "gaussian_fuse",
    "gaussian_fuse_batch",
    "gaussian_kl",
    "gaussian_kl_batch",
]


@nb.njit(cache=True)
def _predict_all(
    mean: np.ndarray, cov: np.ndarray, has: np.ndarray, dt: float, q: float, max_pos_sigma: float
) -> None:
    n, m = has.shape
    for i in range(n):
        for j in range(m):
            if has[i, j]:
                _cv_predict_inplace(mean[i, j], cov[i, j], dt, q)
                _cap_pos_sigma(cov[i, j], max_pos_sigma)


@nb.njit(cache=True)
def _update_all(
    mean: np.ndarray, cov: np.ndarray, has: np.ndarray, t_update: np.ndarray,
    obs_mean: np.ndarray, obs_sigma: np.ndarray, mask: np.ndarray, t: float,
) -> None:
    n, m = has.shape
    W = np.empty((6, 4, 4))
    R = np.empty((4, 4))
    for i in range(n):
        for j in range(m):
            if mask[i, j]:
                obs_cov(obs_sigma[i, j, 0], obs_sigma[i, j, 1], R)
                _fuse_into(mean[i, j], cov[i, j], obs_mean[i, j], R, mean[i, j], cov[i, j], W)
                has[i, j] = True
                t_update[i, j] = t


@nb.njit(cache=True)
def _fuse_delayed_all(
    mean: np.ndarray, cov: np.ndarray, has: np.ndarray, t_update: np.ndarray,
    receivers: np.ndarray, subjects: np.ndarray, obs_mean: np.ndarray, obs_sigma: np.ndarray,
    t_obs: np.ndarray, t_now: float, q: float,
) -> None:
    W = np.empty((6, 4, 4))
    R = np.empty((4, 4))
    z = np.empty(4)
    for k in range(receivers.shape[0]):
        i = receivers[k]
        j = subjects[k]
        obs_cov(obs_sigma[k, 0], obs_sigma[k, 1], R)
        for c in range(4):
            z[c] = obs_mean[k, c]
        tau = t_now - t_obs[k]
        if tau > 0.0:
            _cv_predict_inplace(z, R, tau, q)
        _fuse_into(mean[i, j], cov[i, j], z, R, mean[i, j], cov[i, j], W)
        has[i, j] = True
        if t_obs[k] > t_update[i, j]:
            t_update[i, j] = t_obs[k]


# ---------------------------------------------------------------------------
# container
# ---------------------------------------------------------------------------


class Beliefs:
    """Beliefs of ``n`` robots about ``m`` humans.

    Attributes
    ----------
    mean: ``float64[n, m, 4]`` state means ``[px, py, vx, vy]``.
    cov: ``float64[n, m, 4, 4]`` state covariances.
    has: ``bool[n, m]`` whether the robot has any information about the human.
        Where False, ``mean``/``cov`` hold the broad prior
        ``N(0, diag(ps^2, ps^2, vs^2, vs^2))`` (``ps = prior_pos_sigma`` [m],
        ``vs = prior_vel_sigma`` [m/s]); it is not propagated by :meth:`predict`.
    t_update: ``float64[n, m]`` sim time [s] of the newest information in the
        belief: ``t`` of the last own update, or ``t_obs`` of a received
        (delayed) observation if newer; ``-inf`` if none.

    Parameters
    ----------
    q: process-noise spectral density [m^2/s^3].
    max_pos_sigma: cap [m] on the position sigma (see :meth:`pos_sigma`)
        enforced after each prediction.
    """

    def __init__(
        self,
        n: int,
        m: int,
        q: float = 0.5,
        prior_pos_sigma: float = 50.0,
        prior_vel_sigma: float = 2.0,
        max_pos_sigma: float = 50.0,
    ) -> None:
        if n < 0 or m < 0:
            raise ValueError(f"n and m must be >= 0, got n={n}, m={m}")
        if not q >= 0.0:
            raise ValueError(f"q must be >= 0, got {q!r}")
        if not (prior_pos_sigma > 0.0 and prior_vel_sigma > 0.0 and max_pos_sigma > 0.0):
            raise ValueError("prior_pos_sigma, prior_vel_sigma and max_pos_sigma must be > 0")
        self.n = int(n)
        self.m = int(m)
        self.q = float(q)
        self.prior_pos_sigma = float(prior_pos_sigma)
        self.prior_vel_sigma = float(prior_vel_sigma)
        self.max_pos_sigma = float(max_pos_sigma)
        self.mean = np.zeros((self.n, self.m, 4))
        self.cov = np.zeros((self.n, self.m, 4, 4))
        self.has = np.zeros((self.n, self.m), dtype=np.bool_)
        self.t_update = np.full((self.n, self.m), -np.inf)
        self.reset()

    @property
    def prior_cov(self) -> np.ndarray:
        """The broad prior covariance ``float64[4, 4]``."""
        ps2 = self.prior_pos_sigma**2
        vs2 = self.prior_vel_sigma**2
        return np.diag([ps2, ps2, vs2, vs2])

    def reset(self) -> None:
        """Forget everything: prior everywhere, ``has = False``, ``t_update = -inf``."""
        self.mean[...] = 0.0
        self.cov[...] = self.prior_cov
        self.has[...] = False
        self.t_update[...] = -np.inf

    def predict(self, dt: float) -> None:
        """CV-predict every belief with ``has`` by ``dt >= 0`` [s] (in place)."""
        if not dt >= 0.0:
            raise ValueError(f"dt must be >= 0, got {dt!r}")
        if dt == 0.0:
            return
        _predict_all(self.mean, self.cov, self.has, float(dt), self.q, self.max_pos_sigma)

    def update(
        self, obs_mean: np.ndarray, obs_sigma: np.ndarray, mask: np.ndarray, t: float
    ) -> None:
        """Kalman update (H = I) with own observations where ``mask`` is True.

        ``obs_mean[n, m, 4]``, ``obs_sigma[n, m, 2] = (sp, sv)`` (must be > 0
        where masked), ``mask[n, m]``, ``t`` [s]. Where ``has`` was False the
        observation is fused with the broad prior (so the result is essentially
        the observation). Sets ``has`` and ``t_update = t`` on masked pairs.
        """
        om = np.ascontiguousarray(obs_mean, dtype=np.float64)
        os_ = np.ascontiguousarray(obs_sigma, dtype=np.float64)
        mk = np.ascontiguousarray(mask, dtype=np.bool_)
        if om.shape != (self.n, self.m, 4):
            raise ValueError(f"obs_mean shape {om.shape} != {(self.n, self.m, 4)}")
        if os_.shape != (self.n, self.m, 2):
            raise ValueError(f"obs_sigma shape {os_.shape} != {(self.n, self.m, 2)}")
        if mk.shape != (self.n, self.m):
            raise ValueError(f"mask shape {mk.shape} != {(self.n, self.m)}")
        if np.any(os_[mk] <= 0.0):
            raise ValueError("obs_sigma must be > 0 where mask is True")
        _update_all(self.mean, self.cov, self.has, self.t_update, om, os_, mk, float(t))

    def fuse_delayed(
        self,
        receivers: np.ndarray,
        subjects: np.ndarray,
        obs_mean: np.ndarray,
        obs_sigma: np.ndarray,
        t_obs: np.ndarray,
        t_now: float,
    ) -> None:
        """Fuse ``k`` observations taken at ``t_obs[k]`` and delivered at ``t_now``.

        Message ``c`` is robot ``receivers[c]``'s new information about human
        ``subjects[c]``: measurement ``obs_mean[c]`` with sigmas ``obs_sigma[c]``.
        The observation Gaussian ``N(z, R)`` is propagated by the CV model over
        the latency ``tau = t_now - t_obs`` -- mean ``F(tau) z`` (position
        ``+ v * tau``), covariance ``F R F^T + Q(tau)`` (i.e. ``R + Q(tau)`` plus
        the position spread induced by velocity uncertainty over ``tau``) -- and
        then Kalman-fused into the receiver's belief, which is assumed to be
        already predicted to ``t_now``.

        Approximation: the propagated observation is treated as independent of
        the receiver's belief. That ignores that the receiver's prediction and
        the propagated message share the same process noise over ``tau`` (and
        any information the receiver already has from the same source), so
        repeated/overlapping messages make the belief over-confident.

        Duplicated ``(receiver, subject)`` pairs are fused sequentially in the
        given order. Sets ``has`` and ``t_update = max(t_update, t_obs)``.
        """
        rcv = np.ascontiguousarray(receivers, dtype=np.int64).reshape(-1)
        sub = np.ascontiguousarray(subjects, dtype=np.int64).reshape(-1)
        k = rcv.shape[0]
        om = np.ascontiguousarray(obs_mean, dtype=np.float64).reshape(k, 4)
        os_ = np.ascontiguousarray(obs_sigma, dtype=np.float64).reshape(k, 2)
        to = np.ascontiguousarray(t_obs, dtype=np.float64).reshape(-1)
        if sub.shape[0] != k or to.shape[0] != k:
            raise ValueError("receivers, subjects, obs_mean, obs_sigma, t_obs lengths differ")
        if k == 0:
            return
        if rcv.min() < 0 or rcv.max() >= self.n or sub.min() < 0 or sub.max() >= self.m:
            raise ValueError("receiver or subject index out of range")
        if np.any(os_ <= 0.0):
            raise ValueError("obs_sigma must be > 0")
        if np.any(to > t_now):
            raise ValueError("t_obs must be <= t_now")
        _fuse_delayed_all(
            self.mean, self.cov, self.has, self.t_update, rcv, sub, om, os_, to, float(t_now),
            self.q,
        )

    def pos_sigma(self) -> np.ndarray:
        """``float64[n, m]``: sqrt of the *largest eigenvalue* of the 2x2 position
        covariance [m] (worst-direction position standard deviation)."""
        return pos_sigma(self.cov)
