"""Scenario ``lifelong``: continuous operation, as real warehouses run (rware, lifelong MAPF).

A **task** is a trip pick → drop: the robot drives to a pick point in an aisle (a free spot
beside a shelf), then to a drop station in the perimeter corridor; the task is completed at the
drop station, and the robot gets its next task at once (its next pick point). Episodes have a
fixed duration (``max_time_s``, default 120 s here) and never terminate early; the metrics are
``throughput`` (tasks per robot-hour), ``mean_task_time`` (assignment to drop, completed tasks
only) and ``collisions_per_hour`` (the team's). Many tasks per episode average out the seed's
luck, so a contrast needs fewer seeds than a one-shot makespan.

The world is the installed defaults (world v1's team, budget, sensing and caution); only the
task mode differs.

Pick points: free grid cells (inflated by the robot radius + ``start_clearance``) within
``PICK_REACH`` of a shelf face. Drop stations: ``N_DROP`` points evenly spread along the free
cells within ``DROP_BAND`` of the perimeter wall (the outer corridor). Task draws come from the
episode's task stream (a child of the env's generator), so the crowd and the sensors draw the
same numbers whatever the robots do.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from iknap_env.scenarios import register
from iknap_env.scenarios.base import Placement, Scenario

if TYPE_CHECKING:
    from iknap_env.config import EnvConfig
    from iknap_env.sim.layout import Layout

#: [m] a pick point lies at most this far (beyond the robot's clearance) from a shelf face
PICK_REACH = 0.5
#: [m] drop stations lie in the free band this wide along the perimeter wall
DROP_BAND = 2.0
#: drop stations, spread evenly along that band
N_DROP = 8
#: attempts to draw a reachable pick or drop point before the layout is rejected
TRIES = 50


class TaskSites:
    """The pick cells and drop stations of one layout (built once per episode)."""

    def __init__(self, layout: Layout, cfg: EnvConfig):
        rr = cfg.robots.radius + cfg.robots.start_clearance
        self.inflate = rr
        occ = layout.occupancy(rr)
        jj, ii = np.nonzero(~occ)
        centers = np.column_stack([(ii + 0.5) * layout.resolution,
                                   (jj + 0.5) * layout.resolution])
        shelves = layout.boxes[layout.kinds == 0]
        if shelves.size:
            d_shelf = _box_distance(centers, shelves).min(axis=1)
        else:
            d_shelf = np.full(len(centers), np.inf)
        self.pick = centers[d_shelf <= rr + PICK_REACH]
        d_wall = np.minimum.reduce([centers[:, 0], centers[:, 1],
                                    layout.width - centers[:, 0],
                                    layout.height - centers[:, 1]])
        band = centers[(d_wall <= rr + DROP_BAND) & (d_shelf > rr + PICK_REACH)]
        if len(self.pick) == 0 or len(band) == 0:
            self.drop = np.zeros((0, 2))
            return
        # spread N_DROP stations along the band: order its cells by the angle around the
        # warehouse centre and take evenly spaced ones
        ang = np.arctan2(band[:, 1] - layout.height / 2, band[:, 0] - layout.width / 2)
        order = np.argsort(ang, kind="stable")
        k = min(N_DROP, len(band))
        self.drop = band[order[(np.arange(k) * len(band)) // k]]


class TaskState:
    """Per-episode task bookkeeping: each robot's leg (0 to pick, 1 to drop) and the sites."""

    def __init__(self, sites: TaskSites, n: int):
        self.sites = sites
        self.leg = np.zeros(n, dtype=np.int64)


@register
class Lifelong(Scenario):
    name = "lifelong"
    description = "continuous operation: tasks pick -> drop, 120 s episodes, throughput"
    overrides = {"max_time_s": 120.0}
    lifelong = True

    def reset_tasks(self, layout: Layout, cfg: EnvConfig) -> TaskState | None:
        """The layout's pick and drop sites (None if it has none: another layout is drawn)."""
        sites = TaskSites(layout, cfg)
        if len(sites.pick) == 0 or len(sites.drop) == 0:
            return None
        return TaskState(sites, cfg.n_robots)

    def place(self, layout: Layout, rng: np.random.Generator, cfg: EnvConfig,
              tasks: Any = None) -> Placement | None:
        if tasks is None:  # no pick or drop sites on this layout
            return None
        return super().place(layout, rng, cfg, tasks)

    def first_goals(self, layout: Layout, rng: np.random.Generator, cfg: EnvConfig,
                    starts: np.ndarray, tasks: Any) -> tuple[np.ndarray, list[np.ndarray]] | None:
        """Each robot's first goal: a reachable pick point."""
        goals = np.zeros_like(starts)
        paths = []
        for i, start in enumerate(starts):
            got = _reachable(layout, rng, start, tasks.sites.pick, tasks.sites.inflate)
            if got is None:
                return None
            goals[i], p = got
            paths.append(p)
        return goals, paths

    def advance(self, i: int, at: np.ndarray, layout: Layout, rng: np.random.Generator,
                state: Any) -> tuple[np.ndarray, np.ndarray, bool]:
        """From a pick point to a drop station (no task completed yet), from a drop station to
        a new pick point (a task completed); the path starts at the goal just reached."""
        sites = state.sites
        completed = bool(state.leg[i] == 1)
        state.leg[i] = 1 - state.leg[i]
        targets = sites.drop if state.leg[i] == 1 else sites.pick
        got = _reachable(layout, rng, at, targets, sites.inflate)
        if got is None:  # the sites were reachable at placement: a layout cannot lose them
            raise RuntimeError(f"robot {i}: no reachable task site from {at.tolist()}")
        goal, path = got
        return goal, path, completed


def _reachable(layout: Layout, rng: np.random.Generator, start: np.ndarray,
               sites: np.ndarray, inflate: float) -> tuple[np.ndarray, np.ndarray] | None:
    """A random site of ``sites`` reachable from ``start`` (not where the robot stands) and the
    planned path to it, or None after TRIES draws."""
    for _ in range(TRIES):
        g = sites[int(rng.integers(len(sites)))]
        if np.hypot(*(g - start)) < 1.0:
            continue
        p = layout.plan(start, g, inflate)
        if p is not None:
            return g.copy(), p
    return None


def _box_distance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Euclidean distance [P, K] from each point to each axis-aligned box (0 inside)."""
    x, y = points[:, 0:1], points[:, 1:2]
    dx = np.maximum(np.maximum(boxes[None, :, 0] - x, 0.0), x - boxes[None, :, 2])
    dy = np.maximum(np.maximum(boxes[None, :, 1] - y, 0.0), y - boxes[None, :, 3])
    return np.hypot(dx, dy)
