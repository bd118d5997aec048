"""The golden traces locate a change: the first divergent cycle, the field and its values."""

from __future__ import annotations

import numpy as np

from tests import traces
from tests.nav.test_control_kernel import episode_trace

SMALL = {"n_robots": 3, "n_humans": 4, "max_time_s": 10.0}


def _copy(cycles):
    return [{k: np.array(v, copy=True) for k, v in c.items()} for c in cycles]


def test_a_recorded_trace_equals_itself_and_names_the_first_divergent_value(tmp_path) -> None:
    _, _, cycles = episode_trace(SMALL, 0)
    assert len(cycles) > 10
    traces.record("small", cycles, tmp_path)
    assert traces.compare("small", cycles, tmp_path) is None
    # one ulp in one robot's x at cycle 5 and at cycle 7: the message names cycle 5 only
    bumped = _copy(cycles)
    old = float(bumped[5]["pose"][1, 0])
    bumped[5]["pose"][1, 0] = np.nextafter(old, np.inf)
    bumped[7]["speed"][0] += 1.0
    msg = traces.compare("small", bumped, tmp_path)
    assert msg is not None and "first divergence at cycle 5" in msg
    assert f"pose[1, 0] recorded {old!r}, now {float(np.nextafter(old, np.inf))!r}" in msg
    assert "1 of 9 elements differ" in msg and "speed" not in msg


def test_a_large_field_is_located_by_its_fingerprint(tmp_path) -> None:
    _, _, cycles = episode_trace(SMALL, 1)
    traces.record("small", cycles, tmp_path)
    bumped = _copy(cycles)
    assert bumped[3]["beliefs.cov"].size > traces.VALUE_LIMIT  # kept as a fingerprint only
    bumped[3]["beliefs.cov"][0, 0, 0, 0] += 1e-9
    msg = traces.compare("small", bumped, tmp_path)
    assert msg is not None and "cycle 3" in msg and "beliefs.cov" in msg
    assert "fingerprint only" in msg


def test_a_shorter_episode_or_a_new_field_is_named(tmp_path) -> None:
    _, _, cycles = episode_trace(SMALL, 2)
    traces.record("small", cycles, tmp_path)
    msg = traces.compare("small", cycles[:-2], tmp_path)
    assert msg is not None and f"now has {len(cycles) - 2} cycles, recorded {len(cycles)}" in msg
    extra = [{**c, "nav.new_timer": np.zeros(3)} for c in cycles]
    msg = traces.compare("small", extra, tmp_path)
    assert msg is not None and "fields differ: new ['nav.new_timer']" in msg
    assert traces.compare("missing", cycles, tmp_path).startswith("no recorded trace")
