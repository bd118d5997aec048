"""Gaussian math of the beliefs: constant-velocity prediction, fusion, KL divergences.

State per (robot, human) pair: ``x = [px, py, vx, vy]`` in [m, m, m/s, m/s].

Motion model: constant velocity (CV) with white-noise acceleration of spectral
density ``q`` [m^2/s^3]::

    F(dt) = [[I, dt*I], [0, I]]
    Q(dt) = q * [[dt^3/3 * I, dt^2/2 * I], [dt^2/2 * I, dt * I]]

Measurement model: the full state is observed, ``H = I``, with
``R = diag(sp^2, sp^2, sv^2, sv^2)`` for position / velocity standard
deviations ``sp`` [m] and ``sv`` [m/s] (:func:`obs_cov`).

Numerics: updates use the Joseph form written without cancellation,
``P+ = A P A^T + K R K^T`` with ``K = P S^-1`` and ``A = I - K = R S^-1``
(``S = P + R`` inverted through its Cholesky factor), followed by explicit
symmetrization, so covariances stay symmetric positive definite.

All kernels are ``numba.njit(cache=True)``; the pure functions
(:func:`cv_predict`, :func:`gaussian_fuse`, :func:`gaussian_kl`,
:func:`fusion_kl`, and their ``*_batch`` versions over ``k`` candidates, :func:`pos_sigma`) can
be called from other numba code (e.g. the iKnap selector). They expect C-contiguous float64
arrays. The belief *store* (one Gaussian per pair, its kernels) is ``perception.belief``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = [
    "obs_cov",
    "pos_sigma",
    "pos_sigma_of",
    "cv_predict",
    "cv_predict_batch",
    "fusion_kl",
    "fusion_kl_batch",
    "gaussian_fuse",
    "gaussian_fuse_batch",
    "gaussian_kl",
    "gaussian_kl_batch",
]


# ---------------------------------------------------------------------------
# low-level 4x4 helpers (in place, no allocation)
# ---------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def _symmetrize(P: np.ndarray) -> None:
    for i in range(4):
        for j in range(i + 1, 4):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v


@nb.njit(cache=True, inline="always")
def _chol_inv4(S: np.ndarray, L: np.ndarray, Sinv: np.ndarray) -> float:
    """Cholesky ``S = L L^T`` and ``Sinv = S^-1``; returns ``log det S``.

    Raises ValueError if ``S`` is not (numerically) positive definite.
    ``L`` is used as workspace and holds ``L^-1`` on return.
    """
    logdet = 0.0
    for j in range(4):
        s = S[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            raise ValueError("matrix is not positive definite")
        ljj = math.sqrt(s)
        L[j, j] = ljj
        logdet += 2.0 * math.log(ljj)
        for i in range(j + 1, 4):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / ljj
        for i in range(j):
            L[i, j] = 0.0
    # in-place inverse of the lower-triangular factor, column by column
    for j in range(4):
        L[j, j] = 1.0 / L[j, j]
    for j in range(4):
        for i in range(j + 1, 4):
            # M[i, j] = -(sum_{k=j}^{i-1} L[i, k] M[k, j]) / L[i, i]; L[i, k] (k < i) is
            # still the original factor, M[k, j] (k < i) already computed.
            s = 0.0
            for k in range(j, i):
                s += L[i, k] * L[k, j]
            # L[k, j] for k == j holds M[j, j]; for j < k < i holds M[k, j]
            L[i, j] = -s * L[i, i]
    # Sinv = M^T M
    for i in range(4):
        for j in range(i, 4):
            s = 0.0
            for k in range(j, 4):
                s += L[k, i] * L[k, j]
            Sinv[i, j] = s
            Sinv[j, i] = s
    return logdet


@nb.njit(cache=True, inline="always")
def _fuse_into(
    mu_a: np.ndarray, S_a: np.ndarray, mu_b: np.ndarray, S_b: np.ndarray,
    mu_out: np.ndarray, S_out: np.ndarray, W: np.ndarray,
) -> None:
    """Product of N(mu_a, S_a) and N(mu_b, S_b) (Kalman update, H = I, R = S_b).

    ``W`` is a ``float64[6, 4, 4]`` workspace. Outputs may alias inputs.
    """
    S = W[0]
    L = W[1]
    Sinv = W[2]
    K = W[3]
    A = W[4]
    T = W[5]
    for i in range(4):
        for j in range(4):
            S[i, j] = S_a[i, j] + S_b[i, j]
    _chol_inv4(S, L, Sinv)
    # K = S_a Sinv, A = S_b Sinv  (A = I - K without cancellation)
    for i in range(4):
        for j in range(4):
            ka = 0.0
            kb = 0.0
            for k in range(4):
                ka += S_a[i, k] * Sinv[k, j]
                kb += S_b[i, k] * Sinv[k, j]
            K[i, j] = ka
            A[i, j] = kb
    # mean: mu_a + K (mu_b - mu_a); stash innovation in L[0] (L no longer needed)
    nu = L[0]
    for i in range(4):
        nu[i] = mu_b[i] - mu_a[i]
    newmu = L[1]
    for i in range(4):
        s = mu_a[i]
        for k in range(4):
            s += K[i, k] * nu[k]
        newmu[i] = s
    # Joseph: A S_a A^T + K S_b K^T ; T = A S_a, S = K S_b (S no longer needed)
    for i in range(4):
        for j in range(4):
            ta = 0.0
            tb = 0.0
            for k in range(4):
                ta += A[i, k] * S_a[k, j]
                tb += K[i, k] * S_b[k, j]
            T[i, j] = ta
            S[i, j] = tb
    # write outputs (inputs no longer read)
    for i in range(4):
        for j in range(i, 4):
            s = 0.0
            for k in range(4):
                s += T[i, k] * A[j, k] + S[i, k] * K[j, k]
            Sinv[i, j] = s
    for i in range(4):
        mu_out[i] = newmu[i]
        for j in range(i, 4):
            S_out[i, j] = Sinv[i, j]
            S_out[j, i] = Sinv[i, j]


@nb.njit(cache=True, inline="always")
def _cv_predict_inplace(mu: np.ndarray, P: np.ndarray, dt: float, q: float) -> None:
    """In-place CV prediction ``mu <- F mu``, ``P <- F P F^T + Q``."""
    mu[0] += dt * mu[2]
    mu[1] += dt * mu[3]
    for j in range(4):  # rows: F P
        P[0, j] += dt * P[2, j]
        P[1, j] += dt * P[3, j]
    for i in range(4):  # columns: (F P) F^T
        P[i, 0] += dt * P[i, 2]
        P[i, 1] += dt * P[i, 3]
    q3 = q * dt * dt * dt / 3.0
    q2 = q * dt * dt / 2.0
    q1 = q * dt
    P[0, 0] += q3
    P[1, 1] += q3
    P[0, 2] += q2
    P[2, 0] += q2
    P[1, 3] += q2
    P[3, 1] += q2
    P[2, 2] += q1
    P[3, 3] += q1
    _symmetrize(P)


@nb.njit(cache=True, inline="always")
def _pos_lambda_max(P: np.ndarray) -> float:
    a = P[0, 0]
    c = P[1, 1]
    b = 0.5 * (P[0, 1] + P[1, 0])
    h = 0.5 * (a - c)
    return 0.5 * (a + c) + math.sqrt(h * h + b * b)


@nb.njit(cache=True, inline="always")
def _cap_pos_sigma(P: np.ndarray, max_pos_sigma: float) -> None:
    """Scale position rows/cols (congruence D P D, D = diag(s, s, 1, 1)) so that
    sqrt(lambda_max(P_pos)) <= max_pos_sigma. Keeps P SPD and its correlations."""
    lam = _pos_lambda_max(P)
    cap = max_pos_sigma * max_pos_sigma
    if lam > cap:
        s = math.sqrt(cap / lam)
        for i in range(2):
            for j in range(4):
                P[i, j] *= s
                P[j, i] *= s


# ---------------------------------------------------------------------------
# public pure functions
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def cv_predict(
    mean: np.ndarray, cov: np.ndarray, dt: float, q: float
) -> tuple[np.ndarray, np.ndarray]:
    """CV prediction of one Gaussian ``(mean[4], cov[4,4])`` by ``dt`` [s]; returns copies."""
    mu = mean.copy()
    P = cov.copy()
    _cv_predict_inplace(mu, P, dt, q)
    return mu, P


@nb.njit(cache=True)
def cv_predict_batch(
    mean: np.ndarray, cov: np.ndarray, dt: float, q: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cv_predict` over ``mean[k,4]``, ``cov[k,4,4]``; returns copies."""
    mu = mean.copy()
    P = cov.copy()
    for i in range(mu.shape[0]):
        _cv_predict_inplace(mu[i], P[i], dt, q)
    return mu, P


@nb.njit(cache=True)
def gaussian_fuse(
    mu_a: np.ndarray, S_a: np.ndarray, mu_b: np.ndarray, S_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Normalized product N(mu_a, S_a) * N(mu_b, S_b) = Kalman update of a with
    measurement b (H = I, R = S_b). Returns ``(mu[4], S[4,4])``."""
    W = np.empty((6, 4, 4))
    mu = np.empty(4)
    S = np.empty((4, 4))
    _fuse_into(mu_a, S_a, mu_b, S_b, mu, S, W)
    return mu, S


@nb.njit(cache=True)
def gaussian_fuse_batch(
    mu_a: np.ndarray, S_a: np.ndarray, mu_b: np.ndarray, S_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`gaussian_fuse` over ``k`` pairs (``mu[k,4]``, ``S[k,4,4]``)."""
    k = mu_a.shape[0]
    W = np.empty((6, 4, 4))
    mu = np.empty((k, 4))
    S = np.empty((k, 4, 4))
    for i in range(k):
        _fuse_into(mu_a[i], S_a[i], mu_b[i], S_b[i], mu[i], S[i], W)
    return mu, S


@nb.njit(cache=True)
def _kl_into(
    mu0: np.ndarray, S0: np.ndarray, mu1: np.ndarray, S1: np.ndarray, W: np.ndarray
) -> float:
    L1 = W[0]
    S1inv = W[1]
    L0 = W[2]
    S0inv = W[3]
    logdet1 = _chol_inv4(S1, L1, S1inv)
    logdet0 = _chol_inv4(S0, L0, S0inv)
    tr = 0.0
    for i in range(4):
        for j in range(4):
            tr += S1inv[i, j] * S0[j, i]
    maha = 0.0
    for i in range(4):
        di = mu1[i] - mu0[i]
        for j in range(4):
            maha += di * S1inv[i, j] * (mu1[j] - mu0[j])
    kl = 0.5 * (tr + maha - 4.0 + logdet1 - logdet0)
    return kl if kl > 0.0 else 0.0


@nb.njit(cache=True)
def gaussian_kl(mu0: np.ndarray, S0: np.ndarray, mu1: np.ndarray, S1: np.ndarray) -> float:
    """KL(N0 || N1) [nats] for 4-D Gaussians::

        0.5 * (tr(S1^-1 S0) + (mu1-mu0)^T S1^-1 (mu1-mu0) - 4 + ln|S1| - ln|S0|)

    Determinants / inverses via Cholesky. Negative round-off is clamped to 0.
    """
    W = np.empty((4, 4, 4))
    return _kl_into(mu0, S0, mu1, S1, W)


@nb.njit(cache=True)
def gaussian_kl_batch(
    mu0: np.ndarray, S0: np.ndarray, mu1: np.ndarray, S1: np.ndarray
) -> np.ndarray:
    """:func:`gaussian_kl` over ``k`` pairs; returns ``float64[k]``."""
    k = mu0.shape[0]
    W = np.empty((4, 4, 4))
    out = np.empty(k)
    for i in range(k):
        out[i] = _kl_into(mu0[i], S0[i], mu1[i], S1[i], W)
    return out


@nb.njit(cache=True, inline="always")
def _fusion_kl_scalar(
    P: np.ndarray, mu: np.ndarray, z: np.ndarray, sp: float, sv: float
) -> float:
    """KL(posterior || prior) after fusing z ~ N(x, diag(sp^2, sp^2, sv^2, sv^2)).

    Closed form with S = P + R, nu = z - mu, w = S^-1 nu:
        KL = 0.5 * (sum_i r_i (S^-1_ii - w_i^2) - 4 + nu.w + ln|S| - ln|R|)
    (uses tr(P^-1 P+) = tr(S^-1 R), |P+| = |P||R|/|S|, mu+ - mu = P w,
    w^T P w = nu.w - w^T R w). Fully unrolled Cholesky of S.
    """
    rp = sp * sp
    rv = sv * sv
    s00 = P[0, 0] + rp
    s11 = P[1, 1] + rp
    s22 = P[2, 2] + rv
    s33 = P[3, 3] + rv
    s10 = 0.5 * (P[1, 0] + P[0, 1])
    s20 = 0.5 * (P[2, 0] + P[0, 2])
    s30 = 0.5 * (P[3, 0] + P[0, 3])
    s21 = 0.5 * (P[2, 1] + P[1, 2])
    s31 = 0.5 * (P[3, 1] + P[1, 3])
    s32 = 0.5 * (P[3, 2] + P[2, 3])
    # Cholesky (NaN for non-PD input)
    l00 = math.sqrt(s00)
    l10 = s10 / l00
    l20 = s20 / l00
    l30 = s30 / l00
    l11 = math.sqrt(s11 - l10 * l10)
    l21 = (s21 - l20 * l10) / l11
    l31 = (s31 - l30 * l10) / l11
    l22 = math.sqrt(s22 - l20 * l20 - l21 * l21)
    l32 = (s32 - l30 * l20 - l31 * l21) / l22
    l33 = math.sqrt(s33 - l30 * l30 - l31 * l31 - l32 * l32)
    # M = L^-1
    m00 = 1.0 / l00
    m11 = 1.0 / l11
    m22 = 1.0 / l22
    m33 = 1.0 / l33
    m10 = -(l10 * m00) * m11
    m21 = -(l21 * m11) * m22
    m20 = -(l20 * m00 + l21 * m10) * m22
    m32 = -(l32 * m22) * m33
    m31 = -(l31 * m11 + l32 * m21) * m33
    m30 = -(l30 * m00 + l31 * m10 + l32 * m20) * m33
    # innovation
    n0 = z[0] - mu[0]
    n1 = z[1] - mu[1]
    n2 = z[2] - mu[2]
    n3 = z[3] - mu[3]
    y0 = m00 * n0
    y1 = m10 * n0 + m11 * n1
    y2 = m20 * n0 + m21 * n1 + m22 * n2
    y3 = m30 * n0 + m31 * n1 + m32 * n2 + m33 * n3
    w0 = m00 * y0 + m10 * y1 + m20 * y2 + m30 * y3
    w1 = m11 * y1 + m21 * y2 + m31 * y3
    w2 = m22 * y2 + m32 * y3
    w3 = m33 * y3
    nuw = y0 * y0 + y1 * y1 + y2 * y2 + y3 * y3
    d0 = m00 * m00 + m10 * m10 + m20 * m20 + m30 * m30
    d1 = m11 * m11 + m21 * m21 + m31 * m31
    d2 = m22 * m22 + m32 * m32
    d3 = m33 * m33
    tr = rp * (d0 - w0 * w0 + d1 - w1 * w1) + rv * (d2 - w2 * w2 + d3 - w3 * w3)
    # ln|S| - ln|R| with two logs (products of 4 scalars cannot over/underflow here
    # for any physically meaningful sigma)
    logdet_diff = 2.0 * (math.log(l00 * l11 * l22 * l33) - math.log(rp * rv))
    kl = 0.5 * (tr - 4.0 + nuw + logdet_diff)
    return kl if kl > 0.0 else 0.0


# inlined: the selectors call it once per candidate message
@nb.njit(cache=True, inline="always")
def fusion_kl(
    prior_mean: np.ndarray, prior_cov: np.ndarray, obs_mean: np.ndarray, obs_sigma: np.ndarray
) -> float:
    """Single-candidate version of :func:`fusion_kl_batch`."""
    return _fusion_kl_scalar(prior_cov, prior_mean, obs_mean, obs_sigma[0], obs_sigma[1])


@nb.njit(cache=True)
def fusion_kl_batch(
    prior_mean: np.ndarray,
    prior_cov: np.ndarray,
    obs_mean: np.ndarray,
    obs_sigma: np.ndarray,
) -> np.ndarray:
    """Information gain of fusing each candidate observation into its prior.

    Direction: ``KL(posterior || prior)`` [nats], where the posterior is the
    Kalman update (H = I) of ``N(prior_mean[i], prior_cov[i])`` with the
    measurement ``obs_mean[i]`` of covariance
    ``diag(sp^2, sp^2, sv^2, sv^2)``, ``(sp, sv) = obs_sigma[i]``. (The paper's
    "KL divergence between prior and posterior"; this direction's expectation
    over the measurement is the mutual information between state and measurement.)
    Equal to ``gaussian_kl(*gaussian_fuse(prior, obs), prior)`` but computed in
    closed form without forming the posterior. Requires ``sp, sv > 0``; returns
    NaN for non-positive-definite inputs.
    """
    k = prior_mean.shape[0]
    out = np.empty(k)
    for i in range(k):
        out[i] = _fusion_kl_scalar(
            prior_cov[i], prior_mean[i], obs_mean[i], obs_sigma[i, 0], obs_sigma[i, 1]
        )
    return out


# ---------------------------------------------------------------------------
# kernels over all (robot, human) pairs
# ---------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def obs_cov(sp: float, sv: float, R: np.ndarray) -> None:
    """Fill ``R`` [4, 4] with the covariance of an observation of σ_pos ``sp``, σ_vel ``sv``."""
    for i in range(4):
        for j in range(4):
            R[i, j] = 0.0
    R[0, 0] = sp * sp
    R[1, 1] = sp * sp
    R[2, 2] = sv * sv
    R[3, 3] = sv * sv


@nb.njit(cache=True)
def pos_sigma(cov: np.ndarray) -> np.ndarray:
    """Worst-direction position σ [m] of every covariance ``cov`` [n, m, 4, 4] -> [n, m]: the
    square root of the largest eigenvalue of the position block."""
    n = cov.shape[0]
    m = cov.shape[1]
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            out[i, j] = pos_sigma_of(cov[i, j])
    return out


@nb.njit(cache=True, inline="always")
def pos_sigma_of(P: np.ndarray) -> float:
    """Worst-direction position σ [m] of one covariance ``P`` [4, 4] (:func:`pos_sigma`'s
    element)."""
    return math.sqrt(max(_pos_lambda_max(P), 0.0))
