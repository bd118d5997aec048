"""The gate script runs end to end and prints its tables (tiny sizes; figures are the
benchmark's business, not the test's)."""

from __future__ import annotations

from benchmarks import gate


def test_gate_prints_comparison_and_both_sweeps(tmp_path, capsys) -> None:
    out = tmp_path / "gate.md"
    rc = gate.main(["--seeds", "2", "--sweep-seeds", "2", "--workers", "1", "--markdown",
                    str(out), "--set", "max_time_s=8", "n_robots=2", "n_humans=3"])
    assert rc == 0
    text = out.read_text()
    assert text == capsys.readouterr().out
    assert "| makespan |" in text and "| collisions |" in text
    for key in ("noise_alpha", "n_walls"):
        assert f"makespan vs {key} (2 paired seeds each" in text
        assert f"mean makespan rises with {key} at every step: " in text
    # 4 levels per sweep
    assert sum(line.startswith(("| 0.0 |", "| 0.02 |", "| 0.05 |", "| 0.1 |"))
               for line in text.splitlines()) == 4


def test_gate_rejects_too_few_sweep_seeds(capsys) -> None:
    import pytest

    with pytest.raises(SystemExit):
        gate.main(["--sweep-seeds", "1"])
    assert "--sweep-seeds must be >= 2 (got 1)" in capsys.readouterr().err
