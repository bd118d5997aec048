"""Conformance of the ParallelEnv / AEC API, spaces, infos, episode end and comm accounting."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test

import iknap_env
from iknap_env.env import action_to_requests, requests_to_actions
from iknap_env.observations import (
    observation_layout,
    observation_size,
    own_request_counts,
    requests_and_counts,
)

SMALL = dict(n_robots=3, n_humans=4, max_time_s=20.0)


@pytest.mark.parametrize(
    "overrides",
    [
        dict(n_robots=2, n_humans=0, latency_s=0.0, bandwidth=math.inf),
        dict(n_robots=2, n_humans=2, latency_s=0.3, bandwidth=3.0),
        dict(n_robots=3, n_humans=4, latency_s=0.0, bandwidth=4.0),
        dict(n_robots=3, n_humans=4, latency_s=0.3, bandwidth=math.inf),
        dict(n_robots=3, n_humans=2, latency_s=0.3, bandwidth=5.0, flat_observation=True),
    ],
)
def test_parallel_api(overrides: dict) -> None:
    env = iknap_env.parallel_env(max_time_s=6.0, debug=True, **overrides)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # PettingZoo reports most API problems as warnings
        parallel_api_test(env, num_cycles=40)


def test_spaces_contain_observations_dict_and_flat() -> None:
    for flat in (False, True):
        env = iknap_env.parallel_env(flat_observation=flat, **SMALL)
        obs, infos = env.reset(seed=3)
        assert set(infos) == set(env.possible_agents)
        n, m = 3, 4
        for agent in env.possible_agents:
            space = env.observation_space(agent)
            assert space.contains(obs[agent]), (flat, agent)
            vec = obs[agent] if flat else obs[agent]["observation"]
            assert vec.dtype == np.float32
            assert vec.shape == (observation_size(n, m, flat=flat),)
            assert env.action_space(agent).shape == ((n - 1) * m,)
        for _ in range(5):
            obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
            for agent in env.possible_agents:
                assert env.observation_space(agent).contains(obs[agent])


def test_observation_layout_is_contiguous_and_mask_matches_uplink() -> None:
    n, m = 3, 4
    layout = observation_layout(n, m, flat=True)
    assert layout[0][1] == 0
    for (_, _, stop), (_, start, _) in zip(layout, layout[1:], strict=False):
        assert stop == start
    names = [name for name, *_ in layout]
    assert names[-1] == "action_mask" and "humans.fresh" in names and "slot_cost" in names
    spans = {name: (a, b) for name, a, b in layout}

    env = iknap_env.parallel_env(flat_observation=True, **SMALL)
    obs, _ = env.reset(seed=1)
    for _ in range(10):
        up = env.unwrapped.uplink()
        for a, agent in enumerate(env.possible_agents):
            vec = obs[agent]
            lo, hi = spans["action_mask"]
            mask = vec[lo:hi].reshape(n - 1, m)
            assert np.array_equal(mask, np.repeat(up.fresh[a][None, :], n - 1, axis=0))
            lo, hi = spans["humans.fresh"]
            assert np.array_equal(vec[lo:hi], up.fresh[a].astype(np.float32))
            lo, hi = spans["humans.has"]
            assert np.array_equal(vec[lo:hi], up.belief_has[a].astype(np.float32))
            lo, hi = spans["self.x"]
            assert vec[lo] == pytest.approx(up.robot_pos[a, 0] / 30.0, abs=1e-5)
        obs, *_ = env.step({})


def test_slot_order_roundtrip() -> None:
    n, m = 4, 3
    rng = np.random.default_rng(0)
    req = rng.random((n, n, m)) < 0.5
    req[np.arange(n), np.arange(n)] = False  # a robot never messages itself
    agents = [f"robot_{i}" for i in range(n)]
    actions = requests_to_actions(req, agents)
    assert all(v.shape == ((n - 1) * m,) and v.dtype == np.int8 for v in actions.values())
    assert np.array_equal(action_to_requests(actions, n, m), req)
    # slot r*m + h of agent 2 addresses receivers 0, 1, 3 in that order
    one = np.zeros((n - 1) * m, dtype=np.int8)
    one[2 * m + 1] = 1  # r = 2 -> b = 3, h = 1
    r = action_to_requests({"robot_2": one}, n, m)
    assert r[2, 3, 1] and r.sum() == 1


@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 5), m=st.integers(0, 4), seed=st.integers(0, 2**31 - 1),
       dtype=st.sampled_from(["bool", "int8", "uint8", "int64", "float32", "float64"]),
       bad=st.sampled_from([None, 2, -1, 0.5, float("nan")]))
def test_stacked_actions_equal_the_per_agent_path(n, m, seed, dtype, bad) -> None:
    """The vectorised path for dicts of same-dtype arrays (an RL loop's actions) gives the
    per-agent path's requests, or its error, for every dtype and any bad value."""
    rng = np.random.default_rng(seed)
    slots = (n - 1) * m
    agents = [f"robot_{i}" for i in rng.permutation(n)[: rng.integers(0, n + 1)]]
    actions = {a: (rng.random(slots) < 0.5).astype(dtype) for a in agents}
    if bad is not None and agents and slots and dtype != "bool":
        if not (dtype in ("int8", "int64", "uint8") and not float(bad).is_integer()) \
                and not (dtype == "uint8" and bad == -1):
            actions[agents[-1]][rng.integers(0, slots)] = bad
    as_lists = {a: v.tolist() for a, v in actions.items()}  # not arrays: the per-agent path
    try:
        want = action_to_requests(as_lists, n, m)
    except ValueError:
        with pytest.raises(ValueError):
            action_to_requests(actions, n, m)
        return
    assert np.array_equal(action_to_requests(actions, n, m), want)
    # the env's one pass: the same requests and the per-sender counts of own_request_counts
    fresh = rng.random((n, m)) < 0.5
    requests, own, masked = requests_and_counts(actions, n, m, fresh)
    want_own, want_masked = own_request_counts(want, fresh)
    assert np.array_equal(requests, want)
    assert (own, masked) == (want_own.tolist(), want_masked.tolist())


def test_random_actions_masked_requests_ignored_and_counted() -> None:
    """Random requests that also hit masked slots (PettingZoo's own test never does)."""
    env = iknap_env.parallel_env(bandwidth=4.0, latency_s=0.2, debug=True, **SMALL)
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(11)
    total_masked = 0
    saw_drop = False
    n, m = 3, 4
    while env.agents:
        masks = {a: obs[a]["action_mask"].astype(bool) for a in env.agents}
        actions = {a: (rng.random((n - 1) * m) < 0.6).astype(np.int8) for a in env.agents}
        expect_masked = sum(int((actions[a].astype(bool) & ~masks[a]).sum()) for a in env.agents)
        expect_requested = sum(int(actions[a].sum()) for a in env.agents)
        fresh_before = env.unwrapped.uplink().fresh.copy()
        obs, rew, term, trunc, infos = env.step(actions)
        comm = infos["robot_0"]["comm"]
        assert comm["masked"] == expect_masked
        assert comm["requested"] == expect_requested
        assert sum(infos[a]["comm"]["own_masked"] for a in infos) == expect_masked
        assert comm["admitted"] + comm["dropped"] == comm["requested"] - comm["masked"]
        assert comm["bandwidth_used"] <= comm["bandwidth_budget"] + 1e-9
        saw_drop |= comm["dropped"] > 0
        # nothing admitted where the sender had no fresh observation
        admitted = env.unwrapped.last_cycle["admitted_mask"]
        assert not np.any(admitted & ~fresh_before[:, None, :])
        total_masked += comm["masked"]
        assert set(infos["robot_0"]["reward_components"]) == {"time", "collision", "goal", "comm"}
        assert rew["robot_0"] == pytest.approx(sum(infos["robot_0"]["reward_components"].values()))
    assert total_masked > 0
    assert saw_drop, "bandwidth=4 with random requests should overflow at least once"
    episode = infos["robot_0"]["episode"]
    assert episode["budget_violations"] == 0
    assert episode["messages_masked"] == total_masked


def test_truncation_at_max_time_is_not_termination() -> None:
    env = iknap_env.parallel_env(n_robots=2, n_humans=2, max_time_s=3.0)
    env.reset(seed=0)
    cfg = env.unwrapped.config
    steps = 0
    while env.agents:
        _, _, term, trunc, infos = env.step({})
        steps += 1
        if env.agents:
            assert not any(term.values()) and not any(trunc.values())
    assert steps == cfg.max_cycles == math.ceil(3.0 / cfg.cycle_s)
    assert all(trunc.values()) and not any(term.values())
    assert infos["robot_1"]["episode"]["timeout"] is True
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_termination_when_all_robots_arrive() -> None:
    env = iknap_env.parallel_env(n_robots=2, n_humans=0, max_time_s=120.0)
    env.reset(seed=2)
    while env.agents:
        _, _, term, trunc, infos = env.step({})
    assert all(term.values()) and not any(trunc.values())
    ep = infos["robot_0"]["episode"]
    assert ep["timeout"] is False and math.isfinite(ep["makespan"])
    assert ep["robots_arrived"] == 2


def test_all_agents_stay_until_the_end() -> None:
    env = iknap_env.parallel_env(n_robots=3, n_humans=2, max_time_s=60.0)
    env.reset(seed=4)
    while env.agents:
        assert env.agents == env.possible_agents
        obs, *_ = env.step({})
        assert set(obs) == set(env.possible_agents)


def test_state_and_uplink() -> None:
    env = iknap_env.parallel_env(**SMALL)
    with pytest.raises(RuntimeError):
        env.state()
    env.reset(seed=0)
    s0 = env.state()
    assert env.state_space.contains(s0) and s0.dtype == np.float32
    env.step({})
    assert not np.array_equal(env.state(), s0)
    up = env.unwrapped.uplink()
    assert isinstance(up, iknap_env.Uplink) and up.fresh.shape == (3, 4)
    assert env.unwrapped.sim is env.sim


def test_aec_form_and_metadata_untouched() -> None:
    before = dict(iknap_env.WarehouseEnv.metadata)
    aec = iknap_env.env(**SMALL)
    aec.reset(seed=0)
    for agent in aec.agent_iter(12):
        obs, rew, term, trunc, info = aec.last()
        aec.step(None if term or trunc else aec.action_space(agent).sample())
    assert iknap_env.WarehouseEnv.metadata == before
    assert aec.unwrapped.metadata["name"] == iknap_env.config.ENV_NAME


def test_the_registered_name_carries_the_default_scenarios_version() -> None:
    """``iknap_warehouse_v1`` while the default world is scenario v1: a new default world is a
    new name (PettingZoo's convention: the suffix versions the env's behaviour)."""
    from iknap_env.config import ENV_NAME

    assert ENV_NAME == f"iknap_warehouse_{iknap_env.EnvConfig().scenario}"
    assert iknap_env.WarehouseEnv.metadata["name"] == ENV_NAME
    render = (Path(iknap_env.__file__).parent / "render.py").read_text()
    assert "set_caption(ENV_NAME)" in render and "iknap_warehouse_v0" not in render


def test_config_forms_and_version() -> None:
    cfg = iknap_env.EnvConfig.from_dict(n_robots=2, n_humans=1)
    a = iknap_env.parallel_env(cfg, bandwidth=7.0)
    b = iknap_env.parallel_env({"robots": {"n_robots": 2}}, n_humans=1, bandwidth=7.0)
    c = iknap_env.parallel_env(n_robots=2, n_humans=1, **{"comm.bandwidth": 7.0})
    assert a.config == b.config == c.config
    assert a.config.comm.bandwidth == 7.0
    assert iknap_env.__version__ == "0.3.0"
    for name in ("gaussian_fuse", "gaussian_kl", "fusion_kl_batch", "cv_predict", "Uplink"):
        assert name in iknap_env.__all__ and hasattr(iknap_env, name)


def test_debug_finds_a_non_finite_observation_before_it_is_sanitized() -> None:
    """The debug check reads the raw values: a NaN belief shows up as an error naming the
    field, where the sanitized vector (what agents get without debug) holds a 0."""
    import dataclasses

    from iknap_env.observations import ObsScales, build_observations

    env = iknap_env.parallel_env(**SMALL)
    env.reset(seed=0)
    up = env.unwrapped.uplink()
    mean = up.belief_mean.copy()
    mean[1, 2, 0] = np.nan  # robot 1's belief of worker 2
    has = up.belief_has.copy()
    has[1, 2] = True
    bad = dataclasses.replace(up, belief_mean=mean, belief_has=has)
    layout = env.unwrapped.sim.layout
    scales = ObsScales.from_config(env.unwrapped.config, layout.width, layout.height)
    obs = build_observations(bad, scales)
    start = dict((name, lo) for name, lo, _ in observation_layout(up.n, up.m))["humans.dx"]
    assert np.all(np.isfinite(obs)) and obs[1, start + 2] == 0.0
    with pytest.raises(ValueError, match=r"agent 1 .*field 'humans.dx'"):
        build_observations(bad, scales, strict=True)


@pytest.mark.parametrize("n, m", [(1, 0), (1, 3), (2, 0), (4, 5), (12, 18)])
def test_observation_kernel_offsets_follow_the_layout(n: int, m: int) -> None:
    """The observation kernel computes its block offsets (10, 10 + 7(n-1), + 9m) itself."""
    from iknap_env.observations import _obs_offsets

    assert _obs_offsets(n, m) == (10, 10 + 7 * (n - 1), 10 + 7 * (n - 1) + 9 * m,
                                  observation_size(n, m))
