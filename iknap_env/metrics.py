"""Each episode metric declared once: name, unit, meaning, and how it is summarised and paired.

``Simulation.metrics`` returns exactly the metrics measured by the simulation, in this order
(the benchmark's ``episodes.csv`` columns); the benchmark's summary and paired tables, the
gate's tables, the soak's NaN rules and the README's metric table all read this module. Adding a
metric touches the place that measures it and this table -- nothing else.

    python -m iknap_env.metrics --markdown docs/metrics.md   # the README's table (generated)

Fields of :class:`Metric`: ``summary`` / ``paired`` / ``gate`` / ``gate_table`` are 0 when the
metric is not in that table, else its position there (1 = first column); ``nan_when`` names
the one situation in which the value may be NaN (``"timeout"``, ``"none_arrived"``,
``"no_belief"``; None: never).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

__all__ = ["Metric", "METRICS", "SIMULATION_METRICS", "NAN_WHEN", "metric", "names", "ordered",
           "label", "markdown_table", "main"]

#: When a NaN is allowed: situation -> what it means.
NAN_WHEN: dict[str, str] = {
    "timeout": "not every robot arrived: a timeout, or any lifelong episode",
    "none_arrived": "no robot arrived (one-shot) or completed a task (lifelong: always for "
                    "mean_travel_time)",
    "no_time": "the episode simulated no time",
    "no_belief": "no robot ever had a belief",
}


@dataclass(frozen=True)
class Metric:
    name: str
    unit: str  # "s", "robot·s", "count", "units", "m", "ms", "" (a flag)
    doc: str
    measured_by: str = "simulation"  # or "benchmark" (timings of the episode loop)
    summary: int = 0  # position in summary.csv and the report's detail tables (0: absent)
    paired: int = 0  # position in paired.csv and the report's paired tables (0: absent)
    gate: int = 0  # position among the gate's recorded metrics (0: absent)
    gate_table: int = 0  # position in the gate's per-arm table (0: absent)
    nan_when: str | None = None
    title: str = ""  # axis title of the plots ("" : the name)


METRICS: tuple[Metric, ...] = (
    Metric("makespan", "s", "time at which the last robot reached its goal",
           summary=1, paired=1, gate=1, gate_table=1, nan_when="timeout", title="makespan"),
    Metric("timeout", "", "True if the episode was truncated before every robot arrived"),
    Metric("robots_arrived", "count", "robots at their goal at the end"),
    Metric("mean_travel_time", "s", "mean arrival time of the robots that arrived",
           summary=2, paired=2, gate=2, gate_table=2, nan_when="none_arrived",
           title="mean travel time"),
    Metric("tasks_completed", "count", "tasks completed (one-shot: robots arrived; lifelong: "
           "pick -> drop trips)"),
    Metric("throughput", "tasks/robot·h", "tasks completed per robot-hour of simulated time",
           summary=8, paired=6, gate=11, nan_when="no_time", title="throughput"),
    Metric("mean_task_time", "s", "mean duration of the completed tasks (one-shot: the mean "
           "travel time)", summary=9, paired=7, nan_when="none_arrived", title="mean task time"),
    Metric("collisions_per_hour", "1/h", "collisions per hour of simulated time (the team's)",
           summary=10, paired=8, gate=12, nan_when="no_time", title="collisions per hour"),
    Metric("sim_time", "s", "simulated time at the end of the episode"),
    Metric("collisions", "count", "robot-worker contacts while the robot moved",
           summary=3, paired=3, gate=3, gate_table=3),
    Metric("contacts", "count", "all robot-worker contacts (a worker walking into a robot "
           "that stands still included)", gate=4),
    Metric("slowdown_time", "robot·s", "time robots drove capped below slowdown_fraction of "
           "cruise speed by avoidance", summary=4, paired=5, gate=5, gate_table=6),
    Metric("slowdown_human", "robot·s", "slowdown_time bound by a believed worker"),
    Metric("slowdown_corner", "robot·s", "slowdown_time bound by a blind intersection"),
    Metric("slowdown_robot", "robot·s", "slowdown_time bound by another robot"),
    Metric("hard_stops", "count", "protective stops (a seen worker inside the protective field)",
           paired=4, gate=7, gate_table=5),
    Metric("surprises", "count", "workers first seen close to a fast robot that knew nothing "
           "of them", gate=8),
    Metric("watchdog_releases", "count", "robot-robot yields ended by the watchdog"),
    Metric("replans", "count", "detours taken around believed picking workers"),
    Metric("corner_stops", "count", "stops at blind intersections", gate=6, gate_table=4),
    Metric("messages_requested", "count", "messages the selections requested"),
    Metric("messages_masked", "count", "requests without a fresh observation (ignored)"),
    Metric("messages_delivered", "count", "messages fused into a receiver's beliefs", gate=10),
    Metric("messages_dropped", "count", "requests the channel dropped over the budget",
           summary=6),
    Metric("bandwidth_used", "units", "cost of the admitted messages, summed over cycles",
           summary=5),
    Metric("bandwidth_offered", "units", "cost of the requested messages, summed over cycles"),
    Metric("budget_violations", "count", "cycles whose admitted cost exceeded B (always 0)"),
    Metric("belief_rmse", "m", "RMS distance of believed from true worker positions, over every "
           "belief any robot holds at each perception tick; a belief is never dropped and its "
           "mean moves on at the last believed velocity, so beliefs of workers long out of "
           "sight dominate: in the default world ~30 m without communication, ~4 m when "
           "everything is shared (docs/world_v1/belief_rmse.md)", gate=9, nan_when="no_belief"),
    Metric("optimizer_ms", "ms", "median wall time of the selector's select() per cycle",
           measured_by="benchmark", summary=7, title="optimizer runtime"),
)

#: The metrics ``Simulation.metrics`` returns, in its order.
SIMULATION_METRICS: tuple[str, ...] = tuple(m.name for m in METRICS
                                            if m.measured_by == "simulation")
_BY_NAME = {m.name: m for m in METRICS}


def metric(name: str) -> Metric:
    """The declaration of ``name`` (KeyError naming the known metrics otherwise)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown metric {name!r}; known: {list(_BY_NAME)}") from None


def names(table: str) -> tuple[str, ...]:
    """The metrics of one table (``"summary"``, ``"paired"``, ``"gate"``, ``"gate_table"``),
    in their order there."""
    return tuple(m.name for m in ordered(table))


def ordered(table: str) -> list[Metric]:
    if table not in ("summary", "paired", "gate", "gate_table"):
        raise ValueError(f"unknown table {table!r}; allowed: summary, paired, gate, gate_table")
    return sorted((m for m in METRICS if getattr(m, table)), key=lambda m: getattr(m, table))


def label(name: str) -> str:
    """An axis label: ``"makespan (s)"`` for a metric with a title, else the name."""
    m = _BY_NAME.get(name)
    return f"{m.title} ({m.unit})" if m is not None and m.title else name


def markdown_table() -> str:
    """The README's metric table (``docs/metrics.md``)."""
    tables = ("summary", "paired", "gate")
    lines = ["| metric | unit | meaning | NaN when | in tables |", "|---|---|---|---|---|"]
    for m in METRICS:
        where = ", ".join(t for t in tables if getattr(m, t)) or "–"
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
