"""The bounds that let the speed caps skip work: the reach bound (``nav.avoidance._reach``)
that skips far bodies, and the geodesic row bound (``sim.layout.row_lower_bound``) that
skips rows.

The tracked-worker rule leaves out a worker, and the robot rule a higher-priority robot, when
the bound says it cannot come within the check's radius within the horizon. That is only
safe if the full check, stepped through every time step, indeed finds no conflict for every
body the bound skips: checked here on random paths, robot offsets from the path, speeds and
bodies placed just beyond the bound, against the un-skipped computation (``_first_conflict``
for workers; the robot rule's step loop, written out, for robots).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from iknap_env.config import EnvConfig
from iknap_env.nav.avoidance import (
    AvoidanceParams,
    ConflictCheck,
    PathAhead,
    Predictions,
    _first_conflict,
    _reach,
)
from iknap_env.nav.paths import point_at
from iknap_env.sim.layout import dijkstra_row, row_lower_bound

P = AvoidanceParams.from_config(EnvConfig())
N_T = int(P.horizon_s / P.dt_pred) + 1
T_END = (N_T - 1) * P.dt_pred

coord = st.floats(0.0, 30.0)


@st.composite
def paths(draw: st.DrawFn) -> PathAhead:
    """A polyline of 2-5 waypoints, the robot's progress on it and the robot up to 0.5 m off
    the path's point there."""
    k = draw(st.integers(2, 5))
    pts = np.array([[draw(coord), draw(coord)] for _ in range(k)])
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    s0 = draw(st.floats(0.0, 1.0)) * arc[-1]
    sx, sy, _, _ = point_at(pts, arc, k, s0)
    ang, off = draw(st.floats(0.0, 2 * math.pi)), draw(st.floats(0.0, 0.5))
    return PathAhead(pts, arc, k, s0, float(arc[-1]), sx + off * math.cos(ang),
                     sy + off * math.sin(ang))


@st.composite
def body_beyond(draw: st.DrawFn, path: PathAhead, reach: float,
                extra: float) -> tuple[np.ndarray, np.ndarray]:
    """A body (position, velocity) whose distance to the robot is just above the bound, most
    often walking straight at the robot (the case the bound must survive)."""
    u = draw(st.floats(0.0, 2.5))
    bearing = draw(st.floats(0.0, 2 * math.pi))
    heading = bearing + math.pi + draw(st.sampled_from([0.0, 0.0, 0.0]) | st.floats(-3.2, 3.2))
    d = reach + u * T_END + extra + draw(st.floats(1e-4, 0.3))
    pos = np.array([path.x + d * math.cos(bearing), path.y + d * math.sin(bearing)])
    return pos, np.array([u * math.cos(heading), u * math.sin(heading)])


@settings(max_examples=300, deadline=None)
@given(data=st.data(), path=paths(), v0=st.floats(0.0, P.v_max), picking=st.booleans(),
       sig_p=st.floats(0.0, 0.5), sig_v=st.floats(0.0, 1.0))
def test_a_worker_beyond_reach_conflicts_in_no_check(data: st.DataObject, path: PathAhead,
                                                     v0: float, picking: bool, sig_p: float,
                                                     sig_v: float) -> None:
    R0 = P.robot_radius + P.human_radius + P.safety_margin
    sig_big = max(P.prediction_sigma_cap, P.anticipation_sigma_cap)
    reach = _reach(path, max(abs(v0), P.v_max), T_END, R0 + P.k_sigma * sig_big)
    extra = P.picking_extra if picking else 0.0
    pos, vel = data.draw(body_beyond(path, reach, extra))
    pred = Predictions(np.array([[pos[0], pos[1], vel[0], vel[1]]]), np.array([sig_p]),
                       np.array([sig_v]), np.array([True]), np.array([P.horizon_s]),
                       np.array([extra]))
    chk = ConflictCheck(N_T, P.dt_pred, R0, P.k_sigma, P.robot_radius + P.human_radius,
                        P.behind_tolerance)
    scratch = np.empty((6, N_T))
    for level in range(P.speed_levels + 1):
        v_c = P.v_max * level / P.speed_levels
        for cap in (P.prediction_sigma_cap, P.anticipation_sigma_cap):
            d, _ = _first_conflict(path, v0, v_c, P.decel, pred, chk, scratch, cap)
            assert d == -1.0, (v_c, cap, d)


@settings(max_examples=300, deadline=None)
@given(data=st.data(), path=paths())
def test_a_robot_beyond_reach_is_never_within_the_robot_radius(data: st.DataObject,
                                                               path: PathAhead) -> None:
    R = 2 * P.robot_radius + P.safety_margin
    pos, vel = data.draw(body_beyond(path, _reach(path, P.v_max, T_END, R), 0.0))
    for k in range(N_T):  # the robot rule's positions, step by step
        t = k * P.dt_pred
        if k == 0:
            rx, ry = path.x, path.y
        else:
            s = min(path.s0 + P.v_max * k * P.dt_pred, path.path_len)
            rx, ry, _, _ = point_at(path.points, path.arc, path.n_points, s)
        dx, dy = pos[0] + vel[0] * t - rx, pos[1] + vel[1] * t - ry
        assert dx * dx + dy * dy >= R * R, (k, math.sqrt(dx * dx + dy * dy), R)


def test_the_bound_is_tight_enough_to_matter() -> None:
    """A body just inside the no-offset bound of a straight path can conflict: the bound is not
    vacuous (it would skip nothing if it were far too large), and a robot driving straight at a
    standing worker at the bound's distance minus a margin is capped."""
    pts = np.array([[0.0, 0.0], [30.0, 0.0]])
    path = PathAhead(pts, np.array([0.0, 30.0]), 2, 0.0, 30.0, 0.0, 0.0)
    R0 = P.robot_radius + P.human_radius + P.safety_margin
    reach = _reach(path, P.v_max, T_END, R0)
    assert reach < P.v_max * T_END + R0 + 1e-5
    x = reach - 0.05  # standing on the path, just inside the bound
    pred = Predictions(np.array([[x, 0.0, 0.0, 0.0]]), np.array([0.0]), np.array([0.0]),
                       np.array([True]), np.array([P.horizon_s]), np.array([0.0]))
    chk = ConflictCheck(N_T, P.dt_pred, R0, 0.0, P.robot_radius + P.human_radius,
                        P.behind_tolerance)
    d, _ = _first_conflict(path, P.v_max, P.v_max, P.decel, pred, chk, np.empty((6, N_T)), 1.0)
    assert d > 0.0


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), ny=st.integers(1, 12), nx=st.integers(1, 12),
       density=st.floats(0.0, 0.6))
def test_no_geodesic_row_value_is_below_the_row_bound(seed: int, ny: int, nx: int,
                                                      density: float) -> None:
    """The blind-spot rule computes no row for a worker the bound puts out of its reach:
    every finite value of a geodesic row is at least ``row_lower_bound`` (random coarse grids,
    every source and target cell; the row as stored, in float32), and the bound is within
    rounding of a free grid's diagonal-then-straight distance."""
    free = np.random.default_rng(seed).random((ny, nx)) >= density
    row = np.empty(ny * nx)
    for src in range(ny * nx):
        if not free.flat[src]:
            continue
        dijkstra_row(free, src, row)
        stored = row.astype(np.float32)
        for c in range(ny * nx):
            if np.isfinite(stored[c]):
                assert float(stored[c]) >= row_lower_bound(src, c, nx), (src, c, stored[c])
    open_row = np.empty(ny * nx)
    dijkstra_row(np.ones((ny, nx), dtype=bool), 0, open_row)
    corner = ny * nx - 1
    assert open_row[corner] - row_lower_bound(0, corner, nx) < 1e-5
