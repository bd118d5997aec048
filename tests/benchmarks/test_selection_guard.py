"""A guard in CI: information, and *which* information is sent, must keep mattering at the
default config (scenario v1), and information in the lifelong scenario (the fast cousin of
``python -m iknap_bench.gate`` and the panel).

24 paired training seeds (never evaluation seeds), mean travel time (less fragile than the
makespan of the slowest of 12 robots), loose thresholds (on these seeds, at the commit that
added the guard: none − unlimited +5.2 s, random pairwise − unlimited +3.8 s, random pairwise −
aoi +1.2 s, aoi at B/4 − at 2B +3.3 s; re-measure with ``python -m iknap_bench.paired_arms --seeds
500:524 none=none unlimited=unlimited@bandwidth=inf ...``; the gate's evaluation seeds are in
docs/scenarios.md, "The gate on world v1"),
so this fails only if a change flattens the world — e.g. sharing stops paying, the budget
stops binding, or the age-of-information selector stops beating random pairwise. It is not a
measurement: figures come from the gate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iknap_bench import run_episode
from iknap_env.config import EnvConfig

SEEDS = range(500, 524)
B = EnvConfig().comm.bandwidth
ARMS = {
    "none": ("none", {}),
    "unlimited": ("unlimited", {"bandwidth": math.inf}),
    "random_pairwise": ("random_pairwise", {}),
    "aoi": ("aoi", {}),
    "aoi@B/4": ("aoi", {"bandwidth": B / 4}),
    "aoi@2B": ("aoi", {"bandwidth": 2 * B}),
}


@pytest.fixture(scope="module")
def travel() -> dict[str, np.ndarray]:
    out = {}
    for arm, (policy, overrides) in ARMS.items():
        rows = [run_episode(overrides, policy, s) for s in SEEDS]
        assert all(r["error"] == "" for r in rows), [r["error"] for r in rows]
        out[arm] = np.array([r["mean_travel_time"] for r in rows])
    return out


def _gap(travel: dict[str, np.ndarray], a: str, b: str) -> float:
    return float(np.mean(travel[a] - travel[b]))


@pytest.mark.statistical
def test_sharing_pays(travel) -> None:
    assert _gap(travel, "none", "unlimited") > 1.0


@pytest.mark.statistical
def test_the_budget_binds_and_the_selection_matters(travel) -> None:
    assert _gap(travel, "random_pairwise", "unlimited") > 0.5
    assert _gap(travel, "random_pairwise", "aoi") > 0.0


@pytest.mark.statistical
def test_bandwidth_matters_to_a_good_selector(travel) -> None:
    assert _gap(travel, "aoi@B/4", "aoi@2B") > 0.5


#: The lifelong scenario's guard: 12 paired training seeds of 120 s, throughput (tasks per
#: robot-hour). On these seeds, at the commit that added it: none 69.6, unlimited 80.8,
#: unlimited − none +11.3 (sd 10.7; 9 of 12 seeds gain); the bound is loose (about 2.7
#: standard errors below that), so it fails only if continuous operation stops rewarding
#: knowledge.
LIFELONG_SEEDS = range(600, 612)
LIFELONG_MIN_GAIN = 3.0


@pytest.fixture(scope="module")
def throughput() -> dict[str, np.ndarray]:
    out = {}
    for arm in ("none", "unlimited"):
        policy, overrides = ARMS[arm]
        rows = [run_episode({"scenario": "lifelong", **overrides}, policy, s)
                for s in LIFELONG_SEEDS]
        assert all(r["error"] == "" for r in rows), [r["error"] for r in rows]
        assert all(r["tasks_completed"] > 0 and not r["timeout"] for r in rows)
        out[arm] = np.array([r["throughput"] for r in rows])
    return out


@pytest.mark.statistical
def test_sharing_pays_in_continuous_operation(throughput) -> None:
    assert _gap(throughput, "unlimited", "none") > LIFELONG_MIN_GAIN
