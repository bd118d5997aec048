"""Route choice with beliefs: robots plan around aisles they believe a picking worker blocks.

A worker picking at a station stands in the aisle with a cart and blocks it for robots until it
walks on (dwell of several seconds). A robot that believes such a worker sits on its remaining
path replans around every worker it believes to be picking — if the detour costs less time
than the expected wait. What a robot believes decides its route: a blocker seen only at the
aisle mouth means a long detour or a wait; one known early (own sight or a shared observation)
costs only the better route. Grid A* itself lives in ``iknap_env.sim.layout``.
"""

from __future__ import annotations

import numba
import numpy as np

from iknap_env.nav.paths import waypoint_ahead

__all__ = ["believed_blockers", "blockers_on_path", "plan_around", "block_grid",
           "changed_blockers"]


def believed_blockers(mean: np.ndarray, sig_p: np.ndarray, has: np.ndarray, age: np.ndarray,
                      speed_max: float, sigma_max: float, memory_s: float) -> np.ndarray:
    """bool [n, m]: robot i believes worker j is standing still (picking) — a belief with
    speed below ``speed_max``, position σ below ``sigma_max`` and age below ``memory_s``."""
    v = np.hypot(mean[..., 2], mean[..., 3])
    return has & (v < speed_max) & (sig_p < sigma_max) & (age < memory_s)


@numba.njit(cache=True)
def blockers_on_path(points: np.ndarray, count: int, progress_xy: np.ndarray,
                     first_wp: int, xy: np.ndarray, radius: float) -> np.ndarray:
    """bool [k]: which points ``xy`` lie within ``radius`` of the remaining path polyline
    (from the robot's position through waypoints ``first_wp..count-1``)."""
    k = xy.shape[0]
    out = np.zeros(k, dtype=np.bool_)
    for q in range(k):
        px, py = xy[q, 0], xy[q, 1]
        ax, ay = progress_xy[0], progress_xy[1]
        for w in range(first_wp, count):
            bx, by = points[w, 0], points[w, 1]
            dx, dy = bx - ax, by - ay
            L2 = dx * dx + dy * dy
            u = 0.0 if L2 < 1e-12 else min(max(((px - ax) * dx + (py - ay) * dy) / L2, 0.0), 1.0)
            cx, cy = ax + u * dx - px, ay + u * dy - py
            if cx * cx + cy * cy < radius * radius:
                out[q] = True
                break
            ax, ay = bx, by
    return out


@numba.njit(cache=True)
def changed_blockers(blockers: np.ndarray, at_goal: np.ndarray, mean: np.ndarray,
                     points: np.ndarray, arc: np.ndarray, count: np.ndarray,
                     progress: np.ndarray, robot_pos: np.ndarray, radius: float,
                     on_route: np.ndarray) -> np.ndarray:
    """bool [n]: the robots whose set of believed blockers on their remaining path (within
    ``radius``: :func:`blockers_on_path` from the first waypoint ahead) is not empty and not
    the one of the previous check, ``on_route`` [n, m] (updated in place to this check's sets;
    emptied for robots at their goal or without believed blockers)."""
    n, m = blockers.shape
    changed = np.zeros(n, dtype=np.bool_)
    xy = np.empty((m, 2))
    for i in range(n):
        k = 0
        if not at_goal[i]:
            for j in range(m):
                if blockers[i, j]:
                    xy[k, 0] = mean[i, j, 0]
                    xy[k, 1] = mean[i, j, 1]
                    k += 1
        if k == 0:
            on_route[i, :] = False
            continue
        c = count[i]
        on = blockers_on_path(points[i], c, robot_pos[i], waypoint_ahead(arc[i], c, progress[i]),
                              xy[:k], radius)
        q = 0
        same = True
        any_on = False
        for j in range(m):
            if blockers[i, j]:
                now = on[q]
                q += 1
            else:
                now = False
            any_on = any_on or now
            same = same and now == on_route[i, j]
            on_route[i, j] = now
        changed[i] = any_on and not same
    return changed


@numba.njit(cache=True)
def block_grid(occ: np.ndarray, res: float, xy: np.ndarray, radius: float) -> np.ndarray:
    """Copy of the occupancy grid with discs of ``radius`` around ``xy`` marked occupied."""
    out = occ.copy()
    ny, nx = occ.shape
    r_cells = int(radius / res) + 1
    for q in range(xy.shape[0]):
        ci, cj = int(xy[q, 0] / res), int(xy[q, 1] / res)
        for j in range(max(cj - r_cells, 0), min(cj + r_cells + 1, ny)):
            for i in range(max(ci - r_cells, 0), min(ci + r_cells + 1, nx)):
                x, y = (i + 0.5) * res - xy[q, 0], (j + 0.5) * res - xy[q, 1]
                if x * x + y * y < radius * radius:
                    out[j, i] = True
    return out


def plan_around(layout, start: np.ndarray, goal: np.ndarray, inflate: float,
                blockers_xy: np.ndarray, block_radius: float) -> np.ndarray | None:
    """A* from ``start`` to ``goal`` treating believed blockers as discs of ``block_radius``
    (cells under the robot's start are kept free so that it can always leave)."""
    from iknap_env.sim.layout import grid_astar

    occ = layout.occupancy(inflate)
    xy = np.asarray(blockers_xy, dtype=np.float64).reshape(-1, 2)
    grid = block_grid(occ, layout.resolution, xy,
                      float(block_radius))
    j, i = layout.cell_of(start)
    rows, cols = slice(max(j - 1, 0), j + 2), slice(max(i - 1, 0), i + 2)
    grid[rows, cols] = occ[rows, cols]
    return grid_astar(grid, layout.resolution, start, goal)
