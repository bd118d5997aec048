"""Differential-drive robot kinematics only, vectorized over robots.

The state of robot i is (x, y, θ, v, ω). Navigation (``iknap_env.nav``: the paths, pure pursuit,
the speed caps) gives a target speed and a turn-rate command per robot; :func:`drive_step`
limits linear and angular acceleration and returns the body velocities that the physics
(pymunk) integrates. :class:`DriveParams` holds the limits (``from_config``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from iknap_env.config import EnvConfig

__all__ = ["DriveParams", "drive_step"]


@dataclass(frozen=True)
class DriveParams:
    """The drive and path-following limits (units and defaults: ``RobotConfig``)."""

    v_max: float  # [m/s]
    omega_max: float  # [rad/s]
    accel_max: float  # [m/s^2]
    decel_max: float  # [m/s^2] normal braking
    emergency_decel: float  # [m/s^2] hard stop
    lookahead: float  # [m] pure-pursuit lookahead distance
    heading_gain: float  # [1/s]
    turn_in_place_angle: float  # [rad] heading error above which the robot turns in place

    @classmethod
    def from_config(cls, cfg: EnvConfig) -> DriveParams:
        r = cfg.robots
        return cls(v_max=r.v_max, omega_max=r.omega_max, accel_max=r.accel_max,
                   decel_max=r.decel_max, emergency_decel=r.emergency_decel,
                   lookahead=r.lookahead, heading_gain=r.heading_gain,
                   turn_in_place_angle=r.turn_in_place_angle)


@numba.njit(cache=True)
def drive_step(pose: np.ndarray, speed: np.ndarray, omega_cmd: np.ndarray, v_target: np.ndarray,
               decel: np.ndarray, dt: float, accel: float, omega_max: float) -> np.ndarray:
    """Acceleration-limited update of speed (in place) and heading; returns body velocities
    [n, 2]. ``decel[i]`` is robot i's braking limit this tick (normal or emergency)."""
    n = pose.shape[0]
    vel = np.zeros((n, 2))
    for i in range(n):
        v = speed[i]
        tgt = v_target[i]
        if tgt >= v:
            v = min(tgt, v + accel * dt)
        else:
            v = max(tgt, v - decel[i] * dt)
        v = max(v, 0.0)
        speed[i] = v
        w = min(max(omega_cmd[i], -omega_max), omega_max)
        pose[i, 2] = (pose[i, 2] + w * dt + math.pi) % (2 * math.pi) - math.pi
        vel[i, 0] = v * math.cos(pose[i, 2])
        vel[i, 1] = v * math.sin(pose[i, 2])
    return vel
