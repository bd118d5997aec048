"""iKnap options beyond the paper: ``latency_aware`` (value at delivery) and ``unseen_only``."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import iknap_policies
from iknap_bench.episode import make_selector
from iknap_env.comm.uplink import Uplink
from iknap_policies import IKnap, IKnapMC
from tests.policies.test_selectors import synthetic_uplink


def _uplink(seed: int, latency: float, **kw: object) -> Uplink:
    up = synthetic_uplink(4, 5, np.random.default_rng(seed), p_fresh=0.7, **kw)
    return dataclasses.replace(up, latency_s=float(latency))


def _cv(L: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """CV transition F and white-noise-acceleration Q over ``L`` seconds (numpy, independent)."""
    F = np.eye(4)
    F[0, 2] = F[1, 3] = L
    Q = np.zeros((4, 4))
    Q[0, 0] = Q[1, 1] = q * L**3 / 3.0
    Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = q * L**2 / 2.0
    Q[2, 2] = Q[3, 3] = q * L
    return F, Q


def _direct(up: Uplink, L: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """κ, τ, θ of every candidate, valued ``L`` s later, computed directly with numpy."""
    F, Q = _cv(L, float(up.process_noise))
    r0 = up.robot_radius + up.human_radius
    times = np.linspace(0.0, up.horizon_s, 40001)
    kap, tau = [], []
    for a, b, h in zip(*up.candidates(), strict=True):
        gap = up.belief_time - up.obs_time[a, h]
        z0 = up.obs_mean[a, h].astype(float).copy()
        z0[:2] += z0[2:] * gap
        sp, sv = up.obs_sigma[a, h]
        R = np.diag([sp**2, sp**2, sv**2, sv**2])
        z, Rz = F @ z0, F @ R @ F.T + Q
        mu, P = F @ up.belief_mean[b, h], F @ up.belief_cov[b, h] @ F.T + Q
        K = P @ np.linalg.inv(P + Rz)
        mu1, P1 = mu + K @ (z - mu), (np.eye(4) - K) @ P
        Pinv = np.linalg.inv(P)
        d = mu - mu1
        kl = 0.5 * (np.trace(Pinv @ P1) + d @ Pinv @ d - 4.0
                    + np.linalg.slogdet(P)[1] - np.linalg.slogdet(P1)[1])
        kap.append(max(kl, 0.0))
        # receiver on its straight path at v_max, at L + t; worker on z's CV line at t
        start, goal = up.path_points[b, 0], up.path_points[b, 1]
        length = up.path_arc[b, 1]
        # sampled every dt = 0.1 s from L on and linear in between (the selector's convention)
        grid = np.linspace(0.0, up.horizon_s, round(up.horizon_s / 0.1) + 1)
        s = np.interp(times, grid, np.minimum(up.v_max * (L + grid), length))
        robot = start + (s / length)[:, None] * (goal - start)
        worker = z[:2] + times[:, None] * z[2:]
        dmin = np.hypot(*(robot - worker).T).min()
        tau.append(1.0 / max(dmin, r0) ** 2)
    kap_a, tau_a = np.array(kap), np.array(tau)
    return kap_a, tau_a, kap_a / 20.0 + tau_a * r0**2


@pytest.mark.parametrize("cls", [IKnap, IKnapMC])
@pytest.mark.parametrize("seed", range(5))
def test_latency_zero_is_exactly_the_plain_utility(cls: type[IKnap], seed: int) -> None:
    up = _uplink(seed, 0.0, bandwidth=6.0)
    plain, aware = cls(), cls(latency_aware=True)
    u0, u1 = plain.utilities(up), aware.utilities(up)
    for key in ("a", "b", "h", "kappa", "tau", "theta", "cost"):
        assert np.array_equal(u0[key], u1[key]), key
    assert np.array_equal(plain.select(up), aware.select(up))


@pytest.mark.parametrize("latency", [0.3, 1.0, 2.5])
@pytest.mark.parametrize("seed", range(4))
def test_latency_aware_scores_the_propagated_observation(latency: float, seed: int) -> None:
    up = _uplink(seed, latency)
    u = IKnap(latency_aware=True).utilities(up)
    assert u["a"].size > 0
    kap, tau, theta = _direct(up, latency)
    np.testing.assert_allclose(u["kappa"], kap, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(u["tau"], tau, rtol=1e-5)
    np.testing.assert_allclose(u["theta"], theta, rtol=1e-5, atol=1e-9)
    # and it is not the plain utility (which ignores the latency)
    plain = IKnap().utilities(up)
    assert not np.allclose(plain["theta"], u["theta"])
    assert np.array_equal(IKnap().utilities(dataclasses.replace(up, latency_s=0.0))["theta"],
                          plain["theta"])


def test_latency_aware_mc_keeps_one_message_per_pair() -> None:
    up = _uplink(7, 1.0, bandwidth=8.0)
    sel = IKnapMC(latency_aware=True)
    out = sel.select(up)
    assert out.sum(axis=0).max() <= 1
    assert np.array_equal(sel.utilities(up)["theta"],
                          IKnap(latency_aware=True).utilities(up)["theta"])


@pytest.mark.parametrize("cls", [IKnap, IKnapMC])
@pytest.mark.parametrize("seed", range(5))
def test_unseen_only_zeroes_theta_where_the_receiver_sees_the_worker(
        cls: type[IKnap], seed: int) -> None:
    up = _uplink(seed, 0.0, bandwidth=math.inf)
    u0, u1 = cls().utilities(up), cls(unseen_only=True).utilities(up)
    seen = up.fresh[u0["b"], u0["h"]]
    assert seen.any() and (~seen).any()
    assert np.all(u1["theta"][seen] == 0.0)
    assert np.array_equal(u1["theta"][~seen], u0["theta"][~seen])
    for budget in (math.inf, 5.0):
        out = cls(unseen_only=True).select(dataclasses.replace(up, bandwidth=budget))
        a, b, h = np.nonzero(out)
        assert a.size > 0
        assert not up.fresh[b, h].any()


def test_options_through_make_and_policy_strings() -> None:
    sel = iknap_policies.make("iknap", latency_aware=True)
    assert isinstance(sel, IKnap) and sel.latency_aware and not sel.unseen_only
    sel = iknap_policies.make("iknap_mc", latency_aware=True, unseen_only=True)
    assert isinstance(sel, IKnapMC) and sel.latency_aware and sel.unseen_only
    sel = make_selector("iknap:latency_aware=True")
    assert sel.latency_aware is True
    sel = make_selector("iknap:unseen_only=True")
    assert sel.unseen_only is True
    assert IKnap().latency_aware is False and IKnap().unseen_only is False


@pytest.mark.parametrize("key", ["latency_aware", "unseen_only"])
@pytest.mark.parametrize("bad", ["yes", 1, None])
def test_bad_flags_raise_naming_the_field(key: str, bad: object) -> None:
    with pytest.raises(ValueError, match=key) as err:
        IKnap(**{key: bad})
    assert "True or False" in str(err.value) and repr(bad) in str(err.value)
