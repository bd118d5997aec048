"""nav.paths: sample_path gives point_at's values to the last bit, for any arc lengths."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from iknap_env.nav.paths import Paths, point_at, sample_path


def _path(seed: int, k: int) -> Paths:
    rng = np.random.default_rng(seed)
    pts = np.cumsum(rng.uniform(-2.0, 2.0, (k, 2)), axis=0)
    if k > 2:
        pts[1] = pts[0]  # a zero-length segment
    return Paths([pts])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 9),
       s=st.lists(st.floats(-5.0, 40.0, allow_nan=False), min_size=1, max_size=40),
       monotone=st.booleans())
def test_sample_path_equals_point_at(seed: int, k: int, s: list[float], monotone: bool) -> None:
    paths = _path(seed, k)
    pts, arc, count = paths.points[0], paths.arc[0], int(paths.count[0])
    s_arr = np.array(sorted(s) if monotone else s)
    n = s_arr.size
    out = [np.full(n, np.nan) for _ in range(4)]
    sample_path(pts, arc, count, s_arr, n, *out)
    want = np.array([point_at(pts, arc, count, float(v)) for v in s_arr])
    got = np.stack(out, axis=1)
    assert np.array_equal(got, want)  # bit for bit (no tolerance)
