"""Tests for iknap_env.perception.belief against a plain numpy reference."""

from __future__ import annotations

import numpy as np
import pytest

from iknap_env.perception.belief import (
    Beliefs,
    cv_predict,
    cv_predict_batch,
    fusion_kl,
    fusion_kl_batch,
    gaussian_fuse,
    gaussian_fuse_batch,
    gaussian_kl,
    gaussian_kl_batch,
)

RTOL = 1e-9

# ---------------------------------------------------------------------------
# textbook reference implementation (np.linalg.inv)
# ---------------------------------------------------------------------------


def ref_F(dt: float) -> np.ndarray:
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    return F


def ref_Q(dt: float, q: float) -> np.ndarray:
    I2 = np.eye(2)
    return q * np.block([[dt**3 / 3 * I2, dt**2 / 2 * I2], [dt**2 / 2 * I2, dt * I2]])


def ref_predict(mu: np.ndarray, P: np.ndarray, dt: float, q: float) -> tuple[np.ndarray, ...]:
    F = ref_F(dt)
    return F @ mu, F @ P @ F.T + ref_Q(dt, q)


def ref_R(sp: float, sv: float) -> np.ndarray:
    return np.diag([sp**2, sp**2, sv**2, sv**2])


def ref_update(
    mu: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, ...]:
    K = P @ np.linalg.inv(P + R)  # H = I
    IK = np.eye(4) - K
    return mu + K @ (z - mu), IK @ P @ IK.T + K @ R @ K.T


def ref_kl(mu0: np.ndarray, S0: np.ndarray, mu1: np.ndarray, S1: np.ndarray) -> float:
    S1i = np.linalg.inv(S1)
    d = mu1 - mu0
    return 0.5 * (
        np.trace(S1i @ S0) + d @ S1i @ d - 4 + np.log(np.linalg.det(S1) / np.linalg.det(S0))
    )


def rand_spd(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    A = rng.normal(size=(4, 4))
    return scale * (A @ A.T + 0.3 * np.eye(4))


def is_spd(P: np.ndarray) -> bool:
    return bool(np.array_equal(P, P.swapaxes(-1, -2)) and np.all(np.linalg.eigvalsh(P) > 0))


# ---------------------------------------------------------------------------
# pure functions
# ---------------------------------------------------------------------------


def test_cv_predict_matches_reference() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        mu, P = rng.normal(size=4), rand_spd(rng)
        dt, q = rng.uniform(0.01, 2.0), rng.uniform(0.0, 3.0)
        m1, P1 = cv_predict(mu, P, dt, q)
        m2, P2 = ref_predict(mu, P, dt, q)
        np.testing.assert_allclose(m1, m2, rtol=RTOL)
        np.testing.assert_allclose(P1, P2, rtol=RTOL, atol=1e-12)
    # inputs untouched; batch equals loop
    mus, Ps = rng.normal(size=(7, 4)), np.stack([rand_spd(rng) for _ in range(7)])
    mus0, Ps0 = mus.copy(), Ps.copy()
    bm, bP = cv_predict_batch(mus, Ps, 0.3, 0.7)
    np.testing.assert_array_equal(mus, mus0)
    np.testing.assert_array_equal(Ps, Ps0)
    for i in range(7):
        m, P = ref_predict(mus[i], Ps[i], 0.3, 0.7)
        np.testing.assert_allclose(bm[i], m, rtol=RTOL)
        np.testing.assert_allclose(bP[i], P, rtol=RTOL, atol=1e-12)


def test_gaussian_fuse_matches_reference() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        ma, Sa, mb, Sb = rng.normal(size=4), rand_spd(rng), rng.normal(size=4), rand_spd(rng)
        m1, S1 = gaussian_fuse(ma, Sa, mb, Sb)
        m2, S2 = ref_update(ma, Sa, mb, Sb)
        np.testing.assert_allclose(m1, m2, rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(S1, S2, rtol=RTOL, atol=1e-12)
        # information form cross-check
        np.testing.assert_allclose(
            S1, np.linalg.inv(np.linalg.inv(Sa) + np.linalg.inv(Sb)), rtol=1e-8
        )
        assert is_spd(S1)
    ma, mb = rng.normal(size=(5, 4)), rng.normal(size=(5, 4))
    Sa = np.stack([rand_spd(rng) for _ in range(5)])
    Sb = np.stack([rand_spd(rng) for _ in range(5)])
    bm, bS = gaussian_fuse_batch(ma, Sa, mb, Sb)
    for i in range(5):
        m, S = ref_update(ma[i], Sa[i], mb[i], Sb[i])
        np.testing.assert_allclose(bm[i], m, rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(bS[i], S, rtol=RTOL, atol=1e-12)


def test_gaussian_fuse_rejects_non_pd() -> None:
    with pytest.raises(ValueError):
        gaussian_fuse(np.zeros(4), -np.eye(4), np.zeros(4), -np.eye(4))


def test_gaussian_kl() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        m0, S0, m1, S1 = rng.normal(size=4), rand_spd(rng), rng.normal(size=4), rand_spd(rng)
        kl = gaussian_kl(m0, S0, m1, S1)
        assert kl == pytest.approx(ref_kl(m0, S0, m1, S1), rel=1e-9)
        assert kl > 0
        assert gaussian_kl(m0, S0, m0, S0) == pytest.approx(0.0, abs=1e-12)
        assert gaussian_kl(m0, S0, m0 + 1e-3, S0) > 0
        assert gaussian_kl(m0, S0, m0, 1.01 * S0) > 0
    # known value: KL(N(0, I) || N(0, 2I)) = 0.5 * 4 * (1/2 - 1 + ln 2)
    assert gaussian_kl(np.zeros(4), np.eye(4), np.zeros(4), 2 * np.eye(4)) == pytest.approx(
        2.0 * (0.5 - 1.0 + np.log(2.0)), rel=1e-12
    )
    m0, m1 = rng.normal(size=(6, 4)), rng.normal(size=(6, 4))
    S0 = np.stack([rand_spd(rng) for _ in range(6)])
    S1 = np.stack([rand_spd(rng) for _ in range(6)])
    np.testing.assert_allclose(
        gaussian_kl_batch(m0, S0, m1, S1),
        [ref_kl(m0[i], S0[i], m1[i], S1[i]) for i in range(6)],
        rtol=1e-9,
    )


@pytest.mark.parametrize("prior_scale", [0.01, 1.0, 100.0])
def test_fusion_kl_batch_matches_fuse_then_kl(prior_scale: float) -> None:
    rng = np.random.default_rng(3)
    k = 200
    pm = rng.normal(size=(k, 4)) * 3
    pc = np.stack([rand_spd(rng, prior_scale) for _ in range(k)])
    om = pm + rng.normal(size=(k, 4))
    osg = rng.uniform(0.05, 2.0, size=(k, 2))
    got = fusion_kl_batch(pm, pc, om, osg)
    exp = np.empty(k)
    for i in range(k):
        R = ref_R(*osg[i])
        post_m, post_S = gaussian_fuse(pm[i], pc[i], om[i], R)
        exp[i] = gaussian_kl(post_m, post_S, pm[i], pc[i])
        assert fusion_kl(pm[i], pc[i], om[i], osg[i]) == pytest.approx(got[i], rel=1e-12)
    np.testing.assert_allclose(got, exp, rtol=1e-7, atol=1e-10)
    assert np.all(got > 0)


def test_fusion_kl_direction_and_monotonicity() -> None:
    # KL(post || prior), not KL(prior || post): check on a case where they differ
    pm, pc = np.zeros(4), np.eye(4)
    z, s = np.ones(4), np.array([0.5, 0.5])
    post_m, post_S = gaussian_fuse(pm, pc, z, ref_R(*s))
    kl = fusion_kl_batch(pm[None], pc[None], z[None], s[None])[0]
    assert kl == pytest.approx(ref_kl(post_m, post_S, pm, pc), rel=1e-9)
    assert kl != pytest.approx(ref_kl(pm, pc, post_m, post_S), rel=1e-3)
    # more precise observation of the same value -> more information
    kls = [
        fusion_kl_batch(pm[None], pc[None], pm[None], np.array([[sg, sg]]))[0]
        for sg in (0.1, 0.5, 2.0, 10.0)
    ]
    assert all(a > b for a, b in zip(kls, kls[1:], strict=False))


# ---------------------------------------------------------------------------
# Beliefs container
# ---------------------------------------------------------------------------


def test_beliefs_init_and_reset() -> None:
    b = Beliefs(3, 4, prior_pos_sigma=20.0, prior_vel_sigma=1.5)
    assert b.mean.shape == (3, 4, 4) and b.cov.shape == (3, 4, 4, 4)
    assert not b.has.any() and np.all(np.isneginf(b.t_update))
    np.testing.assert_allclose(b.pos_sigma(), 20.0)
    b.update(np.ones((3, 4, 4)), np.full((3, 4, 2), 0.1), np.ones((3, 4), bool), 1.0)
    assert b.has.all()
    b.reset()
    assert not b.has.any() and np.all(b.mean == 0) and np.all(np.isneginf(b.t_update))
    np.testing.assert_allclose(b.cov[1, 2], np.diag([400.0, 400.0, 2.25, 2.25]))


def test_beliefs_predict_update_match_reference() -> None:
    rng = np.random.default_rng(4)
    n, m, q = 3, 5, 0.8
    b = Beliefs(n, m, q=q, max_pos_sigma=1e6)
    ref_m = b.mean.copy()
    ref_P = b.cov.copy()
    ref_has = np.zeros((n, m), bool)
    t = 0.0
    for step in range(30):
        dt = rng.uniform(0.05, 0.5)
        t += dt
        b.predict(dt)
        for i in range(n):
            for j in range(m):
                if ref_has[i, j]:
                    ref_m[i, j], ref_P[i, j] = ref_predict(ref_m[i, j], ref_P[i, j], dt, q)
        z = rng.normal(size=(n, m, 4)) * 5
        s = rng.uniform(0.05, 1.0, size=(n, m, 2))
        mask = rng.random((n, m)) < 0.5
        b.update(z, s, mask, t)
        for i, j in zip(*np.nonzero(mask), strict=True):
            R = ref_R(*s[i, j])
            ref_m[i, j], ref_P[i, j] = ref_update(ref_m[i, j], ref_P[i, j], z[i, j], R)
        ref_has |= mask
        np.testing.assert_allclose(b.mean, ref_m, rtol=RTOL, atol=1e-9, err_msg=f"step {step}")
        np.testing.assert_allclose(b.cov, ref_P, rtol=RTOL, atol=1e-9, err_msg=f"step {step}")
        np.testing.assert_array_equal(b.has, ref_has)
        assert np.all(b.t_update[mask] == t)


def test_covariance_stays_spd_over_1000_steps() -> None:
    rng = np.random.default_rng(5)
    b = Beliefs(2, 3, q=2.0, max_pos_sigma=30.0)
    for _ in range(1000):
        b.predict(rng.uniform(0.0, 1.0))
        sig = np.exp(rng.uniform(np.log(1e-3), np.log(10.0), size=(2, 3, 2)))
        b.update(rng.normal(size=(2, 3, 4)) * 10, sig, rng.random((2, 3)) < 0.3, 0.0)
        assert is_spd(b.cov)
        # the cap applies to predicted beliefs (has=False entries keep the 50 m prior)
        assert np.all(b.pos_sigma()[b.has] <= 30.0 * (1 + 1e-12))
        assert np.all(np.isfinite(b.mean))


def test_predict_caps_pos_sigma_and_skips_unknown() -> None:
    b = Beliefs(1, 2, q=1.0, max_pos_sigma=5.0)
    b.update(np.zeros((1, 2, 4)), np.full((1, 2, 2), 0.1), np.array([[True, False]]), 0.0)
    prior = b.cov[0, 1].copy()
    for _ in range(100):
        b.predict(1.0)
    ps = b.pos_sigma()
    assert ps[0, 0] == pytest.approx(5.0, rel=1e-12)
    np.testing.assert_array_equal(b.cov[0, 1], prior)  # has=False untouched
    assert is_spd(b.cov[0, 0])
    with pytest.raises(ValueError):
        b.predict(-0.1)


def test_pos_sigma_is_sqrt_max_eigenvalue() -> None:
    rng = np.random.default_rng(6)
    b = Beliefs(2, 2)
    for i in range(2):
        for j in range(2):
            b.cov[i, j] = rand_spd(rng)
    exp = np.sqrt(np.linalg.eigvalsh(b.cov[..., :2, :2])[..., -1])
    np.testing.assert_allclose(b.pos_sigma(), exp, rtol=1e-12)


def test_first_update_is_essentially_observation() -> None:
    b = Beliefs(1, 1)
    z = np.array([[[3.0, -4.0, 0.5, 0.2]]])
    b.update(z, np.array([[[0.05, 0.1]]]), np.ones((1, 1), bool), 2.5)
    # within 0.3 % (the 2 m/s velocity prior pulls vx, vy by (0.1/2)^2)
    np.testing.assert_allclose(b.mean[0, 0], z[0, 0], rtol=3e-3, atol=1e-5)
    np.testing.assert_allclose(np.sqrt(np.diag(b.cov[0, 0])), [0.05, 0.05, 0.1, 0.1], rtol=3e-3)
    assert b.has[0, 0] and b.t_update[0, 0] == 2.5
    # and exactly equals fusing with the broad prior
    m, P = ref_update(np.zeros(4), np.diag([2500.0, 2500, 4, 4]), z[0, 0], ref_R(0.05, 0.1))
    np.testing.assert_allclose(b.mean[0, 0], m, rtol=RTOL)
    np.testing.assert_allclose(b.cov[0, 0], P, rtol=RTOL)


def test_filter_converges_on_cv_target() -> None:
    rng = np.random.default_rng(7)
    dt, sp, sv = 0.1, 0.3, 0.3
    x = np.array([1.0, 2.0, 0.8, -0.5])
    b = Beliefs(1, 1, q=0.01)
    errs = []
    for k in range(400):
        x = ref_F(dt) @ x
        b.predict(dt)
        z = x + rng.normal(size=4) * np.array([sp, sp, sv, sv])
        b.update(z[None, None], np.array([[[sp, sv]]]), np.ones((1, 1), bool), k * dt)
        if k >= 200:
            errs.append(b.mean[0, 0] - x)
    errs = np.array(errs)
    rms = np.sqrt((errs**2).mean(axis=0))
    # filtered error far below the measurement noise, and consistent with the filter's sigma
    assert np.all(rms[:2] < 0.5 * sp)
    assert np.all(rms[2:] < 0.5 * sv)
    filt_sd = np.sqrt(np.diag(b.cov[0, 0]))
    assert np.all(rms < 3 * filt_sd)


def test_fuse_delayed_zero_latency_equals_update() -> None:
    rng = np.random.default_rng(8)
    n, m = 3, 4
    a = Beliefs(n, m)
    c = Beliefs(n, m)
    z0 = rng.normal(size=(n, m, 4))
    s0 = rng.uniform(0.1, 1.0, size=(n, m, 2))
    for bb in (a, c):
        bb.update(z0, s0, np.ones((n, m), bool), 0.0)
        bb.predict(0.5)
    z = rng.normal(size=(n, m, 4))
    s = rng.uniform(0.1, 1.0, size=(n, m, 2))
    mask = np.zeros((n, m), bool)
    mask[0, 1] = mask[2, 3] = mask[1, 0] = True
    a.update(z, s, mask, 0.5)
    r, sub = np.nonzero(mask)
    c.fuse_delayed(r, sub, z[r, sub], s[r, sub], np.full(len(r), 0.5), 0.5)
    np.testing.assert_allclose(c.mean, a.mean, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(c.cov, a.cov, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(c.t_update, a.t_update)


def test_fuse_delayed_propagates_observation() -> None:
    lat = 0.4
    z = np.array([1.0, 2.0, 1.5, -0.5])
    s = np.array([0.01, 0.01])
    # tiny process noise: receiver without a belief ends up at the propagated mean
    b0 = Beliefs(1, 1, q=1e-9)
    b0.fuse_delayed(np.array([0]), np.array([0]), z[None], s[None], np.array([3.0]), 3.0 + lat)
    np.testing.assert_allclose(b0.mean[0, 0, :2], z[:2] + z[2:] * lat, atol=1e-4)
    np.testing.assert_allclose(b0.mean[0, 0, 2:], z[2:], atol=1e-4)

    q = 0.5
    b = Beliefs(2, 2, q=q)
    b.fuse_delayed(np.array([1]), np.array([0]), z[None], s[None], np.array([3.0]), 3.0 + lat)
    assert b.has.tolist() == [[False, False], [True, False]]
    assert b.t_update[1, 0] == 3.0
    # exact: prior fused with N(F z, F R F^T + Q)
    zp, Rp = ref_predict(z, ref_R(*s), lat, q)
    m, P = ref_update(np.zeros(4), np.diag([2500.0, 2500, 4, 4]), zp, Rp)
    np.testing.assert_allclose(b.mean[1, 0], m, rtol=RTOL)
    np.testing.assert_allclose(b.cov[1, 0], P, rtol=RTOL, atol=1e-14)
    # the latency inflates the uncertainty relative to a fresh observation
    assert np.all(np.diag(b.cov[1, 0]) > s.repeat(2) ** 2)


def test_fuse_delayed_duplicates_sequential_and_validation() -> None:
    rng = np.random.default_rng(9)
    b = Beliefs(2, 2, q=0.3)
    z = rng.normal(size=(2, 4))
    s = np.array([[0.2, 0.3], [0.4, 0.1]])
    b.fuse_delayed(np.array([0, 0]), np.array([1, 1]), z, s, np.array([1.0, 0.5]), 1.2)
    m, P = np.zeros(4), np.diag([2500.0, 2500, 4, 4])
    for c, to in enumerate((1.0, 0.5)):
        zp, Rp = ref_predict(z[c], ref_R(*s[c]), 1.2 - to, 0.3)
        m, P = ref_update(m, P, zp, Rp)
    np.testing.assert_allclose(b.mean[0, 1], m, rtol=RTOL)
    np.testing.assert_allclose(b.cov[0, 1], P, rtol=RTOL, atol=1e-14)
    assert b.t_update[0, 1] == 1.0  # newest information time
    with pytest.raises(ValueError):
        b.fuse_delayed(np.array([0]), np.array([0]), z[:1], s[:1], np.array([2.0]), 1.0)
    with pytest.raises(ValueError):
        b.fuse_delayed(np.array([2]), np.array([0]), z[:1], s[:1], np.array([0.0]), 1.0)
    b.fuse_delayed(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 4)), np.zeros((0, 2)),
                   np.zeros(0), 1.0)


def test_update_validation() -> None:
    b = Beliefs(2, 2)
    with pytest.raises(ValueError):
        b.update(np.zeros((2, 3, 4)), np.ones((2, 2, 2)), np.ones((2, 2), bool), 0.0)
    with pytest.raises(ValueError):
        b.update(np.zeros((2, 2, 4)), np.zeros((2, 2, 2)), np.ones((2, 2), bool), 0.0)
    # zero sigma where unmasked is fine
    b.update(np.zeros((2, 2, 4)), np.zeros((2, 2, 2)), np.zeros((2, 2), bool), 0.0)
    assert not b.has.any()
