"""Route choice around believed picking workers (iknap_env.nav.planner)."""

from __future__ import annotations

import numpy as np

from iknap_env.nav.planner import believed_blockers, block_grid, blockers_on_path, plan_around
from iknap_env.sim.layout import layout_from_ascii
from tests.sim.test_layout import blocked_samples, path_length

# Two parallel aisles (A: x 3..5, B: x 10..12) between a bottom and a top corridor.
TWO_AISLES = """
..............
..............
xxx..xxxxx..xx
xxx..xxxxx..xx
xxx..xxxxx..xx
xxx..xxxxx..xx
xxx..xxxxx..xx
..............
..............
"""
INFLATE = 0.4  # robot radius + clearance
START, GOAL = np.array([4.0, 1.0]), np.array([4.0, 8.0])
PICKER_A = np.array([[4.0, 4.5]])  # a worker picking in the middle of aisle A
BLOCK_R = 1.0


def min_distance_to(path: np.ndarray, xy: np.ndarray) -> float:
    """Smallest distance from point ``xy`` to the polyline ``path``."""
    best = np.inf
    for a, b in zip(path[:-1], path[1:], strict=True):
        d = b - a
        u = np.clip(np.dot(xy - a, d) / max(np.dot(d, d), 1e-12), 0.0, 1.0)
        best = min(best, float(np.hypot(*(a + u * d - xy))))
    return best


def densify(path: np.ndarray, step: float = 0.05) -> np.ndarray:
    pts = [a + t * (b - a) for a, b in zip(path[:-1], path[1:], strict=True)
           for t in np.linspace(0, 1, max(2, int(np.hypot(*(b - a)) / step)))]
    return np.array(pts)


def test_blockers_on_path_flags_points_near_the_remaining_path() -> None:
    points = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    xy = np.array([
        [5.0, 0.5],  # beside the first leg
        [10.4, 6.0],  # beside the second leg
        [5.0, 3.0],  # too far from both
        [1.0, 0.2],  # beside the first leg but behind the robot
    ])
    robot = np.array([3.0, 0.0])
    got = blockers_on_path(points, 3, robot, 1, xy, 1.0)
    assert got.tolist() == [True, True, False, False]
    # from the start of the path the last one is ahead again
    assert blockers_on_path(points, 3, points[0], 1, xy, 1.0).tolist() == [True, True, False, True]
    # past the corner only the second leg remains
    assert blockers_on_path(points, 3, np.array([10.0, 2.0]), 2, xy, 1.0).tolist() == [
        False, True, False, False]


def test_block_grid_marks_discs_and_leaves_the_input_alone() -> None:
    occ = np.zeros((20, 20), dtype=bool)
    occ[0, :] = True
    res = 0.5
    out = block_grid(occ, res, np.array([[5.0, 5.0]]), 1.2)
    assert not occ[1:].any(), "the input grid was modified"
    assert out[0].all()
    jj, ii = np.nonzero(out[1:])
    centres = np.column_stack([(ii + 0.5) * res, (jj + 1 + 0.5) * res])
    d = np.hypot(*(centres - [5.0, 5.0]).T)
    assert (d < 1.2).all()
    # every cell centre within the radius is marked
    j, i = np.mgrid[0:20, 0:20]
    inside = np.hypot((i + 0.5) * res - 5.0, (j + 0.5) * res - 5.0) < 1.2
    assert out[inside].all()


def test_believed_blockers_are_still_confident_recent_beliefs() -> None:
    mean = np.array([[[1, 1, 0.0, 0.1], [1, 1, 1.0, 0.0], [1, 1, 0.0, 0.0], [1, 1, 0, 0],
                      [1, 1, 0, 0]]], dtype=float)
    sig = np.array([[0.1, 0.1, 2.0, 0.1, 0.1]])
    has = np.array([[True, True, True, True, False]])
    age = np.array([[1.0, 1.0, 1.0, 20.0, 1.0]])
    got = believed_blockers(mean, sig, has, age, 0.3, 0.75, 10.0)
    assert got.tolist() == [[True, False, False, False, False]]


def test_plan_around_takes_the_other_aisle_past_a_believed_picker() -> None:
    layout = layout_from_ascii(TWO_AISLES)
    direct = layout.plan(START, GOAL, INFLATE)
    assert direct is not None
    assert min_distance_to(direct, PICKER_A[0]) < 0.5, "the direct route should use aisle A"
    around = plan_around(layout, START, GOAL, INFLATE, PICKER_A, BLOCK_R)
    assert around is not None
    assert min_distance_to(around, PICKER_A[0]) >= BLOCK_R - layout.resolution
    mid = [p for p in densify(around) if 2.5 < p[1] < 6.5]  # points between the corridors
    assert mid and all(10.0 < x < 12.0 for x, _ in mid), "not through aisle B"
    assert path_length(around) > path_length(direct)
    assert blocked_samples(around, layout.occupancy(INFLATE), layout.resolution) == []


def test_plan_around_with_both_aisles_blocked_is_none() -> None:
    layout = layout_from_ascii(TWO_AISLES)
    both = np.array([[4.0, 4.5], [11.0, 4.5]])
    assert plan_around(layout, START, GOAL, INFLATE, both, BLOCK_R) is None


def test_plan_around_lets_a_robot_leave_a_blocker_disc_it_stands_in() -> None:
    layout = layout_from_ascii(TWO_AISLES)
    start = np.array([4.0, 1.0])
    near = np.array([[4.6, 1.0]])  # the believed picker's disc covers the robot itself
    path = plan_around(layout, start, np.array([13.0, 1.0]), INFLATE, near, 0.8)
    assert path is not None
    np.testing.assert_array_equal(path[0], start)


def test_plan_around_without_blockers_equals_plain_planning() -> None:
    layout = layout_from_ascii(TWO_AISLES)
    np.testing.assert_array_equal(
        plan_around(layout, START, GOAL, INFLATE, np.zeros((0, 2)), BLOCK_R),
        layout.plan(START, GOAL, INFLATE))
