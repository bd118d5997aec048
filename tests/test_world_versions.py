"""World versions: every published world stays reachable, bit for bit, as a scenario.

Scenario ``v0`` (``iknap_env.scenarios``) must rebuild the first release's world exactly. The digest
below was computed by this file's ``_digest`` with the *code of the first release* (commit
2c4b615, whose defaults were v0) — so a change that alters v0 episodes, even one that keeps
the v1 defaults intact, fails here. Policies with a knapsack are left out on purpose (the
solver became exact for real costs after v0; that is a selector change, not a world change).
"""

from __future__ import annotations

import hashlib
import json

import pytest

from iknap_bench import run_episode
from iknap_bench.studies import load_preset
from iknap_env import scenarios
from iknap_env.config import EnvConfig

V0_DIGEST = "c25069902bb3f52a18ab163bb929ec879a50fb3e51c4acabf6af34bf409e1d49"
KEYS = ["makespan", "mean_travel_time", "collisions", "contacts", "slowdown_time",
        "corner_stops", "hard_stops", "surprises", "messages_delivered", "messages_dropped",
        "bandwidth_used", "belief_rmse"]


def _digest(base: dict) -> str:
    out = {}
    for cfg in [{}, {"n_walls": 8, "latency_s": 0.5}, {"n_robots": 4, "n_humans": 6,
                                                        "bandwidth": 5.0}]:
        for pol in ["none", "random_pairwise", "unlimited"]:
            r = run_episode({**base, **cfg}, pol, 1_000_007)
            out[f"{json.dumps(cfg, sort_keys=True)} {pol}"] = repr([r[k] for k in KEYS])
    return hashlib.sha256(json.dumps(out, sort_keys=True).encode()).hexdigest()


def test_world_v0_reproduces_the_first_release_bit_for_bit() -> None:
    assert _digest({"scenario": "v0"}) == V0_DIGEST


def test_the_v0_scenario_is_the_first_release_overrides_and_v1_the_defaults() -> None:
    v0 = EnvConfig.from_dict({"scenario": "v0"})
    assert (v0.n_robots, v0.n_humans, v0.comm.bandwidth) == (8, 12, 60.0)
    assert (v0.sensors.max_range, v0.nav.corner_stop_s, v0.robots.recovery_s) == (6.0, 2.0, 3.0)
    assert EnvConfig.from_dict({"scenario": "v1"}) == EnvConfig()
    assert scenarios.get("v1").overrides == {}


def test_presets_name_their_scenario(tmp_path) -> None:
    v0 = load_preset("paper_v0")
    assert v0.base["scenario"] == "v0"
    cfg = EnvConfig.from_dict(v0.base)
    assert cfg.n_robots == 8 and cfg.comm.bandwidth == 60.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"seeds": 1, "base": {"scenario": "v9"}, "studies": {}}))
    with pytest.raises(ValueError, match="'scenario' = 'v9' is not a known scenario"):
        load_preset(str(bad))


def test_package_version_agrees_with_pyproject() -> None:
    import re
    from pathlib import Path

    import iknap_env

    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    assert re.search(r'^version = "([^"]+)"', text, re.M).group(1) == iknap_env.__version__
