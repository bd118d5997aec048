"""The perception tick's own arithmetic: the RMSE terms equal numpy's figures bit for bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from iknap_env.perception.tick import squared_error_sum, squared_errors


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 12), st.integers(0, 20), st.integers(0, 2**31 - 1))
def test_squared_error_sum_is_the_sum_of_squared_errors(n: int, m: int, seed: int) -> None:
    """What the simulation adds to the belief RMSE: the numpy formula's sum and count."""
    rng = np.random.default_rng(seed)
    mean = rng.normal(0.0, 20.0, (n, m, 4))
    has = rng.random((n, m)) < 0.6
    human = rng.normal(0.0, 20.0, (m, 2))
    want = ((mean[..., 0:2] - human)[has] ** 2).ravel()
    assert np.array_equal(squared_errors(mean, has, human), want)
    total, count = squared_error_sum(mean, has, human)
    assert (np.float64(total).tobytes(), count) == (want.sum().tobytes(), want.size // 2)
