"""iknap_env.summation: sums that must give numpy's figures to the last bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from iknap_env.summation import pairwise_sum


@settings(max_examples=300, deadline=None)
@given(arrays(np.float64, st.integers(0, 3000),
              elements=st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)))
def test_pairwise_sum_is_numpys_sum(a: np.ndarray) -> None:
    """Every length (< 8, one block of <= 128, recursive halves), any signs, -0.0 included:
    ``a.sum()`` to the last bit."""
    assert np.float64(pairwise_sum(a)).tobytes() == a.sum().tobytes()


def test_pairwise_sum_of_negative_zeros_and_block_edges() -> None:
    for n in (0, 1, 7, 8, 9, 128, 129, 136, 1000):
        assert np.float64(pairwise_sum(np.full(n, -0.0))).tobytes() == np.float64(0.0).tobytes()
        a = np.random.default_rng(n).normal(0.0, 1e3, n)
        assert np.float64(pairwise_sum(a)).tobytes() == a.sum().tobytes()
