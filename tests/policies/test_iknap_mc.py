"""iknap_mc (one message per receiver-worker, exact MCKP) and greedy_ratio (1/2-approx.)."""

from __future__ import annotations

import numpy as np
import pytest

import iknap_policies
from iknap_env.config import EnvConfig
from iknap_env.simulation import Simulation
from iknap_policies import GreedyRatio, IKnap, IKnapMC
from tests.policies.test_knapsack import brute_force, exact_cost_le
from tests.policies.test_selectors import synthetic_uplink


def _value(sel: np.ndarray, u: dict[str, np.ndarray]) -> tuple[float, np.ndarray]:
    chosen = sel[u["a"], u["b"], u["h"]]
    return float(u["theta"][chosen].sum()), chosen


def test_registered() -> None:
    assert isinstance(iknap_policies.make("iknap_mc"), IKnapMC)
    assert isinstance(iknap_policies.make("greedy_ratio"), GreedyRatio)
    assert iknap_policies.make("iknap_mc", p1=0.5).p1 == 0.5
    with pytest.raises(ValueError, match="p1"):
        iknap_policies.make("iknap_mc", p1=-1.0)


@pytest.mark.parametrize("seed", range(16))
def test_iknap_mc_equals_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    up = synthetic_uplink(3, 2, rng, p_fresh=0.8, bandwidth=float(rng.uniform(2.0, 8.0)))
    sel_mc = IKnapMC().select(up)
    u = IKnap().utilities(up)
    if not 2 <= u["theta"].size <= 13:
        pytest.skip("instance size outside the brute-force range")
    groups = u["b"] * up.m + u["h"]
    got, chosen = _value(sel_mc, u)
    assert not (sel_mc & ~(up.fresh[:, None, :] & ~np.eye(3, dtype=bool)[:, :, None])).any()
    assert exact_cost_le(u["cost"][chosen], up.bandwidth)
    assert sel_mc.sum(axis=0).max() <= 1  # one sender per (receiver, worker)
    assert got == pytest.approx(brute_force(u["theta"], u["cost"], up.bandwidth, groups),
                                rel=1e-12, abs=1e-12)
    # never better than the unconstrained iKnap, which is exact for the 0/1 problem
    got01, _ = _value(IKnap().select(up), u)
    assert got <= got01 + 1e-12


@pytest.mark.parametrize("seed", range(12))
def test_greedy_ratio_is_at_least_half_the_optimum(seed: int) -> None:
    rng = np.random.default_rng(50 + seed)
    up = synthetic_uplink(3, 2, rng, p_fresh=0.8, bandwidth=float(rng.uniform(1.0, 6.0)))
    u = IKnap().utilities(up)
    if not 1 <= u["theta"].size <= 14:
        pytest.skip("instance size outside the brute-force range")
    got, chosen = _value(GreedyRatio().select(up), u)
    assert exact_cost_le(u["cost"][chosen], up.bandwidth)
    opt = brute_force(u["theta"], u["cost"], up.bandwidth)
    assert 0.5 * opt - 1e-12 <= got <= opt + 1e-12


def test_unlimited_budget_one_sender_per_pair() -> None:
    up = synthetic_uplink(6, 5, np.random.default_rng(2), p_fresh=0.9, bandwidth=np.inf)
    sel = IKnapMC().select(up)
    assert sel.sum(axis=0).max() <= 1
    u = IKnap().utilities(up)
    theta = np.zeros((6, 6, 5))
    theta[u["a"], u["b"], u["h"]] = u["theta"]
    best = theta.max(axis=0)
    # every (b, h) with a useful candidate gets its most valuable sender
    np.testing.assert_array_equal(sel.any(axis=0), best > 0)
    np.testing.assert_allclose((theta * sel).sum(axis=0), best)


@pytest.mark.parametrize("n", [4, 10])
def test_env_episodes_never_repeat_news(n: int) -> None:
    """On real cycles: budget kept, never two messages to one receiver about one worker."""
    cfg = EnvConfig().replace(n_robots=n, n_humans=n, max_time_s=30.0, bandwidth=12.0)
    sim = Simulation(cfg)
    sim.reset(np.random.default_rng(n))
    mc, ik = IKnapMC(), IKnap()
    for _ in range(40):
        if sim.done:
            break
        up = sim.uplink
        sel = mc.select(up)
        assert sel.sum(axis=0).max() <= 1
        cost = (sel * up.costs[:, :, None]).sum()
        assert cost <= up.bandwidth
        ik.select(up)  # the 0/1 optimum bounds the multiple-choice one
        assert mc.last_info["value"] <= ik.last_info["value"] + 1e-9
        sim.cycle(sel)
    assert sim.stats.budget_violations == 0
