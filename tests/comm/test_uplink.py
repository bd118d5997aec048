"""Uplink helpers selectors call every cycle: equal to their numpy definitions; the fast
constructor the simulation builds each snapshot with."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iknap_env.comm.uplink import Uplink, candidates_kernel, to_other_robots


@settings(max_examples=200, deadline=None)
@given(n=st.integers(0, 7), m=st.integers(0, 6), p=st.floats(0.0, 1.0),
       seed=st.integers(0, 2**31 - 1))
def test_candidates_are_the_nonzeros_of_every_sendable_message(n, m, p, seed) -> None:
    fresh = np.random.default_rng(seed).random((n, m)) < p
    got = candidates_kernel(fresh)
    want = np.nonzero(to_other_robots(fresh))
    assert all(g.dtype == np.int64 and np.array_equal(g, w) for g, w in zip(got, want,
                                                                           strict=True))


def test_build_is_the_constructor() -> None:
    """The snapshot's fast constructor gives the dataclass's object, and its errors."""
    import dataclasses

    import iknap_env

    env = iknap_env.parallel_env(n_robots=3, n_humans=4)
    env.reset(seed=1)
    up = env.unwrapped.uplink()
    values = {f.name: getattr(up, f.name) for f in dataclasses.fields(Uplink)}
    built, made = Uplink.build(**values), Uplink(**values)
    assert type(built) is Uplink and vars(built).keys() == vars(made).keys()
    assert all(vars(built)[k] is vars(made)[k] for k in values)
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.time = 0.0  # type: ignore[misc]
    del values["bandwidth"]
    with pytest.raises(TypeError, match=r"missing fields \['bandwidth'\]"):
        Uplink.build(**values)
    with pytest.raises(TypeError, match=r"unknown fields \['nosuch'\]"):
        Uplink.build(**values, bandwidth=1.0, nosuch=1)
