"""Each metric declared once with its computation (iknap_env.metrics): what the simulation
returns, the benchmark's columns and tables, the gate and the docs' metrics table all follow
the declaration."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from iknap_env import metrics
from iknap_env.config import EnvConfig
from iknap_env.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]


def _episode_metrics(**overrides) -> dict:
    sim = Simulation(EnvConfig().replace(n_robots=3, n_humans=4, max_time_s=4.0, **overrides))
    sim.reset(np.random.default_rng(0))
    for _ in range(sim.cfg.max_cycles):
        sim.cycle(np.zeros((3, 3, 4), dtype=bool))
    return sim.metrics(truncated=True)


def test_the_simulation_returns_exactly_the_declared_metrics_in_order() -> None:
    out = _episode_metrics()
    assert list(out) == list(metrics.SIMULATION_METRICS)
    assert list(out) == [m.name for m in metrics.BUILTIN if m.measured_by == "simulation"]
    for name, value in out.items():
        m = metrics.metric(name)
        if m.unit == "":
            assert isinstance(value, bool), name
        elif isinstance(value, float) and math.isnan(value):
            assert m.nan_when is not None, f"{name} is NaN but declared never NaN"


def test_each_simulation_metric_is_declared_with_its_computation() -> None:
    for m in metrics.METRICS:
        assert callable(m.compute) == (m.measured_by == "simulation"), m.name


def test_tables_are_well_formed() -> None:
    builtin = {m.name for m in metrics.BUILTIN}
    for table, names in metrics.TABLES.items():
        assert len(set(names)) == len(names) and set(names) <= builtin, table
        assert metrics.names(table) == names
        assert [m.name for m in metrics.ordered(table)] == list(names)
    with pytest.raises(ValueError, match="unknown table 'detail'"):
        metrics.names("detail")
    assert {m.nan_when for m in metrics.METRICS} - {None} <= set(metrics.NAN_WHEN)
    assert len({m.name for m in metrics.METRICS}) == len(metrics.METRICS)
    with pytest.raises(KeyError, match="unknown metric"):
        metrics.metric("speed")


def test_the_tables_keep_their_columns() -> None:
    """The CSV files and reports of every run compare: the tables' columns, in order."""
    assert metrics.names("summary") == (
        "makespan", "mean_travel_time", "collisions", "slowdown_time", "bandwidth_used",
        "messages_dropped", "optimizer_ms", "throughput", "mean_task_time",
        "collisions_per_hour")
    assert metrics.names("paired") == (
        "makespan", "mean_travel_time", "collisions", "hard_stops", "slowdown_time",
        "throughput", "mean_task_time", "collisions_per_hour")
    assert metrics.names("gate") == (
        "makespan", "mean_travel_time", "collisions", "contacts", "slowdown_time",
        "corner_stops", "hard_stops", "surprises", "belief_rmse", "messages_delivered",
        "throughput", "collisions_per_hour")
    assert metrics.names("gate_table") == (
        "makespan", "mean_travel_time", "collisions", "corner_stops", "hard_stops",
        "slowdown_time")


def test_benchmark_gate_and_report_read_the_declaration() -> None:
    from iknap_bench import gate, report, run

    assert run.metric_names() == list(metrics.SIMULATION_METRICS)
    assert report.SUMMARY_METRICS == metrics.names("summary")
    assert report.PAIRED_METRICS == metrics.names("paired")
    assert gate.METRICS == list(metrics.names("gate"))
    assert gate.TABLE_METRICS == list(metrics.names("gate_table"))
    assert report.METRIC_LABEL["makespan"] == "makespan (s)"


def test_the_docs_table_is_generated_from_the_declaration() -> None:
    assert (ROOT / "docs" / "metrics.md").read_text(encoding="utf-8") == metrics.markdown_table()
    page = (ROOT / "docs" / "environment.md").read_text()
    assert "<!-- BEGIN generated: docs/metrics.md -->" in page


def test_labels_carry_the_title_and_a_unit_unless_it_is_a_count() -> None:
    assert metrics.label("makespan") == "makespan (s)"
    assert metrics.label("hard_stops") == "hard stops"  # a count: no "(count)"
    assert metrics.label("messages_delivered") == "messages delivered"
    assert metrics.label("slowdown_time") == "slowdown time (robot·s)"
    assert metrics.label("replans") == "replans"  # no title: the name
    assert metrics.label("no_such_metric") == "no_such_metric"
