"""Human crowd model: a WALK/DWELL state machine steered by ORCA.

Each human walks along a roadmap route (from a user-supplied ``router``) to a goal station,
dwells there for a random time, then picks another station.  Velocities are computed in one
numba call for all humans: ORCA (reciprocal among humans, non-reciprocal w.r.t. optional
"other" agents such as robots, plus static boxes), followed by kinematic limits (speed,
acceleration, turn rate) and a one-step box non-penetration guard (which may override the
turn/acceleration limits in the rare case that they would carry a human into a box).
The state machine runs in numba kernels (waypoint advances, progress and stall checks; the
routes are kept padded in one array for them); Python only handles the transitions that draw
random numbers or plan routes (goal reached, dwell over, walk timeout, stall), a few ticks in
ten: at 18 humans the per-tick numpy glue had cost as much as the ORCA kernel.

Units: metres [m], seconds [s], metres per second [m/s].  No pettingzoo/gymnasium imports.
All randomness comes from the ``rng`` arguments (``numpy.random.Generator``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from iknap_env.config import EnvConfig
from iknap_env.sim.orca import (
    Obstacles,
    OrcaParams,
    boxes_to_obstacles,
    orca_lines_nb,
    orca_scratch,
    solve_lp_nb,
)

WALK: int = 0
DWELL: int = 1


@dataclass(frozen=True)
class CrowdParams:
    """Parameters of the crowd model (SI units; meanings and defaults: ``HumanConfig``)."""

    radius: float  # [m]
    pref_speed: float  # [m/s]
    max_speed: float  # [m/s]
    max_accel: float  # [m/s^2]
    max_omega: float  # [rad/s] max turn rate of the velocity direction
    dwell_min_s: float  # [s]
    dwell_max_s: float  # [s]
    goal_radius: float  # [m] station reached -> dwell
    waypoint_radius: float  # [m] advance to next waypoint
    time_horizon: float  # [s] ORCA agent horizon
    obstacle_time_horizon: float  # [s]
    neighbor_dist: float  # [m]
    walk_timeout_s: float  # [s] FSM time transition: pick a new goal
    stall_timeout_s: float  # [s] no progress while walking this long -> re-route/new goal
    pref_noise: float  # [m/s] noise on preferred velocity to break symmetric deadlocks
    stall_progress: float  # [m] progress needed within stall_timeout_s
    slow_radius: float  # [m] preferred speed ramps down within this distance of the goal
    min_turn_speed: float  # [m/s] the turn-rate limit applies above this speed
    max_neighbors: int  # ORCA agent neighbours considered

    @classmethod
    def from_config(cls, cfg: EnvConfig) -> CrowdParams:
        h = cfg.humans
        return cls(radius=h.radius, pref_speed=h.pref_speed, max_speed=h.max_speed,
                   max_accel=h.max_accel, max_omega=math.radians(h.max_omega_deg),
                   dwell_min_s=h.dwell_min_s, dwell_max_s=h.dwell_max_s,
                   goal_radius=h.goal_radius, waypoint_radius=h.waypoint_radius,
                   time_horizon=h.orca_time_horizon,
                   obstacle_time_horizon=h.orca_obstacle_time_horizon,
                   neighbor_dist=h.orca_neighbor_dist, walk_timeout_s=h.walk_timeout_s,
                   stall_timeout_s=h.stall_timeout_s, pref_noise=h.pref_noise,
                   stall_progress=h.stall_progress, slow_radius=h.slow_radius,
                   min_turn_speed=h.min_turn_speed, max_neighbors=h.orca_max_neighbors)


class KinematicLimits(NamedTuple):
    """The humans' velocity limits per crowd tick (:func:`limit_velocities`)."""

    max_speed: float  # [m/s]
    max_dv: float  # [m/s] velocity change per tick (max_accel · dt)
    max_dtheta: float  # [rad] turn of the velocity direction per tick (max_omega · dt)
    min_turn_speed: float  # [m/s] the turn limit applies above this speed


class Steering(NamedTuple):
    """How a walking human's preferred velocity is set (:func:`_pref_velocities`)."""

    pref_speed: float  # [m/s]
    slow_radius: float  # [m] the speed ramps down within this distance of the goal


class Others(NamedTuple):
    """Passive agents the humans avoid with full responsibility (the robots), k may be 0."""

    pos: np.ndarray  # [k, 2] [m]
    vel: np.ndarray  # [k, 2] [m/s]
    radius: float  # [m]
    seen: np.ndarray  # bool [m, k] human i reacts to other k, or (0, 0): every one to every


class Routes(NamedTuple):
    """Every human's route, padded into one array, and its waypoint state (written in place
    by the kernels; human i's route has ``route_len[i]`` waypoints)."""

    route_xy: np.ndarray  # [m, w, 2] [m]
    route_len: np.ndarray  # int64 [m]
    wp_idx: np.ndarray  # int64 [m] current waypoint
    target: np.ndarray  # [m, 2] [m] its position
    is_final: np.ndarray  # bool [m] it is the goal station
    best_dist: np.ndarray  # [m] [m] closest approach to it so far
    progress_t: np.ndarray  # [m] [s] time of the last progress towards it


class FsmState(NamedTuple):
    """The WALK/DWELL state of every human (written in place) and the stations."""

    state: np.ndarray  # int8 [m] WALK or DWELL
    stations: np.ndarray  # [S, 2] [m]
    goal_idx: np.ndarray  # int64 [m]
    dwell_until: np.ndarray  # [m] [s]
    walk_start: np.ndarray  # [m] [s]


class FsmParams(NamedTuple):
    """The state machine's thresholds (SI units, from :class:`CrowdParams`)."""

    goal_radius: float  # [m]
    walk_timeout: float  # [s]
    waypoint_radius: float  # [m]
    wr2: float  # [m²] waypoint_radius squared
    min_progress: float  # [m] progress that resets the stall clock
    stall_timeout: float  # [s]


@numba.njit(cache=True)
def _limit_one(
    tx: float,
    ty: float,
    cx: float,
    cy: float,
    max_speed: float,
    max_dv: float,
    max_dtheta: float,
    min_turn_speed: float,
) -> tuple[float, float]:
    """Turn-rate, acceleration and speed limits for one velocity (see limit_velocities)."""
    cs = math.sqrt(cx * cx + cy * cy)
    ts = math.sqrt(tx * tx + ty * ty)
    if cs > min_turn_speed and ts > 1e-9:
        ang = math.atan2(cx * ty - cy * tx, cx * tx + cy * ty)  # signed heading change
        if abs(ang) > max_dtheta:
            a = max_dtheta if ang > 0.0 else -max_dtheta
            ca = math.cos(a)
            sa = math.sin(a)
            hx = (ca * cx - sa * cy) / cs
            hy = (sa * cx + ca * cy) / cs
            sp = max(0.0, tx * hx + ty * hy)
            tx = sp * hx
            ty = sp * hy
    dx = tx - cx
    dy = ty - cy
    dn = math.sqrt(dx * dx + dy * dy)
    if dn > max_dv:
        s = max_dv / dn
        tx = cx + dx * s
        ty = cy + dy * s
    sp = math.sqrt(tx * tx + ty * ty)
    if sp > max_speed:
        tx *= max_speed / sp
        ty *= max_speed / sp
    return tx, ty


@numba.njit(cache=True)
def limit_velocities(
    v_des: np.ndarray,
    v_cur: np.ndarray,
    max_speed: float,
    max_dv: float,
    max_dtheta: float,
    min_turn_speed: float,
) -> np.ndarray:
    """Apply turn-rate, acceleration and speed limits to desired velocities [m/s].

    1. Turn rate (only if ``|v_cur| > min_turn_speed`` and ``v_des != 0``): if the heading of
       ``v_des`` differs from that of ``v_cur`` by more than ``max_dtheta`` [rad], the heading
       is rotated by ``max_dtheta`` towards it and the speed becomes the projection of
       ``v_des`` on that heading (>= 0), so sharp turns slow the human down.
    2. Acceleration: ``|v - v_cur| <= max_dv`` (a step from ``v_cur`` towards the target; it
       stays inside the turn cone of step 1).
    3. Speed: ``|v| <= max_speed``.
    """
    m = v_des.shape[0]
    out = np.empty((m, 2))
    for i in range(m):
        tx, ty = _limit_one(v_des[i, 0], v_des[i, 1], v_cur[i, 0], v_cur[i, 1], max_speed,
                            max_dv, max_dtheta, min_turn_speed)  # fmt: skip
        out[i, 0] = tx
        out[i, 1] = ty
    return out


@numba.njit(cache=True)
def _blend_out_of_boxes(
    px: float,
    py: float,
    r: float,
    dt: float,
    aabb: np.ndarray,
    ax: float,
    ay: float,
    bx: float,
    by: float,
) -> float:
    """Smallest mu in [0, 1] such that ``v = a + mu * (b - a)`` keeps the human (centre
    ``(px, py)``, radius ``r``) out of every box for one step of length ``dt``.

    Each nearby box gives the linear constraint ``n . v >= (r - d) / dt`` (``d``: distance of
    the centre to the box, ``n``: unit normal from the box's closest point to the centre),
    i.e. the centre stays in the supporting half-plane at distance ``r`` from the box, which
    never intersects the box inflated by ``r``.  Constraints that ``b`` (the ORCA velocity)
    itself violates are skipped.
    """
    mu = 0.0
    reach = r + dt * (math.sqrt(ax * ax + ay * ay) + math.sqrt(bx * bx + by * by))
    for k in range(aabb.shape[0]):
        cx = min(max(px, aabb[k, 0]), aabb[k, 2])
        cy = min(max(py, aabb[k, 1]), aabb[k, 3])
        dx = px - cx
        dy = py - cy
        d = math.sqrt(dx * dx + dy * dy)
        if d >= reach or d <= 1e-12:
            continue
        nx = dx / d
        ny = dy / d
        need = (r - d) / dt
        ga = ax * nx + ay * ny - need  # >= 0 required
        if ga >= 0.0:
            continue
        gb = bx * nx + by * ny - need
        if gb < 0.0:
            continue
        mu = max(mu, ga / (ga - gb))
    return min(mu, 1.0)


@numba.njit(cache=True)
def crowd_velocities_nb(
    pos: np.ndarray,
    vel: np.ndarray,
    pref_vel: np.ndarray,
    radius: np.ndarray,
    n_active: int,
    obstacles: Obstacles,
    orca: OrcaParams,
    limits: KinematicLimits,
    others_seen: np.ndarray,
) -> np.ndarray:
    """ORCA + kinematic limits + obstacle safety for the ``n_active`` humans, in one pass.

    Agents ``n_active..`` of ``pos`` are passive "others" (robots). ``others_seen`` is bool
    ``[n_active, k]`` (human i reacts to other k) or of shape ``(0, 0)`` (every human reacts to
    every other): an other a human does not see is moved out of its neighbour range for that
    human only, so it is simply not among its ORCA neighbours.

    Per human: ORCA lines and LP (orca.py), then :func:`_limit_one`.  If the limited velocity
    would carry the human into a static box within this step, it is moved along the segment
    towards the ORCA velocity just far enough to avoid that (:func:`_blend_out_of_boxes`).
    Only in that case (rare: the turn/acceleration limits deviated from ORCA right next to a
    box) may the turn/acceleration limits be exceeded.  ``poly_aabb`` is used as the box set,
    which is exact for box obstacles.
    """
    max_speed = limits.max_speed
    dt = orca.dt
    poly_aabb = obstacles.poly_aabb
    work = orca_scratch(obstacles.point.shape[0], orca.max_neighbors)
    ms = np.full(pos.shape[0], max_speed)
    out = np.zeros((n_active, 2))
    n_others = pos.shape[0] - n_active
    masked = others_seen.shape[0] > 0 and n_others > 0
    view = pos.copy() if masked else pos
    for i in range(n_active):
        if masked:
            for k in range(n_others):
                far = not others_seen[i, k]
                view[n_active + k, 0] = pos[n_active + k, 0] + (1e9 if far else 0.0)
                view[n_active + k, 1] = pos[n_active + k, 1]
        n, n_o = orca_lines_nb(i, view, vel, radius, ms, n_active, obstacles, orca, work)
        vx, vy, _ = solve_lp_nb(work.lp, work.ld, n, n_o, max_speed, pref_vel[i, 0],
                                pref_vel[i, 1], work.proj_p, work.proj_d)  # fmt: skip
        tx, ty = _limit_one(vx, vy, vel[i, 0], vel[i, 1], max_speed, limits.max_dv,
                            limits.max_dtheta, limits.min_turn_speed)  # fmt: skip
        mu = _blend_out_of_boxes(pos[i, 0], pos[i, 1], radius[i], dt, poly_aabb, tx, ty, vx, vy)
        out[i, 0] = tx + mu * (vx - tx)
        out[i, 1] = ty + mu * (vy - ty)
    return out


@numba.njit(cache=True)
def _select_wp(i: int, k: int, px: float, py: float, t: float, wr2: float,
               routes: Routes) -> None:
    """Human ``i`` (at ``(px, py)``) heads for waypoint ``k`` of its route, skipping non-final
    waypoints within ``sqrt(wr2)``; resets its progress clock (``Crowd._set_wp``)."""
    route_xy = routes.route_xy
    route_len = routes.route_len
    target = routes.target
    last = route_len[i] - 1
    while k < last:
        dx = route_xy[i, k, 0] - px
        dy = route_xy[i, k, 1] - py
        if not dx * dx + dy * dy < wr2:
            break
        k += 1
    routes.wp_idx[i] = k
    target[i, 0] = route_xy[i, k, 0]
    target[i, 1] = route_xy[i, k, 1]
    routes.is_final[i] = k == last
    dx = route_xy[i, k, 0] - px
    dy = route_xy[i, k, 1] - py
    routes.best_dist[i] = math.sqrt(dx * dx + dy * dy)
    routes.progress_t[i] = t


@numba.njit(cache=True)
def _advance_waypoints(pos: np.ndarray, state: np.ndarray, t: float, waypoint_radius: float,
                       wr2: float, routes: Routes) -> None:
    """Walking humans within ``waypoint_radius`` of a non-final waypoint head for the next
    one (each human's update reads and writes only its own entries)."""
    target = routes.target
    is_final = routes.is_final
    wp_idx = routes.wp_idx
    for i in range(pos.shape[0]):
        if state[i] != WALK or is_final[i]:
            continue
        dx = pos[i, 0] - target[i, 0]
        dy = pos[i, 1] - target[i, 1]
        if math.sqrt(dx * dx + dy * dy) < waypoint_radius:
            _select_wp(i, wp_idx[i] + 1, pos[i, 0], pos[i, 1], t, wr2, routes)


@numba.njit(cache=True)
def _transitions_due(pos: np.ndarray, state: np.ndarray, stations: np.ndarray,
                     goal_idx: np.ndarray, dwell_until: np.ndarray, walk_start: np.ndarray,
                     t: float, goal_radius: float, walk_timeout: float, kind: int) -> np.ndarray:
    """Indices (ascending) of the humans due for a transition: ``kind`` 0 walking and within
    ``goal_radius`` of the goal station, 1 dwelling and the dwell is over, 2 walking for
    longer than ``walk_timeout``."""
    m = pos.shape[0]
    out = np.empty(m, dtype=np.int64)
    n = 0
    for i in range(m):
        if kind == 0:
            dx = pos[i, 0] - stations[goal_idx[i], 0]
            dy = pos[i, 1] - stations[goal_idx[i], 1]
            hit = state[i] == WALK and math.sqrt(dx * dx + dy * dy) < goal_radius
        elif kind == 1:
            hit = state[i] == DWELL and t >= dwell_until[i]
        else:
            hit = state[i] == WALK and t - walk_start[i] > walk_timeout
        if hit:
            out[n] = i
            n += 1
    return out[:n]


@numba.njit(cache=True)
def _fsm_progress(pos: np.ndarray, target: np.ndarray, state: np.ndarray,
                  best_dist: np.ndarray, progress_t: np.ndarray, t: float, min_progress: float,
                  stall_timeout: float) -> tuple[np.ndarray, bool]:
    """Distance to the waypoint [m]; updates the best distance and the time of the last
    progress in place; returns whether a walking human has stalled."""
    m = pos.shape[0]
    d_wp = np.empty(m)
    stalled = False
    for i in range(m):
        dx = pos[i, 0] - target[i, 0]
        dy = pos[i, 1] - target[i, 1]
        d = math.sqrt(dx * dx + dy * dy)
        d_wp[i] = d
        improved = d < best_dist[i] - min_progress
        if improved:
            best_dist[i] = d
        walking = state[i] == WALK
        if improved or not walking:
            progress_t[i] = t
        if walking and t - progress_t[i] > stall_timeout:
            stalled = True
    return d_wp, stalled


@numba.njit(cache=True)
def _fsm_tick(pos: np.ndarray, t: float, fsm_fields: tuple, routes_fields: tuple,
              params_fields: tuple) -> tuple[np.ndarray, bool, bool]:
    """The FSM of one tick when no human reaches its goal, ends its dwell or times out (the
    transitions that draw random numbers or plan routes, ``Crowd._fsm_transitions``):
    waypoint advances (:func:`_advance_waypoints`), then :func:`_fsm_progress`. Returns
    ``(d_wp, stalled, False)``; if such a transition is due it changes nothing and returns
    ``(empty, False, True)``. One call instead of several, as ticks with events are common.

    The arguments are the fields of a :class:`FsmState`, :class:`Routes` and
    :class:`FsmParams` as plain tuples, rebuilt here by class (numba's dispatcher types a
    plain tuple in C, a NamedTuple by its field names: about 1 us per argument)."""
    fsm = FsmState(*fsm_fields)
    routes = Routes(*routes_fields)
    prm = FsmParams(*params_fields)
    state, stations, goal_idx = fsm.state, fsm.stations, fsm.goal_idx
    dwell_until, walk_start = fsm.dwell_until, fsm.walk_start
    goal_radius, walk_timeout = prm.goal_radius, prm.walk_timeout
    for i in range(pos.shape[0]):
        if state[i] == WALK:
            dx = pos[i, 0] - stations[goal_idx[i], 0]
            dy = pos[i, 1] - stations[goal_idx[i], 1]
            if math.sqrt(dx * dx + dy * dy) < goal_radius or t - walk_start[i] > walk_timeout:
                return np.empty(0), False, True
        elif t >= dwell_until[i]:
            return np.empty(0), False, True
    _advance_waypoints(pos, state, t, prm.waypoint_radius, prm.wr2, routes)
    d_wp, stalled = _fsm_progress(pos, routes.target, state, routes.best_dist,
                                  routes.progress_t, t, prm.min_progress, prm.stall_timeout)
    return d_wp, stalled, False


@numba.njit(cache=True)
def _pref_velocities(pos: np.ndarray, target: np.ndarray, d_wp: np.ndarray,
                     is_final: np.ndarray, state: np.ndarray, noise: np.ndarray,
                     pref_speed: float, slow_radius: float) -> np.ndarray:
    """Preferred velocities [m, 2]: towards the waypoint at ``pref_speed`` (ramping down within
    ``slow_radius`` of the final one) plus ``noise``; zero while dwelling."""
    m = pos.shape[0]
    pref = np.zeros((m, 2))
    for i in range(m):
        if state[i] != WALK:
            continue
        speed = pref_speed * min(1.0, d_wp[i] / slow_radius) if is_final[i] else pref_speed
        k = speed / max(d_wp[i], 1e-9)
        pref[i, 0] = (target[i, 0] - pos[i, 0]) * k + noise[i, 0]
        pref[i, 1] = (target[i, 1] - pos[i, 1]) * k + noise[i, 1]
    return pref


@numba.njit(cache=True)
def _human_velocities(pos: np.ndarray, vel: np.ndarray, d_wp: np.ndarray, state: np.ndarray,
                      noise: np.ndarray, radius: np.ndarray, routes_fields: tuple,
                      others_fields: tuple, obstacles_fields: tuple, orca_fields: tuple,
                      limits_fields: tuple, steering_fields: tuple) -> np.ndarray:
    """:func:`_pref_velocities` then :func:`crowd_velocities_nb` for the humans (``radius``
    [m]) and the passive others, stacked after the humans with preferred velocity 0: one call
    where numpy concatenations and two kernel calls cost more than the kernels themselves.

    The ``*_fields`` are the fields of a :class:`Routes`, :class:`Others`,
    :class:`~iknap_env.sim.orca.Obstacles`, :class:`~iknap_env.sim.orca.OrcaParams`,
    :class:`KinematicLimits` and :class:`Steering` as plain tuples, rebuilt here by class
    (numba's dispatcher types a plain tuple in C, a NamedTuple by its field names: about
    1 us per argument)."""
    routes = Routes(*routes_fields)
    others = Others(*others_fields)
    obstacles = Obstacles(*obstacles_fields)
    orca = OrcaParams(*orca_fields)
    limits = KinematicLimits(*limits_fields)
    steer = Steering(*steering_fields)
    m = pos.shape[0]
    k = others.pos.shape[0]
    pref = _pref_velocities(pos, routes.target, d_wp, routes.is_final, state, noise,
                            steer.pref_speed, steer.slow_radius)
    if k == 0:
        return crowd_velocities_nb(pos, vel, pref, radius, m, obstacles, orca, limits,
                                   others.seen)
    all_pos = np.empty((m + k, 2))
    all_vel = np.empty((m + k, 2))
    all_pref = np.zeros((m + k, 2))
    all_radius = np.empty(m + k)
    all_pos[:m] = pos
    all_pos[m:] = others.pos
    all_vel[:m] = vel
    all_vel[m:] = others.vel
    all_pref[:m] = pref
    all_radius[:m] = radius
    all_radius[m:] = others.radius
    return crowd_velocities_nb(all_pos, all_vel, all_pref, all_radius, m, obstacles, orca,
                               limits, others.seen)


_NO_OTHERS = np.zeros((0, 2))
_NO_OTHERS.flags.writeable = False
_ALL_SEEN = np.zeros((0, 0), dtype=np.bool_)
_ALL_SEEN.flags.writeable = False


class Crowd:
    """A crowd of ``m`` humans moving between stations.

    FSM per human: WALK (follow the router's waypoints to the goal station) -> within
    ``goal_radius`` -> DWELL for ``Uniform(dwell_min_s, dwell_max_s)`` (preferred velocity 0)
    -> new station, uniformly among the other stations -> WALK.  While walking, a human that
    has walked longer than ``walk_timeout_s`` picks a new goal; a human that made less than
    ``stall_progress`` metres of progress towards its current waypoint during
    ``stall_timeout_s`` (nearly still, or jittering in place) is re-routed from its current
    position; if it stalls again before reaching its goal it picks a new goal.

    Args:
        params: model parameters.
        boxes: float [K, 4] static boxes (xmin, ymin, xmax, ymax) [m].
        stations: float [S, 2] candidate goal points [m], S >= 2.
        router: ``router(start_xy, goal_xy) -> float [W, 2]`` collision-free waypoints from
            start to goal (last = goal).  Station-to-station routes are cached; an empty
            result means "go straight to the goal".

    Attributes:
        goals_reached: int64 [m] number of stations reached so far by each human.
    """

    def __init__(
        self,
        params: CrowdParams,
        boxes: np.ndarray,
        stations: np.ndarray,
        router: Callable[[np.ndarray, np.ndarray], np.ndarray],
    ) -> None:
        self.params = params
        self.boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        self.stations = np.asarray(stations, dtype=np.float64).reshape(-1, 2)
        if self.stations.shape[0] < 2:
            raise ValueError("need at least 2 stations")
        self.router = router
        self._obst = boxes_to_obstacles(self.boxes)
        p = params
        self._fsm_params = FsmParams(
            goal_radius=p.goal_radius, walk_timeout=p.walk_timeout_s,
            waypoint_radius=p.waypoint_radius, wr2=p.waypoint_radius**2,
            min_progress=p.stall_progress, stall_timeout=p.stall_timeout_s)
        self._steering = Steering(pref_speed=p.pref_speed, slow_radius=p.slow_radius)
        # the kernels take each group as tuple(group) (rebuilt by class there: numba's
        # dispatcher types a plain tuple in C); groups that keep their arrays are converted once
        self._obst_t, self._fsm_params_t = tuple(self._obst), tuple(self._fsm_params)
        self._steering_t = tuple(self._steering)
        self._tick_dt = math.nan  # the step length the ORCA parameters and limits are for
        self._route_cache: dict[tuple[int, int], np.ndarray] = {}
        self._m = 0
        self._alloc(0)

    # ------------------------------------------------------------------ state
    def _alloc(self, m: int) -> None:
        self._m = m
        self._state = np.zeros(m, dtype=np.int8)
        self._goal_idx = np.zeros(m, dtype=np.int64)
        # routes padded into one array (the kernels read them): human i's has _route_len[i]
        # waypoints; the width grows with the longest route seen
        self._route_xy = np.zeros((m, 1, 2))
        self._route_len = np.ones(m, dtype=np.int64)
        self._wp_idx = np.zeros(m, dtype=np.int64)
        self._target = np.zeros((m, 2))
        self._is_final = np.ones(m, dtype=bool)
        self._dwell_until = np.zeros(m)
        self._walk_start = np.zeros(m)
        self._best_dist = np.full(m, np.inf)
        self._progress_t = np.zeros(m)
        self._stall_count = np.zeros(m, dtype=np.int64)
        self.goals_reached = np.zeros(m, dtype=np.int64)
        self._radius = np.full(m, self.params.radius)
        self._fsm = FsmState(state=self._state, stations=self.stations, goal_idx=self._goal_idx,
                             dwell_until=self._dwell_until, walk_start=self._walk_start)
        self._fsm_t = tuple(self._fsm)
        self._bind_routes()

    def _bind_routes(self) -> None:
        """The kernels' view of the routes (the same arrays; rebuilt when the padding grows)."""
        self._routes = Routes(route_xy=self._route_xy, route_len=self._route_len,
                              wp_idx=self._wp_idx, target=self._target, is_final=self._is_final,
                              best_dist=self._best_dist, progress_t=self._progress_t)
        self._routes_t = tuple(self._routes)

    @property
    def state(self) -> np.ndarray:
        """int8 [m]: 0 WALK, 1 DWELL."""
        return self._state.copy()

    @property
    def goals(self) -> np.ndarray:
        """float [m, 2] current goal station positions [m]."""
        return self.stations[self._goal_idx].copy()

    @property
    def goal_indices(self) -> np.ndarray:
        """int [m] current goal station indices."""
        return self._goal_idx.copy()

    @property
    def targets(self) -> np.ndarray:
        """float [m, 2] current waypoint of each human [m]."""
        return self._target.copy()

    # ------------------------------------------------------------------ routing
    def _route(self, start: np.ndarray, goal_i: int, from_station: int | None) -> np.ndarray:
        goal = self.stations[goal_i]
        if from_station is not None:
            key = (from_station, goal_i)
            route = self._route_cache.get(key)
            if route is None:
                route = self._call_router(self.stations[from_station], goal)
                self._route_cache[key] = route
            return route
        return self._call_router(np.asarray(start, dtype=np.float64), goal)

    def _call_router(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        r = self.router(start.copy(), goal.copy())
        r = np.asarray(r, dtype=np.float64).reshape(-1, 2) if r is not None else np.zeros((0, 2))
        if r.shape[0] == 0 or r[-1, 0] != goal[0] or r[-1, 1] != goal[1]:
            r = np.vstack([r, goal[None, :]])
        return r

    def _assign(self, i: int, pos_i: np.ndarray, goal_i: int, t: float, from_station: int | None,
                new_goal: bool) -> None:  # fmt: skip
        self._goal_idx[i] = goal_i
        route = self._route(pos_i, goal_i, from_station)
        w = route.shape[0]
        if w > self._route_xy.shape[1]:
            grown = np.zeros((self._m, max(w, 2 * self._route_xy.shape[1]), 2))
            grown[:, : self._route_xy.shape[1]] = self._route_xy
            self._route_xy = grown
            self._bind_routes()
        self._route_xy[i, :w] = route
        self._route_len[i] = w
        self._state[i] = WALK
        if new_goal:
            self._walk_start[i] = t
            self._stall_count[i] = 0
        self._set_wp(i, 0, pos_i, t)

    def _set_wp(self, i: int, k: int, pos_i: np.ndarray, t: float) -> None:
        """Select waypoint ``k`` (skipping non-final waypoints already within reach)."""
        _select_wp(i, k, float(pos_i[0]), float(pos_i[1]), t, self.params.waypoint_radius**2,
                   self._routes)

    def _pick_other(self, rng: np.random.Generator, exclude: np.ndarray) -> np.ndarray:
        """Uniform station indices != exclude (vectorised)."""
        s = self.stations.shape[0]
        k = rng.integers(0, s - 1, size=exclude.shape[0])
        return k + (k >= exclude)

    def _fsm_transitions(self, pos: np.ndarray, t: float, rng: np.random.Generator) -> None:
        """Goal reached -> DWELL; dwell over or walk timeout -> a new station; waypoints."""
        p = self.params
        due = functools.partial(_transitions_due, pos, self._state, self.stations,
                                self._goal_idx, self._dwell_until, self._walk_start, t,
                                p.goal_radius, p.walk_timeout_s)  # fmt: skip
        # ---- goal reached -> DWELL
        idx = due(0)
        if idx.size:
            self._state[idx] = DWELL
            self._dwell_until[idx] = t + rng.uniform(p.dwell_min_s, p.dwell_max_s, size=idx.size)
            self.goals_reached[idx] += 1
        # ---- DWELL finished -> new station
        idx = due(1)
        if idx.size:
            new = self._pick_other(rng, self._goal_idx[idx])
            for i, g in zip(idx.tolist(), new.tolist(), strict=True):
                self._assign(i, pos[i], g, t, int(self._goal_idx[i]), True)
        # ---- WALK timeout -> new station
        idx = due(2)
        if idx.size:
            new = self._pick_other(rng, self._goal_idx[idx])
            for i, g in zip(idx.tolist(), new.tolist(), strict=True):
                self._assign(i, pos[i], g, t, None, True)
        # ---- waypoint advance
        _advance_waypoints(pos, self._state, t, p.waypoint_radius, p.waypoint_radius**2,
                           self._routes)

    # ------------------------------------------------------------------ API
    def reset(self, positions: np.ndarray, rng: np.random.Generator) -> None:
        """Place humans at ``positions`` [m, 2]; each starts walking to a random station that
        is not the one nearest to it."""
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        m = pos.shape[0]
        self._alloc(m)
        if m == 0:
            return
        d = np.linalg.norm(pos[:, None, :] - self.stations[None, :, :], axis=2)
        nearest = np.argmin(d, axis=1)
        goals = self._pick_other(rng, nearest)
        for i in range(m):
            self._assign(i, pos[i], int(goals[i]), 0.0, None, True)

    def step(
        self,
        pos: np.ndarray,
        vel: np.ndarray,
        t: float,
        dt: float,
        rng: np.random.Generator,
        others_pos: np.ndarray | None = None,
        others_vel: np.ndarray | None = None,
        others_radius: float = 0.3,
        others_seen: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance the FSM to time ``t`` [s] and return commanded velocities [m, 2] [m/s].

        Args:
            pos, vel: float [m, 2] current human positions [m] and velocities [m/s].
            t: current time [s]; dt: step length [s].
            rng: the only source of randomness.
            others_pos, others_vel: float [k, 2] agents the humans avoid with full
                responsibility (they are assumed not to react); None -> ignored.
            others_radius: radius of those agents [m].
            others_seen: optional bool [m, k]: human i avoids other k only where True (e.g.
                line of sight); None -> every human avoids every other.
        """
        p = self.params
        pos = np.ascontiguousarray(pos, dtype=np.float64).reshape(-1, 2)
        vel = np.ascontiguousarray(vel, dtype=np.float64).reshape(-1, 2)
        m = self._m
        if pos.shape[0] != m:
            raise ValueError(f"expected {m} humans, got {pos.shape[0]}")
        if m == 0:
            return np.zeros((0, 2))

        # ---- FSM: waypoint advances and progress in one kernel; transitions that draw random
        # numbers or plan routes (goal reached, dwell over, walk timeout) go through Python
        d_wp, any_stalled, slow = _fsm_tick(pos, t, self._fsm_t, self._routes_t,
                                            self._fsm_params_t)
        if slow:
            self._fsm_transitions(pos, t, rng)
            # ---- stall detection: progress towards the current waypoint
            d_wp, any_stalled = _fsm_progress(pos, self._target, self._state, self._best_dist,
                                              self._progress_t, t, p.stall_progress,
                                              p.stall_timeout_s)  # fmt: skip
        if any_stalled:
            walking = self._state == WALK
            stalled = walking & (t - self._progress_t > p.stall_timeout_s)
            idx = np.flatnonzero(stalled)
            again = self._stall_count[idx] >= 1
            n_again = int(again.sum())
            new = (self._pick_other(rng, self._goal_idx[idx[again]]) if n_again
                   else np.empty(0, dtype=np.int64))
            for i in idx[~again]:  # re-route to the same goal from here
                self._stall_count[i] += 1
                self._assign(int(i), pos[i], int(self._goal_idx[i]), t, None, False)
            for i, g in zip(idx[again], new, strict=True):  # give up: new goal
                self._assign(int(i), pos[i], int(g), t, None, True)
            d_wp = np.sqrt(np.sum((pos - self._target) ** 2, axis=1))

        # ---- preferred velocities (towards the waypoint, slowing near the goal, plus noise),
        # then ORCA (humans active, others passive) + kinematic limits: one numba call
        noise = rng.normal(0.0, p.pref_noise, size=(m, 2))
        op = ov = _NO_OTHERS
        seen = _ALL_SEEN
        if others_pos is not None and len(others_pos) > 0:
            op = np.asarray(others_pos, dtype=np.float64).reshape(-1, 2)
            ov = (
                np.zeros_like(op)
                if others_vel is None
                else np.asarray(others_vel, dtype=np.float64).reshape(-1, 2)
            )
            if others_seen is not None:
                seen = np.ascontiguousarray(others_seen, dtype=np.bool_).reshape(m, op.shape[0])
        if dt != self._tick_dt:  # per step length: built once
            self._tick_dt = dt
            self._orca = OrcaParams.build(p.time_horizon, p.obstacle_time_horizon,
                                          p.neighbor_dist, p.max_neighbors, dt)
            self._limits = KinematicLimits(max_speed=p.max_speed, max_dv=p.max_accel * dt,
                                           max_dtheta=p.max_omega * dt,
                                           min_turn_speed=p.min_turn_speed)
            self._orca_t, self._limits_t = tuple(self._orca), tuple(self._limits)
        others = tuple(Others(pos=op, vel=ov, radius=float(others_radius), seen=seen))
        return _human_velocities(pos, vel, d_wp, self._state, noise, self._radius,
                                self._routes_t, others, self._obst_t, self._orca_t,
                                self._limits_t, self._steering_t)
