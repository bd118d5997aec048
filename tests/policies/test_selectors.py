"""Selector interface, action layout, scripted baselines and the no-ground-truth contract."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import iknap_env
import iknap_policies
from iknap_env.comm.uplink import Uplink
from iknap_policies import (
    OCBC,
    IKnap,
    MaskedRandomAgentPolicy,
    NoComm,
    RandomBroadcast,
    RandomPairwise,
    Unlimited,
    from_actions,
    to_actions,
)
from iknap_policies.base import AgentPolicySelector

PRIOR_POS_SIGMA = 50.0
PRIOR_VEL_SIGMA = 2.0


# ---------------------------------------------------------------------------
# synthetic uplinks (shared by the other selector tests)
# ---------------------------------------------------------------------------


def synthetic_uplink(
    n: int,
    m: int,
    rng: np.random.Generator,
    *,
    p_fresh: float = 0.5,
    p_has: float = 0.6,
    bandwidth: float = 10.0,
    at_goal: np.ndarray | None = None,
    near_paths: bool = True,
    horizon_s: float = 4.0,
) -> Uplink:
    """A plausible uplink: straight paths, humans near them, noisy fresh observations."""
    pos = rng.uniform(0.0, 20.0, (n, 2))
    ang = rng.uniform(-np.pi, np.pi, n)
    length = rng.uniform(5.0, 15.0, n)
    goal = pos + length[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    points = np.stack([pos, goal], axis=1)
    arc = np.column_stack([np.zeros(n), length])
    if near_paths:
        owner = rng.integers(0, n, m)
        s = rng.uniform(1.0, 6.0, m)
        dirs = (goal - pos)[owner] / length[owner, None]
        lateral = rng.uniform(-1.5, 1.5, m)[:, None] * np.column_stack([-dirs[:, 1], dirs[:, 0]])
        hpos = pos[owner] + s[:, None] * dirs + lateral
    else:
        hpos = rng.uniform(0.0, 20.0, (m, 2))
    hvel = rng.normal(0.0, 0.7, (m, 2))
    truth = np.concatenate([hpos, hvel], axis=1)
    fresh = rng.random((n, m)) < p_fresh
    sig_p = rng.uniform(0.02, 0.4, (n, m))
    obs_sigma = np.stack([sig_p, sig_p], axis=-1) * fresh[..., None]
    obs_mean = (truth[None] + rng.normal(0, 1, (n, m, 4)) * np.repeat(obs_sigma, 2, -1))
    obs_mean = obs_mean * fresh[..., None]
    has = fresh | (rng.random((n, m)) < p_has)
    bsig = rng.uniform(0.05, 1.5, (n, m))
    prior_cov = np.diag([PRIOR_POS_SIGMA**2] * 2 + [PRIOR_VEL_SIGMA**2] * 2)
    bcov = np.where(
        has[..., None, None],
        np.einsum("nm,ij->nmij", bsig**2, np.eye(4)),
        prior_cov[None, None],
    )
    bmean = np.where(has[..., None], truth[None] + rng.normal(0, 1, (n, m, 4)) * bsig[..., None],
                     0.0)
    occl = rng.random((n, n)) < 0.3
    occl = occl | occl.T
    np.fill_diagonal(occl, False)
    d = np.hypot(*(pos[:, None] - pos[None]).transpose(2, 0, 1))
    costs = 1.0 + 0.05 * d + 1.0 * occl
    np.fill_diagonal(costs, 0.0)
    if at_goal is None:
        at_goal = np.zeros(n, dtype=bool)
    return Uplink(
        time=1.0, robot_pos=pos, robot_heading=ang, robot_vel=np.zeros((n, 2)), goal=goal,
        at_goal=np.asarray(at_goal, dtype=bool), path_points=points, path_arc=arc,
        path_count=np.full(n, 2, dtype=np.int64), path_progress=np.zeros(n), fresh=fresh,
        obs_mean=obs_mean, obs_sigma=obs_sigma, obs_time=np.where(fresh, 1.0, -np.inf),
        belief_mean=bmean, belief_cov=bcov, belief_has=has,
        belief_age=np.where(has, 0.5, np.inf), belief_time=1.0, costs=costs, occluded=occl,
        bandwidth=float(bandwidth), latency_s=0.0, horizon_s=horizon_s, v_max=1.5, robot_radius=0.3,
        human_radius=0.25, process_noise=0.5,
    )


def fake_env(n: int, m: int) -> SimpleNamespace:
    inner = SimpleNamespace(possible_agents=[f"robot_{i}" for i in range(n)], n=n, m=m)
    return SimpleNamespace(unwrapped=inner)  # a wrapper: agents only via .unwrapped


# ---------------------------------------------------------------------------
# make / register
# ---------------------------------------------------------------------------


def test_make_builds_every_name() -> None:
    expected = {
        "none": NoComm, "random_broadcast": RandomBroadcast, "random_pairwise": RandomPairwise,
        "ocbc": OCBC, "iknap": IKnap, "unlimited": Unlimited,
    }
    for name, cls in expected.items():
        sel = iknap_policies.make(name)
        assert isinstance(sel, cls)
        assert isinstance(sel, iknap_policies.Selector)
    assert iknap_policies.make("random_pairwise", p=0.25).p == 0.25
    assert "OCBC (reconstructed)" == iknap_policies.make("ocbc").name


def test_make_rejects_unknown_name_and_kwargs() -> None:
    with pytest.raises(ValueError, match="allowed:.*iknap"):
        iknap_policies.make("nonsense")
    with pytest.raises(ValueError, match="'q'.*allowed"):
        iknap_policies.make("random_broadcast", q=0.3)
    with pytest.raises(ValueError, match="p must be"):
        iknap_policies.make("random_broadcast", p=1.5)


def test_register_hook() -> None:
    iknap_policies.register("test_custom", lambda scale=1: NoComm())
    try:
        assert isinstance(iknap_policies.make("test_custom", scale=2), NoComm)
        assert "test_custom" in iknap_policies.available()
        with pytest.raises(ValueError, match="already registered"):
            iknap_policies.register("test_custom", NoComm)
        with pytest.raises(ValueError, match="unknown argument"):
            iknap_policies.make("test_custom", other=1)
    finally:
        iknap_policies._REGISTRY.pop("test_custom", None)


# ---------------------------------------------------------------------------
# action layout
# ---------------------------------------------------------------------------


def test_slot_layout_explicit() -> None:
    n, m = 3, 2
    sel = np.zeros((n, n, m), dtype=bool)
    sel[1, 2, 1] = True  # robot 1 -> robot 2 about human 1: r = 2 - 1 = 1, slot 1*2+1 = 3
    sel[1, 0, 0] = True  # robot 1 -> robot 0 about human 0: r = 0, slot 0
    sel[2, 0, 1] = True  # robot 2 -> robot 0 about human 1: r = 0, slot 1
    sel[0, 0, 0] = True  # diagonal: ignored
    act = to_actions(sel, fake_env(n, m))
    assert list(act) == ["robot_0", "robot_1", "robot_2"]
    np.testing.assert_array_equal(act["robot_0"], [0, 0, 0, 0])
    np.testing.assert_array_equal(act["robot_1"], [1, 0, 0, 1])
    np.testing.assert_array_equal(act["robot_2"], [0, 1, 0, 0])
    assert act["robot_1"].dtype == np.int8


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 6), m=st.integers(0, 5), seed=st.integers(0, 2**32 - 1))
def test_actions_roundtrip(n: int, m: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    sel = rng.random((n, n, m)) < 0.5
    sel[np.arange(n), np.arange(n)] = False
    act = to_actions(sel, fake_env(n, m))
    assert all(v.shape == ((n - 1) * m,) for v in act.values())
    np.testing.assert_array_equal(from_actions(act, n, m), sel)
    # and the other way round
    back = to_actions(from_actions(act, n, m), fake_env(n, m))
    for agent in act:
        np.testing.assert_array_equal(back[agent], act[agent])


def test_from_actions_errors() -> None:
    with pytest.raises(ValueError, match="unknown agent"):
        from_actions({"robot_9": np.zeros(4)}, 3, 2)
    with pytest.raises(ValueError, match="has shape"):
        from_actions({"robot_0": np.zeros(5)}, 3, 2)
    with pytest.raises(ValueError, match="holds values"):  # the env's own check: 0/1 only
        from_actions({"robot_0": np.array([0, 2, 0, 1])}, 3, 2)
    with pytest.raises(ValueError, match="shape"):
        to_actions(np.zeros((2, 2, 1), dtype=bool), fake_env(3, 1))


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 5), m=st.integers(0, 4), seed=st.integers(0, 2**32 - 1))
def test_the_policy_helpers_are_the_env_action_layout(n: int, m: int, seed: int) -> None:
    """One action layout: what a selector sends is what the env reads."""
    rng = np.random.default_rng(seed)
    sel = rng.random((n, n, m)) < 0.5
    agents = [f"robot_{a}" for a in range(n)]
    act = to_actions(sel, fake_env(n, m))
    assert list(act) == agents
    for agent, vec in iknap_env.requests_to_actions(sel, agents).items():
        np.testing.assert_array_equal(act[agent], vec)
    sel[np.arange(n), np.arange(n)] = False
    np.testing.assert_array_equal(iknap_env.action_to_requests(act, n, m), sel)


# ---------------------------------------------------------------------------
# scripted baselines
# ---------------------------------------------------------------------------


def test_nocomm_and_unlimited() -> None:
    up = synthetic_uplink(5, 6, np.random.default_rng(1))
    assert not NoComm().select(up).any()
    sel = Unlimited().select(up)
    expected = up.fresh[:, None, :] & ~np.eye(5, dtype=bool)[:, :, None]
    np.testing.assert_array_equal(sel, expected)
    assert sel.sum() == up.fresh.sum() * 4


@pytest.mark.parametrize("cls", [RandomBroadcast, RandomPairwise])
def test_random_seeded_and_respects_fresh(cls: type) -> None:
    up = synthetic_uplink(6, 8, np.random.default_rng(2))
    s1, s2, s3 = cls(p=0.5), cls(p=0.5), cls(p=0.5)
    s1.reset(7)
    s2.reset(7)
    s3.reset(8)
    a = [s1.select(up) for _ in range(3)]
    b = [s2.select(up) for _ in range(3)]
    c = [s3.select(up) for _ in range(3)]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert any((x != z).any() for x, z in zip(a, c, strict=True))
    cand = up.fresh[:, None, :] & ~np.eye(6, dtype=bool)[:, :, None]
    for x in a:
        assert not (x & ~cand).any()
        assert 0 < x.sum() < cand.sum()
    if cls is RandomBroadcast:  # all or none of the receivers per (a, h)
        for x in a:
            per = x.sum(axis=1)
            assert set(np.unique(per)) <= {0, 5}
    assert cls(p=0.0).select(up).sum() == 0
    np.testing.assert_array_equal(cls(p=1.0).select(up), cand)


@pytest.mark.parametrize("cls", [RandomBroadcast, RandomPairwise])
def test_random_budget_aware(cls: type) -> None:
    for seed in range(20):
        up = synthetic_uplink(6, 8, np.random.default_rng(seed), bandwidth=12.0)
        sel = cls(p=0.8, budget_aware=True, seed=seed).select(up)
        cost = float((sel * up.costs[:, :, None]).sum())
        assert cost <= up.bandwidth + 1e-9
        unaware = cls(p=0.8, seed=seed).select(up)
        assert float((unaware * up.costs[:, :, None]).sum()) > up.bandwidth  # it does overflow


def test_agent_policy_adapter() -> None:
    n, m = 3, 2
    masks = {f"robot_{a}": np.array([1, 0, 1, 1], dtype=np.int8) for a in range(n)}
    obs = {agent: {"action_mask": mk} for agent, mk in masks.items()}
    pol = MaskedRandomAgentPolicy(p=1.0)
    action, state = pol.predict(obs["robot_0"], state="s")
    np.testing.assert_array_equal(action, masks["robot_0"])
    assert state == "s"
    with pytest.raises(ValueError, match="action_mask"):
        pol.predict(np.zeros(10))
    sel = AgentPolicySelector(MaskedRandomAgentPolicy(p=0.5))
    sel.reset(3)
    with pytest.raises(ValueError, match="observe"):
        sel.select(SimpleNamespace(n=n, m=m))
    sel.observe(obs, episode_start=True)
    out = sel.select(SimpleNamespace(n=n, m=m))
    assert out.shape == (n, n, m)
    act = to_actions(out, fake_env(n, m))
    for agent in act:  # never outside the mask
        assert not (act[agent] & ~masks[agent].astype(bool)).any()
    sel2 = AgentPolicySelector(MaskedRandomAgentPolicy(p=0.5))
    sel2.reset(3)
    sel2.observe(obs, episode_start=True)
    np.testing.assert_array_equal(sel2.select(SimpleNamespace(n=n, m=m)), out)


# ---------------------------------------------------------------------------
# no ground truth
# ---------------------------------------------------------------------------


def test_hidden_human_appears_nowhere_in_the_uplink() -> None:
    from iknap_env.config import EnvConfig
    from iknap_env.simulation import Simulation

    cfg = EnvConfig().replace(n_robots=3, n_humans=4, max_time_s=20)
    for seed in range(20):
        sim = Simulation(cfg)
        sim.reset(np.random.default_rng(seed))
        sim.cycle(np.zeros((3, 3, 4), dtype=bool))
        up = sim.uplink
        hidden = np.flatnonzero(~up.belief_has.any(axis=0))
        if hidden.size:
            break
    else:
        pytest.skip("no seed with a human hidden from every robot")
    for h in hidden:
        assert not up.fresh[:, h].any()
        assert not up.belief_has[:, h].any()
        assert np.all(up.obs_mean[:, h] == 0.0) and np.all(up.obs_sigma[:, h] == 0.0)
        assert np.all(up.obs_time[:, h] == -np.inf)
        assert np.all(up.belief_mean[:, h] == up.belief_mean[0, h])  # the same broad prior
        true_pos = sim.world.human_pos[h]
        assert not np.any(np.isclose(up.belief_mean[:, h, :2], true_pos).all(axis=-1))
        for sel in (Unlimited(), IKnap(), OCBC(seed=0), RandomPairwise(p=1.0, seed=0)):
            assert not sel.select(up)[:, :, h].any()


#: the episode loop drives the simulation, as the env does; it selects nothing itself
EPISODE_LOOP = "episode.py"


def test_policies_use_only_the_public_api() -> None:
    root = Path(iknap_policies.__file__).parent
    forbidden = re.compile(r"^\s*(from|import)\s+iknap_env\.(sim|simulation|nav)\b", re.M)
    fallback = re.compile(r"^\s*(from|import)\s+iknap_env\.(perception|comm)\b", re.M)
    files = sorted(p for p in root.rglob("*.py") if p.relative_to(root).as_posix() != EPISODE_LOOP)
    assert files and (root / EPISODE_LOOP).is_file()
    for path in files:
        text = path.read_text()
        assert not forbidden.search(text), f"{path} imports simulator internals"
        lines = text.splitlines()
        for i, line in enumerate(lines):
            if not fallback.match(line):
                continue
            # only as the fallback of a top-level import: in an `except ImportError:` block
            j = i - 1
            while j >= 0 and fallback.match(lines[j]):
                j -= 1
            assert j >= 0 and "except ImportError" in lines[j], (
                f"{path}:{i + 1}: {line.strip()!r} is not the fallback of a top-level import")
