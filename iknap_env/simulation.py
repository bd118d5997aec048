"""The simulation core: one communication cycle of the whole chain, free of the RL API.

``Simulation.cycle(requests)`` runs one communication cycle of period δt = 1/f:

1. the requests (bool [n, n, m], sender-receiver-subject) are admitted under the budget B by
   the channel and queued with the latency;
2. δt/Δt physics steps follow; on the way, at their own rates:
   * **control** (``robots.control_hz``): due messages are delivered and fused into the
     receivers' beliefs; navigation computes each robot's belief-based speed cap; pure pursuit
     and the differential-drive limits turn it into body velocities;
   * **crowd** (``humans.crowd_hz``): FSM + roadmap + ORCA give the humans' velocities;
   * **perception** (``sensors.sensor_hz``): line of sight, noisy observations, Kalman predict
     and update of every (robot, human) belief;
3. robot-human contacts from pymunk are counted (``contacts``); a contact while the robot
   moves faster than ``robots.collision_speed`` (and is neither at its goal nor recovering) is a
   **collision** -- whoever walked into whom: a robot must be standing still when a person
   touches it -- and the robot then stops for ``recovery_s``.

At the end of a cycle, the snapshot robots upload (``uplink()``) is rebuilt. Everything random
draws from the one ``numpy.random.Generator`` passed to ``reset``.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from iknap_env import scenarios
from iknap_env.comm.channel import Channel, pair_costs_kernel
from iknap_env.comm.uplink import Uplink
from iknap_env.config import EnvConfig
from iknap_env.metrics import EpisodeEnd, measure
from iknap_env.nav.avoidance import AvoidanceParams
from iknap_env.nav.control import (
    EVENT_CORNER_STOP,
    EVENT_PROTECTIVE_STOP,
    EVENT_WATCHDOG,
    N_EVENTS,
    N_SLOWED,
    SLOWED_CORNER,
    SLOWED_HUMAN,
    SLOWED_ROBOT,
    BeliefState,
    Bodies,
    ControlParams,
    ControlTick,
    MapView,
    NavState,
    PathView,
    Robots,
    TickStats,
    belief_view,
)
from iknap_env.nav.paths import Paths
from iknap_env.nav.planner import believed_blockers, changed_blockers, plan_around
from iknap_env.perception.belief import Beliefs
from iknap_env.perception.sensors import (
    SensorParams,
    draw_noise,
    mutual_occlusion_kernel,
)
from iknap_env.perception.tick import (
    BeliefArrays,
    Prediction,
    SenseParams,
    Tracks,
    deliver_tick,
    perceive_tick,
    squared_error_sum,
)
from iknap_env.rewards import MessageCredit
from iknap_env.sim.crowd import Crowd, CrowdParams
from iknap_env.sim.layout import COARSE, Layout, PlacementError, generate_layout
from iknap_env.sim.robots import DriveParams
from iknap_env.sim.world import World

__all__ = ["Simulation", "EpisodeStats", "PHASES"]

#: The phases :meth:`Simulation.time_phases` times: name -> (owner, method). ``control``
#: includes ``replan`` and ``control_tick``; the others do not overlap.
PHASES: dict[str, tuple[str, str]] = {
    "physics": ("world", "step"),
    "control": ("sim", "_control"),
    "control_tick": ("sim", "_control_tick"),
    "replan": ("sim", "_replan"),
    "crowd": ("sim", "_crowd"),
    "perception": ("sim", "_sense"),
    "contacts": ("sim", "_contacts"),
    "admission": ("sim", "_admit"),
    "delivery": ("sim", "_deliver"),
    "snapshot": ("sim", "_snapshot"),
}


def _timed(fn, phase: str, totals: dict[str, float]):
    """``fn`` with its wall time added to ``totals[phase]``."""
    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[phase] = totals.get(phase, 0.0) + time.perf_counter() - t0

    timed._phase = phase  # type: ignore[attr-defined]
    return timed


@dataclass
class EpisodeStats:
    """Running totals of one episode (turned into the metrics dict by ``metrics()``)."""

    n: int
    arrival: np.ndarray = field(init=False)
    collisions: np.ndarray = field(init=False)
    contacts: int = 0
    slowdown: np.ndarray = field(init=False)
    #: corner stops, watchdog releases, protective stops (int64 [N_EVENTS] at the
    #: ``nav.control.EVENT_*`` positions; the control tick adds)
    events: np.ndarray = field(init=False)
    #: robot·s slowed by a worker, a blind corner, a robot ([N_SLOWED] at the
    #: ``nav.control.SLOWED_*`` positions; the control tick adds)
    slowed: np.ndarray = field(init=False)
    surprises: int = 0
    requested: int = 0
    masked: int = 0
    delivered: int = 0
    dropped: int = 0
    bw_used: float = 0.0
    bw_offered: float = 0.0
    budget_violations: int = 0
    rmse_sq: float = 0.0
    rmse_count: int = 0
    replans: int = 0
    tasks: int = 0  # lifelong: completed tasks
    task_time: float = 0.0  # [s] lifelong: their summed durations

    def __post_init__(self) -> None:
        self.arrival = np.full(self.n, np.nan)
        self.collisions = np.zeros(self.n, dtype=np.int64)
        self.slowdown = np.zeros(self.n)
        self.events = np.zeros(N_EVENTS, dtype=np.int64)
        self.slowed = np.zeros(N_SLOWED)

    corner_stops = property(lambda self: int(self.events[EVENT_CORNER_STOP]))
    watchdog = property(lambda self: int(self.events[EVENT_WATCHDOG]))
    hard_stops = property(lambda self: int(self.events[EVENT_PROTECTIVE_STOP]))
    slow_human = property(lambda self: float(self.slowed[SLOWED_HUMAN]))
    slow_corner = property(lambda self: float(self.slowed[SLOWED_CORNER]))
    slow_robot = property(lambda self: float(self.slowed[SLOWED_ROBOT]))


class Simulation:
    """Warehouse, crowd, perception, beliefs, navigation and channel of one env."""

    def __init__(self, config: EnvConfig):
        self.cfg = config
        c = config
        self.n, self.m = c.n_robots, c.n_humans
        # one from_config per subsystem: the only mapping from the config to each layer's
        # parameters (the tests build theirs the same way)
        self.drive = DriveParams.from_config(c)
        self.avoid = AvoidanceParams.from_config(c)
        self.sensor = SensorParams.from_config(c)
        self.crowd_params = CrowdParams.from_config(c)
        self.control_params = ControlParams.from_config(c)
        self.sense_params = SenseParams.from_config(c)
        self._sense_fields = tuple(self.sense_params)
        self._sensor_fields = self.sensor.kernel_args()
        dt = c.world.dt
        self.every_control = max(1, round(1.0 / (c.robots.control_hz * dt)))
        self.every_crowd = max(1, round(1.0 / (c.humans.crowd_hz * dt)))
        self.every_sense = max(1, round(1.0 / (c.sensors.sensor_hz * dt)))
        self.every_replan = max(1, round(c.nav.replan_s / dt))
        self.layout: Layout | None = None
        self.scenario = scenarios.get(c.scenario)  # start state and task hooks
        self._lifelong = self.scenario.lifelong
        self._per_robot = c.reward.mode != "team"  # cycle() adds per-robot stats
        # reward.mode = "credit": what each delivered message did for its receiver
        self.credit = MessageCredit(c) if c.reward.mode == "credit" else None
        self._tasks_by_robot = np.zeros(self.n, dtype=np.int64)
        self._control_dt = dt * self.every_control
        self._admit = Channel.admit
        self._phase_totals: dict[str, float] | None = None
        self._schedules: dict[int, tuple[tuple[bool, bool, int, bool], ...]] = {}
        self._schedule_period = math.lcm(self.every_control, self.every_crowd,
                                         self.every_sense, c.substeps)

    # ------------------------------------------------------------------ profiling hook
    def time_phases(self, totals: dict[str, float]) -> None:
        """Add the wall seconds of every phase of :data:`PHASES` to ``totals[phase]`` from now
        on (this instance only, nothing global; survives ``reset``). A profiling hook
        (``iknap_bench.bench_speed``): each timed call costs two ``perf_counter`` reads."""
        self._phase_totals = totals
        for phase, (owner, name) in PHASES.items():
            target = self if owner == "sim" else getattr(self, owner, None)
            if target is None:  # the world is built by reset; timed then
                continue
            fn = getattr(target, name)
            if getattr(fn, "_phase", None) != phase:
                setattr(target, name, _timed(fn, phase, totals))

    # ------------------------------------------------------------------ reset
    def reset(self, rng: np.random.Generator) -> None:
        c = self.cfg
        # One generator per env (from reset(seed)); each subsystem draws from its own child
        # stream spawned from it, so the crowd moves the same whatever the robots share
        # (common random numbers: paired comparisons of selectors see the same workers).
        self.rng = rng
        self.rng_crowd, self.rng_sense, self.rng_comm = rng.spawn(3)
        for _attempt in range(20):
            layout = generate_layout(c.world, rng)
            tasks = self.scenario.reset_tasks(layout, c)
            placed = self.scenario.place(layout, rng, c, tasks)
            if placed is not None:
                break
        else:
            raise PlacementError("could not place robots, goals and humans reachably after 20 "
                                 "layouts; allowed: fewer bodies, a larger warehouse or fewer "
                                 "walls")
        self.layout = layout
        starts, headings, goals, paths, humans = placed
        self.world = World(layout, self.n, self.m, c.robots.radius, c.humans.radius, c.world.dt,
                           guard_horizon=c.world.dt * max(self.every_control, self.every_crowd))
        self.world.place(starts, humans)
        inflate_h = c.humans.radius + c.humans.route_clearance
        stations = layout.stations
        if c.humans.n_stations < len(stations):
            stations = stations[np.sort(rng.choice(len(stations), c.humans.n_stations,
                                                   replace=False))]
        self.crowd = Crowd(self.crowd_params, layout.boxes, stations,
                           functools.partial(_route_on, layout, inflate=inflate_h))
        self.crowd.reset(humans, self.rng_crowd)
        self.goal = goals
        self._goal = _readonly(goals.copy())  # the uplink's (the goals never change)
        self.paths = Paths(paths)
        self._paths_seen: PathView | None = None  # the control tick's views (_path_view)
        self._map_seen: MapView | None = None
        self.pose = np.column_stack([starts, headings])
        self.speed = np.zeros(self.n)
        self.at_goal = np.zeros(self.n, dtype=bool)
        self.nav = NavState.new(self.n, c.robots.v_max)  # timers, holds, watchdog, cap
        # the control tick's views of the robots and the bodies (the same arrays, updated in
        # place for the whole episode)
        self._robots = Robots(pose=self.pose, speed=self.speed, at_goal=self.at_goal,
                              goal=self.goal)
        # believed blockers on each robot's remaining path at the last check (_replan)
        self._on_route = np.zeros((self.n, self.m), dtype=bool)
        self.human_cmd = np.zeros((self.m, 2))
        self.beliefs = Beliefs(self.n, self.m, q=c.belief.process_noise,
                               prior_pos_sigma=c.belief.prior_pos_sigma,
                               prior_vel_sigma=c.belief.prior_vel_sigma)
        self.belief_time = 0.0
        self.tracks = Tracks.new(self.n, self.m)  # sight, tracks, latest own observations
        self._noise = np.empty((self.n, self.m, 4))  # each reading's normals (draw_noise)
        self._heading = self.pose[:, 2]  # a view (the tick writes pose in place)
        # the kernels' views of the belief store and the tracks (the same arrays, updated in
        # place for the whole episode), as tuple(group): the kernels rebuild them by class
        b = self.beliefs
        self._belief_fields = tuple(BeliefArrays(mean=b.mean, cov=b.cov, has=b.has,
                                                 t_update=b.t_update))
        self._track_fields = tuple(self.tracks)
        self.channel = Channel(c.comm.latency_s)
        self.t = 0.0
        self.k = 0  # physics step counter
        self.cycle_start = 0.0
        self.stats = EpisodeStats(self.n)
        if self._lifelong:  # tasks draw from their own child stream (common random numbers)
            self.rng_task = rng.spawn(1)[0]
            self._tasks = tasks
            self._task_since = np.zeros(self.n)  # [s] when each robot's current task began
        self._cycle_collisions = 0  # collisions of the running cycle (its "new_collisions")
        st = self.stats
        self._tick_stats = TickStats(slowdown=st.slowdown, arrival=st.arrival,
                                     events=st.events, slowed=st.slowed)
        w = self.world
        self._bodies = Bodies(robot_pos=w.robot_pos, robot_vel=w.robot_vel,
                              human_pos=w.human_pos)
        b = self.beliefs
        beliefs = BeliefState(mean=b.mean, cov=b.cov, has=b.has, t_update=b.t_update,
                              track_since=self.tracks.track_since, visible=self.tracks.visible,
                              confirm_s=c.sensors.confirm_s)
        self._control_tick = ControlTick(self.avoid, self.control_params, self._robots,
                                         self._bodies, beliefs, self.nav, self._tick_stats)
        self.last_delivered: tuple[np.ndarray, np.ndarray, np.ndarray] = (
            np.zeros(0, int), np.zeros(0, int), np.zeros(0, int))
        # geodesic rows shared with navigation (filled lazily)
        layout.coarse_free  # noqa: B018 - allocate the coarse grid
        self._sense()
        self._snapshot()
        if self._phase_totals is not None:  # time the new world's physics too
            self.time_phases(self._phase_totals)

    # ------------------------------------------------------------------ cycle
    def cycle(self, requests: np.ndarray) -> dict:
        """Run one communication cycle; returns this cycle's comm stats and events."""
        c = self.cfg
        up = self._uplink
        adm = self._admit(requests, up.fresh, up.costs, c.comm.bandwidth, self.rng_comm)
        if adm.bandwidth_used > c.comm.bandwidth + 1e-9:
            self.stats.budget_violations += 1
        self.channel.send(adm.admitted, up.obs_mean, up.obs_sigma, up.obs_time, self.t,
                          index=adm.index)
        s = self.stats
        s.requested += adm.requested
        s.masked += adm.masked
        s.dropped += adm.dropped
        s.bw_used += adm.bandwidth_used
        s.bw_offered += adm.bandwidth_requested
        self._cycle_collisions = 0
        self._cycle_tasks = 0
        arrived_before = int(np.count_nonzero(self.at_goal))
        per_robot = self._per_robot
        if per_robot:  # individual rewards: what each robot did this cycle
            at_goal_before = self.at_goal.copy()
            collisions_before = self.stats.collisions.copy()
            self._tasks_by_robot[:] = 0
        self.cycle_start = self.t
        delivered = 0
        dt = c.world.dt
        for control, crowd, chunk, sense in self._schedule(self.k):
            if control:
                delivered += self._deliver()
                self._control()
                if self._lifelong and self.at_goal.any():
                    self._next_tasks()
            if crowd:
                self._crowd()
            self.world.step(chunk)
            self.k += chunk
            self.t = self.k * dt
            self._contacts()
            if sense:
                self._sense()
        self._snapshot()
        out = {
            "requested": adm.requested,
            "masked": adm.masked,
            "admitted": int(adm.index[0].size),
            "dropped": adm.dropped,
            "bandwidth_used": adm.bandwidth_used,
            "bandwidth_budget": c.comm.bandwidth,
            "delivered": delivered,
            "new_collisions": self._cycle_collisions,
            # lifelong: a completed task is an arrival, and every robot is always driving
            "new_arrivals": (self._cycle_tasks if self._lifelong
                             else int(np.count_nonzero(self.at_goal)) - arrived_before),
            "active_robots": self.n - arrived_before,
            "admitted_mask": adm.admitted,
        }
        if per_robot:
            # int [n] collisions and arrivals (lifelong: completed tasks), bool [n] driving at
            # the start of the cycle, [n] the cost of each sender's admitted messages
            out["collisions_by_robot"] = self.stats.collisions - collisions_before
            out["arrivals_by_robot"] = (self._tasks_by_robot.copy() if self._lifelong else
                                        (self.at_goal & ~at_goal_before).astype(np.int64))
            out["active_by_robot"] = (np.ones(self.n, dtype=bool) if self._lifelong
                                      else ~at_goal_before)
            out["sent_cost_by_robot"] = np.einsum("abh,ab->a", adm.admitted, up.costs)
            if self.credit is not None:  # [m] the belief error each sender's messages removed
                out["credit_by_robot"] = self.credit.take()
        return out

    def _schedule(self, k: int) -> tuple[tuple[bool, bool, int, bool], ...]:
        """The cycle that starts at physics step ``k``, as chunks (control tick?, crowd tick?,
        physics steps, sensor reading after them?): physics runs uninterrupted up to the next
        tick of any rate (positions are read once per chunk, not every 0.01 s step). The
        pattern repeats every lcm of the periods and the cycle length, so it is built once
        per phase."""
        periods = (self.every_control, self.every_crowd, self.every_sense)
        key = k % self._schedule_period
        plan = self._schedules.get(key)
        if plan is None:
            chunks = []
            end = k + self.cfg.substeps
            while k < end:
                nxt = min(min(k // p * p + p for p in periods), end)
                chunks.append((k % periods[0] == 0, k % periods[1] == 0, nxt - k,
                               nxt % periods[2] == 0))
                k = nxt
            plan = self._schedules[key] = tuple(chunks)
        return plan

    def _deliver(self) -> int:
        msg = self.channel.pop_due(self.t)
        if msg is None:
            return 0
        # fused at the belief time (observations are never newer than it); a pair whose
        # belief was absent or stale starts a new track (confirmation)
        b = self.beliefs
        credit = self.credit
        if credit is not None:
            lag, truth = self.t - self.belief_time, self.world.human_pos
            credit.before(msg.receivers, msg.subjects, b.mean, b.has, truth, lag)
        deliver_tick(msg.receivers, msg.subjects, msg.obs_mean, msg.obs_sigma, msg.obs_time,
                     self.belief_time, self._belief_fields,
                     self.tracks.track_since, self.t, self.cfg.nav.track_timeout_s, b.q)
        if credit is not None:
            p = self.paths
            credit.after(msg.senders, msg.receivers, msg.subjects, b.mean, b.has, truth, lag,
                         self.world.robot_pos, self.at_goal,
                         (p.points, p.arc, p.count, p.progress))
        self.stats.delivered += int(msg.senders.size)
        self.last_delivered = (msg.senders, msg.receivers, msg.subjects)
        return int(msg.senders.size)

    def _control(self) -> None:
        """Speed caps from beliefs, the protective stop, pure pursuit and the drive limits.

        The safety layer (below the belief-based planner): a human the robot's own sensor sees
        inside its protective field — ahead, closer than the emergency braking distance —
        triggers a protective stop: emergency braking, then a hold (safety reset). A robot that
        knew the human was coming has slowed, so its field is small: knowledge avoids the stop;
        a human stepping out of a blind corner in front of a fast robot does not. At a blind
        intersection a robot stopped for ``corner_stop_s`` may creep on at ``corner_speed``.
        The arithmetic runs in one numba kernel (``nav.control.control_tick``, which reads the
        beliefs through ``belief_view`` and adds to the episode statistics itself)."""
        c = self.cfg
        b = self.beliefs
        lag = self.t - self.belief_time
        if self.k % self.every_replan == 0:
            mean, sig_p, _, age, _ = belief_view(
                b.mean, b.cov, b.has, b.t_update, self.tracks.track_since, self.t, lag,
                c.sensors.confirm_s)
            self._replan(mean, sig_p, age)
        vel = self._control_tick(self.t, self._control_dt, lag, self._path_view(),
                                 self._map_view())
        # the crowd tick that follows at the same step sets every body's velocity anyway
        # (the robots' from the same speed and heading), so only set them here otherwise
        if self.k % self.every_crowd != 0:
            self.world.set_velocities(vel, self.human_cmd)

    def _path_view(self) -> PathView:
        """The paths as the control tick reads them: the same view while the paths keep their
        arrays (a new one after a replan grew them; ``count`` and ``progress`` change in
        place)."""
        p = self.paths
        view = self._paths_seen
        if view is None or view.points is not p.points or view.arc is not p.arc:
            view = self._paths_seen = PathView(points=p.points, arc=p.arc, count=p.count,
                                               progress=p.progress)
        return view

    def _map_view(self) -> MapView:
        """The map as the control tick reads it: the same view while the geodesic row store
        keeps its arrays (a new one after it grew: ``Layout.geo_args``)."""
        layout = self.layout
        assert layout is not None
        rows, slot, used = layout.geo_args()  # the row store may have grown
        view = self._map_seen
        if view is None or view.geo_rows is not rows:
            free_area, free_frac = layout.coarse_free_space()
            view = self._map_seen = MapView(
                boxes=layout.boxes, coarse_free=layout.coarse_free, cell=COARSE, geo_rows=rows,
                geo_slot=slot, geo_used=used, free_area=free_area, free_frac=free_frac)
        return view

    def _next_tasks(self) -> None:
        """Lifelong: every robot that reached its goal gets its next goal and path from the
        scenario (:meth:`Scenario.advance`); a completed task is counted with its duration."""
        layout = self.layout
        assert layout is not None
        s = self.stats
        for i in np.flatnonzero(self.at_goal).tolist():
            goal, path, completed = self.scenario.advance(i, self.goal[i].copy(), layout,
                                                          self.rng_task, self._tasks)
            if completed:
                s.tasks += 1
                self._tasks_by_robot[i] += 1
                s.task_time += self.t - self._task_since[i]
                self._task_since[i] = self.t
                self._cycle_tasks += 1
            self.goal[i] = goal
            self.paths.set(i, path)
            self.at_goal[i] = False
        self._goal = _readonly(self.goal.copy())

    def _replan(self, mean: np.ndarray, sig_p: np.ndarray, age: np.ndarray) -> None:
        """Route choice from beliefs: replan around believed picking workers on the route when
        the detour costs less than the expected wait (``nav.wait_estimate_s``)."""
        c = self.cfg
        blockers = believed_blockers(mean, sig_p, self.beliefs.has, age, c.nav.picking_speed,
                                     c.nav.blocker_sigma,
                                     c.nav.blocker_memory_s)
        reach = c.humans.picking_radius + c.robots.radius
        paths = self.paths
        changed = changed_blockers(blockers, self.at_goal, mean, paths.points, paths.arc,
                                   paths.count, paths.progress, self.world.robot_pos, reach,
                                   self._on_route)
        for i in np.flatnonzero(changed).tolist():
            xy = mean[i, blockers[i], 0:2]
            assert self.layout is not None
            new = plan_around(self.layout, self.world.robot_pos[i].copy(), self.goal[i],
                              c.robots.radius + c.nav.replan_clearance, xy,
                              reach + c.nav.replan_clearance)
            if new is None:
                continue
            new_len = float(np.hypot(*np.diff(new, axis=0).T).sum())
            remaining = float(self.paths.length[i] - self.paths.progress[i])
            if (new_len - remaining) / c.robots.v_max <= c.nav.wait_estimate_s:
                self.paths.set(i, new)
                self.stats.replans += 1

    def _crowd(self) -> None:
        c = self.cfg
        dt = c.world.dt * self.every_crowd
        w = self.world
        mode = c.humans.avoid_robots
        others = (w.robot_pos, w.robot_vel) if mode != "none" else (None, None)
        seen = self.tracks.visible.T if mode == "seen" else None  # line of sight is symmetric
        # views of the world's state: the crowd reads them and keeps none (no copies)
        self.human_cmd = self.crowd.step(w.human_pos, w.human_vel, self.t, dt,
                                         self.rng_crowd, others[0], others[1], c.robots.radius,
                                         seen)
        heading = self._heading
        w.set_velocities_polar(self.speed, np.cos(heading), np.sin(heading), self.human_cmd)

    def _contacts(self) -> None:
        events = self.world.pop_contacts()
        if not events:
            return
        for r, _h in events:
            self.stats.contacts += 1
            if self.at_goal[r] or self.nav.recover_until[r] > self.t:
                continue
            # a collision is a contact while the robot is moving (a safety incident: a robot
            # must be standing still when a person touches it); a worker walking into a robot
            # that stands still is a contact only
            if self.speed[r] > self.cfg.robots.collision_speed:
                self.stats.collisions[r] += 1
                self._cycle_collisions += 1
                self.nav.recover_until[r] = self.t + self.cfg.robots.recovery_s
                self.speed[r] = 0.0

    def _sense(self) -> None:
        w = self.world
        layout = self.layout
        assert layout is not None
        b = self.beliefs
        dt = self.t - self.belief_time  # the beliefs are CV-predicted to now by the kernel
        self.belief_time = self.t
        # sensors.observe's readings and the bookkeeping in one kernel call
        surprises, sq_sum, sq_count = perceive_tick(
            w.robot_pos, w.human_pos, w.human_vel, layout.boxes,
            draw_noise(self.rng_sense, self.n, self.m, self._noise), self._sensor_fields,
            self.speed,
            self._belief_fields, self._track_fields, self.t, self._sense_fields,
            tuple(Prediction(dt=dt, q=b.q, max_pos_sigma=b.max_pos_sigma)))
        if surprises < 0:
            raise ValueError("observation sigma must be > 0 for every visible worker; allowed: "
                             "sensors.sigma0 > 0 or sensors.noise_alpha > 0")
        self.stats.surprises += surprises
        if self.cfg.nav.oracle:  # analysis bound: perfect, complete knowledge (never default)
            self.beliefs.mean[..., 0:2] = w.human_pos[None, :, :]
            self.beliefs.mean[..., 2:4] = w.human_vel[None, :, :]
            self.beliefs.cov[...] = np.diag([1e-4, 1e-4, 1e-4, 1e-4])
            self.beliefs.has[...] = True
            self.beliefs.t_update[...] = self.t
            self.tracks.track_since[...] = -np.inf
            sq_sum, sq_count = squared_error_sum(b.mean, b.has, w.human_pos)
        if sq_count:
            self.stats.rmse_sq += sq_sum
            self.stats.rmse_count += sq_count

    # ------------------------------------------------------------------ snapshot
    def _snapshot(self) -> None:
        c = self.cfg
        w = self.world
        layout = self.layout
        assert layout is not None
        tr = self.tracks
        b = self.beliefs
        fresh, obs_mean, obs_sigma, belief_age, occl, costs = _uplink_arrays(
            tuple(tr), b.has, b.t_update, self.t, self.cycle_start - 1e-9, w.robot_pos,
            layout.boxes, float(c.comm.beta_base), float(c.comm.beta_dist),
            float(c.comm.beta_occl))
        ro = lambda a: _readonly(a.copy())  # noqa: E731 - state the sim mutates
        new = _readonly  # arrays built here and nowhere else referenced: no second copy
        points, arc, count = self.paths.frozen()  # copied again only after a replan
        self._uplink = Uplink.build(
            time=self.t, robot_pos=ro(w.robot_pos), robot_heading=ro(self._heading),
            robot_vel=ro(w.robot_vel), goal=self._goal, at_goal=ro(self.at_goal),
            path_points=points, path_arc=arc, path_count=count,
            path_progress=ro(self.paths.progress),
            fresh=new(fresh), obs_mean=new(obs_mean), obs_sigma=new(obs_sigma),
            obs_time=ro(tr.last_obs_time), belief_mean=ro(b.mean), belief_cov=ro(b.cov),
            belief_has=ro(b.has), belief_age=new(belief_age),
            belief_time=self.belief_time, costs=new(costs), occluded=new(occl),
            bandwidth=float(c.comm.bandwidth), latency_s=c.comm.latency_s,
            horizon_s=c.nav.horizon_s, v_max=c.robots.v_max, robot_radius=c.robots.radius,
            human_radius=c.humans.radius, process_noise=c.belief.process_noise)

    @property
    def uplink(self) -> Uplink:
        return self._uplink

    @property
    def done(self) -> bool:
        if self._lifelong:  # continuous operation: only the fixed duration ends it
            return False
        return bool(np.count_nonzero(self.at_goal) == self.n)  # at_goal.all(), not a ufunc

    # ------------------------------------------------------------------ metrics
    def metrics(self, truncated: bool) -> dict:
        """The episode's metrics: every registered simulation metric (:mod:`iknap_env.metrics`,
        each declared with its computation), in registration order."""
        return measure(EpisodeEnd(stats=self.stats, sim_time=self.t, n_robots=self.n,
                                  done=self.done, lifelong=self._lifelong,
                                  truncated=truncated))


def _route_on(layout: Layout, a: np.ndarray, b: np.ndarray, inflate: float) -> np.ndarray:
    """The crowd's router: a walking route from a to b on ``layout`` (empty if none). A free
    function, not a bound method, so the crowd holds no reference back to the simulation (no
    reference cycle: a finished env is freed at once, without waiting for the GC)."""
    p = layout.plan(a, b, inflate)
    return np.zeros((0, 2)) if p is None else p


@numba.njit(cache=True)
def _uplink_arrays(tracks_fields: tuple, has: np.ndarray, t_update: np.ndarray, t: float,
                   since: float, robot_pos: np.ndarray, boxes: np.ndarray, beta_base: float,
                   beta_dist: float, beta_occl: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                              np.ndarray]:
    """The snapshot's derived arrays in one call: :func:`_fresh_arrays`, then the robots'
    mutual occlusion and the pair costs β_ab (``sensors.mutual_occlusion``,
    ``channel.pair_costs``). ``tracks_fields`` is ``tuple(tracks)`` of the
    :class:`~iknap_env.perception.tick.Tracks` (rebuilt here by class: numba's dispatcher
    types a plain tuple in C, a NamedTuple by its field names)."""
    tr = Tracks(*tracks_fields)
    fresh, obs_mean, obs_sigma, age = _fresh_arrays(tr.last_obs_time, tr.last_obs_mean,
                                                    tr.last_obs_sigma, tr.visible, has,
                                                    t_update, t, since)
    occl = mutual_occlusion_kernel(robot_pos, boxes)
    costs = pair_costs_kernel(robot_pos, occl, beta_base, beta_dist, beta_occl)
    return fresh, obs_mean, obs_sigma, age, occl, costs


@numba.njit(cache=True)
def _fresh_arrays(last_obs_time: np.ndarray, last_obs_mean: np.ndarray,
                  last_obs_sigma: np.ndarray, visible: np.ndarray, has: np.ndarray,
                  t_update: np.ndarray, t: float, since: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The uplink's fresh flags (observed after ``since``; at t = 0 what is in sight), the
    fresh observations (0 elsewhere) and the belief ages (inf without a belief)."""
    n, m = has.shape
    fresh = np.empty((n, m), dtype=np.bool_)
    obs_mean = np.empty((n, m, 4))
    obs_sigma = np.empty((n, m, 2))
    age = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            f = last_obs_time[i, j] > since if t > 0 else visible[i, j]
            fresh[i, j] = f
            # selects, not branches: which pairs are fresh is a coin flip per pair
            for k in range(4):
                obs_mean[i, j, k] = last_obs_mean[i, j, k] if f else 0.0
            obs_sigma[i, j, 0] = last_obs_sigma[i, j, 0] if f else 0.0
            obs_sigma[i, j, 1] = last_obs_sigma[i, j, 1] if f else 0.0
            age[i, j] = t - t_update[i, j] if has[i, j] else np.inf
    return fresh, obs_mean, obs_sigma, age


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a
