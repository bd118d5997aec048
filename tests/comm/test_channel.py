"""The communication channel (iknap_env.comm.channel): costs, budget admission, latency queue,
and the budget invariant end to end through Simulation."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from iknap_env.comm.channel import Channel, pair_costs
from iknap_env.simulation import Simulation
from tests.conftest import small_config

EPS = 1e-9


# --------------------------------------------------------------------------- costs
def test_pair_costs_follow_the_paper_formula() -> None:
    pos = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]])
    occl = np.array([[False, True, False], [True, False, False], [False, False, False]])
    c = pair_costs(pos, occl, beta_base=1.0, beta_dist=0.1, beta_occl=2.0)
    assert c[0, 1] == pytest.approx(1.0 + 0.1 * 5.0 + 2.0)
    assert c[0, 2] == pytest.approx(1.0 + 0.1 * 1.0)
    np.testing.assert_array_equal(np.diag(c), 0.0)
    np.testing.assert_allclose(c, c.T)


# --------------------------------------------------------------------------- admission
@st.composite
def admission_cases(draw: st.DrawFn):
    n = draw(st.integers(1, 5))
    m = draw(st.integers(0, 5))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    requests = rng.random((n, n, m)) < draw(st.floats(0.0, 1.0))
    fresh = rng.random((n, m)) < draw(st.floats(0.0, 1.0))
    costs = rng.uniform(0.5, 4.0, (n, n))
    np.fill_diagonal(costs, 0.0)
    budget = draw(st.one_of(st.just(0.0), st.just(math.inf), st.floats(0.0, 60.0)))
    return requests, fresh, costs, budget, seed


def valid_requests(requests: np.ndarray, fresh: np.ndarray) -> np.ndarray:
    n = requests.shape[0]
    off = ~np.eye(n, dtype=bool)[:, :, None]
    return requests & fresh[:, None, :] & off


@settings(max_examples=300, deadline=None)
@given(case=admission_cases())
def test_admission_properties(case) -> None:
    requests, fresh, costs, budget, seed = case
    adm = Channel.admit(requests, fresh, costs, budget, np.random.default_rng(seed))
    valid = valid_requests(requests, fresh)
    a, b, _ = np.nonzero(adm.admitted)
    used = float(costs[a, b].sum())
    # admitted ⊆ requests ∧ fresh ∧ off-diagonal
    assert not (adm.admitted & ~valid).any()
    # the budget holds, always; the reported use is the admitted cost
    assert used <= budget + EPS
    assert adm.bandwidth_used == pytest.approx(used, abs=1e-9)
    # counts are exact
    assert adm.masked == int(np.count_nonzero(requests & ~valid))
    assert adm.requested == int(np.count_nonzero(requests))
    assert adm.dropped == int(np.count_nonzero(valid)) - a.size
    va, vb, _ = np.nonzero(valid)
    offered = float(costs[va, vb].sum())
    assert adm.bandwidth_requested == pytest.approx(offered)
    if offered <= budget:
        # everything fits: every valid request is admitted
        assert np.array_equal(adm.admitted, valid)
        assert adm.dropped == 0
    else:
        # greedy in random order: no dropped message would still have fitted
        da, db, _ = np.nonzero(valid & ~adm.admitted)
        assert (costs[da, db] > budget - used - EPS).all()


def admit_reference(requests, fresh, costs, budget, rng):
    """The admission written in plain numpy (a reference for its kernels): the kernels must
    give the same admitted set and the same figures, bit for bit, from the same rng state."""
    n = requests.shape[0]
    allowed = fresh[:, None, :] & ~np.eye(n, dtype=bool)[:, :, None]
    valid = requests & allowed
    masked = int(np.count_nonzero(requests & ~allowed))
    a, b, h = np.nonzero(valid)
    c = costs[a, b]
    total = float(c.sum())
    admitted = np.zeros_like(requests, dtype=bool)
    order = rng.permutation(a.size)
    if total <= budget:
        admitted[a, b, h] = True
        used = total
    else:
        keep = np.zeros(a.size, dtype=bool)
        left = budget
        for k in order:
            if c[k] <= left:
                keep[k] = True
                left -= c[k]
        admitted[a[keep], b[keep], h[keep]] = True
        used = float(c[keep].sum())
    return (admitted, int(a.size) + masked, masked, int(a.size - np.count_nonzero(admitted)),
            used, total)


@settings(max_examples=300, deadline=None)
@given(case=admission_cases())
def test_admission_equals_the_numpy_formulation_bit_for_bit(case) -> None:
    requests, fresh, costs, budget, seed = case
    rng_a, rng_b = np.random.default_rng(seed), np.random.default_rng(seed)
    adm = Channel.admit(requests, fresh, costs, budget, rng_a)
    ref = admit_reference(requests, fresh, costs, budget, rng_b)
    assert np.array_equal(adm.admitted, ref[0])
    assert (adm.requested, adm.masked, adm.dropped) == ref[1:4]
    assert repr((adm.bandwidth_used, adm.bandwidth_requested)) == repr(ref[4:6])
    assert all(np.array_equal(x, y) for x, y in zip(adm.index, np.nonzero(ref[0]), strict=True))
    assert rng_a.random() == rng_b.random()  # the same draws were consumed


def test_zero_budget_admits_nothing_and_drops_all_valid() -> None:
    requests = np.ones((3, 3, 2), dtype=bool)
    fresh = np.ones((3, 2), dtype=bool)
    costs = np.ones((3, 3)) - np.eye(3)
    adm = Channel.admit(requests, fresh, costs, 0.0, np.random.default_rng(0))
    assert not adm.admitted.any()
    assert (adm.requested, adm.masked, adm.dropped) == (18, 6, 12)
    assert adm.bandwidth_used == 0.0


@pytest.mark.parametrize("shape", [(4, 3, 5), (4, 4, 4), (3, 4, 5), (4, 4, 5, 1)])
def test_requests_of_the_wrong_shape_are_refused_naming_both_shapes(shape) -> None:
    fresh, costs = np.ones((4, 5), dtype=bool), np.ones((4, 4))
    with pytest.raises(ValueError, match=r"shape \(n, n, m\) = \(4, 4, 5\).*got "
                       + re.escape(str(shape))):
        Channel.admit(np.ones(shape, dtype=bool), fresh, costs, 10.0, np.random.default_rng(0))


def test_infinite_budget_admits_every_valid_request() -> None:
    requests = np.ones((3, 3, 2), dtype=bool)
    fresh = np.array([[True, False], [True, True], [False, False]])
    costs = np.full((3, 3), 7.0)
    adm = Channel.admit(requests, fresh, costs, math.inf, np.random.default_rng(0))
    assert np.array_equal(adm.admitted, valid_requests(requests, fresh))
    assert adm.dropped == 0


def test_admission_is_deterministic_for_a_seed_and_random_across_seeds() -> None:
    rng = np.random.default_rng(3)
    requests = np.ones((6, 6, 8), dtype=bool)
    fresh = np.ones((6, 8), dtype=bool)
    costs = rng.uniform(1.0, 2.0, (6, 6))
    picks = [Channel.admit(requests, fresh, costs, 20.0, np.random.default_rng(s)).admitted
             for s in (11, 11, 12)]
    assert np.array_equal(picks[0], picks[1])
    assert not np.array_equal(picks[0], picks[2])


# --------------------------------------------------------------------------- latency queue
def one_message(n: int, m: int, a: int, b: int, h: int) -> np.ndarray:
    out = np.zeros((n, n, m), dtype=bool)
    out[a, b, h] = True
    return out


def send(ch: Channel, admitted: np.ndarray, t: float, tag: float) -> None:
    n, _, m = admitted.shape
    mean = np.full((n, m, 4), tag)
    ch.send(admitted, mean, np.full((n, m, 2), tag), np.full((n, m), t), t)


def test_latency_queue_delivers_at_the_due_time_in_send_order() -> None:
    ch = Channel(latency_s=0.2)
    send(ch, one_message(3, 2, 0, 1, 0), 0.0, tag=1.0)
    send(ch, one_message(3, 2, 2, 0, 1), 0.1, tag=2.0)
    send(ch, np.zeros((3, 3, 2), dtype=bool), 0.1, tag=9.0)  # empty sends queue nothing
    assert ch.in_flight == 2
    assert ch.pop_due(0.15) is None
    first = ch.pop_due(0.2)
    assert first is not None
    assert (first.senders.tolist(), first.receivers.tolist(), first.subjects.tolist()) == (
        [0], [1], [0])
    assert first.obs_mean[0, 0] == 1.0 and first.obs_time[0] == 0.0
    assert ch.pop_due(0.25) is None
    second = ch.pop_due(0.3)
    assert second is not None and second.senders.tolist() == [2]
    assert ch.in_flight == 0 and ch.pop_due(10.0) is None


def test_late_pop_concatenates_due_messages_in_send_order() -> None:
    ch = Channel(latency_s=0.5)
    for k in range(4):
        send(ch, one_message(2, 4, k % 2, 1 - k % 2, k), 0.1 * k, tag=float(k))
    msg = ch.pop_due(1.0)
    assert msg is not None
    assert msg.subjects.tolist() == [0, 1, 2, 3]
    assert msg.obs_mean[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0]


def test_zero_latency_is_due_immediately() -> None:
    ch = Channel(latency_s=0.0)
    send(ch, one_message(2, 1, 0, 1, 0), 1.3, tag=1.0)
    msg = ch.pop_due(1.3)
    assert msg is not None and msg.receivers.tolist() == [1]


def test_float_time_steps_do_not_delay_delivery() -> None:
    """Times built as k * dt must meet due times built as t + latency."""
    dt = 0.01
    ch = Channel(latency_s=0.3)
    send(ch, one_message(2, 1, 0, 1, 0), 17 * dt, tag=1.0)
    assert ch.pop_due((17 + 29) * dt) is None
    assert ch.pop_due((17 + 30) * dt) is not None


# --------------------------------------------------------------------------- end to end
sim_configs = st.fixed_dictionaries({
    "n_robots": st.integers(2, 4),
    "n_humans": st.integers(0, 4),
    "bandwidth": st.sampled_from([0.0, 3.0, 10.0, math.inf]),
    "latency_s": st.sampled_from([0.0, 0.2, 0.5]),
    "comm_hz": st.sampled_from([2.0, 5.0, 10.0]),
})


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(overrides=sim_configs, seed=st.integers(0, 2**16), p_send=st.floats(0.0, 1.0))
def test_simulation_never_exceeds_the_budget(overrides: dict, seed: int, p_send: float) -> None:
    cfg = small_config(max_time_s=2.0, **overrides)
    sim = Simulation(cfg)
    sim.reset(np.random.default_rng(seed))
    pick = np.random.default_rng(seed + 1)
    n, m = sim.n, sim.m
    admitted = delivered = 0
    for _ in range(cfg.max_cycles):
        requests = pick.random((n, n, m)) < p_send  # masked ones included on purpose
        out = sim.cycle(requests)
        assert out["bandwidth_used"] <= cfg.comm.bandwidth + EPS
        assert out["bandwidth_budget"] == cfg.comm.bandwidth
        assert out["admitted"] + out["dropped"] + out["masked"] == out["requested"]
        assert out["requested"] == int(np.count_nonzero(requests))
        admitted += out["admitted"]
        delivered += out["delivered"]
    metrics = sim.metrics(truncated=True)
    assert metrics["budget_violations"] == 0
    assert metrics["bandwidth_used"] <= metrics["bandwidth_offered"] + EPS
    # nothing lost: every admitted message is delivered or still in flight
    assert delivered + sim.channel.in_flight == admitted
    assert metrics["messages_delivered"] == delivered
    if cfg.comm.latency_s == 0.0:
        assert sim.channel.in_flight == 0
