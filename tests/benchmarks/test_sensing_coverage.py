"""The sensing-coverage script measures what a robot and the team see (docs/design.md, item 1
of "How information matters")."""

from __future__ import annotations

from iknap_bench.sensing_coverage import main, sensing_coverage

TINY = {"n_robots": 3, "n_humans": 5, "max_time_s": 5.0}


def test_a_robot_sees_less_than_the_team_and_range_limits_both() -> None:
    own, team = sensing_coverage(TINY, 2)
    assert 0.0 < own <= team <= 1.0
    near_own, near_team = sensing_coverage({**TINY, "sensors.max_range": 2.0}, 2)
    assert near_own < own and near_team < team


def test_cli_prints_both_shares(capsys) -> None:
    assert main(["--seeds", "1", "--set", "n_robots=3", "n_humans=5", "max_time_s=3"]) == 0
    out = capsys.readouterr().out
    assert "a robot sees" in out and "the team" in out and "n_robots=3" in out
