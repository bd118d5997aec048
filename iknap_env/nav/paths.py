"""Planned paths and path following (pure pursuit), vectorized over robots: navigation's.

:class:`Paths` keeps every robot's waypoint polyline as one padded array plus cumulative arc
length, and the path progress ``s`` (arc length of the closest point) per robot, so that
navigation can look ahead along the path (:func:`point_at`). :func:`pure_pursuit` turns the path
into a heading command; ``sim.robots.drive_step`` applies the drive limits.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["Paths", "point_at", "project", "pure_pursuit", "sample_path", "waypoint_ahead"]


class Paths:
    """Planned paths of all robots as one padded array of waypoints plus cumulative arc length.

    ``points[i, :count[i]]`` are robot i's waypoints, ``arc[i, k]`` the arc length at waypoint k.
    """

    def __init__(self, paths: list[np.ndarray]):
        n = len(paths)
        w = max(len(p) for p in paths) if paths else 1
        self.points = np.zeros((n, w, 2))
        self.arc = np.zeros((n, w))
        self.count = np.zeros(n, dtype=np.int64)
        for i, p in enumerate(paths):
            k = len(p)
            self.points[i, :k] = p
            self.points[i, k:] = p[-1]
            seg = np.hypot(*np.diff(p, axis=0).T) if k > 1 else np.zeros(0)
            self.arc[i, 1:k] = np.cumsum(seg)
            self.arc[i, k:] = self.arc[i, k - 1]
            self.count[i] = k
        self.progress = np.zeros(n)  # arc length of the closest point on the path
        self._frozen: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def frozen(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Read-only copies of (points, arc, count), made again only after :meth:`set`: the
        paths change at a replan, not every cycle, so consecutive snapshots share them."""
        if self._frozen is None:
            copies = (self.points.copy(), self.arc.copy(), self.count.copy())
            for a in copies:
                a.flags.writeable = False
            self._frozen = copies
        return self._frozen

    @property
    def length(self) -> np.ndarray:
        return self.arc[np.arange(len(self.count)), self.count - 1]

    def set(self, i: int, path: np.ndarray) -> None:
        """Replace robot i's path (progress restarts at 0), growing the padding if needed."""
        k = len(path)
        if k > self.points.shape[1]:
            n, w = self.points.shape[0], k
            pts, arc = np.zeros((n, w, 2)), np.zeros((n, w))
            pts[:, : self.points.shape[1]] = self.points
            pts[:, self.points.shape[1]:] = self.points[:, -1:]
            arc[:, : self.arc.shape[1]] = self.arc
            arc[:, self.arc.shape[1]:] = self.arc[:, -1:]
            self.points, self.arc = pts, arc
        self.points[i, :k] = path
        self.points[i, k:] = path[-1]
        seg = np.hypot(*np.diff(path, axis=0).T) if k > 1 else np.zeros(0)
        self.arc[i, 0] = 0.0
        self.arc[i, 1:k] = np.cumsum(seg)
        self.arc[i, k:] = self.arc[i, k - 1]
        self.count[i] = k
        self.progress[i] = 0.0
        self._frozen = None


@numba.njit(cache=True)
def waypoint_ahead(arc: np.ndarray, count: int, s: float) -> int:
    """Index of the first waypoint beyond arc length ``s`` on one path (the last one if none):
    ``min(np.searchsorted(arc[:count], s, side="right"), count - 1)``."""
    k = 0
    while k < count and arc[k] <= s:
        k += 1
    return min(k, count - 1)


@numba.njit(cache=True, inline='always')
def _segment_from(arc: np.ndarray, count: int, s: float, k: int) -> int:
    """The segment ``point_at`` evaluates at arc length ``s``, scanning from segment ``k``
    (``k`` = 0, or the segment of an arc length <= ``s`` on the same path: the same answer)."""
    while k < count - 2 and arc[k + 1] < s:
        k += 1
    return k


@numba.njit(cache=True, inline='always')
def _on_segment(points: np.ndarray, arc: np.ndarray, k: int,
                s: float) -> tuple[float, float, float, float]:
    seg = arc[k + 1] - arc[k]
    tx = points[k + 1, 0] - points[k, 0]
    ty = points[k + 1, 1] - points[k, 1]
    if seg <= 1e-9:
        return points[k + 1, 0], points[k + 1, 1], 1.0, 0.0
    u = min(max((s - arc[k]) / seg, 0.0), 1.0)
    return points[k, 0] + u * tx, points[k, 1] + u * ty, tx / seg, ty / seg


@numba.njit(cache=True)
def point_at(points: np.ndarray, arc: np.ndarray, count: int,
             s: float) -> tuple[float, float, float, float]:
    """Point and unit tangent on one path at arc length ``s`` (clamped)."""
    if count == 1:
        return points[0, 0], points[0, 1], 1.0, 0.0
    return _on_segment(points, arc, _segment_from(arc, count, s, 0), s)


@numba.njit(cache=True)
def sample_path(points: np.ndarray, arc: np.ndarray, count: int, s: np.ndarray, n: int,
                x: np.ndarray, y: np.ndarray, tx: np.ndarray, ty: np.ndarray) -> None:
    """``point_at`` of the first ``n`` arc lengths ``s`` into ``x, y, tx, ty`` (the same values
    to the last bit). One call for a whole trajectory: a kernel that calls ``point_at`` per
    sample pays numba's reference counting of the two path arrays per call, which cost more
    than the arithmetic; here the segment search also resumes where the previous, shorter arc
    length left it."""
    if count == 1:
        for q in range(n):
            x[q], y[q], tx[q], ty[q] = points[0, 0], points[0, 1], 1.0, 0.0
        return
    k = 0
    for q in range(n):
        if q > 0 and s[q] < s[q - 1]:
            k = 0  # not monotone: search from the start
        k = _segment_from(arc, count, s[q], k)
        x[q], y[q], tx[q], ty[q] = _on_segment(points, arc, k, s[q])


@numba.njit(cache=True)
def project(points: np.ndarray, arc: np.ndarray, count: int, x: float, y: float,
            s_prev: float, window: float) -> float:
    """Arc length of the closest path point to (x, y), searched forward of ``s_prev``."""
    best_d = 1e18
    best_s = s_prev
    for k in range(max(count - 1, 1)):
        if count == 1:
            return 0.0
        if arc[k + 1] < s_prev - 0.5 or arc[k] > s_prev + window:
            continue
        ax, ay = points[k, 0], points[k, 1]
        bx, by = points[k + 1, 0], points[k + 1, 1]
        dx, dy = bx - ax, by - ay
        L2 = dx * dx + dy * dy
        u = 0.0 if L2 < 1e-12 else min(max(((x - ax) * dx + (y - ay) * dy) / L2, 0.0), 1.0)
        px, py = ax + u * dx, ay + u * dy
        d = (px - x) ** 2 + (py - y) ** 2
        if d < best_d:
            best_d = d
            best_s = arc[k] + u * math.sqrt(L2)
    return max(best_s, s_prev)


@numba.njit(cache=True)
def pure_pursuit(points: np.ndarray, arc: np.ndarray, count: np.ndarray, progress: np.ndarray,
                 pose: np.ndarray, lookahead: float, gain: float, omega_max: float,
                 turn_in_place_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Updates ``progress`` in place; returns (ω command [n], speed factor [n] in [0, 1])."""
    n = pose.shape[0]
    omega = np.zeros(n)
    factor = np.ones(n)
    turn = turn_in_place_angle  # [rad]
    for i in range(n):
        s = project(points[i], arc[i], count[i], pose[i, 0], pose[i, 1], progress[i], 3.0)
        progress[i] = s
        tx, ty, _, _ = point_at(points[i], arc[i], count[i], s + lookahead)
        desired = math.atan2(ty - pose[i, 1], tx - pose[i, 0])
        err = (desired - pose[i, 2] + math.pi) % (2 * math.pi) - math.pi
        omega[i] = min(max(gain * err, -omega_max), omega_max)
        a = abs(err)
        factor[i] = 0.0 if a > turn else math.cos(a * (math.pi / 2) / turn)
    return omega, factor
