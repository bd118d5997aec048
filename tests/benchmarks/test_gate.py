"""The gate script runs end to end, prints its tables and resumes from its log (tiny sizes;
figures are the benchmark's business, not the test's)."""

from __future__ import annotations

import pytest

from iknap_bench import gate

TINY = ["--set", "max_time_s=8", "n_robots=2", "n_humans=3"]


def test_gate_prints_selection_checks_and_both_sweeps(tmp_path, capsys) -> None:
    out = tmp_path / "gate.md"
    log = tmp_path / "gate.jsonl"
    argv = ["--seeds", "2", "--sweep-seeds", "2", "--workers", "1", "--markdown", str(out),
            "--log", str(log), *TINY]
    assert gate.main(argv) == 0
    text = out.read_text()
    assert text == capsys.readouterr().out
    for arm in ("| none |", "| unlimited |", "| random_pairwise |", "| aoi |", "| aoi @ B/4 |",
                "| aoi @ 2B |", "| iknap |"):
        assert arm in text
    for check in ("| headroom |", "| the budget binds |", "| the selection matters |",
                  "| bandwidth matters |", "| where iKnap stands |"):
        assert check in text
    assert "selection gate: " in text
    for key in ("noise_alpha", "n_walls"):
        assert f"makespan vs {key} (2 paired seeds each" in text
        assert f"mean makespan rises with {key} at every step: " in text
    # resumable: a second run finds every episode in the log and runs none
    n_lines = len(log.read_text().splitlines())
    assert n_lines == 2 * 7 + 2 * 4 + 2 * 4
    assert gate.main(argv) == 0
    assert len(log.read_text().splitlines()) == n_lines


def test_gate_scenario_v0_and_bad_arguments(capsys) -> None:
    assert gate.main(["--scenario", "v0", "--seeds", "2", "--no-sweeps", "--workers", "1",
                      "--best", "iknap", *TINY]) == 0
    text = capsys.readouterr().out
    assert "scenario v0" in text and "| iknap @ B/4 |" in text
    with pytest.raises(SystemExit):
        gate.main(["--sweep-seeds", "1"])
    assert "--sweep-seeds must be >= 2 (got 1)" in capsys.readouterr().err
    with pytest.raises(ValueError, match="nosuch"):
        gate.main(["--seeds", "2", "--set", "nosuch=1"])
