"""Each episode metric declared once, with its computation: name, unit, meaning, NaN rule and
how it is computed from the finished episode, registered by name.

``Simulation.metrics`` returns :func:`measure` of the finished episode: every metric measured
by the simulation, in registration order (the built-in ones first, in :data:`BUILTIN`'s order:
the benchmark's ``episodes.csv`` columns, the env's ``infos[agent]["episode"]``). The tables
name their metrics in :data:`TABLES` (summary, paired, gate, gate table); the benchmark's
summary and paired tables, the gate's tables, the soak's NaN rules and the docs' metric table
all read this module.

A new metric is one :func:`register_metric` call in any module imported before the episode
ends: it is computed for every episode from then on (infos and ``episodes.csv``, whose columns
are :data:`SIMULATION_METRICS` when a run starts), and a study may name it as its main
metric. It joins no table of :data:`TABLES`: their columns are fixed, so that the CSV files
and reports of every run compare::

    register_metric(Metric("stops_per_robot", "count", "protective stops per robot",
                           compute=lambda e: e.stats.hard_stops / e.n_robots))

    python -m iknap_env.metrics --markdown docs/metrics.md   # the docs' table (generated)

``nan_when`` names the one situation in which the value may be NaN (``"timeout"``,
``"none_arrived"``, ``"no_time"``, ``"no_belief"``; None: never).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, overload

import numpy as np

__all__ = ["Metric", "EpisodeEnd", "METRICS", "BUILTIN", "SIMULATION_METRICS", "TABLES",
           "NAN_WHEN", "register_metric", "unregister", "measure", "metric", "names",
           "ordered", "label", "markdown_table", "main"]

#: When a NaN is allowed: situation -> what it means.
NAN_WHEN: dict[str, str] = {
    "timeout": "not every robot arrived: a timeout, or any lifelong episode",
    "none_arrived": "no robot arrived (one-shot) or completed a task (lifelong: always for "
                    "mean_travel_time)",
    "no_time": "the episode simulated no time",
    "no_belief": "no robot ever had a belief",
}


@dataclass(frozen=True)
class EpisodeEnd:
    """A finished episode, what every metric is computed from: the running totals
    (``Simulation.stats``, an ``EpisodeStats``) and the facts about the episode, with the
    derived quantities several metrics share."""

    stats: Any  # iknap_env.simulation.EpisodeStats
    sim_time: float  # [s] simulated time at the end
    n_robots: int
    done: bool  # every robot arrived (one-shot)
    lifelong: bool  # a lifelong scenario (fixed duration, tasks)
    truncated: bool  # the episode was cut by its time limit

    @cached_property
    def finished(self) -> np.ndarray:
        """Arrival times [s] of the robots that arrived (none in a lifelong episode)."""
        arrival = self.stats.arrival
        return arrival[~np.isnan(arrival)] if not self.lifelong else arrival[:0]

    @property
    def hours(self) -> float:
        return self.sim_time / 3600.0

    @property
    def collisions(self) -> int:
        return int(self.stats.collisions.sum())

    @property
    def tasks(self) -> int:
        """Tasks completed: lifelong pick -> drop trips; one-shot: the robots that arrived."""
        return self.stats.tasks if self.lifelong else int(self.finished.size)

    @property
    def task_time(self) -> float:
        """[s] their summed durations."""
        return self.stats.task_time if self.lifelong else float(self.finished.sum())

    @property
    def timeout(self) -> bool:
        # lifelong: the fixed duration is the design, not a timeout
        return bool(self.truncated and not self.done and not self.lifelong)


Value = bool | int | float
_NAN = float("nan")


@dataclass(frozen=True)
class Metric:
    """One metric. ``compute`` maps the finished episode to its value (None for a metric the
    benchmark measures around the episode, ``measured_by="benchmark"``)."""

    name: str
    unit: str  # "s", "robot·s", "count", "units", "m", "ms", "" (a flag)
    doc: str
    compute: Callable[[EpisodeEnd], Value] | None = None
    measured_by: str = "simulation"  # or "benchmark" (timings of the episode loop)
    nan_when: str | None = None
    title: str = ""  # axis title of the plots ("" : the name)


#: The built-in metrics, in the order of ``Simulation.metrics`` (then the registered ones).
BUILTIN: tuple[Metric, ...] = (
    Metric("makespan", "s", "time at which the last robot reached its goal",
           lambda e: float(np.nanmax(e.stats.arrival)) if e.done else _NAN,
           nan_when="timeout", title="makespan"),
    Metric("timeout", "", "True if the episode was truncated before every robot arrived",
           lambda e: e.timeout),
    Metric("robots_arrived", "count", "robots at their goal at the end",
           lambda e: int(e.finished.size)),
    Metric("mean_travel_time", "s", "mean arrival time of the robots that arrived",
           lambda e: float(e.finished.mean()) if e.finished.size else _NAN,
           nan_when="none_arrived", title="mean travel time"),
    Metric("tasks_completed", "count", "tasks completed (one-shot: robots arrived; lifelong: "
           "pick -> drop trips)", lambda e: e.tasks),
    Metric("throughput", "tasks/robot·h", "tasks completed per robot-hour of simulated time",
           lambda e: e.tasks / (e.n_robots * e.hours) if e.hours > 0 else _NAN,
           nan_when="no_time", title="throughput"),
    Metric("mean_task_time", "s", "mean duration of the completed tasks (one-shot: the mean "
           "travel time)", lambda e: float(e.task_time / e.tasks) if e.tasks else _NAN,
           nan_when="none_arrived", title="mean task time"),
    Metric("collisions_per_hour", "1/h", "collisions per hour of simulated time (the team's)",
           lambda e: e.collisions / e.hours if e.hours > 0 else _NAN,
           nan_when="no_time", title="collisions per hour"),
    Metric("sim_time", "s", "simulated time at the end of the episode", lambda e: e.sim_time),
    Metric("collisions", "count", "robot-worker contacts while the robot moved",
           lambda e: e.collisions, title="collisions"),
    Metric("contacts", "count", "all robot-worker contacts (a worker walking into a robot "
           "that stands still included)", lambda e: e.stats.contacts),
    Metric("slowdown_time", "robot·s", "time robots drove capped below slowdown_fraction of "
           "cruise speed by avoidance", lambda e: float(e.stats.slowdown.sum()),
           title="slowdown time"),
    Metric("slowdown_human", "robot·s", "slowdown_time bound by a believed worker",
           lambda e: e.stats.slow_human),
    Metric("slowdown_corner", "robot·s", "slowdown_time bound by a blind intersection",
           lambda e: e.stats.slow_corner),
    Metric("slowdown_robot", "robot·s", "slowdown_time bound by another robot",
           lambda e: e.stats.slow_robot),
    Metric("hard_stops", "count", "protective stops (a seen worker inside the protective field)",
           lambda e: e.stats.hard_stops, title="hard stops"),
    Metric("surprises", "count", "workers first seen close to a fast robot that knew nothing "
           "of them", lambda e: e.stats.surprises),
    Metric("watchdog_releases", "count", "robot-robot yields ended by the watchdog",
           lambda e: e.stats.watchdog),
    Metric("replans", "count", "detours taken around believed picking workers",
           lambda e: e.stats.replans),
    Metric("corner_stops", "count", "stops at blind intersections",
           lambda e: e.stats.corner_stops, title="corner stops"),
    Metric("messages_requested", "count", "messages the selections requested",
           lambda e: e.stats.requested),
    Metric("messages_masked", "count", "requests without a fresh observation (ignored)",
           lambda e: e.stats.masked),
    Metric("messages_delivered", "count", "messages fused into a receiver's beliefs",
           lambda e: e.stats.delivered, title="messages delivered"),
    Metric("messages_dropped", "count", "requests the channel dropped over the budget",
           lambda e: e.stats.dropped, title="messages dropped"),
    Metric("bandwidth_used", "units", "episode total: the cost of the admitted messages summed "
           "over all cycles (each cycle's share is at most B = comm.bandwidth, and is "
           "infos[agent][\"comm\"][\"bandwidth_used\"] of that step)",
           lambda e: e.stats.bw_used, title="bandwidth used"),
    Metric("bandwidth_offered", "units", "episode total: the cost of the requested messages "
           "summed over all cycles (a cycle's share may exceed B)",
           lambda e: e.stats.bw_offered),
    Metric("budget_violations", "count", "cycles whose admitted cost exceeded B (always 0)",
           lambda e: e.stats.budget_violations),
    Metric("belief_rmse", "m", "RMS distance of believed from true worker positions, over every "
           "belief any robot holds at each perception tick; a belief is never dropped and its "
           "mean moves on at the last believed velocity, so beliefs of workers long out of "
           "sight dominate: in the default world ~30 m without communication, ~4 m when "
           "everything is shared (docs/world_v1/belief_rmse.md)",
           lambda e: (math.sqrt(e.stats.rmse_sq / e.stats.rmse_count) if e.stats.rmse_count
                      else _NAN), nan_when="no_belief"),
    Metric("optimizer_ms", "ms", "median wall time of the selector's select() per cycle",
           measured_by="benchmark", title="optimizer runtime"),
)

#: The tables, each naming its metrics in its column order: summary.csv and the report's
#: detail tables, paired.csv and the report's paired tables, the gate's recorded metrics and
#: the gate's per-arm table. Built-in metrics only (registered ones join no table).
TABLES: dict[str, tuple[str, ...]] = {
    "summary": ("makespan", "mean_travel_time", "collisions", "slowdown_time",
                "bandwidth_used", "messages_dropped", "optimizer_ms", "throughput",
                "mean_task_time", "collisions_per_hour"),
    "paired": ("makespan", "mean_travel_time", "collisions", "hard_stops", "slowdown_time",
               "throughput", "mean_task_time", "collisions_per_hour"),
    "gate": ("makespan", "mean_travel_time", "collisions", "contacts", "slowdown_time",
             "corner_stops", "hard_stops", "surprises", "belief_rmse", "messages_delivered",
             "throughput", "collisions_per_hour"),
    "gate_table": ("makespan", "mean_travel_time", "collisions", "corner_stops", "hard_stops",
                   "slowdown_time"),
}

_REGISTRY: dict[str, Metric] = {m.name: m for m in BUILTIN}


class _Live(Sequence[Any]):
    """A read-only sequence that reads the registry on every access (it sees the metrics
    registered after the module that holds it was imported)."""

    def __init__(self, items: Callable[[], tuple[Any, ...]]) -> None:
        self._items = items

    @overload
    def __getitem__(self, i: int) -> Any: ...
    @overload
    def __getitem__(self, i: slice) -> tuple[Any, ...]: ...
    def __getitem__(self, i: int | slice) -> Any:
        return self._items()[i]

    def __len__(self) -> int:
        return len(self._items())

    def __iter__(self) -> Iterator[Any]:
        return iter(self._items())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and tuple(self) == tuple(other)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return repr(self._items())


#: Every registered metric (the built-in ones first), read live from the registry.
METRICS: Sequence[Metric] = _Live(lambda: tuple(_REGISTRY.values()))
#: The names ``Simulation.metrics`` returns, in its order, read live from the registry.
SIMULATION_METRICS: Sequence[str] = _Live(
    lambda: tuple(m.name for m in _REGISTRY.values() if m.measured_by == "simulation"))


def register_metric(m: Metric, *, replace: bool = False) -> Metric:
    """Register ``m``: every episode's metrics include it from now on (after the ones
    registered before). ValueError naming the problem: a name already registered (unless
    ``replace``; a built-in metric is never replaced), an unknown ``nan_when`` or
    ``measured_by``, a simulation metric without ``compute``."""
    if not isinstance(m, Metric):
        raise ValueError(f"register_metric takes a Metric, got {type(m).__name__}")
    if not m.name or not m.name.isidentifier():
        raise ValueError(f"metric name {m.name!r} is not allowed; allowed: a Python "
                         "identifier (it is a CSV column and an infos key)")
    if m.name in _REGISTRY and (not replace or any(b.name == m.name for b in BUILTIN)):
        raise ValueError(f"metric {m.name!r} is already registered; allowed: a new name "
                         "(or replace=True for a registered, not built-in, one)")
    if m.nan_when is not None and m.nan_when not in NAN_WHEN:
        raise ValueError(f"metric {m.name!r}: nan_when = {m.nan_when!r}; allowed: None or "
                         f"one of {sorted(NAN_WHEN)}")
    if m.measured_by not in ("simulation", "benchmark"):
        raise ValueError(f"metric {m.name!r}: measured_by = {m.measured_by!r}; allowed: "
                         "'simulation' or 'benchmark'")
    if m.measured_by == "simulation" and not callable(m.compute):
        raise ValueError(f"metric {m.name!r}: a simulation metric needs compute (a function "
                         "of the finished episode, EpisodeEnd)")
    _REGISTRY[m.name] = m
    return m


def unregister(name: str) -> None:
    """Remove the registered metric ``name`` (a test that registers one cleans up); the
    built-in ones stay."""
    if any(b.name == name for b in BUILTIN):
        raise ValueError(f"metric {name!r} is built in; it cannot be removed")
    _REGISTRY.pop(name, None)


def measure(end: EpisodeEnd) -> dict[str, Value]:
    """Every simulation metric of the finished episode ``end``, in registration order."""
    return {m.name: m.compute(end) for m in _REGISTRY.values()  # type: ignore[misc]
            if m.measured_by == "simulation"}


def metric(name: str) -> Metric:
    """The declaration of ``name`` (KeyError naming the known metrics otherwise)."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown metric {name!r}; known: {list(_REGISTRY)}") from None


def names(table: str) -> tuple[str, ...]:
    """The metrics of one table (``"summary"``, ``"paired"``, ``"gate"``, ``"gate_table"``),
    in their order there."""
    if table not in TABLES:
        raise ValueError(f"unknown table {table!r}; allowed: {', '.join(TABLES)}")
    return TABLES[table]


def ordered(table: str) -> list[Metric]:
    """The declarations of :func:`names` ``(table)``."""
    return [metric(n) for n in names(table)]


def label(name: str) -> str:
    """A column or axis label: ``"makespan (s)"`` for a metric with a title and a unit,
    ``"hard stops"`` for a titled count, else the name."""
    m = _REGISTRY.get(name)
    if m is None or not m.title:
        return name
    return m.title if m.unit in ("count", "") else f"{m.title} ({m.unit})"


def markdown_table() -> str:
    """The docs' metric table (``docs/metrics.md``): the built-in metrics."""
    tables = ("summary", "paired", "gate")
    lines = ["| metric | unit | meaning | NaN when | in tables |", "|---|---|---|---|---|"]
    for m in BUILTIN:
        where = ", ".join(t for t in tables if m.name in TABLES[t]) or "–"
        nan = NAN_WHEN[m.nan_when] if m.nan_when else "never"
        by = " (benchmark)" if m.measured_by != "simulation" else ""
        lines.append(f"| `{m.name}`{by} | {m.unit or 'flag'} | {m.doc} | {nan} | {where} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m iknap_env.metrics",
                                 description="Print (or write) the metric table.")
    ap.add_argument("--markdown", default=None, help="write the table to this file")
    args = ap.parse_args(argv)
    text = markdown_table()
    if args.markdown:
        with open(args.markdown, "w", encoding="utf-8") as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
