"""``iknap-train``'s command line follows the others' (iknap_bench.cli): repeated ``--set``
adds up, a bad value is named, ``--quiet`` = ``--no-progress``, ``--version``, and the usage
names the program typed. No training runs: ``train`` is replaced."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from iknap_policies.learned import train as trainer  # noqa: E402


@pytest.fixture()
def calls(monkeypatch):
    seen: list[tuple[dict, dict]] = []

    def fake(method, timesteps, out, config, **kwargs):
        seen.append((config, kwargs))
        return {}

    monkeypatch.setattr(trainer, "train", fake)
    return seen


@pytest.mark.parametrize("sets", [["--set", "n_robots=3", "--set", "n_humans=5"],
                                  ["--set", "n_robots=3", "n_humans=5"]])
def test_repeated_set_adds_up(sets, calls, tmp_path) -> None:
    assert trainer.main(["--method", "ppo", "--timesteps", "0", *sets, "--out",
                         str(tmp_path), "--no-progress"]) == 0
    ((config, kwargs),) = calls
    assert config == {"n_robots": 3, "n_humans": 5}
    assert kwargs["progress"] is False  # --no-progress = --quiet


def test_a_bad_value_is_named(calls, tmp_path, capsys) -> None:
    assert trainer.main(["--method", "ppo", "--timesteps", "0", "--set", "bandwidth=nan",
                         "--out", str(tmp_path), "--quiet"]) == 2
    assert "config field 'bandwidth' = nan is out of range; allowed:" in capsys.readouterr().err
    assert not calls


def test_version_and_usage_name_the_program(monkeypatch, capsys) -> None:
    monkeypatch.setattr("sys.argv", ["/venv/bin/iknap-train"])
    with pytest.raises(SystemExit):
        trainer.main(["--version"])
    assert capsys.readouterr().out.startswith("iknap-train (iknap-env ")
    monkeypatch.setattr("sys.argv", ["/repo/policies/learned/train.py"])
    with pytest.raises(SystemExit):
        trainer.main(["--help"])
    assert capsys.readouterr().out.startswith("usage: python -m iknap_policies.learned.train")


def test_compute_and_evaluation_options_reach_train_grouped(calls, tmp_path) -> None:
    assert trainer.main(["--method", "ppo", "--timesteps", "0", "--n-parallel", "4",
                         "--workers", "2", "--threads", "2", "--eval-every", "7",
                         "--eval-seeds", "3", "--out", str(tmp_path), "--quiet"]) == 0
    ((_, kwargs),) = calls
    assert kwargs["compute"] == trainer.Compute(n_parallel=4, workers=2, threads=2)
    assert kwargs["evaluation"] == trainer.EvalConfig(every=7, seeds=3)
