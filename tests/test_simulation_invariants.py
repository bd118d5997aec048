"""Invariants of the simulation core over a few seeds and configs: finite state, valid belief
covariances, bodies out of shelves, workers not overlapping, determinism, and clear errors for
bad configs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iknap_env.config import EnvConfig
from iknap_env.simulation import Simulation
from tests.conftest import box_distance, broadcast_fresh, make_sim

#: pymunk's collision slop plus a margin (see tests/sim/test_world.py for deeper penetrations)
TOL = 0.15

CONFIGS = [
    dict(seed=0),
    dict(seed=1, n_robots=4, n_humans=6, n_walls=6, latency_s=0.2, bandwidth=5.0),
    dict(seed=2, n_robots=2, n_humans=0, comm_hz=10.0),
    dict(seed=3, n_humans=8, noise_alpha=0.05, bandwidth=math.inf, comm_hz=2.0),
]
#: metrics that are NaN by definition in some episodes (and when exactly)
MAY_BE_NAN = {
    "makespan": lambda sim, m: not sim.done,
    "mean_travel_time": lambda sim, m: m["robots_arrived"] == 0,
    "belief_rmse": lambda sim, m: not sim.beliefs.has.any(),
}


def check_state(sim: Simulation) -> None:
    w = sim.world
    assert np.isfinite(w.pos).all() and np.isfinite(w.vel).all()
    assert np.isfinite(sim.speed).all() and np.isfinite(sim.pose).all()
    b = sim.beliefs
    assert np.isfinite(b.mean).all() and np.isfinite(b.cov).all()
    if sim.m:
        np.testing.assert_allclose(b.cov, np.swapaxes(b.cov, -1, -2), rtol=0, atol=1e-9)
        eig = np.linalg.eigvalsh(0.5 * (b.cov + np.swapaxes(b.cov, -1, -2)))
        assert (eig > 0).all(), f"non-positive-definite covariance, min eigenvalue {eig.min()}"
    depth = sim.cfg.robots.radius - box_distance(w.robot_pos, sim.layout.boxes).min(axis=1)
    assert (depth < TOL).all(), f"robot {int(depth.argmax())} {depth.max():.3f} m into a shelf"
    if sim.m:
        depth = sim.cfg.humans.radius - box_distance(w.human_pos, sim.layout.boxes).min(axis=1)
        assert (depth < TOL).all(), f"human {int(depth.argmax())} {depth.max():.3f} m into a shelf"
    if sim.m > 1:  # workers never overlap (ORCA keeps them apart; pymunk resolves contacts)
        hp = w.human_pos
        d = np.hypot(*(hp[:, None, :] - hp[None, :, :]).transpose(2, 0, 1)) + np.eye(sim.m) * 1e9
        overlap = 2 * sim.cfg.humans.radius - d.min()
        assert overlap < 0.05, f"two workers overlap by {overlap:.3f} m"


def check_metrics(sim: Simulation, metrics: dict) -> None:
    for key, value in metrics.items():
        if isinstance(value, bool):
            continue
        assert isinstance(value, int | float | np.floating | np.integer), key
        if key in MAY_BE_NAN and MAY_BE_NAN[key](sim, metrics):
            assert math.isnan(value), f"{key} = {value} should be NaN here"
        else:
            assert math.isfinite(value), f"metric {key} = {value}"
    assert metrics["budget_violations"] == 0


@pytest.mark.parametrize("case", CONFIGS, ids=lambda c: f"seed{c['seed']}")
def test_state_stays_valid_every_cycle(case: dict) -> None:
    case = dict(case)
    seed = case.pop("seed")
    sim = make_sim(seed, max_time_s=20.0, **case)
    pick = np.random.default_rng(seed)
    check_state(sim)
    start = sim.world.pos.copy()
    for _ in range(sim.cfg.max_cycles):
        requests = broadcast_fresh(sim) & (pick.random((sim.n, sim.n, sim.m)) < 0.7)
        out = sim.cycle(requests)
        assert all(math.isfinite(v) for k, v in out.items() if k != "admitted_mask"
                   and not (k == "bandwidth_budget" and v == math.inf))
        check_state(sim)
    check_metrics(sim, sim.metrics(truncated=True))
    moved = np.hypot(*(sim.world.pos - start).T)
    assert moved[: sim.n].max() > 5.0, "no robot drove: a still world"
    assert sim.t == pytest.approx(sim.cfg.max_cycles * sim.cfg.cycle_s)


def run(seed: int, cycles: int, send: bool = True, **overrides: object) -> Simulation:
    sim = make_sim(seed, **overrides)
    for _ in range(cycles):
        req = broadcast_fresh(sim) if send else np.zeros((sim.n, sim.n, sim.m), dtype=bool)
        sim.cycle(req)
    return sim


def test_same_seed_gives_bit_identical_trajectories() -> None:
    a = run(7, 25, n_humans=5, latency_s=0.2, bandwidth=6.0)
    b = run(7, 25, n_humans=5, latency_s=0.2, bandwidth=6.0)
    assert np.array_equal(a.world.pos, b.world.pos)
    assert np.array_equal(a.world.vel, b.world.vel)
    assert np.array_equal(a.beliefs.mean, b.beliefs.mean)
    assert np.array_equal(a.beliefs.cov, b.beliefs.cov)
    ma, mb = a.metrics(True), b.metrics(True)
    assert ma.keys() == mb.keys()
    for k in ma:
        assert ma[k] == mb[k] or (math.isnan(ma[k]) and math.isnan(mb[k])), k


def test_different_seed_gives_a_different_episode() -> None:
    a = run(7, 10)
    b = run(8, 10)
    assert not np.array_equal(a.world.pos, b.world.pos)


def test_selection_does_not_change_the_world_when_nothing_is_delivered() -> None:
    """With B = 0 nothing is delivered, so requesting everything or nothing must give the same
    episode: the channel's randomness must not leak into the crowd or the sensors."""
    quiet = run(4, 20, send=False, bandwidth=0.0)
    loud = run(4, 20, send=True, bandwidth=0.0)
    assert loud.metrics(True)["messages_dropped"] > 0
    assert np.array_equal(quiet.world.pos, loud.world.pos)
    assert np.array_equal(quiet.beliefs.mean, loud.beliefs.mean)


def test_uplink_holds_no_ground_truth_of_unseen_humans() -> None:
    sim = make_sim(0, n_humans=6)
    up = sim.uplink
    never = ~up.belief_has.any(axis=0) & ~up.fresh.any(axis=0)
    assert not up.fresh[:, never].any()
    assert (up.obs_mean[:, never] == 0).all()


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"n_robots": 0}, "n_robots"),
        ({"bandwidth": -1}, "bandwidth"),
        ({"bandwidth": float("nan")}, "bandwidth"),
        ({"latency_s": -1}, "latency_s"),
        ({"comm_hz": 0}, "comm_hz"),
        ({"n_humans": -1}, "n_humans"),
        ({"max_time_s": 0}, "max_time_s"),
        ({"sensors.max_range": -2.0}, "max_range"),
        ({"no_such_key": 1}, "no_such_key"),
        ({"nav.no_such_field": 1}, "no_such_field"),
    ],
)
def test_bad_config_values_name_the_field(overrides: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        EnvConfig().replace(**overrides)


def test_more_bodies_than_the_warehouse_holds_is_a_clear_error() -> None:
    sim = Simulation(EnvConfig().replace(n_humans=5000))
    with pytest.raises(ValueError, match="holds only"):
        sim.reset(np.random.default_rng(0))


def test_a_finished_simulation_is_freed_without_the_garbage_collector() -> None:
    """No reference cycles: dropping the last reference frees the simulation, its pymunk world
    and its crowd at once (long benchmark processes do not wait for the GC)."""
    import gc
    import weakref

    was_enabled = gc.isenabled()
    gc.disable()
    try:
        sim = make_sim(0, n_humans=4)
        for _ in range(5):
            sim.cycle(broadcast_fresh(sim))
        refs = [weakref.ref(o) for o in (sim, sim.world, sim.crowd, sim.beliefs, sim.channel)]
        del sim
        assert [r() is None for r in refs] == [True] * len(refs)
    finally:
        if was_enabled:
            gc.enable()
