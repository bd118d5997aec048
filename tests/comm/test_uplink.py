"""Uplink helpers selectors call every cycle: equal to their numpy definitions."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from iknap_env.comm.uplink import candidates_kernel, to_other_robots


@settings(max_examples=200, deadline=None)
@given(n=st.integers(0, 7), m=st.integers(0, 6), p=st.floats(0.0, 1.0),
       seed=st.integers(0, 2**31 - 1))
def test_candidates_are_the_nonzeros_of_every_sendable_message(n, m, p, seed) -> None:
    fresh = np.random.default_rng(seed).random((n, m)) < p
    got = candidates_kernel(fresh)
    want = np.nonzero(to_other_robots(fresh))
    assert all(g.dtype == np.int64 and np.array_equal(g, w) for g, w in zip(got, want,
                                                                           strict=True))
