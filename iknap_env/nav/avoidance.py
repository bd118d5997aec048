"""Belief-based collision avoidance: the speed limit of every robot from what it *believes*.

This is the mechanism through which communication matters (docs/design.md, "How information
matters"); every rule reads the robot's own beliefs, never ground truth. Three speed caps, the
smallest wins (all are braking-distance caps, ``v <= sqrt(v_floor² + 2·a·d)``, so a robot
decelerates linearly in distance towards the point it must be slow at):

1. **Tracked workers (constant-velocity prediction, the paper's Sec. V-E).** For a belief that
   is recent (age <= ``track_timeout_s``) and confident (σ_pos <= ``conflict_sigma_cap``), the
   worker's CV trajectory over ``horizon_s`` is checked against the robot driving its path;
   the safety radius is r_robot + r_human + margin + k·σ(t), with σ(t) = sqrt(σ_p² + σ_v²·t²)
   capped at 1 m (an uncapped cone freezes robots). If driving on at cruise speed conflicts
   at path distance d, the speed is capped so that braking to the conflict point keeps the
   worker out of the protective field (``_field_cap``, firm braking allowed). Within that
   distance the robot also *tunes* its speed: it may keep the fastest of the speeds
   v_max·k/10 whose profile conflicts with no prediction, which lets a crossing worker pass
   without a full stop. Tuning never slows the robot earlier than stopping requires: measured
   here, slowing for conflicts predicted 3-4 s ahead cost more time (CV predictions of
   workers who turn are often wrong) than it saved, and made robots creep towards workers
   standing on the path. Conflicts with workers behind the robot are ignored (the robot is not
   closing on them).
   The prediction is map-aware: it ends where the straight line first enters a shelf or wall
   (a worker does not walk through shelves, so a CV line through one is a false alarm).
2. **Blind spots (occlusion-aware caution, bounded by the belief).** Along the next
   ``corner_lookahead`` metres of path (samples every ``corner_step``, 0.25 m), probe points
   ``corner_probe`` metres to either side of each path sample that are free, directly
   connected to the sample,
   and *hidden* from the robot (an aisle mouth, a door) are places a worker could step out
   from: a blind intersection. Like a driver at a stop sign, the robot must stop before such a
   sample (then creep on at ``corner_speed`` after ``corner_stop_s``, until it sees the
   approach; the creep floor is passed in ``corner_floor``) if the believed chance that a
   worker is in
   that hidden approach (area ``2·corner_probe`` m²) when the robot arrives exceeds
   ``corner_risk``. Each worker out of view contributes the share of the zone in the free area
   it could have walked into: a worker never seen could be anywhere (zone / free area, small);
   a worker last believed at μ with age τ could be anywhere within walking distance
   ρ = ``reach_speed``·(τ + arrival time) + k·σ_pos (geodesic, on the coarse grid) of μ, so it
   contributes zone / (free fraction · π ρ²) if the probe is within ρ of μ, else nothing. Fresh
   knowledge (own or shared) concentrates the risk where workers are and removes it where they
   are not; old knowledge decays to "anywhere". A worker in view is handled by rule 1. The rule
   is local and bounded: it only ever slows to ``corner_speed``, never freezes.
3. **Other robots (states are known to all, Sec. II).** A static priority (lower index first):
   a robot yields to the CV-predicted motion of higher-priority robots that are still driving.
   Priorities are a total order, so waiting never forms a cycle; a watchdog lets a robot that
   has yielded for ``watchdog_s`` pass through (robots do not collide physically) for
   ``watchdog_pass_s`` (3 s).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from iknap_env.config import EnvConfig
from iknap_env.nav.paths import point_at, sample_path
from iknap_env.perception.sensors import segment_blocked
from iknap_env.sim.layout import dijkstra_row, row_lower_bound

__all__ = ["AvoidanceParams", "PathView", "BeliefView", "MapView", "speed_caps", "CAUSE_NONE",
           "CAUSE_HUMAN", "CAUSE_CORNER", "CAUSE_ROBOT"]

CAUSE_NONE, CAUSE_HUMAN, CAUSE_CORNER, CAUSE_ROBOT = 0, 1, 2, 3


class AvoidanceParams(NamedTuple):
    """The speed-cap rules' parameters, one NamedTuple for the kernels (meanings, units and
    defaults: ``RobotConfig``, ``HumanConfig``, ``NavConfig``); built by :meth:`from_config`."""

    v_max: float
    decel: float
    emergency_decel: float
    robot_radius: float
    human_radius: float
    picking_extra: float
    horizon_s: float
    k_sigma: float
    safety_margin: float
    conflict_sigma_cap: float
    track_timeout_s: float
    corner_lookahead: float
    corner_probe: float
    reach_speed: float
    corner_risk: float
    anticipation: float  # caution c in [0, 1) for conflicts beyond stopping distance
    anticipation_sigma_cap: float  # [m] cap of the prediction σ(t) for anticipation
    dt_pred: float  # [s] time step of the CV conflict check
    corner_step: float  # [m] spacing of path samples for blind-spot probes
    protective_field: float  # [m] protective field at standstill
    picking_speed: float  # [m/s] a believed worker slower than this is picking
    speed_levels: int  # speed tuning tries v_max·k/speed_levels
    behind_tolerance: float  # [m]
    reach_margin: float  # [m]
    robot_gap: float  # [m]
    prediction_sigma_cap: float  # [m] cap of the prediction σ(t) in the speed check

    @classmethod
    def from_config(cls, cfg: EnvConfig) -> AvoidanceParams:
        r, h, nav = cfg.robots, cfg.humans, cfg.nav
        return cls(
            v_max=r.v_max, decel=r.decel_max, emergency_decel=r.emergency_decel,
            robot_radius=r.radius, human_radius=h.radius,
            picking_extra=max(h.picking_radius - h.radius, 0.0), horizon_s=nav.horizon_s,
            k_sigma=nav.k_sigma, safety_margin=nav.safety_margin,
            conflict_sigma_cap=nav.conflict_sigma_cap, track_timeout_s=nav.track_timeout_s,
            corner_lookahead=nav.corner_lookahead, corner_probe=nav.corner_probe,
            reach_speed=nav.reach_speed, corner_risk=nav.corner_risk,
            anticipation=nav.anticipation, anticipation_sigma_cap=nav.anticipation_sigma_cap,
            dt_pred=nav.prediction_dt, corner_step=nav.corner_step,
            protective_field=r.protective_field, picking_speed=nav.picking_speed,
            speed_levels=nav.speed_levels, behind_tolerance=nav.behind_tolerance,
            reach_margin=nav.reach_margin, robot_gap=nav.robot_gap,
            prediction_sigma_cap=nav.prediction_sigma_cap)


class PathView(NamedTuple):
    """The planned paths (``nav.paths.Paths``); ``progress`` is written in place."""

    points: np.ndarray  # [n, w, 2]
    arc: np.ndarray  # [n, w]
    count: np.ndarray  # type: ignore[assignment]  # int [n]; the field shadows tuple.count
    progress: np.ndarray  # [n] arc length of the closest point


class BeliefView(NamedTuple):
    """What navigation reads from the beliefs now (``nav.control.belief_view``) and the own
    sight: [n, m] rows per robot (``mean`` [n, m, 4]), or one robot's [m] rows."""

    mean: np.ndarray  # [n, m, 4] extrapolated to now
    sig_p: np.ndarray  # [n, m] worst-direction position σ [m]
    sig_v: np.ndarray  # [n, m] velocity σ [m/s]
    has: np.ndarray  # bool [n, m] a confirmed belief
    age: np.ndarray  # [n, m] [s] (inf without a belief)
    visible: np.ndarray  # bool [n, m] in the robot's own sight at its latest sensor reading


class MapView(NamedTuple):
    """The static map for the kernels (``sim.layout.Layout``)."""

    boxes: np.ndarray  # [k, 4] shelves and walls
    coarse_free: np.ndarray  # bool [ny, nx] free cells of the geodesic grid
    cell: float  # [m] its cell size
    geo_rows: np.ndarray  # lazily filled geodesic rows (``GeoRows.kernel_args``)
    geo_slot: np.ndarray
    geo_used: np.ndarray
    free_area: float  # [m²] free area of the coarse grid (``Layout.coarse_free_space``)
    free_frac: float  # its fraction of the grid's cells


class PathAhead(NamedTuple):
    """One robot's path and where it is on it."""

    points: np.ndarray  # [w, 2]
    arc: np.ndarray  # [w]
    n_points: int  # points in use
    s0: float  # [m] progress along the path
    path_len: float  # [m]
    x: float  # [m] the robot's position now
    y: float


class Predictions(NamedTuple):
    """The workers one robot checks its motion against: CV predictions of its beliefs."""

    mean: np.ndarray  # [m, 4]
    sig_p: np.ndarray  # [m] [m]
    sig_v: np.ndarray  # [m] [m/s]
    usable: np.ndarray  # bool [m] recent and confident
    t_block: np.ndarray  # [m] [s] the prediction ends where its line enters a shelf
    extra: np.ndarray  # [m] [m] radius added for a picking worker


class ConflictCheck(NamedTuple):
    """How a predicted conflict is found (:func:`_first_conflict`)."""

    n_t: int  # time steps
    dt_pred: float  # [s] their spacing
    R0: float  # [m] robot + worker radius + margin
    k_sig: float  # safety radius per prediction σ
    behind: float  # [m] a conflict this far behind the robot at a later step is skipped
    behind_now: float  # [m] one this far behind it now ends the check of that worker


class CornerWork(NamedTuple):
    """Work space of the blind-spot rule (allocated once per tick)."""

    row: np.ndarray  # [cells] a geodesic row
    row32: np.ndarray  # float32 [cells] a row that found no room in the map's store
    free_area: float  # [m²] free area of the coarse grid
    free_frac: float  # its fraction of the map


class CruiseSamples(NamedTuple):
    """A robot's positions and path tangents at the check's time steps, driving on at v_max."""

    rx: np.ndarray  # [n_t] [m]
    ry: np.ndarray
    tx: np.ndarray  # [n_t] unit tangent
    ty: np.ndarray
    s: np.ndarray  # [n_t] [m] their arc lengths


@numba.njit(cache=True)
def _coarse(x: float, y: float, nx: int, ny: int, cell: float) -> int:
    i = min(max(int(x / cell), 0), nx - 1)
    j = min(max(int(y / cell), 0), ny - 1)
    return j * nx + i


@numba.njit(cache=True)
def ray_hit_fraction(x0: float, y0: float, dx: float, dy: float, boxes: np.ndarray) -> float:
    """Fraction u in [0, 1] of the segment (x0, y0) + u·(dx, dy) where it first enters a box
    (1.0 if it enters none; 0.0 if it starts inside one). Slab test; ``segment_blocked`` in
    ``perception.sensors`` answers only yes/no, prediction needs the entry point."""
    best = 1.0
    # the segment's bounding box, grown by 1e-9 m: a box clear of it cannot be entered, and
    # skipping it changes nothing (its slab test would fail: the margin is far above the
    # rounding of x0 + dx), but skips the divisions for most of the map
    x_lo, x_hi = min(x0, x0 + dx) - 1e-9, max(x0, x0 + dx) + 1e-9
    y_lo, y_hi = min(y0, y0 + dy) - 1e-9, max(y0, y0 + dy) + 1e-9
    for k in range(boxes.shape[0]):
        # one branch on the four tests (``|``, not ``or``: each test alone is a coin flip)
        if ((boxes[k, 0] > x_hi) | (boxes[k, 2] < x_lo)
                | (boxes[k, 1] > y_hi) | (boxes[k, 3] < y_lo)):
            continue
        t0, t1 = 0.0, best
        ok = True
        for ax in range(2):
            o = x0 if ax == 0 else y0
            d = dx if ax == 0 else dy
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


@numba.njit(cache=True)
def _brake_cap(floor: float, decel: float, dist: float) -> float:
    return math.sqrt(floor * floor + 2.0 * decel * max(dist, 0.0))


@numba.njit(cache=True)
def _field_cap(decel: float, emergency: float, field: float, dist: float) -> float:
    """Largest speed v with v²/(2·decel) + field + v²/(2·emergency) <= dist: braking normally
    to the conflict point keeps a worker out of the protective field (``field`` m at standstill
    + v²/(2·emergency))."""
    return math.sqrt(max(dist - field, 0.0) / (0.5 / decel + 0.5 / emergency))


@numba.njit(cache=True)
def _profile_s(v0: float, v_c: float, accel: float, t: float) -> float:
    """Path distance after ``t`` s changing speed from v0 to v_c at ``accel``, then cruising."""
    if abs(v_c - v0) < 1e-9:
        return v0 * t
    a = -accel if v_c < v0 else accel
    t1 = (v_c - v0) / a
    if t <= t1:
        return v0 * t + 0.5 * a * t * t
    return v0 * t1 + 0.5 * a * t1 * t1 + v_c * (t - t1)


@numba.njit(cache=True)
def _reach(path: PathAhead, v_top: float, t_end: float, radius: float) -> float:
    """How far [m] from the robot a body moving at speed u must be now -- farther than this
    plus u·t_end -- never to come within ``radius`` of the robot's positions in a check over
    ``t_end`` s at speeds up to ``v_top``: the check's first position is the robot's, the
    others are points of a path that is 1-Lipschitz in arc length, at most v_top·t_end along
    it from the robot's progress, whose point is the robot's distance to the path away from
    the robot. 1e-6 m spares the rounding of the check's own arithmetic."""
    sx0, sy0, _, _ = point_at(path.points, path.arc, path.n_points, path.s0)
    return v_top * t_end + math.hypot(sx0 - path.x, sy0 - path.y) + radius + 1e-6


# inlined, like the three rules: called per robot (and per speed level) in the control
# tick, the calls cost the tick several per cent
@numba.njit(cache=True, inline="always")
def _first_conflict(path: PathAhead, v0: float, v_c: float, accel: float, pred: Predictions,
                    chk: ConflictCheck, scratch: np.ndarray, sig_max: float
                    ) -> tuple[float, float]:
    """Path distance [m] to the first predicted conflict of the robot driving its path with the
    speed profile v0 -> v_c against the CV predictions of the usable beliefs (``mean`` [m, 4]),
    and the prediction σ [m] of that conflict; (-1.0, 0.0) when there is none within the
    horizon. The prediction σ(t) = sqrt(σ_p² + (σ_v t)²) is capped at ``sig_max``. A conflict
    more than ``behind_now`` behind the robot now ends the check of that worker, one more than
    ``behind`` behind at a later step is skipped. Interpolated between time steps. ``scratch``
    is work space [6, >= n_t] (the caller's, allocated once per tick).

    Every worker is checked even when a caller only asks whether there is a conflict: the
    interpolated distance of a conflict right after a skipped one (behind the robot) can come
    out negative, and a negative result reads as "none" (later workers overwrite it), so
    stopping at the first conflict would change the answer."""
    points, arc, count, s0, path_len = path.points, path.arc, path.n_points, path.s0, path.path_len
    x_now, y_now = path.x, path.y
    mean, sig_p, sig_v, usable = pred.mean, pred.sig_p, pred.sig_v, pred.usable
    t_block, extra = pred.t_block, pred.extra
    n_t, dt_pred, R0, k_sig = chk.n_t, chk.dt_pred, chk.R0, chk.k_sig
    behind, behind_now = chk.behind, chk.behind_now
    m = mean.shape[0]
    # the robot's trajectory does not depend on the worker: it is sampled once, when the
    # first usable worker is checked (one sample_path call: see its docstring)
    ds, sa, rx, ry = scratch[0], scratch[1], scratch[2], scratch[3]
    tx, ty = scratch[4], scratch[5]
    sampled = False
    best = -1.0
    best_sig = 0.0
    for j in range(m):
        if not usable[j]:
            continue
        prev_gap = 1e9
        prev_d = 0.0
        for k in range(n_t):
            t = k * dt_pred
            if t > t_block[j]:
                break
            if not sampled:
                for q in range(n_t):
                    ds[q] = min(_profile_s(v0, v_c, accel, q * dt_pred), path_len - s0)
                    sa[q] = s0 + ds[q]
                sample_path(points, arc, count, sa, n_t, rx, ry, tx, ty)
                rx[0], ry[0] = x_now, y_now
                sampled = True
            d = ds[k]
            hx = mean[j, 0] + mean[j, 2] * t
            hy = mean[j, 1] + mean[j, 3] * t
            sig = min(math.sqrt(sig_p[j] ** 2 + (sig_v[j] * t) ** 2), sig_max)
            dx, dy = hx - rx[k], hy - ry[k]
            gap = math.sqrt(dx * dx + dy * dy) - (R0 + extra[j] + k_sig * sig)
            if gap < 0.0:
                along = dx * tx[k] + dy * ty[k]
                if k == 0 and along < -behind_now:
                    break  # beside/behind the robot now: it is not closing on the worker
                if along < -behind:
                    prev_gap, prev_d = gap, d
                    continue
                dc = 0.0
                if k > 0:
                    f = prev_gap / (prev_gap - gap) if prev_gap < 1e8 else 1.0
                    dc = prev_d + f * (d - prev_d)
                if best < 0.0 or dc < best:
                    best = dc
                    best_sig = sig
                break
            prev_gap, prev_d = gap, d
    return best, best_sig


# inlined into speed_caps (see _first_conflict)
@numba.njit(cache=True, inline="always")
def _rule_tracked(p: AvoidanceParams, cap_i: float, v0: float, path: PathAhead,
                  bel: BeliefView, boxes: np.ndarray, n_t: int, scratch: np.ndarray) -> float:
    """Rule 1 (and 1b, anticipation) for one robot on ``path`` driving at v0 with the beliefs
    ``bel`` (its [m] rows) about the workers: the cap, ``cap_i`` where the rule does not
    bind."""
    v_max, decel, emergency = p.v_max, p.decel, p.emergency_decel
    r_r, r_h, pick_extra = p.robot_radius, p.human_radius, p.picking_extra
    horizon, k_sig, margin = p.horizon_s, p.k_sigma, p.safety_margin
    sig_cap, track_to, pick_speed = p.conflict_sigma_cap, p.track_timeout_s, p.picking_speed
    anticip, anticip_sig, dt_pred = p.anticipation, p.anticipation_sigma_cap, p.dt_pred
    field, n_levels, behind_now = p.protective_field, p.speed_levels, p.behind_tolerance
    sig_max = p.prediction_sigma_cap
    b_mean, b_sig_p, b_has, b_age = bel.mean, bel.sig_p, bel.has, bel.age
    m = b_mean.shape[0]
    R0 = r_r + r_h + margin
    usable = np.zeros(m, dtype=np.bool_)
    t_block = np.zeros(m)
    extra = np.zeros(m)
    # A worker out of reach (:func:`_reach`: at most max(|v0|, v_max) for the robot, the
    # largest safety radius of the checks below) cannot conflict in any of them: it is left
    # out (not usable), the same caps without its ray test and time steps.
    t_end = (n_t - 1) * dt_pred
    out_of_reach = _reach(path, max(abs(v0), v_max), t_end,
                          R0 + max(k_sig * max(sig_max, anticip_sig), 0.0))
    for j in range(m):
        if b_has[j] and b_age[j] <= track_to and b_sig_p[j] <= sig_cap:
            speed_j = math.hypot(b_mean[j, 2], b_mean[j, 3])
            extra_j = pick_extra if speed_j < pick_speed else 0.0
            gap_now = math.hypot(b_mean[j, 0] - path.x, b_mean[j, 1] - path.y)
            if gap_now - speed_j * t_end - extra_j > out_of_reach:
                continue
            usable[j] = True
            if speed_j < pick_speed:
                extra[j] = pick_extra  # a worker standing still is picking, with a cart
            # map-aware CV: a worker cannot walk through shelves; beyond the first
            # obstacle on its straight line it will have turned (unknown): not predicted
            t_block[j] = horizon * ray_hit_fraction(
                b_mean[j, 0], b_mean[j, 1], b_mean[j, 2] * horizon,
                b_mean[j, 3] * horizon, boxes)
    pred = Predictions(b_mean, b_sig_p, bel.sig_v, usable, t_block, extra)
    chk = ConflictCheck(n_t, dt_pred, R0, k_sig, r_r + r_h, behind_now)
    d_max, _ = _first_conflict(path, v0, v_max, decel, pred, chk, scratch, sig_max)
    floor_c = _field_cap(decel, emergency, field, d_max) if d_max >= 0.0 else v_max
    if d_max >= 0.0 and floor_c < cap_i:  # tuning cannot matter beyond stopping distance
        chosen = -1.0
        for lev in range(n_levels - 1, -1, -1):
            v_c = v_max * lev / n_levels
            d_c, _ = _first_conflict(path, v0, v_c, decel, pred, chk, scratch, sig_max)
            if d_c < 0.0:
                chosen = v_c
                break
        # never slower than needed to stop short of the conflict: tuning only smooths a
        # crossing (it must not creep towards a worker standing on the path)
        chosen = max(chosen, floor_c)
        if chosen < cap_i:
            cap_i = chosen
    if anticip > 0.0 and cap_i > (1.0 - anticip) * v_max:
        # 1b. anticipation: against conflicts predicted anywhere within the horizon (also
        # beyond stopping distance), keep the fastest speed level v_max·k/speed_levels whose
        # profile conflicts with no prediction, the prediction radius growing with σ(t)
        # (capped at anticipation_sigma_cap, not prediction_sigma_cap): a longer horizon sees
        # conflicts sooner, and predicts them worse. Bounded: never below (1 - c)·v_max.
        v_lo = (1.0 - anticip) * v_max
        chosen = v_lo
        for lev in range(n_levels, -1, -1):
            v_c = v_max * lev / n_levels
            if v_c < v_lo:
                break
            d_c, _ = _first_conflict(path, v0, v_c, decel, pred, chk, scratch, anticip_sig)
            if d_c < 0.0:
                chosen = v_c
                break
        if chosen < cap_i:
            cap_i = chosen
    return cap_i


# inlined into speed_caps (see _first_conflict)
@numba.njit(cache=True, inline="always")
def _rule_blind_spots(p: AvoidanceParams, cap_i: float, floor_i: float, path: PathAhead,
                      bel: BeliefView, grid: MapView, work: CornerWork) -> float:
    """Rule 2 for one robot on ``path`` with creep floor ``floor_i`` and the beliefs ``bel``
    (its [m] rows): the braking cap before the first blind intersection whose believed risk
    exceeds ``corner_risk``, ``cap_i`` where there is none (or it would cap less)."""
    v_max, decel, k_sig = p.v_max, p.decel, p.k_sigma
    look, probe, reach = p.corner_lookahead, p.corner_probe, p.reach_speed
    risk_max, c_step, reach_margin = p.corner_risk, p.corner_step, p.reach_margin
    points, arc, count, s0, path_len = path.points, path.arc, path.n_points, path.s0, path.path_len
    x, y = path.x, path.y
    b_mean, b_sig_p, b_has, b_age, visible = bel.mean, bel.sig_p, bel.has, bel.age, bel.visible
    boxes, coarse_free, cell = grid.boxes, grid.coarse_free, grid.cell
    geo_rows, geo_slot, geo_used = grid.geo_rows, grid.geo_slot, grid.geo_used
    row, row32, free_area, free_frac = work.row, work.row32, work.free_area, work.free_frac
    m = b_mean.shape[0]
    ny, nx = coarse_free.shape
    zone = probe * 2.0  # [m²] the hidden approach a probe stands for
    n_s = int(look / c_step)
    for k in range(1, n_s + 1):
        s = s0 + k * c_step
        if s > path_len:
            break
        c = _brake_cap(floor_i, decel, s - s0 - c_step)
        if c >= cap_i:
            break  # farther samples cap less
        sx, sy, tx, ty = point_at(points, arc, count, s)
        for q in range(2):  # left, then right of the path
            if q == 0:
                qx, qy = sx - ty * probe, sy + tx * probe
            else:
                qx, qy = sx + ty * probe, sy - tx * probe
            if qx <= 0.0 or qy <= 0.0 or qx >= nx * cell or qy >= ny * cell:
                continue
            qc = _coarse(qx, qy, nx, ny, cell)
            if not coarse_free[qc // nx, qc % nx]:
                continue
            if segment_blocked(sx, sy, qx, qy, boxes):
                continue
            if not segment_blocked(x, y, qx, qy, boxes):
                continue  # the robot sees the approach: nothing hides there
            t_arr = (s - s0) / v_max
            risk = 0.0
            q_row = geo_slot[qc]
            q_tmp = False
            for j in range(m):
                if visible[j]:
                    continue
                if not b_has[j]:
                    risk += zone / free_area  # never seen: anywhere in the free space
                else:
                    hc = _coarse(b_mean[j, 0], b_mean[j, 1], nx, ny, cell)
                    rho = reach * (b_age[j] + t_arr) + k_sig * b_sig_p[j] + reach_margin
                    no_row = q_row < 0 and not q_tmp
                    # without a row yet: a worker whose walking distance exceeds rho whatever
                    # the row holds (the bound) and whose straight distance does too (used if
                    # the row says unreachable) adds nothing, and needs no row
                    if (no_row and row_lower_bound(qc, hc, nx) > rho
                            and math.hypot(b_mean[j, 0] - qx, b_mean[j, 1] - qy) > rho):
                        d = np.inf
                    else:
                        if no_row:
                            dijkstra_row(coarse_free, qc, row)
                            if geo_used[0] < geo_rows.shape[0]:
                                q_row = geo_used[0]
                                geo_rows[q_row, :] = row
                                geo_slot[qc] = q_row
                                geo_used[0] += 1
                            else:
                                row32[:] = row
                                q_tmp = True
                        d = row32[hc] if q_tmp else geo_rows[q_row, hc]
                        if not math.isfinite(d):  # believed inside a shelf (noise): Euclidean
                            d = math.hypot(b_mean[j, 0] - qx, b_mean[j, 1] - qy)
                    if d <= rho:
                        # spread over the free area the worker could have walked into
                        risk += zone / min(max(free_frac * math.pi * rho * rho, zone),
                                           free_area)
                if risk > risk_max:
                    return c
    return cap_i


# inlined into speed_caps (see _first_conflict)
@numba.njit(cache=True, inline="always")
def _rule_robots(p: AvoidanceParams, i: int, cap_i: float, active: np.ndarray,
                 pose: np.ndarray, robot_vel: np.ndarray, cruise: CruiseSamples,
                 path: PathAhead, n_t: int) -> tuple[float, float]:
    """Rule 3 for robot i on ``path``: (the cap the higher-priority robots impose, v_max if
    none; the new cap). ``cruise`` is work space for robot i's positions driving on at v_max.

    A higher-priority robot out of reach (:func:`_reach` with radius 2·r + margin) would
    fail the test at every step: it is skipped, and robot i's samples are taken only for a
    robot in reach."""
    v_max, decel, r_r, margin = p.v_max, p.decel, p.robot_radius, p.safety_margin
    dt_pred, robot_gap = p.dt_pred, p.robot_gap
    rx, ry, tx_, ty_ = cruise.rx, cruise.ry, cruise.tx, cruise.ty
    s0, path_len, x, y = path.s0, path.path_len, path.x, path.y
    t_end = (n_t - 1) * dt_pred
    R = 2 * r_r + margin
    out_of_reach = _reach(path, v_max, t_end, R)
    sampled = False
    robot_cap = v_max
    for j in range(i):
        if not active[j]:
            continue
        if (math.hypot(pose[j, 0] - x, pose[j, 1] - y)
                - math.hypot(robot_vel[j, 0], robot_vel[j, 1]) * t_end > out_of_reach):
            continue
        if not sampled:
            s_cruise = cruise.s
            for k in range(n_t):
                s_cruise[k] = min(s0 + v_max * k * dt_pred, path_len)
            sample_path(path.points, path.arc, path.n_points, s_cruise, n_t, rx, ry, tx_, ty_)
            rx[0], ry[0] = x, y
            sampled = True
        for k in range(n_t):
            t = k * dt_pred
            hx = pose[j, 0] + robot_vel[j, 0] * t
            hy = pose[j, 1] + robot_vel[j, 1] * t
            dx, dy = hx - rx[k], hy - ry[k]
            if dx * dx + dy * dy < R * R:
                if dx * tx_[k] + dy * ty_[k] < 0.0:
                    continue
                d = min(s0 + v_max * t, path_len) - s0
                c = _brake_cap(0.0, decel, d - robot_gap)
                robot_cap = min(robot_cap, c)
                if c < cap_i:
                    cap_i = c
                break
    return robot_cap, cap_i


@numba.njit(cache=True)
def speed_caps(p: AvoidanceParams, pose: np.ndarray, speed: np.ndarray, robot_vel: np.ndarray,
               active: np.ndarray, ignore_robots: np.ndarray, corner_floor: np.ndarray,
               paths: PathView, beliefs: BeliefView, grid: MapView
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed cap [n], binding cause [n] (CAUSE_*), and robot-caused cap [n] for the watchdog:
    the three rules of the module docstring, one function each, the smallest cap wins.

    ``beliefs`` are robot i's beliefs about human j ([n, m] or [n, m, 4]), already predicted
    to now, and whether i sees j at its latest sensor reading; ``active`` robots still
    driving; ``corner_floor`` each robot's creep floor at blind intersections;
    ``ignore_robots`` the watchdog's pass-through. ``grid.geo_rows``/``geo_slot``/``geo_used``
    are the layout's lazily filled geodesic-distance rows (``sim.layout.GeoRows``; a row a
    probe needs is computed here and kept while there is room).
    """
    v_max, horizon, dt_pred = p.v_max, p.horizon_s, p.dt_pred
    points, arc, count, progress = paths.points, paths.arc, paths.count, paths.progress
    geo_rows = grid.geo_rows
    n = pose.shape[0]
    cap = np.full(n, v_max)
    cause = np.zeros(n, dtype=np.int64)
    robot_cap = np.full(n, v_max)
    n_t = int(horizon / dt_pred) + 1
    rx = np.empty(n_t)
    ry = np.empty(n_t)
    tx_ = np.empty(n_t)
    ty_ = np.empty(n_t)
    s_cruise = np.empty(n_t)
    scratch = np.empty((6, n_t))  # _first_conflict's trajectory samples
    row = np.empty(geo_rows.shape[1])
    row32 = np.empty(geo_rows.shape[1], dtype=np.float32)  # a row that found no room
    work = CornerWork(row, row32, grid.free_area, grid.free_frac)
    cruise = CruiseSamples(rx, ry, tx_, ty_, s_cruise)
    for i in range(n):
        if not active[i]:
            continue
        s0 = progress[i]
        path_len = arc[i, count[i] - 1]
        pts, ar = points[i], arc[i]  # row views taken once (a view per call costs refcounts)
        path = PathAhead(pts, ar, count[i], s0, path_len, pose[i, 0], pose[i, 1])
        bel = BeliefView(beliefs.mean[i], beliefs.sig_p[i], beliefs.sig_v[i], beliefs.has[i],
                         beliefs.age[i], beliefs.visible[i])
        # 1. tracked workers: speed tuning against constant-velocity predictions
        c = _rule_tracked(p, cap[i], speed[i], path, bel, grid.boxes, n_t, scratch)
        if c < cap[i]:
            cap[i] = c
            cause[i] = CAUSE_HUMAN
        # 2. blind spots along the path ahead
        c = _rule_blind_spots(p, cap[i], corner_floor[i], path, bel, grid, work)
        if c < cap[i]:
            cap[i] = c
            cause[i] = CAUSE_CORNER
        # 3. higher-priority robots
        if ignore_robots[i]:
            continue
        robot_cap[i], c = _rule_robots(p, i, cap[i], active, pose, robot_vel, cruise, path,
                                       n_t)
        if c < cap[i]:
            cap[i] = c
            cause[i] = CAUSE_ROBOT
    return cap, cause, robot_cap
