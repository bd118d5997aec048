"""The :class:`Scenario` base class: defaults, start-state sampling and task hooks of a world."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

if TYPE_CHECKING:  # the hooks get these as arguments; nothing of the simulation is imported
    from iknap_env.config import EnvConfig
    from iknap_env.sim.layout import Layout

__all__ = ["Scenario", "Placement"]

#: What :meth:`Scenario.place` returns: robot starts [n, 2], headings [n], goals [n, 2], the
#: robots' first paths (list of [W, 2] waypoint arrays) and human starts [m, 2].
Placement = tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray], np.ndarray]


class Scenario:
    """A world: config defaults plus the hooks that sample its episodes.

    Class attributes:

    * ``name`` — the registry name (``EnvConfig.scenario``);
    * ``description`` — one line for tables and ``--help``;
    * ``overrides`` — config values this scenario sets on top of the installed defaults (flat
      or dotted keys, as :meth:`iknap_env.EnvConfig.replace` takes them); a user's own
      overrides win over them;
    * ``lifelong`` — False: one-shot, each robot drives to one goal and the episode terminates
      when all have arrived (makespan). True: a robot that completes a task gets the next one
      (:meth:`advance`), the episode only truncates at ``max_time_s`` (a fixed duration) and
      the metrics are throughput, mean task time and collisions per hour.

    Hooks (override what the scenario changes; every draw from the generator passed in):

    * :meth:`place` — the start state: robot starts, headings, goals, first paths, human starts;
      its part :meth:`first_goals` is what a scenario with other tasks usually replaces;
    * :meth:`reset_tasks`, :meth:`advance` — lifelong only: the episode's task state (built
      before the placement), and robot i's next goal and path once it reached its goal (and
      whether that completed a task).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    overrides: ClassVar[dict[str, Any]] = {}
    lifelong: ClassVar[bool] = False

    @classmethod
    def validate_class(cls) -> None:
        """Checked at registration: the overrides are a dict of config keys."""
        if not isinstance(cls.overrides, dict) or not all(isinstance(k, str)
                                                          for k in cls.overrides):
            raise ValueError(f"scenario {cls.name!r}: overrides = {cls.overrides!r}; allowed: a "
                             f"dict of config keys (flat or dotted names)")
        if "scenario" in cls.overrides:
            raise ValueError(f"scenario {cls.name!r}: overrides may not set 'scenario'")

    # ------------------------------------------------------------------ hooks
    def reset_tasks(self, layout: Layout, cfg: EnvConfig) -> Any:
        """The episode's task state on ``layout`` (lifelong scenarios; None for one-shot ones),
        built before :meth:`place`, which receives it."""
        return None

    def place(self, layout: Layout, rng: np.random.Generator, cfg: EnvConfig,
              tasks: Any = None) -> Placement | None:
        """The start state: robot starts in free space (``start_separation`` apart), their
        first goals and paths (:meth:`first_goals`), humans in free space away from the robots;
        None if this layout cannot hold them (the simulation draws another layout)."""
        rr = cfg.robots.radius + cfg.robots.start_clearance
        # sample_free raises ValueError when the layout cannot hold the bodies
        starts = layout.sample_free(cfg.n_robots, rng, rr, min_sep=cfg.robots.start_separation)
        first = self.first_goals(layout, rng, cfg, starts, tasks)
        if first is None:
            return None
        goals, paths = first
        humans = self.place_humans(layout, rng, cfg, starts)
        if humans is None:
            return None
        return starts, self.headings(paths), goals, paths, humans

    def first_goals(self, layout: Layout, rng: np.random.Generator, cfg: EnvConfig,
                    starts: np.ndarray, tasks: Any) -> tuple[np.ndarray, list[np.ndarray]] | None:
        """One-shot goals: in free space, ``start_separation`` apart, at least
        ``min_goal_distance`` from their starts, each reachable; (goals [n, 2], paths) or None."""
        rr = cfg.robots.radius + cfg.robots.start_clearance
        sep = cfg.robots.start_separation
        goals = np.zeros_like(starts)
        paths = []
        for i in range(len(starts)):
            for _ in range(200):
                g = layout.sample_free(1, rng, rr, min_sep=sep,
                                       avoid=goals[:i] if i else None)[0]
                if np.hypot(*(g - starts[i])) < cfg.robots.min_goal_distance:
                    continue
                p = layout.plan(starts[i], g, rr)
                if p is not None:
                    goals[i] = g
                    paths.append(p)
                    break
            else:
                return None
        return goals, paths

    def advance(self, i: int, at: np.ndarray, layout: Layout, rng: np.random.Generator,
                state: Any) -> tuple[np.ndarray, np.ndarray, bool]:
        """Lifelong scenarios: robot i has reached its goal ``at``; its next goal [2], the path
        to it [W, 2] and whether the arrival completed a task (``state``: from
        :meth:`reset_tasks`)."""
        raise NotImplementedError(f"scenario {self.name!r} is one-shot (lifelong = False)")

    # ------------------------------------------------------------------ helpers for hooks
    @staticmethod
    def place_humans(layout: Layout, rng: np.random.Generator, cfg: EnvConfig,
                     starts: np.ndarray) -> np.ndarray | None:
        """Human starts in free space away from the robots' starts; None unless every station
        and every human start is reachable from the first station."""
        h = cfg.humans
        m = cfg.n_humans
        humans = layout.sample_free(m, rng, h.radius + h.start_clearance,
                                    min_sep=h.start_separation,
                                    avoid=starts) if m else np.zeros((0, 2))
        st = layout.stations
        if len(st) < 2:
            return None
        for p in list(st[1:]) + list(humans):
            if layout.plan(st[0], p, h.radius + h.route_clearance) is None:
                return None
        return humans

    @staticmethod
    def headings(paths: list[np.ndarray]) -> np.ndarray:
        """Each robot faces the first leg of its path."""
        return np.array([math.atan2(*(p[min(1, len(p) - 1)] - p[0])[::-1]) for p in paths])
