"""The soak script's malformed actions and its counts line (the soak itself is not run here)."""

from __future__ import annotations

import numpy as np
import pytest

import iknap_env
from iknap_bench import soak


@pytest.mark.parametrize("n_humans", [0, 3])
def test_every_kind_of_bad_action_is_refused_naming_the_agent(n_humans: int) -> None:
    env = iknap_env.parallel_env(n_robots=3, n_humans=n_humans, max_time_s=2.0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    kinds = set()
    for _ in range(200):
        kind, finding = soak.try_invalid_action(env, rng)
        assert finding is None, finding
        kinds.add(kind)
    expected = soak.BAD_ACTION_KINDS if n_humans else soak.SHAPE_KINDS
    assert kinds == set(expected)
    assert env.unwrapped.cycles == 0


def test_an_accepted_bad_action_is_a_finding(monkeypatch) -> None:
    env = iknap_env.parallel_env(n_robots=3, n_humans=3, max_time_s=2.0)
    env.reset(seed=0)
    monkeypatch.setattr(soak, "bad_action", lambda rng, slots: ("short", None))  # valid: None
    kind, finding = soak.try_invalid_action(env, np.random.default_rng(0))
    assert finding is not None and "accepted" in finding


def test_summary_prints_the_counts(capsys) -> None:
    spec = soak.EpisodeSpec(0, 1, "none", {"n_robots": 2})
    outcomes = [soak.Outcome(spec, "ok", invalid_tried=4),
                soak.Outcome(spec, "rejected"),
                soak.Outcome(spec, "ok", invalid_tried=2, invalid_findings=["x accepted"])]
    code = soak.summarize([soak.ChunkReport(0, outcomes, [])], 1.0)
    out = capsys.readouterr().out
    assert "counts: episodes 3, invalid actions tried 6, failures 1" in out
    assert code == 1
