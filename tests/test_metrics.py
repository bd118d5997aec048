"""Each metric declared once (iknap_env.metrics): what the simulation returns, the benchmark's
columns and tables, the gate and the docs' metrics table all follow the declaration."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import iknap_env.simulation as simulation_module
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
    for name, value in out.items():
        m = metrics.metric(name)
        if m.unit == "":
            assert isinstance(value, bool), name
        elif isinstance(value, float) and math.isnan(value):
            assert m.nan_when is not None, f"{name} is NaN but declared never NaN"


def test_an_undeclared_measurement_fails_loudly(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(simulation_module, "SIMULATION_METRICS",
                        metrics.SIMULATION_METRICS[:-1])
    with pytest.raises(RuntimeError, match="declare each metric"):
        _episode_metrics()


def test_tables_are_well_formed() -> None:
    for table in ("summary", "paired", "gate", "gate_table"):
        ranks = sorted(getattr(m, table) for m in metrics.METRICS if getattr(m, table))
        assert ranks == list(range(1, len(ranks) + 1)), table
    assert {m.nan_when for m in metrics.METRICS} - {None} <= set(metrics.NAN_WHEN)
    assert len({m.name for m in metrics.METRICS}) == len(metrics.METRICS)
    with pytest.raises(KeyError, match="unknown metric"):
        metrics.metric("speed")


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
