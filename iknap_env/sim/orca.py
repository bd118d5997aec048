"""ORCA -- Optimal Reciprocal Collision Avoidance, in numba.

A port of the RVO2 library's velocity computation (van den Berg, Guy, Lin, Manocha,
"Reciprocal n-body collision avoidance", ISRR 2011; RVO2 ``Agent::computeNewVelocity``,
``linearProgram1/2/3``) to ``@numba.njit`` functions that update *all* agents of a crowd in
one call.

Why hand-written: no well-kept, clearly licensed ORCA package exists for Python.  The
``pyrvo`` binding states no licence and pulls ~180 MB of packages, ``Python-RVO2`` is not on
PyPI (it must be built from a git checkout), and ``pysocialforce`` implements a different
model and is ~1000x slower.  The algorithm itself is short, so it is reproduced here.

Conventions and units
---------------------
* Positions in metres [m], velocities in metres per second [m/s], times in seconds [s].
* An ORCA half-plane ("line") is a point ``p`` and a unit direction ``d``; a velocity ``v``
  is *permitted* when ``det(d, p - v) <= 0``, i.e. ``v`` lies on the left of the directed
  line (RVO2 convention).
* Agents ``0 .. n_active-1`` are *active*: their new velocities are computed and they avoid
  each other reciprocally (each takes responsibility 0.5).  Agents ``n_active .. n-1`` are
  *passive* (e.g. robots that do not yield to humans): they are avoided with responsibility
  1.0 and their velocities are not computed.
* Static obstacles: RVO2 polygon obstacles.  Axis-aligned boxes ``(xmin, ymin, xmax, ymax)``
  are converted by :func:`boxes_to_obstacles` into closed convex polygons with counter-
  clockwise vertices (the RVO2 convention: an agent is outside when it lies on the right of
  every edge), and handled exactly as in RVO2 (vertex/edge collision lines, leg/cut-off
  projections, "already covered" test, foreign legs).  RVO2's obstacle k-d tree is replaced
  by a brute-force query with a per-polygon bounding-box pre-filter; both return the same
  neighbour set (edges within ``(obstacle_time_horizon * max_speed + radius)`` of the agent
  that face it), sorted by distance as in RVO2.  Agent neighbours are the ``max_neighbors``
  closest agents within ``neighbor_dist`` (also as RVO2's k-d tree query).
* Everything is float64 and serial, hence deterministic.

Public API: :func:`orca_velocities` (all agents at once), :func:`orca_lines` and
:func:`solve_orca_lp` (inspection/tests), :func:`boxes_to_obstacles`,
:func:`polygons_to_obstacles`; numba building blocks ``orca_lines_nb``/``solve_lp_nb``/
``orca_velocities_nb`` for other njit kernels (e.g. the crowd model).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

RVO_EPSILON: float = 1e-5
"""Parallel-line tolerance of the linear programs (as RVO2's ``RVO_EPSILON``)."""


class Obstacles(NamedTuple):
    """RVO2 obstacle vertices of a set of closed polygons (flattened).

    Attributes:
        point: float64 [P, 2] vertex positions [m].
        unit_dir: float64 [P, 2] unit vector from each vertex to the next vertex.
        next_idx: int64 [P] index of the next vertex of the same polygon.
        prev_idx: int64 [P] index of the previous vertex of the same polygon.
        convex: bool [P] vertex is convex (always True for boxes).
        poly_start: int64 [K + 1] polygon ``k`` owns vertices ``poly_start[k]:poly_start[k+1]``.
        poly_aabb: float64 [K, 4] polygon bounding boxes (xmin, ymin, xmax, ymax) [m].
    """

    point: np.ndarray
    unit_dir: np.ndarray
    next_idx: np.ndarray
    prev_idx: np.ndarray
    convex: np.ndarray
    poly_start: np.ndarray
    poly_aabb: np.ndarray


class OrcaParams(NamedTuple):
    """ORCA's parameters (SI units; built by :meth:`build`, which coerces the types the
    kernels are compiled for)."""

    time_horizon: float  # [s] agent-agent horizon tau
    obstacle_time_horizon: float  # [s] agent-obstacle horizon
    neighbor_dist: float  # [m] agent neighbour range
    max_neighbors: int  # at most this many nearest agents are considered
    dt: float  # [s] simulation step (the already-colliding case, as in RVO2)

    @classmethod
    def build(cls, time_horizon: float, obstacle_time_horizon: float, neighbor_dist: float,
              max_neighbors: int, dt: float) -> OrcaParams:
        return cls(time_horizon=float(time_horizon),
                   obstacle_time_horizon=float(obstacle_time_horizon),
                   neighbor_dist=float(neighbor_dist), max_neighbors=int(max_neighbors),
                   dt=float(dt))


class OrcaScratch(NamedTuple):
    """Work arrays of :func:`orca_lines_nb` and :func:`solve_lp_nb` (:func:`orca_scratch`)."""

    lp: np.ndarray  # [L, 2] line points
    ld: np.ndarray  # [L, 2] line directions
    proj_p: np.ndarray  # [L, 2] LP projection points
    proj_d: np.ndarray  # [L, 2] LP projection directions
    ob_idx: np.ndarray  # int64 obstacle edge indices, sorted by distance
    ob_dist: np.ndarray  # their squared distances
    nb_idx: np.ndarray  # int64 neighbour indices, sorted by distance
    nb_dist: np.ndarray  # their squared distances


def polygons_to_obstacles(polygons: list[np.ndarray]) -> Obstacles:
    """Build RVO2 obstacle data from polygons given as counter-clockwise vertex arrays [V, 2].

    Two-vertex "polygons" are treated as line-segment obstacles (both vertices convex), as in
    RVO2's ``addObstacle``.
    """
    points: list[np.ndarray] = []
    nxt: list[int] = []
    prv: list[int] = []
    convex: list[bool] = []
    starts = [0]
    aabbs: list[list[float]] = []
    for poly in polygons:
        v = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
        nv = v.shape[0]
        if nv < 2:
            raise ValueError("an obstacle needs at least 2 vertices")
        base = starts[-1]
        for i in range(nv):
            points.append(v[i])
            nxt.append(base + (i + 1) % nv)
            prv.append(base + (i - 1) % nv)
            if nv == 2:
                convex.append(True)
            else:
                a, b, c = v[(i - 1) % nv], v[i], v[(i + 1) % nv]
                # RVO2 leftOf(a, b, c) = det(a - c, b - a) >= 0
                left = (a[0] - c[0]) * (b[1] - a[1]) - (a[1] - c[1]) * (b[0] - a[0])
                convex.append(bool(left >= 0.0))
        starts.append(base + nv)
        aabbs.append([v[:, 0].min(), v[:, 1].min(), v[:, 0].max(), v[:, 1].max()])
    if points:
        point = np.array(points, dtype=np.float64)
    else:
        point = np.zeros((0, 2), dtype=np.float64)
    next_idx = np.array(nxt, dtype=np.int64)
    unit_dir = np.zeros_like(point)
    if len(point):
        edge = point[next_idx] - point
        norm = np.linalg.norm(edge, axis=1)
        if np.any(norm <= 0.0):
            raise ValueError("degenerate obstacle edge of zero length")
        unit_dir = edge / norm[:, None]
    return Obstacles(
        point=point,
        unit_dir=np.ascontiguousarray(unit_dir),
        next_idx=next_idx,
        prev_idx=np.array(prv, dtype=np.int64),
        convex=np.array(convex, dtype=np.bool_),
        poly_start=np.array(starts, dtype=np.int64),
        poly_aabb=np.array(aabbs, dtype=np.float64).reshape(-1, 4),
    )


def boxes_to_obstacles(boxes: np.ndarray) -> Obstacles:
    """Convert axis-aligned boxes ``float [K, 4] = (xmin, ymin, xmax, ymax)`` [m] to obstacles.

    Each box becomes a convex 4-gon with counter-clockwise vertices.
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if np.any(b[:, 2] <= b[:, 0]) or np.any(b[:, 3] <= b[:, 1]):
        raise ValueError("boxes must satisfy xmin < xmax and ymin < ymax")
    polys = [
        np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64) for x0, y0, x1, y1 in b
    ]
    return polygons_to_obstacles(polys)


# --------------------------------------------------------------------------------------
# Linear programs (RVO2 linearProgram1/2/3).  Lines are arrays lp [L, 2] (points) and
# ld [L, 2] (unit directions); only the first ``n`` rows are used.
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _lp1(
    lp: np.ndarray,
    ld: np.ndarray,
    line_no: int,
    radius: float,
    optx: float,
    opty: float,
    direction_opt: bool,
) -> tuple[bool, float, float]:
    """Optimise on line ``line_no`` subject to lines ``0..line_no-1`` and |v| <= radius."""
    px = lp[line_no, 0]
    py = lp[line_no, 1]
    dx = ld[line_no, 0]
    dy = ld[line_no, 1]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        # Max-speed circle fully invalidates line line_no.
        return False, 0.0, 0.0
    sq = math.sqrt(disc)
    t_left = -dot - sq
    t_right = -dot + sq
    for i in range(line_no):
        denom = dx * ld[i, 1] - dy * ld[i, 0]
        numer = ld[i, 0] * (py - lp[i, 1]) - ld[i, 1] * (px - lp[i, 0])
        if abs(denom) <= RVO_EPSILON:
            # Lines line_no and i are (almost) parallel.
            if numer < 0.0:
                return False, 0.0, 0.0
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)  # line i bounds line line_no on the right
        else:
            t_left = max(t_left, t)  # line i bounds line line_no on the left
        if t_left > t_right:
            return False, 0.0, 0.0
    if direction_opt:
        if optx * dx + opty * dy > 0.0:
            return True, px + t_right * dx, py + t_right * dy
        return True, px + t_left * dx, py + t_left * dy
    t = dx * (optx - px) + dy * (opty - py)
    if t < t_left:
        t = t_left
    elif t > t_right:
        t = t_right
    return True, px + t * dx, py + t * dy


@numba.njit(cache=True)
def _lp2(
    lp: np.ndarray,
    ld: np.ndarray,
    n: int,
    radius: float,
    optx: float,
    opty: float,
    direction_opt: bool,
) -> tuple[int, float, float]:
    """Solve the 2-D LP; returns (index of the first failing line or ``n``, vx, vy)."""
    if direction_opt:
        rx = optx * radius
        ry = opty * radius
    elif optx * optx + opty * opty > radius * radius:
        nrm = math.sqrt(optx * optx + opty * opty)
        rx = optx / nrm * radius
        ry = opty / nrm * radius
    else:
        rx = optx
        ry = opty
    for i in range(n):
        if ld[i, 0] * (lp[i, 1] - ry) - ld[i, 1] * (lp[i, 0] - rx) > 0.0:
            ok, nx, ny = _lp1(lp, ld, i, radius, optx, opty, direction_opt)
            if not ok:
                return i, rx, ry
            rx = nx
            ry = ny
    return n, rx, ry


@numba.njit(cache=True)
def _lp3(
    lp: np.ndarray,
    ld: np.ndarray,
    n: int,
    n_obst: int,
    begin: int,
    radius: float,
    rx: float,
    ry: float,
    proj_p: np.ndarray,
    proj_d: np.ndarray,
) -> tuple[float, float]:
    """Infeasible case: minimise the maximum violation of the agent lines (obstacle lines hard)."""
    distance = 0.0
    for i in range(begin, n):
        dix = ld[i, 0]
        diy = ld[i, 1]
        if dix * (lp[i, 1] - ry) - diy * (lp[i, 0] - rx) > distance:
            for k in range(n_obst):
                proj_p[k, 0] = lp[k, 0]
                proj_p[k, 1] = lp[k, 1]
                proj_d[k, 0] = ld[k, 0]
                proj_d[k, 1] = ld[k, 1]
            k = n_obst
            for j in range(n_obst, i):
                djx = ld[j, 0]
                djy = ld[j, 1]
                determinant = dix * djy - diy * djx
                if abs(determinant) <= RVO_EPSILON:
                    if dix * djx + diy * djy > 0.0:
                        continue  # same direction
                    ptx = 0.5 * (lp[i, 0] + lp[j, 0])
                    pty = 0.5 * (lp[i, 1] + lp[j, 1])
                else:
                    s = (djx * (lp[i, 1] - lp[j, 1]) - djy * (lp[i, 0] - lp[j, 0])) / determinant
                    ptx = lp[i, 0] + s * dix
                    pty = lp[i, 1] + s * diy
                ddx = djx - dix
                ddy = djy - diy
                nrm = math.sqrt(ddx * ddx + ddy * ddy)
                if nrm <= 0.0:
                    continue
                proj_p[k, 0] = ptx
                proj_p[k, 1] = pty
                proj_d[k, 0] = ddx / nrm
                proj_d[k, 1] = ddy / nrm
                k += 1
            fail, nx, ny = _lp2(proj_p, proj_d, k, radius, -diy, dix, True)
            if fail >= k:
                # Otherwise (floating-point trouble only) keep the current result.
                rx = nx
                ry = ny
            distance = dix * (lp[i, 1] - ry) - diy * (lp[i, 0] - rx)
    return rx, ry


# inlined into the crowd kernel's loop over the humans, like orca_lines_nb: called once
# per human and tick, the calls cost the kernel about a tenth of its time
@numba.njit(cache=True, inline="always")
def solve_lp_nb(
    lp: np.ndarray,
    ld: np.ndarray,
    n: int,
    n_obst: int,
    max_speed: float,
    prefx: float,
    prefy: float,
    proj_p: np.ndarray,
    proj_d: np.ndarray,
) -> tuple[float, float, bool]:
    """RVO2's LP2 then (if infeasible) LP3.  Returns (vx, vy, lp2_feasible)."""
    fail, rx, ry = _lp2(lp, ld, n, max_speed, prefx, prefy, False)
    if fail < n:
        rx, ry = _lp3(lp, ld, n, n_obst, fail, max_speed, rx, ry, proj_p, proj_d)
        return rx, ry, False
    return rx, ry, True


# --------------------------------------------------------------------------------------
# ORCA line construction (RVO2 Agent::computeNewVelocity).
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _dist_sq_point_segment(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float
) -> float:
    """Squared distance [m^2] from point c to segment a-b."""
    ex = bx - ax
    ey = by - ay
    r = ((cx - ax) * ex + (cy - ay) * ey) / (ex * ex + ey * ey)
    if r < 0.0:
        return (cx - ax) ** 2 + (cy - ay) ** 2
    if r > 1.0:
        return (cx - bx) ** 2 + (cy - by) ** 2
    qx = ax + r * ex
    qy = ay + r * ey
    return (cx - qx) ** 2 + (cy - qy) ** 2


# inlined into the crowd kernel's loop over the humans (see solve_lp_nb)
@numba.njit(cache=True, inline="always")
def orca_lines_nb(
    i: int,
    pos: np.ndarray,
    vel: np.ndarray,
    radius: np.ndarray,
    max_speed: np.ndarray,
    n_active: int,
    obstacles: Obstacles,
    params: OrcaParams,
    work: OrcaScratch,
) -> tuple[int, int]:
    """Fill ``work.lp``/``work.ld`` with agent ``i``'s ORCA lines; returns (n_lines,
    n_obstacle_lines)."""
    o_point = obstacles.point
    o_dir = obstacles.unit_dir
    o_next = obstacles.next_idx
    o_prev = obstacles.prev_idx
    o_convex = obstacles.convex
    poly_start = obstacles.poly_start
    poly_aabb = obstacles.poly_aabb
    time_horizon = params.time_horizon
    obstacle_time_horizon = params.obstacle_time_horizon
    neighbor_dist = params.neighbor_dist
    max_neighbors = params.max_neighbors
    dt = params.dt
    lp = work.lp
    ld = work.ld
    ob_idx = work.ob_idx
    ob_dist = work.ob_dist
    nb_idx = work.nb_idx
    nb_dist = work.nb_dist
    px = pos[i, 0]
    py = pos[i, 1]
    vx = vel[i, 0]
    vy = vel[i, 1]
    r = radius[i]
    r_sq = r * r

    # ---- obstacle neighbours (sorted by distance, as RVO2) ----
    n_ob = 0
    if obstacle_time_horizon > 0.0:
        rng_o = obstacle_time_horizon * max_speed[i] + r
        rng_o_sq = rng_o * rng_o
        for k in range(poly_aabb.shape[0]):
            gx = max(poly_aabb[k, 0] - px, 0.0, px - poly_aabb[k, 2])
            gy = max(poly_aabb[k, 1] - py, 0.0, py - poly_aabb[k, 3])
            if gx * gx + gy * gy >= rng_o_sq:
                continue
            for e in range(poly_start[k], poly_start[k + 1]):
                e2 = o_next[e]
                ax = o_point[e, 0]
                ay = o_point[e, 1]
                bx = o_point[e2, 0]
                by = o_point[e2, 1]
                # leftOf(a, b, p) = det(a - p, b - a); agent must be on the right (< 0).
                left = (ax - px) * (by - ay) - (ay - py) * (bx - ax)
                if left >= 0.0:
                    continue
                d_sq = _dist_sq_point_segment(ax, ay, bx, by, px, py)
                if d_sq >= rng_o_sq:
                    continue
                j = n_ob
                while j > 0 and d_sq < ob_dist[j - 1]:
                    ob_dist[j] = ob_dist[j - 1]
                    ob_idx[j] = ob_idx[j - 1]
                    j -= 1
                ob_dist[j] = d_sq
                ob_idx[j] = e
                n_ob += 1

    n_lines = 0
    inv_th_o = 1.0 / obstacle_time_horizon if obstacle_time_horizon > 0.0 else 0.0
    for q in range(n_ob):
        o1 = ob_idx[q]
        o2 = o_next[o1]
        rp1x = o_point[o1, 0] - px
        rp1y = o_point[o1, 1] - py
        rp2x = o_point[o2, 0] - px
        rp2y = o_point[o2, 1] - py

        # Already covered by previous obstacle lines?
        covered = False
        for j in range(n_lines):
            c1 = ld[j, 1] * (inv_th_o * rp1x - lp[j, 0]) - ld[j, 0] * (inv_th_o * rp1y - lp[j, 1])
            c2 = ld[j, 1] * (inv_th_o * rp2x - lp[j, 0]) - ld[j, 0] * (inv_th_o * rp2y - lp[j, 1])
            # det(a, d) = a.x * d.y - a.y * d.x
            if c1 - inv_th_o * r >= -RVO_EPSILON and c2 - inv_th_o * r >= -RVO_EPSILON:
                covered = True
                break
        if covered:
            continue

        dist_sq1 = rp1x * rp1x + rp1y * rp1y
        dist_sq2 = rp2x * rp2x + rp2y * rp2y
        ovx = o_point[o2, 0] - o_point[o1, 0]
        ovy = o_point[o2, 1] - o_point[o1, 1]
        s = (-rp1x * ovx - rp1y * ovy) / (ovx * ovx + ovy * ovy)
        dlx = -rp1x - s * ovx
        dly = -rp1y - s * ovy
        dist_sq_line = dlx * dlx + dly * dly

        if s < 0.0 and dist_sq1 <= r_sq:
            # Collision with left vertex.
            if o_convex[o1] and dist_sq1 > 0.0:
                nrm = math.sqrt(dist_sq1)
                lp[n_lines, 0] = 0.0
                lp[n_lines, 1] = 0.0
                ld[n_lines, 0] = -rp1y / nrm
                ld[n_lines, 1] = rp1x / nrm
                n_lines += 1
            continue
        elif s > 1.0 and dist_sq2 <= r_sq:
            # Collision with right vertex (unless the neighbouring edge handles it).
            if o_convex[o2] and rp2x * o_dir[o2, 1] - rp2y * o_dir[o2, 0] >= 0.0 and dist_sq2 > 0.0:
                nrm = math.sqrt(dist_sq2)
                lp[n_lines, 0] = 0.0
                lp[n_lines, 1] = 0.0
                ld[n_lines, 0] = -rp2y / nrm
                ld[n_lines, 1] = rp2x / nrm
                n_lines += 1
            continue
        elif s >= 0.0 and s < 1.0 and dist_sq_line <= r_sq:
            # Collision with obstacle segment.
            lp[n_lines, 0] = 0.0
            lp[n_lines, 1] = 0.0
            ld[n_lines, 0] = -o_dir[o1, 0]
            ld[n_lines, 1] = -o_dir[o1, 1]
            n_lines += 1
            continue

        # No collision: compute legs.
        if s < 0.0 and dist_sq_line <= r_sq:
            # Obliquely viewed: left vertex defines the velocity obstacle.
            if not o_convex[o1]:
                continue
            o2 = o1
            leg1 = math.sqrt(dist_sq1 - r_sq)
            llx = (rp1x * leg1 - rp1y * r) / dist_sq1
            lly = (rp1x * r + rp1y * leg1) / dist_sq1
            rlx = (rp1x * leg1 + rp1y * r) / dist_sq1
            rly = (-rp1x * r + rp1y * leg1) / dist_sq1
        elif s > 1.0 and dist_sq_line <= r_sq:
            # Obliquely viewed: right vertex defines the velocity obstacle.
            if not o_convex[o2]:
                continue
            o1 = o2
            leg2 = math.sqrt(dist_sq2 - r_sq)
            llx = (rp2x * leg2 - rp2y * r) / dist_sq2
            lly = (rp2x * r + rp2y * leg2) / dist_sq2
            rlx = (rp2x * leg2 + rp2y * r) / dist_sq2
            rly = (-rp2x * r + rp2y * leg2) / dist_sq2
        else:
            # Usual situation.
            if o_convex[o1]:
                leg1 = math.sqrt(dist_sq1 - r_sq)
                llx = (rp1x * leg1 - rp1y * r) / dist_sq1
                lly = (rp1x * r + rp1y * leg1) / dist_sq1
            else:
                llx = -o_dir[o1, 0]
                lly = -o_dir[o1, 1]
            if o_convex[o2]:
                leg2 = math.sqrt(dist_sq2 - r_sq)
                rlx = (rp2x * leg2 + rp2y * r) / dist_sq2
                rly = (-rp2x * r + rp2y * leg2) / dist_sq2
            else:
                rlx = o_dir[o1, 0]
                rly = o_dir[o1, 1]

        # Legs never point into a neighbouring edge at a convex vertex.
        left_nb = o_prev[o1]
        left_foreign = False
        right_foreign = False
        # det(leftLeg, -leftNeighbor.unitDir) >= 0
        if o_convex[o1] and llx * (-o_dir[left_nb, 1]) - lly * (-o_dir[left_nb, 0]) >= 0.0:
            llx = -o_dir[left_nb, 0]
            lly = -o_dir[left_nb, 1]
            left_foreign = True
        # det(rightLeg, obstacle2.unitDir) <= 0
        if o_convex[o2] and rlx * o_dir[o2, 1] - rly * o_dir[o2, 0] <= 0.0:
            rlx = o_dir[o2, 0]
            rly = o_dir[o2, 1]
            right_foreign = True

        # Cut-off centres.
        lcx = inv_th_o * (o_point[o1, 0] - px)
        lcy = inv_th_o * (o_point[o1, 1] - py)
        rcx = inv_th_o * (o_point[o2, 0] - px)
        rcy = inv_th_o * (o_point[o2, 1] - py)
        cvx = rcx - lcx
        cvy = rcy - lcy
        same = o1 == o2
        if same:
            t = 0.5
        else:
            t = ((vx - lcx) * cvx + (vy - lcy) * cvy) / (cvx * cvx + cvy * cvy)
        t_left = (vx - lcx) * llx + (vy - lcy) * lly
        t_right = (vx - rcx) * rlx + (vy - rcy) * rly

        if (t < 0.0 and t_left < 0.0) or (same and t_left < 0.0 and t_right < 0.0):
            # Project on left cut-off circle.
            wx = vx - lcx
            wy = vy - lcy
            nrm = math.sqrt(wx * wx + wy * wy)
            if nrm <= 0.0:
                continue
            ux = wx / nrm
            uy = wy / nrm
            ld[n_lines, 0] = uy
            ld[n_lines, 1] = -ux
            lp[n_lines, 0] = lcx + r * inv_th_o * ux
            lp[n_lines, 1] = lcy + r * inv_th_o * uy
            n_lines += 1
            continue
        elif t > 1.0 and t_right < 0.0:
            # Project on right cut-off circle.
            wx = vx - rcx
            wy = vy - rcy
            nrm = math.sqrt(wx * wx + wy * wy)
            if nrm <= 0.0:
                continue
            ux = wx / nrm
            uy = wy / nrm
            ld[n_lines, 0] = uy
            ld[n_lines, 1] = -ux
            lp[n_lines, 0] = rcx + r * inv_th_o * ux
            lp[n_lines, 1] = rcy + r * inv_th_o * uy
            n_lines += 1
            continue

        # Project on left leg, right leg or cut-off line, whichever is closest.
        inf = np.inf
        if t < 0.0 or t > 1.0 or same:
            d_cut = inf
        else:
            d_cut = (vx - (lcx + t * cvx)) ** 2 + (vy - (lcy + t * cvy)) ** 2
        if t_left < 0.0:
            d_left = inf
        else:
            d_left = (vx - (lcx + t_left * llx)) ** 2 + (vy - (lcy + t_left * lly)) ** 2
        if t_right < 0.0:
            d_right = inf
        else:
            d_right = (vx - (rcx + t_right * rlx)) ** 2 + (vy - (rcy + t_right * rly)) ** 2

        if d_cut <= d_left and d_cut <= d_right:
            dx = -o_dir[o1, 0]
            dy = -o_dir[o1, 1]
            ld[n_lines, 0] = dx
            ld[n_lines, 1] = dy
            lp[n_lines, 0] = lcx + r * inv_th_o * (-dy)
            lp[n_lines, 1] = lcy + r * inv_th_o * dx
            n_lines += 1
        elif d_left <= d_right:
            if left_foreign:
                continue
            ld[n_lines, 0] = llx
            ld[n_lines, 1] = lly
            lp[n_lines, 0] = lcx + r * inv_th_o * (-lly)
            lp[n_lines, 1] = lcy + r * inv_th_o * llx
            n_lines += 1
        else:
            if right_foreign:
                continue
            dx = -rlx
            dy = -rly
            ld[n_lines, 0] = dx
            ld[n_lines, 1] = dy
            lp[n_lines, 0] = rcx + r * inv_th_o * (-dy)
            lp[n_lines, 1] = rcy + r * inv_th_o * dx
            n_lines += 1

    n_obst_lines = n_lines

    # ---- agent neighbours: the max_neighbors closest within neighbor_dist ----
    n_ag = pos.shape[0]
    nd_sq = neighbor_dist * neighbor_dist
    n_nb = 0
    for j in range(n_ag):
        if j == i:
            continue
        d_sq = (pos[j, 0] - px) ** 2 + (pos[j, 1] - py) ** 2
        if d_sq >= nd_sq:
            continue
        if n_nb == max_neighbors and d_sq >= nb_dist[n_nb - 1]:
            continue
        if n_nb < max_neighbors:
            n_nb += 1
        k = n_nb - 1
        while k > 0 and d_sq < nb_dist[k - 1]:
            nb_dist[k] = nb_dist[k - 1]
            nb_idx[k] = nb_idx[k - 1]
            k -= 1
        nb_dist[k] = d_sq
        nb_idx[k] = j

    inv_th = 1.0 / time_horizon
    inv_dt = 1.0 / dt
    for q in range(n_nb):
        j = nb_idx[q]
        rpx = pos[j, 0] - px
        rpy = pos[j, 1] - py
        rvx = vx - vel[j, 0]
        rvy = vy - vel[j, 1]
        d_sq = rpx * rpx + rpy * rpy
        cr = r + radius[j]
        cr_sq = cr * cr
        if d_sq > cr_sq:
            # No collision.
            wx = rvx - inv_th * rpx
            wy = rvy - inv_th * rpy
            w_len_sq = wx * wx + wy * wy
            dot1 = wx * rpx + wy * rpy
            if dot1 < 0.0 and dot1 * dot1 > cr_sq * w_len_sq:
                # Project on cut-off circle.
                w_len = math.sqrt(w_len_sq)
                ux = wx / w_len
                uy = wy / w_len
                dx = uy
                dy = -ux
                cx = (cr * inv_th - w_len) * ux
                cy = (cr * inv_th - w_len) * uy
            else:
                # Project on legs.
                leg = math.sqrt(d_sq - cr_sq)
                if rpx * wy - rpy * wx > 0.0:
                    dx = (rpx * leg - rpy * cr) / d_sq
                    dy = (rpx * cr + rpy * leg) / d_sq
                else:
                    dx = -(rpx * leg + rpy * cr) / d_sq
                    dy = -(-rpx * cr + rpy * leg) / d_sq
                dot2 = rvx * dx + rvy * dy
                cx = dot2 * dx - rvx
                cy = dot2 * dy - rvy
        else:
            # Collision: project on cut-off circle of time dt.
            wx = rvx - inv_dt * rpx
            wy = rvy - inv_dt * rpy
            w_len = math.sqrt(wx * wx + wy * wy)
            if w_len > 1e-12:
                ux = wx / w_len
                uy = wy / w_len
            else:
                # Coincident and co-moving: separate along x, in index order.
                ux = -1.0 if i < j else 1.0
                uy = 0.0
            dx = uy
            dy = -ux
            cx = (cr * inv_dt - w_len) * ux
            cy = (cr * inv_dt - w_len) * uy
        resp = 0.5 if j < n_active else 1.0
        ld[n_lines, 0] = dx
        ld[n_lines, 1] = dy
        lp[n_lines, 0] = vx + resp * cx
        lp[n_lines, 1] = vy + resp * cy
        n_lines += 1

    return n_lines, n_obst_lines


@numba.njit(cache=True)
def orca_scratch(n_obs: int, max_neighbors: int) -> OrcaScratch:
    """Work arrays for :func:`orca_lines_nb` and :func:`solve_lp_nb`, allocated once per call
    of a kernel and reused for every agent."""
    max_nb = max(max_neighbors, 1)
    cap = n_obs + max_nb + 1
    return OrcaScratch(np.zeros((cap, 2)), np.zeros((cap, 2)), np.zeros((cap, 2)),
                       np.zeros((cap, 2)), np.zeros(n_obs + 1, dtype=np.int64),
                       np.zeros(n_obs + 1), np.zeros(max_nb, dtype=np.int64), np.zeros(max_nb))


@numba.njit(cache=True)
def _orca_velocities_kernel(
    pos: np.ndarray,
    vel: np.ndarray,
    pref_vel: np.ndarray,
    radius: np.ndarray,
    max_speed: np.ndarray,
    n_active: int,
    obstacles: tuple,
    params: tuple,
) -> np.ndarray:
    """Numba entry of :func:`orca_velocities`: ``obstacles`` and ``params`` are the fields of
    an :class:`Obstacles` and an :class:`OrcaParams` as plain tuples (numba's dispatcher
    types a plain tuple in C, a NamedTuple by its field names, about 1 us per argument),
    rebuilt here by class."""
    return orca_velocities_nb(pos, vel, pref_vel, radius, max_speed, n_active,
                              Obstacles(*obstacles), OrcaParams(*params))


@numba.njit(cache=True)
def orca_velocities_nb(
    pos: np.ndarray,
    vel: np.ndarray,
    pref_vel: np.ndarray,
    radius: np.ndarray,
    max_speed: np.ndarray,
    n_active: int,
    obstacles: Obstacles,
    params: OrcaParams,
) -> np.ndarray:
    """New velocities of the ``n_active`` active agents (:func:`orca_velocities`)."""
    work = orca_scratch(obstacles.point.shape[0], params.max_neighbors)
    out = np.zeros((n_active, 2))
    for i in range(n_active):
        n, n_o = orca_lines_nb(i, pos, vel, radius, max_speed, n_active, obstacles, params,
                                work)  # fmt: skip
        vx, vy, _ = solve_lp_nb(work.lp, work.ld, n, n_o, max_speed[i], pref_vel[i, 0],
                                pref_vel[i, 1], work.proj_p, work.proj_d)  # fmt: skip
        out[i, 0] = vx
        out[i, 1] = vy
    return out


def _as_per_agent(x: float | np.ndarray, n: int) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"expected a scalar or shape ({n},), got {a.shape}")
    return np.ascontiguousarray(a)


def _empty_obstacles() -> Obstacles:
    return polygons_to_obstacles([])


def orca_velocities(
    pos: np.ndarray,
    vel: np.ndarray,
    pref_vel: np.ndarray,
    radius: float | np.ndarray,
    max_speed: float | np.ndarray,
    obstacles: Obstacles | None = None,
    *,
    n_active: int | None = None,
    time_horizon: float = 2.0,
    obstacle_time_horizon: float = 0.5,
    neighbor_dist: float = 5.0,
    max_neighbors: int = 10,
    dt: float = 0.05,
) -> np.ndarray:
    """New ORCA velocities [m/s] for the active agents.

    Args:
        pos: float [n, 2] agent positions [m].
        vel: float [n, 2] current velocities [m/s].
        pref_vel: float [n, 2] preferred velocities [m/s] (rows >= n_active ignored).
        radius: scalar or [n] agent radii [m].
        max_speed: scalar or [n] maximum speeds [m/s] (only active rows used).
        obstacles: static obstacles (see :func:`boxes_to_obstacles`); None -> none.
        n_active: agents ``0..n_active-1`` are computed and reciprocal; the rest are passive
            (avoided with full responsibility).  Default: all agents active.
        time_horizon: agent-agent ORCA horizon tau [s].
        obstacle_time_horizon: agent-obstacle horizon [s].
        neighbor_dist: agent neighbour range [m].
        max_neighbors: at most this many nearest agents are considered.
        dt: simulation step [s] (used for the already-colliding case, as in RVO2).

    Returns:
        float64 [n_active, 2] new velocities, each with |v| <= max_speed.
    """
    p = np.ascontiguousarray(pos, dtype=np.float64).reshape(-1, 2)
    n = p.shape[0]
    v = np.ascontiguousarray(vel, dtype=np.float64).reshape(n, 2)
    pv = np.ascontiguousarray(pref_vel, dtype=np.float64).reshape(n, 2)
    na = n if n_active is None else int(n_active)
    if not 0 <= na <= n:
        raise ValueError("n_active must be in [0, n]")
    ob = obstacles if obstacles is not None else _empty_obstacles()
    prm = OrcaParams.build(time_horizon, obstacle_time_horizon, neighbor_dist, max_neighbors,
                           dt)
    return _orca_velocities_kernel(
        p, v, pv, _as_per_agent(radius, n), _as_per_agent(max_speed, n), na, tuple(ob),
        tuple(prm))


def orca_lines(
    i: int,
    pos: np.ndarray,
    vel: np.ndarray,
    radius: float | np.ndarray,
    max_speed: float | np.ndarray,
    obstacles: Obstacles | None = None,
    *,
    n_active: int | None = None,
    time_horizon: float = 2.0,
    obstacle_time_horizon: float = 0.5,
    neighbor_dist: float = 5.0,
    max_neighbors: int = 10,
    dt: float = 0.05,
) -> tuple[np.ndarray, np.ndarray, int]:
    """ORCA half-planes of agent ``i`` (for tests and debugging).

    Returns:
        (points [L, 2], directions [L, 2], n_obstacle_lines); the first ``n_obstacle_lines``
        lines come from static obstacles.  A velocity ``v`` is permitted by line ``k`` when
        ``det(directions[k], points[k] - v) <= 0``.
    """
    p = np.ascontiguousarray(pos, dtype=np.float64).reshape(-1, 2)
    n = p.shape[0]
    v = np.ascontiguousarray(vel, dtype=np.float64).reshape(n, 2)
    na = n if n_active is None else int(n_active)
    ob = obstacles if obstacles is not None else _empty_obstacles()
    prm = OrcaParams.build(time_horizon, obstacle_time_horizon, neighbor_dist, max_neighbors,
                           dt)
    work = orca_scratch(ob.point.shape[0], prm.max_neighbors)
    n_lines, n_o = orca_lines_nb(
        int(i), p, v, _as_per_agent(radius, n), _as_per_agent(max_speed, n), na, ob, prm, work)
    return work.lp[:n_lines].copy(), work.ld[:n_lines].copy(), int(n_o)


def solve_orca_lp(
    points: np.ndarray,
    directions: np.ndarray,
    n_obstacle_lines: int,
    max_speed: float,
    pref_vel: np.ndarray,
) -> tuple[np.ndarray, bool]:
    """Solve RVO2's LP for given lines.  Returns (velocity [2], lp2_feasible)."""
    lp = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    ld = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 2)
    n = lp.shape[0]
    proj_p = np.zeros((n + 1, 2))
    proj_d = np.zeros((n + 1, 2))
    pv = np.asarray(pref_vel, dtype=np.float64).reshape(2)
    vx, vy, ok = solve_lp_nb(lp, ld, n, int(n_obstacle_lines), float(max_speed), pv[0], pv[1],
                        proj_p, proj_d)  # fmt: skip
    return np.array([vx, vy]), bool(ok)
