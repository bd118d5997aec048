"""OCBC (reconstructed): budget, broadcast shape, value function, optimizer quality, seeding."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iknap_policies import OCBC
from tests.policies.test_selectors import synthetic_uplink


def _exhaustive(prob, budget: float) -> float:
    best = 0.0  # the empty set is always feasible
    for mask in itertools.product((False, True), repeat=prob.size):
        sel = np.array(mask, dtype=bool)
        if prob.cost[sel].sum() <= budget:
            best = max(best, prob.value(sel))
    return best


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 7), m=st.integers(1, 7), budget=st.floats(0.0, 60.0),
       seed=st.integers(0, 2**32 - 1))
def test_respects_budget_and_broadcasts(n: int, m: int, budget: float, seed: int) -> None:
    up = synthetic_uplink(n, m, np.random.default_rng(seed), bandwidth=budget)
    sel = OCBC(seed=seed, iterations=100).select(up)
    assert float((sel * up.costs[:, :, None]).sum()) <= budget + 1e-9
    per = sel.sum(axis=1)  # receivers per (a, h): none or all others
    assert set(np.unique(per)) <= {0, n - 1}
    assert not (per.astype(bool) & ~up.fresh).any()


def test_finds_the_exhaustive_optimum() -> None:
    hits = trials = 0
    misses = []
    for seed in range(100):
        rng = np.random.default_rng(seed)
        up = synthetic_uplink(4, 5, rng, p_fresh=0.45, p_has=0.4,
                              bandwidth=float(rng.uniform(8.0, 20.0)))
        oc = OCBC(seed=seed)
        prob = oc.problem(up)
        if not 2 <= prob.size <= 10:
            continue
        best = _exhaustive(prob, up.bandwidth)
        chosen, _, _ = oc.optimize(prob)
        assert prob.cost[chosen].sum() <= up.bandwidth
        got = prob.value(chosen) if chosen.any() else 0.0
        trials += 1
        if got >= best - 1e-9:
            hits += 1
        else:
            misses.append((seed, best, got))
    assert trials >= 50
    assert hits >= 0.9 * trials, f"{hits}/{trials}; misses {misses}"


def _one_pair(human_xy: tuple[float, float], receiver_has: bool, at_goal=(False, False),
              bandwidth: float = 10.0):
    """Robot 0 sees human 0; robot 1 drives along +x from the origin."""
    up = synthetic_uplink(2, 1, np.random.default_rng(0), bandwidth=bandwidth)
    pos = np.array([[5.0, 5.0], [0.0, 0.0]])
    goal = np.array([[5.0, 15.0], [20.0, 0.0]])
    z = np.array([[[human_xy[0], human_xy[1], 0.0, 0.0]], [[0.0, 0.0, 0.0, 0.0]]])
    bmean = z.copy()
    bcov = np.zeros((2, 1, 4, 4))
    bcov[0, 0] = np.eye(4) * 0.05**2
    bcov[1, 0] = np.diag([50.0**2, 50.0**2, 2.0**2, 2.0**2])
    if receiver_has:
        bmean[1, 0] = z[0, 0]
        bcov[1, 0] = np.eye(4) * 0.05**2
    return dataclasses.replace(
        up, robot_pos=pos, goal=goal, path_points=np.stack([pos, goal], 1),
        path_arc=np.array([[0.0, 10.0], [0.0, 20.0]]), fresh=np.array([[True], [False]]),
        obs_mean=z, obs_sigma=np.full((2, 1, 2), 0.05) * np.array([[[1.0]], [[0.0]]]),
        obs_time=np.array([[1.0], [-np.inf]]), belief_mean=bmean, belief_cov=bcov,
        belief_has=np.array([[True], [receiver_has]]), at_goal=np.array(at_goal),
        costs=np.array([[0.0, 1.0], [1.0, 0.0]]))


def test_value_is_relevance_of_news() -> None:
    oc = OCBC(seed=0)
    on_path = oc.problem(_one_pair((3.0, 0.0), receiver_has=False))
    assert on_path.size == 1
    v_on = on_path.value(np.array([True]))
    assert v_on > 0.5  # seconds of missed conflict time removed (weighted)
    far = oc.problem(_one_pair((3.0, 9.0), receiver_has=False)).value(np.array([True]))
    assert far == pytest.approx(0.0, abs=1e-12)
    known = oc.problem(_one_pair((3.0, 0.0), receiver_has=True)).value(np.array([True]))
    assert known < 0.1 * v_on
    done = oc.problem(_one_pair((3.0, 0.0), False, at_goal=(False, True)))
    assert done.value(np.array([True])) == 0.0
    assert not oc.select(_one_pair((3.0, 0.0), False, at_goal=(False, True))).any()
    assert oc.select(_one_pair((3.0, 0.0), receiver_has=False))[0, 1, 0]
    assert not oc.select(_one_pair((3.0, 0.0), False, bandwidth=0.5)).any()  # does not fit


def test_all_observations_of_a_subject_is_its_best_set() -> None:
    """Sending every observation of h gives each receiver the reference: value = E(without),
    the largest any subset of h's items can reach, and >= 0."""
    checked = 0
    for seed in range(30):
        rng = np.random.default_rng(seed)
        up = synthetic_uplink(5, 3, rng, p_fresh=0.7, p_has=0.3, bandwidth=np.inf)
        prob = OCBC(seed=seed).problem(up)
        for h in range(3):
            idx = np.flatnonzero(prob.item_h == h)
            if idx.size < 2:
                continue
            full = np.zeros(prob.size, dtype=bool)
            full[idx] = True
            v_full = prob.value(full)
            assert v_full >= 0.0
            for r in range(1, idx.size):
                for sub in itertools.combinations(idx, r):
                    mask = np.zeros(prob.size, dtype=bool)
                    mask[list(sub)] = True
                    assert prob.value(mask) <= v_full + 1e-9
            checked += 1
    assert checked >= 20


def test_seeded_determinism() -> None:
    up = synthetic_uplink(6, 6, np.random.default_rng(3), bandwidth=25.0)
    a, b, c = OCBC(), OCBC(), OCBC()
    a.reset(11)
    b.reset(11)
    c.reset(12)
    ra = [a.select(up) for _ in range(3)]
    rb = [b.select(up) for _ in range(3)]
    for x, y in zip(ra, rb, strict=True):
        np.testing.assert_array_equal(x, y)
    c.select(up)
    assert a.last_ms > 0.0 and a.last_info["cost"] <= 25.0


def test_rejects_bad_parameters() -> None:
    with pytest.raises(ValueError, match="iterations"):
        OCBC(iterations=0)
    with pytest.raises(ValueError, match="eps0"):
        OCBC(eps0=1.5)
