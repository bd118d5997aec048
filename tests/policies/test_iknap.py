"""iKnap: utility terms, budget, exactness against brute force, exact pruning."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iknap_policies import IKnap
from iknap_policies.iknap import prune_dominated
from iknap_policies.knapsack import solve
from tests.policies.test_knapsack import brute_force
from tests.policies.test_selectors import synthetic_uplink


def _best_subset(values: np.ndarray, costs: np.ndarray, budget: float) -> float:
    best = 0.0
    n = values.size
    for mask in itertools.product((False, True), repeat=n):
        sel = np.array(mask, dtype=bool)
        if costs[sel].sum() <= budget:
            best = max(best, float(values[sel].sum()))
    return best


def _selected_cost(sel: np.ndarray, up) -> float:
    return float((sel * up.costs[:, :, None]).sum())


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 8), m=st.integers(1, 8), budget=st.floats(0.0, 40.0),
       seed=st.integers(0, 2**32 - 1))
def test_never_exceeds_budget_and_only_candidates(n: int, m: int, budget: float,
                                                  seed: int) -> None:
    up = synthetic_uplink(n, m, np.random.default_rng(seed), bandwidth=budget)
    sel = IKnap().select(up)
    assert _selected_cost(sel, up) <= budget
    cand = up.fresh[:, None, :] & ~np.eye(n, dtype=bool)[:, :, None]
    assert not (sel & ~cand).any()


@pytest.mark.parametrize("seed", range(12))
def test_value_equals_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    up = synthetic_uplink(3, 3, rng, p_fresh=0.6, bandwidth=float(rng.uniform(3.0, 8.0)))
    ik = IKnap()
    u = ik.utilities(up)
    if not 2 <= u["theta"].size <= 14:
        pytest.skip("instance size outside the brute-force range")
    sel = ik.select(up)
    got = float(sum(u["theta"][i] for i in range(u["a"].size)
                    if sel[u["a"][i], u["b"][i], u["h"][i]]))
    # exact for the real costs: no rounding loss any more
    assert got == pytest.approx(brute_force(u["theta"], u["cost"], up.bandwidth), rel=1e-12)


def test_units_is_accepted_and_ignored() -> None:
    up = synthetic_uplink(5, 5, np.random.default_rng(1), bandwidth=6.0)
    np.testing.assert_array_equal(IKnap(units=64).select(up), IKnap().select(up))


@settings(max_examples=150, deadline=None)
@given(
    values=st.lists(st.sampled_from([0.0, 0.5, 1.0, 1.0, 2.0, 3.0, 0.25]), min_size=1,
                    max_size=13),
    data=st.data(),
)
def test_pruning_is_exact(values: list[float], data: st.DataObject) -> None:
    v = np.array(values)
    c = np.array(data.draw(st.lists(st.sampled_from([1.0, 1.5, 2.0, 2.0, 3.0, 0.7]),
                                    min_size=v.size, max_size=v.size)))
    budget = data.draw(st.floats(0.5, 12.0))
    keep = prune_dominated(v, c, budget)
    best = _best_subset(v, c, budget)
    assert _best_subset(np.where(keep, v, 0.0), c, budget) == pytest.approx(best)
    full = solve(v, c, budget)
    pruned = np.zeros(v.size, dtype=bool)
    if keep.any():
        pruned[keep] = solve(v[keep], c[keep], budget)
    assert c[pruned].sum() <= budget
    assert v[pruned].sum() >= v[full].sum() - 1e-9


def _prune_reference(values: np.ndarray, costs: np.ndarray, budget: float) -> np.ndarray:
    """prune_dominated in plain numpy (np.lexsort), the reference for its kernel."""
    from iknap_policies.iknap import _dominated, _max_items

    v, c = np.asarray(values, dtype=np.float64), np.asarray(costs, dtype=np.float64)
    keep = (v > 0) & (c <= budget)
    idx = np.flatnonzero(keep)
    if idx.size == 0 or not np.isfinite(budget):
        return keep
    k = int(_max_items(c[idx], float(budget)))
    if k >= idx.size:
        return keep
    order = np.lexsort((idx, c[idx], -v[idx]))
    keep[idx[_dominated(v[idx], c[idx], order.astype(np.int64), k)]] = False
    return keep


@settings(max_examples=300, deadline=None)
@given(values=st.lists(st.sampled_from([-1.0, 0.0, 0.5, 1.0, 1.0, 2.0, 0.25, 3.5]),
                       min_size=0, max_size=40),
       data=st.data())
def test_pruning_kernel_keeps_what_the_lexsort_version_kept(values, data) -> None:
    v = np.array(values, dtype=np.float64)
    c = np.array(data.draw(st.lists(st.sampled_from([0.0, 0.7, 1.0, 1.5, 2.0, 2.0, 3.0]),
                                    min_size=v.size, max_size=v.size)), dtype=np.float64)
    budget = data.draw(st.one_of(st.floats(0.0, 20.0), st.just(float("inf"))))
    np.testing.assert_array_equal(prune_dominated(v, c, budget), _prune_reference(v, c, budget))


def _one_pair_uplink(obs_sigma: float, belief_has: bool, human_xy: tuple[float, float],
                     bandwidth: float = 100.0, at_goal: tuple[bool, bool] = (False, False)):
    """Robot 0 sees human 0; robot 1 drives along +x from the origin."""
    up = synthetic_uplink(2, 1, np.random.default_rng(0), bandwidth=bandwidth)
    pos = np.array([[5.0, 5.0], [0.0, 0.0]])
    goal = np.array([[5.0, 15.0], [20.0, 0.0]])
    z = np.array([[[human_xy[0], human_xy[1], 0.0, 0.0]], [[0.0, 0.0, 0.0, 0.0]]])
    bmean = z.copy()
    bmean[1, 0] = (human_xy[0], human_xy[1], 0.0, 0.0) if belief_has else 0.0
    bcov = np.zeros((2, 1, 4, 4))
    bcov[0, 0] = np.eye(4) * obs_sigma**2
    bcov[1, 0] = np.eye(4) * (0.5**2 if belief_has else 50.0**2)
    return dataclasses.replace(
        up, robot_pos=pos, goal=goal, path_points=np.stack([pos, goal], 1),
        path_arc=np.array([[0.0, 10.0], [0.0, 20.0]]), fresh=np.array([[True], [False]]),
        obs_mean=z, obs_sigma=np.array([[[obs_sigma, obs_sigma]], [[0.0, 0.0]]]),
        obs_time=np.array([[1.0], [-np.inf]]), belief_mean=bmean, belief_cov=bcov,
        belief_has=np.array([[True], [belief_has]]), at_goal=np.array(at_goal),
        costs=np.array([[0.0, 1.0], [1.0, 0.0]]))


def _terms(up):
    u = IKnap().utilities(up)
    assert u["a"].tolist() == [0] and u["b"].tolist() == [1]
    return float(u["kappa"][0]), float(u["tau"][0]), float(u["theta"][0])


def test_kappa_grows_with_precision_and_news() -> None:
    k = [_terms(_one_pair_uplink(s, True, (3.0, 0.0)))[0] for s in (0.8, 0.4, 0.1, 0.02)]
    assert all(x < y for x, y in zip(k, k[1:], strict=False)), k
    tracked = _terms(_one_pair_uplink(0.1, True, (3.0, 0.0)))[0]
    news = _terms(_one_pair_uplink(0.1, False, (3.0, 0.0)))[0]
    assert news > 3 * tracked
    assert 10.0 < news < 40.0  # about kappa_ref = 20 nats: a first sighting


def test_tau_larger_on_the_path_than_far_away() -> None:
    _, on_path, _ = _terms(_one_pair_uplink(0.1, True, (4.0, 0.1)))
    _, far, _ = _terms(_one_pair_uplink(0.1, True, (4.0, 8.0)))
    _, behind_horizon, _ = _terms(_one_pair_uplink(0.1, True, (18.0, 0.0)))
    assert on_path == pytest.approx(1.0 / 0.55**2)  # capped at contact, r0 = 0.55 m
    assert on_path > 10 * far
    assert on_path > 10 * behind_horizon  # 18 m ahead: beyond 4 s at 1.5 m/s


def test_receivers_at_goal_get_nothing() -> None:
    for seed in range(10):
        rng = np.random.default_rng(seed)
        at_goal = np.zeros(6, dtype=bool)
        at_goal[[1, 4]] = True
        for budget in (6.0, np.inf):
            up = synthetic_uplink(6, 6, rng, bandwidth=budget, at_goal=at_goal)
            sel = IKnap().select(up)
            assert not sel[:, at_goal].any()
            if np.isinf(budget):  # everything else is sent
                cand = up.fresh[:, None, :] & ~np.eye(6, dtype=bool)[:, :, None]
                np.testing.assert_array_equal(sel, cand & ~at_goal[None, :, None])
    up = _one_pair_uplink(0.1, False, (3.0, 0.0), at_goal=(False, True))
    assert _terms(up)[2] == 0.0


def test_tight_budget_prefers_relevant_news() -> None:
    up = _one_pair_uplink(0.1, False, (3.0, 0.0), bandwidth=0.5)
    assert not IKnap().select(up).any()  # the only message costs 1 > 0.5
    up = dataclasses.replace(up, bandwidth=1.0)
    sel = IKnap().select(up)
    assert sel[0, 1, 0] and sel.sum() == 1


def test_timing_and_info() -> None:
    up = synthetic_uplink(6, 6, np.random.default_rng(0), bandwidth=8.0)
    ik = IKnap()
    ik.select(up)
    assert ik.last_ms > 0.0
    assert ik.last_info["cost"] <= 8.0
    assert ik.last_info["n_knapsack"] <= ik.last_info["n_candidates"]


def test_info_describes_the_latest_select_whenever_it_is_read() -> None:
    """``last_info`` is computed when read: after two selects it is the second's, the same as
    a fresh selector's after that one select, and its cost is the chosen messages' cost."""
    ups = [synthetic_uplink(6, 6, np.random.default_rng(s), bandwidth=b)
           for s, b in ((1, 3.0), (2, 8.0))]
    ik = IKnap()
    assert ik.last_info == {}
    ik.select(ups[0])
    first = dict(ik.last_info)
    sel = ik.select(ups[1])
    fresh = IKnap()
    fresh.select(ups[1])
    timing = {"utility_ms", "knapsack_ms"}
    got = {k: v for k, v in ik.last_info.items() if k not in timing}
    assert got == {k: v for k, v in fresh.last_info.items() if k not in timing}
    assert got != {k: v for k, v in first.items() if k not in timing}
    a, b, h = np.nonzero(sel)
    assert ik.last_info["n_selected"] == a.size
    assert ik.last_info["cost"] == pytest.approx(float(ups[1].costs[a, b].sum()))
    assert ik.last_info is ik.last_info  # computed once


def test_rejects_bad_parameters() -> None:
    with pytest.raises(ValueError, match="p1"):
        IKnap(p1=-1.0)
    with pytest.raises(ValueError, match="receiver_speed"):
        IKnap(receiver_speed="fast")
