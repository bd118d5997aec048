"""report.md and the study figures say what was run: no ceiling claim without ``unlimited``,
no makespan caption on the runtime figure, and a point whose episodes all failed reads
"failed (see episodes.csv)" instead of empty cells. Built from a hand-written episodes.csv, so
the wording is checked without running episodes."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from iknap_bench import report

COLUMNS = ["study", "param", "point", "value", "x", "policy", "seed", "error", "timeout",
           "makespan", "mean_travel_time", "collisions", "hard_stops", "slowdown_time",
           "bandwidth_used", "messages_dropped", "optimizer_ms", "version", "git_commit"]


def _row(study: str, value: float, policy: str, seed: int, *, error: str = "",
         makespan: float = 30.0) -> dict[str, str]:
    ok = not error
    metrics = {"makespan": makespan, "mean_travel_time": makespan - 5, "collisions": 1,
               "hard_stops": 0, "slowdown_time": 2.0, "bandwidth_used": 10.0,
               "messages_dropped": 0, "optimizer_ms": 0.5}
    row = {"study": study, "param": "latency_s", "point": f"latency_s={value}",
           "value": str(value), "x": str(value), "policy": policy, "seed": str(seed),
           "error": error, "timeout": "False" if ok else "", "version": "0", "git_commit": "x"}
    row.update({k: (str(v) if ok else "") for k, v in metrics.items()})
    return row


def _write(out: Path, rows: list[dict[str, str]]) -> str:
    out.mkdir(parents=True, exist_ok=True)
    with (out / "episodes.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    report.write_report(out)
    return (out / "report.md").read_text()


@pytest.fixture()
def capability_rows() -> list[dict[str, str]]:
    """Two latency points, iknap / ocbc / none, 2 seeds; ocbc fails every episode at 1.0 s."""
    rows = []
    for value in (0.0, 1.0):
        for policy in ("iknap", "ocbc", "none"):
            for seed in (1_000_000, 1_000_001):
                failed = policy == "ocbc" and value == 1.0
                rows.append(_row("capability", value, policy, seed,
                                 error="ValueError: boom" if failed else "",
                                 makespan=30.0 + seed % 2 + (policy == "none")))
    return rows


def test_no_ceiling_claim_without_unlimited(tmp_path: Path, capability_rows) -> None:
    md = _write(tmp_path / "a", capability_rows)
    assert "ceiling" not in md
    with_unlimited = capability_rows + [_row("capability", v, "unlimited", s)
                                        for v in (0.0, 1.0) for s in (1_000_000, 1_000_001)]
    assert "`unlimited` is the ceiling" in _write(tmp_path / "b", with_unlimited)


def test_failed_point_reads_failed_not_empty(tmp_path: Path, capability_rows) -> None:
    md = _write(tmp_path, capability_rows)
    lines = md.splitlines()
    makespan = lines.index("### latency_s: makespan (s)")
    table = [ln for ln in lines[makespan + 2:makespan + 6] if ln.startswith("| 1.0 |")]
    assert table and report.FAILED_CELL in table[0]  # the main table
    paired = [ln for ln in lines if ln.startswith("| 1.0 |") and " / " not in ln.split("|")[2]]
    assert any(report.FAILED_CELL in ln for ln in paired)  # the paired table's ocbc cell
    for ln in lines:  # no empty cell anywhere in a table
        if ln.startswith("| "):
            assert "|  |" not in ln and not ln.endswith("|  |"), ln
    assert "Failed episodes" in md


def test_failed_reference_keeps_the_reference(tmp_path: Path) -> None:
    """iKnap failing at a point leaves that point without pairs (read as failed) instead of
    silently pairing against another policy."""
    rows = [_row("capability", v, p, s, error="RuntimeError: x" if (p, v) == ("iknap", 1.0)
                 else "") for v in (0.0, 1.0) for p in ("iknap", "none")
            for s in (1_000_000, 1_000_001)]
    pairs = report.paired_differences(rows)
    assert {p.reference for p in pairs} == {"iknap"}
    assert {p.value for p in pairs} == {"0.0"}
    md = _write(tmp_path, rows)
    assert f"iKnap {report.FAILED_CELL}" in md


def test_runtime_figure_has_no_makespan_caption(tmp_path: Path, monkeypatch) -> None:
    captions: list[str] = []
    import matplotlib.figure

    original = matplotlib.figure.Figure.suptitle

    def spy(self, text, *args, **kwargs):
        captions.append(text)
        return original(self, text, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "suptitle", spy)
    rows = [_row("runtime", 0.0, p, s) for p in ("iknap", "ocbc") for s in (1, 2)]
    rows += [_row("capability", 0.0, p, s) for p in ("iknap", "none") for s in (1, 2)]
    _write(tmp_path, rows)
    by_study = {c.split(":", 1)[0]: c for c in captions}
    assert "makespan" not in by_study["runtime"] and "select()" in by_study["runtime"]
    assert "makespan" in by_study["capability"]


def test_sweep_endpoints_pair_the_last_and_first_points_by_seed() -> None:
    from iknap_bench.report import sweep_endpoints

    rows = []
    for seed, (lo, hi) in enumerate([(10.0, 13.0), (20.0, 22.0), (30.0, 34.0)]):
        for x, v in ((0.0, lo), (1.0, (lo + hi) / 2), (2.0, hi)):
            rows.append({"study": "robustness", "param": "bandwidth", "point": f"b={x}",
                         "value": str(x), "x": str(x), "policy": "aoi", "seed": str(seed),
                         "makespan": str(v), "collisions": "1", "error": ""})
    rows.append({**rows[0], "seed": "9", "x": "2.0", "value": "2.0"})  # no first-point pair
    ((study, param, pol, first, last, st),) = sweep_endpoints(rows)
    assert (study, param, pol, first, last) == ("robustness", "bandwidth", "aoi", "0.0", "2.0")
    assert st["makespan"].n == 3 and st["makespan"].mean == 3.0
    assert st["collisions"].mean == 0.0
