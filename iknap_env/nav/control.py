"""One robot control tick as two numba kernels (belief view, then caps → safety → drive).

As some sixty small numpy operations per tick, the Python overhead at n = m = 10 would cost more
than the arithmetic (the speed goal: 200 simulated s per wall s, docs/design.md). The kernels do
elementwise IEEE arithmetic, two-term sums and libm ``cos``/``sin``/``hypot`` in a fixed order;
``tests/nav/test_control_kernel.py`` guards them with golden whole-episode digests (a rule is
written once, here).

The rules themselves are documented where they live: belief-based speed caps in
``nav.avoidance``, path following in ``nav.paths``, the drive limits in ``sim.robots``, the
protective stop and the stop-and-creep floor in ``Simulation._control``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from iknap_env.config import EnvConfig
from iknap_env.nav.avoidance import (
    CAUSE_CORNER,
    CAUSE_HUMAN,
    CAUSE_ROBOT,
    AvoidanceParams,
    BeliefView,
    MapView,
    PathView,
    speed_caps,
)
from iknap_env.nav.paths import pure_pursuit
from iknap_env.perception.gaussian import pos_sigma_of
from iknap_env.sim.robots import drive_step

__all__ = ["ControlParams", "Robots", "Bodies", "PathView", "BeliefView", "BeliefState",
           "MapView", "NavState", "TickStats", "belief_view", "control_tick", "run_control_tick",
           "ControlTick",
           "EVENT_CORNER_STOP", "EVENT_WATCHDOG", "EVENT_PROTECTIVE_STOP", "N_EVENTS",
           "SLOWED_HUMAN", "SLOWED_CORNER", "SLOWED_ROBOT", "N_SLOWED"]

#: positions in :attr:`TickStats.events` (int64 counts per episode)
EVENT_CORNER_STOP, EVENT_WATCHDOG, EVENT_PROTECTIVE_STOP = 0, 1, 2
N_EVENTS = 3
#: positions in :attr:`TickStats.slowed` (robot·s slowed, by the binding cause)
SLOWED_HUMAN, SLOWED_CORNER, SLOWED_ROBOT = 0, 1, 2
N_SLOWED = 3


class ControlParams(NamedTuple):
    """The control tick's own parameters (meanings, units and defaults: ``RobotConfig`` and
    ``NavConfig``); built by :meth:`from_config`."""

    v_max: float
    decel_max: float
    emergency_decel: float
    robot_radius: float
    human_radius: float
    corner_stop_s: float
    corner_speed: float
    watchdog_s: float
    protective_stop_s: float
    goal_tolerance: float
    accel_max: float
    omega_max: float
    lookahead: float
    heading_gain: float
    turn_in_place_angle: float
    stop_speed: float
    watchdog_pass_s: float
    goal_approach_speed: float
    protective_field: float
    protective_field_width: float
    protective_min_speed: float
    slowdown_fraction: float

    @classmethod
    def from_config(cls, cfg: EnvConfig) -> ControlParams:
        r, nav = cfg.robots, cfg.nav
        return cls(
            v_max=r.v_max, decel_max=r.decel_max, emergency_decel=r.emergency_decel,
            robot_radius=r.radius, human_radius=cfg.humans.radius,
            corner_stop_s=nav.corner_stop_s, corner_speed=nav.corner_speed,
            watchdog_s=nav.watchdog_s, protective_stop_s=r.protective_stop_s,
            goal_tolerance=r.goal_tolerance, accel_max=r.accel_max, omega_max=r.omega_max,
            lookahead=r.lookahead, heading_gain=r.heading_gain,
            turn_in_place_angle=r.turn_in_place_angle,
            stop_speed=r.stop_speed, watchdog_pass_s=nav.watchdog_pass_s,
            goal_approach_speed=r.goal_approach_speed, protective_field=r.protective_field,
            protective_field_width=r.protective_field_width,
            protective_min_speed=r.protective_min_speed,
            slowdown_fraction=nav.slowdown_fraction)


@numba.njit(cache=True)
def belief_view(mean: np.ndarray, cov: np.ndarray, has: np.ndarray, t_update: np.ndarray,
                track_since: np.ndarray, t: float, lag: float, confirm_s: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What navigation reads from the beliefs now: (mean extrapolated by ``lag`` [n, m, 4],
    worst-direction σ_pos [n, m], σ_vel [n, m], age [n, m] (inf without a belief),
    confirmed [n, m]: has a belief tracked for at least ``confirm_s``)."""
    return _belief_rows(mean, cov, has, t_update, track_since, t, lag, confirm_s,
                        np.ones(has.shape[0], dtype=np.bool_))


@numba.njit(cache=True)
def _belief_rows(mean: np.ndarray, cov: np.ndarray, has: np.ndarray, t_update: np.ndarray,
                 track_since: np.ndarray, t: float, lag: float, confirm_s: float,
                 rows: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`belief_view` of the robots ``rows`` (bool [n]); the other robots' rows hold the
    unextrapolated means and zeros (the control tick reads the rows of driving robots only).
    Row by row, the same values as over the whole store."""
    n, m = has.shape
    out = mean.copy()
    sig_p = np.zeros((n, m))
    sig_v = np.zeros((n, m))
    age = np.zeros((n, m))
    confirmed = np.zeros((n, m), dtype=np.bool_)
    for i in range(n):
        if not rows[i]:
            continue
        for j in range(m):
            if lag > 0:
                out[i, j, 0] += out[i, j, 2] * lag
                out[i, j, 1] += out[i, j, 3] * lag
            sig_p[i, j] = pos_sigma_of(cov[i, j])
            sig_v[i, j] = math.sqrt(max(cov[i, j, 2, 2], cov[i, j, 3, 3]))
            age[i, j] = t - t_update[i, j] if has[i, j] else np.inf
            confirmed[i, j] = has[i, j] and (t - track_since[i, j] >= confirm_s - 1e-9)
    return out, sig_p, sig_v, age, confirmed


class Robots(NamedTuple):
    """The robots' drive state [n] (the simulation's; written in place by the tick)."""

    pose: np.ndarray  # [n, 3] x, y [m], heading [rad]
    speed: np.ndarray  # [n] forward speed [m/s]
    at_goal: np.ndarray  # bool [n]
    goal: np.ndarray  # [n, 2] [m]


class Bodies(NamedTuple):
    """What the physics says now (read only)."""

    robot_pos: np.ndarray  # [n, 2] [m]
    robot_vel: np.ndarray  # [n, 2] [m/s]
    human_pos: np.ndarray  # [m, 2] [m] (only for the protective field of visible workers)


class BeliefState(NamedTuple):
    """The belief store and the own sight as the control tick takes them (the same arrays,
    updated in place, for a whole episode): it derives the :class:`BeliefView` itself
    (:func:`belief_view`, the means extrapolated by the tick's ``lag``), so a tick is one
    kernel call."""

    mean: np.ndarray  # [n, m, 4] at the belief time
    cov: np.ndarray  # [n, m, 4, 4]
    has: np.ndarray  # bool [n, m]
    t_update: np.ndarray  # [n, m] [s]
    track_since: np.ndarray  # [n, m] [s] start of the current track (confirmation)
    visible: np.ndarray  # bool [n, m] in the robot's own sight at its latest sensor reading
    confirm_s: float  # [s] a belief counts once tracked this long


class NavState(NamedTuple):
    """Navigation's own state per robot (arrays [n], written in place by the tick and by the
    simulation's collision handling): owned by ``nav``, one typed object."""

    cap: np.ndarray  # [m/s] latest speed cap
    cause: np.ndarray  # int64 binding cause of the latest cap (``CAUSE_*``)
    corner_stop_since: np.ndarray  # [s] NaN unless stopped at a blind intersection
    pass_through_until: np.ndarray  # [s] released by the watchdog: passes through robots until
    yield_since: np.ndarray  # [s] NaN unless yielding to a robot
    recover_until: np.ndarray  # [s] stopped after a collision until then
    protect_until: np.ndarray  # [s] protective stop (hard stop and hold) until then

    @classmethod
    def new(cls, n: int, v_max: float) -> NavState:
        return cls(cap=np.full(n, v_max), cause=np.zeros(n, dtype=np.int64),
                   corner_stop_since=np.full(n, np.nan), pass_through_until=np.zeros(n),
                   yield_since=np.full(n, np.nan), recover_until=np.zeros(n),
                   protect_until=np.zeros(n))


class TickStats(NamedTuple):
    """The episode statistics the ticks add to, in place: ``slowdown`` [robot·s] and
    ``arrival`` [s] per robot, ``events`` int64 [N_EVENTS] (corner stops, watchdog releases,
    protective stops: ``EVENT_*``) and ``slowed`` [N_SLOWED] [robot·s] (robots slowed by a
    worker, a blind corner, a robot, times the tick length: ``SLOWED_*``)."""

    slowdown: np.ndarray
    arrival: np.ndarray
    events: np.ndarray
    slowed: np.ndarray


@numba.njit(cache=True)
def control_tick(avoid: AvoidanceParams, p: ControlParams, t: float, dt: float, lag: float,
                 robots: Robots, bodies: Bodies, paths: PathView, beliefs: BeliefState,
                 grid: MapView, nav: NavState, stats: TickStats) -> np.ndarray:
    """One control tick of every robot; returns the body velocities [n, 2].

    ``beliefs`` is the raw store (:class:`BeliefState`); the tick reads it through
    :func:`belief_view`, the means extrapolated by ``lag`` [s] (now minus the belief time).
    Updates in place: ``robots`` (pose x, y from the bodies; heading, speed, at_goal),
    ``paths.progress``, ``nav`` (the cap and cause of this tick, the timers) and ``stats``
    (see :class:`TickStats`). ``nav.cause`` is read as the previous tick's binding cause
    before it is overwritten. ``p`` is a :class:`ControlParams`. A caller in Python calls
    :func:`run_control_tick` (the same arguments, dispatched faster).
    """
    v_max, decel_max, emergency = p.v_max, p.decel_max, p.emergency_decel
    r_r, r_h = p.robot_radius, p.human_radius
    corner_stop_s, corner_speed, watchdog_s = p.corner_stop_s, p.corner_speed, p.watchdog_s
    protect_s, goal_tol, accel_max = p.protective_stop_s, p.goal_tolerance, p.accel_max
    omega_max, lookahead, heading_gain = p.omega_max, p.lookahead, p.heading_gain
    turn_angle, stop_speed, pass_s = p.turn_in_place_angle, p.stop_speed, p.watchdog_pass_s
    goal_floor, field_base = p.goal_approach_speed, p.protective_field
    field_side, protect_min = p.protective_field_width, p.protective_min_speed
    slow_frac = p.slowdown_fraction
    pose, speed, at_goal, goal = robots.pose, robots.speed, robots.at_goal, robots.goal
    robot_pos, robot_vel, human_pos = bodies.robot_pos, bodies.robot_vel, bodies.human_pos
    points, arc, count, progress = paths.points, paths.arc, paths.count, paths.progress
    visible = beliefs.visible
    cap_out, cause, corner_stop_since = nav.cap, nav.cause, nav.corner_stop_since
    pass_through_until, yield_since = nav.pass_through_until, nav.yield_since
    recover_until = nav.recover_until
    protect_until = nav.protect_until
    slowdown, arrival, events, slowed = stats.slowdown, stats.arrival, stats.events, stats.slowed
    n_corner_stops = 0  # this tick's counts
    n_watchdog = 0
    n_hard_stops = 0
    n_slowed_human = 0
    n_slowed_corner = 0
    n_slowed_robot = 0
    n = pose.shape[0]
    m = human_pos.shape[0]
    active = np.empty(n, dtype=np.bool_)
    ignore = np.empty(n, dtype=np.bool_)
    floor = np.empty(n)
    for i in range(n):
        pose[i, 0] = robot_pos[i, 0]
        pose[i, 1] = robot_pos[i, 1]
        active[i] = not at_goal[i]
        ignore[i] = pass_through_until[i] > t
        # stop-and-creep at blind intersections: stopped for corner_stop_s -> may creep on
        if cause[i] == CAUSE_CORNER:
            if speed[i] < stop_speed and math.isnan(corner_stop_since[i]):
                n_corner_stops += 1
                corner_stop_since[i] = t
        else:
            corner_stop_since[i] = np.nan
        floor[i] = corner_speed if t - corner_stop_since[i] >= corner_stop_s else 0.0
    mean, sig_p, sig_v, age, has = _belief_rows(beliefs.mean, beliefs.cov, beliefs.has,
                                                beliefs.t_update, beliefs.track_since, t,
                                                lag, beliefs.confirm_s, active)
    cap, new_cause, robot_cap = speed_caps(
        avoid, pose, speed, robot_vel, active, ignore, floor, paths,
        BeliefView(mean, sig_p, sig_v, has, age, visible), grid)
    # watchdog: yielding to robots for too long -> pass through them for watchdog_pass_s
    for i in range(n):
        yielding = active[i] and robot_cap[i] < stop_speed
        if not yielding:
            yield_since[i] = np.nan
            continue
        if math.isnan(yield_since[i]):
            yield_since[i] = t
        if t - yield_since[i] > watchdog_s:
            pass_through_until[i] = t + pass_s
            yield_since[i] = np.nan
            n_watchdog += 1
    omega, factor = pure_pursuit(points, arc, count, progress, pose, lookahead, heading_gain,
                                 omega_max, turn_angle)
    v_target = np.empty(n)
    decel = np.empty(n)
    field_w = r_r + r_h + field_side
    for i in range(n):
        # slow down on the final approach to the goal
        remaining = arc[i, count[i] - 1] - progress[i]
        goal_cap = math.sqrt(2 * decel_max * max(remaining, 0.0)) + goal_floor
        v = min(min(cap[i], goal_cap), v_max * factor[i])
        if not active[i]:
            v = 0.0
            omega[i] = 0.0
        if recover_until[i] > t:
            v = 0.0
        # protective field: a visible worker ahead closer than the emergency braking distance
        if m > 0:
            hx, hy = math.cos(pose[i, 2]), math.sin(pose[i, 2])
            field = field_base + speed[i] ** 2 / (2 * emergency)
            intrude = False
            for j in range(m):
                if not visible[i, j]:
                    continue
                rx = human_pos[j, 0] - robot_pos[i, 0]
                ry = human_pos[j, 1] - robot_pos[i, 1]
                lon = (rx * hx + ry * hy) - r_r - r_h
                lat = abs(rx * hy - ry * hx)
                if lon > -r_r and lon < field and lat < field_w:
                    intrude = True
                    break
            if intrude and active[i] and speed[i] > protect_min and protect_until[i] <= t:
                protect_until[i] = t + speed[i] / emergency + protect_s
                n_hard_stops += 1
        protecting = protect_until[i] > t
        if protecting:
            v = 0.0
        v_target[i] = v
        # the planner may brake firmly for a believed worker; other limits brake normally
        firm = protecting or (new_cause[i] == CAUSE_HUMAN and cap[i] <= v + 1e-9)
        decel[i] = emergency if firm else decel_max
    vel = drive_step(pose, speed, omega, v_target, decel, dt, accel_max, omega_max)
    # bookkeeping: slowdown time (avoidance cap binding below slowdown_fraction of cruise)
    for i in range(n):
        if (active[i] and cap[i] < slow_frac * v_max and recover_until[i] <= t
                and protect_until[i] <= t):
            slowdown[i] += dt
            if new_cause[i] == CAUSE_HUMAN:
                n_slowed_human += 1
            elif new_cause[i] == CAUSE_CORNER:
                n_slowed_corner += 1
            elif new_cause[i] == CAUSE_ROBOT:
                n_slowed_robot += 1
    # the episode totals (the tick's slowed robots times its length, cause by cause)
    events[EVENT_CORNER_STOP] += n_corner_stops
    events[EVENT_WATCHDOG] += n_watchdog
    events[EVENT_PROTECTIVE_STOP] += n_hard_stops
    slowed[SLOWED_HUMAN] += dt * n_slowed_human
    slowed[SLOWED_CORNER] += dt * n_slowed_corner
    slowed[SLOWED_ROBOT] += dt * n_slowed_robot
    # arrivals
    for i in range(n):
        if active[i] and math.hypot(robot_pos[i, 0] - goal[i, 0],
                                    robot_pos[i, 1] - goal[i, 1]) < goal_tol:
            at_goal[i] = True
            arrival[i] = t
            speed[i] = 0.0
    cap_out[:] = cap
    cause[:] = new_cause
    return vel


@numba.njit(cache=True)
def _control_tick_fields(avoid: tuple, p: tuple, t: float, dt: float, lag: float,
                         robots: tuple, bodies: tuple, paths: tuple, beliefs: tuple, grid: tuple,
                         nav: tuple, stats: tuple) -> np.ndarray:
    """:func:`control_tick` with each structured argument given as the plain tuple of its
    fields, rebuilt here by class (:func:`run_control_tick`)."""
    return control_tick(AvoidanceParams(*avoid), ControlParams(*p), t, dt, lag, Robots(*robots),
                        Bodies(*bodies), PathView(*paths), BeliefState(*beliefs),
                        MapView(*grid), NavState(*nav), TickStats(*stats))


def run_control_tick(avoid: AvoidanceParams, p: ControlParams, t: float, dt: float, lag: float,
                     robots: Robots, bodies: Bodies, paths: PathView, beliefs: BeliefState,
                     grid: MapView, nav: NavState, stats: TickStats) -> np.ndarray:
    """:func:`control_tick` called from Python: numba's dispatcher types a plain tuple in C
    but a NamedTuple by its class and field names (about 1 us per argument, some 10 us for
    these nine, as long as a 12-robot tick's arithmetic), so the NamedTuples cross into numba
    as ``tuple(x)`` and are rebuilt by class there: the field order is each class's own."""
    return _control_tick_fields(tuple(avoid), tuple(p), t, dt, lag, tuple(robots), tuple(bodies),
                                tuple(paths), tuple(beliefs), tuple(grid), tuple(nav),
                                tuple(stats))


class ControlTick:
    """:func:`run_control_tick` bound to the groups of one episode that keep their arrays for
    the whole episode (the parameters, the robots, the bodies, the beliefs, the navigation
    state, the statistics): they are converted to ``tuple(group)`` once, here. A call takes
    the tick's time, length and belief lag, and converts the paths and the map only when they
    are not the views of the previous call (a replan that grew the paths, the map's growing
    geodesic rows). The same kernel, the same arguments: the same tick to the last bit."""

    def __init__(self, avoid: AvoidanceParams, p: ControlParams, robots: Robots, bodies: Bodies,
                 beliefs: BeliefState, nav: NavState, stats: TickStats):
        self.avoid, self.params, self.robots, self.bodies = avoid, p, robots, bodies
        self.beliefs, self.nav, self.stats = beliefs, nav, stats
        self._avoid, self._params = tuple(avoid), tuple(p)
        self._robots, self._bodies = tuple(robots), tuple(bodies)
        self._beliefs, self._nav, self._stats = tuple(beliefs), tuple(nav), tuple(stats)
        self._paths: tuple[PathView | None, tuple] = (None, ())  # (view, its fields)
        self._grid: tuple[MapView | None, tuple] = (None, ())

    def arguments(self, t: float, dt: float, lag: float, paths: PathView,
                  grid: MapView) -> tuple:
        """The :func:`run_control_tick` arguments of the call ``self(t, dt, lag, paths,
        grid)`` (for a benchmark that replays ticks)."""
        return (self.avoid, self.params, t, dt, lag, self.robots, self.bodies, paths,
                self.beliefs, grid, self.nav, self.stats)

    def __call__(self, t: float, dt: float, lag: float, paths: PathView,
                 grid: MapView) -> np.ndarray:
        """One control tick at time ``t`` of length ``dt``, the beliefs ``lag`` s old: the
        body velocities [n, 2]."""
        if self._paths[0] is not paths:
            self._paths = (paths, tuple(paths))
        if self._grid[0] is not grid:
            self._grid = (grid, tuple(grid))
        return _control_tick_fields(self._avoid, self._params, t, dt, lag, self._robots,
                                    self._bodies, self._paths[1], self._beliefs,
                                    self._grid[1], self._nav, self._stats)
