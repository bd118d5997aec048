"""The numba control and perception ticks equal the plain-numpy code they replaced.

``reference_control`` / ``reference_sense`` below are the numpy versions of
``Simulation._control`` / ``Simulation._sense`` (as they were before the kernels). Both run on
copies of the same mid-episode state over many ticks and random configurations; every array
they touch must be bit-identical.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iknap_env.config import EnvConfig
from iknap_env.nav.avoidance import CAUSE_CORNER, CAUSE_HUMAN, CAUSE_ROBOT, speed_caps
from iknap_env.perception.sensors import observe
from iknap_env.sim.layout import COARSE
from iknap_env.sim.robots import drive_step, pure_pursuit
from iknap_env.simulation import Simulation


def reference_control(self: Simulation) -> None:
    """The numpy control tick."""
    c = self.cfg
    dt = c.world.dt * self.every_control
    self.pose[:, 0:2] = self.world.robot_pos
    b = self.beliefs
    lag = self.t - self.belief_time
    mean = b.mean
    if lag > 0:
        mean = mean.copy()
        mean[..., 0:2] += mean[..., 2:4] * lag
    sig_p = b.pos_sigma()
    sig_v = np.sqrt(np.maximum(b.cov[..., 2, 2], b.cov[..., 3, 3]))
    age = np.where(b.has, self.t - b.t_update, np.inf)
    has = b.has & (self.t - self.track_since >= c.sensors.confirm_s - 1e-9)
    active = ~self.at_goal
    if self.k % self.every_replan == 0:
        self._replan(mean, sig_p, age)
    ignore = self.ghost_until > self.t
    layout = self.layout
    rvel = self.world.vel[: self.n]
    at_corner = (self.cause == CAUSE_CORNER) & (self.speed < 0.05)
    new_stop = at_corner & np.isnan(self.corner_stop_since)
    self.stats.corner_stops += int(np.count_nonzero(new_stop))
    self.corner_stop_since[new_stop] = self.t
    self.corner_stop_since[self.cause != CAUSE_CORNER] = np.nan
    floor = np.where(self.t - self.corner_stop_since >= c.nav.corner_stop_s,
                     c.nav.corner_speed, 0.0)
    cap, cause, robot_cap = speed_caps(
        self.avoid, self.pose, self.speed, active, self.paths.points, self.paths.arc,
        self.paths.count, self.paths.progress, mean, sig_p, sig_v, has, age, self.visible,
        rvel, ignore, layout.boxes, layout.coarse_free, COARSE, *layout.geo_args(), floor)
    yielding = active & (robot_cap < 0.05)
    newly = yielding & np.isnan(self.yield_since)
    self.yield_since[newly] = self.t
    self.yield_since[~yielding] = np.nan
    stuck = yielding & (self.t - self.yield_since > c.nav.watchdog_s)
    if stuck.any():
        self.ghost_until[stuck] = self.t + 3.0
        self.yield_since[stuck] = np.nan
        self.stats.watchdog += int(stuck.sum())
    omega, factor = pure_pursuit(self.paths.points, self.paths.arc, self.paths.count,
                                 self.paths.progress, self.pose, self.drive.lookahead,
                                 self.drive.heading_gain, self.drive.omega_max,
                                 self.drive.turn_in_place)
    remaining = self.paths.length - self.paths.progress
    goal_cap = np.sqrt(2 * c.robots.decel_max * np.maximum(remaining, 0.0)) + 0.1
    v_target = np.minimum(np.minimum(cap, goal_cap), c.robots.v_max * factor)
    v_target[~active] = 0.0
    v_target[self.recover_until > self.t] = 0.0
    omega[~active] = 0.0
    if self.m:
        rel = self.world.human_pos[None, :, :] - self.world.robot_pos[:, None, :]
        head = np.column_stack([np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2])])
        lon = (rel * head[:, None, :]).sum(-1) - c.robots.radius - c.humans.radius
        lat = np.abs(rel[..., 0] * head[:, None, 1] - rel[..., 1] * head[:, None, 0])
        field = 0.2 + self.speed ** 2 / (2 * c.robots.emergency_decel)
        intrude = (self.visible & (lon > -c.robots.radius) & (lon < field[:, None])
                   & (lat < c.robots.radius + c.humans.radius + 0.1)).any(1)
        onset = intrude & active & (self.speed > 0.3) & (self.protect_until <= self.t)
        self.protect_until[onset] = self.t + self.speed[onset] / c.robots.emergency_decel \
            + c.robots.protective_stop_s
        self.stats.hard_stops += int(np.count_nonzero(onset))
    protecting = self.protect_until > self.t
    v_target[protecting] = 0.0
    firm = protecting | ((cause == CAUSE_HUMAN) & (cap <= v_target + 1e-9))
    decel = np.where(firm, c.robots.emergency_decel, c.robots.decel_max)
    vel = drive_step(self.pose, self.speed, omega, v_target, decel, dt,
                     self.drive.accel_max, self.drive.omega_max)
    slowed = active & (cap < 0.9 * c.robots.v_max) & (self.recover_until <= self.t) & (
        self.protect_until <= self.t)
    s = self.stats
    s.slowdown[slowed] += dt
    s.slow_human += dt * np.count_nonzero(slowed & (cause == CAUSE_HUMAN))
    s.slow_corner += dt * np.count_nonzero(slowed & (cause == CAUSE_CORNER))
    s.slow_robot += dt * np.count_nonzero(slowed & (cause == CAUSE_ROBOT))
    self.cap, self.cause = cap, cause
    if self.k % self.every_crowd != 0:
        self.world.set_velocities(vel, self.human_cmd)
    d_goal = np.hypot(*(self.world.robot_pos - self.goal).T)
    arrived = active & (d_goal < c.robots.goal_tolerance)
    if arrived.any():
        self.at_goal |= arrived
        self.stats.arrival[arrived] = self.t
        self.speed[arrived] = 0.0


def reference_sense(self: Simulation) -> None:
    """The numpy perception tick (oracle mode left out)."""
    w = self.world
    obs = observe(w.robot_pos, w.human_pos, w.human_vel, self.layout.boxes, self.sensor,
                  self.rng_sense)
    self.beliefs.predict(self.t - self.belief_time)
    self.belief_time = self.t
    vis = obs.visible
    d = np.hypot(*(w.robot_pos[:, None, :] - w.human_pos[None, :, :]).transpose(2, 0, 1))
    stale = ~self.beliefs.has | (self.t - self.beliefs.t_update > 1.0)
    new = vis & ~self.visible & stale & (d < 2.5) & (self.speed > 0.3)[:, None]
    self.stats.surprises += int(np.count_nonzero(new))
    stale = self._stale()
    self.beliefs.update(obs.mean, np.where(vis[..., None], obs.sigma, 1.0), vis, self.t)
    self.track_since[vis & stale] = self.t
    self.visible = vis
    self.last_obs_mean[vis] = obs.mean[vis]
    self.last_obs_sigma[vis] = obs.sigma[vis]
    self.last_obs_time[vis] = self.t


STATE = ["pose", "speed", "at_goal", "cap", "cause", "corner_stop_since", "ghost_until",
         "yield_since", "protect_until", "visible", "track_since", "last_obs_mean",
         "last_obs_sigma", "last_obs_time"]


def assert_same(a: Simulation, b: Simulation) -> None:
    for name in STATE:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("mean", "cov", "has", "t_update"):
        np.testing.assert_array_equal(getattr(a.beliefs, name), getattr(b.beliefs, name),
                                      err_msg=f"beliefs.{name}")
    np.testing.assert_array_equal(a.paths.progress, b.paths.progress)
    sa, sb = a.stats, b.stats
    for name in ("slowdown", "arrival"):
        np.testing.assert_array_equal(getattr(sa, name), getattr(sb, name), err_msg=name)
    for name in ("corner_stops", "watchdog", "hard_stops", "surprises", "slow_human",
                 "slow_corner", "slow_robot"):
        assert getattr(sa, name) == getattr(sb, name), name


@pytest.mark.parametrize("overrides, seed", [
    ({}, 3), ({"bandwidth": math.inf}, 4), ({"n_robots": 4, "n_humans": 20}, 5),
    ({"noise_alpha": 0.1, "nav.corner_risk": 0.01}, 6), ({"n_humans": 0}, 7),
    ({"noise_model": "paper", "noise_alpha": 0.5, "robots.control_hz": 20.0}, 8),
])
def test_kernels_equal_the_numpy_reference(overrides: dict, seed: int) -> None:
    # the same episode twice, once with the kernels and once with the numpy reference for
    # every control and perception tick: states equal after every cycle
    kern, ref = (Simulation(EnvConfig().replace(**overrides)) for _ in range(2))
    ref._control = reference_control.__get__(ref)
    ref._sense = reference_sense.__get__(ref)
    for sim in (kern, ref):
        sim.reset(np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 100)
    n, m = kern.n, kern.m
    events = 0
    for _cycle in range(kern.cfg.max_cycles):
        req = rng.random((n, n, m)) < rng.uniform(0.0, 0.5)  # a mix of sharing and silence
        kern.cycle(req)
        ref.cycle(req)
        assert_same(kern, ref)
        np.testing.assert_array_equal(kern.world.pos, ref.world.pos)
        if kern.done:
            break
    s = kern.stats
    events = s.corner_stops + s.hard_stops + s.surprises + int(kern.at_goal.sum())
    assert events > 0
