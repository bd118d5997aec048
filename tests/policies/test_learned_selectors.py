"""Learned selectors without torch: candidate features, the safe checkpoint format, the
selection rules, size-agnostic evaluation, the shipped checkpoints."""

from __future__ import annotations

import itertools
import json
import math
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import iknap_env
import iknap_policies
from iknap_bench.episode import run_episode, run_selector
from iknap_env import EnvConfig
from iknap_env.config import EVAL_SEED_BASE
from iknap_policies.aoi import AoI
from iknap_policies.base import from_actions
from iknap_policies.learned.checkpoint import (
    Scorer,
    load_checkpoint,
    save_checkpoint,
    shipped_checkpoint,
)
from iknap_policies.learned.features import (
    FEATURES,
    N_FEATURES,
    VALUE_FLOOR,
    CandidateFeatures,
    candidate_features,
    slot_index,
)
from iknap_policies.learned.ppo import PPOSelector
from iknap_policies.learned.ppo_knapsack import PPOKnapsackSelector, knapsack_selection

SMALL: dict[str, Any] = {"n_robots": 4, "n_humans": 6, "max_time_s": 20, "bandwidth": 4.0}


def _uplinks(config: dict[str, Any], seed: int, cycles: int) -> list[Any]:
    """The uplinks of the first ``cycles`` cycles of an AoI episode (copies)."""
    env = iknap_env.parallel_env(config)
    env.reset(seed=seed)
    aoi, out = AoI(), []
    while env.agents and len(out) < cycles:
        up = env.unwrapped.uplink()
        out.append(up)
        env.step(iknap_policies.to_actions(aoi.select(up), env))
    return out


def _aoi_scorer() -> Scorer:
    """A linear scorer whose score is exactly log(AoI value + floor) (feature 0 times 5)."""
    w = np.zeros((N_FEATURES, 1))
    w[FEATURES.index("aoi_log_value"), 0] = 5.0
    return Scorer([w], [np.zeros(1)], "tanh", -1.0)


@pytest.fixture(scope="module")
def uplinks() -> list[Any]:
    return _uplinks(SMALL, EVAL_SEED_BASE + 3, 40)


# --------------------------------------------------------------------------- features
def test_features_cover_exactly_the_candidates(uplinks: list[Any]) -> None:
    seen_any = False
    for up in uplinks:
        f = candidate_features(up)
        a, b, h = up.candidates()
        assert (f.a.tolist(), f.b.tolist(), f.h.tolist()) == (a.tolist(), b.tolist(), h.tolist())
        assert f.x.shape == (len(a), N_FEATURES) and f.x.dtype == np.float32
        assert np.all(np.isfinite(f.x))
        if not len(f):
            continue
        seen_any = True
        col = {name: f.x[:, j] for j, name in enumerate(FEATURES)}
        np.testing.assert_array_equal(col["receiver_sees"], up.fresh[b, h])
        np.testing.assert_array_equal(col["receiver_knows"], up.belief_has[b, h])
        np.testing.assert_allclose(col["cost_share"], np.minimum(up.costs[a, b] / up.bandwidth, 2),
                                   rtol=1e-6)
        np.testing.assert_allclose(col["aoi_log_value"],
                                   np.log(f.value + VALUE_FLOOR) / 5, rtol=1e-5, atol=1e-6)
        # exactly one cheapest sender per (receiver, worker) group, and it is the cheapest
        for g in np.unique(f.group):
            members = np.flatnonzero(f.group == g)
            assert col["cheapest"][members].sum() == 1
            rep = members[col["cheapest"][members] == 1][0]
            assert f.cost[rep] == f.cost[members].min()
        assert np.all((col["relevance"] >= 0) & (col["relevance"] <= 1))
    assert seen_any


def test_slot_index_is_the_env_action_layout(uplinks: list[Any]) -> None:
    """Setting slot r*m+h of robot a's action is the request (a, b, h) for the env."""
    env = iknap_env.parallel_env(SMALL)
    env.reset(seed=1)
    n, m = env.unwrapped.n, env.unwrapped.m
    a, b, h = (np.array(v) for v in zip(*itertools.product(range(n), range(n), range(m)),
                                         strict=True))
    keep = a != b
    a, b, h = a[keep], b[keep], h[keep]
    slots = slot_index(a, b, h, m)
    actions = {agent: np.zeros((n - 1) * m, np.int8) for agent in env.possible_agents}
    for i in range(0, a.size, 3):  # every third request
        actions[env.possible_agents[a[i]]][slots[i]] = 1
    sel = from_actions(actions, n, m)
    expected = np.zeros((n, n, m), bool)
    expected[a[::3], b[::3], h[::3]] = True
    np.testing.assert_array_equal(sel, expected)


# --------------------------------------------------------------------------- selection
@settings(max_examples=60, deadline=None)
@given(st.integers(1, 9).flatmap(lambda N: st.tuples(
    st.lists(st.floats(-4, 4), min_size=N, max_size=N),
    st.lists(st.sampled_from([0.5, 1.0, 1.5, 2.25, 3.0]), min_size=N, max_size=N),
    st.lists(st.integers(0, 3), min_size=N, max_size=N),
    st.sampled_from([0.5, 2.0, 3.5, 6.0, math.inf]))))
def test_knapsack_selection_is_the_exact_mckp(case: tuple) -> None:
    scores, costs, groups, budget = (np.array(case[0]), np.array(case[1]),
                                     np.array(case[2], dtype=np.int64), case[3])
    N = scores.size
    f = CandidateFeatures(np.zeros(N, np.int64), groups, np.zeros(N, np.int64),
                          np.zeros((N, N_FEATURES), np.float32), costs, np.zeros(N), 2, 1,
                          budget)
    f.group = groups
    chosen = knapsack_selection(scores, f)
    theta = np.exp(scores)
    # at most one per group, within budget
    assert all(np.count_nonzero(chosen & (groups == g)) <= 1 for g in np.unique(groups))
    assert costs[chosen].sum() <= budget + 1e-12
    best = 0.0
    for mask in itertools.product([False, True], repeat=N):
        mk = np.array(mask)
        if costs[mk].sum() <= budget + 1e-12 and all(
                np.count_nonzero(mk & (groups == g)) <= 1 for g in np.unique(groups)):
            best = max(best, theta[mk].sum())
    assert theta[chosen].sum() == pytest.approx(best, rel=1e-9)
    if math.isinf(budget):  # one per group, every group
        assert np.count_nonzero(chosen) == np.unique(groups).size


def test_aoi_scores_under_the_knapsack_reach_aois_value(uplinks: list[Any]) -> None:
    """With score = log(AoI value + floor) the learned knapsack selection is worth as much AoI
    value as AoI's own selection, up to the floor per sent message."""
    learned, aoi = PPOKnapsackSelector.from_scorer(_aoi_scorer()), AoI()
    checked = 0
    for up in uplinks:
        f = candidate_features(up)
        if not len(f):
            continue
        mine = learned.select(up)[f.a, f.b, f.h]
        ref = aoi.select(up)[f.a, f.b, f.h]
        assert f.cost[mine].sum() <= up.bandwidth + 1e-9
        assert f.value[mine].sum() >= f.value[ref].sum() - VALUE_FLOOR * np.count_nonzero(mine)
        checked += 1
    assert checked > 10


def test_ppo_requests_where_score_positive(uplinks: list[Any]) -> None:
    w = np.zeros((N_FEATURES, 1))
    w[FEATURES.index("receiver_sees"), 0] = -10.0
    sel = PPOSelector.from_scorer(Scorer([w], [np.array([1.0])], "tanh"))
    for up in uplinks[:10]:
        a, b, h = up.candidates()
        out = sel.select(up)
        np.testing.assert_array_equal(out[a, b, h], ~up.fresh[b, h])
        assert out.sum() == np.count_nonzero(~up.fresh[b, h])


def test_sampling_is_seeded(uplinks: list[Any]) -> None:
    sel = PPOKnapsackSelector.from_scorer(_aoi_scorer(), deterministic=False)
    up = next(u for u in uplinks if len(u.candidates()[0]) > 4)
    sel.reset(7)
    first = [sel.select(up) for _ in range(5)]
    sel.reset(7)
    again = [sel.select(up) for _ in range(5)]
    assert all(np.array_equal(x, y) for x, y in zip(first, again, strict=True))


# --------------------------------------------------------------------------- checkpoints
def _scorer(rng: np.random.Generator, hidden: tuple[int, ...] = (8, 4)) -> Scorer:
    widths = [N_FEATURES, *hidden, 1]
    return Scorer([rng.normal(size=(widths[k], widths[k + 1])) for k in range(len(widths) - 1)],
                  [rng.normal(size=widths[k + 1]) for k in range(len(widths) - 1)],
                  "tanh", -0.7)


def test_checkpoint_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    s = _scorer(rng)
    save_checkpoint(tmp_path / "ck", s, "ppo_knapsack", training={"seed": 3})
    back = load_checkpoint(tmp_path / "ck", "ppo_knapsack")
    x = rng.normal(size=(20, N_FEATURES))
    np.testing.assert_array_equal(back(x), s(x))
    assert back.log_std == -0.7 and back.hidden == (8, 4)
    assert json.loads((tmp_path / "ck" / "meta.json").read_text())["training"] == {"seed": 3}
    # the file names are accepted too
    load_checkpoint(tmp_path / "ck" / "weights.npz", "ppo_knapsack")


class _Exploit:
    """Unpickling this would create a file: the proof that a loader ran code."""

    def __init__(self, target: str) -> None:
        self.target = target

    def __reduce__(self) -> tuple[Any, ...]:
        return (Path.write_text, (Path(self.target), "pwned"))


def test_crafted_checkpoint_cannot_run_code(tmp_path: Path) -> None:
    good = tmp_path / "good"
    save_checkpoint(good, _scorer(np.random.default_rng(1)), "ppo")
    evil = tmp_path / "evil"
    evil.mkdir()
    (evil / "meta.json").write_text((good / "meta.json").read_text())
    marker = tmp_path / "marker.txt"
    payload = np.empty(1, dtype=object)
    payload[0] = _Exploit(str(marker))
    with np.load(good / "weights.npz") as data:
        arrays = {k: data[k] for k in data.files}
    arrays["w0"] = payload  # an object array: stored as a pickle inside the npz
    np.savez(evil / "weights.npz", **arrays)
    assert not marker.exists()
    with pytest.raises(ValueError, match="without unpickling"):
        iknap_policies.make("ppo", path=str(evil))
    assert not marker.exists(), "loading the checkpoint executed pickled code"
    # a pickle file disguised as the weights is refused the same way
    (evil / "weights.npz").write_bytes(pickle.dumps(_Exploit(str(marker))))
    with pytest.raises(ValueError, match="evil"):
        iknap_policies.make("ppo", path=str(evil))
    assert not marker.exists()


def test_bad_checkpoints_are_named(tmp_path: Path) -> None:
    ck = tmp_path / "ck"
    save_checkpoint(ck, _scorer(np.random.default_rng(2)), "ppo")
    with pytest.raises(ValueError, match="not found"):
        iknap_policies.make("ppo", path=str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="trained as 'ppo', not 'ppo_knapsack'"):
        iknap_policies.make("ppo_knapsack", path=str(ck))
    (tmp_path / "old.zip").write_bytes(b"PK")
    with pytest.raises(ValueError, match="SB3 zip"):
        iknap_policies.make("ppo", path=str(tmp_path / "old.zip"))
    meta = json.loads((ck / "meta.json").read_text())
    for key, value, msg in (("features", ["x"], "features"), ("hidden", [8, 5], "layer 1"),
                            ("format", 1, "format"), ("activation", "gelu", "activation"),
                            ("log_std", None, "log_std")):
        (ck / "meta.json").write_text(json.dumps({**meta, key: value}))
        with pytest.raises(ValueError, match=msg):
            iknap_policies.make("ppo", path=str(ck))
    (ck / "meta.json").write_text("{not json")
    with pytest.raises(ValueError, match="JSON"):
        iknap_policies.make("ppo", path=str(ck))
    (ck / "meta.json").write_text(json.dumps(meta))
    with np.load(ck / "weights.npz") as data:
        arrays = {k: data[k] for k in data.files}
    np.savez(ck / "weights.npz", **{**arrays, "w0": arrays["w0"] * np.nan})
    with pytest.raises(ValueError, match="finite"):
        iknap_policies.make("ppo", path=str(ck))
    with pytest.raises(ValueError, match="unknown argument"):
        iknap_policies.make("ppo", checkpoint=str(ck))


# --------------------------------------------------------------------------- evaluation
@pytest.mark.parametrize("size", [(2, 1), (3, 2), (7, 9)])
def test_one_checkpoint_runs_at_every_size(tmp_path: Path, size: tuple[int, int]) -> None:
    n, m = size
    cfg = EnvConfig.from_dict({"n_robots": n, "n_humans": m, "max_time_s": 8, "bandwidth": 3})
    for cls in (PPOKnapsackSelector, PPOSelector):
        ck = save_checkpoint(tmp_path / cls.method, _scorer(np.random.default_rng(4)),
                             cls.method)
        metrics, times = run_selector(cfg, cls(path=ck), EVAL_SEED_BASE)
        assert metrics["budget_violations"] == 0
        if cls is PPOKnapsackSelector:  # planned within the budget: the channel drops nothing
            assert metrics["messages_dropped"] == 0
        assert len(times) > 0
def test_shipped_checkpoints_load_and_run() -> None:
    for method in ("ppo", "ppo_knapsack"):
        folder = shipped_checkpoint(method)
        assert (folder / "weights.npz").is_file() and (folder / "meta.json").is_file(), \
            f"no shipped checkpoint for {method} in {folder}"
        sel = iknap_policies.make(method)
        assert sel.path == str(folder)
        meta = json.loads((folder / "meta.json").read_text())
        assert meta["method"] == method and meta["training"]["timesteps_done"] > 0
    row = run_episode({"n_robots": 3, "n_humans": 4, "max_time_s": 10}, "ppo_knapsack",
                      EVAL_SEED_BASE)
    assert row["error"] == "" and row["budget_violations"] == 0
    row = run_episode({"n_robots": 5, "n_humans": 2, "max_time_s": 10}, "ppo", EVAL_SEED_BASE)
    assert row["error"] == ""
