"""``ray_hit_fraction`` (map-aware CV prediction): its bounding-box prefilter never changes the
answer of the plain slab test over every box, bit for bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from iknap_env.nav.avoidance import ray_hit_fraction


def slab_reference(x0: float, y0: float, dx: float, dy: float, boxes: np.ndarray) -> float:
    """The slab test over every box, without the prefilter (the reference for the kernel)."""
    best = 1.0
    for k in range(boxes.shape[0]):
        t0, t1 = 0.0, best
        ok = True
        for ax in range(2):
            o, d = (x0, dx) if ax == 0 else (y0, dy)
            lo, hi = boxes[k, ax], boxes[k, ax + 2]
            if abs(d) < 1e-12:
                if o < lo or o > hi:
                    ok = False
                    break
            else:
                a, b = (lo - o) / d, (hi - o) / d
                if a > b:
                    a, b = b, a
                t0, t1 = max(t0, a), min(t1, b)
                if t0 > t1:
                    ok = False
                    break
        if ok and t0 < best:
            best = t0
    return best


GRID = st.integers(0, 40).map(lambda k: k * 0.5)  # box edges on a 0.5 m grid (shared edges)
COORD = st.one_of(GRID, st.floats(-1.0, 21.0, allow_nan=False))
DELTA = st.one_of(st.just(0.0), st.sampled_from([1e-13, -1e-13, 0.5, -0.5]),
                  st.floats(-12.0, 12.0, allow_nan=False))


@st.composite
def boxes(draw) -> np.ndarray:
    out = []
    for _ in range(draw(st.integers(1, 8))):
        x0, y0 = draw(GRID), draw(GRID)
        out.append([x0, y0, x0 + draw(st.integers(0, 8)) * 0.5, y0 + draw(st.integers(0, 8)) * 0.5])
    return np.array(out, dtype=np.float64)


@settings(max_examples=400, deadline=None)
@given(COORD, COORD, DELTA, DELTA, boxes())
def test_prefilter_gives_the_slab_answer_bit_for_bit(x0, y0, dx, dy, bx) -> None:
    got = ray_hit_fraction(x0, y0, dx, dy, bx)
    assert got == slab_reference(x0, y0, dx, dy, bx)
    assert np.float64(got).tobytes() == np.float64(slab_reference(x0, y0, dx, dy, bx)).tobytes()


def test_segments_that_start_on_touch_or_cross_a_box() -> None:
    box = np.array([[2.0, 2.0, 4.0, 4.0]])
    assert ray_hit_fraction(0.0, 3.0, 4.0, 0.0, box) == 0.5  # enters at x = 2
    assert ray_hit_fraction(3.0, 3.0, 4.0, 0.0, box) == 0.0  # starts inside
    assert ray_hit_fraction(0.0, 3.0, 2.0, 0.0, box) == 1.0  # ends on the face: t = 1
    assert ray_hit_fraction(0.0, 4.0, 6.0, 0.0, box) == 1.0 / 3.0  # grazes the top edge
    assert ray_hit_fraction(0.0, 5.0, 6.0, 0.0, box) == 1.0  # passes above
