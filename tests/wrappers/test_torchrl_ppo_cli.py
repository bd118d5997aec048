"""The TorchRL trainer's command line follows the others' (iknap_bench.cli): repeated
``--set`` adds up, a bad value is named, ``--quiet`` = ``--no-progress``, ``--version``. No
training runs: ``train`` is replaced."""

from __future__ import annotations

import pytest

pytest.importorskip("torchrl")

from iknap_policies.learned import torchrl_ppo  # noqa: E402


def test_repeated_set_adds_up_and_quiet_has_its_alias(monkeypatch, tmp_path) -> None:
    seen = []
    monkeypatch.setattr(torchrl_ppo, "train",
                        lambda algo, frames, out, config, **kw: seen.append((config, kw)) or {})
    assert torchrl_ppo.main(["--set", "n_robots=3", "--set", "n_humans=5", "--no-progress",
                             "--out", str(tmp_path / "run")]) == 0
    assert seen == [({"n_robots": 3, "n_humans": 5},
                     {"seed": 0, "frames_per_batch": 400, "progress": False,
                      "checkpoint_every": 10_000})]


def test_an_existing_out_is_refused_before_any_training(monkeypatch, capsys, tmp_path) -> None:
    monkeypatch.setattr(torchrl_ppo, "train", lambda *a, **kw: pytest.fail("trained"))
    (tmp_path / "policy.pt").write_bytes(b"an earlier run")
    assert torchrl_ppo.main(["--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"--out {str(tmp_path)!r} exists and is not empty; allowed: a new or empty" in err
    assert (tmp_path / "policy.pt").read_bytes() == b"an earlier run"
    monkeypatch.undo()
    with pytest.raises(ValueError, match="exists and is not empty"):
        torchrl_ppo.train("mappo", 10, tmp_path)
    afile = tmp_path / "policy.pt"
    with pytest.raises(ValueError, match="exists and is not empty"):
        torchrl_ppo.train("mappo", 10, afile)  # a file is not a folder either
    empty = tmp_path / "empty"
    empty.mkdir()
    assert torchrl_ppo.check_out(empty) == empty  # an empty folder is fine


def test_a_bad_value_is_named_and_version_is_there(capsys, tmp_path) -> None:
    assert torchrl_ppo.main(["--set", "n_humans=inf", "--out", str(tmp_path)]) == 2
    assert "config field 'n_humans' = inf has the wrong type (float)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        torchrl_ppo.main(["--version"])
    assert "(iknap-env " in capsys.readouterr().out
