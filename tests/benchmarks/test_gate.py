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
    status = gate.main(argv)
    text = out.read_text()
    assert text == capsys.readouterr().out
    assert status == (1 if "selection gate: FAIL" in text else 0)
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
    assert gate.main(argv) == status
    assert len(log.read_text().splitlines()) == n_lines


def test_gate_scenario_v0_and_bad_arguments(capsys) -> None:
    status = gate.main(["--scenario", "v0", "--seeds", "2", "--no-sweeps", "--workers", "1",
                        "--best", "iknap", "--quiet", *TINY])
    text = capsys.readouterr().out
    assert status == (1 if "selection gate: FAIL" in text else 0)
    assert "scenario v0" in text and "| iknap @ B/4 |" in text
    with pytest.raises(SystemExit):
        gate.main(["--sweep-seeds", "1"])
    assert "--sweep-seeds must be >= 2 (got 1)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        gate.main(["--seeds", "2", "--set", "nosuch=1"])
    assert "unknown config key 'nosuch'" in capsys.readouterr().err


def test_repeated_set_adds_up(capsys) -> None:
    """``--set a=1 --set b=2`` and ``--set a=1 b=2`` run the same config (neither drops an
    item); no part runs, so only the header is printed."""
    for sets in (["--set", "n_robots=4", "--set", "n_humans=6"],
                 ["--set", "n_robots=4", "n_humans=6"]):
        assert gate.main(["--no-selection", "--no-sweeps", "--workers", "1", *sets]) == 0
        assert "n = 4 robots, m = 6 workers" in capsys.readouterr().out


def test_set_nan_names_the_field_the_value_and_what_is_allowed(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        gate.main(["--no-selection", "--no-sweeps", "--set", "bandwidth=nan"])
    assert exc.value.code == 2
    assert ("config field 'bandwidth' = nan is out of range; allowed: a finite number in "
            "[0, 1e+09], or inf") in capsys.readouterr().err


def _fake_rows(makespan: dict[str, float], collisions: dict[str, float]):
    """run_arms without episodes: per arm, seeds whose makespan differs from seed to seed
    by the same amount in every arm (paired differences are then exact)."""
    def run_arms(arms, base, seeds, ex, log, desc=None):
        rows = {}
        for arm in arms:
            rows[arm] = [{**{k: 1.0 for k in gate.METRICS},
                          "makespan": makespan.get(arm, 60.0) + 3.0 * k,
                          "collisions": collisions.get(arm, 1.0) + k,
                          "timeout": False, "error": ""} for k in range(len(seeds))]
        return rows
    return run_arms


def test_exit_status_is_1_when_the_selection_gate_fails(monkeypatch, capsys) -> None:
    monkeypatch.setattr(gate, "run_arms", _fake_rows({}, {}))  # every arm alike: no check passes
    assert gate.main(["--seeds", "5", "--no-sweeps", "--workers", "1", "--quiet"]) == 1
    captured = capsys.readouterr()
    assert "selection gate: FAIL (0/5 checks)" in captured.out
    assert "exit status 1" in captured.err


def test_exit_status_is_0_when_the_selection_gate_passes(monkeypatch, capsys) -> None:
    makespan = {"none": 100.0, "unlimited": 50.0, "random_pairwise": 80.0, "aoi": 60.0,
                "aoi @ B/4": 75.0, "aoi @ 2B": 55.0, "iknap": 65.0}
    monkeypatch.setattr(gate, "run_arms", _fake_rows(makespan, {"none": 5.0}))
    assert gate.main(["--seeds", "5", "--no-sweeps", "--workers", "1", "--quiet"]) == 0
    assert "selection gate: PASS (5/5 checks)" in capsys.readouterr().out


def test_progress_goes_to_stderr_while_it_runs_and_quiet_silences_it(tmp_path, capsys) -> None:
    """A bar per part, named and counted in episodes, on stderr; the tables stay on stdout."""
    argv = ["--seeds", "2", "--sweep-seeds", "2", "--workers", "1", "--no-selection", *TINY]
    gate.main(argv)
    captured = capsys.readouterr()
    assert "sweep noise_alpha (4 levels × 2 seeds)" in captured.err
    assert "8/8" in captured.err and "ep" in captured.err
    assert "sweep" not in captured.out.split("\n")[0]
    gate.main([*argv, "--quiet"])
    assert "sweep noise_alpha (" not in capsys.readouterr().err


def test_usage_and_version_name_the_program(monkeypatch, capsys) -> None:
    monkeypatch.setattr("sys.argv", ["/somewhere/bin/iknap-gate"])
    with pytest.raises(SystemExit):
        gate.main(["--version"])
    assert capsys.readouterr().out.startswith("iknap-gate (iknap-env ")
    monkeypatch.setattr("sys.argv", ["/x/benchmarks/gate.py"])
    with pytest.raises(SystemExit):
        gate.main(["--help"])
    assert capsys.readouterr().out.startswith("usage: python -m iknap_bench.gate")
