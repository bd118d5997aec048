"""The Ray backend gives the same rows as the local one (timing fields excepted)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from iknap_bench.run import main
from tests.benchmarks.test_run import THIS_MODULE, _preset

ray = pytest.importorskip("ray")

#: Columns that legitimately differ between two runs of the same episode.
VARYING = {"optimizer_ms", "wall_s"}


def _rows_by_key(out: Path) -> dict[tuple[str, str, str, str], dict[str, str]]:
    with (out / "episodes.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    by_key = {(r["study"], r["point"], r["policy"], r["seed"]): r for r in rows}
    assert len(by_key) == len(rows), "duplicate rows"
    return {k: {c: v for c, v in r.items() if c not in VARYING} for k, r in by_key.items()}


@pytest.mark.statistical
def test_ray_backend_matches_local(tmp_path: Path) -> None:
    preset = str(_preset(tmp_path))
    common = ["--study", "runtime", "--preset", preset, "--policies", "iknap", "none",
              "test_raises", "--import", THIS_MODULE, "--no-progress"]
    local, remote = tmp_path / "local", tmp_path / "ray"
    assert main([*common, "--workers", "1", "--out", str(local)]) == 1  # test_raises fails
    assert main([*common, "--backend", "ray", "--workers", "2", "--out", str(remote)]) == 1
    assert not ray.is_initialized()  # the run shut down the Ray it started
    a, b = _rows_by_key(local), _rows_by_key(remote)
    assert len(a) == 12 and a.keys() == b.keys()
    for key in a:
        assert a[key] == b[key], key
    assert sum(bool(r["error"]) for r in b.values()) == 4
